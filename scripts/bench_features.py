#!/usr/bin/env python3
"""What each shading feature costs: the render stage with one feature at a time turned off.

    python scripts/bench_features.py [--repeats 5] [--trees 20] [--terrain hills] [--view ground]

The scene is `forestcl render`'s default (20 trees, 1280x720, its camera and sun) with
everything on: smooth shading, sky light (2 rays per hit), translucent leaves, leaf outlines,
the far field to the horizon and the bark's patterns (which show near: `--view ground` sees
more of them). Each row turns one of them off (or, for the base row, all of them but the
outlines; the last two add a bounce to everything, and every AOV with the linear picture as
`render --aov ... -o x.exr` asks); the solid cards' row keeps every card whole,
which changes what the rays meet as well as what a hit costs; the rows are
rendered in turn, round after round, each mesh by a Renderer of its own (so its acceleration
structure is built once, before the timings), and each reports the median over the rounds of the render
stage's wall time, its rays per second (primary, shadow and sky), and rays per CPU second,
which a busy host disturbs less.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np

from forestcl import Renderer
from forestcl.app.recipe import Recipe, recipe_parser
from forestcl.geometry.mesh import Mesh, bounding_spheres
from forestcl.trace.scene import AOVS


def without_far_field(mesh: Mesh, bounds) -> Mesh:
    """The mesh with the ground's triangles outside the planted bounds left out."""
    (x0, z0), (x1, z1) = bounds
    centre = mesh.triangles.mean(axis=1)
    ground = mesh.object_ids == mesh.n_objects - 1
    far = ground & ((centre[:, 0] < x0) | (centre[:, 0] > x1) | (centre[:, 2] < z0) | (centre[:, 2] > z1))
    keep = ~far
    tris, obj = mesh.triangles[keep], mesh.object_ids[keep]
    ranges = np.searchsorted(obj, np.arange(mesh.n_objects + 1))
    return dataclasses.replace(mesh, triangles=tris, material_ids=mesh.material_ids[keep],
                               object_ids=obj, normals=mesh.vertex_normals()[keep],
                               spheres=bounding_spheres(tris, ranges))


def opaque(mesh: Mesh) -> Mesh:
    return dataclasses.replace(mesh, materials=tuple(dataclasses.replace(m, translucency=0.0)
                                                     for m in mesh.materials))


def flat_bark(mesh: Mesh) -> Mesh:
    return dataclasses.replace(mesh, materials=tuple(dataclasses.replace(m, bark_pattern="flat")
                                                     for m in mesh.materials))


def solid_cards(mesh: Mesh) -> Mesh:
    """The mesh with every leaf card whole: no outline is cut out of it."""
    return dataclasses.replace(mesh, materials=tuple(dataclasses.replace(m, outline="card")
                                                     for m in mesh.materials))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--trees", type=int, default=20)
    ap.add_argument("--terrain", default="plain", choices=("plain", "hills", "mountains"))
    ap.add_argument("--view", default="aerial", choices=("aerial", "ground"))
    args = ap.parse_args(argv)

    recipe = Recipe.from_args(recipe_parser().parse_args(["-n", str(args.trees),
                                                          "--terrain", args.terrain,
                                                          "--view", args.view]))
    forest = recipe.make_forest()
    full = recipe.make_scene(forest)
    mesh = full.mesh
    near = without_far_field(mesh, forest.bounds)

    def scene(**changes):
        s = recipe.make_scene(forest)
        for key, value in changes.items():
            setattr(s, key, value)
        return s

    rows = {
        "everything on": scene(),
        "flat shading": scene(shading="flat"),
        "no sky light (constant ambient)": recipe.replace(sky_samples=0).make_scene(forest),
        "opaque leaves": scene(mesh=opaque(mesh)),
        "solid leaf cards (no outline)": scene(mesh=solid_cards(mesh)),
        "no far field": scene(mesh=near),
        "flat bark (no bark patterns)": scene(mesh=flat_bark(mesh)),
        "all five off": recipe.replace(sky_samples=0).make_scene(forest),
        "everything on and one bounce": scene(bounces=1),
        "everything on, every AOV and the linear picture": scene(),
    }
    # What a row asks of render() besides its scene.
    asks = {"everything on, every AOV and the linear picture": dict(aovs=AOVS, linear=True)}
    base = rows["all five off"]
    base.mesh, base.shading = flat_bark(opaque(near)), "flat"

    renderers = {}
    for s in rows.values():          # builds and kernels first, outside the timings
        renderers.setdefault(id(s.mesh), Renderer()).render(s)
    wall = {k: [] for k in rows}
    cpu = {k: [] for k in rows}
    rays = {}
    for _ in range(args.repeats):
        for name, s in rows.items():
            c = time.process_time()
            stats = renderers[id(s.mesh)].render(s, stats=True, **asks.get(name, {}))[-1]
            cpu[name].append(time.process_time() - c)
            wall[name].append(stats["render"])
            rays[name] = stats["rays"]

    ref = statistics.median(wall["everything on"])
    print(f"{len(mesh.triangles):,} triangles ({len(near.triangles):,} without the far field), "
          f"{full.width}x{full.height}, {args.repeats} rounds, medians")
    print(f"| setting | render | Mrays/s | Mrays per CPU s | rays | render against everything on |")
    print("|---|---|---|---|---|---|")
    for name in rows:
        w, c = statistics.median(wall[name]), statistics.median(cpu[name])
        print(f"| {name} | {w:.3f} s | {rays[name] / w / 1e6:.2f} | {rays[name] / c / 1e6:.2f} | "
              f"{rays[name]:,} | {w / ref:.2f} |")


if __name__ == "__main__":
    main()
