"""Benchmark the land round the forest: one landscape with --surround open and --surround forest.

    python scripts/bench_surround.py [--rounds 5] [--views default,ground,aerial] [FLAG ...]

Each run is the command line's recipe in a child process of its own, open and forest in turn, for
`--rounds` rounds (the cores may be shared: turns keep the two settings under the same load),
from each of the views: the default view, `--view ground` and an aerial camera high over a
corner of the land (VIEWS).
Prints for each setting the medians of the render's wall and CPU time (the child's user and
system time over the picture, its OpenCL threads included: on shared cores the fairer of the
two), the acceleration build (timed by a first tiny picture of the same view), the forest's
making and the child's peak memory (its largest resident set), and forest's against open's: the issue's
targets are a render at most 1.5 times open's and a peak at most 1.25 times. The first run of
each setting warms the kernel caches and is not counted. Flags after the script's own go to
`forestcl render` in place of the default landscape (below).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys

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

# The child: the command line's recipe, its forest and scene, the acceleration structure
# built by a first tiny picture of the same view, then the picture timed alone (wall and
# CPU), and the child's peak memory, as one line of JSON.
CHILD = """
import json, resource, sys, time
from forestcl import Renderer
from forestcl.app.cli import parse
from forestcl.app.recipe import Recipe
recipe = Recipe.from_args(parse(["render", *sys.argv[1:]]))
renderer = Renderer()
t, c = time.perf_counter(), time.process_time()
mesh = recipe.make_forest().to_mesh()
made = time.perf_counter() - t
renderer.render(recipe.replace(width=16, height=max(1, round(16 * recipe.height / recipe.width))).make_scene(mesh))
build = time.perf_counter() - t - made
scene = recipe.make_scene(mesh)
t, c = time.perf_counter(), time.process_time()
renderer.render(scene)
render, cpu = time.perf_counter() - t, time.process_time() - c
print("usage " + json.dumps({"render": render, "render_cpu": cpu, "build": build, "forest": made,
                             "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


def run(flags: list[str], surround: str) -> dict[str, float]:
    done = subprocess.run([sys.executable, "-c", CHILD, *flags, "--surround", surround],
                          capture_output=True, text=True)
    if done.returncode:
        sys.exit(f"forestcl render --surround {surround} failed:\n{done.stderr}")
    return json.loads(re.search(r"^usage (.*)$", done.stdout, re.M)[1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=5, help="rounds of open then forest (5)")
    ap.add_argument("--views", default=",".join(VIEWS), help=f"of {', '.join(VIEWS)} (all)")
    args, flags = ap.parse_known_args()
    views = args.views.split(",")
    flags = flags or LANDSCAPE
    runs = {(v, s): [] for v in views for s in SETTINGS}
    for s in SETTINGS:                 # warm-up: kernel caches, page cache
        run(flags + VIEWS[views[0]], s)
    for _ in range(args.rounds):
        for (v, s), times in runs.items():
            times.append(run(flags + VIEWS[v], s))
    median = {key: {k: statistics.median(r[k] for r in rs) for k in rs[0]} for key, rs in runs.items()}
    print(f"forestcl render {' '.join(flags)}; medians of {args.rounds} alternating rounds, "
          f"{os.cpu_count()} cores")
    print(f"{'view':8} {'surround':8} {'render s':>9} {'render CPU s':>13} {'build s':>8} "
          f"{'forest s':>9} {'peak MiB':>9}")
    for (v, s), m in median.items():
        print(f"{v:8} {s:8} {m['render']:9.2f} {m['render_cpu']:13.2f} {m['build']:8.2f} "
              f"{m['forest']:9.2f} {m['peak_mib']:9.0f}")
    for v in views:
        forest, open_ = median[v, "forest"], median[v, "open"]
        render = forest["render"] / open_["render"]
        cpu = forest["render_cpu"] / open_["render_cpu"]
        memory = forest["peak_mib"] / open_["peak_mib"]
        print(f"{v}: forest / open: render {render:.2f}, its CPU time {cpu:.2f} (target <= "
              f"{RENDER_TARGET}: {'yes' if max(render, cpu) <= RENDER_TARGET else 'NO'}), peak "
              f"memory {memory:.2f} (target <= {MEMORY_TARGET}: "
              f"{'yes' if memory <= MEMORY_TARGET else 'NO'})")


if __name__ == "__main__":
    main()
