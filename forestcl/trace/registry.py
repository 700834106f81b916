"""The acceleration structures and BVH builders a Renderer offers, by name: the one list that
the command line, the window, the Renderer's checks and the benchmark take their choices from.

Imports nothing: every layer above trace/ may read it without pulling in OpenCL.
"""

# Each accel and what the kernels trace for it. "flat" is a two-level BVH of one instance.
ACCELS = {
    "bvh": "a two-level BVH: a BLAS per prototype or tree, a TLAS over the instances",
    "flat": "one BVH over every triangle",
    "spheres": "the paper's bounding sphere per instance, then every triangle it holds",
}
# Who builds the BVHs of "bvh" and "flat".
BUILDERS = {
    "ploc": "PLOC clustering in OpenCL on the renderer's device",
    "sah": "binned SAH in numpy on the host (the quality reference)",
}
DEFAULT_ACCEL = "bvh"
DEFAULT_BUILDER = "ploc"


def check_accel(accel: str) -> str:
    if accel not in ACCELS:
        raise ValueError(f"accel must be one of {', '.join(map(repr, ACCELS))}, got {accel!r}")
    return accel


def check_builder(build: str) -> str:
    if build not in BUILDERS:
        raise ValueError(f"build must be one of {', '.join(map(repr, BUILDERS))}, got {build!r}")
    return build
