"""scripts/benchmark.py --quick: the sweeps and the scenes run and write their CSV, markdown and
plot; the shadow rays toward a point light stop at it."""

import csv
import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import forestcl

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "benchmark.py"


def load_script():
    spec = importlib.util.spec_from_file_location("benchmark", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module       # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def test_quick_benchmark_writes_its_three_outputs(tmp_path):
    r = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    with open(tmp_path / "benchmark.csv") as f:
        rows = list(csv.DictReader(f))
    sweeps = {row["sweep"] for row in rows}
    assert {"compute_units", "work_group_size", "spheres", "builds", "render"} <= sweeps
    units = [int(row["compute_units"]) for row in rows if row["sweep"] == "compute_units"]
    assert units == list(range(1, max(units) + 1))
    sizes = [row["work_group_size"] for row in rows if row["sweep"] == "work_group_size"]
    assert "1" in sizes and "256" in sizes       # the smallest size and the largest
    for row in rows:
        speed = row["mrays_per_s"] if row["task"] == "rays" else row["render_s"]
        assert float(speed) > 0 and float(row["time_s"]) > 0 and float(row["build_s"]) > 0
    costs = {row["build"]: float(row["sah_cost"]) for row in rows if row["sah_cost"]}
    assert set(costs) == {"ploc", "sah"} and all(c > 1 for c in costs.values())
    one = next(row for row in rows if row["sweep"] == "compute_units" and row["compute_units"] == "1")
    assert float(one["speedup_vs_1cu"]) == 1.0
    # The markdown holds the CSV's table, a row for each of its rows, and the figures made
    # from its numbers: the SAH costs' ratio and bvh's rate over the spheres'.
    md = (tmp_path / "benchmark.md").read_text()
    table = [line.strip("|").split("|") for line in md.splitlines() if line.startswith("| ")]
    header = [cell.strip() for cell in table[0]]
    with open(tmp_path / "benchmark.csv") as f:
        assert ["sweep"] + header == next(csv.reader(f))
    assert len(table) - 1 == len(rows)
    for line, row in zip(table[1:], rows):
        cells = dict(zip(header, (cell.strip() for cell in line)))
        assert cells["scene"] == row["scene"] and cells["accel"] == row["accel"]
        assert float(cells["time_s"]) == pytest.approx(float(row["time_s"]), rel=1e-2)
    assert f"{costs['ploc'] / costs['sah']:.3f}" in md
    spheres = {row["accel"]: float(row["mrays_per_s"]) for row in rows if row["sweep"] == "spheres"}
    assert f"{spheres['bvh'] / spheres['spheres']:.0f}x" in md
    # Each of the four scenes has its rays and its picture measured, against Embree and
    # Mitsuba where they are installed, and a figure whose ratios are the CSV's.
    scenes = [row for row in rows if row["sweep"] == "scenes"]
    assert [row["scene"] for row in scenes if row["engine"] == "forestcl" and row["task"] == "rays"] \
        == ["reference", "closeup", "landscape", "ground"]
    for name in ("reference", "closeup", "landscape", "ground"):
        mine = {(row["engine"], row["task"]): row for row in scenes if row["scene"] == name}
        assert {("forestcl", "rays"), ("forestcl", "render")} <= set(mine)
        assert int(mine["forestcl", "rays"]["shadow_rays"]) > 0
        figure = next(line for line in md.splitlines() if line.startswith(f"- scene {name} ("))
        for ours, theirs, key in ((("forestcl", "rays"), ("embree", "rays"), "mrays_per_s"),
                                  (("forestcl", "render"), ("mitsuba", "render"), "render_s")):
            if theirs in mine:
                assert f"= {float(mine[ours][key]) / float(mine[theirs][key]):.2f} (rounds" in figure
    landscape = next(row for row in scenes if row["scene"] == "landscape")
    assert int(landscape["triangles"]) > 5 * int(scenes[0]["triangles"])   # the land and far field
    with Image.open(tmp_path / "benchmark.png") as im:
        assert im.format == "PNG" and im.width > 400


def test_shadow_rays_toward_a_point_light_stop_at_it():
    """A floor lit from above: toward a point light under a roof the shadow rays reach the
    light and not the roof over it; toward the sun the roof shades them; a point under the
    floor, facing away from the light, casts none."""
    bench = load_script()
    floor = [[-5, 0, -5], [5, 0, -5], [0, 0, 5]]
    roof = [[-50, 20, -50], [50, 20, -50], [0, 20, 50]]
    triangles = np.array([floor, roof], np.float32)
    origins = np.array([[0, 5, 0], [0, -5, 0]], np.float32)
    directions = np.array([[0, -1, 0], [0, 1, 0]], np.float32)
    t, prim = forestcl.Renderer().intersect(triangles, origins, directions)
    assert list(prim) == [0, 0]
    point = forestcl.Light((1.0, 10.0, 0.5))
    o, d, reach = bench.shadow_rays(triangles, origins, directions, t, prim, point)
    assert len(o) == 1 and o[0, 1] > 0
    assert np.allclose(o[0] + reach[0] / bench.SHADOW_REACH * d[0], point.position, atol=1e-4)
    assert not forestcl.Renderer().occluded(triangles, o, d, reach).any()
    o, d, reach = bench.shadow_rays(triangles, origins, directions, t, prim,
                                    forestcl.SunLight((0.0, -1.0, 0.0)))
    assert len(o) == 1 and np.isinf(reach).all()
    assert forestcl.Renderer().occluded(triangles, o, d, reach).all()


def test_compare_measures_the_rays_and_each_scenes_picture_for_both_checkouts():
    """--compare against this very checkout: the rays' table has both checkouts (and Embree
    where embreex is installed), the pictures' table a row per scene asked for, each with two
    times and their ratio."""
    checkout = str(SCRIPT.parent.parent)
    r = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--compare", checkout,
                        "--scenes", "reference,closeup"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [line.strip("|").split("|") for line in r.stdout.splitlines() if line.startswith("| ")]
    engines = [row[0].strip() for row in rows]
    rays = ["engine", *(["embree"] if importlib.util.find_spec("embreex") else []),
            "this checkout", str(Path(checkout).resolve())]
    assert engines[:len(rays)] == rays
    assert engines[len(rays)] == "scene"
    pictures = {row[0].strip(): [cell.strip() for cell in row[1:]] for row in rows[len(rays) + 1:]}
    assert set(pictures) == {"reference", "closeup"}
    for ours, theirs, ratio in (p[:3] for p in pictures.values()):
        assert float(ours) > 0 and float(theirs) > 0
        assert float(ratio.split()[0]) == pytest.approx(float(ours) / float(theirs), rel=0.05)


def test_walk_counts_script_tabulates_camera_and_shadow_rays_through_scene_and_soup():
    """scripts/walk_counts.py: four rows a scene (camera and shadow rays, through the scene's
    own structure and through its soup), the same rays through both, every count a mean that
    a walk could give (a node at least, a block a leaf entered at least)."""
    script = SCRIPT.parent / "walk_counts.py"
    r = subprocess.run([sys.executable, str(script), "--scenes", "reference,landscape", "--trees", "4",
                        "--size", "48x27"], capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in r.stdout.splitlines()
            if line.startswith("| ") and not line.startswith("| scene")]
    assert [row[:3] for row in rows] == [[scene, rays, structure] for scene in ("reference", "landscape")
                                        for structure in ("scene", "soup")
                                        for rays in ("camera", "shadow")]
    counts = {tuple(row[:3]): [float(c.replace(",", "")) for c in row[3:]] for row in rows}
    for (scene, rays, structure), (n, hit, nodes, leaves, blocks, instances) in counts.items():
        assert n == counts[(scene, rays, "soup")][0] > 0
        assert 0 < hit <= 1 and nodes >= 1 and blocks >= leaves > 0
        assert instances >= 1 if rays == "camera" else instances >= 0
    assert counts[("landscape", "camera", "scene")][5] > 1 == counts[("landscape", "camera", "soup")][5]


def test_bench_kernels_puts_kernel_folders_side_by_side_in_one_process():
    """scripts/bench_kernels.py with this checkout's own kernels under another name: a row
    for each folder and scene, the other's times over this checkout's with their range and
    wins, and the same pictures and hits; a folder that holds no kernels is refused."""
    script = SCRIPT.parent / "bench_kernels.py"
    kernels = SCRIPT.parent.parent / "kernels"
    r = subprocess.run([sys.executable, str(script), "--kernels", f"again={kernels}", "--rounds", "2",
                        "--scenes", "reference", "--trees", "4", "--size", "48x27"],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    rows = [[c.strip() for c in line.strip("|").split("|")] for line in r.stdout.splitlines()
            if line.startswith("| reference")]
    assert [row[1] for row in rows] == ["this checkout", "again"]
    again = rows[1]
    assert float(again[3].split()[0]) > 0 and again[4].endswith("of 2") and again[-1] == "yes"
    assert float(again[5].split()[0]) > 0 and float(again[6].split()[0]) > 0
    bad = subprocess.run([sys.executable, str(script), "--kernels", f"none={SCRIPT.parent}"],
                         capture_output=True, text=True, timeout=600)
    assert bad.returncode != 0 and "NAME=DIR" in bad.stderr
