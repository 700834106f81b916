"""Tubes: chains of rings swept without twist, and the bands of triangles between them.

A tube is a chain of rings, each linked to the ring before it. A ring is a circle: a centre,
the unit normal of its plane (its axis), a radius, and a frame vector u in its plane that
parallel transport carries from ring to ring (the rotation-minimising frame), so the tube does
not twist. Consecutive rings are turned half a segment against each other, so each band between
two rings is an antiprism of near-equilateral triangles. A ring's vertices and shading normals
are computed from the ring alone, so a ring shared by two bands gives both the same bits.

Each band corner has texture coordinates (around, along): around in turns from the ring's
angle 0, along in scene units of distance along the tube's centre line from its first ring.
Turns, not lengths, go around because a tube narrows: a length around would shear the
texture from ring to ring, and only a whole turn closes it without a seam (the kernel's bark
keeps a fixed number of cells to a turn, and reads the circumference at the hit from how fast
around changes there, for its fade and the depth of its relief).

Imports geometry.mesh; nothing from model/, trace/ or app/.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh import cross_rows, octahedral_codes, orthonormal_basis, unit_rows


def dot_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("ij,ij->i", a, b)


def transport(u: np.ndarray, t0: np.ndarray, t1: np.ndarray) -> np.ndarray:
    """Unit vectors u (perpendicular to the unit rows t0) turned by the smallest rotation that
    takes t0 to t1: one step of a rotation-minimising frame. t0 and t1 must not be opposite."""
    c = dot_rows(t0, t1)
    u = u - (dot_rows(u, t1) / np.maximum(1.0 + c, 1e-12))[:, None] * (t0 + t1)
    # Rounding leaves u a little off the new plane; a long chain would let it drift.
    u -= dot_rows(u, t1)[:, None] * t1
    return unit_rows(u)[0]


def band_steps(segments: int) -> tuple[np.ndarray, np.ndarray]:
    """A band's corners, triangle by triangle, as (2, 6 segments) half segments from angle 0
    of each corner's ring before the modulo (2 * vertex + its parity), for a first ring not
    turned and turned, and which corners lie on the second ring (6 segments,): the second's
    vertex j + turn lies between the first's j and j + 1."""
    j = np.arange(segments)
    step = np.array([[np.stack([j, j + 1, j + turn], -1),
                      np.stack([j + turn, j + 1, j + 1 + turn], -1)]
                     for turn in (0, 1)]).transpose(0, 2, 1, 3).reshape(2, -1)
    return step, np.tile([False, False, True, True, False, True], segments)


def band_corners(parity: np.ndarray, lo_first: np.ndarray, hi_first: np.ndarray,
                 segments: int) -> np.ndarray:
    """Which vertex each corner of n bands takes, intp (n, 6 segments), from each band's first
    ring's parity and the numbers of its first and second ring's vertex 0 among the
    vertices. A band's corners in a row of their own: numpy runs those rows faster than rows
    of 3."""
    step, on_hi = band_steps(segments)
    at = (step % segments)[parity]
    at += np.where(on_hi, hi_first[:, None], lo_first[:, None])
    return at


@dataclass(frozen=True)
class Rings:
    """Rings of tubes, one row each.

    centre  float64 (R, 3)  centre of the ring
    axis    float64 (R, 3)  unit normal of the ring's plane, along the tube
    radius  float64 (R,)
    u       float64 (R, 3)  unit frame vector in the ring's plane: the ring's angle 0
    slope   float64 (R,)    d radius / d length along the tube at the ring: tilts its normals
    parity  int8    (R,)    1 where the ring is turned half a segment
    along   float64 (R,)    distance from the tube's first ring along its centre line
    """

    centre: np.ndarray
    axis: np.ndarray
    radius: np.ndarray
    u: np.ndarray
    slope: np.ndarray
    parity: np.ndarray
    along: np.ndarray

    @classmethod
    def chained(cls, centre, axis, radius, prev, levels) -> "Rings":
        """Rings linked by `prev` (intp (R,), the ring before along the tube, -1 at a tube's
        first ring; a ring is the `prev` of one ring at most), framed down the `levels`: index
        arrays, each ring in a later one than its `prev`. Rings in no level are left unframed
        (use them in no band)."""
        ring = np.arange(len(axis))
        linked = prev >= 0
        lo = np.where(linked, prev, ring)
        # Each ring's gap back to its prev (0 at a first ring) is the next ring's gap forward.
        step = (centre - centre[lo]).T
        gap = np.sqrt(step[0] * step[0] + step[1] * step[1] + step[2] * step[2])
        u = np.zeros_like(axis)
        parity = np.zeros(len(axis), np.int8)
        along = np.zeros(len(axis))
        for rows in levels:
            before = prev[rows]
            first = before < 0
            u[rows[first]] = orthonormal_basis(axis[rows[first]])[0]
            rows, before = rows[~first], before[~first]
            u[rows] = transport(u[before], axis[before], axis[rows])
            parity[rows] = 1 - parity[before]
            along[rows] = along[before] + gap[rows]
        # The slope by central differences over the neighbours along the tube (one-sided at
        # its ends): one value per ring, so both bands that share a ring shade it the same.
        after = np.full(len(axis), -1)
        after[prev[linked]] = ring[linked]
        hi = np.where(after >= 0, after, ring)
        run = np.where(after >= 0, gap[after], 0.0) + gap
        slope = np.zeros(len(axis))
        np.divide(radius[hi] - radius[lo], run, out=slope, where=run > 0.0)
        return cls(centre, axis, radius, u, slope, parity, along)

    def vertices(self, used: np.ndarray, segments: int, batch: int = 1 << 12):
        """The vertices of the rings `used` (bool (R,)), float32 (K, segments, 3), and their
        normal codes, uint32 (K, segments), as (each used ring's row, vertices, codes) for
        `bands`: vertex m at 2m + parity half segments from the ring's u, so a turned ring's
        lie between the others'. Each ring once, `batch` at a time so that the temporaries
        stay small."""
        rows = np.flatnonzero(used)
        points = np.empty((len(rows), segments, 3), np.float32)
        codes = np.empty((len(rows), segments), np.uint32)
        angle = np.pi / segments * np.arange(2 * segments)
        cos, sin = np.cos(angle).astype(np.float32), np.sin(angle).astype(np.float32)
        for a in range(0, len(rows), batch):
            rings = rows[a:a + batch]
            # Segments by rings, a component at a time: every step is a run along the rings.
            steps = 2 * np.arange(segments)[:, None] + self.parity[rings]
            c, s = cos[steps], sin[steps]
            axis, u = self.axis[rings], self.u[rings]
            v = cross_rows(axis, u)
            r = self.radius[rings]
            # The cone's normal: radial, tilted against the slope (forwards where the tube
            # narrows). Its length is of no matter: the octahedral code divides it out.
            tilt = self.slope[rings][:, None] * axis
            normal = np.empty((3,) + steps.shape, np.float32)
            for k in range(3):
                at = points[a:a + batch, :, k].T
                np.multiply(c, (r * u[:, k]).astype(np.float32), out=at)
                at += s * (r * v[:, k]).astype(np.float32)
                at += self.centre[rings, k].astype(np.float32)
                np.multiply(c, u[:, k].astype(np.float32), out=normal[k])
                normal[k] += s * v[:, k].astype(np.float32)
                normal[k] -= tilt[:, k].astype(np.float32)
            codes[a:a + batch] = octahedral_codes(*normal).T
        return np.cumsum(used, dtype=np.int32) - 1, points, codes

    def bands(self, lo: np.ndarray, hi: np.ndarray, vertices: tuple, triangles: np.ndarray,
              normals: np.ndarray, uvs: np.ndarray | None = None) -> None:
        """The bands from ring lo[i] to the next ring along its tube, hi[i] (turned the other
        way), into `triangles` float32 (2 * segments * n, 3, 3), wound outwards, and their
        vertices' normal codes `normals` uint32 (2 * segments * n, 3), taken from `vertices()`
        of rings that include theirs: a ring's vertex is the same bits in both its bands, and
        the seam's last is the first. With `uvs` float32 (2 * segments * n, 3, 2), each
        corner's (around, along) too: around counts on past 1 turn where a band closes its
        ring, so no triangle spans the seam backwards."""
        row, points, codes = vertices
        segments = points.shape[1]
        step, on_hi = band_steps(segments)
        at = band_corners(self.parity[lo], row[lo] * segments, row[hi] * segments, segments).ravel()
        np.take(points.reshape(-1, 3), at, axis=0, out=triangles.reshape(-1, 3), mode="clip")
        np.take(codes.ravel(), at, out=normals.reshape(-1), mode="clip")
        if uvs is not None:
            uv = uvs.reshape(len(lo), -1, 2)
            # A corner's around depends on its band's parity alone: a row for each parity. hi
            # is turned the other way: its corners' parity is 1 - lo's.
            parity = np.arange(2)[:, None]
            turns = (2 * step + np.where(on_hi, 1 - parity, parity)) * (0.5 / segments)
            uv[:, :, 0] = turns.astype(np.float32)[self.parity[lo]]
            along = (self.along[ends].astype(np.float32)[:, None] for ends in (hi, lo))
            uv[:, :, 1] = np.where(on_hi, *along)
