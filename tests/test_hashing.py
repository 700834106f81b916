"""The counter-based hash every random choice comes from: uniforms from keys, in float64 and
float32, and the salts that keep choices apart."""

import numpy as np

from forestcl import hashing
from forestcl.hashing import hash_uniform, tree_keys


def test_float32_uniforms_are_the_top_24_bits_of_the_same_hashes():
    keys = tree_keys(11, 100_000)
    wide, narrow = hash_uniform(keys, 9), hash_uniform(keys, 9, np.float32)
    assert narrow.dtype == np.float32 and narrow.shape == wide.shape
    # Exact in [0, 1): never rounded up to 1, and the same draw as float64's, cut to 24 bits.
    assert narrow.min() >= 0.0 and narrow.max() < 1.0
    np.testing.assert_array_equal(narrow, np.floor(wide * 2.0 ** 24) / 2.0 ** 24)


def test_every_choice_has_a_salt_of_its_own():
    salts = {name: value for name, value in vars(hashing).items() if name.startswith("SALT_")
             and name != "SALT_STRIDE"}
    assert len(set(salts.values())) == len(salts)
