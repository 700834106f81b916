"""Tubes: chains of rings swept without twist, and the bands of triangles between them.

A tube is a chain of rings, each linked to the ring before it. A ring is a circle: a centre,
the unit normal of its plane (its axis), a radius, and a frame vector u in its plane that
parallel transport carries from ring to ring (the rotation-minimising frame), so the tube does
not twist. Consecutive rings are turned half a segment against each other, so each band between
two rings is an antiprism of near-equilateral triangles. A ring's vertices and shading normals
are computed from the ring alone, so a ring shared by two bands gives both the same bits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh import cross_rows, encode_normals, orthonormal_basis, unit_rows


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


@dataclass(frozen=True)
class Rings:
    """Rings of tubes, one row each.

    centre  float64 (R, 3)  centre of the ring
    axis    float64 (R, 3)  unit normal of the ring's plane, along the tube
    radius  float64 (R,)
    u       float64 (R, 3)  unit frame vector in the ring's plane: the ring's angle 0
    slope   float64 (R,)    d radius / d length along the tube at the ring: tilts its normals
    parity  int8    (R,)    1 where the ring is turned half a segment
    """

    centre: np.ndarray
    axis: np.ndarray
    radius: np.ndarray
    u: np.ndarray
    slope: np.ndarray
    parity: np.ndarray

    @classmethod
    def chained(cls, centre, axis, radius, prev, levels) -> "Rings":
        """Rings linked by `prev` (intp (R,), the ring before along the tube, -1 at a tube's
        first ring; a ring is the `prev` of one ring at most), framed down the `levels`: index
        arrays, each ring in a later one than its `prev`. Rings in no level are left unframed
        (use them in no band)."""
        u = np.zeros_like(axis)
        parity = np.zeros(len(axis), np.int8)
        for rows in levels:
            before = prev[rows]
            first = before < 0
            u[rows[first]] = orthonormal_basis(axis[rows[first]])[0]
            rows, before = rows[~first], before[~first]
            u[rows] = transport(u[before], axis[before], axis[rows])
            parity[rows] = 1 - parity[before]
        # The slope by central differences over the neighbours along the tube (one-sided at
        # its ends): one value per ring, so both bands that share a ring shade it the same.
        ring = np.arange(len(axis))
        after = np.full(len(axis), -1)
        linked = prev >= 0
        after[prev[linked]] = ring[linked]
        lo = np.where(linked, prev, ring)
        hi = np.where(after >= 0, after, ring)
        run = (np.linalg.norm(centre[hi] - centre, axis=1)
               + np.linalg.norm(centre - centre[lo], axis=1))
        slope = np.zeros(len(axis))
        np.divide(radius[hi] - radius[lo], run, out=slope, where=run > 0.0)
        return cls(centre, axis, radius, u, slope, parity)

    def bands(self, lo: np.ndarray, hi: np.ndarray, segments: int, triangles: np.ndarray,
              normals: np.ndarray) -> None:
        """The bands from ring lo[i] to the next ring along its tube, hi[i], into `triangles`
        float32 (2 * segments * n, 3, 3), wound outwards, and their vertices' normal codes
        `normals` uint32 (2 * segments * n, 3)."""
        n = len(lo)
        k = 2 * np.arange(segments + 1)
        turn = self.parity[lo][:, None]
        # Ring angles in half-segment steps, taken modulo a turn so the seam's last vertex
        # is the first one, bit for bit; hi's vertex i lies between lo's i and i + 1.
        p_lo, n_lo = self._points(lo, (k + turn) % (2 * segments), segments)
        p_hi, n_hi = self._points(hi, (k + turn + 1) % (2 * segments), segments)
        for out, a, b in ((triangles.reshape(n, segments, 2, 3, 3), p_lo, p_hi),
                          (normals.reshape(n, segments, 2, 3), n_lo, n_hi)):
            out[:, :, 0, 0], out[:, :, 0, 1], out[:, :, 0, 2] = a[:, :-1], a[:, 1:], b[:, :-1]
            out[:, :, 1, 0], out[:, :, 1, 1], out[:, :, 1, 2] = b[:, :-1], a[:, 1:], b[:, 1:]

    def _points(self, rings: np.ndarray, steps: np.ndarray, segments: int):
        """Vertices float32 (n, m, 3) and normal codes uint32 (n, m) of `rings` at the angles
        `steps` (n, m) half segments from each ring's u."""
        angle = np.pi / segments * np.arange(2 * segments)
        c = np.cos(angle).astype(np.float32)[steps][..., None]
        s = np.sin(angle).astype(np.float32)[steps][..., None]
        axis, u = self.axis[rings], self.u[rings]
        v = cross_rows(axis, u)
        r = self.radius[rings][:, None]
        points = c * (r * u).astype(np.float32)[:, None]
        points += s * (r * v).astype(np.float32)[:, None]
        points += self.centre[rings].astype(np.float32)[:, None]
        # The cone's normal: radial, tilted against the slope (forwards where the tube
        # narrows). Its length is of no matter: the octahedral code divides it out.
        normals = c * u.astype(np.float32)[:, None]
        normals += s * v.astype(np.float32)[:, None]
        normals -= (self.slope[rings][:, None] * axis).astype(np.float32)[:, None]
        return points, encode_normals(normals)
