#!/usr/bin/env python3
"""A turntable in this process against the same turntable on a local Dask cluster, in one run.

  in-process: one process, PoCL's thread pool capped at 2, a Renderer on 2 compute units
  cluster:    a LocalCluster of 2 spawned workers, one Dask thread and one PoCL thread each

Both render the same frames into a fresh folder (PNG files, written as they arrive). A run is
timed from the job's start to its last frame on disk, and includes making the Renderer (the
kernels come from PoCL's cache) and growing the forest (once in-process, once per worker);
the cluster is started before the clock and that start-up is reported apart (an existing farm
takes a new job). Runs alternate between the two, --repeats times; medians are quoted.

Per-frame overhead: (processes x wall time - the seconds the processes spent in
FrameRenderer.render) / frames, the time per frame that goes to anything but growing and
tracing: scheduling, moving pixels, encoding and writing PNG files, waiting for the last task.

  python scripts/bench_cluster.py            # 48 frames, 20 trees, 320x180 (about a minute)
  python scripts/bench_cluster.py --quick    # seconds
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CORES = 2


def job(args):
    from forestcl.app import animate
    from forestcl.app.jobs import Job
    from forestcl.app.recipe import Recipe
    recipe = Recipe.from_dict({"trees": args.trees, "width": args.width, "height": args.height})
    return Job(recipe, tuple(animate.turntable_shots(args.frames)), compute_units=args.compute_units)


class Timed:
    """An executor that adds up the render seconds its results report."""

    def __init__(self, inner):
        self.inner, self.busy = inner, 0.0

    def results(self, tasks):
        for result in self.inner.results(tasks):
            self.busy += sum(part["seconds"] for part in result)
            yield result


def timed_run(j, executor, chunk: int) -> dict:
    from forestcl.app.jobs import render_frames
    timed = Timed(executor)
    with tempfile.TemporaryDirectory() as folder:
        start = time.perf_counter()
        render_frames(j, Path(folder) / "frames", timed, chunk=chunk, announce=lambda p: None)
        return {"wall": time.perf_counter() - start, "busy": timed.busy}


def in_process(args) -> dict:
    """One in-process run, in a child process whose PoCL threads are capped before OpenCL starts."""
    flags = ["--child", "--frames", str(args.frames), "--trees", str(args.trees),
             "--width", str(args.width), "--height", str(args.height)]
    env = {**os.environ, "POCL_MAX_PTHREAD_COUNT": str(CORES)}
    out = subprocess.run([sys.executable, __file__, *flags], capture_output=True, text=True,
                         env=env, check=True)
    return json.loads(out.stdout)


def on_cluster(args) -> dict:
    from forestcl.app import cluster
    start = time.perf_counter()
    with cluster.connect(workers=CORES) as farm:
        farm.client.wait_for_workers(CORES)
        startup = time.perf_counter() - start
        run = timed_run(job(args), farm, args.chunk)
    return {**run, "startup": startup}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--frames", type=int, default=48)
    p.add_argument("--trees", type=int, default=20)
    p.add_argument("--width", type=int, default=320)
    p.add_argument("--height", type=int, default=180)
    p.add_argument("--chunk", type=int, default=1, help="frames per cluster task (1)")
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--quick", action="store_true", help="8 frames of 5 trees at 64x36, once")
    p.add_argument("--out", default="bench-out", help="folder for bench_cluster.csv (bench-out)")
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args()
    args.compute_units = None
    if args.quick:
        args.frames, args.trees, args.width, args.height, args.repeats = 8, 5, 64, 36, 1
    if args.child:
        from forestcl.app.jobs import InProcess
        args.compute_units = CORES
        print(json.dumps(timed_run(job(args), InProcess(), 1)))
        return

    rows = []
    for r in range(args.repeats):
        rows.append({"path": "in-process", "repeat": r, "processes": 1, **in_process(args)})
        rows.append({"path": "cluster", "repeat": r, "processes": CORES, **on_cluster(args)})
    for row in rows:
        row["frames/s"] = args.frames / row["wall"]
        row["overhead/frame ms"] = 1000 * (row["processes"] * row["wall"] - row["busy"]) / args.frames

    def median(path, key):
        return statistics.median(row[key] for row in rows if row["path"] == path)

    print(f"{args.frames} frames of a {args.trees}-tree turntable at {args.width}x{args.height}, "
          f"median of {args.repeats} runs each")
    print("| path | wall s | frames/s | overhead per frame, ms |")
    print("|---|---|---|---|")
    for path, label in (("in-process", "in-process, 2 compute units"),
                        ("cluster", f"cluster, {CORES} workers x 1 PoCL thread, chunk {args.chunk}")):
        print(f"| {label} | {median(path, 'wall'):.2f} | {median(path, 'frames/s'):.2f} | "
              f"{median(path, 'overhead/frame ms'):.1f} |")
    ratio = median("cluster", "frames/s") / median("in-process", "frames/s")
    # Each pair ran back to back, so its ratio is the least disturbed by a host's drifting load.
    pairs = [c["frames/s"] / i["frames/s"] for i, c in zip(rows[::2], rows[1::2])]
    print(f"cluster / in-process frames per second: {ratio:.2f} (target >= 0.9); of each pair of "
          f"runs: median {statistics.median(pairs):.2f}, {min(pairs):.2f} to {max(pairs):.2f}; "
          f"cluster start-up {median('cluster', 'startup'):.2f} s, not in the wall time")
    out = Path(args.out)
    out.mkdir(exist_ok=True)
    with open(out / "bench_cluster.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["path", "repeat", "processes", "wall", "busy",
                                               "startup", "frames/s", "overhead/frame ms"])
        writer.writeheader()
        writer.writerows(rows)
    print(out / "bench_cluster.csv")


if __name__ == "__main__":
    main()
