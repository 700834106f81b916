"""The contract between Python and the kernels (forestcl/trace/layout.py): every shared number
reaches the kernels as a build define and only so, each record's dtype is its kernel struct
byte for byte, and each kernel file builds alone from what it includes."""

import re

import numpy as np
import pyopencl as cl
import pytest

from forestcl.trace import device as devices
from forestcl.trace.device import all_devices, kernel_folder, program_source
from forestcl.trace.layout import KERNEL_STRUCTS, SHARED, build_defines
from forestcl.trace.registry import ACCELS
from forestcl.trace.render import RENDER_ARGS, render_args


def kernel_texts() -> dict:
    return {f.name: f.read_text() for f in kernel_folder().iterdir() if f.name.endswith(".cl")}


def without_comments(text: str) -> str:
    return re.sub(r"/\*.*?\*/", " ", text, flags=re.S)


def test_every_define_handed_to_the_builds_is_used_by_a_kernel_file():
    code = "\n".join(without_comments(t) for t in kernel_texts().values())
    # A use beyond the line that checks it is defined.
    used = "\n".join(line for line in code.splitlines()
                     if not re.match(r"\s*#\s*(ifndef|if\s+!?\s*defined|\|\|)", line)
                     and "defined(" not in line)
    unused = [name for name in SHARED if not re.search(rf"\b{name}\b", used)]
    assert not unused, f"defines no kernel reads: {unused}"
    assert build_defines() == [o for o in devices.BUILD_OPTIONS if o.startswith("-D")]


def test_no_kernel_file_defines_a_shared_constant_itself():
    for name, text in kernel_texts().items():
        defined = set(re.findall(r"^\s*#\s*define\s+(\w+)", text, flags=re.M))
        assert not defined & set(SHARED), f"{name} defines {sorted(defined & set(SHARED))}"


def test_each_kernel_file_builds_alone_from_its_includes(renderer):
    for name in sorted(kernel_texts()):
        source = program_source([name])
        # Each file once, and nothing left for a preprocessor to find elsewhere.
        assert source.count(f"/* ---- {name} ---- */") == 1 and "#include" not in source
        devices.build_program(renderer.context, source)


def test_an_edit_to_an_included_file_changes_the_programs_source(tmp_path, monkeypatch):
    import shutil
    folder = tmp_path / "kernels"
    shutil.copytree(str(kernel_folder()), folder)
    monkeypatch.setenv("FORESTCL_KERNEL_DIR", str(folder))
    before = devices.kernel_source("bvh")
    with open(folder / "triangle.cl", "a") as f:
        f.write("\n/* an edit */\n")
    assert devices.kernel_source("bvh") != before
    assert "spheres.cl" not in before and "spheres.cl ----" in devices.kernel_source("spheres")


STRUCT_SIZES = """
__kernel void struct_layout(__global int *out)
{
    int k = 0;
%s
}
"""


def struct_probe() -> tuple[str, list]:
    """A kernel writing sizeof each struct and the offset of each of its named fields that
    the kernel struct names alike, and what the host's dtypes say they are."""
    lines, expected = [], []
    for struct, dtype in KERNEL_STRUCTS.items():
        lines.append(f"    out[k++] = sizeof({struct});")
        expected.append((f"sizeof({struct})", dtype.itemsize))
        for field in dtype.names if struct in NAMED_FIELDS else ():
            if field.startswith("pad"):
                continue
            lines.append(f"    out[k++] = __builtin_offsetof({struct}, {field});")
            expected.append((f"{struct}.{field}", dtype.fields[field][1]))
    return STRUCT_SIZES % "\n".join(lines), expected


# The kernel structs whose members carry the host fields' names, pads aside (the others group
# fields into float4 rows, read whole: their size is what must agree).
NAMED_FIELDS = {"Camera", "Window", "ShadingSettings", "SoilGrid", "SkyLight", "Sampling"}


@pytest.mark.parametrize("where", [f"{i}:{j}" for i, j, _ in all_devices()])
def test_each_records_dtype_is_its_kernel_structs_bytes(where):
    """On every implementation: host and device must agree on sizes and alignment."""
    device = devices.choose_device(where)
    context = cl.Context([device])
    queue = cl.CommandQueue(context)
    probe, expected = struct_probe()
    if not devices.compiles(device):     # PoCL on a processor newer than its LLVM: it says so
        with pytest.raises(devices.DeviceError, match="LLVM predates this processor"):
            devices.build_program(context, devices.kernel_source("bvh") + probe)
        return
    program, _ = devices.build_program(context, devices.kernel_source("bvh") + probe)
    out = np.zeros(len(expected), np.int32)
    buffer = cl.Buffer(context, cl.mem_flags.WRITE_ONLY, out.nbytes)
    program.struct_layout(queue, (1,), None, buffer)
    cl.enqueue_copy(queue, out, buffer)
    assert dict(zip([name for name, _ in expected], out.tolist())) == dict(expected)


LANE_PROBE = """
__kernel void lane_probe(__global int *bits8, __global int *bits16, __global int *lowest)
{
    const int i = get_global_id(0);
    const int16 mask = -((int16)(i) >> (int16)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15)
                         & 1);
    bits8[i] = LANE_BITS8(mask.lo);
    bits16[i] = LANE_BITS16(mask);
    lowest[i] = i ? LOWEST_BIT(i << 8) : -1;
}
"""


@pytest.mark.parametrize("where", [f"{i}:{j}" for i, j, _ in all_devices()])
def test_lane_masks_become_their_bits_on_every_implementation(where):
    """ray.cl's LANE_BITS8, LANE_BITS16 and LOWEST_BIT, whose form differs by compiler (x86's
    movemask on PoCL, a gathering multiply on Intel's runtime, plain ORs elsewhere), over every
    mask of sixteen lanes: a wrong bit would send the walk into the wrong children."""
    device = devices.choose_device(where)
    context = cl.Context([device])
    queue = cl.CommandQueue(context)
    source = devices.kernel_source("bvh") + LANE_PROBE
    if not devices.compiles(device):     # PoCL on a processor newer than its LLVM: it says so
        with pytest.raises(devices.DeviceError, match="LLVM predates this processor"):
            devices.build_program(context, source)
        return
    program, _ = devices.build_program(context, source)
    n = 1 << 16
    out = [np.empty(n, np.int32) for _ in range(3)]
    buffers = [cl.Buffer(context, cl.mem_flags.WRITE_ONLY, a.nbytes) for a in out]
    program.lane_probe(queue, (n,), None, *buffers)
    for a, b in zip(out, buffers):
        cl.enqueue_copy(queue, a, b)
    i = np.arange(n)
    assert np.array_equal(out[0], i & 0xFF)
    assert np.array_equal(out[1], i)
    trailing = [(k & -k).bit_length() - 1 + 8 if k else -1 for k in range(n)]
    assert out[2].tolist() == trailing


def test_the_render_arguments_are_named_parts_in_the_kernels_order():
    parts = {name: [name] for name in RENDER_ARGS}
    assert render_args(parts) == list(RENDER_ARGS)
    with pytest.raises(ValueError, match="parts"):
        render_args({**parts, "extra": []})
    # One part per group of the kernel's parameters, in its order.
    signature = re.search(r"KERNEL void render\((.*?)\)\s*{", kernel_texts()["render.cl"], re.S)
    groups = [g.strip().split()[-1] for g in signature.group(1).split(",")]
    assert groups[:2] == ["ACCEL_PARAMS", "SHADING_PARAMS"] and "SKY_PARAMS" in groups


def test_every_accel_of_the_registry_has_its_traversal_file():
    assert set(devices.ACCEL_FILES) == set(ACCELS)
    assert all((kernel_folder() / name).is_file() for name in devices.ACCEL_FILES.values())
