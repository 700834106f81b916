"""Measure lone trees of every preset on their traced surface, against the real trees' ranges.

    python scripts/measure_trees.py [--seeds 3] [--presets ordinary,oak] [--compare CHECKOUT]

For each preset, lone trees of seeds 0..N-1, each measured by forestcl.trace.measure (rays
against the surface the kernel traces); the table gives the medians: height / DBH, the
diameter at the ground over the DBH, the sky seen upward through the crown (gap fraction),
the leaf area index from leaf hits along vertical rays, and the triangles per tree (all and
leaves). --compare measures another checkout's trees too (its forestcl, this checkout's
measuring code, in a child process) and prints its rows first.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import statistics
import sys
from pathlib import Path

from in_checkout import json_from

HERE = Path(__file__).resolve().parent

COLUMNS = ("height", "dbh", "slenderness", "flare", "gap", "lai", "triangles", "leaf_triangles")


def measuring_module():
    """forestcl.trace.measure, from this checkout where the forestcl imported has none."""
    try:
        from forestcl.trace import measure
        return measure
    except ImportError:
        import forestcl.trace
        spec = importlib.util.spec_from_file_location(
            "forestcl.trace.measure", HERE.parent / "forestcl" / "trace" / "measure.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module
        spec.loader.exec_module(module)
        return module


def measure_presets(presets: list[str], seeds: int) -> dict[str, dict[str, float]]:
    """{preset: {column: median over the seeds}}."""
    from forestcl import Renderer
    measure = measuring_module()
    renderer = Renderer()
    table = {}
    for name in presets:
        rows = [measure.measure(renderer, measure.lone_tree(name, seed)) for seed in range(seeds)]
        table[name] = {c: statistics.median(getattr(r, c) for r in rows) for c in COLUMNS}
    return table


def print_table(label: str, table: dict) -> None:
    measure = measuring_module()
    print(f"\n{label}")
    print(f"{'preset':10} {'height':>7} {'DBH':>6} {'h/DBH':>6} {'ground/DBH':>10} {'sky up':>7} "
          f"{'LAI':>5} {'triangles':>10} {'leaf tris':>10}   real: h/DBH, sky up")
    for name, m in table.items():
        kind = measure.KIND.get(name, "broadleaf")
        lo, hi = measure.SLENDERNESS[kind]
        print(f"{name:10} {m['height']:7.1f} {m['dbh']:6.2f} {m['slenderness']:6.1f} "
              f"{m['flare']:10.2f} {m['gap']:7.0%} {m['lai']:5.1f} {m['triangles']:10,.0f} "
              f"{m['leaf_triangles']:10,.0f}   {lo:g}-{hi:g}, <= {measure.MAX_GAP[kind]:.0%}")


def main() -> None:
    from forestcl.params import PRESETS
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--presets", default=",".join(PRESETS))
    ap.add_argument("--compare", help="another checkout of forestcl to measure first")
    ap.add_argument("--json", action="store_true", help="print the table as JSON only")
    args = ap.parse_args()
    presets = args.presets.split(",")
    if args.compare:
        print_table(f"{args.compare} (medians of {args.seeds} seeds)",
                    json_from(args.compare, __file__, ["--seeds", str(args.seeds), "--presets", args.presets]))
    table = measure_presets(presets, args.seeds)
    if args.json:
        print(json.dumps(table))
        return
    print_table(f"this checkout (medians of {args.seeds} seeds)", table)


if __name__ == "__main__":
    main()
