"""The render job below every front end: what to render, cut into items, run by an executor
and put together again.

A `Job` is a recipe and one *shot* per frame, a small dict that says what changes:
`{"stage": [k, K]}` (the forest after k of K equal parts of its growth), `{"turn": degrees}`
(the camera turned about the vertical through its look-at point), `{"sun": [elevation,
azimuth]}`, `{"camera": [x, y, z], "look_at": [x, y, z], "fov": deg}` (a point of a camera
path), or `{}` (the recipe's own view, exactly as `forestcl render` frames it); any of them
may add `"time": seconds`, the moment in the recipe's wind (else --time's). Every shot but
a camera path's and the recipe's own view starts from the camera framed on the fully grown
forest, so the ground stays put from frame to frame; `{"stage": [k, K], "own_view": true}` is
the forest after k of K parts in the recipe's own view of it as it is then (`render --stages`).

Each frame, or each tile of it (`tiles`), is an *item*; items are grouped into *tasks*, small
dicts of plain values that an executor renders: `InProcess` here, one after another on one
`FrameRenderer`, or a Dask cluster (cluster.py). `run_job` puts every frame together from its
tiles as they come back, in one code path whatever ran them. `render_frames` writes a job's
frames to a folder with the digests that `--resume` checks.

Imports recipe; nothing else in app/.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator

import numpy as np

from .. import __version__
from ..image import save_png
from ..trace.device import kernel_digest
from ..trace.registry import DEFAULT_ACCEL, DEFAULT_BUILDER
from ..trace.scene import Camera, sample_passes
from .recipe import Recipe

FRAME_NAME = "frame_{:04d}.png"
FRAME_KEY, PIXELS_KEY = "forestcl-frame", "forestcl-pixels"


# ---- what every front end shares ----------------------------------------------------------

def progress_bar(desc: str, total: int, unit: str = "step"):
    """A tqdm bar on stderr when it is a terminal, else None."""
    if not sys.stderr.isatty():
        return None
    from tqdm import tqdm
    return tqdm(total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)


def cap_pocl_threads(compute_units: int | None) -> None:
    """Limit this process's PoCL threads to `compute_units`, before its first OpenCL call.

    PoCL 3 runs a sub-device's work on all of its threads; capping its thread pool is what
    really limits the cores used. Never above the cores there are, so that a request for more
    is refused by the device check rather than quietly granted."""
    if compute_units:
        os.environ.setdefault("POCL_MAX_PTHREAD_COUNT", str(min(compute_units, os.cpu_count() or 1)))


def tile_windows(width: int, height: int, tiles: tuple[int, int] | None) -> list[tuple[int, int, int, int]]:
    """The (x0, y0, x1, y1) windows of a COLS x ROWS grid, row by row."""
    cols, rows = tiles or (1, 1)
    if cols > width or rows > height:
        raise ValueError(f"--tiles {cols}x{rows} cuts a {width}x{height} image into tiles under a "
                         f"pixel: at most {width}x{height}")
    xs = [k * width // cols for k in range(cols + 1)]
    ys = [k * height // rows for k in range(rows + 1)]
    return [(xs[i], ys[j], xs[i + 1], ys[j + 1]) for j in range(rows) for i in range(cols)]


# ---- rendering a shot ---------------------------------------------------------------------

class FrameRenderer:
    """Renders shots of recipes with one Renderer (one OpenCL context and program, built once)
    and keeps the last recipe's mesh (whose acceleration structure the Renderer keeps on the
    device while the mesh is the same), its scene and the camera framed on the grown forest.
    A chunk of frames of one scene is grown once; growth stages in increasing order grow on
    from the last, and a fully grown forest keeps its still mesh alone (its branches are freed
    before the acceleration structure is built) unless it sways in a wind: then it is kept to
    pose, each shot at its moment, framed on the still mesh.

    `announce` hears the Renderer's, the forest's and the haze's notes; `timings`, where given,
    adds up the seconds of each stage ("kernel build", "growth", "mesh", "pose", and the Renderer's
    "acceleration build", "blas build", "tlas build", "render") and the "rays" traced; `bars`
    shows the growth on a terminal."""

    def __init__(self, device=None, compute_units=None, work_group_size=None, accel=DEFAULT_ACCEL,
                 build=DEFAULT_BUILDER, announce: Callable[[str], None] | None = None,
                 timings: dict | None = None, bars: bool = False):
        from ..trace.render import Renderer
        self.announce, self.timings, self.bars = announce, timings, bars
        start = time.perf_counter()
        self.renderer = Renderer(device=device, compute_units=compute_units,
                                 work_group_size=work_group_size, accel=accel, build=build,
                                 announce=announce)
        self._add("kernel build", time.perf_counter() - start)
        self._recipe = self._forest = self._steps = self._mesh = self._framing = self._scene = None
        self._species = None     # each tree's species, for the species AOV

    def _add(self, stage: str, amount) -> None:
        if self.timings is not None:
            self.timings[stage] = self.timings.get(stage, 0) + amount

    def _grow(self, recipe: Recipe, steps: dict[str, int]) -> None:
        """Have the mesh of the recipe's forest grown `steps` per species, growing on from the
        kept forest where it is not already further."""
        if recipe != self._recipe:
            self._recipe, self._forest, self._steps, self._mesh = recipe, None, None, None
            self._framing = self._scene = self._species = None
        if self._mesh is not None and self._steps == steps:
            return
        start = time.perf_counter()
        if self._forest is None or any(self._steps[s] > n for s, n in steps.items()):
            self._mesh = None
            self._forest = recipe.make_forest(iterations=0, announce=self.announce)
            self._steps = dict.fromkeys(steps, 0)
            self._species = self._forest.species_of_tree
        more = {s: n - self._steps[s] for s, n in steps.items()}
        if any(more.values()):
            self._mesh = None
            bar = progress_bar("growing", max(more.values())) if self.bars else None
            self._forest.grow(iterations=more, progress=(lambda done, total: bar.update(1)) if bar else None)
            if bar:
                bar.close()
            self._steps = dict(steps)
        self._add("growth", time.perf_counter() - start)
        start = time.perf_counter()
        self._mesh = self._forest.to_mesh()
        self._add("mesh", time.perf_counter() - start)
        if steps == recipe.steps() and recipe.wind is None:   # nothing grows on or sways
            self._forest = None

    def _framing_camera(self) -> Camera:
        """The recipe's camera framed on its fully grown forest (kept; a growth stage's frame
        grows a whole forest once to frame it)."""
        if self._framing is None:
            recipe = self._recipe
            grown = self._mesh if self._steps == recipe.steps() else recipe.make_forest().to_mesh()
            self._framing = Camera.framing(grown, position=recipe.camera, look_at=recipe.look_at,
                                           fov_deg=recipe.fov, aspect=recipe.width / recipe.height,
                                           view=recipe.view, sun=recipe.sun_light())
        return self._framing

    def scene(self, recipe: Recipe, shot: dict):
        """The shot's Scene (the same object for every tile of it)."""
        steps = recipe.steps()
        if "stage" in shot:
            k, stages = shot["stage"]
            steps = {s: n * k // stages for s, n in steps.items()}
        self._grow(recipe, steps)
        key = json.dumps(shot, sort_keys=True)
        if self._scene is not None and self._scene[0] == key and self._scene[1] is self._mesh:
            return self._scene[2]
        mesh, wind = self._mesh, recipe.wind_model()
        if wind is not None:
            start = time.perf_counter()
            mesh = self._forest.posed(wind, shot.get("time", recipe.moment()))
            self._add("pose", time.perf_counter() - start)
        start = time.perf_counter()
        if "camera" in shot:
            view = {"camera": tuple(shot["camera"]), "look_at": tuple(shot["look_at"]), "fov": shot["fov"]}
        elif not shot or shot.get("own_view"):
            view = {}
        else:
            base = self._framing_camera()
            view = {"camera": _turned(base, shot.get("turn", 0.0)), "look_at": base.look_at,
                    "fov": base.fov_deg}
        if "sun" in shot:
            view["sun_elevation"], view["sun_azimuth"] = shot["sun"]
        scene = Recipe({**recipe.values, **view}).make_scene(mesh, announce=self.announce,
                                                            framed_on=self._mesh)
        self._scene = (key, self._mesh, scene)
        self._add("mesh", time.perf_counter() - start)
        return scene

    def render(self, recipe: Recipe, shot: dict, window=None,
               progress: Callable[[int], None] | None = None, linear: bool = False,
               aovs=()) -> tuple[np.ndarray, dict]:
        """The shot's image (or the window (x0, y0, x1, y1) of it), as uint8 (h, w, 3), or with
        `linear` float32 in linear light, and its `aovs` (AOVS' names and "species": each
        tree's species number, -1 for what is not a planted tree); `progress(rows)` follows
        the rows it finishes."""
        scene = self.scene(recipe, shot)
        asked = [name for name in aovs if name != "species"]
        if "species" in aovs and "instance" not in asked:
            asked.append("instance")
        out = self.renderer.render(scene, progress=progress, stats=True, window=window,
                                   linear=linear, aovs=asked)
        image, layers, stats = out if asked else (out[0], {}, out[1])
        for stage in ("acceleration build", "blas build", "tlas build", "render", "rays"):
            self._add(stage, stats[stage])
        if "species" in aovs:
            tree = layers["instance"]
            planted = (tree >= 0) & (tree < len(self._species))
            layers["species"] = np.where(planted, self._species[np.where(planted, tree, 0)],
                                         -1).astype(np.int32)
        return image, {name: layers[name] for name in aovs}


def _turned(camera: Camera, degrees: float) -> tuple:
    """The camera's position turned about the vertical through its look-at point."""
    if degrees % 360.0 == 0.0:  # the still's own camera, to the last bit
        return camera.position
    (x, y, z), (cx, _, cz) = camera.position, camera.look_at
    a = math.radians(degrees)
    dx, dz = x - cx, z - cz
    return (cx + dx * math.cos(a) + dz * math.sin(a), y, cz - dx * math.sin(a) + dz * math.cos(a))


# ---- jobs: frames and tiles, grouped into tasks -------------------------------------------

@dataclass(frozen=True)
class Job:
    """What to render: a recipe, a shot per frame, the tiles of each frame and how to trace."""

    recipe: Recipe
    shots: tuple
    tiles: tuple[int, int] | None = None
    device: str | None = None
    compute_units: int | None = None
    work_group_size: int | None = None
    accel: str = DEFAULT_ACCEL
    build: str = DEFAULT_BUILDER
    linear: bool = False        # pictures in linear light (float32), for EXR and 16-bit PNG
    aovs: tuple = ()            # layers beside each picture (FrameRenderer.render)

    @classmethod
    def from_args(cls, args, recipe: Recipe, shots, linear: bool = False, aovs=()) -> "Job":
        """The job of a command's parsed run flags (--tiles, the device and the accel); a
        --tiles grid finer than the picture is a ValueError before anything renders."""
        job = cls(recipe, tuple(shots), tiles=args.tiles, device=args.device,
                  compute_units=args.compute_units, work_group_size=args.work_group_size,
                  accel=args.accel, build=args.build, linear=linear, aovs=tuple(aovs))
        job.windows()
        return job

    def windows(self) -> list[tuple[int, int, int, int]]:
        """Each frame's tiles (ValueError naming --tiles where they are under a pixel)."""
        return tile_windows(self.recipe.width, self.recipe.height, self.tiles)

    def frame_digest(self, frame: int) -> str:
        """A hash of what makes the frame's pixels (not of how they were spread over devices,
        tiles or work-groups: those give the same bytes)."""
        made_of = {"recipe": self.recipe.to_dict(), "shot": self.shots[frame], "accel": self.accel,
                   "forestcl": __version__, "kernels": kernel_digest()}
        return hashlib.sha256(json.dumps(made_of, sort_keys=True).encode()).hexdigest()[:32]

    def tasks(self, frames: Iterable[int], chunk: int) -> list[dict]:
        """The tasks for these frames: `chunk` items (a frame's tile, or a whole frame) each, in
        frame order, as small dicts of plain values: the recipe's settings, the items, how to
        trace, whether in linear light, forestcl's version and the kernels' hash."""
        windows = self.windows()
        items = [{"frame": f, "shot": self.shots[f], "window": list(w)} for f in frames for w in windows]
        head = {"forestcl": __version__, "kernels": kernel_digest(), "recipe": self.recipe.to_dict(),
                "render": {"device": self.device, "compute_units": self.compute_units,
                           "work_group_size": self.work_group_size, "accel": self.accel,
                           "build": self.build}, "linear": self.linear, "aovs": list(self.aovs)}
        return [{**head, "items": items[i:i + chunk]} for i in range(0, len(items), chunk)]


def task_label(task: dict) -> str:
    """'frame 3' or 'frames 3-5': what a task renders, for messages."""
    frames = sorted({item["frame"] for item in task["items"]})
    if len(frames) > 1:
        return f"frames {frames[0]}-{frames[-1]}"
    return f"frame {frames[0]}"


def render_task(task: dict, renderer: FrameRenderer,
                rows: Callable[[dict], Callable[[int], None] | None] | None = None) -> list[dict]:
    """Render a task's items: [{"frame", "window", "image", "aovs", "seconds"}, ...]; `rows(item)`,
    where given, is the progress callback for the item."""
    recipe = Recipe.from_dict(task["recipe"])
    out = []
    for item in task["items"]:
        start = time.perf_counter()
        image, layers = renderer.render(recipe, item["shot"], window=tuple(item["window"]),
                                        progress=rows(item) if rows else None,
                                        linear=task["linear"], aovs=task["aovs"])
        out.append({"frame": item["frame"], "window": item["window"], "image": image,
                    "aovs": layers, "seconds": time.perf_counter() - start})
    return out


class _RowBars:
    """A "rendering" bar per frame on a terminal, over the rows of all its tiles in every pass
    (a tile's rows come once per pass: Renderer.render), with the tile's pass beside it when
    there are several."""

    def __init__(self, tasks: list[dict]):
        self.rows: dict[int, int] = {}
        self.passes: dict[int, int] = {}
        for task in tasks:
            passes = len(sample_passes(Recipe.from_dict(task["recipe"]).spp))
            for item in task["items"]:
                x0, y0, x1, y1 = item["window"]
                self.rows[item["frame"]] = self.rows.get(item["frame"], 0) + (y1 - y0) * passes
                self.passes[item["frame"]] = passes
        self.bar, self.frame = None, None

    def __call__(self, item: dict):
        if not sys.stderr.isatty():
            return None
        frame, passes = item["frame"], self.passes[item["frame"]]
        x0, y0, x1, y1 = item["window"]
        done = 0

        def update(n: int) -> None:
            nonlocal done
            if frame != self.frame:
                self.close()
                self.bar, self.frame = progress_bar("rendering", self.rows[frame], unit="row"), frame
            if passes > 1:
                self.bar.set_postfix_str(f"pass {min(passes, done // (y1 - y0) + 1)}/{passes}",
                                         refresh=False)
            done += n
            self.bar.update(n)
        return update

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        self.bar, self.frame = None, None


class InProcess:
    """Runs tasks one after another in this process, on one FrameRenderer (`renderer`, else
    one made by the first task); with `bars`, a terminal shows each frame's rows."""

    def __init__(self, renderer: FrameRenderer | None = None, bars: bool = False):
        self._renderer, self._bars = renderer, bars

    def results(self, tasks: list[dict]) -> Iterator[list[dict]]:
        bars = _RowBars(tasks) if self._bars else None
        try:
            for task in tasks:
                if self._renderer is None:
                    self._renderer = FrameRenderer(**task["render"])
                yield render_task(task, self._renderer, rows=bars)
        finally:
            if bars:
                bars.close()


def assemble(job: Job, tasks: list[dict], results: Iterable[list[dict]],
             write: Callable[[int, np.ndarray, dict], None]) -> None:
    """Put each frame and its AOVs together from its tiles as they arrive and
    `write(frame, image, aovs)` it as soon as it is whole."""
    tiles_of = {}
    for task in tasks:
        for item in task["items"]:
            tiles_of[item["frame"]] = tiles_of.get(item["frame"], 0) + 1
    frames = {}
    for result in results:
        for part in result:
            f = part["frame"]
            layers = {"image": part["image"], **part["aovs"]}
            if f not in frames:
                frames[f] = {name: np.empty((job.recipe.height, job.recipe.width) + a.shape[2:], a.dtype)
                             for name, a in layers.items()}
            x0, y0, x1, y1 = part["window"]
            for name, a in layers.items():
                frames[f][name][y0:y1, x0:x1] = a
            tiles_of[f] -= 1
            if tiles_of[f] == 0:
                whole = frames.pop(f)
                write(f, whole.pop("image"), whole)


def run_job(job: Job, executor, write: Callable[[int, np.ndarray, dict], None],
            frames: Iterable[int] | None = None, chunk: int = 1) -> None:
    """Render these frames of the job (default: all) on the executor, `chunk` items a task,
    and `write(frame, image, aovs)` each as soon as it is whole."""
    tasks = job.tasks(range(len(job.shots)) if frames is None else frames, chunk)
    assemble(job, tasks, executor.results(tasks), write)


# ---- frames on disk -----------------------------------------------------------------------
# Each frame is written as it arrives, atomically, to DIR/frame_0000.png, ... with two PNG
# text chunks: FRAME_KEY, a digest of everything that makes the frame (the recipe, the shot,
# the accel mode, forestcl's version and its kernel sources), and PIXELS_KEY, a digest of its
# pixels. `--resume` skips a frame whose file holds both and whose pixels still hash to the
# second: it is that frame, whole.

def pixels_digest(image: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(image).tobytes()).hexdigest()[:32]


def frame_is_right(path: Path, digest: str) -> bool:
    """Whether the file is the frame with this digest, whole."""
    from PIL import Image
    try:
        with Image.open(path) as png:
            text = getattr(png, "text", {})
            if text.get(FRAME_KEY) != digest:
                return False
            return text.get(PIXELS_KEY) == pixels_digest(np.asarray(png.convert("RGB")))
    except (OSError, ValueError, SyntaxError):   # missing, unreadable or not a PNG
        return False


def render_frames(job: Job, folder: Path, executor, chunk: int = 1, resume: bool = False,
                  announce: Callable[[Path], None] = print) -> list[Path]:
    """Render every frame of the job into `folder` (made if missing), each written atomically
    as it arrives and announced; with `resume`, frames already there and right are kept.
    Returns the frames' paths in order."""
    folder.mkdir(exist_ok=True)
    paths = [folder / FRAME_NAME.format(f) for f in range(len(job.shots))]
    digests = [job.frame_digest(f) for f in range(len(job.shots))]
    todo = [f for f in range(len(paths)) if not (resume and frame_is_right(paths[f], digests[f]))]
    bar = progress_bar("frames", len(paths), unit="frame")
    if bar:
        bar.update(len(paths) - len(todo))

    def write(frame: int, image: np.ndarray, aovs: dict) -> None:
        save_png(image, paths[frame], text={FRAME_KEY: digests[frame], PIXELS_KEY: pixels_digest(image)})
        announce(paths[frame])
        if bar:
            bar.update(1)

    try:
        run_job(job, executor, write, frames=todo, chunk=chunk)
    finally:
        if bar:
            bar.close()
    return paths
