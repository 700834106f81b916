"""The arrays the kernels trace: a two-level BVH ("bvh"), one BVH over every triangle ("flat"),
or the paper's bounding spheres ("spheres"), from a triangle soup, a Mesh or an InstancedMesh.

Every mode sees the scene the same way (a `Layout`): prototypes' triangles, concatenated, and
instances that place them. A flat Mesh's objects are prototypes placed once each by the
identity, so unique trees get one BLAS each; a soup is one object.

"bvh": a BLAS per prototype (bvh.BVH, built in batches and kept by content, so a changed tree
rebuilds only its own) and a TLAS over the instances' world boxes (bvh.BoxTree), in one node
array, the BLASes first and the TLAS after them. "flat": one BLAS over the world-space triangles and one identity
instance. "spheres": per instance a world-space sphere, per prototype a range of blocks.

Imports numpy, bvh.py, layout.py and geometry/ (meshes and instances); no OpenCL.
"""

from __future__ import annotations

import hashlib
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .bvh import BVH, SahBuilder, TriangleBlocks, leaf_span, node_records, stack_entries
from .layout import BLOCK_CUTOUT, BLOCK_PRIM_ROW, BLOCK_ROWS, BLOCK_WIDTH, BOX_PAD, ENTER_INSTANCE_0, \
    INSTANCE, \
    LEAF_COUNT_BITS, NODE_CHILD_ROW, NODE_ROWS, NODE_WIDTH, STACK_SIZE
from ..geometry.instances import InstancedMesh, apply, inverse_affines
from ..geometry.mesh import Mesh, aligned_empty, end_to_end, filled_empty, joined, mapped_zeros

BATCH_TRIANGLES = 1 << 20   # triangles per builder call at most, unless one BLAS has more
# Bounding spheres grow by this fraction so rounding in the sphere test never culls a hit.
SPHERE_PAD = 1e-4
# The BLAS cache holds a scene's BLASes up to this many bytes (about 13 M triangles).
BLAS_CACHE_BYTES = 512 << 20
# A scene placed once (unique trees and their ground) whose objects between the bottom-up
# ones hold this many triangles or fewer is traced through one BLAS over them (merge_objects).
MERGE_TRIANGLES = 1 << 22
BLOCK_BYTES = 4 * BLOCK_ROWS * BLOCK_WIDTH    # a block of BLOCK_WIDTH triangles at most
# Blocks mark_cutouts reads a step (its temporaries: a few MB).
MARK_BLOCKS = 1 << 16


def cutouts(materials, material_ids: np.ndarray) -> np.ndarray | None:
    """bool (T,): the triangles whose material cuts a leaf outline out of them, or None where
    none does."""
    outlined = np.array([m.outline != "card" for m in materials], bool)
    return outlined[material_ids] if outlined.any() else None


def mark_cutouts(blocks: np.ndarray, cutout: np.ndarray | None, in_place: bool) -> np.ndarray:
    """The blocks with BLOCK_CUTOUT set on the triangle indices of `cutout` (bool (T,), by
    the blocks' numbering) and clear on the others: changed `in_place`, or else (blocks a BLAS
    the cache keeps) a copy where something changes. MARK_BLOCKS blocks at a time, so that its
    temporaries stay small and their memory is reused, not faulted in afresh for a scene's
    millions of blocks."""
    if cutout is not None and len(cutout) >= BLOCK_CUTOUT:
        raise ValueError(f"a scene with leaf outlines holds fewer than {BLOCK_CUTOUT:,} triangles")
    prims = blocks[:, BLOCK_PRIM_ROW].view(np.int32)
    out = blocks
    for at in range(0, len(blocks), MARK_BLOCKS):
        p = prims[at:at + MARK_BLOCKS]
        used = p >= 0
        flagged = used & ((p & BLOCK_CUTOUT) != 0)
        index = np.where(used, p & ~BLOCK_CUTOUT, 0)
        cut = used & (cutout[index] if cutout is not None else False)
        if np.array_equal(cut, flagged):
            continue
        if out is blocks and not in_place:
            out = aligned_empty(blocks.shape, np.float32)
            out[:] = blocks
        out[at:at + MARK_BLOCKS, BLOCK_PRIM_ROW].view(np.int32)[:] = np.where(
            used, index | np.where(cut, BLOCK_CUTOUT, 0), p)
    return out


class Runs:
    """Arrays end to end, read as one array without being copied into one: what Layout holds
    for an InstancedMesh's prototypes' triangles (the scene's largest array; the BLASes read
    them a prototype or a batch at a time). Arrays that already follow one another in memory
    (unique trees, each a slice of one Mesh) are one run. A slice within a run is a view of
    it, one across runs a copy of that slice; np.asarray gives the whole, copied."""

    def __init__(self, arrays, dtype):
        self.runs: list[np.ndarray] = []
        for a in arrays:
            a = np.ascontiguousarray(a, dtype)
            if not len(a):
                continue
            both = end_to_end([self.runs[-1], a]) if self.runs else None
            if both is not None:
                self.runs[-1] = both
            else:
                self.runs.append(a)
        self.starts = np.cumsum([0] + [len(r) for r in self.runs])
        self.dtype = np.dtype(dtype)
        rows = self.runs[0].shape[1:] if self.runs else np.shape(arrays[0])[1:]
        self.shape = (int(self.starts[-1]),) + rows

    def __len__(self) -> int:
        return self.shape[0]

    def __getitem__(self, key: slice) -> np.ndarray:
        lo, hi, step = key.indices(len(self))
        if step != 1:
            raise IndexError("Runs take slices of step 1")
        first = int(np.searchsorted(self.starts, lo, side="right")) - 1
        pieces = []
        for k in range(max(first, 0), len(self.runs)):
            if self.starts[k] >= hi:
                break
            pieces.append(self.runs[k][max(lo, self.starts[k]) - self.starts[k]:hi - self.starts[k]])
        if len(pieces) == 1:
            return pieces[0]
        return np.concatenate(pieces) if pieces else np.empty((0,) + self.shape[1:], self.dtype)

    def __array__(self, dtype=None, copy=None) -> np.ndarray:
        whole = self[0:len(self)] if self.runs else np.empty(self.shape, self.dtype)
        return whole if dtype is None else whole.astype(dtype, copy=False)


@dataclass(frozen=True)
class Layout:
    """A scene as prototypes and instances.

    triangles      float32 (T, 3, 3)  every prototype's triangles, prototype after prototype (an
                                      array, or Runs of an InstancedMesh's)
    material_ids   int32 (T,)
    ranges         int64 (P + 1,)     prototype p owns triangles ranges[p] .. ranges[p + 1] - 1
    prototype_ids  int64 (N,)
    transforms     float32 (N, 3, 4)  object to world, or None where every instance is the identity
    bottom_up      bool (P,)          prototypes whose triangles follow a space-filling curve, to
                                      be built bottom-up along it (BVH.bottom_up)
    cutout         bool (T,) or None  the triangles whose material has a leaf outline (None: none)
    """

    triangles: np.ndarray
    material_ids: np.ndarray
    ranges: np.ndarray
    prototype_ids: np.ndarray
    transforms: np.ndarray | None
    bottom_up: np.ndarray
    cutout: np.ndarray | None = None

    @classmethod
    def of(cls, geometry, object_ranges=None) -> "Layout":
        if isinstance(geometry, InstancedMesh):
            counts = geometry.triangle_counts()
            triangles = Runs([p.triangles for p in geometry.prototypes], np.float32)
            material_ids = joined([p.material_ids for p in geometry.prototypes], np.int32)
            bottom_up = np.array([0 in p.bottom_up_objects for p in geometry.prototypes])
            return cls(triangles, material_ids, np.concatenate([[0], np.cumsum(counts)]),
                       geometry.prototype_ids.astype(np.int64), geometry.transforms, bottom_up,
                       cutouts(geometry.materials, material_ids))
        if isinstance(geometry, Mesh):
            ranges = geometry.object_ranges()
            bottom_up = np.zeros(len(ranges) - 1, bool)
            bottom_up[list(geometry.bottom_up_objects)] = True
            material_ids = np.asarray(geometry.material_ids, np.int32)
            return cls(geometry.triangles, material_ids, ranges, np.arange(len(ranges) - 1), None,
                       bottom_up, cutouts(geometry.materials, material_ids))
        ranges = np.array([0, len(geometry)]) if object_ranges is None else np.asarray(object_ranges)
        if ranges.ndim != 1 or len(ranges) < 2 or ranges[0] != 0 or ranges[-1] != len(geometry) \
                or (np.diff(ranges) < 0).any():
            raise ValueError(f"object_ranges must ascend from 0 to the {len(geometry)} triangles, "
                             f"got {ranges.tolist()}")
        return cls(geometry, mapped_zeros(len(geometry), np.int32), ranges.astype(np.int64),
                   np.arange(len(ranges) - 1), None, np.zeros(len(ranges) - 1, bool))

    @property
    def placed_once(self) -> bool:
        """Whether every prototype is placed once, where it is (a Mesh's objects, a soup)."""
        return self.transforms is None and np.array_equal(self.prototype_ids,
                                                          np.arange(len(self.ranges) - 1))

    @property
    def n_instances(self) -> int:
        return len(self.prototype_ids)

    def moves(self) -> np.ndarray:
        """bool (N,): which instances are not the identity."""
        if self.transforms is None:
            return np.zeros(self.n_instances, bool)
        return ~(self.transforms == np.eye(3, 4, dtype=np.float32)).all(axis=(1, 2))

    def inverses(self) -> np.ndarray:
        """float64 (N, 3, 4): world-to-object affines."""
        if self.transforms is None:
            return np.broadcast_to(np.eye(3, 4), (self.n_instances, 3, 4))
        return inverse_affines(self.transforms)


def merge_objects(layout: Layout) -> Layout:
    """`layout`, placed once, with each run of objects between its bottom-up ones (the ground)
    made one object, where the runs hold MERGE_TRIANGLES or fewer triangles in all; as it is
    otherwise. Trees whose crowns reach into each other's boxes make a TLAS over their boxes
    slow: a ray in the overlap walks down every tree it is in, where one BVH over their
    triangles keeps them apart from its upper nodes on (the denser the wood, the more it
    gains: docs/benchmarks.md). The ground keeps its own BLAS, which traces it better than
    one shared with the trees. Larger forests keep a BLAS per tree, which bounds the
    builder's batches and lets the BLAS cache keep trees that did not change. The numbering
    is the scene's either way (prims scene-wide), so the hits are the same."""
    up = layout.bottom_up
    if not layout.placed_once or len(up) < 2 \
            or np.diff(layout.ranges)[~up].sum() > MERGE_TRIANGLES:
        return layout
    # An object starts a group where it or the one before it is built bottom-up.
    starts = np.flatnonzero(np.concatenate([[True], up[1:] | up[:-1]]))
    ranges = layout.ranges[np.append(starts, len(up))]
    return Layout(layout.triangles, layout.material_ids, ranges, np.arange(len(starts)), None,
                  up[starts], layout.cutout)


@dataclass(frozen=True)
class Blas:
    """One prototype's BVH, numbered from 0: node records, triangle blocks (prims local to the
    prototype), its root box and depth."""

    nodes: np.ndarray     # float32 (n, NODE_ROWS, NODE_WIDTH)
    blocks: np.ndarray    # float32 (b, BLOCK_ROWS, BLOCK_WIDTH)
    lo: np.ndarray        # float32 (3,), +inf for an empty prototype
    hi: np.ndarray
    depth: int


def build_blases(triangles: np.ndarray, ranges: np.ndarray, bottom_up=None,
                 builder=SahBuilder) -> list[Blas]:
    """A Blas per group of triangles: `builder` (bvh.SahBuilder or build.PlocBuilder) builds
    all of them in one batch, cut apart; the groups marked `bottom_up` (bool (G,)) one by one
    bottom-up along their order (BVH.bottom_up)."""
    n_groups = len(ranges) - 1
    bottom_up = np.zeros(n_groups, bool) if bottom_up is None else np.asarray(bottom_up, bool)
    out: list[Blas | None] = [None] * n_groups
    for g in np.flatnonzero(bottom_up):
        size = ranges[g + 1] - ranges[g]
        out[g] = _cut(BVH.bottom_up(triangles[ranges[g]:ranges[g + 1]]), np.array([0, size]))[0]
    # Each run of consecutive groups to build is cut into batches of at most BATCH_TRIANGLES
    # (a larger group is a batch alone), each over a view of the triangles, no copy: the
    # builder's memory stays a few times one batch's, however large the scene.
    edges = np.flatnonzero(np.diff(np.concatenate([[True], bottom_up, [True]]).astype(np.int8)))
    with builder.keeping_scratch():
        for run0, run1 in zip(edges[0::2], edges[1::2]):
            g0 = run0
            while g0 < run1:
                g1 = int(np.searchsorted(ranges, ranges[g0] + BATCH_TRIANGLES, side="right")) - 1
                g1 = min(run1, max(g1, g0 + 1))
                local = ranges[g0:g1 + 1] - ranges[g0]
                batch = triangles[ranges[g0]:ranges[g1]]
                out[g0:g1] = _cut(builder.triangles(batch, local), local)
                g0 = g1
    return out


def _cut(bvh: BVH, ranges: np.ndarray) -> list[Blas]:
    """The trees of a batch, each numbered from 0 with prims local to its group."""
    n_groups = len(ranges) - 1
    children = bvh.children
    node_first = np.concatenate([bvh.roots, [len(children)]])
    is_leaf = (children < 0) & np.isfinite(bvh.bounds[:, 0])
    # Leaves are stored in depth-first order, so a group's blocks follow those of the leaves
    # in the nodes before its root.
    n_blocks = np.where(is_leaf, leaf_span(~children)[1], 0)
    block_first = np.concatenate([[0], np.cumsum(n_blocks.sum(axis=1))])[node_first]
    prims = bvh.blocks.prims           # made local to each group in place
    blocks = bvh.blocks.packed
    out = []
    for g in range(n_groups):
        n0, n1, b0, b1 = node_first[g], node_first[g + 1], block_first[g], block_first[g + 1]
        if ranges[g]:
            local = prims[b0:b1]
            np.subtract(local, np.int32(ranges[g]), out=local, where=local >= 0)
        kids = children[n0:n1]
        leaf = is_leaf[n0:n1]
        kids = np.where(kids >= 0, kids - n0,
                        np.where(leaf, ~(~kids - (b0 << LEAF_COUNT_BITS)), -1)).astype(np.int32)
        root = bvh.bounds[n0]
        lo = root[0::2].min(axis=1)
        hi = root[1::2].max(axis=1)
        # The batch's depth bounds each tree's, which is all the stack check needs.
        out.append(Blas(node_records(bvh.bounds[n0:n1], kids), blocks[b0:b1], lo, hi, bvh.depth))
    return out


def _digest(triangles: np.ndarray, how: bytes) -> bytes:
    """A BLAS's cache key: SHA-256 (faster than blake2b where the CPU has SHA instructions)
    of how it is built and of its triangles' bytes, read in place."""
    digest = hashlib.sha256(how + b"\0")
    digest.update(np.ascontiguousarray(triangles))
    return digest.digest()


class BlasCache:
    """BLASes by the bytes of their triangles: a prototype or tree seen in the last scene is
    not built again. Only the newest scene's are kept, and only while they take at most
    `max_bytes`; a larger scene is built whole each time rather than held twice in memory."""

    def __init__(self, max_bytes: int = BLAS_CACHE_BYTES):
        self.max_bytes = max_bytes
        self._by_digest: dict[bytes, Blas] = {}
        self._kinds: set = set()    # (triangles, how built) of the BLASes kept

    def clear(self) -> None:
        self._by_digest = {}
        self._kinds = set()

    def get(self, triangles: np.ndarray, ranges: np.ndarray, bottom_up: np.ndarray,
            builder=SahBuilder) -> tuple[list[Blas], int]:
        """A Blas per group, and how many had to be built. Groups are built `bottom_up` only
        by a builder that `builds_bottom_up`."""
        bottom_up = np.asarray(bottom_up, bool) & builder.builds_bottom_up
        # A scene whose triangle blocks alone (T / BLOCK_WIDTH of them at least) pass max_bytes
        # is not kept, and with none kept from the last scene there is nothing to look up:
        # its triangles are not hashed (a second of a landscape's 30 M triangles).
        if not self._by_digest and len(triangles) * BLOCK_BYTES > self.max_bytes * BLOCK_WIDTH:
            return build_blases(triangles, ranges, bottom_up, builder), len(ranges) - 1
        hows = [b"bottom-up" if up else builder.name.encode() for up in bottom_up]
        kinds = {(int(n), how) for n, how in zip(np.diff(ranges), hows)}

        def digests_of_groups():
            return [_digest(triangles[a:b], how) for a, b, how in zip(ranges[:-1], ranges[1:], hows)]

        # A kept BLAS can only be a group's if it was built the same way from as many triangles.
        if not kinds & self._kinds:
            # Nothing to reuse: the groups are hashed (hashlib lets go of the interpreter)
            # while the device builds them, no copy of the triangles made.
            with ThreadPoolExecutor(1) as hashing:
                digests = hashing.submit(digests_of_groups)
                blases = build_blases(triangles, ranges, bottom_up, builder)
                digests = digests.result()
            return self._keep(digests, dict(zip(digests, blases)), kinds), len(set(digests))
        digests = digests_of_groups()
        missing = sorted({d: g for g, d in enumerate(digests) if d not in self._by_digest}.values())
        built = {}
        if len(missing) == len(digests):       # nothing to reuse: no copy of the triangles
            built = dict(zip(digests, build_blases(triangles, ranges, bottom_up, builder)))
        elif missing:
            parts = [triangles[ranges[g]:ranges[g + 1]] for g in missing]
            sizes = np.array([len(p) for p in parts])
            blases = build_blases(np.concatenate(parts), np.concatenate([[0], np.cumsum(sizes)]),
                                  bottom_up[missing], builder)
            built = {digests[g]: blas for g, blas in zip(missing, blases)}
        return self._keep(digests, built, kinds), len(missing)

    def _keep(self, digests: list[bytes], built: dict, kinds: set) -> list[Blas]:
        """The scene's BLASes, one per digest, from the cache or `built`; they become the
        cache where they fit."""
        keep = {d: self._by_digest.get(d) or built[d] for d in digests}
        size = sum(b.nodes.nbytes + b.blocks.nbytes for b in keep.values())
        self._by_digest = keep if size <= self.max_bytes else {}
        self._kinds = kinds if self._by_digest else set()
        return [keep[d] for d in digests]


def _instance_records(inverse: np.ndarray, entries: np.ndarray, ids: np.ndarray,
                      moves: np.ndarray) -> np.ndarray:
    """layout.INSTANCE (K,): the world-to-object rows, where each enters its prototype, its
    number and whether it moves."""
    records = np.zeros(len(ids), INSTANCE)
    records["object_from_world"] = inverse
    records["entry"], records["id"], records["moves"] = entries, ids, moves
    return records


def _outward(lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """float64 boxes as float32 that contain them, padded by BOX_PAD."""
    pad = BOX_PAD * (np.abs(lo).max(axis=-1, keepdims=True) + np.abs(hi).max(axis=-1, keepdims=True))
    lo32 = (lo - pad).astype(np.float32)
    hi32 = (hi + pad).astype(np.float32)
    lo32 = np.where(lo32 > lo - pad, np.nextafter(lo32, np.float32(-np.inf)), lo32)
    hi32 = np.where(hi32 < hi + pad, np.nextafter(hi32, np.float32(np.inf)), hi32)
    return lo32, hi32


BOX_SLICE = 1 << 15     # world_boxes' boxes at a time


def world_boxes(transforms: np.ndarray | None, lo: np.ndarray, hi: np.ndarray):
    """Object-space boxes (K, 3) through per-box affines (K, 3, 4), or None for the identity,
    as float32 world boxes that contain them."""
    lo, hi = lo.astype(np.float64), hi.astype(np.float64)
    if transforms is not None:
        # Each world axis spans the translation plus, for each object axis, the lesser and
        # the greater of its two ends' terms (Arvo's box transform, as refit.cl's
        # instance_box), far less work than moving the eight corners. A slice at a time, so
        # that the temporaries of a million boxes stay small.
        for a in range(0, len(lo), BOX_SLICE):
            part = slice(a, a + BOX_SLICE)
            m = transforms[part].astype(np.float64)
            low, high = m[:, :, :3] * lo[part, None, :], m[:, :, :3] * hi[part, None, :]
            lo[part] = m[:, :, 3] + np.minimum(low, high).sum(axis=2)
            hi[part] = m[:, :, 3] + np.maximum(low, high).sum(axis=2)
    return _outward(lo, hi)


def two_level(layout: Layout, blases: list[Blas], builder=SahBuilder) -> tuple[dict, int, dict]:
    """The arrays of "bvh" for `layout` with a Blas per prototype: every BLAS, one after
    another, then the TLAS, whose root goes to the kernels as the accel's root (a node, or
    layout.ENTER_INSTANCE_0). Returns (arrays, root, {"tlas build": seconds}). `blases` is
    emptied as its blocks are copied, so that a BLAS nothing else keeps is freed as soon as it
    is copied, not after the whole scene's copy is made.

    When every prototype is placed once where it is (`layout.placed_once`), the scene is one
    tree: the TLAS's leaves link straight into the BLASes, and the kernels enter it through a
    single identity instance, numbered 0, so that a ray never stops to change instance on its
    way down (prims are numbered scene-wide then, as in flat mode). One prototype needs no
    TLAS at all."""
    start = time.perf_counter()
    proto_lo = np.array([b.lo for b in blases]).reshape(-1, 3)
    proto_hi = np.array([b.hi for b in blases]).reshape(-1, 3)
    blas_depth = max(b.depth for b in blases)
    # The BLASes renumbered into one array of nodes and one of blocks, prims by the
    # prototype's first triangle; a lone BLAS's blocks are used as built, without a copy.
    lone = len(blases) == 1
    node_counts = np.array([len(b.nodes) for b in blases])
    block_counts = np.array([len(b.blocks) for b in blases], np.int64)
    node_first = np.concatenate([[0], np.cumsum(node_counts)[:-1]])
    block_first = np.concatenate([[0], np.cumsum(block_counts)[:-1]])
    # One aligned array for the BLASes' nodes and the TLAS's after them, so that neither is
    # copied again: the TLAS has a leaf per instance at most, and a tree of L leaves has at
    # most L nodes (each has two children or more, or is the root). The rows past the TLAS
    # are never touched, so they take no memory.
    n_blas = int(node_counts.sum())
    store = aligned_empty((n_blas + max(layout.n_instances, 1), NODE_ROWS, NODE_WIDTH), np.float32)
    nodes = store[:n_blas]
    # Filled as the BLASes are let go, not mapped whole while they are all still held.
    blocks = (blases[0].blocks if lone else
              filled_empty((int(block_counts.sum()), BLOCK_ROWS, BLOCK_WIDTH), np.float32))
    # A BLAS's own blocks carry no outline marks (the builders write none, and marking a lone
    # BLAS's blocks copies them), so a scene without leaf outlines has none to make or clear.
    marks = layout.cutout is not None
    # Each BLAS is let go once both its nodes and its blocks are copied.
    for g, (n0, b0) in enumerate(zip(node_first, block_first)):
        b = blases.pop(0)
        if not lone:
            # Its prims renumbered by its prototype's first triangle and its leaf outlines
            # marked while its blocks are in the cache, not in passes over the whole scene's.
            copied = blocks[b0:b0 + len(b.blocks)]
            copied[:] = b.blocks
            prims = copied[:, BLOCK_PRIM_ROW].view(np.int32)
            np.add(prims, np.int32(layout.ranges[g]), out=prims, where=prims >= 0)
            if marks:
                mark_cutouts(copied, layout.cutout, in_place=True)
        own = nodes[n0:n0 + len(b.nodes)]
        own[:] = b.nodes
        # A leaf's link moves by its BLAS's first block.
        kids = own[:, NODE_CHILD_ROW].view(np.int32)
        leaf = (kids < 0) & np.isfinite(own[:, 0])
        kids[leaf] = ~(~kids[leaf] + (int(b0) << LEAF_COUNT_BITS))
    # In place: an inner link moves by its BLAS's first node.
    kids = nodes[:, NODE_CHILD_ROW].view(np.int32)
    np.add(kids, np.repeat(node_first, node_counts).astype(np.int32)[:, None], out=kids,
           where=kids >= 0)
    if not len(blocks):     # OpenCL has no empty buffers
        blocks = mark_cutouts(np.zeros((1, BLOCK_ROWS, BLOCK_WIDTH), np.float32), layout.cutout, True)
    elif lone and marks:    # a lone BLAS's prims are already the scene's; the cache may keep it
        blocks = mark_cutouts(blocks, layout.cutout, in_place=False)

    # A TLAS leaf per instance (those of empty prototypes are left out), entering its BLAS at
    # the root. Opening the BLASes' upper nodes into the TLAS (re-braiding) made every
    # instanced scene measured slower: each item it adds is culled by a world box looser than
    # its box in object space, and costs a ray one more instance entry (docs/benchmarks.md).
    instance = np.flatnonzero(np.isfinite(proto_lo[:, 0])[layout.prototype_ids])
    proto = layout.prototype_ids[instance]
    code = node_first[proto].astype(np.int64)
    moved = None if layout.transforms is None else layout.transforms[instance]
    lo, hi = world_boxes(moved, proto_lo[proto], proto_hi[proto])
    merged = layout.placed_once and len(instance) > 0
    tlas_depth = 0
    if len(instance) > 1 or not merged:     # (one merged tree is its BLAS, entered at its root)
        if len(instance):
            tlas = builder.boxes(lo, hi)
            tlas_bounds, tlas_children, tlas_depth = tlas.bounds, tlas.children, tlas.depth
            tlas_children = np.where(tlas_children >= 0, tlas_children + n_blas, tlas_children)
            instance, code = instance[tlas.items], code[tlas.items]
            if merged:   # TLAS leaf ~k links to item k's BLAS node instead
                leaf = tlas_children < 0
                tlas_children[leaf] = code[~tlas_children[leaf]]
                code = np.array([n_blas])
        else:
            tlas_bounds = np.tile(np.array([np.inf, -np.inf], np.float32).repeat(NODE_WIDTH), (1, 3, 1))
            tlas_bounds = tlas_bounds.reshape(1, 6, NODE_WIDTH)
            tlas_children = np.full((1, NODE_WIDTH), -1, np.int32)
            tlas_depth = 1
        tlas_nodes = node_records(tlas_bounds, tlas_children.astype(np.int32))
        store[n_blas:n_blas + len(tlas_nodes)] = tlas_nodes
        nodes = store[:n_blas + len(tlas_nodes)]
    # A ray leaves at most NODE_WIDTH - 1 siblings on the stack at each node on its way down.
    if stack_entries(tlas_depth + blas_depth) > STACK_SIZE:
        raise ValueError(f"a TLAS of depth {tlas_depth} over BLASes {blas_depth} levels deep "
                         f"needs {stack_entries(tlas_depth + blas_depth)} stack entries; the "
                         f"kernels hold {STACK_SIZE}")
    root = n_blas
    if merged:
        instance, code, root = np.zeros(1, np.int64), code[:1], ENTER_INSTANCE_0

    # One record per TLAS leaf, in its order: the instance's inverse and where to enter.
    records = _instance_records(layout.inverses()[instance], code, instance, layout.moves()[instance])
    if not len(records):      # OpenCL has no empty buffers
        records = np.zeros(1, INSTANCE)
    arrays = {"bvh nodes": nodes, "links": np.zeros(1, np.int32), "triangle blocks": blocks,
              "instances": records}
    return arrays, root, {"tlas build": time.perf_counter() - start}


def sphere_arrays(layout: Layout) -> dict:
    """The paper's layout: each prototype's triangles in blocks of BLOCK_WIDTH, and per instance
    its prototype's bounding sphere in world space, grown to contain every vertex."""
    triangles, ranges = np.asarray(layout.triangles), layout.ranges
    n_protos = len(ranges) - 1
    counts = np.diff(ranges)
    blocks_per_proto = -(-counts // BLOCK_WIDTH)
    links = np.concatenate([[0], np.cumsum(blocks_per_proto)]).astype(np.int32)
    owner = np.repeat(np.arange(n_protos), blocks_per_proto)
    starts = ranges[:-1][owner] + BLOCK_WIDTH * (np.arange(links[-1]) - links[:-1][owner])
    block_counts = np.minimum(BLOCK_WIDTH, ranges[1:][owner] - starts)
    blocks = TriangleBlocks.from_groups(triangles, np.arange(len(triangles)), starts, block_counts)

    # Each prototype's vertices lie together: a reduction over each run, empty ones left out.
    vertex_owner = np.repeat(np.arange(n_protos), 3 * counts)
    vertices = triangles.reshape(-1, 3).astype(np.float64)
    filled = np.flatnonzero(counts)
    starts = 3 * ranges[:-1][filled]
    lo, hi, reach = np.zeros((n_protos, 3)), np.zeros((n_protos, 3)), np.zeros(n_protos)
    if len(filled):
        lo[filled] = np.minimum.reduceat(vertices, starts)
        hi[filled] = np.maximum.reduceat(vertices, starts)
    centres = (lo + hi) / 2
    if len(filled):
        reach[filled] = np.maximum.reduceat(
            np.linalg.norm(vertices - centres[vertex_owner], axis=1), starts)

    ids = layout.prototype_ids
    centre, radius = centres[ids], reach[ids]
    if layout.transforms is not None:
        m = layout.transforms.astype(np.float64)
        centre = apply(m, centre[:, None])[:, 0]
        radius = radius * np.linalg.norm(m[:, :, :3], ord=2, axis=(1, 2))
    radius = radius * (1 + SPHERE_PAD) + SPHERE_PAD * np.abs(centre).max(axis=1, initial=0.0)
    records = _instance_records(layout.inverses(), ids, np.arange(layout.n_instances), layout.moves())
    packed = blocks.packed if len(blocks.packed) else np.zeros((1, BLOCK_ROWS, BLOCK_WIDTH), np.float32)
    packed = mark_cutouts(packed, layout.cutout, in_place=True)
    return {"spheres": np.column_stack([centre, radius]).astype(np.float32), "block ranges": links,
            "triangle blocks": packed, "instances": records}
