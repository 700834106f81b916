"""Counter-based hashing: every random choice in forestcl is a pure function of a uint64 key,
so growth, placement and terrain noise are the same whatever order they run in.

A tree's key comes from the forest's seed and the tree's number (`tree_keys`); a branch's from
its tree's key, its path from the root and a salt that names the choice (`branch_keys`). The
salts of every choice are listed here, so that no two choices draw the same numbers.

Imports numpy only: every stage may use it.
"""

from __future__ import annotations

import numpy as np


# Keys hashed per step of hash_uniform: its uint64 temporaries then stay in the caches, which
# is several times faster for millions of keys than one pass over the whole.
HASH_BATCH = 1 << 15

# Odd 64-bit multipliers that spread consecutive integers over the whole key space before
# mix64: the golden ratio's (Weyl sequence) for the lanes of one key, two others for the trees
# of one seed and the salts of one branch, so the three never line up.
LANE_STRIDE = 0x9E3779B97F4A7C15
TREE_STRIDE = 0xD1B54A32D192ED03
SALT_STRIDE = 0xA24BAED4963EE407

# Salts of branch_keys, one per random choice; a new choice takes a number of its own.
SALT_SPLIT = 1              # model/tree.py: a split's noise and which side its children take
SALT_LEAVES = 2             # model/stand.py: the leaf cards at a tip (place and orientation)
SALT_PHYLLOTAXIS = 3        # model/tree.py: the angle a tree's spiral of side branches starts at
SALT_JITTER = 7             # model/stand.py: a tree's jittered parameters (variation)
SALT_SPECIES = 11           # model/forest.py: which species a site gets
SALT_PROTOTYPE_CHOICE = 12  # model/forest.py: which of its species' prototypes a site holds
SALT_PROTOTYPE_KEYS = 13    # model/forest.py: the prototypes' own keys
SALT_COVER_PLACEMENT = 14   # model/cover.py: the ground cover's sites
SALT_COVER_CHOICE = 15      # model/cover.py: a plant's kind, variant, turn and size
SALT_COVER_PROTOTYPES = 16  # model/cover.py: the plants' prototypes
SALT_SURROUND_SITES = 17    # model/surround.py: the sites of the trees beyond the bounds
SALT_SURROUND = 18          # model/surround.py: their species, prototypes, turns and sizes;
                            # the canopy's species
SALT_CANOPY = 19            # model/surround.py: the canopy's crowns
SALT_WIND = 20              # model/wind.py: a tree's and a branch's oscillators (phase, pace)
SALT_WIND_LEAVES = 21       # model/wind.py: a leaf's flutter
SALT_WIND_GUSTS = 22        # model/wind.py: the gusts' waves over the forest
SALT_WIND_MOMENTS = 23      # model/wind.py: which posed moment of its prototype an instance takes


def mix64(x: np.ndarray) -> np.ndarray:
    """SplitMix64's finaliser: a bijective avalanche of uint64 keys."""
    x = np.array(x, dtype=np.uint64)        # a copy, mixed in place
    with np.errstate(over="ignore"):
        x ^= x >> np.uint64(30)
        x *= np.uint64(0xBF58476D1CE4E5B9)
        x ^= x >> np.uint64(27)
        x *= np.uint64(0x94D049BB133111EB)
        x ^= x >> np.uint64(31)
    return x


def hash_uniform(key: np.ndarray, count: int, dtype=np.float64) -> np.ndarray:
    """`count` uniforms in [0, 1) for every uint64 key: (len(key), count) of `dtype`, float64
    from the hash's top 53 bits or float32 from its top 24, exactly."""
    key = np.asarray(key, dtype=np.uint64)
    bits = np.finfo(dtype).nmant + 1
    out = np.empty((len(key), count), dtype)
    lane = np.arange(1, count + 1, dtype=np.uint64)
    for a in range(0, len(key), HASH_BATCH):
        with np.errstate(over="ignore"):
            lanes = key[a:a + HASH_BATCH, None] * np.uint64(LANE_STRIDE) + lane
        np.multiply(mix64(lanes) >> np.uint64(64 - bits), 2.0 ** -bits, out=out[a:a + HASH_BATCH],
                    casting="same_kind")
    return out


def tree_keys(seed: int, n: int) -> np.ndarray:
    """One uint64 key per tree, derived from the forest seed."""
    with np.errstate(over="ignore"):
        base = mix64(np.array([seed & 0xFFFFFFFFFFFFFFFF], dtype=np.uint64))
        return mix64(base + np.arange(n, dtype=np.uint64) * np.uint64(TREE_STRIDE))


def branch_keys(tree_key: np.ndarray, path: np.ndarray, salt: int) -> np.ndarray:
    """A key per branch from its tree's key, its path from the root and a purpose salt (one of
    the SALT_ constants above)."""
    with np.errstate(over="ignore"):
        return mix64(tree_key ^ mix64(path.astype(np.uint64) + np.uint64(salt) * np.uint64(SALT_STRIDE)))
