"""Ray queries on the real OpenCL kernels (PoCL's CPU device by default)."""

import numpy as np
import pyopencl as cl
import pytest
import trimesh

from forestcl.geometry.instances import InstancedMesh, yaw_scale_transforms
from forestcl.geometry.mesh import assemble
from forestcl.params import BARK, Material
from forestcl.trace import accel as accel_arrays
from forestcl.trace.bvh import leaf_span
from forestcl.trace.layout import BLOCK_PRIM_ROW, BLOCK_ROWS, BLOCK_WIDTH, LEAF_BLOCKS, LEAF_SIZE, \
    NODE_CHILD_ROW, NODE_ROWS, NODE_WIDTH, PACKET_WIDTHS
from forestcl.trace.render import Renderer

# Every way to trace: the two-level BVH from each builder, and the paper's spheres.
CONFIGS = {"bvh-ploc": {"accel": "bvh"}, "bvh-sah": {"accel": "bvh", "build": "sah"},
           "spheres": {"accel": "spheres"}}

PAPER_TRIANGLE = np.array([[[0, 0, 0], [100, 0, 0], [0, 100, 0]]], np.float32)
DOWN = (0.0, 0.0, -1.0)


@pytest.fixture(scope="module", params=list(CONFIGS))
def renderer(request):
    return Renderer(**CONFIGS[request.param])


@pytest.fixture(scope="module")
def renderers():
    return {name: Renderer(**options) for name, options in CONFIGS.items()}


def rays(*pairs):
    origins, directions = zip(*pairs)
    return np.array(origins, np.float32), np.array(directions, np.float32)


def test_paper_example_hits_at_100(renderer):
    t, prim = renderer.intersect(PAPER_TRIANGLE, *rays(((0, 0, 100), DOWN)))
    assert t[0] == 100.0 and prim[0] == 0


@pytest.mark.parametrize("origin, direction", [
    ((200, 200, 100), DOWN),        # beside the triangle
    ((10, 10, 100), (0, 0, 1)),     # pointing away
    ((10, 10, -50), DOWN),          # triangle behind the origin
    ((-10, 10, 0), (1, 0, 0)),      # parallel, in the triangle's plane
    ((-10, 10, 5), (1, 0, 0)),      # parallel, above the plane
])
def test_misses(renderer, origin, direction):
    t, prim = renderer.intersect(PAPER_TRIANGLE, *rays((origin, direction)))
    assert np.isinf(t[0]) and prim[0] == -1


@pytest.mark.parametrize("x, y", [(50, 0), (0, 50), (50, 50), (0, 0), (100, 0), (0, 100)])
def test_hits_exactly_on_edges_and_vertices(renderer, x, y):
    t, prim = renderer.intersect(PAPER_TRIANGLE, *rays(((x, y, 100), DOWN)))
    assert t[0] == 100.0 and prim[0] == 0


def test_occluded_respects_t_max(renderer):
    origins, directions = rays(((10, 10, 100), DOWN), ((10, 10, 100), DOWN), ((200, 0, 100), DOWN))
    assert renderer.occluded(PAPER_TRIANGLE, origins, directions, [150, 99, 150]).tolist() == \
        [True, False, False]


def test_thin_and_grazing_triangles_are_hit(renderer):
    # A sliver a millionth wide, and a ray grazing along a steep triangle.
    tris = np.array([[[0, 0, 0], [1, 0, 0], [0.5, 1e-6, 0]],
                     [[0, 0, 10], [1, 0, 10], [0, 1e-3, 11]]], np.float32)
    origins, directions = rays(((0.5, 5e-7, 1), DOWN), ((0.2, 1e-4, 12), (0, 1e-4, -1)))
    t, prim = renderer.intersect(tris, origins, directions)
    assert prim.tolist() == [0, 1]


def test_rays_from_inside_a_closed_mesh_all_hit(renderer):
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=2.0)
    tris = sphere.triangles.astype(np.float32)
    rng = np.random.default_rng(3)
    # Random directions, plus rays aimed exactly at every vertex and edge midpoint, from
    # the centre and from an off-centre point.
    targets = np.concatenate([rng.normal(size=(4000, 3)), sphere.vertices,
                              sphere.vertices[sphere.edges_unique].mean(axis=1)])
    for origin in ((0, 0, 0), (0.3, -0.2, 0.1)):
        directions = (targets - origin).astype(np.float32)
        origins = np.broadcast_to(np.float32(origin), directions.shape)
        t, prim = renderer.intersect(tris, origins, directions)
        assert (prim >= 0).all(), f"{(prim < 0).sum()} rays slipped through from {origin}"
        assert not renderer.occluded(tris, origins, directions, 1e-3).any()
        assert renderer.occluded(tris, origins, directions, np.inf).all()


def brute_force(tris, origins, directions):
    """Nearest hit per ray in float64 (Moller-Trumbore) and how far each ray is from any
    triangle edge in barycentric terms, to skip rays too close to call."""
    tris = tris.astype(np.float64)
    o, d = origins.astype(np.float64)[:, None], directions.astype(np.float64)[:, None]
    e1, e2 = tris[None, :, 1] - tris[None, :, 0], tris[None, :, 2] - tris[None, :, 0]
    p = np.cross(d, e2)
    det = (e1 * p).sum(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = o - tris[None, :, 0]
        u = (s * p).sum(-1) / det
        q = np.cross(s, e1)
        v = (d * q).sum(-1) / det
        t = (e2 * q).sum(-1) / det
    margin = np.minimum(np.minimum(u, v), 1 - u - v)
    hit = (margin >= 0) & (t > 0) & np.isfinite(t)
    t_hit = np.where(hit, t, np.inf)
    nearest = t_hit.argmin(axis=1)
    t_near = t_hit[np.arange(len(o)), nearest]
    prim = np.where(np.isfinite(t_near), nearest, -1)
    close = np.abs(margin) < 1e-4
    t_sorted = np.sort(t_hit, axis=1)
    with np.errstate(invalid="ignore"):
        tie = np.abs(t_sorted[:, 1] - t_sorted[:, 0]) < 1e-4 * t_sorted[:, 0]
    ambiguous = close.any(axis=1) | tie
    return t_near, prim, ambiguous


def test_intersect_agrees_with_brute_force(renderer):
    rng = np.random.default_rng(7)
    centres = rng.uniform(-5, 5, size=(300, 1, 3))
    tris = (centres + rng.normal(scale=0.8, size=(300, 3, 3))).astype(np.float32)
    origins = rng.uniform(-8, 8, size=(3000, 3)).astype(np.float32)
    directions = rng.normal(size=(3000, 3)).astype(np.float32)
    t, prim = renderer.intersect(tris, origins, directions)
    t_ref, prim_ref, ambiguous = brute_force(tris, origins, directions)
    sure = ~ambiguous
    assert sure.mean() > 0.9 and (prim_ref[sure] >= 0).mean() > 0.15
    np.testing.assert_array_equal(prim[sure], prim_ref[sure])
    hit = sure & (prim_ref >= 0)
    np.testing.assert_allclose(t[hit], t_ref[hit], rtol=1e-4)


def test_accels_agree_exactly(renderers):
    rng = np.random.default_rng(11)
    tris = rng.uniform(0, 10, size=(1, 3)) + rng.normal(scale=0.5, size=(5000, 3, 3))
    tris = np.concatenate([tris, [[[0, 0, 0], [10, 0, 0], [10, 0, 10]], [[0, 0, 0], [10, 0, 10], [0, 0, 10]]]])
    tris = tris.astype(np.float32)
    ranges = np.array([0, 1700, 3400, 5000, 5002])
    origins = rng.uniform(-2, 12, size=(4000, 3)).astype(np.float32)
    directions = rng.normal(size=(4000, 3)).astype(np.float32)
    results = {}
    for accel, r in renderers.items():
        prepared = r.prepare(tris, object_ranges=ranges)
        results[accel] = (*prepared.intersect(origins, directions),
                          prepared.occluded(origins, directions, 3.0))
    for other in ("bvh-sah", "spheres"):
        for a, b in zip(results["bvh-ploc"], results[other]):
            np.testing.assert_array_equal(a, b)


def random_scene(seed: int, n_triangles: int, n_rays: int):
    """Triangles scattered about the origin and rays through them: (triangles, origins, directions)."""
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n_triangles, 3, 3)).astype(np.float32),
            rng.normal(scale=2, size=(n_rays, 3)).astype(np.float32),
            rng.normal(size=(n_rays, 3)).astype(np.float32))


def test_prepared_queries_match_one_shot_queries(renderer):
    tris, origins, directions = random_scene(5, 500, 1000)
    prepared = renderer.prepare(tris)
    for a, b in zip(prepared.intersect(origins, directions), renderer.intersect(tris, origins, directions)):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(prepared.occluded(origins, directions, 2.0),
                                  renderer.occluded(tris, origins, directions, 2.0))


def test_ties_go_to_the_smaller_triangle_index(renderer):
    # Two copies of one triangle: every hit is a tie at the same t.
    tris = np.concatenate([PAPER_TRIANGLE[:, ::-1], PAPER_TRIANGLE, PAPER_TRIANGLE])
    t, prim = renderer.intersect(tris, *rays(((10, 10, 100), DOWN), ((30, 5, 100), DOWN)))
    assert prim.tolist() == [0, 0]


def test_empty_scene_and_no_rays(renderer):
    t, prim = renderer.intersect(np.zeros((0, 3, 3), np.float32), *rays(((0, 0, 0), DOWN)))
    assert np.isinf(t[0]) and prim[0] == -1
    t, prim = renderer.intersect(PAPER_TRIANGLE, np.zeros((0, 3)), np.zeros((0, 3)))
    assert t.shape == prim.shape == (0,)


@pytest.mark.parametrize("triangles, origins, directions, match", [
    (np.zeros((2, 3)), np.zeros((1, 3)), np.ones((1, 3)), "triangles"),
    (PAPER_TRIANGLE, np.zeros((1, 2)), np.ones((1, 3)), "origins"),
    (PAPER_TRIANGLE, np.zeros((2, 3)), np.ones((1, 3)), "same length"),
    (PAPER_TRIANGLE, np.zeros((1, 3)), np.zeros((1, 3)), "non-zero"),
    (PAPER_TRIANGLE * np.nan, np.zeros((1, 3)), np.ones((1, 3)), "finite"),
    (PAPER_TRIANGLE, [[0, 0, 0], [np.nan, 0, 0]], np.ones((2, 3)), "origins must be finite"),
    (PAPER_TRIANGLE, [[0, 0, 0], [0, -np.inf, 0]], np.ones((2, 3)), "origins must be finite"),
    (PAPER_TRIANGLE, np.zeros((2, 3)), [[1, 1, 1], [0, np.inf, 0]], "directions must be finite"),
    (PAPER_TRIANGLE, np.zeros((3, 3)), [[1, 1, 1], [-0.0, 0.0, -0.0], [0, 1e-40, 0]], "non-zero"),
])
def test_bad_input_is_rejected(renderers, triangles, origins, directions, match):
    with pytest.raises(ValueError, match=match):
        renderers["bvh-ploc"].intersect(triangles, origins, directions)
    if triangles is PAPER_TRIANGLE:
        with pytest.raises(ValueError, match=match):
            renderers["bvh-ploc"].occluded(triangles, origins, directions, 1.0)


def test_queries_of_every_size_read_only_their_own_rays(renderer):
    # The renderer keeps its ray and result buffers from call to call: a smaller query
    # after a larger one must not see the larger one's rays, nor a larger one stale results.
    tris, origins, directions = random_scene(8, 300, 3000)
    prepared = renderer.prepare(tris)
    t_all, prim_all = prepared.intersect(origins, directions)
    hit_all = prepared.occluded(origins, directions, 2.0)
    assert 0 < (prim_all >= 0).sum() < len(prim_all) and 0 < hit_all.sum() < len(hit_all)
    for take in (slice(2000, 2010), slice(0, 1), slice(1, 3000, 2), slice(None)):
        t, prim = prepared.intersect(origins[take], directions[take])
        np.testing.assert_array_equal(t, t_all[take])
        np.testing.assert_array_equal(prim, prim_all[take])
        np.testing.assert_array_equal(prepared.occluded(origins[take], directions[take], 2.0),
                                      hit_all[take])


@pytest.mark.parametrize("name", ["bvh-ploc", "bvh-sah"])
@pytest.mark.parametrize("objects", [False, True])
def test_leaves_hold_as_many_blocks_as_they_fill(renderers, name, objects, monkeypatch):
    # Clusters of 1 to LEAF_SIZE small triangles, far apart, so that leaves of every size
    # occur; as objects, each cluster is a BLAS (not merged into one), copied into the
    # scene's arrays.
    monkeypatch.setattr(accel_arrays, "MERGE_TRIANGLES", 0)
    sizes = list(range(1, LEAF_SIZE + 1)) * 2
    tris = np.array([np.array([c * 100.0 + 2.0 * k, 0.0, 0.0]) + [[0, 0, 0], [1, 0, 0], [0, 1, 0]]
                     for c, n in enumerate(sizes) for k in range(n)], np.float32)
    ranges = np.concatenate([[0], np.cumsum(sizes)]) if objects else None
    accel = renderers[name].prepare(tris, ranges)
    origins = (tris.mean(axis=1) + [0.0, 0.0, 10.0]).astype(np.float32)
    t, prim = accel.intersect(origins, np.tile(np.float32(DOWN), (len(tris), 1)))
    assert (prim == np.arange(len(tris))).all() and np.allclose(t, 10.0)
    # The scene's arrays as the kernels read them (read back from the device buffers in
    # ACCEL_PARAMS order: nodes, links, blocks, instances): each leaf's blocks from its link.
    def read_back(buffer, row_shape):
        host = np.empty(buffer.size // 4, np.float32)
        cl.enqueue_copy(accel.renderer.queue, host, buffer)
        return host.reshape(-1, *row_shape)
    nodes = read_back(accel.buffers[0], (NODE_ROWS, NODE_WIDTH))
    blocks = read_back(accel.buffers[2], (BLOCK_ROWS, BLOCK_WIDTH))
    kids = nodes[:, NODE_CHILD_ROW].view(np.int32)
    links = ~kids[(kids < 0) & np.isfinite(nodes[:, 0])]
    first, count = leaf_span(links)
    # Each object is a leaf of its own; a soup's builder may gather small clusters.
    assert (set(count.tolist()) == set(range(1, LEAF_SIZE // BLOCK_WIDTH + 1)) if objects
            else len(set(count.tolist())) > 1)
    # The leaves' blocks, one after another, are the whole array: nothing in it is unread.
    order = np.argsort(first)
    assert (first[order] == np.concatenate([[0], np.cumsum(count[order])[:-1]])).all()
    assert len(blocks) == count.sum()
    seen = []
    for f, n in zip(first, count):
        prims = blocks[f:f + n, BLOCK_PRIM_ROW].view(np.int32)
        held = prims[prims >= 0]
        assert n == -(-len(held) // 4)        # as many blocks as the triangles fill
        seen += held.tolist()
    assert sorted(seen) == list(range(len(tris)))


def test_walk_counts_take_the_same_walk_and_count_it():
    """The counting build finds the same hits as the queries; a ray that misses the root's
    boxes tests one node and enters no leaf; a hit enters at least the leaf that holds it; an
    occlusion walk, which stops at its first hit, enters no more leaves than the nearest-hit walk
    of the same ray where one leaf holds everything; instances: a soup enters its one."""
    rng = np.random.default_rng(7)
    centres = rng.uniform(-5, 5, size=(300, 1, 3))
    tris = (centres + rng.normal(scale=0.8, size=(300, 3, 3))).astype(np.float32)
    origins = rng.uniform(-8, 8, size=(600, 3)).astype(np.float32)
    directions = rng.normal(size=(600, 3)).astype(np.float32)
    origins[:10], directions[:10] = (0, 100, 0), (0, 1, 0)     # away from everything
    accel = Renderer().prepare(tris)
    counts = accel.walk_counts(origins, directions)
    t, prim = accel.intersect(origins, directions)
    np.testing.assert_array_equal(counts["t"], t)
    np.testing.assert_array_equal(counts["hit"], prim >= 0)
    assert (counts["nodes"][:10] == 1).all() and (counts["leaves"][:10] == 0).all()
    hit = counts["hit"]
    assert hit.mean() > 0.15 and (counts["leaves"][hit] >= 1).all()
    assert (counts["blocks"] >= counts["leaves"]).all()
    assert (counts["blocks"] <= LEAF_BLOCKS * counts["leaves"]).all()
    assert (counts["instances"] == 1).all()
    occluded = accel.walk_counts(origins, directions, t_max=np.inf, any_hit=True)
    np.testing.assert_array_equal(occluded["hit"], accel.occluded(origins, directions, np.inf))

    one_leaf = Renderer().prepare(tris[:8])
    near, first = (one_leaf.walk_counts(origins, directions, any_hit=a) for a in (False, True))
    assert (first["leaves"] <= near["leaves"]).all() and near["leaves"].max() == 1
    with pytest.raises(ValueError, match="t_max"):
        accel.walk_counts(origins[:1], directions[:1], t_max=np.nan)



def test_packets_find_each_rays_own_hit(renderer):
    """Rays traced eight or sixteen at a time in one walk (Accel.intersect's `coherent`, each
    packet width on this implementation) hit what each ray hits alone, t and triangle bit for
    bit: the watertight set (edges and vertices, slivers, grazing rays, ties, a closed mesh
    from inside), random rays whose packets diverge at once, and coherent fans; the last
    packet part full."""
    sphere = trimesh.creation.icosphere(subdivisions=2, radius=2.0)
    slivers = np.array([[[0, 0, 0], [1, 0, 0], [0.5, 1e-6, 0]],
                        [[0, 0, 10], [1, 0, 10], [0, 1e-3, 11]]], np.float32)
    tris = np.concatenate([sphere.triangles.astype(np.float32) + np.float32(20), slivers,
                           PAPER_TRIANGLE, PAPER_TRIANGLE, PAPER_TRIANGLE[:, ::-1],
                           random_scene(9, 400, 0)[0]])
    edges = [((x, y, 100), DOWN) for x, y in [(50, 0), (0, 50), (50, 50), (0, 0), (100, 0), (0, 100)]]
    grazing = [((0.5, 5e-7, 1), DOWN), ((0.2, 1e-4, 12), (0, 1e-4, -1))]
    targets = np.concatenate([sphere.vertices, sphere.vertices[sphere.edges_unique].mean(axis=1)])
    inside = [((20, 20, 20), tuple(v)) for v in targets]
    rng = np.random.default_rng(11)
    scattered = list(zip(rng.normal(scale=2, size=(3001, 3)), rng.normal(size=(3001, 3))))
    # Fans of eight from one eye through neighbouring directions, as a camera's pixels.
    look = rng.normal(size=(300, 1, 3)) + np.linspace(0, 0.05, 8)[None, :, None]
    fans = [((0.0, 0.0, -6.0), tuple(d)) for d in look.reshape(-1, 3)]
    origins, directions = rays(*edges, *grazing, *inside, *scattered, *fans)
    # Through a TLAS over turned, scaled and moved copies of the scattered triangles, and one
    # copy in place: each lane's ray into each instance's object space.
    proto = assemble([(random_scene(4, 300, 0)[0], BARK, np.zeros(300, np.int32))], (Material(),))
    sites = np.array([[0.0, 0.0, 0.0], [1.5, 0.5, -1.0], [-2.0, 1.0, 0.5], [0.5, -1.5, 2.0]])
    moved = yaw_scale_transforms(sites, np.array([0.0, 0.7, 2.1, 4.0]), np.array([1.0, 0.8, 1.3, 0.6]))
    copies = InstancedMesh([proto], np.zeros(4, np.int32), moved, (Material(),))
    fan_o, fan_d = rays(*fans, *scattered[:800])
    prepared, placed = renderer.prepare(tris), renderer.prepare(copies)
    assert prepared.packets_apply == (renderer.accel != "spheres")
    t, prim = prepared.intersect(origins, directions)
    assert 0.2 < (prim >= 0).mean() < 0.95
    t_placed, prim_placed = placed.intersect(fan_o, fan_d)
    assert 0.2 < (prim_placed >= 0).mean() < 0.95
    widths = [w for w in PACKET_WIDTHS if w != renderer.packet_width and prepared.packets_apply]
    for packed in [renderer] + [Renderer(accel=renderer.accel, build=renderer.build, packet_width=w)
                                for w in widths]:
        prepared = packed.prepare(tris)
        for take in (slice(None), slice(3, 3000 + 3)):      # packets of other neighbours
            t_packets, prim_packets = prepared.intersect(origins[take], directions[take],
                                                         coherent=True)
            np.testing.assert_array_equal(t_packets, t[take])
            np.testing.assert_array_equal(prim_packets, prim[take])
        t_packets, prim_packets = packed.prepare(copies).intersect(fan_o, fan_d, coherent=True)
        np.testing.assert_array_equal(t_packets, t_placed)
        np.testing.assert_array_equal(prim_packets, prim_placed)
