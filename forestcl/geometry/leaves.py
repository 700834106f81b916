"""Leaf outlines: where a leaf card's leaves are, on the host, as the image the kernels sample.

A card's outline is defined here once, in float32 numpy: each leaf's shape in its own frame
(`_leaf_shape`) and the layout of a card's leaves (`card_layout`): one leaf filling the card,
a spray of up to SPRAY_LEAVES along a stalk, or more as a twig's leaf mosaic (up to
MAX_LEAVES_PER_CARD), as a game engine's twig cards hold them.
`outline_image` rasterizes it into OUTLINE_SIZE x OUTLINE_SIZE texels of (coverage, vein);
the kernels (kernels/leaf.cl) cut each card where the interpolated coverage is over half and
shade its veins from it, so a card costs the same whatever it holds, and the exported alpha
textures (`outline_texture`) are that same image.

Imports params, hashing (the mosaic's small variations) and files (the drawn images are
cached on disk); nothing from model/, trace/ or app/.
"""

from __future__ import annotations

import functools
import hashlib
import io
import os
from pathlib import Path

import numpy as np

from ..files import write_atomic
from ..hashing import hash_uniform, mix64
from ..params import LEAF_SHAPES, MAX_LEAVES_PER_CARD, check_choice, check_int

F = np.float32
PETIOLE, PETIOLE_WIDTH = F(0.14), F(0.07)
NEEDLES_PER_BUNDLE = 5


def _blade(x, w):
    """(margin, vein) of a blade of half-width w at x, as leaf.cl's blade()."""
    ax = np.abs(x)
    return w - ax, ax / np.maximum(w, F(1e-6))


def _bumps(t, k):
    f = k * t - np.floor(k * t)
    return F(4.0) * f * (F(1.0) - f)


def _better(a, b):
    take = b[0] > a[0]
    return np.where(take, b[0], a[0]), np.where(take, b[1], a[1])


def _outside(shape):
    return np.full(shape, F(-1.0)), np.full(shape, F(1.0))


def _lobe(qx, qy, cx, cy, dx, dy, reach, width):
    rx, ry = qx - cx, qy - cy
    t = (rx * dx + ry * dy) / reach
    with np.errstate(invalid="ignore"):
        w = width * F(2.6) * np.sqrt(np.maximum(t, F(0.0))) * (F(1.0) - t) * (F(1.0) - F(0.08) * _bumps(t, F(9.0)))
    m, v = _blade((dx * ry - dy * rx) / reach, w)
    inside = (t > 0) & (t < 1)
    return np.where(inside, m, F(-1.0)), np.where(inside, v, F(1.0))


def _leaf_shape(shape: int, x, y):
    """(margin, vein) of one leaf in its frame, as leaf.cl's leaf_shape()."""
    p = _outside(x.shape)
    if shape == LEAF_SHAPES.index("palmate"):
        qx, qy, cx, cy = F(0.5) * x, y, F(0.0), F(0.42)
        lobes = [((F(0.0), F(1.0)), F(0.58), F(0.3)),
                 ((F(0.7071068), F(0.7071068)), F(0.52), F(0.3)),
                 ((-F(0.7071068), F(0.7071068)), F(0.52), F(0.3)),
                 ((F(0.9659258), F(-0.258819)), F(0.42), F(0.28)),
                 ((-F(0.9659258), F(-0.258819)), F(0.42), F(0.28)),
                 ((F(0.6427876), F(-0.7660444)), F(0.3), F(0.24)),
                 ((-F(0.6427876), F(-0.7660444)), F(0.3), F(0.24))]
        for (dx, dy), reach, width in lobes:
            p = _better(p, _lobe(qx, qy, cx, cy, dx, dy, reach, width))
        rx, ry = qx - cx, qy - cy
        palm = F(0.13) - np.sqrt(rx * rx + ry * ry)
        p = (np.where(palm > p[0], palm, p[0]), np.where(palm > p[0], F(1.0), p[1]))
        stalk = _blade(x, PETIOLE_WIDTH * F(0.5))
        below = y < cy
        q = _better(p, stalk)
        p = (np.where(below, q[0], p[0]), np.where(below, q[1], p[1]))
    elif shape == LEAF_SHAPES.index("needles"):
        qx, qy = F(0.5) * x, y - F(0.02)
        for i in range(NEEDLES_PER_BUNDLE):
            tx = F(0.46) * (F(2.0) * F(i) / F(NEEDLES_PER_BUNDLE - 1) - F(1.0))
            ty = F(0.97)
            length = np.sqrt(tx * tx + ty * ty)
            t = (qx * tx + qy * ty) / (length * length)
            m, v = _blade((tx * qy - ty * qx) / length, F(0.045) * (F(1.0) - F(0.8) * t))
            inside = (t > 0) & (t < 1)
            p = _better(p, (np.where(inside, m, F(-1.0)), np.where(inside, v, F(1.0))))
    else:
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (y - PETIOLE) / (F(1.0) - PETIOLE)
            tc = np.clip(t, F(0.0), F(1.0))
            if shape == LEAF_SHAPES.index("lobed"):
                w = F(2.6) * t * np.sqrt(F(1.0) - tc) * (F(0.45) + F(0.55) * _bumps(t, F(4.5)))
            elif shape == LEAF_SHAPES.index("serrate"):
                saw = (F(13.0) * t - np.floor(F(13.0) * t)) * (F(0.7) + F(0.3) * _bumps(t, F(6.5)))
                w = np.minimum(F(2.6) * t + F(0.18), F(1.47) * (F(1.0) - t)) * (F(1.0) - F(0.13) * saw)
            elif shape == LEAF_SHAPES.index("frond"):
                w = F(2.6) * np.sqrt(tc) * (F(1.0) - t) * (F(0.12) + F(0.88) * _bumps(t, F(16.0)))
            else:
                w = F(2.6) * np.sqrt(tc) * (F(1.0) - t)
        blade = _blade(x, w)
        stalk = _blade(x, PETIOLE_WIDTH)
        below = y < PETIOLE
        p = (np.where(below, stalk[0], blade[0]), np.where(below, stalk[1], blade[1]))
    off = (y < 0) | (y > 1)
    return np.where(off, F(-1.0), p[0]), np.where(off, F(1.0), p[1])


# Texels a side of an outline image: 512 across a card of a metre or so, about 2 mm, finer
# than a close-up's pixel; a byte each of coverage and vein, 512 KB an outline.
OUTLINE_SIZE = 512
# A spray on its card (one leaf alone fills it): a terminal leaf on the upper SPRAY_TERMINAL of
# the card and the others alternately left and right along the stalk, LATERAL_LENGTH long,
# leaning 55 degrees from it; each leaf SPRAY_LEAF_WIDTH times as wide as it is long; the
# stalk, a twig, STALK_WIDTH wide each side of its axis.
SPRAY_TERMINAL, LATERAL_LENGTH = F(0.55), F(0.5)
LATERAL_SIN, LATERAL_COS = F(0.8191520), F(0.5735764)        # 55 degrees
SPRAY_LEAF_WIDTH = F(0.6)
STALK_WIDTH = F(0.012)
SPRAY_LEAVES = 8
# A leaf mosaic, a twig card of more leaves than a spray holds: leaves MOSAIC_SPREAD /
# sqrt(leaves) of the card long, MOSAIC_STEP of that apart, over an oval of half-axes
# MOSAIC_OVAL about MOSAIC_MIDDLE; the twig up the card's axis to MOSAIC_TWIG.
MOSAIC_SPREAD, MOSAIC_STEP = 1.15, 0.62
MOSAIC_MIDDLE, MOSAIC_OVAL = (0.5, 0.56), (0.46, 0.42)
MOSAIC_TWIG = 0.9
MOSAIC_SALT = 0x6C656166      # "leaf"


class Frame:
    """A leaf's or a stalk's place on a card: card coordinates q map to the frame's
    x = (q - origin) . across / half_width and y = (q - origin) . along / length."""

    def __init__(self, origin, along, across, length, half_width):
        self.origin = np.asarray(origin, F)
        self.along, self.across = np.asarray(along, F), np.asarray(across, F)
        self.length, self.half_width = F(length), F(half_width)

    def coordinates(self, u, v):
        du, dv = u - self.origin[0], v - self.origin[1]
        return ((du * self.across[0] + dv * self.across[1]) / self.half_width,
                (du * self.along[0] + dv * self.along[1]) / self.length)

    def bounds(self, reach=F(1.25)):
        """(u0, v0, u1, v1): a box holding the frame's |x| <= reach, 0 <= y <= 1."""
        corners = [self.origin + x * self.half_width * self.across + y * self.length * self.along
                   for x in (-reach, reach) for y in (F(0.0), F(1.0))]
        lo, hi = np.min(corners, axis=0), np.max(corners, axis=0)
        return lo[0], lo[1], hi[0], hi[1]


@functools.lru_cache(maxsize=None)
def card_layout(leaves: int) -> tuple[list[Frame], list[Frame]]:
    """(leaf frames, stalk frames) of a card of `leaves` leaves: one filling it, a spray of up
    to SPRAY_LEAVES, or a twig's leaf mosaic of more."""
    leaves = check_int("leaves_per_card", leaves, 1, MAX_LEAVES_PER_CARD)
    if leaves > SPRAY_LEAVES:
        return _mosaic(leaves)
    if leaves == 1:
        return [Frame((0.5, 0.0), (0.0, 1.0), (1.0, 0.0), 1.0, 0.5)], []
    up, right = (F(0.0), F(1.0)), (F(1.0), F(0.0))
    foot = F(1.0) - SPRAY_TERMINAL
    frames = [Frame((0.5, foot), up, right, SPRAY_TERMINAL, F(0.5) * SPRAY_LEAF_WIDTH * SPRAY_TERMINAL)]
    for k in range(leaves - 1):
        side = F(1.0) if k & 1 else F(-1.0)
        at = F(0.05) + F(0.45) * (F(k) + F(0.5)) / F(leaves - 1)
        frames.append(Frame((0.5, at), (side * LATERAL_SIN, LATERAL_COS),
                            (LATERAL_COS, -side * LATERAL_SIN), LATERAL_LENGTH,
                            F(0.5) * SPRAY_LEAF_WIDTH * LATERAL_LENGTH))
    return frames, [Frame((0.5, 0.0), up, right, SPRAY_TERMINAL, STALK_WIDTH)]


def _mosaic(leaves: int) -> tuple[list[Frame], list[Frame]]:
    """A twig of `leaves` leaves spread as a leaf mosaic: their centres on a hexagonal lattice,
    the `leaves` points nearest the middle of an oval over the card, each leaf pointing away
    from where its petiole leaves the twig, below it on the card's axis; sizes and angles
    vary a little, by a hash of the count and the leaf's place."""
    size = MOSAIC_SPREAD / np.sqrt(leaves)
    step = MOSAIC_STEP * size
    rows, cols = np.meshgrid(np.arange(-40, 41), np.arange(-40, 41), indexing="ij")
    x = 0.5 + (cols + 0.5 * (rows & 1)) * step
    y = MOSAIC_MIDDLE[1] + rows * step * np.sqrt(0.75)
    oval = ((x - MOSAIC_MIDDLE[0]) / MOSAIC_OVAL[0]) ** 2 + ((y - MOSAIC_MIDDLE[1]) / MOSAIC_OVAL[1]) ** 2
    nearest = np.argsort(oval.ravel(), kind="stable")[:leaves]
    jitter = hash_uniform(mix64(np.uint64(leaves) * np.uint64(MOSAIC_SALT) + nearest.astype(np.uint64)), 4)
    frames = []
    stalks = [Frame((0.5, 0.0), (0.0, 1.0), (1.0, 0.0), MOSAIC_TWIG, STALK_WIDTH)]
    for (cx, cy), (jx, jy, turn, grow) in zip(np.column_stack([x.ravel(), y.ravel()])[nearest], jitter):
        centre = np.array([cx + 0.3 * (jx - 0.5) * step, cy + 0.3 * (jy - 0.5) * step])
        hang = np.array([0.5, np.clip(centre[1] - 0.9 * abs(centre[0] - 0.5), 0.03, MOSAIC_TWIG)])
        out = centre - hang
        angle = np.arctan2(out[0], out[1]) if np.hypot(*out) > 1e-3 else 0.0
        angle += 0.5 * (turn - 0.5)
        along = np.array([np.sin(angle), np.cos(angle)])
        length = size * (0.85 + 0.25 * grow)
        base = centre - 0.5 * length * along
        frames.append(Frame(base, along, (along[1], -along[0]), length,
                            0.5 * SPRAY_LEAF_WIDTH * length))
        petiole = base - hang
        reach = np.hypot(*petiole)
        if reach > 1e-3:
            stalks.append(Frame(hang, petiole / reach, (petiole[1] / reach, -petiole[0] / reach),
                                reach, 0.4 * STALK_WIDTH))
    return frames, stalks


def _stalk(x, y):
    """(margin, vein) of a stalk in its frame: a strip |x| < 1 along 0 < y < 1."""
    m, v = _blade(x, F(1.0))
    inside = (y > 0) & (y < 1)
    return np.where(inside, m, F(-1.0)), np.where(inside, v, F(1.0))


def _parts(shape: str, leaves: int) -> list:
    """(frame, outline) of every stalk and leaf of a card, stalks first: outline(x, y) gives
    (margin, vein) in the frame's coordinates."""
    check_choice("outline", shape, LEAF_SHAPES)
    frames, stalks = card_layout(leaves)
    leaf = functools.partial(_leaf_shape, LEAF_SHAPES.index(shape))
    return [(f, _stalk) for f in stalks] + [(f, leaf) for f in frames]


def leaf_point(shape: str, leaves: int, u, v) -> tuple[np.ndarray, np.ndarray]:
    """float32 (margin, vein) at card coordinates (u, v) of a card of `leaves` leaves of
    `shape`: margin > 0 on a leaf or a stalk (how far in, in that leaf's half-widths), vein
    from 0 on a main vein to 1 at the edge."""
    u, v = np.asarray(u, F), np.asarray(v, F)
    p = _outside(u.shape)
    for f, outline in _parts(shape, leaves):
        p = _better(p, outline(*f.coordinates(u, v)))
    return p


def cache_folder() -> Path:
    """Where drawn outline images are kept between runs, beside the kernels' build markers."""
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "forestcl" / "outlines"


@functools.lru_cache(maxsize=32)
def outline_image(shape: str, leaves: int) -> np.ndarray:
    """draw_outline's image, drawn once a machine: kept in cache_folder() under a hash of
    this module's source and the arguments (a changed outline is drawn anew)."""
    key = hashlib.sha256(Path(__file__).read_bytes() + repr((shape, leaves)).encode())
    path = cache_folder() / f"{key.hexdigest()[:24]}.npy"
    try:
        image = np.load(path)
        if image.shape == (OUTLINE_SIZE, OUTLINE_SIZE, 2) and image.dtype == np.uint8:
            return image
    except (OSError, ValueError):
        pass
    image = draw_outline(shape, leaves)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        np.save(buffer, image)
        write_atomic({path: buffer.getvalue()})
    except OSError:
        pass        # no writable cache folder: drawn again next time
    return image


def draw_outline(shape: str, leaves: int) -> np.ndarray:
    """uint8 (OUTLINE_SIZE, OUTLINE_SIZE, 2), row j at v = (j + 1/2) / OUTLINE_SIZE: each
    texel's coverage, 0 to 255, and vein, 0 on a main vein to 255 at a leaf's edge, of the
    leaf reaching furthest over its centre. The coverage ramps across each outline's edge
    over one texel (its margin turned into texels), so the kernels' interpolated cut at half
    coverage follows the outline between texels. Each leaf is evaluated over its own box only,
    so many small leaves cost what one large leaf does."""
    parts = _parts(shape, leaves)
    centres = (np.arange(OUTLINE_SIZE, dtype=F) + F(0.5)) / F(OUTLINE_SIZE)
    reach = np.full((OUTLINE_SIZE, OUTLINE_SIZE), F(-1.0))       # margin in texels
    vein = np.ones((OUTLINE_SIZE, OUTLINE_SIZE), F)
    for f, outline in parts:
        u0, v0, u1, v1 = f.bounds()
        i0, i1 = np.searchsorted(centres, [u0, u1])
        j0, j1 = np.searchsorted(centres, [v0, v1])
        if i1 <= i0 or j1 <= j0:
            continue
        u, v = np.meshgrid(centres[i0:i1], centres[j0:j1])
        m, w = outline(*f.coordinates(u, v))
        m = m * (f.half_width * F(OUTLINE_SIZE))
        window = (slice(j0, j1), slice(i0, i1))
        take = m > reach[window]
        reach[window] = np.where(take, m, reach[window])
        vein[window] = np.where(take, w, vein[window])
    out = np.empty((OUTLINE_SIZE, OUTLINE_SIZE, 2), np.uint8)
    out[..., 0] = np.round(255 * np.clip(reach + 0.5, 0.0, 1.0))
    out[..., 1] = np.round(255 * np.where(reach > -0.5, np.clip(vein, 0.0, 1.0), 1.0))
    return out


def outline_texture(shape: str, leaves: int) -> np.ndarray:
    """uint8 (OUTLINE_SIZE, OUTLINE_SIZE, 4): the outline image as RGBA for a material's base
    colour (which multiplies the material's colour), row 0 at the top (the card's tip, v = 1)
    as glTF and OBJ read an image: grey paler along the veins, alpha the coverage (an
    importer's 0.5 cutoff on it, filtered, cuts where the kernels do)."""
    image = outline_image(shape, leaves)[::-1]
    vein = image[..., 1] / 255.0
    shade = 0.8 + 0.2 * (1.0 - np.clip(vein / 0.14, 0.0, 1.0))
    out = np.empty((OUTLINE_SIZE, OUTLINE_SIZE, 4), np.uint8)
    out[..., :3] = np.round(255 * shade)[..., None]
    out[..., 3] = image[..., 0]
    return out
