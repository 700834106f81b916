"""The BVH built on the OpenCL device: Morton codes, a radix sort and PLOC clustering
(kernels/build.cl), then the binary tree collapsed into the 8-wide nodes the traversal reads.

PLOC (Meister and Bittner 2018) sorts the items along a Morton curve and then, round after
round, merges every cluster with its nearest neighbour (the smallest merged box among the
8 clusters on either side) when that neighbour's nearest is the cluster too. Each round
is a few data-parallel launches; no round depends on the launch's shape, so the tree is the
same bytes on every device, compute-unit count and work-group size. Many BLASes build in one
batch: an item's group rides in its sort key's high bits and clusters never merge across groups.

The collapse into 8-wide nodes runs on the device too, a level of wide nodes per launch (each
opens its largest-area children, as bvh._collapse does on the host), and so does packing the
leaves' triangles into blocks (as many as a leaf fills, bvh.leaf_layout); only the node
records and the blocks come back, renumbered in depth-first order by bvh.depth_first, so both
builders give BVH and BoxTree objects that the rest of the package reads alike.

Imports pyopencl, device.py, bvh.py, layout.py and geometry.mesh; nothing above trace/ but geometry/.
"""

from __future__ import annotations

from contextlib import contextmanager

import numpy as np
import pyopencl as cl

from . import device as devices
from ..geometry.mesh import aligned_empty, populated_empty
from .bvh import BVH, BoxTree, TriangleBlocks, check_depth, depth_first, leaf_layout, leaf_links
from .layout import BLOCK_ROWS, BLOCK_WIDTH, LEAF_SIZE, NEIGHBOURS, NODE_CHILD_ROW, NODE_ROWS, \
    NODE_WIDTH, RADIX_BITS

# Items one work-item walks in order in a histogram, a scatter or a prefix sum.
CHUNK = 4096
MAX_AXIS_BITS = 21   # Morton bits per axis when the groups leave room for them


class _Scratch:
    """Host memory that a CPU device's scratch buffers are carved from, build after build:
    the pages the first build touched are not faulted in and zeroed again by the next (on PoCL
    the OS zeroing fresh pages took a large share of a build's time). Each build starts again at
    its beginning; what does not fit gets an array of its own, which its buffer holds, and the
    next build finds the memory grown to hold it. All of it is numpy's memory, not the
    runtime's: numpy asks for huge pages for large arrays, whose first touch costs a fraction
    of small pages'."""

    def __init__(self, context: cl.Context):
        self.context = context
        self.memory = np.empty(0, np.uint8)
        self.used = 0      # by the build under way: what the next must hold

    def restart(self) -> None:
        if self.used > len(self.memory):
            # A quarter more: a scene's batches differ a little in size, and memory made anew
            # is fresh pages again. Pages never touched cost nothing.
            self.memory = aligned_empty((self.used + self.used // 4,), np.uint8)
        self.used = 0

    def view(self, nbytes: int) -> np.ndarray:
        """`nbytes` of memory for the build under way (uint8, at ZERO_COPY_ALIGNMENT)."""
        align = devices.ZERO_COPY_ALIGNMENT
        at = -(-self.used // align) * align
        self.used = at + nbytes
        if self.used <= len(self.memory):
            return self.memory[at:at + nbytes]
        return aligned_empty((nbytes,), np.uint8, align)

    def take(self, nbytes: int) -> cl.Buffer:
        return cl.Buffer(self.context, cl.mem_flags.READ_WRITE | cl.mem_flags.USE_HOST_PTR,
                         hostbuf=self.view(nbytes))


class PlocBuilder:
    """Builds BLASes and TLASes with PLOC on a Renderer's device (build="ploc")."""

    name = "ploc"
    # Terrains too are built by PLOC, not bottom-up from their cells' curve (BVH.bottom_up):
    # faster, and a far better tree where a far field's rings follow the near grid, boxes
    # turning their corners across the whole forest, so primary rays meet fewer nodes.
    builds_bottom_up = False

    def __init__(self, context: cl.Context, queue: cl.CommandQueue, work_group_size: int):
        self.context, self.queue = context, queue
        self.device = context.devices[0]
        source = devices.program_source(devices.BUILDER_FILES)
        program, _ = devices.build_program(context, source)
        with devices.device_errors(self.device, "the builder's kernels could not be created"):
            self.kernels = {k.function_name: k for k in program.all_kernels()}
        limit = min(k.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE, self.device)
                    for k in self.kernels.values())
        # The Renderer's local size, or the most the builder's kernels allow, if fewer.
        self.local_size = min(limit, work_group_size)
        self._zero_copy = devices.reads_host_memory(self.device)
        self._scratch: _Scratch | None = None
        # What the commands enqueued since the queue last ran dry use: a buffer over host
        # memory must outlive them, and the host's last reference to it may go first.
        self._in_flight: list = []

    @contextmanager
    def keeping_scratch(self):
        """Builds inside reuse one another's scratch memory on a CPU device (many batches of
        one scene's BLASes); it is let go on leaving. A build outside has scratch memory of
        its own, let go when it ends."""
        if self._scratch is not None or not self._zero_copy:
            yield
            return
        self._scratch = _Scratch(self.context)
        try:
            yield
        finally:
            self._scratch = None

    # ---- the two kinds of tree ---------------------------------------------------------

    def triangles(self, triangles: np.ndarray, ranges: np.ndarray | None = None) -> BVH:
        """As BVH.build: one tree per group of triangles ranges[g] .. ranges[g + 1] - 1."""
        triangles = np.ascontiguousarray(triangles, dtype=np.float32)
        n = len(triangles)
        ranges = np.array([0, n]) if ranges is None else np.asarray(ranges, np.int64)
        if n == 0:
            return BVH.build(triangles, ranges)      # nothing to cluster: empty roots
        failed = "the device BVH build failed"
        with self.keeping_scratch(), devices.device_errors(self.device, failed):
            if self._scratch is not None:
                self._scratch.restart()
            on_device = self._upload(triangles)
            lo, hi = self._buffer(16 * n), self._buffer(16 * n)
            self._run("triangle_boxes", n, on_device, np.int32(n), lo, hi)
            tree = self._cluster(lo, hi, n, ranges)
            bounds, children, roots, depth, leaf_nodes = self._collapse(tree, LEAF_SIZE)
            n_leaves = len(leaf_nodes)
            leaf_nodes = self._upload(leaf_nodes)
            sizes = self._buffer(4 * n_leaves)
            self._run("leaf_sizes", n_leaves, leaf_nodes, np.int32(n_leaves), tree["count"], sizes)
            sizes = self._read(sizes, n_leaves, np.int32)
            first, n_blocks = leaf_layout(sizes)
            # The leaves packed straight into depth-first order, as many blocks as each fills:
            # no reordered or compacted copy on the host. Aligned, so that the kernel writes
            # into it and a CPU device's traversal reads it, both in place (Renderer.upload);
            # mapped at once, as the kernel writes it whole.
            blocks = populated_empty((int(n_blocks.sum()), BLOCK_ROWS, BLOCK_WIDTH), np.float32)
            packed = cl.Buffer(self.context, cl.mem_flags.WRITE_ONLY | cl.mem_flags.USE_HOST_PTR,
                               hostbuf=blocks)
            # Named, so that the host array it reads in place outlives the kernel.
            leaf_first = self._upload(first.astype(np.int32))
            self._run("pack_blocks", n_leaves, leaf_nodes, leaf_first, np.int32(n_leaves),
                      tree["children"], tree["order"], on_device, packed)
            # Mapping brings the host's copy up to date (none to make on a CPU device).
            cl.enqueue_map_buffer(self.queue, packed, cl.map_flags.READ, 0, blocks.shape,
                                  blocks.dtype)[0].base.release()
            self._in_flight.clear()
        return BVH(bounds, leaf_links(bounds, children, sizes), TriangleBlocks(blocks), depth, roots)

    def boxes(self, lo: np.ndarray, hi: np.ndarray) -> BoxTree:
        """As BoxTree.build: a tree over boxes lo, hi (K, 3), one box per leaf."""
        n = len(lo)
        four = np.zeros((2, n, 4), np.float32)
        four[0, :, :3], four[1, :, :3] = lo, hi
        failed = "the device TLAS build failed"
        with self.keeping_scratch(), devices.device_errors(self.device, failed):
            if self._scratch is not None:
                self._scratch.restart()
            tree = self._cluster(self._upload(four[0]), self._upload(four[1]), n, np.array([0, n]))
            bounds, children, _, depth, leaf_nodes = self._collapse(tree, 1)
            items = self._read(tree["order"], n, np.int32)[leaf_nodes]
        return BoxTree(bounds, children, items, depth)

    # ---- the steps ---------------------------------------------------------------------

    def _cluster(self, item_lo, item_hi, n: int, ranges: np.ndarray) -> dict:
        """Items' boxes (device float4 buffers) -> the binary trees, one per group, on the
        device: node boxes, children and item counts, the items' sorted order, and `roots`
        (a device buffer of one node per group; an empty group's is a node of no items)."""
        n_groups = len(ranges) - 1
        item_group = self._buffer(4 * n)
        group_lo, group_hi = self._buffer(16 * n_groups), self._buffer(16 * n_groups)
        group_ranges = self._upload(ranges.astype(np.int32))
        self._run("group_bounds", n_groups, item_lo, item_hi, group_ranges, np.int32(n_groups),
                  item_group, group_lo, group_hi)
        # The group in the key's high bits, the Morton code below with what is left of 64.
        group_bits = max(1, (n_groups - 1).bit_length())
        axis_bits = min(MAX_AXIS_BITS, (64 - group_bits) // 3)
        keys, order = self._buffer(8 * n), self._buffer(4 * n)
        self._run("morton_keys", n, item_lo, item_hi, item_group, group_lo, group_hi, np.int32(n),
                  np.int32(axis_bits), keys, order)
        keys, order = self._sort(keys, order, n, 3 * axis_bits + group_bits)

        # Nodes 0 .. n - 1 are the sorted items; each merge adds one after them, and each
        # empty group one at the end.
        capacity = 2 * n + n_groups
        node_lo, node_hi = self._buffer(16 * capacity), self._buffer(16 * capacity)
        children, count = self._buffer(8 * capacity), self._buffer(4 * capacity)
        # A round's clusters (node, box rows, group, first), and the next round's; boxes and
        # groups with NEIGHBOURS places of padding at either end. What lies outside a round's
        # clusters (nothing yet, or an earlier round's) ploc_nearest loads only to discard.
        stride = n + 2 * NEIGHBOURS
        clusters, after = ([self._buffer(4 * n), self._buffer(24 * stride),
                            self._buffer(4 * stride), self._buffer(4 * n)] for _ in range(2))
        self._run("ploc_leaves", n, item_lo, item_hi, keys, np.int32(3 * axis_bits), order,
                  group_ranges, np.int32(n), np.int32(stride), node_lo, node_hi, children, count,
                  *clusters)
        nearest, flags, placed = self._buffer(4 * n), self._buffer(8 * n), self._buffer(8 * n)
        target = int(np.count_nonzero(np.diff(ranges)))     # one cluster per non-empty group
        alive, next_node = n, n
        while alive > target:
            self._run("ploc_nearest", alive, *clusters[1:], np.int32(alive), np.int32(stride),
                      nearest)
            self._run("ploc_flags", alive, nearest, np.int32(alive), flags)
            total = self._scan(flags, 2 * alive, placed)
            merges = self._read_int(placed, alive)
            if merges == 0:
                raise RuntimeError(f"the device BVH build stopped at {alive} clusters for "
                                   f"{target} trees: the boxes are not finite")
            self._run("ploc_merge", alive, *clusters, np.int32(alive), np.int32(stride), nearest,
                      placed, np.int32(next_node), node_lo, node_hi, children, count, *after)
            clusters, after = after, clusters
            alive, next_node = total - merges, next_node + merges

        # Roots in group order; the few empty groups get nodes that nothing hits.
        roots = np.full(n_groups, -1, np.int32)
        root_groups = np.empty(alive, np.int32)
        cl.enqueue_copy(self.queue, root_groups, clusters[2], src_offset=4 * NEIGHBOURS)
        roots[root_groups] = self._read(clusters[0], alive, np.int32)
        empty = np.flatnonzero(roots < 0)
        if len(empty):
            roots[empty] = next_node + np.arange(len(empty))
            k = len(empty)
            for buffer, value in ((node_lo, np.full((k, 4), np.inf, np.float32)),
                                  (node_hi, np.full((k, 4), -np.inf, np.float32)),
                                  (children, np.full((k, 2), -1, np.int32)),
                                  (count, np.zeros(k, np.int32))):
                cl.enqueue_copy(self.queue, buffer, value, dst_offset=value[0].nbytes * next_node)
        return {"lo": node_lo, "hi": node_hi, "children": children, "count": count,
                "order": order, "roots": self._upload(roots), "n_roots": n_groups}

    def _collapse(self, tree: dict, max_leaf: int):
        """The binary trees as 8-wide nodes, made level by level from the roots and then
        renumbered depth first: returns (bounds, children, roots, depth, the binary node of
        each leaf in depth-first order)."""
        frontier, width = tree["roots"], tree["n_roots"]
        block_nodes = self._buffer(4 * width * NODE_WIDTH)    # grown as levels need
        levels, pending = [], []
        n_nodes = n_blocks = 0
        while width:
            slots, flags = self._buffer(4 * NODE_WIDTH * width), self._buffer(8 * NODE_WIDTH * width)
            placed = self._buffer(8 * NODE_WIDTH * width)
            self._run("collapse_open", width, frontier, np.int32(width), tree["lo"], tree["hi"],
                      tree["children"], tree["count"], np.int32(max_leaf), slots, flags)
            total = self._scan(flags, 2 * NODE_WIDTH * width, placed)
            inner = self._read_int(placed, NODE_WIDTH * width)
            leaves = total - inner
            if n_blocks + leaves > block_nodes.size // 4:
                grown = self._buffer(8 * (n_blocks + leaves))
                if n_blocks:
                    cl.enqueue_copy(self.queue, grown, block_nodes, byte_count=4 * n_blocks)
                    self._in_flight.append(block_nodes)
                block_nodes = grown
            records = self._buffer(4 * 8 * NODE_WIDTH * width)
            next_frontier = self._buffer(4 * inner)
            self._run("collapse_write", width, slots, np.int32(width), flags, placed, tree["lo"],
                      tree["hi"], np.int32(n_nodes + width), np.int32(n_blocks), records,
                      next_frontier, block_nodes)
            pending.append((records, width))
            levels.append(width)
            n_nodes += width
            n_blocks += leaves
            frontier, width = next_frontier, inner
        check_depth(len(levels))
        records = np.empty((n_nodes, NODE_ROWS, NODE_WIDTH), np.float32)
        at = 0
        for buffer, width in pending:
            cl.enqueue_copy(self.queue, records[at:at + width], buffer)
            at += width
        bounds, children, leaf_order, roots = depth_first(
            records[:, :NODE_CHILD_ROW], records[:, NODE_CHILD_ROW].view(np.int32), levels)
        leaf_nodes = self._read(block_nodes, n_blocks, np.int32)[leaf_order]
        return bounds, children, roots, len(levels), leaf_nodes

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
        self._in_flight.append(args)

    def _buffer(self, nbytes: int) -> cl.Buffer:
        nbytes = max(4, nbytes)
        if self._scratch is not None:
            return self._scratch.take(nbytes)
        return cl.Buffer(self.context, cl.mem_flags.READ_WRITE, nbytes)

    def _upload(self, array: np.ndarray) -> cl.Buffer:
        # A CPU device reads the host's array in place rather than a copy in fresh memory; the
        # buffer holds the array. One that starts off the alignment the device reads in place
        # (a batch of a scene's triangles, a view) is copied into scratch memory (numpy's, as
        # _Scratch says) rather than left to the runtime to copy into small pages of its own.
        array = np.ascontiguousarray(array)
        if self._scratch is not None and array.ctypes.data % devices.ZERO_COPY_ALIGNMENT:
            kept = self._scratch.view(array.nbytes)
            kept[:] = array.reshape(-1).view(np.uint8)
            array = kept
        in_place = self._zero_copy and array.ctypes.data % devices.ZERO_COPY_ALIGNMENT == 0
        return cl.Buffer(self.context, cl.mem_flags.READ_ONLY | (
            cl.mem_flags.USE_HOST_PTR if in_place else cl.mem_flags.COPY_HOST_PTR), hostbuf=array)

    def _read(self, buffer, shape, dtype) -> np.ndarray:
        out = np.empty(shape, dtype)
        cl.enqueue_copy(self.queue, out, buffer)
        self._in_flight.clear()      # a blocking read: the queue before it has run
        return out

    def _read_int(self, buffer, index: int) -> int:
        out = np.empty(1, np.int32)
        cl.enqueue_copy(self.queue, out, buffer, src_offset=4 * index)
        self._in_flight.clear()
        return int(out[0])
