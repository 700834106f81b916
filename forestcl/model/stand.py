"""A stand: trees of one species grown together in one Branches table, and their mesh parts.

A forest has a stand per species. With unique trees a stand's trees stand at their sites;
with prototypes they grow at the origin, unscaled, and instances carry them to their sites.
"""

from __future__ import annotations

import numpy as np

from ..geometry import mesh as meshing
from .species import Species
from ..hashing import branch_keys, hash_uniform, mix64
from .tree import Branches, TreeTraits, grow_step

MESH_BATCH = 1 << 14     # branches (or leaves) meshed per step


def jitter(keys: np.ndarray, params, variation: float) -> dict[str, np.ndarray]:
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


class Stand:
    """Trees of one species: keys, bases (k, 3), per-tree traits and their branches.

    `objects` (k,) numbers the trees in the forest's mesh (a tree's object id or its
    prototype's); `sized` False keeps every tree at scale 1 (instances scale prototypes).
    """

    def __init__(self, species: Species, keys: np.ndarray, bases: np.ndarray, variation: float,
                 objects: np.ndarray, sized: bool = True):
        self.species = species
        self.keys = keys
        self.bases = bases
        self.objects = objects
        self.traits_per_tree = jitter(keys, species.params, variation)
        if not sized:
            self.traits_per_tree["scale"] = np.ones(len(keys))
        t, p = self.traits_per_tree, species.params
        self.traits = TreeTraits(keys, t["ratio"], t["spread"], t["split_size"], p.split_decay,
                                 p.directedness, p.local_depth, p.tropism, p.apical_dominance,
                                 p.phyllotaxis, p.whorl_size)
        self.branches = Branches(len(keys))
        self.steps = 0

    def grow_step(self, feed: float | None) -> None:
        """One step of `feed` (default: the species' own) for every tree of the stand."""
        feed = self.species.params.feed if feed is None else feed
        grow_step(self.branches, self.traits, feed * self.traits_per_tree["feed"])
        self.steps += 1

    def mesh_parts(self, bark_id: int, leaf_id: int) -> list:
        """(triangles, material id, object id per triangle) parts: branch rings and leaf cards."""
        p, b = self.species.params, self.branches
        scale = self.traits_per_tree["scale"]
        length_scale = p.length_scale * scale
        start = b.starts(self.bases, length_scale)
        tree = b.tree
        length = b.length * length_scale[tree]
        grown = length > 0.0  # a bud split off in the last step has no length yet
        r_start = b.radius * (p.width_scale * scale)[tree]
        # Reach back into the parent by the branch's own radius so the joint is closed
        # on the outside of the bend (and the trunk goes into the ground).
        back = np.minimum(r_start, 0.5 * length)
        # Branches and tips in object order (stably), so that the parts need no sort later.
        grown = self._by_object(np.flatnonzero(grown))
        segments = p.ring_segments
        rings = np.empty((2 * segments * len(grown), 3, 3), np.float32)
        # A batch of branches or tips at a time: the temporaries stay small enough to be
        # reused from the heap instead of fresh pages for every array of the whole forest.
        for a in range(0, len(grown), MESH_BATCH):
            g = grown[a:a + MESH_BATCH]
            rings[2 * segments * a:2 * segments * (a + len(g))] = meshing.branch_rings(
                start[g] - b.direction[g] * back[g, None], b.direction[g], length[g] + back[g],
                r_start[g], r_start[g] * p.taper, segments)
        parts = [(rings, bark_id, np.repeat(self.objects[tree[grown]], 2 * segments))]

        if p.leaves_per_branch:
            # Leaves sit on the tips: a starved or fresh bud (length 0) puts them at its parent's end.
            tips = self._by_object(np.flatnonzero(b.is_leaf & (b.depth >= p.leaf_min_depth)))
            n = p.leaves_per_branch
            cards = np.empty((2 * n * len(tips), 3, 3), np.float32)
            step = max(1, MESH_BATCH // n)
            for a in range(0, len(tips), step):
                tip = tips[a:a + step]
                keys = branch_keys(self.keys[tree[tip]], b.path[tip], salt=2)
                with np.errstate(over="ignore"):
                    leaf_keys = mix64(keys[:, None] + np.arange(n, dtype=np.uint64)).ravel()
                rnd = hash_uniform(leaf_keys, 9)
                owner = np.repeat(tree[tip], n)
                end = start[tip] + b.direction[tip] * length[tip, None]
                centre = (np.repeat(end, n, axis=0)
                          + (2.0 * rnd[:, :3] - 1.0) * (p.leaf_spread * scale[owner])[:, None])
                cards[2 * n * a:2 * n * (a + len(tip))] = meshing.leaf_cards(
                    centre, rnd[:, 3:], p.leaf_size * scale[owner], p.leaf_width)
            parts.append((cards, leaf_id, np.repeat(self.objects[np.repeat(tree[tips], n)], 2),
                          meshing.leaf_normals(cards)))
        return parts

    def _by_object(self, branches: np.ndarray) -> np.ndarray:
        """These branch indices sorted by their tree's object id, stably."""
        return branches[np.argsort(self.objects[self.branches.tree[branches]], kind="stable")]
