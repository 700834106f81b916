"""Trees in real proportions, measured on the traced surface of lone trees; growth itself
unchanged (its branch arrays pinned by hash)."""

import hashlib

import pytest

from forestcl import Forest
from forestcl.params import PRESETS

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
