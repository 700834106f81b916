"""The growth model: formulas on hand-computed steps, the split rule, invariants, determinism."""

import math

import numpy as np
import pytest

from forestcl.params import TreeParams
from forestcl.hashing import SALT_SPLIT, branch_keys, hash_uniform, tree_keys
from forestcl.model.tree import ROOT_AREA, Branches, grow, grow_step, leaf_density

from conftest import traits_for


def one_tree(params=TreeParams(), steps=0, feed=None, key_seed=0):
    b = Branches(1)
    traits = traits_for(params, tree_keys(key_seed, 1))
    grow(b, traits, params.feed if feed is None else feed, steps)
    return b, traits


def test_leaf_step_by_hand():
    # Root: length 0, area 0.1. Feed 8: cbrt(8) = 2 is the new length; 8 - 2*0.1 = 7.8 is
    # left to thicken: area = 0.1 + 7.8/2 = 4.0.
    b, _ = one_tree(TreeParams(split_size=100.0), steps=1, feed=8.0)
    assert b.length[0] == pytest.approx(2.0)
    assert b.area[0] == pytest.approx(0.1 + 7.8 / 2.0)
    assert len(b) == 1


def test_split_happens_when_length_passes_split_size():
    # Feed 1 adds length 1 a step: 2 <= 2.5 does not split, 3 > 2.5 does.
    b, traits = one_tree(TreeParams(), steps=2, feed=1.0)
    assert len(b) == 1 and b.is_leaf[0]
    grow_step(b, traits, np.array([1.0]))
    assert len(b) == 3
    assert b.child[0] == 1 and b.parent[1] == 0 and b.parent[2] == 0
    assert list(b.depth) == [0, 1, 1]
    assert np.all(b.area[1:] == ROOT_AREA) and np.all(b.length[1:] == 0.0)


def test_split_length_decays_with_depth():
    # With split_decay = ln 2 a depth-1 branch splits at half the root's split size.
    p = TreeParams(split_size=2.5, split_decay=math.log(2.0))
    b, traits = one_tree(p, steps=3, feed=1.0)   # the root splits at length 3 > 2.5
    a = b.child[0]
    lengths = []
    while b.child[a] < 0:
        lengths.append(b.length[a])
        grow_step(b, traits, np.array([1.0]))
    # It split on the first step its length passed 1.25, not before and not later.
    assert b.length[a] > 1.25
    assert lengths[-1] <= 1.25


def test_inner_step_by_hand():
    # Step 4 of feed 1 with ratio 0.6: the root is inner with area 1 and length 3, children 0.1.
    b, traits = one_tree(TreeParams(), steps=3, feed=1.0)
    assert b.area[0] == pytest.approx(1.0) and b.length[0] == pytest.approx(3.0)
    grow_step(b, traits, np.array([1.0]))
    k = 0.2 / 1.2
    assert b.area[0] == pytest.approx(1.0 + k * 1.0 / 3.0)
    passed = 1.0 - k
    for row, share in ((1, 0.6), (2, 0.4)):
        f = passed * share
        length = np.cbrt(f)
        assert b.length[row] == pytest.approx(length)
        assert b.area[row] == pytest.approx(0.1 + (f - length * 0.1) / length)


def test_early_exit_starves_children():
    # Children far thicker than the parent make k near 1: the root keeps almost all the
    # feed and what it would pass on (about 1e-8) is under 1e-5, so the children get nothing.
    b, traits = one_tree(TreeParams(), steps=3, feed=1.0)
    b.area[1:] = 1e7
    before = b.length.copy()
    grow_step(b, traits, np.array([1.0]))
    assert np.array_equal(b.length[1:], before[1:])
    b.area[1:] = 1e3  # passes about 1e-3: now they grow
    grow_step(b, traits, np.array([1.0]))
    assert (b.length[1:] > 0).all()


def test_branch_counts_follow_the_public_model():
    # The public transport-oriented growth model the paper follows grows about 285 branches
    # after 100 steps and 690 after 200 with these defaults.
    b, traits = one_tree(TreeParams(), steps=100)
    assert len(b) == 285
    grow(b, traits, 1.0, 100)
    assert 680 <= len(b) <= 700


def test_split_directions():
    # The root's split: D is the noise alone; N = normalize(cross(dir, D)).
    p = TreeParams()
    b, traits = one_tree(p, steps=3, feed=1.0, key_seed=5)
    rnd = hash_uniform(branch_keys(traits.keys[:1], b.path[:1], salt=SALT_SPLIT), 4)[0]
    noise, sign = rnd[:3] - 0.5, (1.0 if rnd[3] < 0.5 else -1.0)
    n = np.cross((0.0, 1.0, 0.0), noise)
    n /= np.linalg.norm(n)
    mix = lambda a, c, t: a * (1 - t) + c * t
    want_a = mix(sign * p.spread * n, np.array([0.0, 1.0, 0.0]), p.ratio)
    want_b = mix(-sign * p.spread * n, np.array([0.0, 1.0, 0.0]), 1 - p.ratio)
    np.testing.assert_allclose(b.direction[1], want_a / np.linalg.norm(want_a), atol=1e-12)
    np.testing.assert_allclose(b.direction[2], want_b / np.linalg.norm(want_b), atol=1e-12)
    # The heavier child (A, ratio > 0.5) deviates less from the parent.
    assert b.direction[1] @ b.direction[0] > b.direction[2] @ b.direction[0]


def _reference_density(b, traits, row, noise):
    """The public model's leaf density, written as its recursion over one branch."""
    def hag(c):
        v = b.length[c] * b.direction[c]
        if b.child[c] < 0:
            return v
        r = traits.ratio[b.tree[c]]
        return v + r * hag(b.child[c]) + (1 - r) * hag(b.child[c] + 1)
    if b.depth[row] == 0:
        return noise
    c, rel, search = row, np.zeros(3), traits.local_depth
    while b.depth[c] > 0 and search >= 0:
        rel += b.length[c] * b.direction[c]
        c = b.parent[c]
        search -= 1
    d = hag(c) - rel
    return traits.directedness * d / np.linalg.norm(d) + (1 - traits.directedness) * noise


def test_leaf_density_matches_the_recursive_definition():
    b, traits = one_tree(TreeParams(), steps=150, key_seed=3)
    rows = np.flatnonzero(b.is_leaf)[::7]
    noise = np.random.default_rng(0).uniform(-0.5, 0.5, (rows.size, 3))
    got = leaf_density(b, traits, rows, noise)
    for i, row in enumerate(rows):
        np.testing.assert_allclose(got[i], _reference_density(b, traits, row, noise[i]), atol=1e-9)


@pytest.fixture(scope="module")
def grown():
    return one_tree(TreeParams(), steps=300, key_seed=11)


def test_invariants_of_a_grown_tree(grown):
    b, _ = grown
    assert np.isfinite(b.length).all() and np.isfinite(b.area).all() and np.isfinite(b.direction).all()
    assert (b.area > 0).all()
    assert (b.length >= 0).all()
    inner = ~b.is_leaf
    assert (b.length[inner] > 0).all()          # only buds that never got feed have no length
    np.testing.assert_allclose(np.linalg.norm(b.direction, axis=1), 1.0, atol=1e-12)
    kids = np.flatnonzero(b.parent >= 0)
    assert (b.depth[kids] == b.depth[b.parent[kids]] + 1).all()
    assert (b.child[b.parent[kids]] <= kids).all() and (kids <= b.child[b.parent[kids]] + 1).all()
    # Children start where the parent ends.
    start = b.starts(np.zeros((1, 3)), np.ones(1))
    end = start + b.direction * b.length[:, None]
    np.testing.assert_allclose(start[kids], end[b.parent[kids]], atol=1e-9)


def test_pipe_tendency_on_mature_branches(grown):
    b, _ = grown
    inner = np.flatnonzero(~b.is_leaf)
    a = b.child[inner]
    mature = inner[(b.child[a] >= 0) & (b.child[a + 1] >= 0)]
    assert mature.size > 50
    a = b.child[mature]
    q = b.area[mature] / (b.area[a] + b.area[a + 1])
    # A mature branch's cross-section tends to its children's together: never less, and
    # within a small factor (the parent keeps thickening by its share k of the feed).
    assert (q >= 1.0).all() and (q <= 3.0).all()
    assert np.median(q) < 1.7


def test_same_key_same_tree_alone_or_in_a_crowd():
    p = TreeParams()
    keys = tree_keys(42, 4)
    crowd = Branches(4)
    grow(crowd, traits_for(p, keys), 1.0, 120)
    alone = Branches(1)
    grow(alone, traits_for(p, keys[2:3]), 1.0, 120)
    mine = crowd.tree == 2
    np.testing.assert_array_equal(crowd.direction[mine], alone.direction)
    np.testing.assert_array_equal(crowd.area[mine], alone.area)
    # ...and different keys give different trees.
    other = crowd.tree == 1
    assert not np.array_equal(crowd.direction[other], crowd.direction[mine])


def test_growth_is_deterministic():
    a, _ = one_tree(TreeParams(), steps=200, key_seed=9)
    b, _ = one_tree(TreeParams(), steps=200, key_seed=9)
    for name in ("parent", "child", "depth", "path", "length", "area", "direction"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()


def test_tropism_lifts_branches_and_zero_is_the_papers_model():
    plain, _ = one_tree(TreeParams(), steps=150, key_seed=2)
    zero, _ = one_tree(TreeParams(tropism=0.0), steps=150, key_seed=2)
    assert plain.direction.tobytes() == zero.direction.tobytes()
    lifted, _ = one_tree(TreeParams(tropism=0.5), steps=150, key_seed=2)
    assert lifted.direction[:, 1].mean() > plain.direction[:, 1].mean() + 0.1

