"""The wind on the command line and in recipes: `render --wind --time` (one moment),
`animate --wind --frames` (a frame 1/--fps s after another, each the render of its moment),
`export --wind`, config files and bad values. (The model is tests/test_wind.py; the cluster's
wind frames, tests/test_cluster.py.)"""

import numpy as np
import pytest
import trimesh
from PIL import Image

from conftest import forestcl
from forestcl.app import animate
from forestcl.app.recipe import Recipe

SMALL = ["-n", "3", "-i", "40", "--bounds=-10,-10,10,10", "--width", "96", "--height", "54"]


def pixels(path):
    return np.asarray(Image.open(path).convert("RGB"))


def test_a_frame_of_the_wind_is_the_render_of_its_moment(tmp_path):
    out = tmp_path / "frames"
    r = forestcl("animate", "--wind", "16,90", "--frames", "3", "--fps", "12", "--time", "1",
                 *SMALL, "-o", str(out))
    assert r.returncode == 0, r.stderr
    frames = [pixels(out / f"frame_{k:04d}.png") for k in range(3)]
    assert all(not np.array_equal(a, b) for a, b in zip(frames, frames[1:]))
    r = forestcl("render", "--wind", "16,90", "--time", repr(1 + 2 / 12), *SMALL,
                 "-o", str(tmp_path / "moment.png"))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(pixels(tmp_path / "moment.png"), frames[2])
    # Resumed, the frames are kept; another moment is another picture, rendered again.
    r = forestcl("animate", "--wind", "16,90", "--frames", "3", "--fps", "12", "--time", "1",
                 *SMALL, "-o", str(out), "--resume")
    assert r.returncode == 0 and r.stdout == "", r.stderr
    r = forestcl("animate", "--wind", "16,90", "--frames", "3", "--fps", "12", "--time", "2",
                 *SMALL, "-o", str(out), "--resume")
    assert r.returncode == 0 and len(r.stdout.split()) == 3, r.stderr


def test_no_wind_is_the_still_picture_and_a_gale_is_not(tmp_path):
    r = forestcl("render", *SMALL, "-o", str(tmp_path / "still.png"))
    assert r.returncode == 0, r.stderr
    r = forestcl("render", *SMALL, "--wind", "0", "--time", "3", "-o", str(tmp_path / "calm.png"))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(pixels(tmp_path / "calm.png"), pixels(tmp_path / "still.png"))
    r = forestcl("render", *SMALL, "--wind", "30", "--time", "3", "-b", "-o", str(tmp_path / "gale.png"))
    assert r.returncode == 0, r.stderr
    assert "pose:" in r.stderr
    assert not np.array_equal(pixels(tmp_path / "gale.png"), pixels(tmp_path / "still.png"))


def test_a_moment_is_the_same_bytes_in_tiles_and_on_any_work_group_size(tmp_path):
    windy = [*SMALL, "--wind", "18,120", "--gusts", "1", "--turbulence", "1", "--time", "7.25"]
    pictures = []
    for k, how in enumerate((["-t", "64"], ["-t", "16", "--compute-units", "1"], ["--tiles", "3x2"])):
        r = forestcl("render", *windy, *how, "-o", str(tmp_path / f"{k}.png"))
        assert r.returncode == 0, r.stderr
        pictures.append((tmp_path / f"{k}.png").read_bytes())
    assert pictures[0] == pictures[1] == pictures[2]


def test_the_camera_stays_put_while_the_trees_sway():
    recipe = Recipe.from_dict({"trees": 3, "iterations": 40, "bounds": "-10,-10,10,10",
                               "wind": "25", "time": 2.5})
    forest = recipe.make_forest()
    swaying, still = recipe.make_scene(forest), recipe.replace(wind=None, time=None).make_scene(forest)
    assert swaying.camera.position == still.camera.position
    assert swaying.camera.look_at == still.camera.look_at
    posed = swaying.mesh.mesh()     # a Posed frame: its triangles as the host poses them
    moved = np.abs(posed.triangles - still.mesh.triangles).max()
    assert posed.triangles.shape == still.mesh.triangles.shape and moved > 0.05


def test_every_shot_of_a_windy_animation_has_its_moment():
    args = animate.shots_from_args
    parsed = type("Args", (), dict(growth=None, turntable=4, sun_path=None, path=None, frames=None, fps=8))
    shots = args(parsed, Recipe.from_dict({"wind": "10", "time": 0.5}))
    assert [s["time"] for s in shots] == [0.5, 0.625, 0.75, 0.875]
    assert [s["turn"] for s in shots] == [0.0, 90.0, 180.0, 270.0]
    assert all("time" not in s for s in args(parsed, Recipe.from_dict({})))


def test_export_writes_the_forest_at_its_moment(tmp_path):
    paths = {}
    for name, wind in (("still", []), ("windy", ["--wind", "25", "--time", "2"])):
        paths[name] = tmp_path / f"{name}.glb"
        r = forestcl("export", *SMALL[:5], *wind, "-o", str(paths[name]))
        assert r.returncode == 0, r.stderr
    still, windy = (trimesh.load(paths[n], force="mesh") for n in ("still", "windy"))
    assert still.vertices.shape == windy.vertices.shape
    assert np.abs(still.vertices - windy.vertices).max() > 0.05


def test_a_recipe_carries_its_wind(tmp_path):
    recipe = Recipe.from_dict({"wind": "12,90", "gusts": 0.5, "turbulence": 0.1, "time": 4})
    wind = recipe.wind_model()
    assert (wind.speed, wind.direction, wind.gusts, wind.turbulence) == (12.0, 90.0, 0.5, 0.1)
    assert recipe.moment() == 4.0
    assert Recipe.from_dict(recipe.to_dict()) == recipe
    assert Recipe.from_dict({"wind": 3}).wind_model().direction == 270.0
    assert Recipe.from_dict({}).wind_model() is None
    config = tmp_path / "scene.toml"
    r = forestcl("render", *SMALL, "--wind", "12,90", "--gusts", "0.5", "-o", str(tmp_path / "a.png"),
                 "--dump-config", str(config))
    assert r.returncode == 0, r.stderr
    assert 'wind = "12.0,90.0"' in config.read_text()
    r = forestcl("render", "--config", str(config), "-o", str(tmp_path / "b.png"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "a.png").read_bytes() == (tmp_path / "b.png").read_bytes()


@pytest.mark.parametrize("args, names", [
    (["--gusts", "0.5"], "--gusts, --turbulence and --time shape a wind: give --wind"),
    (["--time", "2"], "give --wind SPEED[,DIRECTION] too"),
    (["--wind", "10,400"], "--wind: must be SPEED[,DIRECTION]: m/s in [0, 60] and the compass "
                           "degrees it blows from in [0, 360]"),
    (["--wind", "fast"], "--wind: must be SPEED[,DIRECTION]"),
    (["--wind", "10", "--turbulence", "2"], "--turbulence: must be a number in [0, 1]"),
    (["--wind", "10", "--time", "-1"], "--time: must be a number in [0, 1e+06]"),
])
def test_bad_winds_are_one_line_naming_the_flag(tmp_path, args, names):
    r = forestcl("render", *SMALL, *args, "-o", str(tmp_path / "x.png"), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("forestcl: error: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert names in r.stderr
    assert list(tmp_path.iterdir()) == []
