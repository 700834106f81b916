"""`forestcl animate`: frame sequences (a growth time-lapse, a turntable, a day's sun path, a
camera path, the forest swaying in the wind) written to a folder, and a video of them. With a
--wind, every kind of shot sways: frame k is --time + k / --fps seconds into the wind.

It makes the shots (see jobs.py for what a shot says), checks the output folder and the video
before any rendering, and hands the job to jobs.render_frames on the executor the flags ask for
(cluster.executor: this process or a Dask cluster), so frames are the same bytes wherever they
were rendered; `--resume` keeps the frames whose digests say they are already there, whole.

Imports config, flags, recipe, jobs and cluster; no other front end.
"""

from __future__ import annotations

import importlib.util
import math
import sys
import time
from pathlib import Path

import numpy as np

from ..files import output_path, write_through
from ..image import ANIMATION_FORMATS, save_animation
from ..params import COORD_LIMIT
from ..model.wind import MAX_TIME
from ..trace.scene import Camera
from . import cluster, config as config_files
from .flags import MAX_FRAMES
from .jobs import FRAME_NAME, Job, render_frames
from .recipe import Recipe

VIDEO_FORMATS = (*ANIMATION_FORMATS, ".mp4")
MAX_VIDEO_BYTES = 4 << 30               # a GIF or WebP is made from every frame in memory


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


def in_the_wind(shots: list[dict], start: float, fps: int) -> list[dict]:
    """The shots with frame k at `start` + k / `fps` seconds, the wind's clock running as the
    video's; checked against the longest time a wind is posed at."""
    end = start + (len(shots) - 1) / fps
    if end > MAX_TIME:
        raise ValueError(f"--time {start:g} plus {len(shots)} frames at --fps {fps} ends at {end:g} s, "
                         f"past the wind's {MAX_TIME:g} s")
    return [{**shot, "time": start + k / fps} for k, shot in enumerate(shots)]


def shots_from_args(args, recipe: Recipe) -> list[dict]:
    shots = _shots(args, recipe)
    return in_the_wind(shots, recipe.moment(), args.fps) if recipe.wind is not None else shots


def _shots(args, recipe: Recipe) -> list[dict]:
    if not (args.growth or args.turntable or args.sun_path or args.path or args.frames):
        raise ValueError("animate needs one of --growth FRAMES, --turntable FRAMES, --sun-path FRAMES, "
                         "--path FILE.toml or --wind SPEED with --frames FRAMES")
    if args.frames:
        if recipe.wind is None:
            raise ValueError("--frames animates the forest in the wind: give --wind SPEED[,DIRECTION] "
                             "too (or --turntable FRAMES for a still forest)")
        return [{} for _ in range(args.frames)]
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


def _pixels(path: Path) -> np.ndarray:
    from PIL import Image
    with Image.open(path) as png:
        return np.asarray(png.convert("RGB"))


def write_video(paths: list[Path], out: Path, fps: int) -> None:
    """The frames as an animated GIF or WebP (Pillow) or an MP4 (imageio-ffmpeg), atomically."""
    if out.suffix.lower() != ".mp4":
        save_animation([_pixels(p) for p in paths], out, fps=fps)
        return
    import imageio_ffmpeg
    height, width = _pixels(paths[0]).shape[:2]

    def encode(name: str) -> None:
        writer = imageio_ffmpeg.write_frames(name, (width, height), fps=fps, codec="libx264",
                                             pix_fmt_out="yuv420p", macro_block_size=1, quality=8)
        writer.send(None)
        for p in paths:
            writer.send(_pixels(p))
        writer.close()
    write_through(out, encode)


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


# ---- the command -----------------------------------------------------------------------

def cmd_animate(args) -> None:
    if args.stages:
        raise ValueError("--stages is render's growth sequence; animate --growth FRAMES frames the "
                         "whole growth with one camera")
    recipe = Recipe.from_args(args)
    shots = shots_from_args(args, recipe)
    job = Job.from_args(args, recipe, shots)
    folder = check_folder(args.output)
    video = check_video(args.video, recipe.width, recipe.height, len(shots))
    start = time.perf_counter()
    with cluster.executor(args.workers, args.scheduler, args.compute_units) as executor:
        paths = render_frames(job, folder, executor, chunk=args.chunk, resume=args.resume)
    if video:
        write_video(paths, video, args.fps)
        print(video)
    if args.benchmark:
        seconds = time.perf_counter() - start
        print(f"{len(paths)} frames in {seconds:.2f} s, {len(paths) / seconds:.2f} frames/s",
              file=sys.stderr)
