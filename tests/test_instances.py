"""Instanced geometry and the two-level BVH on the real OpenCL kernels."""

import numpy as np
import pytest
import trimesh

from forestcl import Camera, Forest, InstancedMesh, Renderer, Scene, SunLight, Terrain
from forestcl.geometry.instances import yaw_scale_transforms
from forestcl.geometry.mesh import Mesh, assemble
from forestcl.params import BARK, GROUND, LEAF, Material
from forestcl.trace import accel as accels
from forestcl.trace.layout import ENTER_INSTANCE_0, PACKET_WIDTHS

MATERIALS = (Material(color=(0.4, 0.3, 0.2)), Material(color=(0.2, 0.6, 0.2)),
             Material(color=(0.5, 0.5, 0.3)))


@pytest.fixture(scope="module")
def renderers():
    return {accel: Renderer(accel=accel) for accel in ("bvh", "flat", "spheres")}


@pytest.fixture(scope="module")
def instanced_forest():
    hills = Terrain("hills", bounds=((-30, -30), (30, 30)), resolution=32, seed=1)
    return Forest.generate(60, terrain=hills, seed=5, iterations=90, prototypes=4,
                           preset={"northern": 0.5, "birch": 0.3, "bare": 0.2})


def downward_rays(mesh, n, seed=0):
    """Rays from above onto random points of the mesh's outline, leaning a little."""
    rng = np.random.default_rng(seed)
    points = mesh.sample_points() if isinstance(mesh, InstancedMesh) else mesh.triangles.reshape(-1, 3)
    lo, hi = points.min(axis=0), points.max(axis=0)
    target = rng.uniform(lo, hi, (n, 3))
    origins = target + np.array([0.0, hi[1] - lo[1] + 10.0, 0.0]) + rng.normal(0, 3, (n, 3))
    return origins.astype(np.float32), (target - origins).astype(np.float32)


def box_prototype(material=BARK):
    box = trimesh.creation.box(extents=(1.0, 2.0, 1.0))
    box.apply_translation((0.0, 1.0, 0.0))
    tris = box.triangles.astype(np.float32)
    return assemble([(tris, material, np.zeros(len(tris), np.int32))], MATERIALS)


def test_instanced_and_flattened_hit_the_same_surfaces(renderers, instanced_forest):
    mesh = instanced_forest.to_mesh()
    assert isinstance(mesh, InstancedMesh) and mesh.n_instances == 61    # 60 trees, the ground
    flat = mesh.flatten()
    assert len(flat.triangles) == mesh.n_triangles
    origins, directions = downward_rays(mesh, 20_000)
    t_i, prim_i = renderers["bvh"].prepare(mesh).intersect(origins, directions)
    t_f, prim_f = renderers["flat"].prepare(flat).intersect(origins, directions)
    both = np.isfinite(t_i) & np.isfinite(t_f)
    # Flattening rounds each vertex once more than moving the ray does, so a ray through an
    # edge may take the neighbour, or slip past a twig's silhouette; nothing more.
    assert (np.isfinite(t_i) == np.isfinite(t_f)).mean() > 0.999
    assert both.mean() > 0.5
    np.testing.assert_allclose(t_i[both], t_f[both], rtol=1e-5)
    assert (prim_i[both] == prim_f[both]).mean() > 0.99
    # The index is into flatten()'s triangles: the object ids agree with the instance.
    t, inst, local = renderers["bvh"].prepare(mesh).intersect_instances(origins, directions)
    hit = inst >= 0
    assert (flat.object_ids[prim_i[hit]] == inst[hit]).all()


def test_identity_instances_render_the_same_bytes_as_the_flat_bvh(renderers):
    forest = Forest.generate(12, bounds=((-15, -15), (15, 15)), seed=2, iterations=100)
    mesh = forest.to_mesh()
    ranges = mesh.object_ranges()
    prototypes = [assemble([(mesh.triangles[a:b], mesh.material_ids[a:b], np.zeros(b - a, np.int32),
                             mesh.normals[a:b], mesh.uvs[a:b])], mesh.materials, n_objects=1)
                  for a, b in zip(ranges[:-1], ranges[1:])]
    identity = np.broadcast_to(np.eye(3, 4), (len(prototypes), 3, 4))
    instanced = InstancedMesh(prototypes, np.arange(len(prototypes)), identity, mesh.materials)
    camera = Camera((0, 18, 40), (0, 5, 0), fov_deg=45)
    images = [renderers[accel].render(Scene(m, camera=camera, width=160, height=90))
              for accel, m in (("flat", mesh), ("bvh", mesh), ("bvh", instanced), ("spheres", instanced))]
    for image in images[1:]:
        np.testing.assert_array_equal(images[0], image)


def test_a_mesh_is_traced_as_one_tree_and_hits_name_their_objects(renderers):
    """A Mesh's objects are each placed once where they are: the TLAS links straight into their
    BLASes, entered through one identity instance, and every hit still names its object."""
    mesh = Forest.generate(12, bounds=((-15, -15), (15, 15)), seed=2, iterations=100).to_mesh()
    prepared = renderers["bvh"].prepare(mesh)
    assert prepared.root == ENTER_INSTANCE_0 and prepared.one_instance
    # From above onto the centres of random triangles: most of them the trees'.
    rng = np.random.default_rng(3)
    targets = mesh.triangles[rng.integers(0, len(mesh.triangles), 5000)].mean(axis=1)
    origins = (targets + rng.normal(0, 2, targets.shape) + [0, 40, 0]).astype(np.float32)
    directions = (targets - origins).astype(np.float32)
    _, inst, local = prepared.intersect_instances(origins, directions)
    _, prim = prepared.intersect(origins, directions)
    hit = inst >= 0
    assert hit.mean() > 0.5 and len(np.unique(inst[hit])) > 6
    assert (mesh.object_ids[prim[hit]] == inst[hit]).all()
    assert (mesh.object_ranges()[inst[hit]] + local[hit] == prim[hit]).all()


def test_rays_into_object_space_and_back(renderers):
    # A unit box turned, stretched and moved: hits at the world-space distances, the
    # direction not renormalised.
    proto = box_prototype()
    a = np.array([[0.0, 0.0, 3.0], [0.0, 2.0, 0.0], [-1.5, 0.0, 0.0]])   # a turn with stretch
    transform = np.concatenate([a, [[10.0], [1.0], [-4.0]]], axis=1)[None]
    mesh = InstancedMesh([proto], [0], transform, MATERIALS)
    prepared = renderers["bvh"].prepare(mesh)
    # The box spans x in [-0.5, 0.5], y in [0, 2], z in [-0.5, 0.5]; world x = 3 z + 10,
    # y = 2 y + 1, z = -1.5 x - 4: so world x in [8.5, 11.5], y in [1, 5], z in [-4.75, -3.25].
    origins = np.array([[10.0, 100.0, -4.0], [0.0, 3.0, -4.0], [10.0, 3.0, 20.0]], np.float32)
    directions = np.array([[0, -2, 0], [1, 0, 0], [0, 0, -0.5]], np.float32)
    t, inst, prim = prepared.intersect_instances(origins, directions)
    np.testing.assert_allclose(t, [47.5, 8.5, 46.5], rtol=1e-6)
    assert (inst == 0).all() and (prim >= 0).all()
    flat_t, _ = renderers["flat"].prepare(mesh.flatten()).intersect(origins, directions)
    np.testing.assert_allclose(t, flat_t, rtol=1e-6)
    # Shading turns the normal back into world space: the lit side of the moved box is as
    # bright as the flattened box's.
    camera = Camera((20, 12, 8), (10, 3, -4), fov_deg=35)
    lights = [SunLight((-0.5, -1.0, -0.3))]
    moved = renderers["bvh"].render(Scene(mesh, camera=camera, lights=lights, width=96, height=64))
    flat = renderers["flat"].render(Scene(mesh.flatten(), camera=camera, lights=lights,
                                          width=96, height=64))
    assert (np.abs(moved.astype(int) - flat).max(axis=2) > 2).mean() < 0.01


def test_one_instance_and_a_hundred_thousand(renderers):
    proto = box_prototype()
    one = InstancedMesh([proto], [0], yaw_scale_transforms(np.array([[5.0, 0.0, 5.0]]),
                                                           np.array([0.3]), np.array([2.0])), MATERIALS)
    t, prim = renderers["bvh"].prepare(one).intersect(np.array([[5, 50, 5]], np.float32),
                                                     np.array([[0, -1, 0]], np.float32))
    assert t[0] == pytest.approx(46.0) and prim[0] >= 0

    # 100,000 boxes on a 400 x 250 grid, each turned and scaled its own way; a ray down onto
    # every box's centre meets that box's top at height 2 * scale.
    n = 100_000
    j, i = np.divmod(np.arange(n), 400)
    sites = np.column_stack([4.0 * i, np.zeros(n), 4.0 * j])
    rng = np.random.default_rng(3)
    scale = rng.uniform(0.5, 1.5, n)
    many = InstancedMesh([proto], np.zeros(n, np.int32),
                         yaw_scale_transforms(sites, rng.uniform(0, 2 * np.pi, n), scale), MATERIALS)
    origins = (sites + [0.0, 10.0, 0.0]).astype(np.float32)
    down = np.broadcast_to(np.float32([0, -1, 0]), origins.shape)
    for accel in ("bvh", "flat"):
        t, inst, _ = renderers[accel].prepare(many).intersect_instances(origins, down)
        np.testing.assert_array_equal(inst, np.arange(n))
        np.testing.assert_allclose(t, 10.0 - 2.0 * scale, rtol=1e-5)


def test_prototypes_without_leaves_or_triangles(renderers):
    bare = Forest.generate(30, seed=4, iterations=80, prototypes=3, preset="bare").to_mesh()
    assert all(LEAF not in p.material_ids for p in bare.prototypes)
    empty = assemble([(np.zeros((0, 3, 3), np.float32), BARK, np.zeros(0, np.int32))], MATERIALS,
                     n_objects=1)
    ground = assemble([(np.array([[[-9, 0, -9], [9, 0, 9], [9, 0, -9]]], np.float32), GROUND,
                        np.zeros(1, np.int32))], MATERIALS)
    mesh = InstancedMesh([empty, ground], [0, 0, 1], np.broadcast_to(np.eye(3, 4), (3, 3, 4)),
                         MATERIALS)
    o, d = np.float32([[5, 5, -5], [-5, 5, 5]]), np.float32([[0, -1, 0], [0, -1, 0]])
    for accel, r in renderers.items():
        t, inst, _ = r.prepare(mesh).intersect_instances(o, d)
        assert t.tolist() == [5.0, np.inf] and inst.tolist() == [2, -1], accel


@pytest.mark.filterwarnings("ignore:PoCL 3 runs sub-devices")
def test_images_agree_across_modes_and_work_group_sizes(renderers, instanced_forest):
    scene = Scene(instanced_forest, width=120, height=68, spp=2)
    reference = renderers["bvh"].render(scene)
    np.testing.assert_array_equal(reference, renderers["spheres"].render(scene))
    for options in ({"work_group_size": 1}, {"work_group_size": 13, "compute_units": 1}):
        np.testing.assert_array_equal(reference, Renderer(**options).render(scene))
    assert len(np.unique(reference.reshape(-1, 3), axis=0)) > 500


@pytest.mark.parametrize("merge_triangles, built", [(accels.MERGE_TRIANGLES, 2), (0, 9)])
def test_a_changed_tree_rebuilds_only_its_blas(monkeypatch, merge_triangles, built):
    """A small forest's trees make one BLAS (merge_objects), the ground another; past
    MERGE_TRIANGLES each tree has its own. Either way a changed tree rebuilds only the BLAS
    that holds it, and the pictures are the same bytes."""
    monkeypatch.setattr(accels, "MERGE_TRIANGLES", merge_triangles)
    forest = Forest.generate(8, bounds=((-12, -12), (12, 12)), seed=6, iterations=70)
    mesh = forest.to_mesh()
    camera = Camera((0, 15, 30), (0, 4, 0))
    renderer = Renderer()
    still, stats = renderer.render(Scene(mesh, camera=camera, width=64, height=40), stats=True)
    assert stats["blases built"] == built             # the trees (one or eight) and the ground
    ranges = mesh.object_ranges()
    moved = mesh.triangles.copy()
    moved[ranges[3]:ranges[4]] += np.float32([0.0, 0.5, 0.0])   # tree 3 lifted
    changed = Mesh(moved, mesh.material_ids, mesh.object_ids, mesh.spheres, mesh.materials,
                   bottom_up_objects=mesh.bottom_up_objects)
    scene = Scene(changed, camera=camera, width=64, height=40)
    image, stats = renderer.render(scene, stats=True)
    assert stats["blases built"] == 1
    np.testing.assert_array_equal(image, Renderer().render(scene))
    monkeypatch.setattr(accels, "MERGE_TRIANGLES", accels.MERGE_TRIANGLES if merge_triangles == 0 else 0)
    np.testing.assert_array_equal(still, Renderer().render(Scene(mesh, camera=camera, width=64,
                                                                 height=40)))


def test_merged_objects_keep_the_ground_apart_and_the_hits(monkeypatch):
    """Merging joins the runs between bottom-up objects only, and the hits (t and the
    scene-wide triangle) are those of a BLAS per object."""
    forest = Forest.generate(6, bounds=((-10, -10), (10, 10)), seed=3, iterations=50)
    mesh = forest.to_mesh()
    layout = accels.Layout.of(mesh)
    merged = accels.merge_objects(layout)
    ground = sorted(mesh.bottom_up_objects)
    assert len(ground) == 1 and layout.bottom_up.sum() == merged.bottom_up.sum() == 1
    assert len(merged.ranges) == 3 and merged.placed_once
    g = ground[0]
    assert (layout.ranges[g], layout.ranges[g + 1]) in zip(merged.ranges[:-1], merged.ranges[1:])
    rng = np.random.default_rng(4)
    origins = rng.uniform([-10, 0.5, -10], [10, 12, 10], (4000, 3)).astype(np.float32)
    directions = rng.normal(size=(4000, 3)).astype(np.float32)
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    t, prim = Renderer().prepare(mesh).intersect(origins, directions)
    monkeypatch.setattr(accels, "MERGE_TRIANGLES", 0)
    t0, prim0 = Renderer().prepare(mesh).intersect(origins, directions)
    assert (prim >= 0).mean() > 0.5
    np.testing.assert_array_equal(t, t0)
    np.testing.assert_array_equal(prim, prim0)


def test_grow_grows_the_prototypes_and_every_instance_follows():
    forest = Forest.generate(40, seed=1, iterations=40, prototypes=5)
    before = forest.to_mesh()
    forest.grow(iterations=30)
    after = forest.to_mesh()
    np.testing.assert_array_equal(before.transforms, after.transforms)
    np.testing.assert_array_equal(before.prototype_ids, after.prototype_ids)
    assert (after.triangle_counts()[:-1] > before.triangle_counts()[:-1]).all()
    assert forest.n_prototypes == 5 and forest.n_branches == sum(len(s.branches) for s in forest.stands)


def test_instances_stand_on_the_terrain_turned_and_scaled(instanced_forest):
    f = instanced_forest
    m = f.transforms
    np.testing.assert_allclose(m[:, :, 3], f.positions)
    np.testing.assert_allclose(f.positions[:, 1], f.terrain.height(f.positions[:, 0], f.positions[:, 2]))
    scale = np.linalg.norm(m[:, :, 0], axis=1)
    # A turn about the vertical times a uniform scale within the variation's +-40% * 0.2.
    np.testing.assert_allclose(m[:, 1, 1], scale)
    np.testing.assert_allclose(m[:, :, :3] @ np.swapaxes(m[:, :, :3], 1, 2),
                               scale[:, None, None] ** 2 * np.eye(3), atol=1e-12)
    assert (np.abs(scale - 1) <= 0.08 + 1e-12).all() and scale.std() > 0.01
    assert len(np.unique(f.prototype_of)) == 4


@pytest.mark.parametrize("make, names", [
    (lambda: Forest.generate(10, prototypes=0), "prototypes"),
    (lambda: Forest.generate(10, preset={"oak": 0.0, "birch": 0.0}), "sum to 0"),
    (lambda: Forest.generate(10, preset={"oak": -1.0}), "share of 'oak'"),
    (lambda: Forest.generate(10, preset={"palm": 1.0}), "preset must be one of"),
    (lambda: Forest.generate(10, preset="oak:x"), "share must be a number"),
    (lambda: Forest.generate(10, preset={"oak": 1, "birch": 1}, prototypes=1), "at least the number"),
    (lambda: InstancedMesh([box_prototype()], [0], [[[np.nan] * 4] * 3], MATERIALS), "finite"),
    (lambda: InstancedMesh([box_prototype()], [0], np.zeros((1, 3, 4)), MATERIALS), "invertible"),
    (lambda: InstancedMesh([box_prototype()], [1], np.eye(3, 4)[None], MATERIALS), "prototype_ids"),
    (lambda: InstancedMesh([box_prototype()], [0, 0], np.eye(3, 4)[None], MATERIALS), "shape"),
])
def test_bad_input_is_a_clear_error(make, names):
    with pytest.raises(ValueError, match=names):
        make()


def test_flatten_refuses_what_would_not_fit():
    n = 200
    many = InstancedMesh([box_prototype()], np.zeros(n, np.int32),
                         np.broadcast_to(np.eye(3, 4), (n, 3, 4)), MATERIALS)
    with pytest.raises(MemoryError, match="flattening 200 instances"):
        many.flatten(limit=1000)


def test_glb_of_an_instanced_forest_grows_with_the_prototypes(tmp_path):
    sizes = {}
    for n in (200, 2000):
        forest = Forest.generate(n, bounds=((-150, -150), (150, 150)), seed=3, iterations=60,
                                 prototypes=4)
        mesh = forest.to_mesh()
        path = forest.export(tmp_path / f"f{n}.glb")
        sizes[n] = (tmp_path / f"f{n}.glb").stat().st_size, mesh.n_triangles / n
        scene = trimesh.load(path)
        faces = sum(len(scene.geometry[scene.graph[node][1]].faces)
                    for node in scene.graph.nodes_geometry)
        assert faces == mesh.n_triangles
        assert len(scene.geometry) <= 2 * 4 + 1          # bark and leaves per prototype, ground
        tree = scene.graph.get("tree_0007")[0]
        np.testing.assert_allclose(tree[:3], mesh.transforms[7], atol=1e-6)
    # Each further tree costs its nodes' few hundred bytes, not its triangles (12 bytes or
    # more each, flattened).
    per_tree = (sizes[2000][0] - sizes[200][0]) / 1800
    assert per_tree < 400 and 12 * sizes[2000][1] > 10 * per_tree


@pytest.mark.parametrize("ext", [".ply", ".obj"])
def test_obj_and_ply_flatten_an_instanced_forest(tmp_path, ext):
    forest = Forest.generate(30, seed=8, iterations=50, prototypes=3, bounds=((-20, -20), (20, 20)))
    mesh = forest.to_mesh()
    loaded = trimesh.load(forest.export(tmp_path / f"f{ext}"), force="mesh", process=False)
    assert len(loaded.faces) == mesh.n_triangles
    np.testing.assert_allclose(loaded.bounds, [mesh.flatten().triangles.reshape(-1, 3).min(axis=0),
                                               mesh.flatten().triangles.reshape(-1, 3).max(axis=0)],
                               atol=1e-4)


def test_prototypes_sliced_from_one_mesh_are_read_where_they_lie(renderers, monkeypatch):
    """Unique trees with a surround round them are each a slice of one Mesh: Layout reads their
    triangles in place (one run of Runs, no copy), a batch across prototypes is that run's
    slice, and separate prototypes give the same values copied. Every way renders the Mesh's
    bytes, batches cut across prototypes and leaf outlines marked a few blocks at a time too."""
    mesh = Forest.generate(12, bounds=((-15, -15), (15, 15)), seed=2, iterations=100).to_mesh()
    ranges = mesh.object_ranges()
    spans = list(zip(ranges[:-1], ranges[1:]))
    sliced = [Mesh(mesh.triangles[a:b], mesh.material_ids[a:b], np.zeros(b - a, np.int32),
                   mesh.spheres[k:k + 1], mesh.materials, normals=mesh.normals[a:b], uvs=mesh.uvs[a:b])
              for k, (a, b) in enumerate(spans)]
    own = [assemble([(mesh.triangles[a:b], mesh.material_ids[a:b], np.zeros(b - a, np.int32),
                      mesh.normals[a:b], mesh.uvs[a:b])], mesh.materials, n_objects=1) for a, b in spans]
    identity = np.broadcast_to(np.eye(3, 4), (len(spans), 3, 4))
    meshes = {name: InstancedMesh(p, np.arange(len(p)), identity, mesh.materials)
              for name, p in (("sliced", sliced), ("own", own))}
    runs = {name: accels.Layout.of(m).triangles for name, m in meshes.items()}
    assert len(runs["sliced"].runs) == 1 and np.shares_memory(runs["sliced"].runs[0], mesh.triangles)
    assert len(runs["own"].runs) == len(spans)
    across = slice(int(ranges[2]) + 5, int(ranges[4]) - 5)
    for r in runs.values():
        np.testing.assert_array_equal(np.asarray(r), mesh.triangles)
        np.testing.assert_array_equal(r[across], mesh.triangles[across])
    camera = Camera((0, 18, 40), (0, 5, 0), fov_deg=45)
    reference = renderers["bvh"].render(Scene(mesh, camera=camera, width=160, height=90))
    monkeypatch.setattr(accels, "BATCH_TRIANGLES", int(ranges[3]))     # batches of a few trees
    monkeypatch.setattr(accels, "MARK_BLOCKS", 7)
    for m in meshes.values():
        image = Renderer().render(Scene(m, camera=camera, width=160, height=90))
        np.testing.assert_array_equal(reference, image)


def test_walk_counts_count_the_instances_entered(renderers):
    """Rays through a row of instanced boxes enter instances: none where a ray passes every
    instance's world box, at least one where it hits, and the hits are the queries'."""
    transforms = np.tile(np.eye(3, 4, dtype=np.float32), (5, 1, 1))
    transforms[:, 0, 3] = np.arange(5) * 10.0
    mesh = InstancedMesh([box_prototype()], np.zeros(5, np.int32), transforms, MATERIALS)
    origins = np.array([[20, 1, 50], [20, 100, 50], [-10, 1, 0]], np.float32)
    directions = np.array([[0, 0, -1], [0, 0, -1], [1, 0, 0]], np.float32)
    prepared = renderers["bvh"].prepare(mesh)
    counts = prepared.walk_counts(origins, directions)
    t, _ = prepared.intersect(origins, directions)
    np.testing.assert_array_equal(counts["t"], t)
    assert counts["hit"].tolist() == [True, False, True]
    assert counts["instances"][0] >= 1 and counts["instances"][2] >= 1
    assert counts["instances"][1] == 0 and counts["leaves"][1] == 0



def test_the_tlas_enters_each_instance_at_its_blas_root(instanced_forest):
    """A TLAS leaf per instance, entering its prototype's BLAS at the root: opening the BLASes'
    upper nodes into the TLAS (re-braiding) traced every instanced scene measured slower."""
    mesh = instanced_forest.to_mesh()
    prepared = Renderer().prepare(mesh)
    entries = np.sort(prepared._records["entry"])
    assert len(entries) == mesh.n_instances
    # The prototypes' BLASes lie one after another, each from its root on.
    roots = np.unique(entries)
    assert len(roots) == len(mesh.prototypes) and roots[0] == 0


def test_packets_through_instances_find_each_rays_own_hit(renderers, instanced_forest):
    """Packets walk both levels (kernels/packet.cl): each lane's ray into each instance's
    object space, ties between instances to the smaller instance number, as each ray's own
    walk; turned and scaled trees, boxes placed twice in one place, and identity instances
    (a TLAS whose instances do not move)."""
    mesh = instanced_forest.to_mesh()
    proto = box_prototype()
    turned = yaw_scale_transforms(np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.7, 0.0, 0.2]]),
                                  np.array([0.4, 0.4, 1.1]), np.array([1.0, 1.0, 1.3]))
    twice = InstancedMesh([proto], [0, 0, 0], turned, MATERIALS)
    still = InstancedMesh([proto, box_prototype(LEAF)], [0, 1, 0],
                          np.array([np.eye(3, 4)] * 3), MATERIALS)
    rng = np.random.default_rng(8)
    bvh = renderers["bvh"]
    other_width = [Renderer(packet_width=w) for w in PACKET_WIDTHS if w != bvh.packet_width]
    for geometry, eye in ((mesh, (0.0, 25.0, 45.0)), (twice, (3.0, 1.5, 6.0)), (still, (2.0, 1.0, 5.0))):
        prepared = bvh.prepare(geometry)
        assert prepared.packets_apply and not prepared.one_instance
        # Fans of eight from one eye, as a camera's neighbouring pixels, and scattered rays.
        look = (-np.asarray(eye) + rng.normal(scale=0.3, size=(400, 1, 3))
                + np.linspace(0, 0.03, 8)[None, :, None]).reshape(-1, 3)
        origins = np.concatenate([np.broadcast_to(eye, look.shape),
                                  rng.normal(scale=2, size=(1001, 3)) + eye]).astype(np.float32)
        directions = np.concatenate([look, rng.normal(size=(1001, 3))]).astype(np.float32)
        t, inst, prim = prepared.intersect_instances(origins, directions)
        assert (prim >= 0).mean() > 0.2
        for packed in [prepared] + [r.prepare(geometry) for r in other_width]:
            t_packets, prim_packets = packed.intersect(origins, directions, coherent=True)
            np.testing.assert_array_equal(t_packets, t)
            np.testing.assert_array_equal(prim_packets, prepared.intersect(origins, directions)[1])
        if geometry is twice:       # the two boxes in one place tie: the first instance wins
            assert (inst == 0).any() and not (inst == 1).any() and (inst == 2).any()
    # Pictures of the instanced forest, its camera rays in packets of either width or not: the
    # same bytes.
    scene = Scene(mesh, width=83, height=45, spp=2)
    single, single_layers = Renderer(packets=False).render(scene, aovs=("depth", "instance"))
    for r in [bvh, *other_width]:
        image, layers = r.render(scene, aovs=("depth", "instance"))
        np.testing.assert_array_equal(image, single)
        for name in layers:
            np.testing.assert_array_equal(layers[name], single_layers[name])
