"""Forest -> triangle arrays: branch rings, leaf cards, the ground quad, bounding spheres."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import Material


@dataclass(frozen=True)
class Mesh:
    """The arrays the kernels read.

    triangles     float32 (T, 3, 3)  vertex positions
    material_ids  int32   (T,)       index into `materials` (BARK, LEAF, GROUND)
    object_ids    int32   (T,)       tree index; the ground is object N. Sorted: each
                                     object's triangles are contiguous, objects in order.
    spheres       float32 (O, 4)     per-object bounding sphere (x, y, z, radius)
    materials     tuple of Material  indexed by material id
    """

    triangles: np.ndarray
    material_ids: np.ndarray
    object_ids: np.ndarray
    spheres: np.ndarray
    materials: tuple[Material, ...]

    @property
    def n_objects(self) -> int:
        return len(self.spheres)

    def object_ranges(self) -> np.ndarray:
        """int64 (O + 1,): object i owns triangles [ranges[i], ranges[i + 1])."""
        return np.searchsorted(self.object_ids, np.arange(self.n_objects + 1), side="left")
