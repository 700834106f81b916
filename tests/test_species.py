"""Species mixes: shares, shares by site, prototypes shared out, materials and the command line."""

import numpy as np
import pytest

from forestcl import PRESETS, Forest, Terrain
from forestcl.model.species import SpeciesMix

MIX = {"northern": 0.6, "birch": 0.3, "oak": 0.1}


def test_shares_hold_over_ten_thousand_trees():
    forest = Forest.generate(10_000, bounds=((-500, -500), (500, 500)), seed=3, iterations=0,
                             preset=MIX)
    share = np.bincount(forest.species_of_tree, minlength=3) / forest.n_trees
    np.testing.assert_allclose(share, [0.6, 0.3, 0.1], atol=0.03)
    # Shares are normalised: the same mix given as counts, or as text, is the same forest.
    again = Forest.generate(10_000, bounds=((-500, -500), (500, 500)), seed=3, iterations=0,
                            preset="northern:6,birch:3,oak:1")
    np.testing.assert_array_equal(forest.species_of_tree, again.species_of_tree)


def test_prototypes_are_shared_out_by_the_species_numbers():
    forest = Forest.generate(2000, bounds=((-200, -200), (200, 200)), seed=1, iterations=0,
                             preset=MIX, prototypes=20)
    per_species = np.bincount(forest.species_of_prototype, minlength=3)
    assert per_species.sum() == 20 and per_species.tolist() == [12, 6, 2]
    # Every tree is an instance of one of its own species' prototypes.
    assert (forest.species_of_prototype[forest.prototype_of] == forest.species_of_tree).all()
    assert len(np.unique(forest.prototype_of)) == 20
    # A rare species still gets a prototype of its own.
    rare = Forest.generate(500, seed=2, iterations=0, preset={"oak": 0.99, "birch": 0.01},
                           prototypes=8, bounds=((-100, -100), (100, 100)))
    assert np.bincount(rare.species_of_prototype, minlength=2)[1] >= 1


def test_species_chosen_by_a_function_of_the_site():
    hills = Terrain("hills", bounds=((-100, -100), (100, 100)), height=30.0, seed=4)
    low, high = hills.heights.min(), hills.heights.max()

    def conifers_up_high(x, z, height, slope):
        return (height - low) / (high - low)

    def birches_below(x, z, height, slope):
        return 1.0 - (height - low) / (high - low) + 1e-3

    forest = Forest.generate(800, terrain=hills, seed=2, iterations=0,
                             preset={"northern": conifers_up_high, "birch": birches_below})
    height = forest.positions[:, 1]
    northern = forest.species_of_tree == 0
    assert 0.2 < northern.mean() < 0.8
    assert height[northern].mean() > height[~northern].mean() + 5.0


def test_a_mix_gives_each_species_its_own_look():
    forest = Forest.generate(12, seed=5, iterations=150, preset={"northern": 0.5, "autumn": 0.5},
                             bounds=((-20, -20), (20, 20)))
    mesh = forest.to_mesh()
    materials, names = mesh.materials, mesh.material_names
    assert names[:2] == ("northern_bark", "northern_leaves") and names[5:] == ("autumn_bark", "autumn_leaves")
    assert materials[1].color == PRESETS["northern"].params.leaf_color
    assert materials[6].color == PRESETS["autumn"].params.leaf_color
    for k, (bark, leaf) in enumerate(((0, 1), (5, 6))):
        trees = np.flatnonzero(forest.species_of_tree == k)
        ids = mesh.material_ids[np.isin(mesh.object_ids, trees)]
        assert set(np.unique(ids)) == {bark, leaf}
    # Each species grows its preset's number of steps unless told otherwise.
    assert [s.steps for s in forest.stands] == [150, 150]
    default = Forest.generate(4, seed=5, iterations=None, preset={"northern": 0.5, "autumn": 0.5})
    assert sorted(s.steps for s in default.stands) == [250, 300]


def test_one_species_mix_is_the_preset_itself():
    a = Forest.generate(5, seed=7, iterations=80, preset="oak").to_mesh()
    b = Forest.generate(5, seed=7, iterations=80, preset={"oak": 2.0}).to_mesh()
    assert a.triangles.tobytes() == b.triangles.tobytes()


@pytest.mark.parametrize("preset, names", [
    ({"oak": "a lot"}, "share of 'oak'"), ({"oak": float("nan")}, "share of 'oak'"),
    ("oak:0,birch:0", "sum to 0"), ("oak:1,oak:2", "named twice"), ({}, "preset must be"),
    ({"oak": lambda x, z, h, s: np.zeros_like(x)}, "sum to 0 at 10 site"),
    ({"oak": lambda x, z, h, s: -np.ones_like(x)}, "value >= 0 per site"),
])
def test_bad_mixes(preset, names):
    with pytest.raises(ValueError, match=names):
        Forest.generate(10, preset=preset, iterations=0)


def test_mix_changes_apply_to_every_species():
    mix = SpeciesMix.of("birch:1,oak:1").replace_params(leaf_color=(1.0, 0.0, 0.0))
    assert all(s.params.leaf_color == (1.0, 0.0, 0.0) for s in mix.species)
