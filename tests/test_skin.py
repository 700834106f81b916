"""Posing a forest in the wind on the device (geometry/skin.py, kernels/skin.cl, Refit.skin): a
Posed frame's triangles as the device poses them are the host's (model/wind.py skinned), the
bark's bit for bit and the leaf cards' within the rounding of float32 sines, and so are their
normals; an instanced forest's posed variants and its still parts land where its prototypes
are numbered; a frame's picture is the same bytes whether it follows another frame or is
rendered alone, for every work-group size and compute-unit count; the accel modes that cannot
pose on the device take the host's triangles."""

import dataclasses

import numpy as np
import pytest

import forestcl
from forestcl import Renderer, Scene
from forestcl.geometry.mesh import decode_normals, flat_normals
from forestcl.geometry.skin import Posed
from forestcl.trace.layout import BLOCK_CUTOUT, BLOCK_PRIM_ROW
from forestcl.trace.render import Accel

GALE = forestcl.Wind(25.0, gusts=0.5, turbulence=0.5)


@pytest.fixture(scope="module")
def forest():
    return forestcl.Forest.generate(5, bounds=((-10, -10), (10, 10)), seed=3)


@pytest.fixture(scope="module")
def instanced():
    return forestcl.Forest.generate(24, bounds=((-20, -20), (20, 20)), prototypes=3, seed=5)


def device_frame(accel: Accel, n: int) -> np.ndarray:
    """float32 (n, 3, 3): the triangles the accel's blocks hold, by their number."""
    _, blocks = accel.bvh_arrays()
    prims = blocks[:, BLOCK_PRIM_ROW].view(np.int32)
    used = prims >= 0
    out = np.full((n, 9), np.nan, np.float32)
    out[prims[used] & ~BLOCK_CUTOUT] = blocks[:, :BLOCK_PRIM_ROW].transpose(0, 2, 1)[used]
    return out.reshape(n, 3, 3)


def card_rows(skin) -> np.ndarray:
    return np.sort(np.concatenate([skin.card_row, skin.card_row + 1]))


def test_the_device_poses_a_forest_as_the_host_does(forest, renderer):
    posed = forest.posed(GALE, 10.0)
    assert isinstance(posed, Posed)
    host, still = posed.mesh(), forest.to_mesh()
    accel = Accel(renderer, still, shading=True, moving=True)
    assert accel.refit(posed)
    got = device_frame(accel, len(still.triangles))
    bark, cards = posed.skin.bark_rows, card_rows(posed.skin)
    assert len(bark) + len(cards) == len(still.triangles)
    np.testing.assert_array_equal(got[bark], host.triangles[bark])
    np.testing.assert_allclose(got[cards], host.triangles[cards], rtol=0, atol=3e-5)
    assert np.abs(got - still.triangles).max() > 0.05       # and it moved
    codes = renderer.download(np.empty((len(still.triangles), 3), np.uint32), accel.normals)
    np.testing.assert_array_equal(codes[bark], still.normals[bark])
    cosine = np.sum(decode_normals(codes[cards]) * decode_normals(host.normals[cards]), axis=-1)
    assert np.degrees(np.arccos(np.clip(cosine, -1, 1))).max() < 0.1
    # the leaves' normals turned with them
    turned = np.sum(decode_normals(codes[cards]) * decode_normals(still.normals[cards]), axis=-1)
    assert np.degrees(np.arccos(np.clip(turned, -1, 1))).max() > 5.0


def test_an_instanced_forest_poses_its_variants_where_its_prototypes_are_numbered(instanced, renderer):
    posed = instanced.posed(forestcl.Wind(15.0), 2.0)
    host = posed.mesh()
    accel = renderer.prepare(posed.geometry)
    assert accel.refit(posed)
    want = np.concatenate([p.triangles for p in host.prototypes])
    got = device_frame(accel, len(want))
    first = np.cumsum([0] + [len(p.triangles) for p in host.prototypes])
    skinned = [k for k, part in enumerate(posed.parts) if part is not None]
    assert len(skinned) == 3 * forestcl.model.wind.MOMENTS
    for k in range(len(host.prototypes)):
        a, b = first[k], first[k + 1]
        np.testing.assert_allclose(got[a:b], want[a:b], rtol=0, atol=3e-5)
        if k not in skinned:        # the ground: as it is
            np.testing.assert_array_equal(got[a:b], want[a:b])
    # each moment of a prototype its own pose
    assert np.abs(got[first[0]:first[1]] - got[first[1]:first[2]]).max() > 0.01


@pytest.mark.parametrize("which", ("forest", "instanced"))
def test_a_frame_is_the_same_bytes_alone_after_another_and_for_every_work_group(which, request):
    forest = request.getfixturevalue(which)
    camera = Scene(forest.to_mesh(), width=96, height=64).camera
    frame = lambda t: Scene(forest.posed(GALE, t), camera=camera, width=96, height=64)
    alone = Renderer().render(frame(10.5))
    following = Renderer()
    following.render(frame(10.0))
    pictures = [following.render(frame(10.5)),
                Renderer(work_group_size=16, compute_units=1).render(frame(10.5))]
    for picture in pictures:
        np.testing.assert_array_equal(picture, alone)
    still = Renderer().render(Scene(forest.to_mesh(), camera=camera, width=96, height=64))
    assert (still != alone).any(axis=2).mean() > 0.01


@pytest.mark.parametrize("mode", ("flat", "spheres"))
def test_modes_that_cannot_pose_on_the_device_take_the_hosts_triangles(mode, forest):
    camera = Scene(forest.to_mesh(), width=96, height=64).camera
    posed = forest.posed(GALE, 10.0)
    got = Renderer(accel=mode).render(Scene(posed, camera=camera, width=96, height=64))
    on_device = Renderer().render(Scene(posed, camera=camera, width=96, height=64))
    # the same picture but for the last bits of the leaves' sines
    assert (got != on_device).any(axis=2).mean() < 0.05
    assert np.abs(got.astype(int) - on_device).max() <= 16


def test_a_skirt_is_carried_as_its_bones_carry_it(instanced):
    posed = instanced.posed(forestcl.Wind(15.0), 2.0)
    host = posed.mesh()
    skin = posed.skin
    k, first = posed.parts[0]
    corners = 3 * first + np.arange(3 * len(host.prototypes[0].triangles))
    carried = skin.carried(corners, posed.bones[k])
    exact = host.prototypes[0].triangles.reshape(-1, 3).astype(np.float64)
    on_cards = skin.corner_bones[corners] >= 0
    bark = np.isin(corners // 3, skin.bark_rows)
    np.testing.assert_allclose(carried[bark], exact[bark], atol=1e-5)
    # a card's corners without its flutter: within its reach
    assert np.abs(carried[on_cards & ~bark] - exact[on_cards & ~bark]).max() < 0.1


def test_a_posed_frame_needs_a_part_per_prototype(forest):
    posed = forest.posed(GALE, 1.0)
    with pytest.raises(ValueError, match="a part per prototype"):
        Posed(posed.geometry, ((0, 0), None), posed.skin, posed.bones, posed.flutter, posed.host)


def test_no_wind_gives_the_still_mesh(forest):
    assert forest.posed(forestcl.Wind(0.0), 3.0) is forest.to_mesh(wind=forestcl.Wind(0.0))


def test_the_bark_keeps_its_normals_after_a_frame_that_changed_them(forest, renderer):
    still = forest.to_mesh()
    accel = Accel(renderer, still, shading=True, moving=True)
    assert accel.refit(forest.posed(GALE, 1.0))
    flat = dataclasses.replace(still, normals=flat_normals(still.triangles))
    assert accel.refit(flat)          # a frame of the same structure with normals of its own
    posed = forest.posed(GALE, 2.0)
    assert accel.refit(posed)
    codes = renderer.download(np.empty((len(still.triangles), 3), np.uint32), accel.normals)
    bark = posed.skin.bark_rows
    np.testing.assert_array_equal(codes[bark], still.normals[bark])
    assert not np.array_equal(flat.normals[bark], still.normals[bark])
