"""Posing a forest in the wind against meshing it still: `Forest.to_mesh(wind=..., time=t)` on a
forest whose still mesh and rig are kept, against `Forest.to_mesh()`.

    python scripts/bench_wind.py [--rounds 5] [--trees 100] [--speed 10]

The forest (`Forest.generate(TREES)`, the default preset on the default bounds) is made once
and its still mesh and rig once, untimed; then, alternately, `--rounds` times each, the still
mesh is made afresh and the forest posed at a new moment (a frame at 24 fps further each
round), so that the shared cores' noise falls on both alike. Prints each side's median wall
time and process CPU time (every thread), their ratio, and the issue's target: posing 100
unique trees in 0.2 s or less.
"""

from __future__ import annotations

import argparse
import statistics
import time

import forestcl

TARGET_POSE = 0.2     # seconds, for 100 unique trees


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--trees", type=int, default=100)
    p.add_argument("--speed", type=float, default=10.0, help="wind speed, m/s (10)")
    args = p.parse_args(argv)
    forest = forestcl.Forest.generate(args.trees)
    wind = forestcl.Wind(args.speed)
    t = time.perf_counter()
    still = forest.to_mesh(wind=forestcl.Wind(0.0))     # the still mesh and its rig, kept
    rigged = time.perf_counter() - t
    sides = {"mesh": lambda frame: forest.to_mesh(),
             "pose": lambda frame: forest.to_mesh(wind=wind, time=frame / 24.0)}
    walls = {name: [] for name in sides}
    cpus = {name: [] for name in sides}
    for frame in range(args.rounds):
        for name, make in sides.items():
            cpu, wall = time.process_time(), time.perf_counter()
            make(frame)
            walls[name].append(time.perf_counter() - wall)
            cpus[name].append(time.process_time() - cpu)
    print(f"{args.trees} trees, {len(still.triangles):,} triangles, wind {args.speed:g} m/s; "
          f"the still mesh and rig first: {rigged:.3f} s")
    print(f"{args.rounds} rounds, alternating; medians")
    for name in sides:
        print(f"  {name}: wall {statistics.median(walls[name]):.3f} s, "
              f"cpu {statistics.median(cpus[name]):.3f} s")
    pose, mesh = statistics.median(walls["pose"]), statistics.median(walls["mesh"])
    print(f"pose / mesh: {pose / mesh:.2f}")
    if args.trees == 100:
        print(f"target: pose <= {TARGET_POSE} s: {'met' if pose <= TARGET_POSE else 'not met'}")


if __name__ == "__main__":
    main()
