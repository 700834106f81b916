"""Rendering on the real OpenCL kernels: determinism, shadows, a golden image, PNG output.

The golden image is tests/golden/still_life.png. After a deliberate change to the look,
regenerate it with  FORESTCL_REGEN_GOLDEN=1 pytest tests/test_render.py  and check it by eye.
"""

import os
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import numpy as np
import pytest
import trimesh
from PIL import Image

from forestcl import BARK, Camera, Light, Renderer, Scene, SunLight, save_animation, save_png
from forestcl.trace.selftest import make_mesh, still_life_scene
from forestcl.trace.selftest import still_life as make_still_life
from forestcl.trace.layout import PACKET_WIDTHS

GOLDEN = Path(__file__).parent / "golden" / "still_life.png"


@pytest.fixture(scope="module")
def still_life():
    return make_still_life()


@pytest.fixture(scope="module")
def reference(still_life):
    return Renderer().render(still_life_scene(still_life))


@pytest.mark.parametrize("background", [(0.62, 0.76, 0.92), (0.0, 0.01, 1.0), (0.5, 0.2, 0.0)])
def test_image_shape_and_background(still_life, reference, background):
    # A background colour is a sky of one colour: through linear light and back to sRGB,
    # the top row (which looks over the ground into the sky) gets exactly its 8-bit value.
    assert reference.dtype == np.uint8 and reference.shape == (64, 96, 3)
    image = Renderer().render(still_life_scene(still_life, background=background))
    sky = np.round(np.multiply(background, 255)).astype(np.uint8)
    assert (image[0] == sky).all()
    assert (image != sky).any(axis=2).mean() > 0.5


@pytest.mark.filterwarnings("ignore:PoCL 3 runs sub-devices")
@pytest.mark.parametrize("settings", [
    {"work_group_size": 1}, {"work_group_size": 7}, {"work_group_size": 64},
    {"compute_units": 1}, {"compute_units": 1, "work_group_size": 32}, {"accel": "spheres"},
    {"accel": "spheres", "work_group_size": 13, "compute_units": 1},
])
def test_byte_identical_for_every_setting(still_life, reference, settings):
    np.testing.assert_array_equal(Renderer(**settings).render(still_life_scene(still_life)), reference)


@pytest.mark.parametrize("threads", [1, 2])
def test_byte_identical_for_every_thread_count(reference, tmp_path, threads):
    # PoCL 3 spreads even a sub-device's work over all its threads; a process whose pool
    # is capped is the real test of scheduling independence (PoCL's pool, or Intel's TBB
    # workers where Intel's runtime is the default device).
    out = tmp_path / "image.npy"
    script = (f"import sys, numpy as np; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
              f"import test_render as t; from forestcl import Renderer; "
              f"np.save({str(out)!r}, Renderer().render(t.still_life_scene(t.make_still_life())))")
    env = {**os.environ, "POCL_MAX_PTHREAD_COUNT": str(threads),
           "CL_CONFIG_CPU_TBB_NUM_WORKERS": str(threads)}
    subprocess.run([sys.executable, "-c", script], env=env, check=True)
    np.testing.assert_array_equal(np.load(out), reference)


def test_byte_identical_forest_in_both_modes():
    from forestcl.model.forest import Forest
    scene = Scene(Forest.generate(3, seed=4), width=80, height=48)
    np.testing.assert_array_equal(Renderer(accel="bvh").render(scene),
                                  Renderer(accel="spheres", work_group_size=16).render(scene))


def test_lit_ground_is_brighter_than_shadowed_ground():
    # The camera looks straight down at bare ground; a wall far outside its view stands
    # between the ground and the sun, so the only change it can make is the shadow.
    wall = trimesh.creation.box(extents=(0.2, 12.0, 12.0))
    wall.apply_translation((10.0, 10.0, 0.0))
    camera = Camera(position=(0.0, 5.0, 0.0), look_at=(0.0, 0.0, 0.0), up=(0.0, 0.0, -1.0), fov_deg=20.0)
    sun = [SunLight(direction=(-1.0, -1.0, 0.0))]
    renderer = Renderer()
    lit = renderer.render(Scene(make_mesh([], 20.0), camera=camera, lights=sun, width=32, height=32))
    shadowed = renderer.render(Scene(make_mesh([(wall, BARK)], 20.0), camera=camera, lights=sun,
                                     width=32, height=32))
    assert (lit.astype(int).sum(axis=2) > shadowed.astype(int).sum(axis=2) + 30).all()


def test_no_shadow_acne_on_a_lit_plane():
    camera = Camera(position=(0.0, 3.0, 8.0), look_at=(0.0, 0.0, 0.0), fov_deg=50.0)
    scene = Scene(make_mesh([], 50.0), camera=camera, lights=[SunLight((0.3, -1.0, 0.2))],
                  width=64, height=48)
    image = Renderer().render(scene)
    ground = image[24:]    # the lower half sees only ground, all of it lit alike
    assert (np.ptp(ground.reshape(-1, 3), axis=0) <= 1).all()


def test_no_light_leaks_out_of_a_closed_mesh():
    # A point light inside a closed sphere lights none of the ground outside it: the ground
    # looks the same as with no light at all.
    shell = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    shell.apply_translation((0.0, 1.5, 0.0))
    mesh = make_mesh([(shell, BARK)], 20.0)
    camera = Camera(position=(0.0, 6.0, 9.0), look_at=(0.0, 0.0, 0.0), fov_deg=50.0)
    renderer = Renderer()
    inside = renderer.render(Scene(mesh, camera=camera, lights=[Light((0.0, 1.5, 0.0))],
                                   width=64, height=48))
    dark = renderer.render(Scene(mesh, camera=camera, lights=[], width=64, height=48))
    np.testing.assert_array_equal(inside, dark)


def test_progress_and_stats(still_life):
    bands = []
    image, stats = Renderer().render(still_life_scene(still_life, 96, 2000), progress=bands.append,
                                     stats=True)
    assert sum(bands) == 2000 and len(bands) > 1
    assert stats["rays"] > 96 * 2000 and stats["render"] > 0
    assert image.shape == (2000, 96, 3)


def test_oversized_scene_names_the_sizes(still_life):
    renderer = Renderer()
    renderer.max_alloc_bytes = 1000
    with pytest.raises(MemoryError, match="bytes"):
        renderer.render(still_life_scene(still_life))


def test_golden_image(reference, tmp_path):
    if os.environ.get("FORESTCL_REGEN_GOLDEN"):
        GOLDEN.parent.mkdir(exist_ok=True)
        save_png(reference, GOLDEN)
    golden = np.asarray(Image.open(GOLDEN).convert("RGB"))
    diff = np.abs(golden.astype(int) - reference.astype(int))
    off = (diff > 3).any(axis=2)
    if off.mean() > 0.005:
        path = save_png(np.minimum(diff * 16, 255).astype(np.uint8), tmp_path / "golden_diff.png")
        save_png(reference, tmp_path / "golden_actual.png")
        pytest.fail(f"{off.sum()} pixels differ from {GOLDEN.name} by more than 3 levels; "
                    f"diff image: {path}")


def test_default_camera_and_lights_frame_the_mesh(still_life):
    scene = Scene(still_life, width=64, height=36, background=(0.62, 0.76, 0.92))
    image = Renderer().render(scene)
    sky = np.round(np.multiply((0.62, 0.76, 0.92), 255)).astype(np.uint8)
    covered = (image != sky).any(axis=2)
    assert covered.mean() > 0.3
    rows, cols = np.flatnonzero(covered.any(axis=1)), np.flatnonzero(covered.any(axis=0))
    span = max((rows[-1] - rows[0] + 1) / 36, (cols[-1] - cols[0] + 1) / 64)
    assert span > 0.85, "the mesh fills the frame one way or the other"
    assert len(scene.lights) >= 1 and any(isinstance(light, SunLight) for light in scene.lights)


def test_framing_keeps_what_it_is_given(still_life):
    fit = Camera.framing(still_life)
    assert Camera.framing(still_life, look_at=(1.0, 2.0, 3.0)).look_at == (1.0, 2.0, 3.0)
    assert Camera.framing(still_life, position=(9.0, 9.0, 9.0)).position == (9.0, 9.0, 9.0)
    assert Camera.framing(still_life, (1, 2, 3), (0, 0, 0), fov_deg=30.0) == \
        Camera((1, 2, 3), (0, 0, 0), fov_deg=30.0)
    wide = Camera.framing(still_life, fov_deg=80.0)
    distance = np.linalg.norm(np.subtract(fit.position, fit.look_at))
    assert np.linalg.norm(np.subtract(wide.position, wide.look_at)) < distance


def test_save_png_and_animation(tmp_path, reference):
    path = save_png(reference, tmp_path / "image.png")
    np.testing.assert_array_equal(np.asarray(Image.open(path)), reference)
    gif = save_animation([reference, reference[::-1].copy()], tmp_path / "anim.gif")
    assert Image.open(gif).n_frames == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["anim.gif", "image.png"]


def test_camera_packets_render_the_same_bytes(monkeypatch):
    """The camera rays of a scene traced as one tree go eight or sixteen pixels at a time
    through one walk (kernels/packet.cl); the picture is the one each pixel's own walk makes,
    byte for byte: leaves cut out of their cards, several samples in several passes, a size
    that is no multiple of the tiles, a window of it, its camera hits (the AOVs), each packet
    width, and in launches of one band of tiles each where the packets' hits may take no
    more."""
    import forestcl.trace.render as render_module
    from forestcl import Forest
    scene = Scene(Forest.generate(3, bounds=((-8, -8), (8, 8)), seed=4, iterations=40),
                  width=61, height=37, spp=3, bounces=1)
    single, packets = Renderer(packets=False, pass_samples=2), Renderer(pass_samples=2)
    image, layers = packets.render(scene, aovs=("depth", "instance"))
    assert packets._scene_buffers.accel.packets_apply     # this scene goes in packets
    expected, expected_layers = single.render(scene, aovs=("depth", "instance"))
    np.testing.assert_array_equal(image, expected)
    for name in expected_layers:
        np.testing.assert_array_equal(layers[name], expected_layers[name])
    np.testing.assert_array_equal(packets.render(scene, window=(5, 3, 50, 30)), expected[3:30, 5:50])
    for width in set(PACKET_WIDTHS) - {packets.packet_width}:
        np.testing.assert_array_equal(Renderer(pass_samples=2, packet_width=width).render(scene),
                                      expected)
    with pytest.raises(ValueError, match="packet_width must be one of 8, 16"):
        Renderer(packet_width=4)
    # One band of 8 x 8 tiles across the 61 pixels, two samples a pass: 16 bytes each.
    monkeypatch.setattr(render_module, "PACKET_HITS_BYTES", 16 * 8 * 64 * 2)
    np.testing.assert_array_equal(packets.render(scene), expected)


def test_png_rows_are_deflated_in_parts_that_join_into_one_stream(tmp_path):
    from forestcl.image import DEFLATE_PART, png_bytes
    rng = np.random.default_rng(3)
    image = rng.integers(0, 256, (700, 900, 3), dtype=np.uint8)
    image[::2] //= 9                                  # something to compress
    assert 700 * (1 + 3 * 900) > DEFLATE_PART         # more than one part
    text = {"forestcl-frame": "0123abcd", "note": "a fir, not an Ωmega"}
    path = save_png(image, tmp_path / "a.png", text=text)
    with Image.open(path) as png:
        np.testing.assert_array_equal(np.asarray(png), image)
        assert png.text == text
    data = Path(path).read_bytes()
    assert data.count(b"tEXt") == 1 and data.count(b"iTXt") == 1     # Latin-1, then UTF-8
    assert png_bytes(image, text) == data             # the same bytes again
    # 16 bits: the same stream of big-endian rows, none filtered.
    deep = image.astype(np.uint16) * 257 + 1
    data = png_bytes(deep)
    assert struct.unpack(">IIB", data[16:25]) == (900, 700, 16)
    size = struct.unpack(">I", data[33:37])[0]
    assert data[37:41] == b"IDAT"
    rows = np.frombuffer(zlib.decompress(data[41:41 + size]), np.uint8).reshape(700, -1)
    assert (rows[:, 0] == 0).all()
    np.testing.assert_array_equal(rows[:, 1:].copy().view(">u2").reshape(700, 900, 3), deep)


@pytest.mark.parametrize("image, name, match", [
    (np.zeros((4, 4), np.uint8), "a.png", "shape"),
    (np.zeros((4, 4, 3), np.float32), "a.png", "uint8"),
    (np.zeros((4, 4, 3), np.uint8), "a.jpg", ".png"),
    (np.zeros((4, 4, 3), np.uint8), "missing/a.png", "does not exist"),
])
def test_save_png_rejects_bad_input(tmp_path, image, name, match):
    with pytest.raises(ValueError, match=match):
        save_png(image, tmp_path / name)


@pytest.mark.parametrize("make, match", [
    (lambda: Camera((0, 0, 0), (0, 0, 0)), "look_at"),
    (lambda: Camera((0, 0, 0), (1, 0, 0), up=(2, 0, 0)), "parallel"),
    (lambda: Camera((0, 0, 0), (1, 0, 0), fov_deg=180), "fov_deg"),
    (lambda: Light((0, 0, 0), intensity=-1), "intensity"),
    (lambda: SunLight((0, 0, 0)), "zero"),
    (lambda: Renderer(accel="octree"), "accel"),
    (lambda: Renderer(work_group_size=0), "work_group_size"),
    (lambda: Renderer(compute_units=10**6), "compute_units"),
    (lambda: Scene("forest"), "Mesh"),
])
def test_bad_settings_are_rejected(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_looking_straight_down_puts_minus_z_up():
    assert Camera((0, 10, 0), (0, 0, 0)).up == (0.0, 0.0, -1.0)
    assert Camera((0, 10, 0), (1, 0, 0)).up == (0.0, 1.0, 0.0)


def test_windows_put_together_are_the_whole_image(still_life):
    scene = still_life_scene(still_life, 97, 61, spp=2)
    renderer = Renderer()
    whole = renderer.render(scene)
    xs, ys = [0, 30, 64, 97], [0, 25, 61]
    tiled = np.zeros_like(whole)
    for x0, x1 in zip(xs[:-1], xs[1:]):
        for y0, y1 in zip(ys[:-1], ys[1:]):
            part = renderer.render(scene, window=(x0, y0, x1, y1))
            assert part.shape == (y1 - y0, x1 - x0, 3)
            tiled[y0:y1, x0:x1] = part
    np.testing.assert_array_equal(tiled, whole)
    np.testing.assert_array_equal(renderer.render(scene, window=(96, 60, 97, 61)), whole[60:, 96:])
    for bad in [(0, 0, 0, 10), (10, 0, 5, 10), (0, 0, 98, 61), (-1, 0, 5, 5), (1, 2, 3), "all"]:
        with pytest.raises(ValueError, match="window must be"):
            renderer.render(scene, window=bad)


def test_the_default_view_shows_the_horizon_and_land_to_it():
    # A plain forest from the default camera: sky along the top, land everywhere below the
    # horizon (no edge of a tile, no sky under the land), the trees in between.
    from forestcl.model.forest import Forest
    forest = Forest.generate(4, seed=2, iterations=60)
    sky = (0.62, 0.76, 0.92)
    image = Renderer().render(Scene(forest, width=96, height=54, background=sky, sky_samples=0))
    is_sky = (image == np.round(np.multiply(sky, 255)).astype(np.uint8)).all(axis=2)
    assert is_sky[0].all(), "sky above"
    assert not is_sky[-20:].any(), "land below the horizon, to the edges of the picture"
    horizon = np.flatnonzero(~is_sky.all(axis=1))[0]
    assert 0.1 * 54 < horizon < 0.4 * 54


def test_the_ground_view_stands_at_head_height_inside_the_forest():
    from forestcl.model.forest import Forest
    from forestcl.model.terrain import Terrain
    from forestcl.trace.scene import GROUND_EYE_HEIGHT
    hills = Terrain("hills", bounds=((-30, -30), (30, 30)), seed=1, resolution=32)
    forest = Forest.generate(12, terrain=hills, seed=3, iterations=60)
    camera = Camera.framing(forest, view="ground")
    x, y, z = camera.position
    assert -30 < x < 30 and -30 < z < 30
    assert y - hills.height(np.array([x]), np.array([z]))[0] == pytest.approx(GROUND_EYE_HEIGHT, abs=1e-6)
    assert abs(camera.look_at[1] - y) < 0.5, "looking across, not down"
    trunks = forest.positions[:, [0, 2]]
    assert np.hypot(*(trunks - (x, z)).T).min() > 1.0, "not inside a trunk"
    with pytest.raises(ValueError, match="view must be one of aerial, ground"):
        Camera.framing(forest, view="top")


def test_trees_of_one_prototype_differ_in_colour():
    # Two instances of one tree, side by side: their leaves take different tints.
    from forestcl.model.forest import Forest
    forest = Forest.generate(2, bounds=((-8, -8), (8, 8)), seed=1, prototypes=1)
    mesh = forest.to_mesh()
    assert (mesh.prototype_ids[:2] == 0).all()
    camera = Camera((0.0, 40.0, 0.1), (0.0, 0.0, 0.0), fov_deg=40.0)
    scene = Scene(mesh, camera=camera, lights=[SunLight((0.0, -1.0, 0.0))], width=64, height=64,
                  sky_samples=0)
    renderer = Renderer()
    prepared = renderer.prepare(mesh)
    forward, right, up = camera.basis(64, 64)
    j, i = np.mgrid[0:64, 0:64]
    d = forward + ((2 * (i + 0.5) / 64 - 1)[..., None] * right + (1 - 2 * (j + 0.5) / 64)[..., None] * up)
    d = (d / np.linalg.norm(d, axis=-1, keepdims=True)).reshape(-1, 3)
    _, instance, local = prepared.intersect_instances(np.broadcast_to(camera.position, d.shape), d)
    image = renderer.render(scene).reshape(-1, 3).astype(int)
    leaf = np.isin(local, np.flatnonzero(mesh.prototypes[0].material_ids == 1))
    means = [image[leaf & (instance == k)].mean(axis=0) for k in (0, 1)]
    assert (leaf & (instance == 0)).sum() > 20 and (leaf & (instance == 1)).sum() > 20
    assert np.abs(means[0] - means[1]).max() > 2


def test_a_cpu_device_reads_the_scene_arrays_in_place():
    # A scene's large arrays, its triangle blocks, nodes, material ids and vertex normals, are
    # allocated aligned and become the buffers themselves on PoCL's CPU device, so each is in
    # memory once; the picture is the same.
    from forestcl.model.forest import Forest
    from forestcl.trace.device import ZERO_COPY_ALIGNMENT
    from forestcl.trace.render import Accel
    forest = Forest.generate(3, seed=5, iterations=60)
    renderer = Renderer()
    mesh = forest.to_mesh()
    accel = Accel(renderer, mesh, shading=True)
    assert all(a.ctypes.data % ZERO_COPY_ALIGNMENT == 0 for a in accel.host_arrays)
    blocks = [a for a in accel.host_arrays if a.ndim == 3 and a.shape[1] == 10]
    assert len(blocks) == 1 and blocks[0].size * 4 >= 10 * 16 * len(mesh.triangles) // 8
    in_place = {a.ctypes.data for a in accel.host_arrays}
    assert mesh.normals.ctypes.data in in_place and mesh.material_ids.ctypes.data in in_place
    scene = Scene(forest, width=64, height=40)
    np.testing.assert_array_equal(renderer.render(scene), Renderer(accel="spheres").render(scene))
