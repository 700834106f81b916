#!/usr/bin/env python3
"""The device BVH build (PLOC, kernels/build.cl) of the benchmark's reference forest: where its
time goes, kernel by kernel, and this checkout against another one side by side.

    python scripts/bench_build.py [--compute-units 1] [--repeats 5]
    PYTHONPATH=CHECKOUT python scripts/bench_build.py      # the same of another checkout
    python scripts/bench_build.py --compare CHECKOUT [--rounds 5] [--repeats 3]

Without --compare: the median of --repeats builds (PlocBuilder.triangles, its scratch memory
kept from build to build) and each kernel's share of it, from the queue's event profile; what
the kernels do not account for is the host's part (launches, reads, numpy) and the transfers.

--compare: each round runs this checkout and CHECKOUT (its package and its kernels/) in a child
process each, alternating which goes first. A child times the build as scripts/benchmark.py
does (Renderer.prepare of the soup after its BLAS cache is cleared: BLAS, TLAS and upload), the
median of --repeats, in wall and in CPU time (all of the process's threads: a shared host's
wall-clock times wander more), and reports the tree's SAH cost and a fingerprint of its bytes
(bounds, links, blocks, roots), which must agree where the algorithm did not change.
"""

from __future__ import annotations

import argparse
import collections
import hashlib
import json
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve()
sys.path.insert(1, str(HERE.parent))
from in_checkout import json_from  # noqa: E402

TREES, SEED = 100, 1      # scripts/benchmark.py's reference forest


def reference_triangles() -> np.ndarray:
    # As benchmark.forest_mesh, which is not imported: benchmark.py puts its own checkout
    # first on the path, and a --compare child measures another one.
    from forestcl.model.forest import Forest
    side = 20.0 * TREES ** 0.5
    return Forest.generate(TREES, bounds=((0.0, 0.0), (side, side)), seed=SEED).to_mesh().triangles


def kernel_profile(compute_units: int, repeats: int) -> str:
    import pyopencl as cl
    from forestcl import Renderer
    triangles = reference_triangles()
    builder = Renderer(compute_units=compute_units).builder
    builder.queue = cl.CommandQueue(builder.context,
                                    properties=cl.command_queue_properties.PROFILING_ENABLE)
    events = []

    def run(name, n, *args):
        # PlocBuilder._run's launch, keeping its event (and, with it, its arguments to the
        # build's end, as the builder keeps them until the queue runs dry): the profile of
        # any checkout's builder.
        local = builder.local_size
        kernel = builder.kernels[name]
        kernel.set_args(*args)
        events.append((name, cl.enqueue_nd_range_kernel(
            builder.queue, kernel, (max(1, -(-n // local)) * local,), (local,)), args))

    builder._run = run
    walls, kernels = [], collections.defaultdict(list)
    with builder.keeping_scratch():
        builder.triangles(triangles)         # the program's kernels and the scratch memory warm
        for _ in range(repeats):
            events.clear()
            start = time.perf_counter()
            bvh = builder.triangles(triangles)
            walls.append(time.perf_counter() - start)
            spent, launches = collections.Counter(), collections.Counter()
            for name, event, _ in events:
                spent[name] += (event.profile.end - event.profile.start) * 1e-9
                launches[name] += 1
            for name in spent:
                kernels[name].append((spent[name], launches[name]))
    wall = float(np.median(walls))
    n = len(triangles)
    lines = [f"{n:,} triangles, {compute_units} compute unit(s): build {wall:.3f} s, median of "
             f"{repeats} ({min(walls):.3f} .. {max(walls):.3f}), {n / wall / compute_units / 1e6:.2f} "
             f"Mtris/s per unit; SAH cost {bvh.sah_cost():.4f}", "",
             "| kernel | ms | share | launches |", "|---|---|---|---|"]
    total = 0.0
    for name, runs in sorted(kernels.items(), key=lambda kv: -np.median([t for t, _ in kv[1]])):
        t = float(np.median([t for t, _ in runs]))
        total += t
        lines.append(f"| {name} | {t * 1e3:.1f} | {t / wall:.1%} | {runs[0][1]} |")
    lines.append(f"| the host and transfers | {(wall - total) * 1e3:.1f} | {1 - total / wall:.1%} | |")
    return "\n".join(lines)


def timed_build(compute_units: int, repeats: int) -> dict:
    """In the child: the benchmark's build of the reference soup, and the tree's bytes."""
    from forestcl import Renderer
    triangles = reference_triangles()
    renderer = Renderer(compute_units=compute_units)
    renderer.prepare(triangles)         # the program made, buffers and kernels warm
    walls, cpus = [], []
    for _ in range(repeats):
        renderer.blas_cache.clear()
        wall, cpu = time.perf_counter(), time.process_time()
        renderer.prepare(triangles)
        walls.append(time.perf_counter() - wall)
        cpus.append(time.process_time() - cpu)
    bvh = renderer.builder.triangles(triangles)
    digest = hashlib.sha256()
    for array in (bvh.bounds, bvh.children, bvh.blocks.packed, bvh.roots):
        digest.update(np.ascontiguousarray(array).tobytes())
    return {"triangles": len(triangles), "wall": float(np.median(walls)),
            "cpu": float(np.median(cpus)), "sah": bvh.sah_cost(), "bytes": digest.hexdigest()[:16]}


def compare(other: str, compute_units: int, rounds: int, repeats: int) -> str:
    trees = {"this checkout": str(HERE.parents[1]), other: other}
    results = {name: [] for name in trees}
    argv = ["--compute-units", str(compute_units), "--repeats", str(repeats)]
    for r in range(rounds):
        for name in (list(trees) if r % 2 == 0 else list(trees)[::-1]):
            result = json_from(trees[name], str(HERE), argv)
            results[name].append(result)
            print(f"  round {r} {name}: wall {result['wall']:.3f} s, CPU {result['cpu']:.3f} s",
                  file=sys.stderr)
    n = results["this checkout"][0]["triangles"]
    lines = [f"reference forest ({TREES} trees, {n:,} triangles), {compute_units} compute unit(s), "
             f"Renderer.prepare after clearing the BLAS cache, medians of {rounds} alternating "
             f"rounds x {repeats} builds", "",
             "| checkout | wall s | Mtris/s per unit | CPU s | Mtris per CPU second | SAH cost | bytes |",
             "|---|---|---|---|---|---|---|"]
    for name, runs in results.items():
        wall = float(np.median([r["wall"] for r in runs]))
        cpu = float(np.median([r["cpu"] for r in runs]))
        lines.append(f"| {name} | {wall:.3f} | {n / wall / compute_units / 1e6:.2f} | {cpu:.3f} | "
                     f"{n / cpu / 1e6:.2f} | {runs[0]['sah']:.4f} | {runs[0]['bytes']} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--compute-units", type=int, default=1)
    p.add_argument("--repeats", type=int, default=None,
                   help="builds timed in each process (5 for the profile, 3 a child)")
    p.add_argument("--compare", metavar="CHECKOUT", help="this checkout against CHECKOUT")
    p.add_argument("--rounds", type=int, default=5, help="--compare's alternations")
    p.add_argument("--json", action="store_true", help=argparse.SUPPRESS)   # a --compare child
    args = p.parse_args(argv)
    if args.json:
        print(json.dumps(timed_build(args.compute_units, args.repeats or 3)))
    elif args.compare:
        print(compare(str(Path(args.compare).resolve()), args.compute_units, args.rounds,
                      args.repeats or 3))
    else:
        print(kernel_profile(args.compute_units, args.repeats or 5))


if __name__ == "__main__":
    main()
