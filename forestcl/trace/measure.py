"""A forester's measures of lone trees, taken by tracing rays against their traced surface.

Nothing here reads the parameters a tree was grown with: the trunk's diameter is where rays
from the trunk's axis leave the bark, the height is the highest surface under a grid of
rays cast down, and the crown's density is the share of rays from under it that reach the
sky. Only the trunk's axis (where the rays start) and which bands of bark are the trunk's are
taken from the branches.

- height: the top of the tree over its base.
- dbh: the trunk's diameter at DBH_HEIGHT over its base (the forester's 1.3 m), from
  TRUNK_RAYS rays out of the axis against the trunk's own bark, each opposite pair a
  diameter, the median of them.
- flare: the trunk's diameter at GROUND_HEIGHT over its base, over the dbh.
- gap: the gap fraction seen upward: the share of rays from SKY_RISE over the ground, under
  the inner half of the crown, within SKY_CONE degrees of the zenith (uniform over that
  solid angle), that hit nothing.
- lai: the leaf area index, one-sided leaf area over the crown's projected area, from the
  leaf hits counted along vertical rays over the crown (stepping past each hit): for leaves
  turned every way at random a vertical line meets G = 0.5 of the leaf area over it.

Imports model and the Renderer's ray queries; nothing from app/.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.forest import Forest
from ..params import BARK, LEAF

DBH_HEIGHT = 1.3
GROUND_HEIGHT = 0.01
TRUNK_RAYS = 32
SKY_RISE, SKY_CONE, SKY_RAYS = 0.5, 30.0, 8192
GRID = 160                  # rays cast down across the tree's footprint, per side
SECTORS = 16                # the crown's radius: the mean over sectors round the trunk
LEAF_PROJECTION = 0.5       # G of a spherical leaf angle distribution
MAX_LAYERS = 400            # hits stepped past along one vertical ray, at most
LONE_BOUNDS = ((-40.0, -40.0), (40.0, 40.0))

# Real trees, for each kind of preset: slenderness (height / DBH) and the most sky seen
# upward that a crown of the kind lets through; and the flare's diameter at the ground over
# the DBH.
SLENDERNESS = {"broadleaf": (20.0, 60.0), "oak": (15.0, 40.0), "birch": (40.0, 100.0),
               "conifer": (40.0, 100.0)}
MAX_GAP = {"broadleaf": 0.30, "oak": 0.30, "birch": 0.45, "conifer": 0.30}
FLARE = (1.05, 1.9)
KIND = {"ordinary": "broadleaf", "japanese": "broadleaf", "autumn": "broadleaf",
        "bare": "broadleaf", "oak": "oak", "birch": "birch", "northern": "conifer",
        "spruce": "conifer"}


@dataclass(frozen=True)
class TreeMeasures:
    """One lone tree's measures (see the module's docstring), its crown's radius and its
    triangles: all and those of leaves."""

    height: float
    dbh: float
    flare: float
    gap: float
    lai: float
    crown_radius: float
    triangles: int
    leaf_triangles: int

    @property
    def slenderness(self) -> float:
        return self.height / self.dbh


def lone_tree(preset: str, seed: int) -> Forest:
    """One tree of `preset` grown alone on flat ground, as `forestcl render` grows its trees."""
    return Forest.generate(1, bounds=LONE_BOUNDS, seed=seed, preset=preset)


def trunk(forest: Forest, mesh) -> tuple[np.ndarray, np.ndarray]:
    """The lone tree's trunk: its axis as a polyline float64 (K, 3) from its base up the chain
    of thicker children (through a whorl's joints), and the triangles of its bark's bands
    (those closing a branch of that chain, and the root flare's), to trace alone: a ray from
    the axis then meets no side branch's start hidden inside the trunk."""
    stand = forest.stands[0]
    b = stand.branches
    start, length = stand.spans()
    chain = [int(b.roots[0])]
    while b.child[chain[-1]] >= 0:
        a = int(b.child[chain[-1]])
        chain.append(a + 1 if b.area[a + 1] > b.area[a] else a)
    chain = np.array(chain)
    axis = np.vstack((start[chain[:1]], start[chain] + b.direction[chain] * length[chain, None]))
    _, lo, hi, _ = stand.bark_tubes(start, length)
    bands = mesh.triangles[(mesh.object_ids == 0) & (mesh.material_ids == BARK)]
    bands = bands.reshape(len(hi), -1, 3, 3)
    on_trunk = np.isin(hi, chain) | (hi >= len(b))     # the flare's rings follow the branches'
    return axis, bands[on_trunk].reshape(-1, 3, 3)


def point_on_axis(axis: np.ndarray, rise: float) -> np.ndarray:
    """The point of the trunk's polyline `rise` over its base, by height (the trunk rises)."""
    y = axis[:, 1] - axis[0, 1]
    k = int(np.clip(np.searchsorted(y, rise), 1, len(y) - 1))
    w = (rise - y[k - 1]) / max(y[k] - y[k - 1], 1e-12)
    return axis[k - 1] + w * (axis[k] - axis[k - 1])


def trunk_diameter(accel, centre: np.ndarray) -> float:
    """The median of the diameters that horizontal rays out of `centre` (on the axis) give."""
    angle = np.pi * np.arange(TRUNK_RAYS) / (TRUNK_RAYS // 2)
    directions = np.column_stack((np.cos(angle), np.zeros(TRUNK_RAYS), np.sin(angle)))
    t, _ = accel.intersect(np.repeat(centre[None], TRUNK_RAYS, axis=0), directions)
    half = TRUNK_RAYS // 2
    return float(np.median(t[:half] + t[half:]))


def trace_layers(accel, origins: np.ndarray, directions: np.ndarray, is_leaf: np.ndarray,
                 in_tree: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Along each ray, the leaf hits on the tree (stepping past every hit until the ray leaves
    the tree) and the first hit's point on the tree (NaN where it misses the tree)."""
    origins = origins.astype(np.float64)
    count = np.zeros(len(origins), np.int64)
    first = np.full(origins.shape, np.nan)
    live = np.arange(len(origins))
    for layer in range(MAX_LAYERS):
        t, prim = accel.intersect(origins[live], directions[live])
        hit = prim >= 0
        hit[hit] = in_tree[prim[hit]]
        live, t, prim = live[hit], t[hit].astype(np.float64), prim[hit]
        if not len(live):
            break
        point = origins[live] + directions[live] * t[:, None]
        if layer == 0:
            first[live] = point
        count[live] += is_leaf[prim]
        # Just past the hit, by a step that float32 keeps at the point's magnitude.
        origins[live] = point + directions[live] * (1e-5 * (1.0 + np.abs(point).max(axis=1)))[:, None]
    return count, first


def measure(renderer, forest: Forest, grid: int = GRID, sky_rays: int = SKY_RAYS) -> TreeMeasures:
    """The measures of a lone tree (object 0 of forest.to_mesh(), on flat ground), with
    `grid` rays a side cast down and `sky_rays` cast up (fewer for a quicker, rougher look)."""
    mesh = forest.to_mesh()
    accel = renderer.prepare(mesh)
    in_tree = mesh.object_ids == 0
    is_leaf = in_tree & (mesh.material_ids == LEAF)     # a lone tree is the first species
    axis, bark = trunk(forest, mesh)
    base = axis[0]
    trunk_alone = renderer.prepare(bark)
    dbh = trunk_diameter(trunk_alone, point_on_axis(axis, DBH_HEIGHT))
    ground = trunk_diameter(trunk_alone, point_on_axis(axis, GROUND_HEIGHT))

    # Down across the tree's footprint: its top, its crown's outline and its leaf layers.
    corners = mesh.triangles[in_tree].reshape(-1, 3)
    low, high = corners.min(axis=0).astype(np.float64), corners.max(axis=0).astype(np.float64)
    u = (np.arange(grid) + 0.5) / grid
    gx, gz = np.meshgrid(low[0] + u * (high[0] - low[0]), low[2] + u * (high[2] - low[2]))
    top = high[1] + 1.0
    origins = np.column_stack((gx.ravel(), np.full(gx.size, top), gz.ravel()))
    down = np.tile((0.0, -1.0, 0.0), (len(origins), 1))
    leaves, first = trace_layers(accel, origins, down, is_leaf, in_tree)
    covered = ~np.isnan(first[:, 0])
    height = float(np.nanmax(first[:, 1]) - base[1])
    offset = first[covered][:, [0, 2]] - base[[0, 2]]
    sector = ((np.arctan2(offset[:, 1], offset[:, 0]) + np.pi) / (2 * np.pi) * SECTORS).astype(int)
    reach = np.zeros(SECTORS)
    np.maximum.at(reach, np.minimum(sector, SECTORS - 1), np.hypot(offset[:, 0], offset[:, 1]))
    crown_radius = float(reach.mean())
    inside = np.hypot(gx.ravel() - base[0], gz.ravel() - base[2]) <= crown_radius
    lai = float(leaves[inside].mean() / LEAF_PROJECTION)

    # Up from under the inner half of the crown, within the cone round the zenith.
    rng = np.random.default_rng(1)
    r = 0.5 * crown_radius * np.sqrt(rng.uniform(size=sky_rays))
    phi = rng.uniform(0.0, 2.0 * np.pi, sky_rays)
    origins = np.column_stack((base[0] + r * np.cos(phi), np.full(sky_rays, base[1] + SKY_RISE),
                               base[2] + r * np.sin(phi)))
    cos_theta = 1.0 - rng.uniform(size=sky_rays) * (1.0 - np.cos(np.radians(SKY_CONE)))
    sin_theta = np.sqrt(1.0 - cos_theta * cos_theta)
    psi = rng.uniform(0.0, 2.0 * np.pi, sky_rays)
    up = np.column_stack((sin_theta * np.cos(psi), cos_theta, sin_theta * np.sin(psi)))
    gap = 1.0 - float(accel.occluded(origins, up, 1e30).mean())
    return TreeMeasures(height, dbh, ground / dbh, gap, lai, crown_radius, int(in_tree.sum()),
                        int(is_leaf.sum()))
