"""The forest: trees placed on a rectangle, grown together, meshed, exported.

Imports params, hashing, geometry/ and the other model/ modules; nothing from trace/ or app/.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np

from ..geometry import mesh as meshing
from ..geometry.instances import InstancedMesh, yaw_scale_transforms
from ..geometry.skin import Posed
from ..params import (BARK, DEFAULT_GROUND, GROUND, LEAF, ROCK_MATERIAL, SNOW, SNOW_MATERIAL,
                     COORD_LIMIT, Material, TreeParams, check_bounds, check_color, check_int,
                     check_real)
from .cover import (KINDS as COVER_KINDS, MATERIALS as COVER_MATERIALS, SWAYING as COVER_SWAYING,
                    VARIANTS as COVER_VARIANTS, GroundCover)
from .placement import exclusion_radius, poisson_disk
from .species import SpeciesMix
from .stand import Stand
from .surround import (CANOPY_SHARE, MAX_SURROUND_TREES, TREE_REACH, Surround, canopy_material,
                       canopy_normals, check_surround, crown_cover)
from .terrain import Terrain
from .wind import (MAX_MOMENTS, MOMENT_SHIFT, MOMENTS, REF_SPEED, Rig, Wind, bone_holds,
                   check_time, clearance, ground_holds, ground_reach, instance_leans, low_points,
                   moment, moment_of, pose_cards, response, skin_of, skinned, skirt)
from ..hashing import (SALT_PROTOTYPE_CHOICE, SALT_PROTOTYPE_KEYS, SALT_SPECIES, branch_keys,
                       hash_uniform, tree_keys)

DEFAULT_BOUNDS = ((-40.0, -40.0), (40.0, 40.0))
# How many trees memory allows is check_memory's to say; this ceiling is the data types': the
# instances (the trees, those round them and the ground cover's plants) and the placement's
# points are numbered in int32 (InstancedMesh.prototype_ids, the kernels' Instance records,
# placement's grids), so the trees keep to half of int32's range.
MAX_TREES = 2**30
# About 50 M triangles: past this a forest no longer fits a workstation's memory. With
# prototypes, only the prototypes' branches count.
MAX_BRANCHES = 2_000_000
# A forest of unique trees lends at most this many of them to stand round it.
SURROUND_PROTOTYPES = 16

# A forest's peak memory through a render (placement, growth, meshing, the acceleration
# structure and the picture): the process with the OpenCL runtime, and bytes per instance (a
# tree planted or round the forest: its site, transforms, species, the placement's grid cells,
# its world box and TLAS record), per grown tree (a prototype or a unique tree: branches, its
# mesh and BLAS) and per cell of a terrain's grid (its heights, two triangles with normals and
# uvs, their BLAS). Fitted to the command line's measured peaks of landscapes of 1,000 to
# 1,000,000 trees, so that a refusal rests on what a render takes, not on a guess
# (docs/benchmarks.md, "A million trees", gives the fit).
MEMORY_BASE = 0.6e9
BYTES_PER_INSTANCE = 700
BYTES_PER_GROWN_TREE = 1.8e6
BYTES_PER_TERRAIN_CELL = 700
# A full-grown tree of the presets has some 650 to 800 branches (the mix's 652, ordinary's 782):
# growth refuses a forest past MAX_BRANCHES, so at most this many grown trees' memory counts.
BRANCHES_PER_TREE = 700


def memory_needed(n_trees: int, bounds, prototypes: int | None = None, terrain_cells: int = 0,
                  surround: bool = False, grown: bool = True) -> float:
    """Bytes a forest of `n_trees` on `bounds` takes at its peak through a render, from the
    fitted MEMORY_BASE and bytes per instance, grown tree and terrain cell: `prototypes` trees
    grown (None: every tree unique; none counted unless `grown`: seedlings), a terrain of
    `terrain_cells` grid cells (0: none) and, with `surround`, the trees round the forest as
    dense as its own out to TREE_REACH."""
    (x0, z0), (x1, z1) = bounds
    ring = ((x1 - x0 + 2 * TREE_REACH) * (z1 - z0 + 2 * TREE_REACH) / ((x1 - x0) * (z1 - z0)) - 1.0)
    round_it = min(n_trees * ring, MAX_SURROUND_TREES) if surround else 0.0
    trees = n_trees if prototypes is None else min(prototypes, n_trees)
    trees = min(trees, MAX_BRANCHES // BRANCHES_PER_TREE) if grown else 0
    return (MEMORY_BASE + BYTES_PER_INSTANCE * (n_trees + round_it)
            + BYTES_PER_GROWN_TREE * trees + BYTES_PER_TERRAIN_CELL * terrain_cells)


def machine_memory() -> tuple[int, int]:
    """This machine's memory in bytes: (total, available now), from the kernel (the pages
    free and reclaimable; os.sysconf's free pages where /proc/meminfo is not)."""
    page = os.sysconf("SC_PAGE_SIZE")
    total = os.sysconf("SC_PHYS_PAGES") * page
    try:
        with open("/proc/meminfo") as f:
            fields = dict(line.split(":", 1) for line in f)
        return total, int(fields["MemAvailable"].split()[0]) * 1024
    except (OSError, KeyError, ValueError):
        return total, os.sysconf("SC_AVPHYS_PAGES") * page


def check_memory(name: str, n_trees: int, bounds, prototypes: int | None = None,
                 terrain_cells: int = 0, surround: bool = False, grown: bool = True,
                 memory=None) -> None:
    """Raise ValueError naming `name` (the number of trees' parameter or flag), the memory the
    forest needs (memory_needed) and the machine's when it needs more than is available;
    `memory` is (total, available) bytes, the machine's (machine_memory) unless given."""
    need = memory_needed(n_trees, bounds, prototypes, terrain_cells, surround, grown)
    total, available = machine_memory() if memory is None else memory
    if need <= available:
        return
    what = ["unique trees" if prototypes is None else f"{min(prototypes, n_trees):,} prototypes"]
    if terrain_cells:
        what.append(f"a terrain of {terrain_cells:,} cells")
    raise ValueError(f"{name}={n_trees:,} needs about {need / 1e9:.1f} GB of memory ("
                     f"{', '.join(what)}), and this machine has {available / 1e9:.1f} GB available "
                     f"of {total / 1e9:.1f} GB: use fewer trees, fewer prototypes or a coarser terrain")


# How far round a site its trunk's foot may reach (m): the ground's fall over these distances
# sinks the foot, so that a tree on a crest is as deep in the ground as one on a slope.
FOOT_REACH = (1.0, 2.0, 4.0)
FOOT_SLICE = 1 << 15


def foot_slopes(terrain, x: np.ndarray, z: np.ndarray) -> np.ndarray:
    """Degrees: the steepest the ground falls away from each site (x, z), under it or towards
    points FOOT_REACH round it."""
    slope = terrain.slope(x, z)
    turn = 2.0 * np.pi * np.arange(8) / 8
    reach = np.asarray(FOOT_REACH)[:, None]
    dx, dz = (reach * np.cos(turn)).ravel(), (reach * np.sin(turn)).ravel()
    fall = np.empty(len(x))
    # A slice of sites at a time: a million sites' 24 points each would be 190 MB an array.
    for a in range(0, len(x), FOOT_SLICE):
        sx, sz = x[a:a + FOOT_SLICE], z[a:a + FOOT_SLICE]
        drop = terrain.height(sx, sz)[:, None] - terrain.height(sx[:, None] + dx, sz[:, None] + dz)
        fall[a:a + FOOT_SLICE] = np.degrees(np.arctan(np.max(drop / np.hypot(dx, dz), axis=1)))
    return np.maximum(slope, fall)


def _site_weight(terrain, max_slope: float, density):
    """How densely trees may stand at sites (x, z, height, slope), in [0, 1]: none steeper than
    max_slope, fewer towards the terrain's tree line, thinned by `density`. (Rock and snow are
    the material's under the site.)"""
    def weight(x: np.ndarray, z: np.ndarray, height: np.ndarray, slope: np.ndarray) -> np.ndarray:
        w = (slope <= max_slope) * (terrain.below_tree_line(height) if terrain is not None
                                    else np.ones_like(x))
        if density is not None:
            d = np.asarray(density(x, z, height, slope), dtype=np.float64)
            if d.shape != x.shape or not np.isfinite(d).all() or (d < 0).any() or (d > 1).any():
                raise ValueError("density must return one value in [0, 1] per site")
            w = w * d
        return w
    return weight


def _site_test(terrain, max_slope: float, density, rng: np.random.Generator):
    """The placement's test of candidate sites, or None where every site will do."""
    if terrain is None and density is None:
        return None
    weight = _site_weight(terrain, max_slope, density)

    def accept(x: np.ndarray, z: np.ndarray) -> np.ndarray:
        if terrain is None:
            return rng.uniform(size=x.shape) < weight(x, z, np.zeros_like(x), np.zeros_like(x))
        # No tree on rock or snow, fewer towards the tree line.
        height, slope, material = terrain.surface(x, z)
        return rng.uniform(size=x.shape) < (material == GROUND) * weight(x, z, height, slope)
    return accept


class Forest:
    """Trees on a rectangle, all grown together; see `Forest.generate`.

    Each species of the mix is a Stand. With `prototypes` the stands grow that many distinct
    trees and every site holds an instance of one: `prototype_of` (N,) and `transforms`
    (N, 3, 4), object to world (a turn about the vertical and a uniform scale, then the site).
    `cover` is its GroundCover, or None.
    """

    def __init__(self, positions: np.ndarray, mix: SpeciesMix, species_of_tree: np.ndarray, *,
                 seed: int, bounds, y: float, variation: float, ground: Material, terrain=None,
                 prototypes: int | None = None, ground_cover: float | None = None):
        self.cover = None if ground_cover is None else GroundCover(ground_cover)
        self.positions = np.asarray(positions, dtype=np.float64)
        self.mix = mix
        self.species_of_tree = species_of_tree
        self.terrain = terrain
        self.seed = seed
        self.bounds = bounds
        self.y = y
        self.variation = variation
        self.ground = ground
        self.keys = tree_keys(seed, len(self.positions))
        self.surround: Surround | None = None    # what stands past the bounds (generate's)
        self._still = None      # for posing: (growth, still mesh, the trees' mesh, its rig)
        counts = np.bincount(species_of_tree, minlength=len(mix))
        # The ground's fall round each tree sinks its trunk's foot deep enough for it.
        slopes = (np.zeros(self.n_trees) if terrain is None
                  else foot_slopes(terrain, self.positions[:, 0], self.positions[:, 2]))
        self.stands: list[Stand] = []
        if prototypes is None:
            self.prototype_of = self.transforms = None
            for k in np.flatnonzero(counts):
                trees = np.flatnonzero(species_of_tree == k)
                self.stands.append(Stand(mix.species[k], self.keys[trees], self.positions[trees],
                                         variation, trees, slopes=slopes[trees]))
            return
        # Prototypes: shared out over the species, each with its own key and variation,
        # grown at the origin; each site then picks one of its species' prototypes.
        species_of_prototype = mix.allocate(min(prototypes, self.n_trees), counts)
        n_protos = len(species_of_prototype)
        proto_keys = branch_keys(tree_keys(seed, n_protos), np.zeros(n_protos, np.uint64), salt=SALT_PROTOTYPE_KEYS)
        first = np.searchsorted(species_of_prototype, np.arange(len(mix)))
        many = np.bincount(species_of_prototype, minlength=len(mix))
        u = hash_uniform(branch_keys(self.keys, np.zeros(self.n_trees, np.uint64), salt=SALT_PROTOTYPE_CHOICE), 3)
        s = species_of_tree
        self.prototype_of = (first[s] + np.minimum((u[:, 0] * many[s]).astype(np.int64), many[s] - 1))
        # A prototype stands on the steepest of its instances' sites (an instance turns and
        # scales it uniformly, which keeps slopes).
        proto_slopes = np.zeros(n_protos)
        np.maximum.at(proto_slopes, self.prototype_of, slopes)
        for k in np.unique(species_of_prototype):
            protos = np.flatnonzero(species_of_prototype == k)
            self.stands.append(Stand(mix.species[k], proto_keys[protos], np.zeros((len(protos), 3)),
                                     variation, protos, sized=False, slopes=proto_slopes[protos]))
        scale = 1.0 + 0.4 * variation * (2.0 * u[:, 2] - 1.0)
        self.transforms = yaw_scale_transforms(self.positions, 2.0 * np.pi * u[:, 1], scale)
        self.species_of_prototype = species_of_prototype

    @classmethod
    def generate(cls, n_trees: int, bounds=None, y: float = 0.0, seed: int = 0,
                 params: TreeParams | None = None, preset=None, iterations: int | None = None,
                 variation: float = 0.2, min_distance: float | None = None, ground_color=None,
                 terrain=None, max_slope: float = 90.0, density=None,
                 prototypes: int | None = None, ground_cover: float | None = None,
                 surround: str | None = "open") -> "Forest":
        """Place `n_trees` on the rectangle and grow them.

        Trees stand at least `min_distance` apart (default: the paper's exclusion
        radius R = sqrt(K*S/(N*pi)), K = 0.5, which always fits on open ground); if
        they cannot fit, ValueError says how many did. On a `terrain` (a Terrain
        whose bounds hold the forest's; `bounds` defaults to the terrain's) every
        tree stands at the surface's height under it, none where the slope is over
        `max_slope` degrees, and `density(x, z, height, slope)` (arrays in, values in
        [0, 1] out) thins the trees where it is low; none grows on the terrain's rock or
        snow, and they thin out towards its tree line (Terrain.tree_cover).

        `params` or `preset` gives the trees' looks: a preset name (default "ordinary"; on
        a terrain with a tree line, mountains, birch in the valleys and spruce higher up), or
        a species mix, {"northern": 0.6, "birch": 0.4} or "northern:0.6,birch:0.4", whose
        shares are normalised; a share may be a function of (x, z, height, slope) like
        `density`, weighing the species site by site. `iterations` growth steps follow
        (default: each species' preset's, 250 for bare params; 0 leaves seedlings).
        `variation` in [0, 1] jitters each tree's parameters and size.

        `prototypes` P grows only P distinct trees, shared out over the species by their
        numbers, and places every tree as an instance of one of its species' prototypes,
        turned about the vertical and scaled by the variation; at most one per tree.
        None keeps every tree unique.

        `ground_cover` D in (0, 4] lays grass, ferns, herbs and leaf litter on the ground of the
        bounds, D times model/cover.py's plants per square unit (1.5 on open grass at D = 1),
        thinner under the crowns and none on rock or snow; None (the default) lays none. The
        trees are the same with it or without.

        `surround` is what stands past the land's bounds (the terrain's, else `bounds`), on
        the land that goes on to the horizon: "forest", more of the same forest at the same
        density and mix and by the same rules, instanced trees near the bounds and a canopy
        over the far field past them (model/surround.py), or "open" (the default), bare land.
        None picks as the command line does: "forest" on a terrain with relief, "open" on flat
        ground. The planted trees are the same either way. The same arguments give the same
        forest, bit for bit.
        """
        n_trees = check_int("n_trees", n_trees, 1, MAX_TREES)
        cover = None if ground_cover is None else GroundCover(ground_cover).density
        if prototypes is not None:
            prototypes = check_int("prototypes", prototypes, 1, MAX_TREES)
        if terrain is not None and not isinstance(terrain, Terrain):
            raise ValueError(f"terrain must be a Terrain (e.g. Terrain('hills')), got {terrain!r}")
        if bounds is None:
            bounds = terrain.bounds if terrain is not None else DEFAULT_BOUNDS
        bounds = check_bounds(bounds)
        max_slope = check_real("max_slope", max_slope, 0.0, 90.0)
        if terrain is not None:
            (tx0, tz0), (tx1, tz1) = terrain.bounds
            (x0, z0), (x1, z1) = bounds
            if x0 < tx0 or z0 < tz0 or x1 > tx1 or z1 > tz1:
                raise ValueError(f"bounds {bounds} must lie within the terrain's {terrain.bounds}")
        if density is not None and not callable(density):
            raise ValueError("density must be a function of (x, z, height, slope) giving values in [0, 1]")
        y = check_real("y", y, -COORD_LIMIT, COORD_LIMIT)
        seed = check_int("seed", seed, 0, 2**63 - 1)
        variation = check_real("variation", variation, 0.0, 1.0)
        surround = check_surround(surround, terrain)
        mix = SpeciesMix.of(preset, params, terrain)
        if iterations is not None:
            iterations = check_int("iterations", iterations, 0, 100_000)
        ground = DEFAULT_GROUND if ground_color is None else dataclasses.replace(
            DEFAULT_GROUND, color=check_color("ground_color", ground_color))
        check_memory("n_trees", n_trees, bounds, prototypes,
                     0 if terrain is None else terrain.shape.resolution ** 2, surround == "forest",
                     grown=iterations != 0)

        radius = exclusion_radius(n_trees, bounds)
        if min_distance is not None:
            radius = check_real("min_distance", min_distance, 0.0, 1e7)
        rng = np.random.default_rng(seed)
        xz = poisson_disk(n_trees, bounds, radius, rng, accept=_site_test(terrain, max_slope, density, rng))
        x, z = xz[:, 0], xz[:, 1]
        base = np.full(n_trees, y) if terrain is None else terrain.height(x, z)
        slope = np.zeros(n_trees) if terrain is None else terrain.slope(x, z)
        keys = tree_keys(seed, n_trees)
        u = hash_uniform(branch_keys(keys, np.zeros(n_trees, np.uint64), salt=SALT_SPECIES), 1)[:, 0]
        species = mix.choose(x, z, base, slope, u)
        forest = cls(np.column_stack((x, base, z)), mix, species, seed=seed, bounds=bounds, y=y,
                     variation=variation, ground=ground, terrain=terrain, prototypes=prototypes,
                     ground_cover=cover)
        if surround == "forest":
            forest.surround = Surround.plant(forest.land, bounds, seed, forest.positions, radius, mix,
                                             forest._surround_species(),
                                             _site_weight(terrain, max_slope, density))
        forest.grow(iterations={s.name: s.iterations for s in mix.species}
                    if iterations is None else iterations)
        return forest

    @property
    def n_trees(self) -> int:
        return len(self.positions)

    @property
    def instanced(self) -> bool:
        return self.prototype_of is not None

    @property
    def n_prototypes(self) -> int | None:
        return len(self.species_of_prototype) if self.instanced else None

    @property
    def params(self) -> TreeParams:
        """The first species' parameters (the only ones of a one-species forest)."""
        return self.mix.species[0].params

    @property
    def branches(self):
        """The first stand's branches: every tree's of a one-species forest."""
        return self.stands[0].branches

    @property
    def steps(self) -> int:
        return max(stand.steps for stand in self.stands)

    @property
    def n_branches(self) -> int:
        return sum(len(stand.branches) for stand in self.stands)

    def grow(self, feed: float | None = None, iterations=1,
             progress: Callable[[int, int], None] | None = None) -> "Forest":
        """Feed every tree `feed` (default: its species' feed) `iterations` times: a count, or
        a mapping of species name to count. With prototypes, the prototypes grow and every
        instance follows.

        May be called again and again (the paper's "Grow"); `progress(done, total)`
        is called after each step.
        """
        if feed is not None:
            feed = check_real("feed", feed, 0.0, 1e6, lo_open=True)
        if isinstance(iterations, dict):
            unknown = set(iterations) - {s.species.name for s in self.stands}
            if unknown:
                raise ValueError(f"iterations names species {sorted(unknown)} that this forest "
                                 f"does not have; it has {[s.species.name for s in self.stands]}")
            steps = [check_int(f"iterations[{s.species.name!r}]", iterations.get(s.species.name, 0),
                               0, 100_000) for s in self.stands]
        else:
            steps = [check_int("iterations", iterations, 0, 100_000)] * len(self.stands)
        total = max(steps, default=0)
        for i in range(total):
            for stand, count in zip(self.stands, steps):
                if i < count:
                    stand.grow_step(feed)
            if self.n_branches > MAX_BRANCHES:
                grown = "prototypes" if self.instanced else "trees"
                raise ValueError(
                    f"the forest outgrew {MAX_BRANCHES:,} branches after {self.steps} steps "
                    f"({len(self.keys if not self.instanced else self.species_of_prototype)} "
                    f"{grown}, feed {feed if feed is not None else self.params.feed:g}): use fewer "
                    f"{grown}, iterations or feed")
            if progress is not None:
                progress(i + 1, total)
        return self

    def _material_ids(self, k: int) -> tuple[int, int]:
        """Bark and leaf material ids of species k: BARK and LEAF for the first, then pairs
        after the ground's."""
        return (BARK, LEAF) if k == 0 else (SNOW + 2 * k - 1, SNOW + 2 * k)

    def materials(self) -> tuple[Material, ...]:
        """Materials indexed by material id: BARK, LEAF, GROUND, ROCK, SNOW, then the bark
        and leaves of each further species."""
        # The ground's colour noise follows the terrain's seed (the forest's on plain ground).
        seed = (self.terrain.seed if self.terrain is not None else self.seed) & 0xFFFFFFFF
        out = [dataclasses.replace(m, noise_seed=seed)
               for m in (self.ground, ROCK_MATERIAL, SNOW_MATERIAL)]
        out = [self.params.bark, self.params.leaf, *out]
        for sp in self.mix.species[1:]:
            out += [sp.params.bark, sp.params.leaf]
        if self.cover is not None:
            out += [COVER_MATERIALS[kind] for kind in COVER_KINDS]
        return tuple(out)

    def material_names(self) -> tuple[str, ...]:
        cover = () if self.cover is None else tuple(f"cover_{kind}" for kind in COVER_KINDS)
        if len(self.mix) == 1:
            return ("bark", "leaves", "ground", "rock", "snow") + cover
        names = [f"{self.mix.species[0].name}_{part}" for part in ("bark", "leaves")]
        names += ["ground", "rock", "snow"]
        for sp in self.mix.species[1:]:
            names += [f"{sp.name}_bark", f"{sp.name}_leaves"]
        return tuple(names) + cover

    def _tree_parts(self) -> list:
        parts = []
        for stand in self.stands:
            k = self.mix.species.index(stand.species)
            parts += stand.mesh_parts(*self._material_ids(k))
        return parts

    @functools.cached_property
    def land(self) -> Terrain:
        """What the forest stands on to the horizon: its terrain, or plain ground at y."""
        return self.terrain if self.terrain is not None else Terrain("plain", self.bounds, y=self.y)

    def _ground(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The ground to the horizon: triangles, material ids, smooth normals and uvs, each
        corner's world (x, z): a texture on the ground then keeps its scale whatever the
        cells' sizes."""
        triangles, material_ids = self.land.triangles()
        return (triangles, material_ids, meshing.smooth_normals(triangles),
                np.ascontiguousarray(triangles[..., ::2]))

    def _surround_species(self) -> np.ndarray:
        """bool (S,): the species that have prototypes for the trees round the forest."""
        species = self.species_of_prototype if self.instanced else self._surround_prototypes()[1]
        return np.bincount(species, minlength=len(self.mix)) > 0

    def _surround_prototypes(self) -> tuple[np.ndarray, np.ndarray]:
        """A forest of unique trees lends a few of them to stand round it: the trees (by
        number) and their species, shared out over the species by their numbers, sorted by
        species."""
        counts = np.bincount(self.species_of_tree, minlength=len(self.mix))
        species = self.mix.allocate(min(SURROUND_PROTOTYPES, self.n_trees), counts)
        trees = np.concatenate([np.flatnonzero(self.species_of_tree == k)[: np.sum(species == k)]
                                for k in range(len(self.mix))])
        return trees, species

    def to_mesh(self, wind: Wind | None = None, time: float = 0.0, moments: int = MOMENTS):
        """The forest as it is now: a Mesh (triangles, material and object ids, bounding
        spheres; object i is tree i, the ground comes last) for unique trees, or an
        InstancedMesh (a Mesh per prototype, then the ground; an instance per tree, then one
        for the ground) with prototypes or ground cover: then the cover's prototypes follow the
        trees' (each unique tree is a prototype of its own) and its plants the trees'
        instances, before the ground's. `InstancedMesh.flatten()` gives the Mesh of the latter.

        With a surround of forest, an InstancedMesh: the planted trees (unique ones each a
        prototype where it stands), the trees round them, the canopy, the cover's plants and
        the ground last (of the prototypes, the canopy's is the last, after the ground's); it
        holds the forest without the surround as `planted`, what cameras frame and the soil
        map covers.

        With `wind` (a Wind), the forest posed in it at `time` seconds (model/wind.py). Unique
        trees on bare ground: the same triangles in the same order, moved. Otherwise an
        InstancedMesh whose structure is the same at every time of one wind (_swayed): the
        unique trees posed in full; with prototypes, `moments` (1 to MAX_MOMENTS) posed
        variants of each (prototype p's moment k is p * moments + k) that its instances share,
        each leaning as a whole in the gusts where it stands (its transform turned about its
        foot); the surround's trees leaning so; the cover's grass and ferns fluttering in as
        many moments. Each moment costs as many triangles to pose and trace as the
        prototypes; fewer moments, more instances in step. With a surround, its `planted` is
        the still forest's, so that a camera framed on it stays put. The still mesh and its
        rig are kept for the next moment until the forest grows; a wind of speed 0 gives the
        still mesh."""
        if wind is not None:
            frame = self.posed(wind, time, moments)
            return frame.mesh() if isinstance(frame, Posed) else frame
        time = check_time(time)
        planted = self._planted_mesh(self._canopy_room())
        return planted if self.surround is None else self._surrounded(planted)

    def posed(self, wind: Wind, time: float = 0.0, moments: int = MOMENTS):
        """The forest in `wind` at `time` seconds as a renderer takes a frame of it: a Posed
        frame (geometry/skin.py), the trees' bones and flutter with the frame's structure,
        which the renderer poses on the device; its mesh() is to_mesh(wind, time, moments).
        A wind of speed 0 gives the still mesh itself."""
        time = check_time(time)
        moments = check_int("moments", moments, 1, MAX_MOMENTS)
        if not isinstance(wind, Wind):
            raise ValueError(f"wind must be a Wind (e.g. Wind(8.0)) or None, got {wind!r}")
        grown = (self.steps, self.n_branches)
        if self._still is None or self._still[0] != grown:
            self._still = (grown, *self._rigged())
        _, still, trees, rig, skin, skirts, held = self._still
        if wind.speed == 0.0:
            return still
        if isinstance(still, meshing.Mesh):     # unique trees on bare ground: one mesh
            now = moment(rig, wind, time)
            return Posed(still, ((0, 0),), skin, now.bones[None], now.flutter[None],
                         host=lambda: skinned(trees, rig, now))
        return self._swayed(still, trees, rig, skin, skirts, held, wind, time, moments)

    def _rigged(self):
        """What posing keeps until the forest grows: the still mesh (to_mesh's), the trees'
        mesh that the rig follows (the unique trees, or the prototypes, side by side), its
        rig and its skin (wind.skin_of), each tree prototype's skirt (wind.skirt; None for a
        single mesh), and on a terrain how far each instance of a tree may lean short of the
        ground round it, how far its prototype's swings may answer the wind there
        (wind.ground_holds) and the rig of the prototypes' held moments (None on flat
        ground)."""
        planted = self._planted_mesh(self._canopy_room())
        still = planted if self.surround is None else self._surrounded(planted)
        if isinstance(still, meshing.Mesh):
            return (still, still, *self._rig(still), None, None)
        n_protos = self.n_prototypes if self.instanced else self.n_trees
        trees = meshing.assemble(self._tree_parts(), self.materials(), self.material_names(),
                                 n_objects=n_protos)
        rig, skin = self._rig(trees)
        # Only the trees that lean as wholes need one: every prototype, or a forest of unique
        # trees' few lent to the surround.
        leaning = np.unique(still.prototype_ids[still.prototype_ids < n_protos][
            0 if self.instanced else self.n_trees:])
        skirts = {int(p): skirt(still.prototypes[p], rig.base[p]) for p in leaning}
        if self.terrain is None:
            return still, trees, rig, skin, skirts, None
        tree = np.flatnonzero(still.prototype_ids < n_protos)[0 if self.instanced else self.n_trees:]
        proto = still.prototype_ids[tree]
        leans, swings = np.empty(len(tree)), np.empty(len(tree))
        corners, limits = [], []
        first = trees.object_ranges()
        for p in leaning:       # a prototype's instances at once
            mine = proto == p
            low = low_points(still.prototypes[p], rig.base[p])
            points = still.prototypes[p].triangles.reshape(-1, 3)[low].astype(np.float64)
            leans[mine], limit = ground_holds(points, still.transforms[tree[mine]], rig.base[p],
                                              self._ground_under)
            swings[mine] = limit.min(axis=1, initial=1.0)
            corners.append(3 * first[p] + low)
            limits.append(limit.min(axis=0, initial=1.0))
        # The rig of the prototypes' held moments, made once (its cached parts with it).
        held = dataclasses.replace(rig, holds=bone_holds(
            rig, skin.corner_bones[np.concatenate(corners)], np.concatenate(limits)))
        return still, trees, rig, skin, skirts, (leans, swings, held)

    def _rig(self, trees):
        """The rig of the trees' mesh and its skin; unique trees on a terrain held back off its
        ground, their leans and their bones' swings (ground_reach). (Prototypes stand on their
        own plane: their instances lean short of it.)"""
        rig = Rig.of(self.stands, trees, self.seed)
        skin = skin_of(trees, rig)
        if self.terrain is None or self.instanced:
            return rig, skin
        ground, holds = ground_reach(trees, rig, skin.corner_bones, self.terrain.height)
        return dataclasses.replace(rig, ground=ground, holds=holds), skin

    def _ground_under(self, x: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The land's height and slope (degrees) under points (x, z), within its bounds or
        past them."""
        (x0, z0), (x1, z1) = self.land.bounds
        inside = (x >= x0) & (x <= x1) & (z >= z0) & (z <= z1)
        height, slope = np.empty(len(x)), np.empty(len(x))
        height[inside], slope[inside], _ = self.land.surface(x[inside], z[inside])
        height[~inside], slope[~inside], _ = self.land.far_surface(x[~inside], z[~inside])
        return height, slope

    def _swayed(self, still, trees, rig, skin, skirts, held, wind: Wind, time: float, moments: int):
        """The still InstancedMesh (with prototypes, ground cover or a surround) in the wind, a
        Posed frame: its structure (prototypes, their triangle counts, the instances' order and
        prototypes) the same at every time.

        Unique trees are posed in full where they stand. Prototypes are posed `moments` times
        without the main bending, and each instance of one (the surround's too) takes one of
        them by its key and leans as a whole about its foot in the gusts where it stands
        (wind.instance_leans); the surround's instances of a unique forest's lent trees take
        the lent trees still and lean so. The cover's grass and ferns flutter in `moments`
        moments, a plant taking one by its key; its herbs and litter, the canopy and the ground
        stay still."""
        n_protos = self.n_prototypes if self.instanced else self.n_trees
        n_cover = len(COVER_KINDS) * COVER_VARIANTS if self.cover is not None else 0
        ids, transforms = still.prototype_ids.astype(np.int64), still.transforms.astype(np.float64)
        new_ids = ids.copy()
        first = trees.object_ranges()
        # The trees' instances come first (the planted, then the surround's): their number is
        # their key's, as the surround's keys are numbered after the planted trees'.
        tree = np.flatnonzero(ids < n_protos)
        leaning = tree if self.instanced else tree[self.n_trees:]
        proto = ids[leaning]
        # Each posed prototype's still tree and moment, skinned; then the lent trees as they are.
        if self.instanced:
            now = [moment(rig, wind, time + MOMENT_SHIFT * k, lean=False) for k in range(moments)]
            sources = [(p, k) for p in range(n_protos) for k in range(moments)]
            new_ids[leaning] = proto * moments + moment_of(tree_keys(self.seed, len(tree)), 0, moments)
            lent = np.zeros(0, np.int64)
            bound = held[1] < response(wind.speed, REF_SPEED, 2.0) if held is not None else []
            if np.any(bound):
                # Instances whose swings would reach the ground in this wind take a held
                # moment of their prototype, each bone's swing held back for the nearest
                # instance to the ground under what it carries.
                kept = np.unique(proto[bound])
                now.append(moment(held[2], wind, time + MOMENT_SHIFT * moments, lean=False))
                sources += [(int(p), moments) for p in kept]
                new_ids[leaning[bound]] = n_protos * moments + np.searchsorted(kept, proto[bound])
        else:
            now = [moment(rig, wind, time)]
            sources = [(p, 0) for p in range(n_protos)]
            lent = np.unique(proto)
            new_ids[leaning] = n_protos + np.searchsorted(lent, proto)
        prototypes = [still.prototypes[p] for p, _ in sources] + [still.prototypes[p] for p in lent]
        parts = [(k, int(first[p])) for p, k in sources] + [None] * len(lent)
        if len(leaning):
            # How far each posed tree may lean: its skirt as its moment's bones carry it (a
            # lent tree's as it stands).
            taken, which = np.unique(new_ids[leaning], return_inverse=True)
            owner = proto[np.unique(which, return_index=True)[1]]      # each one's still tree

            def skirt_points(t, p):
                if parts[t] is None:
                    return prototypes[t].triangles.reshape(-1, 3)[skirts[p]]
                k, start = parts[t]
                return skin.carried(3 * start + skirts[p], now[k].bones)

            clear = np.array([clearance(skirt_points(t, p), rig.base[p])
                              for t, p in zip(taken, owner)])[which]
            if held is not None:        # and short of the ground round it
                clear = np.minimum(clear, held[0])
            keys = tree_keys(self.seed, int(leaning[-1]) + 1)[leaning]
            transforms[leaning] = instance_leans(transforms[leaning], rig.base[proto], rig.height[proto],
                                                 clear, keys, rig.gusts, wind, time)
        plant = np.flatnonzero((ids >= n_protos) & (ids < n_protos + n_cover))
        cover, start, count = self._cover_moments(still.prototypes[n_protos:n_protos + n_cover],
                                                  wind, time, moments)
        c = ids[plant] - n_protos
        new_ids[plant] = len(prototypes) + start[c] + moment_of(tree_keys(self.seed, len(plant)), 1,
                                                                count[c])
        prototypes += cover
        # The rest (the canopy, the ground) as it is.
        rest = ids >= n_protos + n_cover
        new_ids[rest] = ids[rest] - n_protos - n_cover + len(prototypes)
        prototypes += still.prototypes[n_protos + n_cover:]
        parts += [None] * (len(prototypes) - len(parts))
        frame = dataclasses.replace(still, prototypes=tuple(prototypes), prototype_ids=new_ids,
                                    transforms=transforms)

        def host():
            posed = [self._object_meshes(skinned(trees, rig, m)) for m in now]
            return dataclasses.replace(frame, prototypes=tuple(
                posed[part[0]][sources[t][0]] if part is not None else prototypes[t]
                for t, part in enumerate(parts)))

        return Posed(frame, tuple(parts), skin, np.stack([m.bones for m in now]),
                     np.stack([m.flutter for m in now]), host, still)

    @staticmethod
    def _cover_moments(plants, wind: Wind, time: float, moments: int):
        """The cover's prototypes `plants` in the wind: `moments` posed moments of each that
        sways (cover.SWAYING), the others still; and where each one's moments start among
        them and how many it has, int64 (C,) each."""
        out, first, count = [], np.zeros(len(plants), np.int64), np.zeros(len(plants), np.int64)
        keys = tree_keys(0, len(plants))
        for c, mesh in enumerate(plants):
            first[c] = len(out)
            if COVER_KINDS[c // COVER_VARIANTS] in COVER_SWAYING:
                out += [pose_cards(mesh, int(keys[c]), wind, time + MOMENT_SHIFT * k)
                        for k in range(moments)]
            else:
                out.append(mesh)
            count[c] = len(out) - first[c]
        return out, first, count

    def _surrounded(self, planted):
        """The planted forest's mesh with the trees and the canopy round it."""
        s = self.surround
        materials = self.materials()
        if isinstance(planted, InstancedMesh):
            # Its tree prototypes first, then the cover's, then the ground; its instances the
            # trees, then the cover's plants, then the ground.
            n_protos = self.n_prototypes if self.instanced else self.n_trees
            trees = list(planted.prototypes[:n_protos])
            plants = list(planted.prototypes[n_protos:-1])
            ground = planted.prototypes[-1]
            ids, transforms = [planted.prototype_ids[:self.n_trees]], [planted.transforms[:self.n_trees]]
            plant_ids = planted.prototype_ids[self.n_trees:-1]
            plant_transforms = planted.transforms[self.n_trees:-1]
        else:
            # Each unique tree a prototype where it stands (as its own bounding volume in a
            # flat mesh's).
            *trees, ground = self._object_meshes(planted)
            plants = []
            ids, transforms = [np.arange(self.n_trees)], [np.broadcast_to(np.eye(3, 4), (self.n_trees, 3, 4))]
            plant_ids, plant_transforms = np.zeros(0, np.int64), np.zeros((0, 3, 4), np.float32)
        if self.instanced:
            lent, species_of_prototype = np.arange(len(trees)), self.species_of_prototype
            origins = np.zeros((len(trees), 3))
        else:     # a few of the unique trees lent to the trees round the forest
            lent, species_of_prototype = self._surround_prototypes()
            origins = self.positions
        prototype, placed = s.instances(species_of_prototype, self.variation)
        prototype = lent[prototype]
        # A lent tree stands where it was planted: move it to the origin first.
        placed[:, :, 3] -= np.einsum("nij,nj->ni", placed[:, :, :3], origins[prototype])
        ids.append(prototype)
        transforms.append(placed)
        # The canopy: crowns as high as the lent trees' mean, as dense as the planted ones.
        boxes = [(trees[t].triangles.reshape(-1, 3).min(axis=0), trees[t].triangles.reshape(-1, 3).max(axis=0))
                 for t in lent]
        size = np.mean([hi - lo for lo, hi in boxes], axis=0)
        crown = float(np.mean(size[[0, 2]]))
        cover = crown_cover(s.density, crown)
        canopy_materials = tuple(canopy_material(sp.params.leaf, materials[GROUND], cover, crown)
                                 for sp in self.mix.species)
        names = planted.material_names + tuple(f"{sp.name}_canopy" for sp in self.mix.species)
        canopy = s.canopy_triangles(CANOPY_SHARE * float(size[1]), crown)
        canopy = (canopy, (len(materials) + s.canopy_species).astype(np.int32),
                  np.zeros(len(canopy), np.int32), canopy_normals(canopy, s.crown_key),
                  np.ascontiguousarray(canopy[..., ::2]))
        materials += canopy_materials
        # The canopy is the last prototype, after the ground: a unique forest's canopy is laid
        # in the room left after the planted mesh, so that every prototype's triangles, normals
        # and uvs lie end to end and the kernels read them in place, not joined into copies
        # (1.2 GB of 1,000 unique trees' 30 M triangles). The instances keep their order: the
        # canopy's before the plants' and the ground's.
        prototypes = (*trees, *plants, ground, _canopy_mesh(planted, canopy, materials, names))
        ids += [[len(prototypes) - 1], plant_ids, [len(prototypes) - 2]]
        transforms += [np.eye(3, 4)[None], plant_transforms, np.eye(3, 4)[None]]
        return InstancedMesh(prototypes, np.concatenate(ids).astype(np.int64),
                             np.concatenate(transforms).astype(np.float32), materials, names,
                             ground_objects=1 + len(plant_ids), planted=planted)

    @staticmethod
    def _object_meshes(mesh) -> list:
        """Each object of a flat mesh (a tree, or the ground last) as a Mesh of its own: its
        slice, with its sphere."""
        ranges = mesh.object_ranges()
        return [meshing.Mesh(mesh.triangles[a:b], mesh.material_ids[a:b], np.zeros(b - a, np.int32),
                             mesh.spheres[k:k + 1], mesh.materials, mesh.material_names,
                             bottom_up_objects=(0,) if k in mesh.bottom_up_objects else (),
                             normals=mesh.normals[a:b], uvs=None if mesh.uvs is None else mesh.uvs[a:b])
                for k, (a, b) in enumerate(zip(ranges[:-1], ranges[1:]))]

    def _canopy_room(self) -> int:
        """The surround's canopy triangles (0 without one): the room the planted mesh leaves
        for them (_canopy_mesh)."""
        return 0 if self.surround is None else len(self.surround.canopy)

    def _planted_mesh(self, room: int = 0):
        """The forest within its bounds, its ground cover and its ground (to_mesh's without
        the surround); a single mesh (unique trees without cover) with `room` triangles more
        after its arrays (meshing.assemble)."""
        # The ground is made on a second core while the trees' parts are laid out and the
        # cover is planted.
        with ThreadPoolExecutor(1) as pool:
            made = pool.submit(self._ground)
            return self._planted_around(self._tree_parts(), made.result, room)

    def _planted_around(self, tree_parts: list, ground, room: int = 0):
        """_planted_mesh's from the trees' parts and `ground()`, the ground's arrays."""
        if not self.instanced and self.cover is None:
            triangles, ground_ids, ground_normals, ground_uvs = ground()
            parts = tree_parts + [(triangles, ground_ids, np.full(len(triangles), self.n_trees),
                                   ground_normals, ground_uvs)]
            return meshing.assemble(parts, self.materials(), self.material_names(), room=room,
                                    bottom_up_objects=(self.n_trees,))   # cells in Z order
        # Instanced trees, or unique trees each a prototype of its own beside the cover's.
        n_protos = self.n_prototypes if self.instanced else self.n_trees
        every = meshing.assemble(tree_parts, self.materials(), self.material_names(),
                                 n_objects=n_protos)
        prototypes = self._object_meshes(every)     # each prototype is one object of `every`
        ids, transforms = ((self.prototype_of, self.transforms) if self.instanced else
                           (np.arange(n_protos), np.broadcast_to(np.eye(3, 4), (n_protos, 3, 4))))
        plants = 0
        if self.cover is not None:
            crowns = InstancedMesh(tuple(prototypes), ids, transforms, ()).spheres()
            cover = self.cover.plant(self.seed, self.bounds, self.terrain, self.y, crowns,
                                     len(self.materials()) - len(COVER_KINDS))
            ids = np.concatenate([ids, len(prototypes) + cover.prototype_ids])
            transforms = np.concatenate([transforms, cover.transforms])
            prototypes += [dataclasses.replace(p, materials=self.materials(),
                                               material_names=self.material_names())
                           for p in cover.prototypes]
            plants = cover.n_plants
        triangles, ground_ids, ground_normals, ground_uvs = ground()
        prototypes.append(meshing.assemble([(triangles, ground_ids, np.zeros(len(triangles), np.int32),
                                             ground_normals, ground_uvs)],
                                           self.materials(), self.material_names(),
                                           bottom_up_objects=(0,)))
        return InstancedMesh(tuple(prototypes), np.append(ids, len(prototypes) - 1),
                             np.concatenate([transforms, np.eye(3, 4)[None]]), self.materials(),
                             self.material_names(), ground_objects=1 + plants)

    def export(self, path, wind: Wind | None = None, time: float = 0.0) -> str:
        """Write the forest as .glb, .gltf, .obj (+ .mtl) or .ply, or as .usda, .usdc or .usdz
        (the usd extra); returns the path written. glTF keeps prototypes as shared meshes, one
        node per instance, USD as a PointInstancer with the trees' species. The surround stays
        out: it is scenery for pictures, a node per tree round the forest. With `wind`, the
        forest posed in it at `time` seconds (to_mesh)."""
        from ..geometry.export import export_mesh
        from ..geometry.usd import FORMATS as USD_FORMATS, require_usd, write_usd
        usd = str(path).lower().endswith(USD_FORMATS)
        if usd:
            require_usd(Path(path).suffix.lower())      # before the meshing
        mesh = self._planted_mesh() if wind is None else self._without_surround().to_mesh(wind=wind, time=time)
        if usd:
            names = np.array([sp.name for sp in self.mix.species])
            return write_usd(mesh, path, names[self.species_of_tree])
        return export_mesh(mesh, path)

    def inventory(self) -> np.ndarray:
        """A structured array, a row per planted tree: species, x, y, z (the trunk's foot),
        height, dbh, crown_radius, crown_base, leaf_area and prototype (-1 for a unique
        tree), measured on the trees as meshed (model/inventory.py says how)."""
        from . import inventory
        trees = meshing.assemble(self._tree_parts(), self.materials(), self.material_names(),
                                 n_objects=self.n_prototypes if self.instanced else self.n_trees)
        leaves = [self._material_ids(k)[1] for k in range(len(self.mix))]
        return inventory.table(self.stands, trees, leaves, self.prototype_of, self.transforms)

    def _without_surround(self) -> "Forest":
        """This forest without its surround (itself if it has none), sharing its trees: what
        an export poses, with the same moves as in to_mesh's (the planted trees' keys come
        first)."""
        if self.surround is None:
            return self
        alone = copy.copy(self)
        alone.surround, alone._still = None, None
        return alone

    def __repr__(self) -> str:
        counts = np.bincount(self.species_of_tree, minlength=len(self.mix))
        species = ", ".join(f"{sp.name}: {c}" for sp, c in zip(self.mix.species, counts) if c)
        held = [f"n_trees={self.n_trees}", f"species={{{species}}}"]
        if self.instanced:
            held.append(f"prototypes={self.n_prototypes}")
        if self.terrain is not None:
            held.append(f"terrain={self.terrain.preset!r}")
        if self.cover is not None:
            held.append(f"ground_cover={self.cover.density:g}")
        if self.surround is not None:
            held.append(f"surround='forest' ({len(self.surround.positions):,} trees round it)")
        held += [f"steps={self.steps}", f"branches={self.n_branches}", f"bounds={self.bounds}",
                 f"seed={self.seed}"]
        return f"Forest({', '.join(held)})"


def _canopy_mesh(planted, canopy: tuple, materials, names) -> meshing.Mesh:
    """The canopy's Mesh from its (triangles, material ids, object ids, normals, uvs): in the
    room a single planted mesh left after its arrays (assemble's `room`), else of its own."""
    if not isinstance(planted, meshing.Mesh) or planted.uvs is None:
        return meshing.assemble([canopy], materials, names)
    fields = ("triangles", "material_ids", "object_ids", "normals", "uvs")
    arrays = [meshing.rows_after(getattr(planted, f), len(canopy[0])) for f in fields]
    for into, values in zip(arrays, canopy):
        into[:] = values
    spheres = meshing.bounding_spheres(arrays[0], np.array([0, len(arrays[0])]))
    return meshing.Mesh(arrays[0], arrays[1], arrays[2], spheres, tuple(materials), tuple(names),
                        normals=arrays[3], uvs=arrays[4])
