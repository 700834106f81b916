"""Posing a forest in the wind against meshing it still: `Forest.to_mesh(wind=..., time=t)` on a
forest whose still mesh and rig are kept, against `Forest.to_mesh()`.

    python scripts/bench_wind.py [--case unique] [--rounds 5] [--trees 100] [--speed 10]
    python scripts/bench_wind.py --case instanced [--trees 1000] [--prototypes 64] [--moments 2]

`unique`: `Forest.generate(TREES)`, the default preset on the default bounds. `instanced`:
`Forest.generate(TREES, prototypes=PROTOTYPES)` on 300 x 300 (the trees as dense as 1,000 on
it), whose posing is `--moments` posed moments of each prototype and a lean per instance. The forest is made
once and its still mesh and rig once, untimed; then, alternately, `--rounds` times each, the
still mesh is made afresh and the forest posed at a new moment (a frame at 24 fps further each
round), so that the shared cores' noise falls on both alike. Prints each side's median wall
time and process CPU time (every thread), their ratio, and the issue's target: posing 100
unique trees in 0.2 s or less; 1,000 instanced trees at most 1.5 times a still frame.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import forestcl

TARGET_POSE = 0.2       # seconds, for 100 unique trees
TARGET_INSTANCED = 1.5  # posed over still, for 1,000 instanced trees


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--case", choices=("unique", "instanced"), default="unique")
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--trees", type=int, help="trees (100 unique, 1,000 instanced)")
    p.add_argument("--prototypes", type=int, default=64, help="prototypes, instanced (64)")
    p.add_argument("--speed", type=float, default=10.0, help="wind speed, m/s (10)")
    p.add_argument("--moments", type=int, default=2, help="posed moments of each prototype (2)")
    args = p.parse_args(argv)
    instanced = args.case == "instanced"
    trees = args.trees or (1000 if instanced else 100)
    if instanced:
        half = 150.0 * math.sqrt(trees / 1000)
        forest = forestcl.Forest.generate(trees, bounds=((-half, -half), (half, half)),
                                          prototypes=args.prototypes)
    else:
        forest = forestcl.Forest.generate(trees)
    wind = forestcl.Wind(args.speed)
    t = time.perf_counter()
    still = forest.to_mesh(wind=forestcl.Wind(0.0))     # the still mesh and its rig, kept
    rigged = time.perf_counter() - t
    sides = {"mesh": lambda frame: forest.to_mesh(),
             "pose": lambda frame: forest.to_mesh(wind=wind, time=frame / 24.0, moments=args.moments)}
    walls = {name: [] for name in sides}
    cpus = {name: [] for name in sides}
    for frame in range(args.rounds):
        for name, make in sides.items():
            cpu, wall = time.process_time(), time.perf_counter()
            posed = make(frame)
            walls[name].append(time.perf_counter() - wall)
            cpus[name].append(time.process_time() - cpu)
    if instanced:
        size = (f"{args.prototypes} prototypes, {still.n_triangles:,} triangles as flattened, "
                f"{sum(len(m.triangles) for m in posed.prototypes):,} posed")
    else:
        size = f"{len(still.triangles):,} triangles"
    print(f"{trees} trees, {size}, wind {args.speed:g} m/s; the still mesh and rig first: "
          f"{rigged:.3f} s")
    print(f"{args.rounds} rounds, alternating; medians")
    for name in sides:
        print(f"  {name}: wall {statistics.median(walls[name]):.3f} s, "
              f"cpu {statistics.median(cpus[name]):.3f} s")
    pose, mesh = statistics.median(walls["pose"]), statistics.median(walls["mesh"])
    print(f"pose / mesh: {pose / mesh:.2f}")
    if instanced and trees == 1000:
        print(f"target: pose <= {TARGET_INSTANCED} x mesh: "
              f"{'met' if pose <= TARGET_INSTANCED * mesh else 'not met'}")
    elif not instanced and trees == 100:
        print(f"target: pose <= {TARGET_POSE} s: {'met' if pose <= TARGET_POSE else 'not met'}")


if __name__ == "__main__":
    main()
