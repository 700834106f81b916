"""Refitting an accel to a moved copy of the geometry it was built for (a forest posed in the
wind): the BVH's topology is kept, its triangle blocks are packed again from the new triangles
and its boxes made again bottom up, in OpenCL (kernels/refit.cl), without a build.

What may be refit: `structure(geometry)`, the same for a moved copy (the same triangle counts,
object ranges, material ids, materials and uvs, which the kernels read for the leaves'
outlines; an InstancedMesh's prototypes' counts, ids and uvs and its instances' prototypes,
their transforms free to change). A refit always starts from the
topology of the accel's build, never from the last refit's, so its quality does not drift
from frame to frame; `Refit.run` returns the refit's SAH cost over the build's, by which the
Renderer rebuilds (REBUILD_COST).

A Posed frame (geometry/skin.py) is posed here too, its skinned triangles written into the
refit's by kernels/skin.cl (Refit.skin): a forest in the wind reaches the device as its bones
and its cards' flutter, a fraction of its triangles' bytes, instead of its triangles.

Imports numpy, pyopencl and device.py, layout.py of trace/, and geometry/ (meshes,
instances and skins); nothing above trace/.
"""

from __future__ import annotations

import numpy as np
import pyopencl as cl

from . import device as devices
from .layout import BLOCK_ROWS, BLOCK_WIDTH, NODE_CHILD_ROW, NODE_ROWS, NODE_WIDTH
from ..geometry.instances import InstancedMesh, inverse_affines
from ..geometry.mesh import Mesh
from ..geometry.skin import Posed

# A refit whose SAH cost grows past this many times its build's is built afresh instead.
# Refits of the default 20 trees cost 1.02 times the build at 10 m/s, 1.08 at 25 m/s and 1.13
# at 60 m/s, 10 s in, and trace within a few percent as fast as a fresh build of the posed
# forest (scripts/bench_wind_frames.py): a BVH's cost rises only where branches sweep their
# leaves' boxes over their neighbours'.
REBUILD_COST = 1.25


def structure(geometry) -> tuple:
    """What a moved copy of `geometry` (a Mesh, an InstancedMesh or a triangle soup) shares
    with it, compared by same_structure: a refit of one fits the other."""
    if isinstance(geometry, InstancedMesh):
        return ("instanced", geometry.materials, geometry.prototype_ids,
                *((len(p.triangles), p.material_ids, p.uvs, p.bottom_up_objects)
                  for p in geometry.prototypes))
    if isinstance(geometry, Mesh):
        return ("mesh", geometry.materials, len(geometry.triangles), geometry.material_ids,
                geometry.uvs, geometry.object_ids, geometry.bottom_up_objects,
                geometry.ground_objects)
    return ("soup", len(geometry))


def same_structure(a: tuple, b: tuple) -> bool:
    """Whether two structure() tuples are equal: arrays by identity first (a posed Mesh shares
    its still mesh's ids, as dataclasses.replace leaves them), else by value."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b):
        if isinstance(x, tuple) and isinstance(y, tuple):
            if not same_structure(x, y):
                return False
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            if x is not y and not (isinstance(x, np.ndarray) and isinstance(y, np.ndarray)
                                   and x.shape == y.shape and np.array_equal(x, y)):
                return False
        elif x != y:
            return False
    return True


def node_heights(nodes: np.ndarray, tlas_first: int) -> np.ndarray:
    """int (N,): each node's height, 0 for one whose children are all leaves, else one more
    than its highest inner child's. The TLAS's nodes (from tlas_first on), whose leaves enter
    the BLASes, are put above every BLAS node."""
    kids = nodes[:, NODE_CHILD_ROW].view(np.int32)
    inner = (kids >= 0) & np.isfinite(nodes[:, 0])
    safe = np.where(inner, kids, 0)
    height = np.zeros(len(nodes), np.int64)
    while True:     # one level more settles each round: as many rounds as the trees are deep
        grown = np.where(inner, height[safe], -1).max(axis=1, initial=-1) + 1
        if np.array_equal(grown, height):
            break
        height = grown
    if tlas_first < len(nodes):
        height[tlas_first:] += height[:tlas_first].max(initial=-1) + 1
    return height


def tree_roots(nodes: np.ndarray, n_blas: int) -> tuple[np.ndarray, np.ndarray]:
    """The root node of each BLAS among the first n_blas nodes, and of the TLAS after them if
    there is one, and each tree's count of nodes, in node order: a tree's nodes follow its
    root depth first, a BLAS's root is the BLAS node no other BLAS node links to, the TLAS's
    its first node."""
    kids = nodes[:n_blas, NODE_CHILD_ROW].view(np.int32)
    inner = (kids >= 0) & np.isfinite(nodes[:n_blas, 0])
    linked = np.zeros(n_blas + 1, bool)
    linked[np.where(inner, kids, n_blas)] = True
    roots = np.flatnonzero(~linked[:n_blas])
    if n_blas < len(nodes):
        roots = np.append(roots, n_blas)
    return roots, np.diff(np.concatenate([roots, [len(nodes)]]))


class Refit:
    """An accel's BVH on the device in buffers of its own, with what refitting it takes: the
    nodes by height (refit.cl's launches), the instance records' object-to-world rows and
    the build's SAH costs.

    renderer: the Renderer whose device holds it; nodes, blocks: the built node records and
    triangle blocks (device buffers, copied here once: the build's may be read in place from
    arrays the BLAS cache keeps) and the bytes of the triangles they hold; records: the
    instance records (host, layout.INSTANCE); transforms: each instance's object-to-world
    affine (float32 (N, 3, 4)), None for the identity; n_blas: the BLASes' nodes, the first
    of the array (a TLAS follows them); tlas_first: the first node whose leaves are instance
    records (the node count where there are none)."""

    def __init__(self, renderer, nodes: cl.Buffer, n_nodes: int, blocks: cl.Buffer,
                 n_blocks_bytes: int, n_triangle_bytes: int, records: np.ndarray, transforms,
                 n_blas: int, tlas_first: int):
        self.renderer = renderer
        host = np.empty((n_nodes, NODE_ROWS, NODE_WIDTH), np.float32)
        renderer.download(host, nodes)
        self.n_blas, self.tlas_first = n_blas, tlas_first
        self.roots, self.weights = tree_roots(host, n_blas)
        height = node_heights(host, tlas_first)
        order = np.argsort(height, kind="stable").astype(np.int32)
        self.levels = np.concatenate([[0], np.cumsum(np.bincount(height))])
        # The BLAS nodes' leaves, which hold every block: a work-item packs each.
        links = host[:n_blas, NODE_CHILD_ROW].view(np.int32).ravel()
        leaves = np.flatnonzero((links < 0) & np.isfinite(host[:n_blas, 0]).ravel()).astype(np.int32)
        self.leaf_slots, self.n_leaves = renderer.upload("refit leaf slots", leaves), len(leaves)
        self.level_nodes = renderer.upload("refit order", order)
        self.nodes = renderer.own_buffer("bvh nodes", host.nbytes, nodes)
        self.blocks = renderer.own_buffer("triangle blocks", n_blocks_bytes, blocks)
        # The triangles the blocks are packed from, written before each run.
        self.triangles = renderer.own_buffer("refit triangles", n_triangle_bytes)
        self.n_blocks = n_blocks_bytes // (4 * BLOCK_ROWS * BLOCK_WIDTH)
        self.block_box = renderer.output("refit block boxes", 32 * self.n_blocks)
        self.node_boxes = renderer.output("refit node boxes", 32 * n_nodes)
        self.records = records
        self.n_nodes = n_nodes
        self.transforms = transforms
        self.to_world = renderer.upload("instance transforms", self._to_world(transforms))
        self.node_costs = renderer.output("refit node costs", 8 * n_nodes)
        self.build_costs = self.costs()
        self._skin: tuple | None = None     # (the Skin, its tables on the device)
        self._parts: tuple | None = None    # (a Posed frame's parts, their table on the device)

    def _to_world(self, transforms) -> np.ndarray:
        """float32 (K, 3, 4): each instance record's object-to-world rows."""
        if transforms is None:
            return np.broadcast_to(np.eye(3, 4, dtype=np.float32), (len(self.records), 3, 4)).copy()
        return np.ascontiguousarray(transforms[self.records["id"]], np.float32)

    def move_instances(self, transforms) -> bool:
        """Take the instances' new object-to-world affines (float32 (N, 3, 4), or None for
        the identity), the records' rows and `moves` made again from them; returns whether
        they changed (and the records must go to the device)."""
        if transforms is self.transforms or (transforms is not None and self.transforms is not None
                                             and np.array_equal(transforms, self.transforms)):
            return False
        self.transforms = transforms
        forward = self._to_world(transforms)
        # Inverted once per instance, not per record: an instance enters its BLAS at many
        # records (a TLAS leaf per subtree).
        if transforms is None:
            m, of_record = np.eye(3, 4)[None], np.zeros(len(self.records), np.intp)
        else:
            m, of_record = transforms.astype(np.float32).astype(np.float64), self.records["id"]
        self.records["object_from_world"] = inverse_affines(m)[of_record]
        self.records["moves"] = ~(forward == np.eye(3, 4, dtype=np.float32)).all(axis=(1, 2))
        self.to_world = self.renderer.upload("instance transforms", forward)
        return True

    def skin(self, posed: Posed, prototype_first: np.ndarray, normals: cl.Buffer | None,
             bark_normals: bool = True) -> None:
        """Pose `posed`'s skinned parts into `self.triangles`, and their normal codes into
        `normals` where given (kernels/skin.cl: skin_bark, skin_cards), the bark's (its still
        ones) only with `bark_normals`; part p's triangles are
        prototype_first[p] to prototype_first[p + 1] - 1 in the kernels' numbering. The skin's
        tables go to the device once, the parts' group tables once per frame structure, the
        bones and flutter each frame."""
        r = self.renderer
        skin = posed.skin
        if self._skin is None or self._skin[0] is not skin:
            self._skin = self._parts = None     # the last skin's tables first
            self._skin = (skin, {name: r.upload(f"skin {name}", np.ascontiguousarray(getattr(skin, name)))
                                 for name in ("still", "normals", "bones", "bark_rows", "card_row",
                                              "cards_by_row", "frames", "card_bone")})
        if self._parts is None or self._parts[0] != posed.parts:
            self._parts = (posed.parts, *self._part_tables(posed, prototype_first))
        _, bark_parts, card_parts = self._parts
        tables = self._skin[1]
        kernels, local = r.refit_kernels
        affines, flutter = (self._written(name, np.ascontiguousarray(a, np.float32))
                            for name, a in (("skin bones", posed.bones), ("skin flutter", posed.flutter)))
        into = normals if normals is not None else self.triangles
        n_bones, n_cards = np.int32(posed.bones.shape[1]), np.int32(posed.flutter.shape[1])
        launches = (("skin_bark", bark_parts, normals is not None and bark_normals,
                     (tables["still"], tables["normals"], tables["bones"], tables["bark_rows"],
                      affines, n_bones)),
                    ("skin_cards", card_parts, normals is not None,
                     (tables["cards_by_row"], tables["card_row"], tables["frames"],
                      tables["card_bone"], affines, n_bones, flutter, n_cards)))
        with devices.device_errors(r.device, "posing the frame failed"):
            for name, (groups, n_groups), write_normals, args in launches:
                if n_groups:
                    kernels[name].set_args(self.triangles, into, np.int32(write_normals), *args,
                                           groups)
                    cl.enqueue_nd_range_kernel(r.queue, kernels[name], (n_groups * local,), (local,))

    def _written(self, name: str, array: np.ndarray) -> cl.Buffer:
        """A buffer of this refit's own holding `array`, made once and written again each
        frame (the renderer's output buffers, by name); the write runs on with the queue,
        which the refit finishes before `array` may go."""
        buffer = self.renderer.output(name, max(4, array.nbytes))
        cl.enqueue_copy(self.renderer.queue, buffer, array, is_blocking=False)
        return buffer

    def _part_tables(self, posed: Posed, prototype_first: np.ndarray) -> tuple:
        """skin.cl's group tables of a Posed frame's skinned parts, for skin_bark (over the
        skin's bark_rows) and skin_cards (over its cards_by_row): each on the device with its
        count of work-groups, a part's rows a run of whole groups of the refit's local size."""
        skin, local = posed.skin, self.renderer.refit_kernels[1]
        skinned = [(t, part) for t, part in enumerate(posed.parts) if part is not None]
        out = np.array([prototype_first[t] for t, _ in skinned], np.int64)
        count = np.array([prototype_first[t + 1] for t, _ in skinned], np.int64) - out
        start = np.array([first for _, (_, first) in skinned], np.int64)
        moment = np.array([k for _, (k, _) in skinned], np.int64)
        tables = []
        for rows in (skin.bark_rows, skin.card_row[skin.cards_by_row]):
            lo, hi = np.searchsorted(rows, start), np.searchsorted(rows, start + count)
            groups = -(-(hi - lo) // local)
            part = np.repeat(np.arange(len(lo)), groups)
            within = np.arange(len(part)) - np.repeat(np.cumsum(groups) - groups, groups)
            first = lo[part] + local * within
            table = np.column_stack((first, (out - start)[part], moment[part],
                                     np.minimum(local, hi[part] - first))).astype(np.int32)
            tables.append((self.renderer.upload("skin groups", table), len(table)))
        return tuple(tables)

    def run(self, instances: cl.Buffer) -> float:
        """Refit to the triangles in `self.triangles` (float32 (T, 3, 3) in the blocks'
        numbering) under the instance records `instances` (on the device): the blocks
        repacked and the boxes made again: a launch for the leaves (their blocks) and one per
        height of nodes;
        returns the SAH cost over the build's."""
        r = self.renderer
        kernels, local = r.refit_kernels

        def run(name, n, *args):
            if n == 0:
                return
            kernels[name].set_args(*args)
            cl.enqueue_nd_range_kernel(r.queue, kernels[name], (-(-n // local) * local,), (local,))

        with devices.device_errors(r.device, "the BVH refit failed"):
            run("refit_leaves", self.n_leaves, self.nodes, self.blocks, self.triangles,
                self.block_box, self.leaf_slots, np.int32(self.n_leaves))
            for first, end in zip(self.levels[:-1], self.levels[1:]):
                n = int(end - first)
                run("refit_nodes", n, self.nodes, self.node_boxes, self.block_box, self.level_nodes,
                    np.int32(first), np.int32(n), np.int32(self.tlas_first), instances,
                    self.to_world)
        return float(np.average(self.costs() / self.build_costs, weights=self.weights))

    def costs(self) -> np.ndarray:
        """float64: each tree's SAH cost over its own root's box (bvh.BVH.sah_cost's measure:
        each inner child's area, each BLAS leaf's times its float8 tests, a TLAS leaf's once,
        over the root's), the nodes' parts summed on the device (refit.cl refit_costs). Each
        tree alone: the ground's large boxes, which never move, would hide what the trees'
        refits cost in one sum."""
        r = self.renderer
        kernels, local = r.refit_kernels
        kernel = kernels["refit_costs"]
        kernel.set_args(self.nodes, np.int32(self.n_nodes), np.int32(self.n_blas), self.node_costs)
        with devices.device_errors(r.device, "the refit's cost failed"):
            cl.enqueue_nd_range_kernel(r.queue, kernel, (-(-self.n_nodes // local) * local,), (local,))
            parts = r.download(np.empty((self.n_nodes, 2), np.float32), self.node_costs)
        sums = np.add.reduceat(parts[:, 0].astype(np.float64), self.roots) if len(self.roots) else np.zeros(0)
        box = parts[self.roots, 1].astype(np.float64)
        return np.where(box > 0, 1.0 + sums / np.where(box > 0, box, 1.0), 1.0)
