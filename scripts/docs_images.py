"""Render the pictures the README shows: the default forest, the landscape, one small picture per preset.

    python scripts/docs_images.py [--out docs]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import forestcl
from forestcl.app.cli import main as forestcl_command

# The README's landscape command, as it is written there.
LANDSCAPE = ["render", "--terrain", "hills", "--sky", "daylight", "--spp", "4"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="docs", help="folder for the pictures (docs)")
    out = Path(ap.parse_args().out)
    (out / "presets").mkdir(parents=True, exist_ok=True)
    renderer = forestcl.Renderer()

    forest = forestcl.Forest.generate(20, seed=0)
    path = out / "forest.png"
    forestcl.save_png(renderer.render(forestcl.Scene(forest, width=1280, height=720)), path)
    print(path)
    forestcl_command([*LANDSCAPE, "-o", str(out / "landscape.png")])
    for name in forestcl.PRESETS:
        forest = forestcl.Forest.generate(3, bounds=((-14, -14), (14, 14)), seed=1, preset=name)
        path = out / "presets" / f"{name}.png"
        forestcl.save_png(renderer.render(forestcl.Scene(forest, width=320, height=240)), path)
        print(path)


if __name__ == "__main__":
    main()
