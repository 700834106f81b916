"""Recipes: one validated set of settings for every front end, from flags, a dict or a file."""

import numpy as np
import pytest
from PIL import Image

from conftest import forestcl
from forestcl import Fog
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


def test_a_recipe_renders_what_the_command_line_does(tmp_path, renderer):
    recipe = Recipe.from_dict(SMALL)
    image = renderer.render(recipe.make_scene(recipe.make_forest()))
    out = tmp_path / "cli.png"
    flags = [f"--{k.replace('_', '-')}={v}" for k, v in recipe.to_dict().items() if k != "light"]
    flags += [f"--light={v}" for v in recipe.to_dict()["light"]]
    r = forestcl("render", "-o", str(out), *flags)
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


def test_every_tree_parameter_is_a_setting_that_reaches_every_species():
    from forestcl.params import TreeParams
    from forestcl.app.flags import MORE_TREE_PARAMS
    recipe = Recipe.from_dict({"preset": "oak:1,birch:1", "taper": 0.4, "ring_segments": 5})
    for species in recipe.species().species:
        assert species.params.taper == 0.4 and species.params.ring_segments == 5
    settings = set(Recipe.from_dict({}).values)
    assert set(MORE_TREE_PARAMS) <= settings
    assert set(TreeParams.__dataclass_fields__) - settings == {"bark_color"}   # --tree-color
    with pytest.raises(SettingError, match=r"--ring-segments: must be an integer in \[3, 256\]"):
        Recipe.from_dict({"ring_segments": 2})


def test_describe_gives_each_setting_its_kind_range_and_default():
    from forestcl.app.flags import describe
    from forestcl.app.recipe import recipe_parser
    rows = {row["name"]: row for row in describe(recipe_parser())}
    assert set(rows) == set(Recipe.from_dict({}).values)
    assert rows["ratio"]["kind"] == "real" and rows["ratio"]["range"] == (0.0, 1.0, True, True)
    assert rows["trees"]["kind"] == "int" and rows["trees"]["default"] == 20
    assert rows["trees"]["flag"] == "--trees" and rows["trees"]["group"] == "forest"
    assert rows["leaf_color"]["kind"] == "colour" and rows["sky"]["kind"] == "choice"
    assert rows["light"]["repeats"] and rows["sky"]["choices"] == ["gradient", "daylight"]


def test_to_argv_and_replace():
    recipe = Recipe.from_dict(SMALL)
    from forestcl.app.recipe import recipe_parser
    assert Recipe.from_args(recipe_parser().parse_args(recipe.to_argv())) == recipe
    assert "--light=10.0,40.0,10.0:0.7" in recipe.to_argv()
    smaller = recipe.replace(width=32, sky=None)
    assert smaller.width == 32 and smaller.sky is None and smaller.trees == 3
    with pytest.raises(SettingError, match="--width"):
        recipe.replace(width=0)


def test_a_scene_from_the_forest_or_its_mesh_is_the_same():
    recipe = Recipe.from_dict(SMALL)
    forest = recipe.make_forest()
    mesh = forest.to_mesh()
    scene = recipe.make_scene(mesh)
    assert scene.mesh is mesh and scene.camera == recipe.make_scene(forest).camera


def test_the_default_haze_grows_with_the_ground():
    # --visibility auto: a fixed number of the ground's sides, so no forest is washed out.
    small = Recipe.from_dict({"trees": 3}).fog_in_effect()
    large = Recipe.from_dict({"trees": 3, "bounds": "-300,-300,300,300"}).fog_in_effect()
    assert large.visibility == pytest.approx(600 / 80 * small.visibility)
    assert Recipe.from_dict({"trees": 3, "visibility": "none"}).fog_in_effect() is None
    assert Recipe.from_dict({"trees": 3, "fog": 0}).fog_in_effect() is None
    assert Recipe.from_dict({"visibility": 250, "fog_falloff": 0.1}).fog_in_effect() == \
        Fog.from_visibility(250.0, falloff=0.1)


def test_default_ground_grows_with_the_trees():
    from forestcl.app.recipe import default_bounds
    from forestcl.model.forest import DEFAULT_BOUNDS
    assert default_bounds(1) == default_bounds(20) == DEFAULT_BOUNDS
    (x0, z0), (x1, z1) = default_bounds(80)          # four times the trees, four times the area
    assert (x0, z0, x1, z1) == (-80.0, -80.0, 80.0, 80.0)
