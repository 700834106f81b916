"""The tree inventory: its heights and DBHs against rays traced at each tree on the forest's own
mesh (unique trees, instances, a terrain), its files read back, and bad output paths."""

import csv
import json
import math
import os

import numpy as np
import pytest

from conftest import forestcl
from forestcl import Forest, Terrain
from forestcl.app.recipe import Recipe
from forestcl.model import inventory
from forestcl.trace.measure import lone_tree, measure

BOUNDS = ((-30.0, -30.0), (30.0, 30.0))
MAX_LAYERS = 64
SIDES = 16      # horizontal rays round the trunk, in opposite pairs


def forests():
    return {
        "unique": Forest.generate(5, bounds=BOUNDS, seed=3),
        "instanced": Forest.generate(8, bounds=BOUNDS, seed=4, prototypes=3, preset="oak:0.5,birch:0.5"),
        "terrain": Forest.generate(5, seed=5, preset="birch:0.5,ordinary:0.5",
                                   terrain=Terrain("hills", bounds=BOUNDS, seed=5)),
    }


@pytest.fixture(scope="module", params=["unique", "instanced", "terrain"])
def grown(request, renderer):
    forest = forests()[request.param]
    return forest, forest.inventory(), renderer.prepare(forest.to_mesh())


def first_hits_on(accel, tree: int, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Each ray's distance to its first hit on instance `tree`, stepping past other trees and
    the ground (inf where it never meets the tree)."""
    origins = origins.astype(np.float64).copy()
    travelled = np.zeros(len(origins))
    found = np.full(len(origins), np.inf)
    live = np.arange(len(origins))
    for _ in range(MAX_LAYERS):
        t, instance, _ = accel.intersect_instances(origins[live], directions[live])
        hit = instance >= 0
        mine = hit & (instance == tree)
        found[live[mine]] = travelled[live[mine]] + t[mine]
        step = hit & ~mine
        live, t = live[step], t[step].astype(np.float64)
        if not len(live):
            break
        advance = t + 1e-4
        origins[live] += directions[live] * advance[:, None]
        travelled[live] += advance
    return found


def traced_height(accel, row, tree: int, grid: int = 120) -> float:
    """The top of the tree, from a grid of rays cast down over its crown."""
    reach = row["crown_radius"] * 1.5 + 1.0
    u = np.linspace(-reach, reach, grid)
    gx, gz = np.meshgrid(row["x"] + u, row["z"] + u)
    top = row["y"] + 3.0 * row["height"] + 10.0
    origins = np.column_stack((gx.ravel(), np.full(gx.size, top), gz.ravel()))
    t = first_hits_on(accel, tree, origins, np.tile((0.0, -1.0, 0.0), (len(origins), 1)))
    return float(top - t[np.isfinite(t)].min() - row["y"])


def traced_dbh(accel, row, tree: int) -> float:
    """The trunk's diameter 1.3 over its foot: rays from SIDES sides at that height towards the
    trunk, the median of the opposite pairs' diameters, aimed first at the foot's vertical and
    then at the centre the first hits give."""
    distance = 1.0
    angle = 2.0 * np.pi * np.arange(SIDES) / SIDES
    inward = -np.column_stack((np.cos(angle), np.zeros(SIDES), np.sin(angle)))
    centre = np.array([row["x"], row["y"] + inventory.DBH_HEIGHT, row["z"]])
    for _ in range(2):
        origins = centre - distance * inward
        t = first_hits_on(accel, tree, origins, inward)
        assert np.isfinite(t).all()
        centre = np.median(origins + inward * t[:, None], axis=0)
    half = SIDES // 2
    return float(np.median(2.0 * distance - t[:half] - t[half:]))


def test_heights_and_dbh_match_rays_traced_at_each_tree(grown):
    forest, table, accel = grown
    assert len(table) == forest.n_trees
    for tree, row in enumerate(table):
        height = traced_height(accel, row, tree)
        assert abs(row["height"] - height) <= 0.05 * height, (tree, row["height"], height)
        dbh = traced_dbh(accel, row, tree)
        assert abs(row["dbh"] - dbh) <= 0.15 * dbh, (tree, row["dbh"], dbh)


@pytest.mark.parametrize("preset", ["spruce", "northern", "oak"])
def test_lone_trees_match_the_tree_tracer(renderer, preset):
    """A conifer's branches reach down past 1.3, in the way of rays from outside: here the DBH
    is traced as trace/measure.py does, out of the trunk's axis against its bark alone, and
    the crown's radius from the outline of the first hits of rays cast down."""
    forest = lone_tree(preset, seed=1)
    row, = forest.inventory()
    traced = measure(renderer, forest, grid=60, sky_rays=16)
    assert abs(row["dbh"] - traced.dbh) <= 0.15 * traced.dbh, (row["dbh"], traced.dbh)
    assert abs(row["height"] - traced.height) <= 0.05 * traced.height, (row["height"], traced.height)
    assert abs(row["crown_radius"] - traced.crown_radius) <= 0.1 * traced.crown_radius


def test_rows_are_the_planted_trees_where_they_stand(grown):
    forest, table, _ = grown
    np.testing.assert_allclose(np.column_stack((table["x"], table["y"], table["z"])),
                               forest.positions, atol=1e-6)
    names = [sp.name for sp in forest.mix.species]
    assert list(table["species"]) == [names[k] for k in forest.species_of_tree]
    expected = forest.prototype_of if forest.instanced else np.full(forest.n_trees, -1)
    np.testing.assert_array_equal(table["prototype"], expected)
    # A crown over its base, its leaves in it; an instance of a prototype scaled as it is.
    assert ((0 <= table["crown_base"]) & (table["crown_base"] < table["height"])).all()
    assert (table["leaf_area"] > 0).all() and (table["crown_radius"] > 0).all()
    if forest.instanced:
        scale = np.cbrt(np.linalg.det(forest.transforms[:, :, :3]))
        for p in np.unique(forest.prototype_of):
            rows = np.flatnonzero(forest.prototype_of == p)
            np.testing.assert_allclose(table["height"][rows] / scale[rows],
                                       table["height"][rows[0]] / scale[rows[0]], rtol=1e-9)
            np.testing.assert_allclose(table["leaf_area"][rows] / scale[rows] ** 2,
                                       table["leaf_area"][rows[0]] / scale[rows[0]] ** 2, rtol=1e-9)


def test_a_leafless_crown_is_its_twigs_and_seedlings_have_no_dbh():
    bare = Forest.generate(2, bounds=BOUNDS, seed=1, preset="bare").inventory()
    assert (bare["leaf_area"] == 0).all() and (bare["crown_radius"] > 1).all()
    assert (bare["crown_base"] < bare["height"]).all()
    # A year's shoot: lower than 1.3, no DBH; no leaves yet, no crown.
    seedlings = Forest.generate(2, bounds=BOUNDS, seed=1, iterations=1).inventory()
    assert (seedlings["height"] < inventory.DBH_HEIGHT).all() and np.isnan(seedlings["dbh"]).all()
    assert np.isnan(seedlings["crown_radius"]).all() and (seedlings["leaf_area"] == 0).all()


def read_csv(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_csv_and_json_read_back_the_same_numbers(tmp_path):
    table = Forest.generate(3, bounds=BOUNDS, seed=2, preset="birch:0.5,oak:0.5").inventory()
    table["dbh"][1] = np.nan        # as a seedling's: an empty field, null
    assert inventory.write(table, tmp_path / "trees.csv") == str(tmp_path / "trees.csv")
    rows = read_csv(tmp_path / "trees.csv")
    assert list(rows[0]) == list(inventory.COLUMNS) and len(rows) == len(table)
    inventory.write(table, tmp_path / "trees.json")
    records = json.loads((tmp_path / "trees.json").read_text())
    for row, record, expected in zip(rows, records, table):
        assert row["species"] == record["species"] == expected["species"]
        assert int(row["prototype"]) == record["prototype"] == expected["prototype"] == -1
        for name in inventory.NUMBERS:
            value = float(expected[name])
            if math.isnan(value):
                assert row[name] == "" and record[name] is None
            else:
                assert float(row[name]) == record[name] == value
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


SMALL = ["-n", "4", "--bounds=-30,-30,30,30", "--seed", "6", "--prototypes", "2"]


def test_the_command_writes_the_recipes_inventory(tmp_path):
    out = tmp_path / "trees.csv"
    r = forestcl("inventory", *SMALL, "-o", str(out))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-1] == str(out)
    expected = Recipe.from_dict({"trees": 4, "bounds": [-30, -30, 30, 30], "seed": 6,
                                 "prototypes": 2}).make_forest().inventory()
    rows = read_csv(out)
    assert [float(row["height"]) for row in rows] == expected["height"].tolist()
    assert [int(row["prototype"]) for row in rows] == expected["prototype"].tolist()


def test_a_wind_is_said_to_change_nothing(tmp_path):
    still, windy = tmp_path / "still.json", tmp_path / "windy.json"
    assert forestcl("inventory", *SMALL, "-o", str(still)).returncode == 0
    r = forestcl("inventory", *SMALL, "--wind", "12", "-o", str(windy))
    assert r.returncode == 0 and "warning: the inventory measures the trees standing still" in r.stderr
    assert windy.read_bytes() == still.read_bytes()


@pytest.mark.parametrize("name", ["trees.txt", "trees", "trees.csv.gz"])
def test_a_bad_suffix_is_named_and_nothing_is_written(tmp_path, name):
    r = forestcl("inventory", *SMALL, "-o", str(tmp_path / name))
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        f"forestcl: error: -o/--output must end in one of .csv, .json, got {str(tmp_path / name)!r}"]
    assert os.listdir(tmp_path) == []


def test_a_failed_run_leaves_the_old_table(tmp_path):
    out = tmp_path / "trees.json"
    out.write_text("old")
    r = forestcl("inventory", "-n", "4", "--preset", "nonsense", "-o", str(out))
    assert r.returncode == 2 and "--preset" in r.stderr
    assert out.read_text() == "old" and os.listdir(tmp_path) == ["trees.json"]
