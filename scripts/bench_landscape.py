"""Benchmark a landscape: 200 trees on a 256 x 256 hills terrain, 1280 x 720, 4 samples per pixel.

    python scripts/bench_landscape.py [--repeat 3] [--out landscape.png]

Prints the median wall time of each stage over the runs (terrain, growth, mesh, BVH build,
render) and of the whole, against the issue's target of 30 s for the whole on the reference
2-core machine. The kernel build happens once, before the runs, and is reported apart.
"""

from __future__ import annotations

import argparse
import statistics
import time

from forestcl import Forest, Renderer, Scene, Terrain, save_png

TARGET_SECONDS = 30.0
BOUNDS = ((-100.0, -100.0), (100.0, 100.0))
STAGES = ("terrain", "growth", "mesh", "BVH build", "render")


def run(renderer: Renderer, args) -> tuple[dict[str, float], object, dict]:
    times = {}
    t = time.perf_counter()
    # The hills preset, its height scaled from the default 80-unit ground to these 200 units.
    terrain = Terrain("hills", bounds=BOUNDS, resolution=256, height=20.0, seed=args.seed)
    times["terrain"] = time.perf_counter() - t
    t = time.perf_counter()
    forest = Forest.generate(args.trees, terrain=terrain, seed=args.seed, max_slope=30.0)
    times["growth"] = time.perf_counter() - t
    t = time.perf_counter()
    mesh = forest.to_mesh()
    scene = Scene(mesh, width=1280, height=720, sky="daylight", spp=args.spp)
    times["mesh"] = time.perf_counter() - t
    image, stats = renderer.render(scene, stats=True)
    times["BVH build"], times["render"] = stats["acceleration build"], stats["render"]
    times["total"] = sum(times.values())
    return times, image, {"triangles": len(mesh.triangles), "rays": stats["rays"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="runs (median reported)")
    ap.add_argument("--trees", type=int, default=200, help="trees (200)")
    ap.add_argument("--spp", type=int, default=4, help="samples per pixel (4)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the terrain and forest (0)")
    ap.add_argument("--out", help="also save the last picture as this PNG")
    args = ap.parse_args()

    t = time.perf_counter()
    renderer = Renderer()
    kernel_build = time.perf_counter() - t
    runs = []
    for _ in range(args.repeat):
        times, image, sizes = run(renderer, args)
        runs.append(times)
    if args.out:
        print(save_png(image, args.out))

    print(f"{args.trees} trees on a 256 x 256 terrain, {sizes['triangles']:,} triangles, "
          f"1280 x 720 at {args.spp} samples per pixel, {sizes['rays']:,} rays; "
          f"{renderer.compute_units} compute units; median of {args.repeat} runs")
    print(f"{'stage':12} {'median s':>9}")
    for stage in (*STAGES, "total"):
        print(f"{stage:12} {statistics.median(r[stage] for r in runs):9.2f}")
    total = statistics.median(r["total"] for r in runs)
    print(f"{'kernel build':12} {kernel_build:9.2f}  (once, not in the total)")
    print(f"target: total under {TARGET_SECONDS:.0f} s: {'yes' if total <= TARGET_SECONDS else 'NO'}")


if __name__ == "__main__":
    main()
