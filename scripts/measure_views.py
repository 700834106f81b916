"""Measure what the ground view sees, on the traced picture: how much of it is blocked near the eye.

    python scripts/measure_views.py [--baseline CHECKOUT] [--cases hills,mountains,default,100k]
                                    [--size 480x270] [--pictures DIR]

For each forest it frames `Camera.framing(..., view="ground")` (timed), traces one ray per
pixel centre through the scene's acceleration structure (Accel.intersect, the same rays the
render kernel shoots first) and renders the picture, and prints: the share of pixels whose ray
hits something (leaf, bark, ground or plant) within NEAR units, the median distance of the
first hit over the rays that hit, the share that see sky, the picture's mean level (0-255)
and how far the sun is round from the way the camera looks (0 looking into it, 180 with it
behind). With --baseline the same is measured by the package in that checkout (in a
subprocess with it first on the path) and printed side by side.

Forests:
  hills      80 trees on hills 160 across, seed 3
  mountains  1,000 spruces and birches on mountains 600 across, daylight (the README's)
  default    the default 20 trees
  100k       100,000 trees of 64 prototypes on mountains 2,000 across (bench_scale.py's)
The last three as `forestcl render ... --view ground` makes them (ground cover and surround
by their defaults).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numpy as np

from in_checkout import json_from

NEAR = 3.0
RECIPES = {
    "mountains": {"trees": 1000, "bounds": "-300,-300,300,300", "terrain": "mountains",
                  "preset": "spruce:0.6,birch:0.4", "sky": "daylight"},
    "default": {},
    "100k": {"trees": 100000, "prototypes": 64, "preset": "northern:0.6,birch:0.3,oak:0.1",
             "bounds": "-1000,-1000,1000,1000", "terrain": "mountains",
             "terrain-resolution": 1024, "sky": "daylight"},
}
CASES = ("hills", *RECIPES)
COLUMNS = ("framing s", f"hit within {NEAR:g}", "median hit", "sky", "mean level", "sun round")


def make_case(name: str, width: int, height: int):
    """(mesh, a function giving the scene as that forest is rendered, framed on the mesh)."""
    import forestcl
    from forestcl.app.recipe import Recipe

    if name == "hills":
        hills = forestcl.Terrain("hills", bounds=((-80, -80), (80, 80)), seed=3)
        mesh = forestcl.Forest.generate(80, terrain=hills, seed=3).to_mesh()
        return mesh, lambda: forestcl.Scene(mesh, camera=forestcl.Camera.framing(mesh, view="ground"),
                                            width=width, height=height, sky="daylight")
    recipe = Recipe.from_dict({**RECIPES[name], "view": "ground", "width": width, "height": height})
    mesh = recipe.make_forest().to_mesh()
    return mesh, lambda: recipe.make_scene(mesh)


def pixel_rays(scene) -> tuple[np.ndarray, np.ndarray]:
    """float32 origins and unit directions of a ray through each pixel's centre, row by row."""
    forward, right, up = scene.camera.basis(scene.width, scene.height)
    sx = 2.0 * (np.arange(scene.width) + 0.5) / scene.width - 1.0
    sy = 1.0 - 2.0 * (np.arange(scene.height) + 0.5) / scene.height
    d = forward + sx[None, :, None] * right + sy[:, None, None] * up
    d = (d / np.linalg.norm(d, axis=2, keepdims=True)).reshape(-1, 3)
    return np.broadcast_to(np.float32(scene.camera.position), d.shape).copy(), d.astype(np.float32)


def measure(name: str, width: int, height: int, renderer, pictures: str | None) -> dict:
    from forestcl import Camera, save_png

    mesh, scene_for = make_case(name, width, height)
    start = time.perf_counter()
    camera = Camera.framing(mesh, aspect=width / height, view="ground")
    framing = time.perf_counter() - start
    scene = scene_for()
    assert scene.camera == camera, "the scene frames the mesh as the timed framing did"
    t, _ = renderer.prepare(scene.mesh).intersect(*pixel_rays(scene))
    hit = np.isfinite(t)
    picture = renderer.render(scene)
    if pictures:
        save_png(picture, os.path.join(pictures, f"{name}.png"))
    look = np.subtract(camera.look_at, camera.position)[[0, 2]]
    sun = scene.sun.toward()[[0, 2]] if scene.sun is not None else -look
    round_ = math.degrees(math.acos(np.clip(np.dot(look, sun) / max(
        np.linalg.norm(look) * np.linalg.norm(sun), 1e-12), -1.0, 1.0)))
    return {"case": name, "framing s": framing, f"hit within {NEAR:g}": float((t < NEAR).mean()),
            "median hit": float(np.median(t[hit])) if hit.any() else math.inf,
            "sky": float(1.0 - hit.mean()), "mean level": float(picture.mean()),
            "sun round": round_, "camera": [list(camera.position), list(camera.look_at)]}


def run_here(args) -> list[dict]:
    from forestcl import Renderer

    renderer = Renderer()
    if args.pictures:
        os.makedirs(args.pictures, exist_ok=True)
    return [measure(c, *args.size, renderer, args.pictures) for c in args.cases]


def run_baseline(args) -> list[dict]:
    pictures = ["--pictures", os.path.join(args.pictures, "baseline")] if args.pictures else []
    return json_from(args.baseline, __file__, ["--cases", ",".join(args.cases),
                                               "--size", "x".join(map(str, args.size)), *pictures])


def cases(text: str) -> list[str]:
    names = text.split(",")
    for n in names:
        if n not in CASES:
            raise argparse.ArgumentTypeError(f"unknown case {n!r}; allowed: {', '.join(CASES)}")
    return names


def size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"size must be WIDTHxHEIGHT, got {text!r}") from None
    if not (1 <= w <= 4096 and 1 <= h <= 4096):
        raise argparse.ArgumentTypeError(f"size must be within 1..4096 on each side, got {text!r}")
    return w, h


def shown(column: str, value: float) -> str:
    if column in ("framing s", "median hit"):
        return f"{value:.2f}"
    if column in ("mean level", "sun round"):
        return f"{value:.0f}"
    return f"{value:.1%}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", help="a checkout of the package to measure side by side")
    ap.add_argument("--cases", type=cases, default=list(CASES), help=f"of {','.join(CASES)} (all)")
    ap.add_argument("--size", type=size, default=(480, 270), help="picture size (480x270)")
    ap.add_argument("--pictures", help="save each picture to this folder (the baseline's to baseline/ in it)")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    rows = run_here(args)
    if args.json:
        print(json.dumps(rows))
        return
    base = run_baseline(args) if args.baseline else None
    print(f"ground views at {args.size[0]} x {args.size[1]}" + ("; baseline / this" if base else ""))
    print(f"{'case':10} " + " ".join(f"{c:>19}" for c in COLUMNS))
    for k, row in enumerate(rows):
        cells = [(f"{shown(c, base[k][c])} / " if base else "") + shown(c, row[c]) for c in COLUMNS]
        print(f"{row['case']:10} " + " ".join(f"{v:>19}" for v in cells))
        for who, r in ((("baseline", base[k]),) if base else ()) + (("this", row),):
            print(f"{'':10} camera ({who}): {', '.join(f'{v:.1f}' for v in r['camera'][0])} -> "
                  f"{', '.join(f'{v:.1f}' for v in r['camera'][1])}")


if __name__ == "__main__":
    main()
