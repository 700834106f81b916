"""Benchmark the land round the forest: one landscape with --surround open and --surround forest.

    python scripts/bench_surround.py [--rounds 5] [--views default,ground,aerial] [FLAG ...]

Each run is `forestcl render -b` in a child process of its own, open and forest in turn, for
`--rounds` rounds (the cores may be shared: turns keep the two settings under the same load),
from each of the views: the default view, `--view ground` and an aerial camera high over a
corner of the land (VIEWS).
Prints for each setting the medians of the render stage, the acceleration build and the whole
run's wall time, CPU time (the child's user and system time, its OpenCL threads included) and
peak memory (the child's largest resident set), and forest's against open's: the issue's
targets are a render stage at most 1.5 times open's and a peak at most 1.25 times. The first
run of each setting warms the kernel caches and is not counted. Flags after the script's own
go to `forestcl render` in place of the default landscape (below).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

# The gallery's mountains: 1,000 conifers and birches on 600 units of mountains.
LANDSCAPE = ["-n", "1000", "--bounds=-300,-300,300,300", "--terrain", "mountains",
             "--preset", "spruce:0.6,birch:0.4", "--sky", "daylight", "--spp", "2",
             "--width", "960", "--height", "540"]
# The cameras: the default (for these mountains, low over the near edge across the valley),
# at head height among the trees, and from high over a corner, the land round it in view.
VIEWS = {"default": [], "ground": ["--view", "ground"],
         "aerial": ["--camera", "330,600,600", "--look-at", "0,60,0"]}
RENDER_TARGET, MEMORY_TARGET = 1.5, 1.25
SETTINGS = ("open", "forest")

# The child: the command line's render, then its own resource use as one line of JSON.
CHILD = """
import json, resource, sys
from forestcl.app.cli import main
code = main(sys.argv[1:])
use = resource.getrusage(resource.RUSAGE_SELF)
print("usage " + json.dumps({"cpu": use.ru_utime + use.ru_stime, "peak_mib": use.ru_maxrss / 1024}))
sys.exit(code)
"""


def run(flags: list[str], surround: str, out: Path) -> dict[str, float]:
    t = time.perf_counter()
    done = subprocess.run([sys.executable, "-c", CHILD, "render", *flags, "--surround", surround,
                           "-b", "-o", str(out)], capture_output=True, text=True)
    wall = time.perf_counter() - t
    if done.returncode:
        sys.exit(f"forestcl render --surround {surround} failed:\n{done.stderr}")
    text = done.stdout + done.stderr
    stage = {name: float(ms) / 1000 for name, ms in
             re.findall(r"^\s*([a-z ]+):\s+([\d.]+) ms$", text, re.M)}
    usage = json.loads(re.search(r"^usage (.*)$", text, re.M)[1])
    return {"render": stage["render"], "build": stage["acceleration build"], "wall": wall, **usage}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="rounds of open then forest (5)")
    ap.add_argument("--views", default=",".join(VIEWS), help=f"of {', '.join(VIEWS)} (all)")
    ap.add_argument("--keep", help="save the last pictures as KEEP_VIEW_SETTING.png")
    args, flags = ap.parse_known_args()
    views = args.views.split(",")
    flags = flags or LANDSCAPE
    runs = {(v, s): [] for v in views for s in SETTINGS}
    with tempfile.TemporaryDirectory() as tmp:
        def once(view, surround):
            return run(flags + VIEWS[view], surround, Path(tmp) / f"{view}_{surround}.png")
        for s in SETTINGS:                 # warm-up: kernel caches, page cache
            once(views[0], s)
        for _ in range(args.rounds):
            for key in runs:
                runs[key].append(once(*key))
        if args.keep:
            for v, s in runs:
                Path(f"{args.keep}_{v}_{s}.png").write_bytes((Path(tmp) / f"{v}_{s}.png").read_bytes())
    median = {key: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for key, rs in runs.items()}
    print(f"forestcl render {' '.join(flags)}; medians of {args.rounds} alternating rounds, "
          f"{os.cpu_count()} cores")
    print(f"{'view':8} {'surround':8} {'render s':>9} {'build s':>8} {'wall s':>7} {'CPU s':>7} "
          f"{'peak MiB':>9}")
    for (v, s), m in median.items():
        print(f"{v:8} {s:8} {m['render']:9.2f} {m['build']:8.2f} {m['wall']:7.2f} {m['cpu']:7.2f} "
              f"{m['peak_mib']:9.0f}")
    for v in views:
        forest, open_ = median[v, "forest"], median[v, "open"]
        render = forest["render"] / open_["render"]
        memory = forest["peak_mib"] / open_["peak_mib"]
        print(f"{v}: forest / open: render {render:.2f} (target <= {RENDER_TARGET}: "
              f"{'yes' if render <= RENDER_TARGET else 'NO'}), peak memory {memory:.2f} "
              f"(target <= {MEMORY_TARGET}: {'yes' if memory <= MEMORY_TARGET else 'NO'})")


if __name__ == "__main__":
    main()
