"""The bark: tube texture coordinates (around, along) and the procedural bark of each preset."""

import numpy as np
import pytest

from forestcl import Forest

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
