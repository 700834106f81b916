"""Render the pictures the README shows: what `forestcl render` makes, the landscape, a gallery.

The gallery has landscape and ground-level views, sky light off and on, flat and smooth
shading and bounced light; then one small picture per preset, seen from the ground; then the
close-ups: each preset's bark and leaves from 2 units and its whole tree from the ground.

    python scripts/docs_images.py [--out docs] [--only NAME ...]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import forestcl
from forestcl.app.cli import main as forestcl_command

# The README's landscape command, as it is written there.
LANDSCAPE = ["render", "--terrain", "hills", "--sky", "daylight", "--spp", "4"]
# The gallery: each picture's file name under gallery/ and its command, as the README shows
# them (at 960 x 540).
HILLS = ["-n", "80", "--bounds=-80,-80,80,80", "--terrain", "hills", "--sky", "daylight"]
GALLERY = {
    "hills": [*HILLS, "--spp", "4"],
    "hills_ground": [*HILLS, "--view", "ground", "--spp", "4"],
    "backlit": [*HILLS, "--view", "ground", "--sun-elevation", "20", "--sun-azimuth", "325",
                "--spp", "4"],
    "mountains": ["-n", "1000", "--bounds=-300,-300,300,300", "--terrain", "mountains",
                  "--preset", "spruce:0.6,birch:0.4", "--sky", "daylight", "--spp", "2"],
    "mixed_ground": ["-n", "300", "--bounds=-150,-150,150,150", "--terrain", "hills",
                     "--preset", "spruce:0.6,birch:0.4", "--sky", "daylight", "--view", "ground",
                     "--spp", "4"],
    "spruce_ground": ["-n", "40", "--preset", "spruce", "--bounds=-40,-40,40,40", "--terrain",
                      "hills", "--sky", "daylight", "--camera", "0,4,50", "--look-at", "0,9,0",
                      "--fov", "55", "--spp", "4"],
    # hills_ground without sky light: the README shows the two side by side.
    "sky_light_off": [*HILLS, "--view", "ground", "--sky-samples", "0", "--spp", "4"],
    # ... and with the paper's flat shading, and with light bounced between trees and ground.
    "flat_shading": [*HILLS, "--view", "ground", "--shading", "flat", "--spp", "4"],
    "bounces": [*HILLS, "--view", "ground", "--bounces", "2", "--spp", "16"],
}
SIZE = ["--width", "960", "--height", "540"]
# The presets from the ground: at eye height, far enough back for three whole trees.
PRESET_CAMERA = forestcl.Camera((0.0, 1.7, 38.0), (0.0, 6.0, 0.0), fov_deg=50.0)
CLOSE = 2.0          # the close-ups' distance from the bark or the leaves
CLOSEUP_SIZE = (480, 360)


def closeup_cameras(forest) -> dict[str, forestcl.Camera]:
    """A lone tree's close-ups: its bark at 1.5 units over its foot and a spray of its lowest
    leaves on the sunny side, each from CLOSE away, and the whole tree from the ground."""
    mesh = forest.to_mesh()
    foot = forest.positions[0]
    tree = mesh.object_ids == 0
    corners = mesh.triangles[tree].reshape(-1, 3)
    top = float(corners[:, 1].max())
    # The trunk's radius at 1.5 units: the bark nearest its axis at that height.
    bark = mesh.triangles[tree & (mesh.material_ids == forestcl.BARK)].reshape(-1, 3)
    near = np.abs(bark[:, 1] - (foot[1] + 1.5)) < 0.2
    radius = float(np.min(np.hypot(*(bark[near][:, [0, 2]] - foot[[0, 2]]).T)))
    trunk = foot + (0.0, 1.5, 0.0)
    side = np.array([0.7071, 0.0, 0.7071])
    cameras = {
        "bark": forestcl.Camera(tuple(trunk + side * (radius + CLOSE)), tuple(trunk), fov_deg=50.0),
        "tree": forestcl.Camera(tuple(foot + (0.0, 1.7, 0.0) + side * (1.2 * (top - foot[1]))),
                                tuple(foot + (0.0, 0.45 * (top - foot[1]), 0.0)), fov_deg=55.0),
    }
    leaves = mesh.triangles[tree & (mesh.material_ids == forestcl.LEAF)].mean(axis=1)
    # Leaves high enough for a camera below them to stay over the ground.
    leaves = leaves[leaves[:, 1] > foot[1] + 2.0]
    if not len(leaves):
        return cameras
    # The leaves of the crown's lower outer edge towards the camera's side (+x, +z).
    outward = leaves[:, [0, 2]] - foot[[0, 2]]
    reach = outward @ np.array([0.7071, 0.7071]) - 0.5 * (leaves[:, 1] - foot[1])
    spray = leaves[np.argmax(reach)]
    away = np.append(outward[np.argmax(reach)], 0.0)[[0, 2, 1]]
    away = away / np.linalg.norm(away)
    cameras["leaves"] = forestcl.Camera(tuple(spray + away * CLOSE - (0.0, 0.6, 0.0)),
                                        tuple(spray), fov_deg=50.0)
    return cameras


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="folder for the pictures (docs)")
    ap.add_argument("--only", nargs="+", metavar="NAME",
                    help="only these: forest, landscape, presets, closeups or gallery pictures by name")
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
    if wanted("presets"):
        for name in forestcl.PRESETS:
            forest = forestcl.Forest.generate(3, bounds=((-14, -14), (14, 14)), seed=1, preset=name)
            path = out / "presets" / f"{name}.png"
            scene = forestcl.Scene(forest, camera=PRESET_CAMERA, width=320, height=240)
            forestcl.save_png(renderer.render(scene), path)
            print(path)
    if wanted("closeups"):
        (out / "closeups").mkdir(parents=True, exist_ok=True)
        for name, preset in forestcl.PRESETS.items():
            forest = forestcl.Forest.generate(1, bounds=((-8, -8), (8, 8)), seed=1, preset=name)
            width, height = CLOSEUP_SIZE
            for view, camera in closeup_cameras(forest).items():
                path = out / "closeups" / f"{name}_{view}.png"
                scene = forestcl.Scene(forest, camera=camera, width=width, height=height,
                                       sky="daylight", spp=4)
                forestcl.save_png(renderer.render(scene), path)
                print(path)


if __name__ == "__main__":
    main()
