"""The BVH built on the OpenCL device: Morton codes, a radix sort and PLOC clustering
(kernels/build.cl), then the binary tree collapsed into the 8-wide nodes the traversal reads.

PLOC (Meister and Bittner 2018) sorts the items along a Morton curve and then, round after
round, merges every cluster with its nearest neighbour (the smallest merged box among the
`radius` clusters on either side) when that neighbour's nearest is the cluster too. Each round
is a few data-parallel launches; no round depends on the launch's shape, so the tree is the
same bytes on every device, compute-unit count and work-group size. Many BLASes build in one
batch: an item's group rides in its sort key's high bits and clusters never merge across groups.

The kernels leave the binary tree on the device; the host reads it back, cuts it into leaves of
at most BLOCK_WIDTH triangles and collapses it (bvh._collapse), the same steps as the numpy SAH
build's, so both give BVH and BoxTree objects the rest of the package reads alike.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from . import device as devices
from .bvh import BLOCK_WIDTH, BVH, BinaryTree, BoxTree

# Neighbours searched on either side: 8 is where Meister and Bittner's SAH cost levels off.
PLOC_RADIUS = 8
# Items one work-item walks in order in a histogram, a scatter or a prefix sum.
CHUNK = 4096
LOCAL_SIZE = 64      # work-items per work-group unless the Renderer sets its own
MORTON_BITS = 30
RADIX_BITS = 8
KERNELS = ("triangle_boxes", "group_bounds", "morton_keys", "scan_chunk_sums", "scan_sums",
           "scan_chunks", "radix_count", "radix_scatter", "ploc_leaves", "ploc_nearest",
           "ploc_flags", "ploc_merge")


class PlocBuilder:
    """Builds BLASes and TLASes with PLOC on a Renderer's device (build="ploc")."""

    name = "ploc"

    def __init__(self, context: cl.Context, queue: cl.CommandQueue,
                 work_group_size: int | None = None, radius: int = PLOC_RADIUS):
        self.context, self.queue = context, queue
        self.device = context.devices[0]
        source = devices.kernel_folder().joinpath("build.cl").read_text()
        program, _ = devices.build_program(context, source)
        with devices.device_errors(self.device, "the builder's kernels could not be created"):
            self.kernels = {name: cl.Kernel(program, name) for name in KERNELS}
        limit = min(k.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE, self.device)
                    for k in self.kernels.values())
        self.local_size = min(limit, work_group_size or LOCAL_SIZE)
        self.radius = radius

    # ---- the two kinds of tree ---------------------------------------------------------

    def triangles(self, triangles: np.ndarray, ranges: np.ndarray | None = None) -> BVH:
        """As BVH.build: one tree per group of triangles ranges[g] .. ranges[g + 1] - 1."""
        triangles = np.ascontiguousarray(triangles, dtype=np.float32)
        n = len(triangles)
        ranges = np.array([0, n]) if ranges is None else np.asarray(ranges, np.int64)
        if n == 0:
            return BVH.build(triangles, ranges)      # nothing to cluster: empty roots
        with devices.device_errors(self.device, "the device BVH build failed"):
            lo, hi = self._buffer(16 * n), self._buffer(16 * n)
            self._run("triangle_boxes", n, self._upload(triangles), np.int32(n), lo, hi)
            tree, members, leaf_of, roots = self._cluster(lo, hi, n, ranges, BLOCK_WIDTH)
        return BVH.from_binary(triangles, tree, members, leaf_of, roots)

    def boxes(self, lo: np.ndarray, hi: np.ndarray) -> BoxTree:
        """As BoxTree.build: a tree over boxes lo, hi (K, 3), one box per leaf."""
        n = len(lo)
        four = np.zeros((2, n, 4), np.float32)
        four[0, :, :3], four[1, :, :3] = lo, hi
        with devices.device_errors(self.device, "the device TLAS build failed"):
            tree, members, leaf_of, roots = self._cluster(
                self._upload(four[0]), self._upload(four[1]), n, np.array([0, n]), 1)
        return BoxTree.from_binary(tree, members, leaf_of, roots)

    # ---- the steps ---------------------------------------------------------------------

    def _cluster(self, item_lo, item_hi, n: int, ranges: np.ndarray, max_leaf: int):
        """Items' boxes (device float4 buffers) -> (BinaryTree, members, leaf_of, roots)."""
        n_groups = len(ranges) - 1
        item_group = self._buffer(4 * n)
        group_lo, group_hi = self._buffer(16 * n_groups), self._buffer(16 * n_groups)
        group_ranges = self._upload(ranges.astype(np.int32))
        self._run("group_bounds", n_groups, item_lo, item_hi, group_ranges, np.int32(n_groups),
                  item_group, group_lo, group_hi)
        keys, order = self._buffer(8 * n), self._buffer(4 * n)
        self._run("morton_keys", n, item_lo, item_hi, item_group, group_lo, group_hi, np.int32(n),
                  keys, order)
        keys, order = self._sort(keys, order, n, MORTON_BITS + max(1, (n_groups - 1).bit_length()))

        # Nodes 0 .. n - 1 are the sorted items; each merge adds one after them.
        capacity = 2 * n
        node_lo, node_hi = self._buffer(16 * capacity), self._buffer(16 * capacity)
        children, count = self._buffer(8 * capacity), self._buffer(4 * capacity)
        first = self._buffer(4 * capacity)
        clusters, groups = self._buffer(4 * n), self._buffer(4 * n)
        self._run("ploc_leaves", n, item_lo, item_hi, keys, order, np.int32(n), node_lo, node_hi,
                  children, count, first, clusters, groups)
        nearest, flags, placed = self._buffer(4 * n), self._buffer(8 * n), self._buffer(8 * n)
        next_clusters, next_groups = self._buffer(4 * n), self._buffer(4 * n)
        target = int(np.count_nonzero(np.diff(ranges)))     # one cluster per non-empty group
        alive, next_node = n, n
        while alive > target:
            self._run("ploc_nearest", alive, clusters, groups, np.int32(alive),
                      np.int32(self.radius), group_ranges, node_lo, node_hi, first, nearest)
            self._run("ploc_flags", alive, nearest, np.int32(alive), flags)
            total = self._scan(flags, 2 * alive, placed)
            merges = self._read_int(placed, alive)
            if merges == 0:
                raise RuntimeError(f"the device BVH build stopped at {alive} clusters for "
                                   f"{target} trees: the boxes are not finite")
            self._run("ploc_merge", alive, clusters, groups, np.int32(alive), nearest, placed,
                      np.int32(next_node), node_lo, node_hi, children, count, first,
                      next_clusters, next_groups)
            clusters, next_clusters = next_clusters, clusters
            groups, next_groups = next_groups, groups
            alive, next_node = total - merges, next_node + merges

        host = {name: np.empty(shape, dtype) for name, shape, dtype in (
            ("lo", (next_node, 4), np.float32), ("hi", (next_node, 4), np.float32),
            ("children", (next_node, 2), np.int32), ("count", next_node, np.int32),
            ("order", n, np.int32), ("roots", alive, np.int32), ("root groups", alive, np.int32))}
        for name, buffer in (("lo", node_lo), ("hi", node_hi), ("children", children),
                             ("count", count), ("order", order), ("roots", clusters),
                             ("root groups", groups)):
            cl.enqueue_copy(self.queue, host[name], buffer)
        self.queue.finish()
        return _leaves(host, n_groups, max_leaf)

    def _sort(self, keys, values, n: int, bits: int):
        """Stable LSD radix sort of (keys, values) by the low `bits` bits of the keys."""
        n_chunks = max(1, -(-n // CHUNK))
        chunk = -(-n // n_chunks)
        counts = self._buffer(4 * n_chunks << RADIX_BITS)
        offsets = self._buffer(4 * n_chunks << RADIX_BITS)
        spare_keys, spare_values = self._buffer(8 * n), self._buffer(4 * n)
        for shift in range(0, bits, RADIX_BITS):
            self._run("radix_count", n_chunks, keys, np.int32(n), np.int32(chunk),
                      np.int32(n_chunks), np.int32(shift), counts)
            self._scan(counts, n_chunks << RADIX_BITS, offsets)
            self._run("radix_scatter", n_chunks, keys, values, np.int32(n), np.int32(chunk),
                      np.int32(n_chunks), np.int32(shift), offsets, spare_keys, spare_values)
            keys, spare_keys = spare_keys, keys
            values, spare_values = spare_values, values
        return keys, values

    def _scan(self, x, n: int, out) -> int:
        """Exclusive prefix sum of n ints of x into out; returns their total."""
        n_chunks = max(1, -(-n // CHUNK))
        chunk = -(-n // n_chunks)
        sums, total = self._buffer(4 * n_chunks), self._buffer(4)
        self._run("scan_chunk_sums", n_chunks, x, np.int32(n), np.int32(chunk), np.int32(n_chunks), sums)
        self._run("scan_sums", 1, sums, np.int32(n_chunks), total)
        self._run("scan_chunks", n_chunks, x, np.int32(n), np.int32(chunk), np.int32(n_chunks),
                  sums, out)
        return self._read_int(total, 0)

    # ---- device plumbing ---------------------------------------------------------------

    def _run(self, name: str, n: int, *args) -> None:
        # Always a set local size: PoCL compiles a kernel anew for every local size it is
        # given, and its own choice follows the global size, which changes every round.
        local = self.local_size
        kernel = self.kernels[name]
        kernel.set_args(*args)
        cl.enqueue_nd_range_kernel(self.queue, kernel, (max(1, -(-n // local)) * local,), (local,))

    def _buffer(self, nbytes: int) -> cl.Buffer:
        return cl.Buffer(self.context, cl.mem_flags.READ_WRITE, max(4, nbytes))

    def _upload(self, array: np.ndarray) -> cl.Buffer:
        return cl.Buffer(self.context, cl.mem_flags.READ_ONLY | cl.mem_flags.COPY_HOST_PTR,
                         hostbuf=np.ascontiguousarray(array))

    def _read_int(self, buffer, index: int) -> int:
        out = np.empty(1, np.int32)
        cl.enqueue_copy(self.queue, out, buffer, src_offset=4 * index)
        return int(out[0])


def _leaves(host: dict, n_groups: int, max_leaf: int):
    """The device's binary tree cut into leaves: a node of at most `max_leaf` items whose
    parent has more (or that is a root) is a leaf holding its subtree's items. Empty groups
    get a root that nothing hits. Returns (BinaryTree, members, leaf_of, roots)."""
    count = host["count"].astype(np.int64)
    kids = host["children"].astype(np.int64)
    n_nodes = len(count)
    roots = np.full(n_groups, -1, np.int64)
    roots[host["root groups"]] = host["roots"]
    empty = np.flatnonzero(roots < 0)
    roots[empty] = n_nodes + np.arange(len(empty))
    lo = np.concatenate([host["lo"][:, :3], np.full((len(empty), 3), np.inf, np.float32)])
    hi = np.concatenate([host["hi"][:, :3], np.full((len(empty), 3), -np.inf, np.float32)])
    count = np.concatenate([count, np.zeros(len(empty), np.int64)])
    kids = np.concatenate([kids, np.full((len(empty), 2), -1, np.int64)])

    parent_count = np.full(len(count), np.iinfo(np.int64).max)
    inner = np.flatnonzero(kids[:, 0] >= 0)
    parent_count[kids[inner, 0]] = count[inner]
    parent_count[kids[inner, 1]] = count[inner]
    opened = count > max_leaf
    is_leaf = ~opened & (parent_count > max_leaf)
    leaf = np.where(is_leaf, np.cumsum(is_leaf) - 1, -1)
    tree = BinaryTree(lo, hi, np.where(opened, kids[:, 0], -1), np.where(opened, kids[:, 1], -1),
                      leaf, int(is_leaf.sum()))

    # Each leaf's items: walk down its subtree (at most max_leaf - 1 levels) to the item nodes.
    nodes = np.flatnonzero(is_leaf & (count > 0))
    leaf_of = leaf[nodes]
    while True:
        split = kids[nodes, 0] >= 0
        if not split.any():
            break
        nodes = np.concatenate([nodes[~split], kids[nodes[split], 0], kids[nodes[split], 1]])
        leaf_of = np.concatenate([leaf_of[~split], leaf_of[split], leaf_of[split]])
    return tree, host["order"][nodes].astype(np.int64), leaf_of, roots
