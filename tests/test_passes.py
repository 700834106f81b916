"""Many samples per pixel, rendered in passes: the same bytes as one pass, fresh samples in each
pass, and a Ctrl-C mid-render that leaves nothing behind."""

import fcntl
import os
import pty
import re
import select
import signal
import struct
import subprocess
import sys
import termios

import numpy as np
import pytest

from conftest import forestcl
from forestcl import Forest, Renderer, Scene
from forestcl.trace.render import pixel_samples, sample_pattern
from forestcl.trace.scene import MAX_SPP, PASS_SPP, sample_passes
from forestcl.trace.sky import srgb_to_linear


@pytest.fixture(scope="module")
def forest():
    return Forest.generate(3, bounds=((-10, -10), (10, 10)), seed=7, iterations=60)


def paths(forest, spp, width=48, height=32):
    """A scene whose pixels are noisy where sky rays and bounces are: under and in the crowns."""
    return Scene(forest, width=width, height=height, bounces=2, spp=spp)


def test_passes_cover_the_samples_in_near_equal_parts():
    assert sample_passes(1) == [(0, 1)] and sample_passes(PASS_SPP) == [(0, PASS_SPP)]
    assert sample_passes(PASS_SPP + 1) == [(0, 32), (32, 65)]
    for spp, most in ((100, 64), (4096, 64), (4095, 64), (130, 7)):
        passes = sample_passes(spp, most)
        sizes = [end - first for first, end in passes]
        assert passes[0][0] == 0 and passes[-1][1] == spp
        assert all(a[1] == b[0] for a, b in zip(passes, passes[1:]))
        assert max(sizes) <= most and max(sizes) - min(sizes) <= 1
        assert len(passes) == -(-spp // most)


def test_the_pixel_pattern_is_stratified_in_every_pass_and_over_all():
    for spp in (1, 5, 16, PASS_SPP):    # one pass: the pattern as it always was
        np.testing.assert_array_equal(pixel_samples(spp), sample_pattern(spp))
    p = pixel_samples(MAX_SPP)
    assert p.shape == (MAX_SPP, 2) and ((p >= 0) & (p < 1)).all()
    for axis in (0, 1):                 # one sample in each 1/4096 column and row
        assert len(np.unique(np.floor(p[:, axis] * MAX_SPP))) == MAX_SPP
    for first, end in sample_passes(MAX_SPP):    # and each pass alone one per cell of 8 x 8
        cells = np.floor(p[first:end] * 8).astype(int) @ (1, 8)
        assert len(np.unique(cells)) == end - first == 64
    for spp in (65, 100, 1000):
        p = pixel_samples(spp)
        assert ((p >= 0) & (p < 1)).all() and len(np.unique(p, axis=0)) == spp
        for first, end in sample_passes(spp):
            assert len(np.unique(np.floor(p[first:end, 0] * (end - first)))) == end - first


def test_a_picture_in_passes_has_the_bytes_of_one_pass(forest):
    # The sums go from sample to sample in one order however the passes cut them, so the
    # passes of 64 (the default), 7 and 1 samples give the single pass's bytes.
    scene = paths(forest, 100)
    one = Renderer(pass_samples=100).render(scene)
    for pass_samples in (PASS_SPP, 7, 1):
        np.testing.assert_array_equal(Renderer(pass_samples=pass_samples).render(scene), one)


def test_passes_give_the_same_bytes_on_every_work_group_size_and_compute_unit_count(forest, renderer):
    scene = paths(forest, 130)          # three passes
    reference = renderer.render(scene)
    for settings in ({"work_group_size": 1}, {"compute_units": 1, "work_group_size": 16},
                     {"work_group_size": 32, "pass_samples": 50}):
        np.testing.assert_array_equal(Renderer(**settings).render(scene), reference, err_msg=str(settings))


def test_each_pass_draws_new_samples_and_the_picture_converges(forest, renderer):
    # Against a picture of 1024 samples, the error in linear light halves with each doubling:
    # a pass that drew the same random numbers as the one before (sky rays, bounces) would
    # leave it where it was.
    def light(spp):
        return srgb_to_linear(renderer.render(paths(forest, spp)) / 255.0)
    reference = light(1024)
    errors = [np.mean((light(spp) - reference) ** 2) for spp in (64, 128, 256)]
    assert errors[1] < 0.65 * errors[0] and errors[2] < 0.65 * errors[1], errors
    # And without bias: the mean brightness agrees.
    assert abs(light(128).mean() - reference.mean()) < 0.01 * reference.mean()


def test_refined_shows_the_picture_after_each_pass_but_the_last(forest, renderer):
    scene = paths(forest, 200)
    seen = []
    final = renderer.render(scene, refined=lambda image, samples: seen.append((samples, image)))
    assert [s for s, _ in seen] == [end for _, end in sample_passes(200)[:-1]]
    assert all(image.shape == final.shape and image.dtype == np.uint8 for _, image in seen)
    # The first pass alone is a fair picture of the same scene, noisier than the whole.
    first = seen[0][1].astype(float)
    assert abs(first.mean() - final.mean()) < 2.0 and not np.array_equal(first, final)


def test_spp_and_pass_samples_are_checked(forest):
    assert Scene(forest, spp=MAX_SPP).spp == 4096
    with pytest.raises(ValueError, match=r"spp must be an integer in \[1, 4096\], got 4097"):
        Scene(forest, spp=MAX_SPP + 1)
    with pytest.raises(ValueError, match=r"pass_samples must be an integer in \[1, 4096\], got 0"):
        Renderer(pass_samples=0)


TINY = ["-n", "1", "-i", "5", "--width", "8", "--height", "8", "--sky-samples", "0"]


def test_spp_4096_is_accepted_on_the_command_line_and_4097_refused_with_the_range(tmp_path):
    out = tmp_path / "f.png"
    r = forestcl("render", "-o", str(out), *TINY, "--spp", "4097")
    assert r.returncode == 2 and not out.exists()
    assert r.stderr.strip().splitlines() == [
        "forestcl: error: argument --spp: must be an integer in [1, 4096], got '4097'"]
    r = forestcl("render", "-o", str(out), *TINY, "--spp", "4096")
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 0


def test_ctrl_c_mid_render_leaves_no_file(tmp_path):
    # On a terminal the bar shows the passes; once it is in its second, Ctrl-C (SIGINT) ends
    # the command with status 130 and neither the picture nor a temporary file is left.
    out = tmp_path / "f.png"
    main, terminal = pty.openpty()
    # A terminal 120 columns wide (a new one is 0 wide: the bar would show nothing).
    fcntl.ioctl(terminal, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 120, 0, 0))
    child = subprocess.Popen([sys.executable, "-m", "forestcl", "render", "-o", str(out), "-n", "1",
                              "-i", "5", "--width", "64", "--height", "48", "--spp", "4096",
                              "--bounces", "3"],
                             stdin=subprocess.DEVNULL, stdout=terminal, stderr=terminal)
    os.close(terminal)
    seen = b""
    try:
        while not re.search(rb"pass ([2-9]|\d\d)/64", seen):
            ready, _, _ = select.select([main], [], [], 120)
            assert ready, f"no second pass shown: {seen!r}"
            seen += os.read(main, 4096)
        child.send_signal(signal.SIGINT)
        while True:
            try:
                chunk = os.read(main, 4096)
            except OSError:     # the terminal closed with the child
                break
            if not chunk:
                break
            seen += chunk
        assert child.wait(timeout=120) == 130, seen
    finally:
        if child.poll() is None:
            child.kill()
        os.close(main)
    assert b"forestcl: interrupted" in seen
    assert os.listdir(tmp_path) == []
