"""Sky, fog, anti-aliasing, linear light and soft shadows, on the real OpenCL kernels."""

import numpy as np
import pyopencl as cl
import pytest
import trimesh

from forestcl import (BARK, Camera, DaylightSky, Fog, GradientSky, Light, Renderer, Scene,
                      SunLight)
from forestcl.trace import device as devices
from forestcl.trace.layout import SRGB_FLOOR
from forestcl.trace.render import sample_pattern
from forestcl.trace.sky import SRGB_BUCKET_CODES, SRGB_LEVELS, srgb_to_linear
from forestcl.trace.selftest import make_mesh, still_life_scene
from forestcl.trace.selftest import still_life as make_still_life

HIGH_SUN = SunLight.from_angles(70.0, 180.0)


@pytest.fixture(scope="module")
def renderer():
    return Renderer()


def luminance(image):
    return (srgb_to_linear(image / 255.0) @ (0.2126, 0.7152, 0.0722)).mean()


def sky_view(renderer, sky, direction, lights=(HIGH_SUN,)):
    """A small picture of the sky alone, looking along `direction` from high above a tiny
    patch of ground."""
    eye = np.array((0.0, 1000.0, 0.0))
    up = (0.0, 0.0, -1.0) if direction[1] > 0.9 else (0.0, 1.0, 0.0)
    camera = Camera(tuple(eye), tuple(eye + direction), up=up, fov_deg=5.0)
    return renderer.render(Scene(make_mesh([], 0.1), camera=camera, lights=lights, sky=sky,
                                 width=8, height=8))


def test_clear_daylight_sky_is_brighter_towards_the_zenith(renderer):
    sky = DaylightSky(turbidity=2.5)
    zenith = luminance(sky_view(renderer, sky, (0.0, 1.0, 0.0)))
    around = [np.array((np.sin(a), 0.05, np.cos(a))) for a in np.radians(np.arange(0, 360, 45))]
    horizon = [luminance(sky_view(renderer, sky, d)) for d in around]
    assert zenith > np.mean(horizon)
    # The sun's side of the horizon (south, +z, azimuth 0 here) is the brightest.
    assert np.argmax(horizon) == 0 and horizon[0] > 1.2 * horizon[4]


def test_daylight_follows_the_sun(renderer):
    east = sky_view(renderer, "daylight", (1.0, 0.1, 0.0), [SunLight.from_angles(20.0, 90.0)])
    west = sky_view(renderer, "daylight", (1.0, 0.1, 0.0), [SunLight.from_angles(20.0, 270.0)])
    assert luminance(east) > 2 * luminance(west)


def test_gradient_sky_runs_from_horizon_to_zenith(renderer):
    sky = GradientSky(zenith=(0.1, 0.2, 0.9), horizon=(0.9, 0.9, 0.8))
    zenith = sky_view(renderer, sky, (0.0, 1.0, 0.0))
    horizon = sky_view(renderer, sky, (1.0, -0.1, 0.0))   # below it: the horizon colour
    np.testing.assert_allclose(zenith.reshape(-1, 3).mean(axis=0), (26, 51, 230), atol=2)
    assert (horizon == np.round(np.multiply(sky.horizon, 255))).all()


def test_srgb_levels_round_every_code_to_itself():
    codes = np.arange(256)
    linear = srgb_to_linear(codes / 255).astype(np.float32)
    np.testing.assert_array_equal(np.searchsorted(SRGB_LEVELS, linear, side="right") - 1, codes)


# The render kernel's encoding, one value per work-item.
ENCODE_KERNEL = """
__kernel void encode(__global const float *levels, __global const uchar *buckets,
                     __global const float *c, __global uchar *code)
{
    const int i = get_global_id(0);
    code[i] = srgb_code(levels, buckets, c[i]);
}
"""


def test_the_kernels_srgb_code_is_the_nearest_code_of_every_float(renderer):
    """srgb_code against the levels' definition, on the floats next to every level and every
    bucket's edge (where a wrong start or a missed step would show), on 2^20 others spread
    over [0, 1] and on values outside it."""
    source = devices.program_source(["sky.cl"])      # sky.cl and what it includes
    program, _ = devices.build_program(renderer.context, source + ENCODE_KERNEL)
    first = np.float32(SRGB_FLOOR).view(np.uint32) >> 16
    edges = (np.arange(first, first + len(SRGB_BUCKET_CODES) + 1, dtype=np.uint32) << 16)
    marks = np.concatenate([SRGB_LEVELS[1:].view(np.uint32), edges]).astype(np.int64)
    near = (marks[:, None] + np.arange(-40, 41)).ravel()
    spread = np.random.default_rng(5).integers(0, np.float32(1.0).view(np.uint32), 1 << 20)
    c = np.concatenate([np.concatenate([near, spread]).astype(np.uint32).view(np.float32),
                        np.float32([0.0, -0.0, 1.0, -1e-3, -5.0, 1.0 + 1e-7, 3.0, np.inf])])
    expected = np.clip(np.searchsorted(SRGB_LEVELS, c, side="right") - 1, 0, 255)
    mf = cl.mem_flags
    buffers = [cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)
               for a in (SRGB_LEVELS, SRGB_BUCKET_CODES, c)]
    out = cl.Buffer(renderer.context, mf.WRITE_ONLY, len(c))
    program.encode(renderer.queue, (len(c),), None, *buffers, out)
    code = np.empty(len(c), np.uint8)
    cl.enqueue_copy(renderer.queue, code, out)
    np.testing.assert_array_equal(code, expected)
    assert len(np.unique(code)) == 256


def ground_view(fog):
    """Bare ground seen at a low angle: the bottom rows are near, the top rows far."""
    camera = Camera((0.0, 2.0, 0.0), (0.0, 0.0, -20.0), fov_deg=30.0)
    return Scene(make_mesh([], 500.0), camera=camera, lights=[SunLight((0.2, -1.0, 0.1))],
                 fog=fog, width=16, height=24)


def test_fog_takes_far_hits_closer_to_the_horizon_colour(renderer):
    clear = renderer.render(ground_view(None)).astype(int)
    foggy = renderer.render(ground_view(Fog(0.02))).astype(int)
    horizon = np.round(np.multiply(GradientSky().horizon, 255))
    near, far = 23, 13                  # rows: the one at the bottom, one just below the horizon
    assert (clear[near] == clear[far]).all(), "flat lit ground looks the same near and far"
    distance = np.abs(foggy - horizon).sum(axis=2)
    assert (distance[far] < distance[near]).all()
    assert (np.abs(foggy[near] - clear[near]).sum(axis=1) > 0).all()


def test_fog_thins_with_height(renderer):
    even = renderer.render(ground_view(Fog(0.02))).astype(int)
    thinning = renderer.render(ground_view(Fog(0.02, falloff=2.0, height=-1.0))).astype(int)
    clear = renderer.render(ground_view(None)).astype(int)
    # The ground lies a unit above the fog's reference height, where it is e^-2 as dense.
    assert np.abs(thinning - clear).sum() < np.abs(even - clear).sum() / 3


def sample_labels(mesh, scene, renderer):
    """For every pixel and each of its 4 sample rays: the triangle hit (-1 for the sky) and
    whether the sun is hidden there, traced through the query kernels."""
    w, h = scene.width, scene.height
    forward, right, up = scene.camera.basis(w, h)
    offsets = sample_pattern(4)
    y, x, s = np.meshgrid(np.arange(h), np.arange(w), np.arange(4), indexing="ij")
    sx = 2 * (x + offsets[s, 0]) / w - 1
    sy = 1 - 2 * (y + offsets[s, 1]) / h
    d = forward + sx[..., None] * right + sy[..., None] * up
    d = (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)
    accel = renderer.prepare(mesh.triangles)
    eye = np.broadcast_to(scene.camera.position, d.shape)
    t, prim = accel.intersect(eye, d)
    hit = prim >= 0
    toward = scene.sun.toward()
    points = eye[hit] + t[hit, None] * d[hit] + 1e-3 * toward
    shadow = np.zeros(len(d), bool)
    shadow[hit] = accel.occluded(points, np.broadcast_to(toward, points.shape), np.inf)
    return (prim * 2 + shadow).reshape(h, w, 4)


def test_spp_changes_only_pixels_at_edges(renderer):
    # Without sky light, whose rays differ from sample to sample where the sky is half hidden,
    # and shaded flat, as smooth normals vary inside a triangle.
    mesh = make_still_life()
    camera = still_life_scene(mesh).camera
    sun = [SunLight((-0.6, -1.0, -0.35))]
    one = renderer.render(Scene(mesh, camera=camera, lights=sun, width=96, height=64, sky_samples=0,
                                shading="flat"))
    scene = Scene(mesh, camera=camera, lights=sun, width=96, height=64, spp=4, sky_samples=0,
                  shading="flat")
    four = renderer.render(scene)
    labels = sample_labels(mesh, scene, renderer)
    interior = (labels == labels[..., :1]).all(axis=2)
    changed = (np.abs(one.astype(int) - four.astype(int)) > 1).any(axis=2)
    assert changed.sum() > 50, "anti-aliasing smooths the silhouettes"
    assert not (changed & interior).any(), "inside one triangle in one light, nothing changes"
    assert interior.mean() > 0.7


def test_sample_pattern_is_stratified():
    np.testing.assert_array_equal(sample_pattern(1), [[0.5, 0.5]])
    for spp in (4, 16, 64):
        p = sample_pattern(spp)
        assert ((p > 0) & (p < 1)).all()
        for axis in (0, 1):
            assert len(np.unique(np.floor(p[:, axis] * spp))) == spp
        side = int(np.sqrt(spp))
        cells = np.floor(p * side).astype(int) @ (1, side)
        assert len(np.unique(cells)) == spp
    assert (sample_pattern(5) < 1).all()


def soft_shadow_scene(angular_diameter):
    # Without sky light: the wall hides some of the sky, too, which also darkens by degrees.
    wall = trimesh.creation.box(extents=(0.2, 3.0, 12.0))
    wall.apply_translation((0.0, 1.5, 0.0))
    camera = Camera((0.0, 12.0, 0.1), (0.0, 0.0, 0.0), fov_deg=40.0)
    sun = SunLight.from_angles(45.0, 270.0, angular_diameter=angular_diameter, samples=16)
    return Scene(make_mesh([(wall, BARK)], 20.0), camera=camera, lights=[sun], width=48, height=32,
                 sky_samples=0)


def test_a_sun_with_a_size_casts_soft_shadows(renderer):
    hard = renderer.render(soft_shadow_scene(0.0)).astype(int)
    soft = renderer.render(soft_shadow_scene(8.0)).astype(int)
    # Along a row across the shadow (cast to the east, +x, by the sun in the west) the hard
    # shadow steps from lit to dark; the soft one passes through levels in between.
    row = 30
    lit, dark = hard[row, -1].sum(), hard[row, 30].sum()
    assert lit > dark + 60
    between = lambda img: ((img[row].sum(axis=1) > dark + 10) & (img[row].sum(axis=1) < lit - 10)).sum()
    assert between(soft) > between(hard) + 2
    # Far from the wall both are fully lit alike: the disc's samples share the sun's power.
    assert np.abs(soft[row, -1] - hard[row, -1]).max() <= 1


SETTINGS = [{"work_group_size": 1}, {"work_group_size": 7}, {"work_group_size": 64},
            {"accel": "spheres", "work_group_size": 13}]


@pytest.mark.parametrize("settings", SETTINGS)
def test_byte_identical_with_every_feature_on(settings):
    mesh = make_still_life()
    lights = [SunLight.from_angles(35.0, 150.0, angular_diameter=3.0, samples=4),
              Light((3.0, 5.0, 4.0), intensity=0.3)]

    def scene():
        return Scene(mesh, camera=still_life_scene(mesh).camera, lights=lights, width=48,
                     height=32, sky="daylight", fog=Fog(0.05, falloff=0.3), spp=4)
    np.testing.assert_array_equal(Renderer(**settings).render(scene()), Renderer().render(scene()))


def test_sun_from_angles():
    np.testing.assert_allclose(SunLight.from_angles(90.0, 0.0).direction, (0.0, -1.0, 0.0), atol=1e-12)
    # 0 is north (-z), 90 east (+x); `direction` is the way the light travels, away from the sun.
    np.testing.assert_allclose(SunLight.from_angles(0.0, 0.0).direction, (0.0, 0.0, 1.0), atol=1e-12)
    np.testing.assert_allclose(SunLight.from_angles(0.0, 90.0).direction, (-1.0, 0.0, 0.0), atol=1e-12)
    sun = SunLight.from_angles(30.0, 200.0, intensity=2.0)
    assert sun.intensity == 2.0 and np.isclose(sun.toward()[1], 0.5)


@pytest.mark.parametrize("make, match", [
    (lambda m: Scene(m, background=(0, 0, 0), sky="gradient"), "not both"),
    (lambda m: Scene(m, lights=[Light((0, 5, 0))], sky="daylight"), "SunLight"),
    (lambda m: Scene(m, sky="night"), "sky must be one of"),
    (lambda m: Scene(m, spp=0), "spp"),
    (lambda m: Scene(m, spp=4097), "spp"),
    (lambda m: Scene(m, fog=0.1), "Fog"),
    (lambda m: Fog(-1.0), "fog density"),
    (lambda m: Fog(0.1, falloff=-1.0), "fog falloff"),
    (lambda m: DaylightSky(turbidity=1.0), "turbidity"),
    (lambda m: GradientSky(zenith=(2, 0, 0)), "zenith"),
    (lambda m: SunLight.from_angles(91.0, 0.0), "sun elevation"),
    (lambda m: SunLight.from_angles(10.0, 400.0), "sun azimuth"),
    (lambda m: SunLight((0, -1, 0), angular_diameter=40.0), "angular_diameter"),
    (lambda m: SunLight((0, -1, 0), samples=0), "samples"),
])
def test_bad_sky_settings_are_rejected(make, match):
    with pytest.raises(ValueError, match=match):
        make(make_mesh([]))


def test_a_point_inside_a_closed_box_gets_no_sky_light(renderer):
    # No lights: all the light there is is the sky's. Inside a closed box every sky ray is
    # blocked, so the walls are black; outside, the same box is lit by the sky.
    box = trimesh.creation.box(extents=(4.0, 4.0, 4.0))
    box.apply_translation((0.0, 2.0, 0.0))
    mesh = make_mesh([(box, BARK)], 20.0)
    inside = Camera((0.0, 1.0, 0.0), (1.0, 1.5, -1.0), fov_deg=60.0)
    outside = Camera((6.0, 5.0, 8.0), (0.0, 1.0, 0.0), fov_deg=40.0)
    for samples in (1, 16):
        image = renderer.render(Scene(mesh, camera=inside, lights=[], width=24, height=16,
                                      sky_samples=samples))
        assert (image == 0).all()
    lit = renderer.render(Scene(mesh, camera=outside, lights=[], width=24, height=16, sky_samples=4))
    assert lit[8, 12].sum() > 15
    # The constant ambient, by contrast, lights the inside as brightly as the outside.
    flat = renderer.render(Scene(mesh, camera=inside, lights=[], width=24, height=16, sky_samples=0))
    assert (flat.sum(axis=2) > 30).all()


def test_open_ground_gets_the_sky_irradiance_without_noise(renderer):
    # Where the sky is all open every sky ray reaches it: the light is the sky's smooth
    # irradiance, the same over flat ground wherever the rays went.
    camera = Camera((0.0, 3.0, 8.0), (0.0, 0.0, 0.0), fov_deg=50.0)
    image = renderer.render(Scene(make_mesh([], 50.0), camera=camera, lights=[], width=32,
                                  height=24, sky_samples=8))
    ground = image[12:].reshape(-1, 3)
    assert (np.ptp(ground, axis=0) == 0).all() and ground.sum(axis=1).min() > 10


def test_sky_irradiance_matches_the_sky_it_comes_from():
    # The spherical harmonics' irradiance against a brute-force cosine-weighted sum of the
    # sky's radiance, for both skies, on normals all round.
    from forestcl.trace.sky import SPHERE, sky_irradiance, sky_radiance
    normals = np.array([(0, 1, 0), (0, -1, 0), (1, 0, 0), (0.6, 0.8, 0), (0, 0.3, -0.95)], float)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    for sky in (GradientSky(), DaylightSky()):
        records = sky.packed(HIGH_SUN.toward())
        c = sky_irradiance(records)[:, :3]
        radiance = sky_radiance(records, SPHERE)
        for n in normals:
            cos = np.maximum(SPHERE @ n, 0.0)
            brute = (radiance * cos[:, None]).sum(axis=0) * 4 / len(SPHERE)
            x, y, z = n
            sh = np.array([1, y, z, x, x * y, y * z, 3 * z * z - 1, x * z, x * x - y * y]) @ c
            np.testing.assert_allclose(sh, brute, rtol=0.05, atol=0.01)


def leaf_scene(translucency, blocker=False, sky_samples=0):
    """A leaf card standing upright, seen from +z, with the sun behind it (light going +z)."""
    from forestcl import LEAF, Material
    from forestcl.geometry.mesh import Mesh
    leaf = np.array([[[-1, 0, 0], [1, 0, 0], [1, 2, 0]], [[-1, 0, 0], [1, 2, 0], [-1, 2, 0]]],
                    np.float32)
    parts = [leaf]
    if blocker:        # a wall between the leaf and the sun
        parts.append(np.array([[[-3, -1, -2], [3, -1, -2], [3, 4, -2]], [[-3, -1, -2], [3, 4, -2], [-3, 4, -2]]],
                              np.float32))
    triangles = np.concatenate(parts)
    green = Material(color=(0.3, 0.6, 0.2), ka=0.3, kd=0.7, ks=0.0, translucency=translucency)
    materials = (Material(), green)
    ids = np.array([LEAF] * 2 + [0] * (len(triangles) - 2), np.int32)
    objects = np.arange(len(triangles)) // 2
    spheres = np.array([[0, 1, 0, 3], [0, 1.5, -2, 5]], np.float32)[: objects.max() + 1]
    mesh = Mesh(triangles, ids, objects.astype(np.int32), spheres, materials)
    camera = Camera((0.0, 1.0, 5.0), (0.0, 1.0, 0.0), fov_deg=20.0)
    return Scene(mesh, camera=camera, lights=[SunLight((0.0, -0.3, 1.0))], background=(0, 0, 0),
                 ambient=(0, 0, 0), width=16, height=16, sky_samples=sky_samples)


def test_a_leaf_lit_from_behind_is_lit_on_the_viewers_side(renderer):
    through = renderer.render(leaf_scene(0.5))[8, 8].astype(int)
    opaque = renderer.render(leaf_scene(0.0))[8, 8].astype(int)
    shaded = renderer.render(leaf_scene(0.5, blocker=True))[8, 8].astype(int)
    assert (opaque == 0).all() and (shaded == 0).all(), "no light through an opaque or shaded leaf"
    assert through[1] > 60 and through[1] > through[0] and through[1] > through[2], \
        "the light through the leaf is tinted by its green"


def test_visibility_and_density_round_trip():
    for distance in (0.4, 1.0, 37.5, 600.0, 1e7):
        fog = Fog.from_visibility(distance, falloff=0.1, height=2.0)
        assert fog.visibility == pytest.approx(distance, rel=1e-12)
        assert np.exp(-fog.density * distance) == pytest.approx(0.02, rel=1e-12)
        assert (fog.falloff, fog.height) == (0.1, 2.0)
        assert Fog(fog.density).visibility == pytest.approx(distance, rel=1e-12)
    assert Fog(0.0).visibility == np.inf
    for bad in (0.0, 0.3, -5.0, float("nan")):
        with pytest.raises(ValueError, match="visibility"):
            Fog.from_visibility(bad)


def test_at_the_visibility_distance_two_percent_of_the_contrast_is_left(renderer):
    # A black wall facing the camera at the visibility distance, in front of a white sky: the
    # fog leaves 2% of the black, so the wall is 98% of the sky's white.
    distance = 50.0
    wall = np.array([[[-50, -50, 0], [50, -50, 0], [50, 50, 0]], [[-50, -50, 0], [50, 50, 0], [-50, 50, 0]]],
                    np.float32)
    from forestcl import Material
    from forestcl.geometry.mesh import Mesh
    black = Material(color=(0, 0, 0), ka=0.0, kd=0.0, ks=0.0)
    mesh = Mesh(wall, np.zeros(2, np.int32), np.zeros(2, np.int32), np.array([[0, 0, 0, 80]], np.float32),
                (black,))
    camera = Camera((0.0, 0.0, distance), (0.0, 0.0, 0.0), fov_deg=1.0)
    image = renderer.render(Scene(mesh, camera=camera, lights=[], background=(1, 1, 1), width=4,
                                  height=4, fog=Fog.from_visibility(distance), sky_samples=0))
    expected = np.searchsorted(SRGB_LEVELS, np.float32(0.98), side="right") - 1
    assert (np.abs(image.astype(int) - expected) <= 1).all()


def test_the_grounds_colour_noise_follows_its_seed(renderer):
    # Plain ground seen from above: the same seed gives the same patches, another seed others.
    from forestcl import Forest
    camera = Camera((0.0, 60.0, 0.1), (0.0, 0.0, 0.0), fov_deg=60.0)

    def ground(seed):
        forest = Forest.generate(1, seed=seed, iterations=0)
        return renderer.render(Scene(forest, camera=camera, lights=[SunLight((0.0, -1.0, 0.0))],
                                     width=32, height=32, sky_samples=0)).astype(int)
    a, b, c = ground(1), ground(1), ground(2)
    assert np.ptp(a.sum(axis=2)) > 10, "the grass varies"
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 5


@pytest.mark.parametrize("field, value", [("translucency", 1.5), ("variation", -0.1),
                                          ("noise_scale", -1.0), ("noise_seed", -1),
                                          ("noise_seed", 2**32)])
def test_bad_material_looks_are_rejected(field, value):
    from forestcl import Material
    with pytest.raises(ValueError, match=field):
        Material(**{field: value})
