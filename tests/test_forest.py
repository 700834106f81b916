"""Placement, forests, the mesh arrays and presets."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from forestcl import BARK, GROUND, LEAF, PRESETS, Forest, TreeParams, exclusion_radius


@pytest.fixture(scope="module")
def small_forest():
    return Forest.generate(6, bounds=((-20, -15), (25, 20)), y=1.5, seed=3, iterations=150)


@pytest.mark.parametrize("n", [1, 2, 40, 1000])
def test_placement_count_and_distance(n):
    bounds = ((-50.0, -30.0), (70.0, 40.0))
    f = Forest.generate(n, bounds=bounds, seed=n, iterations=0)
    assert f.positions.shape == (n, 3)
    (x0, z0), (x1, z1) = bounds
    assert (f.positions[:, 0] >= x0).all() and (f.positions[:, 0] <= x1).all()
    assert (f.positions[:, 2] >= z0).all() and (f.positions[:, 2] <= z1).all()
    assert (f.positions[:, 1] == 0.0).all()
    if n > 1:
        nearest, _ = cKDTree(f.positions[:, [0, 2]]).query(f.positions[:, [0, 2]], k=2)
        assert nearest[:, 1].min() >= exclusion_radius(n, bounds)


def test_exclusion_radius_is_the_papers():
    # R = sqrt(K*S/(N*pi)) with K = 0.5: S = 100*100, N = 50.
    assert exclusion_radius(50, ((0, 0), (100, 100))) == pytest.approx(np.sqrt(0.5 * 1e4 / (50 * np.pi)))


def test_too_many_trees_for_the_distance_is_a_clear_error():
    with pytest.raises(ValueError, match=r"n_trees=50 .* only \d+ fitted"):
        Forest.generate(50, bounds=((0, 0), (10, 10)), min_distance=4.0, iterations=0)


def test_custom_min_distance_is_kept():
    f = Forest.generate(30, bounds=((0, 0), (100, 100)), min_distance=12.0, iterations=0)
    d, _ = cKDTree(f.positions[:, [0, 2]]).query(f.positions[:, [0, 2]], k=2)
    assert d[:, 1].min() >= 12.0


def test_same_arguments_same_bytes():
    a = Forest.generate(5, seed=7, iterations=120).to_mesh()
    b = Forest.generate(5, seed=7, iterations=120).to_mesh()
    for name in ("triangles", "material_ids", "object_ids", "spheres"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()
    c = Forest.generate(5, seed=8, iterations=120).to_mesh()
    assert a.triangles.shape != c.triangles.shape or not np.array_equal(a.triangles, c.triangles)


def test_variation_makes_trees_differ_and_zero_makes_clones():
    varied = Forest.generate(8, seed=1, iterations=150, variation=0.5)
    counts = np.bincount(varied.branches.tree)
    assert len(set(counts)) > 1
    cloned = Forest.generate(8, seed=1, iterations=150, variation=0.0)
    assert len(set(np.bincount(cloned.branches.tree))) == 1
    # Same topology, but each tree's own random stream still bends it differently.
    d = cloned.branches.direction
    t = cloned.branches.tree
    assert not np.allclose(d[t == 0], d[t == 1])


def test_mesh_arrays(small_forest):
    m = small_forest.to_mesh()
    t = len(m.triangles)
    assert m.triangles.dtype == np.float32 and m.triangles.shape == (t, 3, 3)
    assert m.material_ids.dtype == np.int32 and m.material_ids.shape == (t,)
    assert m.object_ids.dtype == np.int32 and m.object_ids.shape == (t,)
    assert m.spheres.dtype == np.float32 and m.spheres.shape == (small_forest.n_trees + 1, 4)
    assert np.isfinite(m.triangles).all()
    assert set(np.unique(m.material_ids)) == {BARK, LEAF, GROUND}
    assert (np.diff(m.object_ids) >= 0).all()
    assert set(np.unique(m.object_ids)) == set(range(small_forest.n_trees + 1))
    # The ground is object N, of the ground material, flat at y: two triangles covering the
    # bounds, then the far field's rings out to the horizon.
    ground = m.object_ids == small_forest.n_trees
    assert (m.material_ids[ground] == GROUND).all() and m.bottom_up_objects == (small_forest.n_trees,)
    g = m.triangles[ground]
    near = g[:2].reshape(-1, 3)
    assert near[:, 0].min() == -20 and near[:, 0].max() == 25 and near[:, 2].min() == -15 and near[:, 2].max() == 20
    assert (g[:, :, 1] == 1.5).all()
    assert g[:, :, 0].min() <= -20 - 40 * 45 and g[:, :, 2].max() >= 20 + 40 * 45
    area = 0.5 * np.linalg.norm(np.cross(m.triangles[:, 1] - m.triangles[:, 0],
                                         m.triangles[:, 2] - m.triangles[:, 0]), axis=1)
    assert (area > 0).all()


def test_spheres_contain_every_triangle_of_their_tree(small_forest):
    m = small_forest.to_mesh()
    r = m.object_ranges()
    for obj in range(m.n_objects):
        v = m.triangles[r[obj]:r[obj + 1]].reshape(-1, 3)
        d = np.linalg.norm(v - m.spheres[obj, :3], axis=1)
        assert (d <= m.spheres[obj, 3]).all()
        # ...and are tight: some vertex is near the surface.
        assert d.max() >= 0.99 * m.spheres[obj, 3]


def test_trees_stand_on_their_positions(small_forest):
    m = small_forest.to_mesh()
    for i, base in enumerate(small_forest.positions):
        bark = m.triangles[(m.object_ids == i) & (m.material_ids == BARK)].reshape(-1, 3)
        low = bark[bark[:, 1] <= bark[:, 1].min() + 1e-3]
        # The trunk's lowest ring is centred on the tree's base, just below the ground.
        np.testing.assert_allclose(low[:, [0, 2]].mean(axis=0), base[[0, 2]], atol=1e-3)
        assert low[:, 1].max() <= base[1]


def test_joints_are_closed(small_forest):
    # Every child's tube starts inside its parent: the parent's end point lies on the
    # child's axis, between the tube's start and end.
    f = small_forest
    stand, = f.stands
    b = stand.branches
    scale = stand.traits_per_tree["scale"]
    start = b.starts(stand.bases, f.params.length_scale * scale)
    length = b.length * (f.params.length_scale * scale)[b.tree]
    r = b.radius * (f.params.width_scale * scale)[b.tree]
    back = np.minimum(r, 0.5 * length)
    kids = np.flatnonzero((b.parent >= 0) & (length > 0))
    p = b.parent[kids]
    parent_end = start[p] + b.direction[p] * length[p, None]
    tube_start = start[kids] - b.direction[kids] * back[kids, None]
    along = np.einsum("ij,ij->i", parent_end - tube_start, b.direction[kids])
    off_axis = np.linalg.norm(parent_end - tube_start - along[:, None] * b.direction[kids], axis=1)
    assert (off_axis < 1e-9).all()
    assert (along >= back[kids] - 1e-9).all() and (along <= length[kids] + back[kids]).all()


def test_leaves_on_deep_twigs_only():
    # leaf_orders 1 leaves only the tips leafy; more orders add the twigs they hang from.
    p = TreeParams(leaf_min_depth=7, leaves_per_branch=5, leaf_orders=1)
    f = Forest.generate(1, params=p, iterations=150, variation=0.0)
    b = f.branches
    tips = (b.is_leaf & (b.depth >= 7)).sum()
    m = f.to_mesh()
    assert tips > 0 and (m.material_ids == LEAF).sum() == tips * 5 * 2
    fuller = Forest.generate(1, params=p.replace(leaf_orders=3), iterations=150, variation=0.0)
    twigs = fuller.stands[0].leafy_twigs()
    assert (b.depth[twigs] >= 7).all() and (~b.is_leaf[twigs]).sum() > tips // 4
    assert (fuller.to_mesh().material_ids == LEAF).sum() == len(twigs) * 5 * 2
    bare = Forest.generate(1, params=p.replace(leaves_per_branch=0), iterations=150).to_mesh()
    assert LEAF not in bare.material_ids


def test_growth_stages_add_up():
    staged = Forest.generate(3, seed=4, iterations=0)
    sizes = []
    for _ in range(3):
        staged.grow(iterations=40)
        m = staged.to_mesh()
        sizes.append(len(m.triangles))
        assert m.spheres.shape == (4, 4)
    assert sizes[0] < sizes[1] < sizes[2]
    once = Forest.generate(3, seed=4, iterations=120)
    assert staged.steps == once.steps == 120
    assert staged.to_mesh().triangles.tobytes() == once.to_mesh().triangles.tobytes()


def test_seedlings_mesh_to_the_ground_alone():
    m = Forest.generate(4, iterations=0).to_mesh()
    assert (m.object_ids == 4).all() and m.spheres.shape == (5, 4)


def test_presets_are_distinct():
    assert {"ordinary", "japanese", "northern"} <= set(PRESETS) and len(PRESETS) >= 6
    shapes = {}
    for name, preset in PRESETS.items():
        f = Forest.generate(1, bounds=((-1, -1), (1, 1)), preset=name, variation=0.0)
        m = f.to_mesh()
        v = m.triangles[m.object_ids == 0].reshape(-1, 3)
        extent = v.max(axis=0) - v.min(axis=0)
        shapes[name] = (len(m.triangles), round(float(max(extent[0], extent[2]) / extent[1]), 2),
                        preset.params.leaf_color)
        assert preset.summary
    assert len(set(shapes.values())) == len(shapes)
    # The paper's looks: the Japanese crown is wider for its height than the northern one.
    assert shapes["japanese"][1] > 1.3 > shapes["northern"][1] + 0.3


def test_mesh_bytes_do_not_depend_on_how_the_meshing_is_split(monkeypatch):
    """Pieces, steps and sphere batches are the cores' shares of the work, not its result:
    pieces that cut trees in two and steps of a few bands give the same mesh as one piece."""
    from forestcl.geometry import mesh as meshing
    from forestcl.model import stand
    forest = Forest.generate(9, seed=4, iterations=120, preset="northern:0.5,birch:0.5")
    assert len(forest.stands) == 2     # the species' trees interleave in object order
    names = ("triangles", "material_ids", "object_ids", "spheres", "normals")
    monkeypatch.setattr(stand, "PIECE_TRIANGLES", 1 << 30)
    whole = forest.to_mesh()
    monkeypatch.setattr(stand, "PIECE_TRIANGLES", 1999)
    monkeypatch.setattr(stand, "MESH_BATCH", 333)
    monkeypatch.setattr(meshing, "SPHERE_BATCH_VERTICES", 1000)
    split = forest.to_mesh()
    for name in names:
        assert getattr(whole, name).tobytes() == getattr(split, name).tobytes(), name
    # Within each tree, its leaves and then its bark, each in one run.
    for tree in range(forest.n_trees):
        runs = np.flatnonzero(np.diff(whole.material_ids[whole.object_ids == tree])) + 1
        assert len(runs) == 1


def test_the_arrays_a_device_reads_in_place_are_page_aligned(monkeypatch):
    """Material ids and normals are read in place by a CPU device, whether the mesh's arrays
    are mapped at once (big ones) or allocated on the heap (small ones)."""
    import mmap

    from forestcl.geometry import mesh as meshing
    forest = Forest.generate(3, seed=2, iterations=80)

    def owner(a):
        while isinstance(a, np.ndarray) and a.base is not None:
            a = a.base
        return a.obj if isinstance(a, memoryview) else a

    meshes = []
    for populate in (1 << 60, 1):
        monkeypatch.setattr(meshing, "POPULATE_BYTES", populate)
        meshes.append(forest.to_mesh())
        for a in (meshes[-1].triangles, meshes[-1].material_ids, meshes[-1].normals):
            assert a.ctypes.data % 4096 == 0 and a.flags.writeable and a.flags.c_contiguous
            assert isinstance(owner(a), mmap.mmap) == (populate == 1)
    heap, mapped = meshes
    for name in ("triangles", "material_ids", "normals"):
        assert getattr(heap, name).tobytes() == getattr(mapped, name).tobytes()
