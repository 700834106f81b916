"""The ground view (Camera.framing(..., view="ground")) as the traced picture shows it: clear in
front of the eye, seeing across the land and past the trees, not into the sun, the same every
time."""

import math

import numpy as np
import pytest

from forestcl import Camera, Forest, Scene, Terrain
from forestcl.app.recipe import Recipe
from forestcl.trace.scene import DEFAULT_SUN, GROUND_EYE_HEIGHT

from conftest import script

NEAR, FAR = 3.0, 40.0


def hills_wood():
    """80 trees on hills 160 across, seed 3: an open wood whose crowns fill a careless view."""
    return Forest.generate(80, terrain=Terrain("hills", bounds=((-80, -80), (80, 80)), seed=3), seed=3)


def mountain_wood():
    """The README's spruces and birches on mountains 600 across, with the ground cover that
    --view ground lays."""
    return Recipe.from_dict({"trees": 1000, "bounds": "-300,-300,300,300", "terrain": "mountains",
                             "preset": "spruce:0.6,birch:0.4", "view": "ground"}).make_forest(iterations=40)


def default_wood():
    return Recipe.from_dict({"view": "ground"}).make_forest()


def landscape():
    """100,000 instanced trees on mountains 2,000 across: a dense forest to the bounds."""
    land = Terrain("mountains", bounds=((-1000, -1000), (1000, 1000)))
    return Forest.generate(100_000, terrain=land, prototypes=8, iterations=30,
                           preset={"northern": 0.6, "birch": 0.3, "oak": 0.1})


FORESTS = {"hills": hills_wood, "mountains": mountain_wood, "default": default_wood,
           "100k": landscape}


@pytest.fixture(scope="module")
def pixel_rays():
    return script("measure_views").pixel_rays


@pytest.mark.parametrize("name", FORESTS)
def test_the_ground_view_is_clear_in_front_and_sees_across_the_land(renderer, pixel_rays, name):
    forest = FORESTS[name]()
    mesh = forest.to_mesh()
    camera = Camera.framing(mesh, view="ground")
    scene = Scene(mesh, camera=camera, width=96, height=54)
    t, _ = renderer.prepare(mesh).intersect(*pixel_rays(scene))
    # Hardly a ray stops on a leaf, a twig or the ground within NEAR of the eye; a good share
    # of the frame is sky or land and trees farther than FAR.
    assert (t < NEAR).mean() <= 0.05
    assert (t > FAR).mean() >= 0.3
    # At head height over the land (the terrain's own height, read off the ground's grid).
    x, y, z = camera.position
    land = forest.land.height(np.array([x]), np.array([z]))[0]
    assert y - land == pytest.approx(GROUND_EYE_HEIGHT, abs=1e-3)
    # Not into the sun: it shines from at least 45 degrees round from the way the view looks.
    way = np.subtract(camera.look_at, camera.position)[[0, 2]]
    sun = DEFAULT_SUN.toward()[[0, 2]]
    assert math.degrees(math.acos(way @ sun / np.linalg.norm(way) / np.linalg.norm(sun))) >= 45.0


@pytest.mark.parametrize("azimuth", [45.0, 135.0, 315.0])
def test_the_ground_view_keeps_the_recipes_own_sun_out_of_the_way_ahead(azimuth):
    recipe = Recipe.from_dict({"trees": 80, "bounds": "-80,-80,80,80", "terrain": "hills",
                               "terrain_seed": 3, "seed": 3, "view": "ground",
                               "sun_azimuth": azimuth, "width": 96, "height": 54})
    camera = recipe.make_scene(recipe.make_forest(iterations=40)).camera
    way = np.subtract(camera.look_at, camera.position)[[0, 2]]
    sun = recipe.sun_light().toward()[[0, 2]]
    assert math.degrees(math.acos(way @ sun / np.linalg.norm(way) / np.linalg.norm(sun))) >= 45.0


def test_the_ground_view_is_the_same_every_time():
    first = Camera.framing(hills_wood(), view="ground")
    again = hills_wood().to_mesh()
    assert Camera.framing(again, view="ground") == first
    assert Camera.framing(again, view="ground") == first


@pytest.mark.parametrize("view", ["top", "Ground", "", None, 3])
def test_a_bad_view_is_named_with_the_allowed_ones(view):
    with pytest.raises(ValueError, match=r"view must be one of aerial, ground, got "):
        Camera.framing(default_wood(), view=view)
