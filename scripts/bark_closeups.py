"""Close-ups of each preset's bark and its whole tree from the ground, as PNGs and the commands
that make them.

A lone tree of each preset at the origin; the close-up looks at the trunk 1.5 units up from 2
units in front of its bark (found by tracing), with the leaves left off so that none hides it;
the whole tree is seen from the ground 1.7 units up. With --flat, each close-up again with the flat bark of old, beside it.

    python scripts/bark_closeups.py [--out DIR] [--only PRESET ...] [--flat]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import forestcl
from forestcl.app.cli import main as forestcl_command

# A lone tree stands at the origin: a site is drawn inside the bounds.
LONE = ["-n", "1", "--bounds=-0.01,-0.01,0.01,0.01", "--seed", "1"]
SIZE = ["--width", "480", "--height", "360", "--visibility", "none"]
# A low sun from behind the camera's left, under the crown, that models the relief.
SUN = ["--sun-elevation", "25", "--sun-azimuth", "150"]
EYE, AWAY = 1.5, 2.0


def trunk_front(preset: str):
    """Where the trunk's bark is, 1.5 units up on the +z side (traced from inside the trunk, so
    no branch is in the way), and the trunk's base."""
    forest = forestcl.Forest.generate(1, bounds=((-0.01, -0.01), (0.01, 0.01)), seed=1,
                                      preset=preset)
    base = forest.stands[0].bases[0]
    t, _ = forestcl.Renderer().prepare(forest.to_mesh()).intersect(
        np.array([[base[0], EYE, base[2]]]), np.array([[0.0, 0.0, 1.0]]))
    return float(base[2] + t[0]), base


def commands(preset: str) -> dict[str, list[str]]:
    z, base = trunk_front(preset)
    x = round(float(base[0]), 3)
    close = [*LONE, "--preset", preset, "--camera", f"{x},{EYE},{z + AWAY:.3f}",
             "--look-at", f"{x},{EYE},{z:.3f}", "--fov", "40", "--leaves-per-branch", "0", *SUN, *SIZE]
    tree = [*LONE, "--preset", preset, "--view", "ground", "--camera", "0,1.7,45",
            "--look-at", "0,10,0", "--fov", "50", *SUN, *SIZE]
    return {"bark": close, "tree": tree}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="bark", help="folder for the pictures (bark)")
    ap.add_argument("--only", nargs="+", metavar="PRESET", help="only these presets")
    ap.add_argument("--flat", action="store_true", help="each close-up with flat bark too")
    args = ap.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for preset in args.only or forestcl.PRESETS:
        for what, command in commands(preset).items():
            runs = {what: command}
            if args.flat and what == "bark":
                runs["flat"] = [*command, "--bark-pattern", "flat"]
            for name, flags in runs.items():
                path = out / f"{preset}_{name}.png"
                print("forestcl render", " ".join(flags), "-o", path.name)
                forestcl_command(["render", *flags, "-o", str(path)])


if __name__ == "__main__":
    main()
