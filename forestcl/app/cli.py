"""The `forestcl` command: render, animate, export, inventory, devices, presets, selftest, gui.

Every bad value ends the command with status 2 and one line `forestcl: error: ...`
naming the flag and what is allowed; output files are checked before any work
and written atomically, so an error leaves nothing behind.

Holds the parser (built from flags.py's groups), --config and --dump-config, the render,
export, inventory, devices, presets and selftest commands, and main(). `render` runs its job, tiles or
not, through jobs.run_job on cluster.executor's choice, as `animate` does. It is the entry point
and so the top of app/: it imports config, flags, recipe, jobs and cluster, hands `animate` to
animate.py and imports gui.py only when `forestcl gui` runs; neither of those imports it.
Nothing that needs an OpenCL platform runs for `presets`, `export`, `inventory` or a bad flag.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path

from . import animate, cluster, config as config_files
from .cluster import ClusterError
from .flags import (AOV_NAMES, Parser, SettingError, animation_flags, aov_list, cluster_flags, config_flags, dests,
                    int_in, run_flags, scene_flags, setting_argv, view_flags)
from .jobs import FrameRenderer, InProcess, Job, progress_bar, run_job
from .recipe import Recipe
from ..files import output_path, write_atomic
from ..geometry.usd import FORMATS as USD_FORMATS, require_usd
from ..model import inventory
from ..params import PRESETS
from ..trace.device import DeviceError

PROG = "forestcl"
RENDER_FORMATS = (".png", ".exr")
# Bits a channel each picture format holds: the first is its default.
BIT_DEPTHS = {".png": (8, 16), ".exr": (16, 32)}
MESH_FORMATS = (".glb", ".gltf", ".obj", ".ply", *USD_FORMATS)
MAX_FRAME_BYTES = 4 << 30   # --stages keeps every frame for the animation


class UsageError(Exception):
    """A bad flag value: reported as one line, exit status 2."""


# ---- the parser ------------------------------------------------------------------------

def build_parser() -> Parser:
    parser = Parser(prog=PROG, description="Grow procedural forests and ray trace them in OpenCL.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    scene, view, run, files = scene_flags(), view_flags(), run_flags(), config_flags()
    r = sub.add_parser("render", parents=[scene, view, run, files, cluster_flags()],
                       help="render a forest to PNG")
    r.add_argument("-o", "--output", default="forest.png",
                   help="picture: .png (sRGB, forest.png) or .exr (linear light, the exr extra)")
    r.add_argument("--bit-depth", type=int, choices=(8, 16, 32), metavar="8|16|32",
                   help="bits a channel: a PNG 8 (default) or 16, an EXR 16 (half, default) or "
                        "32 (float)")
    r.add_argument("--aov", type=aov_list, metavar="LAYER,...",
                   help=f"also these layers of the first sample's camera hit ({','.join(AOV_NAMES)}): "
                        "in the EXR, or beside a PNG as OUT.LAYER.npy")
    sub.add_parser("animate", parents=[scene, view, run, files, animation_flags(),
                                       cluster_flags()],
                   help="render frames: a growth, a turntable, a sun path or a camera path")
    e = sub.add_parser("export", parents=[scene, files], help="export the forest as a mesh")
    e.add_argument("-o", "--output", default="forest.glb",
                   help="mesh file: .glb .gltf .obj .ply, or .usda .usdc .usdz (the usd extra)")
    i = sub.add_parser("inventory", parents=[scene, files],
                       help="a table of the trees: species, position, height, DBH, crown, leaf area")
    i.add_argument("-o", "--output", default="trees.csv", help="table file: .csv .json (trees.csv)")
    sub.add_parser("devices", help="list OpenCL platforms and devices")
    t = sub.add_parser("selftest", help="check in under a minute that a device traces correctly")
    t.add_argument("--device", metavar="P:D|NAME", help="the device to check (as for render)")
    t.add_argument("-v", "--verbose", action="store_true", help="print the device's build log")
    sub.add_parser("presets", help="list the tree presets")
    w = sub.add_parser("gui", help="the parameter window, in the browser (the gui extra)")
    w.add_argument("--port", type=int_in(1, 65535), default=8765, help="port to serve on (8765)")
    w.add_argument("--host", default="127.0.0.1",
                   help="address to serve on (127.0.0.1: this machine only)")
    w.add_argument("--no-browser", action="store_true", help="do not open a browser")
    return parser


# ---- config files ----------------------------------------------------------------------

_META = {"command", "config", "dump_config"}


# Settings that say the same thing another way: giving one on the command line drops the others
# from the file too.
_SAME_THING = {"sun": ("sun_elevation", "sun_azimuth"), "sun_elevation": ("sun",),
               "sun_azimuth": ("sun",), "fog": ("visibility",), "visibility": ("fog",)}


def _config_argv(parser: Parser, command: str, settings: dict, given: list[str]) -> list[str]:
    """Turn a config file's settings into flags placed before the command line's own.

    A setting the command line also gives is left to the command line (lists such as
    `light` included); a setting only another command knows (a render's lights in an
    export) is skipped, so one scene file serves every command.
    """
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices
    flagged = {name: dests(sub) for name, sub in commands.items()}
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
        try:
            argv += setting_argv(action, value)
        except SettingError as e:
            raise UsageError(f"--config: {e}") from None
    return argv


def _settings(args: argparse.Namespace) -> dict:
    """The flags in effect, in the flags' own text forms: the recipe's, then how it ran."""
    recipe = Recipe.from_args(args)
    run = {key: value for key, value in vars(args).items()
           if key not in recipe.values and key not in _META and key != "output" and value is not None}
    return {**recipe.to_dict(), **run}


# ---- commands --------------------------------------------------------------------------

def _writable(path: str, allowed: tuple[str, ...], flag: str) -> Path:
    return output_path(path, allowed, parameter=flag)


def _announce(msg: str) -> None:
    print(f"{PROG}: {msg}", file=sys.stderr)


def _make_forest(recipe: Recipe):
    """The recipe's forest, fully grown, with a progress bar on a terminal."""
    bar = progress_bar("growing", max(recipe.steps().values()))
    forest = recipe.make_forest(progress=(lambda done, total: bar.update(1)) if bar else None,
                                announce=_announce)
    if bar:
        bar.close()
    return forest


def cmd_presets(args) -> None:
    width = max(len(n) for n in PRESETS)
    for name, preset in PRESETS.items():
        print(f"{name:<{width}}  {preset.summary}")


def cmd_devices(args) -> None:
    from ..trace.device import list_devices
    lines = list_devices()
    if not lines:
        raise ValueError("no OpenCL platform or device found; install a driver such as PoCL "
                         "(pip install pocl-binary-distribution)")
    for line in lines:
        print(line)


def cmd_export(args) -> None:
    out = _writable(args.output, MESH_FORMATS, "-o/--output")
    if out.suffix.lower() in USD_FORMATS:
        require_usd(out.suffix.lower())     # before the forest grows
    recipe = Recipe.from_args(args)
    print(_make_forest(recipe).export(out, wind=recipe.wind_model(), time=recipe.moment()))


def cmd_inventory(args) -> None:
    out = _writable(args.output, inventory.FORMATS, "-o/--output")
    recipe = Recipe.from_args(args)
    if recipe.wind_model() is not None:     # the flags are taken: one scene file serves every command
        warnings.warn("the inventory measures the trees standing still: --wind changes nothing in it")
    print(inventory.write(_make_forest(recipe).inventory(), out, "-o/--output"))


def cmd_render(args) -> None:
    """One picture, or --stages pictures and a GIF: a job of one shot per picture, run in this
    process or on a cluster by the same code, tiles or not."""
    from ..image import check_exr, save_animation, save_exr, save_layers, save_png, srgb_encode

    on_cluster = bool(args.workers or args.scheduler)
    if args.stages and on_cluster:
        raise ValueError("--stages renders in this process; on a cluster use animate --growth FRAMES")
    # Every output path and every cheap check first: an error costs no rendering and leaves
    # nothing behind.
    out = _writable(args.output, RENDER_FORMATS, "-o/--output")
    depths = BIT_DEPTHS[out.suffix.lower()]
    bits = depths[0] if args.bit_depth is None else args.bit_depth
    if bits not in depths:
        raise UsageError(f"--bit-depth {bits}: a {out.suffix.lower()} picture holds "
                         f"{' or '.join(map(str, depths))} bits a channel")
    if out.suffix.lower() == ".exr":
        check_exr()
    paths = [out]
    if args.stages:
        paths = [_writable(out.with_name(f"{out.stem}_{k:03d}{out.suffix}"), RENDER_FORMATS,
                           "-o/--output") for k in range(1, args.stages + 1)]
        anim = _writable(out.with_suffix(".gif"), (".gif",), "-o/--output")
        if args.stages * args.width * args.height * 3 > MAX_FRAME_BYTES:
            raise UsageError(f"--stages {args.stages} frames of {args.width}x{args.height} need more "
                             f"than {MAX_FRAME_BYTES >> 30} GiB for the animation: use fewer stages "
                             f"or a smaller --width/--height")
    aovs = args.aov or ()
    beside = out.suffix.lower() == ".png" and aovs    # AOVs as .npy files beside a PNG
    layer_paths = [{name: _writable(p.with_name(f"{p.stem}.{name}.npy"), (".npy",), "-o/--output")
                    for name in aovs} if beside else {} for p in paths]
    recipe = Recipe.from_args(args)
    # Each stage is framed as a picture of its own, as it is then.
    shots = ([{"stage": [k, args.stages], "own_view": True} for k in range(1, args.stages + 1)]
             if args.stages else [{}])
    linear = bits > 8            # encoded here from linear light, not by the kernel
    job = Job.from_args(args, recipe, shots, linear=linear, aovs=aovs)
    timings: dict[str, float] = {}

    def in_process() -> InProcess:
        frames = FrameRenderer(device=args.device, compute_units=args.compute_units,
                               work_group_size=args.work_group_size, accel=args.accel,
                               build=args.build, announce=_announce, timings=timings, bars=True)
        if args.verbose and frames.renderer.build_log.strip():
            print(frames.renderer.build_log.strip(), file=sys.stderr)
        return InProcess(frames, bars=True)

    images = []

    def write(frame: int, image, aovs: dict) -> None:
        t = time.perf_counter()
        if out.suffix.lower() == ".exr":
            save_exr(image, paths[frame], bits, layers=aovs)
        else:
            save_png(srgb_encode(image, bits) if linear else image, paths[frame])
            save_layers(aovs, layer_paths[frame])
        timings["save"] = timings.get("save", 0.0) + time.perf_counter() - t
        print(paths[frame])
        for path in layer_paths[frame].values():
            print(path)
        if args.stages:
            images.append(srgb_encode(image) if linear else image)

    with cluster.executor(args.workers, args.scheduler, args.compute_units, local=in_process) as where:
        run_job(job, where, write, chunk=args.chunk)
    if args.stages:
        save_animation(images, anim)
        print(anim)

    if args.benchmark and not on_cluster:
        rays = timings.pop("rays")
        for stage in ("growth", "mesh", *(("pose",) if recipe.wind else ()), "acceleration build",
                      "blas build", "tlas build", "kernel build", "render", "save"):
            print(f"{stage:>20}: {1000 * timings[stage]:10.1f} ms", file=sys.stderr)
        print(f"{'rays per second':>20}: {rays / timings['render'] / 1e6:10.2f} M "
              f"(primary, shadow and sky, {rays} rays)", file=sys.stderr)


def cmd_selftest(args) -> int:
    from ..trace.selftest import run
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


def cmd_gui(args) -> None:
    try:
        from .gui import serve
    except ModuleNotFoundError as e:
        raise UsageError(f"gui needs the gui extra ({e.name} is missing): pip install 'forestcl[gui]'") from None
    serve(args.host, args.port, open_browser=not args.no_browser)


COMMANDS = {"render": cmd_render, "animate": animate.cmd_animate, "export": cmd_export,
            "inventory": cmd_inventory,
            "devices": cmd_devices, "presets": cmd_presets, "selftest": cmd_selftest, "gui": cmd_gui}


def parse(argv: list[str] | None = None) -> argparse.Namespace:
    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser.parse_args(argv)
    if getattr(args, "config", None):
        settings = config_files.load(args.config)
        args = parser.parse_args([args.command] + _config_argv(parser, args.command, settings, argv[1:])
                                 + argv[1:])
    return args


def _show_warning(message, category, filename, lineno, file=None, line=None) -> None:
    """A warning as the command's own one line, not Python's two with a source line."""
    print(f"{PROG}: warning: {message}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    with warnings.catch_warnings():
        warnings.showwarning = _show_warning
        return _run(argv)


def _run(argv: list[str] | None) -> int:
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
    except ClusterError as e:
        print(f"{PROG}: error: {e}", file=sys.stderr)
        return 1
    except OSError as e:
        print(f"{PROG}: error: {e.strerror or e}: {e.filename or ''}".rstrip(": "), file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return status


if __name__ == "__main__":
    sys.exit(main())
