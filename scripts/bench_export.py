#!/usr/bin/env python3
"""A landscape's export: bench_scale.py's 100,000-tree forest written as USD and as glTF, side
by side in one run.

    python scripts/bench_export.py [--repeat 3] [--formats usdc,usdz,glb] [--command]

The forest (bench_scale's 100k flags but the sky: 100,000 trees, 64 prototypes,
northern:0.6,birch:0.3,oak:0.1 on the 2,000 x 2,000 mountains at resolution 1024) grows once;
then each format is exported in turn, round after round, and the median seconds of
Forest.export and the bytes on disk (the file and its textures) are printed. Issue 28's
figure: .usdc in 15 s or less and 100 MB or less. With --command, one `forestcl export -o
forest.usdc` of the same flags in a child process too: growth included, its wall clock.
The usd extra must be installed.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_scale import COMMANDS
from forestcl.app.cli import parse
from forestcl.app.recipe import Recipe

_SKY = COMMANDS["100k"].index("--sky")
FLAGS = COMMANDS["100k"][:_SKY] + COMMANDS["100k"][_SKY + 2:]    # the forest's: export has no sky
TARGET = (15.0, 100e6)     # s, bytes of .usdc


def written(folder: Path) -> int:
    return sum(p.stat().st_size for p in folder.iterdir())


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--repeat", type=int, default=3, help="rounds of each format (medians reported)")
    p.add_argument("--formats", default="usdc,usdz,glb",
                   help="formats, in each round's order (usda too: text, several times larger)")
    p.add_argument("--command", action="store_true", help="also time the whole forestcl export")
    args = p.parse_args(argv)
    formats = args.formats.split(",")

    start = time.perf_counter()
    forest = Recipe.from_args(parse(["export", *FLAGS])).make_forest()
    print(f"forest: {forest!r}, grown in {time.perf_counter() - start:.1f} s", file=sys.stderr)
    seconds = {f: [] for f in formats}
    size = {}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for f in formats:
                folder = Path(tmp) / f
                folder.mkdir(exist_ok=True)
                t = time.perf_counter()
                forest.export(folder / f"forest.{f}")
                seconds[f].append(time.perf_counter() - t)
                size[f] = written(folder)
        if args.command:
            t = time.perf_counter()
            subprocess.run([sys.executable, "-m", "forestcl", "export", *FLAGS, "-o",
                            str(Path(tmp) / "command.usdc")], check=True, capture_output=True)
            command = time.perf_counter() - t

    print(f"| format | export s (median of {args.repeat}) | on disk MB |")
    print("|---|---|---|")
    for f in formats:
        print(f"| .{f} | {statistics.median(seconds[f]):.2f} | {size[f] / 1e6:.1f} |")
    if args.command:
        print(f"\nforestcl export -o forest.usdc (growth included): {command:.1f} s")
    if "usdc" in formats:
        s, b = statistics.median(seconds["usdc"]), size["usdc"]
        ok = s <= TARGET[0] and b <= TARGET[1]
        print(f"\n.usdc: {s:.2f} s, {b / 1e6:.1f} MB: {'within' if ok else 'OVER'} issue 28's "
              f"{TARGET[0]:.0f} s and {TARGET[1] / 1e6:.0f} MB")


if __name__ == "__main__":
    main()
