"""A heightfield terrain from seeded fractal noise, for the forest to stand on.

Heights live on a (resolution + 1)^2 grid over the bounds, from fBm (fractal
Brownian motion: octaves of gradient noise, each `lacunarity` times finer and
`gain` times weaker), optionally ridged (mountains), smoothed and thermally
eroded. The mesh splits every grid cell into two triangles along the same
diagonal, and `height` and `slope` interpolate linearly on those triangles, so
they describe exactly the surface that is drawn and that the trees stand on.

Beyond the bounds the land goes on to the horizon: a far field of rings
round the near grid, each a strip of cells larger than the ring inside it, out to FAR_REACH times the bounds' larger side (farther for high
land). A ring's inner edge has exactly the vertices of the edge inside it and
each strip is stitched between its two edges, so there are no cracks and no
T-junctions. Its heights are the same noise with the octaves finer than its
cells left out, blended from the near grid's edge over FAR_BLEND.

Imports params and hashing; nothing from geometry/, trace/ or app/.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from ..params import COORD_LIMIT, GROUND, ROCK, SNOW, check_bounds, check_int, check_real
from ..hashing import hash_uniform, mix64


# Grid cells along a side at most: a 4,096-cell grid is 33.6 M triangles, two thirds of what
# an instanced mesh may flatten to (instances.MAX_FLAT_TRIANGLES), and 6,000-unit mountains
# need 2,048 for cells of 3 units. A terrain's cells are much of a landscape's memory, so the
# forest's memory check counts them (forest.check_memory).
MAX_RESOLUTION = 4096


@dataclass(frozen=True)
class TerrainShape:
    """Parameters of one look; `Terrain` takes any of them as keyword overrides.

    The relief grows with the land, as real relief does: `height` (the highest point over the
    lowest), unless given, is `relief_share` of the bounds' larger side L on small land,
    levelling off towards `max_relief` on large land: max_relief (1 - exp(-share L / max_relief)).
    frequency: noise cycles across L at the first octave, but a cycle is at most
    `max_wavelength` units long, so large land has more ridges rather than larger ones.
    resolution: grid cells along each side; unless given, enough for the finest octave's cycle
    to span CELLS_PER_CYCLE cells (between the preset's smallest and MAX_AUTO_RESOLUTION).
    snow_line: fraction of the height above which ground turns to snow (None: never);
    tree_line: fraction of the height above which no tree grows, thinning over TREE_LINE_FADE
    of the height below it (None: trees up to the snow); rock_slope: degrees above which ground
    is bare rock. Trees grow on neither rock nor snow.
    """

    octaves: int = 5
    lacunarity: float = 2.0
    gain: float = 0.5
    frequency: float = 2.0
    height: float | None = None
    relief_share: float = 0.0
    max_relief: float = 1e5
    max_wavelength: float = 1e7
    resolution: int | None = None
    ridged: bool = False
    smoothing: int = 0
    erosion: int = 0
    snow_line: float | None = None
    tree_line: float | None = None
    rock_slope: float = 40.0

    def __post_init__(self):
        object.__setattr__(self, "octaves", check_int("octaves", self.octaves, 1, 16))
        object.__setattr__(self, "lacunarity", check_real("lacunarity", self.lacunarity, 1.0, 8.0))
        object.__setattr__(self, "gain", check_real("gain", self.gain, 0.0, 1.0))
        object.__setattr__(self, "frequency", check_real("frequency", self.frequency, 0.0, 1e4, lo_open=True))
        if self.height is not None:
            object.__setattr__(self, "height", check_real("height", self.height, 0.0, 1e5))
        object.__setattr__(self, "relief_share", check_real("relief_share", self.relief_share, 0.0, 1.0))
        object.__setattr__(self, "max_relief", check_real("max_relief", self.max_relief, 0.0, 1e5,
                                                          lo_open=True))
        object.__setattr__(self, "max_wavelength", check_real("max_wavelength", self.max_wavelength,
                                                              0.0, 1e7, lo_open=True))
        if self.resolution is not None:
            object.__setattr__(self, "resolution",
                               check_int("resolution", self.resolution, 1, MAX_RESOLUTION))
        if not isinstance(self.ridged, bool):
            raise ValueError(f"ridged must be True or False, got {self.ridged!r}")
        object.__setattr__(self, "smoothing", check_int("smoothing", self.smoothing, 0, 100))
        object.__setattr__(self, "erosion", check_int("erosion", self.erosion, 0, 1000))
        for line in ("snow_line", "tree_line"):
            if getattr(self, line) is not None:
                object.__setattr__(self, line, check_real(line, getattr(self, line), 0.0, 1.0))
        object.__setattr__(self, "rock_slope", check_real("rock_slope", self.rock_slope, 0.0, 90.0))

    def relief(self, span: float) -> float:
        """The height on land `span` units across: `height` if given, else relief_share of the
        span, levelling off towards max_relief."""
        if self.height is not None:
            return self.height
        return self.max_relief * -math.expm1(-self.relief_share * span / self.max_relief)

    def wavelength(self, span: float) -> float:
        """The first octave's cycle on land `span` units across."""
        return min(span / self.frequency, self.max_wavelength)

    def grid_cells(self, span: float) -> int:
        """`resolution` if given, else enough cells for the finest octave (none for flat land)."""
        if self.resolution is not None:
            return self.resolution
        if self.relief(span) == 0.0:
            return 1
        finest = span / self.wavelength(span) * self.lacunarity ** (self.octaves - 1)
        return int(np.clip(math.ceil(CELLS_PER_CYCLE * finest - 1e-9), MIN_AUTO_RESOLUTION,
                           MAX_AUTO_RESOLUTION))


# The grid's default resolution: the finest octave's cycle spans this many cells (where
# fbm's fade for coarse cells would start to take it away), on at least the smallest grid
# that today's 80-unit scenes look right on and at most one whose BVH and erosion stay cheap.
CELLS_PER_CYCLE = 8
MIN_AUTO_RESOLUTION = 128
MAX_AUTO_RESOLUTION = 512
# The heightfield's noise is made this many rows at a time, and eroded this many.
NOISE_ROWS = 32
ERODE_ROWS = 32
# Below the tree line trees thin out over this fraction of the height.
TREE_LINE_FADE = 0.15


TERRAIN_PRESETS: dict[str, TerrainShape] = {
    "plain": TerrainShape(height=0.0, resolution=1),
    # Hills: about a tenth of a small field's side (10 units on 80), 64 over 600, 170 over
    # 2,000 and 310 over 10,000 (landform classes: hills 90-300 m), crests some 750 units
    # apart at most.
    "hills": TerrainShape(octaves=4, frequency=2.0, relief_share=0.12, max_relief=320.0,
                          max_wavelength=1500.0, smoothing=2, rock_slope=30.0),
    # Mountains: 0.3 of the side on small land, about 540 units over 2,000 and 1,900 over
    # 10,000, levelling off towards 3,000 (Gaea's default: 2.6 km over 5 km); main ridges some
    # 3,000 units apart at most; the tree line below the snow, as in the Alps (about 2,000 m
    # and 2,800 m over valleys at 500 m).
    "mountains": TerrainShape(octaves=5, frequency=1.0, gain=0.4, relief_share=0.3,
                              max_relief=3000.0, max_wavelength=6000.0, ridged=True, smoothing=1,
                              erosion=100, snow_line=0.7, tree_line=0.55, rock_slope=38.0),
}


# The far field: how far it reaches past the bounds, in multiples of the bounds' larger side,
# and at least far enough that a view a degree below the horizon from TREETOP_HEIGHT over the
# highest point meets land (1 / tan 1 degree = 57.3); the fewest cells along a side of a ring
# (on land with relief, within FAR_RELIEF_REACH times the larger side of the bounds, enough
# for its first octave's ridges to go on past the bounds and stand on the skyline), and how
# many fewer each ring has than the one inside it (slowly: a camera outside the
# bounds has the far field in its foreground); over how much of the larger side its noise
# takes over from the near grid's edge heights; up to how many times the near grid's cells
# a ring's may be and still have rock and snow.
FAR_REACH = 100.0
TREETOP_HEIGHT = 15.0
HORIZON_REACH = 60.0
FAR_MIN_CELLS = 8
FAR_RELIEF_CELLS = 32
FAR_RELIEF_REACH = 3.0
FAR_COARSENING = 1.25
FAR_BLEND = 0.25
FAR_DETAIL = 2.0


def _loop(x0: float, z0: float, x1: float, z1: float, nx: int, nz: int):
    """Points round a rectangle, nx along each x side and nz along each z side, from the corner
    (x0, z0) through (x1, z0), (x1, z1), (x0, z1): x, z (float64) and the parameter side +
    fraction along it, so that corners fall on whole numbers."""
    fx, fz = np.arange(nx) / nx, np.arange(nz) / nz
    x = np.concatenate([x0 + (x1 - x0) * fx, np.full(nz, x1), x1 - (x1 - x0) * fx, np.full(nz, x0)])
    z = np.concatenate([np.full(nx, z0), z0 + (z1 - z0) * fz, np.full(nx, z1), z1 - (z1 - z0) * fz])
    t = np.concatenate([fx, 1 + fz, 2 + fx, 3 + fz])
    return x, z, t


def _stitch(t_inner: np.ndarray, t_outer: np.ndarray) -> np.ndarray:
    """int (T, 3): triangles of the strip between two closed loops of points given by their
    parameters (ascending from 0, below 4); indices into inner then outer. Walking both loops
    together, each step to the next point of one loop makes a triangle with the current point
    of the other, so every point of both is a vertex (no T-junctions)."""
    na, nb = len(t_inner), len(t_outer)
    steps = np.concatenate([np.append(t_inner[1:], 4.0), np.append(t_outer[1:], 4.0)])
    inner_step = np.concatenate([np.ones(na, bool), np.zeros(nb, bool)])
    order = np.argsort(steps, kind="stable")     # ties: the inner loop first
    inner_step = inner_step[order]
    i = np.cumsum(inner_step) - inner_step       # the current points before each step
    j = np.cumsum(~inner_step) - ~inner_step
    a, a_next = i % na, (i + 1) % na
    b, b_next = na + j % nb, na + (j + 1) % nb
    return np.where(inner_step[:, None], np.column_stack([a, a_next, b]),
                    np.column_stack([a, b_next, b]))


# The noise lattice's hash: a lattice point's x and z times two odd 64-bit constants, so that
# neighbouring points get unrelated gradients; each octave's key is the terrain's key plus
# its number times a third, so the octaves' lattices are unrelated too.
LATTICE_X = 0x9E3779B97F4A7C15
LATTICE_Z = 0xC2B2AE3D27D4EB4F
OCTAVE_STRIDE = 0x632BE59BD9B4E019


def _lattice_angles(i: np.ndarray, j: np.ndarray, key: int) -> np.ndarray:
    """The gradient's angle at lattice points (i, j) (int64 arrays that broadcast)."""
    with np.errstate(over="ignore"):
        h = mix64(i.astype(np.uint64) * np.uint64(LATTICE_X)
                  ^ j.astype(np.uint64) * np.uint64(LATTICE_Z) ^ np.uint64(key))
    return (h >> np.uint64(11)).astype(np.float64) * (2.0 * math.pi / (1 << 53))


def gradient_noise(x: np.ndarray, z: np.ndarray, key: int) -> np.ndarray:
    """2-D gradient (Perlin-style) noise in about [-1, 1], hashed lattice, quintic fade."""
    x0, z0 = np.floor(x), np.floor(z)
    fx, fz = x - x0, z - z0
    ix, iz = x0.astype(np.int64), z0.astype(np.int64)
    # Where the points are many more than the lattice points round them (a grid's octaves
    # but the finest), each lattice point's gradient is hashed once and gathered.
    lo_i, lo_j = (int(a.min(initial=0)) for a in (ix, iz))
    wide, deep = (int(a.max(initial=0)) - lo + 2 for a, lo in ((ix, lo_i), (iz, lo_j)))
    if wide * deep < ix.size:
        angle = _lattice_angles(np.arange(lo_i, lo_i + wide)[None, :],
                                np.arange(lo_j, lo_j + deep)[:, None], key).ravel()
        cos, sin, at = np.cos(angle), np.sin(angle), (iz - lo_j) * wide + (ix - lo_i)

        def corner(dx, dz):
            k = at + (dz * wide + dx)
            return cos[k] * (fx - dx) + sin[k] * (fz - dz)
    else:
        def corner(dx, dz):
            angle = _lattice_angles(ix + dx, iz + dz, key)
            return np.cos(angle) * (fx - dx) + np.sin(angle) * (fz - dz)

    def fade(t):
        return t * t * t * (t * (t * 6.0 - 15.0) + 10.0)

    u, v = fade(fx), fade(fz)
    bottom = corner(0, 0) * (1 - u) + corner(1, 0) * u
    top = corner(0, 1) * (1 - u) + corner(1, 1) * u
    return math.sqrt(2.0) * (bottom * (1 - v) + top * v)


def hash_offsets(seed: int) -> np.ndarray:
    """Two offsets in [0, 1) from the seed."""
    return hash_uniform(np.array([seed], dtype=np.uint64), 2)[0]


def fbm(x: np.ndarray, z: np.ndarray, shape: TerrainShape, seed: int, cell=None) -> np.ndarray:
    """Fractal sum of octaves; ridged noise folds each octave into sharp crests. With `cell`
    (the grid's spacing at each point, in noise units) octaves too fine for it to show
    smoothly fade to their mean (kept while a cycle spans 8 cells, gone at 4), so a coarse
    grid neither aliases them nor shows them as facets."""
    total = np.zeros_like(x)
    amplitude, frequency = 1.0, 1.0
    base = int(mix64(np.array([seed], dtype=np.uint64))[0])
    mean = 1.0 / 3.0 if shape.ridged else 0.0
    for octave in range(shape.octaves):
        n = gradient_noise(x * frequency, z * frequency, (base + octave * OCTAVE_STRIDE) & (2**64 - 1))
        term = (1.0 - np.abs(n)) ** 2 if shape.ridged else n
        if cell is not None:
            keep = np.clip(2.0 - 8.0 * frequency * cell, 0.0, 1.0)
            term = keep * term + (1.0 - keep) * mean
        total += amplitude * term
        amplitude *= shape.gain
        frequency *= shape.lacunarity
    return total


def _smooth(h: np.ndarray) -> np.ndarray:
    """One 3x3 box blur with clamped edges."""
    p = np.pad(h, 1, mode="edge")
    return sum(p[i:i + h.shape[0], j:j + h.shape[1]] for i in range(3) for j in range(3)) / 9.0


def _erode(h: np.ndarray, cell: float, steps: int, talus_deg: float = 35.0,
           rate: float = 0.2) -> np.ndarray:
    """`steps` steps of thermal erosion: in each, between each pair of neighbouring grid
    points, a share of the height difference past the talus angle slides from the higher to
    the lower."""
    talus = math.tan(math.radians(talus_deg)) * cell
    h, out = h.copy(), np.empty_like(h)
    rows, cols = h.shape
    # A slice of ERODE_ROWS rows at a time, its flows in buffers that stay in the caches: each
    # point's own arithmetic, in the same order (the flows along z, then along x), the same bits.
    along_z, along_x = np.empty((ERODE_ROWS + 1, cols)), np.empty((ERODE_ROWS, cols - 1))
    clipped_z, clipped_x = np.empty_like(along_z), np.empty_like(along_x)

    def past(flow, clipped):
        """The difference past the talus, d - clip(d, -talus, talus) (the same bits as sign(d)
        * max(|d| - talus, 0)), times the share that slides."""
        np.minimum(flow, talus, out=clipped)
        np.maximum(clipped, -talus, out=clipped)
        np.subtract(flow, clipped, out=flow)
        np.multiply(flow, rate * 0.5, out=flow)

    for _ in range(steps):
        for a in range(0, rows, ERODE_ROWS):
            b = min(a + ERODE_ROWS, rows)
            # The pairs (r, r + 1) along z that touch rows a .. b - 1, and those along x.
            p0, p1 = max(a - 1, 0), min(b, rows - 1)
            fz, cz = along_z[:p1 - p0], clipped_z[:p1 - p0]
            np.subtract(h[p0:p1], h[p0 + 1:p1 + 1], out=fz)
            past(fz, cz)
            fx, cx = along_x[:b - a], clipped_x[:b - a]
            np.subtract(h[a:b, :-1], h[a:b, 1:], out=fx)
            past(fx, cx)
            o = out[a:b]
            o[...] = h[a:b]
            o[:p1 - a] -= fz[a - p0:]                      # rows that are a pair's lower
            o[max(a, 1) - a:] += fz[max(a, 1) - 1 - p0:b - 1 - p0]   # a pair's upper
            o[:, :-1] -= fx
            o[:, 1:] += fx
        h, out = out, h
    return h


def morton_codes(i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """uint64 codes of the 2-D Morton (Z-order) curve through cells (i, j), non-negative
    integers below 2^32."""
    i, j = np.asarray(i, np.uint64), np.asarray(j, np.uint64)
    code = np.zeros(i.shape, np.uint64)
    for bit in range(max(1, int(max(i.max(initial=0), j.max(initial=0))).bit_length())):
        b = np.uint64(bit)
        code |= ((i >> b) & np.uint64(1)) << np.uint64(2 * bit)
        code |= ((j >> b) & np.uint64(1)) << np.uint64(2 * bit + 1)
    return code


def z_order(n: int) -> np.ndarray:
    """The cells of an n x n grid (row-major numbers) along the Z-order (Morton) curve."""
    j, i = np.divmod(np.arange(n * n, dtype=np.uint64), np.uint64(n))
    return np.argsort(morton_codes(i, j), kind="stable")


class Locator:
    """Finds the triangle (xz corners float64 (T, 3, 2), not overlapping) under points in a box
    (lo, hi: float64 (2,)): the triangles over the box are binned once on a grid about as fine
    as the smallest of them, so each point tests only its cell's few."""

    def __init__(self, corners: np.ndarray, lo: np.ndarray, hi: np.ndarray):
        self.corners, self.lo, self.hi = corners, lo, hi
        t_lo, t_hi = corners.min(axis=1), corners.max(axis=1)
        near = np.flatnonzero(((t_lo <= hi) & (t_hi >= lo)).all(axis=1))
        t_lo, t_hi = np.maximum(t_lo[near], lo), np.minimum(t_hi[near], hi)
        smallest = np.ptp(corners[near], axis=1).max(axis=1).min() if len(near) else 1.0
        self.cell = max(float(smallest), float((hi - lo).max()) / LOCATE_CELLS, 1e-9)
        self.cells = np.floor((hi - lo) / self.cell).astype(np.int64) + 1
        first = np.floor((t_lo - lo) / self.cell).astype(np.int64)
        size = np.floor((t_hi - lo) / self.cell).astype(np.int64) - first + 1
        # Every (triangle, cell) pair of each triangle's box, sorted by cell.
        count = size[:, 0] * size[:, 1]
        owner = np.repeat(np.arange(len(near)), count)
        k = np.arange(len(owner)) - np.repeat(np.cumsum(count) - count, count)
        key = ((first[owner, 1] + k // size[owner, 0]) * self.cells[0]
               + first[owner, 0] + k % size[owner, 0])
        order = np.argsort(key, kind="stable")
        self.owner = near[owner[order]]
        self.start = np.searchsorted(key[order], np.arange(self.cells[0] * self.cells[1] + 1))

    def covers(self, lo: np.ndarray, hi: np.ndarray) -> bool:
        return bool((lo >= self.lo).all() and (hi <= self.hi).all())

    def find(self, x: np.ndarray, z: np.ndarray):
        """int64 indices of the triangle under each point (in the box), -1 where none, and
        the point's barycentric u, v along the triangle's edges from its first corner."""
        n = len(x)
        index, out_u, out_v = np.full(n, -1, np.int64), np.zeros(n), np.zeros(n)
        p = np.column_stack([x, z])
        at = np.minimum(np.floor((p - self.lo) / self.cell).astype(np.int64), self.cells - 1)
        at = at[:, 1] * self.cells[0] + at[:, 0]
        begin, many = self.start[at], self.start[at + 1] - self.start[at]
        for k in range(int(many.max(initial=0))):
            todo = np.flatnonzero((many > k) & (index < 0))
            t = self.owner[begin[todo] + k]
            c = self.corners[t]
            a, e1, e2 = c[:, 0], c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]
            d = p[todo] - a
            det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                u = (d[:, 0] * e2[:, 1] - d[:, 1] * e2[:, 0]) / det
                v = (e1[:, 0] * d[:, 1] - e1[:, 1] * d[:, 0]) / det
            inside = (u >= -1e-12) & (v >= -1e-12) & (u + v <= 1 + 1e-12) & (det != 0)
            index[todo[inside]], out_u[todo[inside]], out_v[todo[inside]] = t[inside], u[inside], v[inside]
        return index, out_u, out_v


# A Locator's grid has at most this many cells along its box's longer side; a box made for
# points is this share of its size larger on every side, so that nearby points reuse it.
LOCATE_CELLS = 2048
LOCATE_MARGIN = 0.05
# The near grid is meshed this many cells at a time.
SLICE_CELLS = 1 << 18


def land_shape(preset: str, bounds, **overrides) -> TerrainShape:
    """The preset's shape with `overrides`, and the height and resolution that land of
    `bounds` gives it (what a Terrain of them has, without making its heights)."""
    (x0, z0), (x1, z1) = check_bounds(bounds)
    span = max(x1 - x0, z1 - z0)
    shape = replace(TERRAIN_PRESETS[preset], **overrides)
    return replace(shape, height=shape.relief(span), resolution=shape.grid_cells(span))


class Terrain:
    """A heightfield over `bounds` from a preset ("plain", "hills", "mountains") and overrides.

    `height(x, z)` and `slope(x, z)` (degrees) are vectorised over numpy arrays; points
    outside the bounds take the nearest edge's values.
    """

    def __init__(self, preset: str = "plain", bounds=((-40.0, -40.0), (40.0, 40.0)), seed: int = 0,
                 y: float = 0.0, **overrides):
        if preset not in TERRAIN_PRESETS:
            raise ValueError(f"terrain preset must be one of {', '.join(TERRAIN_PRESETS)}; got {preset!r}")
        unknown = set(overrides) - set(TerrainShape.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown terrain parameter(s) {sorted(unknown)}; allowed: "
                             f"{', '.join(TerrainShape.__dataclass_fields__)}")
        self.preset = preset
        self.bounds = check_bounds(bounds)
        (x0, z0), (x1, z1) = self.bounds
        self.span = max(x1 - x0, z1 - z0)
        self.shape = land_shape(preset, self.bounds, **overrides)
        self.seed = check_int("terrain seed", seed, 0, 2**63 - 1)
        self.y = check_real("y", y, -COORD_LIMIT, COORD_LIMIT)
        n = self.shape.resolution
        self.xs = np.linspace(x0, x1, n + 1)
        self.zs = np.linspace(z0, z1, n + 1)
        self.heights = self._heightfield()
        self._locator = None       # far_surface's, made on the first query

    def _noise_coordinates(self, x: np.ndarray, z: np.ndarray):
        """World x, z as the noise's coordinates, in cycles of the first octave, and a seeded
        offset that keeps grid points off the noise lattice, where gradient noise is 0."""
        (x0, z0), _ = self.bounds
        wavelength = self.shape.wavelength(self.span)
        ox, oz = 1000.0 * hash_offsets(self.seed)
        return (x - x0) / wavelength + ox, (z - z0) / wavelength + oz

    def _heightfield(self) -> np.ndarray:
        """float64 (resolution + 1, resolution + 1), rows along z, from y to y + height. Keeps
        the affine map from noise to height in `_scale` for the far field."""
        s = self.shape
        self._scale = (0.0, 0.0)
        if s.height == 0.0:
            return np.full((len(self.zs), len(self.xs)), self.y)
        (x0, z0), (x1, z1) = self.bounds
        # The noise a slice of rows at a time, whose arrays stay in the caches: each point's
        # own arithmetic, the same bits.
        nx, nz = self._noise_coordinates(self.xs, self.zs)
        h = np.empty((len(nz), len(nx)))
        for a in range(0, len(nz), NOISE_ROWS):
            h[a:a + NOISE_ROWS] = fbm(*np.meshgrid(nx, nz[a:a + NOISE_ROWS]), s, self.seed)
        for _ in range(s.smoothing):
            h = _smooth(h)
        low, scale = h.min(), s.height / max(h.max() - h.min(), 1e-12)
        h = (h - low) * scale
        cell = max(x1 - x0, z1 - z0) / s.resolution
        h = _erode(h, cell, s.erosion)
        # Erosion moves the range: normalise again, and keep the whole map.
        shift, rescale = h.min(), s.height / max(h.max() - h.min(), 1e-12)
        self._scale = (low + shift / scale, scale * rescale)
        return self.y + (h - shift) * rescale

    def _far_heights(self, x: np.ndarray, z: np.ndarray, cell: float, distance: float) -> np.ndarray:
        """Heights of far-field points `distance` past the bounds in cells `cell` wide: the
        noise without the octaves too fine for the cells, taking over from the height at the
        nearest point of the bounds over FAR_BLEND of the larger side."""
        if self.shape.height == 0.0:
            return np.full(len(x), self.y)
        low, scale = self._scale
        far = self.y + (fbm(*self._noise_coordinates(x, z), self.shape, self.seed,
                            cell / self.shape.wavelength(self.span)) - low) * scale
        w = min(1.0, distance / (FAR_BLEND * self.span))
        w = w * w * (3.0 - 2.0 * w)
        return (1.0 - w) * self.height(x, z) + w * far

    def far_field(self) -> tuple[np.ndarray, np.ndarray]:
        """float64 (T, 3, 3): the rings of the far field, ring after ring, each strip in order
        round the bounds; the first ring's inner edge is the near grid's edge, vertex for vertex.
        And bool (T,): the triangles of rings whose cells are over FAR_DETAIL times the near
        grid's."""
        (x0, z0), (x1, z1) = self.bounds
        span = max(x1 - x0, z1 - z0)
        reach = max(FAR_REACH * span, HORIZON_REACH * (self.shape.height + TREETOP_HEIGHT))
        n = self.shape.resolution
        # The near grid's edge, round from (x0, z0) as _loop goes.
        h = self.heights
        x, z, t = _loop(x0, z0, x1, z1, n, n)
        edge = np.concatenate([h[0, :-1], h[:-1, -1], h[-1, :0:-1], h[:0:-1, 0]])
        x[:n], x[2 * n:3 * n] = self.xs[:-1], self.xs[:0:-1]    # the grid's own coordinates
        z[n:2 * n], z[3 * n:] = self.zs[:-1], self.zs[:0:-1]
        inner = np.column_stack([x, edge, z])
        nx = nz = n
        distance, out, coarse = 0.0, [], []
        cell = max((x1 - x0) / n, (z1 - z0) / n)
        while distance < reach:
            relief = self.shape.height > 0.0 and distance < FAR_RELIEF_REACH * span
            nx, nz = (max(FAR_RELIEF_CELLS if relief else FAR_MIN_CELLS, round(c / FAR_COARSENING))
                      for c in (nx, nz))
            # About square cells: the ring as wide as its outer edge's cells are long.
            width = max((x1 - x0 + 2 * distance) / nx, (z1 - z0 + 2 * distance) / nz)
            distance = min(reach, distance + width)
            if reach - distance < 0.5 * width:
                distance = reach
            x, z, t_outer = _loop(x0 - distance, z0 - distance, x1 + distance, z1 + distance, nx, nz)
            outer = np.column_stack([x, self._far_heights(x, z, width, distance), z])
            points = np.concatenate([inner, outer])
            out.append(points[_stitch(t, t_outer)])
            coarse.append(np.full(len(out[-1]), width > FAR_DETAIL * cell))
            inner, t = outer, t_outer
        return np.concatenate(out), np.concatenate(coarse)

    def _locate(self, x, z):
        """Cell indices and the position inside the cell, clamped to the grid."""
        x = np.asarray(x, dtype=np.float64)
        z = np.asarray(z, dtype=np.float64)
        if not (np.isfinite(x).all() and np.isfinite(z).all()):
            raise ValueError("x and z must be finite")
        n = self.shape.resolution
        (x0, z0), (x1, z1) = self.bounds
        u = np.clip((x - x0) / (x1 - x0) * n, 0.0, n)
        v = np.clip((z - z0) / (z1 - z0) * n, 0.0, n)
        i = np.minimum(np.floor(u).astype(np.int64), n - 1)
        j = np.minimum(np.floor(v).astype(np.int64), n - 1)
        return i, j, u - i, v - j

    def _corners(self, x, z):
        """The heights at the four corners of the cell under each point (00, 10, 01, 11: x
        then z) and the point's position inside it."""
        i, j, fu, fv = self._locate(x, z)
        # Through the flat grid: one gather per corner is several times faster than h[j, i].
        flat, row = self.heights.reshape(-1), self.shape.resolution + 1
        at = j * row + i
        return flat.take(at), flat.take(at + 1), flat.take(at + row), flat.take(at + row + 1), fu, fv

    def _plane(self, x, z, corners=None):
        """Height and its gradient on the mesh triangle under each point (or under the
        `corners` _corners found)."""
        h00, h10, h01, h11, fu, fv = self._corners(x, z) if corners is None else corners
        # Cells split along the (0,0)-(1,1) diagonal: below it (fu >= fv) the triangle
        # (00, 10, 11), above it (00, 11, 01).
        lower = fu >= fv
        du = np.where(lower, h10 - h00, h11 - h01)
        dv = np.where(lower, h11 - h10, h01 - h00)
        height = h00 + du * fu + dv * fv
        (x0, z0), (x1, z1) = self.bounds
        n = self.shape.resolution
        return height, du * n / (x1 - x0), dv * n / (z1 - z0)

    def height(self, x, z) -> np.ndarray:
        """Surface height at (x, z)."""
        return self._plane(x, z)[0]

    def slope(self, x, z) -> np.ndarray:
        """Surface slope at (x, z) in degrees (0 flat, 90 vertical)."""
        return self._slope(*self._plane(x, z)[1:])

    @staticmethod
    def _slope(gx: np.ndarray, gz: np.ndarray) -> np.ndarray:
        return np.degrees(np.arctan(np.hypot(gx, gz)))

    def triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """The surface to the horizon as float32 (T, 3, 3) triangles and their int32 material
        ids: two per cell of the near grid, the cells in Z order, then the far field's rings'
        triangles along a Z-order curve of their centres."""
        # Cells in Z order, so that neighbours on the ground are neighbours in the array and
        # the "sah" builder can build the BVH bottom-up from it (Mesh.bottom_up_objects); the
        # rings follow. The near grid a slice of cells at a time: its float64 corners, the
        # materials' precision, take 144 bytes a cell.
        n = self.shape.resolution
        cells = z_order(n)
        far, coarse = self.far_field()
        normal = np.cross(far[:, 1] - far[:, 0], far[:, 2] - far[:, 0])
        far[normal[:, 1] < 0] = far[normal[:, 1] < 0][:, ::-1]        # up, as the near grid
        # Along a Morton curve of their centres too: in ring order, a run of triangles round
        # a corner would make a box round the whole forest that every low ray enters.
        centre = far.mean(axis=1)
        lo, size = centre.min(axis=0), np.ptp(centre, axis=0).max() or 1.0
        cell = ((centre[:, [0, 2]] - lo[[0, 2]]) / size * 65535).astype(np.uint64)
        order = np.argsort(morton_codes(cell[:, 0], cell[:, 1]), kind="stable")
        far, coarse = far[order], coarse[order]
        tris = np.empty((2 * n * n + len(far), 3, 3), np.float32)
        material = np.empty(len(tris), np.int32)
        for a in range(0, n * n, SLICE_CELLS):
            near = self._cell_triangles(cells[a:a + SLICE_CELLS])
            tris[2 * a:2 * a + len(near)] = near
            material[2 * a:2 * a + len(near)] = self._triangle_cover(near)
        tris[2 * n * n:] = far
        # A coarse ring's cells are too large for a patch of rock or snow to look like one:
        # its land is grass, faded by the haze.
        material[2 * n * n:] = np.where(coarse, GROUND, self._triangle_cover(far))
        return tris, material

    def _cell_triangles(self, cells: np.ndarray) -> np.ndarray:
        """float64 (2K, 3, 3): the two triangles of each of the near grid's cells (row-major
        numbers), wound so the normal points up (+y) for a viewer above."""
        j, i = np.divmod(cells, self.shape.resolution)

        def corner(dj, di):
            return np.stack((self.xs[i + di], self.heights[j + dj, i + di], self.zs[j + dj]), axis=-1)

        p00, p10, p01, p11 = corner(0, 0), corner(0, 1), corner(1, 0), corner(1, 1)
        lower = np.stack((p00, p11, p10), axis=-2)
        upper = np.stack((p00, p01, p11), axis=-2)
        return np.stack((lower, upper), axis=1).reshape(-1, 3, 3)

    def _triangle_cover(self, tris: np.ndarray) -> np.ndarray:
        """_cover's materials of float64 triangles (T, 3, 3) by their slopes and mean heights."""
        normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
        cos_up = np.abs(normal[:, 1]) / np.linalg.norm(normal, axis=1)
        return self._cover(np.degrees(np.arccos(np.clip(cos_up, 0.0, 1.0))), tris[:, :, 1].mean(axis=1))

    def _cover(self, slope: np.ndarray, mean_height: np.ndarray) -> np.ndarray:
        """int32 material ids of triangles with these slopes (degrees) and mean corner heights:
        rock where steep, snow above the snow line where not much steeper, grass elsewhere."""
        material = np.full(len(slope), GROUND, dtype=np.int32)
        material[slope > self.shape.rock_slope] = ROCK
        if self.shape.snow_line is not None:
            line = self.y + self.shape.snow_line * self.shape.height
            material[(mean_height > line) & (slope <= self.shape.rock_slope + 10.0)] = SNOW
        return material

    def material(self, x, z) -> np.ndarray:
        """int32 (n,): the material of the near grid's triangle under each point (GROUND,
        ROCK or SNOW), as triangles() draws it."""
        return self.surface(x, z)[2]

    def surface(self, x, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """height(x, z), slope(x, z) and material(x, z) at once."""
        corners = self._corners(x, z)
        h00, h10, h01, h11, fu, fv = corners
        height, gx, gz = self._plane(x, z, corners)
        slope = self._slope(gx, gz)
        # The triangle's corners: (00, 10, 11) below the diagonal, (00, 11, 01) above it.
        mean = (h00 + h11 + np.where(fu >= fv, h10, h01)) / 3.0
        return height, slope, self._cover(slope, mean)

    def tree_cover(self, x, z) -> np.ndarray:
        """float64 (n,) in [0, 1]: how densely trees may grow at each point: none on rock or
        snow or above the tree line, thinning smoothly over TREE_LINE_FADE of the height
        below it."""
        return (self.material(x, z) == GROUND) * self.below_tree_line(self.height(x, z))

    def below_tree_line(self, height) -> np.ndarray:
        """float64 in [0, 1] per height: 1 well below the tree line, 0 above it, smooth over
        TREE_LINE_FADE of the height between (1 everywhere without a tree line)."""
        height = np.asarray(height, dtype=np.float64)
        if self.shape.tree_line is None or self.shape.height == 0.0:
            return np.ones_like(height)
        elevation = (height - self.y) / self.shape.height
        w = np.clip((self.shape.tree_line - elevation) / TREE_LINE_FADE, 0.0, 1.0)
        return w * w * (3.0 - 2.0 * w)

    def far_triangles(self) -> tuple[np.ndarray, np.ndarray]:
        """The far field's triangles (float64 (T, 3, 3), as far_field() gives them) and their
        int32 materials by the near grid's rules (rock where steep, snow high up) at every
        ring's detail: where trees may stand beyond the bounds, even where a coarse ring draws
        grass. Made once."""
        return self._far_triangles

    @cached_property
    def _far_triangles(self) -> tuple[np.ndarray, np.ndarray]:
        far, _ = self.far_field()
        return far, self._triangle_cover(far)

    def far_surface(self, x, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The far field under points (x, z) beyond the bounds, exactly as drawn: float64
        heights and slopes (degrees), and the int32 material by the near grid's rules (see
        far_triangles); NaN, NaN and -1 where it has no triangle (inside the bounds)."""
        x, z = np.asarray(x, np.float64), np.asarray(z, np.float64)
        far, material = self._far_triangles
        if not len(x):
            return np.zeros(0), np.zeros(0), np.zeros(0, np.int32)
        lo, hi = np.array([x.min(), z.min()]), np.array([x.max(), z.max()])
        if self._locator is None or not self._locator.covers(lo, hi):
            # One grid for the queries to come, about these points.
            margin = LOCATE_MARGIN * max(float((hi - lo).max()), self.span)
            self._locator = Locator(far[:, :, [0, 2]], lo - margin, hi + margin)
        tri, u, v = self._locator.find(x, z)
        found = tri >= 0
        a = far[np.maximum(tri, 0)]
        height = a[:, 0, 1] + u * (a[:, 1, 1] - a[:, 0, 1]) + v * (a[:, 2, 1] - a[:, 0, 1])
        normal = np.cross(a[:, 1] - a[:, 0], a[:, 2] - a[:, 0])
        slope = np.degrees(np.arctan2(np.hypot(normal[:, 0], normal[:, 2]), np.abs(normal[:, 1])))
        return (np.where(found, height, np.nan), np.where(found, slope, np.nan),
                np.where(found, material[np.maximum(tri, 0)], -1).astype(np.int32))

    def __repr__(self) -> str:
        return f"Terrain({self.preset!r}, bounds={self.bounds}, seed={self.seed}, shape={self.shape})"
