"""Recipes: one validated set of settings for every front end, from flags, a dict or a file."""

import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from forestcl import Renderer
from forestcl.app.recipe import Recipe, SettingError

SMALL = {"trees": 3, "iterations": 40, "bounds": [-10, -10, 10, 10], "width": 64, "height": 40,
         "preset": "oak:1,birch:1", "light": ["10,40,10:0.7"], "sky": "daylight",
         "sun_elevation": 30}


def test_a_dict_in_plain_values_or_text_is_the_same_recipe():
    text = {"trees": "3", "iterations": "40", "bounds": "-10,-10,10,10", "width": "64",
            "height": "40", "preset": "oak:1,birch:1", "light": ["10,40,10:0.7"],
            "sky": "daylight", "sun-elevation": "30"}
    assert Recipe.from_dict(SMALL) == Recipe.from_dict(text)
    recipe = Recipe.from_dict(SMALL)
    assert recipe.trees == 3 and recipe.bounds == ((-10.0, -10.0), (10.0, 10.0))
    assert recipe.seed == 0 and recipe.prototypes == "auto"          # defaults filled in
    assert Recipe.from_dict(recipe.to_dict()) == recipe


def test_a_recipe_file_round_trip(tmp_path):
    from forestcl.app import config
    path = tmp_path / "scene.toml"
    recipe = Recipe.from_dict(SMALL)
    path.write_text(config.dumps(recipe.to_dict(), ".toml"))
    assert Recipe.from_file(path) == recipe


def test_a_recipe_renders_what_the_command_line_does(tmp_path):
    recipe = Recipe.from_dict(SMALL)
    image = Renderer().render(recipe.make_scene(recipe.make_forest()))
    out = tmp_path / "cli.png"
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in recipe.to_dict().items() if k != "light"]
    flags += [f"--light={v}" for v in recipe.to_dict()["light"]]
    r = subprocess.run([sys.executable, "-m", "forestcl", "render", "-o", str(out), *flags],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    np.testing.assert_array_equal(image, np.asarray(Image.open(out).convert("RGB")))


@pytest.mark.parametrize("settings, names", [
    ({"colour": "red"}, "unknown setting 'colour'; allowed: trees"),
    ({"ratio": 1.5}, "--ratio"), ({"trees": 0}, "-n/--trees"), ({"bounds": [1, 2, 3]}, "--bounds"),
    ({"preset": "palm"}, "--preset"), ({"light": ["1,2"]}, "--light"),
    ({"sun": "0,-1,0", "sun_elevation": 30}, "both place the sun"),
    ({"terrain_height": 5}, "shape a terrain"),
])
def test_bad_settings_name_the_setting(settings, names):
    with pytest.raises(SettingError, match=names):
        Recipe.from_dict(settings)
