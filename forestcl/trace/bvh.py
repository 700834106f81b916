"""Bounding volume hierarchy: a binned-SAH build in vectorised numpy, flattened for the kernels.

The build splits every node of one tree level at once (no Python loop over nodes), so large
scenes build in seconds. The binary tree is then collapsed into an 8-wide
BVH (Embree's "BVH8"): each node holds the boxes of up to eight children in
structure-of-arrays form, so the kernel tests all eight with one float8 slab test. Leaves
hold up to LEAF_SIZE triangles in as many "triangle4" blocks as they fill (structure of
arrays, four triangles a block), which the kernel tests two at a time. Nodes and blocks are
stored in depth-first order.

Imports numpy and layout.py alone: no OpenCL, nothing above trace/.
"""

from __future__ import annotations

from contextlib import nullcontext
from dataclasses import dataclass

import numpy as np

from .layout import BLOCK_PRIM_ROW, BLOCK_ROWS, BLOCK_WIDTH, LEAF_COUNT_BITS, LEAF_SIZE, \
    NODE_CHILD_ROW, NODE_ROWS, NODE_WIDTH, STACK_SIZE

TEST_WIDTH = 2 * BLOCK_WIDTH    # triangles the kernel tests at once (float8): the SAH's leaf cost
N_BINS = 16          # SAH bins per axis


@dataclass(frozen=True)
class TriangleBlocks:
    """Triangles in groups of BLOCK_WIDTH, laid out for the kernels' triangle4 test.

    packed  float32 (B, BLOCK_ROWS, BLOCK_WIDTH)  rows v0.xyz, v1.xyz, v2.xyz, one lane per triangle,
                                          then each lane's triangle index in the input (int32
                                          bits, -1 for padding), next to its vertices
    Padding lanes are zero-area (all vertices 0), which the watertight test never hits.
    """

    packed: np.ndarray

    @property
    def vertices(self) -> np.ndarray:
        """float32 (B, 9, BLOCK_WIDTH), a view."""
        return self.packed[:, :BLOCK_PRIM_ROW]

    @property
    def prims(self) -> np.ndarray:
        """int32 (B, BLOCK_WIDTH), a view: writes go through."""
        return self.packed[:, BLOCK_PRIM_ROW].view(np.int32)

    @classmethod
    def from_groups(cls, triangles: np.ndarray, order: np.ndarray, starts: np.ndarray,
                    counts: np.ndarray) -> "TriangleBlocks":
        """Leaf g holds triangles order[starts[g] : starts[g] + counts[g]] (counts <= LEAF_SIZE),
        lane by lane, in its leaf_layout blocks, one leaf after another."""
        counts = np.asarray(counts, np.int64)
        first, n_blocks = leaf_layout(counts)
        packed = np.zeros((int(n_blocks.sum()), BLOCK_ROWS, BLOCK_WIDTH), np.float32)
        prims = packed[:, BLOCK_PRIM_ROW].view(np.int32)
        prims[:] = -1
        leaf = np.repeat(np.arange(len(counts)), counts)
        lane = np.arange(len(leaf)) - np.repeat(np.cumsum(counts) - counts, counts)
        prims[first[leaf] + lane // BLOCK_WIDTH, lane % BLOCK_WIDTH] = \
            order[np.repeat(starts, counts) + lane]
        used = prims >= 0
        flat = triangles.reshape(-1, 9)
        for k in range(BLOCK_WIDTH):   # a lane at a time keeps the gathered copy a quarter of the whole
            rows = np.flatnonzero(used[:, k])
            packed[rows, :BLOCK_PRIM_ROW, k] = flat[prims[rows, k]]
        return cls(packed)


@dataclass(frozen=True)
class BVH:
    """8-wide BVHs in the arrays the kernels read: one per group of triangles, built together.

    bounds    float32 (N, 6, NODE_WIDTH)  lo.x, hi.x, lo.y, hi.y, lo.z, hi.z of each child box;
                                          an empty slot has lo = +inf, hi = -inf, never hit
    children  int32   (N, NODE_WIDTH)     >= 0: an inner node; < 0: a leaf, ~child = its first
                                          block << LEAF_COUNT_BITS | its blocks - 1 (leaf_links)
    blocks    TriangleBlocks              the leaves; prims are indices into the input
    depth     int                         levels of nodes of the deepest tree, its root's included
    roots     int32   (G,)                each group's root node (node 0 for a single tree)
    """

    bounds: np.ndarray
    children: np.ndarray
    blocks: TriangleBlocks
    depth: int
    roots: np.ndarray

    @classmethod
    def build(cls, triangles: np.ndarray, ranges: np.ndarray | None = None) -> "BVH":
        """One tree over all triangles, or one per group: triangles ranges[g] .. ranges[g + 1] - 1
        form group g (ranges int (G + 1,), ascending). Groups are built in one batch, level by
        level, as if each were alone; an empty group gets a root that nothing hits."""
        triangles = np.ascontiguousarray(triangles, dtype=np.float32)
        ranges = np.array([0, len(triangles)]) if ranges is None else np.asarray(ranges, np.int64)
        n_groups = len(ranges) - 1
        group = np.repeat(np.arange(n_groups), np.diff(ranges))
        v0, v1, v2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
        tri_lo = np.minimum(np.minimum(v0, v1), v2)
        tri_hi = np.maximum(np.maximum(v0, v1), v2)
        tree, members, leaf_of = _build_binary(tri_lo, tri_hi, LEAF_SIZE, TEST_WIDTH,
                                               group, n_groups)
        bounds, children, depth, leaf_order, roots = _collapse(tree, n_groups)
        counts = np.bincount(leaf_of, minlength=tree.n_leaves)
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        order = members[np.argsort(leaf_of, kind="stable")]
        sizes = counts[leaf_order]
        # No triangle at all: one padding block keeps the buffers non-empty.
        blocks = TriangleBlocks.from_groups(triangles, order, starts[leaf_order], sizes) \
            if len(sizes) else TriangleBlocks.from_groups(triangles, order, [0], [0])
        return cls(bounds, leaf_links(bounds, children, sizes), blocks, depth, roots)

    @classmethod
    def bottom_up(cls, triangles: np.ndarray) -> "BVH":
        """A tree built bottom-up over triangles that already follow a space-filling curve (a
        terrain's cells in Z order; Mesh.bottom_up_objects, Layout.bottom_up): leaves of
        TEST_WIDTH consecutive triangles, then nodes of NODE_WIDTH consecutive children, level
        by level up to the root. No sort and no SAH, so it is many times faster than build(),
        and as good where the order is spatial."""
        triangles = np.ascontiguousarray(triangles, dtype=np.float32)
        n = len(triangles)
        if not n:
            return cls.build(triangles)
        n_leaves = -(-n // TEST_WIDTH)
        starts = TEST_WIDTH * np.arange(n_leaves)
        sizes = np.minimum(TEST_WIDTH, n - starts)
        lo = np.full((n_leaves * TEST_WIDTH, 3), np.inf, np.float32)
        hi = np.full((n_leaves * TEST_WIDTH, 3), -np.inf, np.float32)
        lo[:n], hi[:n] = triangles.min(axis=1), triangles.max(axis=1)
        lo = lo.reshape(n_leaves, TEST_WIDTH, 3).min(axis=1)
        hi = hi.reshape(n_leaves, TEST_WIDTH, 3).max(axis=1)
        codes = ~np.arange(n_leaves)            # the level below: leaves
        levels = []                             # bottom-up: (bounds, children with local codes)
        while True:
            k = len(codes)
            m = -(-k // NODE_WIDTH)
            pad = m * NODE_WIDTH - k
            slot_lo = np.concatenate([lo, np.full((pad, 3), np.inf, np.float32)]).reshape(m, NODE_WIDTH, 3)
            slot_hi = np.concatenate([hi, np.full((pad, 3), -np.inf, np.float32)]).reshape(m, NODE_WIDTH, 3)
            bounds = np.empty((m, 6, NODE_WIDTH), np.float32)
            bounds[:, 0::2] = slot_lo.transpose(0, 2, 1)
            bounds[:, 1::2] = slot_hi.transpose(0, 2, 1)
            levels.append((bounds, np.concatenate([codes, np.full(pad, -1)]).reshape(m, NODE_WIDTH)))
            lo, hi, codes = slot_lo.min(axis=1), slot_hi.max(axis=1), np.arange(m)
            if m == 1:
                break
        # Top-down numbering: a level's inner children index the level below it.
        levels.reverse()
        level_sizes = [len(b) for b, _ in levels]
        first = np.concatenate([[0], np.cumsum(level_sizes)])
        children = [np.where(c >= 0, c + first[i + 1], c) for i, (_, c) in enumerate(levels)]
        depth = len(levels)
        check_depth(depth)
        bounds, children, leaf_order, roots = depth_first(
            np.concatenate([b for b, _ in levels]), np.concatenate(children).astype(np.int32),
            level_sizes)
        blocks = TriangleBlocks.from_groups(triangles, np.arange(n), starts[leaf_order],
                                            sizes[leaf_order])
        return cls(bounds, leaf_links(bounds, children, sizes[leaf_order]), blocks, depth, roots)

    def sah_cost(self, root: int = 0) -> float:
        """The surface-area heuristic's cost of the tree under roots[root]: the expected node
        visits plus leaf tests of a ray through its box (a node and a float8 test of up to
        TEST_WIDTH triangles count alike), the measure that compares builders."""
        lo, hi = self.bounds[:, 0::2], self.bounds[:, 1::2]        # (N, 3, NODE_WIDTH)
        present = np.isfinite(lo[:, 0])
        with np.errstate(invalid="ignore"):
            area = np.where(present, half_area(lo, hi, axis=1), 0.0)
        # Nodes of this root's tree: the depth-first range up to the next root.
        first = int(self.roots[root])
        end = int(self.roots[root + 1]) if root + 1 < len(self.roots) else len(self.bounds)
        node = self.bounds[first]
        box = half_area(np.min(np.where(present[first], node[0::2], np.inf), axis=1),
                        np.max(np.where(present[first], node[1::2], -np.inf), axis=1))
        kids, area = self.children[first:end], area[first:end]
        leaf = (kids < 0) & present[first:end]
        tests = -(-leaf_span(~kids[leaf])[1] // 2)
        return float(1.0 + (area[kids >= 0].sum() + (area[leaf] * tests).sum()) / box)

    def nodes(self) -> np.ndarray:
        """float32 (N, NODE_ROWS, NODE_WIDTH), the kernels' node records: the six bound rows, the
        children (int32 bits) and a pad, 256 bytes, so that a node's boxes and children
        fill four whole cache lines."""
        return node_records(self.bounds, self.children)


def leaf_layout(sizes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where leaves of `sizes` triangles, one after another, have their blocks: (first block,
    blocks) of each; a leaf has as many blocks as its triangles fill, one at least."""
    n_blocks = np.maximum(1, -(-np.asarray(sizes, np.int64) // BLOCK_WIDTH))
    return np.cumsum(n_blocks) - n_blocks, n_blocks


def leaf_span(links: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(first block, blocks) of leaves from their links' complements (~child)."""
    return links >> LEAF_COUNT_BITS, (links & ((1 << LEAF_COUNT_BITS) - 1)) + 1


def leaf_links(bounds: np.ndarray, children: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """Children with leaves numbered 0, 1, ... (~k, of sizes[k] triangles, stored in that
    order) as the kernels' links: ~(first block << LEAF_COUNT_BITS | blocks - 1). Empty slots
    (an empty box) stay -1."""
    first, n_blocks = leaf_layout(sizes)
    code = np.concatenate([(first << LEAF_COUNT_BITS) | (n_blocks - 1), [0]])
    leaf = (children < 0) & np.isfinite(bounds[:, 0])
    return np.where(leaf, ~code[np.where(leaf, ~children, len(code) - 1)],
                    children).astype(np.int32)


def node_records(bounds: np.ndarray, children: np.ndarray) -> np.ndarray:
    nodes = np.zeros((len(bounds), NODE_ROWS, NODE_WIDTH), np.float32)
    nodes[:, :NODE_CHILD_ROW] = bounds
    nodes[:, NODE_CHILD_ROW] = children.view(np.float32)
    return nodes


@dataclass(frozen=True)
class BoxTree:
    """An 8-wide BVH over boxes, one box per leaf (a TLAS over instance boxes).

    bounds, children as in BVH, but a leaf child ~k stands for the box items[k]; depth as in BVH.
    """

    bounds: np.ndarray
    children: np.ndarray
    items: np.ndarray
    depth: int

    @classmethod
    def build(cls, lo: np.ndarray, hi: np.ndarray) -> "BoxTree":
        """Binned SAH over boxes lo, hi (K, 3); K >= 1."""
        lo = np.ascontiguousarray(lo, np.float32)
        hi = np.ascontiguousarray(hi, np.float32)
        tree, members, leaf_of = _build_binary(lo, hi, 1, 1, np.zeros(len(lo), np.int64), 1)
        bounds, children, depth, leaf_order, _ = _collapse(tree, 1)
        item_of_leaf = np.empty(tree.n_leaves, np.int64)
        item_of_leaf[leaf_of] = members
        return cls(bounds, children, item_of_leaf[leaf_order], depth)


class SahBuilder:
    """The numpy binned-SAH build on the host (build="sah"): the quality reference."""

    name = "sah"
    # A terrain's BLAS is built bottom-up from its cells' curve instead (BVH.bottom_up): many
    # times faster than binned SAH.
    builds_bottom_up = True
    triangles = staticmethod(BVH.build)
    boxes = staticmethod(BoxTree.build)
    keeping_scratch = staticmethod(nullcontext)   # it has none to keep


def stack_entries(depth: int) -> int:
    """Traversal stack entries a tree of `depth` levels can need: every level but the last
    leaves up to NODE_WIDTH - 1 siblings behind."""
    return (NODE_WIDTH - 1) * depth + 1


def check_depth(depth: int) -> None:
    """ValueError if a tree of `depth` levels could overflow the kernels' traversal stack."""
    if stack_entries(depth) > STACK_SIZE:
        raise ValueError(f"BVH depth {depth} needs a traversal stack of {stack_entries(depth)} "
                         f"entries; the kernels hold {STACK_SIZE}")


@dataclass
class _BinaryTree:
    """A binary BVH; node 0 is the root, node i's children are left[i] and left[i] + 1."""

    lo: np.ndarray      # float32 (n, 3)
    hi: np.ndarray      # float32 (n, 3)
    left: np.ndarray    # int64 (n,), -1 for a leaf
    leaf: np.ndarray    # int64 (n,), the leaf's number (its block), -1 for an inner node
    n_leaves: int


def half_area(lo: np.ndarray, hi: np.ndarray, axis: int = -1) -> np.ndarray:
    """Half the surface area of boxes whose x, y, z run along `axis`."""
    dx, dy, dz = np.moveaxis(hi - lo, axis, 0)
    return dx * dy + dy * dz + dz * dx


def _group_bounds(lo: np.ndarray, hi: np.ndarray, keys: np.ndarray, n: int, transpose=True):
    """Per key in [0, n): the minimum of `lo` (3, k) and the maximum of `hi` (3, k), as (n, 3)
    arrays, or (3, n) without `transpose`; empty keys get the empty box (+inf, -inf).
    One 1-D ufunc.at per coordinate is numpy's fast path."""
    out_lo = np.full((3, n), np.inf, np.float32)
    out_hi = np.full((3, n), -np.inf, np.float32)
    for a in range(3):
        np.minimum.at(out_lo[a], keys, lo[a])
        np.maximum.at(out_hi[a], keys, hi[a])
    return (out_lo.T, out_hi.T) if transpose else (out_lo, out_hi)


def _sweeps(op, per_bin: np.ndarray):
    """Running `op` over the bins (axis 1) of (3, bins, k) from the left and from the right:
    left[:, i] covers bins 0..i and right[:, i] bins i+1..end, for the planes i between bins.
    A loop over the few bins keeps every step a contiguous row operation."""
    n_bins = per_bin.shape[1]
    left = np.empty_like(per_bin[:, 1:])
    right = np.empty_like(left)
    left[:, 0] = per_bin[:, 0]
    right[:, -1] = per_bin[:, -1]
    for i in range(1, n_bins - 1):
        op(left[:, i - 1], per_bin[:, i], out=left[:, i])
        op(right[:, -i], per_bin[:, -1 - i], out=right[:, -1 - i])
    return left, right


def _build_binary(item_lo: np.ndarray, item_hi: np.ndarray, max_leaf: int, leaf_width: int,
                  group: np.ndarray, n_groups: int):
    """Top-down binned SAH over items (boxes), one tree level per iteration with every node
    of the level split at once. Each node bins along the longest axis of its centroids; the
    cost counts items in leaf blocks of `leaf_width`. Items of group g go in the tree rooted
    at node g (nodes 0 .. n_groups - 1 are the roots).
    Returns the tree and, for each leaf, its items: (tree, leaf_items, leaf_of_item)."""
    n_items = len(item_lo)
    # The working set, structure-of-arrays (9, k): boxes and centroids of the items in nodes
    # still to split, each labelled with its node's slot in the current level.
    items = np.arange(n_items)
    work = np.concatenate([item_lo.T, item_hi.T, 0.5 * (item_lo + item_hi).T]).astype(np.float32)
    w_lo, w_hi, w_c = work[0:3], work[3:6], work[6:9]
    slot = np.asarray(group, np.int64)
    level_lo, level_hi = _group_bounds(w_lo, w_hi, slot, n_groups)

    lo_levels, hi_levels, left_levels, leaf_levels = [], [], [], []
    leaf_items, leaf_of_item = [], []
    n_leaves = 0
    next_id = n_groups
    while True:
        m = len(level_lo)
        count = np.bincount(slot, minlength=m)
        is_leaf = count <= max_leaf
        leaf = np.where(is_leaf, n_leaves + np.cumsum(is_leaf) - 1, -1)
        n_leaves += int(is_leaf.sum())
        left = np.full(m, -1, np.int64)
        lo_levels.append(level_lo), hi_levels.append(level_hi)
        left_levels.append(left), leaf_levels.append(leaf)
        done = is_leaf[slot]
        leaf_items.append(items[done]), leaf_of_item.append(leaf[slot[done]])
        if done.all():
            break
        if done.any():
            keep = np.flatnonzero(~done)
            items, slot = items[keep], slot[keep]
            work = work.take(keep, axis=1)
            w_lo, w_hi, w_c = work[0:3], work[3:6], work[6:9]

        # The nodes to split, renumbered 0..k-1; their children get consecutive ids.
        split = np.flatnonzero(~is_leaf)
        k = len(split)
        renumber = np.full(m, -1, np.int64)
        renumber[split] = np.arange(k)
        slot = renumber[slot]
        count = count[split]
        left[split] = next_id + 2 * np.arange(k)
        next_id += 2 * k

        # Bin the centroids along each node's longest axis; a node of few items needs fewer
        # bins. Counted per node, so a tree is the same whatever else shares its batch.
        node_bins = np.minimum(N_BINS, 2 ** np.ceil(np.log2(np.maximum(2, count))))
        n_bins = int(node_bins.max())
        c_lo, c_hi = _group_bounds(w_c, w_c, slot, k)
        extent = c_hi - c_lo
        axis = extent.argmax(axis=1)
        nodes = np.arange(k)
        with np.errstate(divide="ignore"):
            scale = np.where(extent[nodes, axis] > 0, node_bins * (1 - 1e-6) / extent[nodes, axis], 0)
        c = w_c.ravel()[axis[slot] * len(slot) + np.arange(len(slot))]
        bins = ((c - c_lo[nodes, axis][slot]) * scale.astype(np.float32)[slot]).astype(np.int64)
        np.clip(bins, 0, n_bins - 1, out=bins)

        # Per bin and node (that order, so the sweeps over bins run along contiguous rows):
        # item count and box; then the SAH cost of each plane between bins.
        key = bins * k + slot
        n_bin = np.bincount(key, minlength=n_bins * k).reshape(n_bins, k)
        b_lo, b_hi = _group_bounds(w_lo, w_hi, key, n_bins * k, transpose=False)
        b_lo, b_hi = b_lo.reshape(3, n_bins, k), b_hi.reshape(3, n_bins, k)
        l_lo, r_lo = _sweeps(np.minimum, b_lo)
        l_hi, r_hi = _sweeps(np.maximum, b_hi)
        n_left = np.cumsum(n_bin, axis=0)[:-1]
        n_right = count - n_left
        # Triangles are tested a block at a time, so the cost counts blocks.
        blocks_left, blocks_right = -(-n_left // leaf_width), -(-n_right // leaf_width)
        with np.errstate(invalid="ignore", over="ignore"):
            cost = (half_area(l_lo, l_hi, axis=0) * blocks_left
                    + half_area(r_lo, r_hi, axis=0) * blocks_right)
        cost = np.where((n_left > 0) & (n_right > 0), cost, np.inf)
        plane = cost.argmin(axis=0)
        goes_right = bins > plane[slot]
        children_lo = np.stack([l_lo[:, plane, nodes], r_lo[:, plane, nodes]], axis=2)  # (3, k, 2)
        children_hi = np.stack([l_hi[:, plane, nodes], r_hi[:, plane, nodes]], axis=2)

        # A node whose centroids all share one bin has no finite cost: halve it by index.
        stuck = ~np.isfinite(cost[plane, nodes])
        if stuck.any():
            members = np.flatnonzero(stuck[slot])
            members = members[np.argsort(slot[members], kind="stable")]
            rank = np.arange(len(members)) - np.searchsorted(slot[members], slot[members])
            goes_right[members] = rank >= count[slot[members]] // 2
            halves = 2 * slot[members] + goes_right[members]
            h_lo, h_hi = _group_bounds(w_lo[:, members], w_hi[:, members], halves, 2 * k, False)
            children_lo[:, stuck] = h_lo.reshape(3, k, 2)[:, stuck]
            children_hi[:, stuck] = h_hi.reshape(3, k, 2)[:, stuck]

        slot = 2 * slot + goes_right
        level_lo = children_lo.reshape(3, -1).T
        level_hi = children_hi.reshape(3, -1).T

    tree = _BinaryTree(np.concatenate(lo_levels), np.concatenate(hi_levels),
                       np.concatenate(left_levels), np.concatenate(leaf_levels), n_leaves)
    return tree, np.concatenate(leaf_items), np.concatenate(leaf_of_item)


def _collapse(tree: _BinaryTree, n_roots: int):
    """Binary -> NODE_WIDTH-wide: each wide node starts from one binary node and keeps opening
    its largest-area inner child until it has NODE_WIDTH children (Embree's collapse).
    Binary nodes 0 .. n_roots - 1 are the roots. Returns (bounds, children, depth, leaf_order,
    roots) in depth-first order: a leaf child ~k is binary leaf leaf_order[k]."""
    area = half_area(tree.lo, tree.hi)
    bounds_levels, children_levels = [], []
    frontier = np.arange(n_roots)            # binary node each wide node of this level opens
    n_wide = 0
    depth = 0
    while len(frontier):
        f = len(frontier)
        slots = np.full((f, NODE_WIDTH), -1, np.int64)
        slots[:, 0] = frontier
        rows = np.arange(f)
        for used in range(1, NODE_WIDTH):
            inner = (slots >= 0) & (tree.left[np.maximum(slots, 0)] >= 0)
            score = np.where(inner, area[np.maximum(slots, 0)], -1)
            pick = score.argmax(axis=1)
            open_ = inner[rows, pick]
            opened = slots[rows[open_], pick[open_]]
            slots[rows[open_], pick[open_]] = tree.left[opened]
            slots[rows[open_], used] = tree.left[opened] + 1
        present = slots >= 0
        safe = np.maximum(slots, 0)
        bounds = np.empty((f, 6, NODE_WIDTH), np.float32)
        for a in range(3):
            bounds[:, 2 * a] = np.where(present, tree.lo[safe, a], np.inf)
            bounds[:, 2 * a + 1] = np.where(present, tree.hi[safe, a], -np.inf)
        is_inner = present & (tree.left[safe] >= 0)
        children = np.where(present, ~tree.leaf[safe], -1)
        next_frontier = slots[is_inner]
        children[is_inner] = n_wide + f + np.arange(len(next_frontier))
        bounds_levels.append(bounds), children_levels.append(children.astype(np.int32))
        n_wide += f
        depth += 1
        frontier = next_frontier

    check_depth(depth)
    bounds, children, leaf_order, roots = depth_first(
        np.concatenate(bounds_levels), np.concatenate(children_levels),
        [len(c) for c in children_levels])
    return bounds, children, depth, leaf_order, roots


def depth_first(bounds, children, level_sizes):
    """Renumber nodes and leaves from level order into depth-first order, so that a ray
    going down one branch reads memory that lies together. The first level's nodes are the
    roots, each followed by its own subtree. Returns (bounds, children, leaf_order, roots)."""
    n = len(children)
    inner = children >= 0
    level_start = np.concatenate([[0], np.cumsum(level_sizes)])
    levels = list(zip(level_start[:-1], level_start[1:]))
    size = np.ones(n, np.int64)                       # nodes in each subtree
    for lo, hi in reversed(levels):
        kids = children[lo:hi]
        size[lo:hi] += np.where(inner[lo:hi], size[np.maximum(kids, 0)], 0).sum(axis=1)
    position = np.zeros(n, np.int64)
    n_roots = level_sizes[0]
    position[:n_roots] = np.cumsum(size[:n_roots]) - size[:n_roots]
    for lo, hi in levels:
        kids = children[lo:hi]
        sizes = np.where(inner[lo:hi], size[np.maximum(kids, 0)], 0)
        before = np.cumsum(sizes, axis=1) - sizes
        at = position[lo:hi, None] + 1 + before
        position[kids[inner[lo:hi]]] = at[inner[lo:hi]]
    order = np.argsort(position)
    bounds, children, inner = bounds[order], children[order], inner[order]

    # Leaves in the order depth-first traversal meets them; an empty leaf (an empty group's
    # root) is dropped, its slot never hit.
    leaf_slots = ~inner & np.isfinite(bounds[:, 0])
    met = ~children[leaf_slots]
    leaf_position = np.zeros(int(~children.min(initial=-1)) + 1, np.int64)
    leaf_position[met] = np.arange(len(met))
    children = np.where(inner, position[np.maximum(children, 0)],
                        np.where(leaf_slots, ~leaf_position[np.maximum(~children, 0)], -1))
    return bounds, children.astype(np.int32), met, position[:n_roots].astype(np.int32)
