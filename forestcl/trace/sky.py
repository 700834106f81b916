"""What rays that miss see, and the air in between: a gradient or daylight sky, distance fog.

Colours are given as sRGB values in [0, 1], as colour pickers and CSS give them, and shaded
in linear light; the render kernel encodes its result back to sRGB.

The daylight sky is the analytic model of Preetham, Shirley and Smits ("A Practical Analytic
Model for Daylight", SIGGRAPH 1999): Perez's sky distribution
    F(theta, gamma) = (1 + A exp(B / cos theta)) (1 + C exp(D gamma) + E cos^2 gamma)
for luminance Y and chromaticity x, y, theta the angle from the zenith and gamma the angle
from the sun; x and y are scaled so the zenith gets the model's zenith chromaticity. Luminance
is exposed so the whole dome has a set mean (the model's absolute zenith luminance is poor for
a high sun, and a clear sky's horizon is several times as bright as its zenith), so a picture
keeps its brightness as the sun moves.

Imports numpy, layout.py and params; no OpenCL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..params import check_color, check_real
from .layout import FOG, IRRADIANCE_TERMS, SKY, SKY_DAYLIGHT, SKY_GRADIENT, SRGB_FLOOR

# Perez coefficients A..E as (per unit turbidity, constant), rows Y, x, y (Preetham, appendix A.2).
_PEREZ = np.array([
    [(0.1787, -1.4630), (-0.3554, 0.4275), (-0.0227, 5.3251), (0.1206, -2.5771), (-0.0670, 0.3703)],
    [(-0.0193, -0.2592), (-0.0665, 0.0008), (-0.0004, 0.2125), (-0.0641, -0.8989), (-0.0033, 0.0452)],
    [(-0.0167, -0.2608), (-0.0950, 0.0092), (-0.0079, 0.2102), (-0.0441, -1.6537), (-0.0109, 0.0529)],
])
# Zenith chromaticity: x_z = [T^2, T, 1] M [theta_s^3, theta_s^2, theta_s, 1] (appendix A.2).
_ZENITH_X = np.array([[0.00166, -0.00375, 0.00209, 0.0], [-0.02903, 0.06377, -0.03202, 0.00394],
                      [0.11693, -0.21196, 0.06052, 0.25886]])
_ZENITH_Y = np.array([[0.00275, -0.00610, 0.00317, 0.0], [-0.04214, 0.08970, -0.04153, 0.00516],
                      [0.15346, -0.26756, 0.06670, 0.26688]])


def _dome(n: int = 32) -> np.ndarray:
    """Unit directions over the upper hemisphere, evenly spread by solid angle."""
    y, phi = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi)
    r = np.sqrt(1 - y * y)
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=-1).reshape(-1, 3)


DOME = _dome()


def _perez(coefficients, cos_theta, cos_gamma):
    """Perez's F(theta, gamma) for one channel's A..E, as the kernel's daylight() has it."""
    a, b, c, d, e = coefficients
    return ((1 + a * np.exp(b / np.maximum(cos_theta, 1e-3)))
            * (1 + c * np.exp(d * np.arccos(np.clip(cos_gamma, -1, 1))) + e * cos_gamma ** 2))


def srgb_to_linear(rgb) -> np.ndarray:
    """The sRGB transfer function undone: display values in [0, 1] to linear light."""
    c = np.asarray(rgb, np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


# The kernels' 8-bit sRGB encoding (kernels/sky.cl, srgb_code) rounds at these: the linear
# light at each code less half a step (the first lies below 0).
SRGB_LEVELS = srgb_to_linear((np.arange(256) - 0.5) / 255).astype(np.float32)
# It starts from a bucket's code: the floats from SRGB_FLOOR (layout.py; below it every value
# is code 0) to 1 fall into buckets by their top 16 bits, exponent and seven bits of mantissa.


def _srgb_bucket_codes() -> np.ndarray:
    """uint8: the code at the lowest float of each bucket."""
    first, last = (np.float32(v).view(np.uint32) >> 16 for v in (SRGB_FLOOR, 1.0))
    lowest = (np.arange(first, last + 1, dtype=np.uint32) << 16).view(np.float32)
    return (np.searchsorted(SRGB_LEVELS, lowest, side="right") - 1).astype(np.uint8)


SRGB_BUCKET_CODES = _srgb_bucket_codes()


@dataclass(frozen=True)
class GradientSky:
    """A sky blending from `horizon` (and below it) up to `zenith`, in linear light."""

    zenith: tuple = (0.25, 0.45, 0.80)
    horizon: tuple = (0.62, 0.76, 0.92)

    def __post_init__(self):
        object.__setattr__(self, "zenith", check_color("zenith", self.zenith))
        object.__setattr__(self, "horizon", check_color("horizon", self.horizon))

    def packed(self, toward_sun) -> np.ndarray:
        """layout.SKY (1,), in linear light."""
        record = np.zeros(1, SKY)
        record["toward_sun"], record["model"] = toward_sun, SKY_GRADIENT
        record["zenith"] = srgb_to_linear(self.zenith)
        record["horizon"] = srgb_to_linear(self.horizon)
        return record


@dataclass(frozen=True)
class DaylightSky:
    """Preetham's clear-sky model lit by the scene's sun (its first SunLight).

    turbidity: haze, from 2 (very clear) to 10 (hazy); exposure: the mean linear luminance
    of the sky dome.
    """

    turbidity: float = 3.0
    exposure: float = 0.35

    def __post_init__(self):
        object.__setattr__(self, "turbidity", check_real("turbidity", self.turbidity, 2.0, 10.0))
        object.__setattr__(self, "exposure", check_real("exposure", self.exposure, 0.0, 100.0,
                                                        lo_open=True))

    def packed(self, toward_sun) -> np.ndarray:
        t = self.turbidity
        perez = _PEREZ[..., 0] * t + _PEREZ[..., 1]             # (3 channels, 5 coefficients)
        sun = np.asarray(toward_sun, np.float64)
        theta_s = math.acos(min(1.0, max(0.0, sun[1])))          # a sun below the horizon sits on it
        powers_t = np.array([t * t, t, 1.0])
        powers_theta = np.array([theta_s ** 3, theta_s ** 2, theta_s, 1.0])
        chromaticity = np.array([powers_t @ _ZENITH_X @ powers_theta,
                                 powers_t @ _ZENITH_Y @ powers_theta])
        at_zenith = np.array([_perez(p, 1.0, math.cos(theta_s)) for p in perez[1:]])
        dome = _perez(perez[0], DOME[:, 1], DOME @ sun).mean()
        record = np.zeros(1, SKY)
        record["toward_sun"], record["model"] = sun, SKY_DAYLIGHT
        record["perez"][0, :, :3] = perez.T
        record["zenith_scale"] = (self.exposure / dome, *(chromaticity / at_zenith))
        return record


SKIES = {"gradient": GradientSky, "daylight": DaylightSky}


def sky_radiance(record: np.ndarray, d: np.ndarray) -> np.ndarray:
    """float64 (K, 3): the linear radiance of a packed sky (layout.SKY) along unit directions
    d (K, 3), as the kernel's sky_radiance() has it."""
    record = np.asarray(record).reshape(-1)[0]
    if int(record["model"]) == SKY_GRADIENT:
        up = np.maximum(d[:, 1], 0.0)[:, None]
        t = up * (2.0 - up)
        horizon, zenith = record["horizon"].astype(np.float64), record["zenith"].astype(np.float64)
        return horizon * (1 - t) + zenith * t
    a, b, c, d_, e = record["perez"][:, :3].astype(np.float64)
    cos_theta = np.maximum(d[:, 1], 1e-3)[:, None]
    cos_gamma = np.clip(d @ record["toward_sun"].astype(np.float64), -1.0, 1.0)[:, None]
    f = ((1 + a * np.exp(b / cos_theta))
         * (1 + c * np.exp(d_ * np.arccos(cos_gamma)) + e * cos_gamma ** 2))
    big_y, x, y = (record["zenith_scale"].astype(np.float64) * f).T
    big_x, big_z = x / y * big_y, (1 - x - y) / y * big_y
    rgb = np.stack([2.6897 * big_x - 1.2759 * big_y - 0.4138 * big_z,
                    -1.0216 * big_x + 1.9779 * big_y + 0.0438 * big_z,
                    0.0613 * big_x - 0.2245 * big_y + 1.1632 * big_z], axis=1)
    return np.maximum(rgb, 0.0)


def _sphere(n: int = 48) -> np.ndarray:
    """Unit directions over the whole sphere, evenly spread by solid angle."""
    y, phi = np.meshgrid((np.arange(2 * n) + 0.5) / n - 1, (np.arange(2 * n) + 0.5) / (2 * n) * 2 * np.pi)
    r = np.sqrt(1 - y * y)
    return np.stack([r * np.cos(phi), y, r * np.sin(phi)], axis=-1).reshape(-1, 3)


SPHERE = _sphere()
# The order-2 real spherical harmonics (at the SPHERE's directions below) are these
# normalisations, in the kernel's order (sky_irradiance): 1, y, z, x, xy, yz,
# 3z^2 - 1, xz, x^2 - y^2.
_NORMS = np.array([0.282095, 0.488603, 0.488603, 0.488603, 1.092548, 1.092548, 0.315392,
                   1.092548, 0.546274])
_X, _Y, _Z = SPHERE.T
_HARMONICS = _NORMS * np.stack([np.ones_like(_X), _Y, _Z, _X, _X * _Y, _Y * _Z, 3 * _Z ** 2 - 1,
                                _X * _Z, _X ** 2 - _Y ** 2], axis=1)
# E(n) / pi = sum over the harmonics of A_l / pi (1, 2/3, 1/4 for l = 0, 1, 2) times the
# projection times the harmonic at n: the kernel evaluates the monomials, so their
# normalisation is folded in here too.
_LOBE = np.array([1.0, 2 / 3, 2 / 3, 2 / 3, 0.25, 0.25, 0.25, 0.25, 0.25]) * _NORMS


def sky_irradiance(record: np.ndarray) -> np.ndarray:
    """float32 (IRRADIANCE_TERMS, 4): what the kernel's sky_irradiance() reads: the packed
    sky's radiance projected on the order-2 spherical harmonics, weighted for the irradiance
    over pi."""
    projection = _HARMONICS.T @ sky_radiance(record, SPHERE) * (4 * np.pi / len(SPHERE))
    out = np.zeros((IRRADIANCE_TERMS, 4), np.float32)
    out[:, :3] = projection * _LOBE[:, None]
    return out


def make_sky(sky):
    """A GradientSky or DaylightSky, or the name of one with its defaults."""
    if isinstance(sky, str):
        if sky not in SKIES:
            raise ValueError(f"sky must be one of {', '.join(SKIES)}, got {sky!r}")
        return SKIES[sky]()
    if not isinstance(sky, (GradientSky, DaylightSky)):
        raise ValueError(f"sky must be 'gradient', 'daylight', a GradientSky or a DaylightSky, "
                         f"got {type(sky).__name__}")
    return sky


# The contrast left at the visibility distance (the meteorological optical range's 2%), and
# the shortest visibility Fog's densest fog (density 10) allows.
VISIBILITY_CONTRAST = 0.02
MIN_VISIBILITY = 0.4


@dataclass(frozen=True)
class Fog:
    """Exponential distance fog towards the sky's horizon colour.

    density: extinction per scene unit at `height`; falloff: how fast it thins above that
    height (density * exp(-falloff * (y - height))); 0 for fog of one density everywhere.
    `Fog.from_visibility` gives the density by the distance one sees.
    """

    density: float
    falloff: float = 0.0
    height: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "density", check_real("fog density", self.density, 0.0, 10.0))
        object.__setattr__(self, "falloff", check_real("fog falloff", self.falloff, 0.0, 10.0))
        object.__setattr__(self, "height", check_real("fog height", self.height, -1e7, 1e7))

    @classmethod
    def from_visibility(cls, distance: float, falloff: float = 0.0, height: float = 0.0) -> "Fog":
        """Fog in which a level line of sight at `height` loses all but 2% of its contrast
        after `distance` scene units: density -ln(0.02) / distance there (about 3.9 /
        distance), thinning above it by `falloff` as Fog's. Higher up one sees farther."""
        distance = check_real("visibility", distance, MIN_VISIBILITY, 1e7)
        return cls(-math.log(VISIBILITY_CONTRAST) / distance, falloff, height)

    @property
    def visibility(self) -> float:
        """The distance at which a level line of sight at `height` keeps 2% of its contrast
        (inf in clear air)."""
        return -math.log(VISIBILITY_CONTRAST) / self.density if self.density > 0 else math.inf

    def packed(self) -> np.ndarray:
        """layout.FOG (1,)."""
        return np.array([(self.density, self.falloff, self.height, 0.0)], FOG)
