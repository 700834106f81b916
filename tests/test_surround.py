"""The land round the forest: `surround="forest"` stands trees and a canopy past the bounds, by
the planted forest's density, mix and rules, and leaves the planted forest as it was."""

import subprocess
import sys

import numpy as np
import pytest

from forestcl import GROUND, Camera, Forest, Renderer, Scene, Terrain, exclusion_radius
from forestcl.app.flags import SettingError
from forestcl.app.recipe import Recipe
from forestcl.geometry.mesh import decode_normals, joined, smooth_normals
from forestcl.model.placement import poisson_disk
from forestcl.model.surround import (CANOPY_ROUGHNESS, CANOPY_SHARE, TREE_REACH, _distance_past,
                                     _split)
from forestcl.trace.scene import soil_map

BOUNDS = ((-40.0, -40.0), (40.0, 40.0))


def hills(seed=2):
    return Terrain("hills", bounds=BOUNDS, seed=seed)


def grown(surround, terrain=None, n=14, **kwargs):
    return Forest.generate(n, terrain=hills() if terrain is None else terrain, seed=4,
                           iterations=12, surround=surround, **kwargs)


@pytest.fixture(scope="module")
def renderer():
    return Renderer()


@pytest.fixture(scope="module")
def pair():
    return grown("open"), grown("forest")


def test_the_planted_forest_is_the_same_with_either_surround(pair):
    open_, wooded = pair
    for a, b in ((open_.positions, wooded.positions), (open_.keys, wooded.keys),
                 (open_.species_of_tree, wooded.species_of_tree)):
        assert a.tobytes() == b.tobytes()
    planted, surrounded = open_.to_mesh(), wooded.to_mesh()
    kept = surrounded.planted
    for name in ("triangles", "material_ids", "object_ids", "spheres", "normals", "uvs"):
        assert getattr(planted, name).tobytes() == getattr(kept, name).tobytes(), name
    # The planted trees stand first, where they were; the ground is the last instance.
    assert (surrounded.prototype_ids[:wooded.n_trees] == np.arange(wooded.n_trees)).all()
    assert np.array_equal(surrounded.transforms[:wooded.n_trees], np.broadcast_to(np.eye(3, 4), (14, 3, 4)))
    ground = surrounded.prototypes[surrounded.prototype_ids[-1]]
    assert ground.triangles.tobytes() == planted.triangles[planted.object_ranges()[-2]:].tobytes()
    # Cameras frame, and the soil map covers, the planted trees alone.
    assert Camera.framing(planted, view="ground") == Camera.framing(surrounded, view="ground")
    for a, b in zip(soil_map(planted), soil_map(surrounded)):
        assert a.tobytes() == b.tobytes()


def test_a_unique_forests_prototypes_lie_end_to_end(pair):
    """The canopy is laid in the room the planted mesh leaves after its arrays, and comes after
    the ground: every prototype's arrays lie end to end in the planted mesh's memory, so the
    arrays the kernels read are the mesh's own, not joined copies."""
    _, wooded = pair
    mesh = wooded.to_mesh()
    canopy = wooded.n_trees + len(wooded.surround.positions)     # its instance, after the trees'
    assert mesh.prototype_ids[canopy] == len(mesh.prototypes) - 1
    for name, dtype in (("triangles", np.float32), ("material_ids", np.int32),
                        ("normals", np.uint32), ("uvs", np.float32)):
        parts = [getattr(p, name) for p in mesh.prototypes]
        whole = joined(parts, dtype)
        assert whole.tobytes() == np.concatenate(parts).tobytes(), name
        assert np.shares_memory(whole, getattr(mesh.planted, name)), name
        # Out of order they are joined into a copy.
        turned = joined(parts[::-1], dtype)
        assert turned.tobytes() == np.concatenate(parts[::-1]).tobytes()
        assert not np.shares_memory(turned, whole)


def test_forest_stands_past_the_bounds_and_changes_only_the_land_there(pair, renderer):
    open_, wooded = pair
    s = wooded.surround
    assert len(s.positions) > 2 * open_.n_trees and len(s.canopy) > 100
    past = _distance_past(BOUNDS, s.positions[:, 0], s.positions[:, 2])
    assert (past > 0).all() and past.max() < s.reach
    # Rays straight down: inside the bounds they meet the same surface either way; outside,
    # over the trees' sites and over the canopy, higher up with forest.
    rng = np.random.default_rng(0)
    inside = np.column_stack([rng.uniform(-39, 39, 400), rng.uniform(-39, 39, 400)])
    sites = s.positions[:400, [0, 2]]
    canopy = s.canopy.mean(axis=1)[s.canopy_lift.min(axis=1) > 0.5][:400][:, [0, 2]]
    heights = {}
    for name, forest in (("open", open_), ("forest", wooded)):
        accel = renderer.prepare(forest.to_mesh())
        for where, xz in (("inside", inside), ("sites", sites), ("canopy", canopy)):
            origins = np.column_stack([xz[:, 0], np.full(len(xz), 500.0), xz[:, 1]]).astype(np.float32)
            down = np.tile(np.float32([0, -1, 0]), (len(xz), 1))
            t, _ = accel.intersect(origins, down)
            heights[name, where] = 500.0 - t
    assert np.array_equal(heights["open", "inside"], heights["forest", "inside"])
    for where in ("sites", "canopy"):
        rise = heights["forest", where] - heights["open", where]
        assert (rise >= -1e-3).all() and np.median(rise) > 2.0, where


def test_the_trees_round_the_forest_stand_as_densely_and_by_the_same_rules():
    land = Terrain("mountains", bounds=((-150, -150), (150, 150)), seed=3)
    forest = Forest.generate(300, terrain=land, seed=3, iterations=0, prototypes=16, surround=None)
    s = forest.surround
    assert s is not None          # None: forest on land with relief
    height, slope, material = land.far_surface(s.positions[:, 0], s.positions[:, 2])
    assert (material == GROUND).all()
    assert (land.below_tree_line(height) > 0).all()
    # Trees per unit of land that takes them, inside and out, agree (within sampling noise).
    g = np.linspace(-150, 150, 201)
    gx, gz = (a.ravel() for a in np.meshgrid(g, g))
    inside = land.tree_cover(gx, gz).mean() * 300 * 300
    reach = s.reach
    h = np.linspace(-150 - reach, 150 + reach, 401)
    ox, oz = (a.ravel() for a in np.meshgrid(h, h))
    fh, _, fm = land.far_surface(ox, oz)
    ok = (fm == GROUND) & (_distance_past(land.bounds, ox, oz) < reach)
    outside = (ok * land.below_tree_line(np.nan_to_num(fh))).mean() * (300 + 2 * reach) ** 2
    assert len(s.positions) / outside == pytest.approx(forest.n_trees / inside, rel=0.2)
    # Species by height as in the planted forest: birch low, spruce high.
    names = [sp.name for sp in forest.mix.species]
    spruce = s.species == names.index("spruce")
    assert np.median(height[spruce]) > np.median(height[~spruce])
    # The planted trees keep the planted spacing from those round them.
    near = np.hypot(s.positions[:, None, 0] - forest.positions[None, :, 0],
                    s.positions[:, None, 2] - forest.positions[None, :, 2])
    assert near.min() >= exclusion_radius(300, land.bounds) - 1e-9
    # The canopy comes down to the ground where trees may not grow and at the trees' end.
    corners = s.canopy.reshape(-1, 3)
    lift = s.canopy_lift.reshape(-1)
    at_end = np.isclose(_distance_past(land.bounds, corners[:, 0], corners[:, 2]), reach)
    assert (lift[at_end] == 0).all()
    assert (lift[land.below_tree_line(corners[:, 1]) == 0] == 0).all()


def test_the_surround_is_the_same_bytes_every_time(renderer):
    a, b = grown("forest"), grown("forest")
    for name in ("positions", "species", "uniforms", "canopy", "canopy_lift", "canopy_species"):
        assert getattr(a.surround, name).tobytes() == getattr(b.surround, name).tobytes(), name
    ma, mb = a.to_mesh(), b.to_mesh()
    assert ma.transforms.tobytes() == mb.transforms.tobytes()
    assert ma.prototype_ids.tobytes() == mb.prototype_ids.tobytes()
    for name in ("triangles", "normals", "material_ids"):        # the canopy, its crowns included
        assert getattr(ma.prototypes[-1], name).tobytes() == \
            getattr(mb.prototypes[-1], name).tobytes()
    other = Forest.generate(14, terrain=hills(), seed=5, iterations=0, surround="forest")
    assert not np.array_equal(other.surround.positions[:50], a.surround.positions[:50])


def test_unique_and_instanced_forests_both_lend_their_trees():
    unique = grown("forest")
    instanced = grown("forest", prototypes=4)
    for forest in (unique, instanced):
        mesh = forest.to_mesh()
        n, s = forest.n_trees, len(forest.surround.positions)
        assert mesh.n_instances == n + s + 2
        round_ids = mesh.prototype_ids[n:n + s]
        # Trees round the forest are instances of planted trees' meshes (no new growth).
        assert round_ids.max() < len(mesh.prototypes) - 2
        assert len(mesh.prototypes) == (n if not forest.instanced else 4) + 2
    # A lent unique tree stands on its new site: its trunk's foot at the site.
    mesh = unique.to_mesh()
    k = unique.n_trees
    proto = mesh.prototypes[mesh.prototype_ids[k]]
    foot = proto.triangles.reshape(-1, 3)
    m = mesh.transforms[k].astype(np.float64)
    world = foot @ m[:, :3].T + m[:, 3]
    lowest = world[np.argmin(world[:, 1])]
    assert np.hypot(*(lowest[[0, 2]] - unique.surround.positions[0, [0, 2]])) < 3.0


def test_flat_ground_stays_open_unless_asked():
    plain = Forest.generate(5, seed=1, iterations=0, surround=None)
    assert plain.surround is None and not hasattr(plain.to_mesh(), "planted")
    assert Forest.generate(5, terrain=hills(), seed=1, iterations=0).surround is None   # Python: open
    wooded = Forest.generate(5, seed=1, iterations=0, surround="forest")
    assert len(wooded.surround.positions) > 0
    assert np.allclose(wooded.surround.positions[:, 1], 0.0)
    assert Recipe.from_dict({"terrain": "hills"}).make_forest(iterations=0).surround is not None
    assert Recipe.from_dict({"terrain": "hills", "surround": "open"}).make_forest(iterations=0).surround is None


def test_the_far_surface_is_the_drawn_far_field():
    land = hills()
    far, _ = land.far_field()
    middle = far.mean(axis=1)
    height, _, material = land.far_surface(middle[:, 0], middle[:, 2])
    assert np.allclose(height, middle[:, 1], atol=1e-6)
    assert (material >= 0).all()
    assert (land.far_surface(np.zeros(3), np.zeros(3))[2] == -1).all()    # inside: none


def test_poisson_disk_keeps_new_points_from_existing_ones():
    rng = np.random.default_rng(1)
    existing = poisson_disk(50, ((0, 0), (100, 100)), 5.0, rng)
    new = poisson_disk(100, ((0, 0), (100, 100)), 5.0, rng, existing=existing)
    assert len(new) == 100
    both = np.concatenate([existing, new])
    d = np.hypot(*(both[:, None] - both[None]).transpose(2, 0, 1)) + np.eye(150) * 1e9
    assert d.min() >= 5.0


def test_a_bad_surround_is_named_with_the_allowed_values():
    with pytest.raises(ValueError, match=r"surround must be one of forest, open, got 'woods'"):
        Forest.generate(3, iterations=0, surround="woods")
    with pytest.raises(SettingError, match=r"--surround: invalid choice: 'woods' \(choose from 'forest', 'open'\)"):
        Recipe.from_dict({"surround": "woods"})
    run = subprocess.run([sys.executable, "-m", "forestcl", "render", "--surround", "woods", "-o", "x.png"],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        "forestcl: error: argument --surround: invalid choice: 'woods' (choose from 'forest', 'open')"]


def test_a_surrounded_picture_is_the_same_bytes_for_every_work_group_size(pair):
    open_, wooded = pair
    mesh = wooded.to_mesh()
    camera = Camera((60.0, 30.0, 90.0), (0.0, 5.0, 0.0), fov_deg=60.0)
    pictures = []
    for size in (8, 64):
        renderer = Renderer(work_group_size=size)
        pictures.append(renderer.render(Scene(mesh, camera=camera, width=64, height=36, sky="daylight")))
    assert pictures[0].tobytes() == pictures[1].tobytes()
    bare = Renderer().render(Scene(open_.to_mesh(), camera=camera, width=64, height=36, sky="daylight"))
    assert not np.array_equal(bare, pictures[0])


@pytest.mark.parametrize("prototypes", [None, 3])
def test_ground_cover_and_the_surround_together(prototypes):
    """Both on: the planted forest and its cover are as with the cover alone, the trees and the
    canopy round them stand before the cover's plants, and the soil map is the planted trees'."""
    alone = grown("open", ground_cover=1.0, prototypes=prototypes).to_mesh()
    both = grown("forest", ground_cover=1.0, prototypes=prototypes).to_mesh()
    assert both.planted is not None
    planted = both.planted
    assert planted.ground_objects == alone.ground_objects > 1
    assert np.array_equal(planted.prototype_ids, alone.prototype_ids)
    assert planted.transforms.tobytes() == alone.transforms.tobytes()
    # The cover's plants and the ground are the last instances, as many as planted.
    assert both.ground_objects == alone.ground_objects
    tail = slice(len(both.prototype_ids) - both.ground_objects, None)
    assert both.transforms[tail].tobytes() == alone.transforms[-alone.ground_objects:].tobytes()
    assert len(both.prototype_ids) > len(alone.prototype_ids) + 1      # trees and a canopy more
    grid, frame = soil_map(both)
    grid_alone, frame_alone = soil_map(alone)
    assert grid.tobytes() == grid_alone.tobytes() and frame.tobytes() == frame_alone.tobytes()


def test_the_trees_end_a_few_tree_heights_past_the_bounds_whatever_their_size():
    """The trees round the forest are its first rows, not a share of its size: on 2,000 units as
    on 80 they end at TREE_REACH (to the far field's next ring) and the canopy takes over."""
    small = grown("forest").surround
    land = Terrain("hills", bounds=((-1000, -1000), (1000, 1000)), seed=4, resolution=128)
    large = Forest.generate(200, terrain=land, seed=4, iterations=0, surround="forest").surround
    for s in (small, large):
        assert TREE_REACH <= s.reach < 1.5 * TREE_REACH
        past = _distance_past(((-1000, -1000), (1000, 1000)) if s is large else BOUNDS,
                              s.canopy[:, :, 0], s.canopy[:, :, 2])
        assert past.min() >= s.reach - 1e-9
    assert large.reach <= 1.5 * TREE_REACH < 0.1 * 2000


def test_the_canopy_is_split_without_cracks():
    """Two triangles on a shared edge, split, make the edge's points to the same bits, whichever
    way round each has its corners: every inner edge of the split is two triangles'."""
    rng = np.random.default_rng(3)
    grid = np.stack(np.meshgrid(np.arange(4.0), np.arange(4.0)), -1)
    points = np.concatenate([grid, rng.uniform(0, 9, (4, 4, 1))], -1)[..., [0, 2, 1]] * 7.3
    a, b, c, d = points[:-1, :-1], points[:-1, 1:], points[1:, :-1], points[1:, 1:]
    triangles = np.concatenate([np.stack([a, d, b], -2), np.stack([a, c, d], -2)]).reshape(-1, 3, 3)
    triangles = np.stack([np.roll(t, rng.integers(3), axis=0) for t in triangles])   # any start
    values = rng.uniform(size=(len(triangles), 3))
    small, small_values = _split(triangles, values, 3)
    assert small.shape == (9 * len(triangles), 3, 3) and small_values.shape == (len(small), 3)
    edges = {}
    for t, v in zip(small, small_values):
        for i in range(3):
            p, q = t[i].tobytes(), t[(i + 1) % 3].tobytes()
            edges.setdefault(frozenset((p, q)), []).append((v[i], v[(i + 1) % 3]))
    counts = np.array([len(e) for e in edges.values()])
    assert set(counts) == {1, 2}
    assert (counts == 1).sum() == 3 * 4 * 3            # the outer edges only, each in thirds
    # The same winding as the triangle each came from (up, like the far field's).
    up = np.cross(small[:, 1] - small[:, 0], small[:, 2] - small[:, 0])[:, 1]
    parent = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])[:, 1]
    assert (np.sign(up) == np.repeat(np.sign(parent), 9)).all()


def test_the_canopy_rises_in_crowns_and_stays_off_rock_and_snow(pair):
    """Its top is no flat sheet: between crowns it sinks to CANOPY_ROUGHNESS below the mean,
    at a crown's top it rises as far above, corner by corner, the same height for every
    triangle round a corner; and it lies flat on the ground on rock and snow."""
    _, wooded = pair
    s = wooded.surround
    mesh = wooded.to_mesh()
    canopy = mesh.prototypes[-1].triangles.astype(np.float64)
    lo, hi = mesh.prototype_boxes()
    height = CANOPY_SHARE * float(np.mean((hi - lo)[:wooded.n_trees, 1]))
    full = s.canopy_lift == 1.0
    rise = (canopy[:, :, 1] - s.canopy[:, :, 1])[full] / height
    assert rise.min() >= 1.0 - CANOPY_ROUGHNESS - 1e-3 and rise.max() <= 1.0 + CANOPY_ROUGHNESS + 1e-3
    assert np.percentile(rise, 10) < 0.85 and np.percentile(rise, 90) > 1.15
    # Every triangle round a corner gives it the same height and the same normal, leaning off
    # the smooth one.
    normals = mesh.prototypes[-1].normals
    corner = {}
    for key, y, code in zip(map(bytes, canopy[:, :, [0, 2]].astype(np.float32).reshape(-1, 2)),
                            canopy[:, :, 1].ravel(), normals.ravel()):
        assert corner.setdefault(key, (y, code)) == (y, code)
    smooth = smooth_normals(mesh.prototypes[-1].triangles)
    assert (normals != smooth).mean() > 0.9
    assert np.percentile(np.degrees(np.arccos(np.clip(np.sum(
        decode_normals(normals) * decode_normals(smooth), axis=-1), -1, 1))), 50) > 5.0
    mountains = Terrain("mountains", bounds=((-150, -150), (150, 150)), seed=3)
    s = Forest.generate(300, terrain=mountains, seed=3, iterations=0, prototypes=4,
                        surround="forest").surround
    far, material = mountains.far_triangles()
    past = _distance_past(mountains.bounds, far[:, :, 0], far[:, :, 2]).min(axis=1) > s.reach
    assert (material[past] != GROUND).sum() > 10          # rock and snow the canopy might cover
    middle = s.canopy[s.canopy_lift.max(axis=1) > 0].mean(axis=1)
    assert (mountains.far_surface(middle[:, 0], middle[:, 2])[2] == GROUND).all()
