"""forestcl animate: its shots, and the command in this process: resume, video, config files,
bad input. (What renders the shots is tests/test_jobs.py; the cluster, tests/test_cluster.py.)"""

import os

import numpy as np
import pytest
from PIL import Image

from conftest import forestcl
from forestcl.app import animate

SMALL_FLAGS = ["-n", "3", "-i", "40", "--bounds=-10,-10,10,10", "--width", "64", "--height", "36"]


def pixels(path):
    return np.asarray(Image.open(path).convert("RGB"))


def test_sun_path_rises_east_and_sets_west():
    shots = animate.sun_path_shots(5, 50.0)
    elevations, azimuths = zip(*(s["sun"] for s in shots))
    assert azimuths == (90.0, 135.0, 180.0, 225.0, 270.0)
    assert elevations[2] == 50.0 and elevations[0] == 0.0 and elevations[-1] < 1e-9
    assert animate.sun_path_shots(1, 40.0) == [{"sun": [40.0, 180.0]}]


def test_camera_path_passes_through_its_keyframes(tmp_path):
    path = tmp_path / "path.toml"
    path.write_text("frames = 9\n"
                    "[[keyframe]]\ncamera = [0, 10, 40]\nlook_at = [0, 2, 0]\nframe = 0\n"
                    "[[keyframe]]\ncamera = '30, 12, 20'\nlook_at = [0, 2, 0]\nfov = 50\nframe = 4\n"
                    "[[keyframe]]\ncamera = [40, 8, -10]\nlook_at = [2, 1, 0]\nframe = 8\n")
    shots = animate.path_shots(path, None)
    assert len(shots) == 9
    assert shots[0] == {"camera": [0.0, 10.0, 40.0], "look_at": [0.0, 2.0, 0.0], "fov": 40.0}
    assert shots[4] == {"camera": [30.0, 12.0, 20.0], "look_at": [0.0, 2.0, 0.0], "fov": 50.0}
    assert shots[8]["camera"] == pytest.approx([40, 8, -10])
    assert shots[2]["fov"] == pytest.approx(45.0)
    # Smooth: no step between neighbouring frames is far bigger than the others.
    steps = np.linalg.norm(np.diff([s["camera"] for s in shots], axis=0), axis=1)
    assert steps.max() < 2.5 * steps.min()


@pytest.mark.parametrize("text, match", [
    ("frames = 0\n", "frames must be an integer in \\[1, 10000\\]"),
    ("frames = 4\n[[keyframe]]\ncamera = [0, 1, 2]\nlook_at = [0, 0, 0]\n", "two or more"),
    ("frames = 4\n[[keyframe]]\ncamera = [0, 1]\nlook_at = [0, 0, 0]\n"
     "[[keyframe]]\ncamera = [0, 1, 2]\nlook_at = [0, 0, 0]\n", "keyframe 1: camera must be 3 numbers"),
    ("frames = 4\n[[keyframe]]\ncamera = [0, 1, 2]\nlook_at = [0, 0, 0]\nframe = 0\n"
     "[[keyframe]]\ncamera = [0, 1, 3]\nlook_at = [0, 0, 0]\nframe = 2\n", "increase from 0 to"),
    ("frames = 4\nspeed = 2\n", "unknown setting 'speed'"),
    ("frames = 4\n[[keyframe]]\ncamera = [0, 1, 2]\nlook_at = [0, 0, 0]\nfov = 200\n"
     "[[keyframe]]\ncamera = [0, 1, 3]\nlook_at = [0, 0, 0]\n", "fov must be a number in \\[1, 170\\]"),
])
def test_bad_camera_paths_are_named(tmp_path, text, match):
    path = tmp_path / "path.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match="--path " + ".*" + match):
        animate.path_shots(path, None)


def test_resume_renders_only_what_is_missing_or_wrong(tmp_path):
    out = tmp_path / "frames"
    flags = ["animate", "--turntable", "4", *SMALL_FLAGS, "-o", str(out)]
    r = forestcl(*flags)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(out / f"frame_{k:04d}.png") for k in range(4)]
    kept = {k: (out / f"frame_{k:04d}.png").stat().st_mtime_ns for k in range(4)}
    good = (out / "frame_0002.png").read_bytes()
    (out / "frame_0001.png").unlink()
    # Frame 2's label kept, its pixels changed: not right any more.
    image = Image.open(out / "frame_0002.png")
    from PIL.PngImagePlugin import PngInfo
    info = PngInfo()
    for key, value in image.text.items():
        info.add_text(key, value)
    Image.fromarray(255 - pixels(out / "frame_0002.png")).save(out / "frame_0002.png", pnginfo=info)
    r = forestcl(*flags, "--resume")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == [str(out / "frame_0001.png"), str(out / "frame_0002.png")]
    assert (out / "frame_0002.png").read_bytes() == good
    for k in (0, 3):
        assert (out / f"frame_{k:04d}.png").stat().st_mtime_ns == kept[k]
    r = forestcl(*flags, "--resume")
    assert r.returncode == 0 and r.stdout == ""
    # Another recipe: every frame is rendered again.
    r = forestcl(*flags, "--resume", "--seed", "1")
    assert r.returncode == 0 and len(r.stdout.split()) == 4


@pytest.mark.parametrize("view", ["aerial", "ground"])
def test_a_turntable_starts_from_the_view_render_frames(tmp_path, view):
    r = forestcl("animate", "--turntable", "2", *SMALL_FLAGS, "--view", view, "-o", str(tmp_path / "f"))
    assert r.returncode == 0, r.stderr
    r = forestcl("render", *SMALL_FLAGS, "--view", view, "-o", str(tmp_path / "still.png"))
    assert r.returncode == 0, r.stderr
    assert np.array_equal(pixels(tmp_path / "f" / "frame_0000.png"), pixels(tmp_path / "still.png"))


@pytest.mark.parametrize("suffix", [".gif", ".webp", ".mp4"])
def test_video_of_every_frame(tmp_path, suffix):
    video = tmp_path / f"growth{suffix}"
    r = forestcl("animate", "--growth", "3", *SMALL_FLAGS, "-o", str(tmp_path / "f"),
                 "--video", str(video), "--fps", "12")
    assert r.returncode == 0, r.stderr
    assert r.stdout.split()[-1] == str(video)
    if suffix == ".mp4":
        assert video.read_bytes()[4:8] == b"ftyp"
    else:
        assert Image.open(video).n_frames == 3
    assert [p for p in os.listdir(tmp_path) if p.startswith(".")] == []


@pytest.mark.parametrize("args, names", [
    (["--turntable", "0"], "--turntable: must be an integer in [1, 10000]"),
    (["--growth", "10001"], "--growth: must be an integer in [1, 10000]"),
    (["--sun-path", "x"], "--sun-path"),
    ([], "animate needs one of --growth FRAMES, --turntable FRAMES, --sun-path FRAMES, --path"),
    (["--frames", "3"], "--frames animates the forest in the wind: give --wind"),
    (["--frames", "3", "--wind", "-1"], "--wind: must be SPEED[,DIRECTION]: m/s in [0, 60]"),
    (["--frames", "3", "--wind", "10", "--gusts", "1.5"], "--gusts: must be a number in [0, 1]"),
    (["--frames", "3", "--wind", "10", "--time", "999999.99", "--fps", "1"], "past the wind's 1e+06 s"),
    (["--growth", "3", "--turntable", "3"], "not allowed with argument"),
    (["--turntable", "3", "--tiles", "0x2"], "--tiles: must be COLSxROWS"),
    (["--turntable", "3", "--tiles", "65x1"], "--tiles 65x1"),
    (["--turntable", "3", "--chunk", "0"], "--chunk: must be an integer in [1, 1000]"),
    (["--turntable", "3", "--workers", "0"], "--workers: must be an integer in [1, "),
    (["--turntable", "3", "--workers", "999"], "--workers: must be an integer in [1, "),
    (["--turntable", "3", "--workers", "1", "--compute-units", "4096"], "--compute-units 4096: each of"),
    (["--turntable", "3", "--scheduler", "tcp://host"], "--scheduler: must be tcp://HOST:PORT"),
    (["--turntable", "3", "--scheduler", "tcp://host:99999"], "PORT in [1, 65535]"),
    (["--turntable", "3", "--workers", "1", "--scheduler", "host:8786"], "not allowed with argument"),
    (["--turntable", "3", "--video", "out.avi"], "--video must end in one of .gif, .webp, .mp4"),
    (["--turntable", "3", "--video", "out.mp4", "--width", "63"], "even --width and --height"),
    (["--turntable", "3", "--stages", "3"], "--growth FRAMES"),
    (["--sun-path", "3", "--sun-azimuth", "100"], "--sun-path moves the sun"),
    (["--path", "nowhere.toml"], "--path: cannot read"),
    (["--turntable", "3", "--fps", "0"], "--fps: must be an integer in [1, 100]"),
])
def test_bad_input_is_one_line_naming_the_flag(tmp_path, args, names):
    r = forestcl("animate", *SMALL_FLAGS, *args, "-o", str(tmp_path / "frames"), cwd=tmp_path)
    assert r.returncode == 2, r.stderr
    assert r.stderr.startswith("forestcl: error: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert names in r.stderr
    assert os.listdir(tmp_path) == []


def test_config_file_gives_the_animation(tmp_path):
    config, a, b = tmp_path / "day.toml", tmp_path / "a", tmp_path / "b"
    r = forestcl("animate", "--sun-path", "3", "--sun-elevation", "60", *SMALL_FLAGS, "-o", str(a),
                 "--dump-config", str(config))
    assert r.returncode == 0, r.stderr
    assert "sun-path = 3" in config.read_text()
    r = forestcl("animate", "--config", str(config), "-o", str(b))
    assert r.returncode == 0, r.stderr
    assert sorted(os.listdir(b)) == sorted(os.listdir(a)) and len(os.listdir(a)) == 3
    for name in os.listdir(a):
        assert (a / name).read_bytes() == (b / name).read_bytes()


def test_output_must_be_a_folder(tmp_path):
    (tmp_path / "taken").write_text("")
    r = forestcl("animate", "--turntable", "2", *SMALL_FLAGS, "-o", str(tmp_path / "taken"))
    assert r.returncode == 2 and "-o/--output must be a folder" in r.stderr
    r = forestcl("animate", "--turntable", "2", *SMALL_FLAGS, "-o", str(tmp_path / "no" / "such"))
    assert r.returncode == 2 and "does not exist" in r.stderr
