"""OpenCL device choice, compute-unit limits and the kernel program.

The device is the one asked for (a pyopencl.Device or "platform:device" indices), else the
one PYOPENCL_CTX names (pyopencl's convention), else the first CPU device (PoCL's), else the
first device of any kind. Compute units are limited with OpenCL sub-devices; PoCL 3's CPU
device accepts them but keeps using all its threads, which only POCL_MAX_PTHREAD_COUNT caps
(process-wide, read at start-up). The program is built once per context and kept by its
owner (PoCL caches compiled kernels on disk too).

Imports pyopencl, layout.py, registry.py and params; nothing else of the package.
"""

from __future__ import annotations

import functools
import hashlib
import os
import re
import sys
import warnings
from contextlib import contextmanager
from importlib import resources
from pathlib import Path
from typing import Callable

import pyopencl as cl

from .layout import PACKET_WIDTHS, build_defines
from .registry import check_accel
from ..params import check_int

# The programs' files: each kernel file #includes what it uses (with an include guard), so
# the order is the includes' and each file compiles alone (a compiler given -I kernels/ and
# layout.py's defines). program_source() inlines the includes itself, so the program's source
# holds every byte it is built from: a kernel cache keyed on the source (PoCL's, pyopencl's,
# _build_marker's) sees an edit to any included file.
RENDER_FILES = ("render.cl", "query.cl")
BUILDER_FILES = ("build.cl",)
REFIT_FILES = ("refit.cl", "skin.cl")
# Each accel mode and the file whose traverse() walks it, the one `#include ACCEL_FILE` names:
# "flat" is a two-level BVH of one instance.
ACCEL_FILES = {"bvh": "bvh.cl", "flat": "bvh.cl", "spheres": "spheres.cl"}
_INCLUDE = re.compile(r'^\s*#\s*include\s+(?:"([\w.]+)"|(ACCEL_FILE))\s*(/\*.*\*/)?\s*$')
KERNELS = ("render", "intersect_rays", "occluded_rays")
# And for a BVH, those that trace packets (render.cl's camera_hits, query.cl's).
BVH_KERNELS = KERNELS + ("camera_hits", "intersect_packets")
# No fast-relaxed-math build option: the slab tests rely on inf and NaN. Every number the
# kernels share with Python comes from layout.py as a define, for every program.
BUILD_OPTIONS = ["-cl-std=CL1.2", *build_defines()]
# Platforms whose compiler links clang's target-free bit builtins (__builtin_ctz,
# __builtin_reduce_or) though it defines no __AVX__, so that ray.cl's lane masks take them:
# Intel's, which chooses the instructions itself. Oclgrind cannot link them; PoCL's CPU device
# names its AVX target and takes the x86 forms.
BIT_BUILTIN_PLATFORMS = ("Intel(R) OpenCL",)


def packet_width(device: cl.Device) -> int:
    """Camera rays a packet on `device` (layout.PACKET_WIDTHS, kernels/packet.cl): sixteen
    where its own float vectors are sixteen wide (AVX-512, whose registers a float16 fills),
    else eight. Either gives the same hits."""
    return PACKET_WIDTHS[-1] if device.native_vector_width_float >= PACKET_WIDTHS[-1] \
        else PACKET_WIDTHS[0]


def build_options(device: cl.Device, packet: int | None = None) -> list[str]:
    """The build options for `device`: BUILD_OPTIONS, the packet width (`packet`, else
    packet_width's) and what its compiler can link."""
    options = [*BUILD_OPTIONS, f"-DPACKET={packet or packet_width(device)}"]
    if device.platform.name.strip() in BIT_BUILTIN_PLATFORMS:
        options.append("-DCLANG_BIT_BUILTINS")
    return options


def register_pip_drivers() -> None:
    """Let the OpenCL loader find Intel's CPU runtime when it was installed from PyPI (the
    `devices` extra): its wheel's ICD file names a build machine's path, so the library it
    puts in the environment's lib/ is named to the loader through OCL_ICD_FILENAMES, before
    the loader's first call. PoCL and Oclgrind register themselves beside pyopencl. Where
    OCL_ICD_VENDORS is set, the user has chosen the drivers and nothing is added.

    Called by the first device query (all_devices, choose_device), not on import: importing
    forestcl changes no environment variable, and pyopencl asks for platforms only when
    called. A program that asks pyopencl for platforms itself first, and then passes a
    pyopencl.Device, gets the drivers the loader found without this."""
    library = Path(sys.prefix) / "lib" / "libintelocl.so"
    listed = os.environ.get("OCL_ICD_FILENAMES", "")
    if os.environ.get("OCL_ICD_VENDORS"):
        return
    if library.exists() and str(library) not in listed.split(":"):
        os.environ["OCL_ICD_FILENAMES"] = ":".join(filter(None, [listed, str(library)]))


def all_devices() -> list[tuple[int, int, cl.Device]]:
    """(platform index, device index, device) for every OpenCL device; [] with no platform."""
    register_pip_drivers()
    try:
        platforms = cl.get_platforms()
    except cl.Error:  # the ICD loader found no platform at all
        return []
    return [(i, j, d) for i, p in enumerate(platforms) for j, d in enumerate(p.get_devices())]


def list_devices() -> list[str]:
    """One line per device: its "P:D" index for --device / PYOPENCL_CTX and what it is."""
    lines = []
    for i, j, d in all_devices():
        kinds = [k for k in ("CPU", "GPU", "ACCELERATOR") if d.type & getattr(cl.device_type, k)]
        # Oclgrind's device claims to be every kind at once.
        kind = "simulator" if len(kinds) == 3 else " | ".join(kinds) or "custom"
        lines.append(f"{i}:{j}  {d.name.strip()}  [{d.platform.name.strip()}, {kind}, "
                     f"{d.max_compute_units} compute units, work groups up to "
                     f"{d.max_work_group_size}, {d.global_mem_size / 2**30:.1f} GiB]")
    return lines


def _default_rank(device: cl.Device) -> int:
    """Which device a plain run takes, lowest first: PoCL's CPU device, then other CPU devices,
    then the rest; a simulator such as Oclgrind (whose type claims every kind) only when named."""
    platform = device.platform.name
    if "Oclgrind" in platform:
        return 3
    if "Portable Computing Language" in platform:
        return 0
    return 1 if device.type == cl.device_type.CPU else 2


# Where a host array starts for a CPU device to read it in place as a buffer (at least a
# float8 row).
ZERO_COPY_ALIGNMENT = 128


def reads_host_memory(device: cl.Device) -> bool:
    """Whether the device works in the host's own memory (a CPU device): a buffer made over a
    host array with USE_HOST_PTR is then that array, read in place, not a copy."""
    return bool(device.type & cl.device_type.CPU)


def _describe(device: cl.Device) -> str:
    """The words a --device name fragment is matched against."""
    p = device.platform
    return " ".join([p.name, p.vendor, p.version, device.name, device.vendor]).lower()


def choose_device(device: cl.Device | str | None = None) -> cl.Device:
    """A pyopencl.Device as given; "P:D" (or "P") picks by platform and device index, any other
    text by a case-insensitive fragment of the platform's or device's name ("intel", "pocl",
    "oclgrind") that must match one device; None takes FORESTCL_DEVICE (any of those forms) or
    PYOPENCL_CTX if set, else PoCL's CPU device, else the first CPU device, else the first:
    the first of those whose compiler works here (compiles), warning when PoCL's does not.
    The first query names Intel's runtime from the `devices` extra to the OpenCL loader
    (register_pip_drivers: OCL_ICD_FILENAMES)."""
    if isinstance(device, cl.Device):
        return device
    register_pip_drivers()      # before pyopencl's first platform query
    if device is None and os.environ.get("FORESTCL_DEVICE"):
        return choose_device(os.environ["FORESTCL_DEVICE"])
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
        ranked = sorted((d for _, _, d in found), key=_default_rank)
        usable = next((d for d in ranked if compiles(d)), None)
        if usable is None:
            return ranked[0]        # its build will fail, saying why (build_program)
        if usable is not ranked[0] and "Portable Computing Language" in ranked[0].platform.name:
            _say_pocl_is_passed_over(f"{usable.name.strip()} [{usable.platform.name.strip()}]")
        return usable
    listed = ", ".join(f"{i}:{j} {d.name.strip()} [{d.platform.name.strip()}]" for i, j, d in found)
    if isinstance(device, str) and device.strip():
        platform, _, index = device.partition(":")
        if platform.strip().isdigit():
            for i, j, d in found:
                if platform.strip() == str(i) and (index.strip() or "0") == str(j):
                    return d
        else:
            matches = [d for _, _, d in found if device.strip().lower() in _describe(d)]
            if len(matches) == 1:
                return matches[0]
            if matches:
                raise ValueError(f"device {device!r} matches {len(matches)} devices; give more of "
                                 f"the name or P:D, one of: {listed}")
    raise ValueError(f"device must be a pyopencl.Device, None, P:D or a name fragment of one of: "
                     f"{listed}; got {device!r}")


# PoCL's PyPI build (LLVM 14) does not know CPUs newer than it (AMD's Zen 5, for one): its
# compiler then asks for target CPU "generic", which it rejects, and builds nothing.
UNKNOWN_CPU = "unknown target CPU"
UNKNOWN_CPU_HINT = ("PoCL's LLVM predates this processor: install Intel's CPU runtime, the "
                    "devices extra (pip install \".[devices]\" in forestcl's checkout), or choose "
                    "another device with --device")


@functools.lru_cache(maxsize=None)
def compiles(device: cl.Device) -> bool:
    """Whether the device's compiler builds a kernel at all, tried once a process on an empty
    kernel: what a plain run's device choice skips a device for."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", cl.CompilerWarning)    # a log of remarks, not failure
        try:
            cl.Program(cl.Context([device]), "__kernel void probe(void) {}").build()
        except cl.Error:
            return False
    return True


@functools.lru_cache(maxsize=None)
def _say_pocl_is_passed_over(instead: str) -> None:
    """Warn, once a process, that a plain run takes `instead` because PoCL cannot compile."""
    warnings.warn(f"PoCL's compiler does not know this processor (its LLVM predates it); using "
                  f"{instead}", RuntimeWarning, stacklevel=4)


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


class DeviceError(RuntimeError):
    """The OpenCL device failed us: the program did not build, a kernel could not be made, a
    buffer or launch failed, the context was lost. The message is one line naming the device
    and the first useful line of the log; `log` holds the whole build log or runtime message."""

    def __init__(self, device: cl.Device, what: str, log: str = ""):
        self.device = device
        self.log = log.strip()
        first = first_useful_line(self.log)
        super().__init__(f"{device.name.strip()} ({device.platform.name.strip()}): {what}"
                         + (f": {first}" if first else ""))


def first_useful_line(log: str) -> str:
    """The line of a build log or error that says most: the first naming an error, else the
    first that is not empty."""
    lines = [line.strip() for line in log.splitlines() if line.strip()]
    errors = [line for line in lines if "error" in line.lower()]
    return (errors or lines or [""])[0][:300]


@contextmanager
def device_errors(device: cl.Device, what: str):
    """Turn the runtime's failures inside the block into a DeviceError saying `what` failed."""
    try:
        yield
    except cl.Error as e:
        raise DeviceError(device, what, str(e)) from None


def kernel_folder():
    """The kernel sources: FORESTCL_KERNEL_DIR if set (to try edited kernels without
    reinstalling), else the kernels/ of the source tree this package was imported from, else
    the installed ones. The source tree comes first: an editable install maps
    `forestcl.kernels` to its own checkout, which a second checkout on PYTHONPATH (a git
    worktree) would otherwise pair with its Python code."""
    if os.environ.get("FORESTCL_KERNEL_DIR"):
        return Path(os.environ["FORESTCL_KERNEL_DIR"])
    source = Path(__file__).resolve().parents[2]
    if (source / "pyproject.toml").is_file() and (source / "kernels" / "bvh.cl").is_file():
        return source / "kernels"
    return resources.files("forestcl.kernels")


@functools.lru_cache(maxsize=1)
def kernel_digest() -> str:
    """A hash of every kernel source file: workers must trace with the same kernels."""
    h = hashlib.sha256()
    for f in sorted(kernel_folder().iterdir(), key=lambda f: f.name):
        if f.name.endswith(".cl"):
            h.update(f.name.encode() + b"\0" + f.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def program_source(files, accel: str = "bvh") -> str:
    """One source text of the kernel `files` and everything they #include, each file once, in
    the order a preprocessor meets them; ACCEL_FILE is the `accel` mode's file (ACCEL_FILES)."""
    folder = kernel_folder()
    seen: set[str] = set()

    def expand(name: str) -> str:
        if name in seen:
            return ""
        seen.add(name)
        lines = []
        for line in folder.joinpath(name).read_text().splitlines(keepends=True):
            match = _INCLUDE.match(line)
            lines.append(expand(match.group(1) or ACCEL_FILES[accel]) if match else line)
        return f"/* ---- {name} ---- */\n" + "".join(lines) + f"/* ---- end of {name} ---- */\n"

    return "".join(expand(name) for name in files)


def kernel_source(accel: str) -> str:
    """The render program's source: the render and query kernels for `accel`."""
    check_accel(accel)
    return program_source(RENDER_FILES, accel)


def _build_marker(context: cl.Context, source: str, options: list[str]) -> Path:
    """A file whose presence says this source was built with these options for this device
    before (and so sits in PoCL's kernel cache)."""
    device = context.devices[0]
    key = hashlib.sha256("\0".join([source, " ".join(options), device.name,
                                     device.platform.version, device.driver_version]).encode())
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "forestcl"
    return cache / f"built-{key.hexdigest()[:20]}"


def build_program(context: cl.Context, source: str,
                  announce: Callable[[str], None] | None = None,
                  packet: int | None = None) -> tuple[cl.Program, str]:
    """Build the program (its packets `packet` rays, else packet_width's); tell `announce`
    first when this is the first build on this device. Returns the program and its build log
    (warnings, often empty); DeviceError if it fails."""
    device = context.devices[0]
    options = build_options(device, packet)
    marker = _build_marker(context, source, options)
    first = not marker.exists()
    if first and announce is not None:
        announce("compiling OpenCL kernels (the first run only; later runs use the kernel cache)")
    program = cl.Program(context, source)
    with warnings.catch_warnings():
        # pyopencl repeats a non-empty log as a warning; it is returned instead.
        warnings.simplefilter("ignore", cl.CompilerWarning)
        try:
            program.build(options=options)
        except cl.Error as e:
            try:
                log = program.get_build_info(device, cl.program_build_info.LOG)
            except cl.Error:
                log = ""
            log = log or str(e)
            hint = f" ({UNKNOWN_CPU_HINT})" if UNKNOWN_CPU in log else ""
            raise DeviceError(device, "the kernels did not build" + hint, log) from None
    log = program.get_build_info(device, cl.program_build_info.LOG) or ""
    if first:
        try:
            marker.parent.mkdir(parents=True, exist_ok=True)
            marker.touch()
        except OSError:
            pass  # no writable cache folder: the message simply shows again next time
    return program, log
