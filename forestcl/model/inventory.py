"""The tree inventory: a forester's table of the planted trees, measured on their geometry.

Every number comes from the trees as they are meshed, not from the parameters they were grown
with: the bark's rings as model/stand.py places them and the triangles of each tree's mesh
(for an instance, its prototype's, carried through the instance's transform). A row per
planted tree (the surround's are scenery and stay out), in the forest's order:

- species: the species' name (the mix's, "custom" for bare params): names keep their
  meaning in a CSV or JSON read without the forest, which an index into the mix would not.
- x, y, z: the trunk's foot, where its root branch starts, at the ground.
- height: from the foot up to the highest vertex of the tree's mesh.
- dbh: the trunk's diameter at DBH_HEIGHT (1.3) over its foot, as a forester's tape gives it:
  the girth of the bark's tube there over pi, the tube a polygon of ring_segments corners on
  a circle whose radius runs linearly between the trunk's rings (the chain of thicker
  children from the root flare up), which is also a caliper's width averaged over every
  direction. NaN where the trunk stops short of 1.3, as foresters measure no DBH there.
- crown_radius: over SECTORS equal sectors round the vertical through the foot (turned with
  the tree), the mean of each sector's farthest crown point, horizontally: the mean of radii
  to the drip line that a forester paces out. A sector with no crown point counts 0.
- crown_base: the height over the foot of the lowest crown point, the lowest live foliage
  (0 where it reaches the ground).
- leaf_area: one-sided, the leaf cards' area times the share of a card its outline keeps
  (what the kernels cut out of it), so a card of a spray counts only its leaves.
- prototype: the prototype a tree is an instance of, -1 for a unique tree.

The crown points are the leaf cards' corners; a species without leaves (the bare preset) has
the ends of the twigs that would carry them (Stand.leafy_twigs) instead.

Imports files, geometry/ and model.stand; nothing from trace/ or app/.
"""

from __future__ import annotations

import csv
import io
import json
import math

import numpy as np

from ..files import output_path, write_atomic
from ..geometry.instances import apply
from ..geometry.leaves import outline_image
from ..geometry.mesh import Mesh
from .stand import Stand

DBH_HEIGHT = 1.3
SECTORS = 16
FORMATS = (".csv", ".json")
COLUMNS = ("species", "x", "y", "z", "height", "dbh", "crown_radius", "crown_base", "leaf_area",
           "prototype")
NUMBERS = COLUMNS[1:-1]


def outline_share(material) -> float:
    """The share of a leaf material's card that its outline keeps (1 for a plain card)."""
    if material.outline == "card":
        return 1.0
    return float(outline_image(material.outline, material.leaves_per_card)[..., 0].mean() / 255.0)


def trunk_dbh(stand: Stand) -> tuple[np.ndarray, np.ndarray]:
    """Each tree's foot (k, 3) and its DBH (k,), NaN where the trunk is lower than
    DBH_HEIGHT, in the stand's own frame, from the rings stand.mesh_parts places."""
    start, length = stand.spans()
    chains = stand.bark_chains(length)
    foot = start[stand.branches.roots]
    dbh = np.full(len(foot), np.nan)
    if not len(chains.roots):       # seedlings that have not grown yet: no bark
        return foot, dbh
    rings = stand.bark_rings(chains, start, length)
    steps, _, _ = stand.trunks(chains, length)
    # The trunk's tube from the ring at the ground up: the flare's rings, then ring i closing
    # trunk branch i (model/stand.py's numbering).
    tube = np.vstack((chains.foot_rings[1:], steps))
    rise = np.where(tube >= 0, rings.centre[np.maximum(tube, 0), 1] - rings.centre[tube[0], 1], -np.inf)
    above = rise >= DBH_HEIGHT
    reached = above.any(axis=0)
    k = np.argmax(above, axis=0)[reached]
    col = np.flatnonzero(reached)
    lo, hi = tube[k - 1, col], tube[k, col]
    w = (DBH_HEIGHT - rise[k - 1, col]) / (rise[k, col] - rise[k - 1, col])
    radius = rings.radius[lo] + w * (rings.radius[hi] - rings.radius[lo])
    # A ring is meshed as a polygon of ring_segments corners on its circle: its girth over pi.
    segments = stand.species.params.ring_segments
    dbh[stand.branches.tree[chains.roots[col]]] = 2.0 * radius * segments / np.pi * np.sin(np.pi / segments)
    return foot, dbh


def _per_object(values: np.ndarray, objects: np.ndarray, n: int, reduce, empty: float) -> np.ndarray:
    """reduce (a ufunc) of `values` grouped by `objects` (ascending), `empty` for none."""
    out = np.full(n, empty)
    if len(values):
        first = np.flatnonzero(np.r_[True, objects[1:] != objects[:-1]])
        out[objects[first]] = reduce.reduceat(values, first)
    return out


def crown_measures(points: np.ndarray, objects: np.ndarray, foot: np.ndarray) -> tuple:
    """Crown radius and base (over the foot) of each object from its crown points (P, 3),
    `objects` (P,) ascending, and its foot (O, 3); NaN for an object with none."""
    n = len(foot)
    offset = points - foot[objects]
    reach = np.hypot(offset[:, 0], offset[:, 2])
    sector = ((np.arctan2(offset[:, 2], offset[:, 0]) + np.pi) * (SECTORS / (2 * np.pi))).astype(np.int64)
    farthest = np.zeros((n, SECTORS))
    np.maximum.at(farthest, (objects, np.minimum(sector, SECTORS - 1)), reach)
    has = np.bincount(objects, minlength=n) > 0
    radius = np.where(has, farthest.mean(axis=1), np.nan)
    # Cards that droop under the ground (a spruce's lowest) are hidden in it: the crown reaches down to 0.
    base = np.maximum(_per_object(offset[:, 1], objects, n, np.minimum, np.nan), 0.0)
    return radius, base


def measure(stands: list, trees: Mesh, leaf_ids) -> dict:
    """Each object's measures in its own frame (a tree where it stands, or a prototype at the
    origin), from the stands, the trees' Mesh (an object each, no ground) and the leaves'
    material ids: a dict of COLUMNS' arrays but prototype."""
    objects = trees.n_objects
    out = {"species": np.empty(objects, object)}
    foot = np.zeros((objects, 3))
    dbh = np.full(objects, np.nan)
    twig_ends, twig_objects = [np.zeros((0, 3))], [np.zeros(0, np.int64)]
    for stand in stands:
        feet, sizes = trunk_dbh(stand)
        foot[stand.objects], dbh[stand.objects] = feet, sizes
        out["species"][stand.objects] = stand.species.name
        if not stand.species.params.leaves_per_branch:
            twigs = stand.leafy_twigs()
            start, length = stand.spans()
            twig_ends.append(start[twigs] + stand.branches.direction[twigs] * length[twigs, None])
            twig_objects.append(stand.objects[stand.branches.tree[twigs]])
    corners = trees.triangles.reshape(-1, 3).astype(np.float64)
    corner_objects = np.repeat(trees.object_ids, 3)
    top = _per_object(corners[:, 1], corner_objects, objects, np.maximum, np.nan)
    leaf = np.isin(trees.material_ids, leaf_ids)
    # The crown points in object order: cards' corners and the bare species' twig ends.
    points = np.concatenate([corners[np.repeat(leaf, 3)], *twig_ends])
    point_objects = np.concatenate([corner_objects[np.repeat(leaf, 3)], *twig_objects])
    order = np.argsort(point_objects, kind="stable")
    crown_radius, crown_base = crown_measures(points[order], point_objects[order], foot)
    cards = trees.triangles[leaf].astype(np.float64)
    share = np.array([outline_share(m) for m in trees.materials])[trees.material_ids[leaf]]
    area = 0.5 * np.linalg.norm(np.cross(cards[:, 1] - cards[:, 0], cards[:, 2] - cards[:, 0]), axis=1)
    out.update(x=foot[:, 0], y=foot[:, 1], z=foot[:, 2], height=top - foot[:, 1], dbh=dbh,
               crown_radius=crown_radius, crown_base=crown_base,
               leaf_area=np.bincount(trees.object_ids[leaf], area * share, minlength=objects))
    return out


def table(stands: list, trees: Mesh, leaf_ids,
          prototype_of: np.ndarray | None = None, transforms: np.ndarray | None = None) -> np.ndarray:
    """The inventory (see the module's docstring) as a structured array, a row per tree: of
    unique trees (trees' objects are the trees), or with `prototype_of` (N,) and
    `transforms` (N, 3, 4) of instances of the trees' objects, each turned about the
    vertical and scaled uniformly, as a forest places them."""
    n_objects = trees.n_objects
    own = measure(stands, trees, leaf_ids)
    if prototype_of is None:
        rows, scale = own, np.ones(n_objects)
        prototype = np.full(n_objects, -1)
    else:
        rows = {name: values[prototype_of] for name, values in own.items()}
        m = np.asarray(transforms, np.float64)
        scale = np.cbrt(np.abs(np.linalg.det(m[:, :, :3])))
        foot = np.column_stack((own["x"], own["y"], own["z"]))[prototype_of]
        rows["x"], rows["y"], rows["z"] = apply(m, foot[:, None])[:, 0].T
        prototype = np.asarray(prototype_of)
    width = max((len(s) for s in own["species"]), default=1)
    out = np.empty(len(prototype), dtype=[("species", f"U{width}")]
                   + [(name, np.float64) for name in NUMBERS] + [("prototype", np.int64)])
    out["species"], out["prototype"] = rows["species"], prototype
    for name in ("x", "y", "z"):
        out[name] = rows[name]
    for name in ("height", "dbh", "crown_radius", "crown_base"):
        out[name] = rows[name] * scale
    out["leaf_area"] = rows["leaf_area"] * scale ** 2
    return out


def _number(value: float):
    """A float as JSON takes it: None for NaN."""
    return None if math.isnan(value) else float(value)


def to_csv(inventory: np.ndarray) -> bytes:
    """A header of COLUMNS, then a line per tree; numbers as Python's repr writes them (the
    shortest that reads back the same float), an empty field where one is NaN."""
    text = io.StringIO()
    writer = csv.writer(text, lineterminator="\n")
    writer.writerow(COLUMNS)
    for row in inventory.tolist():
        writer.writerow(["" if isinstance(v, float) and math.isnan(v) else repr(v) if isinstance(v, float)
                         else v for v in row])
    return text.getvalue().encode()


def to_json(inventory: np.ndarray) -> bytes:
    """A list of records, one per tree, keyed by COLUMNS; null where a number is NaN."""
    records = [{"species": species, **{k: _number(v) for k, v in zip(NUMBERS, numbers)},
                "prototype": prototype}
               for species, *numbers, prototype in inventory.tolist()]
    return (json.dumps(records, indent=1) + "\n").encode()


def write(inventory: np.ndarray, path, parameter: str = "path") -> str:
    """Write the inventory as .csv or .json, atomically; returns the path written."""
    path = output_path(path, FORMATS, parameter)
    data = to_csv(inventory) if path.suffix.lower() == ".csv" else to_json(inventory)
    write_atomic({path: data})
    return str(path)
