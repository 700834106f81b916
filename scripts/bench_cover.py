"""The ground cover's cost: the render stage of a scene with `--ground-cover DENSITY` against
the same scene without (`none`), from the camera the recipe frames.

    python scripts/bench_cover.py [--rounds 5] [--density 1] [--view ground] [-- FLAG ...]

The two scenes are made once (their forests are the same trees: the cover takes no random
number of theirs), each with a renderer of its own that builds its acceleration structure and
kernels in a first, untimed render, and then rendered alternately,
`--rounds` times each, so that the shared cores' noise falls on both alike. Prints each
side's median render wall time and process CPU time (every thread of this process, OpenCL's
included), the ratio of the medians against the issue's target of 1.5, the plants and the
mesh stage's time. Flags after `--` go to the recipe (default: the README's hills gallery scene,
45 trees on 160 x 160, at 960 x 540 and 4 samples per pixel).
"""

from __future__ import annotations

import argparse
import statistics
import time

from forestcl import Renderer
from forestcl.app.flags import Parser
from forestcl.app.recipe import Recipe, recipe_parser

TARGET_RATIO = 1.5
SCENE = ["-n", "45", "--bounds=-80,-80,80,80", "--terrain", "hills", "--sky", "daylight",
         "--spp", "4", "--width", "960", "--height", "540"]


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--density", default="1", help="the --ground-cover value to measure (1)")
    p.add_argument("--view", default="ground", choices=("ground", "aerial"))
    p.add_argument("flags", nargs="*", help="recipe flags after --")
    args = p.parse_args(argv)
    parser = Parser(parents=[recipe_parser()], add_help=False)
    settings = vars(parser.parse_args(SCENE + args.flags + ["--view", args.view]))
    sides, meshes, renderers = {}, {}, {}
    for name in ("none", args.density):
        recipe = Recipe.from_args(argparse.Namespace(**{**settings, "ground_cover": parser.parse_args(
            ["--ground-cover", name]).ground_cover}))
        forest = recipe.make_forest()
        t = time.perf_counter()
        mesh = forest.to_mesh()
        meshes[name] = time.perf_counter() - t
        sides[name] = recipe.make_scene(mesh)
        renderers[name] = Renderer()
        renderers[name].render(sides[name])     # the build, outside the timed renders
    walls = {name: [] for name in sides}
    cpus = {name: [] for name in sides}
    for _ in range(args.rounds):
        for name, scene in sides.items():
            cpu = time.process_time()
            _, stats = renderers[name].render(scene, stats=True)
            walls[name].append(stats["render"])
            cpus[name].append(time.process_time() - cpu)
    print(f"device: {renderers['none'].device.name.strip()}; {args.rounds} rounds, alternating; medians")
    for name in sides:
        mesh = sides[name].mesh
        plants = getattr(mesh, "ground_objects", 1) - 1
        print(f"  --ground-cover {name:>5}: render {statistics.median(walls[name]):7.3f} s wall, "
              f"{statistics.median(cpus[name]):7.3f} s CPU; mesh stage {meshes[name]:6.3f} s; "
              f"{plants:,} patches of plants")
    ratio = statistics.median(walls[args.density]) / statistics.median(walls["none"])
    cpu_ratio = statistics.median(cpus[args.density]) / statistics.median(cpus["none"])
    print(f"  ratio {ratio:.2f} wall, {cpu_ratio:.2f} CPU (target <= {TARGET_RATIO})")


if __name__ == "__main__":
    main()
