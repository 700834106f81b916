"""Poisson-disk placement of trees on a rectangle.

The paper drops trees one at a time at random integer points and removes every
point within the exclusion radius R = sqrt(K*S/(N*pi)) of each, which costs
O(N x points). Here darts are thrown in vectorised rounds against a background
grid whose cells (R/sqrt(2) wide) hold at most one tree, so each dart checks a
fixed 5x5 block of cells: O(N) per round, a few rounds in all. Within a round a
dart is dropped if any earlier dart of the same round is too close (even one that
is itself dropped), which keeps the guarantee without sequential work.

Imports numpy only; nothing from geometry/, trace/ or app/.
"""

from __future__ import annotations

import math

import numpy as np

# The paper's packing coefficient K in S_one = K*S/N. At K = 0.5 the trees take an
# eighth of the area as disks of diameter R, far below random packing's jamming
# limit (about K = 2.2), so N trees always fit at the paper's radius.
PACKING = 0.5
_MAX_FRUITLESS_ROUNDS = 8
_MAX_CELLS = 50_000_000


def exclusion_radius(n: int, bounds) -> float:
    """The paper's R = sqrt(K * S / (N * pi)) for n trees on the rectangle."""
    (x0, z0), (x1, z1) = bounds
    return math.sqrt(PACKING * (x1 - x0) * (z1 - z0) / (n * math.pi))


def _clear_of(darts: np.ndarray, others: np.ndarray, near: np.ndarray, valid: np.ndarray,
              r2: float) -> np.ndarray:
    """Whether each of the darts (k, 2) lies at least sqrt(r2) from every one of the `others`
    numbered in its row of `near` (k, cells) where `valid`. Only those pairs are measured: most
    cells round a dart are empty."""
    dart, cell = np.nonzero(valid)
    d2 = ((others[near[dart, cell]] - darts[dart]) ** 2).sum(-1)
    ok = np.ones(len(darts), dtype=bool)
    ok[dart[d2 < r2]] = False
    return ok


def poisson_disk(n: int, bounds, min_distance: float, rng: np.random.Generator,
                 accept=None, existing=None, fewer: bool = False) -> np.ndarray:
    """n points (float64 (n, 2): x, z) in bounds, each pair at least min_distance apart.

    `accept(x, z)`, if given, returns a bool mask of candidate sites allowed at all
    (slope, density). `existing` (float64 (K, 2) in bounds), points already there, keeps
    the new ones min_distance from them (with min_distance > 0); they are not returned.
    Points come in the order they were accepted (random sequential addition). Raises
    ValueError if n points cannot be fitted, or with `fewer` returns those that could.
    """
    (x0, z0), (x1, z1) = bounds

    def darts(count: int) -> np.ndarray:
        cand = np.column_stack((rng.uniform(x0, x1, count), rng.uniform(z0, z1, count)))
        return cand if accept is None else cand[accept(cand[:, 0], cand[:, 1])]

    def too_few(found: int) -> ValueError:
        where = (" on the sites that max_slope, density and the terrain's rock, snow and tree "
                 "line allow" if accept is not None else "")
        if n == 1:
            return ValueError(f"no site in bounds (({x0:g}, {z0:g}), ({x1:g}, {z1:g})){where}: "
                              f"allow steeper slopes or a denser density")
        return ValueError(
            f"n_trees={n} trees cannot be placed at least {min_distance:g} apart in bounds "
            f"(({x0:g}, {z0:g}), ({x1:g}, {z1:g})){where}: only {found} fitted; "
            f"use fewer trees, larger bounds or a smaller min_distance")

    if n == 1 or min_distance <= 0.0:
        found, fruitless = [], 0
        while sum(map(len, found)) < n and fruitless < _MAX_FRUITLESS_ROUNDS:
            cand = darts(4 * n)
            found.append(cand)
            fruitless = 0 if len(cand) else fruitless + 1
        points = np.concatenate(found)[:n]
        if len(points) < n and not fewer:
            raise too_few(len(points))
        return points

    cell = min_distance / math.sqrt(2.0)
    nx = max(1, math.ceil((x1 - x0) / cell))
    nz = max(1, math.ceil((z1 - z0) / cell))
    if nx * nz > _MAX_CELLS:
        raise ValueError(f"min_distance={min_distance:g} is too small for bounds "
                         f"(({x0:g}, {z0:g}), ({x1:g}, {z1:g})): it needs {nx * nz} grid cells, "
                         f"at most {_MAX_CELLS} are allowed")
    grid = np.full((nz + 4, nx + 4), -1, dtype=np.int64)  # 2 cells of padding on every side
    points = np.empty((0, 2)) if existing is None else np.asarray(existing, np.float64).reshape(-1, 2)
    kept, total = len(points), n + len(points)
    grid[np.minimum(((points[:, 1] - z0) / cell).astype(np.int64), nz - 1) + 2,
         np.minimum(((points[:, 0] - x0) / cell).astype(np.int64), nx - 1) + 2] = np.arange(kept)
    offsets = np.array([(dz, dx) for dz in range(-2, 3) for dx in range(-2, 3)])
    r2 = min_distance * min_distance
    fruitless = 0
    while len(points) < total and fruitless < _MAX_FRUITLESS_ROUNDS:
        cand = darts(max(64, 4 * (total - len(points))))
        batch = len(cand)
        if not batch:
            fruitless += 1
            continue
        ci = np.minimum(((cand[:, 0] - x0) / cell).astype(np.int64), nx - 1) + 2
        cj = np.minimum(((cand[:, 1] - z0) / cell).astype(np.int64), nz - 1) + 2
        # Cells by their flat index: numpy gathers through one index several times faster.
        at = cj * grid.shape[1] + ci
        around = at[:, None] + (offsets[:, 0] * grid.shape[1] + offsets[:, 1])

        # Against trees already planted.
        near = np.take(grid, around)
        ok = _clear_of(cand, points, near, near >= 0, r2)

        # Against earlier darts of this round: the earliest dart per cell, then neighbours.
        order = np.arange(batch)
        first = np.full(grid.shape, batch, dtype=np.int64)
        np.minimum.at(first.reshape(-1), at, order)
        ok &= np.take(first, at) == order
        near = np.take(first, around)
        ok &= _clear_of(cand, cand, near, near < order[:, None], r2)

        accepted = np.flatnonzero(ok)[: total - len(points)]
        fruitless = 0 if accepted.size else fruitless + 1
        grid[cj[accepted], ci[accepted]] = len(points) + np.arange(accepted.size)
        points = np.concatenate((points, cand[accepted]))
    if len(points) < total and not fewer:
        raise too_few(len(points) - kept)
    return points[kept:]
