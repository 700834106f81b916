"""Every OpenCL implementation installed: PoCL always; Intel's CPU runtime and the Oclgrind
simulator when the `devices` extra is (the README's test command installs it, and CI fails if
any of these tests skips); and any other device found, a GPU's included.

Another implementation has its own compiler and maths library (Intel's runs work-items as SIMD
lanes, as GPUs do), so its images are compared with PoCL's within a tolerance: rounding of a few ulps moves a shadow edge or
a silhouette by a pixel, so at most 0.1% of pixels may differ by more than 2 levels, and the
mean difference stays below a tenth of a level; rays must agree on hit or miss 99.99% of the
time. Oclgrind checks every memory access and looks for data races: tiny scenes go through every
kernel and option and any report it writes fails the test.
"""

import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pyopencl as cl
import pytest

from forestcl import Camera, DeviceError, Forest, Renderer, Scene
from forestcl.trace import device as devices
from forestcl.trace.device import all_devices, choose_device
from forestcl.trace.selftest import still_life, still_life_scene


def has(fragment: str) -> bool:
    return any(fragment in f"{d.platform.name} {d.name}".lower() for _, _, d in all_devices())


def others() -> list[str]:
    """P:D of every device but the default (PoCL's, where its compiler works on this processor)
    and Oclgrind's: Intel's CPU runtime, a GPU's driver; PoCL's, where it does not."""
    default = choose_device()
    return [f"{i}:{j}" for i, j, d in all_devices()
            if d != default and "Oclgrind" not in d.platform.name]


other = pytest.mark.parametrize("device", others() or [pytest.param(None, marks=pytest.mark.skip(
    reason="no OpenCL implementation but the default and Oclgrind (pip install '.[devices]' adds Intel's)"))])


def usable(device: str) -> bool:
    """Whether `device` compiles here; where not (PoCL on a processor newer than its LLVM), a
    Renderer on it must say so, and the comparison has nothing to compare."""
    if devices.compiles(choose_device(device)):
        return True
    with pytest.raises(devices.DeviceError, match="LLVM predates this processor"):
        Renderer(device=device)
    return False
oclgrind = pytest.mark.skipif(not has("oclgrind"), reason="Oclgrind is not installed "
                                                          "(pip install '.[devices]')")


def broken_kernels(tmp_path) -> Path:
    from forestcl.trace.device import kernel_folder
    folder = tmp_path / "kernels"
    shutil.copytree(str(kernel_folder()), folder)
    with open(folder / "shade.cl", "a") as f:
        f.write("\nfloat3 broken(void) { return undeclared_name; }\n")
    return folder


def test_a_kernel_that_does_not_build_is_a_device_error(tmp_path, monkeypatch):
    monkeypatch.setenv("FORESTCL_KERNEL_DIR", str(broken_kernels(tmp_path)))
    with pytest.raises(DeviceError, match="the kernels did not build: .*undeclared_name") as e:
        Renderer()
    assert isinstance(e.value, RuntimeError) and "undeclared_name" in e.value.log


def test_a_kernel_that_does_not_build_is_one_line_on_the_command_line(tmp_path):
    env = {**os.environ, "FORESTCL_KERNEL_DIR": str(broken_kernels(tmp_path))}
    out = tmp_path / "out"
    out.mkdir()
    args = [sys.executable, "-m", "forestcl", "render", "-n", "1", "-i", "10", "--width", "16",
            "--height", "9", "-o", str(out / "f.png")]
    r = subprocess.run(args, capture_output=True, text=True, env=env, timeout=120)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    errors = [line for line in r.stderr.splitlines() if line.startswith("forestcl: error:")]
    assert len(errors) == 1 and "did not build" in errors[0] and "undeclared_name" in errors[0]
    assert r.stderr.strip().splitlines()[-1] == errors[0]
    assert os.listdir(out) == []
    verbose = subprocess.run(args + ["--verbose"], capture_output=True, text=True, env=env, timeout=120)
    assert verbose.returncode == 2
    assert len(verbose.stderr.strip().splitlines()) > len(r.stderr.strip().splitlines())


def selftest(*args, env=None):
    return subprocess.run([sys.executable, "-m", "forestcl", "selftest", *args], capture_output=True,
                          text=True, env=env, timeout=600)


def test_selftest_trusts_pocl_and_not_a_leaky_kernel(tmp_path):
    r = selftest()
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip().splitlines()[-1] == "this device can be trusted"
    assert r.stdout.count("ok ") == 3
    # A triangle test that drops hits exactly on edges (strict inequalities on both sides).
    from forestcl.trace.device import kernel_folder
    folder = tmp_path / "kernels"
    shutil.copytree(str(kernel_folder()), folder)
    source = (folder / "triangle.cl").read_text()
    leaky = source.replace("(u >= 0.0f & v >= 0.0f & w >= 0.0f) | (u <= 0.0f & v <= 0.0f & w <= 0.0f)",
                           "(u > 0.0f & v > 0.0f & w > 0.0f) | (u < 0.0f & v < 0.0f & w < 0.0f)")
    assert leaky != source
    (folder / "triangle.cl").write_text(leaky)
    r = selftest(env={**os.environ, "FORESTCL_KERNEL_DIR": str(folder)})
    assert r.returncode == 1
    assert "FAILED  watertight" in r.stdout and "cannot be trusted: watertight failed" in r.stdout


def test_device_name_fragments():
    default = choose_device()
    pocl = choose_device("pocl")
    assert choose_device("POCL") == pocl and "Portable Computing Language" in pocl.platform.name
    # A plain run takes PoCL where its compiler works, else the first CPU device whose does.
    if devices.compiles(pocl):
        assert default == pocl
    else:
        assert default.type == cl.device_type.CPU and devices.compiles(default)
        assert "Oclgrind" not in default.platform.name
    with pytest.raises(ValueError, match="name fragment of one of"):
        choose_device("no such device anywhere")
    if len(all_devices()) > 1:        # every platform's version names OpenCL
        with pytest.raises(ValueError, match=r"matches \d devices"):
            choose_device("opencl")


def test_forestcl_device_names_the_default_device():
    code = "from forestcl import Renderer; print(Renderer().device.platform.name)"
    # An implementation other than the default that compiles here.
    name, platform = next((n, p) for n, p in (("pocl", "Portable"), ("intel", "Intel"),
                                               ("oclgrind", "Oclgrind"))
                          if has(n) and choose_device(n) != choose_device() and
                          devices.compiles(choose_device(n)))
    env = {**os.environ, "FORESTCL_DEVICE": name}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0 and platform in r.stdout
    env["FORESTCL_DEVICE"] = "no such device"
    r = subprocess.run([sys.executable, "-m", "forestcl", "render", "-o", "x.png"],
                       capture_output=True, text=True, env=env)
    assert r.returncode == 2 and "name fragment of one of" in r.stderr.strip().splitlines()[-1]


@pytest.fixture(scope="module")
def forest():
    return Forest.generate(6, bounds=((-12, -12), (12, 12)), seed=4, iterations=90)


def rays(mesh, n=100_000, seed=1):
    rng = np.random.default_rng(seed)
    v = mesh.triangles.reshape(-1, 3)
    target = v[rng.integers(0, len(v), n)] + rng.normal(0, 0.3, (n, 3))
    origin = target + rng.normal(0, 1, (n, 3)) * 30 + np.array([0, 30, 0])
    return origin.astype(np.float32), (target - origin).astype(np.float32)


def bark_close_up() -> Scene:
    """A lone birch's trunk from a unit in front of its bark (found by tracing out from its
    axis), where the bark's pattern has its full detail."""
    forest = Forest.generate(1, bounds=((-0.01, -0.01), (0.01, 0.01)), seed=1, preset="birch",
                             iterations=150)
    x, _, z = forest.stands[0].bases[0]
    t, _ = Renderer().prepare(forest.to_mesh()).intersect(np.float32([[x, 2.0, z]]),
                                                           np.float32([[0.0, 0.0, 1.0]]))
    front = float(z + t[0])
    camera = Camera((float(x), 2.0, front + 1.0), (float(x), 2.0, front), fov_deg=20.0)
    return Scene(forest, camera=camera, width=96, height=64)


@other
def test_other_implementations_agree_with_the_default(forest, device):
    if not usable(device):
        return
    pocl, other_device = Renderer(), Renderer(device=device)
    scenes = [still_life_scene(still_life(), width=192, height=128),
              Scene(forest, width=320, height=180, sky="daylight", spp=2), bark_close_up()]
    for scene in scenes:
        a = pocl.render(scene).astype(int)
        b = other_device.render(scene).astype(int)
        diff = np.abs(a - b).max(axis=2)
        assert (diff > 2).mean() <= 1e-3 and diff.mean() < 0.1
    mesh = forest.to_mesh()
    o, d = rays(mesh)
    t_p, _ = pocl.prepare(mesh).intersect(o, d)
    t_o, _ = other_device.prepare(mesh).intersect(o, d)
    assert (np.isfinite(t_p) == np.isfinite(t_o)).mean() >= 0.9999
    both = np.isfinite(t_p) & np.isfinite(t_o)
    np.testing.assert_allclose(t_p[both], t_o[both], rtol=1e-4)
    # Determinism holds there too.
    scene = scenes[1]
    reference = other_device.render(scene)
    for size in (1, 16, 64):
        np.testing.assert_array_equal(reference, Renderer(device=device, work_group_size=size).render(scene))
    r = selftest("--device", device)
    assert r.returncode == 0 and "default device:" in r.stdout, r.stdout + r.stderr


def leaf_cards_before_a_wall():
    """A card of every leaf shape, side by side, a spray of five under each, and a wall behind
    them; and a grid of rays straight at them."""
    from forestcl import Mesh
    from forestcl.geometry.mesh import CARD_CORNERS, CARD_UVS, flat_normals
    from forestcl.params import LEAF_SHAPES, Material
    tris, materials = [], []
    for row, leaves in enumerate((1, 5)):
        for col, shape in enumerate(LEAF_SHAPES):
            centre = np.array([1.2 * col, -1.3 * row, 0.0])
            tris.append(centre + CARD_CORNERS[..., :1] * (0.4, 0, 0) + CARD_CORNERS[..., 1:] * (0, 0.5, 0))
            materials.append(Material(outline=shape, leaves_per_card=leaves))
    tris.append(np.float32([[[-9, -9, -1], [9, -9, -1], [9, 9, -1]], [[-9, -9, -1], [9, 9, -1], [-9, 9, -1]]]))
    tris = np.concatenate(tris).astype(np.float32)
    ids = np.repeat(np.arange(len(materials) + 1), 2).astype(np.int32)
    uvs = np.concatenate([np.tile(CARD_UVS, (len(materials), 1, 1)), np.zeros((2, 3, 2))])
    mesh = Mesh(tris, ids, np.zeros(len(tris), np.int32), np.float32([[3, -0.6, 0, 12]]),
                tuple(materials) + (Material(),), normals=flat_normals(tris), uvs=uvs.astype(np.float32))
    x, y = np.meshgrid(np.linspace(-0.5, 6.5, 280), np.linspace(-2.0, 0.6, 104))
    origins = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 4.0)]).astype(np.float32)
    return mesh, origins, np.tile(np.float32([0, 0, -1]), (len(origins), 1))


@other
def test_leaf_outlines_cut_the_same_rays_on_other_implementations(device):
    """The outlines are cut in integers, which every implementation rounds alike: the same
    hits, to the triangle, for every shape, on every accel, and for every work-group size."""
    if not usable(device):
        return
    mesh, o, d = leaf_cards_before_a_wall()
    for accel in ("bvh", "spheres"):
        reference = Renderer(accel=accel).prepare(mesh).intersect(o, d)[1]
        assert 0.2 < (reference < len(mesh.triangles) - 2).mean() < 0.8
        for size in (1, 64):
            prims = Renderer(device=device, accel=accel, work_group_size=size).prepare(mesh).intersect(o, d)[1]
            assert prims.tobytes() == reference.tobytes(), (accel, size)
        blocked = Renderer(device=device, accel=accel).prepare(mesh).occluded(o, d, 4.5)
        assert (blocked == (reference < len(mesh.triangles) - 2)).all()


OCLGRIND_SCRIPT = textwrap.dedent("""
    import numpy as np
    from forestcl import (Camera, Fog, Forest, Light, Renderer, Scene, SunLight, Terrain, Wind)
    from forestcl.trace.scene import AOVS
    hills = Terrain("hills", bounds=((-6, -6), (6, 6)), resolution=4, seed=1)
    forest = Forest.generate(2, terrain=hills, seed=3, iterations=25)
    inst = Forest.generate(3, terrain=hills, seed=3, iterations=25, prototypes=2,
                           preset={"northern": 1, "birch": 1})
    camera = Camera((0, 6, 14), (0, 2, 0))
    # A lone oak's bark from close by, where its pattern is drawn in full.
    lone = Forest.generate(1, bounds=((-0.01, -0.01), (0.01, 0.01)), seed=1, preset="oak",
                           iterations=60)
    x, _, z = lone.stands[0].bases[0]
    t, _ = Renderer().prepare(lone.to_mesh()).intersect(np.float32([[x, 1.0, z]]),
                                                         np.float32([[0, 0, 1]]))
    bark = Camera((x, 1.0, z + t[0] + 1.0), (x, 1.0, z + t[0]), fov_deg=20.0)
    sun = SunLight.from_angles(35, 200, angular_diameter=2.0, samples=2)
    from test_devices import leaf_cards_before_a_wall
    leaf_cards, card_o, card_d = leaf_cards_before_a_wall()
    card_o, card_d = card_o[::97], card_d[::97]
    looks = [dict(), dict(sky="daylight", lights=[sun, Light((3, 8, 3), 0.4)]),
             dict(fog=Fog(0.05, falloff=0.1), spp=2), dict(bounces=2, shading="flat")]
    meshes = (forest.to_mesh(), inst.to_mesh())   # one object each: a look refits nothing
    # Every look and option on the BVH; the shading is the same code whatever walk found the
    # hit, so the other accels trace what is their own: spheres.cl's walks (camera, shadow,
    # sky and query rays, a Mesh's objects and instances) and flat's one BLAS over a flattened
    # forest, whose objects the shading searches for. (Under Oclgrind the spheres'
    # brute-force walks at every look were most of the suite's time.)
    for accel in ("bvh", "flat", "spheres"):
        r = Renderer(device="oclgrind", accel=accel)
        if accel == "bvh":
            for mesh in meshes:
                for look in looks:     # the AOVs and the linear picture with the fog
                    r.render(Scene(mesh, camera=camera, width=6, height=4, **look),
                             **(dict(aovs=AOVS, linear=True) if "fog" in look else {}))
            r.render(Scene(lone, camera=bark, width=6, height=4))
            # Frames in the wind: the refit's kernels (flat's are the same), on a moved mesh
            # and on Posed frames, posed on the device (skin.cl).
            r.render(Scene(forest.to_mesh(wind=Wind(20.0), time=1.5), camera=camera, width=6, height=4))
            for swaying in (forest, inst):
                r.render(Scene(swaying.posed(Wind(20.0), 1.6), camera=camera, width=6, height=4))
        else:
            for mesh in (meshes[1:] if accel == "flat" else meshes):
                r.render(Scene(mesh, camera=camera, width=6, height=4, **looks[1]))
        if accel != "flat":     # flat's queries are the BVH's kernels on one BLAS
            prepared = r.prepare(inst.to_mesh())
            o = np.float32([[0, 9, 0], [1, 9, 1], [9, 1, 9]])
            d = np.float32([[0, -1, 0], [0.1, -1, 0], [-1, 0, -1]])
            prepared.intersect(o, d)
            prepared.occluded(o, d, 20.0)
            # Every leaf outline, one leaf and sprays, through the ray queries.
            cards = r.prepare(leaf_cards)
            cards.intersect(card_o, card_d)
            cards.occluded(card_o, card_d, 4.5)
    print("done")
""")


@oclgrind
def test_every_kernel_and_option_under_oclgrind_reports_nothing(tmp_path):
    # Memory checks are always on; the race plugin too. (The uninitialised-value plugin cannot
    # read what Oclgrind's own compiler emits, and its API checks flag pyopencl's queries for
    # newer device properties, not the kernels.)
    # The script takes its leaf cards from this file.
    path = os.pathsep.join(filter(None, [str(Path(__file__).parent), os.environ.get("PYTHONPATH")]))
    env = {**os.environ, "OCLGRIND_DATA_RACES": "1", "PYTHONPATH": path}
    r = subprocess.run([sys.executable, "-c", OCLGRIND_SCRIPT], capture_output=True, text=True,
                       env=env, timeout=1200, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.strip() == "done", r.stderr[-3000:]
    # Oclgrind writes every invalid access and race to stderr, with the kernel and work-item.
    reports = [line for line in r.stderr.splitlines()
               if any(word in line for word in ("Invalid", "race", "Kernel:", "FATAL"))]
    assert not reports, "\n".join(reports[:40])


@oclgrind
def test_oclgrind_passes_the_selftest():
    # Its own compiler and interpreter: the same hits and pixels as PoCL and a float64 reference.
    r = selftest("--device", "oclgrind")
    assert r.returncode == 0, r.stdout + r.stderr
    assert "this device can be trusted" in r.stdout and "default device:" in r.stdout


@other
def test_the_device_builder_gives_the_same_tree_on_other_implementations(device):
    if not usable(device):
        return
    # Integer sorting and clustering, float maths without contraction: no room for rounding
    # to differ, so another implementation must build PoCL's tree to the byte.
    forest = Forest.generate(5, bounds=((-12, -12), (12, 12)), seed=4, iterations=100)
    mesh = forest.to_mesh()
    ranges = mesh.object_ranges()
    pocl, other_device = (Renderer(device=d).builder.triangles(mesh.triangles, ranges)
                          for d in (None, device))
    assert pocl.nodes().tobytes() == other_device.nodes().tobytes()
    assert pocl.blocks.packed.tobytes() == other_device.blocks.packed.tobytes()


def test_importing_forestcl_changes_no_environment_variable():
    """OCL_ICD_FILENAMES is set at the first device query (register_pip_drivers), not on import."""
    code = ("import os; before = dict(os.environ); import forestcl, forestcl.trace.render; "
            "print(sorted(k for k in {**before, **os.environ} if before.get(k) != os.environ.get(k)))")
    env = {k: v for k, v in os.environ.items() if k != "OCL_ICD_FILENAMES"}
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert r.returncode == 0 and r.stdout.strip() == "[]", r.stderr
