"""Instanced geometry: a few prototype meshes, each placed many times by an affine transform.

A forest of 100,000 trees made of 64 distinct trees is 64 meshes and 100,000 transforms;
its triangles are never copied per tree unless `flatten()` is asked for.

Imports geometry.mesh; nothing from model/, trace/ or app/.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .mesh import Mesh, bounding_spheres, decode_normals, encode_normals

# About 1.8 GB of float32 triangles: past this, flattening an instanced mesh is refused.
MAX_FLAT_TRIANGLES = 50_000_000


def yaw_scale_transforms(positions: np.ndarray, yaw: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """float64 (N, 3, 4) object-to-world affines: a turn of `yaw` radians about the vertical
    axis and a uniform `scale`, then a move to `positions` (N, 3)."""
    c, s = np.cos(yaw) * scale, np.sin(yaw) * scale
    m = np.zeros((len(positions), 3, 4))
    m[:, 0, 0], m[:, 0, 2] = c, s
    m[:, 1, 1] = scale
    m[:, 2, 0], m[:, 2, 2] = -s, c
    m[:, :, 3] = positions
    return m


def check_transforms(transforms, n: int | None = None) -> np.ndarray:
    """Finite, invertible (N, 3, 4) affines as float32, or ValueError saying what is wrong."""
    m = np.asarray(transforms, dtype=np.float64)
    if m.ndim != 3 or m.shape[1:] != (3, 4) or (n is not None and len(m) != n):
        want = f"({n}, 3, 4)" if n is not None else "(N, 3, 4)"
        raise ValueError(f"transforms must have shape {want}, got {m.shape}")
    if not np.isfinite(m).all():
        bad = int(np.flatnonzero(~np.isfinite(m).all(axis=(1, 2)))[0])
        raise ValueError(f"transforms must be finite; instance {bad} is not: {m[bad].tolist()}")
    det = _adjugates(m)[1]
    scale = np.abs(m[:, :, :3]).max(axis=(1, 2))
    singular = ~(np.abs(det) > 1e-12 * np.maximum(scale, 1e-300) ** 3)
    if singular.any():
        bad = int(np.flatnonzero(singular)[0])
        raise ValueError(f"transforms must be invertible; instance {bad} has determinant "
                         f"{det[bad]:g}")
    return m.astype(np.float32)


def _adjugates(m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The adjugates (N, 3, 3) of affines' (N, 3, 4) linear parts, and their determinants,
    in float64, written out on each entry's own contiguous row: numpy's batched det and inv
    go matrix by matrix through LAPACK, several times slower for a million instances."""
    a, b, c, d, e, f, g, h, i = np.ascontiguousarray(m[:, :, :3].reshape(-1, 9).T, np.float64)
    adj = np.stack([e * i - f * h, c * h - b * i, b * f - c * e,
                    f * g - d * i, a * i - c * g, c * d - a * f,
                    d * h - e * g, b * g - a * h, a * e - b * d])
    return adj, a * adj[0] + b * adj[3] + c * adj[6]


def inverse_affines(transforms: np.ndarray) -> np.ndarray:
    """float64 (N, 3, 4): the world-to-object affines of invertible object-to-world ones."""
    m = np.asarray(transforms, np.float64)
    adj, det = _adjugates(m)
    linear = adj / det
    t = np.ascontiguousarray(m[:, :, 3].T)
    inverse = np.empty((len(m), 3, 4))
    for row in range(3):
        r0, r1, r2 = linear[3 * row:3 * row + 3]
        inverse[:, row, 0], inverse[:, row, 1], inverse[:, row, 2] = r0, r1, r2
        inverse[:, row, 3] = -(r0 * t[0] + r1 * t[1] + r2 * t[2])
    return inverse


def box_corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """float64 (K, 8, 3): the eight corners of each box lo, hi (K, 3)."""
    corner = np.array([[(k >> a) & 1 for a in range(3)] for k in range(8)], bool)
    return np.where(corner[None], np.asarray(hi, np.float64)[:, None], np.asarray(lo, np.float64)[:, None])


def apply(transforms: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Points (N, K, 3) through per-instance affines (N, 3, 4), in float64."""
    m = transforms.astype(np.float64)
    return np.einsum("nij,nkj->nki", m[:, :, :3], points) + m[:, None, :, 3]


@dataclass(frozen=True)
class InstancedMesh:
    """Prototype meshes and their instances, the form a landscape-scale forest takes.

    prototypes     tuple of Mesh       each in its own object space; material ids index
                                       `materials`, object ids are ignored
    prototype_ids  int32 (N,)          the prototype each instance places
    transforms     float32 (N, 3, 4)   object-to-world affine per instance: x_world = A x + b
    materials      tuple of Material   shared by every prototype
    material_names tuple of str        a name per material for exported files (optional)
    ground_objects int                 the last instances that are the ground and its cover
                                       (Mesh.ground_objects)
    planted        Mesh, InstancedMesh  where more stands round a forest (its surround), the
                   or None              forest without it: what a camera frames and what
                                        leaves bare soil under the trees (optional)

    Instance i is object i of `flatten()`; a forest puts its ground last.
    """

    prototypes: tuple
    prototype_ids: np.ndarray
    transforms: np.ndarray
    materials: tuple
    material_names: tuple = ()
    ground_objects: int = 1
    planted: object = None

    def __post_init__(self):
        if not self.prototypes or not all(isinstance(p, Mesh) for p in self.prototypes):
            raise ValueError("prototypes must be a non-empty sequence of Mesh")
        object.__setattr__(self, "prototypes", tuple(self.prototypes))
        ids = np.asarray(self.prototype_ids)
        if ids.ndim != 1 or not np.issubdtype(ids.dtype, np.integer):
            raise ValueError(f"prototype_ids must be a 1-D integer array, got {ids.dtype} {ids.shape}")
        if ids.size and (ids.min() < 0 or ids.max() >= len(self.prototypes)):
            raise ValueError(f"prototype_ids must lie in [0, {len(self.prototypes) - 1}], got "
                             f"values from {ids.min()} to {ids.max()}")
        object.__setattr__(self, "prototype_ids", ids.astype(np.int32))
        object.__setattr__(self, "transforms", check_transforms(self.transforms, len(ids)))
        object.__setattr__(self, "materials", tuple(self.materials))
        if self.planted is not None and not isinstance(self.planted, (Mesh, InstancedMesh)):
            raise ValueError(f"planted must be a Mesh, an InstancedMesh or None, got "
                             f"{type(self.planted).__name__}")

    @property
    def n_instances(self) -> int:
        return len(self.prototype_ids)

    @property
    def n_objects(self) -> int:
        return self.n_instances

    def triangle_counts(self) -> np.ndarray:
        """int64 (P,): triangles per prototype."""
        return np.array([len(p.triangles) for p in self.prototypes], np.int64)

    @property
    def n_triangles(self) -> int:
        """Triangles of the whole scene, as if flattened."""
        return int(self.triangle_counts()[self.prototype_ids].sum())

    def flatten(self, limit: int = MAX_FLAT_TRIANGLES) -> Mesh:
        """Every instance's triangles in world space, as one Mesh; object i is instance i.
        Raises MemoryError above `limit` triangles."""
        n = self.n_triangles
        if n > limit:
            raise MemoryError(f"flattening {self.n_instances:,} instances gives {n:,} triangles "
                              f"({36 * n / 2**30:.1f} GiB), over the {limit:,} allowed; keep the "
                              f"instanced form (glb export, accel 'bvh')")
        counts = self.triangle_counts()[self.prototype_ids]
        triangles = np.empty((n, 3, 3), np.float32)
        material_ids = np.empty(n, np.int32)
        normals = np.empty((n, 3), np.uint32)
        with_uvs = any(p.uvs is not None for p in self.prototypes)
        uvs = np.empty((n, 3, 2), np.float32) if with_uvs else None
        # One prototype at a time: all its instances in one vectorised product.
        starts = np.concatenate([[0], np.cumsum(counts)])
        for p, proto in enumerate(self.prototypes):
            which = np.flatnonzero(self.prototype_ids == p)
            if not len(which) or not len(proto.triangles):
                continue
            k = len(proto.triangles)
            v = proto.triangles.reshape(1, -1, 3).astype(np.float64)
            world = apply(self.transforms[which], np.broadcast_to(v, (len(which),) + v.shape[1:]))
            rows = (starts[which][:, None] + np.arange(k)).ravel()
            triangles[rows] = world.reshape(-1, 3, 3)
            material_ids[rows] = np.tile(proto.material_ids, len(which))
            if with_uvs:    # surface coordinates move with their surface
                uvs[rows] = np.tile(proto.vertex_uvs(), (len(which), 1, 1))
            # Normals go through the inverse transpose of each instance's linear part.
            to_normal = np.linalg.inv(self.transforms[which][:, :, :3].astype(np.float64)).transpose(0, 2, 1)
            n_object = decode_normals(proto.vertex_normals()).reshape(1, -1, 3).astype(np.float64)
            n_world = np.einsum("kij,kvj->kvi", to_normal, np.broadcast_to(n_object, (len(which),) + n_object.shape[1:]))
            n_world /= np.linalg.norm(n_world, axis=-1, keepdims=True)
            normals[rows] = encode_normals(n_world).reshape(-1, 3)
        object_ids = np.repeat(np.arange(self.n_instances, dtype=np.int32), counts)
        spheres = bounding_spheres(triangles, starts)
        return Mesh(triangles, material_ids, object_ids, spheres, self.materials,
                    tuple(self.material_names), normals=normals, uvs=uvs,
                    ground_objects=self.ground_objects)

    def spheres(self) -> np.ndarray:
        """float64 (N, 4): each instance's bounding sphere in world space (its prototype's
        first object's, moved and scaled by its transform); zero for an empty prototype."""
        spheres = np.concatenate([p.spheres[:1] if len(p.spheres) else np.zeros((1, 4), np.float32)
                                  for p in self.prototypes])[self.prototype_ids].astype(np.float64)
        m = self.transforms.astype(np.float64)
        centre = apply(m, spheres[:, None, :3])[:, 0]
        return np.column_stack([centre, spheres[:, 3] * np.cbrt(np.abs(np.linalg.det(m[:, :, :3])))])

    def prototype_boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """float64 (P, 3) lo and hi of each prototype; an empty one is (+inf, -inf)."""
        lo = np.full((len(self.prototypes), 3), np.inf)
        hi = np.full((len(self.prototypes), 3), -np.inf)
        for p, proto in enumerate(self.prototypes):
            if len(proto.triangles):
                # A coordinate at a time: numpy reduces a strided column many times faster
                # than the rows of three along axis 0.
                v = proto.triangles.reshape(-1, 3)
                lo[p], hi[p] = zip(*((v[:, k].min(), v[:, k].max()) for k in range(3)))
        return lo, hi

    def sample_points(self, limit: int = 100_000) -> np.ndarray:
        """float64 (K, 3): points that outline the scene (each instance's box corners, thinned
        to about `limit`), for framing a camera."""
        lo, hi = self.prototype_boxes()
        full = np.isfinite(lo[:, 0])[self.prototype_ids]
        if not full.any():
            return np.zeros((1, 3))
        ids = self.prototype_ids[full]
        # Only the corners kept: every step-th of the instances' eight, in their order.
        step = max(1, math.ceil(8 * len(ids) / limit))
        instance, corner = np.divmod(np.arange(0, 8 * len(ids), step), 8)
        corners = box_corners(lo[ids[instance]], hi[ids[instance]])[np.arange(len(corner)), corner]
        return apply(self.transforms[full][instance], corners[:, None])[:, 0]
