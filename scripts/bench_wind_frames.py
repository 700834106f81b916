"""Frames of a forest in the wind against turntable frames: what refitting the BVH (Accel.refit)
costs and saves against building it afresh, and how fast a refit traces.

    python scripts/bench_wind_frames.py [--rounds 5] [--trees 20] [--size 320x180]
        [--speed 10] [--gales 10,25] [--instanced 1000] [--landscape 100000]
        [--skip frames,rays,instanced]

1. frames: the forest (`Forest.generate(TREES)`) at SIZE, three renderers side by side, one
   frame each per round, alternating: a turntable frame (the still forest, the camera turned:
   the render alone), a wind frame (pose + refit + render) and a wind frame built afresh
   (pose + build + render, `Renderer(refit=False)`); medians of each part.
2. rays: over 12 frames at 24 fps, 10 s into winds of 10 and 25 m/s (--gales), each posed
   frame traced by a refit and by a fresh build, alternately: the rays per second of each and
   the refit's SAH cost over its build's.
3. instanced: `Forest.generate(INSTANCED, prototypes=64)` on the command line's default
   bounds for as many trees, a still frame (camera turned) against a wind frame (pose +
   refit + render), alternating.
4. landscape: one wind frame of LANDSCAPE instanced trees (the first, posed and built, then
   one refit), where asked with --landscape.

The first frame of each renderer (the program's build, the still BVH) is made untimed.
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import forestcl
from forestcl import Renderer, Scene
from forestcl.app.recipe import default_bounds
from forestcl.trace.scene import Camera

TARGET_FRAME = 1.3        # a wind frame's time over a turntable frame's, the default forest
TARGET_INSTANCED = 1.5    # the same for 1,000 instanced trees
TARGET_RAYS = 0.9         # a refit's rays per second over a fresh build's, at least
TARGET_LANDSCAPE = 30.0   # seconds, a frame of 100,000 instanced trees


def turned(camera: Camera, degrees: float) -> Camera:
    """The camera carried round its look_at about the vertical."""
    a = math.radians(degrees)
    (x, y, z), (cx, _, cz) = camera.position, camera.look_at
    dx, dz = x - cx, z - cz
    position = (cx + dx * math.cos(a) + dz * math.sin(a), y, cz - dx * math.sin(a) + dz * math.cos(a))
    return Camera(position, camera.look_at, camera.up, camera.fov_deg)


def timed(fn):
    start = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - start


def medians(rows: list[dict]) -> dict:
    return {k: statistics.median(r[k] for r in rows) for k in rows[0]}


def frame(renderer: Renderer, scene: Scene, pose=None) -> dict:
    """One frame's seconds: the pose (where `pose` makes the mesh), the accel's build or
    refit and the render, and the whole."""
    start = time.perf_counter()
    seconds = {"pose": 0.0}
    if pose is not None:
        scene.mesh, seconds["pose"] = timed(pose)
    _, stats = renderer.render(scene, stats=True)
    seconds["accel"] = stats["acceleration build"]
    seconds["render"] = stats["render"]
    seconds["frame"] = time.perf_counter() - start
    return seconds


def side_by_side(sides: dict, rounds: int) -> dict:
    """Each side's frame(k), `rounds` times, alternating; medians."""
    rows = {name: [] for name in sides}
    for k in range(1, rounds + 1):
        for name, run in sides.items():
            rows[name].append(run(k))
    return {name: medians(r) for name, r in rows.items()}


def against_still(renderers: dict, scenes: dict, forest, wind, still: str, rounds: int) -> dict:
    """side_by_side of the renderers' frames, the camera turned 3 degrees a frame: `still`'s of
    its scene's mesh as it is, the others' of the forest posed at frame k / 24 s."""
    camera = scenes[still].camera

    def run(name, k):
        scenes[name].camera = turned(camera, 3.0 * k)
        pose = None if name == still else (lambda: forest.posed(wind, k / 24))
        return frame(renderers[name], scenes[name], pose)

    return side_by_side({name: (lambda k, name=name: run(name, k)) for name in renderers}, rounds)


def report(results: dict, baseline: str) -> None:
    base = results[baseline]["frame"]
    for name, m in results.items():
        parts = ", ".join(f"{k} {1e3 * v:.0f}" for k, v in m.items() if k != "frame")
        print(f"  {name}: {1e3 * m['frame']:.0f} ms ({parts}), {m['frame'] / base:.2f} x {baseline}")


def frames(args, width: int, height: int) -> None:
    forest = forestcl.Forest.generate(args.trees)
    wind = forestcl.Wind(args.speed)
    # The still mesh the poses sway from (and the rig, made once), as a renderer meets it
    # behind the front ends: a frame's structure is then the accel's by identity.
    still = forest.posed(forestcl.Wind(0.0))
    scenes = {name: Scene(still, width=width, height=height) for name in ("turntable", "wind", "rebuild")}
    renderers = {"turntable": Renderer(), "wind": Renderer(), "rebuild": Renderer(refit=False)}
    for name, r in renderers.items():
        r.render(scenes[name])
        if name != "turntable":       # holding a posed frame, as in an animation
            scenes[name].mesh = forest.posed(wind, 0.0)
            r.render(scenes[name])

    results = against_still(renderers, scenes, forest, wind, "turntable", args.rounds)
    print(f"1. {args.trees} trees, {len(still.triangles):,} triangles, {width}x{height}, wind "
          f"{args.speed:g} m/s; {args.rounds} rounds alternating, medians (ms)")
    report(results, "turntable")
    ratio = results["wind"]["frame"] / results["turntable"]["frame"]
    print(f"  target: wind frame <= {TARGET_FRAME} x turntable: {'met' if ratio <= TARGET_FRAME else 'not met'}")


def rays(args, width: int, height: int) -> None:
    forest = forestcl.Forest.generate(args.trees)
    refit, fresh = Renderer(), Renderer(refit=False)
    print(f"2. rays per second, refit against a fresh build of each posed frame, {width}x{height}; "
          f"12 frames at 24 fps from 10 s, alternating; medians")
    for speed in args.gales:
        wind = forestcl.Wind(speed)
        scene = Scene(forest.to_mesh(), width=width, height=height)
        refit.render(scene)                  # built on the still forest, then refit
        ratios, costs, per_second = [], [], {"refit": [], "fresh": []}
        for k in range(12):
            scene.mesh = forest.posed(wind, 10.0 + k / 24)
            got = {}
            for name, r in (("refit", refit), ("fresh", fresh)) if k % 2 else (("fresh", fresh), ("refit", refit)):
                _, stats = r.render(scene, stats=True)
                got[name] = stats["rays"] / stats["render"]
                if name == "refit":
                    costs.append(stats["refit cost"])
            for name in got:
                per_second[name].append(got[name])
            ratios.append(got["refit"] / got["fresh"])
        r_refit, r_fresh = (statistics.median(per_second[n]) for n in ("refit", "fresh"))
        ratio = statistics.median(ratios)
        print(f"  {speed:g} m/s: refit {r_refit / 1e6:.2f} M rays/s, fresh build {r_fresh / 1e6:.2f} "
              f"M rays/s, refit / fresh {ratio:.3f} (frames {min(ratios):.3f} to {max(ratios):.3f}); "
              f"SAH cost over the still build's {min(costs):.3f} to {max(costs):.3f}; target >= "
              f"{TARGET_RAYS}: {'met' if ratio >= TARGET_RAYS else 'not met'}")


def instanced(args, width: int, height: int) -> None:
    n = args.instanced
    forest = forestcl.Forest.generate(n, bounds=default_bounds(n), prototypes=64)
    wind = forestcl.Wind(args.speed)
    still = forest.posed(forestcl.Wind(0.0))      # as in frames()
    scenes = {"still": Scene(still, width=width, height=height)}
    scenes["wind"] = Scene(still, width=width, height=height)
    renderers = {"still": Renderer(), "wind": Renderer()}
    renderers["still"].render(scenes["still"])
    scenes["wind"].mesh = forest.posed(wind, 0.0)   # the posed variants' structure
    renderers["wind"].render(scenes["wind"])

    results = against_still(renderers, scenes, forest, wind, "still", args.rounds)
    posed = scenes["wind"].mesh.geometry
    print(f"3. {n:,} instanced trees of 64 prototypes ({len(posed.prototypes)} posed variants, "
          f"{sum(len(p.triangles) for p in posed.prototypes):,} prototype triangles), {width}x{height}, "
          f"wind {args.speed:g} m/s; {args.rounds} rounds alternating, medians (ms)")
    report(results, "still")
    ratio = results["wind"]["frame"] / results["still"]["frame"]
    print(f"  target: wind frame <= {TARGET_INSTANCED} x still: {'met' if ratio <= TARGET_INSTANCED else 'not met'}")


def landscape(args, width: int, height: int) -> None:
    n = args.landscape
    wind = forestcl.Wind(args.speed)
    forest, made = timed(lambda: forestcl.Forest.generate(n, bounds=default_bounds(n), prototypes=64))
    renderer = Renderer()
    scene = Scene(forest.to_mesh(), width=width, height=height)
    print(f"4. {n:,} instanced trees of 64 prototypes, {width}x{height}, wind {args.speed:g} m/s "
          f"(the forest made in {made:.1f} s)")
    first = frame(renderer, scene, lambda: forest.posed(wind, 0.0))
    later = frame(renderer, scene, lambda: forest.posed(wind, 1 / 24))
    for name, m in (("first wind frame (built)", first), ("next wind frame (refit)", later)):
        print(f"  {name}: {m['frame']:.1f} s (pose {m['pose']:.1f}, accel {m['accel']:.1f}, "
              f"render {m['render']:.1f})")
    print(f"  target: a frame <= {TARGET_LANDSCAPE:g} s: {'met' if later['frame'] <= TARGET_LANDSCAPE else 'not met'}")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=5)
    p.add_argument("--trees", type=int, default=20)
    p.add_argument("--size", default="320x180", help="WIDTHxHEIGHT (320x180)")
    p.add_argument("--speed", type=float, default=10.0, help="wind speed, m/s (10)")
    p.add_argument("--instanced", type=int, default=1000, help="trees of part 3 (1000)")
    p.add_argument("--landscape", type=int, default=0, help="trees of part 4 (0: skipped)")
    p.add_argument("--gales", type=lambda v: [float(x) for x in v.split(",")], default=[10.0, 25.0],
                   help="wind speeds of part 2, m/s (10,25)")
    p.add_argument("--skip", default="", help="parts to leave out: frames,rays,instanced")
    args = p.parse_args(argv)
    width, height = (int(v) for v in args.size.split("x"))
    skip = set(filter(None, args.skip.split(",")))
    for name, part in (("frames", frames), ("rays", rays), ("instanced", instanced)):
        if name not in skip:
            part(args, width, height)
    if args.landscape:
        landscape(args, width, height)


if __name__ == "__main__":
    main()
