"""Benchmark the generation half: growth, meshing and export, against the issue's figures.

    python scripts/bench_generation.py [--repeat 5]

Prints the median of several runs for each stage and the target it is held to.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from forestcl import Forest

# (stage, target seconds on the reference 2-core machine)
TARGETS = {"grow 100 trees x 300 steps": 1.0, "grow 1000 trees x 300 steps": 6.0,
           "mesh 100 grown trees": 1.0}


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per stage (median reported)")
    args = ap.parse_args()

    def grow(n):
        return lambda: Forest.generate(n, seed=1, iterations=0).grow(iterations=300)

    grown = Forest.generate(100, seed=1, iterations=300)
    mesh = grown.to_mesh()
    rows = [
        ("grow 100 trees x 300 steps", median_time(grow(100), args.repeat)),
        ("grow 1000 trees x 300 steps", median_time(grow(1000), max(1, args.repeat // 2))),
        ("mesh 100 grown trees", median_time(grown.to_mesh, args.repeat)),
    ]
    with tempfile.TemporaryDirectory() as tmp:
        for ext in ("glb", "obj", "ply"):
            path = Path(tmp) / f"forest.{ext}"
            rows.append((f"export 100 trees .{ext}",
                         median_time(lambda path=path: grown.export(path), max(1, args.repeat // 2))))

    print(f"100 trees: {len(grown.branches)} branches, {len(mesh.triangles)} triangles")
    print(f"{'stage':32} {'median s':>9} {'target s':>9} {'ok':>4}")
    for name, seconds in rows:
        target = TARGETS.get(name)
        verdict = "" if target is None else ("yes" if seconds <= target else "NO")
        print(f"{name:32} {seconds:9.3f} {'' if target is None else f'{target:9.1f}':>9} {verdict:>4}")


if __name__ == "__main__":
    main()
