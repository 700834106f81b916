"""Terrain: the heightfield, its surface queries, trees standing on it, materials, export."""

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

from forestcl import GROUND, ROCK, SNOW, Forest, Renderer, exclusion_radius
from forestcl.model.terrain import (FAR_REACH, FAR_RELIEF_CELLS, HORIZON_REACH, TERRAIN_PRESETS,
                                    TREETOP_HEIGHT, Terrain)

BOUNDS = ((-30.0, -20.0), (30.0, 40.0))


@pytest.fixture(scope="module")
def hills():
    return Terrain("hills", bounds=BOUNDS, seed=5, resolution=64)


def test_presets():
    assert {"plain", "hills", "mountains"} <= set(TERRAIN_PRESETS)
    plain = Terrain()
    assert (plain.heights == 0.0).all() and plain.heights.shape == (2, 2)
    tris, _ = plain.triangles()
    assert len(tris) > 2 and (tris[:, :, 1] == 0.0).all()


@pytest.mark.parametrize("preset", ["hills", "mountains"])
def test_heightfield_is_deterministic_finite_and_within_its_height(preset):
    a = Terrain(preset, bounds=BOUNDS, seed=3, y=2.0, resolution=48)
    b = Terrain(preset, bounds=BOUNDS, seed=3, y=2.0, resolution=48)
    c = Terrain(preset, bounds=BOUNDS, seed=4, y=2.0, resolution=48)
    assert a.heights.tobytes() == b.heights.tobytes()
    assert not np.array_equal(a.heights, c.heights)
    assert a.heights.shape == (49, 49) and np.isfinite(a.heights).all()
    h = TERRAIN_PRESETS[preset].relief(60.0)
    assert a.heights.min() == pytest.approx(2.0) and a.heights.max() == pytest.approx(2.0 + h)


def test_height_is_the_drawn_surface(hills):
    # Vertical rays from above onto the terrain's own triangles, through the real kernel.
    rng = np.random.default_rng(0)
    x = rng.uniform(-30, 30, 500)
    z = rng.uniform(-20, 40, 500)
    top = 1000.0
    origins = np.column_stack((x, np.full_like(x, top), z)).astype(np.float32)
    down = np.tile(np.float32([0, -1, 0]), (len(x), 1))
    tris, _ = hills.triangles()
    t, hit = Renderer().intersect(tris, origins, down)
    assert (hit >= 0).all()
    np.testing.assert_allclose(top - t, hills.height(x, z), atol=2e-3)


def test_slope_matches_finite_differences(hills):
    rng = np.random.default_rng(1)
    x, z = rng.uniform(-29, 29, 300), rng.uniform(-19, 39, 300)
    eps = 1e-4
    gx = (hills.height(x + eps, z) - hills.height(x - eps, z)) / (2 * eps)
    gz = (hills.height(x, z + eps) - hills.height(x, z - eps)) / (2 * eps)
    expected = np.degrees(np.arctan(np.hypot(gx, gz)))
    # Points within eps of a cell edge straddle two triangles; nearly all do not.
    close = np.isclose(hills.slope(x, z), expected, atol=1e-3)
    assert close.mean() > 0.97
    assert (hills.slope(x, z) >= 0).all() and (hills.slope(x, z) < 90).all()


def test_trees_stand_on_the_surface_and_off_steep_slopes(hills):
    f = Forest.generate(40, terrain=hills, max_slope=15.0, seed=2, iterations=60)
    x, y, z = f.positions.T
    np.testing.assert_allclose(y, hills.height(x, z), atol=1e-9)
    assert (hills.slope(x, z) <= 15.0).all()
    d, _ = cKDTree(f.positions[:, [0, 2]]).query(f.positions[:, [0, 2]], k=2)
    assert d[:, 1].min() >= exclusion_radius(40, BOUNDS)
    assert f.bounds == hills.bounds
    # The trunk's lowest ring sits at the tree's base, below the surface there.
    m = f.to_mesh()
    ground = m.object_ids == f.n_trees
    assert set(np.unique(m.material_ids[ground])) <= {GROUND, ROCK, SNOW}
    assert ground.sum() == len(hills.triangles()[0]) and ground.sum() > 2 * 64 * 64


def test_density_map_thins_trees(hills):
    f = Forest.generate(20, terrain=hills, iterations=0,
                        density=lambda x, z, h, s: (x > 0).astype(float))
    assert (f.positions[:, 0] > 0).all()


def test_no_room_on_steep_ground_is_a_clear_error():
    mountains = Terrain("mountains", bounds=BOUNDS, resolution=64)
    with pytest.raises(ValueError, match=r"only \d+ fitted"):
        Forest.generate(300, terrain=mountains, max_slope=1.0, iterations=0)


def test_mountains_have_rock_and_snow_above_the_line():
    t = Terrain("mountains", bounds=BOUNDS, seed=1, resolution=96)
    tris, mat = t.triangles()
    assert {GROUND, ROCK, SNOW} <= set(np.unique(mat))
    line = t.y + t.shape.snow_line * t.shape.height
    assert (tris[mat == SNOW][:, :, 1].mean(axis=1) > line).all()
    normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert (normal[:, 1] > 0).all()   # wound to face up


def test_export_with_terrain(hills, tmp_path):
    f = Forest.generate(3, terrain=hills, iterations=40)
    f.export(tmp_path / "t.glb")
    scene = trimesh.load(tmp_path / "t.glb")
    assert sum(len(g.faces) for g in scene.geometry.values()) == len(f.to_mesh().triangles)


@pytest.mark.parametrize("kwargs, message", [
    (dict(preset="dunes"), "terrain preset must be one of plain, hills, mountains"),
    (dict(preset="hills", octaves=0), r"octaves must be an integer in \[1, 16\]"),
    (dict(preset="hills", gain=1.5), r"gain must .*\[0.0, 1.0\]"),
    (dict(preset="hills", roughness=2), "unknown terrain parameter"),
    (dict(preset="hills", resolution=0), "resolution must"),
])
def test_terrain_rejects(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Terrain(**kwargs)


def test_forest_on_terrain_rejects(hills):
    with pytest.raises(ValueError, match="within the terrain"):
        Forest.generate(3, terrain=hills, bounds=((-50, -50), (0, 0)))
    with pytest.raises(ValueError, match="max_slope"):
        Forest.generate(3, terrain=hills, max_slope=95)
    with pytest.raises(ValueError, match="density must"):
        Forest.generate(3, terrain=hills, density=0.5)


def test_coarse_grids_are_not_flat():
    # Grid points on the noise lattice would all be 0; the seeded offset keeps them off it.
    for t in (Terrain("plain", height=5.0, resolution=2), Terrain("hills", resolution=2),
              Terrain("mountains", resolution=1)):
        assert t.heights.max() - t.heights.min() == pytest.approx(t.shape.height)


def test_more_bad_terrain_input(hills):
    with pytest.raises(ValueError, match="terrain must be a Terrain"):
        Forest.generate(2, terrain="hills")
    with pytest.raises(ValueError, match="ridged must be True or False"):
        Terrain("hills", ridged="no")
    with pytest.raises(ValueError, match=r"density must return one value in \[0, 1\]"):
        Forest.generate(2, terrain=hills, density=lambda x, z, h, s: np.full_like(x, 5.0))
    with pytest.raises(ValueError, match="x and z must be finite"):
        hills.height(np.array([np.nan]), np.array([0.0]))
    with pytest.raises(ValueError, match="ground_color"):
        Forest.generate(2, ground_color="red")


@pytest.mark.parametrize("preset", ["plain", "hills", "mountains"])
def test_the_far_field_reaches_the_horizon_without_cracks(preset):
    t = Terrain(preset, bounds=BOUNDS, seed=3, resolution=1 if preset == "plain" else 32)
    tris, material = t.triangles()
    n = t.shape.resolution
    near, far = tris[:2 * n * n], tris[2 * n * n:]
    reach = max(FAR_REACH * 60.0, HORIZON_REACH * (t.shape.height + TREETOP_HEIGHT))
    (x0, z0), (x1, z1) = BOUNDS
    assert far[:, :, 0].min() == pytest.approx(x0 - reach) and far[:, :, 2].max() == pytest.approx(z1 + reach)
    # A few rings of coarser cells; on relief, rings fine enough for its ridges near the bounds.
    assert len(far) <= (16 * n + 2000 if preset == "plain" else 400 * FAR_RELIEF_CELLS)
    # The near grid's edge vertices are the first ring's, exactly.
    edge = near.reshape(-1, 3)
    edge = edge[(edge[:, 0] == np.float32(x0)) | (edge[:, 0] == np.float32(x1))
                | (edge[:, 2] == np.float32(z0)) | (edge[:, 2] == np.float32(z1))]
    assert {tuple(v) for v in edge} <= {tuple(v) for v in far.reshape(-1, 3)}
    # Rays straight down anywhere, over the seam most of all, meet the land.
    rng = np.random.default_rng(1)
    x = np.concatenate([rng.uniform(x0 - reach, x1 + reach, 5000) * 0.999, rng.uniform(x0 - 2, x1 + 2, 5000)])
    z = np.concatenate([rng.uniform(z0 - reach, z1 + reach, 5000) * 0.999, rng.uniform(z0 - 2, z1 + 2, 5000)])
    origins = np.column_stack([x, np.full_like(x, 1e4), z]).astype(np.float32)
    _, hit = Renderer().intersect(tris, origins, np.tile(np.float32([0, -1, 0]), (len(x), 1)))
    assert (hit >= 0).all()
    normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert (normal[:, 1] > 0).all() and set(np.unique(material)) <= {GROUND, ROCK, SNOW}


@pytest.mark.parametrize("preset", ["plain", "hills", "mountains"])
def test_a_ray_below_the_horizon_from_within_the_bounds_meets_the_land(preset):
    # From eyes over the planted rectangle at head height and at the crowns' height, every
    # view a degree below the horizon, all round, meets the ground, not the sky.
    terrain = Terrain("plain" if preset == "plain" else preset, bounds=BOUNDS, seed=4, resolution=32)
    forest = Forest.generate(3, terrain=terrain if preset != "plain" else None, bounds=BOUNDS,
                             iterations=20)
    (x0, z0), (x1, z1) = BOUNDS
    x, z = np.meshgrid(np.linspace(x0, x1, 5), np.linspace(z0, z1, 5))
    x, z = np.repeat(x.ravel(), 2), np.repeat(z.ravel(), 2)
    eyes = np.column_stack([x, terrain.height(x, z) + np.tile([1.7, 15.0], len(x) // 2), z])
    azimuth = np.radians(np.arange(0, 360, 15))
    down = np.radians(1.0)
    view = np.column_stack([np.sin(azimuth) * np.cos(down), np.full_like(azimuth, -np.sin(down)),
                            np.cos(azimuth) * np.cos(down)])
    origins = np.repeat(eyes, len(view), axis=0).astype(np.float32)
    directions = np.tile(view, (len(eyes), 1)).astype(np.float32)
    t, instance, _ = Renderer().prepare(forest.to_mesh()).intersect_instances(origins, directions)
    assert (instance >= 0).all(), f"{(instance < 0).sum()} of {len(t)} views see the sky"
