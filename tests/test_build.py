"""The device BVH builder (PLOC in OpenCL) against the numpy SAH build: structure, quality,
determinism and the edge cases, on the real kernels."""

import numpy as np
import pyopencl as cl
import pytest

from forestcl import Camera, Forest, Renderer, Scene
from forestcl.trace.accel import build_blases
from forestcl.trace.bvh import BVH, SahBuilder, leaf_span
from forestcl.trace.layout import NEIGHBOURS
from forestcl.trace.registry import BUILDERS


@pytest.fixture(scope="module")
def ploc(renderer):
    return renderer.builder


@pytest.fixture(scope="module", params=sorted(BUILDERS))
def builder(request, renderer):
    """Each builder the registry offers: PLOC on the device, binned SAH in numpy."""
    return {"ploc": lambda: renderer.builder, "sah": lambda: SahBuilder}[request.param]()


@pytest.fixture(scope="module")
def forest_triangles():
    forest = Forest.generate(6, bounds=((-15, -15), (15, 15)), seed=4, iterations=120)
    mesh = forest.to_mesh()
    ranges = np.searchsorted(mesh.object_ids, np.arange(mesh.n_objects + 1))
    return mesh.triangles, ranges


def same_bytes(a: np.ndarray, b: np.ndarray) -> bool:
    # Links and triangle indices ride in float32 arrays as int bits, and negative ones are NaNs,
    # which value comparisons take as equal whatever their bits: compare the bytes.
    return a.shape == b.shape and a.tobytes() == b.tobytes()


def check_tree(bvh: BVH, triangles: np.ndarray) -> None:
    """Every triangle in exactly one leaf; every child box holds its whole subtree; no block is
    padding alone."""
    prims = bvh.blocks.prims
    assert sorted(prims[prims >= 0].tolist()) == list(range(len(triangles)))
    lo, hi = bvh.bounds[:, 0::2], bvh.bounds[:, 1::2]          # (N, 3, 8)
    kids = bvh.children
    node, slot = np.nonzero(kids >= 0)
    child = kids[node, slot]
    present = np.isfinite(lo[child])
    # An inner child's box holds every box of the node it points to.
    assert (lo[child] >= np.where(present, lo[node, :, slot][:, :, None], -np.inf)).all()
    assert (hi[child] <= np.where(present, hi[node, :, slot][:, :, None], np.inf)).all()
    node, slot = np.nonzero((kids < 0) & np.isfinite(lo[:, 0]))
    for n, s in zip(node, slot):
        first, count = leaf_span(~kids[n, s])
        block = slice(first, first + count)
        lanes = prims[block].ravel() >= 0
        assert (prims[block][:, 0] >= 0).all()          # no block of padding alone
        v = bvh.blocks.vertices[block].reshape(-1, 3, 3, 4).transpose(1, 2, 0, 3).reshape(3, 3, -1)[:, :, lanes]
        assert (v.min(axis=(0, 2)) >= lo[n, :, s]).all() and (v.max(axis=(0, 2)) <= hi[n, :, s]).all()
        np.testing.assert_array_equal(v.transpose(2, 0, 1), triangles[prims[block].ravel()[lanes]])


def test_a_forest_holds_every_triangle_once_in_boxes_that_contain_it(builder, forest_triangles):
    triangles, _ = forest_triangles
    check_tree(builder.triangles(triangles), triangles)


def test_random_and_zero_area_triangles_each_once_in_boxes_that_contain_them(builder):
    rng = np.random.default_rng(2)
    tris = np.concatenate([rng.normal(size=(3000, 3, 3)), np.zeros((40, 3, 3))]).astype(np.float32)
    check_tree(builder.triangles(tris), tris)


def test_its_sah_cost_is_within_ten_percent_of_the_numpy_build(ploc, forest_triangles):
    triangles, _ = forest_triangles
    assert ploc.triangles(triangles).sah_cost() <= 1.10 * BVH.build(triangles).sah_cost()


@pytest.mark.parametrize("n", [1, 2, 3, 5, 17])
def test_a_few_triangles(builder, n):
    rng = np.random.default_rng(n)
    triangles = rng.normal(size=(n, 3, 3)).astype(np.float32)
    check_tree(builder.triangles(triangles), triangles)


def test_no_triangles_gives_a_root_that_nothing_hits(ploc):
    bvh = ploc.triangles(np.zeros((0, 3, 3), np.float32))
    assert not np.isfinite(bvh.bounds[bvh.roots[0], 0]).any()


def test_degenerate_triangles_and_equal_centroids(builder):
    rng = np.random.default_rng(9)
    point = np.zeros((500, 3, 3), np.float32) + np.float32([1, 2, 3])        # points, all alike
    line = np.repeat(rng.normal(size=(300, 1, 3)), 3, axis=1)               # zero area
    mirrored = rng.normal(size=(300, 3, 3))
    mirrored = np.concatenate([mirrored, -mirrored])        # 600 triangles, centroids all 0
    for triangles in (point, line.astype(np.float32), mirrored.astype(np.float32)):
        check_tree(builder.triangles(triangles), triangles)


@pytest.mark.parametrize("one_tree_a_batch", [False, True])
def test_batched_groups_build_as_if_each_were_alone(ploc, forest_triangles, monkeypatch,
                                                    one_tree_a_batch):
    # The BLAS cache relies on this: a tree's BLAS does not depend on what shares its batch.
    # With a batch per tree, every batch after the first carves its buffers from the memory
    # the one before used (on a CPU device), stale contents and all.
    import forestcl.trace.accel as accel
    triangles, ranges = forest_triangles
    if one_tree_a_batch:
        monkeypatch.setattr(accel, "BATCH_TRIANGLES", int(np.diff(ranges).max()))
    together = build_blases(triangles, ranges, builder=ploc)
    for g in range(len(ranges) - 1):
        alone = build_blases(triangles[ranges[g]:ranges[g + 1]],
                             np.array([0, ranges[g + 1] - ranges[g]]), builder=ploc)[0]
        assert same_bytes(together[g].nodes, alone.nodes)
        assert same_bytes(together[g].blocks, alone.blocks)


def test_a_scene_too_large_to_keep_is_built_without_a_lookup(ploc, forest_triangles):
    """A cache that keeps nothing of the last scene and could not keep this one builds every
    BLAS (the same bytes as a cache that keeps them) and keeps none; one that can keeps it."""
    from forestcl.trace.accel import BlasCache
    triangles, ranges = forest_triangles
    bottom_up = np.zeros(len(ranges) - 1, bool)
    small, large = BlasCache(max_bytes=1000), BlasCache()
    for _ in range(2):
        built, n_small = small.get(triangles, ranges, bottom_up, ploc)
        kept, n_large = large.get(triangles, ranges, bottom_up, ploc)
        assert n_small == len(ranges) - 1 and not small._by_digest
        for a, b in zip(built, kept):
            assert same_bytes(a.nodes, b.nodes) and same_bytes(a.blocks, b.blocks)
    assert n_large == 0 and len(large._by_digest) == len(ranges) - 1


def test_groups_of_sizes_not_kept_are_built_at_once_and_their_digests_kept(ploc, forest_triangles):
    """Groups whose triangle counts no kept BLAS has are hashed while they build: the next
    lookup of the same groups builds nothing, a changed group of a kept size is built again
    alone, and what comes back is the bytes of a fresh build."""
    from forestcl.trace.accel import BlasCache, _digest
    triangles, ranges = forest_triangles
    bottom_up = np.zeros(len(ranges) - 1, bool)
    cache = BlasCache()
    first, n_first = cache.get(triangles, ranges, bottom_up, ploc)
    assert n_first == len(ranges) - 1
    assert set(cache._by_digest) == {_digest(triangles[a:b], b"ploc")
                                     for a, b in zip(ranges[:-1], ranges[1:])}
    again, n_again = cache.get(triangles, ranges, bottom_up, ploc)
    assert n_again == 0 and all(a is b for a, b in zip(first, again))
    moved = triangles.copy()
    moved[ranges[1]:ranges[2]] += np.float32(0.5)
    changed, n_changed = cache.get(moved, ranges, bottom_up, ploc)
    assert n_changed == 1 and changed[0] is first[0] and changed[1] is not first[1]
    fresh = build_blases(moved[ranges[1]:ranges[2]], np.array([0, ranges[2] - ranges[1]]),
                         builder=ploc)[0]
    assert same_bytes(changed[1].nodes, fresh.nodes) and same_bytes(changed[1].blocks, fresh.blocks)
    # Other sizes: nothing can be reused, so nothing is looked up, and the old ones go.
    half = ranges // 2
    _, n_half = cache.get(triangles[:half[-1]], half, bottom_up, ploc)
    assert n_half == len(half) - 1
    assert cache.get(triangles, ranges, bottom_up, ploc)[1] == len(ranges) - 1


def test_empty_groups_among_full_ones(ploc):
    rng = np.random.default_rng(1)
    triangles = rng.normal(size=(40, 3, 3)).astype(np.float32)
    blases = build_blases(triangles, np.array([0, 0, 10, 10, 40, 40]), builder=ploc)
    assert [not np.isfinite(b.lo).all() for b in blases] == [True, False, True, False, True]


def test_the_same_bytes_for_every_work_group_size_and_compute_unit_count(forest_triangles):
    triangles, ranges = forest_triangles
    reference = Renderer().builder.triangles(triangles, ranges)
    for options in ({"work_group_size": 1}, {"work_group_size": 7}, {"compute_units": 1},
                    {"work_group_size": 64, "compute_units": 1}):
        bvh = Renderer(**options).builder.triangles(triangles, ranges)
        assert same_bytes(bvh.nodes(), reference.nodes())
        assert same_bytes(bvh.blocks.packed, reference.blocks.packed)


def test_tlas_over_boxes_holds_every_box_once_in_its_leaf(ploc):
    rng = np.random.default_rng(6)
    lo = rng.uniform(-50, 50, size=(700, 3)).astype(np.float32)
    hi = lo + rng.uniform(0, 5, size=(700, 3)).astype(np.float32)
    tree = ploc.boxes(lo, hi)
    assert sorted(tree.items.tolist()) == list(range(700))
    node, slot = np.nonzero((tree.children < 0) & np.isfinite(tree.bounds[:, 0]))
    item = tree.items[~tree.children[node, slot]]
    np.testing.assert_array_equal(tree.bounds[node, 0::2, slot], lo[item])
    np.testing.assert_array_equal(tree.bounds[node, 1::2, slot], hi[item])


def test_images_through_both_builds_are_the_same_bytes():
    forest = Forest.generate(5, bounds=((-12, -12), (12, 12)), seed=2, iterations=90, prototypes=3)
    unique = Forest.generate(4, bounds=((-10, -10), (10, 10)), seed=5, iterations=80)
    for mesh in (forest, unique):
        scene = Scene(mesh, camera=Camera((0, 14, 30), (0, 5, 0)), width=96, height=64)
        for accel in ("bvh", "flat"):
            images = [Renderer(accel=accel, build=build).render(scene) for build in ("ploc", "sah")]
            np.testing.assert_array_equal(*images)


def test_an_unknown_build_is_refused():
    with pytest.raises(ValueError, match="build must be one of 'ploc', 'sah'"):
        Renderer(build="lbvh")


def test_ten_million_triangles(ploc):
    # Tiny triangles on a jittered grid: large enough that any 32-bit offset or a buffer sized
    # by mistake would show, and every one must be there once.
    n = 10_000_000
    rng = np.random.default_rng(10)
    centres = rng.uniform(0, 1000, size=(n, 1, 3)).astype(np.float32)
    triangles = centres + np.float32([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]])
    del centres
    bvh = ploc.triangles(triangles)
    prims = bvh.blocks.prims
    seen = np.zeros(n, np.int32)
    np.add.at(seen, prims[prims >= 0], 1)
    assert (seen == 1).all()


def test_batches_give_the_same_blases_as_one_call(ploc, forest_triangles, monkeypatch):
    import forestcl.trace.accel as accel
    triangles, ranges = forest_triangles
    whole = build_blases(triangles, ranges, builder=ploc)
    monkeypatch.setattr(accel, "BATCH_TRIANGLES", int(np.diff(ranges).max()) + 1)
    for a, b in zip(whole, build_blases(triangles, ranges, builder=ploc)):
        assert same_bytes(a.nodes, b.nodes)
        assert same_bytes(a.blocks, b.blocks)


def pair_hash(a: int, b: int) -> int:
    """build.cl's pair_hash, in Python's integers."""
    x = ((min(a, b) * 0x9E3779B9) & 0xFFFFFFFF) ^ max(a, b)
    x ^= x >> 16
    x = (x * 0x7FEB352D) & 0xFFFFFFFF
    x ^= x >> 15
    x = (x * 0x846CA68B) & 0xFFFFFFFF
    return x ^ (x >> 16)


def test_each_cluster_takes_the_neighbour_first_by_area_then_pair_hash_then_place(ploc):
    # Boxes on a coarse lattice: equal boxes, and boxes that hold their neighbours' (whose
    # merged area is their own), so that many clusters meet a tie at the smallest area.
    rng = np.random.default_rng(27)
    n = 3000
    lo = rng.integers(0, 4, (n, 3)).astype(np.float32)
    hi = lo + rng.integers(0, 3, (n, 3)).astype(np.float32)
    group = np.sort(rng.integers(0, 3, n)).astype(np.int32)
    first = (np.arange(n) - np.searchsorted(group, group)).astype(np.int32)
    stride = n + 2 * NEIGHBOURS
    box = np.zeros((6, stride), np.float32)
    box[:, NEIGHBOURS:NEIGHBOURS + n] = np.concatenate([lo, hi], axis=1).T
    padded_group = np.zeros(stride, np.int32)
    padded_group[NEIGHBOURS:NEIGHBOURS + n] = group
    flags = cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR
    nearest = cl.Buffer(ploc.context, cl.mem_flags.WRITE_ONLY, 4 * n)
    ploc._run("ploc_nearest", n, *(cl.Buffer(ploc.context, flags, hostbuf=a)
                                   for a in (box, padded_group, first)),
              np.int32(n), np.int32(stride), nearest)
    got = np.empty(n, np.int32)
    cl.enqueue_copy(ploc.queue, got, nearest)

    want, tied, hash_decided = np.full(n, -1), 0, 0
    for i in range(n):
        j = np.arange(max(0, i - NEIGHBOURS), min(n, i + NEIGHBOURS + 1))
        j = j[(j != i) & (group[j] == group[i])]
        if not len(j):
            continue
        d = np.maximum(hi[j], hi[i]) - np.minimum(lo[j], lo[i])      # float32, as the kernel
        area = d[:, 0] * d[:, 1] + d[:, 1] * d[:, 2] + d[:, 2] * d[:, 0]
        best = j[area == area.min()]
        want[i] = min(best, key=lambda k: (pair_hash(int(first[i]), int(first[k])), k))
        tied += len(best) > 1
        hash_decided += want[i] != best[0]
    assert tied > n // 5 and hash_decided > n // 20      # the ties and their hashes are tested
    np.testing.assert_array_equal(got, want)
