"""scripts/benchmark.py --quick: the sweeps run and write their CSV, markdown and plot."""

import csv
import subprocess
import sys
from pathlib import Path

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
    md = (tmp_path / "benchmark.md").read_text()
    assert "| scene |" in md and "target >= 100x" in md and "SAH cost PLOC / numpy SAH" in md
    with Image.open(tmp_path / "benchmark.png") as im:
        assert im.format == "PNG" and im.width > 400
