"""forestcl: grow procedural forests with a pipe model and ray trace them in OpenCL."""

from .params import BARK, GROUND, LEAF, PRESETS, Material, Preset, TreeParams
from .mesh import Mesh

__version__ = "0.1.0"
