"""Wind: a forest's trees posed at a moment, by the hierarchy that foliage in games and films
moves by (Crysis's main and detail bending, GPU Gems 3 ch. 16; SpeedTree's oscillators).

Every branch is a bone: it turns about its joint (its start point) and carries its children
with it, so the posed tree is the still one with a rotation per branch, applied from the root
up; no branch gets longer and each joint stays on its parent. Three layers add up:

- main bending: the whole tree leans downwind and sways, a branch turned by the tree's lean
  times its joint's height over the tree's height, so the bend grows with height and the
  trunk's foot (the root branch, whose joint is at the ground) never moves;
- detail bending: each branch sways about its joint, pushed downwind, flapping up and down and,
  with turbulence, across; its stiffness follows its pipe-model thickness: its flex is a
  twig's thickness over its own (a branch carrying a pipes is a^(1/D) twigs thick), and it
  swings by the flex it has beyond its parent's, so a thin branch on a thick limb swings at
  its joint and a chain's swings add up to a bounded whole; its pace falls with the length it
  reaches to its farthest tip, as a cantilever's does;
- leaf flutter: each leaf card twists and flaps about its stalk, fast.

Every oscillator's phase and pace come from its key (hashing.py). Gusts are a few plane waves
of wind strength over the ground that travel downwind at the wind's speed (frozen turbulence),
so neighbouring trees feel a gust together and in turn, and no two trees keep step.

Time: a stateless pose at any t has no state to integrate dt x frequency into, so each tree
runs on a clock of its own, tau(t) = t + CLOCK_GUST * gusts * integral of the gust field at
the tree from 0 to t, which has a closed form for plane waves. Every oscillator's phase is its
pace times tau: a gust quickens the whole tree smoothly (d tau / dt stays in [1 - CLOCK_GUST,
1 + CLOCK_GUST]) and no phase ever jumps, as SpeedTree's dt x frequency integration promises,
and amplitudes follow the gust's strength, itself smooth over time.

Instanced trees (a forest's prototypes, the surround's trees) lean as wholes instead, each
its transform turned about its foot by the main bending's turn in the gusts where it stands
(instance_leans), short of dipping its skirt into the plane of its foot (skirt, clearance);
their prototypes are posed without the main bending at a few moments that the instances
share. The ground cover's grass and ferns flutter at their feet (pose_cards).

The rig (Rig, Leaves, Bark) is what posing needs beside the still mesh, which stays as it is:
the bones, and where each leaf card and each ring's vertex lies in the mesh.

A renderer's frame is posed on the device: `moment` gives the bones' affines and the cards'
flutter, `skin_of` the rig's Skin (geometry/skin.py), and kernels/skin.cl applies them as
`skinned` does here for to_mesh.

Imports params, hashing, geometry.mesh, geometry.skin, geometry.tube (band_corners),
model.stand (FLARE_RINGS; the stands it rigs) and model.tree (ROOT_AREA); nothing from trace/
or app/.
"""

from __future__ import annotations

import dataclasses
import functools
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from ..geometry import mesh as meshing
from ..geometry.skin import CARD_FRAME, Skin
from ..geometry.tube import band_corners
from ..hashing import (SALT_WIND, SALT_WIND_GUSTS, SALT_WIND_LEAVES, SALT_WIND_MOMENTS, branch_keys,
                       hash_uniform, mix64, tree_keys)
from ..params import check_real
from .stand import FLARE_RINGS
from .tree import ROOT_AREA

MAX_SPEED = 60.0      # m/s: past the strongest gusts measured at the ground
MAX_TIME = 1e6        # seconds: phases in float64 keep microseconds there
# How the sway answers the wind's strength s: p / (1 + p), p = (s / REF_SPEED)^2 (the drag
# grows as s^2; a tree stiffens as it bends, so the bend saturates). Leaves answer sooner
# (a leaf flutters in a breeze): p = (s / LEAF_SPEED)^2.
REF_SPEED, LEAF_SPEED = 18.0, 6.0
TRUNK_LEAN = 0.3      # radians: a tree's lean at the top in the strongest wind
TRUNK_SWAY = 0.35     # its sway about the lean, a share of the lean
TREE_HZ, TREE_HEIGHT = 0.3, 12.0   # a tree TREE_HEIGHT tall sways at TREE_HZ, a taller slower
# Radians: how far a twig's tip swings, all its joints together, in the strongest wind. A
# branch swings about its joint by this times how much more flex it has than its parent, so
# the swings along a chain add up to this at most: a thin branch on a thick limb swings at
# its joint, a fork of two alike barely.
BRANCH_SWING = 0.2
BRANCH_PUSH = 1.0     # the downwind push, a share of the swing
# A branch's pace: BRANCH_HZ for one that reaches BRANCH_REACH metres from its joint to its
# farthest tip, slower as the root of a longer reach (a long limb swings slowly; the pace of
# a cantilever falls with its length), never slower than its tree's.
BRANCH_HZ, BRANCH_REACH = 1.8, 1.0
# A leaf card's twist about its stalk in the strongest wind: LEAF_FLUTTER radians, or less
# for a long card (a spray or a twig's mosaic), whose tip then moves LEAF_REACH metres.
LEAF_FLUTTER, LEAF_REACH = 0.35, 0.06
LEAF_HZ = 3.5
# Gusts: GUST_WAVES plane waves, GUST_LENGTH[0] to GUST_LENGTH[1] metres long, heading within
# GUST_SPREAD degrees of downwind; at gusts 1 the strength is the speed times 1 + g, g the
# waves' mean in [-1, 1] (mostly within +-0.25, twice the mean at most), and
# the clocks' pace 1 + CLOCK_GUST g.
GUST_WAVES, GUST_LENGTH, GUST_SPREAD = 8, (20.0, 90.0), 50.0
CLOCK_GUST = 0.5
# An instanced forest poses MOMENTS variants of each prototype without the main bending
# (pose with lean False), MOMENT_SHIFT seconds apart, MAX_MOMENTS at most; each instance takes
# one by its key and leans as a whole about its foot in the gusts where it stands
# (instance_leans). Each moment costs the prototypes' triangles to pose (and to trace).
MOMENTS, MOMENT_SHIFT, MAX_MOMENTS = 2, 1.37, 6
# A tree leaned as a whole by this share of the bend's turn at its top moves its top as far
# as the bend does (a turn growing with height, lean * h / H, moves the top lean * H / 2).
RIGID_SHARE = 0.5
# An instance's lean stays within CLEARANCE_SHARE of what would dip a vertex FOOT_HEIGHT or
# more over its foot under the plane of its foot (clearance), saturating smoothly towards it
# so that a tree held back still sways. Only vertices seen from the foot less than SKIRT
# radians above its plane can limit a lean (a tree's skirt: skirt).
CLEARANCE_SHARE, FOOT_HEIGHT, SKIRT = 0.8, 0.5, 0.35
# On a terrain, a tree's sway is held back where it would take a branch into the ground it
# swings towards (ground_reach): at the sway's response r (response(s, REF_SPEED, 2)), a
# vertex at a share h of its tree's height and d from its foot moves about
# r (TRUNK_LEAN LEAN_REACH h + BRANCH_SWING SWING_REACH) d, less than the oscillators' peaks
# summed, which seldom meet; its lean for the nearest vertex, each bone's swing for the
# nearest it carries.
LEAN_REACH, SWING_REACH = 1.35, 2.5
# An instance on a terrain leans short of the ground round it too (ground_holds): tried at
# the LOW_POINTS vertices seen lowest from its foot in each of LOW_SECTORS directions.
LOW_SECTORS, LOW_POINTS = 16, 16
# Its prototype's own swings are held back too where they would reach that ground, in a held
# moment of the prototype (ground_holds): within SWING_SHARE of a low point's height over the
# ground, the rest left to its lean.
SWING_SHARE = 0.5
# The ground cover's grass and ferns flutter at their feet as leaves do at their stalks,
# slower, their tips moving COVER_REACH at most (pose_cards).
COVER_HZ, COVER_REACH = 1.2, 0.1
POSE_BATCH = 1 << 16    # triangles posed per step, about: the temporaries stay in the caches


@dataclass(frozen=True)
class Wind:
    """A wind: `speed` in m/s at the trees, in [0, MAX_SPEED]; `direction` the compass degrees
    it blows from, as weather reports give it and as the sun's azimuth counts them (0 north,
    -z; 90 east, +x), in [0, 360]; `gusts` in [0, 1], how much its strength varies over the
    forest and over time; `turbulence` in [0, 1], how much branches and trees sway across it
    and leaves flutter, besides along it."""

    speed: float
    direction: float = 270.0
    gusts: float = 0.3
    turbulence: float = 0.3

    def __post_init__(self):
        for name, lo, hi in (("speed", 0.0, MAX_SPEED), ("direction", 0.0, 360.0),
                             ("gusts", 0.0, 1.0), ("turbulence", 0.0, 1.0)):
            object.__setattr__(self, name, check_real(f"wind {name}", getattr(self, name), lo, hi))

    def downwind(self) -> np.ndarray:
        """The unit horizontal vector the wind blows towards."""
        a = np.radians(self.direction)
        return np.array([-np.sin(a), 0.0, np.cos(a)])


def check_time(time) -> float:
    """`time` in seconds as a float, or ValueError naming it and its range."""
    return check_real("time", time, 0.0, MAX_TIME)


def osc(phase: np.ndarray) -> np.ndarray:
    """A smooth wave in [-1, 1] that does not repeat as plainly as a sine: two incommensurate
    ones, as Crysis sums waves of unrelated periods. Each sine's phase is brought into
    [0, 2 pi) in float64, which keeps it exact at any time, and its sine taken in float32,
    which is ample for a sway of a fraction of a radian and cheaper (posing is a wind frame's
    host work)."""
    def sine(p):
        return np.sin((p - 2.0 * np.pi * np.floor(p * (0.5 / np.pi))).astype(np.float32))

    return np.float32(0.7) * sine(phase) + np.float32(0.3) * sine(2.31 * phase + 1.7)


def response(strength: np.ndarray, ref: float, power: float) -> np.ndarray:
    """How far a sway answers the wind's strength, in [0, 1): p / (1 + p), p = (s / ref)^power."""
    p = (strength / ref) ** power
    return p / (1.0 + p)


def rotations(omega: np.ndarray, entries: bool = False) -> np.ndarray:
    """Rotation matrices (n, 3, 3) of rotation vectors (n, 3) (axis times angle), of omega's
    dtype, or with `entries` entry by entry (3, 3, n): Rodrigues' formula, I + a K + b K^2 with
    K the cross product matrix of omega, in the form that stays exact at angle 0; entry by
    entry, which numpy runs far faster than stacks of small matrix products."""
    x, y, z = omega.T
    theta = np.sqrt(x * x + y * y + z * z)
    a = np.sinc(theta / np.pi)                       # sin(theta) / theta
    b = 0.5 * np.sinc(theta / (2.0 * np.pi)) ** 2    # (1 - cos(theta)) / theta^2
    out = np.empty((3, 3, len(omega)), omega.dtype)
    w = (x, y, z)
    for i in range(3):
        out[i, i] = 1.0 - b * (theta * theta - w[i] * w[i])
        j, k = (i + 1) % 3, (i + 2) % 3
        # K[i, j] = -w[k], K[j, i] = w[k]; K^2[i, j] = w[i] w[j] off the diagonal.
        out[i, j] = b * w[i] * w[j] - a * w[k]
        out[j, i] = b * w[i] * w[j] + a * w[k]
    return out if entries else out.transpose(2, 0, 1)


def times(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Matrices (..., 3, 3) times matrices (..., 3, 3), or times vectors (..., 3), broadcast
    over the leading axes: a column of a at a time, which numpy runs several times faster
    than a stacked product."""
    if b.ndim == a.ndim - 1:
        return a[..., 0] * b[..., None, 0] + a[..., 1] * b[..., None, 1] + a[..., 2] * b[..., None, 2]
    return (a[..., 0, None] * b[..., None, 0, :] + a[..., 1, None] * b[..., None, 1, :]
            + a[..., 2, None] * b[..., None, 2, :])


def move(corners: np.ndarray, turn: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """Points (U, K, 3) through an affine per unit, x' = turn x + offset, float32 (U, 3, 3)
    and (U, 3): a component at a time over the units' points, which numpy runs several times
    faster than a stacked product."""
    points = np.ascontiguousarray(corners.transpose(2, 0, 1))
    turn, offset = turn.transpose(1, 2, 0), offset.T
    out = np.empty(points.shape, np.float32)
    term = np.empty(points.shape[1:], np.float32)
    for i in range(3):
        np.multiply(points[0], turn[i, 0][:, None], out=out[i])
        for j in (1, 2):
            np.multiply(points[j], turn[i, j][:, None], out=term)
            out[i] += term
        out[i] += offset[i][:, None]
    return out.transpose(1, 2, 0)


@dataclass(frozen=True)
class Leaves:
    """A stand's leaf cards in a still mesh, for posing, by twig: a twig's `n` cards lie one
    after another, 2 triangles each.

    first   intp    (T,)       each twig's first card's first triangle
    bone    intp    (T,)       the twig's bone
    draws   float32 (T, n, 2)  each card's flutter's uniforms: pace, phase
    limit   float32 (T, n)     each card's twist in the strongest wind: LEAF_FLUTTER, or less
                               for a long card (LEAF_REACH)
    """

    first: np.ndarray
    bone: np.ndarray
    draws: np.ndarray
    limit: np.ndarray

    def cards(self, at: slice = slice(None)) -> np.ndarray:
        """intp (T, n): each card's first triangle, of the twigs `at`."""
        return self.first[at, None] + 2 * np.arange(self.draws.shape[1])


@dataclass(frozen=True)
class Bark:
    """A stand's bark in a still mesh, for posing: its rings' vertices each move with their
    ring's bone (ring i closes branch i; a side's first ring is its side's; a trunk's foot
    rings are its root's), and the bands are laid out again from them, as Rings.bands lays
    them out, so a ring shared by two bands stays one.

    first     intp (n,)   each band's first triangle; 2 * segments follow
    parity    int8 (n,)   its first ring's parity (Rings)
    lo, hi    intp (n,)   the number of its first and second ring's vertex 0
    corner    intp (V,)   each vertex's place among the mesh's corners (triangle * 3 + corner)
    bone      intp (R,)   each ring's bone, a ring's `segments` vertices in a run
    """

    first: np.ndarray
    parity: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    corner: np.ndarray
    bone: np.ndarray
    segments: int

    @classmethod
    def of(cls, stand, start, length, ranges, leaf_triangles, offset: int) -> "Bark":
        """`stand`'s bark, whose bands follow each tree's `leaf_triangles` in its object's run
        of `ranges`; its bones are numbered from `offset`."""
        chains = stand.bark_chains(length)
        rings = stand.bark_rings(chains, start, length)
        segments = stand.species.params.ring_segments
        owner = stand.objects[chains.owner]
        first = ranges[owner] + leaf_triangles[owner] + 2 * segments * _within(owner)
        used = np.zeros(len(chains.prev), bool)
        used[chains.lo] = used[chains.hi] = True
        row = np.cumsum(used) - 1
        parity = rings.parity[chains.lo]
        lo, hi = row[chains.lo] * segments, row[chains.hi] * segments
        corner = np.empty(int(used.sum()) * segments, np.intp)
        corner[band_corners(parity, lo, hi, segments)] = 3 * first[:, None] + np.arange(6 * segments)
        ring_bone = np.concatenate((np.arange(len(stand.branches)), chains.sides,
                                    np.tile(chains.roots, FLARE_RINGS + 2))) + offset
        return cls(first, parity, lo, hi, corner, ring_bone[used], segments)


@dataclass(frozen=True)
class Swings:
    """Each bone's detail bending, what of it neither wind nor time changes (Rig.swings):

    compliance  float64 (B,)    its flex beyond its parent's (0 for a root): how far it swings
    rise        float64 (B,)    its joint's lift beyond its parent's: its share of the main bend
    pace        float64 (B,)    its pace in Hz by its reach (never below its tree's, in bone_poses)
    flap        float64 (B, 3)  the axis it flaps up and down about, across it and the vertical
    upright     intp            the bones along the vertical, which flap about the push instead
    side        float64 (B, 3)  the axis it swings across about, at its key's turn round it
    """

    compliance: np.ndarray
    rise: np.ndarray
    pace: np.ndarray
    flap: np.ndarray
    upright: np.ndarray
    side: np.ndarray


@dataclass(frozen=True)
class Cards:
    """A rig's leaf cards in card order (Rig.card_order), what their flutter takes beside the
    wind and the clock (Rig.cards):

    tree   intp    (C,)  the card's tree
    pace   float32 (C,)  its flutter's pace, Hz (LEAF_HZ, by its draw)
    phase  float32 (C,)  its flutter's phase at time 0, turns
    limit  float32 (C,)  its twist in the strongest wind (Leaves.limit)
    """

    tree: np.ndarray
    pace: np.ndarray
    phase: np.ndarray
    limit: np.ndarray


@dataclass(frozen=True)
class ByDepth:
    """A rig's bones renumbered by depth, roots first (Rig.by_depth), so that a level of them
    is a run and not a scatter:

    order    intp (B,)         the bones in depth order; `rank` (B,) each bone's place in it
    levels   list of slice     each depth's run, below the roots'
    parent   intp (B,)         each bone's parent's place (-1 for a root), in depth order
    reach    float64 (3, B)    its joint less its parent's (its own for a root), what its
                               parent's turn carries, in depth order, entry by entry
    joint    float64 (3, B)    its joint, in depth order, entry by entry
    """

    order: np.ndarray
    rank: np.ndarray
    levels: list
    parent: np.ndarray
    reach: np.ndarray
    joint: np.ndarray


@dataclass(frozen=True)
class Rig:
    """What posing a still mesh of trees (unique ones, or prototypes side by side) needs,
    beside it: its branches as bones and, for each leaf card and each band of bark, where it
    lies in the mesh and which bones move it.

    joint      float64 (B, 3)  a bone's joint: its branch's start, as meshed
    parent     intp    (B,)    the parent bone, -1 for a tree's root
    levels     list of intp    the bones by depth, roots first
    tree       intp    (B,)    the bone's tree (its object in the mesh)
    lift       float64 (B,)    the joint's height over its tree's base, a share of its height
    flex       float64 (B,)    a twig's thickness over the branch's, in (0, 1]
    reach      float64 (B,)    the length of the longest way from its joint to a tip
    direction  float64 (B, 3)  the branch's unit direction
    draws      float64 (B, 3)  its oscillator's uniforms: phase, pace, the across axis's turn
    base       float64 (N, 3)  each tree's base; `height` (N,) its height; `tree_draws` (N, 3)
    leaves     list of Leaves, a species' each
    bark       list of Bark, a species' each
    gusts      float64 (GUST_WAVES, 3)  the gust waves' uniforms: length, heading, phase
    ground     float64 (N,) or None     on a terrain, the most each tree's lean may answer
                                        the wind (ground_reach); None on flat ground
    holds      float64 (B,) or None     the most each bone's own swing may answer the wind
                                        (bone_holds): unique trees on a terrain, or a
                                        prototype's held moment for its instances on
                                        slopes; None: free
    """

    joint: np.ndarray
    parent: np.ndarray
    levels: list
    tree: np.ndarray
    lift: np.ndarray
    flex: np.ndarray
    reach: np.ndarray
    direction: np.ndarray
    draws: np.ndarray
    base: np.ndarray
    height: np.ndarray
    tree_draws: np.ndarray
    leaves: list
    bark: list
    gusts: np.ndarray
    ground: np.ndarray | None = None
    holds: np.ndarray | None = None

    @functools.cached_property
    def swings(self) -> "Swings":
        """What the detail bending needs that neither wind nor time changes."""
        parent = np.maximum(self.parent, 0)
        rooted = self.parent >= 0
        flap, ok = meshing.unit_rows(np.cross(self.direction, [0.0, 1.0, 0.0]))
        u, v = meshing.orthonormal_basis(self.direction)
        turn = 2.0 * np.pi * self.draws[:, 2]
        return Swings(compliance=np.where(rooted, np.maximum(self.flex - self.flex[parent], 0.0), 0.0),
                      rise=np.where(rooted, self.lift - self.lift[parent], 0.0),
                      pace=BRANCH_HZ * np.sqrt(BRANCH_REACH / np.maximum(self.reach, 1e-3)),
                      flap=flap, upright=np.flatnonzero(~ok),
                      side=np.cos(turn)[:, None] * u + np.sin(turn)[:, None] * v)

    @functools.cached_property
    def by_depth(self) -> "ByDepth":
        """The bones in depth order, roots first, for posing them a level at a time."""
        order = np.concatenate(self.levels)
        rank = np.empty(len(order), np.intp)
        rank[order] = np.arange(len(order))
        ends = np.cumsum([len(rows) for rows in self.levels])
        parent = self.parent[order]
        reach = self.joint - np.where(self.parent[:, None] >= 0, self.joint[np.maximum(self.parent, 0)], 0.0)
        return ByDepth(order, rank, [slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:])],
                       np.where(parent >= 0, rank[np.maximum(parent, 0)], -1),
                       np.ascontiguousarray(reach[order].T), np.ascontiguousarray(self.joint[order].T))

    @functools.cached_property
    def card_order(self) -> list[slice]:
        """Each Leaves group's cards in the order a Moment and a Skin list every card: the
        groups one after another, a group's twig by twig."""
        ends = np.cumsum([0] + [group.draws.shape[0] * group.draws.shape[1] for group in self.leaves])
        return [slice(int(a), int(b)) for a, b in zip(ends[:-1], ends[1:])]

    @functools.cached_property
    def cards(self) -> "Cards":
        """Every leaf card's tree and flutter draws, in card order."""
        if not self.leaves:
            none = np.zeros(0, np.float32)
            return Cards(np.zeros(0, np.intp), none, none, none)
        tree, pace, phase, limit = [], [], [], []
        for group in self.leaves:
            draws = group.draws.reshape(-1, 2)
            tree.append(self.tree[np.repeat(group.bone, group.draws.shape[1])])
            pace.append(LEAF_HZ * (0.7 + 0.6 * draws[:, 0]))
            phase.append(draws[:, 1])
            limit.append(group.limit.ravel())
        return Cards(*(np.concatenate(a) for a in (tree, pace, phase, limit)))

    @property
    def n_cards(self) -> int:
        return self.card_order[-1].stop if self.leaves else 0

    @classmethod
    def of(cls, stands, mesh, seed: int) -> "Rig":
        """The rig of `mesh`, the still mesh that `stands` made with Stand.mesh_parts: a tree
        (or a prototype) per object, then anything else (the ground); an object's leaf cards
        come first, a twig at a time in Stand.mesh_twigs' order, then its bands in
        bark_chains' order."""
        ranges = mesh.object_ranges()
        n_trees = 1 + max(int(stand.objects.max()) for stand in stands)
        base, height = np.zeros((n_trees, 3)), np.zeros(n_trees)
        tree_draws = np.zeros((n_trees, 3))
        bones, leaves, bands = [], [], []
        offset = 0
        for stand in stands:
            b, p = stand.branches, stand.species.params
            start, length = stand.spans()
            tree = stand.objects[b.tree]
            end_y = start[:, 1] + b.direction[:, 1] * length
            top = np.full(len(stand.keys), -np.inf)
            np.maximum.at(top, b.tree, end_y)
            tree_height = np.maximum(top - stand.bases[:, 1], 1e-3)
            base[stand.objects], height[stand.objects] = stand.bases, tree_height
            tree_draws[stand.objects] = hash_uniform(
                branch_keys(stand.keys, np.zeros(len(stand.keys), np.uint64), salt=SALT_WIND), 3)
            bones.append(dict(
                joint=start, parent=np.where(b.parent >= 0, b.parent + offset, -1), depth=b.depth,
                tree=tree, lift=(start[:, 1] - stand.bases[b.tree, 1]) / tree_height[b.tree],
                flex=np.minimum(1.0, (ROOT_AREA / b.area) ** (1.0 / p.radius_exponent)),
                direction=b.direction, length=length,
                draws=hash_uniform(branch_keys(stand.keys[b.tree], b.path, salt=SALT_WIND), 3)))
            # Leaf cards: 2 triangles each, n a twig, from the start of their tree's run.
            n = p.leaves_per_branch
            twigs = stand.mesh_twigs() if n else np.zeros(0, np.intp)
            leaf_triangles = 2 * n * np.bincount(tree[twigs], minlength=mesh.n_objects)
            keys = branch_keys(stand.keys[b.tree[twigs]], b.path[twigs], salt=SALT_WIND_LEAVES)
            with np.errstate(over="ignore"):
                leaf_keys = mix64(keys[:, None] + np.arange(n, dtype=np.uint64)).ravel()
            first = ranges[tree[twigs]] + 2 * n * _within(tree[twigs])
            card = mesh.triangles[first[:, None] + 2 * np.arange(n)]   # each card's first triangle
            blade = _norms(np.moveaxis(card[..., 2, :] - card[..., 1, :], -1, 0))   # as card_frames
            leaves.append(Leaves(first, twigs + offset,
                                 hash_uniform(leaf_keys, 2, np.float32).reshape(len(twigs), n, 2),
                                 np.minimum(LEAF_FLUTTER, LEAF_REACH / np.maximum(blade, 1e-6))))
            # Bands: after the tree's leaves, 2 * segments triangles each.
            bands.append(Bark.of(stand, start, length, ranges, leaf_triangles, offset))
            offset += len(b)
        joined = {k: np.concatenate([bone[k] for bone in bones]) for k in bones[0]}
        depth, length = joined.pop("depth"), joined.pop("length")
        order = np.argsort(depth, kind="stable")
        levels = np.split(order, np.cumsum(np.bincount(depth))[:-1])
        reach, farthest = np.zeros(len(depth)), np.zeros(len(depth))
        for rows in reversed(levels):           # tips first: each bone's reach before its parent's
            reach[rows] = length[rows] + farthest[rows]
            p = joined["parent"][rows]
            np.maximum.at(farthest, p[p >= 0], reach[rows][p >= 0])
        u = hash_uniform(branch_keys(tree_keys(seed, GUST_WAVES), np.zeros(GUST_WAVES, np.uint64),
                                     salt=SALT_WIND_GUSTS), 3)
        return cls(levels=levels, reach=reach, base=base, height=height, tree_draws=tree_draws,
                   leaves=leaves, bark=bands, gusts=u,
                   **joined)


def wave_vectors(waves: np.ndarray, wind: Wind) -> tuple[np.ndarray, np.ndarray]:
    """The gust waves' wave vectors (K, 3), headed within GUST_SPREAD of downwind, and phases
    (K,), from their uniforms (K, 3): length, heading, phase (Rig.gusts)."""
    length = GUST_LENGTH[0] * (GUST_LENGTH[1] / GUST_LENGTH[0]) ** waves[:, 0]
    turn = np.radians(GUST_SPREAD) * (2.0 * waves[:, 1] - 1.0)
    d = wind.downwind()
    c, s = np.cos(turn), np.sin(turn)
    heading = np.column_stack((c * d[0] - s * d[2], np.zeros_like(c), s * d[0] + c * d[2]))
    return (2.0 * np.pi / length)[:, None] * heading, 2.0 * np.pi * waves[:, 2]


def gust_field(waves: np.ndarray, base: np.ndarray, wind: Wind,
               time: float) -> tuple[np.ndarray, np.ndarray]:
    """At each tree's `base` (N, 3) at `time`: the wind's strength (m/s) and the tree's clock
    tau, in the gust waves of uniforms `waves` (Rig.gusts).

    The gust field g(x, t) = mean over the waves of sin(k.x - w t + phase), in [-1, 1], with
    w = speed * (k . downwind): the waves ride the wind. Its integral over time from 0 has the
    closed form t sin(a - w t / 2) sinc(w t / 2) per wave, a = k.x + phase, which holds at
    w = 0 too."""
    k, phase = wave_vectors(waves, wind)
    omega = wind.speed * (k @ wind.downwind())
    a = base @ k.T + phase
    g = np.mean(np.sin(a - omega * time), axis=1)
    integral = np.mean(time * np.sin(a - 0.5 * omega * time) * np.sinc(omega * time / (2.0 * np.pi)),
                       axis=1)
    strength = wind.speed * (1.0 + wind.gusts * g)
    return strength, time + CLOCK_GUST * wind.gusts * integral


def tree_turns(wind: Wind, strength: np.ndarray, clock: np.ndarray, height: np.ndarray,
               draws: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Main bending: each tree's turn at its top, a rotation vector (N, 3) (its lean downwind
    and its sway about it, along the wind and across), and its pace (N,) in Hz; for trees
    `height` tall whose oscillators' uniforms are `draws` (N, 3): phase, pace, the phase across."""
    d = wind.downwind()
    across_wind = np.cross([0.0, 1.0, 0.0], d)   # turning about it tilts the vertical downwind
    hz = TREE_HZ * np.sqrt(TREE_HEIGHT / height) * (0.85 + 0.3 * draws[:, 1])
    phase = 2.0 * np.pi * (hz * clock + draws[:, 0])
    lean = TRUNK_LEAN * response(strength, REF_SPEED, 2.0)
    along = lean * (1.0 + TRUNK_SWAY * osc(phase))
    across = lean * TRUNK_SWAY * wind.turbulence * osc(0.87 * phase + 2.0 * np.pi * draws[:, 2])
    return along[:, None] * across_wind + across[:, None] * d, hz


def bone_poses(rig: Rig, wind: Wind, strength: np.ndarray, clock: np.ndarray,
               lean: bool = True) -> np.ndarray:
    """float32 (B, 3, 4): each bone's posed affine, x' = R x + t, made in float64. With
    `lean` False, the detail bending alone and about no mean: no main bending and no steady
    push downwind, for a prototype whose instances lean each to its own wind (instance_leans)."""
    d = wind.downwind()
    tree_turn, tree_hz = tree_turns(wind, strength, clock, rig.height, rig.tree_draws)

    # Detail bending: about the joint, downwind, up and down, and across.
    t, dr, fixed = rig.tree, rig.draws, rig.swings
    swing = BRANCH_SWING * fixed.compliance * response(strength[t], REF_SPEED, 2.0)
    hz = np.maximum(fixed.pace, tree_hz[t])
    phase = 2.0 * np.pi * (hz * (0.8 + 0.4 * dr[:, 1]) * clock[t] + dr[:, 0])
    push, _ = meshing.unit_rows(np.cross(rig.direction, d))
    flap = fixed.flap.copy()
    flap[fixed.upright] = push[fixed.upright]
    steady = 1.0 if lean else 0.0
    detail = swing[:, None] * (BRANCH_PUSH * (steady + 0.5 * osc(phase))[:, None] * push
                               + osc(phase + 1.9)[:, None] * flap
                               + wind.turbulence * osc(1.37 * phase + 4.1)[:, None] * fixed.side)
    # Held back off a terrain (ground_reach, bone_holds): each bone's own swing, and the
    # whole tree's lean.
    answer = np.maximum(response(strength, REF_SPEED, 2.0), 1e-12)
    omega = detail
    if rig.holds is not None:
        omega = omega * np.minimum(1.0, rig.holds / answer[t])[:, None]
    if lean:
        main = tree_turn[t] * fixed.rise[:, None]
        if rig.ground is not None:
            main = main * np.minimum(1.0, rig.ground / answer)[t][:, None]
        omega = omega + main
    local = rotations(omega[rig.by_depth.order], entries=True)

    # Down the levels: a bone turns about its joint, which its parent carries. In depth order
    # and entry by entry (3, 3, B), each a row of the bones: numpy runs a level's run of bones
    # an order of magnitude faster than stacks of small matrices or scatters.
    bones = rig.by_depth
    turned, joint = np.empty_like(local), np.empty_like(bones.joint)
    roots = slice(0, bones.levels[0].start if bones.levels else local.shape[2])
    turned[:, :, roots], joint[:, roots] = local[:, :, roots], bones.joint[:, roots]
    for rows in bones.levels:
        p = bones.parent[rows]
        above = np.take(turned, p, axis=2)
        turned[:, :, rows] = entry_times(above, local[:, :, rows])
        joint[:, rows] = np.take(joint, p, axis=1) + entry_times(above, bones.reach[:, rows])
    affine = np.empty((3, 4, turned.shape[2]))
    affine[:, :3], affine[:, 3] = turned, joint - entry_times(turned, bones.joint)
    return np.ascontiguousarray(np.take(affine, bones.rank, axis=2).transpose(2, 0, 1), np.float32)


def entry_times(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Matrices entry by entry (3, 3, n) times matrices (3, 3, n) or vectors (3, n), each
    entry a row of the n: times() for that layout, summed in its order (the same bits)."""
    if b.ndim == 2:
        return a[:, 0] * b[0] + a[:, 1] * b[1] + a[:, 2] * b[2]
    return np.stack([a[i, 0] * b[0] + a[i, 1] * b[1] + a[i, 2] * b[2] for i in range(3)])


def ground_reach(mesh, rig: Rig, corner_bones: np.ndarray, height) -> tuple[np.ndarray, np.ndarray]:
    """For `rig`'s trees in their still `mesh` whose corners bones `corner_bones` carry (-1:
    none), over the ground under them, `height(x, z)`, before a vertex could reach it: what
    is already in the ground (the foot) aside, and a leaf's flutter (LEAF_REACH) to spare:

    - float64 (N,): the most each tree's lean (its main bending) may answer the wind
      (response(strength, REF_SPEED, 2), in [0, 1)), its swings answering as much: 1 where
      nothing comes near;
    - float64 (B,): the most each bone's own swing may answer it (bone_holds) beside the
      lean so held, in what room the lean leaves each vertex: a tree held back for its low
      limb keeps its crown's swings."""
    ranges = mesh.object_ranges()[:len(rig.base) + 1]
    tree = np.repeat(np.arange(len(rig.base)), 3 * np.diff(ranges))
    v = mesh.triangles[ranges[0]:ranges[-1]].reshape(-1, 3).astype(np.float64)
    foot = rig.base[tree]
    rise = v[:, 1] - foot[:, 1]
    gap = v[:, 1] - height(v[:, 0], v[:, 2]) - LEAF_REACH
    share = np.clip(rise / rig.height[tree], 0.0, 1.0)
    d = np.linalg.norm(v - foot, axis=1)
    lean, swing = TRUNK_LEAN * LEAN_REACH * share * d, BRANCH_SWING * SWING_REACH * d
    near = np.flatnonzero((gap > 0.0) & (rise > FOOT_HEIGHT))
    most = np.ones(len(rig.base))
    np.minimum.at(most, tree[near], gap[near] / np.maximum(lean[near] + swing[near], 1e-12))
    room = gap[near] - most[tree[near]] * lean[near]
    holds = bone_holds(rig, corner_bones[3 * ranges[0] + near], room / np.maximum(swing[near], 1e-12))
    return most, holds


def card_frames(first: np.ndarray):
    """Leaf cards' frames from each one's first triangle (n, 3, 3) (stalk left, stalk right,
    tip right, as leaf_cards lays them out), as columns (3, n): the stalk (the midpoint of the
    first edge), the unit axes along the blade and across it and the face's normal; and the
    blade's length (n,) and half its width (n,). In columns, a component at a time: numpy
    runs long rows several times faster than rows of 3."""
    corners = np.ascontiguousarray(first.transpose(1, 2, 0))     # (corner, component, n)
    stalk = 0.5 * (corners[0] + corners[1])
    half_width, blade = 0.5 * (corners[1] - corners[0]), corners[2] - corners[1]
    length, width = _norms(blade), _norms(half_width)
    along, across = blade / length, half_width / width
    return stalk, along, across, meshing.cross_columns(across, along), length, width


def _norms(v: np.ndarray) -> np.ndarray:
    """The lengths of the columns of v (3, n)."""
    return np.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])


def flutter_phase(turns: np.ndarray) -> np.ndarray:
    """float32 radians in [0, 2 pi): a flutter's phase from float64 turns, whose whole turns are
    dropped in float64: float32 then keeps it exact enough at any time, and its sines cost half."""
    return (2.0 * np.pi * (turns - np.floor(turns))).astype(np.float32)


def flutter(along, across, face, amplitude, phase, draw):
    """Cards' axes along and across, columns (3, n), after a flap about the axis across and a
    twist about the blade, at their stalks: `amplitude` radians (n,) at `phase` (flutter_phase,
    n), the flap's phase shifted by the card's own uniform `draw` (n,)."""
    twist = amplitude * np.sin(phase)
    flap = 0.5 * amplitude * np.sin(2.0 * phase + np.float32(2.0 * np.pi) * draw)
    cos_flap, sin_flap = np.cos(flap), np.sin(flap)
    along_f = cos_flap * along + sin_flap * face
    face_f = cos_flap * face - sin_flap * along
    return along_f, np.cos(twist) * across + np.sin(twist) * face_f


def turn_columns(turn: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotations `turn` (3, 3, n) (entry by entry, each a row of the n) times columns v (3, n)."""
    return turn[:, 0] * v[0] + turn[:, 1] * v[1] + turn[:, 2] * v[2]


def lay_cards(stalk, along, across, length, width):
    """Cards laid out again from their stalks and unit axes, columns (3, n), lengths and half
    widths (n,), as leaf_cards lays them out: float32 (n, 2, 3, 3) and their normal codes
    (n, 2, 3)."""
    tip = stalk + length * along
    wide = width * across
    corners = {(-1, -1): stalk - wide, (1, -1): stalk + wide, (-1, 1): tip - wide, (1, 1): tip + wide}
    card = np.empty((2, 3, 3, len(length)), np.float32)
    for t in range(2):
        for c in range(3):
            card[t, c] = corners[tuple(int(x) for x in meshing.CARD_CORNERS[t, c])]
    # Laid out as columns, then turned into rows in one copy: faster than writing rows of 3.
    return (np.ascontiguousarray(card.reshape(18, -1).T).reshape(-1, 2, 3, 3),
            meshing.card_codes(along, across))


@dataclass(frozen=True)
class Moment:
    """A rig's pose at one moment, what skinning its still mesh takes (geometry/skin.py):

    bones    float32 (B, 3, 4)  each bone's affine, x' = R x + t
    flutter  float32 (C, 2)     each leaf card's flutter phase (flutter_phase) and amplitude
                                (radians), the cards in Rig.card_order's order
    """

    bones: np.ndarray
    flutter: np.ndarray


def moment(rig: Rig, wind: Wind, time: float, lean: bool = True) -> Moment:
    """`rig`'s trees posed in `wind` at `time` seconds, as bones and flutter. With `lean` False
    (bone_poses), without the main bending, in the wind's mean strength on the plain clock: a
    prototype's variant, whose instances lean and feel the gusts each where it stands
    (instance_leans)."""
    if lean:
        strength, clock = gust_field(rig.gusts, rig.base, wind, time)
    else:
        strength, clock = np.full(len(rig.base), wind.speed), np.full(len(rig.base), time)
    bones = bone_poses(rig, wind, strength, clock, lean)
    # Flutter's amplitude and clock are the tree's.
    share = ((0.5 + wind.turbulence) * response(strength, LEAF_SPEED, 2.0)).astype(np.float32)
    cards = rig.cards
    flutter = np.empty((rig.n_cards, 2), np.float32)
    flutter[:, 0] = flutter_phase(cards.pace * (clock[cards.tree] if lean else np.float64(time)) + cards.phase)
    flutter[:, 1] = (share[cards.tree] if lean else share[0]) * cards.limit
    return Moment(bones, flutter)


def skin_of(mesh, rig: Rig) -> Skin:
    """The Skin of `rig`'s still `mesh`: its bark corners' bones, its cards' frames and bones."""
    n = len(mesh.triangles)
    bones = np.full((n, 3), -1, np.int32)
    for bark in rig.bark:
        corners = band_corners(bark.parity, bark.lo, bark.hi, bark.segments)
        places = 3 * bark.first[:, None] + np.arange(6 * bark.segments)
        bones.reshape(-1)[places] = bark.bone[corners // bark.segments]
    card_row = np.empty(rig.n_cards, np.int32)
    frames = np.empty((rig.n_cards, CARD_FRAME), np.float32)
    card_bone = np.empty(rig.n_cards, np.int32)
    for group, at in zip(rig.leaves, rig.card_order):
        card_row[at] = rows = group.cards().ravel()
        stalk, along, across, _, length, width = card_frames(mesh.triangles[rows])
        frames[at] = np.column_stack((stalk.T, along.T, across.T, length, width,
                                      group.draws.reshape(-1, 2)[:, 0]))
        card_bone[at] = np.repeat(group.bone, group.draws.shape[1])
    return Skin(mesh.triangles, mesh.vertex_normals(), bones, card_row, frames, card_bone)


def pose(mesh, rig: Rig, wind: Wind, time: float, lean: bool = True):
    """The still `mesh` of `rig`'s trees (unique ones, or prototypes side by side) posed in
    `wind` at `time` seconds (moment): the same triangles in the same order, moved (what
    follows the trees, the ground, stays), the leaves' shading normals turned with them; the
    bark keeps its still normals (its turns are a few degrees). With `lean` False, a
    prototype's variant (moment)."""
    return skinned(mesh, rig, moment(rig, wind, time, lean))


def skinned(mesh, rig: Rig, now: Moment):
    """The still `mesh` of `rig`'s trees posed by the bones and flutter of a Moment, in numpy:
    kernels/skin.cl does the same on the device (geometry/skin.py)."""
    # The leaves take the bones in columns, entry by entry (turn_columns).
    bone_turns = np.ascontiguousarray(now.bones[:, :, :3].reshape(-1, 9).T)
    bone_offsets = np.ascontiguousarray(now.bones[:, :, 3].T)
    turned_items = items(np.ascontiguousarray(now.bones[:, :, :3]))
    offset_items = items(np.ascontiguousarray(now.bones[:, :, 3]))
    still = mesh.triangles
    triangles = meshing.aligned_empty(still.shape, np.float32)
    normals = mesh.normals.copy()
    still_rows, triangle_rows, normal_rows = items(still), items(triangles), items(normals)
    still_vertices = items(still.reshape(-1, 3))
    ranges = mesh.object_ranges()
    ground = slice(ranges[len(rig.base)], None)     # what follows the trees stays
    triangles[ground] = still[ground]

    def leaves(group: Leaves, cards: slice, at: slice):
        """Each card flaps and twists at its stalk, then moves with its twig. Card by card:
        numpy runs rows of twigs by cards slower. `cards` are the group's in the moment's
        card order."""
        rows = group.cards(at).ravel()
        n = group.draws.shape[1]
        bone = np.repeat(group.bone[at], n)
        mine = slice(cards.start + n * at.start, cards.start + n * min(at.stop, len(group.first)))
        stalk, along, across, face, length, width = card_frames(
            still_rows[rows].view(np.float32).reshape(-1, 3, 3))
        phase, amplitude = now.flutter[mine, 0], now.flutter[mine, 1]
        along, across = flutter(along, across, face, amplitude, phase, group.draws[at].reshape(-1, 2)[:, 0])
        turn = bone_turns[:, bone].reshape(3, 3, -1)
        along, across = turn_columns(turn, along), turn_columns(turn, across)
        stalk = turn_columns(turn, stalk) + bone_offsets[:, bone]
        card, codes = lay_cards(stalk, along, across, length, width)
        span = rows[:, None] + np.arange(2)
        triangle_rows[span] = items(card.reshape(-1, 3, 3)).reshape(span.shape)
        normal_rows[span] = items(codes.reshape(-1, 3)).reshape(span.shape)

    # Bark: each ring's vertices move with its bone, then the bands take theirs.
    rings = [np.empty((len(bark.corner), 3), np.float32) for bark in rig.bark]

    def ring_vertices(bark: Bark, out: np.ndarray, at: slice):
        corner = bark.corner.reshape(-1, bark.segments)[at]
        vertices = still_vertices[corner].view(np.float32).reshape(corner.shape + (3,))
        bone = bark.bone[at]
        out.reshape(-1, bark.segments, 3)[at] = move(
            vertices, turned_items[bone].view(np.float32).reshape(-1, 3, 3),
            offset_items[bone].view(np.float32).reshape(-1, 3))

    def bands(bark: Bark, vertices: np.ndarray, at: slice):
        corners = band_corners(bark.parity[at], bark.lo[at], bark.hi[at], bark.segments)
        rows = bark.first[at, None] + np.arange(2 * bark.segments)
        corner = items(vertices)[corners].reshape(-1, 3)        # a triangle's three a row
        triangle_rows[rows] = corner.view(triangle_rows.dtype).reshape(rows.shape)

    # In batches of about POSE_BATCH triangles, side by side on the cores (numpy lets go of
    # the GIL in its loops); each writes rows of its own.
    jobs = [functools.partial(leaves, group, cards, at) for group, cards in zip(rig.leaves, rig.card_order)
            for at in _batches(len(group.first), 2 * group.draws.shape[1])]
    jobs += [functools.partial(ring_vertices, bark, out, at) for bark, out in zip(rig.bark, rings)
             for at in _batches(len(bark.bone), bark.segments)]
    later = [functools.partial(bands, bark, out, at) for bark, out in zip(rig.bark, rings)
             for at in _batches(len(bark.first), 2 * bark.segments)]
    with ThreadPoolExecutor(os.cpu_count() or 1) as pool:
        for batch in (jobs, later):     # the rings' vertices before the bands that take them
            for _ in pool.map(lambda job: job(), batch):
                pass
        spheres = meshing.bounding_spheres(triangles, ranges, pool)
    return dataclasses.replace(mesh, triangles=triangles, normals=normals, spheres=spheres)


def moment_of(keys: np.ndarray, path: int, count) -> np.ndarray:
    """intp (N,): the posed moment (of `count`, one or one per instance) each instance of keys
    (N,) takes, the same at every time; `path` keeps one kind of instance's draws apart from
    another's."""
    path = np.full(len(keys), path, np.uint64)
    u = hash_uniform(branch_keys(keys, path, salt=SALT_WIND_MOMENTS), 1)[:, 0]
    return np.minimum((u * count).astype(np.intp), count - 1)


def skirt(mesh, base: np.ndarray) -> np.ndarray:
    """intp: the vertices (of mesh.triangles' corners) of a tree standing at `base` that may
    limit its lean as a whole (clearance): FOOT_HEIGHT or more over its foot and seen from it
    less than SKIRT above the plane of its foot. A tree's posed moments keep them near: their
    detail bending turns each branch a fraction of SKIRT."""
    v = mesh.triangles.reshape(-1, 3).astype(np.float64) - base
    return np.flatnonzero((v[:, 1] > FOOT_HEIGHT)
                          & (np.arctan2(v[:, 1], np.hypot(v[:, 0], v[:, 2])) < SKIRT))


def clearance(vertices: np.ndarray, base: np.ndarray) -> float:
    """Radians, at most SKIRT: how far a tree whose foot is at `base` may lean as a whole before
    one of `vertices` (its skirt's, (K, 3), as posed) dips under the plane of its foot: the
    shallowest one stands above it, seen from the foot. Turned and scaled, a tree keeps it."""
    v = vertices.astype(np.float64) - base
    return float(min(SKIRT, np.arctan2(v[:, 1], np.hypot(v[:, 0], v[:, 2])).min(initial=SKIRT)))


def low_points(mesh, base: np.ndarray) -> np.ndarray:
    """intp (K,): the vertices (of mesh.triangles' corners) of a tree (a Mesh whose foot is at
    `base`) that first near the ground round it as it leans or swings, on flat ground or a
    slope: in each of LOW_SECTORS directions round the foot, the LOW_POINTS seen lowest from
    it and the LOW_POINTS farthest out, FOOT_HEIGHT or more over it."""
    v = mesh.triangles.reshape(-1, 3).astype(np.float64)
    d = v - base
    keep = np.flatnonzero(d[:, 1] > FOOT_HEIGHT)
    d = d[keep]
    out = np.hypot(d[:, 0], d[:, 2])
    sector = ((np.arctan2(d[:, 2], d[:, 0]) / (2.0 * np.pi) + 0.5) * LOW_SECTORS).astype(np.intp) % LOW_SECTORS
    chosen = np.zeros(len(d), bool)
    for key in (np.arctan2(d[:, 1], out), -out):
        order = np.lexsort((key, sector))        # by sector, then by the key
        ranked = sector[order]
        chosen[order[np.arange(len(order)) - np.searchsorted(ranked, ranked) < LOW_POINTS]] = True
    return keep[chosen]


def ground_holds(points: np.ndarray, transforms: np.ndarray, base: np.ndarray,
                 ground) -> tuple[np.ndarray, np.ndarray]:
    """For each instance (transforms (N, 3, 4) of a prototype whose foot is at `base` (3,) and
    whose low_points stand at `points` (K, 3)) on the ground `ground(x, z)` -> (heights,
    slopes in degrees), before a point could reach the ground under it:

    - float64 (N,): how far it may lean as a whole, turned about its foot: a turn of t drops
      a point r from the foot across about t r, and moves it t y over the slope (y its height
      over the foot); at most SKIRT;
    - float64 (N, K): how far the swings that carry each point may answer the wind
      (response(strength, REF_SPEED, 2)), a point moving up to BRANCH_SWING SWING_REACH d (d
      from the foot) any way, over the slope too, in SWING_SHARE of its height over the
      ground less a leaf's flutter (LEAF_REACH); at most 1.

    Points already in the ground aside, and for the swings those within a leaf's flutter of it."""
    m = transforms.astype(np.float64)
    n = len(m)
    world = (m[:, :, :3].reshape(3 * n, 3) @ points.T).reshape(n, 3, -1).transpose(0, 2, 1) + m[:, None, :, 3]
    foot = m[:, :, :3] @ base + m[:, :, 3]
    height, slope = ground(world[..., 0].ravel(), world[..., 2].ravel())
    gap = world[..., 1] - height.reshape(world.shape[:2])
    d = world - foot[:, None]
    across = np.tan(np.radians(slope)).reshape(gap.shape)
    reach = np.hypot(d[..., 0], d[..., 2]) + across * np.abs(d[..., 1])
    lean = np.where(gap > 0.0, gap / np.maximum(reach, 1e-12), SKIRT)
    room = SWING_SHARE * gap - LEAF_REACH
    moves = BRANCH_SWING * SWING_REACH * np.linalg.norm(d, axis=2) * (1.0 + across)
    swing = np.where(room > 0.0, room / np.maximum(moves, 1e-12), 1.0)
    return np.minimum(SKIRT, lean.min(axis=1, initial=SKIRT)), np.minimum(1.0, swing)


def bone_holds(rig: "Rig", corner_bones: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """float64 (B,): the most each of `rig`'s bones' own swing may answer the wind, where the
    corners that bones `corner_bones` (K,) carry (-1: none) may answer at most `limits` (K,):
    a bone carries its own corners and its children's."""
    holds = np.ones(len(rig.parent))
    carried = corner_bones >= 0
    np.minimum.at(holds, corner_bones[carried], limits[carried])
    for rows in reversed(rig.levels[1:]):       # tips first: a bone's before its parent's
        np.minimum.at(holds, rig.parent[rows], holds[rows])
    return holds


def instance_leans(transforms: np.ndarray, base: np.ndarray, height: np.ndarray,
                   clearances: np.ndarray, keys: np.ndarray, waves: np.ndarray, wind: Wind,
                   time: float) -> np.ndarray:
    """float64 (N, 3, 4): instanced trees' transforms (N, 3, 4) with each tree leaned as a
    whole about its foot (its prototype's `base` (N, 3), through its transform): the main
    bending, as a turn per instance, RIGID_SHARE of the bend's at its top, in the gusts of
    `waves` (Rig.gusts) and on the clock where it stands, with its oscillator drawn from its
    key (N,). `height` (N,) is its prototype's; the turn stops short of `clearances` (N,)
    (clearance) as it nears them, so that nothing above its foot dips under the plane of its
    foot, and a tree held back still sways."""
    m = transforms.astype(np.float64)
    a, b = m[:, :, :3], m[:, :, 3]
    foot = times(a, base) + b
    strength, clock = gust_field(waves, foot, wind, time)
    draws = hash_uniform(branch_keys(keys, np.zeros(len(keys), np.uint64), salt=SALT_WIND), 3)
    turn, _ = tree_turns(wind, strength, clock, height * np.cbrt(np.linalg.det(a)), draws)
    turn *= RIGID_SHARE
    angle = np.sqrt(np.sum(turn * turn, axis=1))
    limit = CLEARANCE_SHARE * np.maximum(clearances, 0.0)
    turn *= (limit * np.tanh(angle / np.maximum(limit, 1e-12)) / np.maximum(angle, 1e-12))[:, None]
    r = rotations(turn)
    out = np.empty_like(m)
    out[:, :, :3] = times(r, a)
    out[:, :, 3] = times(r, b - foot) + foot
    return out


def pose_cards(mesh, key: int, wind: Wind, time: float):
    """A Mesh of leaf cards alone (a plant of the ground cover) posed in `wind` at `time`: each
    card flaps and twists at its stalk (its foot) as a leaf flutters, slower (COVER_HZ), its
    tip moving COVER_REACH at most, in the wind's mean strength; its cards' paces and phases
    from `key`."""
    n = len(mesh.triangles) // 2
    keys = branch_keys(np.full(n, key, np.uint64), np.arange(n, dtype=np.uint64), salt=SALT_WIND_LEAVES)
    draws = hash_uniform(keys, 2, np.float32)
    stalk, along, across, face, length, width = card_frames(mesh.triangles[0::2])
    share = np.float32((0.5 + wind.turbulence) * response(wind.speed, LEAF_SPEED, 2.0))
    amplitude = share * np.minimum(LEAF_FLUTTER, COVER_REACH / np.maximum(length, 1e-6))
    turns = COVER_HZ * (0.7 + 0.6 * draws[:, 0]) * time + draws[:, 1]
    along, across = flutter(along, across, face, amplitude, flutter_phase(turns), draws[:, 0])
    card, codes = lay_cards(stalk, along, across, length, width)
    triangles = card.reshape(-1, 3, 3)
    return dataclasses.replace(mesh, triangles=triangles, normals=codes.reshape(-1, 3),
                               spheres=meshing.bounding_spheres(triangles, np.array([0, len(triangles)])))


def items(a: np.ndarray) -> np.ndarray:
    """A C-contiguous array's rows (its first axis) as single opaque items, a view: numpy
    gathers and scatters those several times faster than rows of a few numbers. `.view` of
    the gathered items as the dtype gives the numbers back."""
    a = a.reshape(len(a), -1)
    return a.view(np.dtype((np.void, a.itemsize * a.shape[1]))).reshape(len(a))


def _batches(count: int, per_unit: int) -> list[slice]:
    step = max(1, POSE_BATCH // per_unit)
    return [slice(a, a + step) for a in range(0, count, step)]


def _within(objects: np.ndarray) -> np.ndarray:
    """Each entry's number among the entries of its object, for objects sorted ascending."""
    first = np.searchsorted(objects, objects, side="left")
    return np.arange(len(objects)) - first
