"""Wind: a forest posed at a moment (model/wind.py) keeps the still mesh's triangles, in order,
moved as a tree in the wind moves: rotations about joints, the foot fixed, motion continuous
from frame to frame, trees out of step; and a still wind is the still mesh."""

import dataclasses

import numpy as np
import pytest

import forestcl
from forestcl import LEAF, Wind
from forestcl.model.cover import KINDS, SWAYING, VARIANTS as COVER_VARIANTS
from forestcl.model.wind import (FOOT_HEIGHT, LEAF_REACH, MOMENTS, REF_SPEED, Rig, moment, response,
                                 skinned)

FPS = 24.0


@pytest.fixture(scope="module")
def forest():
    return forestcl.Forest.generate(12, bounds=((-20, -20), (20, 20)), seed=5)


@pytest.fixture(scope="module")
def still(forest):
    return forest.to_mesh()


def arrays(mesh):
    return (mesh.triangles, mesh.material_ids, mesh.object_ids, mesh.spheres, mesh.normals, mesh.uvs)


def same_bytes(a, b) -> bool:
    return all(x.tobytes() == y.tobytes() for x, y in zip(arrays(a), arrays(b)))


def tree_vertices(mesh, forest):
    return mesh.triangles[mesh.object_ids < forest.n_trees].reshape(-1, 3)


def test_a_still_wind_gives_the_still_mesh(forest, still):
    assert same_bytes(forest.to_mesh(wind=None, time=3.0), still)
    assert same_bytes(forest.to_mesh(wind=Wind(0.0, gusts=1.0), time=7.5), still)
    posed = forest.to_mesh(wind=Wind(8.0), time=7.5)
    assert not same_bytes(posed, still)
    # The same triangles in the same order: materials, objects and uvs are the still ones.
    assert posed.triangles.shape == still.triangles.shape
    for name in ("material_ids", "object_ids", "uvs"):
        assert getattr(posed, name).tobytes() == getattr(still, name).tobytes()
    ground = still.object_ids == forest.n_trees
    assert posed.triangles[ground].tobytes() == still.triangles[ground].tobytes()


def test_stronger_wind_moves_leaves_further(forest, still):
    leaf = still.material_ids == LEAF

    def moved(speed):
        return np.mean([np.linalg.norm(forest.to_mesh(wind=Wind(speed), time=t).triangles[leaf]
                                       - still.triangles[leaf], axis=-1).mean()
                        for t in (1.0, 2.5, 4.0)])

    calm, breeze, gale = moved(2.0), moved(8.0), moved(25.0)
    assert 0.0 < calm < 0.5 * breeze and breeze < 0.8 * gale
    assert gale < 5.0       # metres: the crowns of trees about 20 m tall stay on their trees


def test_the_trunks_foot_stays_and_nothing_goes_through_the_ground(forest, still):
    before = tree_vertices(still, forest)
    foot = before[:, 1] < 0.5          # the foot's rings up to half a metre above the ground
    assert foot.sum() > 100
    for speed, t in ((10.0, 0.5), (40.0, 3.0), (60.0, 11.0)):
        after = tree_vertices(forest.to_mesh(wind=Wind(speed, gusts=1.0, turbulence=1.0), time=t), forest)
        assert after[foot].tobytes() == before[foot].tobytes()
        above = before[:, 1] > 0.0
        assert after[above, 1].min() > 0.0


def test_branches_and_leaves_keep_their_lengths(forest, still):
    rig = Rig.of(forest.stands, still, forest.seed)
    posed = forest.to_mesh(wind=Wind(30.0, gusts=1.0, turbulence=1.0), time=2.0)
    moved = False
    for bark in rig.bark:
        first, segments = bark.first, bark.segments
        on_hi = np.tile([False, False, True, True, False, True], segments)
        rows = first[:, None] + np.arange(2 * segments)

        def lengths(mesh):
            band = mesh.triangles[rows].reshape(len(first), -1, 3).astype(np.float64)
            # A band's length: from its first ring's centre to its second's.
            return np.linalg.norm(band[:, on_hi].mean(axis=1) - band[:, ~on_hi].mean(axis=1), axis=1)

        was, now = lengths(still), lengths(posed)
        long = was > 0.05
        assert long.sum() > 100
        np.testing.assert_array_less(np.abs(now[long] / was[long] - 1.0), 1e-3)
        moved |= bool(np.abs(posed.triangles[rows] - still.triangles[rows]).max() > 0.1)
    assert moved
    cards = np.concatenate([leaves.cards().ravel() for leaves in rig.leaves])
    card = lambda mesh: mesh.triangles[cards].astype(np.float64)    # stalk l, stalk r, tip r
    for a, b in ((0, 1), (1, 2), (0, 2)):
        was = np.linalg.norm(card(still)[:, a] - card(still)[:, b], axis=1)
        now = np.linalg.norm(card(posed)[:, a] - card(posed)[:, b], axis=1)
        np.testing.assert_array_less(np.abs(now / was - 1.0), 1e-3)


@pytest.mark.parametrize("speed", [3.0, 12.0, 40.0])
def test_frames_at_24_fps_move_little_and_no_faster_than_the_wind(forest, speed):
    wind = Wind(speed, gusts=1.0, turbulence=1.0)
    steps = []
    for t in np.linspace(0.0, 30.0, 7):
        a, b = (tree_vertices(forest.to_mesh(wind=wind, time=t + dt), forest) for dt in (0.0, 1.0 / FPS))
        steps.append(np.abs(b - a).max())
    # No vertex outruns the strongest gust (1 + gusts times the speed), nor jumps a metre.
    assert 0.0 < max(steps) < min((1.0 + wind.gusts) * speed / FPS, 1.0)


def test_motion_stays_smooth_late_in_a_gusty_wind(forest):
    # A phase that a gust's pace multiplied (pace(t) * t) would run ever faster as time goes
    # on; integrated, it moves as slowly an hour in as at the start, and ten times shorter a
    # step moves about ten times less: no jumps.
    wind = Wind(12.0, gusts=1.0, turbulence=1.0)
    for t in (3600.0, 5000.5):
        a, b, c = (tree_vertices(forest.to_mesh(wind=wind, time=t + dt), forest)
                   for dt in (0.0, 0.1 / FPS, 1.0 / FPS))
        frame, tenth = np.abs(c - a).max(), np.abs(b - a).max()
        assert 0.0 < frame < (1.0 + wind.gusts) * wind.speed / FPS
        assert tenth < 0.2 * frame


def test_tree_tops_sway_out_of_step(forest, still):
    # Each tree's top: its highest vertex.
    tops = [np.flatnonzero(still.object_ids == k)[0] * 3
            + np.argmax(still.triangles[still.object_ids == k, :, 1]) for k in range(forest.n_trees)]
    wind = Wind(10.0, direction=270.0)          # from the west: downwind is +x
    series = np.array([forest.to_mesh(wind=wind, time=t).triangles.reshape(-1, 3)[tops]
                       for t in np.arange(0.0, 4.0, 1.0 / FPS)])
    downwind = series[:, :, 0] - still.triangles.reshape(-1, 3)[tops, 0]
    assert (downwind.mean(axis=0) > 0.05).all()         # every top leans downwind
    corr = np.corrcoef(downwind.T)
    mean = (corr.sum() - forest.n_trees) / (forest.n_trees * (forest.n_trees - 1))
    assert mean < 0.5


def test_trees_on_slopes_keep_their_branches_out_of_the_ground():
    # Long low limbs over a slope falling away would swing into it; held back, none does.
    hills = forestcl.Terrain("hills", bounds=((-80, -80), (80, 80)), seed=3)
    forest = forestcl.Forest.generate(30, terrain=hills, seed=3)
    still = forest.to_mesh()
    trees = still.object_ids < forest.n_trees
    before = still.triangles[trees].reshape(-1, 3).astype(np.float64)
    above = before[:, 1] > hills.height(before[:, 0], before[:, 2])
    moved = 0.0
    for direction in (270.0, 0.0, 90.0):
        for t in (3.0, 9.0, 10.5, 21.0):
            posed = forest.to_mesh(wind=Wind(20.0, direction=direction, gusts=1.0, turbulence=1.0), time=t)
            after = posed.triangles[trees].reshape(-1, 3).astype(np.float64)
            assert (after[above, 1] > hills.height(after[above, 0], after[above, 2])).all()
            moved = max(moved, np.abs(after - before).max())
    assert moved > 1.0


def test_a_tree_held_back_off_a_slope_keeps_its_crowns_swings():
    # A unique tree's lean is held back for its nearest vertex to the ground, each bone's own
    # swing only for the nearest it carries: its crown swings more than if every bone were
    # held as the lean is, and the slopes test above keeps it all out of the ground.
    hills = forestcl.Terrain("hills", bounds=((-80, -80), (80, 80)), seed=3)
    forest = forestcl.Forest.generate(30, terrain=hills, seed=3)
    wind = Wind(20.0, gusts=1.0, turbulence=1.0)
    forest.posed(wind)
    _, _, mesh, rig, _, _, _ = forest._still
    held = np.flatnonzero(rig.ground < response(wind.speed, REF_SPEED, 2.0))
    assert len(held) >= 5
    whole = dataclasses.replace(rig, holds=np.minimum(rig.holds, rig.ground[rig.tree]))
    mine = np.isin(mesh.object_ids, held)
    still = mesh.triangles[mine].astype(np.float64)
    for t in (3.0, 10.5):
        kept, all_held = (np.linalg.norm(skinned(mesh, r, moment(r, wind, t)).triangles[mine] - still,
                                         axis=2).mean() for r in (rig, whole))
        assert kept > 1.1 * all_held


def test_instances_on_slopes_lean_and_swing_short_of_the_ground_round_them():
    # An instance's lean, its transform's turn about its foot, and its posed moment's own
    # swings take nothing of it that stood clear of the slope into it: instances whose swings
    # would take a branch there take a held moment of their prototype.
    hills = forestcl.Terrain("hills", bounds=((-80, -80), (80, 80)), seed=3)
    forest = forestcl.Forest.generate(60, terrain=hills, seed=3, prototypes=8)
    still = forest.to_mesh()
    leaned, swung = 0.0, 0.0
    for direction, t in ((270.0, 3.0), (0.0, 9.0), (90.0, 10.5), (180.0, 21.0)):
        posed = forest.to_mesh(wind=Wind(20.0, direction=direction, gusts=1.0, turbulence=1.0), time=t)
        assert len(posed.prototypes) > len(still.prototypes) + 8      # moments, and held ones
        for k in range(forest.n_trees):
            a, b = (m.transforms[k].astype(np.float64) for m in (still, posed))
            v, w = (m.prototypes[m.prototype_ids[k]].triangles.reshape(-1, 3).astype(np.float64)
                    for m in (still, posed))
            high = v[:, 1] > FOOT_HEIGHT
            v, w = v[high], w[high]
            before, after = v @ a[:, :3].T + a[:, 3], w @ b[:, :3].T + b[:, 3]
            # what stood clear of the ground by more than a leaf's flutter (a card near it
            # may brush it)
            was = before[:, 1] > hills.height(before[:, 0], before[:, 2]) + 2 * LEAF_REACH
            assert (after[was, 1] > hills.height(after[was, 0], after[was, 2])).all()
            leaned = max(leaned, np.abs(v @ b[:, :3].T + b[:, 3] - before).max())
            swung = max(swung, np.abs(w - v).max())
    assert leaned > 1.0 and swung > 0.5


def test_the_same_forest_wind_and_time_give_the_same_bytes(forest):
    wind = Wind(14.0, direction=30.0, gusts=0.6, turbulence=0.8)
    again = forestcl.Forest.generate(12, bounds=((-20, -20), (20, 20)), seed=5)
    a, b = forest.to_mesh(wind=wind, time=123.25), again.to_mesh(wind=wind, time=123.25)
    assert same_bytes(a, b)
    other = forest.to_mesh(wind=Wind(14.0, direction=31.0, gusts=0.6, turbulence=0.8), time=123.25)
    assert not same_bytes(a, other)


def test_a_grown_forest_is_posed_as_grown():
    forest = forestcl.Forest.generate(2, seed=1, iterations=40)
    before = forest.to_mesh(wind=Wind(10.0), time=1.0)
    forest.grow(iterations=20)
    after = forest.to_mesh(wind=Wind(10.0), time=1.0)
    assert len(after.triangles) > len(before.triangles)
    assert same_bytes(forest.to_mesh(wind=Wind(0.0)), forest.to_mesh())


@pytest.mark.parametrize("kwargs, message", [
    (dict(speed=-1.0), r"wind speed must be a finite number in \[0.0, 60.0\], got -1.0"),
    (dict(speed=61.0), r"wind speed must be a finite number in \[0.0, 60.0\]"),
    (dict(speed="fast"), r"wind speed must be a finite number in \[0.0, 60.0\], got 'fast'"),
    (dict(speed=5.0, direction=361.0), r"wind direction must be a finite number in \[0.0, 360.0\]"),
    (dict(speed=5.0, gusts=1.5), r"wind gusts must be a finite number in \[0.0, 1.0\], got 1.5"),
    (dict(speed=5.0, turbulence=-0.1), r"wind turbulence must be a finite number in \[0.0, 1.0\]"),
    (dict(speed=float("nan")), r"wind speed must be a finite number"),
])
def test_bad_winds_are_named_with_their_ranges(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Wind(**kwargs)


def test_bad_times_and_forests_are_named(forest):
    with pytest.raises(ValueError, match=r"time must be a finite number in \[0.0, 1000000.0\], got -1.0"):
        forest.to_mesh(wind=Wind(5.0), time=-1.0)
    with pytest.raises(ValueError, match=r"wind must be a Wind .* got 'strong'"):
        forest.to_mesh(wind="strong")


def structure(mesh):
    """What a renderer that refits a moved mesh needs unchanged: the prototypes' triangle
    counts, materials and the instances' prototypes, in order."""
    return ([p.triangles.shape for p in mesh.prototypes], [p.material_ids.tobytes() for p in mesh.prototypes],
            mesh.prototype_ids.tobytes())


def same_instanced(a, b) -> bool:
    return (all(same_bytes(p, q) for p, q in zip(a.prototypes, b.prototypes))
            and len(a.prototypes) == len(b.prototypes)
            and a.prototype_ids.tobytes() == b.prototype_ids.tobytes()
            and a.transforms.tobytes() == b.transforms.tobytes())


@pytest.fixture(scope="module")
def instanced():
    return forestcl.Forest.generate(40, bounds=((-30, -30), (30, 30)), seed=2, prototypes=4)


def test_instances_lean_each_about_its_foot_and_share_posed_moments(renderer, instanced):
    forest = instanced
    still = forest.to_mesh()
    assert same_instanced(forest.to_mesh(wind=Wind(0.0)), still)
    flat = still.flatten()
    for direction in (270.0, 135.0):
        wind = Wind(15.0, direction=direction)
        posed = forest.to_mesh(wind=wind, time=2.0)
        assert len(posed.prototypes) == 4 * MOMENTS + 1
        for p, proto in enumerate(still.prototypes[:-1]):
            assert all(v.triangles.shape == proto.triangles.shape
                       for v in posed.prototypes[p * MOMENTS:(p + 1) * MOMENTS])
        assert same_bytes(posed.prototypes[-1], still.prototypes[-1])      # the ground
        # Each instance takes a moment of its own prototype, the same at every time.
        np.testing.assert_array_equal(posed.prototype_ids[:-1] // MOMENTS, still.prototype_ids[:-1])
        later = forest.to_mesh(wind=wind, time=2.5)
        assert structure(later) == structure(posed)
        assert not np.array_equal(later.transforms, posed.transforms)
        # A frame at 24 fps on, every vertex (its moment's swing and its lean) moves a little.
        step = np.abs(forest.to_mesh(wind=wind, time=2.0 + 1.0 / FPS).flatten().triangles
                      - posed.flatten().triangles).max()
        assert 0.0 < step < min((1.0 + wind.gusts) * wind.speed / FPS, 1.0)
        # A lean is a turn about the foot: the foot stays, bit for bit, and the transform's
        # linear part keeps its lengths and angles.
        assert posed.transforms[:, :, 3].tobytes() == still.transforms[:, :, 3].tobytes()
        a, b = (m.transforms[:, :, :3].astype(np.float64) for m in (still, posed))
        np.testing.assert_allclose(np.einsum("nji,njk->nik", b, b), np.einsum("nji,njk->nik", a, a),
                                   atol=1e-4)
        moved = posed.flatten()
        for k in range(forest.n_trees):
            mine = flat.object_ids == k
            before = flat.triangles[mine].reshape(-1, 3)
            after = moved.triangles[mine].reshape(-1, 3)
            height = before[:, 1] - still.transforms[k, 1, 3]
            # Every tree's top (its highest 200 vertices) moves downwind; its foot barely.
            top = np.argsort(before[:, 1])[-200:]
            shift = (after[top] - before[top]).mean(axis=0)
            assert shift @ wind.downwind() > 0.5 * np.linalg.norm(shift) > 0.2
            assert np.abs(after[height < 0.3] - before[height < 0.3]).max() < 0.05
    camera = forestcl.Camera(position=(0.0, 15.0, 70.0), look_at=(0.0, 6.0, 0.0), fov_deg=50.0)
    pictures = [renderer.render(forestcl.Scene(mesh, width=96, height=64, camera=camera))
                for mesh in (still, posed)]
    changed = np.abs(pictures[0].astype(int) - pictures[1]).sum(axis=-1) > 30
    assert changed.mean() > 0.02
    sky = [(np.abs(picture.astype(int) - picture[0, 0]).sum(axis=-1) < 20).mean() for picture in pictures]
    assert abs(sky[0] - sky[1]) < 0.1      # the same crowns against the sky, moved


def test_fewer_moments_pose_fewer_prototypes(instanced):
    wind = Wind(15.0)
    one, two = (instanced.to_mesh(wind=wind, time=2.0, moments=m) for m in (1, 2))
    assert len(one.prototypes) == 4 + 1 and len(two.prototypes) == 4 * 2 + 1
    np.testing.assert_array_equal(one.prototype_ids, instanced.to_mesh().prototype_ids)
    assert len(np.unique(two.prototype_ids[:-1] % 2)) == 2       # both moments taken
    # The moment a prototype is posed at is the instance's own affair; its lean is its own.
    assert not np.array_equal(one.transforms, instanced.to_mesh().transforms)
    for bad in (0, 7, 1.5):
        with pytest.raises(ValueError, match=r"moments must be an integer in \[1, 6\]"):
            instanced.to_mesh(wind=wind, moments=bad)


def test_instances_keep_above_the_plane_of_their_foot_in_a_gale(instanced):
    # Spruces sweep the ground with their lowest branches: leaned as wholes, they stop short.
    spruces = forestcl.Forest.generate(8, bounds=((-20, -20), (20, 20)), seed=2, prototypes=2,
                                       preset="spruce")
    for forest in (instanced, spruces):
        still = forest.to_mesh().flatten()
        for t in (0.5, 3.0, 11.0):
            posed = forest.to_mesh(wind=Wind(60.0, gusts=1.0, turbulence=1.0), time=t).flatten()
            for k in range(forest.n_trees):
                mine = still.object_ids == k
                ground = forest.positions[k, 1]
                high = still.triangles[mine].reshape(-1, 3)[:, 1] - ground > FOOT_HEIGHT * 1.5
                assert (posed.triangles[mine].reshape(-1, 3)[high, 1] > ground).all()


def test_gusts_run_through_an_instanced_forest():
    # Trees near one another lean together in a gust more than trees far apart; without
    # gusts they sway each at its own pace, out of step with every other.
    forest = forestcl.Forest.generate(150, bounds=((-100, -100), (100, 100)), seed=4, prototypes=3,
                                      iterations=40)
    xz = forest.positions[:, [0, 2]]
    distance = np.linalg.norm(xz[:, None] - xz[None], axis=-1)
    near = (distance < 12.0) & ~np.eye(forest.n_trees, dtype=bool)
    assert near.sum() > 100
    for gusts in (1.0, 0.0):
        wind = Wind(12.0, gusts=gusts, turbulence=0.0)
        lean = []
        for t in np.arange(0.0, 20.0, 1.0 / 6.0):
            up = forest.to_mesh(wind=wind, time=t).transforms[:forest.n_trees, :, 1].astype(np.float64)
            lean.append(up @ wind.downwind() / np.linalg.norm(up, axis=1))
        lean = np.array(lean)
        assert (lean.mean(axis=0) > 0.0).all()           # every tree leans downwind
        corr = np.corrcoef(lean.T)
        far = np.abs(corr[distance > 80.0].mean())
        assert far < 0.05
        if gusts:
            assert corr[near].mean() > far + 0.2
        else:
            assert corr[near].mean() < 0.1


@pytest.fixture(scope="module")
def surrounded():
    return forestcl.Forest.generate(6, bounds=((-12, -12), (12, 12)), seed=3, iterations=60,
                                    ground_cover=0.5, surround="forest")


def test_the_cover_and_the_surround_sway_and_keep_their_structure(surrounded):
    forest = surrounded
    still = forest.to_mesh()
    assert same_instanced(forest.to_mesh(wind=Wind(0.0, gusts=1.0)), still)
    wind = Wind(12.0, gusts=0.5, turbulence=0.5)
    frames = [forest.to_mesh(wind=wind, time=t) for t in (1.0, 1.5, 30.0)]
    assert all(structure(frame) == structure(frames[0]) for frame in frames)
    assert not same_instanced(frames[0], frames[1])
    posed = frames[0]
    n = forest.n_trees
    # The planted trees pose where they stand as those of the same forest on bare ground do.
    bare = forestcl.Forest.generate(6, bounds=((-12, -12), (12, 12)), seed=3, iterations=60)
    flat = bare.to_mesh(wind=wind, time=1.0)
    ranges = flat.object_ranges()
    for k in range(n):
        assert posed.prototypes[k].triangles.tobytes() == flat.triangles[ranges[k]:ranges[k + 1]].tobytes()
        assert posed.prototype_ids[k] == k
    # The surround's trees lean about their feet: their transforms turn, their feet stay.
    s = len(forest.surround.positions)
    assert s > 20
    trees = slice(n, n + s)
    protos = [posed.prototypes[i] for i in np.unique(posed.prototype_ids[trees])]
    assert all(any(same_bytes(p, q) for q in still.prototypes[:n]) for p in protos)   # lent, still
    a, b = (m.transforms[trees].astype(np.float64) for m in (still, posed))
    assert np.abs(b - a).max() > 1e-3
    feet = forest.surround.positions
    vertices = [m.flatten().triangles for m in (still, posed)]
    objects = still.flatten().object_ids
    for k in range(n, n + s, 7):
        before, after = (v[objects == k].reshape(-1, 3) for v in vertices)
        foot = np.linalg.norm(before - feet[k - n], axis=1) < 0.3
        assert foot.any() and np.abs(after[foot] - before[foot]).max() < 0.03
    # The cover: its grass and ferns flutter at their feet, the rest lies still; the canopy and
    # the ground stay.
    first = n + len(np.unique(posed.prototype_ids[trees]))
    cover = still.prototypes[n:n + len(KINDS) * COVER_VARIANTS]
    at = first
    swayed = 0
    for c, plant in enumerate(cover):
        kind = KINDS[c // COVER_VARIANTS]
        count = MOMENTS if kind in SWAYING else 1
        for moment in posed.prototypes[at:at + count]:
            assert moment.triangles.shape == plant.triangles.shape
            if count == 1:
                assert same_bytes(moment, plant)
                continue
            was, now = plant.triangles.astype(np.float64), moment.triangles.astype(np.float64)
            # A card's foot (its stalk) stays and its edges keep their lengths.
            np.testing.assert_allclose(now[0::2, :2].mean(axis=1), was[0::2, :2].mean(axis=1), atol=1e-6)
            for i, j in ((0, 1), (1, 2), (0, 2)):
                np.testing.assert_allclose(np.linalg.norm(now[0::2, i] - now[0::2, j], axis=1),
                                           np.linalg.norm(was[0::2, i] - was[0::2, j], axis=1), rtol=1e-4)
            step = np.abs(now - was).max()
            assert 0.005 < step < 0.12
            swayed += 1
        at += count
    assert swayed == MOMENTS * COVER_VARIANTS * len(SWAYING)
    for p, q in zip(posed.prototypes[at:], still.prototypes[n + len(cover):]):
        assert same_bytes(p, q)
    plants = np.flatnonzero((still.prototype_ids >= n) & (still.prototype_ids < n + len(cover)))
    assert len(plants) > 50
    # Neighbouring plants of one prototype take different moments.
    chosen = posed.prototype_ids[plants]
    assert len(np.unique(chosen)) > len(np.unique(still.prototype_ids[plants]))
    again = forestcl.Forest.generate(6, bounds=((-12, -12), (12, 12)), seed=3, iterations=60,
                                     ground_cover=0.5, surround="forest")
    assert same_instanced(again.to_mesh(wind=wind, time=1.0), posed)


def test_a_posed_forest_traces(renderer, forest, still):
    camera = forestcl.Camera(position=(0.0, 12.0, 60.0), look_at=(0.0, 8.0, 0.0), fov_deg=50.0)
    pictures = [renderer.render(forestcl.Scene(mesh, width=96, height=64, camera=camera))
                for mesh in (still, forest.to_mesh(wind=Wind(25.0), time=2.0))]
    sky = pictures[0][0, 0]
    for picture in pictures:       # trees in both, against the sky
        assert (np.abs(picture.astype(int) - sky).sum(axis=-1) > 60).mean() > 0.2
    changed = np.abs(pictures[0].astype(int) - pictures[1]).sum(axis=-1) > 30
    assert 0.02 < changed.mean() < 0.6
