"""A million trees: the memory check that refuses what a machine cannot hold, a million-tree
scene placed and made the same twice, terrains past 1,024 cells a side."""

import hashlib
import os
import re

import numpy as np
import pytest
from scipy.spatial import cKDTree

from conftest import forestcl
from forestcl import Forest, Renderer, Terrain
from forestcl.model.forest import (BYTES_PER_INSTANCE, MAX_TREES, check_memory, machine_memory,
                                   memory_needed)
from forestcl.model.placement import exclusion_radius

MILLION = 1_000_000
KM6 = ((-3000.0, -3000.0), (3000.0, 3000.0))


def digest(*arrays) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def test_machine_memory_is_the_kernels():
    total, available = machine_memory()
    assert total == os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    assert 0 < available <= total


def test_the_estimate_grows_with_what_the_forest_holds():
    small = memory_needed(10_000, KM6, 64)
    assert memory_needed(MILLION, KM6, 64) > small
    assert memory_needed(10_000, KM6, None) > small                 # every tree grown
    assert memory_needed(10_000, KM6, 64, terrain_cells=2048 ** 2) > small
    assert memory_needed(10_000, KM6, 64, surround=True) > small   # the trees round it


def test_a_forest_too_big_for_the_memory_is_refused_naming_the_parameter_and_the_estimate():
    need = memory_needed(MILLION, KM6, 64, 2048 ** 2, True)
    with pytest.raises(ValueError) as refused:
        check_memory("n_trees", MILLION, KM6, 64, 2048 ** 2, True, memory=(8e9, need - 1e8))
    message = str(refused.value)
    assert message.startswith("n_trees=1,000,000 needs about ")
    assert f"{need / 1e9:.1f} GB" in message
    assert f"{(need - 1e8) / 1e9:.1f} GB available of 8.0 GB" in message
    assert "64 prototypes" in message and f"{2048 ** 2:,} cells" in message
    # What fits is let through.
    check_memory("n_trees", MILLION, KM6, 64, 2048 ** 2, True, memory=(8e9, need + 1e8))
    # Seedlings take no grown trees' memory, and unique trees no more than growth allows.
    assert memory_needed(10_000, KM6, None, grown=False) < memory_needed(10_000, KM6, 64)
    assert memory_needed(10_000, KM6, None) == memory_needed(20_000, KM6, None) - BYTES_PER_INSTANCE * 10_000


def test_generate_refuses_before_any_work_with_the_machines_memory():
    # Far more than any machine this runs on has (about 3 TB).
    assert memory_needed(MAX_TREES, KM6, 64) > machine_memory()[0]
    with pytest.raises(ValueError, match=r"^n_trees=1,073,741,824 needs about [\d.]+ GB of memory "
                                         r"\(64 prototypes\), and this machine has [\d.]+ GB "
                                         r"available of [\d.]+ GB"):
        Forest.generate(MAX_TREES, bounds=KM6, prototypes=64)
    with pytest.raises(ValueError, match=r"n_trees must be an integer in \[1, 1073741824\]"):
        Forest.generate(MAX_TREES + 1, bounds=KM6)


def test_the_command_line_refuses_naming_n(tmp_path):
    r = forestcl("render", "-n", str(MAX_TREES), "--terrain", "mountains", "-o", str(tmp_path / "big.png"))
    assert r.returncode == 2, r.stderr
    last = r.stderr.strip().splitlines()[-1]
    assert re.match(r"forestcl: error: -n/--trees=1,073,741,824 needs about [\d.]+ GB of memory", last), last
    assert re.search(r"this machine has [\d.]+ GB available of [\d.]+ GB", last), last
    assert "Traceback" not in r.stderr and os.listdir(tmp_path) == []


def test_a_million_tree_scene_is_placed_apart_and_the_same_twice():
    def scene():
        forest = Forest.generate(MILLION, bounds=KM6, prototypes=4, preset="northern:0.6,birch:0.4",
                                 iterations=3, seed=5)
        mesh = forest.to_mesh()
        return forest.positions, (mesh.n_instances, digest(forest.positions), digest(
            mesh.prototype_ids, mesh.transforms, *(p.triangles for p in mesh.prototypes)))
    sites, first = scene()
    assert sites.shape == (MILLION, 3) and first[0] == MILLION + 1     # the trees and the ground
    assert scene()[1] == first
    radius = exclusion_radius(MILLION, KM6)
    assert not cKDTree(sites[:, [0, 2]]).query_pairs(radius * (1 - 1e-9))     # none too close
    assert (np.abs(sites[:, [0, 2]]) <= 3000).all()


def test_a_terrain_past_1024_cells_meshes_its_grid_and_stands_where_drawn():
    n = 1100
    land = Terrain("hills", bounds=((-1100, -1100), (1100, 1100)), seed=2, resolution=n)
    tris, material = land.triangles()
    near = tris[:2 * n * n]
    assert land.heights.shape == (n + 1, n + 1) and len(material) == len(tris)
    # Every cell's two triangles, once each: their corners are the grid's points, with its heights.
    corner = near.reshape(n * n, 6, 3)
    i = np.rint((corner[:, 0, 0] - np.float32(-1100)) / 2).astype(np.int64)
    j = np.rint((corner[:, 0, 2] - np.float32(-1100)) / 2).astype(np.int64)
    assert len(np.unique(j * n + i)) == n * n
    gi = np.rint((near[..., 0] + 1100) / 2).astype(np.int64)
    gj = np.rint((near[..., 2] + 1100) / 2).astype(np.int64)
    assert np.array_equal(near[..., 1], land.heights[gj, gi].astype(np.float32))
    normal = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    assert (normal[:, 1] > 0).all()
    # Rays straight down, through the real kernel, meet the surface where height() says.
    rng = np.random.default_rng(0)
    x, z = rng.uniform(-1100, 1100, 2000), rng.uniform(-1100, 1100, 2000)
    origins = np.column_stack((x, np.full_like(x, 1000.0), z)).astype(np.float32)
    t, hit = Renderer().intersect(tris, origins, np.tile(np.float32([0, -1, 0]), (len(x), 1)))
    assert (hit >= 0).all()
    np.testing.assert_allclose(1000.0 - t, land.height(x, z), atol=2e-2)
