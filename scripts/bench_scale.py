#!/usr/bin/env python3
"""Landscape scale: forests of instanced trees through the command line, and the cost of the
second level against one flat BVH, side by side in one run.

    python scripts/bench_scale.py [--repeat 3] [--out bench-out] [--no-baseline] [--cases 100k,...]

Commands (each in a child process, wall clock and peak RSS from the OS, stage times from -b):
  100k    100,000 trees, 64 prototypes, northern:0.6,birch:0.3,oak:0.1 on a 2,000 x 2,000
          mountains terrain at resolution 1024, 1280x720, daylight sky and sun (and, as the
          command line has it on mountains, the forest round it)
  100k-land  the same with --surround forest --ground-cover 1 (issue 25: 30 s, 2.5 GB)
  1m      1,000,000 trees, the same 64 prototypes and mix on 6,000 x 6,000 mountains at
          resolution 2048 (issue 27: at most 120 s and 6 GB, 60 s and 4 GB its goal)
  1k      1,000 trees from 32 prototypes on the 600 x 600 mountains, daylight
  1k-unique  the same 1,000 trees each unique (the baseline: every tree its own BLAS), once
          (issue 27: at most 10 s and 2 GB, 8 s and 1.5 GB its goal)
Second level: the reference forest (100 trees, seed 1, "ordinary", 300 steps; camera
(0, 25, 110) -> (0, 8, 0), fov 50, 1280x720, one point light at (60, 120, 80)) rendered by
Renderer(accel="flat") and Renderer(accel="bvh"), interleaved, median of --repeat renders each.
Writes scale.csv and scale.md to --out.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMMANDS = {
    "100k": ["-n", "100000", "--prototypes", "64", "--preset", "northern:0.6,birch:0.3,oak:0.1",
             "--bounds=-1000,-1000,1000,1000", "--terrain", "mountains", "--terrain-resolution",
             "1024", "--sky", "daylight"],
    # Issue 25's landscape: the same with the forest round it and ground cover both on.
    "100k-land": ["-n", "100000", "--prototypes", "64", "--preset", "northern:0.6,birch:0.3,oak:0.1",
                  "--bounds=-1000,-1000,1000,1000", "--terrain", "mountains", "--terrain-resolution",
                  "1024", "--sky", "daylight", "--surround", "forest", "--ground-cover", "1"],
    # Issue 27's million: 6 x 6 km at about 3 units a cell, as the 100k case's 2 km at 1,024.
    "1m": ["-n", "1000000", "--prototypes", "64", "--preset", "northern:0.6,birch:0.3,oak:0.1",
           "--bounds=-3000,-3000,3000,3000", "--terrain", "mountains", "--terrain-resolution",
           "2048", "--sky", "daylight"],
    "1k": ["-n", "1000", "--prototypes", "32", "--bounds=-300,-300,300,300", "--terrain",
           "mountains", "--sky", "daylight"],
    "1k-unique": ["-n", "1000", "--prototypes", "unique", "--bounds=-300,-300,300,300",
                  "--terrain", "mountains", "--sky", "daylight"],
}
TARGETS = {"100k": (20.0, 2.0), "100k-land": (30.0, 2.5), "1m": (120.0, 6.0), "1k": (8.0, None),
           "1k-unique": (10.0, 2.0)}   # s, GB
STAGES = ("growth", "mesh", "blas build", "tlas build", "kernel build", "render", "save")


def run_child(argv: list[str], env: dict | None = None, cwd: Path | None = None) -> tuple[float, float, float, str]:
    """A child process: its wall seconds, CPU seconds (user and system, all its threads), peak
    RSS in GB and its stderr; SystemExit with the log if it fails."""
    with tempfile.TemporaryFile("w+") as err:
        start = time.perf_counter()
        child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=err, env=env, cwd=cwd)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - start
        err.seek(0)
        log = err.read()
    if os.waitstatus_to_exitcode(status):
        raise SystemExit(f"{' '.join(argv)} failed:\n{log}")
    return wall, usage.ru_utime + usage.ru_stime, usage.ru_maxrss * 1024 / 1e9, log


def stage_times(log: str, stages=STAGES) -> dict:
    """The seconds of each of `stages` and the Mrays/s that `-b` printed (NaN where absent)."""
    row = {}
    for stage in stages:
        m = re.search(rf"^\s*{stage}:\s+([\d.]+) ms", log, re.M)
        row[f"{stage} s"] = float(m.group(1)) / 1000 if m else float("nan")
    m = re.search(r"rays per second:\s+([\d.]+) M", log)
    row["Mrays/s"] = float(m.group(1)) if m else float("nan")
    return row


def run_command(name: str, folder: Path) -> dict:
    """One `forestcl render` in a child process: wall seconds, peak RSS, stage times."""
    argv = [sys.executable, "-m", "forestcl", "render", *COMMANDS[name], "-b",
            "-o", str(folder / f"{name}.png")]
    wall, _, peak, log = run_child(argv)
    return {"case": name, "wall s": wall, "peak GB": peak, **stage_times(log)}


def median_row(rows: list[dict]) -> dict:
    out = {"case": rows[0]["case"], "runs": len(rows)}
    for key in rows[0]:
        if key != "case":
            out[key] = statistics.median(r[key] for r in rows)
    out["peak GB"] = max(r["peak GB"] for r in rows)
    return out


def second_level(repeat: int) -> dict:
    """flat against bvh on the reference forest, interleaved; medians and their ratio."""
    import numpy as np

    from forestcl import Camera, Forest, Light, Renderer, Scene
    mesh = Forest.generate(100, seed=1, preset="ordinary", iterations=300).to_mesh()
    scene = Scene(mesh, camera=Camera((0, 25, 110), (0, 8, 0), fov_deg=50),
                  lights=[Light((60, 120, 80))], width=1280, height=720)
    renderers = {accel: Renderer(accel=accel) for accel in ("flat", "bvh")}
    first = {accel: r.render(scene, stats=True) for accel, r in renderers.items()}
    times = {accel: [] for accel in renderers}
    for _ in range(repeat):
        for accel, r in renderers.items():
            t = time.perf_counter()
            r.render(scene)
            times[accel].append(time.perf_counter() - t)
    med = {accel: statistics.median(v) for accel, v in times.items()}
    rays = first["bvh"][1]["rays"]
    return {"triangles": len(mesh.triangles), "rays": rays,
            "flat build s": first["flat"][1]["acceleration build"],
            "bvh blas s": first["bvh"][1]["blas build"], "bvh tlas s": first["bvh"][1]["tlas build"],
            "flat render s": med["flat"], "bvh render s": med["bvh"],
            "flat Mrays/s": rays / med["flat"] / 1e6, "bvh Mrays/s": rays / med["bvh"] / 1e6,
            "ratio": med["bvh"] / med["flat"],
            "same bytes": bool(np.array_equal(first["flat"][0], first["bvh"][0]))}


def fmt(v) -> str:
    return f"{v:.2f}" if isinstance(v, float) else str(v)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3, help="runs of each case (medians reported)")
    p.add_argument("--out", default="bench-out", help="folder for scale.csv and scale.md")
    p.add_argument("--no-baseline", action="store_true", help="skip the unique 1,000 trees")
    p.add_argument("--cases", default=",".join(COMMANDS),
                   help=f"which commands, of {', '.join(COMMANDS)} (all)")
    p.add_argument("--no-second-level", action="store_true", help="skip flat against bvh")
    args = p.parse_args(argv)
    cases = args.cases.split(",")
    unknown = sorted(set(cases) - set(COMMANDS))
    if unknown:
        p.error(f"--cases: unknown {', '.join(unknown)}; choose from {', '.join(COMMANDS)}")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    rows = []
    with tempfile.TemporaryDirectory() as folder:
        for name in cases:
            if name == "1k-unique" and args.no_baseline:
                continue
            repeat = 1 if name == "1k-unique" else args.repeat    # the baseline takes minutes
            runs = [run_command(name, Path(folder)) for _ in range(repeat)]
            rows.append(median_row(runs))
            print(f"{name}: {fmt(rows[-1]['wall s'])} s, {fmt(rows[-1]['peak GB'])} GB", file=sys.stderr)
    level = None if args.no_second_level else second_level(args.repeat * 3)

    keys = ["case", "runs", "wall s", "peak GB", *(f"{s} s" for s in STAGES), "Mrays/s"]
    lines = ["| " + " | ".join(keys) + " | target |", "|" + "---|" * (len(keys) + 1)]
    for row in rows:
        seconds, gigabytes = TARGETS[row["case"]]
        wanted = (seconds and f"<= {seconds:g} s", gigabytes and f"<= {gigabytes:g} GB")
        target = " and ".join(t for t in wanted if t)
        met = target and ("met" if (not seconds or row["wall s"] <= seconds)
                          and (not gigabytes or row["peak GB"] <= gigabytes) else "MISSED")
        lines.append("| " + " | ".join(fmt(row[k]) for k in keys) + f" | {target} {met or ''} |")
    if level is not None:
        lines += ["", f"Second level, reference forest ({level['triangles']:,} triangles, {level['rays']:,} "
                  f"rays, a BLAS per tree): flat render {level['flat render s']:.3f} s "
                  f"({level['flat Mrays/s']:.2f} Mrays/s), bvh {level['bvh render s']:.3f} s "
                  f"({level['bvh Mrays/s']:.2f} Mrays/s): bvh / flat = {level['ratio']:.2f} (target <= 1.25), "
                  f"same bytes: {level['same bytes']}; builds: flat {level['flat build s']:.2f} s, bvh "
                  f"BLAS {level['bvh blas s']:.2f} s + TLAS {level['bvh tlas s']:.2f} s"]
    text = "\n".join(lines)
    print(text)
    (out / "scale.md").write_text(text + "\n")
    with open(out / "scale.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows({k: row[k] for k in keys} for row in rows)


if __name__ == "__main__":
    main()
