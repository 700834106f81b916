"""Render docs/wind.png: a lone tree, seen across the wind, still and in winds of 8, 16 and
25 m/s from the west (each at the same moment, 4 s in), side by side.

    python scripts/wind_images.py [--out docs/wind.png]
"""

from __future__ import annotations

import argparse

import numpy as np

import forestcl

SPEEDS = (0.0, 8.0, 16.0, 25.0)
MOMENT = 4.0     # seconds


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="docs/wind.png")
    args = p.parse_args(argv)
    forest = forestcl.Forest.generate(1, bounds=((-5, -5), (5, 5)), seed=3)
    still = forest.to_mesh()
    tree = still.triangles[still.object_ids == 0].reshape(-1, 3)
    height, centre = float(tree[:, 1].max()), tree.mean(axis=0)
    # From the south, so the west wind blows from left to right.
    camera = forestcl.Camera(position=(centre[0], 0.5 * height, centre[2] + 2.6 * height),
                             look_at=(centre[0], 0.45 * height, centre[2]), fov_deg=45.0)
    renderer = forestcl.Renderer()
    pictures = [renderer.render(forestcl.Scene(
        forest.to_mesh(wind=forestcl.Wind(speed, direction=270.0), time=MOMENT), camera=camera,
        width=320, height=320, sky="daylight", spp=4)) for speed in SPEEDS]
    forestcl.save_png(np.concatenate(pictures, axis=1), args.out)
    print(args.out)


if __name__ == "__main__":
    main()
