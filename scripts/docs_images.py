"""Render the pictures the README shows: what `forestcl render` makes, the landscape, a gallery,
the wind's GIF.

The gallery has landscape and ground-level views, sky light off and on, flat and smooth
shading and bounced light; then one small picture per preset, seen from the ground; then the
close-ups: each preset's bark and leaves from 2 units and its whole tree from the ground.

    python scripts/docs_images.py [--out docs] [--only NAME ...]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import closeups
import forestcl
from forestcl.app.cli import main as forestcl_command

# The README's landscape command, as it is written there.
LANDSCAPE = ["render", "--terrain", "hills", "--sky", "daylight", "--spp", "4"]
# The gallery: each picture's file name under gallery/ and its command, as the README shows
# them (at 960 x 540).
# An open wood: full crowns of 80 trees on this land close over the ground view's eye.
HILLS = ["-n", "45", "--bounds=-80,-80,80,80", "--terrain", "hills", "--sky", "daylight"]
GALLERY = {
    "hills": [*HILLS, "--spp", "4"],
    "hills_ground": [*HILLS, "--view", "ground", "--spp", "4"],
    # The ground view looks away from the sun: this one looks into a low sun from a spot of it.
    "backlit": [*HILLS, "--view", "ground", "--camera", "62.56,13.8,40.02", "--look-at=-21.89,27.86,-13.53",
                "--sun-elevation", "20", "--sun-azimuth", "325", "--spp", "4"],
    "mountains": ["-n", "1000", "--bounds=-300,-300,300,300", "--terrain", "mountains",
                  "--preset", "spruce:0.6,birch:0.4", "--sky", "daylight", "--spp", "2"],
    "mixed_ground": ["-n", "300", "--bounds=-150,-150,150,150", "--terrain", "hills",
                     "--preset", "spruce:0.6,birch:0.4", "--sky", "daylight", "--view", "ground",
                     "--spp", "4"],
    # From a clearing past the wood's edge: open, or a spruce round the wood stands there.
    "spruce_ground": ["-n", "40", "--preset", "spruce", "--bounds=-40,-40,40,40", "--terrain",
                      "hills", "--sky", "daylight", "--camera", "0,4,50", "--look-at", "0,9,0",
                      "--fov", "55", "--surround", "open", "--spp", "4"],
    # The wood's edge on a rise, looking out: the forest goes on past the bounds to the
    # horizon, or with --surround open the bare land does.
    "edge": [*HILLS, "--camera", "42,17.5,76", "--look-at", "42,14.5,176", "--fov", "60",
             "--spp", "4"],
    "edge_open": [*HILLS, "--camera", "42,17.5,76", "--look-at", "42,14.5,176", "--fov", "60",
                  "--surround", "open", "--spp", "4"],
    # hills_ground without sky light: the README shows the two side by side.
    "sky_light_off": [*HILLS, "--view", "ground", "--sky-samples", "0", "--spp", "4"],
    # ... and with the paper's flat shading, and with light bounced between trees and ground.
    "flat_shading": [*HILLS, "--view", "ground", "--shading", "flat", "--spp", "4"],
    "bounces": [*HILLS, "--view", "ground", "--bounces", "2", "--spp", "16"],
}
SIZE = ["--width", "960", "--height", "540"]
# The README's wind: the default forest's edge from the meadow in a gusty 20 m/s from the west,
# 4 s at 12 frames a second, small enough for a GIF.
WIND = ["--wind", "20", "--gusts", "0.7", "--frames", "48", "--fps", "12", "--camera", "10,3,100",
        "--look-at", "0,10,0", "--fov", "36", "--sky", "daylight", "--width", "400", "--height", "225"]
# The presets from the ground: at eye height, far enough back for three whole trees.
PRESET_CAMERA = forestcl.Camera((0.0, 1.7, 38.0), (0.0, 6.0, 0.0), fov_deg=50.0)
# The close-ups: the presets with a bark and a leaf of their own (autumn is ordinary's tree in
# other colours, bare its skeleton).
CLOSEUP_PRESETS = ("ordinary", "oak", "birch", "japanese", "northern", "spruce")
def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="folder for the pictures (docs)")
    ap.add_argument("--only", nargs="+", metavar="NAME",
                    help="only these: forest, landscape, wind, presets, closeups or gallery pictures by name")
    args = ap.parse_args()
    out = Path(args.out)
    wanted = (lambda name: args.only is None or name in args.only)
    (out / "presets").mkdir(parents=True, exist_ok=True)
    (out / "gallery").mkdir(parents=True, exist_ok=True)
    renderer = forestcl.Renderer()

    if wanted("forest"):     # what the quick start's plain `forestcl render` makes
        forestcl_command(["render", "-o", str(out / "forest.png")])
    if wanted("landscape"):
        forestcl_command([*LANDSCAPE, "-o", str(out / "landscape.png")])
    for name, command in GALLERY.items():
        if wanted(name):
            forestcl_command(["render", *command, *SIZE, "-o", str(out / "gallery" / f"{name}.png")])
    if wanted("wind"):
        with tempfile.TemporaryDirectory() as frames:
            forestcl_command(["animate", *WIND, "-o", frames, "--video", str(out / "wind.gif")])
    if wanted("presets"):
        for name in forestcl.PRESETS:
            forest = forestcl.Forest.generate(3, bounds=((-14, -14), (14, 14)), seed=1, preset=name)
            path = out / "presets" / f"{name}.png"
            scene = forestcl.Scene(forest, camera=PRESET_CAMERA, width=320, height=240)
            forestcl.save_png(renderer.render(scene), path)
            print(path)
    if wanted("closeups"):
        closeups.render(out / "closeups", CLOSEUP_PRESETS)


if __name__ == "__main__":
    main()
