"""scripts/benchmark.py --quick: the sweeps run and write their CSV, markdown and plot."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest
from PIL import Image

SCRIPT = Path(__file__).resolve().parent.parent / "scripts" / "benchmark.py"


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
        speed = row["render_s"] if row["task"] == "render" else row["mrays_per_s"]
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
    with Image.open(tmp_path / "benchmark.png") as im:
        assert im.format == "PNG" and im.width > 400
