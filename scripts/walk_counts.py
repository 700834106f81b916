#!/usr/bin/env python3
"""What the traversal does per ray in scripts/benchmark.py's scenes: nodes tested, leaves
entered, their triangle blocks and instances entered, counted by the kernels themselves
(Accel.walk_counts), so the figures do not move with the machine's load as timings do.

    python scripts/walk_counts.py [--scenes reference,closeup,landscape,ground] [--trees 100]
                                  [--size 1280x720]
    FORESTCL_KERNEL_DIR=TRIAL/kernels python scripts/walk_counts.py     # a kernel trial's walk

For each scene, its camera rays and its shadow rays (benchmark.py's: from every camera hit that
faces the light), each through two structures: the scene as the renderer traces it (the
default accel; an instanced landscape is a TLAS over its prototypes' BLASes) and its triangles
as one soup in one BVH (what Embree and Mitsuba are given). Means per ray.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(1, str(Path(__file__).resolve().parent))
from benchmark import bench_scene, camera_rays, scene_options, scene_settings, scene_triangles, \
    shadow_rays  # noqa: E402

COUNTS = ("nodes", "leaves", "blocks", "instances")


def scene_counts(kind: str, settings: list[int]) -> list[dict]:
    from forestcl import Renderer
    scene = bench_scene(kind, settings)
    soup = scene_triangles(scene)
    origins, directions = camera_rays(scene)
    renderer = Renderer()
    t, prim = renderer.prepare(soup).intersect(origins, directions)
    so, sd, st = shadow_rays(soup, origins, directions, t, prim, scene.lights[0])
    rows = []
    for structure, geometry in (("scene", scene.mesh), ("soup", soup)):
        accel = renderer.prepare(geometry)
        primary = accel.walk_counts(origins, directions)
        shadow = accel.walk_counts(so, sd, st, any_hit=True)
        for rays, counts in (("camera", primary), ("shadow", shadow)):
            rows.append({"scene": kind, "rays": rays, "structure": structure, "n": len(counts["t"]),
                         "hit": float(counts["hit"].mean()),
                         **{k: float(counts[k].mean()) for k in COUNTS}})
    return rows


def table(rows: list[dict]) -> str:
    lines = ["| scene | rays | structure | count | hit | nodes | leaves | blocks | instances |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['rays']} | {r['structure']} | {r['n']:,} | "
                     f"{r['hit']:.3f} | " + " | ".join(f"{r[k]:.2f}" for k in COUNTS) + " |")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    scene_options(p)
    args = p.parse_args(argv)
    rows = []
    for kind in args.scenes.split(","):
        rows += scene_counts(kind, scene_settings(args))
    print(table(rows))


if __name__ == "__main__":
    main()
