"""The land round the forest, past its bounds to the horizon: `surround="forest"` or "open".

A forest's bounds are where it was planted, not where the land ends: the terrain's far field
goes on to the horizon. With "forest" it carries forest at the planted forest's density and
mix, by the planted forest's rules (no tree on rock or snow, fewer towards the tree line,
`max_slope` and `density`, the species by their shares at each site):

- out to TREE_REACH past the bounds (five tree heights: the first rows), trees:
  Poisson-disk sites at the planted spacing, as many as fit, kept that far from the planted
  trees too, each an instance of one of its species' prototypes (the forest's own, or for a
  forest of unique trees a few of its trees), turned and sized as the planted instances are;
- past them, to the far field's end, a canopy: the far field's triangles, each split in
  CANOPY_SPLIT^2, lifted to domes of crowns and of their clumps of leaves where trees may
  grow, down to the ground where they may not and at the trees' end, with normals that lean
  at random corner by corner, in a material per species varied crown by crown. It is a few
  times the far field's triangles whatever the land's size, casts and takes shadows as the
  ground does, and like the land under it fades into the haze.

Nothing of the planted forest changes: the surround's keys come from the forest's seed and
the numbers after its trees', with salts of their own.

Imports params, hashing, geometry's mesh and instances and model/'s placement and terrain;
nothing from trace/ or app/.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import mesh as meshing
from ..geometry.instances import yaw_scale_transforms
from ..hashing import (SALT_CANOPY, SALT_SURROUND, SALT_SURROUND_SITES, branch_keys, hash_uniform,
                       mix64, tree_keys)
from ..params import GROUND, Material
from .placement import poisson_disk
from .terrain import LATTICE_X, LATTICE_Z, Terrain

SURROUNDS = ("forest", "open")
# How far past the bounds the surround is trees, out to the far field's next ring: five
# heights of a tree 20 high, whatever the land's size. That is the foreground of the default
# view over a small wood (its camera stands over the land round it) and the rows that hide
# what stands behind them from the forest's edge; past them the canopy, whose crowns read as
# trees from afar at a share of the cost (a pixel of foliage costs some three of grass: its
# rays pass through leaf card after leaf card).
TREE_REACH = 100.0
# At most this many trees round the forest: past it, the reach shrinks.
MAX_SURROUND_TREES = 250_000
# Points per side of the grids that measure where trees may grow, in the bounds and round them.
COVER_SAMPLES = 128
# The canopy's top: this share of the trees' mean height, and how much of a crown's colour
# its leaves keep (the crowns shade themselves).
CANOPY_SHARE = 0.75
CANOPY_SHADE = 0.7
# The canopy's crowns: each far-field triangle split into CANOPY_SPLIT^2, whose corners rise
# to domes of crowns on a jittered grid a crown apart, from CANOPY_ROUGHNESS below the mean
# height (between crowns) to as far above it (a crown's top). A crown hides this many times
# its footprint of the land seen from afar.
CANOPY_SPLIT = 3
CANOPY_ROUGHNESS = 0.4
# A crown's dome spans this share of its tree's width (its outermost twigs reach farther).
CANOPY_CROWN = 0.7
# A crown's clumps of leaves: this many across it, this share of its rise.
CANOPY_CLUMPS = 4.0
CANOPY_CLUMP_SHARE = 0.35
# How far each of the canopy's normals leans at random (a share of its length, each way).
CANOPY_TILT = 0.35
SEEN_COVER = 4.0
# The canopy's colour varies in patches this many crowns across (a crown of its own shade).
CANOPY_PATCH = 0.35
# A trunk's foot sinks to the lowest ground this far round it.
FOOT_REACH = 1.5


def check_surround(surround, terrain) -> str:
    """"forest" or "open"; None picks "forest" on land with relief, "open" on flat ground."""
    if surround is None:
        return "forest" if terrain is not None and terrain.shape.height > 0.0 else "open"
    if surround not in SURROUNDS:
        raise ValueError(f"surround must be one of {', '.join(SURROUNDS)}, got {surround!r}")
    return surround


def _distance_past(bounds, x, z) -> np.ndarray:
    """How far each point (x, z) lies outside the rectangle, along x or z (the far field's
    rings are rectangles at such distances)."""
    (x0, z0), (x1, z1) = bounds
    return np.maximum.reduce([x0 - x, x - x1, z0 - z, z - z1, np.zeros_like(x)])


@dataclass(frozen=True)
class Surround:
    """What stands round a forest: trees (sites float64 (S, 3), species int64 (S,), uniforms
    (S, 3) for the prototype, turn and size) out to `reach` past the land's bounds, and past
    them the canopy: the far field's triangles there, split (float64 (C, 3, 3), on the
    ground), how far each corner may rise, as a share of the crowns' height (C, 3), each one's
    species (C,), and the key its crowns' places and sizes hash from. `density`: the planted
    trees per unit of land that may take them."""

    positions: np.ndarray
    species: np.ndarray
    uniforms: np.ndarray
    reach: float
    density: float
    canopy: np.ndarray
    canopy_lift: np.ndarray
    canopy_species: np.ndarray
    crown_key: int

    @classmethod
    def plant(cls, land: Terrain, bounds, seed: int, planted: np.ndarray, min_distance: float,
              mix, present: np.ndarray, weight) -> "Surround":
        """What stands round `planted` (float64 (N, 3), the forest's trees in `bounds`) on
        `land` (the forest's terrain, or plain ground), past the land's bounds: trees as dense
        as the planted ones where `weight(x, z, height, slope)` (the planted forest's rules:
        how densely trees may stand, in [0, 1]) lets them, then the canopy; of the species
        `present` (bool (S,): those with prototypes) by the mix's shares at each site."""
        (x0, z0), (x1, z1) = bounds
        u = (np.arange(COVER_SAMPLES) + 0.5) / COVER_SAMPLES
        gx, gz = np.meshgrid(x0 + u * (x1 - x0), z0 + u * (z1 - z0))
        gx, gz = gx.ravel(), gz.ravel()
        height, slope, material = land.surface(gx, gz)
        inside = ((material == GROUND) * weight(gx, gz, height, slope)).mean()
        density = len(planted) / max(inside * (x1 - x0) * (z1 - z0), 1e-12)

        def beyond(x, z, reach):
            """How densely trees may stand at (x, z) past the land's bounds, within reach."""
            height, slope, material = land.far_surface(x, z)
            ok = (material == GROUND) & (_distance_past(land.bounds, x, z) < reach)
            w = np.zeros(len(x))
            w[ok] = weight(x[ok], z[ok], height[ok], slope[ok])
            return w

        reach, count = cls._reach(land, density, beyond)
        (lx0, lz0), (lx1, lz1) = land.bounds
        outer = ((lx0 - reach, lz0 - reach), (lx1 + reach, lz1 + reach))
        rng = np.random.default_rng(int(branch_keys(tree_keys(seed, 1), np.zeros(1, np.uint64),
                                                     salt=SALT_SURROUND_SITES)[0]))
        xz = poisson_disk(count, outer, min_distance, rng,
                          accept=lambda x, z: rng.uniform(size=len(x)) < beyond(x, z, reach),
                          existing=planted[:, [0, 2]], fewer=True) if count else np.zeros((0, 2))
        x, z = xz[:, 0], xz[:, 1]
        height, slope, _ = land.far_surface(x, z)
        keys = branch_keys(tree_keys(seed, len(planted) + len(x))[len(planted):],
                           np.zeros(len(x), np.uint64), salt=SALT_SURROUND)
        u = hash_uniform(keys, 4)
        species = choose(mix, present, x, z, height, slope, u[:, 0])
        # A trunk's foot on the lowest ground round it, so that none floats on a slope.
        turn = 2.0 * np.pi * np.arange(8) / 8
        round_x = x[:, None] + FOOT_REACH * np.cos(turn)
        round_z = z[:, None] + FOOT_REACH * np.sin(turn)
        ground = land.far_surface(round_x.ravel(), round_z.ravel())[0].reshape(len(x), 8)
        foot = np.nanmin(np.column_stack([ground, height]), axis=1) if len(x) else height
        canopy, lift, canopy_species = _canopy(land, reach, seed, mix, present, weight)
        crown_key = int(branch_keys(tree_keys(seed, 1), np.zeros(1, np.uint64), salt=SALT_CANOPY)[0])
        return cls(np.column_stack([x, foot, z]), species, u[:, 1:], reach, density,
                   canopy, lift, canopy_species, crown_key)

    @staticmethod
    def _reach(land: Terrain, density: float, beyond) -> tuple[float, int]:
        """Where the trees end past the land's bounds (a far-field ring's outer edge, so that
        the canopy starts on whole rings) and how many stand within it, at `density` where
        `beyond(x, z, reach)` lets them."""
        (x0, z0), (x1, z1) = land.bounds
        far = land.far_triangles()[0]
        edges = np.unique(_distance_past(land.bounds, far[:, :, 0], far[:, :, 2]))
        want = TREE_REACH
        u = (np.arange(COVER_SAMPLES) + 0.5) / COVER_SAMPLES
        while True:
            reach = float(edges[min(np.searchsorted(edges, want), len(edges) - 1)])
            gx, gz = np.meshgrid(x0 - reach + u * (x1 - x0 + 2 * reach),
                                 z0 - reach + u * (z1 - z0 + 2 * reach))
            area = (x1 - x0 + 2 * reach) * (z1 - z0 + 2 * reach)
            count = int(round(density * beyond(gx.ravel(), gz.ravel(), reach).mean() * area))
            if count <= MAX_SURROUND_TREES or reach <= edges[1]:
                return reach, min(count, MAX_SURROUND_TREES)
            want = 0.5 * reach

    def instances(self, species_of_prototype: np.ndarray, variation: float):
        """int64 (S,) the prototype of each tree, among its species' (species_of_prototype
        sorted), and float (S, 3, 4) transforms: a turn and a size as the planted instances
        get, on its site."""
        first = np.searchsorted(species_of_prototype, self.species)
        many = np.bincount(species_of_prototype, minlength=self.species.max(initial=0) + 1)[self.species]
        prototype = first + np.minimum((self.uniforms[:, 0] * many).astype(np.int64), many - 1)
        scale = 1.0 + 0.4 * variation * (2.0 * self.uniforms[:, 2] - 1.0)
        return prototype, yaw_scale_transforms(self.positions, 2.0 * np.pi * self.uniforms[:, 1], scale)

    def canopy_triangles(self, height: float, crown: float) -> np.ndarray:
        """float32 (C, 3, 3): the canopy with its crowns `height` high on average and `crown`
        units across."""
        lifted = self.canopy.copy()
        x, z = lifted[:, :, 0], lifted[:, :, 2]
        lifted[:, :, 1] += height * self.canopy_lift * _crowns(x, z, CANOPY_CROWN * crown, self.crown_key)
        return lifted.astype(np.float32)


def canopy_normals(triangles: np.ndarray, key: int) -> np.ndarray:
    """uint32 (C, 3) normal codes of the canopy: its smooth normals, each corner's tilted by
    up to CANOPY_TILT at random (hashed from where it is, so that the triangles round a corner
    agree): leaves facing every way, lit and shaded speck by speck."""
    normals = meshing.decode_normals(meshing.smooth_normals(triangles)).reshape(-1, 3)
    bits = np.ascontiguousarray(triangles, np.float32).reshape(-1, 3).view(np.uint32).astype(np.uint64)
    with np.errstate(over="ignore"):
        corner = mix64(bits[:, 0] * np.uint64(LATTICE_X) ^ bits[:, 2] * np.uint64(LATTICE_Z)
                       ^ np.uint64(key))
    tilt = CANOPY_TILT * (2.0 * hash_uniform(corner, 3) - 1.0)
    return meshing.encode_normals(normals + tilt).reshape(-1, 3)


def _crowns(x: np.ndarray, z: np.ndarray, crown: float, key: int) -> np.ndarray:
    """How high the canopy rises at points (x, z), a share of its mean height: domes of crowns
    `crown` across, and on them domes of their clumps of leaves (CANOPY_CLUMPS to a crown);
    CANOPY_ROUGHNESS below the mean between them, as far above it at a crown's top."""
    with np.errstate(over="ignore"):
        clumps_key = int(mix64(np.array([(key + 1) & (2**64 - 1)], np.uint64))[0])
    top = ((1.0 - CANOPY_CLUMP_SHARE) * _domes(x, z, crown, key)
           + CANOPY_CLUMP_SHARE * _domes(x, z, crown / CANOPY_CLUMPS, clumps_key))
    return 1.0 - CANOPY_ROUGHNESS + 2.0 * CANOPY_ROUGHNESS * top


def _domes(x: np.ndarray, z: np.ndarray, size: float, key: int) -> np.ndarray:
    """float64 in [0, 1]: at points (x, z), the highest of round domes about `size` across, one
    in each cell of a grid `size` wide, at a place and of a size hashed from the cell and
    `key` (some overlap, some leave gaps)."""
    ci, cj = np.floor(x / size).astype(np.int64), np.floor(z / size).astype(np.int64)
    dome = np.zeros(x.shape)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            i, j = ci + di, cj + dj
            with np.errstate(over="ignore"):
                cell = mix64(i.astype(np.uint64) * np.uint64(LATTICE_X)
                             ^ j.astype(np.uint64) * np.uint64(LATTICE_Z) ^ np.uint64(key))
            u = hash_uniform(cell.ravel(), 3).reshape(*x.shape, 3)
            dx, dz = x / size - (i + u[..., 0]), z / size - (j + u[..., 1])
            radius = 0.45 + 0.25 * u[..., 2]
            dome = np.maximum(dome, np.sqrt(np.clip(1.0 - (dx * dx + dz * dz) / (radius * radius), 0.0, 1.0)))
    return dome


def _split(triangles: np.ndarray, values: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Each triangle (T, 3, 3) as k^2 of the same winding, and the per-corner `values` (T, 3)
    interpolated to theirs. A point is its corners' weighted sum (integer weights, then over
    k), so the two triangles on an edge make its points to the same bits: no cracks."""
    lattice = [(i, j) for j in range(k + 1) for i in range(k + 1 - j)]
    number = {p: n for n, p in enumerate(lattice)}
    small = [(number[i, j], number[i + 1, j], number[i, j + 1]) for i, j in lattice if i + j < k]
    small += [(number[i + 1, j], number[i + 1, j + 1], number[i, j + 1]) for i, j in lattice
              if i + j < k - 1]
    w = np.array([(k - i - j, i, j) for i, j in lattice], np.float64)      # (P, 3)

    def at(corners):      # (T, 3, ...) -> (T, P, ...)
        c = [corners[:, n, None] for n in range(3)]
        shape = (1, -1) + (1,) * (corners.ndim - 2)
        return (c[0] * w[:, 0].reshape(shape) + c[1] * w[:, 1].reshape(shape)
                + c[2] * w[:, 2].reshape(shape)) / k
    small = np.array(small)
    return (at(triangles)[:, small].reshape(-1, 3, 3), at(values)[:, small].reshape(-1, 3))


def _canopy(land: Terrain, reach: float, seed: int, mix, present: np.ndarray, weight):
    """The far field's triangles past `reach` where trees may grow, each split CANOPY_SPLIT^2
    times, how far each corner rises (a share of the crowns' height, at most 1) and each
    one's species by the mix's shares at its first triangle's middle."""
    far, material = land.far_triangles()
    keep = _distance_past(land.bounds, far[:, :, 0], far[:, :, 2]).min(axis=1) >= reach
    far, material = far[keep], material[keep]
    points, vertex = np.unique(far.reshape(-1, 3), axis=0, return_inverse=True)
    vertex = vertex.reshape(-1)
    # A corner rises as far as trees may grow there, and not at all where it touches rock,
    # snow or the trees' end: the sheet comes down to the ground at every edge.
    x, y, z = points.T
    # (Slope 0 for max_slope and density: steep cells are rock, the material's rule.)
    rises = weight(x, z, y, np.zeros(len(points))) * (_distance_past(land.bounds, x, z) > reach)
    np.minimum.at(rises, vertex, np.repeat(material == GROUND, 3).astype(np.float64))
    lift = rises[vertex].reshape(-1, 3)
    keep = lift.max(axis=1) > 0.0
    far, lift = far[keep], lift[keep]
    middle = far.mean(axis=1)
    with np.errstate(over="ignore"):
        keys = mix64(np.arange(len(far), dtype=np.uint64) + branch_keys(
            tree_keys(seed, 1), np.zeros(1, np.uint64), salt=SALT_SURROUND)[0])
    species = choose(mix, present, middle[:, 0], middle[:, 2], middle[:, 1],
                     np.zeros(len(far)), hash_uniform(keys, 1)[:, 0])
    far, lift = _split(far, lift, CANOPY_SPLIT)
    # The split's new corners rise no higher than trees may grow where they are either.
    x, y, z = (far[:, :, a].ravel() for a in range(3))
    lift = np.minimum(lift, (weight(x, z, y, np.zeros(len(x)))
                             * (_distance_past(land.bounds, x, z) > reach)).reshape(lift.shape))
    return far, lift, np.repeat(species, CANOPY_SPLIT * CANOPY_SPLIT)


def choose(mix, present: np.ndarray, x, z, height, slope, u: np.ndarray) -> np.ndarray:
    """int64 (n,): a species per site by the mix's shares there, among those `present`
    (the first present one where the shares leave none)."""
    if len(mix) == 1:
        return np.zeros(len(x), np.int64)
    w = mix.weights(x, z, height, slope) * present
    total = w.sum(axis=1)
    cumulative = np.cumsum(w / np.where(total > 0, total, 1.0)[:, None], axis=1)
    species = np.minimum((u[:, None] >= cumulative).sum(axis=1), len(mix) - 1)
    species[total <= 0] = int(np.argmax(present))
    # A share rounded up to the last species may land on one not present.
    return np.where(present[species], species, int(np.argmax(present)))


def crown_cover(density: float, crown: float) -> float:
    """How much of the land crowns `crown` units across hide, `density` of them per unit of
    it, seen from afar: each hides its footprint many times over at a low angle (SEEN_COVER),
    the crowns overlapping at random."""
    return 1.0 - float(np.exp(-SEEN_COVER * density * np.pi * crown * crown / 4.0))


def canopy_material(leaves: Material, ground: Material, cover: float, crown: float) -> Material:
    """A canopy's look: its species' leaf colour in the crowns' own shade, towards the
    ground's where the crowns hide less of it (`cover` in [0, 1], crown_cover), mottled in
    patches of a few crowns (`crown` units across) of one shade."""
    leaf = np.asarray(leaves.color) * CANOPY_SHADE
    color = tuple(cover * leaf + (1.0 - cover) * np.asarray(ground.color))
    return Material(color=color, ka=0.3, kd=0.7, ks=0.0, shininess=1.0, variation=0.6,
                    noise_scale=max(CANOPY_PATCH * crown, 1e-3), noise_seed=ground.noise_seed)
