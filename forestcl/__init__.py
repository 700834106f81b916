"""forestcl: grow procedural forests with a pipe model and ray trace them in OpenCL.

forestcl comes from a course paper, "Visualization of forested terrain" (Bauman Moscow State
Technical University, software engineering department): its growth model, exclusion radius,
bounding-sphere tracing and lighting. Wherever a comment or docstring in this package says
"the paper", it means that one; "not in the paper" marks what forestcl adds. docs/architecture.md
describes the stages and how data flows through them.

This module re-exports the public Python API from the stages: the shared modules (params,
image), geometry/, model/ and trace/. It imports nothing from app/, whose front ends import it.
"""

from .params import BARK, GROUND, LEAF, PRESETS, ROCK, SNOW, Material, Preset, TreeParams
from .geometry.mesh import Mesh
from .geometry.instances import InstancedMesh
from .model.forest import Forest
from .model.placement import exclusion_radius
from .model.terrain import TERRAIN_PRESETS, Terrain
from .model.wind import Wind
from .trace.sky import DaylightSky, Fog, GradientSky
from .trace.scene import Camera, Light, Scene, SunLight
from .trace.device import DeviceError
from .trace.render import Renderer
from .image import save_animation, save_exr, save_png, show, srgb_encode

__version__ = "0.1.0"

__all__ = [
    "BARK", "LEAF", "GROUND", "ROCK", "SNOW", "PRESETS", "Material", "Preset", "TreeParams",
    "Mesh", "InstancedMesh", "Forest", "exclusion_radius", "TERRAIN_PRESETS", "Terrain", "Wind",
    "DaylightSky", "Fog", "GradientSky", "Camera", "Light", "Scene", "SunLight", "DeviceError",
    "Renderer", "save_animation", "save_exr", "save_png", "show", "srgb_encode",
]
