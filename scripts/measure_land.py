"""Measure the land per terrain preset and extent: relief, trees on snow or rock, the skyline.

    python scripts/measure_land.py [--baseline CHECKOUT] [--trees 500] [--csv land.csv]

For hills and mountains 160, 600, 2,000 and 10,000 units across it prints the terrain's relief
(its highest point over its lowest), the share of `--trees` trees placed on it that stand on
snow or bare rock (the material of the ground triangle under each, found by a ray straight
down), and how much the skyline of the default view varies: where each column's sky ends
(the first pixel that differs from the sky and haze rendered alone by more than HAZED levels),
its standard deviation as a share of the picture's height. With --baseline the
same is measured by the package in that checkout (in a subprocess with it first on the path)
and printed side by side.
"""

from __future__ import annotations

import argparse
import csv
import json

import numpy as np

from in_checkout import json_from

PRESETS = ("hills", "mountains")
EXTENTS = (160, 600, 2000, 10000)
SIZE = (192, 108)
COLUMNS = ("relief", "on snow or rock", "skyline std")
# Land within this many levels of the sky behind it has faded into the haze: it is sky.
HAZED = 3


def sky_behind(renderer, scene) -> np.ndarray:
    """The scene's sky and haze alone, as its camera sees them: the picture of a speck of
    ground far below the camera instead of its mesh."""
    from forestcl import GROUND, Mesh, Scene

    p = np.asarray(scene.camera.position, np.float32) - np.float32([0.0, 1e5, 0.0])
    speck = np.stack([p, p + np.float32([1e-3, 0, 0]), p + np.float32([0, 0, 1e-3])])[None]
    mesh = Mesh(speck, np.int32([GROUND]), np.int32([0]), np.float32([[*p, 1e-3]]), scene.mesh.materials)
    return renderer.render(Scene(mesh, camera=scene.camera, lights=scene.lights, sky=scene.sky,
                                 fog=scene.fog, width=scene.width, height=scene.height))


def skyline(picture: np.ndarray, sky: np.ndarray) -> np.ndarray:
    """float (W,): the row where each column's sky ends, from the top (the height if all
    sky): the first pixel more than HAZED levels from the sky behind it."""
    land = np.abs(picture.astype(np.int16) - sky.astype(np.int16)).max(axis=2) > HAZED
    return np.where(land.any(axis=0), np.argmax(land, axis=0), picture.shape[0]).astype(np.float64)


def measure(preset: str, extent: float, trees: int, seed: int, renderer) -> dict:
    from forestcl import ROCK, SNOW
    from forestcl.app.recipe import Recipe

    half = extent / 2
    recipe = Recipe.from_dict({"trees": trees, "seed": seed, "terrain": preset,
                               "bounds": f"{-half},{-half},{half},{half}"})
    forest = recipe.make_forest(iterations=40)
    terrain = forest.terrain
    tris, material = terrain.triangles()
    x, _, z = forest.positions.T
    top = float(tris[:, :, 1].max()) + 10.0
    origins = np.column_stack([x, np.full_like(x, top), z]).astype(np.float32)
    down = np.tile(np.float32([0.0, -1.0, 0.0]), (len(x), 1))
    _, hit = renderer.intersect(tris, origins, down)
    bare = np.isin(material[hit], (ROCK, SNOW)).mean()

    width, height = SIZE
    scene = Recipe({**recipe.values, "width": width, "height": height}).make_scene(forest)
    rows = skyline(renderer.render(scene), sky_behind(renderer, scene))
    return {"preset": preset, "extent": extent, "relief": float(np.ptp(terrain.heights)),
            "on snow or rock": float(bare), "skyline std": float(rows.std() / height)}


def run_here(args) -> list[dict]:
    from forestcl import Renderer

    renderer = Renderer()
    return [measure(p, e, args.trees, args.seed, renderer) for p in PRESETS for e in EXTENTS]


def run_baseline(args) -> list[dict]:
    return json_from(args.baseline, __file__, ["--trees", str(args.trees), "--seed", str(args.seed)])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--baseline", help="a checkout of the package to measure side by side")
    ap.add_argument("--trees", type=int, default=500, help="trees on each terrain (500)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the terrain and forest (0)")
    ap.add_argument("--csv", help="also write the table to this CSV file")
    ap.add_argument("--json", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    rows = run_here(args)
    if args.json:
        print(json.dumps(rows))
        return
    base = run_baseline(args) if args.baseline else None
    names = [f"{c} ({who})" for c in COLUMNS for who in (("baseline", "this") if base else ("this",))]
    print(f"{args.trees} trees, seed {args.seed}; skyline of the default view at {SIZE[0]} x {SIZE[1]}, "
          f"its standard deviation as a share of the height")
    print(f"{'preset':10} {'extent':>7} " + " ".join(f"{n:>24}" for n in names))
    table = []
    for k, row in enumerate(rows):
        values = []
        for c in COLUMNS:
            values += [base[k][c], row[c]] if base else [row[c]]
        table.append({"preset": row["preset"], "extent": row["extent"], **dict(zip(names, values))})
        shown = [f"{v:24.1f}" if c == "relief" else f"{v:24.2%}"
                 for v, c in zip(values, [c for c in COLUMNS for _ in range(2 if base else 1)])]
        print(f"{row['preset']:10} {row['extent']:7,} " + " ".join(shown))
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=["preset", "extent", *names])
            writer.writeheader()
            writer.writerows(table)
        print(args.csv)


if __name__ == "__main__":
    main()
