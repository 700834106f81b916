"""The forest: trees placed on a rectangle, grown together, meshed, exported."""

from __future__ import annotations

from typing import Callable

import numpy as np

from . import mesh as meshing
from .params import (BARK, DEFAULT_GROUND, GROUND, LEAF, ROCK, ROCK_MATERIAL, SNOW,
                     SNOW_MATERIAL, COORD_LIMIT, Material, TreeParams, check_bounds, check_color,
                     check_int, check_real, preset as find_preset)
from .terrain import Terrain
from .placement import exclusion_radius, poisson_disk
from .tree import Branches, TreeTraits, branch_keys, grow_step, hash_uniform, mix64, tree_keys

DEFAULT_BOUNDS = ((-40.0, -40.0), (40.0, 40.0))
MAX_TREES = 100_000
# About 50 M triangles: past this a forest no longer fits a workstation's memory.
MAX_BRANCHES = 2_000_000


def jitter(keys: np.ndarray, params: TreeParams, variation: float) -> dict[str, np.ndarray]:
    """Per-tree parameters, each a little off the forest's, so trees are not clones.

    `variation` 0 gives identical parameters; 1 gives about +-8% ratio (absolute),
    +-50% spread and feed, +-30% split size and +-40% size.
    """
    w = 2.0 * hash_uniform(branch_keys(keys, np.zeros(len(keys), np.uint64), salt=7), 5) - 1.0
    v = variation
    return {
        "ratio": np.clip(params.ratio + 0.08 * v * w[:, 0], 0.02, 0.98),
        "spread": params.spread * (1.0 + 0.5 * v * w[:, 1]),
        "split_size": params.split_size * (1.0 + 0.3 * v * w[:, 2]),
        "feed": 1.0 + 0.5 * v * w[:, 3],
        "scale": 1.0 + 0.4 * v * w[:, 4],
    }


def _site_test(terrain, max_slope: float, density, rng: np.random.Generator):
    """The placement's test of candidate sites, or None where every site will do."""
    if terrain is None and density is None:
        return None

    def accept(x: np.ndarray, z: np.ndarray) -> np.ndarray:
        height = terrain.height(x, z) if terrain is not None else np.zeros_like(x)
        slope = terrain.slope(x, z) if terrain is not None else np.zeros_like(x)
        ok = slope <= max_slope
        if density is not None:
            d = np.asarray(density(x, z, height, slope), dtype=np.float64)
            if d.shape != x.shape or not np.isfinite(d).all() or (d < 0).any() or (d > 1).any():
                raise ValueError("density must return one value in [0, 1] per site")
            ok &= rng.uniform(size=x.shape) < d
        return ok
    return accept


class Forest:
    """Trees on a rectangle, all grown together; see `Forest.generate`."""

    def __init__(self, positions: np.ndarray, params: TreeParams, *, seed: int, bounds, y: float,
                 variation: float, ground: Material, terrain=None):
        self.positions = np.asarray(positions, dtype=np.float64)
        self.terrain = terrain
        self.params = params
        self.seed = seed
        self.bounds = bounds
        self.y = y
        self.variation = variation
        self.ground = ground
        self.keys = tree_keys(seed, len(self.positions))
        self.traits_per_tree = jitter(self.keys, params, variation)
        t = self.traits_per_tree
        self.traits = TreeTraits(self.keys, t["ratio"], t["spread"], t["split_size"],
                                 params.split_decay, params.directedness, params.local_depth,
                                 params.tropism)
        self.branches = Branches(len(self.positions))
        self.steps = 0

    @classmethod
    def generate(cls, n_trees: int, bounds=None, y: float = 0.0, seed: int = 0,
                 params: TreeParams | None = None, preset: str | None = None,
                 iterations: int | None = None, variation: float = 0.2,
                 min_distance: float | None = None, ground_color=None, terrain=None,
                 max_slope: float = 90.0, density=None) -> "Forest":
        """Place `n_trees` on the rectangle and grow them.

        Trees stand at least `min_distance` apart (default: the paper's exclusion
        radius R = sqrt(K*S/(N*pi)), K = 0.5, which always fits on open ground); if
        they cannot fit, ValueError says how many did. On a `terrain` (a Terrain
        whose bounds hold the forest's; `bounds` defaults to the terrain's) every
        tree stands at the surface's height under it, none where the slope is over
        `max_slope` degrees, and `density(x, z, height, slope)` (arrays in, values in
        [0, 1] out) thins the trees where it is low. `params` or `preset` (default
        "ordinary") gives the trees' parameters; `iterations` growth steps of the
        parameters' feed follow (default: the preset's, 250 for bare params; 0
        leaves seedlings). `variation` in [0, 1] jitters each tree's parameters
        and size. The same arguments give the same forest, bit for bit.
        """
        n_trees = check_int("n_trees", n_trees, 1, MAX_TREES)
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
        if params is not None and preset is not None:
            raise ValueError("give params or preset, not both "
                             "(to adjust a preset: PRESETS[name].params.replace(...))")
        if params is not None and not isinstance(params, TreeParams):
            raise ValueError(f"params must be a TreeParams, got {type(params).__name__}")
        chosen = find_preset(preset if preset is not None else "ordinary")
        params = params if params is not None else chosen.params
        if iterations is None:
            iterations = chosen.iterations
        iterations = check_int("iterations", iterations, 0, 100_000)
        ground = DEFAULT_GROUND if ground_color is None else Material(
            color=check_color("ground_color", ground_color), ka=DEFAULT_GROUND.ka, kd=DEFAULT_GROUND.kd, ks=0.0, shininess=1.0)

        radius = exclusion_radius(n_trees, bounds)
        if min_distance is not None:
            radius = check_real("min_distance", min_distance, 0.0, 1e7)
        rng = np.random.default_rng(seed)
        xz = poisson_disk(n_trees, bounds, radius, rng, accept=_site_test(terrain, max_slope, density, rng))
        base = np.full(n_trees, y) if terrain is None else terrain.height(xz[:, 0], xz[:, 1])
        positions = np.column_stack((xz[:, 0], base, xz[:, 1]))
        forest = cls(positions, params, seed=seed, bounds=bounds, y=y, variation=variation,
                     ground=ground, terrain=terrain)
        forest.grow(iterations=iterations)
        return forest

    @property
    def n_trees(self) -> int:
        return len(self.positions)

    def grow(self, feed: float | None = None, iterations: int = 1,
             progress: Callable[[int, int], None] | None = None) -> "Forest":
        """Feed every tree `feed` (default: the parameters' feed) `iterations` times.

        May be called again and again (the paper's "Grow"); `progress(done, total)`
        is called after each step.
        """
        feed = self.params.feed if feed is None else check_real("feed", feed, 0.0, 1e6, lo_open=True)
        iterations = check_int("iterations", iterations, 0, 100_000)
        per_tree = feed * self.traits_per_tree["feed"]
        for i in range(iterations):
            grow_step(self.branches, self.traits, per_tree)
            self.steps += 1
            if len(self.branches) > MAX_BRANCHES:
                raise ValueError(
                    f"the forest outgrew {MAX_BRANCHES:,} branches after {self.steps} steps "
                    f"({self.n_trees} trees, feed {feed:g}): use fewer trees, iterations or feed")
            if progress is not None:
                progress(i + 1, iterations)
        return self

    def materials(self) -> tuple[Material, ...]:
        """Materials indexed by BARK, LEAF, GROUND, ROCK, SNOW."""
        by_id = {BARK: self.params.bark, LEAF: self.params.leaf, GROUND: self.ground,
                 ROCK: ROCK_MATERIAL, SNOW: SNOW_MATERIAL}
        return tuple(by_id[i] for i in range(len(by_id)))

    def to_mesh(self) -> meshing.Mesh:
        """Triangles, material and object ids, and bounding spheres of the forest as it is now."""
        p, b = self.params, self.branches
        scale = self.traits_per_tree["scale"]
        length_scale = p.length_scale * scale
        start = b.starts(self.positions, length_scale)
        tree = b.tree
        length = b.length * length_scale[tree]
        grown = length > 0.0  # a bud split off in the last step has no length yet
        r_start = b.radius * (p.width_scale * scale)[tree]
        # Reach back into the parent by the branch's own radius so the joint is closed
        # on the outside of the bend (and the trunk goes into the ground).
        back = np.minimum(r_start, 0.5 * length)
        rings = meshing.branch_rings(start[grown] - b.direction[grown] * back[grown, None],
                                     b.direction[grown], length[grown] + back[grown],
                                     r_start[grown], r_start[grown] * p.taper, p.ring_segments)
        parts = [(rings, BARK, np.repeat(tree[grown], 2 * p.ring_segments))]

        if p.leaves_per_branch:
            # Leaves sit on the tips: a starved or fresh bud (length 0) puts them at its parent's end.
            tips = np.flatnonzero(b.is_leaf & (b.depth >= p.leaf_min_depth))
            n = p.leaves_per_branch
            keys = branch_keys(self.keys[tree[tips]], b.path[tips], salt=2)
            with np.errstate(over="ignore"):
                leaf_keys = mix64(keys[:, None] + np.arange(n, dtype=np.uint64)).ravel()
            rnd = hash_uniform(leaf_keys, 9)
            owner = np.repeat(tree[tips], n)
            end = start[tips] + b.direction[tips] * length[tips, None]
            centre = np.repeat(end, n, axis=0) + (2.0 * rnd[:, :3] - 1.0) * (p.leaf_spread * scale[owner])[:, None]
            cards = meshing.leaf_cards(centre, rnd[:, 3:], p.leaf_size * scale[owner])
            parts.append((cards, LEAF, np.repeat(owner, 2)))

        if self.terrain is None:
            ground, ground_ids = meshing.ground_quad(self.bounds, self.y), GROUND
        else:
            ground, ground_ids = self.terrain.triangles()
        parts.append((ground, ground_ids, np.full(len(ground), self.n_trees)))
        return meshing.assemble(parts, self.materials())

    def export(self, path) -> str:
        """Write the forest as .glb, .gltf, .obj (+ .mtl) or .ply; returns the path written."""
        from .export import export_mesh
        return export_mesh(self.to_mesh(), path)

    def __repr__(self) -> str:
        return (f"Forest(n_trees={self.n_trees}, steps={self.steps}, branches={len(self.branches)}, "
                f"bounds={self.bounds}, seed={self.seed})")
