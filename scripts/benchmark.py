#!/usr/bin/env python3
"""forestcl's ray tracer against its baselines, side by side in one run.

Every engine traces the same rays through the same triangles: the camera's primary rays
(one per pixel) and, from each primary hit that faces the sun, one shadow ray toward it.
Rates are primary plus shadow rays per second of tracing, acceleration build excluded
(reported apart), best of --repeats.

  reference forest (100 trees, 1280x720, one sun):
      Embree (embreex, one thread), forestcl bvh on 1 and on 2 compute units
  small forest (10 trees): forestcl bvh against the paper's bounding spheres, one compute unit

Each measurement runs in a child process of its own: PoCL 3 schedules a sub-device's work
on all of its threads, so the child also caps PoCL's thread pool (POCL_MAX_PTHREAD_COUNT)
at the compute units it measures. A configuration is one row of --csv/--markdown output,
so sweeps over work-group sizes or compute units are more rows of the same table.

  python scripts/benchmark.py            # the figures, about a minute on two cores
  python scripts/benchmark.py --quick    # small scenes, a few seconds
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

SUN = (0.55, -0.64, -0.54)     # the default sun's direction of travel


@dataclass(frozen=True)
class Config:
    """One measurement: an engine on one scene's rays."""

    scene: str
    engine: str                       # "forestcl" or "embree"
    accel: str = "bvh"
    compute_units: int = 1
    work_group_size: int | None = 64


def forest_mesh(n_trees: int, seed: int):
    from forestcl.forest import Forest
    side = 20.0 * n_trees ** 0.5      # the same density of trees at every size
    return Forest.generate(n_trees, bounds=((0.0, 0.0), (side, side)), seed=seed).to_mesh()


def camera_rays(scene) -> tuple[np.ndarray, np.ndarray]:
    """The render kernel's primary rays: through pixel centres, row by row."""
    w, h = scene.width, scene.height
    forward, right, up = scene.camera.basis(w, h)
    sx = 2 * (np.arange(w) + 0.5) / w - 1
    sy = 1 - 2 * (np.arange(h) + 0.5) / h
    d = forward + sx[None, :, None] * right + sy[:, None, None] * up
    d = (d / np.linalg.norm(d, axis=2, keepdims=True)).reshape(-1, 3)
    o = np.broadcast_to(np.asarray(scene.camera.position), d.shape)
    return np.ascontiguousarray(o, np.float32), np.ascontiguousarray(d, np.float32)


def shadow_rays(triangles, origins, directions, t, prim):
    """From every primary hit whose two-sided normal faces the sun, a ray toward the sun,
    started off the surface by a distance that grows with the hit point's magnitude."""
    hit = prim >= 0
    v = triangles[prim[hit]].astype(np.float64)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = directions[hit].astype(np.float64)
    n[(n * d).sum(axis=1) > 0] *= -1
    p = origins[hit] + t[hit, None] * d
    to_sun = -np.asarray(SUN) / np.linalg.norm(SUN)
    lit = n @ to_sun > 0
    p = p + n * 1e-4 * np.maximum(1.0, np.abs(p).max(axis=1, keepdims=True))
    o = p[lit].astype(np.float32)
    return o, np.ascontiguousarray(np.broadcast_to(to_sun, o.shape), np.float32)


def prepare_scene(name: str, n_trees: int, width: int, height: int, seed: int, folder: Path) -> dict:
    """Make the scene's triangles and rays and store them for the children."""
    from forestcl import Renderer, Scene, SunLight
    mesh = forest_mesh(n_trees, seed)
    scene = Scene(mesh, lights=[SunLight(SUN)], width=width, height=height)
    po, pd = camera_rays(scene)
    t, prim = Renderer().intersect(mesh.triangles, po, pd)
    so, sd = shadow_rays(mesh.triangles, po, pd, t, prim)
    path = folder / f"{name}.npz"
    np.savez(path, triangles=mesh.triangles, primary_o=po, primary_d=pd, shadow_o=so, shadow_d=sd)
    return {"scene": name, "trees": n_trees, "triangles": len(mesh.triangles),
            "width": width, "height": height, "primary_rays": len(po), "shadow_rays": len(so),
            "path": str(path)}


def best_of(repeats: int, run, budget_s: float = 5.0) -> float:
    """The fastest of up to `repeats` runs; slow runs stop repeating once `budget_s` is spent."""
    best, spent = float("inf"), 0.0
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        elapsed = time.perf_counter() - start
        best, spent = min(best, elapsed), spent + elapsed
        if spent > budget_s:
            break
    return best


def measure(config: Config, rays_path: str, repeats: int) -> dict:
    """Runs in the child: build, warm up, then time the primary and the shadow rays."""
    z = np.load(rays_path)
    tris, po, pd, so, sd = (z[k] for k in ("triangles", "primary_o", "primary_d", "shadow_o", "shadow_d"))
    start = time.perf_counter()
    if config.engine == "embree":
        from embreex import rtcore_scene
        from embreex.mesh_construction import TriangleMesh
        scene = rtcore_scene.EmbreeScene()
        TriangleMesh(scene, tris)
        scene.run(po[:1], pd[:1])                       # commits (builds) the scene
        build = time.perf_counter() - start

        def primary():
            scene.run(po, pd)

        def shadow():
            scene.run(so, sd, query="OCCLUDED")
    else:
        from forestcl import Renderer
        renderer = Renderer(compute_units=config.compute_units,
                            work_group_size=config.work_group_size, accel=config.accel)
        prepared = renderer.prepare(tris)
        build = time.perf_counter() - start
        prepared.intersect(po[:1024], pd[:1024])        # compiles the kernels

        def primary():
            prepared.intersect(po, pd)

        def shadow():
            prepared.occluded(so, sd, np.inf)
    cpu = time.process_time()
    wall = time.perf_counter()
    primary_s = best_of(repeats, primary)
    shadow_s = best_of(repeats, shadow)
    threads = (time.process_time() - cpu) / (time.perf_counter() - wall)
    rays = len(po) + len(so)
    return {"build_s": build, "primary_s": primary_s, "shadow_s": shadow_s,
            "mrays_per_s": rays / (primary_s + shadow_s) / 1e6,
            "primary_mrays_per_s": len(po) / primary_s / 1e6,
            "shadow_mrays_per_s": len(so) / shadow_s / 1e6, "cpu_per_wall": threads}


def run_child(config: Config, rays_path: str, repeats: int) -> dict:
    env = dict(os.environ)
    env.pop("PYOPENCL_CTX", None)
    if config.engine == "forestcl":
        env["POCL_MAX_PTHREAD_COUNT"] = str(config.compute_units)
    out = subprocess.run([sys.executable, __file__, "--child", json.dumps(asdict(config)),
                          rays_path, str(repeats)], env=env, check=True, capture_output=True,
                         text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def table(rows: list[dict]) -> str:
    cols = ["scene", "triangles", "width", "height", "engine", "accel", "compute_units",
            "work_group_size", "primary_rays", "shadow_rays", "build_s", "primary_mrays_per_s",
            "shadow_mrays_per_s", "mrays_per_s", "cpu_per_wall"]
    fmt = {float: "{:.3g}".format}

    def cell(v):
        return fmt.get(type(v), str)(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in cols) + " |" for r in rows]
    return "\n".join(lines)


def rate(rows, **match) -> float:
    found = [r for r in rows if all(r.get(k) == v for k, v in match.items())]
    return found[0]["mrays_per_s"] if found else float("nan")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="small scenes and one repeat: seconds")
    p.add_argument("--trees", type=int, default=100, help="trees in the reference forest")
    p.add_argument("--small-trees", type=int, default=10, help="trees in the bvh-vs-spheres forest")
    p.add_argument("--size", default="1280x720", help="reference image size, WxH")
    p.add_argument("--spheres-size", default="320x180", help="bvh-vs-spheres image size, WxH")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--csv", type=Path, help="write the rows as CSV")
    p.add_argument("--markdown", type=Path, help="write the table and figures as markdown")
    args = p.parse_args(argv)
    if args.quick:
        args.trees, args.small_trees, args.size, args.spheres_size, args.repeats = \
            12, 3, "320x180", "96x54", 1
    w, h = map(int, args.size.lower().split("x"))
    sw, sh = map(int, args.spheres_size.lower().split("x"))

    with tempfile.TemporaryDirectory() as folder:
        scenes = [prepare_scene("reference", args.trees, w, h, args.seed, Path(folder)),
                  prepare_scene("small", args.small_trees, sw, sh, args.seed, Path(folder))]
        configs = [Config("reference", "embree", accel="-", compute_units=1, work_group_size=None),
                   Config("reference", "forestcl", compute_units=1),
                   Config("reference", "forestcl", compute_units=2),
                   Config("small", "forestcl", compute_units=1),
                   Config("small", "forestcl", accel="spheres", compute_units=1)]
        info = {s["scene"]: s for s in scenes}
        rows = []
        for config in configs:
            scene = {k: v for k, v in info[config.scene].items() if k != "path"}
            result = run_child(config, info[config.scene]["path"], args.repeats)
            rows.append({**scene, **asdict(config), **result})
            print(f"  {config.scene:9} {config.engine:8} {config.accel:7} cu={config.compute_units}: "
                  f"{result['mrays_per_s']:.3f} Mrays/s", file=sys.stderr)

    embree = rate(rows, scene="reference", engine="embree")
    bvh1 = rate(rows, scene="reference", engine="forestcl", compute_units=1)
    bvh2 = rate(rows, scene="reference", engine="forestcl", compute_units=2)
    small = rate(rows, scene="small", accel="bvh")
    spheres = rate(rows, scene="small", accel="spheres")
    ref, sm = info["reference"], info["small"]
    figures = "\n".join([
        f"- bvh, 1 compute unit / Embree, 1 thread ({ref['trees']} trees, {ref['triangles']:,} "
        f"triangles, {ref['width']}x{ref['height']}, one sun): {bvh1:.2f} / {embree:.2f} "
        f"Mrays/s = {bvh1 / embree:.2f} (target >= 0.5)",
        f"- bvh / spheres ({sm['trees']} trees, {sm['triangles']:,} triangles, "
        f"{sm['width']}x{sm['height']}): {small:.2f} / {spheres:.4f} Mrays/s = "
        f"{small / spheres:.0f}x (target >= 100x)",
        f"- 2 / 1 compute units (bvh, reference): {bvh2:.2f} / {bvh1:.2f} Mrays/s = "
        f"{bvh2 / bvh1:.2f}x (target >= 1.8x)"])
    report = f"{table(rows)}\n\n{figures}\n"
    print(report)
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    if args.markdown:
        args.markdown.write_text(f"command: python scripts/benchmark.py {' '.join(argv or sys.argv[1:])}\n\n"
                                 + report)


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        print(json.dumps(measure(Config(**json.loads(sys.argv[2])), sys.argv[3], int(sys.argv[4]))))
    else:
        main()
