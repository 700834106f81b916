"""Poisson-disk placement of trees on a rectangle.

The paper drops trees one at a time at random integer points and removes every
point within the exclusion radius R = sqrt(K*S/(N*pi)) of each, which costs
O(N x points). Here darts are thrown in vectorised rounds against a background
grid whose cells (R/sqrt(2) wide) hold at most one tree, so each dart checks a
fixed 5x5 block of cells: O(N) per round, a few rounds in all. A round's darts are
tested in the order of their cells, so that neighbouring darts' gathers read
neighbouring memory (a million sites in a few seconds). Within a round a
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
# The background grid's cells at most: this many, or CELLS_PER_POINT for each point to place
# and already there (the paper's radius needs 4 pi, about 12.6, a point). Its two int32 grids
# take 8 bytes a cell.
_MAX_CELLS = 50_000_000
CELLS_PER_POINT = 16
# A round's darts are tested this many at a time.
GATHER_SLICE = 1 << 16
NO_DART = np.iinfo(np.int32).max


def exclusion_radius(n: int, bounds) -> float:
    """The paper's R = sqrt(K * S / (N * pi)) for n trees on the rectangle."""
    (x0, z0), (x1, z1) = bounds
    return math.sqrt(PACKING * (x1 - x0) * (z1 - z0) / (n * math.pi))


def _clear_of(darts: np.ndarray, dart: np.ndarray, others: np.ndarray, near: np.ndarray,
              valid: np.ndarray, r2: float) -> np.ndarray:
    """Whether each dart numbered in `dart` (k,) lies at least sqrt(r2) from every one of the
    `others` numbered in its row of `near` (k, cells) where `valid`. Only those pairs are
    measured: most cells round a dart are empty."""
    row, col = np.nonzero(valid)
    d = others[near[row, col]] - darts[dart[row]]
    d2 = d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]
    ok = np.ones(len(dart), dtype=bool)
    ok[row[d2 < r2]] = False
    return ok


def _clear(darts: np.ndarray, dart: np.ndarray, at: np.ndarray, offsets: np.ndarray,
           points: np.ndarray, grid: np.ndarray, first: np.ndarray, r2: float) -> np.ndarray:
    """Whether each of the darts numbered in `dart` (k,), in the flat cells `at`, stands clear
    of the points already planted (`grid`: a point's number by flat cell, -1 for none) and of
    the earlier darts of its round that lead their cells (`first`: the earliest dart by cell,
    NO_DART for none) in the 5 x 5 cells round it. In slices of GATHER_SLICE darts, so that
    the (k, 25) gathers stay small."""
    ok = np.empty(len(dart), dtype=bool)
    for lo in range(0, len(dart), GATHER_SLICE):
        d, around = dart[lo:lo + GATHER_SLICE], at[lo:lo + GATHER_SLICE, None] + offsets
        clear = np.ones(len(d), dtype=bool)
        if len(points):         # a first round on empty ground has none to meet
            near = np.take(grid, around)
            clear &= _clear_of(darts, d, points, near, near >= 0, r2)
        near = np.take(first, around)
        clear &= _clear_of(darts, d, darts, near, near < d[:, None], r2)
        ok[lo:lo + GATHER_SLICE] = clear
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

    given = np.empty((0, 2)) if existing is None else np.asarray(existing, np.float64).reshape(-1, 2)
    kept, total = len(given), n + len(given)
    # The points there and those placed, the first `placed` of them (filled round by round
    # instead of made anew each round: the trees round a forest take hundreds of rounds).
    points, placed = np.empty((total, 2)), kept
    points[:kept] = given
    cell = min_distance / math.sqrt(2.0)
    nx = max(1, math.ceil((x1 - x0) / cell))
    nz = max(1, math.ceil((z1 - z0) / cell))
    most = max(_MAX_CELLS, CELLS_PER_POINT * total)
    if nx * nz > most:
        raise ValueError(f"min_distance={min_distance:g} is too small for bounds "
                         f"(({x0:g}, {z0:g}), ({x1:g}, {z1:g})): it needs {nx * nz} grid cells, "
                         f"at most {most} are allowed")
    # Point numbers by cell, and this round's earliest dart by cell (NO_DART where none): int32
    # halves the memory the gathers read, and a round's darts and the points stay below 2**31
    # (forest.MAX_TREES).
    grid = np.full((nz + 4, nx + 4), -1, dtype=np.int32)  # 2 cells of padding on every side
    first = np.full(grid.shape, NO_DART, dtype=np.int32)
    grid_cells, first_cells = grid.reshape(-1), first.reshape(-1)
    grid[np.minimum(((given[:, 1] - z0) / cell).astype(np.int64), nz - 1) + 2,
         np.minimum(((given[:, 0] - x0) / cell).astype(np.int64), nx - 1) + 2] = np.arange(kept)
    offsets = np.array([(dz, dx) for dz in range(-2, 3) for dx in range(-2, 3)])
    offsets = offsets[:, 0] * grid.shape[1] + offsets[:, 1]      # by flat index
    r2 = min_distance * min_distance
    fruitless = 0
    while placed < total and fruitless < _MAX_FRUITLESS_ROUNDS:
        cand = darts(max(64, 4 * (total - placed)))
        batch = len(cand)
        if not batch:
            fruitless += 1
            continue
        ci = np.minimum(((cand[:, 0] - x0) / cell).astype(np.int64), nx - 1) + 2
        cj = np.minimum(((cand[:, 1] - z0) / cell).astype(np.int64), nz - 1) + 2
        # Cells by their flat index: numpy gathers through one index several times faster.
        at = cj * grid.shape[1] + ci
        # The darts in cell order (the earliest first within a cell), so that the gathers
        # round neighbouring darts read neighbouring memory; each test is the dart's own, so
        # the order they are made in changes nothing.
        if grid.size * batch < 2**63:
            # One sort of unique keys (cell, dart) is several times faster than a stable
            # argsort of the cells.
            key = np.sort(at * batch + np.arange(batch))
            cell_of, by_cell = np.divmod(key, batch)
        else:
            by_cell = np.argsort(at, kind="stable")
            cell_of = at[by_cell]
        leads = np.ones(batch, dtype=bool)
        np.not_equal(cell_of[1:], cell_of[:-1], out=leads[1:])
        # Only the earliest dart of its cell may stay: a later one is closer than the cell's
        # diagonal to it.
        lead, lead_cell = by_cell[leads], cell_of[leads]
        first_cells[lead_cell] = lead
        ok = np.zeros(batch, dtype=bool)
        ok[lead] = _clear(cand, lead, lead_cell, offsets, points[:placed], grid_cells, first_cells, r2)
        first_cells[lead_cell] = NO_DART

        accepted = np.flatnonzero(ok)[: total - placed]
        fruitless = 0 if accepted.size else fruitless + 1
        grid[cj[accepted], ci[accepted]] = placed + np.arange(accepted.size)
        points[placed:placed + accepted.size] = cand[accepted]
        placed += accepted.size
    if placed < total and not fewer:
        raise too_few(placed - kept)
    return points[kept:placed].copy()
