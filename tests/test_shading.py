"""Smooth shading: vertex normals in the mesh and their interpolation in the render kernel.

A low-polygon cylinder stands in for a trunk: flat shading shows its facets as bands of one
colour, smooth shading a gradient, and the shadow terminator's lift lights the facet that
turns away from the sun where its normals still face it.
"""

import dataclasses

import numpy as np
import pytest

from forestcl import Forest
from forestcl.geometry.mesh import (Mesh, bounding_spheres, decode_normals, encode_normals,
                                    face_normals, leaf_cards, same_points, smooth_normals)
from forestcl.model.terrain import Terrain
from forestcl.params import Material
from forestcl.trace.sky import srgb_to_linear
from forestcl.trace.render import Renderer
from forestcl.trace.scene import Camera, Light, Scene, SunLight, soil_map

GREY = (Material(color=(0.8, 0.8, 0.8), ks=0.0),)


def one_object(triangles, normals=None) -> Mesh:
    triangles = np.asarray(triangles, np.float32)
    n = len(triangles)
    return Mesh(triangles, np.zeros(n, np.int32), np.zeros(n, np.int32),
                bounding_spheres(triangles, np.array([0, n])), GREY,
                normals=None if normals is None else encode_normals(normals))


def cylinder(segments: int = 8) -> Mesh:
    """A unit-radius cylinder along y from -2 to 2, its normals radial."""
    theta = 2.0 * np.pi * np.arange(segments + 1) / segments
    rim = np.column_stack([np.cos(theta), np.zeros_like(theta), np.sin(theta)])
    low, high = rim + (0.0, -2.0, 0.0), rim + (0.0, 2.0, 0.0)
    tris = np.concatenate([np.stack([low[:-1], low[1:], high[:-1]], axis=1),
                           np.stack([high[:-1], low[1:], high[1:]], axis=1)])
    radial = tris * (1.0, 0.0, 1.0)
    return one_object(tris, radial)


def cylinder_row(renderer, shading: str, sun_azimuth: float) -> np.ndarray:
    """The red channel across the middle row of the cylinder, seen from +z, lit by the sun
    only (no sky light, no fill), on black."""
    scene = Scene(cylinder(), camera=Camera((0, 0, 6), (0, 0, 0), fov_deg=30),
                  lights=[SunLight.from_angles(0.0, sun_azimuth)], background=(0, 0, 0),
                  width=320, height=240, sky_samples=0, shading=shading)
    return renderer.render(scene)[120, :, 0].astype(int)


def test_normal_codes_round_trip_within_a_few_hundredths_of_a_degree():
    rng = np.random.default_rng(3)
    v = rng.normal(size=(50_000, 3))
    v = np.concatenate([v, np.eye(3), -np.eye(3), [[1, 1, -1e-9], [0, 1e-9, -1]]])
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    back = decode_normals(encode_normals(v))
    angle = np.degrees(np.arccos(np.clip((back * v).sum(axis=1), -1.0, 1.0)))
    assert angle.max() < 0.03
    assert encode_normals(v).dtype == np.uint32


def test_normal_codes_are_the_octahedral_map_rounded_to_16_bits_a_half():
    # The map as Meyer et al. write it, against encode_normals' bit operations: the signs of
    # zeros, the axes, the lower half's fold and its diagonals included.
    rng = np.random.default_rng(8)
    v = rng.normal(size=(20_000, 3)).astype(np.float32)
    v[:3000:3, 0] = -0.0
    v[1:3000:3, 2] = -0.0
    v[2:3000:3] = 0.0
    v[3000:3100, :2] = 0.25
    v = np.concatenate([v, np.eye(3), -np.eye(3), [[-0.0, -0.0, -1.0], [1, -1, -2]]]).astype(np.float32)
    x, y, z = v.T
    l1 = np.maximum(np.abs(x) + np.abs(y) + np.abs(z), np.float32(1e-30))
    px, py = x / l1, y / l1
    sign = lambda p: np.where(p < 0.0, -1.0, 1.0)
    qx = np.where(z < 0.0, (1.0 - np.abs(py)) * sign(px), px)
    qy = np.where(z < 0.0, (1.0 - np.abs(px)) * sign(py), py)
    low, high = (np.rint(np.float64(q) * 32767.0).astype(np.int64) & 0xFFFF for q in (qx, qy))
    assert np.array_equal(encode_normals(v), (low | high << 16).astype(np.uint32))


def test_same_points_numbers_points_by_their_bits():
    rng = np.random.default_rng(9)
    grid = rng.integers(0, 6, size=(5000, 3)).astype(np.float32) - 2.0
    grid[::7, 1] = -0.0 * grid[::7, 1]    # -0 and +0 are two points, as their bits are
    grid[::11, 1] += 0.5                   # the same (x, z) at another height
    number = same_points(grid)
    _, expected = np.unique(grid.view(np.dtype((np.void, 12))).ravel(), return_inverse=True)
    # The same partition: equal numbers exactly where the rows are the same bits.
    pairs = np.unique(np.column_stack([number, expected.ravel()]), axis=0)
    assert len(pairs) == len(np.unique(number)) == len(np.unique(expected))
    assert len(pairs) < len(grid) / 4


@pytest.fixture(scope="module")
def hills():
    terrain = Terrain("hills", bounds=((-20, -20), (20, 20)), seed=4)
    forest = Forest.generate(6, seed=4, terrain=terrain, iterations=60)
    return forest, forest.to_mesh()


def test_terrain_normals_agree_at_every_shared_vertex_across_the_far_field_seam(hills):
    forest, mesh = hills
    ground = mesh.object_ids == forest.n_trees
    points = mesh.triangles[ground].reshape(-1, 3)
    codes = mesh.normals[ground].ravel()
    _, point = np.unique(points.view(np.dtype((np.void, 12))).ravel(), return_inverse=True)
    # Every position has one code, and most positions are shared (a welded surface).
    first = np.full(point.max() + 1, -1, np.int64)
    first[point[::-1]] = np.arange(len(point))[::-1]
    assert (codes == codes[first[point]]).all()
    assert len(first) < len(points) / 4
    # The smooth normals lean from each face's own by no more than the hills' slopes allow,
    # and point up as the faces do.
    n = decode_normals(mesh.normals[ground])
    face = face_normals(mesh.triangles[ground])
    assert (n[..., 1] > 0.3).all()
    assert ((n * face[:, None]).sum(axis=-1) > 0.7).all()
    assert not np.array_equal(n, np.repeat(face[:, None], 3, axis=1))


def test_smooth_normals_average_faces_by_their_angle_at_the_vertex():
    # A ridge: two faces at +-45 degrees meet along x; the ridge's normal is straight up,
    # the outer edges keep their face's normal.
    ridge = np.array([[[0, 0, 0], [0, -1, 1], [1, 0, 0]], [[0, 0, 0], [1, 0, 0], [0, -1, -1]]],
                     np.float32)
    assert (face_normals(ridge)[:, 1] > 0).all()
    n = decode_normals(smooth_normals(ridge))
    for corner in ((0, 0), (0, 2), (1, 0), (1, 1)):        # the ridge, in both faces
        np.testing.assert_allclose(n[corner], (0, 1, 0), atol=1e-4)
    np.testing.assert_allclose(n[0, 1], face_normals(ridge)[0], atol=1e-4)
    np.testing.assert_allclose(n[1, 2], face_normals(ridge)[1], atol=1e-4)


def test_leaf_normals_lean_out_from_the_card_and_agree_where_its_halves_meet():
    rng = np.random.default_rng(5)
    centre = rng.normal(size=(40, 3))
    axes = rng.random((40, 6)) - 0.5
    cards, codes, _ = leaf_cards(centre, axes[:, :3], axes[:, 3:], np.full(40, 0.5))
    codes = codes.reshape(40, 2, 3)
    quads = cards.reshape(40, 2, 3, 3)
    # The shared corners (the diagonal) are the first vertex of both halves and the third of
    # one and the second of the other.
    assert (codes[:, 0, 0] == codes[:, 1, 0]).all()
    assert (codes[:, 0, 2] == codes[:, 1, 1]).all()
    n = decode_normals(codes)
    face = face_normals(quads[:, 0])[:, None, None]
    out = quads - centre[:, None, None]
    assert ((n * face).sum(axis=-1) > 0.7).all()                  # within 45 degrees of the face
    assert (((n - face) * out).sum(axis=-1) > 0).all()              # and leaning outward


def test_smooth_shading_turns_a_faceted_cylinder_into_a_gradient(renderer):
    flat = cylinder_row(renderer, "flat", 160.0)
    smooth = cylinder_row(renderer, "smooth", 160.0)
    inner = np.flatnonzero(smooth > 0)[3:-3]   # away from the silhouettes' partly covered pixels
    # Flat: a few bands of one value with jumps between; smooth: many values, small steps
    # (in linear light, where a step near black is as small as it looks).
    flat_light, smooth_light = srgb_to_linear(flat[inner] / 255), srgb_to_linear(smooth[inner] / 255)
    assert len(np.unique(flat[inner])) <= 6
    assert np.abs(np.diff(flat_light)).max() > 0.08
    assert len(np.unique(smooth[inner])) >= 30
    assert np.abs(np.diff(smooth_light)).max() < 0.03
    # The same surface under the same light: about as bright overall.
    assert abs(smooth_light.mean() - flat_light.mean()) < 0.05


def test_the_terminator_lift_lights_the_facet_that_turns_away_from_the_sun(renderer):
    # The sun from the right and a little behind: the facet at the terminator faces away from
    # it, while the normals at its lit edge still face it. Without the lift its shadow rays
    # start on the flat facet and meet it again, so it stays as dark as flat shading has it.
    flat = cylinder_row(renderer, "flat", 95.0)
    smooth = cylinder_row(renderer, "smooth", 95.0)
    ambient = flat[flat > 0].min()
    lit_flat = (flat > ambient).sum()
    lit_smooth = (smooth > ambient + 2).sum()
    assert lit_smooth >= lit_flat + 5
    # And it fades in: no step into the light as large as a flat facet's.
    step = np.abs(np.diff(srgb_to_linear(smooth[smooth > 0][2:-2] / 255))).max()
    assert step < 0.03


def test_tilted_normals_do_not_let_a_light_through_the_surface(renderer):
    # A wide plane seen from above, its vertex normals leaning 60 degrees toward a light
    # below it: the light stays below, the plane shows only its ambient light.
    plane = np.array([[[-50, 0, -50], [50, 0, 50], [50, 0, -50]],
                      [[-50, 0, -50], [-50, 0, 50], [50, 0, 50]]], np.float32)
    lean = np.array([np.sin(np.radians(60)), np.cos(np.radians(60)), 0.0])
    mesh = one_object(plane, np.broadcast_to(lean, (2, 3, 3)))
    camera = Camera((0, 10, 10), (0, 0, 0), fov_deg=40)
    below = Light(position=(40.0, -1.0, 0.0), intensity=3.0)

    def image(lights):
        return renderer.render(Scene(mesh, camera=camera, lights=lights, width=64, height=48,
                                     sky_samples=0, background=(0, 0, 0)))

    np.testing.assert_array_equal(image([below]), image([]))


def test_flat_and_smooth_are_the_only_shadings():
    with pytest.raises(ValueError, match="shading must be one of smooth, flat"):
        Scene(cylinder(), shading="phong")


def test_the_soil_map_is_bare_at_each_trunk_and_grass_away_from_the_trees():
    forest = Forest.generate(5, bounds=((-20, -20), (20, 20)), seed=6, iterations=80)
    mesh = forest.to_mesh()
    grid, frame = soil_map(mesh)
    assert grid.min() >= 0.0 and grid.max() <= 1.0

    def weight(x, z):
        i = int((x - frame[0]) * frame[2])
        j = int((z - frame[1]) * frame[2])
        inside = 0 <= i < grid.shape[1] and 0 <= j < grid.shape[0]
        return grid[j, i] if inside else 0.0

    for sphere in mesh.spheres[:-1]:
        assert weight(sphere[0], sphere[2]) > 0.9
    assert weight(1e4, 1e4) == 0.0
    # Prototypes placed by instances leave soil where their trees stand too.
    forest = Forest.generate(5, bounds=((-20, -20), (20, 20)), seed=6, iterations=80, prototypes=2)
    grid, frame = soil_map(forest.to_mesh())
    for sphere in forest.to_mesh().flatten().spheres[:-1]:
        assert weight(sphere[0], sphere[2]) > 0.8


def test_the_ground_turns_to_soil_under_the_trees_only(renderer):
    forest = Forest.generate(3, bounds=((-12, -12), (12, 12)), seed=6, iterations=80)
    mesh = forest.to_mesh()
    grass = dataclasses.replace(mesh, materials=tuple(dataclasses.replace(m, soil=0.0)
                                                      for m in mesh.materials))
    camera = Camera((0, 40, 0.01), (0, 0, 0), fov_deg=50)

    def image(m):
        return renderer.render(Scene(m, camera=camera, width=96, height=96, sky_samples=0)).astype(int)

    soil, plain = image(mesh), image(grass)
    changed = (soil != plain).any(axis=-1)
    assert 0.02 < changed.mean() < 0.6
    # Where it changed it is browner: more red for its green.
    ratio = lambda im: im[..., 0] / np.maximum(im[..., 1], 1)
    assert (ratio(soil)[changed] > ratio(plain)[changed]).mean() > 0.9
    # Far from the trees (a corner of the picture, past the crowns) the grass is untouched.
    corners = [changed[:8, :8], changed[:8, -8:], changed[-8:, :8], changed[-8:, -8:]]
    assert min(c.sum() for c in corners) == 0


def white(ka=1.0):
    return Material(color=(1.0, 1.0, 1.0), ka=ka, kd=0.8, ks=0.0)


def box_scene(bounces: int, spp: int = 16) -> Scene:
    """A white floor, a white wall facing +x in the sun (from +x, 30 degrees up), and a roof
    whose shadow falls on the floor by the wall: there the floor sees the sunlit wall and
    a dim sky, not the sun."""
    def quad(a, b, c, d):
        return [[a, b, c], [a, c, d]]
    tris = np.array(quad((-1, 0, -20), (-1, 0, 20), (30, 0, 20), (30, 0, -20))          # floor
                    + quad((0, 0, -20), (0, 12, -20), (0, 12, 20), (0, 0, 20))          # wall
                    + quad((4, 3, -20), (4, 3, 20), (10, 3, 20), (10, 3, -20)), np.float32)  # roof
    n = len(tris)
    mesh = Mesh(tris, np.zeros(n, np.int32), np.zeros(n, np.int32),
                bounding_spheres(tris, np.array([0, n])), (white(),))
    return Scene(mesh, camera=Camera((3, 2, 30), (3, 1, 0), fov_deg=40),
                 lights=[SunLight.from_angles(30.0, 90.0)], background=(0.05, 0.05, 0.05),
                 width=80, height=60, spp=spp, bounces=bounces)


def test_bounces_zero_is_the_sky_light_picture_and_paths_are_deterministic(renderer):
    forest = Forest.generate(3, bounds=((-10, -10), (10, 10)), seed=7, iterations=60)
    plain = renderer.render(Scene(forest, width=64, height=40))
    np.testing.assert_array_equal(renderer.render(Scene(forest, width=64, height=40, bounces=0)),
                                  plain)
    paths = renderer.render(Scene(forest, width=64, height=40, bounces=2, spp=2))
    assert not np.array_equal(paths, plain)
    for settings in ({"work_group_size": 1}, {"compute_units": 1, "work_group_size": 16}):
        again = Renderer(**settings).render(Scene(forest, width=64, height=40, bounces=2, spp=2))
        np.testing.assert_array_equal(again, paths)


def test_a_bounce_brings_the_sunlit_walls_light_under_the_roof(renderer):
    light = [srgb_to_linear(renderer.render(box_scene(k)) / 255.0).mean(axis=-1) for k in (0, 1)]
    # The floor in the roof's shadow and the roof's underside: dark without bounces (the dim
    # sky's light), lit by the wall with one.
    brightened = (light[0] < 0.02) & (light[1] > 0.05)
    assert brightened.mean() > 0.05
    assert light[1].mean() > 1.2 * light[0].mean()


def test_on_open_ground_one_bounce_averages_to_the_sky_light(renderer):
    # Nothing but a floor under the sky and no sun: a bounce that escapes sees the sky, whose
    # cosine-weighted mean is what the sky light gives, so the two agree on average.
    tris = np.array([[(-500, 0, -500), (-500, 0, 500), (500, 0, 500)],
                     [(-500, 0, -500), (500, 0, 500), (500, 0, -500)]], np.float32)
    mesh = Mesh(tris, np.zeros(2, np.int32), np.zeros(2, np.int32),
                bounding_spheres(tris, np.array([0, 2])), (white(0.8),))

    def mean(bounces):
        scene = Scene(mesh, camera=Camera((0, 5, 0), (0, 0, 0.01), fov_deg=60),
                      lights=[SunLight.from_angles(40.0, 200.0, intensity=0.0)], sky="daylight",
                      width=64, height=64, spp=8, sky_samples=4, bounces=bounces)
        return srgb_to_linear(renderer.render(scene) / 255.0).mean()

    assert mean(1) == pytest.approx(mean(0), rel=0.03)


def test_bounces_are_checked():
    with pytest.raises(ValueError, match="bounces"):
        box_scene(9)


def test_unit_and_cross_columns_agree_with_numpy():
    from forestcl.geometry.mesh import cross_columns, cross_rows, unit_columns, unit_rows
    rng = np.random.default_rng(3)
    v = rng.normal(size=(3, 1000)) * np.exp(rng.normal(size=1000) * 4)
    v[:, :3] = [[0.0, -1e-14, 0.0], [0.0, -1e-14, -0.0], [0.0, -1e-14, -0.0]]   # no direction
    unit, ok = unit_columns(v)
    length = np.linalg.norm(v, axis=0)
    assert (ok == (length > 1e-12)).all() and not ok[:3].any()
    np.testing.assert_allclose(unit[:, ok], v[:, ok] / length[ok], rtol=1e-15, atol=0)
    assert (unit[:, ~ok] == 0.0).all() and not np.signbit(unit[:, ~ok]).any()   # +0, not -0
    rows, ok_rows = unit_rows(v.T)
    assert np.array_equal(rows, unit.T) and np.array_equal(ok_rows, ok)
    w = rng.normal(size=(3, 1000))
    np.testing.assert_allclose(cross_columns(v, w), np.cross(v.T, w.T).T, rtol=1e-12, atol=1e-12 * length.max())
    assert np.array_equal(cross_rows(v.T, w.T), cross_columns(v, w).T)
    np.testing.assert_array_equal(cross_columns(np.array([0.0, 1.0, 0.0]), w), np.cross([0.0, 1.0, 0.0], w.T).T)
