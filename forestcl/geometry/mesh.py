"""Forest -> triangle arrays: leaf cards, bounding spheres, normals, the assembled Mesh, and
the vector helpers (unit and cross products on columns) that tubes and growth share.

Imports params; nothing from model/, trace/ or app/.
"""

from __future__ import annotations

import mmap
import os
from concurrent.futures import Executor, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Callable, Iterable

import numpy as np

from ..params import Material

SPHERE_BATCH_VERTICES = 1 << 18    # vertices per step of bounding_spheres, about
PAGE = 4096                         # aligned_empty's alignment, and populated_empty's pages
POPULATE_BYTES = 1 << 26            # arrays this big or more are mapped at once (populated_empty)
ENCODE_BATCH = 1 << 14             # normals per step of encode_normals: its temporaries stay in L2


def aligned_empty(shape, dtype, alignment: int = PAGE) -> np.ndarray:
    """np.empty on an `alignment`-byte boundary: an array a CPU OpenCL device can read in place
    as a buffer (its kernels load whole float8 rows, which need their alignment)."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    raw = np.empty(nbytes + alignment, np.uint8)
    at = -raw.ctypes.data % alignment
    return raw[at:at + nbytes].view(dtype).reshape(shape)


def populated_empty(shape, dtype) -> np.ndarray:
    """aligned_empty for an array about to be written whole, whose pages the kernel maps all at
    once (MAP_POPULATE, where there is one) instead of a page fault at a time: faulting a fresh
    array in page by page, in small pages or in the huge pages numpy asks for (whose supply on a
    virtual machine varies with the host), cost a large mesh more than writing it (the figures
    are in docs/benchmarks.md)."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    if not hasattr(mmap, "MAP_POPULATE") or nbytes < POPULATE_BYTES:
        return aligned_empty(shape, dtype)
    pages = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | mmap.MAP_POPULATE)
    return np.frombuffer(pages, dtype).reshape(shape)   # page-aligned; the array keeps the mapping


def mapped_zeros(shape, dtype) -> np.ndarray:
    """Zeros on a page boundary that cost nothing until written: fresh anonymous pages, which a
    CPU device reads in place (Renderer.upload) where np.zeros, off the boundary, is copied
    whole. For arrays a scene must hand the kernels but they rarely or never read (a triangle
    soup's uvs and materials)."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    if nbytes == 0:
        return np.zeros(shape, dtype)
    pages = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    return np.frombuffer(pages, dtype).reshape(shape)


def owner(a: np.ndarray) -> np.ndarray:
    """The array whose memory `a` views (itself if none)."""
    while isinstance(a.base, np.ndarray):
        a = a.base
    return a


def end_to_end(arrays) -> np.ndarray | None:
    """The arrays as one view where each starts in memory where the one before it ends, all
    in the memory of one contiguous array (the objects of one Mesh, sliced apart, or a mesh
    and what was laid in the room `assemble` left after it); else None."""
    arrays = [a for a in arrays if len(a)]
    if not arrays:
        return None
    first, last = arrays[0], arrays[-1]
    base = owner(first)
    for a, b in zip(arrays, arrays[1:]):
        if (b.dtype != a.dtype or b.shape[1:] != a.shape[1:] or owner(b) is not base
                or not b.flags.c_contiguous or a.ctypes.data + a.nbytes != b.ctypes.data):
            return None
    if not (base.flags.c_contiguous and first.flags.c_contiguous):
        return None
    at = first.ctypes.data - base.ctypes.data
    nbytes = last.ctypes.data + last.nbytes - first.ctypes.data
    return base.reshape(-1).view(np.uint8)[at:at + nbytes].view(first.dtype).reshape(
        (-1,) + first.shape[1:])


def rows_after(a: np.ndarray, n: int) -> np.ndarray:
    """The n rows that follow `a` in the memory of the array it views: the room `assemble`
    left after a mesh's arrays, for what is to lie end to end with them."""
    base = owner(a)
    at = a.ctypes.data + a.nbytes - base.ctypes.data
    nbytes = n * a.itemsize * int(np.prod(a.shape[1:]))
    if not base.flags.c_contiguous or at + nbytes > base.nbytes:
        raise ValueError(f"no room for {n} rows after the array")
    return base.reshape(-1).view(np.uint8)[at:at + nbytes].view(a.dtype).reshape((n,) + a.shape[1:])


def filled_empty(shape, dtype) -> np.ndarray:
    """aligned_empty for an array about to be filled a piece at a time from sources that are
    let go as it goes (a scene's BLASes copied into one array): its pages are taken as they
    are first written (a plain mapping, in small pages), so that the array and its sources
    are never both in memory whole. Writing it costs about what populated_empty's does."""
    nbytes = int(np.prod(shape)) * np.dtype(dtype).itemsize
    if nbytes < POPULATE_BYTES:
        return aligned_empty(shape, dtype)
    pages = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS)
    return np.frombuffer(pages, dtype).reshape(shape)


def joined(arrays, dtype) -> np.ndarray:
    """The arrays end to end (np.concatenate) in populated_empty memory: aligned, so that a CPU
    device reads the result in place rather than copying it again, and mapped at once. Arrays
    of `dtype` that already lie end to end in aligned memory (end_to_end) are that memory,
    not a copy: the result may be a view of them."""
    arrays = [np.asarray(a) for a in arrays]
    whole = end_to_end(arrays) if all(a.dtype == dtype for a in arrays) else None
    if whole is not None and whole.ctypes.data % PAGE == 0:
        return whole
    out = populated_empty((sum(len(a) for a in arrays),) + arrays[0].shape[1:], dtype)
    return np.concatenate(arrays, out=out, casting="same_kind") if len(out) else out


def unit_columns(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit vectors along the columns of v (3, N), and a mask of those that had a usable
    length; 0 for the others. Vectors as columns, because numpy runs a long row of one
    component several times faster than many rows of three."""
    x, y, z = v
    n = x * x
    n += y * y
    n += z * z
    np.sqrt(n, out=n)
    ok = n > 1e-12
    n[~ok] = np.inf
    out = v / n
    out[:, ~ok] = 0.0     # not -0 for a short vector that pointed down
    return out, ok


def unit_rows(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """unit_columns of the rows of v (N, 3), as rows (a view of columns)."""
    out, ok = unit_columns(v.T)
    return out.T, ok


def cross_columns(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross products of the columns of (3, N) arrays (or of a (3,) vector with them)."""
    return np.stack([a[j] * b[k] - a[k] * b[j] for j, k in ((1, 2), (2, 0), (0, 1))])


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (N, 3) arrays, as rows (a view of columns)."""
    return cross_columns(a.T, b.T).T


@dataclass(frozen=True)
class Mesh:
    """The arrays the kernels read.

    triangles     float32 (T, 3, 3)  vertex positions
    material_ids  int32   (T,)       index into `materials` (BARK, LEAF, GROUND)
    object_ids    int32   (T,)       tree index; the ground is object N. Sorted: each
                                     object's triangles are contiguous, objects in order.
    spheres       float32 (O, 4)     per-object bounding sphere (x, y, z, radius)
    materials     tuple of Material  indexed by material id
    material_names tuple of str      a name per material for exported files (optional)
    bottom_up_objects tuple of int   objects whose triangles follow a space-filling curve (a
                                     terrain's grid in Z order): the "sah" builder builds their
                                     BVH bottom-up from that order; PLOC builds them as any other
    normals       uint32  (T, 3)     per-vertex shading normals, encode_normals' codes, or None:
                                     each triangle's own normal (flat shading)
    uvs           float32 (T, 3, 2)  a surface coordinate (u, v) per corner, or None: a leaf
                                     card's are card coordinates (u across in [0, 1], v from
                                     the stalk, 0, to the tip, 1); a tube's (around, along);
                                     the ground's its world (x, z)
    ground_objects int               the last objects that are the ground (the very last) and
                                     what grows on it (ground cover), not trees: the soil under
                                     crowns and the camera's framing count only the others
    """

    triangles: np.ndarray
    material_ids: np.ndarray
    object_ids: np.ndarray
    spheres: np.ndarray
    materials: tuple[Material, ...]
    material_names: tuple[str, ...] = ()
    bottom_up_objects: tuple[int, ...] = ()
    normals: np.ndarray | None = None
    uvs: np.ndarray | None = None
    ground_objects: int = 1

    @property
    def n_objects(self) -> int:
        return len(self.spheres)

    def vertex_normals(self) -> np.ndarray:
        """uint32 (T, 3): the shading normals' codes, the face normals' where there are none."""
        return self.normals if self.normals is not None else flat_normals(self.triangles)

    def vertex_uvs(self) -> np.ndarray:
        """float32 (T, 3, 2): the surface coordinates, zeros where there are none."""
        return self.uvs if self.uvs is not None else np.zeros((len(self.triangles), 3, 2), np.float32)

    def object_ranges(self) -> np.ndarray:
        """int64 (O + 1,): object i owns triangles [ranges[i], ranges[i + 1])."""
        return np.searchsorted(self.object_ids, np.arange(self.n_objects + 1), side="left")


def encode_normals(n: np.ndarray) -> np.ndarray:
    """Vectors (..., 3), of any length, as uint32 (...): the octahedral coordinates of their
    directions (Meyer et al. 2010), two signed 16-bit halves, x low. 4 bytes instead of 12,
    within 0.03 degrees; the kernels decode them (shade.cl, decode_normal)."""
    flat = np.asarray(n, np.float32).reshape(-1, 3)
    out = np.empty(len(flat), np.uint32)
    for a in range(0, len(flat), ENCODE_BATCH):
        out[a:a + ENCODE_BATCH] = octahedral_codes(*flat[a:a + ENCODE_BATCH].T)
    return out.reshape(np.shape(n)[:-1])


def octahedral_codes(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    """encode_normals of the float32 vectors given as their components, arrays of one shape.
    A component at a time: numpy runs long rows several times faster than rows of 2 or 3.
    The sign and the fold are chosen with bit operations on the floats' int32 views: np.where
    and np.copysign on a mask that changes at random took several times the rest."""
    l1 = np.abs(x)
    l1 += np.abs(y)
    l1 += np.abs(z)
    np.maximum(l1, 1e-30, out=l1)
    below = (z < 0.0).astype(np.int32)
    np.negative(below, out=below)       # all ones where the vector points down
    # |x|, |y| <= l1, so the coordinates are within [-1, 1]. + 0.0 turns -0 into +0, which
    # signs the fold as +0 does; either rounds to the same code.
    coords = (x / l1 + 0.0, y / l1 + 0.0)
    halves = []
    for i, p in enumerate(coords):
        # The lower half folds over the diagonals onto the outer triangles of the square:
        # 1 - |other| (|other / l1| is |other| / l1, bit for bit; never -0), signed as p.
        fold = np.abs(coords[1 - i])
        np.subtract(1.0, fold, out=fold)
        bits, p_bits = fold.view(np.int32), p.view(np.int32)
        bits |= p_bits & np.int32(-1 << 31)
        bits ^= p_bits          # then p where the vector points up: p ^ ((fold ^ p) & below)
        bits &= below
        bits ^= p_bits
        # Scaled in float64, exactly, and rounded to a signed 16-bit half.
        q = np.multiply(fold, 32767.0, dtype=np.float64)
        np.rint(q, out=q)
        halves.append(q.astype(np.int32))
    # The code is two int16 halves side by side, x in the low one.
    halves[0] &= 0xFFFF
    halves[1] <<= 16
    halves[1] |= halves[0]
    return halves[1].view(np.uint32)


def decode_normals(code: np.ndarray) -> np.ndarray:
    """float32 (..., 3) unit vectors from encode_normals' codes."""
    code = np.asarray(code, np.uint32)
    x = (code & 0xFFFF).astype(np.uint16).view(np.int16).astype(np.float32) / 32767.0
    y = (code >> 16).astype(np.uint16).view(np.int16).astype(np.float32) / 32767.0
    z = 1.0 - np.abs(x) - np.abs(y)
    t = np.maximum(-z, 0.0)
    x = x - np.copysign(t, x)
    y = y - np.copysign(t, y)
    v = np.stack((x, y, z), axis=-1)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def face_normals(triangles: np.ndarray) -> np.ndarray:
    """float32 (T, 3): each triangle's unit normal, (v1 - v0) x (v2 - v0); +y for a zero-area one."""
    n, ok = unit_rows(cross_rows(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]))
    n[~ok] = (0.0, 1.0, 0.0)
    return n.astype(np.float32)


def flat_normals(triangles: np.ndarray) -> np.ndarray:
    """uint32 (T, 3): each triangle's own normal's code at its three vertices."""
    return np.repeat(encode_normals(face_normals(triangles))[:, None], 3, axis=1)


# smooth_normals' slices of triangles and of vertices.
NORMAL_SLICE = 1 << 18


def smooth_normals(triangles: np.ndarray) -> np.ndarray:
    """uint32 (T, 3): at each vertex, the codes of the angle-weighted mean of the normals of
    the triangles that share its position exactly (Thuermer and Wuethrich 1998): one normal
    per point of a welded surface such as a terrain, whatever the sizes of its cells."""
    # The faces must be wound alike (a terrain's all face up).
    point = same_points(np.asarray(triangles, np.float32).reshape(-1, 3))
    face = face_normals(triangles).astype(np.float64)
    # What is a triangle's or a vertex's own is made a slice at a time, so that a terrain's
    # millions of triangles need no float64 copy of all their corners.
    weight = np.empty((len(face), 3))
    for a in range(0, len(face), NORMAL_SLICE):
        weight[a:a + NORMAL_SLICE] = corner_angles(triangles[a:a + NORMAL_SLICE])
    total = np.zeros((point.max() + 1 if point.size else 0, 3))
    for axis in range(3):
        total[:, axis] = np.bincount(point, (weight * face[:, None, axis]).ravel(), minlength=len(total))
    del weight
    codes = np.empty(len(point), np.uint32)
    for a in range(0, len(point), NORMAL_SLICE):
        n, ok = unit_rows(total[point[a:a + NORMAL_SLICE]])
        n[~ok] = face[(a + np.flatnonzero(~ok)) // 3]
        codes[a:a + NORMAL_SLICE] = encode_normals(n)
    return codes.reshape(-1, 3)


def corner_angles(triangles: np.ndarray) -> np.ndarray:
    """float64 (T, 3): each triangle's angle at each of its corners, in radians."""
    # Components by corners by triangles: every step runs along the triangles.
    corners = np.ascontiguousarray(np.asarray(triangles, np.float64).transpose(2, 1, 0))
    angle = np.empty(corners.shape[2:0:-1])
    for k in range(3):
        a, _ = unit_columns(corners[:, (k + 1) % 3] - corners[:, k])
        b, _ = unit_columns(corners[:, (k + 2) % 3] - corners[:, k])
        angle[:, k] = np.arccos(np.clip(np.einsum("ji,ji->i", a, b), -1.0, 1.0))
    return angle


def same_points(points: np.ndarray) -> np.ndarray:
    """intp (N,): a number per distinct point of float32 (N, 3), the same for points whose
    coordinates are the same bits. Two sorts of 64-bit keys, (x, z) then (the rank of (x, z),
    y): several times faster than np.unique on the 12-byte rows."""
    bits = np.ascontiguousarray(points, np.float32).view(np.uint32)
    key = bits[:, 0].astype(np.uint64) << np.uint64(32) | bits[:, 2]
    order = np.argsort(key)
    key = key[order]
    rank = np.zeros(len(key), np.uint64)
    np.cumsum(key[1:] != key[:-1], out=rank[1:])
    key = rank << np.uint64(32) | bits[order, 1]
    del rank
    within = np.argsort(key)
    order, key = order[within], key[within]
    del within
    number = np.zeros(len(key), np.intp)
    np.cumsum(key[1:] != key[:-1], out=number[1:])
    del key
    out = np.empty(len(number), np.intp)
    out[order] = number
    return out


def orthonormal_basis(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to each unit row of n and to each other.

    Duff et al., "Building an Orthonormal Basis, Revisited" (JCGT 2017): no branch
    on the axis, continuous everywhere except the -z pole.
    """
    x, y, z = n[:, 0], n[:, 1], n[:, 2]
    sign = np.where(z >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + z)
    b = x * y * a
    u = np.column_stack((1.0 + sign * x * x * a, sign * b, -sign * x))
    v = np.column_stack((b, sign + y * y * a, -y))
    return u, v


LEAF_BEND = 0.6   # how far a leaf card's vertex normals lean out from its face normal
# A card's corners as (across, along) signs, triangle by triangle: stalk left, stalk right,
# tip right, then stalk left, tip right, tip left. Its uvs are the same halved and shifted
# into [0, 1], v from the stalk to the tip.
CARD_CORNERS = np.array([[(-1, -1), (1, -1), (1, 1)], [(-1, -1), (1, 1), (-1, 1)]], np.float32)
CARD_UVS = 0.5 * CARD_CORNERS + 0.5


def leaf_cards(centre: np.ndarray, along: np.ndarray, facing: np.ndarray, size: np.ndarray,
               width: float = 0.44) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A rectangular leaf card (two triangles) per centre (L, 3), its stalk-to-tip axis along
    `along` (L, 3) and its face towards `facing` (L, 3; any lengths, not parallel), `size` long
    from stalk to tip and `width` times as wide; the kernels cut the leaf's outline out of it
    (kernels/leaf.cl).

    Returns float32 (2L, 3, 3) triangles, uint32 (2L, 3) normal codes that lean out from the
    card's centre towards each corner, so a flat card shades like a leaf curved about its
    midrib and tip (the two halves share their corners' codes), and float32 (2L, 3, 2) card
    coordinates (CARD_UVS for every card).
    """
    along, _ = unit_columns(np.asarray(along).T)
    across, _ = unit_columns(cross_columns(along, np.asarray(facing).T))
    centre = np.asarray(centre).T
    half_len = (0.5 * size) * along
    half_wid = (0.5 * width * size) * across
    # The four corners once each (two of them are in both triangles): the stalk's end and the
    # tip, then across to either side.
    corners = {}
    for sl, end in ((-1, centre - half_len), (1, centre + half_len)):
        corners[-1, sl], corners[1, sl] = end - half_wid, end + half_wid
    out = np.empty((len(size), 2, 3, 3), dtype=np.float32)
    for t in range(2):
        for c in range(3):
            out[:, t, c] = corners[tuple(int(x) for x in CARD_CORNERS[t, c])].T
    uvs = np.broadcast_to(CARD_UVS[None], (len(size), 2, 3, 2)).reshape(-1, 3, 2)
    return out.reshape(-1, 3, 3), card_codes(along, across).reshape(-1, 3), uvs


def card_codes(along: np.ndarray, across: np.ndarray) -> np.ndarray:
    """uint32 (L, 2, 3): the normal codes of leaf cards' corners, triangle by triangle, from
    their unit stalk-to-tip axes and unit axes across (3, L), perpendicular to each other:
    each corner's leans out from the card's centre towards it (leaf_cards)."""
    # The face normal (the winding's: the card's front has u to the right of v) and the two
    # in-plane axes are orthonormal, so every corner's lean has the same length: the codes
    # need no normalising.
    face = cross_columns(across, along)
    lean = LEAF_BEND * np.sqrt(0.5)
    corner_codes = {}
    for sw in (-1, 1):
        # The leans towards the tip's corners; the stalk's are their opposites, exactly.
        tip = lean * (along + sw * across)
        corner_codes[sw, 1] = octahedral_codes(*(face + tip).astype(np.float32))
        corner_codes[-sw, -1] = octahedral_codes(*(face - tip).astype(np.float32))
    codes = np.empty((along.shape[1], 2, 3), np.uint32)
    for t in range(2):
        for c in range(3):
            codes[:, t, c] = corner_codes[tuple(int(x) for x in CARD_CORNERS[t, c])]
    return codes


def bounding_spheres(triangles: np.ndarray, ranges: np.ndarray, pool: Executor | None = None) -> np.ndarray:
    """Per-object sphere (centre of the box, radius to the farthest vertex), float32 (O, 4).

    The radius is rounded up so that float32 tests against the sphere keep every vertex.
    An object with no triangles yet (a seedling) keeps a zero sphere. `pool` (an Executor)
    takes the batches of objects side by side.
    """
    out = np.zeros((len(ranges) - 1, 4), dtype=np.float64)
    count = 3 * np.diff(ranges)  # vertices per object
    filled = np.flatnonzero(count > 0)

    # Objects a batch at a time, so the coordinates' transposed copy and the distances stay
    # small enough for the caches instead of several copies of the whole mesh.
    def spheres(batch):
        lo, hi = ranges[batch[0]], ranges[batch[-1] + 1]
        # Coordinates as rows, so each object's vertices are one contiguous run to reduce.
        coords = np.ascontiguousarray(triangles[lo:hi].reshape(-1, 3).T)
        first = 3 * (ranges[batch] - lo)
        centre = 0.5 * (np.minimum.reduceat(coords, first, axis=1).astype(np.float64)
                        + np.maximum.reduceat(coords, first, axis=1))
        coords -= np.repeat(centre.astype(np.float32), count[batch], axis=1)
        radius = np.sqrt(np.maximum.reduceat(coords[0] * coords[0] + coords[1] * coords[1]
                                             + coords[2] * coords[2], first))
        radius = radius.astype(np.float64)  # padded in float64
        out[batch, :3] = centre.T
        out[batch, 3] = radius * (1.0 + 1e-5) + 1e-6 * (1.0 + np.abs(centre).max(axis=0))

    batches = [batch for batch in np.array_split(filled, max(1, int(count.sum()) // SPHERE_BATCH_VERTICES))
               if len(batch)]
    for _ in (pool.map if pool is not None else map)(spheres, batches):
        pass
    return out.astype(np.float32)


@dataclass(frozen=True)
class Part:
    """Triangles for `assemble` made a batch at a time, in object order: `objects` (K,),
    ascending, is the object of each of the part's units (a triangle, a band of a tube, the
    cards of a leaf), each `per_unit` triangles; `batches()` yields (triangles, material id or
    ids, normal codes) of whole units, in that order, and with `uvs` their surface coordinates
    (float32 (K, 3, 2)) as a fourth element. A batch may be a buffer that the next
    overwrites: assemble copies each into place before it asks for the next. Parts are
    made side by side on threads: `batches` must not share buffers with another part's."""

    objects: np.ndarray
    per_unit: int
    batches: Callable[[], Iterable[tuple]]
    uvs: bool = False

    @classmethod
    def of(cls, triangles, material_ids, object_ids, normals=None, uvs=None) -> "Part":
        """A part of whole arrays, sorted by object (stably) if they are not; without normals
        it is shaded flat, without uvs its surface coordinates are zeros."""
        triangles = np.asarray(triangles, np.float32)
        uvs = None if uvs is None else np.asarray(uvs, np.float32)
        material_ids = np.broadcast_to(np.asarray(material_ids, np.int32), len(triangles))
        object_ids = np.asarray(object_ids, np.int32)
        normals = flat_normals(triangles) if normals is None else normals
        if not np.all(object_ids[1:] >= object_ids[:-1]):
            # numpy's stable sort is a radix sort for 16-bit keys, several times faster.
            key = object_ids.astype(np.uint16) if object_ids.max() < 1 << 16 else object_ids
            order = np.argsort(key, kind="stable")
            triangles, material_ids = triangles[order], material_ids[order]
            object_ids, normals = object_ids[order], normals[order]
            uvs = None if uvs is None else uvs[order]
        if uvs is None:
            return cls(object_ids, 1, lambda: [(triangles, material_ids, normals)])
        return cls(object_ids, 1, lambda: [(triangles, material_ids, normals, uvs)], True)


def assemble(parts: list, materials, names=(), n_objects: int | None = None,
             bottom_up_objects=(), room: int = 0) -> Mesh:
    """Mesh from Parts or (triangles, material id or ids, object id per triangle[, normals[,
    uvs]]) tuples (Part.of), sorted by object (stably, so an object keeps the order of its
    triangles, part after part); normals are uint32 (T, 3) codes (encode_normals), uvs float32
    (T, 3, 2). The mesh has uvs if some part has (zeros for the others' triangles), else None.
    `n_objects` counts objects with no triangles too (default: up to the largest id). Each
    array has `room` rows more after the mesh's, untouched (rows_after), for triangles that
    are to follow the mesh's in memory."""
    parts = [p if isinstance(p, Part) else Part.of(*p) for p in parts]
    if n_objects is None:
        n_objects = max((int(p.objects[-1]) + 1 for p in parts if p.objects.size), default=0)
    counts = np.array([np.bincount(p.objects, minlength=n_objects) * p.per_unit
                       for p in parts], np.int64).reshape(-1, n_objects)   # no parts: no triangles
    ranges = np.concatenate([[0], np.cumsum(counts.sum(axis=0))])
    into = ranges[:-1] + np.cumsum(counts, axis=0) - counts     # (part, object): where its run goes
    n = ranges[-1]
    tris = populated_empty((n + room, 3, 3), np.float32)[:n]
    # The arrays the render kernel reads as they are, aligned so a CPU device can.
    mat = populated_empty(n + room, np.int32)[:n]
    normals = populated_empty((n + room, 3), np.uint32)[:n]
    obj = populated_empty(n + room, np.int32)[:n]
    uvs = populated_empty((n + room, 3, 2), np.float32)[:n] if any(p.uvs for p in parts) else None
    # Each batch goes straight to its place, object run by object run: the mesh is written
    # once, and a stand's bark or leaves are never in memory whole besides.
    def place(part, count, at):
        src = np.concatenate([[0], np.cumsum(count)])   # the part's own numbering
        done = 0
        for batch in part.batches():
            part_tris, part_mat, part_normals = batch[:3]
            end = done + len(part_tris)
            first = np.searchsorted(src, done, side="right") - 1
            for o in first + np.flatnonzero(count[first:np.searchsorted(src, end)]):
                a, b = max(done, src[o]), min(end, src[o + 1])
                to = slice(at[o] + a - src[o], at[o] + b - src[o])
                tris[to] = part_tris[a - done:b - done]
                mat[to] = part_mat if np.ndim(part_mat) == 0 else part_mat[a - done:b - done]
                normals[to] = part_normals[a - done:b - done]
                if uvs is not None:
                    uvs[to] = batch[3][a - done:b - done] if part.uvs else 0.0
                obj[to] = o
            done = end

    # The parts write disjoint runs, so they are made side by side on the cores (numpy lets
    # go of the GIL in its loops), each as it would be alone: the same bytes.
    with ThreadPoolExecutor(os.cpu_count() or 1) as pool:
        for _ in pool.map(place, parts, counts, into):
            pass
        spheres = bounding_spheres(tris, ranges, pool)
    return Mesh(tris, mat, obj, spheres, tuple(materials), tuple(names),
                tuple(bottom_up_objects), normals, uvs)
