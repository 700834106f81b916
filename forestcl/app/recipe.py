"""A recipe: every setting of a scene, from the command line's flags, a dict or a TOML/JSON file,
validated once by the same rules, with the methods that make its forest and its scene.

One recipe serves every front end: the command line parses its flags into one, a window or a
worker on a cluster makes one from a dict (a few hundred bytes that regrow the same forest bit
for bit). Settings are named after the long flags (`trees`, `seed`, `preset`, `ratio`, ...,
with `_` for `-`); values may be the flags' text or plain numbers, lists and booleans.

Imports flags and config; nothing else in app/.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Callable, Mapping

from . import config as config_files
from .flags import (AUTO_PROTOTYPES, AUTO_UNIQUE_TREES, AUTO_VISIBILITY_SPANS, MORE_TREE_PARAMS,
                    ROOMY_TREES, Parser, SettingError, dests, scene_flags, setting_argv, view_flags)
from ..geometry.skin import Posed
from ..model.forest import DEFAULT_BOUNDS, Forest, check_memory
from ..model.species import SpeciesMix
from ..model.terrain import Terrain, land_shape
from ..model.wind import Wind
from ..params import COORD_LIMIT
from ..trace.scene import DEFAULT_SUN, Camera, Light, Scene, SunLight, default_lights
from ..trace.sky import Fog

# Below this much contrast left at the point the camera looks at, the fog hides the forest.
HIDDEN_CONTRAST = 0.3
# The settings of the wind the forest sways in (not of the forest itself).
WIND_SETTINGS = ("wind", "gusts", "turbulence", "time")


def recipe_parser() -> Parser:
    """A parser of the recipe's flags alone (what from_dict checks settings with)."""
    return Parser(prog="recipe", parents=[scene_flags(), view_flags()], add_help=False)


def _flag_text(key: str, value):
    """A parsed value back in its flag's own text form."""
    if key in ("tree_color", "leaf_color", "ground_color", "background"):
        return "#" + "".join(f"{round(255 * c):02x}" for c in value)
    if key == "bounds":
        return ",".join(repr(v) for corner in value for v in corner)
    if key in ("camera", "look_at", "wind"):
        return ",".join(repr(v) for v in value)
    if key in ("light", "sun"):
        return ",".join(repr(v) for v in value[0]) + f":{value[1]!r}"
    return value


def default_bounds(trees: int):
    """-40,-40,40,40 for up to ROOMY_TREES trees; for more, a square as dense, so that
    `-n 100000` is a landscape rather than 100,000 trees on one field, up to the coordinates'
    limit (past some 125 M trees, denser)."""
    (x0, z0), (x1, z1) = DEFAULT_BOUNDS
    half = min(0.5 * (x1 - x0) * math.sqrt(max(1.0, trees / ROOMY_TREES)), COORD_LIMIT)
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
        if v["wind"] is None and any(v[k] is not None for k in WIND_SETTINGS):
            raise SettingError("--gusts, --turbulence and --time shape a wind: give --wind "
                               "SPEED[,DIRECTION] too")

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
        by_dest = dests(parser)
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
        by_dest = dests(recipe_parser())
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
        mix = SpeciesMix.of(self.preset, terrain=self.terrain_model)
        return mix.replace_params(**changes) if changes else mix

    @cached_property
    def terrain_model(self) -> Terrain | None:
        """The terrain the forest stands on (None on plain ground)."""
        if self.terrain == "plain":
            return None
        self.check_memory()     # before the terrain, the first of the work
        return Terrain(self.terrain, bounds=self.ground_bounds(), y=self.y,
                       seed=self.seed if self.terrain_seed is None else self.terrain_seed,
                       **self._terrain_shape())

    def _terrain_shape(self) -> dict:
        """The terrain's shape as the flags give it: its height and resolution, where given."""
        return {k: v for k, v in (("height", self.terrain_height),
                                  ("resolution", self.terrain_resolution)) if v is not None}

    def check_memory(self) -> None:
        """ValueError where this machine's memory cannot hold the forest (forest.check_memory),
        naming -n; the terrain and make_forest check first."""
        shape = (None if self.terrain == "plain"
                 else land_shape(self.terrain, self.ground_bounds(), **self._terrain_shape()))
        relief = shape is not None and shape.height > 0.0
        check_memory("-n/--trees", self.trees, self.ground_bounds(), self.prototype_count(),
                     0 if shape is None else shape.resolution ** 2,
                     self.surround == "forest" or (self.surround is None and relief),
                     grown=self.iterations != 0)

    def ground_bounds(self):
        """--bounds, or default_bounds for the number of trees."""
        return self.bounds if self.bounds is not None else default_bounds(self.trees)

    def prototype_count(self) -> int | None:
        """P, or None for unique trees, after `auto`'s rule."""
        if self.prototypes == "unique" or (self.prototypes == "auto" and self.trees <= AUTO_UNIQUE_TREES):
            return None
        return AUTO_PROTOTYPES if self.prototypes == "auto" else self.prototypes

    def cover_density(self) -> float | None:
        """The ground cover's density, or None for none, after `auto`'s rule: 1 where the camera
        stands on the ground (--view ground), none from the air, where it would cost time for
        plants too small to see."""
        if self.ground_cover == "auto":
            return 1.0 if self.view == "ground" else None
        return None if self.ground_cover == "none" else self.ground_cover

    def steps(self) -> dict[str, int]:
        """Growth steps of a full growth, per species."""
        return {s.name: s.iterations if self.iterations is None else self.iterations
                for s in self.species().species}

    def make_forest(self, iterations: int | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    announce: Callable[[str], None] | None = None) -> Forest:
        """The forest, grown `iterations` steps (default: a full growth, steps()); `announce`
        hears that it instances, `progress(done, total)` follows the growth."""
        self.check_memory()
        forest = Forest.generate(self.trees, bounds=self.ground_bounds(), y=self.y, seed=self.seed,
                                 preset=self.species(), iterations=0, ground_color=self.ground_color,
                                 terrain=self.terrain_model, max_slope=self.max_slope,
                                 prototypes=self.prototype_count(), ground_cover=self.cover_density(),
                                 surround=self.surround)
        if forest.instanced and announce is not None:
            announce(f"{forest.n_trees} trees as instances of {forest.n_prototypes} prototypes "
                     f"(--prototypes unique makes every tree its own)")
        steps = self.steps()
        forest.grow(iterations=steps if iterations is None else {name: iterations for name in steps},
                    progress=progress)
        return forest

    def wind_model(self) -> Wind | None:
        """The wind the trees sway in (None: a still forest)."""
        if self.wind is None:
            return None
        shape = {k: v for k, v in (("gusts", self.gusts), ("turbulence", self.turbulence))
                 if v is not None}
        return Wind(self.wind[0], direction=self.wind[1], **shape)

    def moment(self) -> float:
        """--time: the seconds into the wind of the picture, or of an animation's first frame."""
        return 0.0 if self.time is None else self.time

    def sun_light(self) -> SunLight | None:
        """The sun: placed by --sun or by its angles, with its size; the default one unless
        only point lights are given."""
        sun_shape = {"angular_diameter": self.sun_size, "samples": self.sun_samples}
        if self.sun:
            return SunLight(self.sun[0], intensity=self.sun[1], **sun_shape)
        if not self.light or self.sun_elevation is not None or self.sun_azimuth is not None:
            return SunLight.from_angles(40.0 if self.sun_elevation is None else self.sun_elevation,
                                        225.0 if self.sun_azimuth is None else self.sun_azimuth,
                                        intensity=DEFAULT_SUN.intensity, color=DEFAULT_SUN.color,
                                        **sun_shape)
        return None

    def lights(self, camera: Camera) -> list:
        """The sun (sun_light) and point lights; the default sun and fill light when none are
        given."""
        sun = self.sun_light()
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
            (x0, z0), (x1, z1) = self.ground_bounds()
            return Fog.from_visibility(AUTO_VISIBILITY_SPANS * max(x1 - x0, z1 - z0), **shape)
        return Fog.from_visibility(self.visibility, **shape)

    def make_scene(self, forest, announce: Callable[[str], None] | None = None,
                   framed_on=None) -> Scene:
        """The forest as it is now, in the recipe's wind at its moment, with the recipe's camera
        (framed on the still forest where not given), lights, sky, fog and image. `forest` may
        also be a mesh of it (to_mesh(), or a Posed frame: posed()), framed on `framed_on`
        where given (the still mesh of a posed one, so that the camera stays put while the
        trees sway): a renderer keeps the
        acceleration structure of the same mesh from one view to the next. `announce` hears a
        warning when the haze hides what the camera looks at."""
        if isinstance(forest, Forest):
            framed_on = forest.to_mesh()
            wind = self.wind_model()
            mesh = framed_on if wind is None else forest.posed(wind, self.moment())
        else:
            mesh = forest
            if framed_on is None:      # a Posed frame (Forest.posed) frames on its still forest
                framed_on = forest.still if isinstance(forest, Posed) else forest
        camera = Camera.framing(framed_on, position=self.camera, look_at=self.look_at, fov_deg=self.fov,
                                aspect=self.width / self.height, view=self.view, sun=self.sun_light())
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
                     sky_samples=self.sky_samples, shading=self.shading, bounces=self.bounces,
                     exposure=self.exposure)
