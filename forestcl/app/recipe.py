"""A recipe: every setting of a scene, from the command line's flags, a dict or a TOML/JSON file,
validated once by the same rules, with the methods that make its forest and its scene.

One recipe serves every front end: the command line parses its flags into one, a window or a
worker on a cluster makes one from a dict (a few hundred bytes that regrow the same forest bit
for bit). Settings are named after the long flags (`trees`, `seed`, `preset`, `ratio`, ...,
with `_` for `-`); values may be the flags' text or plain numbers, lists and booleans.
"""

from __future__ import annotations

import argparse
import math
import re
from dataclasses import dataclass
from typing import Callable, Mapping

from PIL import ImageColor

from . import config as config_files
from ..model.forest import DEFAULT_BOUNDS, MAX_TREES, Forest
from ..params import COORD_LIMIT, PRESETS, TREE_INT_RANGES, TREE_REAL_RANGES
from ..trace.scene import (DEFAULT_SKY_SAMPLES, DEFAULT_SUN, MAX_BOUNCES, MAX_SKY_SAMPLES, MAX_SPP,
                           SHADINGS, VIEWS, Camera, Light, Scene, SunLight, default_lights)
from ..trace.sky import MIN_VISIBILITY, Fog
from ..model.species import SpeciesMix
from ..model.terrain import TERRAIN_PRESETS, Terrain

MAX_INTENSITY = 1e6
# --prototypes auto: up to this many trees each is unique; above, this many prototypes, which
# keeps 100,000 trees within seconds and a couple of GB.
AUTO_UNIQUE_TREES = 100
AUTO_PROTOTYPES = 64
# The default ground holds the default forest's 20 trees; more trees get more ground.
ROOMY_TREES = 20
# --visibility auto: this many times the ground's larger side, so a forest of any size keeps
# most of its contrast while the land beyond fades into the sky towards the horizon.
AUTO_VISIBILITY_SPANS = 100.0
# Below this much contrast left at the point the camera looks at, the fog hides the forest.
HIDDEN_CONTRAST = 0.3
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
    "width_scale": "scale of branch radii in the mesh",
    "ring_segments": "segments of each branch ring",
    "leaf_min_depth": "leaf cards on tip branches at least this deep",
    "leaves_per_branch": "leaf cards per tip branch",
    "leaf_size": "leaf card length",
    "leaf_spread": "how far leaves scatter around the tip",
    "leaf_width": "leaf card width over its length (narrow for needles)",
}


class SettingError(ValueError):
    """A bad setting: one line naming the flag (or setting) and what is allowed."""


class Parser(argparse.ArgumentParser):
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


def colour(text: str) -> tuple[float, float, float]:
    """A CSS colour name or #rrggbb, as RGB in [0, 1]."""
    try:
        rgb = ImageColor.getrgb(text)
    except ValueError:
        rgb = None
    if rgb is None or max(rgb[:3]) > 255 or min(rgb[:3]) < 0:
        raise argparse.ArgumentTypeError(f"must be a CSS colour name or #rrggbb, got {text!r}")
    return tuple(c / 255.0 for c in rgb[:3])


colour.kind = "colour"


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


# ---- the flags --------------------------------------------------------------------------

def scene_flags() -> argparse.ArgumentParser:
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
    g = p.add_argument_group("growth and mesh")
    for name, help in MORE_TREE_PARAMS.items():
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
                   help="height of the terrain's highest point over its lowest (the preset's)")
    g.add_argument("--terrain-seed", type=int_in(0, 2**63 - 1), help="terrain seed (--seed)")
    g.add_argument("--terrain-resolution", type=int_in(1, 4096),
                   help="grid cells along each side (the preset's, 128)")
    g.add_argument("--max-slope", type=real_in(0.0, 90.0), default=90.0,
                   help="no tree on ground steeper than this, in degrees (90)")
    return p


def view_flags() -> argparse.ArgumentParser:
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
    g.add_argument("--width", type=int_in(1, 16384), default=1280, help="image width (1280)")
    g.add_argument("--height", type=int_in(1, 16384), default=720, help="image height (720)")
    return p


# ---- the recipe -------------------------------------------------------------------------

def recipe_parser() -> Parser:
    """A parser of the recipe's flags alone (what from_dict checks settings with)."""
    return Parser(prog="recipe", parents=[scene_flags(), view_flags()], add_help=False)


def _dests(parser: argparse.ArgumentParser) -> dict[str, argparse.Action]:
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
    for dest, action in _dests(parser).items():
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


def _flag_text(key: str, value):
    """A parsed value back in its flag's own text form."""
    if key in ("tree_color", "leaf_color", "ground_color", "background"):
        return "#" + "".join(f"{round(255 * c):02x}" for c in value)
    if key == "bounds":
        return ",".join(repr(v) for corner in value for v in corner)
    if key in ("camera", "look_at"):
        return ",".join(repr(v) for v in value)
    if key in ("light", "sun"):
        return ",".join(repr(v) for v in value[0]) + f":{value[1]!r}"
    return value


def default_bounds(trees: int):
    """-40,-40,40,40 for up to ROOMY_TREES trees; for more, a square as dense, so that
    `-n 100000` is a landscape rather than 100,000 trees on one field."""
    (x0, z0), (x1, z1) = DEFAULT_BOUNDS
    half = 0.5 * (x1 - x0) * math.sqrt(max(1.0, trees / ROOMY_TREES))
    return (-half, -half), (half, half)


@dataclass(frozen=True)
class Recipe:
    """Every setting of a scene, parsed and checked: `values` maps each setting (the long flag's
    name with `_`) to its value, None where the flag's default behaviour applies. Settings read
    as attributes too (`recipe.trees`)."""

    values: Mapping[str, object]

    def __post_init__(self):
        v = self.values
        if v["sun"] and (v["sun_elevation"] is not None or v["sun_azimuth"] is not None):
            raise SettingError("--sun and --sun-elevation/--sun-azimuth both place the sun; give one")
        if v["fog"] is not None and v["visibility"] != "auto":
            raise SettingError("--fog and --visibility both set the haze; give one")
        if v["terrain"] == "plain" and (v["terrain_height"] is not None
                                        or v["terrain_resolution"] is not None):
            raise SettingError("--terrain-height and --terrain-resolution shape a terrain: "
                               "give --terrain hills or --terrain mountains too")

    def __getattr__(self, name):
        try:
            return self.values[name]
        except KeyError:
            raise AttributeError(name) from None

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> "Recipe":
        """The recipe's settings out of parsed flags (which may hold others, or lack some: a
        command without view flags gets their defaults)."""
        defaults = vars(recipe_parser().parse_args([]))
        return cls({key: getattr(args, key, default) for key, default in defaults.items()})

    @classmethod
    def from_dict(cls, settings: Mapping) -> "Recipe":
        """From {setting: value}; unknown settings and bad values are a SettingError."""
        parser = recipe_parser()
        by_dest = _dests(parser)
        argv = []
        for key, value in settings.items():
            action = by_dest.get(str(key).replace("-", "_"))
            if action is None:
                raise SettingError(f"unknown setting {key!r}; allowed: "
                                   f"{', '.join(k.replace('_', '-') for k in by_dest)}")
            argv += setting_argv(action, value)
        return cls.from_args(parser.parse_args(argv))

    @classmethod
    def from_file(cls, path) -> "Recipe":
        """From a TOML or JSON file of settings (what `--dump-config` writes)."""
        return cls.from_dict(config_files.load(path))

    def replace(self, **changes) -> "Recipe":
        """This recipe with some settings changed (None restores a setting's default), checked
        again."""
        settings = {**self.to_dict(), **changes}
        return Recipe.from_dict({k: v for k, v in settings.items() if v is not None})

    def to_argv(self) -> list[str]:
        """The flags that make this recipe on the command line (`--trees=3`, ...)."""
        by_dest = _dests(recipe_parser())
        return [arg for key, value in self.to_dict().items() for arg in setting_argv(by_dest[key], value)]

    def to_dict(self) -> dict:
        """The settings that are set, in the flags' text forms: from_dict() of it is this recipe."""
        out = {}
        for key, value in self.values.items():
            if value is not None:
                out[key] = [_flag_text(key, v) for v in value] if key == "light" else _flag_text(key, value)
        return out

    def species(self) -> SpeciesMix:
        """The preset or mix with the recipe's changes applied to every species."""
        changes = {k: v for k, v in (("ratio", self.ratio), ("spread", self.spread),
                                     ("split_size", self.split_size), ("feed", self.feed),
                                     ("bark_color", self.tree_color), ("leaf_color", self.leaf_color),
                                     *((name, self.values[name]) for name in MORE_TREE_PARAMS))
                   if v is not None}
        mix = SpeciesMix.of(self.preset)
        return mix.replace_params(**changes) if changes else mix

    def prototype_count(self) -> int | None:
        """P, or None for unique trees, after `auto`'s rule."""
        if self.prototypes == "unique" or (self.prototypes == "auto" and self.trees <= AUTO_UNIQUE_TREES):
            return None
        return AUTO_PROTOTYPES if self.prototypes == "auto" else self.prototypes

    def steps(self) -> dict[str, int]:
        """Growth steps of a full growth, per species."""
        return {s.name: s.iterations if self.iterations is None else self.iterations
                for s in self.species().species}

    def make_forest(self, iterations: int | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    announce: Callable[[str], None] | None = None) -> Forest:
        """The forest, grown `iterations` steps (default: a full growth, steps()); `announce`
        hears that it instances, `progress(done, total)` follows the growth."""
        terrain = None
        ground = self.bounds if self.bounds is not None else default_bounds(self.trees)
        if self.terrain != "plain":
            shape = {k: v for k, v in (("height", self.terrain_height),
                                       ("resolution", self.terrain_resolution)) if v is not None}
            terrain = Terrain(self.terrain, bounds=ground, y=self.y,
                              seed=self.seed if self.terrain_seed is None else self.terrain_seed, **shape)
        forest = Forest.generate(self.trees, bounds=ground, y=self.y, seed=self.seed,
                                 preset=self.species(), iterations=0, ground_color=self.ground_color,
                                 terrain=terrain, max_slope=self.max_slope,
                                 prototypes=self.prototype_count())
        if forest.instanced and announce is not None:
            announce(f"{forest.n_trees} trees as instances of {forest.n_prototypes} prototypes "
                     f"(--prototypes unique makes every tree its own)")
        steps = self.steps()
        forest.grow(iterations=steps if iterations is None else {name: iterations for name in steps},
                    progress=progress)
        return forest

    def lights(self, camera: Camera) -> list:
        """The sun (placed by --sun or by its angles, with its size) and point lights; the
        default sun and fill light when none are given."""
        sun_shape = {"angular_diameter": self.sun_size, "samples": self.sun_samples}
        sun = None
        if self.sun:
            sun = SunLight(self.sun[0], intensity=self.sun[1], **sun_shape)
        elif not self.light or self.sun_elevation is not None or self.sun_azimuth is not None:
            sun = SunLight.from_angles(40.0 if self.sun_elevation is None else self.sun_elevation,
                                       225.0 if self.sun_azimuth is None else self.sun_azimuth,
                                       intensity=DEFAULT_SUN.intensity, color=DEFAULT_SUN.color,
                                       **sun_shape)
        if not (self.light or self.sun):
            return list(default_lights(camera, sun, fill=self.sky_samples == 0))
        points = [Light(pos, intensity=power) for pos, power in self.light or ()]
        return [light for light in (sun, *points) if light is not None]

    def fog_in_effect(self) -> Fog | None:
        """The haze: --fog's density, --visibility's distance, or by default one that keeps a
        forest of any size clear (AUTO_VISIBILITY_SPANS times the ground's larger side)."""
        shape = {"falloff": self.fog_falloff, "height": self.y}
        if self.fog is not None:
            return Fog(self.fog, **shape) if self.fog > 0 else None
        if self.visibility == "none":
            return None
        if self.visibility == "auto":
            (x0, z0), (x1, z1) = self.bounds if self.bounds is not None else default_bounds(self.trees)
            return Fog.from_visibility(AUTO_VISIBILITY_SPANS * max(x1 - x0, z1 - z0), **shape)
        return Fog.from_visibility(self.visibility, **shape)

    def make_scene(self, forest, announce: Callable[[str], None] | None = None) -> Scene:
        """The forest as it is now with the recipe's camera (framed on it where not given),
        lights, sky, fog and image. `forest` may also be its mesh (to_mesh()): a renderer keeps
        the acceleration structure of the same mesh from one view to the next. `announce`
        hears a warning when the haze hides what the camera looks at."""
        mesh = forest.to_mesh() if isinstance(forest, Forest) else forest
        camera = Camera.framing(mesh, position=self.camera, look_at=self.look_at, fov_deg=self.fov,
                                aspect=self.width / self.height, view=self.view)
        fog = self.fog_in_effect()
        if fog is not None and announce is not None:
            distance = math.dist(camera.position, camera.look_at)
            # Judged as if the air were as dense all the way as at the ground: a falloff only
            # clears the view from above.
            if math.exp(-fog.density * distance) < HIDDEN_CONTRAST:
                announce(f"warning: the haze (visibility {fog.visibility:.4g}) leaves under "
                         f"{HIDDEN_CONTRAST:.0%} contrast at the point the camera looks at, "
                         f"{distance:.4g} away; --visibility auto suits a forest of any size")
        return Scene(mesh, camera=camera, lights=self.lights(camera), background=self.background,
                     width=self.width, height=self.height, sky=self.sky, fog=fog, spp=self.spp,
                     sky_samples=self.sky_samples, shading=self.shading, bounces=self.bounces)
