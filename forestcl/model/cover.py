"""Ground cover: grass tufts, ferns, herbs and leaf litter under and between the trees, as a few
small prototype meshes placed many times, scattered by the trees' Poisson-disk placement.

The plants come in patches, each one instance: 6 to 10 grass tufts over a circle 1.6 units
across, one or two ferns, a few herb rosettes, or a scatter of fallen leaves. The cover's
`density` D multiplies PLANTS_PER_AREA, the patches per square unit of open, sunny ground: at
D = 1 the grass patches overlap a little, so open ground reads as a sward at eye height.
Where a tree's crown shades the ground the cover thins (to SHADED_SHARE of it under the middle
of a crown) and turns from grass to ferns and leaf litter; none grows on rock or snow, and it
fades out over EDGE_FADE at the forest's bounds instead of ending on a straight line. Over
bounds large enough for more than MAX_PLANTS patches, they thin out evenly to that many.

Every patch is an instance of one of the cover's prototypes (each kind in VARIANTS, made from
fixed keys), tilted with the ground under it, turned about its own axis and scaled; its place,
kind, variant, turn and scale follow from the forest's seed through forestcl/hashing.py.

Imports params, hashing, geometry/ and model.placement; nothing from trace/ or app/.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..geometry import mesh as meshing
from ..geometry.mesh import Mesh, leaf_cards
from ..hashing import (SALT_COVER_CHOICE, SALT_COVER_PLACEMENT, SALT_COVER_PROTOTYPES, branch_keys,
                       hash_uniform, tree_keys)
from ..params import GROUND, Material, check_real
from .placement import poisson_disk

PLANTS_PER_AREA = 0.8        # patches of plants per square unit of open grass at density 1
MAX_DENSITY = 4.0
MAX_PLANTS = 250_000         # patches at most: past this their records outweigh the trees'
SHADED_SHARE = 0.5           # the share of the cover left under the middle of a crown
CROWN_REACH = 0.75           # a tree shades the ground out to this share of its sphere's radius
EDGE_FADE = 6.0              # units over which the cover fades out at the bounds
SPACING = 0.45               # patches keep this share of their mean spacing apart
ESTIMATE_POINTS = 256        # a side of the grid that estimates how much of the land takes cover
DISC_MAP_CELLS = 1024        # at most this many cells along a disc map's longer side
SINK = 0.03                  # how deep a plant's foot goes into the ground, so that none floats

# The kinds of plant, each in VARIANTS prototypes, and their materials, appended to the
# forest's. Their shares of the plants at a site follow its light, `sun` in [0, 1] (1 in the
# open): grass in the clearings, ferns and litter under the crowns, herbs everywhere.
KINDS = ("grass", "fern", "herb", "litter")
VARIANTS = 3
# The kinds that sway in the wind (model/wind.py's pose_cards); herbs' rosettes and the litter
# lie too low to.
SWAYING = ("grass", "fern")
MATERIALS = {
    "grass": Material(color=(0.42, 0.58, 0.16), ka=0.3, kd=0.7, ks=0.05, shininess=12.0,
                      translucency=0.5, variation=0.3, outline="needles"),
    "fern": Material(color=(0.24, 0.42, 0.14), ka=0.3, kd=0.7, ks=0.08, shininess=16.0,
                     translucency=0.5, variation=0.25, outline="frond"),
    "herb": Material(color=(0.33, 0.50, 0.17), ka=0.3, kd=0.7, ks=0.1, shininess=20.0,
                     translucency=0.4, variation=0.3, outline="ovate", leaves_per_card=5),
    "litter": Material(color=(0.46, 0.32, 0.17), ka=0.3, kd=0.7, ks=0.02, shininess=4.0,
                       translucency=0.1, variation=0.45, outline="lobed"),
}


def kind_shares(sun: np.ndarray) -> np.ndarray:
    """float64 (n, len(KINDS)): each kind's share of the plants where the light is `sun`."""
    shade = 1.0 - sun
    weights = np.column_stack([0.08 + sun * sun, 0.45 * shade, np.full_like(sun, 0.12),
                               0.5 * shade * shade])
    return weights / weights.sum(axis=1, keepdims=True)


def check_density(value) -> float:
    """The ground cover's density, or ValueError naming the parameter and its range."""
    return check_real("ground_cover", value, 0.0, MAX_DENSITY, lo_open=True)


def disc_map(centre: np.ndarray, reach: np.ndarray, min_cell: float = 0.0):
    """Where discs cover the xz plane: float32 (H, W) weights in [0, 1] and the grid's frame,
    float32 (x0, z0, 1 / cell, 0). Disc k, at centre[k] (x, z) with radius reach[k], weighs
    1 - d^2 / reach^2 at a distance d from its centre; where discs overlap the largest counts.
    Cells are a quarter of the median reach (at least `min_cell`), or coarser so that the longer
    side has at most DISC_MAP_CELLS. No discs give a single empty cell."""
    keep = reach > 0.0
    centre, reach = centre[keep], reach[keep]
    if not len(reach):
        return np.zeros((1, 1), np.float32), np.array([0.0, 0.0, 1.0, 0.0], np.float32)
    lo, hi = (centre - reach[:, None]).min(axis=0), (centre + reach[:, None]).max(axis=0)
    cell = max(np.median(reach) / 4.0, (hi - lo).max() / DISC_MAP_CELLS, min_cell)
    size = np.ceil((hi - lo) / cell).astype(int) + 2           # a cell of margin on each side
    lo = lo - cell
    grid = np.zeros((size[1], size[0]), np.float32)
    # Every disc, one offset from its centre cell at a time over all discs together; the
    # discs largest first, so that those which reach an offset's cell at all are the first
    # few (a point of the cell dx cells off lies over (|dx| - 1/2) cells away).
    order = np.argsort(-reach, kind="stable")
    centre, reach = centre[order], reach[order]
    reach2 = reach * reach
    at = np.floor((centre - lo) / cell).astype(int)
    k = int(np.ceil(reach.max() / cell))
    for dz in range(-k, k + 1):
        for dx in range(-k, k + 1):
            near = 0.999 * cell * cell * (max(abs(dx) - 0.5, 0.0) ** 2 + max(abs(dz) - 0.5, 0.0) ** 2)
            m = int(np.searchsorted(-reach2, -near))
            i, j = at[:m, 0] + dx, at[:m, 1] + dz
            d2 = (((lo[0] + (i + 0.5) * cell) - centre[:m, 0]) ** 2
                  + ((lo[1] + (j + 0.5) * cell) - centre[:m, 1]) ** 2) / reach2[:m]
            hit = np.flatnonzero((i >= 0) & (i < size[0]) & (j >= 0) & (j < size[1]) & (d2 < 1.0))
            # Through the flat grid: numpy's ufunc.at is several times faster with one index.
            np.maximum.at(grid.reshape(-1), j[hit] * size[0] + i[hit],
                          (1.0 - d2[hit]).astype(np.float32))
    return grid, np.array([lo[0], lo[1], 1.0 / cell, 0.0], np.float32)


def disc_weight(grid: np.ndarray, frame: np.ndarray, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """float64 (n,): disc_map's weight in the cell under each point (0 off the grid)."""
    i = np.floor((x - frame[0]) * frame[2]).astype(np.int64)
    j = np.floor((z - frame[1]) * frame[2]).astype(np.int64)
    inside = (i >= 0) & (i < grid.shape[1]) & (j >= 0) & (j < grid.shape[0])
    return np.where(inside, grid[np.clip(j, 0, grid.shape[0] - 1), np.clip(i, 0, grid.shape[1] - 1)],
                    0.0).astype(np.float64)


def _turns(n: int, u: np.ndarray) -> np.ndarray:
    """Horizontal unit vectors (n, 3) spread evenly round the vertical from a random start u,
    with a little jitter of their own."""
    a = 2.0 * np.pi * (np.arange(n) + 0.35 * u) / n + 2.0 * np.pi * u[0]
    return np.column_stack([np.cos(a), np.zeros(n), np.sin(a)])


def _tilted(out: np.ndarray, lean: np.ndarray) -> np.ndarray:
    """Unit vectors leaning `lean` radians from the vertical towards the horizontal `out`."""
    return np.cos(lean)[:, None] * np.array([0.0, 1.0, 0.0]) + np.sin(lean)[:, None] * out


def _clump(kind: str, u: np.ndarray):
    """One plant of `kind` with its foot at the origin, from random numbers u (at least 16, 4): its
    cards' feet, stalk-to-tip axes, facings and lengths, and their width over their length."""
    up = np.array([0.0, 1.0, 0.0])
    if kind == "litter":
        # Fallen leaves lying about, each a little curled off the ground, each over the last
        # where they overlap.
        n = 10 + int(6 * u[0, 0])
        r, a = PATCH_RADIUS["litter"] * np.sqrt(u[:n, 1]), 2.0 * np.pi * u[:n, 2]
        out = np.column_stack([np.cos(a), np.zeros(n), np.sin(a)])
        foot = r[:, None] * out
        foot[:, 1] = 0.012 + 0.002 * np.arange(n)
        return (foot, _tilted(_turns(n, u[:n, 3]), np.radians(84.0 + 4.0 * u[:n, 0])),
                up + 0.2 * out, 0.09 + 0.07 * u[:n, 3], 0.6)
    # (cards, least lean and its spread in degrees, least length and its spread, width, how
    # far the card faces up rather than across)
    n0, lean0, lean1, size0, size1, width, face_up = {
        "grass": (10, 4.0, 22.0, 0.22, 0.4, 0.4, 0.0),    # a tuft of blades (needles' bundles)
        "fern": (6, 40.0, 25.0, 0.45, 0.35, 0.42, 1.0),   # arching fronds, facing up
        "herb": (4, 55.0, 25.0, 0.16, 0.12, 0.9, 1.0),    # a low rosette of leaf sprays
    }[kind]
    n = n0 + int(n0 // 2 * u[0, 0])
    out = _turns(n, u[:n, 0])
    along = _tilted(out, np.radians(lean0 + lean1 * u[:n, 1]))
    # Grass's cards stand in their lean's plane, twisted a little; the others' face up,
    # tilted in towards the middle.
    facing = (face_up * (up - 0.3 * out)
              + (1.0 - face_up) * (np.cross(along, up) + 0.4 * out))
    return 0.04 * out, along, facing, size0 + size1 * u[:n, 2], width


# How many plants make one instance (a patch), and how far apart they spread (units).
PATCH = {"grass": (6, 5), "fern": (1, 2), "herb": (3, 2), "litter": (1, 1)}
PATCH_RADIUS = {"grass": 0.8, "fern": 0.35, "herb": 0.4, "litter": 0.5}


def _prototype(kind: str, key: np.uint64, material_id: int) -> Mesh:
    """A patch of plants of `kind` round the origin, their feet at y = 0, from `key`'s hash."""
    least, more = PATCH[kind]
    keys = branch_keys(np.array([key], np.uint64), np.arange(1 + least + more, dtype=np.uint64),
                       salt=SALT_COVER_PROTOTYPES)
    spot = hash_uniform(keys[:1], 4)[0]
    count = least + int(more * spot[0])
    parts = []
    for k in range(count):
        u = hash_uniform(branch_keys(keys[1 + k:2 + k], np.arange(24, dtype=np.uint64),
                                     salt=SALT_COVER_PROTOTYPES), 4)
        # The first plant in the middle, the others round it.
        r = 0.0 if k == 0 else PATCH_RADIUS[kind] * math.sqrt(u[23, 0])
        a = 2.0 * np.pi * u[23, 1]
        foot, along, facing, size, width = _clump(kind, u)
        foot = foot + np.array([r * math.cos(a), 0.0, r * math.sin(a)])
        parts.append(leaf_cards(foot + 0.5 * size[:, None] * along, along, facing, size, width))
    triangles, normals, uvs = (np.concatenate(a) for a in zip(*parts))
    spheres = meshing.bounding_spheres(triangles, np.array([0, len(triangles)]))
    return Mesh(triangles, np.full(len(triangles), material_id, np.int32),
                np.zeros(len(triangles), np.int32), spheres, (), normals=normals, uvs=uvs)


def _up_transforms(position: np.ndarray, up: np.ndarray, yaw: np.ndarray,
                   scale: np.ndarray) -> np.ndarray:
    """float64 (N, 3, 4) affines: a turn of `yaw` about the plant's own axis and a uniform
    `scale`, then its vertical tilted onto the unit vectors `up` (the shortest turn), then a
    move to `position`."""
    c, s = np.cos(yaw), np.sin(yaw)
    spin = np.zeros((len(yaw), 3, 3))
    spin[:, 0, 0], spin[:, 0, 2], spin[:, 1, 1], spin[:, 2, 0], spin[:, 2, 2] = c, s, 1.0, -s, c
    # Rodrigues' rotation of +y onto up: axis y x up = (up_z, 0, -up_x), cosine up_y.
    v = np.column_stack([up[:, 2], np.zeros(len(up)), -up[:, 0]])
    cross = np.zeros((len(up), 3, 3))
    cross[:, 0, 1], cross[:, 0, 2] = -v[:, 2], v[:, 1]
    cross[:, 1, 0], cross[:, 1, 2] = v[:, 2], -v[:, 0]
    cross[:, 2, 0], cross[:, 2, 1] = -v[:, 1], v[:, 0]
    tilt = np.eye(3) + cross + cross @ cross / (1.0 + up[:, 1])[:, None, None]
    m = np.empty((len(yaw), 3, 4))
    m[:, :, :3] = tilt @ spin * scale[:, None, None]
    m[:, :, 3] = position
    return m


@dataclass(frozen=True)
class Plants:
    """The cover's instances: `prototypes` (a Mesh per kind and variant, material ids into the
    forest's materials), `prototype_ids` (N,) and their object-to-world `transforms` (N, 3, 4)."""

    prototypes: tuple
    prototype_ids: np.ndarray
    transforms: np.ndarray

    @property
    def n_plants(self) -> int:
        return len(self.prototype_ids)


@dataclass(frozen=True)
class GroundCover:
    """Plants on the ground of a forest's bounds at `density` (see the module's docstring)."""

    density: float

    def __post_init__(self):
        object.__setattr__(self, "density", check_density(self.density))

    def prototypes(self, first_material: int) -> tuple:
        """The plants' meshes, VARIANTS of each kind in KINDS' order; kind k's material is
        first_material + k."""
        keys = tree_keys(0, len(KINDS) * VARIANTS)
        return tuple(_prototype(kind, keys[k * VARIANTS + v], first_material + k)
                     for k, kind in enumerate(KINDS) for v in range(VARIANTS))

    def plant(self, seed: int, bounds, terrain, y: float, crowns: np.ndarray,
              first_material: int) -> Plants:
        """The plants of a forest of `seed` on `bounds`: on `terrain` (None: flat ground at y),
        shaded by the trees' `crowns`, float64 (T, 4) world bounding spheres."""
        (x0, z0), (x1, z1) = bounds
        shade_map = disc_map(crowns[:, [0, 2]], CROWN_REACH * crowns[:, 3], min_cell=0.25)
        fade = min(EDGE_FADE, 0.25 * min(x1 - x0, z1 - z0))

        def sun(x, z):
            return 1.0 - disc_weight(*shade_map, x, z)

        def likelihood(x, z):
            """The chance a plant grows at each site: none on rock or snow, thinner under the
            crowns, fading out towards the bounds."""
            edge = np.minimum.reduce([x - x0, x1 - x, z - z0, z1 - z]) / fade
            edge = np.clip(edge, 0.0, 1.0)
            p = edge * edge * (3.0 - 2.0 * edge) * (SHADED_SHARE + (1.0 - SHADED_SHARE) * sun(x, z))
            return p if terrain is None else p * (terrain.material(x, z) == GROUND)

        # How many plants: the density over the land that takes them, from a fixed grid.
        g = (np.arange(ESTIMATE_POINTS) + 0.5) / ESTIMATE_POINTS
        gx, gz = np.meshgrid(x0 + g * (x1 - x0), z0 + g * (z1 - z0))
        area = (x1 - x0) * (z1 - z0)
        n = int(round(min(MAX_PLANTS, PLANTS_PER_AREA * self.density * area
                          * float(likelihood(gx.ravel(), gz.ravel()).mean()))))
        protos = self.prototypes(first_material)
        if n == 0:
            return Plants(protos, np.zeros(0, np.int32), np.zeros((0, 3, 4)))
        # The plants keep apart by a share of their spacing where they grow most densely.
        densest = n / area
        rng = np.random.default_rng(int(branch_keys(tree_keys(seed, 1), np.zeros(1, np.uint64),
                                                    salt=SALT_COVER_PLACEMENT)[0]))

        def accept(x, z):
            return rng.uniform(size=x.shape) < likelihood(x, z)

        xz = poisson_disk(n, bounds, SPACING / math.sqrt(densest), rng, accept=accept)
        x, z = xz[:, 0], xz[:, 1]
        u = hash_uniform(branch_keys(tree_keys(seed, n), np.zeros(n, np.uint64),
                                     salt=SALT_COVER_CHOICE), 4)
        shares = np.cumsum(kind_shares(sun(x, z)), axis=1)
        kind = np.minimum((u[:, [0]] >= shares).sum(axis=1), len(KINDS) - 1)
        variant = np.minimum((u[:, 1] * VARIANTS).astype(np.int64), VARIANTS - 1)
        if terrain is None:
            base, up = np.full(n, y), np.tile([0.0, 1.0, 0.0], (n, 1))
        else:
            base, up = terrain.height(x, z), _ground_normals(terrain, x, z)
        scale = 0.7 + 0.6 * u[:, 3]
        transforms = _up_transforms(np.column_stack([x, base - SINK * scale, z]), up,
                                    2.0 * np.pi * u[:, 2], scale)
        return Plants(protos, (kind * VARIANTS + variant).astype(np.int32), transforms)


def _ground_normals(terrain, x: np.ndarray, z: np.ndarray, step: float = 0.25) -> np.ndarray:
    """float64 (n, 3): the terrain's unit normals at (x, z), by central differences."""
    dx = terrain.height(x + step, z) - terrain.height(x - step, z)
    dz = terrain.height(x, z + step) - terrain.height(x, z - step)
    n = np.column_stack([-dx, np.full(len(x), 2.0 * step), -dz])
    return n / np.linalg.norm(n, axis=1, keepdims=True)
