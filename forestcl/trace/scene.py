"""What to render: the mesh, a pinhole camera, lights, the sky and fog, samples per pixel.

Imports numpy, sky.py, geometry/, model.cover (the crowns' discs), model.terrain (its Locator)
and params; no OpenCL.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from ..geometry.instances import InstancedMesh, apply
from ..geometry.mesh import Mesh
from ..geometry.skin import Posed
from ..model.cover import CROWN_REACH, disc_map
from ..model.terrain import Locator
from ..params import COORD_LIMIT, check_color, check_int, check_real
from .sky import DaylightSky, Fog, GradientSky, make_sky

# Samples per pixel at most: enough for a path-traced picture to converge.
MAX_SPP = 4096
# Samples per pixel in one pass over the picture at most: a launch's work-items each trace
# no more, so that a launch stays short (a GPU's watchdog, progress, Ctrl-C), and more are
# rendered in passes added up on the device.
PASS_SPP = 64
# Sky rays per camera ray: the default keeps a render well under twice the time without sky
# light.
DEFAULT_SKY_SAMPLES = 2
MAX_BOUNCES = 8
MAX_SKY_SAMPLES = 256
# A camera's exposure in stops (EV: the light it sees is scaled by 2 ** EV). "auto" meters a
# small picture of the same view first and brightens it until the median pixel's luminance
# reaches AUTO_EXPOSURE_KEY (the darkest of the well-exposed pictures in the gallery), by
# AUTO_EXPOSURE_MOST at most, short of leaving more than AUTO_EXPOSURE_CLIPPED of those pixels
# white, and never darker: a view in the open keeps the bytes of exposure 0, and one under the
# crowns is brightened as a photographer would expose for it.
MAX_EXPOSURE = 10.0
AUTO_EXPOSURE_KEY = 0.04
AUTO_EXPOSURE_MOST = 4.0
AUTO_EXPOSURE_CLIPPED = 0.05


def _check_vector(name: str, value, *, nonzero: bool = False) -> tuple[float, float, float]:
    try:
        xyz = tuple(value)
    except TypeError:
        xyz = ()
    if len(xyz) != 3:
        raise ValueError(f"{name} must be three finite numbers (x, y, z), got {value!r}")
    xyz = tuple(check_real(f"{name}[{i}]", c, -COORD_LIMIT, COORD_LIMIT) for i, c in enumerate(xyz))
    if nonzero and math.hypot(*xyz) < 1e-6:
        raise ValueError(f"{name} must not be (nearly) zero: its length must be at least 1e-6, got {xyz}")
    return xyz


def sample_passes(spp: int, most: int = PASS_SPP) -> list[tuple[int, int]]:
    """The passes of at most `most` samples per pixel that a picture of `spp` is rendered in,
    as (first, end) sample numbers: as few as can be, of sizes that differ by one at most."""
    n = -(-spp // most)
    ends = [spp * k // n for k in range(n + 1)]
    return list(zip(ends[:-1], ends[1:]))


VIEWS = ("aerial", "ground")
# The layers a render can give beside its picture (Renderer.render's aovs), each of the first
# sample's camera ray: its hit's distance along the ray (inf for the sky), the shading normal
# and the base colour there (0 for the sky), the point (inf), the instance (a Mesh's object:
# tree i, then what follows; -1 for the sky) and the material (-1).
AOVS = ("depth", "normal", "albedo", "position", "instance", "material")
# The default views: from 35 degrees round from the front (+z); the aerial view 12 degrees up,
# which puts the horizon about a fifth of the way down a 40-degree frame; the ground view
# at head height (scene units are about metres), looking a little up into the crowns.
AZIMUTH_DEG = 35.0
AERIAL_ELEVATION_DEG = 12.0
GROUND_EYE_HEIGHT = 1.7
GROUND_PITCH_DEG = 8.0
# The ground view's spots: GROUND_ROWS rows, each this share of the way from the framed box's
# middle towards its near side, of GROUND_ACROSS spots across the view, kept GROUND_INSET of
# the half box in from its sides; each moved the least way into a gap GROUND_NEAR wide
# between trunks and low crowns, on a GROUND_GAP_STEPS square of tries within half the spots'
# spacing (half GROUND_GAP_REACH at most: a gap is near in a forest of any size). From each
# spot the view looks across the box, turned by each of GROUND_TURNS_DEG, and how far the land
# lets it see (along its middle and up to GROUND_SIGHT_ASIDE_DEG to each side) is looked for up
# to GROUND_SIGHT of the box's larger side.
GROUND_ROWS = (0.2, 0.4, 0.6, 0.8)
GROUND_ACROSS = 9
GROUND_INSET = 0.1
GROUND_GAP_STEPS = 5
GROUND_GAP_REACH = 20.0
GROUND_TURNS_DEG = (0.0, -30.0, 30.0, -60.0, 60.0, -90.0, 90.0)
GROUND_SIGHT = 0.6
GROUND_SIGHT_ASIDE_DEG = 35.0
# A ground view's spot is among the trees when its nearest trunk is at most this many times
# as far as the spots' median.
GROUND_AMONG_TREES = 4.0
# What a ground view sees is judged on a panorama of first hits from its eye, in bins
# GROUND_BIN_DEG round and GROUND_BINS_UP up its frame, on the trees as stacks of upright
# cylinders (_tree_shapes) and on the land. A view should keep all but GROUND_NEAR_SHARE of
# its frame clear of anything within GROUND_NEAR; see far (up to GROUND_FAR) over the part of
# its frame above GROUND_ABOVE_DEG, where the picture is trees and sky, not the ground at
# its feet; look GROUND_SUN_AWAY_DEG or more away from the sun (lit from the side or the
# front); and hold trees within GROUND_FAR over GROUND_WOODED of its frame.
GROUND_BIN_DEG = 5.0
GROUND_BINS_UP = 14
GROUND_NEAR = 4.0
GROUND_NEAR_SHARE = 0.05
GROUND_FAR = 40.0
GROUND_ABOVE_DEG = -4.0
GROUND_SUN_AWAY_DEG = 60.0
GROUND_WOODED = 0.25
# A tree's shape (_tree_shapes), measured on at most SHAPE_POINTS of its vertices: its crown
# starts at its lowest point farther than CROWN_START of its reach from its axis and is
# CROWN_BANDS cylinders up to its top, each as wide as CROWN_QUANTILE of its points there
# (a crown is not solid: its widest twigs would wall the view in).
SHAPE_POINTS = 4096
CROWN_START = 0.3
CROWN_BANDS = 4
CROWN_QUANTILE = 0.7
# _height_grid looks for the end of a ground's grid on every this many triangles.
GRID_PROBE = 64
# The aerial camera keeps at least this share of its distance to the target above the land
# round it; where the land is in the way it turns round the forest by up to 60 degrees, the
# least first (the sun then lights the relief from the side), before it rises.
AERIAL_CLEARANCE = 0.02
AERIAL_AZIMUTHS_DEG = tuple(AZIMUTH_DEG + turn for turn in (0, -15, 15, -30, 30, -45, 45, -60, 60))
# Land with more relief than this (about twice a tall tree) and than this share of its larger
# side (mountains, not hills, whose crowns would hide a low view) is seen from low over its
# near edge instead (Camera._land_view): this share of the way in from the middle, this
# share of the way to the middle above the ground, looking at this share of the way up its
# relief.
LAND_VIEW_RELIEF = 40.0
LAND_VIEW_STEEPNESS = 0.15
LAND_VIEW_EDGE = 0.95
LAND_VIEW_HEIGHT = 0.03
LAND_VIEW_TARGET = 0.4


@dataclass(frozen=True)
class Camera:
    """A pinhole camera at `position` looking at `look_at`; `fov_deg` is the vertical field of view."""

    position: tuple
    look_at: tuple
    up: tuple = (0.0, 1.0, 0.0)
    fov_deg: float = 40.0

    def __post_init__(self):
        object.__setattr__(self, "position", _check_vector("position", self.position))
        object.__setattr__(self, "look_at", _check_vector("look_at", self.look_at))
        object.__setattr__(self, "up", _check_vector("up", self.up, nonzero=True))
        object.__setattr__(self, "fov_deg", check_real("fov_deg", self.fov_deg, 0.0, 180.0,
                                                       lo_open=True, hi_open=True))
        forward = np.subtract(self.look_at, self.position)
        if not forward.any():
            raise ValueError("look_at must differ from position")
        if not np.cross(forward, self.up).any():
            if self.up != (0.0, 1.0, 0.0):
                raise ValueError(f"up {self.up} must not be parallel to the viewing direction "
                                 f"{tuple(float(c) for c in forward)}")
            # Looking straight down (or up) with the default up: let -z be the top of the picture.
            object.__setattr__(self, "up", (0.0, 0.0, -1.0))

    @classmethod
    def framing(cls, forest_or_mesh, position=None, look_at=None, fov_deg=None,
                aspect: float = 16 / 9, view: str = "aerial", sun=None) -> "Camera":
        """A camera on the mesh (or Forest) for a frame of this aspect ratio, in the light of
        `sun` (a SunLight; DEFAULT_SUN unless given).

        What is framed is every object but the last ground_objects (a Forest's trees, not its
        ground, which reaches to the horizon, nor the ground cover), or the last when there are
        no others.

        view "aerial" (the default) looks from 35 degrees round from the front (+z) and 12
        degrees up, so the horizon and some sky show above the forest, aimed so the framed
        part sits in the middle of the frame, just far enough back to see all of it; a given
        look_at is kept and the camera backs off from it in that direction; a given position
        looks at the middle. view "ground" stands at head height (GROUND_EYE_HEIGHT above the
        ground) among the trees on the near side of the framed part, in a gap between their
        crowns, and looks across it, a little up: of a few dozen spots and turns, the view with
        least within a few units of the eye, that sees farthest across the land and past the
        trees, with the sun not ahead (_best_ground_view). Given both position and look_at,
        they are used as they are."""
        if view not in VIEWS:
            raise ValueError(f"view must be one of {', '.join(VIEWS)}, got {view!r}")
        fov_deg = (40.0 if view == "aerial" else 55.0) if fov_deg is None else fov_deg
        if position is not None and look_at is not None:
            return cls(position, look_at, fov_deg=fov_deg)
        whole = _mesh_of(forest_or_mesh)
        mesh = planted(whole)
        if view == "ground":
            return cls._ground_view(mesh, position, look_at, fov_deg, aspect,
                                    DEFAULT_SUN if sun is None else sun)
        vertices = _outline(mesh)
        # The land under the framed part is framed too where it has relief: its ridges and
        # valleys are the picture.
        ground = _ground_triangles(mesh, np.float32)     # the mesh's own: no copy of millions
        land = _land_points(ground, vertices)
        relief = float(np.ptp(land[:, 1])) if len(land) else 0.0
        trees = vertices
        if relief > 0.0:
            vertices = np.concatenate([vertices, land])
        centre = (vertices.min(axis=0) + vertices.max(axis=0)) / 2
        if position is not None:
            return cls(position, tuple(centre), fov_deg=fov_deg)
        if look_at is None and relief > LAND_VIEW_RELIEF \
                and relief > LAND_VIEW_STEEPNESS * np.ptp(land[:, [0, 2]], axis=0).max():
            return cls._land_view(land, trees, _GroundHeights(ground), fov_deg)
        target = centre if look_at is None else np.array(_check_vector("look_at", look_at))
        in_the_way = _GroundHeights(_in_the_way(whole, ground))
        return _least_rise(lambda azimuth: cls._aerial(vertices, in_the_way, target,
                                                       look_at is None, azimuth, fov_deg, aspect))

    @classmethod
    def _land_view(cls, land, trees, ground, fov_deg) -> "Camera":
        """Over land with relief: from low over its near edge, LAND_VIEW_HEIGHT of the way to
        its middle above the ground and over the crowns round it, looking at LAND_VIEW_TARGET
        of the way up its relief over its middle, so that the far ridges stand on the skyline
        over the valleys between; turned and raised as the aerial view is where the land is in
        the way."""
        lo, hi = land.min(axis=0), land.max(axis=0)
        centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-9)
        target = np.array([centre[0], lo[1] + LAND_VIEW_TARGET * (hi[1] - lo[1]), centre[2]])

        def view(azimuth):
            back = _direction(azimuth, 0.0)
            to_edge = min(half[0] / abs(back[0] or 1e-12), half[2] / abs(back[2] or 1e-12))
            position = centre + LAND_VIEW_EDGE * to_edge * back
            position[1] = np.nan_to_num(ground.at(position[[0]], position[[2]])[0], nan=lo[1]) \
                + LAND_VIEW_HEIGHT * to_edge
            round_it = np.hypot(trees[:, 0] - position[0], trees[:, 2] - position[2]) < LAND_VIEW_HEIGHT * to_edge
            position[1] = max(position[1], np.max(trees[round_it, 1], initial=-np.inf) + GROUND_EYE_HEIGHT)
            rise = _rise(ground, position, target, AERIAL_CLEARANCE * to_edge)
            position[1] += rise
            return cls(tuple(position), tuple(target), fov_deg=fov_deg), rise
        return _least_rise(view)

    @classmethod
    def _aerial(cls, vertices, ground, target, centring, azimuth, fov_deg, aspect):
        """The aerial camera from `azimuth` that frames `vertices` (centring them in the frame
        about `target` if `centring`) and how far it had to rise over the land in the way."""
        back = _direction(azimuth, AERIAL_ELEVATION_DEG)
        forward, right, up = cls(tuple(target + back), tuple(target), fov_deg=fov_deg).basis(aspect, 1)
        tan_x, tan_y = np.linalg.norm(right), np.linalg.norm(up)
        right, up = right / tan_x, up / tan_y

        def fit(target):
            # A point at (x, y, z) in the camera's frame, seen from distance d behind
            # the target, is in view when |x| <= tan_x (d + z) and |y| <= tan_y (d + z).
            p = vertices - target
            x, y, z = p @ right, p @ up, p @ forward
            distance = max(np.max(np.maximum(np.abs(x) / tan_x, np.abs(y) / tan_y) - z), 1e-3)
            sx, sy = x / (tan_x * (distance + z)), y / (tan_y * (distance + z))
            return distance, (sx.min() + sx.max()) / 2, (sy.min() + sy.max()) / 2

        distance, mid_x, mid_y = fit(target)
        if centring:   # centre the projected mesh in the frame, then fit again
            target = target + distance * (mid_x * tan_x * right + mid_y * tan_y * up)
            distance = fit(target)[0]
        distance *= 1.04
        position = target + distance * back
        rise = _rise(ground, position, target, AERIAL_CLEARANCE * distance)
        position[1] += rise
        return cls(tuple(position), tuple(target), fov_deg=fov_deg), rise

    @classmethod
    def _ground_view(cls, mesh, position, look_at, fov_deg, aspect, sun) -> "Camera":
        """Stands at head height in the near side of the framed part, in the gap between
        crowns that sees farthest (Camera.framing, _best_ground_view)."""
        trees = _tree_shapes(mesh)
        ground = _ground_triangles(mesh, np.float32)
        # The framed part's xz box: the trees' feet, at least as wide as a crown each way
        # from its middle (a lone tree); or the ground's without trees.
        if len(trees):
            lo, hi = trees[:, :2].min(axis=0), trees[:, :2].max(axis=0)
            half = np.maximum((hi - lo) / 2, np.median(trees[:, 6:].max(axis=1)))
            lo, hi = (lo + hi) / 2 - half, (lo + hi) / 2 + half
        else:
            lo, hi = ground[:, :, [0, 2]].min(axis=(0, 1)), ground[:, :, [0, 2]].max(axis=(0, 1))
        centre = np.array([(lo[0] + hi[0]) / 2, 0.0, (lo[1] + hi[1]) / 2])
        if position is None:
            position, way = _best_ground_view(trees, _land(ground), lo, hi, fov_deg, aspect, sun)
            look_at = position + way + np.array([0.0, math.tan(math.radians(GROUND_PITCH_DEG)), 0.0]) \
                if look_at is None else look_at
        position = np.array(_check_vector("position", position))
        if look_at is None:
            look_at = position + _turned(centre - position, 0.0) \
                + np.array([0.0, math.tan(math.radians(GROUND_PITCH_DEG)), 0.0])
        return cls(tuple(position), tuple(look_at), fov_deg=fov_deg)

    def basis(self, width: float, height: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(forward, right, up) with forward unit length toward the image centre and right, up
        reaching the image's edges at unit distance along forward, as the render kernel wants."""
        forward = np.subtract(self.look_at, self.position)
        forward = forward / np.linalg.norm(forward)
        right = np.cross(forward, self.up)
        right /= np.linalg.norm(right)
        up = np.cross(right, forward)
        half_height = math.tan(math.radians(self.fov_deg) / 2)
        return forward, right * half_height * width / height, up * half_height


@dataclass(frozen=True)
class Light:
    """A point light: visible points get its colour times intensity, with no distance falloff
    (the paper's model)."""

    position: tuple
    intensity: float = 1.0
    color: tuple = (1.0, 1.0, 1.0)

    def __post_init__(self):
        object.__setattr__(self, "position", _check_vector("position", self.position))
        object.__setattr__(self, "intensity", check_real("intensity", self.intensity, 0.0, 1e6))
        object.__setattr__(self, "color", check_color("color", self.color))


@dataclass(frozen=True)
class SunLight:
    """A directional light; `direction` is the way its light travels (from the sun, downward).

    With an `angular_diameter` in degrees (the real sun's is about 0.53) it is a disc that
    casts soft shadows, sampled by `samples` directions on a fixed spiral over the disc."""

    direction: tuple
    intensity: float = 1.0
    color: tuple = (1.0, 1.0, 1.0)
    angular_diameter: float = 0.0
    samples: int = 16

    def __post_init__(self):
        object.__setattr__(self, "direction", _check_vector("direction", self.direction, nonzero=True))
        object.__setattr__(self, "intensity", check_real("intensity", self.intensity, 0.0, 1e6))
        object.__setattr__(self, "color", check_color("color", self.color))
        object.__setattr__(self, "angular_diameter",
                           check_real("angular_diameter", self.angular_diameter, 0.0, 30.0))
        object.__setattr__(self, "samples", check_int("samples", self.samples, 1, 256))

    @classmethod
    def from_angles(cls, elevation: float, azimuth: float, **kwargs) -> "SunLight":
        """The sun `elevation` degrees above the horizon, at compass `azimuth` degrees: 0 north
        (-z), 90 east (+x), 180 south (+z), 270 west (-x). Other arguments as SunLight's."""
        elevation = math.radians(check_real("sun elevation", elevation, 0.0, 90.0))
        azimuth = math.radians(check_real("sun azimuth", azimuth, 0.0, 360.0))
        toward = (math.sin(azimuth) * math.cos(elevation), math.sin(elevation),
                  -math.cos(azimuth) * math.cos(elevation))
        return cls(tuple(-c for c in toward), **kwargs)

    def toward(self) -> np.ndarray:
        """The unit direction from the scene towards the sun's centre."""
        d = -np.asarray(self.direction, np.float64)
        return d / np.linalg.norm(d)

    def sample_directions(self) -> np.ndarray:
        """Unit directions towards the sun: its centre for a point-like sun, else `samples`
        points of a Vogel spiral (even by area) over its disc."""
        toward = self.toward()
        if self.angular_diameter == 0.0:
            return toward[None]
        k = np.arange(self.samples)
        r = math.tan(math.radians(self.angular_diameter) / 2) * np.sqrt((k + 0.5) / self.samples)
        phi = k * math.pi * (3.0 - math.sqrt(5.0))     # the golden angle
        side = np.cross(toward, (0.0, 1.0, 0.0) if abs(toward[1]) < 0.9 else (1.0, 0.0, 0.0))
        side /= np.linalg.norm(side)
        other = np.cross(toward, side)
        d = toward + r[:, None] * (np.cos(phi)[:, None] * side + np.sin(phi)[:, None] * other)
        return d / np.linalg.norm(d, axis=1, keepdims=True)


# A warm sun 40 degrees high in the south-west, behind the default camera's left shoulder.
DEFAULT_SUN = SunLight.from_angles(40.0, 225.0, intensity=1.05, color=(1.0, 0.96, 0.88))


def default_lights(camera: Camera, sun: SunLight = DEFAULT_SUN, fill: bool = True) -> tuple:
    """`sun`, and with `fill` a dim fill light above the camera, which stands in for the sky's
    light in a scene without sky light."""
    if not fill:
        return (sun,)
    above = np.add(camera.position, (0.0, 0.25 * np.linalg.norm(
        np.subtract(camera.position, camera.look_at)), 0.0))
    return sun, Light(position=tuple(above), intensity=0.25, color=(0.85, 0.9, 1.0))


def _mesh_of(forest_or_mesh):
    if isinstance(forest_or_mesh, (Mesh, InstancedMesh, Posed)):
        return forest_or_mesh
    if hasattr(forest_or_mesh, "to_mesh"):
        mesh = forest_or_mesh.to_mesh()
        if isinstance(mesh, (Mesh, InstancedMesh)):
            return mesh
    raise ValueError(f"need a Mesh, an InstancedMesh, a Posed frame or an object with .to_mesh() "
                     f"(a Forest), got {type(forest_or_mesh).__name__}")


def planted(mesh):
    """The forest that a mesh with more stood round it holds (InstancedMesh.planted), else
    the mesh itself."""
    return mesh.planted if isinstance(mesh, InstancedMesh) and mesh.planted is not None else mesh


def _direction(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """The unit vector azimuth_deg round from +z towards +x and elevation_deg up."""
    a, e = math.radians(azimuth_deg), math.radians(elevation_deg)
    return np.array([math.sin(a) * math.cos(e), math.sin(e), math.cos(a) * math.cos(e)])


SOIL_REACH = CROWN_REACH  # a tree's bare soil reaches as far as its crown shades the ground


def soil_map(mesh) -> tuple[np.ndarray, np.ndarray]:
    """Where the ground is bare soil under the trees: float32 (H, W) weights in [0, 1] on a grid
    over the xz plane and its frame float32 (x0, z0, 1 / cell, 0) (cover.disc_map). Each tree
    (every object or instance but the ground and its cover, the last ground_objects) leaves a
    disc of SOIL_REACH times its bounding sphere's radius, fading out to its edge; the kernel
    breaks the discs' edges with noise. A mesh without trees gets a single empty cell. Of a
    forest with more round it, the planted trees'."""
    mesh = planted(mesh)
    trees = max(0, mesh.n_objects - mesh.ground_objects)
    spheres = (mesh.spheres() if isinstance(mesh, InstancedMesh) else mesh.spheres.astype(np.float64))[:trees]
    return disc_map(spheres[:, [0, 2]], SOIL_REACH * spheres[:, 3])


def _least_rise(view: Callable[[float], tuple]) -> "Camera":
    """Of the views `view(azimuth)` -> (camera, how far it rose over the land in the way) from
    each of AERIAL_AZIMUTHS_DEG in turn, the nearest turn round from the default side whose
    sight line the land does not block, else the one that had to rise least."""
    views = []
    for azimuth in AERIAL_AZIMUTHS_DEG:
        views.append(view(azimuth))
        if views[-1][1] == 0.0:
            break
    return min(views, key=lambda v: v[1])[0]


def _ground_triangles(mesh, dtype=np.float64) -> np.ndarray:
    """(G, 3, 3) of `dtype`: the last object's triangles (a Forest's ground), in world space;
    float32 ones may be the mesh's own."""
    if isinstance(mesh, InstancedMesh):
        proto = mesh.prototypes[mesh.prototype_ids[-1]]
        m = mesh.transforms[-1].astype(np.float64)
        if np.array_equal(m, np.eye(3, 4)):     # a Forest's ground: numpy's product
            return proto.triangles.astype(dtype, copy=False)   # takes a BLAS call per triangle
        return (proto.triangles.astype(np.float64) @ m[:, :3].T + m[:, 3]).astype(dtype, copy=False)
    a, b = mesh.object_ranges()[-2:] if mesh.n_objects else (0, 0)
    return mesh.triangles[a:b].astype(dtype, copy=False)


def _in_the_way(mesh, ground: np.ndarray) -> np.ndarray:
    """The land a camera's sight line keeps over: the ground, and of a forest with more stood
    round it (`mesh.planted`, whose trees are the mesh's first instances, the canopy and the
    ground its last two) the ground past the planted trees' box raised by the tallest of the
    trees round them."""
    if not isinstance(mesh, InstancedMesh) or mesh.planted is None:
        return ground
    kept = mesh.planted
    n = kept.n_instances - 1 if isinstance(kept, InstancedMesh) else kept.n_objects - 1
    ids, m = mesh.prototype_ids[n:-2], mesh.transforms[n:-2].astype(np.float64)
    if not len(ids):
        return ground
    lo, hi = mesh.prototype_boxes()
    height = np.where(np.isfinite(hi[ids, 1]), hi[ids, 1] - lo[ids, 1], 0.0)
    tall = float(np.max(height * np.cbrt(np.abs(np.linalg.det(m[:, :, :3])))))
    trees = _outline(kept)
    box_lo, box_hi = trees.min(axis=0)[[0, 2]], trees.max(axis=0)[[0, 2]]
    raised = ground.astype(np.float64)
    middle = raised.mean(axis=1)[:, [0, 2]]
    outside = ((middle < box_lo) | (middle > box_hi)).any(axis=1)
    raised[outside, :, 1] += tall
    return raised


# _GroundHeights bins the ground's triangles up to this many times the median's size.
SMALL_SHARE = 4.0


class _GroundHeights:
    """The highest of the ground's triangles (float32 or float64 (T, 3, 3)) over points (x, z),
    in float64, searched a few cells at a time: the small triangles (at most SMALL_SHARE of
    the median's size across) binned by the cell of their xz box's lo corner, on a grid of
    cells twice as large as the largest of them, so that a box holding a point has its lo
    corner in the point's cell or the one before it along x, z or both; the rest (a terrain's
    far field) tested always. Made once for a framing's many sight lines over millions of
    cells."""

    def __init__(self, ground: np.ndarray):
        self.ground = ground
        # Corner by corner: numpy reduces rows of three many times slower.
        x, z = ground[:, :, 0], ground[:, :, 2]
        self.lo = np.column_stack([np.minimum(np.minimum(c[:, 0], c[:, 1]), c[:, 2]) for c in (x, z)])
        self.hi = np.column_stack([np.maximum(np.maximum(c[:, 0], c[:, 1]), c[:, 2]) for c in (x, z)])
        size = (self.hi - self.lo).max(axis=1)
        small = size <= SMALL_SHARE * np.median(size) if len(size) else np.zeros(0, bool)
        self.large, self.small = np.flatnonzero(~small), np.flatnonzero(small)
        self.origin = self.lo[self.small].min(axis=0) if len(self.small) else np.zeros(2)
        self.cell = 2.0 * max(float(size[self.small].max(initial=0.0)), 1e-9)
        at = np.floor((self.lo[self.small] - self.origin) / self.cell).astype(np.int64)
        self.rows = int(at[:, 1].max(initial=0)) + 1
        # In cell order, by one sort of unique keys (cell, triangle), several times faster
        # than an argsort.
        key = np.sort((at[:, 0] * self.rows + at[:, 1]) * len(self.small) + np.arange(len(self.small)))
        self.key, order = np.divmod(key, max(len(self.small), 1))
        self.small = self.small[order]

    def _candidates(self, p: np.ndarray) -> np.ndarray:
        """The triangles that may hold the point p (x, z), each once."""
        i, j = np.floor((p - self.origin) / self.cell).astype(np.int64)
        keys = [a * self.rows + b for a in (i - 1, i) for b in (j - 1, j) if a >= 0 and 0 <= b < self.rows]
        return np.concatenate([self.large, *(
            self.small[np.searchsorted(self.key, k):np.searchsorted(self.key, k, side="right")]
            for k in keys)])

    def at(self, x: np.ndarray, z: np.ndarray) -> np.ndarray:
        """The highest ground triangle's height over each (x, z); NaN where there is none."""
        out = np.full(len(x), np.nan)
        for k, p in enumerate(np.column_stack([x, z])):
            maybe = self._candidates(p)
            held = maybe[((self.lo[maybe] <= p) & (p <= self.hi[maybe])).all(axis=1)]
            a, b, c = (self.ground[held].astype(np.float64)[:, i] for i in range(3))
            # Barycentric coordinates in the xz plane.
            e1, e2, q = (b - a)[:, [0, 2]], (c - a)[:, [0, 2]], p - a[:, [0, 2]]
            det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
            with np.errstate(divide="ignore", invalid="ignore"):
                u = (q[:, 0] * e2[:, 1] - q[:, 1] * e2[:, 0]) / det
                v = (e1[:, 0] * q[:, 1] - e1[:, 1] * q[:, 0]) / det
            inside = (u >= 0) & (v >= 0) & (u + v <= 1) & (det != 0)
            if inside.any():
                out[k] = (a[inside, 1] + u[inside] * (b - a)[inside, 1] + v[inside] * (c - a)[inside, 1]).max()
        return out


def _rise(ground: _GroundHeights, position: np.ndarray, target: np.ndarray, clearance: float) -> float:
    """How far a camera at `position` must rise for its sight line to `target` to pass
    `clearance` over the land (the far field's, which is not framed, or a ridge) over the first
    part of the way: at a share f of the way the line is at (1 - f) y + f target_y."""
    f = np.linspace(0.0, 0.6, 25)
    between = position + f[:, None] * (target - position)
    land = ground.at(between[:, 0], between[:, 2]) + clearance
    return max(0.0, float(np.nanmax((land - f * target[1]) / (1.0 - f), initial=-np.inf)) - position[1])


def _turned(toward: np.ndarray, turn_deg: float) -> np.ndarray:
    """The horizontal unit vector along `toward` turned by turn_deg about the vertical (-z
    when `toward` is vertical)."""
    x, z = float(toward[0]), float(toward[2])
    if math.hypot(x, z) < 1e-12:
        x, z = -_direction(AZIMUTH_DEG, 0.0)[[0, 2]]
    a = math.radians(turn_deg)
    x, z = x * math.cos(a) + z * math.sin(a), z * math.cos(a) - x * math.sin(a)
    return np.array([x, 0.0, z]) / math.hypot(x, z)


def _land(ground: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """A function of (x, z) arrays: the ground's height there. Where the ground's triangles
    begin with a grid of equal cells each cut along its (0, 0)-(1, 1) diagonal (a terrain's
    near grid, Terrain.triangles), the grid's heights, taken triangle by triangle as the mesh
    has them and clamped to the grid as Terrain.height is; else _surface's."""
    grid = _height_grid(ground)
    if grid is None:
        return _surface(ground.astype(np.float64))
    (x0, z0, dx, dz), h = grid

    def height(x, z):
        u = np.clip((np.asarray(x, np.float64) - x0) / dx, 0.0, h.shape[1] - 1)
        v = np.clip((np.asarray(z, np.float64) - z0) / dz, 0.0, h.shape[0] - 1)
        i = np.minimum(np.floor(u).astype(np.int64), h.shape[1] - 2)
        j = np.minimum(np.floor(v).astype(np.int64), h.shape[0] - 2)
        fu, fv = u - i, v - j
        h00, h10, h01, h11 = h[j, i], h[j, i + 1], h[j + 1, i], h[j + 1, i + 1]
        # Below the diagonal (fu >= fv) the triangle (00, 10, 11), above it (00, 11, 01).
        lower = fu >= fv
        return h00 + np.where(lower, h10 - h00, h11 - h01) * fu + np.where(lower, h11 - h10, h01 - h00) * fv
    return height


def _surface(ground: np.ndarray) -> Callable[[np.ndarray, np.ndarray], np.ndarray]:
    """_land's function for a ground of any triangles, taken as one surface over the xz plane:
    the height of the triangle a Locator finds over each point, clamped to the ground's box;
    -inf where there is none."""
    if not len(ground):
        return lambda x, z: np.full(np.broadcast(x, z).shape, -np.inf)
    corners = ground[:, :, [0, 2]]
    lo, hi = corners.min(axis=(0, 1)), corners.max(axis=(0, 1))
    locator = Locator(corners, lo, hi)

    def height(x, z):
        x, z = np.broadcast_arrays(np.asarray(x, np.float64), np.asarray(z, np.float64))
        tri, u, v = locator.find(np.clip(x.ravel(), lo[0], hi[0]), np.clip(z.ravel(), lo[1], hi[1]))
        a = ground[np.maximum(tri, 0), :, 1]
        h = a[:, 0] + u * (a[:, 1] - a[:, 0]) + v * (a[:, 2] - a[:, 0])
        return np.where(tri >= 0, h, -np.inf).reshape(x.shape)
    return height


def _height_grid(ground: np.ndarray):
    """((x0, z0, dx, dz), float64 heights (rows along z, columns along x)) of the grid the
    ground's triangles begin with (_land), or None where they do not."""
    if not len(ground):
        return None
    dx, dz = (float(np.ptp(ground[0, :, k])) for k in (0, 2))
    if not (dx > 0.0 and dz > 0.0):
        return None
    def odd(triangles):     # the triangles not a cell wide and deep
        return np.flatnonzero((np.abs(np.ptp(triangles[:, :, 0], axis=1) - dx) > 1e-3 * dx)
                              | (np.abs(np.ptp(triangles[:, :, 2], axis=1) - dz) > 1e-3 * dz))
    # The leading run of triangles a cell wide and deep, found on every GRID_PROBE-th
    # triangle and then among those since the last probe that was: the run's corners are
    # checked one by one below.
    end = len(ground)
    off = odd(ground[::GRID_PROBE])
    if len(off):
        since = max(0, GRID_PROBE * (int(off[0]) - 1))
        end = since + int(odd(ground[since:GRID_PROBE * int(off[0]) + 1])[0])
    cells = ground[:end]
    if not len(cells):
        return None
    numbers, firsts = [], []
    for k, d in ((0, dx), (2, dz)):
        c = cells[:, :, k]
        first = float(c.min())
        # n = rint((c - first) / d), and how far c is from grid line n, in place: the
        # corners are most of a large ground.
        n = np.subtract(c, first)
        n /= d
        np.rint(n, out=n)
        miss = n * d
        miss += first
        miss -= c
        if np.abs(miss, out=miss).max() > 1e-3 * d:
            return None
        numbers.append(n.astype(np.int32))
        firsts.append(first)
    i, j = numbers
    size = (int(j.max()) + 1, int(i.max()) + 1)

    def ptp(a):     # of each triangle's three corners
        return (np.maximum(np.maximum(a[:, 0], a[:, 1]), a[:, 2])
                - np.minimum(np.minimum(a[:, 0], a[:, 1]), a[:, 2]))
    # Two triangles a cell, each a cell wide and deep with both ends of its (0, 0)-(1, 1)
    # diagonal.
    if min(size) < 2 or len(cells) != 2 * (size[0] - 1) * (size[1] - 1) \
            or (ptp(i) != 1).any() or (ptp(j) != 1).any() or (ptp(i + j) != 2).any():
        return None
    h = np.full(size, np.nan)
    h[j, i] = cells[:, :, 1]
    if np.isnan(h).any():
        return None
    return (*firsts, dx, dz), h


def _tree_shapes(mesh) -> np.ndarray:
    """float64 (N, 6 + CROWN_BANDS): each tree (every object or instance but the last
    ground_objects) as upright cylinders, a trunk's under a crown's stack: its axis's x and z,
    its foot's height, its crown's lowest and highest points, the trunk's radius and the
    crown's in each of CROWN_BANDS equal bands up it. Measured on at most SHAPE_POINTS of each
    tree's (or prototype's) vertices: the axis stands on the lowest, the crown starts at the
    lowest farther than CROWN_START of the farthest from the axis, the trunk is as wide as what
    is below, and a band's radius holds CROWN_QUANTILE of its points."""
    n = max(0, mesh.n_objects - mesh.ground_objects)
    if not isinstance(mesh, InstancedMesh):
        ranges = mesh.object_ranges()
        return np.array([_shape(mesh.triangles[a:b]) for a, b in zip(ranges[:n], ranges[1:n + 1])]
                        ).reshape(-1, 6 + CROWN_BANDS)
    ids = mesh.prototype_ids[:n]
    used = np.unique(ids)
    shapes = np.array([_shape(mesh.prototypes[p].triangles) for p in used]).reshape(-1, 6 + CROWN_BANDS)
    shapes = shapes[np.searchsorted(used, ids)]
    # Moved and scaled by each instance's transform (trees are only turned about the vertical).
    m = mesh.transforms[:n].astype(np.float64)
    scale = np.cbrt(np.abs(np.linalg.det(m[:, :, :3])))
    axis = apply(m, shapes[:, None, [0, 2, 1]])[:, 0]
    return np.column_stack([axis[:, 0], axis[:, 2], axis[:, 1],
                            axis[:, 1:2] + scale[:, None] * (shapes[:, 3:5] - shapes[:, 2:3]),
                            scale[:, None] * shapes[:, 5:]])


def _shape(triangles: np.ndarray) -> np.ndarray:
    """_tree_shapes' row of one tree's triangles (zeros for none)."""
    v = triangles.reshape(-1, 3)
    v = v[:: max(1, len(v) // SHAPE_POINTS)].astype(np.float64)
    if not len(v):
        return np.zeros(6 + CROWN_BANDS)
    x, y, z = v.T
    foot = int(np.argmin(y))
    r = np.hypot(x - x[foot], z - z[foot])
    in_crown = r > CROWN_START * r.max()
    bottom, top = (float(y[in_crown].min()) if in_crown.any() else float(y.max())), float(y.max())
    band = np.where(y >= bottom, np.minimum(
        (CROWN_BANDS * (y - bottom) / max(top - bottom, 1e-9)).astype(np.int64), CROWN_BANDS - 1), -1)
    crown = [np.quantile(r[band == k], CROWN_QUANTILE) if (band == k).any() else 0.0 for k in range(CROWN_BANDS)]
    return np.array([x[foot], z[foot], y[foot], bottom, top, r[y < bottom].max(initial=0.0), *crown])


def _best_ground_view(trees: np.ndarray, land, lo: np.ndarray, hi: np.ndarray,
                      fov_deg: float, aspect: float, sun: "SunLight") -> tuple[np.ndarray, np.ndarray]:
    """The ground view's eye and the horizontal way it looks, for trees (_tree_shapes) on the
    land (_land) in the xz box lo..hi.

    Spots in rows towards the near side of the box (GROUND_ROWS), each moved into a gap
    between the trunks and low crowns near it and raised to head height, look across the box
    turned by each of GROUND_TURNS_DEG. Of the spots among the trees (not out on a bare
    summit), each view is judged on its panorama of first hits (_land_panorama,
    _trees_panorama), in this order: its frame clear of
    anything within GROUND_NEAR; how far it sees before the land rises over the eye, along its
    middle and GROUND_SIGHT_ASIDE_DEG to each side, in tenths of the box (across a valley, not
    into a slope); how far it sees past the trees above its feet, in fifths of GROUND_FAR; the
    sun at least GROUND_SUN_AWAY_DEG round from the way it looks; trees in the
    picture; then how far it sees to the hundredth, the spot's room from the nearest trunk, the
    least turn and the spot nearest the middle of its row, then the first."""
    centre, half = (lo + hi) / 2, np.maximum((hi - lo) / 2, 1e-9)
    span = float(max(hi - lo))
    back = _direction(AZIMUTH_DEG, 0.0)[[0, 2]]
    side = np.array([back[1], -back[0]])
    to_edge = min(half[0] / abs(back[0]), half[1] / abs(back[1]))
    across = np.linspace(-0.6, 0.6, GROUND_ACROSS)
    spots = np.array([centre + f * to_edge * back + a * to_edge * side
                      for f in GROUND_ROWS for a in across])
    spots = np.clip(spots, lo + GROUND_INSET * half, hi - GROUND_INSET * half)
    step = (across[1] - across[0]) * to_edge
    # Each spot moved the least way into a gap GROUND_NEAR wide (or the widest there is), then
    # the trees it may see.
    reach = trees[:, 6:].max(axis=1).max(initial=0.0)
    offsets = np.linspace(-0.5, 0.5, GROUND_GAP_STEPS) * min(step, GROUND_GAP_REACH)
    tries = np.stack(np.meshgrid(offsets, offsets), axis=-1).reshape(-1, 2)
    tries = tries[np.argsort(np.hypot(*tries.T), kind="stable")]   # the nearest of the clearest
    by_x = np.argsort(trees[:, 0], kind="stable")
    xs = trees[by_x, 0]

    def within(x, z, distance):     # the trees whose axes are within `distance` of (x, z)
        strip = by_x[np.searchsorted(xs, x - distance):np.searchsorted(xs, x + distance)]
        return np.sort(strip[np.hypot(trees[strip, 0] - x, trees[strip, 1] - z) < distance])
    for k, (x, z) in enumerate(spots):
        nearby = trees[within(x, z, 0.75 * min(step, GROUND_GAP_REACH) + reach + GROUND_NEAR)]
        spots[k] += tries[np.argmax(_gap(nearby, land, np.clip(spots[k] + tries, lo, hi)))]
    spots = np.clip(spots, lo, hi)
    near = [within(x, z, GROUND_FAR + reach) for x, z in spots]
    under = land(spots[:, 0], spots[:, 1])
    under = np.where(np.isfinite(under), under, np.min(trees[:, 2], initial=0.0))   # no ground there
    eyes = np.column_stack([spots[:, 0], under + GROUND_EYE_HEIGHT, spots[:, 1]])
    clearance = np.array([np.min(np.hypot(trees[nearby, 0] - x, trees[nearby, 1] - z), initial=GROUND_FAR)
                          for (x, _, z), nearby in zip(eyes, near)])
    among = clearance <= GROUND_AMONG_TREES * np.median(clearance)
    # The panorama's bins: round from +z towards +x, and up the frame.
    v_half = math.radians(fov_deg) / 2
    h_half = math.degrees(math.atan(math.tan(v_half) * aspect))
    azimuths = np.radians(np.arange(0.0, 360.0, GROUND_BIN_DEG))
    up = np.radians(GROUND_PITCH_DEG) + v_half * np.linspace(-1.0, 1.0, 2 * GROUND_BINS_UP + 1)[1::2]
    above = up >= math.radians(GROUND_ABOVE_DEG)
    marched = GROUND_SIGHT * span * np.geomspace(1e-3, 1.0, 40)
    sun = sun.toward()[[0, 2]]
    sun /= max(np.linalg.norm(sun), 1e-12)
    # Each view's way, and each bin's angle round from it in degrees.
    middle = np.array([centre[0], 0.0, centre[1]])
    ways = {k: [_turned(middle - eyes[k], turn) for turn in GROUND_TURNS_DEG] for k in np.flatnonzero(among)}
    offs = {k: [np.abs((np.degrees(azimuths - math.atan2(w[0], w[2])) + 180.0) % 360.0 - 180.0)
                for w in ways[k]] for k in ways}
    lands = {k: _land_panorama(land, eyes[k], azimuths, up, marched) for k in ways}

    def sight(k, view):     # how far the land lets view `view` from spot k see, in tenths of the box
        return math.floor(10 * lands[k][1][offs[k][view] <= GROUND_SIGHT_ASIDE_DEG].min() / span)
    # The spots that may see farthest across the land first: once a view is clear in front and
    # sees farther than a spot's every view may, no later spot can do better.
    order = sorted(ways, key=lambda k: (-max(sight(k, v) for v in range(len(GROUND_TURNS_DEG))), k))
    best = None
    for k in order:
        if best is not None and best[0][0] == 0 \
                and best[0][1] > max(sight(k, v) for v in range(len(GROUND_TURNS_DEG))):
            break
        on_land, _ = lands[k]
        on_trees = _trees_panorama(trees[near[k]], eyes[k], azimuths, up)
        depth = np.minimum(on_land, on_trees) / np.cos(up)
        wooded = (on_trees < on_land) & (depth < GROUND_FAR)
        for v, (turn, way, off) in enumerate(zip(GROUND_TURNS_DEG, ways[k], offs[k])):
            in_frame = off <= max(h_half, GROUND_BIN_DEG / 2)
            frame = depth[in_frame]
            near_share = float((frame < GROUND_NEAR).mean())
            far = float(np.minimum(frame[:, above], GROUND_FAR).mean() / GROUND_FAR) if above.any() else 0.0
            trees_in_view = float(wooded[in_frame].mean()) >= GROUND_WOODED
            lit = bool(sun @ way[[0, 2]] <= math.cos(math.radians(GROUND_SUN_AWAY_DEG)))
            score = (-math.ceil(max(0.0, near_share - GROUND_NEAR_SHARE) * 10), sight(k, v),
                     math.floor(5 * far), lit, trees_in_view, round(far, 2),
                     round(float(clearance[k]), 1), -abs(turn),
                     -abs(k % GROUND_ACROSS - GROUND_ACROSS // 2), -k)
            if best is None or score > best[0]:
                best = score, eyes[k], way
    return best[1], best[2]


def _gap(trees: np.ndarray, land, points: np.ndarray) -> np.ndarray:
    """How far each xz point is from the nearest trunk or crown at head height over the land
    (negative inside one), up to GROUND_NEAR."""
    if not len(trees):
        return np.full(len(points), GROUND_NEAR)
    eye = land(points[:, 0], points[:, 1]) + GROUND_EYE_HEIGHT
    d = np.hypot(trees[:, 0] - points[:, 0, None], trees[:, 1] - points[:, 1, None])
    # Crowns reaching down to GROUND_NEAR over the eye count, else trunks only.
    reach = np.where(trees[:, 3] < eye[:, None] + GROUND_NEAR, trees[:, 6], trees[:, 5])
    return np.minimum((d - reach).min(axis=1), GROUND_NEAR)


def _land_panorama(land, eye: np.ndarray, azimuths: np.ndarray, up: np.ndarray,
                   reach: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """From `eye`, along a ray `azimuths` round (from +z towards +x) and `up` radians up each:
    float64 (A, E) how far along the level each goes before the land (marched at the level
    distances `reach`) rises over it, inf where it does not; and (A,) how far along the level
    the land stays below the eye (the last reach where it does all the way)."""
    heights = land(eye[0] + reach[None, :] * np.sin(azimuths)[:, None],
                   eye[2] + reach[None, :] * np.cos(azimuths)[:, None]) - eye[1]
    over = heights[:, :, None] > reach[None, :, None] * np.tan(up)[None, None, :]
    level = np.where((heights > 0).any(axis=1), reach[np.argmax(heights > 0, axis=1)], reach[-1])
    return np.where(over.any(axis=1), reach[np.argmax(over, axis=1)], np.inf), level


def _trees_panorama(trees: np.ndarray, eye: np.ndarray, azimuths: np.ndarray, up: np.ndarray) -> np.ndarray:
    """float64 (A, E): as _land_panorama's first, to the first hit on the trees (_tree_shapes'
    cylinders, those that may come within GROUND_FAR), inf where none."""
    if not len(trees):
        return np.full((len(azimuths), len(up)), np.inf)
    sin_a, cos_a, tan_e = np.sin(azimuths), np.cos(azimuths), np.tan(up)
    tan_e = np.where(np.abs(tan_e) < 1e-9, 1e-9, tan_e)     # no level ray: each has a slab
    # Each cylinder (x, z, radius, lowest, highest): where each ray's level distance s runs
    # inside its circle, and where its height, eye + s tan(up), is between its ends.
    x, z = trees[:, 0] - eye[0], trees[:, 1] - eye[2]
    cuts = trees[:, 3, None] + (trees[:, 4] - trees[:, 3])[:, None] * np.linspace(0.0, 1.0, CROWN_BANDS + 1)
    cylinders = np.concatenate([np.column_stack([x, z, trees[:, 5], trees[:, 2], trees[:, 3]])] + [
        np.column_stack([x, z, trees[:, 6 + k], cuts[:, k], cuts[:, k + 1]]) for k in range(CROWN_BANDS)])
    cylinders = cylinders[np.hypot(cylinders[:, 0], cylinders[:, 1]) - cylinders[:, 2] < GROUND_FAR]
    x, z, r, y0, y1 = (cylinders[:, c, None] for c in range(5))
    along = x * sin_a + z * cos_a
    chord2 = r * r - (x * x + z * z - along * along)
    chord = np.sqrt(np.maximum(chord2, 0.0))
    enter, leave = np.maximum(along - chord, 0.0), np.where(chord2 >= 0.0, along + chord, -1.0)
    low, high = (y0 - eye[1]) / tan_e, (y1 - eye[1]) / tan_e
    low, high = np.where(tan_e > 0, low, high), np.where(tan_e > 0, high, low)
    first = np.maximum(enter[:, :, None], np.maximum(low, 0.0)[:, None, :])
    last = np.minimum(leave[:, :, None], high[:, None, :])
    return np.where(first <= last, first, np.inf).min(axis=0, initial=np.inf)


def _land_points(ground: np.ndarray, framed: np.ndarray, limit: int = 20_000) -> np.ndarray:
    """float64 (K, 3): at most about `limit` corners of the ground's triangles over the xz box
    of the framed points."""
    lo, hi = framed.min(axis=0), framed.max(axis=0)
    corners = ground.reshape(-1, 3)
    x, z = corners[:, 0], corners[:, 2]
    corners = corners[(x >= lo[0]) & (z >= lo[2]) & (x <= hi[0]) & (z <= hi[2])]
    return corners[:: max(1, len(corners) // limit)].astype(np.float64)


def _outline(mesh) -> np.ndarray:
    """float64 (K, 3): at most about 100,000 points that show where the mesh is: its objects'
    but the ground and its cover, the last ground_objects (a Forest's trees, not the ground,
    which may reach to the horizon), or the last's when there are no others. Instances are
    outlined by their boxes' corners; where every tree is placed as its prototype is (unique
    trees beside ground cover), by their vertices, as in a Mesh of them."""
    trees = mesh.n_objects - mesh.ground_objects
    if isinstance(mesh, InstancedMesh):
        if trees > 0 and (mesh.transforms[:trees] == np.eye(3, 4, dtype=np.float32)).all():
            vertices = np.concatenate([mesh.prototypes[p].triangles.reshape(-1, 3)
                                       for p in mesh.prototype_ids[:trees]])
            if len(vertices):
                return vertices[:: max(1, len(vertices) // 100_000)].astype(np.float64)
        if trees > 0:
            mesh = InstancedMesh(mesh.prototypes, mesh.prototype_ids[:trees], mesh.transforms[:trees],
                                 mesh.materials)
        points = mesh.sample_points()
    else:
        vertices = mesh.triangles.reshape(-1, 3)
        if trees > 0 and mesh.object_ranges()[trees] > 0:
            vertices = vertices[: 3 * mesh.object_ranges()[trees]]
        points = vertices[:: max(1, len(vertices) // 100_000)].astype(np.float64)
    return points if len(points) else np.zeros((1, 3))


SHADINGS = ("smooth", "flat")


class Scene:
    """A Mesh or InstancedMesh (or a Posed frame of one in the wind, or anything with
    .to_mesh(), such as a Forest) with a camera, lights, sky and air.

    With no camera, Camera.framing() shows the trees from a low three-quarter view with the
    horizon; with no lights, default_lights(): a low sun from the front left casts visible
    shadows, and without sky light a weak point light by the camera fills them. `ambient` is
    the ambient light Ia (RGB) without sky light.

    What rays that miss see is the `sky`: "gradient" (the default), "daylight" (lit by the
    first SunLight among the lights), a GradientSky or a DaylightSky; `background`, a colour,
    is a sky of that one colour. `fog` (a Fog, or None for clear air) fades hits towards the
    sky's horizon. Each pixel averages `spp` camera rays (1 to MAX_SPP) on a fixed stratified
    pattern, rendered in passes of at most PASS_SPP (sample_passes) that give the same bytes as
    one.

    The sky lights what it can see: the ambient light at a hit is the sky's irradiance times
    the share of `sky_samples` cosine-weighted rays that reach the sky (a fixed pattern turned
    per pixel), so crown interiors and the ground under trees darken; 0 sky samples gives
    the paper's constant ambient `ambient` everywhere.
    With `bounces` K > 0 each camera ray goes on as a path: at each hit the direct light, then
    a cosine-weighted bounce carrying the surface's ambient albedo (ka times its colour), K
    times, with the sky light closing the path at its last hit; light reflected between
    trees and ground then reaches what the sun does not. 0 is the sky light alone.
    `shading` "smooth" (the default) interpolates the mesh's vertex normals across each
    triangle; "flat" shades each triangle by its own normal, as the paper did.
    `exposure` in stops scales the light the camera sees by 2 ** exposure before it is clamped
    to white; "auto" (the default) brightens a dark view (in a wood, under the crowns) by up to
    AUTO_EXPOSURE_MOST stops, metered on a small picture of the same view, and leaves one in
    the open as exposure 0 gives it.
    Colours are sRGB values in [0, 1]; shading is done in linear light.
    """

    def __init__(self, forest_or_mesh, camera: Camera | None = None, lights=None,
                 background=None, ambient=(0.5, 0.52, 0.58), width: int = 960, height: int = 540,
                 sky=None, fog: Fog | None = None, spp: int = 1,
                 sky_samples: int = DEFAULT_SKY_SAMPLES, shading: str = "smooth",
                 bounces: int = 0, exposure="auto"):
        self.mesh = _mesh_of(forest_or_mesh)
        if isinstance(exposure, str) and exposure == "auto":
            self.exposure = exposure
        else:
            try:
                self.exposure = check_real("exposure", exposure, -MAX_EXPOSURE, MAX_EXPOSURE)
            except ValueError:
                raise ValueError(f"exposure must be 'auto' or stops in [{-MAX_EXPOSURE:g}, "
                                 f"{MAX_EXPOSURE:g}], got {exposure!r}") from None
        if shading not in SHADINGS:
            raise ValueError(f"shading must be one of {', '.join(SHADINGS)}, got {shading!r}")
        self.shading = shading
        self.bounces = check_int("bounces", bounces, 0, MAX_BOUNCES)
        self.width = check_int("width", width, 1, 16384)
        self.height = check_int("height", height, 1, 16384)
        self.ambient = check_color("ambient", ambient)
        self.spp = check_int("spp", spp, 1, MAX_SPP)
        self.sky_samples = check_int("sky_samples", sky_samples, 0, MAX_SKY_SAMPLES)
        self.camera = camera if camera is not None else self.default_camera()
        if not isinstance(self.camera, Camera):
            raise ValueError(f"camera must be a Camera or None, got {type(self.camera).__name__}")
        self.lights = tuple(lights) if lights is not None else self.default_lights()
        for light in self.lights:
            if not isinstance(light, (Light, SunLight)):
                raise ValueError(f"lights must be Light or SunLight objects, got {type(light).__name__}")
        if background is not None:
            if sky is not None:
                raise ValueError("give background (a sky of one colour) or sky, not both")
            background = check_color("background", background)
            sky = GradientSky(zenith=background, horizon=background)
        self.sky = make_sky("gradient" if sky is None else sky)
        if isinstance(self.sky, DaylightSky) and self.sun is None:
            raise ValueError("a daylight sky needs a SunLight among the lights to light it")
        if fog is not None and not isinstance(fog, Fog):
            raise ValueError(f"fog must be a Fog or None, got {type(fog).__name__}")
        self.fog = fog

    @property
    def sun(self) -> SunLight | None:
        """The first SunLight among the lights: the one a daylight sky follows."""
        return next((light for light in self.lights if isinstance(light, SunLight)), None)

    def default_camera(self) -> Camera:
        still = self.mesh.still if isinstance(self.mesh, Posed) else self.mesh
        return Camera.framing(still, aspect=self.width / self.height)

    def default_lights(self) -> tuple:
        return default_lights(self.camera, fill=self.sky_samples == 0)
