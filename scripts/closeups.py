"""Close-ups of each preset's bark and leaves and its whole tree from the ground, as PNGs and
the commands that make them (also written to commands.md beside them).

A lone tree of each preset at the origin; the bark's close-up looks at the trunk 1.5 units up
from 2 units in front of its bark (found by tracing), with the leaves left off so that none
hides it; the leaves' looks up from 2 units away at a spray on the outer edge of the crown's
lower part; the whole tree is seen from the ground 1.7 units up. With --flat, each bark
close-up again with flat bark, beside it.

    python scripts/closeups.py [--out DIR] [--only PRESET ...] [--flat]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import forestcl
from forestcl.app.cli import main as forestcl_command

# A lone tree stands at the origin: a site is drawn inside the bounds.
LONE = ["-n", "1", "--bounds=-0.01,-0.01,0.01,0.01", "--seed", "1"]
SIZE = ["--width", "480", "--height", "360", "--visibility", "none", "--spp", "4"]
# A low sun from behind the camera's left, under the crown, that models the relief.
SUN = ["--sun-elevation", "25", "--sun-azimuth", "150"]
EYE, AWAY = 1.5, 2.0


def trunk_front(forest):
    """Where the trunk's bark is, 1.5 units up on the +z side (traced from inside the trunk, so
    no branch is in the way), and the trunk's base."""
    base = forest.stands[0].bases[0]
    t, _ = forestcl.Renderer().prepare(forest.to_mesh()).intersect(
        np.array([[base[0], EYE, base[2]]]), np.array([[0.0, 0.0, 1.0]]))
    return float(base[2] + t[0]), base


def spray_view(forest, base):
    """A camera AWAY from a spray of leaves on the crown's lower outer edge towards +z, below
    and outside it, and the spray's centre; None for a tree without leaves."""
    mesh = forest.to_mesh()
    leaves = mesh.triangles[mesh.material_ids == forestcl.LEAF].mean(axis=1)
    # High enough for the camera below them to stay over the ground.
    leaves = leaves[leaves[:, 1] > base[1] + 2.5]
    if not len(leaves):
        return None
    out = leaves[:, [0, 2]] - base[[0, 2]]
    reach = out[:, 1] + 0.3 * np.abs(out[:, 0]) - 0.5 * (leaves[:, 1] - base[1])
    spray = leaves[np.argmax(reach)]
    away = np.array([out[np.argmax(reach)][0], -0.5 * AWAY, out[np.argmax(reach)][1]])
    eye = spray + AWAY * away / np.linalg.norm(away)
    return eye, spray


def commands(preset: str) -> dict[str, list[str]]:
    forest = forestcl.Forest.generate(1, bounds=((-0.01, -0.01), (0.01, 0.01)), seed=1,
                                      preset=preset)
    z, base = trunk_front(forest)
    x = round(float(base[0]), 3)
    close = [*LONE, "--preset", preset, "--camera", f"{x},{EYE},{z + AWAY:.3f}",
             "--look-at", f"{x},{EYE},{z:.3f}", "--fov", "40", "--leaves-per-branch", "0", *SUN, *SIZE]
    views = {"bark": close}
    spray = spray_view(forest, base)
    if spray is not None:
        eye, at = (",".join(f"{c:.3f}" for c in p) for p in spray)
        views["leaves"] = [*LONE, "--preset", preset, "--camera", eye, "--look-at", at,
                           "--fov", "50", *SUN, *SIZE]
    views["tree"] = [*LONE, "--preset", preset, "--view", "ground", "--camera", "0,1.7,45",
                     "--look-at", "0,10,0", "--fov", "50", *SUN, *SIZE]
    return views


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="closeups", help="folder for the pictures (closeups)")
    ap.add_argument("--only", nargs="+", metavar="PRESET", help="only these presets")
    ap.add_argument("--flat", action="store_true", help="each close-up with flat bark too")
    args = ap.parse_args()
    out = Path(args.out)
    render(out, args.only or forestcl.PRESETS, args.flat)


def render(out: Path, presets, flat: bool = False) -> None:
    """Each preset's close-ups into `out`, and their commands into out/commands.md."""
    out.mkdir(parents=True, exist_ok=True)
    lines = ["# The close-ups' commands", "",
             "Made by `python scripts/closeups.py`; each picture is the command's output.", ""]
    for preset in presets:
        lines += [f"## {preset}", ""]
        for what, command in commands(preset).items():
            runs = {what: command}
            if flat and what == "bark":
                runs["flat"] = [*command, "--bark-pattern", "flat"]
            for name, flags in runs.items():
                path = out / f"{preset}_{name}.png"
                line = " ".join(["forestcl render", *flags, "-o", path.name])
                print(line)
                lines += [f"{name}:", "", "```sh", line, "```", ""]
                forestcl_command(["render", *flags, "-o", str(path)])
    (out / "commands.md").write_text("\n".join(lines))


if __name__ == "__main__":
    main()
