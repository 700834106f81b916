#!/usr/bin/env python3
"""forestcl's ray tracer against its baselines, side by side in one run.

Every engine traces the same rays through the same triangles: the camera's primary rays
(one per pixel) and, from each primary hit that faces the sun, one shadow ray toward it.
Rates are primary plus shadow rays per second of tracing, acceleration build excluded
(reported apart), best of --repeats.

  reference forest (100 trees, 1280x720, one sun):
      Embree (embreex, one thread), forestcl bvh on 1 and on 2 compute units
  small forest (10 trees): forestcl bvh against the paper's bounding spheres, one compute unit
  every other OpenCL implementation installed (Intel's CPU runtime with the `devices` extra, a
      GPU's driver), forestcl bvh on all its compute units, beside PoCL
  the machine: a CPU-bound loop in one process and in one per core, the ceiling for any
      compute-unit speed-up on a shared host
  four scenes of different kinds (SCENES: the reference, a dense forest close up under a
      point light, a landscape with its far field, the ground view; --scenes picks them): per
      scene the rays, forestcl on one compute unit against Embree on one thread (CPU time),
      and the whole picture with equal work (one light, flat shading, no sky light, 1 spp,
      whole leaf cards), forestcl on every compute unit against Mitsuba 3 scalar_rgb's direct
      integrator, and forestcl's picture with its leaves cut out of the cards; --rounds
      rounds of child processes in alternating order, medians, and the rounds' own ratios

Each measurement runs in a child process of its own: PoCL 3 schedules a sub-device's work
on all of its threads, so the child also caps PoCL's thread pool (POCL_MAX_PTHREAD_COUNT)
at the compute units it measures. A configuration is one row of --csv/--markdown output,
so sweeps over work-group sizes or compute units are more rows of the same table.

Sweeps, like the paper's section 4 (render time against threads): compute units 1 ... all,
and work-group sizes 1, 2, 4, ... 256 on all compute units. Writes
benchmark.csv, benchmark.md and benchmark.png (time and speed-up against compute units, time
against work-group size) into --out.

  python scripts/benchmark.py            # the figures, about 15 minutes on two cores
  python scripts/benchmark.py --quick    # small scenes, about a minute
  python scripts/benchmark.py --scenes-only --scenes closeup,ground --rounds 5
                                         # only those scenes' rows and figures
  python scripts/benchmark.py --compare ../old-checkout --rounds 5
                                         # A/B: this checkout against another one and Embree

--compare traces the reference rays with this checkout's forestcl, another checkout's (its
package and its kernels/) and Embree, one compute unit and one thread each, in --rounds
alternations of child processes, and reports the median CPU time of each (a shared host's
wall-clock times wander more than its CPU times do) and each round's rate over Embree's; then
the whole picture of each of --scenes (none with --scenes ''), both checkouts on every compute
unit, in alternations too, as medians and each round's ratio.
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
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

SUN = (0.55, -0.64, -0.54)     # the default sun's direction of travel
# This script measures the checkout it lies in: its forestcl comes first on the path, whatever
# else is installed. A child gets the checkout it measures on PYTHONPATH instead (run_child).
CHECKOUT = Path(__file__).resolve().parents[1]
if (CHECKOUT / "forestcl").is_dir() and "--child" not in sys.argv:
    sys.path.insert(0, str(CHECKOUT))

# The accel and builder names, from the registry the command line and the Renderer use.
from forestcl.trace.registry import BUILDERS, DEFAULT_ACCEL, DEFAULT_BUILDER, check_accel  # noqa: E402

# The bvh-vs-spheres sweep: the default accel against the paper's bounding spheres.
SPHERES_SWEEP = (DEFAULT_ACCEL, check_accel("spheres"))


@dataclass(frozen=True)
class Config:
    """One measurement: an engine on one scene's rays."""

    scene: str
    engine: str                       # "forestcl", "embree" or "mitsuba"
    accel: str = DEFAULT_ACCEL        # a registry.ACCELS name, "-" for another engine
    compute_units: int = 1
    work_group_size: int | None = 64
    device: str = field(default_factory=lambda: default_device())   # a --device name fragment
    build: str = DEFAULT_BUILDER      # forestcl's BVH builder (registry.BUILDERS)
    task: str = "rays"                # "rays": the stored rays; "render": the whole image;
                                      # "outlines": the image with the leaves cut out (forestcl)
    tree: str = ""                    # the checkout whose forestcl traces ("": this one)
    clock: str = "wall"               # "cpu": median CPU times instead of the best wall times


def forest_mesh(n_trees: int, seed: int, spacing: float = 20.0):
    from forestcl.model.forest import Forest
    side = spacing * n_trees ** 0.5   # the same density of trees at every size
    return Forest.generate(n_trees, bounds=((0.0, 0.0), (side, side)), seed=seed).to_mesh()


# The scenes every engine renders (issue 27): each a forest, a camera and one light.
SCENES = {
    "reference": "a forest from the default aerial view, lit by the sun",
    "closeup": "a forest twice as dense seen close up from its edge, lit by a point light",
    "landscape": "hills with a forest of 16 prototypes, the forest round it and the canopy to "
                 "the horizon, lit by the sun",
    "ground": "the reference forest from the ground view, lit by the sun",
}


def bench_scene(kind: str, settings, outlines: bool = False):
    """The scene of `kind` (a SCENES name) as every engine renders it: primary and shadow rays
    only, as the other engines trace them: no sky light, no metering for an exposure; one
    normal per triangle, as Mitsuba is given the triangles; and the leaf cards whole, as
    Mitsuba sees them, unless `outlines`: then the kernels cut the leaves out of the cards, as
    forestcl renders them, where rays go on through the cards' empty parts."""
    from forestcl import Camera, Light, Scene, SunLight, Terrain
    from forestcl.model.forest import Forest
    n_trees, seed, width, height = (int(v) for v in settings)
    sun = SunLight(SUN)
    if kind == "closeup":
        side = 10.0 * n_trees ** 0.5
        mesh = forest_mesh(n_trees, seed, spacing=10.0)
        middle = side / 2
        # From outside the trees' edge at the crowns' height, looking into the wood, the light
        # high over the camera's right shoulder: the near crowns shade the trunks behind them.
        camera = Camera((middle, 11.0, side + 0.28 * side), (middle, 9.0, middle), fov_deg=50.0)
        light = Light((middle + 0.25 * side, 45.0, side + 0.05 * side))
    elif kind == "landscape":
        half = 15.0 * n_trees ** 0.5
        land = Terrain("hills", bounds=((-half, -half), (half, half)), seed=seed)
        mesh = Forest.generate(n_trees, terrain=land, seed=seed, prototypes=min(16, n_trees),
                               surround="forest").to_mesh()
        camera, light = None, sun
    elif kind in ("reference", "ground"):
        mesh = forest_mesh(n_trees, seed)
        camera = Camera.framing(mesh, view="ground", sun=sun) if kind == "ground" else None
        light = sun
    else:
        raise ValueError(f"scene must be one of {', '.join(SCENES)}; got {kind!r}")
    if not outlines:
        mesh = replace(mesh, materials=tuple(replace(m, outline="card") for m in mesh.materials))
    return Scene(mesh, camera=camera, lights=[light], width=width, height=height,
                 sky_samples=0, shading="flat", exposure=0.0)


def scene_options(p) -> None:
    """The options by which the scripts that trace these scenes too (walk_counts.py,
    bench_kernels.py) pick them, as this script's own."""
    p.add_argument("--scenes", default=",".join(SCENES), help="of " + ", ".join(SCENES))
    p.add_argument("--trees", type=int, default=100, help="trees in the reference forest")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--size", default="1280x720", help="image size, WxH")


def scene_settings(args) -> list[int]:
    """bench_scene's settings from scene_options' values."""
    width, height = (int(v) for v in args.size.lower().split("x"))
    return [args.trees, args.seed, width, height]


def scene_triangles(scene) -> np.ndarray:
    """The scene's triangles as one soup: what Embree and Mitsuba are given."""
    mesh = scene.mesh
    return mesh.flatten().triangles if hasattr(mesh, "flatten") else mesh.triangles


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


# A shadow ray toward a point light stops this fraction of the way (shade.cl's SHADOW_REACH).
SHADOW_REACH = 1.0 - 1e-4


def shadow_rays(triangles, origins, directions, t, prim, light):
    """From every primary hit whose two-sided normal faces the light, a ray toward it (the
    sun's direction, or a point light's position, where the ray stops just short of it),
    started off the surface by a distance that grows with the hit point's magnitude.
    Returns origins, unit directions and each ray's t_max (inf toward the sun)."""
    hit = prim >= 0
    v = triangles[prim[hit]].astype(np.float64)
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = directions[hit].astype(np.float64)
    n[(n * d).sum(axis=1) > 0] *= -1
    p = origins[hit] + t[hit, None] * d
    p = p + n * 1e-4 * np.maximum(1.0, np.abs(p).max(axis=1, keepdims=True))
    from forestcl import SunLight
    if isinstance(light, SunLight):
        to = np.broadcast_to(light.toward(), p.shape)
        reach = np.full(len(p), np.inf)
    else:
        to = np.asarray(light.position) - p
        reach = np.linalg.norm(to, axis=1)
        to = to / reach[:, None]
        reach *= SHADOW_REACH
    lit = (n * to).sum(axis=1) > 0
    return (np.ascontiguousarray(p[lit], np.float32), np.ascontiguousarray(to[lit], np.float32),
            np.ascontiguousarray(reach[lit], np.float32))


def packet_order(width: int, height: int, packet: int) -> np.ndarray:
    """The pixels (row by row) in the order the render kernel's packets trace them: blocks four
    wide and packet / 4 high, left to right, then down (pixel order where they do not fit)."""
    rows = packet // 4
    if width % 4 or height % rows:
        return np.arange(width * height)
    blocks = np.arange(width * height).reshape(height // rows, rows, width // 4, 4)
    return blocks.transpose(0, 2, 1, 3).reshape(-1)


def prepare_scene(name: str, kind: str, n_trees: int, width: int, height: int, seed: int,
                  folder: Path) -> dict:
    """Make the scene's triangles and rays and store them for the children."""
    from forestcl import Renderer
    settings = [n_trees, seed, width, height]
    scene = bench_scene(kind, settings)
    triangles = scene_triangles(scene)
    po, pd = camera_rays(scene)
    t, prim = Renderer().intersect(triangles, po, pd)
    so, sd, st = shadow_rays(triangles, po, pd, t, prim, scene.lights[0])
    path = folder / f"{name}.npz"
    np.savez(path, triangles=triangles, primary_o=po, primary_d=pd, shadow_o=so, shadow_d=sd,
             shadow_t=st, kind=np.array(kind), settings=np.array(settings))
    return {"scene": name, "trees": n_trees, "triangles": len(triangles),
            "width": width, "height": height, "primary_rays": len(po), "shadow_rays": len(so),
            "path": str(path)}


def best_of(repeats: int, run, budget_s: float = 5.0, clock=time.perf_counter) -> float:
    """The fastest of up to `repeats` runs; slow runs stop repeating once `budget_s` is spent."""
    best, spent = float("inf"), 0.0
    for _ in range(repeats):
        start = clock()
        run()
        elapsed = clock() - start
        best, spent = min(best, elapsed), spent + elapsed
        if spent > budget_s:
            break
    return best


def median_of(repeats: int, run, clock=time.perf_counter) -> float:
    times = []
    for _ in range(repeats):
        start = clock()
        run()
        times.append(clock() - start)
    return float(np.median(times))


def mitsuba_mesh(triangles, name: str = "forest", bsdf: dict | None = None):
    """A triangle soup (float32 (T, 3, 3)) as a Mitsuba 3 mesh (Mitsuba's default diffuse
    BSDF unless `bsdf` is given). Needs a variant set (mi.set_variant)."""
    import mitsuba as mi
    n = len(triangles)
    props = mi.Properties()
    if bsdf is not None:
        props["bsdf"] = mi.load_dict(bsdf)
    mesh = mi.Mesh(name, vertex_count=3 * n, face_count=n, props=props)
    params = mi.traverse(mesh)
    params["vertex_positions"] = type(params["vertex_positions"])(np.ravel(triangles))
    params["faces"] = type(params["faces"])(np.arange(3 * n, dtype=np.uint32))
    params.update()
    return mesh


def mitsuba_sensor(scene, sample_count: int = 1) -> dict:
    """forestcl's pinhole camera (vertical field of view) and picture for Mitsuba 3: a box
    filter, so that each pixel averages its own rays only, as forestcl's do."""
    import mitsuba as mi
    cam = scene.camera
    return {"type": "perspective", "fov": cam.fov_deg, "fov_axis": "y",
            "to_world": mi.ScalarTransform4f().look_at(origin=cam.position, target=cam.look_at, up=cam.up),
            "film": {"type": "hdrfilm", "width": scene.width, "height": scene.height,
                     "rfilter": {"type": "box"}},
            "sampler": {"type": "independent", "sample_count": sample_count}}


def mitsuba_emitter(scene) -> dict:
    """The scene's one light for Mitsuba 3. A sun is a directional emitter. A point light is
    a point emitter, whose light falls off with the square of the distance, where forestcl's
    does not (the paper's model): its intensity is forestcl's times the squared distance to
    where the camera looks, so that the two agree there. Either way one shadow ray per hit,
    toward the sun or ending at the point."""
    from forestcl import SunLight
    light = scene.lights[0]
    if isinstance(light, SunLight):
        return {"type": "directional", "direction": list(light.direction)}
    r2 = float(np.sum(np.subtract(light.position, scene.camera.look_at) ** 2))
    return {"type": "point", "position": list(light.position),
            "intensity": {"type": "rgb", "value": [light.intensity * c * r2 for c in light.color]}}


def mitsuba_scene(scene):
    """The same triangles, camera and light for Mitsuba 3 (scalar_rgb): a diffuse mesh, the
    light's emitter, the direct integrator with one emitter sample and no BSDF samples,
    one sample per pixel: a primary and a shadow ray per pixel, as forestcl's render."""
    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    return {
        "type": "scene",
        "integrator": {"type": "direct", "emitter_samples": 1, "bsdf_samples": 0},
        "sensor": mitsuba_sensor(scene),
        "light": mitsuba_emitter(scene),
        "forest": mitsuba_mesh(scene_triangles(scene)),
    }


def measure_render(config: Config, kind: str, settings, repeats: int) -> dict:
    """The whole image of a scene of `kind`: the scene load (its acceleration build) once,
    then the median of `repeats` renders."""
    scene = bench_scene(kind, settings, outlines=config.task == "outlines")
    start = time.perf_counter()
    if config.engine == "mitsuba":
        import mitsuba as mi
        loaded = mi.load_dict(mitsuba_scene(scene))
        build = time.perf_counter() - start

        def render():
            mi.render(loaded, spp=1)
    else:
        from forestcl import Renderer
        renderer = Renderer(device=config.device, compute_units=config.compute_units,
                            work_group_size=config.work_group_size, accel=config.accel,
                            build=config.build)
        renderer.render(scene)
        build = time.perf_counter() - start

        def render():
            renderer.render(scene)
    render()
    return {"build_s": build, "render_s": median_of(repeats, render)}


def measure(config: Config, rays_path: str, repeats: int) -> dict:
    """Runs in the child: build, warm up, then time the primary and the shadow rays."""
    z = np.load(rays_path)
    if config.task in ("render", "outlines"):
        return measure_render(config, str(z["kind"]), z["settings"], repeats)
    tris, po, pd, so, sd, st = (z[k] for k in ("triangles", "primary_o", "primary_d", "shadow_o",
                                               "shadow_d", "shadow_t"))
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
            scene.run(so, sd, dists=st, query="OCCLUDED")
    else:
        from forestcl import Renderer
        renderer = Renderer(device=config.device, compute_units=config.compute_units,
                            work_group_size=config.work_group_size, accel=config.accel,
                            build=config.build)
        renderer.builder                      # the builder's program, made once per renderer
        prepared = renderer.prepare(tris)     # the first build: buffers and kernels warm up

        def rebuild():
            renderer.blas_cache.clear()
            renderer.prepare(tris)

        build = median_of(repeats, rebuild)

        def primary():
            prepared.intersect(po, pd)

        # The camera rays in the render kernel's packets: blocks four pixels wide (eight
        # pixels a packet in a --compare checkout from before packet_width).
        width, height = (int(v) for v in z["settings"][2:])
        block = packet_order(width, height, getattr(renderer, "packet_width", 8))
        bo, bd = po[block], pd[block]

        def packets():
            prepared.intersect(bo, bd, coherent=True)

        def shadow():
            prepared.occluded(so, sd, st)

        # PoCL compiles a kernel for each launch shape the first time it sees it: run the
        # launches once, untimed, with the shapes that will be timed.
        primary()
        packets()
        shadow()
    cpu = time.process_time()
    wall = time.perf_counter()
    timed = {"primary": primary, "shadow": shadow}
    if config.engine != "embree":
        timed["packets"] = packets
    if config.clock == "cpu":
        seconds = {k: median_of(repeats, f, time.process_time) for k, f in timed.items()}
    else:
        seconds = {k: best_of(repeats, f) for k, f in timed.items()}
    primary_s, shadow_s = seconds["primary"], seconds["shadow"]
    threads = (time.process_time() - cpu) / (time.perf_counter() - wall)
    rays = len(po) + len(so)
    out = {"build_s": build, "primary_s": primary_s, "shadow_s": shadow_s,
           "mrays_per_s": rays / (primary_s + shadow_s) / 1e6,
           "primary_mrays_per_s": len(po) / primary_s / 1e6,
           "shadow_mrays_per_s": len(so) / shadow_s / 1e6, "cpu_per_wall": threads}
    if "packets" in seconds:
        out["packets_mrays_per_s"] = rays / (seconds["packets"] + shadow_s) / 1e6
    return out


def run_child(config: Config, rays_path: str, repeats: int) -> dict:
    env = dict(os.environ)
    env.pop("PYOPENCL_CTX", None)
    # The child imports forestcl from the checkout it measures, and that checkout's kernels.
    tree = Path(config.tree).resolve() if config.tree else CHECKOUT
    if (tree / "forestcl").is_dir():
        env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(tree), env.get("PYTHONPATH")]))
        env["FORESTCL_KERNEL_DIR"] = str(tree / "kernels")
    if config.engine == "forestcl" and config.device == "pocl":
        env["POCL_MAX_PTHREAD_COUNT"] = str(config.compute_units)
    out = subprocess.run([sys.executable, __file__, "--child", json.dumps(asdict(config)),
                          rays_path, str(repeats)], env=env, check=True, capture_output=True,
                         text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


COLUMNS = ["scene", "triangles", "width", "height", "engine", "device", "accel", "build",
           "compute_units", "work_group_size", "primary_rays", "shadow_rays", "build_s",
           "task", "mtris_per_s_per_core", "sah_cost", "render_s", "time_s",
           "primary_mrays_per_s", "shadow_mrays_per_s", "mrays_per_s", "speedup_vs_1cu",
           "cpu_per_wall"]


def table(rows: list[dict]) -> str:
    def cell(v):
        if v is None:
            return "runtime"
        return f"{v:.3g}" if isinstance(v, float) else str(v)

    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(cell(r.get(c, "")) for c in COLUMNS) + " |" for r in rows]
    return "\n".join(lines)


def sah_costs(rays_path: str) -> dict:
    """The SAH cost of each builder's tree (registry.BUILDERS) over the reference forest's
    triangles."""
    from forestcl import Renderer
    triangles = np.load(rays_path)["triangles"]
    return {name: Renderer(build=name).builder.triangles(triangles).sah_cost() for name in BUILDERS}


def build_figures(rows: list[dict], costs: dict, all_cu: int) -> str:
    def row(**match):
        found = [r for r in rows if all(r.get(k) == v for k, v in match.items())]
        return found[0] if found else None

    ploc1, ploc_all = (row(sweep="compute_units", compute_units=n) for n in (1, all_cu))
    sah1 = row(sweep="builds", compute_units=1)
    embree = row(sweep="baseline")
    lines = [f"- build, PLOC on PoCL: {ploc1['mtris_per_s_per_core']:.2f} Mtris/s on 1 compute "
             f"unit, {ploc_all['mtris_per_s_per_core']:.2f} per core on {all_cu} "
             f"({ploc_all['build_s']:.2f} s); numpy SAH {sah1['mtris_per_s_per_core']:.2f} Mtris/s "
             f"({sah1['build_s']:.2f} s); target >= 2 per core"
             + (f"; Embree's build {embree['build_s']:.2f} s" if embree else ""),
             f"- SAH cost PLOC / numpy SAH: {costs['ploc']:.2f} / {costs['sah']:.2f} = "
             f"{costs['ploc'] / costs['sah']:.3f} (target <= 1.10); rays/s through them, 1 compute "
             f"unit: {ploc1['mrays_per_s']:.2f} / {sah1['mrays_per_s']:.2f} = "
             f"{ploc1['mrays_per_s'] / sah1['mrays_per_s']:.2f} (target >= 0.9)"]
    ours, mitsuba = row(sweep="render", engine="forestcl"), row(sweep="render", engine="mitsuba")
    if mitsuba:
        lines.append(f"- the whole picture, forestcl on {all_cu} compute units / Mitsuba 3 "
                     f"(scalar_rgb, direct, 1 spp): {ours['render_s']:.3f} / "
                     f"{mitsuba['render_s']:.3f} s = {ours['render_s'] / mitsuba['render_s']:.2f} "
                     f"(target <= 1.0); scene load with the build: forestcl {ours['build_s']:.2f} s, "
                     f"Mitsuba {mitsuba['build_s']:.2f} s")
    return "\n".join(lines)


def rate(rows, **match) -> float:
    found = [r for r in rows if all(r.get(k) == v for k, v in match.items())]
    return found[0]["mrays_per_s"] if found else float("nan")


def plot(rows: list[dict], path: Path) -> None:
    """Time and speed-up against compute units; time against work-group size (the paper's
    Table 4.1 and Fig. 4.1, for OpenCL)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_cu, ax_wg) = plt.subplots(1, 2, figsize=(11, 4.2))
    cu = sorted((r for r in rows if r["sweep"] == "compute_units"), key=lambda r: r["compute_units"])
    x = [r["compute_units"] for r in cu]
    ax_cu.plot(x, [1000 * r["time_s"] for r in cu], "o-", color="tab:green", label="time")
    ax_cu.set_xlabel("compute units")
    ax_cu.set_ylabel("primary + shadow rays, ms")
    ax_cu.set_xticks(x)
    speed = ax_cu.twinx()
    speed.plot(x, [r["speedup_vs_1cu"] for r in cu], "s--", color="tab:blue", label="speed-up")
    speed.plot(x, x, ":", color="grey", label="linear")
    speed.set_ylabel("speed-up over one compute unit")
    ax_cu.set_title("bvh, reference forest")
    ax_cu.legend(loc="upper center")
    speed.legend(loc="center right")

    wg = [r for r in rows if r["sweep"] == "work_group_size"]
    sized = sorted(wg, key=lambda r: r["work_group_size"])
    ax_wg.semilogx([r["work_group_size"] for r in sized], [1000 * r["time_s"] for r in sized],
                   "o-", base=2, color="tab:green")
    ax_wg.set_xlabel("work-group size")
    ax_wg.set_ylabel("primary + shadow rays, ms")
    ax_wg.set_title(f"bvh, {wg[0]['compute_units'] if wg else ''} compute units")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def machine_scaling(workers: int, loops: int = 15_000_000) -> float:
    """How much more CPU-bound work `workers` processes do at once than one process alone.

    The ceiling for any compute-unit speed-up on this machine: a shared host whose cores are
    busy elsewhere gives less than `workers`.
    """
    spin = f"s = 0\nfor i in range({loops}): s += i"

    def wall(n: int) -> float:
        start = time.perf_counter()
        for proc in [subprocess.Popen([sys.executable, "-c", spin]) for _ in range(n)]:
            proc.wait()
        return time.perf_counter() - start

    return workers * min(wall(1) for _ in range(2)) / min(wall(workers) for _ in range(2))


def device_name(d) -> str:
    """The --device name fragment of device d."""
    platform = d.platform.name
    if "Portable Computing Language" in platform:
        return "pocl"
    return "intel" if "Intel" in platform else f"{d.platform.vendor.split()[0]}"


def default_device() -> str:
    """The name fragment of a plain run's device: PoCL's, where its compiler works here."""
    from forestcl.trace.device import choose_device
    return device_name(choose_device())


def other_implementations() -> list[str]:
    """Name fragments of the OpenCL devices other than the default and Oclgrind that compile
    here, one per device."""
    from forestcl.trace.device import all_devices, compiles
    return [device_name(d) for _, _, d in all_devices()
            if device_name(d) != default_device() and "Oclgrind" not in d.platform.name
            and compiles(d)]


def device_compute_units() -> int:
    from forestcl.trace.device import choose_device
    return choose_device().max_compute_units


def compare(args, w: int, h: int) -> None:
    """--compare: this checkout, another one and Embree on the reference rays, one compute unit
    and one thread each, CPU time, in alternating rounds. Without embreex (the `bench` extra)
    the rates are over the other checkout's."""
    other = Path(args.compare).resolve()
    plan = [("this checkout", Config("reference", "forestcl", clock="cpu")),
            (str(other), Config("reference", "forestcl", tree=str(other), clock="cpu"))]
    try:
        import embreex  # noqa: F401
        plan.insert(0, ("embree", Config("reference", "embree", accel="-", work_group_size=None,
                                         build="-", clock="cpu")))
    except ImportError:
        print("  embreex is not installed (pip install '.[bench]'): no Embree row", file=sys.stderr)
    base, over = ("embree", "Embree") if plan[0][0] == "embree" else (str(other), "that checkout")
    rates = {name: [] for name, _ in plan}
    ratios = {name: [] for name, _ in plan}
    with tempfile.TemporaryDirectory() as folder:
        info = prepare_scene("reference", "reference", args.trees, w, h, args.seed, Path(folder))
        for r in range(args.rounds):
            this_round = {}
            for name, config in (plan if r % 2 == 0 else plan[::-1]):
                result = run_child(config, info["path"], args.repeats)
                this_round[name] = result
                rates[name].append(result)
                print(f"  round {r} {name}: primary {result['primary_mrays_per_s']:.3f}, shadow "
                      f"{result['shadow_mrays_per_s']:.3f}, both {result['mrays_per_s']:.3f} "
                      f"Mrays/s", file=sys.stderr)
            for name in this_round:
                ratios[name].append(this_round[name]["mrays_per_s"] / this_round[base]["mrays_per_s"])
    lines = [f"reference forest ({info['trees']} trees, {info['triangles']:,} triangles, {w}x{h}, "
             f"{info['primary_rays']:,} primary and {info['shadow_rays']:,} shadow rays), one "
             f"compute unit / one thread, CPU time, medians of {args.rounds} rounds x "
             f"{args.repeats} repeats", "",
             f"| engine | primary Mrays/s | shadow Mrays/s | both Mrays/s | / {over} (per round) |",
             "|---|---|---|---|---|"]
    for name, results in rates.items():
        med = {k: float(np.median([x[k] for x in results]))
               for k in ("primary_mrays_per_s", "shadow_mrays_per_s", "mrays_per_s")}
        lines.append(f"| {name} | {med['primary_mrays_per_s']:.3f} | {med['shadow_mrays_per_s']:.3f} "
                     f"| {med['mrays_per_s']:.3f} | {np.median(ratios[name]):.3f} "
                     f"({min(ratios[name]):.3f} .. {max(ratios[name]):.3f}) |")
    print("\n".join(lines))
    names = [name for name in args.scenes.split(",") if name]
    if names:
        print("\n".join(["", *compare_pictures(args, names, other, w, h)]))


def compare_pictures(args, names: list[str], other: Path, w: int, h: int) -> list[str]:
    """--compare's pictures: each scene's whole picture by this checkout and `other`, on every
    compute unit, wall clock, in alternating rounds: a table of medians and per-round ratios."""
    all_cu = device_compute_units()
    checkouts = [("this checkout", ""), (str(other), str(other))]
    times = {(scene, name): [] for scene in names for name, _ in checkouts}
    with tempfile.TemporaryDirectory() as folder:
        infos = [prepare_scene(scene, scene, args.trees, w, h, args.seed, Path(folder)) for scene in names]
        for r in range(args.rounds):
            for info in infos:
                for name, tree in (checkouts if r % 2 == 0 else checkouts[::-1]):
                    config = Config(info["scene"], "forestcl", compute_units=all_cu, task="render", tree=tree)
                    seconds = run_child(config, info["path"], args.repeats)["render_s"]
                    times[info["scene"], name].append(seconds)
                    print(f"  round {r} {info['scene']} {name}: {seconds:.3f} s a picture", file=sys.stderr)
    lines = [f"the whole picture ({w}x{h}, equal work as the scenes' rows), {all_cu} compute units, "
             f"wall clock, medians of {args.rounds} rounds x {args.repeats} repeats", "",
             f"| scene | this checkout, s | {other}, s | this / that (per round) |", "|---|---|---|---|"]
    for scene in names:
        ours, theirs = times[scene, "this checkout"], times[scene, str(other)]
        per_round = [a / b for a, b in zip(ours, theirs)]
        lines.append(f"| {scene} | {np.median(ours):.3f} | {np.median(theirs):.3f} | "
                     f"{np.median(ours) / np.median(theirs):.3f} ({min(per_round):.3f} .. "
                     f"{max(per_round):.3f}) |")
    return lines


def measure_sweeps(plan: list[tuple[str, Config]], info: dict, costs: dict, repeats: int) -> list[dict]:
    """A row per (sweep, config) of `plan`, each measured once in a child process, with its
    speed-up over the same configuration on one compute unit."""
    rows = []
    for sweep, config in plan:
        scene = {k: v for k, v in info[config.scene].items() if k != "path"}
        result = run_child(config, info[config.scene]["path"], repeats)
        if config.task == "render":
            result["time_s"] = result["render_s"]
            said = f"{result['render_s']:.3f} s a picture, {result['build_s']:.2f} s to load"
        else:
            result["time_s"] = result["primary_s"] + result["shadow_s"]
            said = f"{result['mrays_per_s']:.3f} Mrays/s, build {result['build_s']:.2f} s"
        # PLOC builds on every compute unit of the device, numpy's SAH on one core.
        cores = config.compute_units if config.build == "ploc" else 1
        result["mtris_per_s_per_core"] = scene["triangles"] / result["build_s"] / cores / 1e6
        if config.scene == "reference" and config.build in costs:
            result["sah_cost"] = costs[config.build]
        rows.append({"sweep": sweep, **scene, **asdict(config), **result})
        print(f"  {sweep:15} {config.scene:9} {config.engine:8} {config.device:7} {config.accel:7} "
              f"{config.build:4} cu={config.compute_units} wg={config.work_group_size}: {said}",
              file=sys.stderr)

    one_cu = {(r["scene"], r["accel"], r["build"], r["task"], r["work_group_size"]): r["time_s"]
              for r in rows if r["engine"] == "forestcl" and r["compute_units"] == 1}
    for r in rows:
        base = one_cu.get((r["scene"], r["accel"], r["build"], r["task"], r["work_group_size"]))
        ours = r["engine"] == "forestcl" and r["device"] == default_device()
        r["speedup_vs_1cu"] = base / r["time_s"] if base and ours else ""
    return rows


def sweep_figures(rows: list[dict], info: dict, costs: dict, all_cu: int, ceiling) -> str:
    """The sweeps' figures against their targets."""
    embree = rate(rows, sweep="baseline")
    bvh1 = rate(rows, sweep="compute_units", compute_units=1)
    bvh_all = rate(rows, sweep="compute_units", compute_units=all_cu)
    small = rate(rows, sweep="spheres", accel=SPHERES_SWEEP[0])
    spheres = rate(rows, sweep="spheres", accel=SPHERES_SWEEP[1])
    ref, sm = info["reference"], info["small"]
    scale_tris = ref["triangles"] / sm["triangles"]
    scale_rays = (ref["primary_rays"] + ref["shadow_rays"]) / (sm["primary_rays"] + sm["shadow_rays"])
    sphere_s = next(r["time_s"] for r in rows
                    if r["sweep"] == "spheres" and r["accel"] == SPHERES_SWEEP[1])
    figures = "\n".join([
        build_figures(rows, costs, all_cu),
        f"- bvh, 1 compute unit / Embree, 1 thread ({ref['trees']} trees, {ref['triangles']:,} "
        f"triangles, {ref['width']}x{ref['height']}, one sun): {bvh1:.2f} / {embree:.2f} "
        f"Mrays/s = {bvh1 / embree:.2f} (target >= 1.0)",
        f"- bvh / spheres ({sm['trees']} trees, {sm['triangles']:,} triangles, "
        f"{sm['width']}x{sm['height']}): {small:.2f} / {spheres:.4f} Mrays/s = "
        f"{small / spheres:.0f}x (target >= 100x). The spheres scene is {scale_tris:.0f}x smaller "
        f"in triangles and {scale_rays:.0f}x in rays than the reference; brute force grows with "
        f"both, so spheres would need about {sphere_s * scale_tris * scale_rays:,.0f} s there",
        f"- {all_cu} / 1 compute units (bvh, reference): {bvh_all:.2f} / {bvh1:.2f} Mrays/s = "
        f"{bvh_all / bvh1:.2f}x (target >= 1.8x for 2)"])
    for r in rows:
        if r["sweep"] == "implementations":
            ours = bvh_all     # the default device on all compute units, the same work-group size
            figures += (f"\n- {r['device']} / {default_device()}, {all_cu} compute units, "
                        f"work-group size {r['work_group_size']}: {r['mrays_per_s']:.2f} / "
                        f"{ours:.2f} Mrays/s = {r['mrays_per_s'] / ours:.2f}")
    if ceiling:
        figures += (f"\n- the machine itself: {all_cu} busy processes do {ceiling:.2f}x the work of "
                    f"one ({all_cu:.2f}x on idle cores), so {all_cu} compute units reach "
                    f"{bvh_all / bvh1 / ceiling:.0%} of what its cores deliver")
    return figures


def scene_plan(engines: list[str], all_cu: int) -> list[Config]:
    """What is measured on each of the SCENES: rays per second on one compute unit against
    Embree on one thread (CPU time, the steadier measure on a shared host), and the whole
    picture on every compute unit against Mitsuba 3 on every core, and forestcl's picture with
    the leaves cut out of their cards, which Mitsuba does not do."""
    # measure_scenes gives each configuration its scene's name.
    plan = [Config("", "embree", accel="-", work_group_size=None, build="-", clock="cpu")
            for _ in engines if _ == "embree"]
    plan += [Config("", "forestcl", clock="cpu"),
             Config("", "forestcl", compute_units=all_cu, task="render"),
             Config("", "forestcl", compute_units=all_cu, task="outlines")]
    plan += [Config("", "mitsuba", accel="-", work_group_size=None, build="-",
                    compute_units=all_cu, task="render") for _ in engines if _ == "mitsuba"]
    return plan


def measure_scenes(names: list[str], args, w: int, h: int, engines: list[str], all_cu: int,
                   folder: Path, prepared: dict) -> list[dict]:
    """The "scenes" sweep: each scene's plan in --rounds rounds, each configuration in a child
    process of its own, the order reversed every other round; a row per scene and
    configuration holds the medians over the rounds (its per-round results in "rounds").
    `prepared` holds the scenes already stored (prepare_scene), by name."""
    infos = [prepared.get(name) or prepare_scene(name, name, args.trees, w, h, args.seed, folder)
             for name in names]
    plan = scene_plan(engines, all_cu)
    results = {}
    for r in range(args.rounds):
        for info in infos:
            for config in (plan if r % 2 == 0 else plan[::-1]):
                config = replace(config, scene=info["scene"])
                result = run_child(config, info["path"], args.repeats)
                results.setdefault(config, []).append(result)
                said = (f"{result['mrays_per_s']:.3f} Mrays/s" if config.task == "rays"
                        else f"{result['render_s']:.3f} s a picture")
                print(f"  scenes round {r} {config.scene:9} {config.engine:8} {config.task:6} "
                      f"cu={config.compute_units}: {said}", file=sys.stderr)
    rows = []
    for info in infos:
        scene = {k: v for k, v in info.items() if k != "path"}
        for config in plan:
            config = replace(config, scene=info["scene"])
            found = results[config]
            row = {k: float(np.median([x[k] for x in found])) for k in found[0]}
            row["time_s"] = row["primary_s"] + row["shadow_s"] if config.task == "rays" else row["render_s"]
            row["rounds"] = found
            rows.append({"sweep": "scenes", **scene, **asdict(config), **row})
    return rows


def scene_figures(rows: list[dict]) -> str:
    """Per scene: rays against Embree and the picture against Mitsuba, each the ratio of the
    medians, with the range of the rounds' own ratios."""
    def find(scene, **match):
        return next((r for r in rows if r["sweep"] == "scenes" and r["scene"] == scene
                     and all(r[k] == v for k, v in match.items())), None)

    def ratio(ours, theirs, key):
        per_round = [a[key] / b[key] for a, b in zip(ours["rounds"], theirs["rounds"])]
        return (f"{ours[key]:.3f} / {theirs[key]:.3f} = {ours[key] / theirs[key]:.2f} "
                f"(rounds {min(per_round):.2f} .. {max(per_round):.2f})")

    lines = []
    for scene in dict.fromkeys(r["scene"] for r in rows if r["sweep"] == "scenes"):
        rays = find(scene, engine="forestcl", task="rays")
        picture = find(scene, engine="forestcl", task="render")
        cut = find(scene, engine="forestcl", task="outlines")
        embree, mitsuba = find(scene, engine="embree"), find(scene, engine="mitsuba")
        line = (f"- scene {scene} ({SCENES[scene]}; {rays['triangles']:,} triangles, "
                f"{rays['width']}x{rays['height']}, {rays['primary_rays']:,} primary and "
                f"{rays['shadow_rays']:,} shadow rays, {len(rays['rounds'])} rounds): ")
        parts = []
        if embree:
            parts.append("rays, forestcl 1 compute unit / Embree 1 thread, Mrays/s, CPU time: "
                         + ratio(rays, embree, "mrays_per_s") + " (target >= 1.0)")
            per_round = [a["packets_mrays_per_s"] / b["mrays_per_s"]
                         for a, b in zip(rays["rounds"], embree["rounds"])]
            parts.append(f"the same with forestcl's camera rays in packets (Embree's one "
                         f"at a time): {rays['packets_mrays_per_s']:.3f} / {embree['mrays_per_s']:.3f}"
                         f" = {rays['packets_mrays_per_s'] / embree['mrays_per_s']:.2f} (rounds "
                         f"{min(per_round):.2f} .. {max(per_round):.2f})")
        if mitsuba:
            parts.append(f"the whole picture, forestcl {picture['compute_units']} compute units / "
                         f"Mitsuba 3, s: " + ratio(picture, mitsuba, "render_s") + " (target <= 1.0)")
        if not parts:
            parts.append(f"forestcl {rays['mrays_per_s']:.3f} Mrays/s, {picture['render_s']:.3f} "
                         f"s a picture")
        parts.append("forestcl's picture with the leaves cut out / with whole cards, s: "
                     + ratio(cut, picture, "render_s"))
        lines.append(line + "; ".join(parts))
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--quick", action="store_true", help="small scenes, fewer sizes, one repeat: seconds")
    p.add_argument("--trees", type=int, default=100, help="trees in the reference forest")
    p.add_argument("--small-trees", type=int, default=10, help="trees in the bvh-vs-spheres forest")
    p.add_argument("--size", default="1280x720", help="reference image size, WxH")
    p.add_argument("--spheres-size", default="320x180", help="bvh-vs-spheres image size, WxH")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--compare", metavar="CHECKOUT",
                   help="only the A/B tables: this checkout against CHECKOUT and Embree on the "
                        "reference rays, then against CHECKOUT on the pictures of --scenes")
    p.add_argument("--rounds", type=int, default=5,
                   help="--compare's and the scenes' alternations (5; 1 with --quick)")
    p.add_argument("--scenes", default=",".join(SCENES),
                   help=f"the scenes measured against Embree and Mitsuba, comma-separated, of "
                        f"{', '.join(SCENES)} (all of them); '' for none")
    p.add_argument("--scenes-only", action="store_true",
                   help="only the scenes' rows and figures, not the sweeps (no plot)")
    p.add_argument("--out", type=Path, default=Path("bench-out"),
                   help="folder for benchmark.csv, benchmark.md and benchmark.png (bench-out)")
    args = p.parse_args(argv)
    names = [name for name in args.scenes.split(",") if name]
    for name in names:
        if name not in SCENES:
            p.error(f"--scenes must be names of {', '.join(SCENES)}, comma-separated; got {name!r}")
    if args.rounds < 1:
        p.error(f"--rounds must be at least 1; got {args.rounds}")
    sizes = [1 << k for k in range(9)]            # work-group sizes 1, 2, 4, ... 256
    if args.quick:
        args.trees, args.small_trees, args.size, args.spheres_size, args.repeats, args.rounds = \
            12, 3, "320x180", "96x54", 1, 1
        sizes = [1, 16, 256]
    w, h = map(int, args.size.lower().split("x"))
    if args.compare:
        return compare(args, w, h)
    sw, sh = map(int, args.spheres_size.lower().split("x"))
    all_cu = device_compute_units()
    engines = []
    for engine, module in (("embree", "embreex"), ("mitsuba", "mitsuba")):   # the `bench` extra
        try:
            __import__(module)
            engines.append(engine)
        except ImportError:
            print(f"  {module} is not installed (pip install '.[bench]'): no {engine} rows",
                  file=sys.stderr)

    # (sweep, config): the baselines, compute units 1..all, then work-group sizes on all units.
    plan = [("baseline", Config("reference", "embree", accel="-", work_group_size=None, build="-"))
            for _ in engines if _ == "embree"]
    plan += [("compute_units", Config("reference", "forestcl", compute_units=n))
             for n in range(1, all_cu + 1)]
    # The numpy SAH build beside PLOC's (the compute-unit rows): build time, rays through it.
    plan += [("builds", Config("reference", "forestcl", compute_units=n, build=build))
             for build in BUILDERS if build != DEFAULT_BUILDER for n in sorted({1, all_cu})]
    # The whole picture, forestcl on every compute unit against Mitsuba 3.
    plan += [("render", Config("reference", "forestcl", compute_units=all_cu, task="render"))]
    plan += [("render", Config("reference", "mitsuba", accel="-", work_group_size=None, build="-",
                               compute_units=all_cu, task="render")) for _ in engines if _ == "mitsuba"]
    plan += [("work_group_size", Config("reference", "forestcl", compute_units=all_cu,
                                        work_group_size=g)) for g in sizes]
    plan += [("spheres", Config("small", "forestcl", accel=a)) for a in SPHERES_SWEEP]
    # Every other OpenCL implementation installed, on all its compute units (not Oclgrind: a
    # simulator, thousands of times slower, and its 128 MB do not hold the reference forest).
    plan += [("implementations", Config("reference", "forestcl", compute_units=all_cu, device=d))
             for d in other_implementations()]

    with tempfile.TemporaryDirectory() as folder:
        rows, figures, info = [], [], {}
        if not args.scenes_only:
            # Measured just before the sweeps, as a shared host's spare capacity drifts.
            ceiling = machine_scaling(all_cu) if all_cu > 1 and not args.quick else None
            info = {s["scene"]: s for s in (
                prepare_scene("reference", "reference", args.trees, w, h, args.seed, Path(folder)),
                prepare_scene("small", "reference", args.small_trees, sw, sh, args.seed, Path(folder)))}
            costs = sah_costs(info["reference"]["path"])
            rows = measure_sweeps(plan, info, costs, args.repeats)
            figures.append(sweep_figures(rows, info, costs, all_cu, ceiling))
        rows += measure_scenes(names, args, w, h, engines, all_cu, Path(folder), info)
        if names:
            figures.append(scene_figures(rows))
    report = f"{table(rows)}\n\n" + "\n".join(figures) + "\n"
    print(report)

    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "benchmark.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=["sweep"] + COLUMNS, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    command = "python scripts/benchmark.py " + " ".join(argv if argv is not None else sys.argv[1:])
    (args.out / "benchmark.md").write_text(f"command: `{command.strip()}`\n\n{report}")
    written = ["benchmark.csv", "benchmark.md"]
    if not args.scenes_only:
        plot(rows, args.out / "benchmark.png")
        written.append("benchmark.png")
    for name in written:
        print(args.out / name)


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        print(json.dumps(measure(Config(**json.loads(sys.argv[2])), sys.argv[3], int(sys.argv[4]))))
    else:
        main()
