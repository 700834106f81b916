"""The conifer rules (apical dominance, phyllotaxis, whorls) and the spruce preset they grow."""

import hashlib

import numpy as np
import pytest

from forestcl import PRESETS, Forest, TreeParams
from forestcl.geometry.mesh import leaf_cards
from forestcl.hashing import tree_keys
from forestcl.model.tree import Branches, grow

from conftest import traits_for

SPRUCE = PRESETS["spruce"]


def grown(params: TreeParams, steps: int, n_trees: int = 1, seed: int = 0) -> Branches:
    b = Branches(n_trees)
    grow(b, traits_for(params, tree_keys(seed, n_trees)), params.feed, steps)
    return b


def ends(b: Branches) -> tuple[np.ndarray, np.ndarray]:
    """Start and end of every branch in growth units, each tree's root at the origin."""
    start = b.starts(np.zeros((b.n_trees, 3)), np.ones(b.n_trees))
    return start, start + b.direction * b.length[:, None]


def heaviest_chain(b: Branches, root: int) -> list[int]:
    """From the root, always into the thicker child."""
    chain = [root]
    while b.child[chain[-1]] >= 0:
        a = b.child[chain[-1]]
        chain.append(a if b.area[a] >= b.area[a + 1] else a + 1)
    return chain


@pytest.fixture(scope="module")
def stand():
    """Four spruces as the preset grows them in a forest, each a little jittered."""
    forest = Forest.generate(4, bounds=((-20, -20), (20, 20)), seed=3, preset="spruce")
    return forest.branches


def test_the_spruce_has_one_straight_leader(stand):
    _, end = ends(stand)
    for tree, root in enumerate(stand.roots):
        own = stand.tree == tree
        height = end[own, 1].max()
        chain = heaviest_chain(stand, root)
        tip = end[chain[-1]]
        assert tip[1] >= 0.9 * height
        assert np.hypot(tip[0], tip[2]) < 0.1 * height
        drawn = [r for r in chain if stand.length[r] > 0]
        assert stand.direction[drawn, 1].min() > np.cos(np.radians(10))
        # The thicker child is the leader (order 0) all the way up.
        assert (stand.order[chain] == 0).all()


def test_side_branches_leave_in_whorls(stand):
    start, _ = ends(stand)
    size = SPRUCE.params.whorl_size
    for root in stand.roots:
        leader = [r for r in heaviest_chain(stand, root) if stand.child[r] >= 0]
        sides = stand.child[leader] + 1
        heights = np.sort(start[sides, 1])
        gaps = np.diff(heights)
        # Within a whorl the sides leave at one point; between whorls a full internode, at
        # least the split size (jittered by up to 30%).
        joined = gaps < 1e-9
        assert (gaps[~joined] > 0.6 * SPRUCE.params.split_size).all()
        groups = np.diff(np.flatnonzero(np.concatenate(([True], ~joined, [True]))))
        assert len(groups) >= 10 and (groups == size).all()


def test_without_whorls_no_two_side_branches_leave_together():
    b = grown(SPRUCE.params.replace(whorl_size=1), SPRUCE.iterations)
    start, _ = ends(b)
    leader = [r for r in heaviest_chain(b, 0) if b.child[r] >= 0]
    assert (np.diff(np.sort(start[b.child[leader] + 1, 1])) > 0.1).all()


def test_side_branches_follow_the_golden_angle():
    b = grown(SPRUCE.params, 60)
    leader = [r for r in heaviest_chain(b, 0) if b.child[r] >= 0]
    side = b.direction[b.child[leader] + 1]
    azimuth = np.degrees(np.arctan2(side[:, 2], side[:, 0]))
    turn = np.abs((np.diff(azimuth) + 180.0) % 360.0 - 180.0)   # each step's turn, 0..180
    assert np.abs(turn - SPRUCE.params.phyllotaxis).max() < 5.0
    # Nearly level: within 15 degrees of horizontal.
    assert np.abs(side[:, 1]).max() < np.sin(np.radians(15))


def test_the_crown_is_conical(stand):
    _, end = ends(stand)
    for tree in range(stand.n_trees):
        own = stand.tree == tree
        height = end[own, 1].max()
        radius = np.hypot(end[own, 0], end[own, 2])
        bands = np.minimum((end[own, 1] / height * 5).astype(int), 4)
        crown = np.array([radius[bands == k].max() for k in range(5)])
        assert (np.diff(crown) < 0).all(), crown
        assert crown[-1] < 0.4 * crown[0]
        assert crown.max() < 0.45 * height     # narrow: the ordinary tree is wider than tall


def test_apical_dominance_lets_the_leader_outgrow_its_sides():
    with_, without = (grown(SPRUCE.params.replace(apical_dominance=a), SPRUCE.iterations)
                      for a in (SPRUCE.params.apical_dominance, 0.0))
    (_, e1), (_, e0) = ends(with_), ends(without)
    h1, h0 = e1[:, 1].max(), e0[:, 1].max()
    r1, r0 = np.hypot(e1[:, 0], e1[:, 2]).max(), np.hypot(e0[:, 0], e0[:, 2]).max()
    assert h1 > 1.5 * h0 and r1 / h1 < 0.7 * (r0 / h0)


def test_a_whorls_joints_have_no_length_and_are_as_thick_as_what_they_carry():
    params = SPRUCE.params
    b = grown(params, 40)
    joint = np.flatnonzero((b.length == 0) & (b.child >= 0))
    assert joint.size and (b.order[joint] == 0).all()
    a = b.child[joint]
    carried = b.area[a] + b.area[a + 1]
    grow(b, traits_for(params, tree_keys(0, 1)), params.feed, 1)
    # The pipe model's end state, from the areas before the step as every k reads them.
    assert np.array_equal(b.area[joint], carried)
    assert (b.length[joint] == 0).all()


def test_conifer_growth_is_deterministic_and_the_same_alone_or_together():
    one = grown(SPRUCE.params, 80, n_trees=1, seed=4)
    again = grown(SPRUCE.params, 80, n_trees=1, seed=4)
    three = grown(SPRUCE.params, 80, n_trees=3, seed=4)
    for name in ("parent", "child", "depth", "path", "order", "length", "area", "direction"):
        assert getattr(one, name).tobytes() == getattr(again, name).tobytes()
    # Tree 0 of three has the same key as the lone tree: the same branches, in the same order.
    mine = three.tree == 0
    assert mine.sum() == len(one)
    assert np.array_equal(three.length[mine], one.length)
    assert np.array_equal(three.direction[mine], one.direction)


def branches_digest(b: Branches) -> str:
    h = hashlib.sha256()
    for name in ("tree", "parent", "child", "depth", "path"):
        h.update(np.ascontiguousarray(getattr(b, name)).tobytes())
    for name in ("length", "area", "direction"):
        h.update(np.round(getattr(b, name), 9).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("name, digest", [("ordinary", "33982cd22bb1f85a"), ("northern", "0d0036328e56cbaa")])
def test_the_existing_presets_grow_the_same_branches(name, digest):
    # Pinned on the model before the conifer rules were added: at their defaults they change
    # nothing.
    preset = PRESETS[name]
    assert branches_digest(grown(preset.params, preset.iterations, n_trees=3, seed=7)) == digest


@pytest.mark.parametrize("field, value, allowed", [
    ("apical_dominance", 1.0, r"\[0.0, 1.0\)"), ("apical_dominance", -0.1, r"\[0.0, 1.0\)"),
    ("phyllotaxis", 360.0, r"\[0.0, 360.0\)"), ("phyllotaxis", float("nan"), r"\[0.0, 360.0\)"),
    ("whorl_size", 0, r"\[1, 64\]"), ("whorl_size", 2.5, r"\[1, 64\]"),
    ("leaf_width", 0.0, r"\(0.0, 10.0\]"),
])
def test_conifer_parameters_are_checked(field, value, allowed):
    with pytest.raises(ValueError, match=rf"{field} must .*{allowed}"):
        TreeParams(**{field: value})


def test_needles_are_narrow_cards():
    axes = np.random.default_rng(0).random((50, 6)) - 0.5
    size = np.full(50, 2.0)
    for width in (0.44, SPRUCE.params.leaf_width):
        cards = leaf_cards(np.zeros((50, 3)), axes[:, :3], axes[:, 3:], size, width)[0]
        cards = cards.reshape(50, 2, 3, 3)
        # The stalk's left corner to the tip's, and to the stalk's right corner.
        length = np.linalg.norm(cards[:, 0, 0] - cards[:, 1, 2], axis=1)
        across = np.linalg.norm(cards[:, 0, 0] - cards[:, 0, 1], axis=1)
        assert np.allclose(across / length, width, rtol=1e-5)
    assert SPRUCE.params.leaf_width <= 0.25 and SPRUCE.params.leaves_per_branch >= 10
