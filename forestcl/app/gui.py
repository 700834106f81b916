"""`forestcl gui`: the paper's parameter window as a local web page.

The server holds one Renderer in one worker thread, the RenderWorker (OpenCL objects are
neither thread-safe to share nor picklable), and the forest it last grew. The page posts a
request (generate, grow or draw, with every setting of the panel); the worker runs only the
newest request and abandons an older one at its next progress point. Each request's events
(progress, draft, final, done or error or superseded) are kept with it and streamed to the page
as server-sent events, so a page that subscribes late still sees them all, in order.

Every setting is checked by the recipe and the command line's own flags; the server reads and
writes no path the page names, and answers only requests whose Host and Origin are its own.

Imports config, flags and recipe; no other front end (the command line starts it, not the
other way round).
"""

from __future__ import annotations

import asyncio
import ipaddress
import itertools
import json
import os
import re
import shlex
import sys
import threading
import time
import traceback
from collections import OrderedDict
from importlib import resources

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import FileResponse, JSONResponse, PlainTextResponse, Response, StreamingResponse
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from . import config as config_files
from .flags import (MORE_TREE_PARAMS, Parser, SettingError, describe, dests, run_flags,
                    scene_flags, setting_argv)
from .recipe import WIND_SETTINGS, Recipe, recipe_parser
from ..image import png_bytes
from ..params import PRESETS
from ..model.forest import DEFAULT_GROUND
from ..trace.scene import sample_passes

LOOPBACK = ("127.0.0.1", "localhost", "::1")
DEVICE_SETTINGS = ("compute_units", "work_group_size", "accel", "build")
DRAFT_SIDE = 320            # the draft's longer side at most, and at most a quarter of the final's,
                            # so that it comes back long before the final picture
MAX_BODY = 1 << 20          # far more than a panel's settings or a scene file take
KEEP_REQUESTS = 8           # requests whose events and pictures can still be fetched
POLL_SECONDS = 0.05         # how often an event stream looks for its request's new events
TERMINAL = ("done", "error", "superseded")

# The panel's sections, in order, and the settings in each (every recipe and device setting once).
SECTIONS = (
    ("Forest", ("trees", "seed", "preset", "prototypes", "iterations", "feed", "bounds", "y")),
    ("Growth", ("ratio", "spread", "split_size", "split_decay", "directedness", "local_depth",
                "tropism", "apical_dominance", "phyllotaxis", "whorl_size", "taper", "length_scale",
                "width_scale", "radius_exponent", "flare", "ring_segments")),
    ("Leaves", ("leaf_min_depth", "leaf_orders", "leaves_per_branch", "leaf_cluster", "leaf_size",
                "leaf_width", "leaf_spread", "leaf_angle", "leaf_shape", "leaves_per_card")),
    ("Colours", ("tree_color", "bark_pattern", "leaf_color", "ground_color", "background")),
    ("Terrain", ("terrain", "terrain_height", "terrain_seed", "terrain_resolution", "max_slope",
                 "ground_cover", "surround")),
    ("Wind", WIND_SETTINGS),
    ("Sun and lights", ("sun_elevation", "sun_azimuth", "sun_size", "sun_samples", "sun", "light")),
    ("Camera", ("view", "camera", "look_at", "fov")),
    ("Sky and fog", ("sky", "sky_samples", "bounces", "visibility", "fog", "fog_falloff")),
    ("Image", ("width", "height", "spp", "shading", "exposure")),
    ("Device", DEVICE_SETTINGS),
)
# Slider ends and steps for settings whose allowed range is too wide to slide through; the
# number box beside each slider still takes anything the recipe allows.
SLIDERS = {
    "trees": (1, 100, 1), "iterations": (0, 600, 1), "feed": (0.1, 5, 0.05),
    "ratio": (0.01, 0.99, 0.01), "spread": (0, 2, 0.01), "split_size": (0.2, 10, 0.05),
    "split_decay": (0, 0.2, 0.005), "directedness": (0, 1, 0.01), "local_depth": (0, 8, 1),
    "tropism": (0, 1, 0.01), "taper": (0.05, 1, 0.01), "length_scale": (0.1, 3, 0.05),
    "width_scale": (0.02, 1, 0.01), "radius_exponent": (2, 3, 0.05), "flare": (0, 3, 0.05),
    "ring_segments": (3, 32, 1), "leaf_min_depth": (0, 16, 1),
    "leaves_per_branch": (0, 40, 1), "leaf_size": (0.05, 3, 0.05), "leaf_spread": (0, 3, 0.05),
    "apical_dominance": (0, 0.99, 0.01), "phyllotaxis": (0, 359.5, 0.5), "whorl_size": (1, 8, 1),
    "leaf_width": (0.02, 1, 0.01), "leaf_orders": (1, 8, 1), "leaf_cluster": (1, 16, 1),
    "leaf_angle": (0, 90, 1), "leaves_per_card": (1, 64, 1),
    "terrain_height": (0, 3000, 1), "terrain_resolution": (1, 512, 1), "max_slope": (0, 90, 1),
    "sun_elevation": (0, 90, 1), "sun_azimuth": (0, 360, 1), "sun_size": (0, 10, 0.1),
    "sun_samples": (1, 64, 1), "sky_samples": (0, 32, 1), "fov": (5, 120, 1), "fog": (0, 0.1, 0.001),
    "fog_falloff": (0, 1, 0.01), "width": (64, 1920, 16), "height": (64, 1080, 16),
    "spp": (1, 16, 1), "compute_units": (1, os.cpu_count() or 1, 1),
    "wind": (0, 30, 0.5), "gusts": (0, 1, 0.05), "turbulence": (0, 1, 0.05), "time": (0, 60, 0.1),
}


def _hex(rgb) -> str:
    return "#" + "".join(f"{round(255 * c):02x}" for c in rgb)


def device_parser() -> Parser:
    """The command line's own device flags (compute units, work-group size, accel, build)."""
    return Parser(prog="gui", parents=[run_flags()], add_help=False)


def panel() -> dict:
    """What the page builds its controls from: the sections with every setting described, the
    sliders, and each preset's values (shown where a setting is left to the preset)."""
    rows = {row["name"]: row for row in describe(recipe_parser()) + describe(device_parser())}
    for name, row in rows.items():
        row["slider"] = SLIDERS.get(name)
    presets = {}
    for name, preset in PRESETS.items():
        p = preset.params
        values = {k: getattr(p, k) for k in ("ratio", "spread", "split_size", "feed", *MORE_TREE_PARAMS)}
        presets[name] = {"summary": preset.summary, "iterations": preset.iterations,
                         "tree_color": _hex(p.bark_color), "leaf_color": _hex(p.leaf_color), **values}
    return {"sections": [{"title": title, "settings": [rows[n] for n in names]} for title, names in SECTIONS],
            "presets": presets, "ground_color": _hex(DEFAULT_GROUND.color)}


def field_of(message: str) -> str | None:
    """The setting a SettingError's message names (`argument -n/--trees: ...`, `--sun and ...`,
    `unknown setting 'x'`), so the page can show it beside that control."""
    flags = {action.option_strings[-1]: action.dest
             for parser in (recipe_parser(), device_parser()) for action in parser._actions
             if action.option_strings}
    m = re.search(r"unknown setting '([^']*)'", message)
    if m:
        return m.group(1)
    for flag in re.findall(r"--[a-z][a-z-]*", message):
        if flag in flags:
            return flags[flag]
    return None


def _error(message: str, status: int = 400) -> JSONResponse:
    return JSONResponse({"error": message, "field": field_of(message)}, status_code=status)


def parse_settings(settings) -> tuple[Recipe, dict]:
    """The panel's settings as a recipe and the device settings, checked by the command line's
    rules; empty values leave a setting at its default. SettingError on a bad one."""
    if not isinstance(settings, dict):
        raise SettingError("settings must be a table of setting: value")
    settings = {str(k).replace("-", "_"): v for k, v in settings.items() if v not in ("", None, [])}
    device_actions = {a.dest: a for a in device_parser()._actions if a.dest in DEVICE_SETTINGS}
    argv = [arg for key, value in settings.items() if key in device_actions
            for arg in setting_argv(device_actions[key], value)]
    device_args = device_parser().parse_args(argv)
    device = {key: getattr(device_args, key) for key in DEVICE_SETTINGS}
    recipe = Recipe.from_dict({k: v for k, v in settings.items() if k not in device_actions})
    return recipe, device


def draft_of(recipe: Recipe) -> Recipe:
    """The same picture at most DRAFT_SIDE pixels and a quarter of the size on its longer side,
    one sample per pixel."""
    scale = min(0.25, DRAFT_SIDE / max(recipe.width, recipe.height))
    return recipe.replace(width=max(1, round(recipe.width * scale)),
                          height=max(1, round(recipe.height * scale)), spp=1)


class Superseded(Exception):
    """A newer request came; this one stops where it is."""


class RenderRequest:
    """One request of the page: what to do, its settings, and the events and pictures it
    produced."""

    def __init__(self, request_id: int, action: str, recipe: Recipe, device: dict, preview: bool):
        self.id, self.action, self.recipe = request_id, action, recipe
        self.device, self.preview = device, preview
        self.events: list[tuple[str, dict]] = []
        self.pictures: dict[str, bytes] = {}

    def emit(self, name: str, **data) -> None:
        self.events.append((name, {"job": self.id, **data}))   # list.append is atomic


class RenderWorker:
    """The worker thread, its Renderer and forest, and the requests it was sent."""

    ACTIONS = ("generate", "grow", "draw")

    def __init__(self):
        self._lock = threading.Condition()
        self._ids = itertools.count(1)
        self._requests: OrderedDict[int, RenderRequest] = OrderedDict()
        self._pending: RenderRequest | None = None
        self._latest = 0
        # Owned by the worker thread alone.
        self._renderer = None
        self._device: dict | None = None
        self._forest = None
        self._forest_key = None        # the forest's settings other than its growth steps
        self._forest_iterations = None
        self._forest_steps: dict[str, int] = {}
        self._grown = 0                # steps grown by "Grow and draw" since it was generated
        self._mesh = None              # (forest, its steps, its mesh)
        # What the page shows now, for the exports: (recipe as grown, PNG, mesh, device).
        self.shown = None
        threading.Thread(target=self._work, name="forestcl-gui-renderer", daemon=True).start()

    def submit(self, action: str, settings, preview: bool = False) -> RenderRequest:
        """Queue a request (SettingError before anything changes); it supersedes every older one."""
        if action not in self.ACTIONS:
            raise SettingError(f"action must be one of {', '.join(self.ACTIONS)}, got {action!r}")
        recipe, device = parse_settings(settings)
        with self._lock:
            request = RenderRequest(next(self._ids), action, recipe, device, bool(preview))
            self._requests[request.id] = request
            while len(self._requests) > KEEP_REQUESTS:
                self._requests.popitem(last=False)
            if self._pending is not None:   # never started: it ends here
                self._pending.emit("superseded", by=request.id)
            self._pending, self._latest = request, request.id
            self._lock.notify()
        return request

    def request(self, request_id: int) -> RenderRequest | None:
        return self._requests.get(request_id)

    def _warm_up(self) -> None:
        """Build the default device's renderer before the first click, so that the first
        picture does not wait for the kernels to compile."""
        from ..trace.render import Renderer
        device = parse_settings({})[1]
        try:
            self._renderer, self._device = Renderer(**device), device
        except (RuntimeError, ValueError):
            pass                       # the first request tries again and says what is wrong

    def _work(self) -> None:
        self._warm_up()
        while True:
            with self._lock:
                while self._pending is None:
                    self._lock.wait()
                request, self._pending = self._pending, None
            try:
                self._run(request)
                request.emit("done")
            except Superseded:
                request.emit("superseded", by=self._latest)
            except (ValueError, MemoryError, RuntimeError) as e:   # SettingError, DeviceError too
                request.emit("error", message=str(e), field=field_of(str(e)))
            except Exception as e:    # a bug: say so, and keep the worker for the next request
                traceback.print_exc()
                request.emit("error", message=f"internal error: {e!r}", field=None)

    def _check(self, request: RenderRequest) -> None:
        if request.id != self._latest:
            raise Superseded

    def _progress(self, request: RenderRequest, stage: str, total: int):
        """A progress callback for one stage that stops the request when a newer one came."""
        def report(done, _total=None):
            self._check(request)
            request.emit("progress", stage=stage, done=done, total=total)
        return report

    def _run(self, request: RenderRequest) -> None:
        from ..trace.render import Renderer

        recipe = request.recipe
        new_renderer = self._renderer is None or self._device != request.device
        if new_renderer:
            request.emit("progress", stage="kernel build", done=0, total=1)
            self._renderer = None
            self._renderer = Renderer(**request.device)
            self._device = request.device
        mesh, new_mesh = self._mesh_for(request)
        still, wind = mesh, recipe.wind_model()
        if wind is not None:           # posed at the moment; framed on the still forest
            request.emit("progress", stage="pose", done=0, total=1)
            mesh = self._mesh[0].posed(wind, recipe.moment())
            self._check(request)
        if new_renderer or new_mesh or wind is not None:   # built before the first band
            request.emit("progress", stage="build", done=0, total=1)
        scene_recipe = recipe.replace(iterations=self._iterations_grown())
        for kind, r in (("draft", draft_of(recipe)),) + ((("final", recipe),) if not request.preview else ()):
            t = time.perf_counter()
            scene = r.make_scene(mesh, framed_on=still)
            # The renderer reports each pass's rows (more than PASS_SPP samples take passes).
            passes = len(sample_passes(r.spp))
            report, rows = self._progress(request, f"render {kind}", r.height * passes), 0

            def bands(n):             # the renderer says how many rows each band finished
                nonlocal rows
                rows += n
                report(rows)

            def show(event, picture, image, query=""):
                request.pictures[picture] = png_bytes(image)
                camera = scene.camera
                request.emit(event, url=f"/api/jobs/{request.id}/{picture}.png{query}", width=r.width,
                             height=r.height, camera=list(camera.position),
                             look_at=list(camera.look_at), seconds=round(time.perf_counter() - t, 3))

            def refined(image, samples):   # a final of several passes shows each as a draft
                self._check(request)
                show("draft", "refined", image, f"?samples={samples}")
            image = self._renderer.render(scene, progress=bands,
                                          refined=refined if kind == "final" else None)
            show(kind, kind, image)
        self.shown = (scene_recipe, request.pictures["final" if not request.preview else "draft"], mesh,
                      request.device)

    def _mesh_for(self, request: RenderRequest):
        """The mesh of the forest the request draws, and whether it is new; the same object while
        the forest stays as it is, so that orbiting reuses the renderer's acceleration structure."""
        forest = self._forest_for(request)
        if self._mesh is not None and self._mesh[0] is forest and self._mesh[1] == forest.steps:
            return self._mesh[2], False
        request.emit("progress", stage="mesh", done=0, total=1)
        self._mesh = None
        self._mesh = (forest, forest.steps, forest.to_mesh())
        self._check(request)
        return self._mesh[2], True

    def _forest_for(self, request: RenderRequest):
        """The forest the request draws: a new one for Generate or when the forest's settings changed
        (a Grow then grows the new one), grown by the iterations field for Grow and draw."""
        recipe = request.recipe
        # The ground cover `auto` lays depends on the view.
        key = json.dumps({**{k: v for k, v in _forest_settings(recipe).items() if k != "iterations"},
                          "ground_cover": recipe.cover_density()}, sort_keys=True)
        fresh = self._forest is None or key != self._forest_key or request.action == "generate" or (
            request.action == "draw" and not self._grown and recipe.iterations != self._forest_iterations)
        if fresh:
            self._forest = None       # a half-grown forest is never drawn
            steps = max(recipe.steps().values())
            forest = recipe.make_forest(progress=self._progress(request, "growth", steps))
            self._forest, self._forest_key, self._forest_steps = forest, key, recipe.steps()
            self._forest_iterations, self._grown = recipe.iterations, 0
        if request.action != "grow":
            return self._forest
        steps = recipe.iterations if recipe.iterations is not None else max(recipe.steps().values())
        report = self._progress(request, "growth", steps)

        def grown(done, total):
            self._grown += 1          # counted step by step: a superseded Grow keeps what it grew
            report(done)
        self._forest.grow(iterations=steps, progress=grown)
        return self._forest

    def _iterations_grown(self):
        """The iterations setting that grows the current forest as it is, so that a saved scene
        makes the same picture; None (the presets' own) where its species grew unequal steps that
        no one setting says."""
        if not self._grown:
            return self._forest_iterations
        steps = set(self._forest_steps.values())
        return steps.pop() + self._grown if len(steps) == 1 else None


def _forest_settings(recipe: Recipe) -> dict:
    """The settings that shape the forest (the command line's scene flags), not the view nor
    the wind it sways in."""
    forest = dests(scene_flags())
    return {k: v for k, v in recipe.to_dict().items() if k in forest and k not in WIND_SETTINGS}


class OwnHostOnly:
    """Refuse (403) a request unless its Host is this server's port on localhost, an IP address
    or one of `names`, and its Origin, when it has one, is that same host: a page elsewhere can
    neither reach the server through a rebound DNS name nor post to it from its own origin."""

    def __init__(self, app, port: int, names=()):
        self.app, self.port, self.names = app, port, {"localhost", *names}

    def _own(self, host: str | None) -> bool:
        m = re.fullmatch(r"(\[[0-9a-fA-F:.]+\]|[^:\[\]]+)(?::(\d+))?", host or "")
        if m is None or int(m.group(2) or 80) != self.port:
            return False
        name = m.group(1).strip("[]")
        try:
            ipaddress.ip_address(name)       # DNS rebinding needs a name, never an address
            return True
        except ValueError:
            return name.lower() in self.names

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            headers = {k.decode("latin-1"): v.decode("latin-1") for k, v in scope["headers"]}
            host, origin = headers.get("host"), headers.get("origin")
            if not self._own(host) or (origin is not None and origin != f"http://{host}"):
                await PlainTextResponse("forbidden: this server answers its own page only",
                                        status_code=403)(scope, receive, send)
                return
        await self.app(scope, receive, send)


async def _body(request: Request) -> bytes:
    body = await request.body()
    if len(body) > MAX_BODY:
        raise SettingError(f"request too large: at most {MAX_BODY >> 10} KiB")
    return body


def create_app(port: int, names=()):
    """The web app, answering requests for `port` on localhost, an IP address or `names`."""
    worker = RenderWorker()
    static = resources.files("forestcl.app") / "static"

    async def index(request):
        return FileResponse(str(static / "index.html"), headers={"Cache-Control": "no-store"})

    async def settings(request):
        return JSONResponse(panel())

    async def submit(request):
        try:
            body = json.loads(await _body(request))
            if not isinstance(body, dict):
                raise SettingError("the request must be a JSON object")
            sent = worker.submit(body.get("action", "generate"), body.get("settings", {}),
                                 body.get("preview", False))
        except json.JSONDecodeError as e:
            return _error(f"the request is not JSON: {e}")
        except ValueError as e:       # SettingError and the recipe's other checks
            return _error(str(e))
        return JSONResponse({"job": sent.id, "events": f"/api/jobs/{sent.id}/events"}, status_code=202)

    def find(request) -> RenderRequest:
        found = worker.request(request.path_params["job"])
        if found is None:
            raise LookupError
        return found

    async def events(request):
        try:
            sent = find(request)
        except LookupError:
            return _error("no such job (only the newest few are kept)", 404)

        async def stream():
            done = 0
            while True:
                while done < len(sent.events):
                    name, data = sent.events[done]
                    done += 1
                    yield f"event: {name}\ndata: {json.dumps(data)}\n\n"
                    if name in TERMINAL:
                        return
                # The worker is a thread; looking every POLL_SECONDS is simpler than waking
                # every stream's event loop from it, and quick enough for a progress bar.
                await asyncio.sleep(POLL_SECONDS)

        return StreamingResponse(stream(), media_type="text/event-stream",
                                 headers={"Cache-Control": "no-store"})

    async def picture(request):
        try:
            data = find(request).pictures[request.path_params["kind"]]
        except (LookupError, KeyError):
            return _error("no such picture", 404)
        return Response(data, media_type="image/png", headers={"Cache-Control": "no-store"})

    async def export(request):
        if worker.shown is None:
            return _error("nothing drawn yet: Generate first", 404)
        recipe, png, mesh, device = worker.shown
        name = request.path_params["name"]
        if name == "forest.png":
            data, media = png, "image/png"
        elif name == "forest.glb":
            import trimesh
            from ..geometry.export import to_scene
            from ..trace.scene import planted     # the forest, as `export` writes it
            data = await asyncio.to_thread(lambda: trimesh.exchange.gltf.export_glb(to_scene(planted(mesh))))
            media = "model/gltf-binary"
        elif name == "scene.toml":
            data, media = config_files.dumps({**recipe.to_dict(), **device}, ".toml").encode(), "application/toml"
        elif name == "command.txt":
            flags = recipe.to_argv() + [arg for key in DEVICE_SETTINGS if device[key] is not None
                                        for arg in setting_argv(_device_action(key), device[key])]
            data, media = (shlex.join(["forestcl", "render", "-o", "forest.png", *flags]) + "\n").encode(), "text/plain"
        else:
            return _error(f"no export {name!r}: forest.png, forest.glb, scene.toml or command.txt", 404)
        return Response(data, media_type=media,
                        headers={"Content-Disposition": f'attachment; filename="{name}"'})

    async def load(request):
        """A scene file's text (the page reads the file the user picked) back as settings."""
        try:
            text = (await _body(request)).decode("utf-8")
            data = json.loads(text) if text.lstrip().startswith("{") else tomllib.loads(text)
            recipe, device = parse_settings(data)
        except (UnicodeDecodeError, tomllib.TOMLDecodeError, json.JSONDecodeError) as e:
            return _error(f"not a TOML or JSON scene file: {e}")
        except ValueError as e:
            return _error(str(e))
        return JSONResponse({"settings": {**recipe.to_dict(),
                                          **{k: v for k, v in device.items() if v is not None}}})

    routes = [
        Route("/", index),
        Route("/api/settings", settings),
        Route("/api/jobs", submit, methods=["POST"]),
        Route("/api/jobs/{job:int}/events", events),
        Route("/api/jobs/{job:int}/{kind:str}.png", picture),
        Route("/api/export/{name:str}", export),
        Route("/api/load", load, methods=["POST"]),
        Mount("/static", StaticFiles(directory=str(static)), name="static"),
    ]
    return OwnHostOnly(Starlette(routes=routes), port, names)


def _device_action(key: str):
    return next(a for a in device_parser()._actions if a.dest == key)


def serve(host: str, port: int, open_browser: bool = True) -> None:
    """Run the window's server until interrupted, and open the page in a browser."""
    import uvicorn
    url = f"http://{'127.0.0.1' if host in ('0.0.0.0', '::') else host}:{port}/"
    if host not in LOOPBACK:
        print(f"forestcl: WARNING: serving on {host}, not only this machine: anyone who can reach "
              f"port {port} there can use this window and this computer's time", file=sys.stderr)
    app = create_app(port, names=(host,))
    server = uvicorn.Server(uvicorn.Config(app, host=host, port=port, log_level="warning"))
    print(f"forestcl: the window is at {url} (Ctrl+C ends it)", flush=True)
    if open_browser:
        import webbrowser
        threading.Timer(1.0, webbrowser.open, (url,)).start()
    server.run()
