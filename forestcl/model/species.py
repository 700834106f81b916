"""Species mixes: which preset each tree of a forest is, and how prototypes are shared out.

A mix maps preset names to shares. A share is a number (the same everywhere) or a function
of the site, like `density`: `share(x, z, height, slope)` takes numpy arrays and gives a
weight >= 0 per site, so conifers can take the heights and birches the valleys. At each site
the shares are normalised and one species is drawn from them by a hash of the site's key, so
the same forest comes out of the same seed.

Imports params; nothing from geometry/, trace/ or app/.
"""

from __future__ import annotations

from dataclasses import dataclass
from numbers import Real
from typing import Mapping

import numpy as np

from ..params import PRESETS, TreeParams, preset as find_preset


@dataclass(frozen=True)
class Species:
    """A tree look in a forest: a name, its parameters and how many growth steps show it best."""

    name: str
    params: TreeParams
    iterations: int


def parse_mix(text: str) -> dict[str, float]:
    """'northern:0.6,birch:0.3,oak:0.1' as {name: share}; a bare name has share 1."""
    mix = {}
    for part in text.split(","):
        name, sep, share = part.strip().partition(":")
        if name in mix:
            raise ValueError(f"preset {name!r} is named twice in the mix {text!r}")
        try:
            mix[name] = float(share) if sep else 1.0
        except ValueError:
            raise ValueError(f"a mix's share must be a number, got {share!r} for {name!r} "
                             f"(write NAME:SHARE,NAME:SHARE, e.g. northern:0.6,birch:0.4)") from None
    return mix


# Where no preset is given on land with a tree line, the species follow the height as in the
# Alps' montane and subalpine belts: birches (broadleaves) in the valleys give way to spruces
# (conifers) between these shares of the way up to the tree line.
BROADLEAF_TOP = (0.25, 0.75)


def default_species(terrain=None):
    """The mix planted when no preset is given: "ordinary", or on a terrain (a Terrain) with a
    tree line (mountains) birch low and spruce high, as shares of (x, z, height, slope)."""
    if terrain is None or terrain.shape.tree_line is None or terrain.shape.height == 0.0:
        return "ordinary"
    low, high = (terrain.y + f * terrain.shape.tree_line * terrain.shape.height for f in BROADLEAF_TOP)

    def spruce(x, z, height, slope):
        w = np.clip((height - low) / (high - low), 0.0, 1.0)
        return w * w * (3.0 - 2.0 * w)

    return {"birch": lambda *site: 1.0 - spruce(*site), "spruce": spruce}


class SpeciesMix:
    """The species of a forest and their shares (numbers or functions of the site)."""

    def __init__(self, species: tuple[Species, ...], shares: tuple):
        self.species = species
        self.shares = shares

    @classmethod
    def of(cls, preset=None, params: TreeParams | None = None, terrain=None) -> "SpeciesMix":
        """From Forest.generate's `preset` (a name, 'name:share,...', a mapping of names to
        shares, or a SpeciesMix) or `params` (one species, "custom"); when neither is given,
        default_species(terrain)."""
        if isinstance(preset, SpeciesMix) and params is None:
            return preset
        if params is not None and preset is not None:
            raise ValueError("give params or preset, not both "
                             "(to adjust a preset: PRESETS[name].params.replace(...))")
        if params is not None:
            if not isinstance(params, TreeParams):
                raise ValueError(f"params must be a TreeParams, got {type(params).__name__}")
            return cls((Species("custom", params, PRESETS["ordinary"].iterations),), (1.0,))
        if preset is None:
            preset = default_species(terrain)
        if isinstance(preset, str):
            preset = parse_mix(preset) if ("," in preset or ":" in preset) else {preset: 1.0}
        if not isinstance(preset, Mapping) or not preset:
            raise ValueError(f"preset must be a preset name or a mapping of preset names to "
                             f"shares, e.g. {{'northern': 0.6, 'birch': 0.4}}; got {preset!r}")
        species, shares = [], []
        for name, share in preset.items():
            chosen = find_preset(name)
            if callable(share):
                shares.append(share)
            elif isinstance(share, Real) and not isinstance(share, bool) and np.isfinite(share) \
                    and share >= 0:
                shares.append(float(share))
            else:
                raise ValueError(f"the share of {name!r} must be a number >= 0 or a function "
                                 f"of (x, z, height, slope), got {share!r}")
            species.append(Species(name, chosen.params, chosen.iterations))
        if all(not callable(s) for s in shares) and sum(shares) <= 0:
            raise ValueError(f"the shares of the mix {dict(preset)} sum to 0; give at least one "
                             f"a share above 0")
        return cls(tuple(species), tuple(shares))

    def __len__(self) -> int:
        return len(self.species)

    def replace_params(self, **changes) -> "SpeciesMix":
        """The same mix with `changes` applied to every species' parameters."""
        return SpeciesMix(tuple(Species(s.name, s.params.replace(**changes), s.iterations)
                                for s in self.species), self.shares)

    def weights(self, x, z, height, slope) -> np.ndarray:
        """float64 (n, S): each species' share at each site, normalised per site."""
        n = len(x)
        w = np.empty((n, len(self)))
        for k, (sp, share) in enumerate(zip(self.species, self.shares)):
            if callable(share):
                try:
                    v = np.asarray(share(x, z, height, slope), dtype=np.float64)
                except (TypeError, ValueError):
                    v = np.full(n, np.nan)       # not numbers: reported below
                if v.shape == ():
                    v = np.full(n, float(v))
                if v.shape != (n,) or not np.isfinite(v).all() or (v < 0).any():
                    raise ValueError(f"the share function of {sp.name!r} must return one finite "
                                     f"value >= 0 per site")
                w[:, k] = v
            else:
                w[:, k] = share
        total = w.sum(axis=1)
        empty = ~(total > 0)
        if empty.any():
            i = int(np.flatnonzero(empty)[0])
            raise ValueError(f"the species shares sum to 0 at {int(empty.sum())} site(s), the "
                             f"first at x={x[i]:g}, z={z[i]:g}: every site needs a share above 0 "
                             f"(thin the trees with density instead)")
        return w / total[:, None]

    def choose(self, x, z, height, slope, u: np.ndarray) -> np.ndarray:
        """int64 (n,): a species per site, drawn by the uniforms u (n,) from its shares."""
        if len(self) == 1 and not callable(self.shares[0]):
            return np.zeros(len(x), np.int64)
        cumulative = np.cumsum(self.weights(x, z, height, slope), axis=1)
        return np.minimum((u[:, None] >= cumulative).sum(axis=1), len(self) - 1)

    def allocate(self, prototypes: int, counts: np.ndarray) -> np.ndarray:
        """int64 (prototypes,): the species of each prototype, shared out by the number of
        trees of each species (counts (S,)), at least one for every species that has trees."""
        planted = np.flatnonzero(counts)
        if prototypes < len(planted):
            names = ", ".join(self.species[k].name for k in planted)
            raise ValueError(f"prototypes must be at least the number of species planted "
                             f"({len(planted)}: {names}), got {prototypes}")
        ideal = prototypes * counts / counts.sum()
        take = np.where(counts > 0, np.maximum(1, np.floor(ideal)), 0).astype(np.int64)
        # Largest remainder first; a species already given its one forced prototype waits.
        while take.sum() > prototypes:
            over = np.where(take > 1, take - ideal, -np.inf)
            take[np.argmax(over)] -= 1
        remainder = np.where(counts > 0, ideal - take, -np.inf)
        for k in np.argsort(-remainder, kind="stable")[: prototypes - take.sum()]:
            take[k] += 1
        return np.repeat(np.arange(len(self)), take)

