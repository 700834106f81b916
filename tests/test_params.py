"""Bad input: a ValueError that names the parameter and what is allowed."""

import math

import pytest

from forestcl import PRESETS, Forest, Material, TreeParams


@pytest.mark.parametrize("field, value, allowed", [
    ("ratio", 0.0, r"\(0.0, 1.0\)"), ("ratio", 1.0, r"\(0.0, 1.0\)"), ("ratio", 1.5, r"\(0.0, 1.0\)"),
    ("ratio", math.nan, "finite"), ("spread", math.inf, "finite"), ("split_size", 0.0, r"\(0.0"),
    ("split_size", -1.0, r"\(0.0"), ("directedness", 1.2, r"\[0.0, 1.0\]"),
    ("feed", 0.0, r"\(0.0"), ("taper", 0.0, r"\(0.0, 1.0\]"), ("ring_segments", 2, r"\[3, 256\]"),
    ("ring_segments", 3.5, "integer"), ("local_depth", -1, r"\[0, 64\]"),
    ("leaves_per_branch", -1, r"\[0, 256\]"), ("tropism", -0.5, r"\[0.0, 1.0\]"), ("ratio", "0.5", "number"), ("ratio", True, "number"),
])
def test_tree_params_reject(field, value, allowed):
    with pytest.raises(ValueError, match=rf"^{field} must .*{allowed}"):
        TreeParams(**{field: value})


@pytest.mark.parametrize("colour", [(1.2, 0, 0), (0, 0), "green", (math.nan, 0, 0)])
def test_colours_reject(colour):
    with pytest.raises(ValueError, match="leaf_color"):
        TreeParams(leaf_color=colour)


def test_replace_validates_and_names_unknown_fields():
    assert TreeParams().replace(ratio=0.7).ratio == 0.7
    with pytest.raises(ValueError, match="ratio"):
        TreeParams().replace(ratio=2.0)
    with pytest.raises(ValueError, match="unknown TreeParams field"):
        TreeParams().replace(ration=0.7)


def test_material_rejects():
    with pytest.raises(ValueError, match=r"kd must .*\[0.0, 1.0\]"):
        Material(kd=1.5)


@pytest.mark.parametrize("kwargs, message", [
    (dict(n_trees=0), r"n_trees must be an integer in \[1, 1073741824\]"),
    (dict(n_trees=-3), r"n_trees must be an integer in \[1, 1073741824\]"),
    (dict(n_trees=2.5), "n_trees must be an integer"),
    (dict(n_trees=3, bounds=((5, 0), (5, 10))), "x_min < x_max"),
    (dict(n_trees=3, bounds=((0, 10), (10, 0))), "z_min < z_max"),
    (dict(n_trees=3, bounds=((0, math.nan), (10, 10))), "bounds z_min must be a finite"),
    (dict(n_trees=3, bounds=(0, 10)), r"bounds must be \(\(x_min, z_min\), \(x_max, z_max\)\)"),
    (dict(n_trees=3, y=math.inf), "y must be a finite"),
    (dict(n_trees=3, seed=-1), "seed must be an integer"),
    (dict(n_trees=3, preset="palm"), "preset must be one of .*japanese.*northern"),
    (dict(n_trees=3, preset="ordinary", params=TreeParams()), "params or preset, not both"),
    (dict(n_trees=3, variation=2.0), r"variation must .*\[0.0, 1.0\]"),
    (dict(n_trees=3, iterations=-1), "iterations must be an integer"),
    (dict(n_trees=3, min_distance=-1.0), "min_distance must"),
    (dict(n_trees=3, ground_color=(2, 0, 0)), "color"),
])
def test_generate_rejects(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Forest.generate(**kwargs)


def test_grow_rejects():
    f = Forest.generate(2, iterations=0)
    with pytest.raises(ValueError, match="feed must"):
        f.grow(feed=0.0)
    with pytest.raises(ValueError, match="iterations must"):
        f.grow(iterations=-2)
    assert f.steps == 0


def test_every_preset_is_valid():
    for name, preset in PRESETS.items():
        assert isinstance(preset.params, TreeParams) and preset.iterations > 0, name
