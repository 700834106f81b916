"""Trees in real proportions, measured on the traced surface of lone trees; growth itself
unchanged (its branch arrays pinned by hash)."""

import hashlib

import numpy as np
import pytest

from forestcl import Forest, TreeParams
from forestcl.params import PRESETS
from forestcl.trace import measure

# Each preset's Branches arrays for a lone tree of seed 7, hashed before the radius rule and
# the crowns changed: how pipe thickness becomes a mesh must never feed back into growth.
GROWTH_HASHES = {
    "ordinary": "cc84d9f0b51e7a77db58c8b18a5403e2",
    "japanese": "74e7c1592669a4fca56d14da1c57b7bd",
    "northern": "30c505b7ae197aafd3f5dae76970d86e",
    "spruce": "dd1865d4944f6f0615550a0f9de3a087",
    "birch": "68c529949982728747809f387f3a3b66",
    "oak": "e999d5569057337a335ae9ecb428ed25",
    "autumn": "67ee316a9b3ac5deb66b0358facf0502",
    "bare": "a60347958712ed5b4b1293b22a5ef4dc",
}
GROWTH_FIELDS = ("tree", "parent", "child", "depth", "path", "order", "length", "area", "direction")


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_growth_is_pinned(name):
    branches = Forest.generate(1, seed=7, preset=name).stands[0].branches
    digest = hashlib.sha256()
    for field in GROWTH_FIELDS:
        digest.update(getattr(branches, field).tobytes())
    assert digest.hexdigest()[:32] == GROWTH_HASHES[name]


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
