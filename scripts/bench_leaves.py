#!/usr/bin/env python3
"""What leaf cards cost: the mesh of many unique trees with one leaf a card and with sprays of
the same leaves, against a baseline checkout; and cards with their outline cut out in the
kernel against the issue's alternative, each leaf as real geometry (a fan of triangles).

    python scripts/bench_leaves.py [--trees 1000] [--compare OTHER_CHECKOUT] [--rounds 3]

Mesh: every case in a child process of its own (peak RSS from the OS), the ordinary preset's
`--trees` unique trees (seed 1, 250 steps): triangles, the Mesh's bytes and the meshing stage's
median wall time over the rounds, cases interleaved. "sprays" puts the same leaves on a fifth of
the cards, five to a card (leaves_per_branch 2, leaves_per_card 5, cards twice as long and as
wide as long).
Tracing: `forestcl render`'s default scene (20 trees, 1280x720), the cards as they are and each
leaf card replaced by a solid fan of its ovate outline; medians over the rounds, interleaved.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import statistics
import subprocess
import sys

import numpy as np

CHILD = r"""
import json, resource, sys, time
from forestcl import Forest
from forestcl.params import PRESETS
n, changes = int(sys.argv[1]), json.loads(sys.argv[2])
params = PRESETS["ordinary"].params.replace(**changes) if changes else None
forest = Forest.generate(n, bounds=((-300, -300), (300, 300)), seed=1, params=params, iterations=250)
start = time.perf_counter()
mesh = forest.to_mesh()
seconds = time.perf_counter() - start
arrays = [mesh.triangles, mesh.material_ids, mesh.object_ids, mesh.spheres, mesh.normals,
          getattr(mesh, "uvs", None)]
print(json.dumps({"triangles": len(mesh.triangles), "leaf triangles": int((mesh.material_ids == 1).sum()),
                  "MB": sum(a.nbytes for a in arrays if a is not None) / 1e6, "s": seconds,
                  "peak MB": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e3}))
"""
SPRAYS = {"leaves_per_branch": 2, "leaves_per_card": 5, "leaf_width": 1.0, "leaf_size": 1.1}


def mesh_rows(trees: int, rounds: int, compare: str | None) -> None:
    here = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    cases = {"one leaf a card": (here, {}), "sprays of five": (here, SPRAYS)}
    if compare:
        cases = {"baseline": (compare, {}), **cases}
    runs = {name: [] for name in cases}
    for _ in range(rounds):
        for name, (checkout, changes) in cases.items():
            env = {**os.environ, "PYTHONPATH": checkout}
            out = subprocess.run([sys.executable, "-c", CHILD, str(trees), json.dumps(changes)],
                                 capture_output=True, text=True, env=env, check=True)
            runs[name].append(json.loads(out.stdout))
    print(f"{trees:,} unique trees, {rounds} rounds, medians")
    print("| case | triangles | leaf triangles | Mesh | meshing | peak RSS |")
    print("|---|---|---|---|---|---|")
    for name, rows in runs.items():
        r = rows[0]
        print(f"| {name} | {r['triangles']:,} | {r['leaf triangles']:,} | {r['MB']:.0f} MB | "
              f"{statistics.median(x['s'] for x in rows):.2f} s | "
              f"{statistics.median(x['peak MB'] for x in rows):.0f} MB |")


def fanned(mesh, stations: int = 8):
    """The mesh with every leaf card (two triangles) replaced by a solid fan of its ovate outline:
    2 * stations + 2 triangles about the point (0.5, 0.45) of the card."""
    from forestcl.geometry.leaves import PETIOLE
    from forestcl.geometry.mesh import Mesh, bounding_spheres, flat_normals
    from forestcl.params import LEAF
    leaf = np.flatnonzero(mesh.material_ids == LEAF)
    cards = mesh.triangles[leaf].reshape(-1, 2, 3, 3)
    foot, right, tip = cards[:, 0, 0], cards[:, 0, 1], cards[:, 1, 2]
    t = (np.arange(1, stations + 1) - 0.5) / stations
    w, v = 2.6 * np.sqrt(t) * (1 - t), PETIOLE + t * (1 - PETIOLE)
    ring = np.concatenate([np.column_stack([0.5 + 0.5 * w, v]), [[0.5, 1.0]],
                           np.column_stack([0.5 - 0.5 * w, v])[::-1], [[0.5, PETIOLE]]])

    def at(uv):
        return foot[:, None] + uv[:, 0, None] * (right - foot)[:, None] + uv[:, 1, None] * (tip - foot)[:, None]

    points, centre = at(ring), at(np.array([[0.5, 0.45]]))
    fans = np.stack([np.broadcast_to(centre, points.shape), points, np.roll(points, -1, axis=1)],
                    axis=2).reshape(-1, 3, 3).astype(np.float32)
    keep = np.ones(len(mesh.triangles), bool)
    keep[leaf] = False
    objects = np.concatenate([mesh.object_ids[keep], np.repeat(mesh.object_ids[leaf][::2], len(ring))])
    order = np.argsort(objects, kind="stable")
    tris = np.concatenate([mesh.triangles[keep], fans])[order]
    materials = np.concatenate([mesh.material_ids[keep], np.full(len(fans), LEAF, np.int32)])[order]
    normals = np.concatenate([mesh.vertex_normals()[keep], flat_normals(fans)])[order]
    objects = objects[order]
    ranges = np.searchsorted(objects, np.arange(mesh.n_objects + 1))
    solid = tuple(dataclasses.replace(m, outline="card") for m in mesh.materials)
    return Mesh(tris, materials, objects, bounding_spheres(tris, ranges), solid, normals=normals,
                uvs=np.zeros((len(tris), 3, 2), np.float32))


def trace_rows(rounds: int) -> None:
    from forestcl import Renderer
    from forestcl.app.recipe import Recipe, recipe_parser
    recipe = Recipe.from_args(recipe_parser().parse_args([]))
    forest = recipe.make_forest()
    meshes = {"cards, outline in the kernel": recipe.make_scene(forest).mesh}
    meshes["fans, real leaf geometry"] = fanned(meshes["cards, outline in the kernel"])
    scenes, renderers = {}, {}
    for name, mesh in meshes.items():
        scenes[name] = recipe.make_scene(forest)
        scenes[name].mesh = mesh
        renderers[name] = Renderer()
        renderers[name].render(scenes[name])        # builds first, outside the timings
    seconds = {name: [] for name in meshes}
    rays = {}
    for _ in range(rounds):
        for name in meshes:
            _, stats = renderers[name].render(scenes[name], stats=True)
            seconds[name].append(stats["render"])
            rays[name] = stats["rays"]
    print(f"the default scene, {rounds} rounds, medians")
    print("| leaves as | triangles | Mesh | render | Mrays/s |")
    print("|---|---|---|---|---|")
    for name, mesh in meshes.items():
        nbytes = sum(a.nbytes for a in (mesh.triangles, mesh.material_ids, mesh.object_ids,
                                        mesh.spheres, mesh.normals, mesh.uvs))
        s = statistics.median(seconds[name])
        print(f"| {name} | {len(mesh.triangles):,} | {nbytes / 1e6:.0f} MB | {s:.2f} s | "
              f"{rays[name] / s / 1e6:.2f} |")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", type=int, default=1000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--compare", help="a checkout of the code to compare the mesh with")
    args = ap.parse_args(argv)
    mesh_rows(args.trees, args.rounds, args.compare)
    trace_rows(args.rounds)


if __name__ == "__main__":
    main()
