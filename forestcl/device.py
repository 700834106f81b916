"""OpenCL device choice, compute-unit limits and the kernel program.

The device is the one asked for, else the one PYOPENCL_CTX names (pyopencl's convention),
else the first CPU device (PoCL's), else the first device of any kind. Compute units are
limited with OpenCL sub-devices, which PoCL's CPU device supports; the program is built
once per context and kept by its owner (PoCL caches compiled kernels on disk too).
"""

from __future__ import annotations

import os
from importlib import resources

import pyopencl as cl

from .params import check_int

# Concatenated in this order: each file uses only what the ones before it define. The
# acceleration file (bvh.cl or spheres.cl) provides traverse().
KERNEL_FILES = ("ray.cl", "triangle.cl", "{accel}.cl", "shade.cl", "render.cl", "query.cl")
ACCELS = ("bvh", "spheres")
KERNELS = ("render", "intersect_rays", "occluded_rays")
BUILD_OPTIONS = ["-cl-std=CL1.2"]   # and no -cl-fast-relaxed-math: the slab tests need inf


def choose_device(device: cl.Device | None = None) -> cl.Device:
    if device is not None:
        if not isinstance(device, cl.Device):
            raise ValueError(f"device must be a pyopencl.Device or None, got {device!r}")
        return device
    if os.environ.get("PYOPENCL_CTX"):
        return cl.create_some_context(interactive=False).devices[0]
    devices = [d for p in cl.get_platforms() for d in p.get_devices()]
    if not devices:
        raise RuntimeError("no OpenCL device found; install a driver such as PoCL "
                           "(pip install pocl-binary-distribution)")
    cpus = [d for d in devices if d.type & cl.device_type.CPU]
    return (cpus or devices)[0]


def limit_compute_units(device: cl.Device, compute_units: int | None) -> cl.Device:
    """`device` itself, or a sub-device of it with `compute_units` compute units."""
    if compute_units is None:
        return device
    available = device.max_compute_units
    compute_units = check_int("compute_units", compute_units, 1, available)
    if compute_units == available:
        return device
    props = device.partition_properties or []
    if cl.device_partition_property.EQUALLY in props:
        return device.create_sub_devices([cl.device_partition_property.EQUALLY, compute_units])[0]
    if cl.device_partition_property.BY_COUNTS in props:
        return device.create_sub_devices([cl.device_partition_property.BY_COUNTS, compute_units,
                                          cl.device_partition_property.BY_COUNTS_LIST_END])[0]
    raise ValueError(f"device {device.name!r} cannot be split into sub-devices, so compute_units "
                     f"must be None or {available}, got {compute_units}")


def kernel_source(accel: str) -> str:
    if accel not in ACCELS:
        raise ValueError(f"accel must be one of {', '.join(map(repr, ACCELS))}, got {accel!r}")
    folder = resources.files("forestcl.kernels")
    parts = []
    for name in KERNEL_FILES:
        name = name.format(accel=accel)
        parts.append(f"/* ---- {name} ---- */\n" + folder.joinpath(name).read_text())
    return "\n".join(parts)


def build_program(context: cl.Context, accel: str) -> cl.Program:
    return cl.Program(context, kernel_source(accel)).build(options=BUILD_OPTIONS)
