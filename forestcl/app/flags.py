"""The command line's value types and flags, the one place every front end takes them from.

Holds the argparse `Parser` (one-line errors, a SettingError), the value types (`int_in`,
`real_in`, `color`, coordinates, lights, tiles, scheduler addresses), each of which names the
flag's allowed form in its message, and the groups of flags: the scene's, the view's, how a
render runs (the device), the animation's, where it runs (the cluster's) and the config files'.
`setting_argv` and `describe` turn flags into text and plain data for the recipe and the window.

Imports nothing else in app/ (it is the bottom of app/, beside config.py); from the rest of
forestcl only the constants and registries that bound the flags, and the species mix that
checks --preset.
"""

from __future__ import annotations

import argparse
import math
import os
import re

from ..model.cover import MAX_DENSITY as MAX_COVER_DENSITY, PLANTS_PER_AREA as COVER_PER_AREA
from ..model.forest import MAX_TREES
from ..model.species import SpeciesMix
from ..model.surround import SURROUNDS
from ..model.terrain import MAX_RESOLUTION, TERRAIN_PRESETS
from ..model.wind import MAX_SPEED, MAX_TIME, Wind
from ..params import COORD_LIMIT, PRESETS, TREE_CHOICES, TREE_INT_RANGES, TREE_REAL_RANGES
from ..trace.registry import ACCELS, BUILDERS, DEFAULT_ACCEL, DEFAULT_BUILDER
from ..trace.scene import AOVS, AUTO_EXPOSURE_MOST, DEFAULT_SKY_SAMPLES, MAX_BOUNCES, MAX_EXPOSURE, \
    MAX_SKY_SAMPLES, MAX_SPP, SHADINGS, VIEWS
from ..trace.sky import MIN_VISIBILITY

MAX_INTENSITY = 1e6
# --prototypes auto: up to this many trees each is unique; above, this many prototypes, which
# keeps the growth and the memory of a landscape of trees bounded by the prototypes, not the
# trees.
AUTO_UNIQUE_TREES = 100
AUTO_PROTOTYPES = 64
# The default ground holds the default forest's 20 trees; more trees get more ground.
ROOMY_TREES = 20
# --visibility auto: this many times the ground's larger side, so a forest of any size keeps
# most of its contrast while the land beyond fades into the sky towards the horizon.
AUTO_VISIBILITY_SPANS = 100.0
MAX_FRAMES = 10_000     # what four digits in a frame's file name number
MAX_CHUNK = 1000        # frames or tiles in one task of a cluster
# The growth and mesh parameters without a flag of their own above, each a flag of the same
# name and TreeParams' range (the preset's value when not given).
MORE_TREE_PARAMS = {
    "split_decay": "makes deeper branches split sooner",
    "directedness": "blend of the leaf-density direction and noise when choosing a split plane",
    "local_depth": "how many ancestors the leaf-density search climbs",
    "tropism": "bends new branches up towards the light",
    "apical_dominance": "share of its thickening feed the leader passes on up (conifers)",
    "phyllotaxis": "degrees each split's plane turns from its parent's, 0 for leaf density",
    "whorl_size": "side branches the leader puts out at one point, then a full internode",
    "taper": "end radius of a tip branch over its start radius",
    "length_scale": "scale of branch lengths in the mesh",
    "width_scale": "radius of a fresh twig in the mesh, over sqrt(0.1 / pi)",
    "radius_exponent": "da Vinci's exponent D: a branch's r^D is the sum of its children's",
    "flare": "how far the root flare widens the trunk's foot (Weber and Penn)",
    "ring_segments": "segments of each branch ring",
    "leaf_min_depth": "leaf cards on twigs at least this deep",
    "leaves_per_branch": "leaf cards per leafy twig",
    "leaf_orders": "the last orders of twigs that carry leaves (1: the tips alone)",
    "leaf_cluster": "leaves in a cluster about one point of a twig",
    "leaf_angle": "degrees a leaf's blade tilts down from level, about",
    "leaf_size": "leaf card length",
    "leaf_spread": "how far leaf clusters scatter off their twig",
    "leaf_width": "leaf card width over its length (narrow for needles)",
    "leaf_shape": "the leaf's outline, cut out of each card",
    "bark_pattern": "the bark drawn over its colour, flat for none",
    "leaves_per_card": "leaves (or needle bundles) on a card: up to 8 a spray along a stalk, more a twig's leaf mosaic",
}


class SettingError(ValueError):
    """A bad setting: one line naming the flag (or setting) and what is allowed."""


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one SettingError line, and whose values may start
    with a minus sign."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # Let coordinate lists such as "-30,-30,30,30" be values, not unknown flags.
        self._negative_number_matcher = re.compile(r"^-\d[\d.,:eE+-]*$|^-\.\d[\d.,:eE+-]*$")

    def error(self, message):  # one line, no usage block
        raise SettingError(message)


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


def color(text: str) -> tuple[float, float, float]:
    """A CSS colour name or #rrggbb, as RGB in [0, 1]."""
    from PIL import ImageColor      # here: every command parses flags, few name a colour
    try:
        rgb = ImageColor.getrgb(text)
    except ValueError:
        rgb = None
    if rgb is None or max(rgb[:3]) > 255 or min(rgb[:3]) < 0:
        raise argparse.ArgumentTypeError(f"must be a CSS colour name or #rrggbb, got {text!r}")
    return tuple(c / 255.0 for c in rgb[:3])


color.kind = "colour"   # what describe() calls it, and the window builds a colour picker for


def wind(text: str) -> tuple[float, float]:
    """SPEED[,DIRECTION]: m/s and the compass degrees it blows from (Wind's default)."""
    speed, _, direction = text.partition(",")
    try:
        values = (float(speed), float(direction) if direction else Wind.direction)
    except ValueError:
        values = (math.nan, math.nan)
    if not (0.0 <= values[0] <= MAX_SPEED and 0.0 <= values[1] <= 360.0):
        raise argparse.ArgumentTypeError(
            f"must be SPEED[,DIRECTION]: m/s in [0, {MAX_SPEED:g}] and the compass degrees it "
            f"blows from in [0, 360] ({Wind.direction:g}, from the west), got {text!r}")
    return values


wind.kind, wind.range = "wind", (0.0, MAX_SPEED, False, False)   # the window: a speed slider, a direction slider

def int_in(lo: int, hi: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or not lo <= value <= hi:
            raise argparse.ArgumentTypeError(f"must be an integer in [{lo}, {hi}], got {text!r}")
        return value
    parse.kind, parse.range = "int", (lo, hi, False, False)   # what a window shows as a slider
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
    parse.kind, parse.range = "real", (lo, hi, lo_open, hi_open)
    return parse


def visibility(text: str):
    """'auto', 'none' or a distance."""
    if text in ("auto", "none"):
        return text
    try:
        return real_in(MIN_VISIBILITY, 1e7)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be auto, none or a distance in [{MIN_VISIBILITY:g}, "
                                         f"1e+07], got {text!r}") from None


def exposure(text: str):
    """'auto' or stops."""
    if text == "auto":
        return text
    try:
        return real_in(-MAX_EXPOSURE, MAX_EXPOSURE)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be auto or stops in [{-MAX_EXPOSURE:g}, "
                                         f"{MAX_EXPOSURE:g}], got {text!r}") from None


# The layers `render --aov` writes: the renderer's, and each planted tree's species.
AOV_NAMES = (*AOVS, "species")


def aov_list(text: str) -> tuple[str, ...]:
    """NAME,NAME,...: layers of AOV_NAMES, each once, in AOV_NAMES' order."""
    names = [name.strip() for name in text.split(",")]
    unknown = [name for name in names if name not in AOV_NAMES]
    if unknown or not text.strip():
        raise argparse.ArgumentTypeError(f"must be layers from {','.join(AOV_NAMES)} separated by "
                                         f"commas, got {text!r}")
    return tuple(name for name in AOV_NAMES if name in names)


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


def ground_cover_density(text: str):
    """'auto', 'none' or a density in (0, MAX_COVER_DENSITY]."""
    if text in ("auto", "none"):
        return text
    try:
        return real_in(0.0, MAX_COVER_DENSITY, lo_open=True)(text)
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"must be auto, none or a number in (0, {MAX_COVER_DENSITY:g}], "
                                         f"got {text!r}") from None


def tile_grid(text: str) -> tuple[int, int]:
    """COLSxROWS, each in [1, 4096]."""
    cols, _, rows = text.lower().partition("x")
    try:
        grid = int(cols), int(rows)
    except ValueError:
        grid = (0, 0)
    if not all(1 <= n <= 4096 for n in grid):
        raise argparse.ArgumentTypeError(f"must be COLSxROWS, each an integer in [1, 4096], got {text!r}")
    return grid


def cores() -> int:
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def scheduler_address(text: str) -> str:
    """tcp://HOST:PORT, tls://HOST:PORT or HOST:PORT, PORT in [1, 65535]."""
    match = re.fullmatch(r"(?:(tcp|tls)://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9._-]+):(\d{1,5})", text)
    if not match or not 1 <= int(match[3]) <= 65535:
        raise argparse.ArgumentTypeError(f"must be tcp://HOST:PORT (or tls://, or HOST:PORT) with "
                                         f"PORT in [1, 65535], got {text!r}")
    return text if match[1] else f"tcp://{text}"


# ---- the flags --------------------------------------------------------------------------

def scene_flags() -> argparse.ArgumentParser:
    p = Parser(add_help=False)
    g = p.add_argument_group("forest")
    g.add_argument("-n", "--trees", type=int_in(1, MAX_TREES), default=20, help="number of trees (20); as many as this machine's memory holds")
    g.add_argument("--seed", type=int_in(0, 2**63 - 1), default=0, help="random seed (0)")
    g.add_argument("--preset", type=preset_spec, metavar="NAME|NAME:SHARE,...",
                   help=f"tree look: {', '.join(PRESETS)} (ordinary; on mountains birch in the "
                        f"valleys and spruce higher up), or a species mix such as "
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
    g.add_argument("--tree-color", type=color, metavar="COLOUR", help="bark colour")
    g.add_argument("--leaf-color", type=color, metavar="COLOUR", help="leaf colour")
    g.add_argument("--ground-color", type=color, metavar="COLOUR", help="ground colour")
    g = p.add_argument_group("growth and mesh")
    for name, help in MORE_TREE_PARAMS.items():
        if name in TREE_CHOICES:
            g.add_argument("--" + name.replace("_", "-"), choices=TREE_CHOICES[name],
                           help=f"{help}: {', '.join(TREE_CHOICES[name])} (the preset's)")
            continue
        if name in TREE_INT_RANGES:
            kind = int_in(*TREE_INT_RANGES[name])
        else:
            lo, hi, lo_open, hi_open = TREE_REAL_RANGES[name]
            kind = real_in(lo, hi, lo_open, hi_open)
        g.add_argument("--" + name.replace("_", "-"), type=kind, help=f"{help} (the preset's)")
    g = p.add_argument_group("terrain")
    g.add_argument("--terrain", choices=tuple(TERRAIN_PRESETS), default="plain",
                   help="ground shape: plain (the paper's flat ground), hills, mountains")
    g.add_argument("--terrain-height", type=real_in(0.0, 1e5),
                   help="height of the terrain's highest point over its lowest (the preset's "
                        "share of the bounds' larger side: mountains 24 over 80, 544 over 2,000)")
    g.add_argument("--terrain-seed", type=int_in(0, 2**63 - 1), help="terrain seed (--seed)")
    g.add_argument("--terrain-resolution", type=int_in(1, MAX_RESOLUTION),
                   help="grid cells along each side (enough for the finest ridges, 128 to 512)")
    g.add_argument("--max-slope", type=real_in(0.0, 90.0), default=90.0,
                   help="no tree on ground steeper than this, in degrees (90)")
    g.add_argument("--ground-cover", type=ground_cover_density, default="auto",
                   metavar="DENSITY|auto|none",
                   help="grass, ferns, herbs and leaf litter on the ground of the bounds, DENSITY "
                        f"times {COVER_PER_AREA:g} patches a square unit in the open, in "
                        f"(0, {MAX_COVER_DENSITY:g}]; auto (default): 1 with --view ground, none "
                        "from the air")
    g.add_argument("--surround", choices=SURROUNDS,
                   help="what stands past the bounds to the horizon: forest (more of the same, "
                        "trees near the bounds and a canopy beyond) or open, bare land (forest "
                        "on hills and mountains, open on plain)")
    g = p.add_argument_group("wind")
    g.add_argument("--wind", type=wind, metavar="SPEED[,DIRECTION]",
                   help=f"the trees sway in a wind of SPEED m/s (0 to {MAX_SPEED:g}) from DIRECTION, "
                        f"compass degrees as the sun's azimuth ({Wind.direction:g}: from the west)")
    g.add_argument("--gusts", type=real_in(0.0, 1.0),
                   help=f"how much the wind's strength varies over the forest and in time, 0 to 1 "
                        f"({Wind.gusts:g})")
    g.add_argument("--turbulence", type=real_in(0.0, 1.0),
                   help=f"how much trees sway across the wind and leaves flutter, 0 to 1 "
                        f"({Wind.turbulence:g})")
    g.add_argument("--time", type=real_in(0.0, MAX_TIME), metavar="SECONDS",
                   help="the moment in the wind, animate's first frame (0)")
    return p


def view_flags() -> argparse.ArgumentParser:
    p = Parser(add_help=False)
    g = p.add_argument_group("view and lights")
    g.add_argument("--background", type=color, metavar="COLOUR",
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
    g.add_argument("--visibility", type=visibility, default="auto", metavar="DIST|auto|none",
                   help=f"haze: the distance at which a level view at the ground keeps 2%% of its "
                        f"contrast; auto (default): {AUTO_VISIBILITY_SPANS:g} times the ground's "
                        f"larger side; none: clear air")
    g.add_argument("--fog", type=real_in(0.0, 10.0), metavar="DENSITY",
                   help="the haze as a density instead: extinction per scene unit at the ground "
                        "(0: clear air)")
    g.add_argument("--fog-falloff", type=real_in(0.0, 10.0), default=0.0, metavar="PER_UNIT",
                   help="how fast the haze thins with height above the ground (0: evenly)")
    g.add_argument("--sky-samples", type=int_in(0, MAX_SKY_SAMPLES), default=DEFAULT_SKY_SAMPLES,
                   help=f"sky light: rays per hit towards the sky, which darken what it cannot "
                        f"see ({DEFAULT_SKY_SAMPLES}; 0: one constant ambient light and a fill light)")
    g.add_argument("--bounces", type=int_in(0, MAX_BOUNCES), default=0, metavar="K",
                   help=f"path tracing: K diffuse bounces per camera ray, light reflected between "
                        f"trees and ground (0 to {MAX_BOUNCES}; 0, the default: sky light alone); "
                        f"noisy: use with --spp 16 or more")
    g.add_argument("--shading", choices=SHADINGS, default="smooth",
                   help="smooth (default): normals interpolated across each triangle, so trunks "
                        "and hills look round; flat: one normal per triangle, as in the paper")
    g.add_argument("--view", choices=VIEWS, default="aerial",
                   help="default camera: aerial (a three-quarter view with the horizon) or ground "
                        "(at head height inside the forest, looking across it)")
    g.add_argument("--spp", type=int_in(1, MAX_SPP), default=1,
                   help=f"samples per pixel on a fixed stratified pattern, 1 to {MAX_SPP} (1)")
    g.add_argument("--exposure", type=exposure, default="auto", metavar="EV|auto",
                   help=f"the camera's exposure in stops: the picture's light times 2 to the EV; "
                        f"auto (default): a dark view (in a wood) brightened by up to "
                        f"{AUTO_EXPOSURE_MOST:g} stops, one in the open left at 0")
    g.add_argument("--width", type=int_in(1, 16384), default=1280, help="image width (1280)")
    g.add_argument("--height", type=int_in(1, 16384), default=720, help="image height (720)")
    return p


def run_flags() -> argparse.ArgumentParser:
    """How `render` runs: the device, the acceleration structure, timings, growth stages."""
    p = Parser(add_help=False)
    g = p.add_argument_group("device")
    g.add_argument("-t", "--work-group-size", type=int_in(1, 4096),
                   help="OpenCL local size (the paper's threads; default: 64, a render tile)")
    g.add_argument("--compute-units", type=int_in(1, 4096), help="compute units to use (all)")
    g.add_argument("--device", metavar="P:D|NAME", help="OpenCL device: platform:device index or a "
                   "name fragment such as intel or pocl (default: PYOPENCL_CTX, else PoCL's CPU device)")
    g.add_argument("-v", "--verbose", action="store_true",
                   help="print the device's whole build log (on an error, and its warnings)")
    g.add_argument("--accel", choices=tuple(ACCELS), default=DEFAULT_ACCEL,
                   help=_choices_help(ACCELS, DEFAULT_ACCEL))
    g.add_argument("--build", choices=tuple(BUILDERS), default=DEFAULT_BUILDER,
                   help="who builds the BVHs: " + _choices_help(BUILDERS, DEFAULT_BUILDER))
    g.add_argument("-b", "--benchmark", action="store_true", help="print the time of every stage")
    g.add_argument("--stages", type=int_in(1, 999),
                   help="render K growth stages, OUT_001.png ... plus an animated GIF")
    g.add_argument("--tiles", type=tile_grid, metavar="COLSxROWS",
                   help="render the image in COLS x ROWS tiles, one at a time, and put them "
                        "together (the same bytes; device memory for one tile only)")
    return p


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
    kind.add_argument("--frames", type=frames, metavar="FRAMES",
                      help="the forest swaying in the --wind, FRAMES frames 1/--fps s apart")
    g = p.add_argument_group("frames")
    g.add_argument("-o", "--output", default="frames", metavar="DIR",
                   help="folder for frame_0000.png, ... (frames; made if missing)")
    g.add_argument("--video", metavar="OUT.gif|webp|mp4",
                   help="also an animation of every frame (.mp4 needs the video extra)")
    g.add_argument("--fps", type=int_in(1, 100), default=24,
                   help="frames per second of --video and of the wind's clock (24)")
    g.add_argument("--resume", action="store_true",
                   help="skip frames already in DIR with the right content")
    return p


def cluster_flags() -> Parser:
    p = Parser(add_help=False)
    g = p.add_argument_group("where it runs (default: this process)")
    where = g.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int_in(1, cores()), metavar="N",
                       help=f"start a local Dask cluster of N worker processes (at most the "
                            f"{cores()} cores), each with cores/N PoCL threads")
    where.add_argument("--scheduler", type=scheduler_address, metavar="tcp://HOST:8786",
                       help="use a running Dask scheduler and its workers")
    g.add_argument("--chunk", type=int_in(1, MAX_CHUNK), default=1, metavar="K",
                   help="frames (or tiles) per task: a task grows its scene once (1)")
    return p


def config_flags() -> Parser:
    """--config and --dump-config: every flag from a file, and the settings in effect to one."""
    p = Parser(add_help=False)
    p.add_argument("--config", metavar="SCENE.toml|json", help="read every flag from a file")
    p.add_argument("--dump-config", metavar="SCENE.toml|json",
                   help="write the settings in effect to a file (to reproduce a picture exactly)")
    return p


# ---- flags as text and as data -----------------------------------------------------------

def _choices_help(choices: dict[str, str], default: str) -> str:
    """A flag's help from the registry's descriptions: `name (default): what it is; ...`."""
    return "; ".join(f"{name}{' (default)' if name == default else ''}: {what}"
                     for name, what in choices.items())


def dests(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
    return {a.dest: a for a in parser._actions if a.option_strings and a.dest != "help"}


def setting_argv(action: argparse.Action, value) -> list[str]:
    """A setting's value as the flag(s) that say it: `--flag=text`, repeated for a list of a
    repeatable flag, the bare flag or nothing for a switch."""
    flag = action.option_strings[-1]
    if isinstance(action, argparse._StoreTrueAction):
        if not isinstance(value, bool):
            raise SettingError(f"{action.dest} must be true or false, got {value!r}")
        return [flag] if value else []
    items = value if isinstance(action, argparse._AppendAction) and isinstance(value, list) else [value]
    return [f"{flag}={_text(item)}" for item in items]


def describe(parser: argparse.ArgumentParser) -> list[dict]:
    """Every setting of `parser` as plain data, for a front end to build its controls from:
    name, flag, group, kind (int, real, colour, choice, switch or text), range (lo, hi, lo_open,
    hi_open) where the type has one, choices, the parsed default, help, whether it repeats."""
    titles = {id(a): g.title for g in parser._action_groups for a in g._group_actions}
    out = []
    for dest, action in dests(parser).items():
        kind = ("switch" if isinstance(action, argparse._StoreTrueAction) else
                "choice" if action.choices else getattr(action.type, "kind", "text"))
        out.append({"name": dest, "flag": action.option_strings[-1], "group": titles.get(id(action)),
                    "kind": kind, "range": getattr(action.type, "range", None),
                    "choices": list(action.choices) if action.choices else None,
                    "default": action.default, "help": action.help,
                    "repeats": isinstance(action, argparse._AppendAction)})
    return out


def _text(value) -> str:
    if isinstance(value, (list, tuple)):
        return ",".join(_text(v) for v in value)
    return str(value)
