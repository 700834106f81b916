"""What to render: the mesh, a pinhole camera, lights, the ambient and background colours."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .mesh import Mesh
from .params import check_color, check_int, check_real


def _check_vector(name: str, value, *, nonzero: bool = False) -> tuple[float, float, float]:
    try:
        xyz = tuple(value)
    except TypeError:
        xyz = ()
    if len(xyz) != 3:
        raise ValueError(f"{name} must be three finite numbers (x, y, z), got {value!r}")
    xyz = tuple(check_real(f"{name}[{i}]", c) for i, c in enumerate(xyz))
    if nonzero and not any(xyz):
        raise ValueError(f"{name} must not be the zero vector")
    return xyz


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
            raise ValueError(f"up {self.up} must not be parallel to the viewing direction {tuple(forward)}")

    def basis(self, width: int, height: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    """A directional light; `direction` is the way its light travels (from the sun, downward)."""

    direction: tuple
    intensity: float = 1.0
    color: tuple = (1.0, 1.0, 1.0)

    def __post_init__(self):
        object.__setattr__(self, "direction", _check_vector("direction", self.direction, nonzero=True))
        object.__setattr__(self, "intensity", check_real("intensity", self.intensity, 0.0, 1e6))
        object.__setattr__(self, "color", check_color("color", self.color))


SKY = (0.62, 0.76, 0.92)


class Scene:
    """A mesh (or anything with .to_mesh(), such as a Forest) with a camera, lights and colours.

    With no camera, one frames the whole mesh from a three-quarter view above; with no lights,
    a low sun from the front left casts visible shadows and a weak point light by the camera
    fills them. `ambient` is the ambient light Ia (RGB), `background` the colour of rays that
    hit nothing.
    """

    def __init__(self, forest_or_mesh, camera: Camera | None = None, lights=None,
                 background=SKY, ambient=(0.45, 0.47, 0.52), width: int = 960, height: int = 540):
        mesh = forest_or_mesh if isinstance(forest_or_mesh, Mesh) else None
        if mesh is None and hasattr(forest_or_mesh, "to_mesh"):
            mesh = forest_or_mesh.to_mesh()
        if not isinstance(mesh, Mesh):
            raise ValueError(f"Scene needs a Mesh or an object with .to_mesh() (a Forest), "
                             f"got {type(forest_or_mesh).__name__}")
        self.mesh = mesh
        self.width = check_int("width", width, 1, 16384)
        self.height = check_int("height", height, 1, 16384)
        self.background = check_color("background", background)
        self.ambient = check_color("ambient", ambient)
        self.camera = camera if camera is not None else self.default_camera()
        if not isinstance(self.camera, Camera):
            raise ValueError(f"camera must be a Camera or None, got {type(self.camera).__name__}")
        self.lights = tuple(lights) if lights is not None else self.default_lights()
        for light in self.lights:
            if not isinstance(light, (Light, SunLight)):
                raise ValueError(f"lights must be Light or SunLight objects, got {type(light).__name__}")

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """The mesh's bounding box (lo, hi) as float64 (3,) arrays; the origin for an empty mesh."""
        vertices = self.mesh.triangles.reshape(-1, 3)
        if not len(vertices):
            return np.zeros(3), np.zeros(3)
        return vertices.min(axis=0).astype(np.float64), vertices.max(axis=0).astype(np.float64)

    def default_camera(self, fov_deg: float = 40.0) -> Camera:
        """From 35 degrees round from the front (+z) and 30 degrees up, aimed a little below
        the centre of the mesh's box, just far enough back that all eight corners are in view."""
        lo, hi = self.bounds()
        look_at = (lo + hi) / 2 - np.array([0.0, 0.1 * (hi[1] - lo[1]), 0.0])
        azimuth, elevation = math.radians(35.0), math.radians(30.0)
        back = np.array([math.sin(azimuth) * math.cos(elevation), math.sin(elevation),
                         math.cos(azimuth) * math.cos(elevation)])
        probe = Camera(tuple(look_at + back), tuple(look_at), fov_deg=fov_deg)
        forward, right, up = probe.basis(self.width, self.height)
        corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])
                            for z in (lo[2], hi[2])]) - look_at
        # A corner at (x, y, z) in the camera's frame, seen from distance d behind look_at,
        # is in view when |x| <= |right| (d + z) and |y| <= |up| (d + z).
        depth = corners @ forward
        x = np.abs(corners @ right) / np.linalg.norm(right) ** 2
        y = np.abs(corners @ up) / np.linalg.norm(up) ** 2
        distance = 1.05 * max(np.max(np.maximum(x, y) - depth), 1e-3) + 1e-3
        return Camera(tuple(look_at + distance * back), tuple(look_at), fov_deg=fov_deg)

    def default_lights(self) -> tuple:
        """A warm sun from the front left, 40 degrees high, and a dim fill light above the camera."""
        sun = SunLight(direction=(0.55, -0.64, -0.54), intensity=0.85, color=(1.0, 0.96, 0.88))
        above = np.add(self.camera.position, (0.0, 0.25 * np.linalg.norm(
            np.subtract(self.camera.position, self.camera.look_at)), 0.0))
        return sun, Light(position=tuple(above), intensity=0.2, color=(0.85, 0.9, 1.0))
