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


def _one_of(what: str, name: str, choices: dict) -> str:
    if name not in choices:
        raise ValueError(f"{what} must be one of {', '.join(map(repr, choices))}, got {name!r}")
    return name


def check_accel(accel: str) -> str:
    return _one_of("accel", accel, ACCELS)


def check_builder(build: str) -> str:
    return _one_of("build", build, BUILDERS)
