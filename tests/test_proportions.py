"""Trees in real proportions, measured on the traced surface of lone trees; growth itself
unchanged (its branch arrays pinned by hash)."""

import hashlib

import numpy as np
import pytest

from forestcl import Forest, TreeParams
from forestcl.params import PRESETS
from forestcl.trace import measure

# Each preset's Branches arrays for a lone tree of seed 7 (growth_digest), hashed by the code
# of 2026-12-18 (the radius rule and the crowns in): how pipe thickness becomes a mesh must
# never feed back into growth.
GROWTH_HASHES = {
    "ordinary": "cb87ce2af4cf6696a324a27d33fc0c4e",
    "japanese": "bc957325744b6bfc6eb4427f1993c054",
    "northern": "df0ceaf4daabd6b04af0de63e38bc545",
    "spruce": "c132465c07cdd3e60a86d0159f318031",
    "birch": "814fd722104067694b9f13eaa7494ffa",
    "oak": "2774d36fdc16091b6382b3a6fd141c81",
    "autumn": "3025aa50b743cac90a4943bc725c1121",
    "bare": "7a2e40c9ff20925ab080212e0dae6281",
}
GROWTH_FIELDS = ("tree", "parent", "child", "depth", "path", "order", "length", "area", "direction")


def growth_digest(name: str) -> str:
    """A hash of a preset's lone tree's branch arrays: the integers as they are, the reals
    rounded to 5 decimals (numpy's SIMD maths differs in the last bits from one processor to
    another: AVX-512 against AVX2)."""
    branches = Forest.generate(1, seed=7, preset=name).stands[0].branches
    digest = hashlib.sha256()
    for field in GROWTH_FIELDS:
        values = getattr(branches, field)
        if values.dtype.kind == "f":
            values = np.round(values.astype(np.float64), 5) + 0.0     # and -0.0 as 0.0
        digest.update(values.tobytes())
    return digest.hexdigest()[:32]


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_growth_is_pinned(name):
    assert growth_digest(name) == GROWTH_HASHES[name]


@pytest.fixture(scope="module")
def measured(renderer):
    """Each preset's lone tree of seed 0, measured by tracing (coarser than the script)."""
    return {name: measure.measure(renderer, measure.lone_tree(name, 0), grid=64, sky_rays=2048)
            for name in PRESETS}


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_slenderness_is_a_real_trees(measured, name):
    lo, hi = measure.SLENDERNESS[measure.KIND[name]]
    assert lo <= measured[name].slenderness <= hi


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_flare_stays_at_the_foot(measured, name):
    lo, hi = measure.FLARE
    assert lo <= measured[name].flare <= hi


@pytest.mark.parametrize("name", sorted(set(PRESETS) - {"bare"}))
def test_crown_lets_through_what_a_real_one_does(measured, name):
    assert measured[name].gap <= measure.MAX_GAP[measure.KIND[name]]
    assert measured["bare"].gap > 0.6       # the same rays see the sky past bare branches


@pytest.mark.parametrize("field, value, allowed", [
    ("radius_exponent", 1.9, r"\[2.0, 3.0\]"), ("radius_exponent", 3.5, r"\[2.0, 3.0\]"),
    ("flare", -0.1, r"\[0.0, 3.0\]"), ("flare", 3.1, r"\[0.0, 3.0\]"),
    ("leaf_orders", 0, r"\[1, 16\]"), ("leaf_orders", 2.5, "integer"),
    ("leaf_cluster", 0, r"\[1, 256\]"), ("leaf_angle", -1.0, r"\[0.0, 90.0\]"),
    ("leaf_angle", 91.0, r"\[0.0, 90.0\]"),
])
def test_new_params_reject(field, value, allowed):
    with pytest.raises(ValueError, match=rf"^{field} must .*{allowed}"):
        TreeParams(**{field: value})


def test_radii_follow_da_vinci_from_the_pipe_areas():
    # r^D is the same multiple of every branch's pipe area, so where the children's areas add
    # up to their parent's, their r^D add up to its r^D; D = 2 is the pipe model's sqrt(a / pi).
    stand = Forest.generate(1, seed=3, preset="oak", iterations=80).stands[0]
    b, d = stand.branches, PRESETS["oak"].params.radius_exponent
    per_area = stand.radii() ** d / b.area
    np.testing.assert_allclose(per_area, per_area[0], rtol=1e-9)
    area_rule = Forest.generate(1, seed=3, params=PRESETS["oak"].params.replace(radius_exponent=2.0),
                                iterations=80).stands[0]
    scale = area_rule.species.params.width_scale * area_rule.traits_per_tree["scale"][0]
    np.testing.assert_allclose(area_rule.radii(), scale * np.sqrt(b.area / np.pi), rtol=1e-12)


def test_flare_is_confined_to_the_trunks_lowest_eighth(renderer):
    # Traced at half the trunk's height, the trunk is as thick with the flare as
    # without it; at the ground it is wider by the flare's factor there.
    params = PRESETS["oak"].params
    diameters = []
    for flare in (params.flare, 0.0):
        forest = Forest.generate(1, bounds=measure.LONE_BOUNDS, seed=2,
                                 params=params.replace(flare=flare), iterations=200)
        mesh = forest.to_mesh()
        axis, bark = measure.trunk(forest, mesh)
        trunk = renderer.prepare(bark)
        height = axis[-1, 1] - axis[0, 1]
        diameters.append([measure.trunk_diameter(trunk, measure.point_on_axis(axis, rise))
                          for rise in (measure.GROUND_HEIGHT, 0.5 * height)])
    (flared_ground, flared_up), (plain_ground, plain_up) = diameters
    assert flared_up == pytest.approx(plain_up, rel=1e-4)
    assert flared_ground / plain_ground == pytest.approx(1.0 + 0.99 * params.flare, rel=0.03)
