"""OpenCL device choice, compute-unit limits and the kernel program.

The device is the one asked for (a pyopencl.Device or "platform:device" indices), else the
one PYOPENCL_CTX names (pyopencl's convention), else the first CPU device (PoCL's), else the
first device of any kind. Compute units are limited with OpenCL sub-devices; PoCL 3's CPU
device accepts them but keeps using all its threads, which only POCL_MAX_PTHREAD_COUNT caps
(process-wide, read at start-up). The program is built once per context and kept by its
owner (PoCL caches compiled kernels on disk too).
"""

from __future__ import annotations

import hashlib
import os
import warnings
from importlib import resources
from pathlib import Path
from typing import Callable

import pyopencl as cl

from .bvh import STACK_SIZE
from .params import check_int

# Concatenated in this order: each file uses only what the ones before it define. The
# acceleration file (bvh.cl or spheres.cl) provides traverse().
KERNEL_FILES = ("ray.cl", "triangle.cl", "instance.cl", "{accel}.cl", "shade.cl", "sky.cl",
                "render.cl", "query.cl")
# Each accel mode and the file that traverses it: "flat" is a two-level BVH of one instance.
ACCEL_FILES = {"bvh": "bvh", "flat": "bvh", "spheres": "spheres"}
ACCELS = tuple(ACCEL_FILES)
KERNELS = ("render", "intersect_rays", "occluded_rays")
# No fast-relaxed-math build option: the slab tests rely on inf and NaN.
BUILD_OPTIONS = ["-cl-std=CL1.2", f"-DSTACK_SIZE={STACK_SIZE}"]


def all_devices() -> list[tuple[int, int, cl.Device]]:
    """(platform index, device index, device) for every OpenCL device; [] with no platform."""
    try:
        platforms = cl.get_platforms()
    except cl.Error:  # the ICD loader found no platform at all
        return []
    return [(i, j, d) for i, p in enumerate(platforms) for j, d in enumerate(p.get_devices())]


def list_devices() -> list[str]:
    """One line per device: its "P:D" index for --device / PYOPENCL_CTX and what it is."""
    lines = []
    for i, j, d in all_devices():
        kind = cl.device_type.to_string(d.type)
        lines.append(f"{i}:{j}  {d.name.strip()}  [{d.platform.name.strip()}, {kind}, "
                     f"{d.max_compute_units} compute units, work groups up to "
                     f"{d.max_work_group_size}, {d.global_mem_size / 2**30:.1f} GiB]")
    return lines


def choose_device(device: cl.Device | str | None = None) -> cl.Device:
    """A pyopencl.Device as given; "P:D" (or "P") picks by platform and device index; None
    takes PYOPENCL_CTX if set, else the first CPU device, else the first device."""
    if isinstance(device, cl.Device):
        return device
    if device is None and os.environ.get("PYOPENCL_CTX"):
        try:
            return cl.create_some_context(interactive=False).devices[0]
        except (cl.Error, RuntimeError) as e:
            raise ValueError(f"PYOPENCL_CTX={os.environ['PYOPENCL_CTX']!r} names no OpenCL device "
                             f"({e}); `forestcl devices` lists them") from None
    found = all_devices()
    if not found:
        raise ValueError("no OpenCL platform or device found; install a driver such as PoCL "
                         "(pip install pocl-binary-distribution)")
    if device is None:
        cpus = [d for _, _, d in found if d.type & cl.device_type.CPU]
        return (cpus or [d for _, _, d in found])[0]
    if isinstance(device, str):
        platform, _, index = device.partition(":")
        for i, j, d in found:
            if platform.strip() == str(i) and (index.strip() or "0") == str(j):
                return d
    raise ValueError(f"device must be a pyopencl.Device, None or one of "
                     f"{', '.join(repr(f'{i}:{j}') for i, j, _ in found)}; got {device!r}")


def limit_compute_units(device: cl.Device, compute_units: int | None) -> cl.Device:
    """`device` itself, or a sub-device of it with `compute_units` compute units."""
    if compute_units is None:
        return device
    available = device.max_compute_units
    compute_units = check_int("compute_units", compute_units, 1, available)
    if compute_units == available:
        return device
    props = device.partition_properties or []
    if "PoCL 3." in device.platform.version:
        # Measured: PoCL 3's pthread driver reports the sub-device's size but still spreads
        # its work over every thread of the process.
        warnings.warn(f"PoCL 3 runs sub-devices on all its threads; to use {compute_units} "
                      f"compute units, set POCL_MAX_PTHREAD_COUNT={compute_units} before the "
                      f"first OpenCL call", RuntimeWarning, stacklevel=3)
    if cl.device_partition_property.EQUALLY in props:
        return device.create_sub_devices([cl.device_partition_property.EQUALLY, compute_units])[0]
    if cl.device_partition_property.BY_COUNTS in props:
        return device.create_sub_devices([cl.device_partition_property.BY_COUNTS, compute_units,
                                          cl.device_partition_property.BY_COUNTS_LIST_END])[0]
    raise ValueError(f"device {device.name!r} cannot be split into sub-devices, so compute_units "
                     f"must be None or {available}, got {compute_units}")


def kernel_folder():
    """The installed kernel sources, or the checkout's kernels/ when run from a source tree
    that is not installed (where `forestcl.kernels` does not exist)."""
    try:
        return resources.files("forestcl.kernels")
    except ModuleNotFoundError:
        return Path(__file__).resolve().parent.parent / "kernels"


def kernel_source(accel: str) -> str:
    if accel not in ACCELS:
        raise ValueError(f"accel must be one of {', '.join(map(repr, ACCELS))}, got {accel!r}")
    folder = kernel_folder()
    parts = []
    for name in KERNEL_FILES:
        name = name.format(accel=ACCEL_FILES[accel])
        parts.append(f"/* ---- {name} ---- */\n" + folder.joinpath(name).read_text())
    return "\n".join(parts)


def _build_marker(context: cl.Context, source: str) -> Path:
    """A file whose presence says this source was built for this device before (and so
    sits in PoCL's kernel cache)."""
    device = context.devices[0]
    key = hashlib.sha256("\0".join([source, " ".join(BUILD_OPTIONS), device.name,
                                     device.platform.version, device.driver_version]).encode())
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "forestcl"
    return cache / f"built-{key.hexdigest()[:20]}"


def build_program(context: cl.Context, source: str,
                  announce: Callable[[str], None] | None = None) -> cl.Program:
    """Build the program; tell `announce` first when this is the first build on this device."""
    marker = _build_marker(context, source)
    first = not marker.exists()
    if first and announce is not None:
        announce("compiling OpenCL kernels (the first run only; later runs use the kernel cache)")
    program = cl.Program(context, source).build(options=BUILD_OPTIONS)
    if first:
        try:
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.touch()
        except OSError:
            pass  # no writable cache folder: the message simply shows again next time
    return program
