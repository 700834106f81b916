"""Frames and posters on a real dask.distributed LocalCluster of 2 spawned worker processes, one
Dask thread and one PoCL thread each: the same bytes as in this process, every frame written
once, workers that die (from inside a task and from outside), version checks, bad schedulers."""

import csv
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import dask
import pytest
from distributed import WorkerPlugin

from conftest import forestcl
from forestcl.app import animate, cluster
from forestcl.app.jobs import InProcess, Job, render_frames
from forestcl.app.recipe import Recipe

SMALL = {"trees": 3, "iterations": 40, "bounds": "-10,-10,10,10", "width": 64, "height": 36}
SMALL_FLAGS = ["-n", "3", "-i", "40", "--bounds=-10,-10,10,10", "--width", "64", "--height", "36"]


class ExitOnFrame(WorkerPlugin):
    """Test only: the worker process exits as it starts the task holding `frame` (task keys
    begin forestcl-frame-NNNN-), on the first attempt only unless `always`; `marker` (a file)
    records the attempts, across worker processes."""

    def __init__(self, frame: int, marker: str, always: bool = False):
        self.prefix, self.marker, self.always = f"forestcl-frame-{frame:04d}-", marker, always

    def transition(self, key, start, finish, **kwargs):
        if finish == "executing" and str(key).startswith(self.prefix):
            first = not os.path.exists(self.marker)
            with open(self.marker, "a") as f:
                f.write("died\n")
            if first or self.always:
                os._exit(1)


@pytest.fixture(scope="module")
def farm():
    with cluster.connect(workers=2) as c:
        yield c


@pytest.fixture(scope="module")
def job():
    return Job(Recipe.from_dict(SMALL), tuple(animate.turntable_shots(8)))


@pytest.fixture(scope="module")
def serial(job, tmp_path_factory):
    """The frames rendered one after another in this process."""
    folder = tmp_path_factory.mktemp("serial")
    return {p.name: p.read_bytes() for p in render_frames(job, folder, InProcess(), announce=lambda p: None)}


def run(job, farm, folder, chunk=1):
    written = []
    render_frames(job, folder, farm, chunk=chunk, announce=written.append)
    return written


def assert_same_frames_once(written, serial, folder):
    assert sorted(p.name for p in written) == sorted(serial)      # each frame written once
    for name, data in serial.items():
        assert (folder / name).read_bytes() == data, name


def test_two_workers_one_thread_each(farm):
    info = farm.client.scheduler_info()["workers"]
    assert len(info) == 2 and all(w["nthreads"] == 1 for w in info.values())
    env = farm.client.run(lambda: os.environ.get("POCL_MAX_PTHREAD_COUNT"))
    assert set(env.values()) == {str(cluster.threads_per_worker(2))} == {str(max(1, cluster.cores() // 2))}


@pytest.mark.parametrize("chunk", [1, 3])
def test_frames_are_the_serial_frames_written_once(farm, job, serial, tmp_path, chunk):
    written = run(job, farm, tmp_path, chunk)
    assert_same_frames_once(written, serial, tmp_path)


def test_growth_on_the_cluster_is_the_serial_growth(farm, tmp_path):
    """Workers grow stages out of order and from scratch; the frames must not care."""
    growth = Job(Recipe.from_dict(SMALL), tuple(animate.growth_shots(5)))
    expected = {p.name: p.read_bytes()
                for p in render_frames(growth, tmp_path / "serial", InProcess(), announce=lambda p: None)}
    written = run(growth, farm, tmp_path / "farm", chunk=2)
    assert_same_frames_once(written, expected, tmp_path / "farm")


def test_frames_do_not_pile_up_on_the_workers(farm, tmp_path):
    """Each frame's pixels are let go once fetched, not kept on the workers until the end.
    Letting go is a message of its own, which a busy host may deliver a few frames late, so a
    frame written is only counted as held too long once half the frames have come after it,
    and at the end none may be left."""
    long = Job(Recipe.from_dict(SMALL), tuple(animate.turntable_shots(16)))
    written, stale = [], set()

    def held() -> set:
        return farm.client.run_on_scheduler(lambda dask_scheduler: {
            int(str(key).split("-")[2]) for key, ts in dask_scheduler.tasks.items()
            if str(key).startswith("forestcl-frame-") and ts.state == "memory"})

    def check_held(path):
        stale.update(held() & set(written[:-8]))
        written.append(int(path.stem.split("_")[1]))

    render_frames(long, tmp_path, farm, announce=check_held)
    assert len(written) == 16 and stale == set()
    deadline = time.monotonic() + 10
    while held() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert held() == set()


def test_a_lost_scheduler_ends_the_run_in_one_line(tmp_path):
    from distributed import LocalCluster
    local = LocalCluster(n_workers=1, threads_per_worker=1, dashboard_address=":0")
    with cluster.connect(scheduler=local.scheduler_address) as farm:
        def close_after_first(path):
            if local.status.name == "running":
                local.close()
        with pytest.raises(cluster.ClusterError, match="the scheduler was lost .* kept for --resume"):
            render_frames(Job(Recipe.from_dict(SMALL), tuple(animate.turntable_shots(12))), tmp_path,
                          farm, announce=close_after_first)


def test_tiles_as_tasks_are_the_whole_frames(farm, job, serial, tmp_path):
    # Another work-group size and compute-unit count on the workers, too: the same bytes.
    tiled = Job(job.recipe, job.shots, tiles=(3, 2), work_group_size=7, compute_units=1)
    written = run(tiled, farm, tmp_path, chunk=4)
    assert_same_frames_once(written, serial, tmp_path)


def test_a_frame_that_kills_its_worker_once_is_rendered_elsewhere(farm, job, serial, tmp_path):
    marker = tmp_path / "attempts"
    farm.client.register_plugin(ExitOnFrame(3, str(marker)), name="exit-on-frame-3")
    try:
        written = run(job, farm, tmp_path / "frames")
    finally:
        farm.client.unregister_worker_plugin("exit-on-frame-3")
    assert marker.read_text().splitlines() == ["died", "died"]     # it died, then it ran
    assert_same_frames_once(written, serial, tmp_path / "frames")
    farm.client.wait_for_workers(2, timeout=60)


def test_a_worker_killed_from_outside_mid_run(farm, job, serial, tmp_path):
    pids = farm.client.run(os.getpid)
    victim = next(iter(pids.values()))
    written = []

    def kill_after_first(path):
        if not written:
            os.kill(victim, signal.SIGKILL)
        written.append(path)

    render_frames(job, tmp_path, farm, announce=kill_after_first)
    assert_same_frames_once(written, serial, tmp_path)
    farm.client.wait_for_workers(2, timeout=60)
    assert victim not in farm.client.run(os.getpid).values()


def test_a_frame_that_keeps_killing_workers_ends_the_run_naming_it(job, tmp_path):
    with dask.config.set({"distributed.scheduler.allowed-failures": 1}):
        with cluster.connect(workers=2) as farm:
            farm.client.register_plugin(ExitOnFrame(5, str(tmp_path / "attempts"), always=True))
            with pytest.raises(cluster.ClusterError) as e:
                run(job, farm, tmp_path / "frames")
    message = str(e.value)
    assert "frame 5 killed all 2 workers that rendered it" in message and "\n" not in message
    assert (tmp_path / "attempts").read_text().count("died") == 2
    assert not (tmp_path / "frames" / "frame_0005.png").exists()


def test_a_worker_with_another_version_refuses(farm, job):
    task = job.tasks([0], 1)[0]
    with pytest.raises(cluster.VersionMismatch, match="runs forestcl .* but the client sent frame 0 "
                                                      "from forestcl 0.0.0 .*install the same forestcl"):
        farm.client.submit(cluster.run_task, {**task, "forestcl": "0.0.0"}, pure=False).result()
    with pytest.raises(cluster.VersionMismatch, match="with kernels 0000"):
        farm.client.submit(cluster.run_task, {**task, "kernels": "0000"}, pure=False).result()


def test_command_line_workers_and_scheduler(farm, serial, tmp_path):
    flags = ["animate", "--turntable", "8", *SMALL_FLAGS, "--chunk", "2"]
    for where in (["--workers", "2"], ["--scheduler", farm.client.scheduler.address]):
        out = tmp_path / where[0].strip("-")
        r = forestcl(*flags, *where, "-o", str(out))
        assert r.returncode == 0, r.stderr
        assert sorted(r.stdout.split()) == sorted(str(out / name) for name in serial)
        assert_same_frames_once([Path(p) for p in r.stdout.split()], serial, out)


def test_poster_tiles_on_workers_are_the_whole_render(farm, tmp_path):
    whole, poster = tmp_path / "whole.png", tmp_path / "poster.png"
    r = forestcl("render", *SMALL_FLAGS, "-o", str(whole))
    assert r.returncode == 0, r.stderr
    r = forestcl("render", *SMALL_FLAGS, "--tiles", "4x3", "--chunk", "2",
                 "--scheduler", farm.client.scheduler.address, "-o", str(poster))
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(poster)]
    assert poster.read_bytes() == whole.read_bytes()


def test_unreachable_scheduler_is_one_line_and_status_2(tmp_path):
    with socket.socket() as s:      # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    r = forestcl("animate", "--turntable", "2", *SMALL_FLAGS, "-o", str(tmp_path / "f"),
                 "--scheduler", f"tcp://127.0.0.1:{port}",
                 env={"DASK_DISTRIBUTED__COMM__TIMEOUTS__CONNECT": "2s"})
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert r.stderr.startswith(f"forestcl: error: --scheduler: cannot reach tcp://127.0.0.1:{port}")
    assert not (tmp_path / "f").exists()


def test_quick_cluster_benchmark_writes_its_csv(tmp_path):
    script = Path(__file__).resolve().parent.parent / "scripts" / "bench_cluster.py"
    r = subprocess.run([sys.executable, str(script), "--quick", "--out", str(tmp_path)],
                       capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr[-2000:]
    with open(tmp_path / "bench_cluster.csv") as f:
        rows = list(csv.DictReader(f))
    assert [row["path"] for row in rows] == ["in-process", "cluster"]
    for row in rows:
        assert float(row["wall"]) > 0 and 0 < float(row["busy"]) <= int(row["processes"]) * float(row["wall"])
        assert float(row["frames/s"]) == pytest.approx(8 / float(row["wall"]))     # --quick: 8 frames
    # The table's numbers are the CSV's (one run of each: its median), and so is the ratio.
    table = [[float(x) for x in re.findall(r"\| ([0-9.]+)", line)]
             for line in r.stdout.splitlines() if line.startswith("| ") and line[2:3] in "ic"]
    assert [t[:2] for t in table] == [[round(float(row["wall"]), 2), round(float(row["frames/s"]), 2)]
                                      for row in rows]
    ratio = float(rows[1]["frames/s"]) / float(rows[0]["frames/s"])
    assert f"{ratio:.2f}" in re.findall(r"\d+\.\d\d", r.stdout)


def test_wind_on_the_cluster_is_the_serial_wind(farm, tmp_path):
    """A frame's moment travels in its task: workers pose each frame alone, in any order."""
    windy = Recipe.from_dict({**SMALL, "wind": "14,200", "gusts": 0.8})
    shots = animate.in_the_wind([{} for _ in range(4)], 1.5, 24)
    job = Job(windy, tuple(shots))
    expected = {p.name: p.read_bytes()
                for p in render_frames(job, tmp_path / "serial", InProcess(), announce=lambda p: None)}
    assert len(set(expected.values())) == 4            # every frame moved
    written = run(job, farm, tmp_path / "farm", chunk=3)
    assert_same_frames_once(written, expected, tmp_path / "farm")
