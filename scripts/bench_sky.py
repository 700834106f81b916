#!/usr/bin/env python3
"""What the sky-light rays cost, and a change to their kernels against a baseline's, in one run.

    python scripts/bench_sky.py [--kernels NAME=DIR ...] [--rounds 5] [--view aerial,ground]

For each view of `forestcl render`'s default forest (20 trees, 1280x720, its camera and sun;
`ground` is `--view ground`, under the crowns) it renders, round after round in turn: with the
default 2 sky rays per hit, with none (the constant ambient and the same lights: the rest of
the picture's work), and with 2 sky rays through each other kernels folder named with
--kernels (a baseline checkout's, or a trial's). Each Renderer builds its program once from its own folder
(FORESTCL_KERNEL_DIR while it is made) and its acceleration structure before the timings. It
reports medians of the render stage's wall time and of the process's CPU time (the OpenCL
runtime's threads included) over the rounds, the rays, and how each named folder's picture
differs from this checkout's (pixels that differ at all, and by over 2 levels: the device
tests' tolerance is 0.1% of them).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from forestcl import Renderer
from forestcl.app.recipe import Recipe, recipe_parser


def renderer_with(kernels: Path | None, **options) -> Renderer:
    """A Renderer (of `options`) whose program is built from `kernels` (None: this
    checkout's)."""
    saved = os.environ.pop("FORESTCL_KERNEL_DIR", None)
    try:
        if kernels is not None:
            os.environ["FORESTCL_KERNEL_DIR"] = str(kernels)
        return Renderer(**options)
    finally:
        os.environ.pop("FORESTCL_KERNEL_DIR", None)
        if saved is not None:
            os.environ["FORESTCL_KERNEL_DIR"] = saved


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kernels", action="append", default=[], metavar="NAME=DIR",
                    help="another kernels folder to render with, named in the table")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--view", default="aerial,ground")
    args = ap.parse_args(argv)

    this = renderer_with(None)
    others = {}
    for named in args.kernels:
        name, _, folder = named.partition("=")
        if not name or not (Path(folder) / "bvh.cl").is_file():
            ap.error(f"--kernels: NAME=DIR with DIR a kernels folder, got {named!r}")
        others[name] = renderer_with(Path(folder))
    for view in args.view.split(","):
        recipe = Recipe.from_args(recipe_parser().parse_args(["--view", view]))
        forest = recipe.make_forest()
        # Without sky rays, the same lights: the constant ambient, not sky_samples=0's fill light.
        no_sky = recipe.make_scene(forest)
        no_sky.sky_samples = 0
        rows = {"2 sky rays": (this, recipe.make_scene(forest)), "no sky rays": (this, no_sky)}
        for name, r in others.items():
            rows[name] = (r, recipe.make_scene(forest))
        images = {name: r.render(s) for name, (r, s) in rows.items()}   # builds, outside the timings
        wall = {name: [] for name in rows}
        cpu = {name: [] for name in rows}
        rays = {}
        for _ in range(args.rounds):
            for name, (r, s) in rows.items():
                c = time.process_time()
                stats = r.render(s, stats=True)[-1]
                cpu[name].append(time.process_time() - c)
                wall[name].append(stats["render"])
                rays[name] = stats["rays"]
        print(f"\n{view} view, {rows['2 sky rays'][1].width}x{rows['2 sky rays'][1].height}, "
              f"{args.rounds} rounds alternating, medians")
        print("| kernels | render s | CPU s | rays | Mrays/s | Mrays per CPU s |")
        print("|---|---|---|---|---|---|")
        for name in rows:
            w, c = statistics.median(wall[name]), statistics.median(cpu[name])
            print(f"| {name} | {w:.3f} | {c:.3f} | {rays[name]:,} | {rays[name] / w / 1e6:.2f} | "
                  f"{rays[name] / c / 1e6:.2f} |")
        sky_rays = rays["2 sky rays"] - rays["no sky rays"]
        print(f"sky rays: {sky_rays:,} of {rays['2 sky rays']:,}")
        for name in others:
            d = np.abs(images[name].astype(int) - images["2 sky rays"]).max(axis=-1)
            print(f"{name} against this checkout: {np.mean(d > 0):.4%} of pixels differ, "
                  f"{np.mean(d > 2):.4%} by over 2 levels, at most {d.max()}")


if __name__ == "__main__":
    main()
