"""Ground cover: grass, ferns, herbs and litter as instances on the ground, on the real kernels."""

import os

import numpy as np
import pytest

from conftest import forestcl
from forestcl import GROUND, Camera, Forest, InstancedMesh, Renderer, Scene, Terrain
from forestcl.app.flags import SettingError
from forestcl.app.recipe import Recipe
from forestcl.model.cover import KINDS, VARIANTS, GroundCover, disc_map, disc_weight
from forestcl.trace.scene import soil_map

BOUNDS = ((-20.0, -20.0), (20.0, 20.0))


def covered(density=1.0, terrain=None, seed=3, n=6, **kw):
    return Forest.generate(n, bounds=BOUNDS, seed=seed, terrain=terrain, iterations=60,
                           ground_cover=density, **kw)


def plants(mesh: InstancedMesh):
    """The cover's instances: (prototype ids, transforms), the last ground_objects but one."""
    at = slice(mesh.n_instances - mesh.ground_objects, mesh.n_instances - 1)
    return mesh.prototype_ids[at], mesh.transforms[at]


@pytest.fixture(scope="module")
def forest():
    return covered()


@pytest.fixture(scope="module")
def mesh(forest):
    return forest.to_mesh()


def small_scene(mesh):
    # Low over the ground, looking across it, so most pixels see plants.
    camera = Camera((0.0, 1.2, 14.0), (0.0, 0.2, 6.0), fov_deg=50.0)
    return Scene(mesh, camera=camera, width=48, height=32, sky_samples=1)


def test_the_same_arguments_give_the_same_bytes(mesh):
    again = covered().to_mesh()
    ids, transforms = plants(mesh)
    ids2, transforms2 = plants(again)
    assert len(ids) > 100
    assert ids.tobytes() == ids2.tobytes() and transforms.tobytes() == transforms2.tobytes()
    for a, b in zip(mesh.prototypes, again.prototypes):
        assert a.triangles.tobytes() == b.triangles.tobytes() and a.uvs.tobytes() == b.uvs.tobytes()
    # Another seed scatters other plants.
    other = plants(covered(seed=4).to_mesh())[1]
    assert other.shape != transforms.shape or not np.array_equal(other, transforms)


def test_every_kind_grows_and_the_plants_stand_on_the_ground(forest, mesh):
    ids, transforms = plants(mesh)
    first = forest.n_trees
    kinds = (ids - first) // VARIANTS
    assert set(kinds.tolist()) == set(range(len(KINDS)))
    # Each plant's foot is just under the flat ground (sunk so that none floats), its axis up.
    assert np.all(transforms[:, 1, 3] < 0.0) and np.all(transforms[:, 1, 3] > -0.1)
    assert np.allclose(transforms[:, 1, 1] / np.linalg.norm(transforms[:, :, 1], axis=1), 1.0, atol=1e-5)
    (x0, z0), (x1, z1) = BOUNDS
    x, z = transforms[:, 0, 3], transforms[:, 2, 3]
    assert x.min() >= x0 and x.max() <= x1 and z.min() >= z0 and z.max() <= z1
    # The cover's materials follow the forest's, one per kind, outlined as grass blades, fronds.
    names = mesh.material_names[-len(KINDS):]
    assert names == tuple(f"cover_{k}" for k in KINDS)
    assert mesh.materials[-len(KINDS) + KINDS.index("fern")].outline == "frond"


def test_denser_in_the_open_than_under_the_crowns(forest, mesh):
    _, transforms = plants(mesh)
    trees = mesh.n_instances - mesh.ground_objects
    spheres = mesh.spheres()[:trees]
    shade = disc_weight(*disc_map(spheres[:, [0, 2]], 0.75 * spheres[:, 3]),
                        transforms[:, 0, 3], transforms[:, 2, 3])
    grid = np.linspace(-14.0, 14.0, 200)         # away from the bounds' fading edge
    gx, gz = (a.ravel() for a in np.meshgrid(grid, grid))
    land = disc_weight(*disc_map(spheres[:, [0, 2]], 0.75 * spheres[:, 3]), gx, gz)
    inner = (np.abs(transforms[:, 0, 3]) < 14.0) & (np.abs(transforms[:, 2, 3]) < 14.0)
    under, open_ = land > 0.5, land == 0.0
    assert under.mean() > 0.05 and open_.mean() > 0.05
    per_under = (inner & (shade > 0.5)).sum() / under.mean()
    per_open = (inner & (shade == 0.0)).sum() / open_.mean()
    assert per_open > 1.3 * per_under


def test_none_on_rock_or_snow():
    terrain = Terrain("mountains", bounds=((-60.0, -60.0), (60.0, 60.0)), seed=2)
    forest = Forest.generate(8, terrain=terrain, seed=1, iterations=40, ground_cover=1.0)
    _, transforms = plants(forest.to_mesh())
    x, z = transforms[:, 0, 3].astype(np.float64), transforms[:, 2, 3].astype(np.float64)
    g = np.linspace(-60.0, 60.0, 300)
    gx, gz = (a.ravel() for a in np.meshgrid(g, g))
    bare = (terrain.material(gx, gz) != GROUND).mean()
    assert bare > 0.05      # there is rock or snow for the cover to keep off
    assert len(x) > 1000 and (terrain.material(x, z) == GROUND).all()
    # Each plant stands on the land under it, tilted with it.
    assert np.allclose(transforms[:, 1, 3], terrain.height(x, z) - 0.03 * np.linalg.norm(
        transforms[:, :, 0], axis=1), atol=0.05)


def test_the_planted_trees_and_their_framing_are_unchanged(forest, mesh):
    bare = Forest.generate(6, bounds=BOUNDS, seed=3, iterations=60)
    assert forest.positions.tobytes() == bare.positions.tobytes()
    without = bare.to_mesh()
    ranges = without.object_ranges()
    for i in range(bare.n_trees):
        assert mesh.prototypes[i].triangles.tobytes() == without.triangles[ranges[i]:ranges[i + 1]].tobytes()
    assert Camera.framing(mesh) == Camera.framing(without)
    assert Camera.framing(mesh, view="ground") == Camera.framing(without, view="ground")
    # The bare soil under the crowns is the trees', not the plants'.
    for a, b in zip(soil_map(mesh), soil_map(without)):
        np.testing.assert_array_equal(a, b)


@pytest.fixture(scope="module")
def reference(renderer, mesh):
    return renderer.render(small_scene(mesh))


def test_the_plants_show_and_render_the_same_twice(renderer, mesh, reference):
    without = Forest.generate(6, bounds=BOUNDS, seed=3, iterations=60).to_mesh()
    assert (np.abs(reference.astype(int) - renderer.render(small_scene(without))).sum(axis=2) > 30).mean() > 0.2
    np.testing.assert_array_equal(Renderer().render(small_scene(covered().to_mesh())), reference)


@pytest.mark.filterwarnings("ignore:PoCL 3 runs sub-devices")
@pytest.mark.parametrize("settings", [
    {"work_group_size": 1}, {"work_group_size": 7}, {"work_group_size": 64},
    {"compute_units": 1}, {"compute_units": 1, "work_group_size": 32},
])
def test_the_same_bytes_for_every_device_setting(mesh, reference, settings):
    np.testing.assert_array_equal(Renderer(**settings).render(small_scene(mesh)), reference)


@pytest.mark.parametrize("value", [0, -1, 4.5, float("nan"), "1", True])
def test_bad_densities_are_named_with_their_range(value):
    with pytest.raises(ValueError, match=r"ground_cover must be a finite number in \(0\.0, 4\.0\]"):
        Forest.generate(2, bounds=BOUNDS, iterations=0, ground_cover=value)
    with pytest.raises(ValueError, match="ground_cover"):
        GroundCover(value)


def test_the_recipe_takes_a_density_auto_or_none():
    assert Recipe.from_dict({"ground_cover": "2.5"}).cover_density() == 2.5
    assert Recipe.from_dict({"ground_cover": "none", "view": "ground"}).cover_density() is None
    assert Recipe.from_dict({"view": "ground"}).cover_density() == 1.0
    assert Recipe.from_dict({}).cover_density() is None        # auto: none from the air
    recipe = Recipe.from_dict({"ground_cover": 0.5})
    assert Recipe.from_dict(recipe.to_dict()) == recipe
    for bad in ("0", "5", "lots"):
        with pytest.raises(SettingError, match=r"--ground-cover.*auto, none or a number in \(0, 4\]"):
            Recipe.from_dict({"ground_cover": bad})


@pytest.mark.parametrize("value", ["0", "4.01", "-1", "some"])
def test_bad_flag_values_exit_2_naming_the_flag_and_range(tmp_path, value):
    r = forestcl("render", "-o", str(tmp_path / "f.png"), "--ground-cover", value)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("forestcl: error: ")
    assert "--ground-cover" in lines[0] and "auto, none or a number in (0, 4]" in lines[0]
    assert os.listdir(tmp_path) == []
