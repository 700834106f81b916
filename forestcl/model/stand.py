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
from .tree import ROOT_AREA, Branches, TreeTraits, grow_step

# Triangles meshed per step, about: a step's arrays stay under the 4 MB from which numpy
# asks for huge pages, whose first touch costs the kernel far more, and are reused instead.
MESH_BATCH = 1 << 16
PIECE_TRIANGLES = 1 << 19   # triangles per Part of a stand's mesh, about
# The root flare (Weber and Penn 1995): the trunk's radius times
# 1 + flare * (100^y - 1) / 100, y = max(0, 1 - FLARE_ZONE * z), z the height along the trunk
# over its length, so the bulge stays in its lowest eighth; FLARE_RINGS rings over the root
# branch show its curve. Under the ground the foot widens on by FOOT_WIDENING down to its
# lowest ring, sunk SINK_DEPTH trunk radii below the base plus SINK_SLOPE times the ground's
# fall across the foot (over 1: the fall is only sampled).
FLARE_ZONE, FLARE_RINGS, FOOT_WIDENING = 8.0, 4, 1.12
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
    inside their parent and the trunks; the numbers of the rings that start the sides' tubes
    and of each trunk's foot (FLARE_RINGS + 2, trunks): the deepest ring under the ground,
    the ring at the ground, then the flare's rings up the root branch; each ring's prev (-1
    at the first of a tube); and per band, in object order, its first and second ring and its
    tree."""

    inner: np.ndarray
    cont: np.ndarray
    sides: np.ndarray
    roots: np.ndarray
    side_ring: np.ndarray
    foot_rings: np.ndarray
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
            twigs = self.mesh_twigs()
            n = p.leaves_per_branch

            def leaves(twigs):
                for batch in pieces(len(twigs), 2 * n, MESH_BATCH):
                    twig = twigs[batch]
                    keys = branch_keys(self.keys[tree[twig]], b.path[twig], salt=SALT_LEAVES)
                    with np.errstate(over="ignore"):
                        leaf_keys = mix64(keys[:, None] + np.arange(n, dtype=np.uint64)).ravel()
                    # float32 from here: the cards are, and the work runs twice as wide.
                    rnd = hash_uniform(leaf_keys, 7, np.float32)
                    leaf_scale = np.repeat(scale[tree[twig]].astype(np.float32), n)
                    centre, along, normal = self.leaf_layout(
                        start[twig].astype(np.float32), (b.direction[twig] * length[twig, None]).astype(np.float32),
                        rnd, leaf_scale)
                    cards, codes, uvs = meshing.leaf_cards(centre.T, along.T, normal.T,
                                                           p.leaf_size * leaf_scale, p.leaf_width)
                    yield cards, leaf_id, codes, uvs
            parts += [meshing.Part(self.objects[tree[twigs[piece]]], 2 * n,
                                   lambda piece=piece: leaves(twigs[piece]), uvs=True)
                      for piece in pieces(len(twigs), 2 * n, PIECE_TRIANGLES)]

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
        # no thicker than the joint's ring, which keeps its own first ring hidden inside. A
        # whorl's joint (no length, as thick as what it carries) is passed through to the
        # thicker of its children, so a conifer's leader is one tube from foot to tip.
        viable = grown | (b.child >= 0)

        def thicker(a):
            take_b = viable[a + 1] & (~viable[a] | (b.area[a + 1] > b.area[a]))
            return np.where(take_b, a + 1, np.where(viable[a], a, -1))

        inner = np.flatnonzero(grown & (b.child >= 0))
        cont = thicker(b.child[inner])
        joint = np.flatnonzero(cont >= 0)
        joint = joint[~grown[cont[joint]]]
        while joint.size:
            cont[joint] = thicker(b.child[cont[joint]])
            joint = joint[cont[joint] >= 0]
            joint = joint[~grown[cont[joint]]]
        inner, cont = inner[cont >= 0], cont[cont >= 0]
        continued = np.zeros(n, bool)
        continued[cont] = True
        firsts = np.flatnonzero(grown & ~continued)
        sides, roots = firsts[parent[firsts] >= 0], firsts[parent[firsts] < 0]

        # Rings: each branch's end, then the sides' first rings, then per trunk its foot's,
        # from the deepest up.
        side_ring = n + np.arange(len(sides))
        foot_rings = (n + len(sides) + np.arange((FLARE_RINGS + 2) * len(roots))).reshape(
            FLARE_RINGS + 2, len(roots))
        prev = np.full(n + len(sides) + foot_rings.size, -1)
        prev[cont] = inner
        prev[sides], prev[roots] = side_ring, foot_rings[-1]
        prev[foot_rings[1:]] = foot_rings[:-1]
        ring_tree = np.concatenate((tree, tree[sides], np.tile(tree[roots], FLARE_RINGS + 2)))
        hi = np.concatenate((foot_rings[1:].ravel(), np.flatnonzero(grown)))
        hi = hi[np.argsort(self.objects[ring_tree[hi]], kind="stable")]
        return Chains(inner, cont, sides, roots, side_ring, foot_rings, prev, prev[hi], hi,
                      ring_tree[hi])

    def bark_rings(self, chains: "Chains", start: np.ndarray, length: np.ndarray) -> Rings:
        """The Rings of bark_chains' links, placed along the branches' `spans()`."""
        b, p, c = self.branches, self.species.params, chains
        n, direction, parent, tree = len(b), b.direction, b.parent, b.tree
        radius = self.radii()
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

        # The flare: the trunk's rings by their height along it, and the foot's rings, spaced
        # closer towards the ground where the curve is steepest, all on the root branch.
        chain, rise, trunk_length = self.trunks(chains, length)
        on_trunk = (chain >= 0) & (length[np.maximum(chain, 0)] > 0.0)
        ring_radius[chain[on_trunk]] *= self.flare_factor(
            rise[on_trunk] / trunk_length[np.nonzero(on_trunk)[1]])
        foot = c.foot_rings
        k = np.arange(1, FLARE_RINGS + 1)[:, None] / FLARE_RINGS
        zone = trunk_length[None] / FLARE_ZONE
        flare_rise = np.minimum(zone * k * k, length[roots] * k * FLARE_RINGS / (FLARE_RINGS + 1))
        rises = np.vstack((np.zeros((1, len(roots))), flare_rise))
        r, up = radius[roots], direction[roots]
        centre[foot[1:]] = start[roots] + up * rises[..., None]
        ring_radius[foot[1:]] = r * self.flare_factor(rises / np.maximum(trunk_length, 1e-12))
        steep = np.tan(np.radians(np.minimum(self.slopes[tree[roots]], MAX_SINK_SLOPE)))
        ring_radius[foot[0]] = FOOT_WIDENING * ring_radius[foot[1]]
        deep = SINK_DEPTH * r + SINK_SLOPE * ring_radius[foot[0]] * steep
        centre[foot[0]] = start[roots] - up * deep[:, None]
        axis[foot] = up

        grown = length > 0.0
        by_depth = [rows[grown[rows]] for rows in b.levels()]
        return Rings.chained(centre, axis, ring_radius, c.prev,
                             [np.concatenate((foot[0], c.side_ring)), *foot[1:], *by_depth])

    def leafy_twigs(self) -> np.ndarray:
        """The branches that carry leaves: those of depth >= leaf_min_depth within leaf_orders
        orders of the tips (a tip is of order 1; its parent of 2, unless a deeper tip hangs
        from its other child), where a real crown carries its foliage."""
        p, b = self.species.params, self.branches
        orders = np.ones(len(b), np.intp)
        for rows in reversed(b.inner_levels):
            a = b.child[rows]
            orders[rows] = np.maximum(orders[a], orders[a + 1]) + 1
        return np.flatnonzero((orders <= p.leaf_orders) & (b.depth >= p.leaf_min_depth))

    def leaf_layout(self, start, span, rnd, leaf_scale):
        """Where the leaves of twigs starting at `start` (m, 3) and reaching `span` (m, 3)
        lie, leaves_per_branch each, from rnd (m * leaves_per_branch, 7) and each leaf's
        tree scale: as columns (3, L), the leaves' centres, their blades' axes (out from the
        twig) and their faces' normals. Leaves come in clusters of leaf_cluster about a point
        on the twig (a bud's: its parent's end) scattered up to leaf_spread off it, spread
        round it evenly, each blade tilted leaf_angle (half to one and a half of it) down from
        level, so a preset's leaves lie as flat or hang as steeply as its kind's."""
        p = self.species.params
        n, cluster = p.leaves_per_branch, min(p.leaf_cluster, p.leaves_per_branch)
        # Twig by leaf (m, n), a draw at a time; a cluster's own draws are its first leaf's.
        # Contiguous: numpy's broadcasting over a strided view of rnd runs several times slower.
        draws = np.ascontiguousarray(rnd.T).reshape(7, len(start), n)
        own = np.take(draws, np.arange(n) - np.arange(n) % cluster, axis=2)
        slot = (np.arange(n) % cluster).astype(np.float32)
        reach = (p.leaf_spread * leaf_scale).reshape(len(start), n)
        point = (start.T[:, :, None] + own[0] * span.T[:, :, None]
                 + (2.0 * own[1:4] - 1.0) * reach).reshape(3, -1)
        turn = (2.0 * np.pi / cluster) * (slot + draws[4]) + 2.0 * np.pi * own[5]
        tilt = float(np.radians(p.leaf_angle)) * (0.5 + draws[6])   # a float keeps float32
        out_x, out_z = np.cos(turn).ravel(), np.sin(turn).ravel()
        down, level = np.sin(tilt).ravel(), np.cos(tilt).ravel()
        along = np.stack((out_x * level, -down, out_z * level))
        normal = np.stack((out_x * down, level, out_z * down))
        centre = point + along * (0.5 * p.leaf_size * leaf_scale)
        return centre, along, normal

    def radii(self) -> np.ndarray:
        """Every branch's radius as meshed: da Vinci's rule r^D = sum of the children's r^D
        with D = radius_exponent, read from the pipe model's areas (which add up from the
        children, so a branch of area a carries a / ROOT_AREA twigs' pipes): a twig's radius
        times (a / ROOT_AREA)^(1 / D), scaled by width_scale and the tree's size. D = 2 is
        the pipe model's own radius, sqrt(a / pi)."""
        p, b = self.species.params, self.branches
        twig = np.sqrt(ROOT_AREA / np.pi) * p.width_scale * self.traits_per_tree["scale"]
        return twig[b.tree] * (b.area / ROOT_AREA) ** (1.0 / p.radius_exponent)

    def flare_factor(self, z: np.ndarray) -> np.ndarray:
        """Weber and Penn's root flare at heights z along the trunk (shares of its length)."""
        y = np.maximum(0.0, 1.0 - FLARE_ZONE * z)
        return 1.0 + self.species.params.flare * (100.0 ** y - 1.0) / 100.0

    @staticmethod
    def trunks(chains: "Chains", length: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each grown tree's trunk: the branches of the tube from its root (bark_chains' links,
        through a whorl's joints to the thicker child), intp (steps, chains.roots), -1 past a
        trunk's tip; the height along the trunk at each one's end; and each trunk's length."""
        after = np.full(len(length), -1)
        after[chains.inner] = chains.cont
        at = chains.roots
        steps, rises = [], []
        rise = np.zeros(len(at))
        while (at >= 0).any():
            live = at >= 0
            rise = rise + np.where(live, length[np.maximum(at, 0)], 0.0)
            steps.append(at)
            rises.append(rise)
            at = np.where(live, after[np.maximum(at, 0)], -1)
        return np.array(steps), np.array(rises), rise

    def mesh_twigs(self) -> np.ndarray:
        """The leafy twigs in the order their cards are meshed: by object, stably."""
        return self._by_object(self.leafy_twigs())

    def _by_object(self, branches: np.ndarray) -> np.ndarray:
        """These branch indices sorted by their tree's object id, stably."""
        return branches[np.argsort(self.objects[self.branches.tree[branches]], kind="stable")]
