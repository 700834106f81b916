"""Validated parameters: the growth model, the mesh, materials, and the presets.

Defaults follow the paper's model, and where the paper is vague the public model it follows
(Nick McDonald's transport-oriented growth tree, 2020): ratio 0.6, spread 0.45, split size
2.5, split decay 0.01, directedness 0.5, local depth 2, feed 1.0 per step, taper 0.6,
12 ring segments. Radii, the root flare and the leaves are not the paper's: they are
calibrated so each preset's lone tree measures as a real tree of its kind does
(scripts/measure_trees.py).

Also the check_* helpers that every layer's validation uses, so that a bad value gets the same
message wherever it is given. Imports only the standard library: every stage may use it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from numbers import Integral, Real

# float32 keeps about 7 digits: past 1e5 scene units a twig's width is lost.
COORD_LIMIT = 1e5

# Material ids shared by the mesh, the exporters and the kernels. GROUND is grass on a terrain.
BARK, LEAF, GROUND, ROCK, SNOW = 0, 1, 2, 3, 4
# The kernel's procedural bark patterns (kernels/bark.cl), numbered in this order; "flat" is
# the material's plain colour.
BARK_PATTERNS = ("flat", "ordinary", "oak", "birch", "spruce", "japanese", "northern")

# The leaf outlines the kernels cut out of a leaf card (kernels/leaf.cl), numbered as there:
# "card" keeps the whole card (no outline).
LEAF_SHAPES = ("card", "ovate", "lobed", "serrate", "palmate", "needles", "frond")
MAX_LEAVES_PER_CARD = 64    # leaves (or needle bundles) on one card: a spray, or a twig's mosaic


def check_real(name: str, value, lo=None, hi=None, *, lo_open=False, hi_open=False) -> float:
    """Return `value` as a float, or raise ValueError naming `name` and the allowed range."""
    lo_s = "-inf" if lo is None else repr(lo)
    hi_s = "inf" if hi is None else repr(hi)
    allowed = f"{'(' if lo_open or lo is None else '['}{lo_s}, {hi_s}{')' if hi_open or hi is None else ']'}"
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a finite number in {allowed}, got {value!r}")
    value = float(value)
    ok = math.isfinite(value)
    if ok and lo is not None:
        ok = value > lo if lo_open else value >= lo
    if ok and hi is not None:
        ok = value < hi if hi_open else value <= hi
    if not ok:
        raise ValueError(f"{name} must be a finite number in {allowed}, got {value!r}")
    return value


def check_int(name: str, value, lo=None, hi=None) -> int:
    """Return `value` as an int, or raise ValueError naming `name` and the allowed range."""
    allowed = f"an integer in [{'-inf' if lo is None else lo}, {'inf' if hi is None else hi}]"
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    value = int(value)
    if (lo is not None and value < lo) or (hi is not None and value > hi):
        raise ValueError(f"{name} must be {allowed}, got {value!r}")
    return value


def check_bounds(bounds) -> tuple[tuple[float, float], tuple[float, float]]:
    """((x_min, z_min), (x_max, z_max)) as floats, or ValueError naming what is wrong."""
    try:
        (x0, z0), (x1, z1) = bounds
    except (TypeError, ValueError):
        raise ValueError(f"bounds must be ((x_min, z_min), (x_max, z_max)), got {bounds!r}") from None
    x0, z0, x1, z1 = (check_real(f"bounds {n}", v, -COORD_LIMIT, COORD_LIMIT)
                      for n, v in zip(("x_min", "z_min", "x_max", "z_max"), (x0, z0, x1, z1)))
    if x0 >= x1:
        raise ValueError(f"bounds need x_min < x_max, got x_min={x0:g}, x_max={x1:g}")
    if z0 >= z1:
        raise ValueError(f"bounds need z_min < z_max, got z_min={z0:g}, z_max={z1:g}")
    return (x0, z0), (x1, z1)


def check_choice(name: str, value, choices) -> str:
    """Return `value` if it is one of `choices`, or raise ValueError naming `name` and them."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {', '.join(choices)}; got {value!r}")
    return value


def check_color(name: str, value) -> tuple[float, float, float]:
    """Return an RGB triple in [0, 1], or raise ValueError naming `name`."""
    try:
        rgb = tuple(value)
    except TypeError:
        raise ValueError(f"{name} must be three numbers in [0, 1] (r, g, b), got {value!r}") from None
    if len(rgb) != 3:
        raise ValueError(f"{name} must be three numbers in [0, 1] (r, g, b), got {value!r}")
    return tuple(check_real(f"{name}[{i}]", c, 0.0, 1.0) for i, c in enumerate(rgb))


@dataclass(frozen=True)
class Material:
    """A surface: colour, highlight colour and the ambient, diffuse and specular coefficients.

    Not in the paper: `translucency`, the share of the diffuse light arriving on the far side
    that passes through, tinted by the colour (leaves); `variation`, how much the colour
    varies, per object and per pair of triangles (a leaf card) when `noise_scale` is 0, else
    by noise over the world with features about `noise_scale` across (ground), whose pattern
    `noise_seed` picks; `soil`, how far the colour turns to bare soil and leaf litter under
    the trees' crowns (ground); `outline`, the leaf shape (LEAF_SHAPES) the kernels cut out of
    each of its triangles' card coordinates, `leaves_per_card` of them on a card ("card": the
    whole card, as every other material); `bark_pattern`, one of BARK_PATTERNS, the bark the
    kernel draws over the colour in a tube's own coordinates ("flat": none)."""

    color: tuple = (0.5, 0.5, 0.5)
    specular_color: tuple = (1.0, 1.0, 1.0)
    ka: float = 0.25
    kd: float = 0.75
    ks: float = 0.05
    shininess: float = 16.0
    translucency: float = 0.0
    variation: float = 0.0
    noise_scale: float = 0.0
    noise_seed: int = 0
    soil: float = 0.0
    outline: str = "card"
    leaves_per_card: int = 1
    bark_pattern: str = "flat"

    def __post_init__(self):
        object.__setattr__(self, "color", check_color("color", self.color))
        object.__setattr__(self, "specular_color", check_color("specular_color", self.specular_color))
        for name in ("ka", "kd", "ks", "translucency", "variation", "soil"):
            object.__setattr__(self, name, check_real(name, getattr(self, name), 0.0, 1.0))
        object.__setattr__(self, "shininess", check_real("shininess", self.shininess, 1.0, 4096.0))
        object.__setattr__(self, "noise_scale", check_real("noise_scale", self.noise_scale, 0.0, 1e6))
        object.__setattr__(self, "noise_seed", check_int("noise_seed", self.noise_seed, 0, 2**32 - 1))
        check_choice("outline", self.outline, LEAF_SHAPES)
        check_int("leaves_per_card", self.leaves_per_card, 1, MAX_LEAVES_PER_CARD)
        check_choice("bark_pattern", self.bark_pattern, BARK_PATTERNS)


# (name, lo, hi, lo_open, hi_open) for every real-valued TreeParams field.
TREE_REAL_RANGES = {
    "ratio": (0.0, 1.0, True, True),
    "spread": (0.0, 10.0, False, False),
    "split_size": (0.0, 1000.0, True, False),
    "split_decay": (0.0, 10.0, False, False),
    "directedness": (0.0, 1.0, False, False),
    "tropism": (0.0, 1.0, False, False),
    "apical_dominance": (0.0, 1.0, False, True),
    "phyllotaxis": (0.0, 360.0, False, True),
    "feed": (0.0, 1e6, True, False),
    "taper": (0.0, 1.0, True, False),
    "length_scale": (0.0, 1e6, True, False),
    "width_scale": (0.0, 1e6, True, False),
    "radius_exponent": (2.0, 3.0, False, False),
    "flare": (0.0, 3.0, False, False),
    "leaf_size": (0.0, 1e6, True, False),
    "leaf_spread": (0.0, 1e6, False, False),
    "leaf_width": (0.0, 10.0, True, False),
    "leaf_angle": (0.0, 90.0, False, False),
}
# The TreeParams fields that take one of a few names.
TREE_CHOICES = {"leaf_shape": LEAF_SHAPES, "bark_pattern": BARK_PATTERNS}
TREE_INT_RANGES = {
    "local_depth": (0, 64),
    "whorl_size": (1, 64),
    "ring_segments": (3, 256),
    "leaf_min_depth": (0, 64),
    "leaves_per_branch": (0, 256),
    "leaf_orders": (1, 16),
    "leaf_cluster": (1, 256),
    "leaves_per_card": (1, MAX_LEAVES_PER_CARD),
}


@dataclass(frozen=True)
class TreeParams:
    """Every parameter of the growth model and of the tree's mesh.

    Growth: `ratio` is the share of feed (and the straighter direction) that child A
    takes; `spread` pushes children apart; a leaf branch splits once its length
    passes `split_size * exp(-split_decay * depth)`; `directedness` blends the
    leaf-density direction with noise; `local_depth` is how many ancestors the
    density search climbs; `feed` is given to the root each step.
    Not in the paper, each off by default: `tropism` bends new branches up towards the
    light; `apical_dominance` is the share of the pipe model's thickening feed that the
    leader (the root's chain of A children) passes on up instead, so it outgrows its
    side branches; `phyllotaxis` > 0 (degrees) turns each split's plane by that much
    about the branch from its parent's, instead of leaning it by leaf density and
    noise; `whorl_size` > 1 makes the leader split that many times at one point, then
    grow a full internode, so its side branches leave in whorls.
    Mesh: the bark is one tube of rings of `ring_segments` along each chain of branches
    that the thicker child continues, narrowing at a tip by `taper`, drawn with the kernel's
    `bark_pattern` (one of BARK_PATTERNS). Radii follow da Vinci's rule r^D = sum of the
    children's r^D with D = `radius_exponent` in [2, 3] (measured trees; 2 is the pipe
    model's area rule), read from the pipe model's areas: a fresh twig's radius
    is `width_scale` * sqrt(0.1 / pi), a branch of area a that times (a / 0.1)^(1 / D). The
    root flare (Weber and Penn 1995) widens the trunk by 1 + `flare` * (100^y - 1) / 100,
    y = max(0, 1 - 8z), z the height along the trunk over its length: at the ground by
    1 + 0.99 `flare`, gone an eighth of the way up. Lengths are scaled by `length_scale`.
    Leaves: branches of depth >= `leaf_min_depth` within `leaf_orders` orders of the tips
    (1: the tips alone) carry `leaves_per_branch` leaf cards each, `leaf_size` long and
    `leaf_width` times as wide, in clusters of `leaf_cluster` about points along the twig
    scattered up to `leaf_spread` off it, each blade tilted about `leaf_angle` degrees down
    from level (half to one and a half of it; 0 lays them flat).
    Each card holds `leaves_per_card` leaves of `leaf_shape` (LEAF_SHAPES; for "needles",
    bundles of needles): up to 8, a spray along a stalk from the card's foot to its tip;
    more, a twig's leaf mosaic, each leaf on its own stalk, pointing away from the twig. The
    kernels cut their outlines out of the card.
    """

    ratio: float = 0.6
    spread: float = 0.45
    split_size: float = 2.5
    split_decay: float = 0.01
    directedness: float = 0.5
    local_depth: int = 2
    tropism: float = 0.0
    apical_dominance: float = 0.0
    phyllotaxis: float = 0.0
    whorl_size: int = 1
    feed: float = 1.0
    taper: float = 0.6
    length_scale: float = 1.0
    width_scale: float = 0.19
    radius_exponent: float = 2.8
    flare: float = 0.5
    ring_segments: int = 12
    leaf_min_depth: int = 5
    leaves_per_branch: int = 6
    leaf_size: float = 1.2
    leaf_spread: float = 0.8
    leaf_width: float = 1.0
    leaf_orders: int = 4
    leaf_cluster: int = 5
    leaf_angle: float = 30.0
    leaf_shape: str = "ovate"
    leaves_per_card: int = 48
    bark_color: tuple = (0.36, 0.25, 0.17)
    leaf_color: tuple = (0.30, 0.55, 0.18)
    bark_pattern: str = "ordinary"

    def __post_init__(self):
        for name, (lo, hi, lo_open, hi_open) in TREE_REAL_RANGES.items():
            object.__setattr__(self, name, check_real(name, getattr(self, name), lo, hi,
                                                      lo_open=lo_open, hi_open=hi_open))
        for name, (lo, hi) in TREE_INT_RANGES.items():
            object.__setattr__(self, name, check_int(name, getattr(self, name), lo, hi))
        for name, choices in TREE_CHOICES.items():
            check_choice(name, getattr(self, name), choices)
        object.__setattr__(self, "bark_color", check_color("bark_color", self.bark_color))
        object.__setattr__(self, "leaf_color", check_color("leaf_color", self.leaf_color))

    def replace(self, **changes) -> "TreeParams":
        """A copy with some fields changed (validated again)."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)}
        if unknown:
            raise ValueError(f"unknown TreeParams field(s) {sorted(unknown)}; "
                             f"allowed: {[f.name for f in dataclasses.fields(self)]}")
        return dataclasses.replace(self, **changes)

    @property
    def bark(self) -> Material:
        return Material(color=self.bark_color, ks=0.04, shininess=8.0, variation=0.12,
                        bark_pattern=self.bark_pattern)

    @property
    def leaf(self) -> Material:
        return Material(color=self.leaf_color, ka=0.3, kd=0.7, ks=0.15, shininess=24.0,
                        translucency=0.7, variation=0.3, outline=self.leaf_shape,
                        leaves_per_card=self.leaves_per_card)


# Grass, rock and snow vary in patches a few trees across.
DEFAULT_GROUND = Material(color=(0.42, 0.50, 0.28), ka=0.3, kd=0.7, ks=0.0, shininess=1.0,
                          variation=0.35, noise_scale=9.0, soil=0.7)
# Bare soil and leaf litter, which the ground turns to under the crowns (sRGB).
SOIL_COLOR = (0.33, 0.25, 0.16)
ROCK_MATERIAL = Material(color=(0.45, 0.42, 0.40), ka=0.3, kd=0.7, ks=0.05, shininess=8.0,
                         variation=0.25, noise_scale=4.0)
SNOW_MATERIAL = Material(color=(0.93, 0.94, 0.97), ka=0.35, kd=0.65, ks=0.2, shininess=32.0,
                         variation=0.04, noise_scale=6.0)


@dataclass(frozen=True)
class Preset:
    """A named look: tree parameters, how many growth steps show it best, and a one-line summary."""

    params: TreeParams
    iterations: int
    summary: str


PRESETS: dict[str, Preset] = {
    "ordinary": Preset(
        TreeParams(), 250,
        "the paper's ordinary broadleaf: the model's defaults, a rounded crown"),
    "japanese": Preset(
        TreeParams(ratio=0.65, spread=1.5, split_size=3.0, split_decay=0.1, directedness=1.0,
                   width_scale=0.17, flare=0.6, leaves_per_branch=5, leaf_spread=0.5,
                   leaves_per_card=64, leaf_shape="palmate", bark_color=(0.45, 0.43, 0.40),
                   bark_pattern="japanese", leaf_color=(0.36, 0.56, 0.16)), 250,
        "wide, flat, layered crown on a short trunk: wide spread and fast split decay, "
        "as in the paper's Japanese-style tree"),
    "northern": Preset(
        TreeParams(ratio=0.92, spread=0.9, split_size=0.6, split_decay=0.0, directedness=0.2,
                   tropism=0.5, width_scale=0.073, radius_exponent=3.0, flare=0.4, leaf_min_depth=2,
                   leaves_per_branch=12, leaf_size=0.65, leaf_width=0.44, leaf_orders=3,
                   leaf_angle=60.0, leaf_shape="needles", leaves_per_card=1,
                   bark_color=(0.30, 0.22, 0.16), bark_pattern="northern",
                   leaf_color=(0.10, 0.30, 0.14)), 300,
        "narrow, tall, conifer-like: a dominant leader with short side branches and dark "
        "needles, the paper's northern tree"),
    "spruce": Preset(
        TreeParams(ratio=0.97, spread=1.0, split_size=2.0, split_decay=0.0, directedness=0.3,
                   apical_dominance=0.9, phyllotaxis=137.5, whorl_size=4, taper=0.9,
                   length_scale=0.27, width_scale=0.153, radius_exponent=2.2, flare=0.1,
                   ring_segments=8, leaf_min_depth=2, leaves_per_branch=10, leaf_size=0.6,
                   leaf_width=0.2, leaf_spread=0.3, leaf_orders=2, leaf_angle=60.0,
                   leaf_shape="needles", leaves_per_card=1, bark_color=(0.34, 0.29, 0.25),
                   bark_pattern="spruce",
                   leaf_color=(0.10, 0.26, 0.14)), 150,
        "a single straight leader, whorls of short level side branches, a conical crown of "
        "dark needles"),
    "birch": Preset(
        TreeParams(ratio=0.7, spread=0.35, split_size=2.2, split_decay=0.02, directedness=0.6,
                   width_scale=0.12, flare=0.3, leaves_per_branch=5, leaf_size=0.9, leaf_angle=40.0,
                   leaves_per_card=64, leaf_shape="serrate", bark_color=(0.86, 0.84, 0.78),
                   bark_pattern="birch", leaf_color=(0.52, 0.68, 0.22)), 250,
        "slender pale trunk, light open crown of small yellow-green leaves"),
    "oak": Preset(
        TreeParams(ratio=0.55, spread=0.75, split_size=2.0, split_decay=0.0, directedness=0.4,
                   width_scale=0.15, radius_exponent=2.6, flare=0.9, taper=0.7, leaves_per_branch=4,
                   leaves_per_card=48, leaf_shape="lobed", bark_color=(0.28, 0.22, 0.17),
                   bark_pattern="oak", leaf_color=(0.22, 0.40, 0.12)), 300,
        "thick trunk and a broad, dense, dark crown"),
    "autumn": Preset(
        TreeParams(ratio=0.62, spread=0.55, split_size=2.4, leaf_color=(0.85, 0.38, 0.08)), 250,
        "an ordinary crown in orange autumn leaves"),
    "bare": Preset(
        TreeParams(spread=0.5, split_size=2.0, directedness=0.55, width_scale=0.15,
                   leaves_per_branch=0, bark_color=(0.33, 0.29, 0.26)), 300,
        "winter: the branching skeleton with no leaves, showing the pipe model's thickness"),
}


def preset(name: str) -> Preset:
    """The named preset, or ValueError listing the known names."""
    if name not in PRESETS:
        raise ValueError(f"preset must be one of {', '.join(sorted(PRESETS))}; got {name!r}")
    return PRESETS[name]
