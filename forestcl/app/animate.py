"""Frame sequences: a growth time-lapse, a turntable, a day's sun path, a camera path; and
posters in tiles. One code path renders them in this process or on a Dask cluster.

An animation is a recipe and one *shot* per frame, a small dict that says what changes:
`{"stage": [k, K]}` (the forest after k of K equal parts of its growth), `{"turn": degrees}`
(the camera turned about the vertical through its look-at point), `{"sun": [elevation,
azimuth]}`, `{"camera": [x, y, z], "look_at": [x, y, z], "fov": deg}` (a point of a camera
path), or `{}` (the recipe's own view). Every shot but a camera path's starts from the camera
framed on the fully grown forest, so the ground stays put from frame to frame.

Each frame is written as it arrives, atomically, to DIR/frame_0000.png, ... with two PNG
text chunks: `forestcl-frame`, a digest of everything that makes the frame (the recipe, the
shot, the accel mode, forestcl's version and its kernel sources), and `forestcl-pixels`, a
digest of its pixels. `--resume` skips a frame whose file holds both and whose pixels still
hash to the second: it is that frame, whole.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np
from PIL import Image

from .. import __version__
from ..files import output_path
from ..image import ANIMATION_FORMATS, save_animation, save_png
from ..params import COORD_LIMIT
from ..trace.device import kernel_digest
from ..trace.scene import Camera
from . import config as config_files
from .recipe import Parser, Recipe, int_in

FRAME_NAME = "frame_{:04d}.png"
MAX_FRAMES = 10_000                     # what four digits in FRAME_NAME number
VIDEO_FORMATS = (*ANIMATION_FORMATS, ".mp4")
MAX_VIDEO_BYTES = 4 << 30               # a GIF or WebP is made from every frame in memory
FRAME_KEY, PIXELS_KEY = "forestcl-frame", "forestcl-pixels"


# ---- the flags --------------------------------------------------------------------------

def animation_flags() -> Parser:
    p = Parser(add_help=False)
    g = p.add_argument_group("animation (one of)")
    # Not required here: the one given may come from a --config file, read after a first parse.
    kind = g.add_mutually_exclusive_group()
    frames = int_in(1, MAX_FRAMES)
    kind.add_argument("--growth", type=frames, metavar="FRAMES",
                      help="the forest at FRAMES growth stages, one camera framed on the grown forest")
    kind.add_argument("--turntable", type=frames, metavar="FRAMES",
                      help="the camera circles the look-at point once in FRAMES frames")
    kind.add_argument("--sun-path", type=frames, metavar="FRAMES",
                      help="the sun from sunrise (east) to sunset (west), at noon --sun-elevation high")
    kind.add_argument("--path", metavar="FILE.toml",
                      help="camera keyframes (TOML or JSON), smoothly interpolated (see the README)")
    g = p.add_argument_group("frames")
    g.add_argument("-o", "--output", default="frames", metavar="DIR",
                   help="folder for frame_0000.png, ... (frames; made if missing)")
    g.add_argument("--video", metavar="OUT.gif|webp|mp4",
                   help="also an animation of every frame (.mp4 needs the video extra)")
    g.add_argument("--fps", type=int_in(1, 100), default=24, help="frames per second of --video (24)")
    g.add_argument("--resume", action="store_true",
                   help="skip frames already in DIR with the right content")
    return p


# ---- shots ------------------------------------------------------------------------------

def growth_shots(frames: int) -> list[dict]:
    return [{"stage": [k, frames]} for k in range(1, frames + 1)]


def turntable_shots(frames: int) -> list[dict]:
    return [{"turn": 360.0 * k / frames} for k in range(frames)]


def sun_path_shots(frames: int, noon_elevation: float) -> list[dict]:
    """Sunrise in the east (azimuth 90) to sunset in the west (270), over the south, highest at
    noon; one frame is noon."""
    shots = []
    for k in range(frames):
        t = k / (frames - 1) if frames > 1 else 0.5
        shots.append({"sun": [noon_elevation * math.sin(math.pi * t), 90.0 + 180.0 * t]})
    return shots


def _catmull_rom(p0, p1, p2, p3, t: float) -> list[float]:
    p0, p1, p2, p3 = (np.asarray(p, float) for p in (p0, p1, p2, p3))
    point = 0.5 * (2 * p1 + (p2 - p0) * t + (2 * p0 - 5 * p1 + 4 * p2 - p3) * t * t
                   + (3 * p1 - p0 - 3 * p2 + p3) * t ** 3)
    return [float(v) for v in point]


def _path_point(key: dict, name: str, where: str) -> list[float]:
    value = key.get(name)
    if isinstance(value, str):
        value = value.split(",")
    try:
        point = [float(v) for v in value]
    except (TypeError, ValueError):
        point = []
    if len(point) != 3 or not all(abs(v) <= COORD_LIMIT for v in point):
        raise ValueError(f"{where}: {name} must be 3 numbers in [-{COORD_LIMIT:g}, {COORD_LIMIT:g}], "
                         f"got {value!r}")
    return point


def path_shots(path, default_fov: float | None) -> list[dict]:
    """A camera path file (TOML or JSON): `frames = N` and two or more `[[keyframe]]` tables, each with a
    `camera` and a `look_at` (x, y, z), optionally a `fov` and the `frame` it is at (all or
    none; the first at 0, the last at N - 1, increasing; without them, evenly spaced).
    Positions and look-at points follow a Catmull-Rom spline through the keys, fov linearly."""
    where = f"--path {path}"
    settings = config_files.load(path, flag="--path")
    unknown = set(settings) - {"frames", "keyframe"}
    if unknown:
        raise ValueError(f"{where}: unknown setting {sorted(unknown)[0]!r}; allowed: frames, keyframe")
    frames = settings.get("frames")
    if not isinstance(frames, int) or isinstance(frames, bool) or not 1 <= frames <= MAX_FRAMES:
        raise ValueError(f"{where}: frames must be an integer in [1, {MAX_FRAMES}], got {frames!r}")
    keys = settings.get("keyframe")
    if not isinstance(keys, list) or len(keys) < 2 or not all(isinstance(k, dict) for k in keys):
        raise ValueError(f"{where}: needs two or more [[keyframe]] tables")
    fov = 40.0 if default_fov is None else default_fov
    cams, aims, fovs = [], [], []
    for i, key in enumerate(keys):
        at = f"{where}: keyframe {i + 1}"
        unknown = set(key) - {"camera", "look_at", "fov", "frame"}
        if unknown:
            raise ValueError(f"{at}: unknown setting {sorted(unknown)[0]!r}; allowed: camera, "
                             f"look_at, fov, frame")
        cams.append(_path_point(key, "camera", at))
        aims.append(_path_point(key, "look_at", at))
        f = key.get("fov", fov)
        if not isinstance(f, (int, float)) or isinstance(f, bool) or not 1.0 <= f <= 170.0:
            raise ValueError(f"{at}: fov must be a number in [1, 170], got {f!r}")
        fovs.append(float(f))
    marks = [key.get("frame") for key in keys]
    if frames < len(keys):
        raise ValueError(f"{where}: frames must be at least the {len(keys)} keyframes, got {frames}")
    if all(m is None for m in marks):
        marks = [round(i * (frames - 1) / (len(keys) - 1)) for i in range(len(keys))]
    elif (any(not isinstance(m, int) or isinstance(m, bool) for m in marks) or marks[0] != 0
          or marks[-1] != frames - 1 or any(a >= b for a, b in zip(marks, marks[1:]))):
        raise ValueError(f"{where}: keyframe frames must be given for every key or none, increase "
                         f"from 0 to frames - 1 = {frames - 1}, got {marks}")
    shots = []
    for f in range(frames):
        # The segment that starts at or before f, so a keyframe's own frame is that key exactly.
        seg = min(len(keys) - 2, max(i for i in range(len(keys)) if marks[i] <= f))
        t = (f - marks[seg]) / (marks[seg + 1] - marks[seg])
        around = [max(0, seg - 1), seg, seg + 1, min(len(keys) - 1, seg + 2)]
        camera = _catmull_rom(*(cams[i] for i in around), t)
        look_at = _catmull_rom(*(aims[i] for i in around), t)
        try:
            Camera(camera, look_at)
        except ValueError as e:
            raise ValueError(f"{where}: frame {f}: {e}") from None
        shots.append({"camera": camera, "look_at": look_at,
                      "fov": fovs[seg] + (fovs[seg + 1] - fovs[seg]) * t})
    return shots


def shots_from_args(args, recipe: Recipe) -> list[dict]:
    if not (args.growth or args.turntable or args.sun_path or args.path):
        raise ValueError("animate needs one of --growth FRAMES, --turntable FRAMES, --sun-path FRAMES "
                         "or --path FILE.toml")
    if args.growth:
        return growth_shots(args.growth)
    if args.turntable:
        return turntable_shots(args.turntable)
    if args.sun_path:
        if recipe.sun or recipe.sun_azimuth is not None:
            raise ValueError("--sun-path moves the sun from east to west: give its noon height with "
                             "--sun-elevation, not --sun or --sun-azimuth")
        return sun_path_shots(args.sun_path, 40.0 if recipe.sun_elevation is None else recipe.sun_elevation)
    return path_shots(args.path, recipe.fov)


# ---- rendering a frame ------------------------------------------------------------------

class FrameRenderer:
    """Renders shots of recipes with one Renderer (one OpenCL context and program, built once)
    and keeps the last recipe's forest, its mesh (whose acceleration structure the Renderer
    keeps on the device while the mesh is the same) and the camera framed on the grown forest.
    A chunk of frames of one scene is grown once; growth stages in increasing order grow on
    from the last."""

    def __init__(self, device=None, compute_units=None, work_group_size=None, accel="bvh",
                 build="ploc"):
        from ..trace.render import Renderer
        self.renderer = Renderer(device=device, compute_units=compute_units,
                                 work_group_size=work_group_size, accel=accel, build=build)
        self._recipe = self._forest = self._steps = self._mesh = self._framing = None

    def _grow(self, recipe: Recipe, steps: dict[str, int]) -> None:
        """Have the recipe's forest grown `steps` per species, growing on from the kept one
        where it is not already further."""
        if recipe != self._recipe:
            self._recipe, self._forest, self._framing = recipe, None, None
        if self._forest is None or any(self._steps[s] > n for s, n in steps.items()):
            self._forest, self._steps = recipe.make_forest(iterations=0), dict.fromkeys(steps, 0)
            self._mesh = None
        more = {s: n - self._steps[s] for s, n in steps.items()}
        if any(more.values()):
            self._forest.grow(iterations=more)
            self._steps, self._mesh = dict(steps), None
        if self._mesh is None:
            self._mesh = self._forest.to_mesh()

    def _framing_camera(self) -> Camera:
        """The recipe's camera framed on its fully grown forest (kept; a growth stage's frame
        grows a whole forest once to frame it)."""
        if self._framing is None:
            recipe = self._recipe
            grown = self._mesh if self._steps == recipe.steps() else recipe.make_forest().to_mesh()
            self._framing = Camera.framing(grown, position=recipe.camera, look_at=recipe.look_at,
                                           fov_deg=recipe.fov, aspect=recipe.width / recipe.height)
        return self._framing

    def render(self, recipe: Recipe, shot: dict, window=None) -> np.ndarray:
        """The shot's image (or the window (x0, y0, x1, y1) of it), as uint8 (h, w, 3)."""
        steps = recipe.steps()
        if "stage" in shot:
            k, stages = shot["stage"]
            steps = {s: n * k // stages for s, n in steps.items()}
        self._grow(recipe, steps)
        if "camera" in shot:
            view = {"camera": tuple(shot["camera"]), "look_at": tuple(shot["look_at"]), "fov": shot["fov"]}
        else:
            base = self._framing_camera()
            view = {"camera": _turned(base, shot.get("turn", 0.0)), "look_at": base.look_at,
                    "fov": base.fov_deg}
        if "sun" in shot:
            view["sun_elevation"], view["sun_azimuth"] = shot["sun"]
        scene = Recipe({**recipe.values, **view}).make_scene(self._mesh)
        return self.renderer.render(scene, window=window)


def _turned(camera: Camera, degrees: float) -> tuple:
    """The camera's position turned about the vertical through its look-at point."""
    if degrees % 360.0 == 0.0:  # the still's own camera, to the last bit
        return camera.position
    (x, y, z), (cx, _, cz) = camera.position, camera.look_at
    a = math.radians(degrees)
    dx, dz = x - cx, z - cz
    return (cx + dx * math.cos(a) + dz * math.sin(a), y, cz - dx * math.sin(a) + dz * math.cos(a))


# ---- jobs: frames and tiles, grouped into tasks -----------------------------------------

def tile_windows(width: int, height: int, tiles: tuple[int, int] | None) -> list[tuple[int, int, int, int]]:
    """The (x0, y0, x1, y1) windows of a COLS x ROWS grid, row by row."""
    cols, rows = tiles or (1, 1)
    if cols > width or rows > height:
        raise ValueError(f"--tiles {cols}x{rows} cuts a {width}x{height} image into tiles under a "
                         f"pixel: at most {width}x{height}")
    xs = [k * width // cols for k in range(cols + 1)]
    ys = [k * height // rows for k in range(rows + 1)]
    return [(xs[i], ys[j], xs[i + 1], ys[j + 1]) for j in range(rows) for i in range(cols)]


@dataclass(frozen=True)
class Job:
    """What to render: a recipe, a shot per frame, the tiles of each frame and how to trace."""

    recipe: Recipe
    shots: tuple
    tiles: tuple[int, int] | None = None
    device: str | None = None
    compute_units: int | None = None
    work_group_size: int | None = None
    accel: str = "bvh"
    build: str = "ploc"

    def frame_digest(self, frame: int) -> str:
        """A hash of what makes the frame's pixels (not of how they were spread over devices,
        tiles or work-groups: those give the same bytes)."""
        made_of = {"recipe": self.recipe.to_dict(), "shot": self.shots[frame], "accel": self.accel,
                   "forestcl": __version__, "kernels": kernel_digest()}
        return hashlib.sha256(json.dumps(made_of, sort_keys=True).encode()).hexdigest()[:32]

    def tasks(self, frames: Iterable[int], chunk: int) -> list[dict]:
        """The tasks for these frames: `chunk` items (a frame's tile, or a whole frame) each, in
        frame order, as small dicts of plain values: the recipe's settings, the items, how to
        trace, forestcl's version and the kernels' hash."""
        windows = tile_windows(self.recipe.width, self.recipe.height, self.tiles)
        items = [{"frame": f, "shot": self.shots[f], "window": list(w)} for f in frames for w in windows]
        head = {"forestcl": __version__, "kernels": kernel_digest(), "recipe": self.recipe.to_dict(),
                "render": {"device": self.device, "compute_units": self.compute_units,
                           "work_group_size": self.work_group_size, "accel": self.accel,
                           "build": self.build}}
        return [{**head, "items": items[i:i + chunk]} for i in range(0, len(items), chunk)]


def task_label(task: dict) -> str:
    """'frame 3', 'frames 3-5' or 'frame 0 (tiles 2-3)': what a task renders, for messages."""
    frames = sorted({item["frame"] for item in task["items"]})
    if len(frames) > 1:
        return f"frames {frames[0]}-{frames[-1]}"
    return f"frame {frames[0]}"


def render_task(task: dict, renderer: FrameRenderer) -> list[dict]:
    """Render a task's items: [{"frame", "window", "image", "seconds"}, ...]."""
    recipe = Recipe.from_dict(task["recipe"])
    out = []
    for item in task["items"]:
        start = time.perf_counter()
        image = renderer.render(recipe, item["shot"], window=tuple(item["window"]))
        out.append({"frame": item["frame"], "window": item["window"], "image": image,
                    "seconds": time.perf_counter() - start})
    return out


class InProcess:
    """Runs tasks one after another in this process, on one FrameRenderer."""

    def __init__(self):
        self._renderer = None

    def results(self, tasks: list[dict]) -> Iterator[list[dict]]:
        for task in tasks:
            if self._renderer is None:
                self._renderer = FrameRenderer(**task["render"])
            yield render_task(task, self._renderer)


def assemble(job: Job, tasks: list[dict], results: Iterable[list[dict]],
             write: Callable[[int, np.ndarray], None]) -> None:
    """Put each frame together from its tiles as they arrive and `write(frame, image)` it as
    soon as it is whole."""
    tiles_of = {}
    for task in tasks:
        for item in task["items"]:
            tiles_of[item["frame"]] = tiles_of.get(item["frame"], 0) + 1
    images = {}
    for result in results:
        for part in result:
            f = part["frame"]
            if f not in images:
                images[f] = np.empty((job.recipe.height, job.recipe.width, 3), np.uint8)
            x0, y0, x1, y1 = part["window"]
            images[f][y0:y1, x0:x1] = part["image"]
            tiles_of[f] -= 1
            if tiles_of[f] == 0:
                write(f, images.pop(f))


# ---- frames on disk ---------------------------------------------------------------------

def pixels_digest(image: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(image).tobytes()).hexdigest()[:32]


def frame_is_right(path: Path, digest: str) -> bool:
    """Whether the file is the frame with this digest, whole (see the module's docstring)."""
    try:
        with Image.open(path) as png:
            text = getattr(png, "text", {})
            if text.get(FRAME_KEY) != digest:
                return False
            return text.get(PIXELS_KEY) == pixels_digest(np.asarray(png.convert("RGB")))
    except (OSError, ValueError, SyntaxError):   # missing, unreadable or not a PNG
        return False


def _progress(total: int):
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc="frames", unit="frame", file=sys.stderr, leave=False)


def render_frames(job: Job, folder: Path, executor, chunk: int = 1, resume: bool = False,
                  announce: Callable[[Path], None] = print) -> list[Path]:
    """Render every frame of the job into `folder` (made if missing), each written atomically
    as it arrives and announced; with `resume`, frames already there and right are kept.
    Returns the frames' paths in order."""
    folder.mkdir(exist_ok=True)
    paths = [folder / FRAME_NAME.format(f) for f in range(len(job.shots))]
    digests = [job.frame_digest(f) for f in range(len(job.shots))]
    todo = [f for f in range(len(paths)) if not (resume and frame_is_right(paths[f], digests[f]))]
    bar = _progress(len(paths))
    if bar:
        bar.update(len(paths) - len(todo))

    def write(frame: int, image: np.ndarray) -> None:
        save_png(image, paths[frame], text={FRAME_KEY: digests[frame], PIXELS_KEY: pixels_digest(image)})
        announce(paths[frame])
        if bar:
            bar.update(1)

    tasks = job.tasks(todo, chunk)
    try:
        assemble(job, tasks, executor.results(tasks), write)
    finally:
        if bar:
            bar.close()
    return paths


def _pixels(path: Path) -> np.ndarray:
    with Image.open(path) as png:
        return np.asarray(png.convert("RGB"))


def write_video(paths: list[Path], out: Path, fps: int) -> None:
    """The frames as an animated GIF or WebP (Pillow) or an MP4 (imageio-ffmpeg), atomically."""
    if out.suffix.lower() != ".mp4":
        save_animation([_pixels(p) for p in paths], out, fps=fps)
        return
    import tempfile
    import imageio_ffmpeg
    height, width = _pixels(paths[0]).shape[:2]
    fd, tmp = tempfile.mkstemp(prefix=f".{out.name}.", suffix=".mp4", dir=out.parent)
    os.close(fd)
    try:
        writer = imageio_ffmpeg.write_frames(tmp, (width, height), fps=fps, codec="libx264",
                                             pix_fmt_out="yuv420p", macro_block_size=1, quality=8)
        writer.send(None)
        for p in paths:
            writer.send(_pixels(p))
        writer.close()
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


def check_video(video: str | None, width: int, height: int, frames: int) -> Path | None:
    """The --video path, checked before any rendering."""
    if video is None:
        return None
    out = output_path(video, VIDEO_FORMATS, parameter="--video")
    if out.suffix.lower() == ".mp4":
        if importlib.util.find_spec("imageio_ffmpeg") is None:
            raise ValueError("--video .mp4 needs imageio-ffmpeg: pip install 'forestcl[video]' "
                             "(or write .gif or .webp)")
        if width % 2 or height % 2:
            raise ValueError(f"--video .mp4 needs an even --width and --height, got {width}x{height}")
    elif frames * width * height * 3 > MAX_VIDEO_BYTES:
        raise ValueError(f"--video {out.suffix} holds all {frames} frames of {width}x{height} in "
                         f"memory, over {MAX_VIDEO_BYTES >> 30} GiB: write .mp4 or fewer frames")
    return out


def check_folder(path: str) -> Path:
    """-o DIR: a writable folder, or one that can be made in one."""
    folder = Path(path)
    if folder.exists() and not folder.is_dir():
        raise ValueError(f"-o/--output must be a folder, {str(folder)!r} is a file")
    where = folder if folder.is_dir() else folder.parent
    output_path(where / FRAME_NAME.format(0), (".png",), parameter="-o/--output")
    return folder


# ---- the commands -----------------------------------------------------------------------

def _job(args, recipe: Recipe, shots) -> Job:
    return Job(recipe, tuple(shots), tiles=args.tiles, device=args.device,
               compute_units=args.compute_units, work_group_size=args.work_group_size, accel=args.accel,
               build=args.build)


def _executor(args):
    """The cluster the flags ask for, else this process (its PoCL threads capped first)."""
    from . import cluster
    if args.workers and args.compute_units and args.compute_units > cluster.threads_per_worker(args.workers):
        threads = cluster.threads_per_worker(args.workers)
        raise ValueError(f"--compute-units {args.compute_units}: each of --workers {args.workers} has "
                         f"{threads} PoCL thread(s) (the cores shared out): at most {threads}")
    if args.workers or args.scheduler:
        return cluster.connect(workers=args.workers, scheduler=args.scheduler)
    if args.compute_units:
        os.environ.setdefault("POCL_MAX_PTHREAD_COUNT", str(min(args.compute_units, os.cpu_count() or 1)))
    return contextlib.nullcontext(InProcess())


def cmd_animate(args) -> None:
    if args.stages:
        raise ValueError("--stages is render's growth sequence; animate --growth FRAMES frames the "
                         "whole growth with one camera")
    recipe = Recipe.from_args(args)
    shots = shots_from_args(args, recipe)
    job = _job(args, recipe, shots)
    tile_windows(recipe.width, recipe.height, args.tiles)
    folder = check_folder(args.output)
    video = check_video(args.video, recipe.width, recipe.height, len(shots))
    start = time.perf_counter()
    with _executor(args) as executor:
        paths = render_frames(job, folder, executor, chunk=args.chunk, resume=args.resume)
    if video:
        write_video(paths, video, args.fps)
        print(video)
    if args.benchmark:
        seconds = time.perf_counter() - start
        print(f"{len(paths)} frames in {seconds:.2f} s, {len(paths) / seconds:.2f} frames/s",
              file=sys.stderr)


def cmd_render_on_cluster(args) -> None:
    """`render --workers N` or `--scheduler ADDR`: the image's tiles are the tasks."""
    if args.stages:
        raise ValueError("--stages renders in this process; on a cluster use animate --growth FRAMES")
    out = output_path(args.output, (".png",), parameter="-o/--output")
    recipe = Recipe.from_args(args)
    job = _job(args, recipe, [{}])
    tasks = job.tasks([0], args.chunk)
    with _executor(args) as executor:
        assemble(job, tasks, executor.results(tasks), lambda frame, image: save_png(image, out))
    print(out)
