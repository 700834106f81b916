"""Forest -> triangle arrays: branch rings, leaf cards, bounding spheres."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..params import Material



def unit_rows(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors along rows of v, and a mask of rows that had a usable length."""
    n = np.sqrt(np.einsum("ij,ij->i", v, v))
    ok = n > 1e-12
    out = np.zeros_like(v)
    out[ok] = v[ok] / n[ok, None]
    return out, ok


@dataclass(frozen=True)
class Mesh:
    """The arrays the kernels read.

    triangles     float32 (T, 3, 3)  vertex positions
    material_ids  int32   (T,)       index into `materials` (BARK, LEAF, GROUND)
    object_ids    int32   (T,)       tree index; the ground is object N. Sorted: each
                                     object's triangles are contiguous, objects in order.
    spheres       float32 (O, 4)     per-object bounding sphere (x, y, z, radius)
    materials     tuple of Material  indexed by material id
    material_names tuple of str      a name per material for exported files (optional)
    bottom_up_objects tuple of int   objects whose triangles follow a space-filling curve (a
                                     terrain's grid in Z order): their BVH is built bottom-up
                                     from that order, without SAH
    """

    triangles: np.ndarray
    material_ids: np.ndarray
    object_ids: np.ndarray
    spheres: np.ndarray
    materials: tuple[Material, ...]
    material_names: tuple[str, ...] = ()
    bottom_up_objects: tuple[int, ...] = ()

    @property
    def n_objects(self) -> int:
        return len(self.spheres)

    def object_ranges(self) -> np.ndarray:
        """int64 (O + 1,): object i owns triangles [ranges[i], ranges[i + 1])."""
        return np.searchsorted(self.object_ids, np.arange(self.n_objects + 1), side="left")


def orthonormal_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each unit row of n and to each other.

    Duff et al., "Building an Orthonormal Basis, Revisited" (JCGT 2017): no branch
    on the axis, continuous everywhere except the -z pole.
    """
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    sign = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    u = np.column_stack((1.0 + sign * x * x * a, sign * b, -sign * x))
    v = np.column_stack((b, sign + y * y * a, -y))
    return u, v


def branch_rings(start: np.ndarray, direction: np.ndarray, length: np.ndarray,
                 r_start: np.ndarray, r_end: np.ndarray, segments: int) -> np.ndarray:
    """Tapered ring cylinders, 2*segments triangles per branch: float32 (B*2*segments, 3, 3).

    The end ring is turned half a segment so the side is a band of near-equilateral
    triangles (an antiprism), as in the paper's listing.
    """
    u, v = orthonormal_basis(direction)
    theta = 2.0 * np.pi * np.arange(segments + 1) / segments

    def ring(centre, radius, turn):
        c, s = np.cos(theta + turn).astype(np.float32), np.sin(theta + turn).astype(np.float32)
        ru = (radius[:, None] * u).astype(np.float32)[:, None, :]
        rv = (radius[:, None] * v).astype(np.float32)[:, None, :]
        return centre.astype(np.float32)[:, None, :] + c[None, :, None] * ru + s[None, :, None] * rv

    ring0 = ring(start, r_start, 0.0)  # (B, segments + 1, 3)
    ring1 = ring(start + direction * length[:, None], r_end, np.pi / segments)
    out = np.empty((len(start), segments, 2, 3, 3), dtype=np.float32)
    out[:, :, 0, 0], out[:, :, 0, 1], out[:, :, 0, 2] = ring0[:, :-1], ring0[:, 1:], ring1[:, :-1]
    out[:, :, 1, 0], out[:, :, 1, 1], out[:, :, 1, 2] = ring1[:, :-1], ring0[:, 1:], ring1[:, 1:]
    return out.reshape(-1, 3, 3)


def leaf_cards(centre: np.ndarray, rnd: np.ndarray, size: np.ndarray) -> np.ndarray:
    """A rhombus leaf card (two triangles) per centre, oriented by rnd (L, 6) in [0, 1).

    Returns float32 (2L, 3, 3).
    """
    along, _ = unit_rows(rnd[:, :3] - 0.5)
    across, _ = unit_rows(np.cross(along, rnd[:, 3:6] - 0.5))
    half_len = (0.5 * size)[:, None] * along
    half_wid = (0.22 * size)[:, None] * across
    out = np.empty((len(centre), 2, 3, 3), dtype=np.float32)
    out[:, 0, 0] = out[:, 1, 0] = centre + half_len
    out[:, 0, 2] = out[:, 1, 1] = centre - half_len
    out[:, 0, 1] = centre + half_wid
    out[:, 1, 2] = centre - half_wid
    return out.reshape(-1, 3, 3)


def bounding_spheres(triangles: np.ndarray, ranges: np.ndarray) -> np.ndarray:
    """Per-object sphere (centre of the box, radius to the farthest vertex), float32 (O, 4).

    The radius is rounded up so that float32 tests against the sphere keep every vertex.
    An object with no triangles yet (a seedling) keeps a zero sphere.
    """
    out = np.zeros((len(ranges) - 1, 4), dtype=np.float64)
    count = 3 * np.diff(ranges)  # vertices per object
    filled = count > 0
    if not filled.any():
        return out.astype(np.float32)
    # Coordinates as rows, so each object's vertices are one contiguous run to reduce.
    lo, hi = ranges[0], ranges[-1]
    coords = np.ascontiguousarray(triangles[lo:hi].reshape(-1, 3).T)
    first = 3 * (ranges[:-1][filled] - lo)
    centre = 0.5 * (np.minimum.reduceat(coords, first, axis=1).astype(np.float64)
                    + np.maximum.reduceat(coords, first, axis=1))
    d = coords - np.repeat(centre.astype(np.float32), count[filled], axis=1)
    radius = np.sqrt(np.maximum.reduceat(d[0] * d[0] + d[1] * d[1] + d[2] * d[2], first))
    radius = radius.astype(np.float64)  # padded in float64
    out[filled, :3] = centre.T
    out[filled, 3] = radius * (1.0 + 1e-5) + 1e-6 * (1.0 + np.abs(centre).max(axis=0))
    return out.astype(np.float32)


def assemble(parts: list[tuple[np.ndarray, object, np.ndarray]], materials, names=(),
             n_objects: int | None = None, bottom_up_objects=()) -> Mesh:
    """Mesh from (triangles, material id or ids, object id per triangle) parts, sorted by object
    (stably, so an object keeps the order of its triangles); `n_objects` counts objects with no
    triangles too (default: up to the largest id)."""
    tris = np.concatenate([p[0] for p in parts], dtype=np.float32)
    mat = np.concatenate([np.broadcast_to(np.asarray(p[1], dtype=np.int32), len(p[0])) for p in parts])
    obj = np.concatenate([np.asarray(p[2], dtype=np.int32) for p in parts])
    if n_objects is None:
        n_objects = int(obj.max()) + 1 if obj.size else 0
    # numpy's stable sort is a radix sort for 16-bit keys, several times faster.
    key = obj.astype(np.uint16) if n_objects <= 1 << 16 else obj
    order = np.argsort(key, kind="stable")
    tris, mat, obj = tris[order], mat[order], obj[order]
    ranges = np.searchsorted(obj, np.arange(n_objects + 1))
    return Mesh(tris, mat, obj, bounding_spheres(tris, ranges), tuple(materials), tuple(names),
                tuple(bottom_up_objects))
