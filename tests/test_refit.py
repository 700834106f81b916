"""Refitting an accel to a forest posed in the wind (trace/refit.py, kernels/refit.cl): the same
hits and pictures as a fresh build of the posed forest, in every accel mode; boxes that hold
what they bound; a rebuild where the structure changes or the refit's quality falls; the same
bytes for every work-group size and compute-unit count."""

import dataclasses

import numpy as np
import pytest

import forestcl
from forestcl import Renderer
from forestcl.trace.layout import BLOCK_CUTOUT, BLOCK_PRIM_ROW, NODE_CHILD_ROW
from forestcl.trace.bvh import leaf_span
from forestcl.trace.refit import REBUILD_COST

MODES = ("bvh", "flat", "spheres")


@pytest.fixture(scope="module")
def forest():
    return forestcl.Forest.generate(5, bounds=((-10, -10), (10, 10)), seed=3)


@pytest.fixture(scope="module")
def frames(forest):
    """The still forest and two moments of a gale, 10 s in and a frame later."""
    wind = forestcl.Wind(25.0, gusts=0.5, turbulence=0.5)
    return [forest.to_mesh()] + [forest.to_mesh(wind=wind, time=10.0 + k / 24) for k in range(2)]


@pytest.fixture(scope="module")
def instanced():
    """Three frames of an instanced forest in the wind (the first sets the structure: posed
    variants of each prototype), the last with its instances moved and turned as well."""
    forest = forestcl.Forest.generate(24, bounds=((-20, -20), (20, 20)), prototypes=3, seed=5)
    wind = forestcl.Wind(15.0)
    meshes = [forest.to_mesh(wind=wind, time=2.0 + k / 24) for k in range(3)]
    last = meshes[-1]
    turn = np.radians(20.0 * np.arange(last.n_instances))
    rotation = np.zeros((last.n_instances, 3, 3))
    rotation[:, 0, 0], rotation[:, 0, 2] = np.cos(turn), np.sin(turn)
    rotation[:, 2, 0], rotation[:, 2, 2] = -np.sin(turn), np.cos(turn)
    rotation[:, 1, 1] = 1.0
    moved = last.transforms.astype(np.float64).copy()
    moved[:-1, :, :3] = rotation[:-1] @ moved[:-1, :, :3]     # the ground (last) stays
    moved[:-1, :, 3] += [1.5, 0.0, -2.0]
    meshes[-1] = dataclasses.replace(last, transforms=moved.astype(np.float32))
    return meshes


def rays(mesh, n=6000, seed=0):
    """Rays from above and around the scene's trees (all but its last object, the ground),
    aimed at them and across them."""
    flat = mesh.flatten() if hasattr(mesh, "flatten") else mesh
    tris = flat.triangles[:flat.object_ranges()[-2]]
    lo, hi = tris.reshape(-1, 3).min(axis=0), tris.reshape(-1, 3).max(axis=0)
    rng = np.random.default_rng(seed)
    origins = rng.uniform(lo, hi, (n, 3)).astype(np.float32)
    origins[: n // 2, 1] = hi[1] + 1.0
    targets = rng.uniform(lo, hi, (n, 3)).astype(np.float32)
    return origins, (targets - origins).astype(np.float32)


@pytest.mark.parametrize("mode", MODES)
def test_a_refit_hits_what_a_fresh_build_of_the_posed_forest_hits(mode, frames):
    renderer = Renderer(accel=mode)
    accel = renderer.prepare(frames[0], moving=True)
    for posed in frames[1:]:
        assert accel.refit(posed)
        origins, directions = rays(posed)
        fresh = renderer.prepare(posed)
        t, prim = accel.intersect(origins, directions)
        t_fresh, prim_fresh = fresh.intersect(origins, directions)
        assert (prim >= 0).mean() > 0.3
        np.testing.assert_array_equal(prim, prim_fresh)
        np.testing.assert_array_equal(t, t_fresh)
        # and not what the still forest hits
        assert (renderer.prepare(frames[0]).intersect(origins, directions)[1] != prim).mean() > 0.01


@pytest.mark.parametrize("mode", MODES)
def test_a_refit_of_an_instanced_forest_follows_its_prototypes_and_its_instances(mode, instanced):
    renderer = Renderer(accel=mode)
    accel = renderer.prepare(instanced[0])
    for posed in instanced[1:]:
        assert accel.refit(posed)
        origins, directions = rays(posed)
        got = accel.intersect_instances(origins, directions)
        want = renderer.prepare(posed).intersect_instances(origins, directions)
        assert (got[1] >= 0).mean() > 0.3
        for a, b in zip(got, want):
            np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("mode", ("bvh", "flat"))
def test_the_refit_boxes_hold_their_children_and_the_blocks_the_new_triangles(mode, frames):
    accel = Renderer(accel=mode).prepare(frames[0], moving=True)
    posed = frames[2]
    assert accel.refit(posed)
    nodes, blocks = accel.bvh_arrays()
    prims = blocks[:, BLOCK_PRIM_ROW].view(np.int32)
    used = prims >= 0
    index = prims[used] & ~BLOCK_CUTOUT
    # every lane holds its triangle's new vertices, rows v0.xyz, v1.xyz, v2.xyz
    np.testing.assert_array_equal(blocks[:, :BLOCK_PRIM_ROW].transpose(0, 2, 1)[used],
                                  posed.triangles[index].reshape(-1, 9))
    assert not np.array_equal(posed.triangles[index], frames[0].triangles[index])
    lo, hi = nodes[:, 0:6:2], nodes[:, 1:6:2]              # (N, 3, NODE_WIDTH)
    present = np.isfinite(lo[:, 0])
    links = nodes[:, NODE_CHILD_ROW].view(np.int32)
    checked = 0
    for node, slot in zip(*np.nonzero(present)):
        link = links[node, slot]
        if link >= 0:
            shown = present[link]
            inner_lo, inner_hi = lo[link][:, shown].min(axis=1), hi[link][:, shown].max(axis=1)
        else:
            first, count = leaf_span(np.array(~link))
            lanes = blocks[first:first + count]
            ok = lanes[:, BLOCK_PRIM_ROW].view(np.int32) >= 0
            vertices = lanes[:, :BLOCK_PRIM_ROW].transpose(0, 2, 1)[ok].reshape(-1, 3)
            inner_lo, inner_hi = vertices.min(axis=0), vertices.max(axis=0)
        assert (lo[node, :, slot] <= inner_lo).all() and (inner_hi <= hi[node, :, slot]).all()
        checked += 1
    assert checked > 100


@pytest.mark.parametrize("mode", MODES)
def test_a_picture_of_a_refit_is_the_bytes_of_a_fresh_builds(mode, frames):
    renderer = Renderer(accel=mode)
    scene = forestcl.Scene(frames[0], width=96, height=54, spp=1, shading="flat")
    still = renderer.render(scene)
    smooth = forestcl.Scene(frames[2], width=96, height=54)
    for k, posed in enumerate(frames[1:]):
        scene.mesh = posed
        image, stats = renderer.render(scene, stats=True)
        if k == 0 and mode == "bvh":    # the still trees shared a BLAS: built again, each its
            assert stats["refit"] == 0 and stats["blases built"] == 5   # own (the ground cached)
        else:
            assert stats["refit"] > 0 and stats["blases built"] == 0
        np.testing.assert_array_equal(image, Renderer(accel=mode).render(scene))
        assert (image != still).any(axis=2).mean() > 0.01
    # with smooth shading, samples and shadows too (the leaves' normals are the posed ones)
    renderer.render(forestcl.Scene(frames[1], width=96, height=54))
    np.testing.assert_array_equal(renderer.render(smooth), Renderer(accel=mode).render(smooth))


def test_a_changed_structure_is_built_afresh(frames):
    renderer = Renderer()
    renderer.render(forestcl.Scene(frames[0], width=32, height=18))
    other = forestcl.Forest.generate(4, bounds=((-10, -10), (10, 10)), seed=3).to_mesh()
    assert not renderer.prepare(frames[0]).refit(other)
    _, stats = renderer.render(forestcl.Scene(other, width=32, height=18), stats=True)
    # built (its trees' BLASes are the first four of the five's, from the cache)
    assert stats["refit"] == 0 and stats["tlas build"] > 0


def test_a_refit_whose_quality_falls_is_built_afresh(frames):
    """The bark's and the ground's triangles shuffled within each object and material (the
    uvs left: only the leaves' outlines read them, for hits): the same structure, but the
    build's leaves now gather triangles from all over their trees."""
    still = frames[0]
    rng = np.random.default_rng(1)
    order = np.arange(len(still.triangles))
    groups = still.object_ids.astype(np.int64) * 1000 + still.material_ids
    whole = np.array([m.outline == "card" for m in still.materials])[still.material_ids]
    for g in np.unique(groups[whole]):
        members = np.flatnonzero(groups == g)
        order[members] = rng.permutation(members)
    shuffled = dataclasses.replace(still, triangles=still.triangles[order])
    renderer = Renderer()
    accel = renderer.prepare(still)
    assert not accel.refit(shuffled)
    assert accel.timings["refit cost"] > REBUILD_COST
    origins, directions = rays(still)     # right even so, only slower
    np.testing.assert_array_equal(accel.intersect(origins, directions)[1],
                                  renderer.prepare(shuffled).intersect(origins, directions)[1])
    renderer.render(forestcl.Scene(still, width=32, height=18))
    _, stats = renderer.render(forestcl.Scene(shuffled, width=32, height=18), stats=True)
    assert stats["blases built"] > 0


@pytest.mark.parametrize("mode, scene", [("bvh", "frames"), ("flat", "frames"), ("bvh", "instanced")])
def test_a_refit_is_the_same_bytes_for_every_work_group_size_and_compute_unit_count(mode, scene, request):
    meshes = request.getfixturevalue(scene)
    arrays = []
    for options in ({"work_group_size": 1}, {"work_group_size": 7}, {"compute_units": 1},
                    {"work_group_size": 64}):
        accel = Renderer(accel=mode, **options).prepare(meshes[0], moving=True)
        assert accel.refit(meshes[2])
        arrays.append(accel.bvh_arrays())
    for nodes, blocks in arrays[1:]:
        np.testing.assert_array_equal(nodes.view(np.uint32), arrays[0][0].view(np.uint32))
        np.testing.assert_array_equal(blocks.view(np.uint32), arrays[0][1].view(np.uint32))


def test_a_triangle_soup_refits_and_one_of_another_size_does_not(renderer, frames):
    still, posed = frames[0].triangles[:20000], frames[2].triangles[:20000]
    accel = renderer.prepare(still)
    assert accel.refit(posed)
    origins, directions = rays(frames[2])
    np.testing.assert_array_equal(accel.intersect(origins, directions)[1],
                                  renderer.prepare(posed).intersect(origins, directions)[1])
    assert not accel.refit(posed[:-1])
    with pytest.raises(ValueError, match="finite"):
        accel.refit(np.full_like(posed, np.nan))
