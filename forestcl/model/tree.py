"""The growth model over struct-of-arrays branches.

All branches of all trees of a forest live in one `Branches` table, so a growth
step walks every tree at once, level by level, with numpy: the feed pass goes
down from the roots one depth at a time, then every leaf that grew past its
split length splits.

The paper's model ("Visualization of forested terrain"; see docs/architecture.md): a
leaf branch given feed f grows its length by cbrt(f), spends cbrt(f)*area of the feed,
and thickens by the rest over its length; an inner branch keeps
k = (A.area + B.area) / (A.area + B.area + area) of the feed to thicken itself (the
pipe model), and passes f*(1-k) on, ratio to child A and 1-ratio to child B, unless it
fell below 1e-5.

Not in the paper, and off by default, three rules grow a conifer: apical dominance
(the leader keeps less feed for thickening and passes more up), phyllotaxis (each
split's plane turns by a fixed angle) and whorls (the leader splits several times at
one point, through joints of no length).

Randomness is a counter-based hash of (tree key, branch path), not a stream, so a
tree's shape depends only on its key and parameters: the same whether it is
grown alone or with a thousand others, and bit for bit the same on every run.

Imports hashing and geometry.mesh (its vector helpers); nothing from trace/ or app/.
"""

from __future__ import annotations

import numpy as np

from ..geometry.mesh import orthonormal_basis, unit_rows
from ..hashing import SALT_PHYLLOTAXIS, SALT_SPLIT, branch_keys, hash_uniform

EARLY_EXIT_FEED = 1e-5
ROOT_AREA = 0.1  # the area every new branch starts with

class Branches:
    """Every branch of every tree, one row each (struct of arrays).

    tree      intp    the tree the branch belongs to
    parent    intp    parent row, -1 for a root
    child     intp    row of child A (child B is child + 1), -1 for a leaf
    depth     intp    0 at the root
    path      uint64  the branch's path from the root (root 1, A = 2p, B = 2p + 1)
    order     intp    branch order: 0 on the leader (the root and its chain of A children),
                      a B child's is its parent's + 1
    length    float64 growth units (scaled by length_scale when meshed)
    area      float64 cross-section; radius = sqrt(area / pi)
    direction float64 (n, 3) unit vectors

    A child's row is always after its parent's, and rows are never reordered. The
    index fields are intp because numpy gathers through int32 indices more slowly (it
    converts them to intp first).
    """

    _FIELDS = (("tree", np.intp, ()), ("parent", np.intp, ()), ("child", np.intp, ()),
               ("depth", np.intp, ()), ("path", np.uint64, ()), ("order", np.intp, ()),
               ("length", np.float64, ()), ("area", np.float64, ()), ("direction", np.float64, (3,)))

    def __init__(self, n_trees: int, capacity: int = 0):
        capacity = max(capacity, 2 * n_trees, 16)
        for name, dtype, shape in self._FIELDS:
            setattr(self, "_" + name, np.zeros((capacity,) + shape, dtype=dtype))
        self.size = 0
        self.n_trees = n_trees
        rows = self._append(n_trees)
        self._tree[rows] = np.arange(n_trees)
        self._parent[rows] = -1
        self._path[rows] = 1
        self._area[rows] = ROOT_AREA
        self._direction[rows] = (0.0, 1.0, 0.0)
        self.roots = rows.copy()
        self.inner_levels: list[np.ndarray] = []  # rows with children, one array per depth

    def _append(self, count: int) -> np.ndarray:
        need = self.size + count
        if need > len(self._tree):
            capacity = max(need, 2 * len(self._tree))
            for name, dtype, shape in self._FIELDS:
                old = getattr(self, "_" + name)
                new = np.zeros((capacity,) + shape, dtype=dtype)
                new[: self.size] = old[: self.size]
                setattr(self, "_" + name, new)
        rows = np.arange(self.size, need)
        self._child[rows] = -1
        self.size = need
        return rows

    def __len__(self) -> int:
        return self.size

    # Views of the live rows; writes go through to the table.
    tree = property(lambda self: self._tree[: self.size])
    parent = property(lambda self: self._parent[: self.size])
    child = property(lambda self: self._child[: self.size])
    depth = property(lambda self: self._depth[: self.size])
    path = property(lambda self: self._path[: self.size])
    order = property(lambda self: self._order[: self.size])
    length = property(lambda self: self._length[: self.size])
    area = property(lambda self: self._area[: self.size])
    direction = property(lambda self: self._direction[: self.size])

    @property
    def is_leaf(self) -> np.ndarray:
        return self.child < 0

    @property
    def radius(self) -> np.ndarray:
        return np.sqrt(self.area / np.pi)

    def starts(self, base: np.ndarray, length_scale: np.ndarray) -> np.ndarray:
        """Start point of every branch: its tree's base plus its ancestors' scaled lengths.

        base float (n_trees, 3); length_scale float (n_trees,). Parents precede children,
        so one pass over the depth levels suffices.
        """
        start = np.empty((self.size, 3))
        start[self.roots] = base
        tip = self.direction * (self.length * length_scale[self.tree])[:, None]
        for rows in self.levels()[1:]:
            p = self.parent[rows]
            start[rows] = start[p] + tip[p]
        return start

    def add_inner(self, rows: np.ndarray) -> None:
        """Record that `rows` (former leaves) now have children."""
        depth = self._depth[rows]
        for d in np.unique(depth):
            if d == len(self.inner_levels):
                self.inner_levels.append(np.empty(0, dtype=np.intp))
            self.inner_levels[d] = np.concatenate((self.inner_levels[d], rows[depth == d]))

    def levels(self) -> list[np.ndarray]:
        """Rows grouped by depth, each group ascending."""
        order = np.argsort(self.depth, kind="stable")
        counts = np.bincount(self.depth)
        return np.split(order, np.cumsum(counts)[:-1])


class TreeTraits:
    """Per-tree growth parameters as arrays (trees in a forest may be jittered).

    `phyllotaxis` is in degrees, as in TreeParams."""

    def __init__(self, keys, ratio, spread, split_size, split_decay, directedness, local_depth,
                 tropism=0.0, apical_dominance=0.0, phyllotaxis=0.0, whorl_size=1):
        self.keys = np.asarray(keys, dtype=np.uint64)
        n = len(self.keys)
        self.ratio = np.broadcast_to(np.asarray(ratio, dtype=np.float64), (n,))
        self.spread = np.broadcast_to(np.asarray(spread, dtype=np.float64), (n,))
        self.split_size = np.broadcast_to(np.asarray(split_size, dtype=np.float64), (n,))
        self.split_decay = float(split_decay)
        self.directedness = float(directedness)
        self.local_depth = int(local_depth)
        self.tropism = float(tropism)
        self.apical_dominance = float(apical_dominance)
        self.phyllotaxis = np.radians(float(phyllotaxis))
        self.whorl_size = int(whorl_size)


def grow(branches: Branches, traits: TreeTraits, feed: np.ndarray, steps: int) -> None:
    """Feed every root `feed` (scalar or per tree) `steps` times, splitting as the model says."""
    feed = np.broadcast_to(np.asarray(feed, dtype=np.float64), (branches.n_trees,))
    for _ in range(steps):
        grow_step(branches, traits, feed)


def grow_step(b: Branches, traits: TreeTraits, feed: np.ndarray) -> None:
    """One growth step for every tree: the feed pass down the levels, then the splits.

    Every k of a step reads areas from before the step (a branch is thickened after
    its parent read it and before its children are visited), so the pass only has to
    walk the inner branches level by level to carry the feed down; the leaves are
    then grown all at once.
    """
    area, length, child = b.area, b.length, b.child
    f = np.zeros(b.size)  # stays 0 where the feed never arrives (feed is > 0 where it does)
    f[b.roots] = feed

    # Inner branches keep the pipe-model share k and pass the rest on.
    for ir in b.inner_levels:
        a = child[ir]
        children_area = area[a] + area[a + 1]
        own = area[ir]
        k = children_area / (children_area + own)
        if traits.apical_dominance:
            # Not in the paper: the leader keeps less than the pipe model's share, so the
            # feed reaches its tip through many whorls and it outgrows the side branches.
            k[b._order[ir] == 0] *= 1.0 - traits.apical_dominance
        fi = f[ir]
        span = length[ir]
        if traits.whorl_size > 1:
            # A whorl's joints have no length: they keep no feed and are as thick as the
            # branches they carry together, the pipe model's end state.
            joint = span == 0.0
            k[joint] = 0.0
            own = np.where(joint, children_area, own)
            span = np.where(joint, 1.0, span)
        area[ir] = own + k * fi / span  # unreached branches have fi = 0: unchanged
        fi = fi * (1.0 - k)
        fi[fi < EARLY_EXIT_FEED] = 0.0
        r = traits.ratio[b._tree[a]]
        f[a], f[a + 1] = fi * r, fi * (1.0 - r)

    # Leaf branches lengthen, spend feed on that, and thicken with what is left.
    lr = np.flatnonzero((f > 0.0) & (child < 0))
    lf = f[lr]
    grow_len = np.cbrt(lf)
    grown = length[lr] + grow_len
    lf = lf - grow_len * area[lr]
    length[lr] = grown
    area[lr] += lf / grown
    split_at = traits.split_size[b._tree[lr]] * np.exp(-traits.split_decay * b._depth[lr])
    splitting = lr[grown > split_at]
    while splitting.size:
        buds = split(b, traits, splitting)
        # Not in the paper: with whorls, the leader's new bud splits again at once, with no
        # length, until whorl_size side branches leave from one point; then a full internode
        # grows.
        splitting = buds[(b._order[buds] == 0) & (b._depth[buds] % traits.whorl_size != 0)]


def leaf_density(b: Branches, traits: TreeTraits, rows: np.ndarray, noise: np.ndarray) -> np.ndarray:
    """The direction D in which each splitting branch's children should lean.

    Climb local_depth + 1 ancestors (not past the root) summing length*direction
    (rel); take the ratio-weighted sum of length*direction over that ancestor's
    subtree (where the leaves are, relative to it); D blends the direction from the
    branch to there with noise. At the root D is the noise alone.
    """
    anc = rows.copy()
    rel = np.zeros((rows.size, 3))
    for _ in range(traits.local_depth + 1):
        up = b._depth[anc] > 0
        rel[up] += b._length[anc[up], None] * b._direction[anc[up]]
        anc[up] = b._parent[anc[up]]

    # Weighted subtree sums: expand every ancestor's subtree level by level.
    owner = np.arange(rows.size)
    node = anc
    weight = np.ones(rows.size)
    centre = np.zeros((rows.size, 3))
    while node.size:
        contrib = (weight * b._length[node])[:, None] * b._direction[node]
        for axis in range(3):
            centre[:, axis] += np.bincount(owner, contrib[:, axis], minlength=rows.size)
        child = b._child[node]
        inner = child >= 0
        owner, node, weight, child = owner[inner], node[inner], weight[inner], child[inner]
        r = traits.ratio[b._tree[node]]
        owner = np.concatenate((owner, owner))
        weight = np.concatenate((weight * r, weight * (1.0 - r)))
        node = np.concatenate((child, child + 1))

    towards, _ = unit_rows(centre - rel)
    density = traits.directedness * towards + (1.0 - traits.directedness) * noise
    at_root = b._depth[rows] == 0
    density[at_root] = noise[at_root]
    return density


def split(b: Branches, traits: TreeTraits, rows: np.ndarray) -> np.ndarray:
    """Give each leaf in `rows` two children, leaning away from each other around D; the rows
    of the A children."""
    tree = b._tree[rows]
    rnd = hash_uniform(branch_keys(traits.keys[tree], b._path[rows], salt=SALT_SPLIT), 4)
    noise = rnd[:, :3] - 0.5

    direction = b._direction[rows]
    if traits.phyllotaxis:
        # B leans against the push: no random flip, so the side branches stay on the spiral.
        lean = -phyllotaxis_normal(b, traits, rows)
    else:
        density = leaf_density(b, traits, rows, noise)
        normal, ok = unit_rows(np.cross(direction, density))
        if not ok.all():
            # D parallel to the branch: any perpendicular will do; take one from the noise.
            fallback, _ = unit_rows(np.cross(direction[~ok], noise[~ok] + (1e-3, 0.0, 0.0)))
            normal[~ok] = fallback
        lean = np.where(rnd[:, 3] < 0.5, 1.0, -1.0)[:, None] * normal
    ratio = traits.ratio[tree][:, None]
    push = traits.spread[tree][:, None] * lean
    # mix(a, b, t) = a (1 - t) + b t; the heavier child A stays closer to the parent.
    dir_a, _ = unit_rows(push * (1.0 - ratio) + direction * ratio)
    dir_b, _ = unit_rows(-push * ratio + direction * (1.0 - ratio))
    if traits.tropism:
        # Not in the paper's model: bend new branches towards the light, which keeps a
        # conifer's leader straight. Zero, the default, leaves the model as it is.
        lift = np.array([0.0, traits.tropism, 0.0])
        dir_a, _ = unit_rows(dir_a + lift)
        dir_b, _ = unit_rows(dir_b + lift)

    new = b._append(2 * rows.size)
    a, bb = new[0::2], new[1::2]
    b._child[rows] = a
    b.add_inner(rows)
    for kids, dirs, bit in ((a, dir_a, 0), (bb, dir_b, 1)):
        b._tree[kids] = tree
        b._order[kids] = b._order[rows] + bit
        b._parent[kids] = rows
        b._depth[kids] = b._depth[rows] + 1
        with np.errstate(over="ignore"):
            b._path[kids] = b._path[rows] * np.uint64(2) + np.uint64(bit)
        b._length[kids] = 0.0
        b._area[kids] = ROOT_AREA
        b._direction[kids] = dirs
    return a


def phyllotaxis_normal(b: Branches, traits: TreeTraits, rows: np.ndarray) -> np.ndarray:
    """The split plane's normal turned `phyllotaxis` further about the branch at each depth.

    Not in the paper, which leans children by leaf density and noise: along the leader this
    sets successive side branches on a spiral (137.5 degrees, the golden angle, spreads them
    evenly), as a conifer's are. The turn starts at an angle of the tree's own.
    """
    tree = b._tree[rows]
    start = 2.0 * np.pi * hash_uniform(branch_keys(traits.keys[tree], np.zeros(rows.size, np.uint64),
                                                   salt=SALT_PHYLLOTAXIS), 1)[:, 0]
    angle = start + traits.phyllotaxis * b._depth[rows]
    u, v = orthonormal_basis(b._direction[rows])
    return np.cos(angle)[:, None] * u + np.sin(angle)[:, None] * v
