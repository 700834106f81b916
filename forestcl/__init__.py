"""forestcl: grow procedural forests with a pipe model and ray trace them in OpenCL."""

from .params import BARK, GROUND, LEAF, PRESETS, ROCK, SNOW, Material, Preset, TreeParams
from .mesh import Mesh
from .instances import InstancedMesh
from .forest import Forest
from .placement import exclusion_radius
from .terrain import TERRAIN_PRESETS, Terrain
from .sky import DaylightSky, Fog, GradientSky
from .scene import Camera, Light, Scene, SunLight
from .device import DeviceError
from .render import Renderer
from .image import save_animation, save_png

__version__ = "0.1.0"

__all__ = [
    "BARK", "LEAF", "GROUND", "ROCK", "SNOW", "PRESETS", "Material", "Preset", "TreeParams",
    "Mesh", "InstancedMesh", "Forest", "exclusion_radius", "TERRAIN_PRESETS", "Terrain", "DaylightSky", "Fog",
    "GradientSky", "Camera", "Light", "Scene", "SunLight", "DeviceError", "Renderer", "save_animation", "save_png",
]
