"""The contract between Python and the kernels: every number both sides use and the records
the host packs for them, defined once here.

The numbers reach the kernels only as build defines (`build_defines()`, passed to every
program: the render program, the PLOC builder's and the refit's); no kernel file defines one itself, and each says which
it needs (`#ifndef NAME #error`). The records are numpy structured dtypes whose named fields
match the kernels' structs field for field and byte for byte: Instance (instance.cl),
Material, Light and SoilGrid (shade.cl), Sky (sky.cl), and the render kernel's settings
(render.cl). tests/test_layout.py checks each dtype's itemsize against the kernel's sizeof, and
the settings structs' field offsets too.

Imports numpy, params for the names of the bark patterns (params imports nothing of the
package), geometry/leaves.py for the outline images' size and geometry/mesh.py and skin.py
for the posed leaf cards' normals and frames: every module of trace/ may import it, and
nothing it reads can move.
"""

from __future__ import annotations

import numpy as np

from ..geometry.leaves import OUTLINE_SIZE
from ..geometry.mesh import LEAF_BEND
from ..geometry.skin import CARD_FRAME
from ..params import BARK_PATTERNS

# ---- the BVH: nodes, triangle blocks, leaves, the traversal stack ----------------------
NODE_WIDTH = 8       # children per node (a float8 slab test covers them all)
# A node's rows of NODE_WIDTH values: lo.x, hi.x, lo.y, hi.y, lo.z, hi.z of the child boxes,
# the children's links (int bits), a pad row; 256 bytes a node.
NODE_CHILD_ROW = 6
NODE_ROWS = 8
BLOCK_WIDTH = 4      # triangles per block (float4 lanes of a triangle4 block)
# A block's rows of BLOCK_WIDTH values: v0.xyz, v1.xyz, v2.xyz of each lane's triangle, then
# the lanes' triangle indices (int bits, -1 for padding).
BLOCK_PRIM_ROW = 9
BLOCK_ROWS = 10
# A triangle index with this bit set in a block is a leaf card's whose outline the kernels
# test at a hit (kernels/leaf.cl): only those lanes pay for it. Triangle indices stay below.
BLOCK_CUTOUT = 1 << 30
# Blocks a leaf holds at most. Thirty-two triangles: a ray meets fewer nodes, whose tests and
# stack are dearer than four float8 triangle tests; on the reference forest leaves of 32
# traced more rays a second than leaves of 16 or of 64.
LEAF_BLOCKS = 8
LEAF_SIZE = BLOCK_WIDTH * LEAF_BLOCKS
LEAF_COUNT_BITS = (LEAF_BLOCKS - 1).bit_length()    # a leaf link's low bits: its blocks - 1
# Entries of the kernels' traversal stack; a BVH's depth is checked against it. Room for depth
# 31: land that reaches the horizon makes flat BVHs deeper (PLOC's Morton codes are 21 bits
# per axis for that reason).
STACK_SIZE = 224
# Instance boxes grow by this fraction of their size and distance from the origin, which covers
# the rounding of the ray's move into object space (accel.world_boxes, refit.cl).
BOX_PAD = 2.0 ** -18
# The accel's entry (ACCEL_PARAMS' accel_entry) where the scene is one tree entered through
# its single instance, numbered 0: the ~instance code of a TLAS leaf, as the kernels read it.
ENTER_INSTANCE_0 = ~0

# ---- the PLOC builder (build.cl) -------------------------------------------------------
# Neighbours searched on either side (one float8 each in the kernel): 8 is where Meister and
# Bittner's SAH cost levels off.
NEIGHBOURS = 8
RADIX_BITS = 8       # bits per pass of the radix sort

# ---- rendering (render.cl, shade.cl, sky.cl) -------------------------------------------
TILE = 8             # the render kernel's pixels go in TILE x TILE squares
# Camera rays a packet (kernels/packet.cl): the lanes of a float8, or of a float16 where the
# device's own float vectors are that wide (device.packet_width), the kernels' PACKET.
PACKET_WIDTHS = (8, 16)
# The bark patterns as bark.cl numbers them (a material's bark_pattern): BARK_FLAT, ...
BARK_PATTERN_IDS = {f"BARK_{name.upper()}": k for k, name in enumerate(BARK_PATTERNS)}
# The sRGB encoding starts from a bucket's code: the floats from SRGB_FLOOR (below it every
# value is code 0) by their top 16 bits (sky.py's SRGB_BUCKET_CODES).
SRGB_FLOOR = 2.0 ** -13
SKY_GRADIENT, SKY_DAYLIGHT = 0, 1    # sky models as the kernel numbers them
IRRADIANCE_TERMS = 9                 # order-2 spherical harmonics of the sky's irradiance


def _float4s(dtype: np.dtype) -> int:
    assert dtype.itemsize % 16 == 0, dtype
    return dtype.itemsize // 16


# ---- the records (each a whole number of float4, as the kernels load them) -------------
# An instance: the three rows of its object-from-world affine (x_object = row . (x, 1)), then
# where its TLAS leaf enters the prototype's BLAS (bvh: a node or a leaf link, its root or
# below it; spheres: the prototype), its number, whether it moves its prototype (1; 0 for the
# identity) and a pad. Kernel: Instance (instance.cl).
INSTANCE = np.dtype([("object_from_world", np.float32, (3, 4)), ("entry", np.int32),
                     ("id", np.int32), ("moves", np.int32), ("pad", np.int32)])
# A material, in linear light; `outline` is the number of its outline image among the accel's
# (geometry/leaves.py; OUTLINE_NONE: the whole card), `bark_pattern` its
# bark's number (BARK_PATTERN_IDS), in a row of its own. Kernel: Material (material.cl).
MATERIAL = np.dtype([("color", np.float32, 3), ("ka", np.float32),
                     ("specular_color", np.float32, 3), ("kd", np.float32),
                     ("ks", np.float32), ("shininess", np.float32), ("translucency", np.float32),
                     ("variation", np.float32),
                     ("noise_scale", np.float32), ("noise_seed", np.uint32), ("soil", np.float32),
                     ("outline", np.int32), ("bark_pattern", np.int32), ("pad", np.int32, 3)])
OUTLINE_NONE = -1
# A light: (position, 1) for a point light or (direction towards the light, 0) for the sun,
# then its colour times its intensity, in linear light. No distance falloff. Kernel: Light.
LIGHT = np.dtype([("where", np.float32, 3), ("is_point", np.float32),
                  ("power", np.float32, 3), ("pad", np.float32)])
# The sky: the direction towards the sun and the model (SKY_GRADIENT or SKY_DAYLIGHT, as a
# float), then for a gradient the zenith and horizon colours, for daylight Perez's A, B, C, D,
# E and the zenith scale, each as (Y, x, y); the two models' fields share bytes. Kernel: Sky.
SKY = np.dtype({"names": ["toward_sun", "model", "zenith", "horizon", "perez", "zenith_scale"],
                "formats": [(np.float32, 3), np.float32, (np.float32, 3), (np.float32, 3),
                            (np.float32, (5, 4)), (np.float32, 3)],
                "offsets": [0, 12, 16, 32, 16, 96], "itemsize": 112})
# Fog: density at `height`, its falloff above it, that height, a pad. Kernel: float4 fog.
FOG = np.dtype([("density", np.float32), ("falloff", np.float32), ("height", np.float32),
                ("pad", np.float32)])

# ---- the render kernel's settings, each passed by value (render.cl, shade.cl) ---------
# Laid out as the kernel's structs are: float4 fields first, then 4-byte fields in fours, so
# that the packed numpy layout is the C one on every device.
_VEC = (np.float32, 4)
# The camera's exposure is the factor its light is scaled by (2 to the EV) before the clamp.
CAMERA = np.dtype([("eye", *_VEC), ("forward", *_VEC), ("right", *_VEC), ("up", *_VEC),
                   ("width", np.int32), ("height", np.int32), ("exposure", np.float32),
                   ("pad", np.int32)])
WINDOW = np.dtype([("x", np.int32), ("y", np.int32), ("width", np.int32), ("height", np.int32)])
SHADING = np.dtype([("smooth", np.int32), ("n_lights", np.int32), ("n_firsts", np.int32),
                    ("search_firsts", np.int32)])
SOIL = np.dtype([("frame", *_VEC), ("color", *_VEC), ("width", np.int32), ("height", np.int32),
                 ("pad", np.int32, 2)])
SKY_LIGHT = np.dtype([("ambient", *_VEC), ("fog", FOG), ("n_sky", np.int32), ("pad", np.int32, 3)])
SAMPLING = np.dtype([("n_samples", np.int32), ("bounces", np.int32), ("first_sample", np.int32),
                     ("end_sample", np.int32), ("keep_sums", np.int32), ("aovs", np.int32),
                     ("packets", np.int32), ("pad", np.int32)])
# Each record and settings dtype by the name of the kernel struct it mirrors.
KERNEL_STRUCTS = {"Instance": INSTANCE, "Material": MATERIAL, "Light": LIGHT, "Sky": SKY,
                  "Camera": CAMERA, "Window": WINDOW, "ShadingSettings": SHADING,
                  "SoilGrid": SOIL, "SkyLight": SKY_LIGHT, "Sampling": SAMPLING}

INSTANCE_SIZE = _float4s(INSTANCE)    # float4 per record, as the kernels' sizeof / 16
MATERIAL_SIZE = _float4s(MATERIAL)
LIGHT_SIZE = _float4s(LIGHT)
SKY_SIZE = _float4s(SKY)

# How far a posed leaf card's corner normals lean out from its face (mesh.card_codes' lean,
# in float32 as it multiplies the card's axes there); skin.cl lays the cards' codes again.
CARD_LEAN = float(np.float32(LEAF_BEND * np.sqrt(0.5)))

# Every number above that a kernel reads, as the build defines them. Floats are written as
# hex literals, exact.
SHARED = {
    "NODE_WIDTH": NODE_WIDTH, "NODE_CHILD_ROW": NODE_CHILD_ROW, "NODE_ROWS": NODE_ROWS,
    "BLOCK_WIDTH": BLOCK_WIDTH, "BLOCK_PRIM_ROW": BLOCK_PRIM_ROW, "BLOCK_ROWS": BLOCK_ROWS,
    "BLOCK_CUTOUT": BLOCK_CUTOUT, "OUTLINE_NONE": OUTLINE_NONE, "OUTLINE_SIZE": OUTLINE_SIZE,
    "LEAF_BLOCKS": LEAF_BLOCKS, "LEAF_SIZE": LEAF_SIZE, "LEAF_COUNT_BITS": LEAF_COUNT_BITS,
    "STACK_SIZE": STACK_SIZE, "ENTER_INSTANCE_0": ENTER_INSTANCE_0, "BOX_PAD": BOX_PAD,
    "NEIGHBOURS": NEIGHBOURS, "RADIX_BITS": RADIX_BITS,
    "TILE": TILE, "SRGB_FLOOR": SRGB_FLOOR, "SKY_GRADIENT": SKY_GRADIENT,
    "SKY_DAYLIGHT": SKY_DAYLIGHT, "IRRADIANCE_TERMS": IRRADIANCE_TERMS,
    **BARK_PATTERN_IDS,
    "INSTANCE_SIZE": INSTANCE_SIZE, "MATERIAL_SIZE": MATERIAL_SIZE, "LIGHT_SIZE": LIGHT_SIZE,
    "SKY_SIZE": SKY_SIZE, "CARD_FRAME": CARD_FRAME, "CARD_LEAN": CARD_LEAN,
}


def _literal(value) -> str:
    if isinstance(value, float):
        return f"{value.hex()}f"
    return f"({value})" if value < 0 else str(value)


def build_defines() -> list[str]:
    """The -D options that hand every shared number to a kernel build."""
    return [f"-D{name}={_literal(value)}" for name, value in SHARED.items()]
