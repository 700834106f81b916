#!/usr/bin/env python3
"""Hashes of what forestcl makes, to show that a change which should not change behaviour
did not: the pictures of several scenes (through the command line, as a user makes them),
the golden still life, the benchmark's reference picture, and the mesh and BVH bytes of four
configurations (a unique forest, a species mix, prototypes, a terrain) under each builder.

  python scripts/fingerprint.py > before.txt      # on the old commit
  python scripts/fingerprint.py > after.txt       # on the new one
  diff before.txt after.txt                       # nothing: the same bytes

A BVH's bytes are the acceleration structure's device buffers read back, in their order.
"""

from __future__ import annotations

import argparse
import hashlib
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

CHECKOUT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(CHECKOUT))

# Pictures through `forestcl render`: small, but each walks a different part of the kernels.
PICTURES = {
    "default": [],
    "flat accel": ["--accel", "flat"],
    "spheres accel": ["-n", "6", "--accel", "spheres"],
    "sah build": ["--build", "sah"],
    "flat shading, 2 spp": ["--shading", "flat", "--spp", "2"],
    "mountains, daylight, fog": ["-n", "60", "--terrain", "mountains", "--sky", "daylight",
                                 "--bounds=-60,-60,60,60", "--fog", "0.004"],
    "species mix, prototypes, bounces": ["-n", "150", "--preset", "northern:0.6,birch:0.3,oak:0.1",
                                         "--prototypes", "8", "--bounces", "1", "--spp", "2",
                                         "--sky", "daylight"],
    "ground view, sun disc": ["--view", "ground", "--sun-size", "2", "--sun-samples", "4"],
    "tiles 3x2": ["--tiles", "3x2"],
}


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(str(a.dtype).encode() + str(a.shape).encode() + a.tobytes())
    return h.hexdigest()[:20]


def pictures(size: str) -> None:
    from PIL import Image
    w, h = size.split("x")
    with tempfile.TemporaryDirectory() as folder:
        for name, flags in PICTURES.items():
            out = Path(folder) / "p.png"
            r = subprocess.run([sys.executable, "-m", "forestcl", "render", "-o", str(out), "--width", w,
                                "--height", h, *flags], capture_output=True, text=True,
                               env={**__import__("os").environ, "PYTHONPATH": str(CHECKOUT)})
            if r.returncode:
                print(f"picture {name}: failed: {r.stderr.strip().splitlines()[-1:]}")
                continue
            print(f"picture {name}: {digest(np.asarray(Image.open(out)))}")


def geometry() -> None:
    import pyopencl as cl
    from forestcl import Forest, InstancedMesh, Renderer, Terrain

    configs = {
        "unique forest": lambda: Forest.generate(12, bounds=((-30, -30), (30, 30)), seed=3),
        "species mix": lambda: Forest.generate(40, bounds=((-50, -50), (50, 50)), seed=1,
                                               preset="northern:0.6,birch:0.3,oak:0.1"),
        "prototypes": lambda: Forest.generate(300, bounds=((-150, -150), (150, 150)), seed=2,
                                              prototypes=6),
        "terrain": lambda: Forest.generate(30, bounds=((-60, -60), (60, 60)), seed=4,
                                           terrain=Terrain("mountains", bounds=((-60, -60), (60, 60)))),
    }
    renderers = {(accel, build): Renderer(accel=accel, build=build)
                 for accel in ("bvh", "flat") for build in ("ploc", "sah")}
    for name, make in configs.items():
        geometry = make().to_mesh()
        mesh = geometry.flatten() if isinstance(geometry, InstancedMesh) else geometry
        print(f"{name} mesh: {digest(mesh.triangles, mesh.material_ids, mesh.vertex_normals(), mesh.object_ranges())}")
        for (accel, build), r in renderers.items():
            parts = []
            for buffer in r.prepare(geometry).buffers:
                host = np.empty(buffer.size, np.uint8)
                cl.enqueue_copy(r.queue, host, buffer)
                parts.append(host)
            print(f"{name} {accel}/{build} bvh: {digest(*parts)}")


def reference(size: str) -> None:
    import benchmark
    from forestcl import Renderer
    from forestcl.trace.selftest import still_life, still_life_scene
    print(f"golden still life: {digest(Renderer().render(still_life_scene(still_life())))}")
    w, h = (int(v) for v in size.split("x"))
    scene = benchmark.reference_scene((100, 1, w, h))
    for cu in (1, 2):
        print(f"benchmark reference picture, {cu} compute units: "
              f"{digest(Renderer(compute_units=cu).render(scene))}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--size", default="160x90", help="the command-line pictures' size, WxH")
    p.add_argument("--reference-size", default="1280x720", help="the benchmark picture's size")
    args = p.parse_args()
    sys.path.insert(0, str(CHECKOUT / "scripts"))
    reference(args.reference_size)
    geometry()
    pictures(args.size)


if __name__ == "__main__":
    main()
