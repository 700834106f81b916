"""AOVs: the layers of the first sample's camera hit beside a picture (Renderer.render(...,
aovs=...), `render --aov`), each against an independent computation: depth and instance
against the accel's own queries along the camera's rays, positions and normals on a plane,
albedo against an ambient-only picture; the same bytes in tiles and on any work-group size;
in the EXR or beside a PNG; bad names refused."""

import os

import numpy as np
import pytest

import forestcl
from conftest import forestcl as forestcl_command
from forestcl.app.recipe import Recipe
from forestcl.trace.render import pixel_samples

W, H = 96, 54


@pytest.fixture(scope="module")
def forest():
    return forestcl.Forest.generate(4, bounds=((-8, -8), (8, 8)), seed=5, iterations=35,
                                    preset={"oak": 0.5, "birch": 0.5})


def camera_rays(scene):
    """Each pixel's first camera ray, as the render kernel makes it (float32)."""
    forward, right, up = (np.float32(v) for v in scene.camera.basis(scene.width, scene.height))
    offset = pixel_samples(scene.spp)[0]
    y, x = np.mgrid[0:scene.height, 0:scene.width].astype(np.float32)
    sx = 2 * (x + offset[0]) / np.float32(scene.width) - 1
    sy = 1 - 2 * (y + offset[1]) / np.float32(scene.height)
    d = forward + sx[..., None] * right + sy[..., None] * up
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    o = np.broadcast_to(np.float32(scene.camera.position), d.shape)
    return o.reshape(-1, 3), d.reshape(-1, 3).astype(np.float32)


@pytest.mark.parametrize("instanced", [False, True])
def test_depth_and_instance_are_the_camera_rays_hits(renderer, forest, instanced):
    if instanced:    # trees placed as instances of two prototypes
        forest = forestcl.Forest.generate(6, bounds=((-8, -8), (8, 8)), seed=5, iterations=35,
                                          prototypes=2)
    scene = forestcl.Scene(forest, width=W, height=H, spp=4)
    image, layers = renderer.render(scene, aovs=("depth", "instance", "position"))
    assert np.array_equal(image, renderer.render(scene))         # the picture is unchanged
    origins, directions = camera_rays(scene)
    t, instance, _ = renderer.prepare(scene.mesh).intersect_instances(origins, directions)
    same = layers["instance"].ravel() == instance
    assert same.mean() > 0.995                                   # edges may round the other way
    assert set(np.unique(instance)) == set(range(forest.n_trees + 1)) | {-1}
    hit = same & (instance >= 0)
    np.testing.assert_allclose(layers["depth"].ravel()[hit], t[hit], rtol=1e-4)
    assert np.isinf(layers["depth"].ravel()[instance < 0]).all()
    along = origins + layers["depth"].reshape(-1, 1) * directions
    np.testing.assert_allclose(layers["position"].reshape(-1, 3)[hit], along[hit], atol=2e-3)


def test_the_ground_plane_faces_up_and_lies_at_its_height(renderer, forest):
    scene = forestcl.Scene(forest, width=W, height=H)
    _, layers = renderer.render(scene, aovs=("normal", "position", "instance", "material"))
    ground = layers["instance"] == forest.n_trees
    assert ground.mean() > 0.3
    assert np.abs(layers["normal"][ground] - [0, 1, 0]).max() < 1e-4
    np.testing.assert_allclose(layers["position"][ground][:, 1], 0.0, atol=1e-3)
    np.testing.assert_allclose(np.linalg.norm(layers["normal"][layers["instance"] >= 0], axis=-1), 1.0, atol=1e-4)
    names = scene.mesh.material_names
    assert {names[m] for m in np.unique(layers["material"][ground])} <= {"ground", "rock", "snow"}
    assert (layers["material"][layers["instance"] < 0] == -1).all()


def test_albedo_is_what_ambient_light_alone_reflects(renderer, forest):
    """Under a white ambient light alone, no sun, no sky light, a pixel is ka times its
    base colour: the albedo layer times its material's ka."""
    scene = forestcl.Scene(forest, width=W, height=H, lights=[forestcl.Light((0, 50, 0), intensity=0.0)],
                           ambient=(1.0, 1.0, 1.0), sky_samples=0, exposure=0.0)
    linear, layers = renderer.render(scene, linear=True, aovs=("albedo", "material"))
    ka = np.array([m.ka for m in scene.mesh.materials], np.float32)
    seen = layers["material"] >= 0
    expected = ka[layers["material"][seen]][:, None] * layers["albedo"][seen]
    np.testing.assert_allclose(linear[seen], expected, atol=2e-3)
    assert (layers["albedo"][~seen] == 0).all()
    assert layers["albedo"][seen].max() <= 1.0 and layers["albedo"][seen].std() > 0.02


def test_layers_are_the_same_bytes_in_tiles_and_on_any_work_group_size(tmp_path):
    flags = ["-n", "4", "-i", "35", "--bounds=-8,-8,8,8", "--width", str(W), "--height", str(H),
             "--aov", "depth,normal,instance,species,material"]
    for name, how in (("whole", ["-t", "64"]), ("tiles", ["--tiles", "3x2", "-t", "16"]),
                      ("one", ["--compute-units", "1"])):
        r = forestcl_command("render", *flags, *how, "-o", str(tmp_path / f"{name}.png"))
        assert r.returncode == 0, r.stderr
        assert r.stdout.split()[1:] == [str(tmp_path / f"{name}.{layer}.npy")
                                        for layer in ("depth", "normal", "instance", "material", "species")]
    for layer in ("depth", "normal", "instance", "species", "material"):
        whole = (tmp_path / f"whole.{layer}.npy").read_bytes()
        assert whole == (tmp_path / f"tiles.{layer}.npy").read_bytes() == (tmp_path / f"one.{layer}.npy").read_bytes()
    # The species of each planted tree, the recipe's forest says which.
    forest = Recipe.from_dict({"trees": 4, "iterations": 35, "bounds": "-8,-8,8,8"}).make_forest()
    tree, species = (np.load(tmp_path / f"whole.{layer}.npy") for layer in ("instance", "species"))
    planted = (tree >= 0) & (tree < 4)
    assert np.array_equal(species[planted], forest.species_of_tree[tree[planted]])
    assert (species[~planted] == -1).all()


def test_layers_go_into_the_exr(tmp_path):
    OpenEXR = pytest.importorskip("OpenEXR", reason="the exr extra (OpenEXR) is not installed")
    r = forestcl_command("render", "-n", "3", "-i", "30", "--bounds=-8,-8,8,8", "--width", "64",
                         "--height", "36", "--aov", "depth,albedo,instance", "-o", str(tmp_path / "a.exr"))
    assert r.returncode == 0, r.stderr
    channels = OpenEXR.File(str(tmp_path / "a.exr"), separate_channels=True).channels()
    assert sorted(channels) == ["B", "G", "R", "albedo.B", "albedo.G", "albedo.R", "depth.Z", "instance.id"]
    r = forestcl_command("render", "-n", "3", "-i", "30", "--bounds=-8,-8,8,8", "--width", "64",
                         "--height", "36", "--aov", "instance", "-o", str(tmp_path / "b.png"))
    ids = channels["instance.id"].pixels
    assert ids.dtype == np.float32 and np.array_equal(ids, np.load(tmp_path / "b.instance.npy"))


@pytest.mark.parametrize("aov", ["nonsense", "depth,,normal", ""])
def test_bad_layers_are_named(tmp_path, aov):
    r = forestcl_command("render", "-n", "2", "--aov", aov, "-o", str(tmp_path / "x.png"), cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("forestcl: error: argument --aov: must be layers "
                                                     "from depth,normal,albedo,position,instance,material,species")
    assert os.listdir(tmp_path) == []


def test_python_api_names_the_layers_it_knows(renderer, forest):
    with pytest.raises(ValueError, match="unknown layer 'species'; allowed: depth, normal, albedo"):
        renderer.render(forestcl.Scene(forest, width=8, height=8), aovs=("species",))
