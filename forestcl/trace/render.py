"""The Renderer: device buffers, bounded kernel launches, image assembly, ray queries.

Imports pyopencl and the rest of trace/, geometry/ and params; nothing of app/.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
import pyopencl as cl

from . import device as devices
from .accel import BlasCache, Layout, merge_objects, sphere_arrays, two_level
from .build import PlocBuilder
from .bvh import SahBuilder
from ..geometry.instances import InstancedMesh
from ..geometry.leaves import outline_image
from ..geometry.mesh import Mesh, flat_normals, joined, mapped_zeros
from ..geometry.skin import Posed
from ..params import BARK_PATTERNS, SOIL_COLOR, Material, check_int
from .layout import BLOCK_ROWS, BLOCK_WIDTH, CAMERA, LIGHT, MATERIAL, NODE_ROWS, \
    NODE_WIDTH, OUTLINE_NONE, PACKET_WIDTHS, SAMPLING, SHADING, SKY_LIGHT, SOIL, TILE, WINDOW
from .refit import REBUILD_COST, Refit, same_structure, structure
from .registry import DEFAULT_ACCEL, DEFAULT_BUILDER, check_builder
from .scene import AOVS, AUTO_EXPOSURE_CLIPPED, AUTO_EXPOSURE_KEY, AUTO_EXPOSURE_MOST, MAX_SPP, \
    PASS_SPP, Light, Scene, sample_passes, soil_map
from .sky import SRGB_BUCKET_CODES, SRGB_LEVELS, sky_irradiance, srgb_to_linear

# Work-items per launch: small enough that a GPU's watchdog never trips and progress can be
# reported, large enough to keep every compute unit busy.
MAX_LAUNCH_ITEMS = 1 << 16
# The most memory a launch's camera hits from packets take (render.cl's camera_hits).
PACKET_HITS_BYTES = 64 << 20
# The largest buffer of one call's rays or results a Renderer keeps for the next call
# (Renderer.output): a million rays' origins are 12 MB.
KEPT_BYTES = 64 << 20
# The picture an auto exposure is metered on: a quarter of the picture's width, at least 16
# and at most 128 pixels wide (1% of a 1280 x 720 picture's pixels), 1 sample per pixel.
METER_WIDTH = (16, 128)
# Rec. 709's luminance of linear sRGB.
LUMINANCE = (0.2126, 0.7152, 0.0722)
# The local size unless one is given: a tile of pixels. Left to choose, PoCL takes groups
# large enough that its per-work-item copies of the traversal stack miss the caches.
DEFAULT_WORK_GROUP_SIZE = TILE * TILE


# The render kernel's arguments (kernels/render.cl), as named parts in the kernel's order: the
# scene's and the picture's, the same for every launch. Each launch's range and outputs follow
# them, as for every kernel (Renderer.launch).
RENDER_ARGS = ("accel", "shading buffers", "shading", "soil grid", "sky buffers", "sky light",
               "camera", "samples", "sampling", "srgb", "window")


def render_args(parts: dict) -> list:
    """The kernel's argument list from its named parts (each a list), in the kernel's order;
    ValueError if a part is missing or unknown."""
    if set(parts) != set(RENDER_ARGS):
        raise ValueError(f"the render kernel takes the parts {RENDER_ARGS}, got {tuple(parts)}")
    return [arg for name in RENDER_ARGS for arg in parts[name]]


@dataclass(frozen=True)
class _SceneBuffers:
    """What a mesh's rendering keeps on the device, made once per mesh (a refit for a moved
    copy keeps all but the normals and the soil): its accel (which holds
    the materials, each triangle's material id and uvs), the vertex normal codes, each instance's first
    triangle (n_firsts of them, searched for a hit's instance with search_firsts), the soil map
    and its grid (layout.SOIL)."""

    accel: "Accel"
    normals: cl.Buffer
    firsts: cl.Buffer
    n_firsts: int
    search_firsts: bool
    soil_map: cl.Buffer
    soil_grid: np.ndarray


def _still_of(mesh):
    """The still forest of a Posed frame, else the mesh itself."""
    return mesh.still if isinstance(mesh, Posed) else mesh


def _vertex_normals(geometry) -> np.ndarray:
    """uint32 (T, 3): the normal codes of a Mesh, an InstancedMesh's prototypes one after the
    other (as Layout puts their triangles) or a triangle soup (its face normals)."""
    if isinstance(geometry, InstancedMesh):
        return joined([p.vertex_normals() for p in geometry.prototypes], np.uint32)
    if isinstance(geometry, Mesh):
        return geometry.vertex_normals()
    return flat_normals(geometry)


def _parts(geometry, what: str) -> list[np.ndarray]:
    """The geometry's "triangles" (float32) or vertex "normals" (codes, uint32) as the
    kernels number them, in contiguous parts: an InstancedMesh's prototype by prototype, as
    Layout puts them, else whole (a Mesh, a soup)."""
    meshes = geometry.prototypes if isinstance(geometry, InstancedMesh) else (geometry,)
    if what == "triangles":
        return [np.ascontiguousarray(m.triangles if isinstance(m, Mesh) else m, np.float32)
                for m in meshes]
    return [np.ascontiguousarray(_vertex_normals(m), np.uint32) for m in meshes]


def _vertex_uvs(geometry) -> np.ndarray:
    """float32 (T, 3, 2): the surface coordinates as _vertex_normals orders the normals, zeros
    where there are none."""
    if isinstance(geometry, InstancedMesh):
        return joined([p.vertex_uvs() for p in geometry.prototypes], np.float32)
    if isinstance(geometry, Mesh):
        return geometry.vertex_uvs()
    return mapped_zeros((len(geometry), 3, 2), np.float32)


def _check_triangles(triangles) -> np.ndarray:
    triangles = np.asarray(triangles)
    if triangles.ndim != 3 or triangles.shape[1:] != (3, 3):
        raise ValueError(f"triangles must have shape (T, 3, 3), got {triangles.shape}")
    triangles = np.ascontiguousarray(triangles, dtype=np.float32)
    if not np.isfinite(triangles).all():
        raise ValueError("triangles must be finite (no NaN or inf vertices)")
    return triangles


def _check_rays(origins, directions) -> tuple[np.ndarray, np.ndarray]:
    origins = np.ascontiguousarray(origins, dtype=np.float32)
    directions = np.ascontiguousarray(directions, dtype=np.float32)
    for name, a in (("origins", origins), ("directions", directions)):
        if a.ndim != 2 or a.shape[1] != 3:
            raise ValueError(f"{name} must have shape (R, 3), got {a.shape}")
        # The extremes are NaN or infinite if any value is: two passes and no temporaries,
        # far cheaper than isfinite() on many rays.
        if a.size and not (np.isfinite(a.min()) and np.isfinite(a.max())):
            raise ValueError(f"{name} must be finite")
    if len(origins) != len(directions):
        raise ValueError(f"origins and directions must have the same length, got "
                         f"{len(origins)} and {len(directions)}")
    magnitude = directions.view(np.int32) & 0x7fffffff      # +-0 is 0
    if len(directions) and (magnitude[:, 0] | magnitude[:, 1] | magnitude[:, 2]).min() == 0:
        raise ValueError("directions must be non-zero vectors")
    return origins, directions


def _check_window(window, scene: Scene) -> tuple[int, int, int, int]:
    """(x0, y0, x1, y1) within the image, non-empty; the whole image for None."""
    if window is None:
        return 0, 0, scene.width, scene.height
    try:
        x0, y0, x1, y1 = (int(v) for v in window)
        ok = 0 <= x0 < x1 <= scene.width and 0 <= y0 < y1 <= scene.height
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"window must be (x0, y0, x1, y1) with 0 <= x0 < x1 <= {scene.width} and "
                         f"0 <= y0 < y1 <= {scene.height}, got {window!r}")
    return x0, y0, x1, y1


def sample_pattern(spp: int) -> np.ndarray:
    """float32 (spp, 2): where in the pixel each of its rays goes, the same for every pixel.
    A Hammersley set shifted to the strata's centres: x = (i + 1/2) / spp and y the bit-reversed
    i plus 1/(2 spp). One row per column stratum, and for 4, 16 or 64 one per cell of the square
    grid too; 1 sample is the pixel's centre."""
    i = np.arange(spp)
    bits = max(1, (spp - 1).bit_length())
    reversed_i = np.array([int(f"{k:0{bits}b}"[::-1], 2) for k in i]) / 2.0 ** bits
    return np.column_stack([(i + 0.5) / spp, reversed_i + 0.5 / spp]).astype(np.float32)


def pixel_samples(spp: int) -> np.ndarray:
    """float32 (spp, 2): where in the pixel each camera ray goes, in the passes of
    scene.sample_passes(spp) (whatever passes a Renderer takes, the pattern is this one).

    One pass has sample_pattern(spp). With more, pass k of K has its n samples where
    sample_pattern(n) puts them, each moved within its cell of that pattern (1/n wide, one
    bit-reversal step high) by pass k's point of sample_pattern(K) less the cell's centre,
    wrapping round the pixel: every pass is stratified alone, so the picture after any pass is
    a fair preview, and the passes together fill the cells evenly (4096 samples: one in each
    column of 1/4096 of the pixel and in each row)."""
    passes = sample_passes(spp)
    if len(passes) == 1:
        return sample_pattern(spp)
    shifts = sample_pattern(len(passes)).astype(np.float64) - 0.5
    parts = []
    for (first, end), shift in zip(passes, shifts):
        n = end - first
        cell = np.array([1.0 / n, 0.5 ** max(1, (n - 1).bit_length())])
        parts.append((sample_pattern(n) + shift * cell) % 1.0)
    return np.concatenate(parts).astype(np.float32)


def _packed_lights(lights) -> np.ndarray:
    """layout.LIGHT (L,), in linear light: a point light's position, or a sun's direction
    towards it, and its colour times its intensity. A sun with a disc becomes one directional
    light per sample direction, sharing its power."""
    records = []
    for light in lights:
        power = srgb_to_linear(light.color) * light.intensity
        if isinstance(light, Light):
            records.append((light.position, 1.0, power))
            continue
        directions = light.sample_directions()
        records += [(d, 0.0, power / len(directions)) for d in directions]
    packed = np.zeros(len(records), LIGHT)
    for record, (where, is_point, power) in zip(packed, records):
        record["where"], record["is_point"], record["power"] = where, is_point, power
    return packed


def check_aovs(names) -> tuple[str, ...]:
    """The AOV names in AOVS' order, each once, or ValueError naming the unknown one."""
    names = tuple(names)
    for name in names:
        if name not in AOVS:
            raise ValueError(f"aovs: unknown layer {name!r}; allowed: {', '.join(AOVS)}")
    return tuple(name for name in AOVS if name in names)


def aov_layers(hits: np.ndarray, accel: "Accel", names=AOVS) -> dict[str, np.ndarray]:
    """The AOVs `names` of the render kernel's camera hits (float32 (h, w, 4, 4)): depth,
    float32 (h, w); normal, albedo and position, float32 (h, w, 3); instance and material,
    int32 (h, w). Only those asked are made: the instance's search is the dearest."""
    ids = hits[..., 0, :].view(np.int32)
    made = {"depth": lambda: np.ascontiguousarray(hits[..., 0, 0]),
            "normal": lambda: np.ascontiguousarray(hits[..., 1, :3]),
            "albedo": lambda: np.ascontiguousarray(hits[..., 2, :3]),
            "position": lambda: np.ascontiguousarray(hits[..., 3, :3]),
            "instance": lambda: accel.hit_instances(ids[..., 1].ravel(),
                                                    ids[..., 2].ravel())[0].reshape(ids.shape[:2]),
            "material": lambda: np.ascontiguousarray(ids[..., 3])}
    return {name: made[name]() for name in names}


def auto_exposure(sums: np.ndarray) -> float:
    """The stops that bring the median luminance of a 1-sample picture's pixels that show
    something (not the sky: float32 (h, w, 4) as Renderer._render keeps them) up to
    AUTO_EXPOSURE_KEY, but no further than leaves AUTO_EXPOSURE_CLIPPED of them white in a
    channel (sunlit leaves near the eye keep their colour), from 0 to AUTO_EXPOSURE_MOST; 0 for
    a picture of the sky alone."""
    shown = sums.reshape(-1, 4)
    shown = shown[shown[:, 3] > 0, :3].astype(np.float64)
    if not len(shown):
        return 0.0
    median = float(np.median(shown @ np.array(LUMINANCE)))
    bright = float(np.quantile(shown.max(axis=1), 1.0 - AUTO_EXPOSURE_CLIPPED))
    stops = min(np.log2(AUTO_EXPOSURE_KEY / median) if median > 0.0 else np.inf,
                -np.log2(bright) if bright > 0.0 else np.inf)
    return float(np.clip(stops, 0.0, AUTO_EXPOSURE_MOST))


def _outlines(materials) -> tuple[list[int], np.ndarray]:
    """Each material's outline image's number (OUTLINE_NONE for a whole card) and uint8
    (N, OUTLINE_SIZE, OUTLINE_SIZE, 2): the distinct outlines' images (geometry/leaves.py), one
    texel where there are none (a buffer is never empty)."""
    kinds = [(m.outline, m.leaves_per_card) for m in materials]
    distinct = list(dict.fromkeys(k for k in kinds if k[0] != "card"))
    numbers = [distinct.index(k) if k[0] != "card" else OUTLINE_NONE for k in kinds]
    if not distinct:
        return numbers, np.zeros((1, 1, 1, 2), np.uint8)
    return numbers, np.stack([outline_image(*k) for k in distinct])


def _packed_materials(materials, outlines: list[int]) -> np.ndarray:
    """layout.MATERIAL (M,): each material's record, its colours in linear light, its outline
    image's number from `outlines`."""
    packed = np.zeros(len(materials), MATERIAL)
    for record, m, outline in zip(packed, materials, outlines):
        record["color"], record["ka"] = srgb_to_linear(m.color), m.ka
        record["specular_color"], record["kd"] = srgb_to_linear(m.specular_color), m.kd
        record["ks"], record["shininess"] = m.ks, m.shininess
        record["translucency"], record["variation"] = m.translucency, m.variation
        record["noise_scale"], record["noise_seed"] = m.noise_scale, m.noise_seed
        record["soil"] = m.soil
        record["outline"] = outline
        record["bark_pattern"] = BARK_PATTERNS.index(m.bark_pattern)
    return packed


class Accel:
    """An acceleration structure on the device, for many ray queries on one scene: a triangle
    soup (float32 (T, 3, 3)), a Mesh or an InstancedMesh. Made by Renderer.prepare(); the
    Renderer builds one per scene for rendering, too.

    buffers: the device buffers of ACCEL_PARAMS (nodes or spheres, block ranges, triangle
    blocks, instance records, each triangle's uvs and material id, the materials and their
    outline images); root: where the kernels' walk starts, the TLAS's root node or
    layout.ENTER_INSTANCE_0 (the scene is one tree, entered through instance 0; 0 for
    "spheres", which has no tree); n_instances: the instance records; moves: whether one moves
    its prototype. timings: seconds of the "blas build" and "tlas build" ("bvh", "flat"), and
    "blases built", how many BLASes were not found in the renderer's cache; after a refit,
    its seconds as "refit" and its SAH cost over the build's as "refit cost"."""

    def __init__(self, renderer: "Renderer", geometry, object_ranges=None, shading: bool = False,
                 moving: bool = False):
        if not isinstance(geometry, (Mesh, InstancedMesh)):
            geometry = _check_triangles(geometry)
        self.renderer = renderer
        mode = renderer.accel
        self.flat = mode == "flat"
        # What refit() needs: the geometry's structure, the build's transforms and, made at
        # the first refit, the BVH in buffers of its own (a Refit).
        self._structure = structure(geometry) if object_ranges is None else None
        self._transforms = geometry.transforms if isinstance(geometry, InstancedMesh) else None
        self._refit: Refit | None = None
        self._own_normals = False
        # The Posed frame structure (skin, parts) whose bark normals the normals buffer holds.
        self._skinned = None
        self._written: dict[str, list] = {}     # _rewrite's parts, by buffer
        if isinstance(geometry, InstancedMesh) and self.flat:
            layout = Layout.of(geometry)
            geometry = geometry.flatten()
        else:
            layout = Layout.of(geometry, object_ranges)
        # Where each prototype's and each instance's triangles start: in the kernel's numbering
        # for "bvh" and "spheres", in the flattened scene's (flat mode's numbering).
        counts = np.diff(layout.ranges)
        self._prototype_first = layout.ranges
        self._prototype_ids = layout.prototype_ids
        self._instance_first = np.concatenate([[0], np.cumsum(counts[layout.prototype_ids])])
        self.n_triangles = int(self._instance_first[-1])
        if self.flat:
            layout = Layout.of(geometry)
        material_ids = layout.material_ids
        self._kernel_triangles = len(layout.triangles)     # as the blocks number them
        self.timings = {}
        self.merged = False     # whether objects share a BLAS (merge_objects)
        # Whether the kernels see one instance (numbered 0) with prims numbered scene-wide.
        self.one_instance = mode != "spheres" and layout.placed_once
        if mode == "spheres":
            arrays = sphere_arrays(layout)
            self.root = 0       # no tree: every instance's sphere is tested
        else:
            if self.flat:    # one BLAS over every triangle, placed once
                layout = Layout(layout.triangles, layout.material_ids,
                                np.array([0, len(layout.triangles)]), np.zeros(1, np.int64), None,
                                np.zeros(1, bool), layout.cutout)
            elif not moving:    # a refit of trees that share a BLAS costs more (merge_objects)
                layout = merge_objects(layout)
                self.merged = len(layout.ranges) < len(self._prototype_first)
            start = time.perf_counter()
            blases, built = renderer.blas_cache.get(layout.triangles, layout.ranges,
                                                    layout.bottom_up, renderer.builder)
            self.timings = {"blas build": time.perf_counter() - start, "blases built": built}
            arrays, self.root, tlas_timing = two_level(layout, blases, renderer.builder)
            self.timings.update(tlas_timing)
            del blases      # what the cache does not keep is freed before the upload
        # The kernels' accel_n_instances (spheres tests each one's sphere).
        self.n_instances = len(arrays["instances"])
        self._records = arrays["instances"].copy()
        self._n_nodes = len(arrays.get("bvh nodes", ()))
        # Whether some instance record moves its prototype (the kernels' accel_moves).
        self.moves = bool(arrays["instances"]["moves"].any())
        total = sum(a.nbytes for a in arrays.values())
        if total > renderer.device.global_mem_size:
            raise MemoryError(f"the scene's {self.n_triangles:,} triangles need {total:,} bytes "
                              f"of device memory; {renderer.device.name.strip()!r} has "
                              f"{renderer.device.global_mem_size:,}")
        # Each host array is let go once on the device (or is the buffer itself, kept in
        # host_arrays), so the scene is never in memory thrice.
        self.host_arrays: list[np.ndarray] = []
        self.buffers = [renderer.upload(name, arrays.pop(name), self.host_arrays)
                        for name in list(arrays)]
        # Each triangle's uvs and material, in the kernels' numbering, and the materials.
        materials = geometry.materials if isinstance(geometry, (Mesh, InstancedMesh)) else (Material(),)
        outlines, images = _outlines(materials)
        self.buffers += [renderer.upload("uvs", _vertex_uvs(geometry), self.host_arrays),
                         renderer.upload("material ids", material_ids, self.host_arrays),
                         renderer.upload("materials", _packed_materials(materials, outlines)),
                         renderer.upload("outlines", images)]
        # With `shading` (for rendering), the vertex normals too.
        self.normals = None
        if shading:
            self.normals = renderer.upload("vertex normals", _vertex_normals(geometry), self.host_arrays)

    def fits(self, geometry) -> bool:
        """Whether `geometry` (not a Posed frame) is a moved copy of what this accel was built
        for, which refit() can fit it to."""
        return self._structure is not None and same_structure(self._structure, structure(geometry))

    def refit(self, geometry) -> bool:
        """Fit this accel to `geometry`, a moved copy of the Mesh, InstancedMesh or triangle
        soup it was built for (refit.structure: the same triangle counts, ids, uvs and
        materials; instances may move), without a build: its BVH keeps the build's topology, its blocks
        hold the new triangles and its boxes are made again on the device ("spheres": the new
        spheres). The vertex normals, where kept, are the new ones; the uvs and material ids
        stay. Returns False, changing nothing, where the structure differs, and False too
        where the refit's SAH cost grew past refit.REBUILD_COST times its build's (the accel
        then holds the refit, right but slower than a build: build afresh)."""
        posed = None
        if isinstance(geometry, Posed):     # skinned on the device where its numbering is kept
            posed, geometry = (geometry, geometry.geometry) if self.renderer.accel == "bvh" \
                else (None, geometry.mesh())

        def skip(parts: list) -> list:
            """The parts, a Posed frame's skinned ones as the bytes Refit.skin writes."""
            if posed is None:
                return parts
            return [part.nbytes if skinned is not None else part
                    for part, skinned in zip(parts, posed.parts)]

        if not isinstance(geometry, (Mesh, InstancedMesh)):
            geometry = _check_triangles(geometry)
        if not self.fits(geometry):
            return False
        r = self.renderer
        start = time.perf_counter()
        transforms = geometry.transforms if isinstance(geometry, InstancedMesh) else None
        if self.flat and transforms is not None:   # flat mode traces the flattened scene
            geometry = geometry.flatten()
        cost = 1.0
        with devices.device_errors(r.device, "the refit's buffers could not be written"):
            if self.normals is not None:
                if not self._own_normals:   # the build's may read the still mesh's in place
                    self.normals = self._replaced(self.normals, r.own_buffer(
                        "vertex normals", 12 * self._kernel_triangles, self.normals))
                    self._own_normals = True
                self._rewrite("normals", self.normals, skip(_parts(geometry, "normals")))
                if posed is None:
                    self._skinned = None
            if r.accel == "spheres":
                arrays = sphere_arrays(Layout.of(geometry))
                self._records = arrays["instances"]
                for at, name in ((0, "spheres"), (2, "triangle blocks"), (3, "instances")):
                    cl.enqueue_copy(r.queue, self.buffers[at], arrays[name])
            else:
                if self._refit is None:
                    self._refit = self._refit_state()
                refit = self._refit
                if not self.flat and refit.move_instances(transforms):
                    cl.enqueue_copy(r.queue, self.buffers[3], refit.records)
                    self._records = refit.records
                self._rewrite("triangles", refit.triangles, skip(_parts(geometry, "triangles")))
                if posed is not None:
                    # A Mesh is one part, whatever BLASes its objects make.
                    first = (self._prototype_first if isinstance(geometry, InstancedMesh)
                             else np.array([0, self._kernel_triangles]))
                    # A bark corner keeps its still normal: written where a frame of
                    # another structure, or none, last wrote the buffer.
                    same = self._skinned is not None and self._skinned[0] is posed.skin \
                        and self._skinned[1] == posed.parts
                    refit.skin(posed, first, self.normals, bark_normals=not same)
                    self._skinned = (posed.skin, posed.parts)
                cost = refit.run(self.buffers[3])
            self.moves = bool(self._records["moves"].any())
            r.queue.finish()
        self.timings = {"refit": time.perf_counter() - start, "refit cost": cost}
        return cost <= REBUILD_COST

    def bvh_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the node records and the triangle blocks the kernels read ("bvh" and
        "flat"): float32 (N, NODE_ROWS, NODE_WIDTH) and (B, BLOCK_ROWS, BLOCK_WIDTH)."""
        if self.renderer.accel == "spheres":
            raise ValueError("accel 'spheres' has no BVH")
        nodes = np.empty((self._n_nodes, NODE_ROWS, NODE_WIDTH), np.float32)
        blocks = np.empty((self.buffers[2].size // (4 * BLOCK_ROWS * BLOCK_WIDTH), BLOCK_ROWS,
                           BLOCK_WIDTH), np.float32)
        r = self.renderer
        return r.download(nodes, self.buffers[0]), r.download(blocks, self.buffers[2])

    def _rewrite(self, name: str, buffer: cl.Buffer, parts: list) -> None:
        """Write `parts` into `buffer` one after another, each but those that are the very
        arrays written there last time (an instanced forest's ground, its still prototypes)
        and those given as a number of bytes, which a kernel writes. The writes run on with
        the queue; the parts are kept until the next."""
        last = self._written.get(name, [])
        offset = 0
        for k, part in enumerate(parts):
            if isinstance(part, int):
                offset += part
                continue
            if k >= len(last) or part is not last[k]:
                cl.enqueue_copy(self.renderer.queue, buffer, part, dst_offset=offset,
                                is_blocking=False)
            offset += part.nbytes
        self._written[name] = parts

    def _refit_state(self) -> Refit:
        """The BVH in buffers of its own and its levels, made at the first refit; the
        buffers that the kernels read so far are let go."""
        nodes, blocks = self.buffers[0], self.buffers[2]
        if self.one_instance:   # a TLAS, if any, after the BLASes, rooted at its first node
            tlas_first = self._n_nodes
            n_blas = int(self._records["entry"][0]) or self._n_nodes
        else:                   # the TLAS's nodes from its root on, with instances as leaves
            tlas_first = n_blas = self.root
        refit = Refit(self.renderer, nodes, self._n_nodes, blocks, blocks.size,
                      36 * self._kernel_triangles, self._records,
                      None if self.flat else self._transforms, n_blas, tlas_first)
        self.buffers[0] = self._replaced(nodes, refit.nodes)
        self.buffers[2] = self._replaced(blocks, refit.blocks)
        return refit

    def _replaced(self, old: cl.Buffer, new: cl.Buffer) -> cl.Buffer:
        """`new`, in place of `old`, whose host array (where it read one in place) is let go."""
        self.renderer.queue.finish()
        self.host_arrays = [a for a in self.host_arrays if a is not old.hostbuf]
        return new

    def instance_firsts(self) -> tuple[np.ndarray, bool]:
        """int32: each instance's first triangle in the kernels' numbering, and whether the
        kernel must search them for a hit's instance (where it sees one: one_instance): what
        shading needs to tell trees and their leaf cards apart alike in every mode."""
        if self.one_instance:
            return self._instance_first[:-1].astype(np.int32), True
        return self._prototype_first[self._prototype_ids].astype(np.int32), False

    def args(self) -> list:
        """The kernels' leading ACCEL_PARAMS arguments: the buffers, then root, n_instances
        and moves."""
        return [*self.buffers, np.int32(self.root), np.int32(self.n_instances),
                np.int32(self.moves)]

    def _query(self, kernel: cl.Kernel, origins, directions, inputs: list, outputs: dict,
               read: int | None = None, per_item: int = 1) -> None:
        """Run a query kernel over checked rays: ACCEL_PARAMS, the origins and directions,
        `inputs` (device buffers or scalars), first and end, then a buffer for each of
        `outputs` (name: host array); the first `read` of them (all by default) come back
        into their host arrays. A work-item traces `per_item` rays (a packet's, say)."""
        r = self.renderer
        n = len(origins)
        if n == 0:
            return
        bufs = [r.output(name, host.nbytes) for name, host in outputs.items()]
        args = [*self.args(), r.staged("origins", origins), r.staged("directions", directions),
                *inputs]
        r.launch(kernel, -(-n // per_item),
                 lambda first, end: [*args, np.int32(per_item * first),
                                     np.int32(min(n, per_item * end)), *bufs])
        for host, buf in list(zip(outputs.values(), bufs))[:read]:
            r.download(host, buf)

    def _t_max(self, t_max, n: int) -> cl.Buffer:
        """A query's t_max (a scalar or per ray) on the device, or ValueError for a NaN."""
        t_max = np.ascontiguousarray(np.broadcast_to(np.asarray(t_max, np.float32), (n,)))
        if np.isnan(t_max).any():
            raise ValueError("t_max must not be NaN")
        return self.renderer.staged("t_max", t_max)

    def _trace(self, origins, directions, coherent: bool = False):
        origins, directions = _check_rays(origins, directions)
        n = len(origins)
        t, prim, instance = np.empty(n, np.float32), np.empty(n, np.int32), np.empty(n, np.int32)
        packets = coherent and self.packets_apply
        # With one instance the kernel's instance numbers say nothing (intersect_instances).
        self._query(self.renderer.kernels["intersect_packets" if packets else "intersect_rays"],
                    origins, directions, [],
                    {"t": t, "triangle index": prim, "instance index": instance},
                    read=2 if self.one_instance else 3,
                    per_item=self.renderer.packet_width if packets else 1)
        return t, prim, instance

    def intersect(self, origins, directions, coherent: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Nearest hit with t > 0 per ray: (t float32[R], inf on a miss; triangle index
        int32[R], -1 on a miss). The index is into the scene's triangles (an InstancedMesh's
        as flatten() orders them). Equal distances go to the smaller index. `coherent`: the
        rays come in groups of the renderer's packet_width that meet mostly the same boxes (a
        camera's neighbouring pixels, say), which a BVH then walks in packets
        (kernels/packet.cl): the same hits, faster for such rays, slower for others."""
        t, prim, instance = self._trace(origins, directions, coherent)
        if self.one_instance:       # the kernels number the triangles scene-wide already
            return t, prim
        instance, prim = self.hit_instances(prim, instance)
        flat = np.where(prim >= 0, self._instance_first[np.maximum(instance, 0)] + prim, -1)
        return t, flat.astype(np.int32)

    @property
    def packets_apply(self) -> bool:
        """Whether this accel's walks may go in packets: a BVH's, either level, moved or not
        (kernels/packet.cl); not the spheres'."""
        return self.renderer.accel != "spheres"

    def intersect_instances(self, origins, directions):
        """Nearest hit per ray as (t, instance, triangle index within the instance's prototype),
        each -1 (t inf) on a miss. A Mesh's instances are its objects; a soup is instance 0."""
        t, prim, instance = self._trace(origins, directions)
        return (t, *self.hit_instances(prim, instance))

    def hit_instances(self, prim: np.ndarray, instance: np.ndarray):
        """The kernels' hits (triangle and instance as they number them, prim -1 on a miss) as
        int32 (instance, triangle index within the instance's prototype), -1 on a miss."""
        hit = prim >= 0
        if self.one_instance:
            instance = np.searchsorted(self._instance_first, prim, side="right") - 1
            prim = prim - self._instance_first[np.maximum(instance, 0)]
        else:
            prim = prim - self._prototype_first[self._prototype_ids[np.maximum(instance, 0)]]
        return np.where(hit, instance, -1).astype(np.int32), np.where(hit, prim, -1).astype(np.int32)

    def occluded(self, origins, directions, t_max) -> np.ndarray:
        """bool[R]: whether each ray hits something at 0 < t < t_max (a scalar or per ray)."""
        origins, directions = _check_rays(origins, directions)
        t_max = self._t_max(t_max, len(origins))
        hit = np.empty(len(origins), np.uint8)
        self._query(self.renderer.kernels["occluded_rays"], origins, directions, [t_max],
                    {"occluded": hit})
        return hit.astype(bool)

    def walk_counts(self, origins, directions, t_max=np.inf, any_hit: bool = False) -> dict:
        """What the kernels' walk does for each ray, from a build that counts it (the same
        walk, the same hits): the nearest hit, or with `any_hit` the occlusion query before
        t_max (a scalar or per ray). A dict of arrays (R,): "t" and "hit" (whether something
        was hit), and the counts "nodes" (whose eight boxes were tested), "leaves" (entered),
        "blocks" (of four triangles, in the leaves entered) and "instances" (entered; a scene
        traced as one tree enters its one instance once). Deterministic: a measure of the
        traversal's work that does not depend on the machine's load."""
        origins, directions = _check_rays(origins, directions)
        kernel = self.renderer.walk_kernel
        n = len(origins)
        t_max = self._t_max(t_max, n)
        t, prim, counts = np.empty(n, np.float32), np.empty(n, np.int32), np.empty((n, 4), np.int32)
        self._query(kernel, origins, directions, [t_max, np.int32(bool(any_hit))],
                    {"walk t": t, "walk prim": prim, "walk counts": counts})
        out = {"t": t, "hit": prim >= 0}
        out.update(zip(("nodes", "leaves", "blocks", "instances"), counts.T.copy()))
        return out


class Renderer:
    """Ray traces Scenes on one OpenCL device (PoCL's CPU device by default).

    device: a pyopencl.Device or "platform:device" indices, else PYOPENCL_CTX, else the
    first CPU device (device.choose_device). The first device query adds Intel's CPU runtime
    from the `devices` extra to OCL_ICD_FILENAMES, unless OCL_ICD_VENDORS is set
    (device.register_pip_drivers); importing forestcl changes no environment variable.
    compute_units: use only this many compute units (an OpenCL sub-device); None for all.
    work_group_size: the local size of every launch (the paper's thread count); None takes
    DEFAULT_WORK_GROUP_SIZE, an 8 x 8 tile of the render kernel (or the most the device
    allows, if fewer). accel: "bvh", a two-level BVH (a BLAS per prototype or tree, a TLAS
    over the instances); "flat", one BVH over every triangle; or the paper's "spheres", a
    bounding sphere per instance. All three give the same images.
    build: who builds the BVHs of "bvh" and "flat": "ploc", PLOC clustering in OpenCL on this
    device (build.PlocBuilder), or "sah", binned SAH in numpy on the host (the quality
    reference). Both give the same images.
    pass_samples: the samples per pixel a pass over the picture traces at most (scene.PASS_SPP
    unless given): fewer make each launch shorter, more make fewer launches; every choice gives
    the same images.
    refit: whether a moved copy of the mesh the Renderer holds (a frame of the same forest in
    the wind: refit.structure) refits its accel (Accel.refit) rather than building one; both
    give the same images.
    packets: whether the camera rays (with "bvh" or "flat") go a block of neighbouring pixels'
    at a time through one walk (kernels/packet.cl), faster where they meet the same nodes; both
    give the same images.
    packet_width: the rays a packet, 8 or 16 (the lanes of a float8 or a float16); None: 16
    on a device whose own float vectors are 16 wide (AVX-512), else 8. Each gives the same
    images.
    announce: called with a one-line description of the device and settings.

    Whatever the device does wrong (a program that does not build, a kernel it cannot make, a
    buffer or launch that fails) raises forestcl.DeviceError, a RuntimeError with the device's
    log attached; `build_log` keeps the build's warnings.
    """

    def __init__(self, device: cl.Device | str | None = None, compute_units: int | None = None,
                 work_group_size: int | None = None, accel: str = DEFAULT_ACCEL, build: str = DEFAULT_BUILDER,
                 pass_samples: int = PASS_SPP, refit: bool = True, packets: bool = True,
                 packet_width: int | None = None, announce: Callable[[str], None] | None = None):
        source = devices.kernel_source(accel)    # validates accel before any device work
        check_builder(build)
        self.pass_samples = check_int("pass_samples", pass_samples, 1, MAX_SPP)
        self.accel = accel
        self.build = build
        self.refit = bool(refit)
        self.packets = bool(packets)     # where the accel walks in packets (Accel.packets_apply)
        if packet_width is not None and packet_width not in PACKET_WIDTHS:
            raise ValueError(f"packet_width must be one of {', '.join(map(str, PACKET_WIDTHS))} "
                             f"or None; got {packet_width!r}")
        self.device = devices.limit_compute_units(devices.choose_device(device), compute_units)
        self.packet_width = packet_width or devices.packet_width(self.device)
        with devices.device_errors(self.device, "no context or command queue"):
            self.context = cl.Context([self.device])
            self.queue = cl.CommandQueue(self.context)
        self.program, self.build_log = devices.build_program(self.context, source, announce,
                                                             self.packet_width)
        try:
            names = devices.KERNELS if accel == "spheres" else devices.BVH_KERNELS
            self.kernels = {name: cl.Kernel(self.program, name) for name in names}
        except cl.Error as e:
            # A "built" program whose kernels are missing: the build log says why (an
            # undefined function, say), so it comes first.
            raise devices.DeviceError(self.device, "the kernels could not be created",
                                      f"{self.build_log}\n{e}") from None
        limit = min(k.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE, self.device)
                    for k in self.kernels.values())
        self.work_group_size = (min(DEFAULT_WORK_GROUP_SIZE, limit) if work_group_size is None
                                else check_int("work_group_size", work_group_size, 1, limit))
        self.max_alloc_bytes = self.device.max_mem_alloc_size
        # A CPU device reads the host's memory: a scene's arrays can be its buffers as they are.
        self._zero_copy = devices.reads_host_memory(self.device)
        if announce is not None:
            announce(f"{self.device.name.strip()} ({self.device.platform.name.strip()}), "
                     f"{self.compute_units} compute units, work-group size "
                     f"{self.work_group_size}, accel {accel}, "
                     f"build {build}")
        self._srgb_tables = (self.upload("sRGB levels", SRGB_LEVELS),
                             self.upload("sRGB bucket codes", SRGB_BUCKET_CODES))
        self._kept: dict[str, cl.Buffer] = {}    # output()'s buffers, by name
        self._scene_mesh = None
        self._scene_buffers = None
        self._soil_of = None        # (the mesh, _soil's) of the last soil map
        self.blas_cache = BlasCache()
        self._builder = None
        self._refit_kernels = None
        self._walk_kernel = None

    @property
    def builder(self):
        """What builds this renderer's BVHs; the device builder's program is made on first use."""
        if self._builder is None:
            self._builder = (SahBuilder if self.build == "sah" else
                             PlocBuilder(self.context, self.queue, self.work_group_size))
        return self._builder

    @property
    def refit_kernels(self) -> tuple[dict, int]:
        """The refit's kernels by name (kernels/refit.cl) and their local size, the program
        made on first use."""
        if self._refit_kernels is None:
            source = devices.program_source(devices.REFIT_FILES)
            program, _ = devices.build_program(self.context, source)
            with devices.device_errors(self.device, "the refit's kernels could not be created"):
                kernels = {k.function_name: k for k in program.all_kernels()}
            limit = min(k.get_work_group_info(cl.kernel_work_group_info.WORK_GROUP_SIZE, self.device)
                        for k in kernels.values())
            self._refit_kernels = (kernels, min(limit, self.work_group_size))
        return self._refit_kernels

    @property
    def walk_kernel(self) -> cl.Kernel:
        """The query kernels built to count what each ray's walk does (kernels/query.cl's
        walk_counts, COUNT_WALK), made on first use: Accel.walk_counts."""
        if self._walk_kernel is None:
            if self.accel == "spheres":
                raise ValueError("accel 'spheres' has no BVH walk to count")
            source = "#define COUNT_WALK\n" + devices.program_source(("query.cl",), self.accel)
            program, _ = devices.build_program(self.context, source, packet=self.packet_width)
            with devices.device_errors(self.device, "the walk counter could not be created"):
                self._walk_kernel = cl.Kernel(program, "walk_counts")
        return self._walk_kernel

    @property
    def compute_units(self) -> int:
        return self.device.max_compute_units

    def _check_alloc(self, name: str, nbytes: int) -> None:
        if nbytes > self.max_alloc_bytes:
            raise MemoryError(f"the {name} buffer needs {nbytes:,} bytes but device "
                              f"{self.device.name.strip()!r} allocates at most "
                              f"{self.max_alloc_bytes:,} bytes per buffer")

    def upload(self, name: str, array: np.ndarray, keep: list | None = None) -> cl.Buffer:
        """A read-only device copy of `array`, or MemoryError naming it if it cannot fit.
        With `keep` (a list that lives as long as the buffer) a CPU device reads an array
        aligned to devices.ZERO_COPY_ALIGNMENT bytes (geometry.mesh.aligned_empty) in place
        instead of a copy, and `keep` holds it: the largest of a scene's arrays is then in
        memory once."""
        array = np.ascontiguousarray(array)
        self._check_alloc(name, array.nbytes)
        if array.nbytes == 0:   # OpenCL has no empty buffers; nothing ever reads this one
            array = np.zeros(1, np.int32)
        in_place = (keep is not None and self._zero_copy
                    and array.ctypes.data % devices.ZERO_COPY_ALIGNMENT == 0)
        flags = cl.mem_flags.USE_HOST_PTR if in_place else cl.mem_flags.COPY_HOST_PTR
        with devices.device_errors(self.device, f"the {name} buffer could not be made"):
            buffer = cl.Buffer(self.context, cl.mem_flags.READ_ONLY | flags, hostbuf=array)
        if in_place:
            keep.append(array)      # the buffer reads it: it must outlive the buffer
        return buffer

    def own_buffer(self, name: str, nbytes: int, like: cl.Buffer | None = None) -> cl.Buffer:
        """A device buffer of nbytes of its own, which kernels read and write, holding the
        first nbytes of `like` where given (a buffer that may read in place a host array
        that others keep: the still mesh's, the BLAS cache's)."""
        self._check_alloc(name, nbytes)
        with devices.device_errors(self.device, f"the {name} buffer could not be made"):
            buffer = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, max(4, nbytes))
            if like is not None and nbytes:
                cl.enqueue_copy(self.queue, buffer, like, byte_count=nbytes)
        return buffer

    def output(self, name: str, nbytes: int) -> cl.Buffer:
        """A device buffer of at least nbytes for what one call computes (results read back
        before the call returns), or MemoryError naming it if it cannot fit. The buffer
        named `name` is kept for the next call, up to KEPT_BYTES: fresh memory costs the OS
        faulting in and zeroing its pages at every call, a share of a CPU device's time that
        matters for many shadow rays."""
        self._check_alloc(name, nbytes)
        kept = self._kept.get(name)
        if kept is not None and kept.size >= nbytes:
            return kept
        self._kept.pop(name, None)      # the old one's memory first
        with devices.device_errors(self.device, f"the {name} buffer could not be made"):
            buffer = cl.Buffer(self.context, cl.mem_flags.READ_WRITE, max(1, nbytes))
        if nbytes <= KEPT_BYTES:
            self._kept[name] = buffer
        return buffer

    def staged(self, name: str, array: np.ndarray) -> cl.Buffer:
        """A copy of `array` on the device for one call (rays, say), in a buffer kept as
        output()'s."""
        array = np.ascontiguousarray(array)
        buffer = self.output(name, array.nbytes)
        if array.nbytes:
            with devices.device_errors(self.device, f"the {name} buffer could not be written"):
                cl.enqueue_copy(self.queue, buffer, array)
        return buffer

    def download(self, host: np.ndarray, buffer: cl.Buffer) -> np.ndarray:
        """Copy a device buffer into `host` (and wait for it)."""
        with devices.device_errors(self.device, "reading results back failed"):
            cl.enqueue_copy(self.queue, host, buffer)
        return host

    def launch(self, kernel: cl.Kernel, n: int, args: Callable[[int, int], list],
               progress: Callable[[int, int], None] | None = None, chunk: int = MAX_LAUNCH_ITEMS,
               before: tuple | None = None):
        """Run `kernel` over items 0..n-1 in launches of at most `chunk` items (the global
        size padded to the work-group size); args(first, end) gives each launch's arguments
        and progress(first, end) follows each launch. `before`, (a kernel, its args(first,
        end), items per work-item), runs over each launch's items first, a work-item for
        every so many."""
        with devices.device_errors(self.device, f"the {kernel.function_name} kernel failed"):
            for first in range(0, n, chunk):
                end = min(n, first + chunk)
                if before is not None:
                    ahead, ahead_args, per_item = before
                    self._enqueue(ahead, -(-(end - first) // per_item), ahead_args(first, end))
                self._enqueue(kernel, end - first, args(first, end))
                if progress is not None:
                    self.queue.finish()
                    progress(first, end)
            self.queue.finish()

    def _enqueue(self, kernel: cl.Kernel, size: int, args: list) -> None:
        local = self.work_group_size
        if local is not None:
            size = -(-size // local) * local
        kernel.set_args(*args)
        cl.enqueue_nd_range_kernel(self.queue, kernel, (size,), None if local is None else (local,))

    def prepare(self, geometry, object_ranges=None, moving: bool = False) -> Accel:
        """Build the acceleration structure once, for many queries, for a triangle soup
        (float32 (T, 3, 3); object_ranges (O + 1,) may group it into objects), a Mesh or an
        InstancedMesh. `moving`: it is to be refit to moved copies (a forest in the wind), so
        each object keeps a BLAS of its own, whose refit stays close to a fresh build where
        one shared by trees that sway apart would not (merge_objects)."""
        return Accel(self, geometry, object_ranges, moving=moving)

    def intersect(self, triangles, origins, directions) -> tuple[np.ndarray, np.ndarray]:
        return self.prepare(triangles).intersect(origins, directions)

    def occluded(self, triangles, origins, directions, t_max) -> np.ndarray:
        return self.prepare(triangles).occluded(origins, directions, t_max)

    def _buffers_for(self, mesh):
        """The mesh's acceleration structure and materials on the device, kept while the
        same mesh is rendered again (a camera path, say). Also returns the seconds spent and
        the build's timings. A moved copy of the mesh it holds (refit.structure: a frame of
        the same forest in the wind) is refit rather than built, unless the refit's SAH cost
        grew too far (refit.REBUILD_COST)."""
        start = time.perf_counter()
        held = self._scene_buffers.accel if self._scene_buffers is not None else None
        # Trees that share a BLAS (a still forest's, merge_objects) are not refit: swaying
        # apart, their shared upper boxes grow past what a build would make. The frame is built.
        if self._scene_mesh is not mesh and held is not None and self.refit and not held.merged \
                and held.refit(mesh):
            # A moved copy of the mesh (a frame in the wind): the accel is refit and the
            # instances' first triangles stay. The soil map is made again from the trees'
            # new spheres, a few milliseconds, so that a frame is the same bytes whether it
            # follows another or is rendered alone (a cluster's task, a frame resumed).
            self._scene_mesh = mesh
            held = self._scene_buffers
            self._scene_buffers = replace(held, normals=held.accel.normals, **self._soil(mesh))
            return self._scene_buffers, time.perf_counter() - start, held.accel.timings
        if self._scene_mesh is not mesh:
            # A moved copy of the scene held (not refit, or its refit cost too much): the
            # scene moves, so it is built to be refit (a BLAS per tree) by the frames after it.
            moving = held is not None and self.refit and not isinstance(mesh, Posed) and held.fits(mesh)
            self._scene_mesh = self._scene_buffers = held = None    # the old scene's memory first
            if self._soil_of is not None and self._soil_of[0] is not _still_of(mesh):
                self._soil_of = None
            accel = self._built(mesh, moving)
            firsts, search = accel.instance_firsts()
            self._scene_mesh = mesh
            self._scene_buffers = _SceneBuffers(
                accel, accel.normals, self.upload("instance firsts", firsts), len(firsts),
                bool(search), **self._soil(mesh))
            return self._scene_buffers, time.perf_counter() - start, accel.timings
        return self._scene_buffers, time.perf_counter() - start, {}

    def _built(self, mesh, moving: bool = False) -> Accel:
        """A new accel of `mesh` (`moving`: to be refit, Accel's). A Posed frame's ("bvh") is
        built on the frame's still geometry, moving, and refit to it on the device, as the
        frames after it are, so that a frame's triangles are the device's whether it follows
        another or is rendered alone (a cluster's task, a frame resumed); where that refit
        costs too much (REBUILD_COST), it is built on the frame's host triangles and refit
        once more."""
        if not isinstance(mesh, Posed):
            return Accel(self, mesh, shading=True, moving=moving)
        if self.accel != "bvh" or not self.refit:
            return Accel(self, mesh.mesh(), shading=True, moving=True)
        accel = Accel(self, mesh.geometry, shading=True, moving=True)
        built = accel.timings
        if not accel.refit(mesh):
            accel = Accel(self, mesh.mesh(), shading=True, moving=True)
            built = accel.timings
            accel.refit(mesh)
        accel.timings = {**built, **accel.timings}
        return accel

    def _soil(self, mesh) -> dict:
        """The mesh's soil map on the device and its grid (layout.SOIL), as _SceneBuffers
        holds them; a Posed frame's is its still forest's, so the soil stays put under trees
        that sway, and is made once for the frames of one forest."""
        ground = _still_of(mesh)
        if self._soil_of is not None and self._soil_of[0] is ground:
            return self._soil_of[1]
        soil, soil_frame = soil_map(ground)
        grid = np.zeros(1, SOIL)
        grid["frame"] = soil_frame
        grid["color"][0, :3] = srgb_to_linear(SOIL_COLOR)
        grid["width"], grid["height"] = soil.shape[1], soil.shape[0]
        self._soil_of = (ground, {"soil_map": self.upload("soil map", soil), "soil_grid": grid})
        return self._soil_of[1]

    def exposure(self, scene: Scene) -> float:
        """The scene's exposure in stops: its own, or for "auto" metered on a small picture of
        the whole view (METER_WIDTH, auto_exposure), so that every window of a picture has the
        same."""
        if scene.exposure != "auto":
            return scene.exposure
        meter = copy.copy(scene)
        meter.width = int(np.clip(scene.width // 4, *METER_WIDTH))
        meter.height = max(1, round(meter.width * scene.height / scene.width))
        meter.spp, meter.exposure = 1, 0.0
        return auto_exposure(self._render(meter, None, None, None, keep_sums=True, stats=False)[1])

    def render(self, scene: Scene, progress: Callable[[int], None] | None = None,
               stats: bool = False, window=None,
               refined: Callable[[np.ndarray, int], None] | None = None, linear: bool = False,
               aovs=()):
        """The image as uint8 (height, width, 3), or with `window` (x0, y0, x1, y1) only its
        pixels x0 <= x < x1, y0 <= y < y1, exactly as they are in the whole image (tiles of a
        poster, pieces for a cluster). With `linear`, the same picture in linear light before
        its sRGB encoding: float32 (height, width, 3), each sample scaled by the exposure and
        clamped to 1. With `aovs` (names from AOVS), also {name: layer} of the first sample's
        camera hit (aov_layers), returned after the image.

        It is rendered in passes of at most pass_samples samples per pixel
        (scene.sample_passes), their sums kept on the device, so the picture is the same,
        byte for byte, however many passes it takes. progress(rows) follows each band of rows
        of each pass with the number of rows it finished (so tqdm's update fits: a render
        reports its rows once per pass); refined(image, samples), where given, receives the
        picture after each pass but the last, the mean of the samples so far. With stats,
        returns (image, stats): the seconds for the
        "acceleration build" (0 when the mesh was prepared before; of it, "blas build" and
        "tlas build"), "blases built" (those not already in the renderer's cache), "refit"
        (the seconds of a refit instead of a build: Accel.refit) and "refit cost" (its SAH
        cost over its build's; 0 without a refit), the
        "render" (with the metering of an auto exposure), the "rays" traced (primary, shadow
        and sky) and the "exposure" in stops."""
        aovs = check_aovs(aovs)
        image, sums, hits, numbers = self._render(scene, progress, window, refined,
                                                  keep_sums=linear, stats=stats, aovs=bool(aovs))
        if linear:
            image = np.ascontiguousarray(sums[..., :3]) / np.float32(scene.spp)
        out = (image,)
        if aovs:
            out += (aov_layers(hits, self._scene_buffers.accel, aovs),)
        return (*out, numbers) if stats else (out if aovs else image)

    def _render(self, scene: Scene, progress, window, refined, keep_sums: bool, stats: bool,
                aovs: bool = False):
        """render's picture: (the uint8 (h, w, 3) image, with keep_sums the float32 (h, w, 4)
        sums of its samples in linear light and of those whose camera ray met something, with
        aovs the float32 (h, w, 4, 4) record of the first sample's camera hit (render.cl), and
        with stats the statistics, each else None)."""
        if not isinstance(scene, Scene):
            raise ValueError(f"render needs a Scene, got {type(scene).__name__}")
        buffers, build_seconds, build = self._buffers_for(scene.mesh)
        x0, y0, x1, y1 = _check_window(window, scene)
        start = time.perf_counter()
        exposure = self.exposure(scene)
        w, h = x1 - x0, y1 - y0
        lights = _packed_lights(scene.lights)
        # Only a daylight sky reads the sun's direction, and a Scene has a sun for one.
        toward_sun = scene.sun.toward() if scene.sun is not None else (0.0, 1.0, 0.0)
        forward, right, up = scene.camera.basis(scene.width, scene.height)
        image = np.empty((h, w, 4), np.uint8)
        rays = np.empty(w * h, np.int32)
        image_buf, rays_buf = self.output("image", image.nbytes), self.output("rays", rays.nbytes)
        passes = sample_passes(scene.spp, self.pass_samples)
        # The sums of the samples so far, for the next pass or the linear picture (one pass of
        # an sRGB picture keeps none).
        sums_buf = self.output("sample sums", 16 * w * h if len(passes) > 1 or keep_sums else 16)
        hits_buf = self.output("camera hits", 64 * w * h if aovs else 16)
        accel = buffers.accel
        packets = self.packets and accel.packets_apply
        sky = scene.sky.packed(toward_sun)
        # The sky rays' pattern: stratified points as sample_pattern lays them out.
        sky_pattern = sample_pattern(max(1, scene.sky_samples))

        shading = np.zeros(1, SHADING)
        shading["smooth"], shading["n_lights"] = scene.shading == "smooth", len(lights)
        shading["n_firsts"], shading["search_firsts"] = buffers.n_firsts, buffers.search_firsts
        sky_light = np.zeros(1, SKY_LIGHT)
        sky_light["ambient"][0, :3] = srgb_to_linear(scene.ambient)
        if scene.fog is not None:
            sky_light["fog"] = scene.fog.packed()
        sky_light["n_sky"] = scene.sky_samples
        camera = np.zeros(1, CAMERA)
        for name, v in (("eye", scene.camera.position), ("forward", forward), ("right", right),
                        ("up", up)):
            camera[name][0, :3] = v
        camera["width"], camera["height"] = scene.width, scene.height
        camera["exposure"] = 2.0 ** exposure
        window = np.array([(x0, y0, w, h)], WINDOW)
        parts = {
            "accel": buffers.accel.args(),
            "shading buffers": [buffers.normals,
                                buffers.firsts, self.upload("lights", lights), buffers.soil_map],
            "shading": [shading],
            "soil grid": [buffers.soil_grid],
            "sky buffers": [self.upload("sky", sky),
                            self.upload("sky irradiance", sky_irradiance(sky)),
                            self.upload("sky pattern", sky_pattern)],
            "sky light": [sky_light],
            "camera": [camera],
            "samples": [self.upload("samples", pixel_samples(scene.spp))],
            "srgb": list(self._srgb_tables),
            "window": [window],
        }
        # Work-items cover whole TILE x TILE squares (the kernel skips those off the image);
        # a launch is a band of whole rows of squares.
        tiles_x, tiles_y = -(-w // TILE), -(-h // TILE)
        band = tiles_x * TILE * TILE
        bands = max(1, MAX_LAUNCH_ITEMS // band)
        # A launch's camera hits, (t, triangle, block, lane) for each work-item and sample: as
        # many bands a launch as PACKET_HITS_BYTES holds; none where one band's do not fit.
        band_hits = 16 * band * max(e - f for f, e in passes)
        packets = packets and band_hits <= PACKET_HITS_BYTES
        if packets:
            bands = min(bands, PACKET_HITS_BYTES // band_hits)
        packet_buf = self.output("packet hits", band_hits * bands if packets else 16)

        def rows_done(first, end):
            return min(h, end // band * TILE) - first // band * TILE

        for first_sample, end_sample in passes:
            sampling = np.zeros(1, SAMPLING)
            sampling["n_samples"], sampling["bounces"] = scene.spp, scene.bounces
            sampling["first_sample"], sampling["end_sample"] = first_sample, end_sample
            sampling["keep_sums"], sampling["aovs"] = keep_sums, aovs
            sampling["packets"] = packets
            args = render_args({**parts, "sampling": [sampling]})
            ahead = None
            if packets:
                ahead_args = [*accel.args(), camera, parts["samples"][0], sampling, window]
                ahead = (self.kernels["camera_hits"],
                         lambda first, end: [*ahead_args, np.int32(first), np.int32(end), packet_buf],
                         self.packet_width)
            # Each pass ends with the device's queue finished (launch), so Ctrl-C stops a
            # render after a pass at most.
            self.launch(self.kernels["render"], tiles_y * band,
                        lambda first, end: [*args, np.int32(first), np.int32(end), image_buf,
                                            sums_buf, rays_buf, hits_buf, packet_buf],
                        None if progress is None else (lambda first, end: progress(rows_done(first, end))),
                        chunk=bands * band, before=ahead)
            if refined is not None and end_sample < scene.spp:
                refined(np.ascontiguousarray(self.download(image, image_buf)[..., :3]), end_sample)
        self.download(image, image_buf)
        image = np.ascontiguousarray(image[..., :3])
        sums = self.download(np.empty((h, w, 4), np.float32), sums_buf) if keep_sums else None
        hits = self.download(np.empty((h, w, 4, 4), np.float32), hits_buf) if aovs else None
        if not stats:
            return image, sums, hits, None
        self.download(rays, rays_buf)
        return image, sums, hits, {"acceleration build": build_seconds,
                             "blas build": build.get("blas build", 0.0),
                             "tlas build": build.get("tlas build", 0.0),
                             "blases built": build.get("blases built", 0),
                             "refit": build.get("refit", 0.0),
                             "refit cost": build.get("refit cost", 0.0),
                             "render": time.perf_counter() - start,
                             "rays": int(rays.sum(dtype=np.int64)), "exposure": exposure}
