"""The bark as continuous tubes: shared rings at joints, a radius without jumps, smooth
normals, and trunk feet under the ground on slopes."""

import numpy as np
import pytest

from forestcl import Forest, Terrain
from forestcl.geometry.mesh import decode_normals
from forestcl.model.stand import FLARE_RINGS, Stand
from forestcl.params import BARK

BOUNDS = ((-30.0, -30.0), (30.0, 30.0))
# A band's triangles: (lo k, lo k + 1, hi k) and (hi k, lo k + 1, hi k + 1); slots of each ring.
LO_SLOTS = ((0, 0), (0, 1), (1, 1))
HI_SLOTS = ((0, 2), (1, 0), (1, 2))


@pytest.fixture(scope="module")
def forest():
    return Forest.generate(6, bounds=BOUNDS, seed=3, iterations=150)


@pytest.fixture(scope="module")
def tubes(forest):
    """The stand's tubes and its bark triangles band by band: (bands, 2 * segments, 3, 3)."""
    stand = forest.stands[0]
    rings, lo, hi, tree = stand.bark_tubes(*stand.spans())
    mesh = forest.to_mesh()
    segments = forest.params.ring_segments
    bands = mesh.triangles[mesh.material_ids == BARK].reshape(len(lo), 2 * segments, 3, 3)
    codes = mesh.normals[mesh.material_ids == BARK].reshape(len(lo), 2 * segments, 3)
    return stand, rings, lo, hi, bands, codes


def ring_points(bands, slots):
    """float32 (bands, 2 * segments * 3, 3): the points of one ring of each band, in its slots."""
    return np.concatenate([bands[:, t::2, v] for t, v in slots], axis=1)


def test_a_joint_ring_is_both_branches_ring(tubes):
    stand, _, lo, hi, bands, _ = tubes
    b = stand.branches
    band_of = np.full(len(b), -1)
    band_of[hi[hi < len(b)]] = np.flatnonzero(hi < len(b))
    # Children whose band starts at their parent's end ring: the continuing ones.
    child = np.flatnonzero((hi < len(b)) & (lo < len(b)))
    parent_band, child_band = band_of[lo[child]], child
    assert len(child) > len(b) // 4
    assert (b.parent[hi[child]] == lo[child]).all()
    ends = ring_points(bands[parent_band], HI_SLOTS)
    starts = ring_points(bands[child_band], LO_SLOTS)
    for e, s in zip(ends, starts):   # every end-ring vertex is a start-ring vertex, bit for bit
        assert set(map(bytes, e)) == set(map(bytes, s))
    # The continuing child is the thicker one where its sibling grew too.
    sibling = np.where(b.path[hi[child]] % 2 == 0, hi[child] + 1, hi[child] - 1)
    both = b.length[sibling] > 0
    assert both.any() and (b.area[hi[child]][both] >= b.area[sibling][both]).all()


def test_radius_has_no_jumps_along_a_tube(tubes):
    _, rings, lo, hi, bands, _ = tubes
    def radius(points, centre):
        return np.linalg.norm(points - centre[:, None].astype(np.float32), axis=2)
    r_lo = radius(ring_points(bands, LO_SLOTS), rings.centre[lo])
    r_hi = radius(ring_points(bands, HI_SLOTS), rings.centre[hi])
    # Each ring is round, and the same ring seen from either band has the same radius.
    for r, ring in ((r_lo, lo), (r_hi, hi)):
        np.testing.assert_allclose(r, np.broadcast_to(rings.radius[ring][:, None], r.shape),
                                   rtol=1e-4, atol=1e-5)
    following = np.flatnonzero(np.isin(lo, hi))
    before = np.searchsorted(np.sort(hi), lo[following])
    np.testing.assert_array_equal(r_lo[following].max(axis=1), r_hi[np.argsort(hi)[before]].max(axis=1))
    # Down every tube the radius only narrows (a tip by the taper, a joint by the pipe model).
    assert (r_hi.max(axis=1) <= r_lo.min(axis=1) * (1.0 + 1e-4)).all()


def test_tubes_do_not_twist(tubes, forest):
    # Round each band's axis, a vertex of its second ring sits half a segment past the
    # matching vertex of its first (the antiprism), give or take what the bend turns.
    _, rings, lo, hi, bands, _ = tubes
    segments = forest.params.ring_segments
    axis = rings.centre[hi] - rings.centre[lo]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    def radial(points, centre):
        d = points.astype(np.float64) - centre[:, None]
        return d - np.einsum("ijk,ik->ij", d, axis)[..., None] * axis[:, None]
    a = radial(bands[:, 0::2, 0], rings.centre[lo])     # first ring, vertex k
    b = radial(bands[:, 0::2, 2], rings.centre[hi])     # second ring, vertex k
    turn = np.arctan2(np.einsum("ijk,ijk->ij", np.cross(a, b), axis[:, None]),
                      np.einsum("ijk,ijk->ij", a, b))
    assert np.abs(turn - np.pi / segments).max() < 0.5 * np.pi / segments


def test_equal_positions_have_equal_normals(tubes):
    *_, bands, codes = tubes
    points = np.ascontiguousarray(bands.reshape(-1, 3)).view(np.dtype((np.void, 12))).ravel()
    codes = codes.ravel()
    order = np.argsort(points, kind="stable")
    same = points[order][1:] == points[order][:-1]
    assert same.sum() > len(points) // 2    # shared within bands, across them and at the seam
    np.testing.assert_array_equal(codes[order][1:][same], codes[order][:-1][same])


def test_normals_point_outwards(tubes):
    _, rings, lo, hi, bands, codes = tubes
    for slots, ring in ((LO_SLOTS, lo), (HI_SLOTS, hi)):
        points = ring_points(bands, slots).astype(np.float64)
        normals = decode_normals(np.concatenate([codes[:, t::2, v] for t, v in slots], axis=1))
        out = np.einsum("ijk,ijk->ij", normals, points - rings.centre[ring][:, None])
        assert (out > 0.0).all()


@pytest.mark.parametrize("prototypes", [None, 3])
def test_trunk_feet_are_under_a_hillside(prototypes):
    terrain = Terrain("hills", BOUNDS, seed=2)
    forest = Forest.generate(12, bounds=BOUNDS, seed=5, terrain=terrain, iterations=120,
                             prototypes=prototypes)
    slopes = terrain.slope(forest.positions[:, 0], forest.positions[:, 2])
    assert slopes.max() > 15.0
    mesh = forest.to_mesh()
    mesh = mesh.flatten() if prototypes else mesh
    segments = forest.params.ring_segments
    for tree in range(forest.n_trees):
        points = mesh.triangles[(mesh.object_ids == tree) & (mesh.material_ids == BARK)].reshape(-1, 3)
        foot = np.unique(points[np.argsort(points[:, 1], kind="stable")[:6 * segments]], axis=0)
        foot = foot[foot[:, 1] <= foot[:, 1].min() + 1e-3]      # the lowest ring
        assert len(foot) == segments
        assert (foot[:, 1] < terrain.height(foot[:, 0], foot[:, 2])).all()


def test_the_same_forest_gives_the_same_bytes():
    def mesh():
        return Forest.generate(4, bounds=BOUNDS, seed=9, iterations=100,
                               terrain=Terrain("hills", BOUNDS)).to_mesh()
    a, b = mesh(), mesh()
    assert a.triangles.tobytes() == b.triangles.tobytes()
    assert a.normals.tobytes() == b.normals.tobytes()


def test_bands_per_branch_and_trunk(forest):
    # ring_segments keeps its meaning: two triangles a segment, a band per grown branch and
    # at each trunk's foot one under the ground and one per ring of the flare.
    stand, mesh = forest.stands[0], forest.to_mesh()
    grown = (stand.branches.length > 0).sum()
    segments = forest.params.ring_segments
    assert (mesh.material_ids == BARK).sum() == 2 * segments * (grown + (FLARE_RINGS + 1) * forest.n_trees)


def test_slopes_must_fit_the_trees():
    stand = Forest.generate(2, bounds=BOUNDS, iterations=0).stands[0]
    with pytest.raises(ValueError, match="slopes"):
        Stand(stand.species, stand.keys, stand.bases, 0.2, stand.objects, slopes=[10.0])
    with pytest.raises(ValueError, match="slopes"):
        Stand(stand.species, stand.keys, stand.bases, 0.2, stand.objects, slopes=[10.0, 95.0])
