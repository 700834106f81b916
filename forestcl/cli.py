"""The `forestcl` command: render, export, devices, presets, selftest.

Every bad value ends the command with status 2 and one line `forestcl: error: ...`
naming the flag and what is allowed; output files are checked before any work
and written atomically, so an error leaves nothing behind.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import sys
import time
from pathlib import Path

from PIL import ImageColor

from . import config as config_files
from .device import DeviceError
from .files import output_path, write_atomic
from .forest import DEFAULT_BOUNDS, MAX_TREES
from .params import COORD_LIMIT, PRESETS
from .scene import MAX_SPP
from .species import SpeciesMix
from .terrain import TERRAIN_PRESETS, Terrain

PROG = "forestcl"
RENDER_FORMATS = (".png",)
MESH_FORMATS = (".glb", ".gltf", ".obj", ".ply")
MAX_INTENSITY = 1e6
MAX_FRAME_BYTES = 4 << 30   # --stages keeps every frame for the animation
# --prototypes auto: up to this many trees each is unique; above, this many prototypes, which
# keeps 100,000 trees within seconds and a couple of GB.
AUTO_UNIQUE_TREES = 100
AUTO_PROTOTYPES = 64
# The default ground holds the default forest's 20 trees; more trees get more ground.
ROOMY_TREES = 20


class UsageError(Exception):
    """A bad flag value: reported as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # Let coordinate lists such as "-30,-30,30,30" be values, not unknown flags.
        self._negative_number_matcher = re.compile(r"^-\d[\d.,:eE+-]*$|^-\.\d[\d.,:eE+-]*$")

    def error(self, message):  # one line, no usage block
        raise UsageError(message)


# ---- value types: each names the flag's allowed form in its message ----------------------

def _floats(text: str, count: int, what: str) -> tuple[float, ...]:
    """`count` comma-separated numbers within +-COORD_LIMIT."""
    try:
        values = tuple(float(p) for p in text.split(","))
    except ValueError:
        values = ()
    if len(values) != count or not all(abs(v) <= COORD_LIMIT for v in values):  # NaN fails too
        raise argparse.ArgumentTypeError(
            f"must be {what} ({count} numbers in [-{COORD_LIMIT:g}, {COORD_LIMIT:g}] separated by "
            f"commas), got {text!r}")
    return values


def vec3(text: str) -> tuple[float, float, float]:
    return _floats(text, 3, "x,y,z")


def bounds(text: str):
    x0, z0, x1, z1 = _floats(text, 4, "x_min,z_min,x_max,z_max")
    if x0 >= x1 or z0 >= z1:
        raise argparse.ArgumentTypeError(f"needs x_min < x_max and z_min < z_max, got {text!r}")
    return (x0, z0), (x1, z1)


def _with_intensity(text: str, what: str):
    where, _, power = text.partition(":")
    xyz = _floats(where, 3, what)
    intensity = 1.0
    if power:
        try:
            intensity = float(power)
        except ValueError:
            intensity = -1.0
        if not 0.0 <= intensity <= MAX_INTENSITY:
            raise argparse.ArgumentTypeError(
                f"intensity must be a number in [0, {MAX_INTENSITY:g}], got {power!r}")
    return xyz, intensity


def light(text: str):
    """x,y,z[:intensity]: a point light's position."""
    return _with_intensity(text, "x,y,z[:intensity]")


def sun(text: str):
    """dx,dy,dz[:intensity]: the direction the sunlight travels."""
    direction, intensity = _with_intensity(text, "dx,dy,dz[:intensity]")
    if math.hypot(*direction) < 1e-6:
        raise argparse.ArgumentTypeError(f"direction must not be (nearly) zero, got {text!r}")
    return direction, intensity


def colour(text: str) -> tuple[float, float, float]:
    """A CSS colour name or #rrggbb, as RGB in [0, 1]."""
    try:
        rgb = ImageColor.getrgb(text)
    except ValueError:
        rgb = None
    if rgb is None or max(rgb[:3]) > 255 or min(rgb[:3]) < 0:
        raise argparse.ArgumentTypeError(f"must be a CSS colour name or #rrggbb, got {text!r}")
    return tuple(c / 255.0 for c in rgb[:3])


def int_in(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text!r}")
        return value
    return parse


def real_in(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False):
    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            value = float("nan")
        ok = (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
        if not ok:
            raise argparse.ArgumentTypeError(
                f"must be a number in {'(' if lo_open else '['}{lo:g}, {hi:g}{')' if hi_open else ']'}, "
                f"got {text!r}")
        return value
    return parse


def preset_spec(text: str) -> str:
    """A preset name or a mix NAME:SHARE,NAME:SHARE."""
    try:
        SpeciesMix.of(text)
    except ValueError as e:
        raise argparse.ArgumentTypeError(f"must be one of {', '.join(sorted(PRESETS))} or a mix "
                                         f"such as northern:0.6,birch:0.3,oak:0.1 ({e})") from None
    return text


def prototype_count(text: str):
    """'auto', 'unique' or a count of prototypes."""
    if text in ("auto", "unique"):
        return text
    try:
        return int_in(1, MAX_TREES)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be auto, unique or an integer in [1, {MAX_TREES}], "
                                         f"got {text!r}") from None


# ---- the parser ------------------------------------------------------------------------

def _scene_flags() -> argparse.ArgumentParser:
    p = Parser(add_help=False)
    g = p.add_argument_group("forest")
    g.add_argument("-n", "--trees", type=int_in(1, MAX_TREES), default=20, help="number of trees (20)")
    g.add_argument("--seed", type=int_in(0, 2**63 - 1), default=0, help="random seed (0)")
    g.add_argument("--preset", type=preset_spec, default="ordinary", metavar="NAME|NAME:SHARE,...",
                   help=f"tree look: {', '.join(PRESETS)} (ordinary), or a species mix such as "
                        f"northern:0.6,birch:0.3,oak:0.1")
    g.add_argument("--prototypes", type=prototype_count, default="auto", metavar="P|auto|unique",
                   help=f"grow P distinct trees and place every tree as an instance of one; "
                        f"unique: every tree its own; auto (default): unique up to "
                        f"{AUTO_UNIQUE_TREES} trees, {AUTO_PROTOTYPES} prototypes above")
    g.add_argument("--ratio", type=real_in(0.0, 1.0, lo_open=True, hi_open=True),
                   help="share of feed for the straighter child, in (0, 1)")
    g.add_argument("--spread", type=real_in(0.0, 10.0), help="how far children lean apart")
    g.add_argument("--split-size", type=real_in(0.0, 1000.0, lo_open=True),
                   help="branch length at which a leaf branch splits")
    g.add_argument("--bounds", type=bounds, metavar="X_MIN,Z_MIN,X_MAX,Z_MAX",
                   help=f"ground rectangle (-40,-40,40,40 up to {ROOMY_TREES} trees; for more, a "
                        f"square that gives every tree as much room)")
    g.add_argument("--y", type=real_in(-COORD_LIMIT, COORD_LIMIT), default=0.0, help="ground height (0)")
    g.add_argument("-i", "--iterations", type=int_in(0, 100_000),
                   help="growth steps (the preset's, 250 for most)")
    g.add_argument("--feed", type=real_in(0.0, 1e6, lo_open=True), help="feed per growth step (1.0)")
    g.add_argument("--tree-color", type=colour, metavar="COLOUR", help="bark colour")
    g.add_argument("--leaf-color", type=colour, metavar="COLOUR", help="leaf colour")
    g.add_argument("--ground-color", type=colour, metavar="COLOUR", help="ground colour")
    g = p.add_argument_group("terrain")
    g.add_argument("--terrain", choices=tuple(TERRAIN_PRESETS), default="plain",
                   help="ground shape: plain (the paper's flat ground), hills, mountains")
    g.add_argument("--terrain-height", type=real_in(0.0, 1e5),
                   help="height of the terrain's highest point over its lowest (the preset's)")
    g.add_argument("--terrain-seed", type=int_in(0, 2**63 - 1), help="terrain seed (--seed)")
    g.add_argument("--terrain-resolution", type=int_in(1, 4096),
                   help="grid cells along each side (the preset's, 128)")
    g.add_argument("--max-slope", type=real_in(0.0, 90.0), default=90.0,
                   help="no tree on ground steeper than this, in degrees (90)")
    p.add_argument("--config", metavar="SCENE.toml|json", help="read every flag from a file")
    p.add_argument("--dump-config", metavar="SCENE.toml|json",
                   help="write the settings in effect to a file (to reproduce a picture exactly)")
    return p


def _view_flags() -> argparse.ArgumentParser:
    p = Parser(add_help=False)
    g = p.add_argument_group("view and lights")
    g.add_argument("--background", type=colour, metavar="COLOUR",
                   help="one colour for the whole sky, instead of --sky")
    g.add_argument("--camera", type=vec3, metavar="X,Y,Z", help="eye position (framed automatically)")
    g.add_argument("--look-at", type=vec3, metavar="X,Y,Z", help="point the camera looks at")
    g.add_argument("--fov", type=real_in(1.0, 170.0), help="vertical field of view in degrees")
    g.add_argument("--light", type=light, action="append", metavar="X,Y,Z[:INTENSITY]",
                   help="a point light (repeatable)")
    g.add_argument("--sun", type=sun, metavar="DX,DY,DZ[:INTENSITY]",
                   help="a sun whose light travels along DX,DY,DZ (downward, away from the sun)")
    g.add_argument("--sun-elevation", type=real_in(0.0, 90.0), metavar="DEG",
                   help="the sun's height above the horizon in degrees (40)")
    g.add_argument("--sun-azimuth", type=real_in(0.0, 360.0), metavar="DEG",
                   help="the sun's compass direction in degrees: 0 north (-z), 90 east (+x) (225)")
    g.add_argument("--sun-size", type=real_in(0.0, 30.0), default=0.0, metavar="DEG",
                   help="the sun's angular diameter for soft shadows in degrees (0: hard shadows)")
    g.add_argument("--sun-samples", type=int_in(1, 256), default=16,
                   help="shadow rays per hit towards a sun with a size (16)")
    g.add_argument("--sky", choices=("gradient", "daylight"),
                   help="what rays that miss see: gradient (default) or daylight, lit by the sun")
    g.add_argument("--fog", type=real_in(0.0, 10.0), metavar="DENSITY",
                   help="distance fog: extinction per scene unit at the ground (0: none)")
    g.add_argument("--fog-falloff", type=real_in(0.0, 10.0), default=0.0, metavar="PER_UNIT",
                   help="how fast the fog thins with height above the ground (0: evenly)")
    g.add_argument("--spp", type=int_in(1, MAX_SPP), default=1,
                   help=f"samples per pixel on a fixed stratified pattern, 1 to {MAX_SPP} (1)")
    g.add_argument("--width", type=int_in(1, 16384), default=1280, help="image width (1280)")
    g.add_argument("--height", type=int_in(1, 16384), default=720, help="image height (720)")
    g = p.add_argument_group("device")
    g.add_argument("-t", "--work-group-size", type=int_in(1, 4096),
                   help="OpenCL local size (the paper's threads; default: the runtime's choice)")
    g.add_argument("--compute-units", type=int_in(1, 4096), help="compute units to use (all)")
    g.add_argument("--device", metavar="P:D|NAME", help="OpenCL device: platform:device index or a "
                   "name fragment such as intel or pocl (default: PYOPENCL_CTX, else PoCL's CPU device)")
    g.add_argument("-v", "--verbose", action="store_true",
                   help="print the device's whole build log (on an error, and its warnings)")
    g.add_argument("--accel", choices=("bvh", "flat", "spheres"), default="bvh",
                   help="bvh (default: a BLAS per tree or prototype under a TLAS), flat (one BVH "
                        "over every triangle) or the paper's bounding spheres")
    g.add_argument("-b", "--benchmark", action="store_true", help="print the time of every stage")
    g.add_argument("--stages", type=int_in(1, 999),
                   help="render K growth stages, OUT_001.png ... plus an animated GIF")
    return p


def build_parser() -> Parser:
    parser = Parser(prog=PROG, description="Grow procedural forests and ray trace them in OpenCL.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    scene, view = _scene_flags(), _view_flags()
    r = sub.add_parser("render", parents=[scene, view], help="render a forest to PNG")
    r.add_argument("-o", "--output", default="forest.png", help="PNG file (forest.png)")
    e = sub.add_parser("export", parents=[scene], help="export the forest as a mesh")
    e.add_argument("-o", "--output", default="forest.glb", help="mesh file: .glb .gltf .obj .ply")
    sub.add_parser("devices", help="list OpenCL platforms and devices")
    t = sub.add_parser("selftest", help="check in under a minute that a device traces correctly")
    t.add_argument("--device", metavar="P:D|NAME", help="the device to check (as for render)")
    t.add_argument("-v", "--verbose", action="store_true", help="print the device's build log")
    sub.add_parser("presets", help="list the tree presets")
    return parser


# ---- config files ----------------------------------------------------------------------

_META = {"command", "config", "dump_config"}


# Settings that say the same thing another way: giving one on the command line drops the others
# from the file too.
_SAME_THING = {"sun": ("sun_elevation", "sun_azimuth"), "sun_elevation": ("sun",),
               "sun_azimuth": ("sun",)}


def _config_argv(parser: Parser, command: str, settings: dict, given: list[str]) -> list[str]:
    """Turn a config file's settings into flags placed before the command line's own.

    A setting the command line also gives is left to the command line (lists such as
    `light` included); a setting only another command knows (a render's lights in an
    export) is skipped, so one scene file serves every command.
    """
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    flagged = {name: {a.dest: a for a in sub._actions if a.option_strings and a.dest != "help"}
               for name, sub in commands.items()}
    by_dest = flagged[command]
    on_command_line = {dest for dest, action in by_dest.items()
                       if any(tok == flag or tok.startswith(flag + "=")
                              for tok in given for flag in action.option_strings)}
    on_command_line |= {other for dest in on_command_line for other in _SAME_THING.get(dest, ())}
    argv = []
    for key, value in settings.items():
        action = by_dest.get(key)
        if action is None or key in _META:
            if key not in _META and any(key in known for known in flagged.values()):
                continue
            allowed = sorted(k.replace("_", "-") for k in by_dest if k not in _META)
            raise UsageError(f"--config: unknown setting {key!r} for '{command}'; allowed: {', '.join(allowed)}")
        if key in on_command_line:
            continue
        flag = action.option_strings[-1]
        if isinstance(action, argparse._StoreTrueAction):
            if not isinstance(value, bool):
                raise UsageError(f"--config: {key} must be true or false, got {value!r}")
            argv += [flag] if value else []
            continue
        for item in value if isinstance(action, argparse._AppendAction) and isinstance(value, list) else [value]:
            argv += [f"{flag}={_config_text(item)}"]
    return argv


def _config_text(value) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(_config_text(v) for v in value)
    return str(value)


def _settings(args: argparse.Namespace) -> dict:
    """The flags in effect, written back in the flags' own text forms."""
    def text(key, value):
        if key in ("tree_color", "leaf_color", "ground_color", "background"):
            return "#" + "".join(f"{round(255 * c):02x}" for c in value)
        if key == "bounds":
            return ",".join(repr(v) for corner in value for v in corner)
        if key in ("camera", "look_at"):
            return ",".join(repr(v) for v in value)
        if key in ("light", "sun"):
            return ",".join(repr(v) for v in value[0]) + f":{value[1]!r}"
        return value
    out = {}
    for key, value in vars(args).items():
        if key in _META or key == "output" or value is None:
            continue
        out[key] = [text(key, v) for v in value] if key == "light" else text(key, value)
    return out


# ---- commands --------------------------------------------------------------------------

def _writable(path: str, allowed: tuple[str, ...], flag: str) -> Path:
    return output_path(path, allowed, parameter=flag)


def _progress(desc: str, total: int):
    """A tqdm bar on stderr when it is a terminal, else None."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit="step", file=sys.stderr, leave=False)


def _species(args) -> SpeciesMix:
    """The preset or mix with the flags' changes applied to every species."""
    changes = {k: v for k, v in (("ratio", args.ratio), ("spread", args.spread),
                                 ("split_size", args.split_size), ("feed", args.feed),
                                 ("bark_color", args.tree_color), ("leaf_color", args.leaf_color))
               if v is not None}
    mix = SpeciesMix.of(args.preset)
    return mix.replace_params(**changes) if changes else mix


def default_bounds(trees: int):
    """-40,-40,40,40 for up to ROOMY_TREES trees; for more, a square as dense, so that
    `-n 100000` is a landscape rather than 100,000 trees on one field."""
    (x0, z0), (x1, z1) = DEFAULT_BOUNDS
    half = 0.5 * (x1 - x0) * math.sqrt(max(1.0, trees / ROOMY_TREES))
    return (-half, -half), (half, half)


def _prototypes(args) -> int | None:
    if args.prototypes == "unique" or (args.prototypes == "auto" and args.trees <= AUTO_UNIQUE_TREES):
        return None
    return AUTO_PROTOTYPES if args.prototypes == "auto" else args.prototypes


def _make_forest(args, iterations: int | None = None, timings: dict | None = None):
    """The forest of the flags, grown `iterations` steps (default: --iterations, else each
    species' own); returns it and the steps per species that a full growth takes."""
    from .forest import Forest
    mix = _species(args)
    steps = {s.name: s.iterations if args.iterations is None else args.iterations for s in mix.species}
    t = time.perf_counter()
    terrain = None
    if args.terrain == "plain" and (args.terrain_height is not None or args.terrain_resolution is not None):
        raise UsageError("--terrain-height and --terrain-resolution shape a terrain: "
                         "give --terrain hills or --terrain mountains too")
    ground = args.bounds if args.bounds is not None else default_bounds(args.trees)
    if args.terrain != "plain":
        shape = {k: v for k, v in (("height", args.terrain_height),
                                   ("resolution", args.terrain_resolution)) if v is not None}
        terrain = Terrain(args.terrain, bounds=ground, y=args.y,
                          seed=args.seed if args.terrain_seed is None else args.terrain_seed, **shape)
    prototypes = _prototypes(args)
    forest = Forest.generate(args.trees, bounds=ground, y=args.y, seed=args.seed,
                             preset=mix, iterations=0, ground_color=args.ground_color,
                             terrain=terrain, max_slope=args.max_slope, prototypes=prototypes)
    if forest.instanced:
        print(f"{PROG}: {forest.n_trees} trees as instances of {forest.n_prototypes} prototypes "
              f"(--prototypes unique makes every tree its own)", file=sys.stderr)
    grow = steps if iterations is None else {name: iterations for name in steps}
    bar = _progress("growing", max(grow.values()))
    forest.grow(iterations=grow, progress=(lambda done, total: bar.update(1)) if bar else None)
    if bar:
        bar.close()
    if timings is not None:
        timings["growth"] = time.perf_counter() - t
    return forest, steps


def cmd_presets(args) -> None:
    width = max(len(n) for n in PRESETS)
    for name, preset in PRESETS.items():
        print(f"{name:<{width}}  {preset.summary}")


def cmd_devices(args) -> None:
    from .device import list_devices
    lines = list_devices()
    if not lines:
        raise ValueError("no OpenCL platform or device found; install a driver such as PoCL "
                         "(pip install pocl-binary-distribution)")
    for line in lines:
        print(line)


def cmd_export(args) -> None:
    out = _writable(args.output, MESH_FORMATS, "-o/--output")
    forest, _ = _make_forest(args)
    print(forest.export(out))


def cmd_render(args) -> None:
    from .image import save_animation, save_png
    from .render import Renderer
    from .scene import DEFAULT_SUN, Camera, Light, Scene, SunLight, default_lights
    from .sky import Fog

    # Every output path and every cheap check first: an error costs no rendering and leaves
    # nothing behind.
    out = _writable(args.output, RENDER_FORMATS, "-o/--output")
    if args.stages:
        frame_paths = [_writable(out.with_name(f"{out.stem}_{k:03d}{out.suffix}"), RENDER_FORMATS,
                                 "-o/--output") for k in range(1, args.stages + 1)]
        anim = _writable(out.with_suffix(".gif"), (".gif",), "-o/--output")
        if args.stages * args.width * args.height * 3 > MAX_FRAME_BYTES:
            raise UsageError(f"--stages {args.stages} frames of {args.width}x{args.height} need more "
                             f"than {MAX_FRAME_BYTES >> 30} GiB for the animation: use fewer stages "
                             f"or a smaller --width/--height")
    if args.sun and (args.sun_elevation is not None or args.sun_azimuth is not None):
        raise UsageError("--sun and --sun-elevation/--sun-azimuth both place the sun; give one")
    if args.compute_units:
        # PoCL 3 runs a sub-device's work on all of its threads; capping its thread pool
        # before the first OpenCL call is what really limits the cores used. Never above
        # the cores there are, so a request for more is refused by the device check.
        os.environ.setdefault("POCL_MAX_PTHREAD_COUNT",
                              str(min(args.compute_units, os.cpu_count() or 1)))
    timings: dict[str, float] = {}
    t = time.perf_counter()
    renderer = Renderer(device=args.device, compute_units=args.compute_units,
                        work_group_size=args.work_group_size, accel=args.accel,
                        announce=lambda msg: print(f"{PROG}: {msg}", file=sys.stderr))
    timings["kernel build"] = time.perf_counter() - t
    if args.verbose and renderer.build_log.strip():
        print(renderer.build_log.strip(), file=sys.stderr)

    sun_shape = {"angular_diameter": args.sun_size, "samples": args.sun_samples}
    sun = None
    if args.sun:
        sun = SunLight(args.sun[0], intensity=args.sun[1], **sun_shape)
    elif not args.light or args.sun_elevation is not None or args.sun_azimuth is not None:
        sun = SunLight.from_angles(40.0 if args.sun_elevation is None else args.sun_elevation,
                                   225.0 if args.sun_azimuth is None else args.sun_azimuth,
                                   intensity=DEFAULT_SUN.intensity, color=DEFAULT_SUN.color, **sun_shape)
    points = [Light(pos, intensity=power) for pos, power in args.light or ()]

    def scene_of(forest):
        mesh = forest.to_mesh()
        camera = Camera.framing(mesh, position=args.camera, look_at=args.look_at, fov_deg=args.fov,
                                aspect=args.width / args.height)
        # The default lights (a sun and a fill light) unless lights were given.
        lights = (list(default_lights(camera, sun)) if not (args.light or args.sun)
                  else [light for light in (sun, *points) if light is not None])
        fog = None if not args.fog else Fog(args.fog, falloff=args.fog_falloff, height=args.y)
        return Scene(mesh, camera=camera, lights=lights, background=args.background,
                     width=args.width, height=args.height, sky=args.sky, fog=fog, spp=args.spp)

    def render_one(forest, path: Path) -> None:
        t = time.perf_counter()
        scene = scene_of(forest)
        timings["mesh"] = timings.get("mesh", 0.0) + time.perf_counter() - t
        bar = _progress("rendering", args.height)
        image, stats = renderer.render(scene, progress=(lambda rows: bar.update(rows)) if bar else None,
                                       stats=True)
        if bar:
            bar.close()
        for k in ("acceleration build", "blas build", "tlas build", "render"):
            timings[k] = timings.get(k, 0.0) + stats[k]
        timings["rays"] = timings.get("rays", 0) + stats["rays"]
        t = time.perf_counter()
        save_png(image, path)
        timings["save"] = timings.get("save", 0.0) + time.perf_counter() - t
        print(path)
        return image

    if args.stages:
        forest, steps = _make_forest(args, iterations=0, timings=timings)
        frames = []
        for k in range(1, args.stages + 1):
            t = time.perf_counter()
            forest.grow(iterations={name: n * k // args.stages - n * (k - 1) // args.stages
                                    for name, n in steps.items()})
            timings["growth"] += time.perf_counter() - t
            frames.append(render_one(forest, frame_paths[k - 1]))
        save_animation(frames, anim)
        print(anim)
    else:
        forest, _ = _make_forest(args, timings=timings)
        render_one(forest, out)

    if args.benchmark:
        rays = timings.pop("rays")
        for stage in ("growth", "mesh", "acceleration build", "blas build", "tlas build",
                      "kernel build", "render", "save"):
            print(f"{stage:>20}: {1000 * timings[stage]:10.1f} ms", file=sys.stderr)
        print(f"{'rays per second':>20}: {rays / timings['render'] / 1e6:10.2f} M "
              f"(primary + shadow, {rays} rays)", file=sys.stderr)


def cmd_selftest(args) -> int:
    from .selftest import run
    renderer, checks = run(args.device)
    print(f"{renderer.device.name.strip()} ({renderer.device.platform.name.strip()}, "
          f"{renderer.device.driver_version.strip()})")
    if args.verbose and renderer.build_log.strip():
        print(renderer.build_log.strip(), file=sys.stderr)
    for check in checks:
        print(f"  {'ok    ' if check.ok else 'FAILED'}  {check.name}: {check.detail}")
    failed = [c.name for c in checks if not c.ok]
    print("this device can be trusted" if not failed else
          f"this device cannot be trusted: {', '.join(failed)} failed")
    return 1 if failed else 0


COMMANDS = {"render": cmd_render, "export": cmd_export, "devices": cmd_devices,
            "presets": cmd_presets, "selftest": cmd_selftest}


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if getattr(args, "config", None):
        settings = config_files.load(args.config)
        args = parser.parse_args([args.command] + _config_argv(parser, args.command, settings, argv[1:])
                                 + argv[1:])
    return args


def main(argv: list[str] | None = None) -> int:
    args = None
    try:
        args = parse(argv)
        dump = getattr(args, "dump_config", None)
        dump = dump and _writable(dump, config_files.FORMATS, "--dump-config")
        status = COMMANDS[args.command](args) or 0
        if dump:  # only settings that worked are worth keeping
            write_atomic({dump: config_files.dumps(_settings(args), dump.suffix.lower()).encode()})
            print(dump)
    except (UsageError, ValueError, MemoryError) as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 2
    except DeviceError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        if getattr(args, "verbose", False) and e.log:
            print(e.log, file=sys.stderr)
        return 2
    except OSError as e:
        print(f"{PROG}: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())
