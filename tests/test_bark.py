"""The bark: tube texture coordinates (around, along) and the procedural bark of each preset."""

import numpy as np
import pyopencl as cl
import pytest

from forestcl import PRESETS, Camera, Forest, Renderer, Scene, SunLight
from forestcl.geometry import mesh as meshing
from forestcl.geometry.mesh import Mesh
from forestcl.geometry.tube import Rings
from forestcl.params import BARK, BARK_PATTERNS

BOUNDS = ((-5.0, -5.0), (5.0, 5.0))


@pytest.fixture(scope="module")
def tube_uvs():
    """A lone tree's rings, bands (lo, hi) and their corners' points and uvs, band by band:
    (bands, 2 * segments, 3, 3) and (bands, 2 * segments, 3, 2)."""
    forest = Forest.generate(1, bounds=BOUNDS, seed=3, iterations=150)
    stand = forest.stands[0]
    rings, lo, hi, _ = stand.bark_tubes(*stand.spans())
    segments = forest.params.ring_segments
    used = np.zeros(len(rings.axis), bool)
    used[lo] = used[hi] = True
    n = 2 * segments * len(lo)
    points = np.empty((n, 3, 3), np.float32)
    uvs = np.empty((n, 3, 2), np.float32)
    rings.bands(lo, hi, rings.vertices(used, segments), points, np.empty((n, 3), np.uint32), uvs)
    return (stand, rings, lo, hi, points.reshape(len(lo), 2 * segments, 3, 3),
            uvs.reshape(len(lo), 2 * segments, 3, 2))


def test_around_is_the_corner_angle_in_turns(tube_uvs):
    _, rings, lo, hi, points, uvs = tube_uvs
    # The corners of each band's triangles on lo are (0, 0), (0, 1), (1, 1); on hi the others.
    on_hi = np.array([False, False, True, True, False, True]).reshape(2, 3)
    ring = np.where(on_hi[None], hi[:, None, None], lo[:, None, None])     # (bands, 2, 3)
    ring = np.broadcast_to(ring[:, None], (len(lo), points.shape[1] // 2, 2, 3)).reshape(uvs.shape[:3])
    offset = points - rings.centre[ring]
    v = np.cross(rings.axis[ring], rings.u[ring])
    turns = np.arctan2((offset * v).sum(-1), (offset * rings.u[ring]).sum(-1)) / (2 * np.pi)
    around = uvs[..., 0]
    wrapped = (around - turns) % 1.0
    # Within float32's rounding of a twig's corners; a half segment is 1 / 24 of a turn.
    assert np.allclose(np.minimum(wrapped, 1.0 - wrapped), 0.0, atol=1e-3)
    # Around covers the whole turn, and the corners that close a ring are at 1, not 0: no
    # triangle's corners span more than a segment and a half's turn.
    segments = points.shape[1] // 2
    assert around.min() == 0.0 and around.max() > 1.0
    span = around.max(-1) - around.min(-1)
    assert span.max() <= 1.0 / segments + 1e-6


def test_along_grows_with_distance_through_a_chain(tube_uvs):
    stand, rings, lo, hi, _, uvs = tube_uvs
    along = uvs[..., 1]
    lo_along, hi_along = along[:, 0, 0], along[:, 0, 2]
    gap = np.linalg.norm(rings.centre[hi] - rings.centre[lo], axis=1)
    assert np.allclose(hi_along - lo_along, gap, rtol=1e-5, atol=1e-5)
    assert (gap > 0).all()
    # A band that starts where another ends carries its along on: the chain is continuous.
    band_of_hi = {int(r): k for k, r in enumerate(hi)}
    chained = [(band_of_hi[int(r)], k) for k, r in enumerate(lo) if int(r) in band_of_hi]
    assert len(chained) > len(lo) // 2
    before, after = np.array(chained).T
    assert np.array_equal(hi_along[before], lo_along[after])
    # A tube's first band starts at 0: the trunk's deep foot and every side branch's tube.
    firsts = np.array([int(r) not in band_of_hi for r in lo])
    assert (lo_along[firsts] == 0.0).all()
    # The side branches' tubes and the trunk's: one per branch that no thicker child continues.
    assert firsts.sum() == len(stand.bark_chains(stand.spans()[1]).sides) + 1



# A straight trunk of TRUNK_RADIUS, 4 units tall from the ground, meshed as the stands mesh
# theirs (Rings.bands with uvs), in one material: the looks below do not hang on how a preset
# grows.
TRUNK_RADIUS = 0.2
# Light from the camera's side.
FRONT_SUN = SunLight((-0.3, -0.45, -1.0))


def trunk(pattern: str, preset: str | None = None) -> Mesh:
    heights = np.arange(0.0, 4.01, 0.25)
    n = len(heights)
    centre = np.column_stack([np.zeros(n), heights, np.zeros(n)])
    axis = np.tile([0.0, 1.0, 0.0], (n, 1))
    prev = np.arange(n) - 1
    rings = Rings.chained(centre, axis, np.full(n, TRUNK_RADIUS), prev,
                          [np.array([k]) for k in range(n)])
    segments = 16
    count = 2 * segments * (n - 1)
    triangles = np.empty((count, 3, 3), np.float32)
    normals = np.empty((count, 3), np.uint32)
    uvs = np.empty((count, 3, 2), np.float32)
    rings.bands(np.arange(n - 1), np.arange(1, n), rings.vertices(np.ones(n, bool), segments),
                triangles, normals, uvs)
    params = PRESETS[preset or pattern].params.replace(bark_pattern=pattern)
    return meshing.assemble([meshing.Part.of(triangles, BARK, np.zeros(count), normals, uvs)],
                            [params.bark])


def look(renderer, mesh, height=2.0, away=1.0, size=(64, 48), fov=10.0, **settings):
    """The trunk from `away` units in front of its bark, `height` up."""
    camera = Camera((0.0, height, TRUNK_RADIUS + away), (0.0, height, TRUNK_RADIUS), fov_deg=fov)
    return renderer.render(Scene(mesh, camera=camera, lights=[FRONT_SUN], width=size[0],
                                 height=size[1], sky_samples=0, **settings))


def luminance(image) -> np.ndarray:
    return image.astype(np.float64) @ np.array([0.2126, 0.7152, 0.0722])


def texture(image) -> float:
    """The mean step in luminance to the next pixel across and down."""
    y = luminance(image)
    return 0.5 * (np.abs(np.diff(y, axis=0)).mean() + np.abs(np.diff(y, axis=1)).mean())


@pytest.fixture(scope="module")
def renderer():
    return Renderer()


# Each pattern, the share of a close-up's pixels it changes by more than 4 levels and how many
# times the flat bark's pixel-to-pixel steps its relief and tint make, at least: the japanese
# bark is smooth, its stripes faint.
@pytest.mark.parametrize("preset, changed, rougher", [
    ("birch", 0.2, 3.0), ("oak", 0.2, 3.0), ("ordinary", 0.2, 3.0), ("spruce", 0.2, 3.0),
    ("northern", 0.2, 3.0), ("japanese", 0.05, 1.5)])
def test_the_bark_changes_a_close_up(renderer, preset, changed, rougher):
    patterned = look(renderer, trunk(preset))
    flat = look(renderer, trunk("flat", preset))
    diff = np.abs(patterned.astype(int) - flat.astype(int)).max(axis=2)
    assert (diff > 4).mean() > changed
    # Steps from pixel to pixel, where the flat bark shades smoothly round the trunk.
    assert texture(patterned) > rougher * texture(flat)


def test_a_birch_is_pale_and_an_oak_dark(renderer):
    birch, oak = (luminance(look(renderer, trunk(p))).mean() for p in ("birch", "oak"))
    assert birch > 150 and oak < 80 and birch > 2.5 * oak


def test_a_birch_is_black_at_its_foot(renderer):
    mesh = trunk("birch")
    foot, up = (luminance(look(renderer, mesh, height=h)) for h in (0.6, 3.5))
    # Black fissures cover much of the lowest metre, none higher up.
    dark = 0.4 * np.median(up)
    assert (foot < dark).mean() > 0.3 and (up < dark).mean() < 0.02


def test_far_off_the_bark_is_its_material_colour(renderer):
    # 40 units off, a pixel is wider than the birch's cells: the pattern has faded out whole.
    for preset in ("birch", "oak"):
        far = [look(renderer, trunk(p, preset), away=40.0) for p in (preset, "flat")]
        assert np.array_equal(*far)


BARK_KERNEL = """
__kernel void bark(const int pattern, __global const float2 *uv, __global const float4 *around,
                   __global const float4 *geometric, __global const float4 *view,
                   __global float4 *tint, __global float4 *normal)
{
    const int i = get_global_id(0);
    float3 n = geometric[i].xyz;
    tint[i] = (float4)(bark_shading(pattern, uv[i], around[i].xyz, (float3)(0.0f, 1.0f, 0.0f),
                                    1.0f, 1e-4f, geometric[i].xyz, view[i].xyz, &n), 0.0f);
    normal[i] = (float4)(n, 0.0f);
}
"""


def run_bark(renderer, pattern: str, n: int = 1 << 14, seed: int = 2, along=(0.0, 4.0)):
    """bark_shading at n points of a trunk 2 units round, `along` its length, its normal
    pointing out, seen from random directions on the outer side; full detail. Returns (tints,
    normals, geometric normals, views)."""
    from forestcl.trace import device as devices
    program, _ = devices.build_program(renderer.context,
                                       devices.program_source(["bark.cl"]) + BARK_KERNEL)
    rng = np.random.default_rng(seed)
    turns = rng.random(n)
    uv = np.column_stack([turns, along[0] + (along[1] - along[0]) * rng.random(n)]).astype(np.float32)
    out = np.column_stack([np.cos(2 * np.pi * turns), np.zeros(n), np.sin(2 * np.pi * turns)])
    around = 2.0 * np.column_stack([-out[:, 2], np.zeros(n), out[:, 0]])
    view = rng.normal(size=(n, 3))
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    view *= np.sign((view * out).sum(axis=1))[:, None]
    arrays = [np.ascontiguousarray(np.column_stack([a, np.zeros(n)]), np.float32)
              for a in (around, out, view)]
    mf = cl.mem_flags
    buffers = [cl.Buffer(renderer.context, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=a)
               for a in (uv, *arrays)]
    results = [np.empty((n, 4), np.float32) for _ in range(2)]
    outs = [cl.Buffer(renderer.context, mf.WRITE_ONLY, r.nbytes) for r in results]
    program.bark(renderer.queue, (n,), None, np.int32(BARK_PATTERNS.index(pattern)), *buffers,
                 *outs)
    for r, b in zip(results, outs):
        cl.enqueue_copy(renderer.queue, r, b)
    return results[0][:, :3], results[1][:, :3], out, view


@pytest.mark.parametrize("pattern", BARK_PATTERNS[1:])
def test_the_relief_never_turns_a_normal_past_the_surface_or_from_the_viewer(renderer, pattern):
    tint, normal, geometric, view = run_bark(renderer, pattern)
    assert np.allclose(np.linalg.norm(normal, axis=1), 1.0, atol=1e-4)
    assert ((normal * geometric).sum(axis=1) >= 0.009).all()
    assert ((normal * view).sum(axis=1) >= 0.009).all()
    # The relief tilts the normal somewhere, and the tint stays a colour's factor.
    assert ((normal * geometric).sum(axis=1) < 0.9999).mean() > 0.05
    assert (tint >= 0.0).all() and (tint < 2.0).all()


@pytest.mark.parametrize("pattern", BARK_PATTERNS[1:])
def test_bark_averages_to_its_materials_colour(renderer, pattern):
    # Near, the pattern's tint averages to 1 (above a birch's foot): far, where it has faded
    # out, a tree keeps the colour it has near.
    tint = run_bark(renderer, pattern, n=1 << 16, seed=5, along=(3.0, 30.0))[0]
    assert np.allclose(tint.mean(axis=0), 1.0, atol=0.01)


def test_the_bark_is_the_same_bytes_for_every_work_group_size_and_core_count(renderer):
    mesh = trunk("northern")
    reference = look(renderer, mesh, spp=2)
    for settings in (dict(work_group_size=1), dict(work_group_size=64), dict(compute_units=1)):
        assert np.array_equal(reference, look(Renderer(**settings), mesh, spp=2)), settings


def test_a_bad_bark_pattern_is_named_with_the_patterns_allowed():
    from forestcl.app.flags import SettingError
    from forestcl.app.recipe import Recipe
    from forestcl.params import Material, TreeParams
    allowed = ", ".join(BARK_PATTERNS)
    for make in (lambda: TreeParams(bark_pattern="pine"), lambda: Material(bark_pattern="pine"),
                 lambda: PRESETS["oak"].params.replace(bark_pattern=3)):
        with pytest.raises(ValueError, match=f"bark_pattern must be one of {allowed}; got"):
            make()
    with pytest.raises(SettingError, match="bark-pattern.*birch"):
        Recipe.from_dict({"bark_pattern": "pine"})
    # Every preset's pattern reaches its bark's material, and the setting overrides it.
    assert PRESETS["birch"].params.bark.bark_pattern == "birch"
    mix = Recipe.from_dict({"preset": "oak:1,birch:1", "bark_pattern": "flat"}).species()
    assert {s.params.bark_pattern for s in mix.species} == {"flat"}


def test_an_exported_gltf_carries_the_barks_uvs(tmp_path):
    import json
    import struct

    import trimesh
    forest = Forest.generate(1, bounds=((-5.0, -5.0), (5.0, 5.0)), seed=3, iterations=60)
    mesh = forest.to_mesh()
    bark = mesh.uvs[mesh.material_ids == BARK].reshape(-1, 2)
    path = tmp_path / "tree.glb"
    forest.export(path)
    # The bark's primitives name TEXCOORD_0, as an importer (Blender's) reads them.
    data = path.read_bytes()
    length, = struct.unpack_from("<I", data, 12)
    gltf = json.loads(data[20:20 + length])
    names = [m.get("name") for m in gltf["materials"]]
    primitives = [p for m in gltf["meshes"] for p in m["primitives"]
                  if names[p["material"]] == "bark"]
    assert primitives and all("TEXCOORD_0" in p["attributes"] for p in primitives)
    # And they are the tubes' (around, along): a whole turn round, the length up the tubes.
    loaded = trimesh.load(path, process=False)
    written = np.concatenate([g.visual.uv for g in loaded.geometry.values()
                              if g.visual.material.name == "bark"])
    assert written[:, 0].min() == 0.0 and written[:, 0].max() > 1.0
    assert np.isclose(written[:, 1].max(), bark[:, 1].max(), rtol=1e-6)
    from scipy.spatial import cKDTree
    for a, b in ((written, bark), (bark, written)):
        assert cKDTree(b).query(a)[0].max() < 1e-5
