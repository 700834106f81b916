"""Leaf outlines: cut out of leaf cards by the kernels for every kind of ray, on every accel and
builder and device, where the host's outline image says, and the new parameters' checks."""

import numpy as np
import pytest

from forestcl import Forest, Mesh, Renderer, Scene
from forestcl.geometry.instances import InstancedMesh
from forestcl.geometry.leaves import leaf_point
from forestcl.geometry.mesh import CARD_CORNERS, CARD_UVS, flat_normals
from forestcl.params import LEAF_SHAPES, Material, TreeParams
from forestcl.trace import device as devices
from forestcl.trace.device import all_devices
from forestcl.trace.scene import Camera, SunLight

LEAF = Material(color=(0.3, 0.55, 0.2), translucency=0.5, outline="ovate")
WALL = Material(color=(0.6, 0.5, 0.4))
# Card coordinates on the ovate leaf's blade and off it, in a corner of its card.
ON_LEAF, OFF_LEAF = (0.5, 0.45), (0.06, 0.94)
SETTINGS = [{"accel": a, "build": b} for a in ("bvh", "flat") for b in ("sah", "ploc")] + \
           [{"accel": "spheres"}]


def card(centre=(0.0, 0.0, 0.0), width=0.5, uvs=CARD_UVS) -> tuple[np.ndarray, np.ndarray]:
    """A card facing +z, 1 long along y, `width` wide along x, and its uvs."""
    corners = np.asarray(centre) + CARD_CORNERS[..., :1] * (0.5 * width, 0, 0) \
        + CARD_CORNERS[..., 1:] * (0, 0.5, 0)
    return corners.astype(np.float32), np.asarray(uvs, np.float32)


def card_point(uv, centre=(0.0, 0.0, 0.0), width=0.5) -> np.ndarray:
    return np.asarray(centre) + ((uv[0] - 0.5) * width, uv[1] - 0.5, 0.0)


def wall_scene(leaf=LEAF) -> Mesh:
    """A leaf card at z = 0 and a wall behind it at z = -1."""
    leaf_tris, leaf_uvs = card()
    wall = np.float32([[[-5, -5, -1], [5, -5, -1], [5, 5, -1]], [[-5, -5, -1], [5, 5, -1], [-5, 5, -1]]])
    tris = np.concatenate([leaf_tris, wall])
    uvs = np.concatenate([leaf_uvs, np.zeros((2, 3, 2), np.float32)])
    return Mesh(tris, np.int32([0, 0, 1, 1]), np.int32([0, 0, 1, 1]),
                np.float32([[0, 0, 0, 1], [0, 0, -1, 8]]), (leaf, WALL), normals=flat_normals(tris),
                uvs=uvs)


def rays_at(*points):
    origins = np.float32([card_point(p) + (0, 0, 5) for p in points])
    return origins, np.tile(np.float32([0, 0, -1]), (len(points), 1))


@pytest.mark.parametrize("settings", SETTINGS, ids=lambda s: "-".join(s.values()))
def test_a_ray_through_the_cut_out_passes_and_one_on_the_leaf_hits(settings):
    r = Renderer(**settings)
    prepared = r.prepare(wall_scene())
    o, d = rays_at(ON_LEAF, OFF_LEAF)
    t, prim = prepared.intersect(o, d)
    np.testing.assert_allclose(t, [5.0, 6.0], rtol=1e-6)
    assert prim[0] in (0, 1) and prim[1] in (2, 3)
    # An any-hit query agrees: the leaf blocks a ray that stops short of the wall, the cut-out not.
    assert prepared.occluded(o, d, 5.5).tolist() == [True, False]
    # A solid card stops both.
    solid = r.prepare(wall_scene(Material(color=LEAF.color)))
    np.testing.assert_allclose(solid.intersect(o, d)[0], [5.0, 5.0], rtol=1e-6)
    assert solid.occluded(o, d, 5.5).tolist() == [True, True]


@pytest.mark.parametrize("accel", ["bvh", "flat", "spheres"])
def test_instances_cut_their_cards_as_placed(accel):
    """A card prototype turned and moved by its instance: the outline goes with it."""
    mesh = wall_scene()
    leaf = Mesh(mesh.triangles[:2], mesh.material_ids[:2], np.zeros(2, np.int32), mesh.spheres[:1],
                mesh.materials, normals=mesh.normals[:2], uvs=mesh.uvs[:2])
    wall = Mesh(mesh.triangles[2:], mesh.material_ids[2:], np.zeros(2, np.int32), mesh.spheres[1:],
                mesh.materials, normals=mesh.normals[2:])
    # Instance 0 turns the card a half turn about y and moves it 3 along x; instance 1 is the wall.
    turn = np.float32([[[-1, 0, 0, 3], [0, 1, 0, 0], [0, 0, -1, 0]], np.eye(3, 4)])
    scene = InstancedMesh([leaf, wall], [0, 1], turn, mesh.materials)
    # The turn mirrors u: the card's uv (u, v) is at x = 3 - (u - 0.5) * width.
    o = np.float32([[3 - (u - 0.5) * 0.5, v - 0.5, 5] for u, v in (ON_LEAF, OFF_LEAF)])
    d = np.float32([[0, 0, -1]] * 2)
    prepared = Renderer(accel=accel).prepare(scene)
    t, instance, prim = prepared.intersect_instances(o, d)
    np.testing.assert_allclose(t, [5.0, 6.0], rtol=1e-6)
    assert instance.tolist() == [0, 1]
    assert prepared.occluded(o, d, 5.5).tolist() == [True, False]


def ground_scene(card_uvs) -> Mesh:
    """Ground at y = 0 (no colour noise) and over it, at y = 1, a large horizontal card whose
    corners carry `card_uvs`."""
    ground = np.float32([[[-20, 0, -20], [20, 0, 20], [20, 0, -20]], [[-20, 0, -20], [-20, 0, 20], [20, 0, 20]]])
    leaf = np.float32([[[-2, 1, 2], [2, 1, 2], [2, 1, -2]], [[-2, 1, 2], [2, 1, -2], [-2, 1, -2]]])
    tris = np.concatenate([ground, leaf])
    uvs = np.concatenate([np.zeros((2, 3, 2), np.float32), np.broadcast_to(card_uvs, (2, 3, 2))])
    grass = Material(color=(0.4, 0.5, 0.3), ka=0.3, kd=0.7, ks=0.0)
    return Mesh(tris, np.int32([0, 0, 1, 1]), np.int32([1, 1, 0, 0]),
                np.float32([[0, 1, 0, 3], [0, 0, 0, 29]]), (grass, LEAF), normals=flat_normals(tris),
                uvs=uvs)


def pictures(mesh, renderer):
    """The scene under a low sun, seen from under the card's edge: shadow rays, sky rays and
    bounces (and camera rays through the card)."""
    camera = Camera((0, 3, 6), (0, 0, -1))
    sun = SunLight.from_angles(50, 30)
    return [renderer.render(Scene(mesh, camera=camera, lights=[sun], width=48, height=32, **look))
            for look in (dict(sky_samples=0), dict(sky_samples=16), dict(bounces=2, sky_samples=4))]


def test_shadow_sky_and_bounce_rays_see_the_cut_out_as_the_camera_does(renderer):
    """A card whose corners all lie off its leaf is no card at all, for every ray; one whose
    corners all lie on the blade is a solid card."""
    bare = ground_scene(CARD_UVS)
    bare = Mesh(bare.triangles[:2], bare.material_ids[:2], np.zeros(2, np.int32), bare.spheres[1:],
                bare.materials, normals=bare.normals[:2], uvs=bare.uvs[:2])
    off = np.float32([[0.02, 0.96], [0.04, 0.96], [0.04, 0.98]])
    on = np.float32([[0.45, 0.4], [0.55, 0.4], [0.55, 0.5]])
    for a, b in zip(pictures(ground_scene(off), renderer), pictures(bare, renderer)):
        np.testing.assert_array_equal(a, b)
    assert (pictures(ground_scene_solid(off), renderer)[0] != pictures(bare, renderer)[0]).any()
    # A card on the blade throws its shadow and hides the sky as a solid card does.
    leafy, solid = pictures(ground_scene(on), renderer)[:2], pictures(ground_scene_solid(on), renderer)[:2]
    seen = [(a != b).any(axis=2) for a, b in zip(leafy, pictures(bare, renderer)[:2])]
    assert all(m.mean() > 0.05 for m in seen)
    for a, b, m in zip(leafy, solid, seen):
        # The pixels the card changes are the same ones (its own colour aside, a leaf's).
        np.testing.assert_array_equal((a != b).any(axis=2) & ~m, False)


def ground_scene_solid(card_uvs) -> Mesh:
    mesh = ground_scene(card_uvs)
    return Mesh(mesh.triangles, mesh.material_ids, mesh.object_ids, mesh.spheres,
                (mesh.materials[0], Material(color=LEAF.color, translucency=0.5)),
                normals=mesh.normals, uvs=mesh.uvs)


def test_a_sun_behind_the_cut_out_lights_the_ground_under_it(renderer):
    """Straight down through a card of needles: the ground under a gap is as lit as open ground,
    under a needle it is in shadow."""
    needles = Material(color=(0.2, 0.4, 0.2), outline="needles")
    grass = Material(color=(0.4, 0.5, 0.3), ka=0.3, kd=0.7, ks=0.0)
    mesh = ground_scene(CARD_UVS)
    mesh = Mesh(mesh.triangles, mesh.material_ids, mesh.object_ids, mesh.spheres, (grass, needles),
                normals=mesh.normals, uvs=mesh.uvs)
    prepared = renderer.prepare(mesh)
    # Points on the ground under card coordinates (u, v): x = 4u - 2, z = 2 - 4v.
    uv = np.stack(np.meshgrid(np.linspace(0.02, 0.98, 40), np.linspace(0.02, 0.98, 40)), -1).reshape(-1, 2)
    margin, _ = leaf_point("needles", 1, uv[:, 0], uv[:, 1])
    ground = np.column_stack([4 * uv[:, 0] - 2, np.full(len(uv), 1e-3), 2 - 4 * uv[:, 1]]).astype(np.float32)
    up = np.tile(np.float32([0, 1, 0]), (len(uv), 1))
    blocked = prepared.occluded(ground, up, 10.0)
    clear = np.abs(margin) > 0.02      # a few texels from the outline's edge
    assert (blocked[clear] == (margin[clear] > 0)).all()
    assert 0.02 < blocked.mean() < 0.6


def test_the_outline_image_is_the_outline():
    """The image the kernels cut by: a texel is covered where the outline holds its centre,
    away from the edges (where coverage ramps over a texel)."""
    from forestcl.geometry.leaves import OUTLINE_SIZE, outline_image
    centres = (np.arange(OUTLINE_SIZE, dtype=np.float32) + 0.5) / OUTLINE_SIZE
    u, v = np.meshgrid(centres, centres)
    for shape in LEAF_SHAPES[1:]:
        for leaves in (1, 2, 5, 8, 9, 48, 64):
            coverage = outline_image(shape, leaves)[..., 0]
            margin, _ = leaf_point(shape, leaves, u, v)
            clear = (coverage < 64) | (coverage > 191)
            assert clear.mean() > 0.8, (shape, leaves)
            assert ((coverage > 127) == (margin > 0))[clear].all(), (shape, leaves)
            assert 0.05 < (coverage > 127).mean() < 0.8, (shape, leaves)


@pytest.mark.parametrize("where", [f"{i}:{j}" for i, j, d in all_devices()
                                   if "Oclgrind" not in d.platform.name and devices.compiles(d)])
def test_every_device_cuts_a_card_where_its_image_says(where):
    """Rays straight through a card at texel centres: a hit where the image's coverage is
    over half, a miss where under, for every shape and spray, on every device."""
    from forestcl.geometry.leaves import OUTLINE_SIZE, outline_image
    r = Renderer(device=where)
    rng = np.random.default_rng(5)
    for shape in LEAF_SHAPES[1:]:
        for leaves in (1, 5, 8, 48):
            material = Material(color=LEAF.color, outline=shape, leaves_per_card=leaves)
            prepared = r.prepare(wall_scene(material))
            coverage = outline_image(shape, leaves)[..., 0]
            j, i = rng.integers(0, OUTLINE_SIZE, (2, 4000))
            uv = (np.column_stack([i, j]) + 0.5) / OUTLINE_SIZE
            o, d = rays_at(*uv)
            t, _ = prepared.intersect(o, d)
            on = coverage[j, i] > 127
            assert ((t < 5.5) == on).all(), (where, shape, leaves)
            assert 0.05 < on.mean() < 0.8


def test_every_preset_with_leaves_cuts_an_outline_and_a_forest_renders_the_same_bytes_each_time():
    forest = Forest.generate(2, bounds=((-8, -8), (8, 8)), seed=3, iterations=60,
                             preset={"oak": 1, "spruce": 1})
    mesh = forest.to_mesh()
    assert {m.outline for m in mesh.materials} >= {"lobed", "needles"}
    camera = Camera((0, 3, 12), (0, 3, 0))
    scene = Scene(mesh, camera=camera, width=64, height=48, sky_samples=4, bounces=1)
    reference = Renderer().render(scene)
    for settings in ({"work_group_size": 1}, {"work_group_size": 13}, {"compute_units": 1},
                     {"accel": "spheres"}, {"build": "sah"}):
        np.testing.assert_array_equal(reference, Renderer(**settings).render(scene), err_msg=str(settings))


@pytest.mark.parametrize("change, message", [
    ({"leaf_shape": "round"}, r"leaf_shape must be one of card, ovate, lobed, serrate, palmate, needles"),
    ({"leaf_shape": 3}, r"leaf_shape must be one of"),
    ({"leaves_per_card": 0}, r"leaves_per_card must be an integer in \[1, 64\]"),
    ({"leaves_per_card": 65}, r"leaves_per_card must be an integer in \[1, 64\]"),
    ({"leaves_per_card": 2.5}, r"leaves_per_card must be an integer in \[1, 64\]"),
])
def test_bad_leaf_parameters_are_named_with_their_range(change, message):
    with pytest.raises(ValueError, match=message):
        TreeParams().replace(**change)
    name = "outline" if "leaf_shape" in change else "leaves_per_card"
    with pytest.raises(ValueError, match=name):
        Material(**{name: next(iter(change.values()))})


def test_a_leaf_is_paler_along_its_midrib_and_on_its_underside(renderer):
    """One ovate card facing +z, seen and lit from the front and then from behind (no other
    light): the midrib is paler than the blade beside it, the underside paler than the top."""
    from forestcl.trace.scene import Light
    leaf = Material(color=(0.3, 0.55, 0.2), ka=0.3, kd=0.7, ks=0.0, outline="ovate")
    tris, uvs = card(width=1.0)
    mesh = Mesh(tris, np.zeros(2, np.int32), np.zeros(2, np.int32), np.float32([[0, 0, 0, 1]]),
                (leaf,), normals=flat_normals(tris), uvs=uvs)
    sides = []
    for z in (3.0, -3.0):
        scene = Scene(mesh, camera=Camera((0, 0, z), (0, 0, 0), fov_deg=25), lights=[Light((0, 0, 2 * z))],
                      width=64, height=64, background=(0, 0, 0), sky_samples=0, shading="flat")
        sides.append(renderer.render(scene).astype(float))
    front, back = sides
    row = front[32]                          # across the blade, half way up the card
    leafy = np.flatnonzero(row.sum(axis=1) > 0)
    middle = leafy[len(leafy) // 2 - 1:len(leafy) // 2 + 1]
    assert row[middle].sum() > 1.15 * row[leafy[len(leafy) // 4]].sum()
    on = (front.sum(axis=2) > 0) & (back[:, ::-1].sum(axis=2) > 0)   # the same points of the leaf
    assert on.mean() > 0.1
    top, under = front[on].mean(axis=0), back[:, ::-1][on].mean(axis=0)
    assert under.sum() > 1.15 * top.sum()
    assert (under.max() - under.min()) / under.sum() < (top.max() - top.min()) / top.sum()   # greyer
