#!/usr/bin/env python3
"""Kernel folders side by side in one process: the benchmark's scenes traced by this checkout's
kernels and by others', round after round in turn, for changes too small for fresh processes.

    python scripts/bench_kernels.py --kernels NAME=DIR [--kernels ...] [--rounds 9]
                                    [--scenes reference,closeup,landscape,ground] [--trees 100]
                                    [--size 1280x720]

`benchmark.py --compare` runs each checkout in child processes of its own; on a shared host the
spread between processes (memory placement, the host's load from one minute to the next) can
pass what a kernel change is worth. Here every Renderer lives in one process, each built from
its own kernels folder (FORESTCL_KERNEL_DIR while it is made), and each round renders every
scene once with each, the order reversed every other round. For each scene (scripts/benchmark.py's,
equal work: flat shading, one light, no sky rays, 1280x720 unless --size): the whole
picture on every compute unit and the soup's camera and shadow rays on one, medians, each
folder's ratio to this checkout's, the range of the per-round ratios and in how many rounds
the folder was faster, and whether its pictures and hits are this checkout's.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(1, str(Path(__file__).resolve().parent))
from bench_sky import renderer_with  # noqa: E402
from benchmark import bench_scene, camera_rays, scene_options, scene_settings, scene_triangles, \
    shadow_rays  # noqa: E402

THIS = "this checkout"


def timed(run) -> float:
    start = time.perf_counter()
    run()
    return time.perf_counter() - start


def measure(names: dict, kind: str, settings, rounds: int) -> list[str]:
    """The table rows of one scene for the kernel folders `names` (name: folder or None)."""
    scene = bench_scene(kind, settings)
    soup = scene_triangles(scene)
    origins, directions = camera_rays(scene)
    pictures = {n: renderer_with(k) for n, k in names.items()}
    rays = {n: renderer_with(k, compute_units=1).prepare(soup) for n, k in names.items()}
    t, prim = rays[THIS].intersect(origins, directions)
    so, sd, st = shadow_rays(soup, origins, directions, t, prim, scene.lights[0])
    # The first picture and queries build and warm everything, outside the timings.
    images = {n: np.asarray(r.render(scene)) for n, r in pictures.items()}
    occluded = rays[THIS].occluded(so, sd, st)
    same = {n: np.array_equal(images[n], images[THIS])
            and np.array_equal(rays[n].intersect(origins, directions)[1], prim)
            and np.array_equal(rays[n].occluded(so, sd, st), occluded)
            for n in names}
    times = {n: {"picture": [], "rays": []} for n in names}
    order = list(names)
    for r in range(rounds):
        for n in (order if r % 2 == 0 else order[::-1]):
            times[n]["picture"].append(timed(lambda: pictures[n].render(scene)))
            times[n]["rays"].append(timed(lambda: rays[n].intersect(origins, directions))
                                    + timed(lambda: rays[n].occluded(so, sd, st)))
    n_rays = len(origins) + len(so)
    rows = []
    for n in names:
        cells = [kind, n]
        for what in ("picture", "rays"):
            mine, base = times[n][what], times[THIS][what]
            ratios = [a / b for a, b in zip(mine, base)]
            median = statistics.median(mine)
            shown = f"{median:.3f} s" if what == "picture" else f"{n_rays / median / 1e6:.2f} Mrays/s"
            if n == THIS:
                cells += [shown, "", ""]
            else:
                cells += [shown, f"{median / statistics.median(base):.3f} "
                                 f"({min(ratios):.2f}..{max(ratios):.2f})",
                          f"{sum(x < 1 for x in ratios)} of {rounds}"]
        cells.append("yes" if same[n] else "no")
        rows.append("| " + " | ".join(cells) + " |")
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kernels", action="append", default=[], metavar="NAME=DIR",
                    help="another kernels folder, named in the table")
    ap.add_argument("--rounds", type=int, default=9)
    scene_options(ap)
    args = ap.parse_args(argv)
    names = {THIS: None}
    for named in args.kernels:
        name, _, folder = named.partition("=")
        if not name or name == THIS or not (Path(folder) / "bvh.cl").is_file():
            ap.error(f"--kernels: NAME=DIR with DIR a kernels folder, got {named!r}")
        names[name] = Path(folder)
    if len(names) < 2:
        ap.error("--kernels: name at least one other kernels folder")
    print(f"{args.rounds} rounds alternating in one process, medians; each folder's time over "
          f"{THIS}'s (below 1: faster), the per-round range in brackets")
    print("| scene | kernels | picture | / this | faster in | rays, 1 unit | / this | faster in "
          "| same pictures and hits |")
    print("|---|---|---|---|---|---|---|---|---|")
    settings = scene_settings(args)
    for kind in args.scenes.split(","):
        print("\n".join(measure(names, kind, settings, args.rounds)), flush=True)


if __name__ == "__main__":
    main()
