"""The forestcl command through a subprocess, as a user runs it."""

import os
from pathlib import Path

import numpy as np
import pytest
import trimesh

from conftest import forestcl


def no_drivers(tmp_path) -> dict:
    """Settings under which the OpenCL loader finds no driver at all: no vendor folder, and
    only a driver file that does not exist."""
    return {"OCL_ICD_VENDORS": str(tmp_path / "no-vendors"),
            "OCL_ICD_FILENAMES": str(tmp_path / "no-driver.so")}


def test_presets_lists_every_preset():
    from forestcl import PRESETS
    r = forestcl("presets")
    assert r.returncode == 0
    lines = r.stdout.strip().splitlines()
    assert [line.split()[0] for line in lines] == list(PRESETS)


def test_presets_need_no_opencl_platform(tmp_path):
    from forestcl import PRESETS
    r = forestcl("presets", env=no_drivers(tmp_path))
    assert r.returncode == 0 and r.stderr == "", r.stderr
    assert [line.split()[0] for line in r.stdout.strip().splitlines()] == list(PRESETS)
    assert forestcl("devices", env=no_drivers(tmp_path)).returncode == 2     # no driver indeed


def test_export_round_trip(tmp_path):
    out = tmp_path / "small.glb"
    r = forestcl("export", "-o", str(out), "-n", "3", "-i", "60", "--bounds=-10,-10,10,10")
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == str(out)
    from forestcl import Forest
    expected = Forest.generate(3, bounds=((-10, -10), (10, 10)), iterations=60).to_mesh()
    scene = trimesh.load(out)
    assert sum(len(g.faces) for g in scene.geometry.values()) == len(expected.triangles)


@pytest.mark.parametrize("fmt", ["toml", "json"])
def test_config_round_trip(tmp_path, fmt):
    cfg = tmp_path / f"scene.{fmt}"
    a, b = tmp_path / "a.ply", tmp_path / "b.ply"
    r = forestcl("export", "-o", str(a), "-n", "4", "-i", "50", "--seed", "9", "--ratio", "0.7",
                 "--leaf-color", "#ff8800", "--bounds=-12,-8,12,8", "--dump-config", str(cfg))
    assert r.returncode == 0, r.stderr
    assert str(cfg) in r.stdout
    r = forestcl("export", "--config", str(cfg), "-o", str(b))
    assert r.returncode == 0, r.stderr
    assert a.read_bytes() == b.read_bytes()
    # A flag on the command line wins over the file.
    r = forestcl("export", "--config", str(cfg), "--seed", "10", "-o", str(b))
    assert r.returncode == 0 and a.read_bytes() != b.read_bytes()


BAD = [
    (["-n", "0"], "-n/--trees"), (["-n", "-5"], "-n/--trees"), (["--ratio", "1.5"], "--ratio"),
    (["--preset", "palm"], "--preset"), (["--leaf-color", "blurple"], "--leaf-color"),
    (["--bounds", "1,2,3"], "--bounds"), (["--bounds=5,0,5,10"], "x_min < x_max"),
    (["--iterations", "-1"], "-i/--iterations"), (["--feed", "0"], "--feed"),
    (["--unknown-flag"], "unrecognized"),
]


@pytest.mark.parametrize("args, names", BAD)
def test_bad_export_values_exit_2_with_one_line(tmp_path, args, names):
    r = forestcl("export", "-o", str(tmp_path / "f.glb"), *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("forestcl: error: ") and names in lines[0]
    assert "Traceback" not in r.stderr
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("out, names", [("nope/f.glb", "does not exist"), ("f.stl", "must end in one of")])
def test_bad_output_paths(tmp_path, out, names):
    r = forestcl("export", "-o", str(tmp_path / out), "-n", "2")
    assert r.returncode == 2 and names in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "f.stl").exists()


def test_bad_config_file(tmp_path):
    cfg = tmp_path / "s.toml"
    cfg.write_text("trees = 3\ncolour = 'red'\n")
    r = forestcl("export", "--config", str(cfg), "-o", str(tmp_path / "f.glb"))
    assert r.returncode == 2 and "unknown setting 'colour'" in r.stderr
    cfg.write_text("trees = [\n")
    r = forestcl("export", "--config", str(cfg), "-o", str(tmp_path / "f.glb"))
    assert r.returncode == 2 and "not valid TOML" in r.stderr
    assert sorted(os.listdir(tmp_path)) == ["s.toml"]


def _png(path):
    from PIL import Image
    with Image.open(path) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB"))


def test_default_render_is_a_real_picture(tmp_path):
    r = forestcl("render", "-o", "forest.png", cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == "forest.png"
    image = _png(tmp_path / "forest.png")
    assert image.shape == (720, 1280, 3)
    colors = np.unique(image.reshape(-1, 3), axis=0)
    assert len(colors) > 1000           # trees, leaves, ground and shadows, not one colour
    assert os.listdir(tmp_path) == ["forest.png"]


def test_the_command_line_starts_without_the_exporters_libraries(tmp_path):
    """trimesh, and scipy under it, are most of a second of every command's start, and Pillow
    a little more: the command line leaves them to the exports (and Pillow to the few flags and
    files that need it), which import them when they write, and still write."""
    import subprocess
    import sys
    code = ("import sys, forestcl.app.cli\n"
            "print(sorted(m for m in ('trimesh', 'scipy', 'PIL') if m in sys.modules))\n"
            "from forestcl import Forest\n"
            f"print(Forest.generate(2, iterations=10, seed=3).export({str(tmp_path / 'f.glb')!r}))\n"
            "print('trimesh' in sys.modules)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split("\n")[:3] == ["[]", str(tmp_path / "f.glb"), "True"]
    scene = trimesh.load(tmp_path / "f.glb")
    assert len(scene.geometry) >= 3       # the trees' bark and leaves, and the ground


def test_stages_write_every_stage_and_an_animation(tmp_path):
    out = tmp_path / "grow.png"
    r = forestcl("render", "-o", str(out), "-n", "3", "-i", "60", "--stages", "3",
                 "--width", "96", "--height", "64")
    assert r.returncode == 0, r.stderr
    written = r.stdout.split()
    names = [f"grow_{k:03d}.png" for k in (1, 2, 3)] + ["grow.gif"]
    assert written == [str(tmp_path / n) for n in names]
    frames = [_png(tmp_path / n) for n in names[:3]]
    assert all(f.shape == (64, 96, 3) for f in frames)
    assert not np.array_equal(frames[0], frames[2])    # the forest grew between stages
    from PIL import Image
    with Image.open(tmp_path / "grow.gif") as gif:
        assert gif.n_frames == 3


def test_render_config_round_trip(tmp_path):
    cfg = tmp_path / "scene.toml"
    args = ["-n", "2", "-i", "40", "--width", "80", "--height", "60", "--light", "10,40,10:0.7",
            "--background", "navy", "--fov", "50"]
    r = forestcl("render", "-o", str(tmp_path / "a.png"), *args, "--dump-config", str(cfg))
    assert r.returncode == 0, r.stderr
    r = forestcl("render", "-o", str(tmp_path / "b.png"), "--config", str(cfg))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(_png(tmp_path / "a.png"), _png(tmp_path / "b.png"))


RENDER_BAD = [
    (["--width", "0"], "--width"), (["--height", "-2"], "--height"),
    (["--background", "nocolour"], "--background"), (["--light", "1,2"], "--light"),
    (["--accel", "octree"], "--accel"), (["--device", "7:0"], "device"),
    (["-t", "0"], "-t/--work-group-size"), (["--compute-units", "0"], "--compute-units"),
]


@pytest.mark.parametrize("args, names", RENDER_BAD)
def test_bad_render_values_exit_2_with_one_line(tmp_path, args, names):
    r = forestcl("render", "-o", str(tmp_path / "f.png"), "-n", "2", "-i", "10", *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("forestcl: error: ") and names in lines[-1]
    assert "Traceback" not in r.stderr
    assert os.listdir(tmp_path) == []


def test_no_opencl_platform_is_a_clear_error(tmp_path):
    r = forestcl("render", "-o", str(tmp_path / "f.png"), "-n", "2", "-i", "10", env=no_drivers(tmp_path))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith("forestcl: error: ")
    assert "OpenCL" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "f.png").exists()


def test_unwritable_output_folder(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    if os.access(locked, os.W_OK):
        # Root writes through permissions; no one, root included, creates files in procfs.
        if not Path("/proc/self").is_dir():
            pytest.skip("running as a user who can write anywhere, and no /proc to try")
        locked = Path("/proc")
    r = forestcl("render", "-o", str(locked / "f.png"), "-n", "2")
    assert r.returncode == 2 and "not writable" in r.stderr


def test_render_on_terrain(tmp_path):
    out = tmp_path / "hills.png"
    r = forestcl("render", "-o", str(out), "-n", "4", "-i", "60", "--terrain", "hills",
                 "--terrain-resolution", "32", "--max-slope", "25", "--width", "96", "--height", "64")
    assert r.returncode == 0, r.stderr
    flat = tmp_path / "flat.png"
    r = forestcl("render", "-o", str(flat), "-n", "4", "-i", "60", "--width", "96", "--height", "64")
    assert r.returncode == 0, r.stderr
    assert _png(out).shape == (64, 96, 3) and not np.array_equal(_png(out), _png(flat))


def test_first_run_says_it_compiles_kernels(tmp_path):
    env = {"XDG_CACHE_HOME": str(tmp_path / "cache")}
    cmd = ["render", "-o", str(tmp_path / "f.png"), "-n", "2", "-i", "20", "--width", "32",
           "--height", "24"]
    first = forestcl(*cmd, env=env)
    again = forestcl(*cmd, env=env)
    assert first.returncode == 0 and again.returncode == 0, first.stderr + again.stderr
    assert "compiling OpenCL kernels" in first.stderr
    assert "compiling" not in again.stderr


def test_devices_lists_the_cpu_device(tmp_path):
    r = forestcl("devices")
    assert r.returncode == 0 and r.stdout.startswith("0:0 ") and "compute units" in r.stdout
    r = forestcl("devices", env=no_drivers(tmp_path), timeout=120)
    assert r.returncode == 2 and r.stderr.startswith("forestcl: error: no OpenCL platform")


SKY_FLAGS = ["--sky", "daylight", "--sun-elevation", "25", "--sun-azimuth", "135", "--fog", "0.02",
             "--fog-falloff", "0.1", "--spp", "2", "--sun-size", "2", "--sun-samples", "4"]
SMALL = ["-n", "2", "-i", "40", "--width", "64", "--height", "40"]


def test_sky_fog_and_samples_from_flags_and_config(tmp_path):
    cfg = tmp_path / "sky.toml"
    r = forestcl("render", "-o", str(tmp_path / "a.png"), *SMALL, *SKY_FLAGS, "--dump-config", str(cfg))
    assert r.returncode == 0, r.stderr
    text = cfg.read_text()
    assert "sky = \"daylight\"" in text and "spp = 2" in text and "sun-elevation = 25.0" in text
    r = forestcl("render", "-o", str(tmp_path / "b.png"), "--config", str(cfg))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(_png(tmp_path / "a.png"), _png(tmp_path / "b.png"))
    r = forestcl("render", "-o", str(tmp_path / "plain.png"), *SMALL)
    assert r.returncode == 0, r.stderr
    assert not np.array_equal(_png(tmp_path / "a.png"), _png(tmp_path / "plain.png"))


SKY_BAD = [
    (["--sky", "night"], "--sky"), (["--spp", "0"], "--spp"), (["--spp", "4097"], "--spp"),
    (["--sun-elevation", "91"], "--sun-elevation"), (["--sun-elevation", "-5"], "--sun-elevation"),
    (["--sun-azimuth", "361"], "--sun-azimuth"), (["--fog", "-0.1"], "--fog"),
    (["--fog", "thick"], "--fog"), (["--fog-falloff", "11"], "--fog-falloff"),
    (["--sun-size", "31"], "--sun-size"), (["--sun-samples", "0"], "--sun-samples"),
    (["--sun", "1,-1,0", "--sun-elevation", "30"], "--sun and --sun-elevation"),
    (["--light", "0,30,0", "--sky", "daylight"], "daylight sky needs a SunLight"),
    (["--background", "navy", "--sky", "daylight"], "not both"),
    (["--visibility", "0.1"], "--visibility"), (["--visibility", "clear"], "--visibility"),
    (["--fog", "0.01", "--visibility", "300"], "--fog and --visibility"),
    (["--sky-samples", "-1"], "--sky-samples"), (["--sky-samples", "257"], "--sky-samples"),
    (["--view", "top"], "--view"),
]


@pytest.mark.parametrize("args, names", SKY_BAD)
def test_bad_sky_values_exit_2_with_one_line(tmp_path, args, names):
    r = forestcl("render", "-o", str(tmp_path / "f.png"), *SMALL, *args)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("forestcl: error: ") and names in lines[-1], lines[-1]
    assert "Traceback" not in r.stderr
    assert os.listdir(tmp_path) == []


def _fails_cleanly(r, names):
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("forestcl: error: ") and names in lines[-1], r.stderr
    assert "Traceback" not in r.stderr


SMALL = ["-n", "1", "-i", "5", "--width", "8", "--height", "8"]


def test_an_obj_whose_mtl_cannot_be_written_leaves_nothing(tmp_path):
    (tmp_path / "x.mtl").mkdir()
    r = forestcl("export", "-n", "1", "-i", "5", "-o", str(tmp_path / "x.obj"))
    _fails_cleanly(r, ".mtl")
    assert sorted(os.listdir(tmp_path)) == ["x.mtl"]


def test_stages_check_every_output_first(tmp_path):
    (tmp_path / "st_002.png").mkdir()
    r = forestcl("render", *SMALL, "--stages", "3", "-o", str(tmp_path / "st.png"))
    _fails_cleanly(r, "-o/--output")
    assert sorted(os.listdir(tmp_path)) == ["st_002.png"]
    r = forestcl("render", *SMALL, "--stages", "999", "--width", "16384", "--height", "16384",
                 "-o", str(tmp_path / "big.png"))
    _fails_cleanly(r, "--stages")


def test_dump_config_only_after_success(tmp_path):
    r = forestcl("render", *SMALL, "--sun", "0,-1,0", "--sun-elevation", "10",
                 "-o", str(tmp_path / "a.png"), "--dump-config", str(tmp_path / "a.toml"))
    _fails_cleanly(r, "--sun")
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("args, names", [
    (["--compute-units", "64"], "compute_units"), (["--tree-color", "rgb(300,0,0)"], "--tree-color"),
    (["--sun", "0,0,0"], "--sun"), (["--sun", "1e-300,-1e-300,0"], "--sun"),
    (["--light", "1e39,1,1"], "--light"), (["--camera", "1e39,1,1"], "--camera"),
    (["--light", "1,2,3:2e6"], "--light"), (["--bounds=0,0,0,0"], "--bounds"),
    (["--terrain-height", "5"], "--terrain-height"), (["--y", "1e7"], "--y"),
    (["--terrain", "hills", "--terrain-resolution", "4097"],
     "--terrain-resolution: must be an integer in [1, 4096]"),
])
def test_more_bad_render_values(tmp_path, args, names):
    r = forestcl("render", *SMALL, *args, "-o", str(tmp_path / "f.png"))
    _fails_cleanly(r, names)
    assert os.listdir(tmp_path) == []


def test_command_line_lists_replace_the_files_and_scene_files_serve_export(tmp_path):
    cfg = tmp_path / "s.toml"
    r = forestcl("render", *SMALL, "--light", "1,50,1:0.8", "--dump-config", str(cfg),
                 "-o", str(tmp_path / "a.png"))
    assert r.returncode == 0, r.stderr
    again = tmp_path / "again.toml"
    r = forestcl("render", "--config", str(cfg), "--light", "10,30,0:0.9",
                 "-o", str(tmp_path / "b.png"), "--dump-config", str(again))
    assert r.returncode == 0, r.stderr
    assert 'light = ["10.0,30.0,0.0:0.9"]' in again.read_text()
    r = forestcl("export", "--config", str(cfg), "-o", str(tmp_path / "c.glb"))
    assert r.returncode == 0, r.stderr


def test_a_species_mix_instanced_by_default_above_a_hundred_trees(tmp_path):
    out = tmp_path / "mix.glb"
    args = ["-n", "150", "--preset", "northern:0.6,birch:0.4", "-i", "40", "--bounds=-40,-40,40,40"]
    r = forestcl("export", "-o", str(out), *args)
    assert r.returncode == 0, r.stderr
    assert "150 trees as instances of 64 prototypes" in r.stderr
    from forestcl import Forest
    expected = Forest.generate(150, bounds=((-40, -40), (40, 40)), iterations=40, prototypes=64,
                               preset={"northern": 0.6, "birch": 0.4}).to_mesh()
    scene = trimesh.load(out)
    faces = sum(len(scene.geometry[scene.graph[node][1]].faces) for node in scene.graph.nodes_geometry)
    assert faces == expected.n_triangles
    r = forestcl("export", "-o", str(tmp_path / "unique.glb"), *args, "--prototypes", "unique")
    assert r.returncode == 0 and "instances" not in r.stderr


def test_render_a_large_instanced_forest(tmp_path):
    out = tmp_path / "many.png"
    r = forestcl("render", "-o", str(out), "-n", "3000", "--prototypes", "3", "-i", "50",
                 "--bounds=-200,-200,200,200", "--terrain", "hills", "--width", "96", "--height", "54",
                 "-b")
    assert r.returncode == 0, r.stderr
    assert "3000 trees as instances of 3 prototypes" in r.stderr and "blas build" in r.stderr
    assert len(np.unique(_png(out).reshape(-1, 3), axis=0)) > 100


def test_flattening_export_too_large_suggests_glb(tmp_path):
    r = forestcl("export", "-o", str(tmp_path / "big.obj"), "-n", "2500", "--prototypes", "2",
                 "--bounds=-300,-300,300,300")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("forestcl: error: .obj has no instancing") and ".glb" in lines[-1]
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("args, names", [
    (["--preset", "northern:abc"], "--preset"), (["--preset", "oak:0,birch:0"], "--preset"),
    (["--preset", "oak:1,palm:1"], "--preset"), (["--prototypes", "0"], "--prototypes"),
    (["--prototypes", "some"], "--prototypes"),
])
def test_bad_mix_and_prototype_flags(tmp_path, args, names):
    r = forestcl("export", "-o", str(tmp_path / "f.glb"), *args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("forestcl: error: ") and names in lines[0]
    assert os.listdir(tmp_path) == []


def test_visibility_sky_samples_and_view(tmp_path):
    # The haze by distance is the same haze as by its density; without sky light the picture
    # changes; the ground view is another picture.
    out = {name: tmp_path / f"{name}.png" for name in ("vis", "fog", "nosky", "ground")}
    density = -np.log(0.02) / 300.0
    for name, extra in (("vis", ["--visibility", "300"]), ("fog", ["--fog", repr(float(density))]),
                        ("nosky", ["--visibility", "300", "--sky-samples", "0"]),
                        ("ground", ["--visibility", "300", "--view", "ground"])):
        r = forestcl("render", "-o", str(out[name]), *SMALL, *extra)
        assert r.returncode == 0, r.stderr
    images = {name: _png(path).astype(int) for name, path in out.items()}
    assert np.abs(images["vis"] - images["fog"]).max() <= 1
    assert not np.array_equal(images["vis"], images["nosky"])
    assert not np.array_equal(images["vis"], images["ground"])


def test_a_fog_that_hides_the_forest_is_warned_of(tmp_path):
    # A landscape seen from afar through a density that leaves it a grey veil.
    far = ["--bounds=-300,-300,300,300", "--camera", "0,300,700", "--look-at", "0,0,0"]
    r = forestcl("render", "-o", str(tmp_path / "grey.png"), *SMALL, *far, "--fog", "0.004")
    assert r.returncode == 0 and "warning: the haze" in r.stderr and "--visibility auto" in r.stderr
    r = forestcl("render", "-o", str(tmp_path / "clear.png"), *SMALL, *far)
    assert r.returncode == 0 and "haze" not in r.stderr


def test_the_haze_on_the_command_line_replaces_the_files(tmp_path):
    cfg = tmp_path / "scene.toml"
    cfg.write_text('trees = 2\niterations = 30\nwidth = 32\nheight = 20\nvisibility = 300.0\n')
    r = forestcl("render", "-o", str(tmp_path / "a.png"), "--config", str(cfg), "--fog", "0.01",
                 "--dump-config", str(tmp_path / "out.toml"))
    assert r.returncode == 0, r.stderr
    text = (tmp_path / "out.toml").read_text()
    assert "fog = 0.01" in text and "visibility = \"auto\"" in text


def test_tiles_on_the_command_line_give_the_same_file(tmp_path):
    args = ["-n", "3", "-i", "50", "--width", "97", "--height", "61", "--spp", "2"]
    whole, tiled = tmp_path / "whole.png", tmp_path / "tiled.png"
    for out, extra in ((whole, []), (tiled, ["--tiles", "3x2"])):
        r = forestcl("render", "-o", str(out), *args, *extra)
        assert r.returncode == 0, r.stderr
    assert whole.read_bytes() == tiled.read_bytes()
    for bad, names in ((["--tiles", "98x1"], "under a pixel"), (["--tiles", "3"], "--tiles"),
                       (["--tiles", "0x2"], "--tiles")):
        r = forestcl("render", "-o", str(tmp_path / "x.png"), *args, *bad)
        assert r.returncode == 2 and names in r.stderr.strip().splitlines()[-1]
        assert not (tmp_path / "x.png").exists()
