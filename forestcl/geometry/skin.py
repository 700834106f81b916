"""Skinning: a still mesh's triangles moved by bones, the form in which a frame of a forest in the
wind reaches the device without its posed triangles.

A Skin says how each triangle of a still mesh (a forest's unique trees, or its prototypes side
by side) follows bones: a bark corner takes its bone's affine, x' = R x + t; a leaf card is laid
out again from its still stalk frame, flapped and twisted about its stalk by its flutter, then
carried by its twig's bone. A Posed frame is a Skin's bones and flutter at one moment or a few
(an instanced forest's variants), with the geometry the frame has on the device. The
renderer's refit poses it there (kernels/skin.cl) and host code that needs triangles asks
Posed.mesh(), the same arithmetic in numpy (model/wind.py pose), for the same triangles to
within float32 rounding of the sines.

Imports geometry.mesh and geometry.instances; nothing from model/, trace/ or app/.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np

from .instances import InstancedMesh
from .mesh import Mesh

# A card's frame as Skin.frames keeps it: stalk (3), along (3), across (3), its length, half
# width and the uniform that shifts its flap's phase; 12 floats, three float4 on the device.
CARD_FRAME = 12


@dataclass(frozen=True)
class Skin:
    """How a still mesh's T triangles follow B bones and flutter C leaf cards.

    still      float32 (T, 3, 3)  the still triangles
    normals    uint32  (T, 3)     their corners' normal codes (Mesh.vertex_normals)
    bones      int32   (T, 3)     each corner's bone where the triangle is bark; -1 in each
                                  corner of a leaf card's triangle and of one that stays
    card_row   int32   (C,)       each card's first triangle; its second follows
    frames     float32 (C, 12)    each card's still frame (CARD_FRAME)
    card_bone  int32   (C,)       the bone that carries each card
    """

    still: np.ndarray
    normals: np.ndarray
    bones: np.ndarray
    card_row: np.ndarray
    frames: np.ndarray
    card_bone: np.ndarray

    @functools.cached_property
    def bark_rows(self) -> np.ndarray:
        """int32: the triangles that are not leaf cards' (bark, and what stays), ascending."""
        card = np.zeros(len(self.still), bool)
        card[self.card_row], card[self.card_row + 1] = True, True
        return np.flatnonzero(~card).astype(np.int32)

    @functools.cached_property
    def cards_by_row(self) -> np.ndarray:
        """int32: the cards' numbers in the order of their first triangles."""
        return np.argsort(self.card_row, kind="stable").astype(np.int32)

    @functools.cached_property
    def corner_bones(self) -> np.ndarray:
        """int32 (T * 3,): the bone that carries each corner (a card's corners their card's),
        -1 for a corner that stays."""
        out = self.bones.copy()
        out[self.card_row] = out[self.card_row + 1] = self.card_bone[:, None]
        return out.reshape(-1)

    def carried(self, corners: np.ndarray, affines: np.ndarray) -> np.ndarray:
        """float64 (K, 3): the still corners `corners` (indices of T * 3) moved by the bones
        that carry them, affines float32 (B, 3, 4) as Posed.bones holds one moment's, a card's
        corners without its flutter (a few centimetres): where a posed tree's skirt stands."""
        bone = self.corner_bones[corners]
        v = self.still.reshape(-1, 3)[corners].astype(np.float64)
        moved = bone >= 0
        m = affines[bone[moved]].astype(np.float64)
        v[moved] = np.einsum("kij,kj->ki", m[:, :, :3], v[moved]) + m[:, :, 3]
        return v


@dataclass(frozen=True)
class Posed:
    """A frame of skinned geometry: `geometry` is the frame's Mesh or InstancedMesh with its
    structure (the triangle counts, ids and uvs; an InstancedMesh's instances where they stand
    in it), whose skinned parts hold the still triangles; `parts` says, for each of its
    prototypes in order (one part for a Mesh), which are skinned: (moment, first) poses the
    part as the skin's triangles from `first` on at that moment, None takes the part's
    triangles as they are.

    skin     Skin
    bones    float32 (M, B, 3, 4)  each bone's affine at each of the M moments
    flutter  float32 (M, C, 2)     each card's flutter phase (radians, in [0, 2 pi)) and
                                   amplitude (radians) at each moment
    host     the same frame posed in numpy (a callable of no arguments that returns the posed
             Mesh or InstancedMesh), made on first use by mesh()
    still    the still forest the frame sways from (Forest.to_mesh()'s), what a camera frames
             and the soil lies under; None for `geometry` itself
    """

    geometry: object
    parts: tuple
    skin: Skin
    bones: np.ndarray
    flutter: np.ndarray
    host: Callable[[], object]
    still: object = None

    def __post_init__(self):
        n_parts = len(self.geometry.prototypes) if isinstance(self.geometry, InstancedMesh) else 1
        if not isinstance(self.geometry, (Mesh, InstancedMesh)) or len(self.parts) != n_parts:
            raise ValueError("a Posed frame needs a Mesh or InstancedMesh and a part per prototype")
        if self.still is None:
            object.__setattr__(self, "still", self.geometry)

    @functools.cached_property
    def _mesh(self):
        return self.host()

    def mesh(self):
        """The frame's triangles on the host: the posed Mesh or InstancedMesh."""
        return self._mesh
