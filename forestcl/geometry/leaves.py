"""Leaf outlines on the host: kernels/leaf.cl's, operation for operation in float32, for the
alpha textures that exported leaf cards carry (tests/test_leaves.py checks the two agree bit
for bit over a grid of every shape).

Imports params; nothing from model/, trace/ or app/.
"""

from __future__ import annotations

import numpy as np

from ..params import LEAF_SHAPES, MAX_LEAVES_PER_CARD, check_choice, check_int

F = np.float32
PETIOLE, PETIOLE_WIDTH = F(0.14), F(0.07)
NEEDLES_PER_BUNDLE = 5
SPRAY_LEAF_WIDTH = F(0.6)
TEXTURE_SIZE = 256      # texels a side of an exported outline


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


def leaf_point(shape: str, leaves: int, u, v) -> tuple[np.ndarray, np.ndarray]:
    """float32 (margin, vein) at card coordinates (u, v), as leaf.cl's leaf_point(): margin > 0
    on a leaf, vein from 0 on a main vein to 1 at the edge."""
    check_choice("outline", shape, LEAF_SHAPES)
    leaves = check_int("leaves_per_card", leaves, 1, MAX_LEAVES_PER_CARD)
    number = LEAF_SHAPES.index(shape)
    u, v = np.asarray(u, F), np.asarray(v, F)
    if leaves == 1:
        return _leaf_shape(number, F(2.0) * u - F(1.0), v)
    x = u - F(0.5)
    stalk = _blade(x, F(0.012))
    on_stalk = (v > 0) & (v < F(0.55))
    p = (np.where(on_stalk, stalk[0], F(-1.0)), np.where(on_stalk, stalk[1], F(1.0)))
    p = _better(p, _leaf_shape(number, x / (F(0.5) * SPRAY_LEAF_WIDTH * F(0.55)),
                               (v - F(0.45)) * (F(1.0) / F(0.55))))
    s, c, length = F(0.8191520), F(0.5735764), F(0.5)
    for k in range(leaves - 1):
        side = F(1.0) if k & 1 else F(-1.0)
        at = F(0.05) + F(0.45) * (F(k) + F(0.5)) / F(leaves - 1)
        qx, qy = x, v - at
        along = (side * s * qx + c * qy) / length
        across = (c * qx - side * s * qy) / (F(0.5) * SPRAY_LEAF_WIDTH * length)
        p = _better(p, _leaf_shape(number, across, along))
    return p


def texel_uvs(size: int = TEXTURE_SIZE) -> tuple[np.ndarray, np.ndarray]:
    """float32 (size, size) u and v at the texels' centres of an outline's image: row 0 at the
    top, the leaf's tip (v = 1), as glTF and OBJ read an image."""
    centres = (np.arange(size, dtype=F) + F(0.5)) / F(size)
    return np.meshgrid(centres, F(1.0) - centres)


def outline_texture(shape: str, leaves: int, size: int = TEXTURE_SIZE) -> np.ndarray:
    """uint8 (size, size, 4): the leaf outline as an RGBA image for a material's base colour
    (which multiplies the material's colour): opaque on the leaves, with a paler midrib and
    veins, clear elsewhere."""
    margin, vein = leaf_point(shape, leaves, *texel_uvs(size))
    shade = 0.8 + 0.2 * (1.0 - np.clip(vein / 0.14, 0.0, 1.0))
    out = np.empty((size, size, 4), np.uint8)
    out[..., :3] = np.round(255 * shade)[..., None]
    out[..., 3] = np.where(margin > 0, 255, 0)
    return out
