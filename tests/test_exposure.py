"""The camera's exposure (stops or auto) and the sky's light through leaves, on the real kernels."""

import dataclasses

import numpy as np
import pytest
import trimesh

from forestcl import BARK, Camera, Forest, Renderer, Scene, Terrain
from forestcl.app.cli import main
from forestcl.params import LEAF, Material
from forestcl.trace.render import LUMINANCE, auto_exposure
from forestcl.trace.scene import AUTO_EXPOSURE_CLIPPED, AUTO_EXPOSURE_KEY, AUTO_EXPOSURE_MOST
from forestcl.trace.selftest import make_mesh, still_life, still_life_scene
from forestcl.trace.sky import srgb_to_linear


@pytest.fixture(scope="module")
def renderer():
    return Renderer()


@pytest.fixture(scope="module")
def wood():
    """A wood on hills, seen at head height from under its crowns."""
    hills = Terrain("hills", bounds=((-40, -40), (40, 40)), seed=3)
    forest = Forest.generate(40, terrain=hills, seed=3, iterations=60)
    y = float(np.asarray(hills.height(np.array([0.0]), np.array([0.0]))).ravel()[0]) + 1.7
    return forest.to_mesh(), Camera((0.0, y, 0.0), (30.0, y + 4.0, 10.0), fov_deg=60.0)


def test_stops_scale_the_light_before_the_clamp(renderer):
    mesh = still_life()
    at = {ev: renderer.render(still_life_scene(mesh, exposure=ev), linear=True) for ev in (0.0, -1.0, 1.0)}
    # One stop down halves every pixel (none was clamped at 0 EV: the still life is not white).
    assert at[0.0].max() < 1.0
    np.testing.assert_allclose(at[-1.0], at[0.0] / 2, rtol=1e-5, atol=1e-7)
    # One stop up doubles it, up to white.
    np.testing.assert_allclose(at[1.0], np.minimum(2 * at[0.0], 1.0), rtol=1e-5, atol=1e-7)
    # The sRGB picture is the linear one encoded.
    image = renderer.render(still_life_scene(mesh, exposure=1.0))
    assert np.abs(srgb_to_linear(image / 255.0) - at[1.0]).max() < 0.02


def test_auto_leaves_a_view_in_the_open_as_exposure_0_gives_it(renderer):
    mesh = still_life()
    image, stats = renderer.render(still_life_scene(mesh), stats=True)
    assert stats["exposure"] == 0.0
    assert np.array_equal(image, renderer.render(still_life_scene(mesh, exposure=0.0)))


def test_auto_brightens_a_view_under_the_crowns(renderer, wood):
    mesh, camera = wood
    dark = renderer.render(Scene(mesh, camera=camera, width=96, height=54, sky="daylight",
                                 exposure=0.0), linear=True)
    image, stats = renderer.render(Scene(mesh, camera=camera, width=96, height=54, sky="daylight"),
                                   stats=True)
    # Metered on what the camera sees, not the sky: the median of the hits well under the key.
    assert 1.0 < stats["exposure"] <= AUTO_EXPOSURE_MOST
    stopped = renderer.render(Scene(mesh, camera=camera, width=96, height=54, sky="daylight",
                                    exposure=stats["exposure"]))
    assert np.array_equal(image, stopped)
    lit = srgb_to_linear(image / 255.0) @ np.array(LUMINANCE)
    assert np.median(lit) > 2 * np.median(dark @ np.array(LUMINANCE))
    assert np.median(lit) > 0.5 * AUTO_EXPOSURE_KEY


def test_auto_exposure_keeps_the_bright_few_from_burning_out():
    # A metered picture (linear sums, 1 sample, and whether each pixel shows something): the
    # median pixel dark enough for the most stops, but a tenth of them sunlit leaves.
    sums = np.zeros((10, 10, 4), np.float32)
    sums[..., :3], sums[..., 3] = 0.001, 1.0
    sums[0, :, :3] = (0.1, 0.25, 0.05)
    stops = auto_exposure(sums)
    assert stops == pytest.approx(2.0, abs=1e-6)       # 0.25 x 2^2 = 1: the leaves just white
    lit = sums[..., :3].reshape(-1, 3).max(axis=1) * 2.0 ** stops
    assert (lit > 1.0 + 1e-6).mean() <= AUTO_EXPOSURE_CLIPPED
    # Without them, the median's stops, capped; the sky's own pixels count for nothing.
    sums[0, :, :3], sums[1, :, 3] = 0.001, 0.0
    sums[1, :, :3] = 5.0
    assert auto_exposure(sums) == AUTO_EXPOSURE_MOST


def test_auto_exposure_is_the_same_in_every_window_of_a_picture(renderer, wood):
    mesh, camera = wood
    scene = Scene(mesh, camera=camera, width=64, height=36, sky="daylight")
    whole = renderer.render(scene)
    left, right = (renderer.render(scene, window=w) for w in ((0, 0, 20, 36), (20, 0, 64, 36)))
    assert np.array_equal(np.concatenate([left, right], axis=1), whole)


def test_a_closed_box_stays_black_and_the_sky_alone_gets_no_exposure(renderer):
    box = trimesh.creation.box(extents=(4.0, 4.0, 4.0))
    box.apply_translation((0.0, 2.0, 0.0))
    inside = Camera((0.0, 1.0, 0.0), (1.0, 1.5, -1.0), fov_deg=60.0)
    image, stats = renderer.render(Scene(make_mesh([(box, BARK)], 20.0), camera=inside, lights=[],
                                         width=24, height=16), stats=True)
    assert stats["exposure"] == AUTO_EXPOSURE_MOST and (image == 0).all()
    up = Camera((0.0, 50.0, 0.0), (0.0, 60.0, 0.1), fov_deg=10.0)
    assert renderer.render(Scene(make_mesh([], 1.0), camera=up, width=8, height=8),
                           stats=True)[1]["exposure"] == 0.0


def roof(height: float) -> trimesh.Trimesh:
    """A wide square roof `height` units over the middle of roof_mesh's ground."""
    return trimesh.Trimesh([(-30, height, -30), (30, height, -30), (30, height, 30),
                            (-30, height, 30)], [(0, 1, 2), (0, 2, 3)])


def roof_mesh(material: Material, upper: Material | None = None):
    """A wide roof two units over the middle of a wide ground, of `material`, and with `upper`
    another as wide one unit over it."""
    roofs = [(roof(2.0), LEAF)] + ([(roof(3.0), BARK)] if upper is not None else [])
    mesh = make_mesh(roofs, 60.0)
    return dataclasses.replace(mesh, materials=(upper or mesh.materials[0], material,
                                                mesh.materials[2]))


@pytest.mark.parametrize("accel", ["bvh", "flat", "spheres"])
def test_sky_light_comes_through_leaves_tinted_and_not_through_bark(accel):
    renderer = Renderer(accel=accel)
    camera = Camera((0.0, 1.0, 0.0), (0.0, 0.0, 0.5), fov_deg=20.0)
    green = (0.3, 0.6, 0.2)
    leaf = Material(color=green, ka=0.3, kd=0.7, translucency=0.7)

    def ground(material):
        return renderer.render(Scene(roof_mesh(material), camera=camera, lights=[], width=8,
                                     height=8, sky_samples=64, exposure=0.0), linear=True).mean(axis=(0, 1))
    opaque = ground(dataclasses.replace(leaf, translucency=0.0))
    through = ground(leaf)
    open_sky = renderer.render(Scene(make_mesh([], 60.0), camera=camera, lights=[], width=8, height=8,
                                     sky_samples=64, exposure=0.0), linear=True).mean(axis=(0, 1))
    # Under bark only the few rays that slip out under the roof's far edges light the ground.
    assert (opaque < 0.03 * open_sky).all()
    # Under leaves the sky comes through, times translucency and kd, tinted by the leaf.
    share = (through - opaque) / open_sky
    np.testing.assert_allclose(share, 0.7 * 0.7 * srgb_to_linear(np.array(green)), rtol=0.1)


@pytest.mark.parametrize("accel", ["bvh", "flat", "spheres"])
def test_the_nearest_roof_decides_what_sky_light_comes_through(accel):
    # A sky ray takes the light of the nearest thing in its way, not of the first one a
    # traversal meets: leaves under a bark roof pass what they pass alone, bark under a roof of
    # leaves passes nothing. Every ray that meets the upper roof meets the lower one first, so
    # the pictures are the lower roof's alone, bit for bit, in every accel.
    renderer = Renderer(accel=accel)
    camera = Camera((0.0, 1.0, 0.0), (0.0, 0.0, 0.5), fov_deg=20.0)
    leaf = Material(color=(0.3, 0.6, 0.2), ka=0.3, kd=0.7, translucency=0.7)
    bark = dataclasses.replace(leaf, color=(0.45, 0.3, 0.2), translucency=0.0)

    def ground(mesh):
        return renderer.render(Scene(mesh, camera=camera, lights=[], width=8, height=8,
                                     sky_samples=16, exposure=0.0), linear=True)
    leaves, shade = ground(roof_mesh(leaf)), ground(roof_mesh(bark))
    assert leaves[..., 1].mean() > 3 * shade[..., 1].mean(), "leaves pass sky light, bark none"
    np.testing.assert_array_equal(ground(roof_mesh(leaf, upper=bark)), leaves)
    np.testing.assert_array_equal(ground(roof_mesh(bark, upper=leaf)), shade)


def test_bad_exposures_are_named(capsys):
    for bad in ("bright", 11, float("nan"), True):
        with pytest.raises(ValueError, match=r"exposure must be 'auto' or stops in \[-10, 10\]"):
            Scene(still_life(), exposure=bad)
    assert main(["render", "--exposure", "11", "-o", "x.png"]) == 2
    assert "--exposure: must be auto or stops in [-10, 10], got '11'" in capsys.readouterr().err
