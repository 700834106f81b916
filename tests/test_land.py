"""Land that reads as land: relief that grows with the land, trees off rock and snow and below
the tree line, species by height, and default views that show the relief."""

import math

import numpy as np
import pytest

from forestcl import GROUND, ROCK, SNOW, Camera, Forest, Terrain
from forestcl.app.recipe import Recipe
from forestcl.model.terrain import CELLS_PER_CYCLE, MAX_AUTO_RESOLUTION, TERRAIN_PRESETS, TREE_LINE_FADE

from conftest import script

EXTENTS = (160, 600, 2000, 10000)


def square(extent):
    return (-extent / 2, -extent / 2), (extent / 2, extent / 2)


@pytest.fixture(scope="module")
def measure_land():
    return script("measure_land")


@pytest.mark.parametrize("extent", EXTENTS)
def test_relief_grows_with_the_land(extent):
    hills = Terrain("hills", bounds=square(extent), seed=1)
    mountains = Terrain("mountains", bounds=square(extent), seed=1)
    for t in (hills, mountains):
        assert np.ptp(t.heights) == pytest.approx(t.shape.height)
    # Mountains: 0.15-0.3 of the side, under 3,000; over 300 (UNEP-WCMC's mark) from 2,000 on.
    assert 0.15 * extent <= mountains.shape.height <= min(0.3 * extent, 3000.0)
    assert (mountains.shape.height > 300.0) == (extent >= 2000)
    # Hills: 90-300 m in the landform classes; as a share of small land, about a tenth.
    assert 0.05 * extent <= hills.shape.height <= 0.15 * extent or 30.0 <= hills.shape.height <= 320.0
    if extent >= 600:
        assert 30.0 <= hills.shape.height <= 320.0
    assert hills.shape.height < mountains.shape.height


def test_relief_keeps_growing_and_levels_off():
    for preset in ("hills", "mountains"):
        shape = TERRAIN_PRESETS[preset]
        reliefs = [shape.relief(e) for e in (80, *EXTENTS, 100_000)]
        assert all(a < b for a, b in zip(reliefs, reliefs[1:]))
        assert reliefs[-1] <= shape.max_relief
    # Today's small scenes keep their look: the 80-unit mountains about 24 high, hills about 8.
    assert TERRAIN_PRESETS["mountains"].relief(80.0) == pytest.approx(24.0, abs=0.5)
    assert TERRAIN_PRESETS["hills"].relief(80.0) == pytest.approx(9.5, abs=1.5)


def test_ridges_come_at_the_scale_of_real_ones():
    # Large land has more ridges, not larger ones: the first octave is at most max_wavelength.
    small = Terrain("mountains", bounds=square(600), seed=2)
    large = Terrain("mountains", bounds=square(10000), seed=2)
    assert small.shape.wavelength(600) == pytest.approx(600.0)
    assert large.shape.wavelength(10000) == TERRAIN_PRESETS["mountains"].max_wavelength < 10000
    # The grid resolves the finest octave with CELLS_PER_CYCLE cells a cycle (or is the largest).
    for t, extent in ((small, 600), (large, 10000), (Terrain("hills", bounds=square(10000)), 10000)):
        finest = extent / t.shape.wavelength(extent) * t.shape.lacunarity ** (t.shape.octaves - 1)
        assert t.shape.resolution >= min(CELLS_PER_CYCLE * finest, MAX_AUTO_RESOLUTION)


def test_a_given_height_and_resolution_are_kept():
    t = Terrain("mountains", bounds=square(2000), height=24.0, resolution=64)
    assert t.shape.height == 24.0 and t.heights.shape == (65, 65)
    assert np.ptp(t.heights) == pytest.approx(24.0)


def test_the_material_under_a_point_is_the_drawn_one(renderer):
    t = Terrain("mountains", bounds=square(600), seed=3)
    tris, material = t.triangles()
    rng = np.random.default_rng(0)
    x, z = rng.uniform(-299, 299, 3000), rng.uniform(-299, 299, 3000)
    origins = np.column_stack([x, np.full_like(x, 1e4), z]).astype(np.float32)
    _, hit = renderer.intersect(tris, origins, np.tile(np.float32([0, -1, 0]), (len(x), 1)))
    drawn = material[hit]
    assert {GROUND, ROCK, SNOW} <= set(np.unique(drawn))
    # Points on a triangle's edge may take the neighbour's; nearly none are.
    assert (t.material(x, z) == drawn).mean() > 0.99


# The 3,000 trees on mountains 2,000 across (18% stood on snow or rock), and fewer.
@pytest.mark.parametrize("extent, trees", [(2000, 3000), (2000, 300)])
def test_no_tree_on_snow_or_rock_and_none_over_the_tree_line(renderer, extent, trees):
    t = Terrain("mountains", bounds=square(extent), seed=0)
    f = Forest.generate(trees, terrain=t, seed=0, iterations=0)
    x, y, z = f.positions.T
    tris, material = t.triangles()
    origins = np.column_stack([x, np.full_like(x, 1e5), z]).astype(np.float32)
    _, hit = renderer.intersect(tris, origins, np.tile(np.float32([0, -1, 0]), (len(x), 1)))
    assert (material[hit] == GROUND).all()
    elevation = (y - t.y) / t.shape.height
    assert elevation.max() < t.shape.tree_line
    # They thin out towards it: in the top third of the fade below the line far fewer per unit
    # of grass than lower down.
    rng = np.random.default_rng(1)
    gx, gz = rng.uniform(-extent / 2, extent / 2, (2, 200_000))
    grass = t.material(gx, gz) == GROUND
    ge = (t.height(gx, gz) - t.y) / t.shape.height
    fade = (t.shape.tree_line - TREE_LINE_FADE, t.shape.tree_line - TREE_LINE_FADE / 3)

    def per_grass(lo, hi):
        return ((elevation >= lo) & (elevation < hi)).sum() / max(1, (grass & (ge >= lo) & (ge < hi)).sum())

    thinned = per_grass(fade[1], t.shape.tree_line) / per_grass(0.0, fade[0])
    assert thinned < 0.4


def test_mountains_plant_broadleaves_low_and_conifers_high():
    t = Terrain("mountains", bounds=square(2000), seed=0)
    f = Forest.generate(1500, terrain=t, seed=0, iterations=0)
    names = [s.name for s in f.mix.species]
    assert names == ["birch", "spruce"]
    spruce = f.species_of_tree == names.index("spruce")
    assert 0.2 < spruce.mean() < 0.8
    y = f.positions[:, 1]
    assert np.median(y[spruce]) > np.median(y[~spruce]) + 0.1 * t.shape.height
    # A preset given is planted as it is; hills and plain ground keep "ordinary".
    assert [s.name for s in Forest.generate(20, terrain=t, preset="oak", iterations=0).mix.species] == ["oak"]
    hills = Terrain("hills", bounds=square(200))
    assert [s.name for s in Forest.generate(20, terrain=hills, iterations=0).mix.species] == ["ordinary"]
    # The command line's recipe the same, and its growth steps follow the species.
    recipe = Recipe.from_dict({"trees": 20, "terrain": "mountains", "bounds": "-300,-300,300,300"})
    assert [s.name for s in recipe.species().species] == ["birch", "spruce"]
    assert set(recipe.steps()) == {"birch", "spruce"}
    assert [s.name for s in Recipe.from_dict({"trees": 20}).species().species] == ["ordinary"]


def _default_skyline(renderer, measure_land, settings):
    recipe = Recipe.from_dict({"width": 128, "height": 72, "sky": "daylight", **settings})
    forest = recipe.make_forest(iterations=30)
    scene = recipe.make_scene(forest)
    return measure_land.skyline(renderer.render(scene), measure_land.sky_behind(renderer, scene)), scene


@pytest.mark.parametrize("extent", [160, 2000])
def test_the_default_view_of_mountains_has_ridges_on_its_skyline(renderer, measure_land, extent):
    half = extent / 2
    rows, scene = _default_skyline(renderer, measure_land, {
        "trees": 200, "terrain": "mountains", "bounds": f"{-half},{-half},{half},{half}"})
    assert 0 < rows.min() and rows.max() < scene.height, "sky above, land below across the picture"
    assert rows.std() > 0.02 * scene.height and np.ptp(rows) > 0.1 * scene.height


def test_the_skyline_measure_sees_a_straight_horizon_as_straight(renderer, measure_land):
    rows, scene = _default_skyline(renderer, measure_land, {"trees": 20})
    assert 0 < rows.min() and np.ptp(rows) <= 1


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_ground_view_in_mountains_looks_across_a_valley(seed):
    t = Terrain("mountains", bounds=square(2000), seed=seed)
    f = Forest.generate(300, terrain=t, seed=seed, iterations=10)
    camera = Camera.framing(f, view="ground")
    eye = np.array(camera.position)
    assert eye[1] - t.height(eye[[0]], eye[[2]])[0] == pytest.approx(1.7, abs=1e-3)
    way = np.subtract(camera.look_at, camera.position)
    way[1] = 0.0
    way /= np.linalg.norm(way)
    # Along the view's middle and 25 degrees to each side the land stays below the eye for a
    # tenth of the land's side at least.
    d = np.linspace(1.0, 200.0, 200)
    for aside in (-25.0, 0.0, 25.0):
        a = math.radians(aside)
        ray = (way[0] * math.cos(a) + way[2] * math.sin(a), way[2] * math.cos(a) - way[0] * math.sin(a))
        assert (t.height(eye[0] + d * ray[0], eye[2] + d * ray[1]) < eye[1]).all()


@pytest.mark.parametrize("kwargs, message", [
    (dict(relief_share=1.5), r"relief_share must .*\[0.0, 1.0\]"),
    (dict(relief_share=-0.1), r"relief_share must .*\[0.0, 1.0\]"),
    (dict(max_relief=0.0), r"max_relief must .*\(0.0, 100000.0\]"),
    (dict(max_relief=2e5), r"max_relief must .*\(0.0, 100000.0\]"),
    (dict(max_wavelength=0.0), r"max_wavelength must .*\(0.0, 10000000.0\]"),
    (dict(tree_line=1.2), r"tree_line must .*\[0.0, 1.0\]"),
    (dict(tree_line="high"), "tree_line must"),
    (dict(height=-1.0), r"height must .*\[0.0, 100000.0\]"),
    (dict(resolution=5000), r"resolution must be an integer in \[1, 4096\]"),
])
def test_bad_land_parameters_are_named_with_their_range(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Terrain("mountains", **kwargs)
