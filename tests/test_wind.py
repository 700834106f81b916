"""Wind: a forest posed at a moment (model/wind.py) keeps the still mesh's triangles, in order,
moved as a tree in the wind moves: rotations about joints, the foot fixed, motion continuous
from frame to frame, trees out of step; and a still wind is the still mesh."""

import numpy as np
import pytest

import forestcl
from forestcl import LEAF, Wind
from forestcl.model.wind import VARIANTS, Rig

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
    covered = forestcl.Forest.generate(4, bounds=((-10, -10), (10, 10)), seed=1, iterations=30,
                                       ground_cover=0.2)
    with pytest.raises(ValueError, match="without ground cover or surround"):
        covered.to_mesh(wind=Wind(5.0))


def test_instances_share_posed_variants_that_lean_downwind(renderer):
    forest = forestcl.Forest.generate(40, bounds=((-30, -30), (30, 30)), seed=2, prototypes=4)
    still = forest.to_mesh()
    calm = forest.to_mesh(wind=Wind(0.0))
    assert all(a.triangles.tobytes() == b.triangles.tobytes() for a, b in zip(calm.prototypes, still.prototypes))
    assert calm.prototype_ids.tobytes() == still.prototype_ids.tobytes()
    flat = still.flatten()
    for direction in (270.0, 135.0):
        wind = Wind(15.0, direction=direction)
        posed = forest.to_mesh(wind=wind, time=2.0)
        assert len(posed.prototypes) == 4 * VARIANTS + 1
        assert posed.transforms.tobytes() == still.transforms.tobytes()
        for p, proto in enumerate(still.prototypes[:-1]):
            assert all(v.triangles.shape == proto.triangles.shape
                       for v in posed.prototypes[p * VARIANTS:(p + 1) * VARIANTS])
        moved = posed.flatten()
        # Every tree's top (its highest 200 vertices) moves downwind in the world, however its
        # instance is turned: its variant's wind is the world's within 180 / VARIANTS degrees.
        for k in range(forest.n_trees):
            mine = flat.object_ids == k
            before = flat.triangles[mine].reshape(-1, 3)
            top = np.argsort(before[:, 1])[-200:]
            shift = (moved.triangles[mine].reshape(-1, 3)[top] - before[top]).mean(axis=0)
            assert shift @ wind.downwind() > 0.5 * np.linalg.norm(shift) > 0.2
    camera = forestcl.Camera(position=(0.0, 15.0, 70.0), look_at=(0.0, 6.0, 0.0), fov_deg=50.0)
    pictures = [renderer.render(forestcl.Scene(mesh, width=96, height=64, camera=camera))
                for mesh in (still, posed)]
    changed = np.abs(pictures[0].astype(int) - pictures[1]).sum(axis=-1) > 30
    assert changed.mean() > 0.02
    sky = [(np.abs(picture.astype(int) - picture[0, 0]).sum(axis=-1) < 20).mean() for picture in pictures]
    assert abs(sky[0] - sky[1]) < 0.1      # the same crowns against the sky, moved


def test_a_posed_forest_traces(renderer, forest, still):
    camera = forestcl.Camera(position=(0.0, 12.0, 60.0), look_at=(0.0, 8.0, 0.0), fov_deg=50.0)
    pictures = [renderer.render(forestcl.Scene(mesh, width=96, height=64, camera=camera))
                for mesh in (still, forest.to_mesh(wind=Wind(25.0), time=2.0))]
    sky = pictures[0][0, 0]
    for picture in pictures:       # trees in both, against the sky
        assert (np.abs(picture.astype(int) - sky).sum(axis=-1) > 60).mean() > 0.2
    changed = np.abs(pictures[0].astype(int) - pictures[1]).sum(axis=-1) > 30
    assert 0.02 < changed.mean() < 0.6
