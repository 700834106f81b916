#!/usr/bin/env python3
"""Where a `forestcl render`'s memory goes: its resident memory before, at its highest during
and after each stage, in this process, for any landscape command of bench_scale.py.

    python scripts/memory_stages.py [--case 1k-unique] [--width 1280 --height 720]

Runs the command's own code (cli.main) in this process with a thread that reads the process's
resident memory (/proc/self/statm, Linux) every 5 ms, and wraps the calls that make up the
stages: the growth, the meshing (the trees' parts, their assembly), the scene, the BLAS build,
two_level (the BLASes in one array and the TLAS), the rest of the accel (the uploads), the
render. A stage's peak is the highest reading while it ran; a nested stage's lines are
indented under the one that called it. The figures are the OS's pages, taken a little more
often than a page at a time, so they may miss a peak of a few milliseconds. Prints the table
and the process's peak RSS (getrusage).
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path

from bench_scale import COMMANDS

from forestcl.app import cli
from forestcl.app import recipe as recipes
from forestcl.geometry import mesh as meshing
from forestcl.model import forest as forests
from forestcl.trace import accel as accels
from forestcl.trace import render as renders

# (module or class, function, label), outermost first.
STAGES = ((forests.Forest, "grow", "growth"), (forests.Forest, "to_mesh", "mesh"),
          (forests.Forest, "_tree_parts", "the trees' parts"), (meshing, "assemble", "assemble"),
          (recipes.Recipe, "make_scene", "scene"), (renders.Accel, "__init__", "accel"),
          (accels.BlasCache, "get", "BLAS build"), (renders, "two_level", "two_level"),
          (renders.Renderer, "render", "render: the accel, then the kernels"))


def resident() -> float:
    """GB resident now."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 1e9


class Sampler:
    """The highest resident memory since the last `restart`, read every 5 ms."""

    def __init__(self):
        self.peak = resident()
        threading.Thread(target=self._watch, daemon=True).start()

    def _watch(self) -> None:
        while True:
            self.peak = max(self.peak, resident())
            time.sleep(0.005)

    def restart(self) -> float:
        self.peak = now = resident()
        return now


def wrapped(sampler: Sampler, rows: list, depth: list, owner, name: str, label: str) -> None:
    """`owner.name` records, in the row it takes in `rows` as it starts, its depth, label,
    memory before, peak and after, and seconds."""
    call = getattr(owner, name)

    def stage(*args, **kwargs):
        depth[0] += 1
        row = len(rows)
        rows.append(None)
        outer = sampler.peak
        before, start = sampler.restart(), time.perf_counter()
        try:
            return call(*args, **kwargs)
        finally:
            after = resident()
            peak = max(sampler.peak, after)
            rows[row] = (depth[0], label, before, peak, after, time.perf_counter() - start)
            depth[0] -= 1
            sampler.peak = max(outer, peak)      # the caller's peak includes this one's
    setattr(owner, name, stage)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--case", default="1k-unique", choices=sorted(COMMANDS))
    p.add_argument("--width", type=int, default=1280)
    p.add_argument("--height", type=int, default=720)
    args = p.parse_args(argv)
    sampler, rows, depth = Sampler(), [], [0]
    for owner, name, label in STAGES:
        wrapped(sampler, rows, depth, owner, name, label)
    with tempfile.TemporaryDirectory() as folder:
        cli.main(["render", *COMMANDS[args.case], "--width", str(args.width), "--height",
                  str(args.height), "-o", str(Path(folder) / "out.png")])
    lines = ["| stage | before GB | peak GB | after GB | s |", "|---|---|---|---|---|"]
    for d, label, before, peak, after, seconds in rows:
        lines.append(f"| {'. ' * (d - 1)}{label} | {before:.2f} | {peak:.2f} | {after:.2f} | "
                     f"{seconds:.2f} |")
    print("\n".join(lines))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6     # kB on Linux
    print(f"\npeak RSS of the process: {peak:.2f} GB")


if __name__ == "__main__":
    sys.exit(main())
