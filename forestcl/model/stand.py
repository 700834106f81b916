"""A stand: trees of one species grown together in one Branches table, and their mesh parts.

A forest has a stand per species. With unique trees a stand's trees stand at their sites;
with prototypes they grow at the origin, unscaled, and instances carry them to their sites.

Imports hashing, geometry.mesh, geometry.tube, model.species and model.tree; nothing from
trace/ or app/.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numpy as np

from ..geometry import mesh as meshing
from ..geometry.mesh import unit_rows
from ..geometry.tube import Rings
from .species import Species
from ..hashing import SALT_JITTER, SALT_LEAVES, branch_keys, hash_uniform, mix64
from .tree import Branches, TreeTraits, grow_step

# Triangles meshed per step, about: a step's arrays stay under the 4 MB from which numpy
# asks for huge pages, whose first touch costs the kernel far more, and are reused instead.
MESH_BATCH = 1 << 16
PIECE_TRIANGLES = 1 << 19   # triangles per Part of a stand's mesh, about
# The root flare, in trunk radii: from FLARE_RISE above its base the trunk widens to
# FLARE_GROUND at the base and FLARE_DEEP at its foot, sunk SINK_DEPTH below the base plus
# SINK_SLOPE times the ground's fall across the foot (over 1: the fall is only sampled).
FLARE_RISE, FLARE_GROUND, FLARE_DEEP = 1.5, 1.25, 1.4
SINK_DEPTH, SINK_SLOPE = 0.25, 1.5
MAX_SINK_SLOPE = 75.0    # degrees: a tree on a cliff sinks as deep as on this slope


def jitter(keys: np.ndarray, params, variation: float) -> dict[str, np.ndarray]:
    """Per-tree parameters, each a little off the forest's, so trees are not clones.

    `variation` 0 gives identical parameters; 1 gives about +-8% ratio (absolute),
    +-50% spread and feed, +-30% split size and +-40% size.
    """
    w = 2.0 * hash_uniform(branch_keys(keys, np.zeros(len(keys), np.uint64), salt=SALT_JITTER), 5) - 1.0
    v = variation
    return {
        "ratio": np.clip(params.ratio + 0.08 * v * w[:, 0], 0.02, 0.98),
        "spread": params.spread * (1.0 + 0.5 * v * w[:, 1]),
        "split_size": params.split_size * (1.0 + 0.3 * v * w[:, 2]),
        "feed": 1.0 + 0.5 * v * w[:, 3],
        "scale": 1.0 + 0.4 * v * w[:, 4],
    }


class Chains(NamedTuple):
    """The bark's tubes as chains of rings (see Stand.bark_tubes), before the rings are placed:
    the branches continued by a child and those children, the branches that start a tube
    inside their parent and the trunks; the numbers of the rings that start those tubes and
    of a trunk's flare (at the ground and deep below it); each ring's prev (-1 at the first of
    a tube); and per band, in object order, its first and second ring and its tree."""

    inner: np.ndarray
    cont: np.ndarray
    sides: np.ndarray
    roots: np.ndarray
    side_ring: np.ndarray
    root_ring: np.ndarray
    ground_ring: np.ndarray
    deep_ring: np.ndarray
    prev: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    owner: np.ndarray


def pieces(count: int, per_unit: int, triangles: int) -> list[slice]:
    """Consecutive slices of `count` units of `per_unit` triangles, `triangles` or fewer each
    (a unit at least); none for no units. The Parts of a stand's mesh (PIECE_TRIANGLES) and
    their steps (MESH_BATCH)."""
    step = max(1, triangles // per_unit)
    return [slice(a, a + step) for a in range(0, count, step)]


class Stand:
    """Trees of one species: keys, bases (k, 3), per-tree traits and their branches.

    `objects` (k,) numbers the trees in the forest's mesh (a tree's object id or its
    prototype's); `sized` False keeps every tree at scale 1 (instances scale prototypes);
    `slopes` (k,) is how steeply the ground falls away round each tree, in degrees (default
    flat): it sinks the trunk's foot deep enough to be under the ground on every side.
    """

    def __init__(self, species: Species, keys: np.ndarray, bases: np.ndarray, variation: float,
                 objects: np.ndarray, sized: bool = True, slopes: np.ndarray | None = None):
        self.species = species
        self.keys = keys
        self.bases = bases
        self.objects = objects
        self.slopes = np.zeros(len(keys)) if slopes is None else np.asarray(slopes, np.float64)
        if self.slopes.shape != (len(keys),) or not ((self.slopes >= 0) & (self.slopes <= 90)).all():
            raise ValueError(f"slopes must be one slope in degrees in [0, 90] per tree "
                             f"({len(keys)}), got shape {self.slopes.shape}")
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

    def mesh_parts(self, bark_id: int, leaf_id: int) -> list[meshing.Part]:
        """The leaf cards and the bark's tubes, as meshing.Parts of about PIECE_TRIANGLES each,
        made a batch of leaves (or bands) at a time when assembled: pieces enough for every
        core to take a share of both."""
        p, b = self.species.params, self.branches
        scale, tree = self.traits_per_tree["scale"], b.tree
        start, length = self.spans()
        chains = self.bark_chains(length)
        lo, hi, segments = chains.lo, chains.hi, p.ring_segments
        # The rings are placed on a thread of their own while the first parts, the leaves,
        # are made: assemble makes parts in their order.
        placing = ThreadPoolExecutor(1)
        placed = placing.submit(self.bark_rings, chains, start, length)
        placing.shutdown(wait=False)
        parts = []

        if p.leaves_per_branch:
            # Leaves sit on the tips: a starved or fresh bud (length 0) puts them at its parent's end.
            tips = self._by_object(np.flatnonzero(b.is_leaf & (b.depth >= p.leaf_min_depth)))
            n = p.leaves_per_branch

            def leaves(tips):
                for batch in pieces(len(tips), 2 * n, MESH_BATCH):
                    tip = tips[batch]
                    keys = branch_keys(self.keys[tree[tip]], b.path[tip], salt=SALT_LEAVES)
                    with np.errstate(over="ignore"):
                        leaf_keys = mix64(keys[:, None] + np.arange(n, dtype=np.uint64)).ravel()
                    # float32 from here: the cards are, and the work runs twice as wide.
                    rnd = hash_uniform(leaf_keys, 9, np.float32)
                    leaf_scale = np.repeat(scale[tree[tip]].astype(np.float32), n)
                    end = (start[tip] + b.direction[tip] * length[tip, None]).astype(np.float32)
                    # As columns (3, L), as leaf_cards works.
                    centre = (np.repeat(end.T, n, axis=1)
                              + (2.0 * rnd[:, :3].T - 1.0) * (p.leaf_spread * leaf_scale))
                    cards, codes, uvs = meshing.leaf_cards(centre.T, rnd[:, 3:],
                                                           p.leaf_size * leaf_scale, p.leaf_width)
                    yield cards, leaf_id, codes, uvs
            parts += [meshing.Part(self.objects[tree[tips[piece]]], 2 * n,
                                   lambda piece=piece: leaves(tips[piece]), uvs=True)
                      for piece in pieces(len(tips), 2 * n, PIECE_TRIANGLES)]

        def bark(lo, hi):
            rings = placed.result()
            # Each ring's vertices once, though most rings end one band and start the next
            # (a ring at the seam of two pieces is made by both, the same bits).
            used = np.zeros(len(rings.axis), bool)
            used[lo] = used[hi] = True
            vertices = rings.vertices(used, segments)
            # One buffer for every batch: the temporaries stay small enough to be reused from
            # the heap instead of fresh pages for every array of the whole forest.
            batches = pieces(len(lo), 2 * segments, MESH_BATCH)
            triangles = np.empty((2 * segments * len(lo[batches[0]]), 3, 3), np.float32)
            normals = np.empty((len(triangles), 3), np.uint32)
            uvs = np.empty((len(triangles), 3, 2), np.float32)
            for band in batches:
                at = slice(0, 2 * segments * len(lo[band]))
                rings.bands(lo[band], hi[band], vertices, triangles[at], normals[at], uvs[at])
                yield triangles[at], bark_id, normals[at], uvs[at]
        parts += [meshing.Part(self.objects[chains.owner[piece]], 2 * segments,
                               lambda piece=piece: bark(lo[piece], hi[piece]), uvs=True)
                  for piece in pieces(len(lo), 2 * segments, PIECE_TRIANGLES)]
        return parts

    def spans(self) -> tuple[np.ndarray, np.ndarray]:
        """Every branch's start point (n, 3) and length (n,) as meshed: scaled, on its tree's base."""
        p, b = self.species.params, self.branches
        length_scale = p.length_scale * self.traits_per_tree["scale"]
        return b.starts(self.bases, length_scale), b.length * length_scale[b.tree]

    def bark_tubes(self, start: np.ndarray, length: np.ndarray):
        """The bark as tubes, from the branches' `spans()`.

        Ring i closes branch i and is the first ring of the child that continues it; the other
        child starts a tube of its own inside the branch, and each trunk starts with a root
        flare sunk into the ground. Returns the Rings and, a band each, in object order
        (stably): the band's first ring, its second (ring i < len(branches): branch i's band)
        and its tree.
        """
        chains = self.bark_chains(length)
        return self.bark_rings(chains, start, length), chains.lo, chains.hi, chains.owner

    def bark_chains(self, length: np.ndarray) -> "Chains":
        """bark_tubes' links from ring to ring and its bands, without the rings' places."""
        b = self.branches
        n, parent, tree = len(b), b.parent, b.tree
        grown = length > 0.0  # a bud split off in the last step has no length yet
        # The thicker grown child continues the tube (child A on a tie): in the model it is the
        # one that takes the larger share of feed, and also the straighter; the other is then
        # no thicker than the joint's ring, which keeps its own first ring hidden inside.
        inner = np.flatnonzero(grown & (b.child >= 0))
        a = b.child[inner]
        take_b = grown[a + 1] & (~grown[a] | (b.area[a + 1] > b.area[a]))
        cont = np.where(take_b, a + 1, np.where(grown[a], a, -1))
        inner, cont = inner[cont >= 0], cont[cont >= 0]
        continued = np.zeros(n, bool)
        continued[cont] = True
        firsts = np.flatnonzero(grown & ~continued)
        sides, roots = firsts[parent[firsts] >= 0], firsts[parent[firsts] < 0]

        # Rings: each branch's end, then the sides' first rings, then per trunk its first ring
        # above the flare, the flare's ring at the ground and the one deep below it.
        side_ring = n + np.arange(len(sides))
        root_ring = n + len(sides) + np.arange(len(roots))
        ground_ring, deep_ring = root_ring + len(roots), root_ring + 2 * len(roots)
        prev = np.full(n + len(sides) + 3 * len(roots), -1)
        prev[cont] = inner
        prev[sides], prev[roots] = side_ring, root_ring
        prev[root_ring], prev[ground_ring] = ground_ring, deep_ring
        ring_tree = np.concatenate((tree, tree[sides], np.tile(tree[roots], 3)))
        hi = np.concatenate((ground_ring, root_ring, np.flatnonzero(grown)))
        hi = hi[np.argsort(self.objects[ring_tree[hi]], kind="stable")]
        return Chains(inner, cont, sides, roots, side_ring, root_ring, ground_ring, deep_ring,
                      prev, prev[hi], hi, ring_tree[hi])

    def bark_rings(self, chains: "Chains", start: np.ndarray, length: np.ndarray) -> Rings:
        """The Rings of bark_chains' links, placed along the branches' `spans()`."""
        b, p, c = self.branches, self.species.params, chains
        n, direction, parent, tree = len(b), b.direction, b.parent, b.tree
        radius = b.radius * (p.width_scale * self.traits_per_tree["scale"])[tree]
        inner, cont, sides, roots = c.inner, c.cont, c.sides, c.roots
        total = len(c.prev)
        centre, axis, ring_radius = np.empty((total, 3)), np.empty((total, 3)), np.empty(total)

        centre[:n] = start + direction * length[:, None]
        axis[:n] = direction
        # At a joint the ring lies across the bisector of the two directions, with the
        # continuing child's radius; a tip narrows by the taper.
        axis[inner] = unit_rows(direction[inner] + direction[cont])[0]
        ring_radius[:n] = radius * p.taper
        ring_radius[inner] = radius[cont]

        # A side child's first ring: centred on the branch's axis, far enough back that the
        # whole ring lies behind the joint, where the branch is at least as thick.
        q = parent[sides]
        behind = np.minimum(radius[sides] * np.linalg.norm(np.cross(direction[q], direction[sides]),
                                                              axis=1), length[q])
        centre[c.side_ring] = start[sides] - direction[q] * behind[:, None]
        axis[c.side_ring], ring_radius[c.side_ring] = direction[sides], radius[sides]

        r, up = radius[roots], direction[roots]
        steep = np.tan(np.radians(np.minimum(self.slopes[tree[roots]], MAX_SINK_SLOPE)))
        deep = r * (SINK_DEPTH + SINK_SLOPE * FLARE_DEEP * steep)
        rise = np.minimum(FLARE_RISE * r, 0.5 * length[roots])
        centre[c.root_ring] = start[roots] + up * rise[:, None]
        centre[c.ground_ring] = start[roots]
        centre[c.deep_ring] = start[roots] - up * deep[:, None]
        axis[c.root_ring] = axis[c.ground_ring] = axis[c.deep_ring] = up
        ring_radius[c.root_ring], ring_radius[c.ground_ring], ring_radius[c.deep_ring] = (
            r, FLARE_GROUND * r, FLARE_DEEP * r)

        grown = length > 0.0
        by_depth = [rows[grown[rows]] for rows in b.levels()]
        return Rings.chained(centre, axis, ring_radius, c.prev,
                             [np.concatenate((c.deep_ring, c.side_ring)), c.ground_ring, c.root_ring,
                              *by_depth])

    def _by_object(self, branches: np.ndarray) -> np.ndarray:
        """These branch indices sorted by their tree's object id, stably."""
        return branches[np.argsort(self.objects[self.branches.tree[branches]], kind="stable")]
