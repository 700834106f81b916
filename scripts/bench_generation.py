"""Benchmark the generation half: growth, meshing and export, against the issue's figures.

    python scripts/bench_generation.py [--repeat 5] [--compare CHECKOUT] [--rounds 3] [--preset NAME]

Prints the median of several runs for each stage and the target it is held to. The 1,000
unique trees (600 x 600 m of mountains, seed 0, 17.8 M triangles) are meshed in a child
process of their own, as the command line would: its first to_mesh() pays for the process's
first touch of the mesh's memory, and the later ones are timed apart from it. --compare
meshes them with another checkout's forestcl too, the two children alternating for --rounds;
--preset gives every tree one preset instead of the mountains' mix. Each first call's CPU
time (the process's, all threads) is printed beside its wall time: on shared cores it varies
far less.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from forestcl import Forest

# (stage, target seconds on the reference 2-core machine)
TARGETS = {"grow 100 trees x 300 steps": 1.0, "grow 1000 trees x 300 steps": 6.0,
           "mesh 100 grown trees": 1.0, "mesh 1000 unique, first call": 2.0,
           "mesh 1000 unique, later calls": 2.0}
UNIQUE_BOUNDS = ((-300.0, -300.0), (300.0, 300.0))


def median_time(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def mesh_unique(repeat: int, preset: str | None) -> dict:
    """The 1,000 unique trees' to_mesh(): seconds of the first call (wall and CPU) and of
    `repeat` more."""
    from forestcl import Terrain
    forest = Forest.generate(1000, terrain=Terrain("mountains", UNIQUE_BOUNDS), seed=0, preset=preset)
    times, cpu = [], []
    for _ in range(repeat + 1):
        t, c = time.perf_counter(), time.process_time()
        mesh = forest.to_mesh()
        times.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
        triangles = len(mesh.triangles)
        del mesh
    return {"first": times[0], "first cpu": cpu[0], "later": times[1:], "triangles": triangles}


def mesh_unique_child(checkout, repeat: int, preset: str | None) -> dict:
    """mesh_unique in a fresh process, with `checkout`'s forestcl."""
    env = dict(os.environ, PYTHONPATH=str(Path(checkout).resolve()))
    out = subprocess.run([sys.executable, __file__, "--mesh-child", str(repeat),
                          *(["--preset", preset] if preset else [])], env=env,
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5, help="runs per stage (median reported)")
    ap.add_argument("--compare", metavar="CHECKOUT", help="also mesh the 1,000 trees with this checkout")
    ap.add_argument("--rounds", type=int, default=3, help="alternations of the meshing children")
    ap.add_argument("--preset", help="one preset for the 1,000 trees (default: the mountains' mix)")
    ap.add_argument("--mesh-child", type=int, metavar="REPEAT", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.mesh_child is not None:
        print(json.dumps(mesh_unique(args.mesh_child, args.preset)))
        return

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

    checkouts = {"this checkout": Path(__file__).resolve().parent.parent,
                 **({args.compare: args.compare} if args.compare else {})}
    meshed = {name: [] for name in checkouts}
    for r in range(args.rounds):
        for name in (list(checkouts) if r % 2 == 0 else list(checkouts)[::-1]):
            meshed[name].append(mesh_unique_child(checkouts[name], max(1, args.repeat // 2), args.preset))
    # The first call is what `forestcl render` pays; later ones show the meshing alone.
    ours = meshed["this checkout"]
    rows += [("mesh 1000 unique, first call", statistics.median(run["first"] for run in ours)),
             ("mesh 1000 unique, later calls", statistics.median(t for run in ours for t in run["later"]))]

    print(f"100 trees: {len(grown.branches)} branches, {len(mesh.triangles)} triangles")
    print(f"{'stage':32} {'median s':>9} {'target s':>9} {'ok':>4}")
    for name, seconds in rows:
        target = TARGETS.get(name)
        verdict = "" if target is None else ("yes" if seconds <= target else "NO")
        print(f"{name:32} {seconds:9.3f} {'' if target is None else f'{target:9.1f}':>9} {verdict:>4}")
    print(f"\n1,000 unique trees, {meshed['this checkout'][0]['triangles']:,} triangles, "
          f"{args.rounds} fresh processes alternating:")
    print(f"{'forestcl':32} {'first s':>9} {'CPU s':>9} {'later s':>9}   (first; later calls, per process)")
    for name, runs in meshed.items():
        later = statistics.median(t for run in runs for t in run["later"])
        first = statistics.median(run["first"] for run in runs)
        cpu = statistics.median(run["first cpu"] for run in runs)
        each = "; ".join(f"{run['first']:.2f}: " + ", ".join(f"{t:.2f}" for t in run["later"])
                         for run in runs)
        print(f"{name[-32:]:32} {first:9.3f} {cpu:9.3f} {later:9.3f}   {each}")


if __name__ == "__main__":
    main()
