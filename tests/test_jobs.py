"""The render job in this process: shots against plain renders, the recipe's own view, tiles,
frames on disk and their digests. (The Dask executor is tests/test_cluster.py; the commands
that use it are tests/test_cli.py and tests/test_animate.py.)"""

import os

import numpy as np
import pytest
from PIL import Image

from forestcl import Camera
from forestcl.app import animate, jobs
from forestcl.app.jobs import FRAME_KEY, FrameRenderer, InProcess, Job, render_frames
from forestcl.app.recipe import Recipe
from forestcl.trace.registry import DEFAULT_ACCEL, DEFAULT_BUILDER

SMALL = {"trees": 3, "iterations": 40, "bounds": "-10,-10,10,10", "width": 64, "height": 36}


@pytest.fixture(scope="module")
def recipe():
    return Recipe.from_dict(SMALL)


@pytest.fixture(scope="module")
def frames():
    return FrameRenderer()


@pytest.fixture
def still(renderer):
    def still(recipe, forest=None, **view):
        """A plain render, the way `forestcl render` makes it."""
        forest = recipe.make_forest() if forest is None else forest
        return renderer.render(Recipe({**recipe.values, **view}).make_scene(forest))
    return still


def test_turntable_starts_at_the_still_and_comes_round(recipe, frames, still):
    shots = animate.turntable_shots(4)
    assert [s["turn"] for s in shots] == [0, 90, 180, 270]
    assert np.array_equal(frames.render(recipe, shots[0])[0], still(recipe))
    # A quarter turn: the camera keeps its height and its distance from the look-at point.
    grown = recipe.make_forest()
    base = Camera.framing(grown.to_mesh(), aspect=64 / 36)
    quarter = jobs._turned(base, 90.0)
    reach = np.hypot(*np.subtract(base.position, base.look_at)[[0, 2]])
    assert quarter[1] == base.position[1]
    assert np.hypot(quarter[0] - base.look_at[0], quarter[2] - base.look_at[2]) == pytest.approx(reach)
    turned = still(recipe, grown, camera=quarter, look_at=base.look_at, fov=base.fov_deg)
    assert np.array_equal(frames.render(recipe, shots[1])[0], turned)


def test_growth_keeps_one_camera_framed_on_the_grown_forest(recipe, still):
    shots = animate.growth_shots(4)
    assert shots[-1] == {"stage": [4, 4]}
    grown = recipe.make_forest()
    base = Camera.framing(grown.to_mesh(), aspect=64 / 36)
    view = {"camera": base.position, "look_at": base.look_at, "fov": base.fov_deg}
    # Rendered in order (growing on) and out of order (growing again) on one renderer.
    r = FrameRenderer()
    images = {k: r.render(recipe, shots[k])[0] for k in (0, 1, 3, 2)}
    assert np.array_equal(images[3], still(recipe))
    for k in (0, 1, 2):
        # The forest grown straight to this stage, seen from the grown forest's camera.
        staged = recipe.make_forest(iterations=40 * (k + 1) // 4)
        assert np.array_equal(images[k], still(recipe, staged, **view)), k
    assert not np.array_equal(images[0], images[3])


def test_sun_path_frames_differ(recipe, frames, still):
    shots = animate.sun_path_shots(3, 40.0)
    noon = frames.render(recipe, shots[1])[0]
    assert np.array_equal(noon, still(recipe, sun_elevation=40.0, sun_azimuth=180.0))
    assert not np.array_equal(frames.render(recipe, shots[0])[0], noon)


def test_the_recipes_own_view_is_what_render_draws(frames, still):
    """{} is the still as `forestcl render` frames it (its --view too); a stage in its own view
    is framed on the forest as it is then, and the kept mesh and scene are reused."""
    ground = Recipe.from_dict({**SMALL, "view": "ground"})
    assert np.array_equal(frames.render(ground, {})[0], still(ground))
    recipe = Recipe.from_dict(SMALL)
    half = frames.render(recipe, {"stage": [1, 2], "own_view": True})[0]
    assert np.array_equal(half, still(recipe, recipe.make_forest(iterations=20)))
    scene = frames.scene(recipe, {"stage": [1, 2], "own_view": True})
    assert frames.scene(recipe, {"stage": [1, 2], "own_view": True}) is scene
    assert np.array_equal(frames.render(recipe, {"stage": [2, 2], "own_view": True})[0], still(recipe))


def test_a_frame_renderer_adds_up_its_timings_and_announces(recipe):
    notes, timings = [], {}
    r = FrameRenderer(announce=notes.append, timings=timings)
    r.render(Recipe.from_dict({**SMALL, "fog": 0.3}), {})
    assert set(timings) == {"kernel build", "growth", "mesh", "acceleration build", "blas build",
                            "tlas build", "render", "rays"}
    assert timings["rays"] >= 64 * 36 and all(v >= 0 for v in timings.values())
    assert any(note.startswith("warning: the haze") for note in notes)


def test_tiled_frames_are_the_whole_frames(recipe, tmp_path):
    shots = tuple(animate.turntable_shots(3))
    whole, tiled = tmp_path / "whole", tmp_path / "tiled"
    render_frames(Job(recipe, shots), whole, InProcess(), announce=lambda p: None)
    render_frames(Job(recipe, shots, tiles=(3, 2)), tiled, InProcess(), chunk=4, announce=lambda p: None)
    for name in sorted(os.listdir(whole)):
        assert (whole / name).read_bytes() == (tiled / name).read_bytes()
    with pytest.raises(ValueError, match="--tiles 65x1 .* at most 64x36"):
        Job(recipe, shots, tiles=(65, 1)).tasks([0], 1)


def test_tasks_hold_chunks_of_items_in_frame_order(recipe):
    job = Job(recipe, tuple(animate.turntable_shots(2)), tiles=(2, 1))
    tasks = job.tasks([0, 1], 3)
    assert [[(i["frame"], i["window"]) for i in t["items"]] for t in tasks] == [
        [(0, [0, 0, 32, 36]), (0, [32, 0, 64, 36]), (1, [0, 0, 32, 36])], [(1, [32, 0, 64, 36])]]
    assert [jobs.task_label(t) for t in tasks] == ["frames 0-1", "frame 1"]
    assert tasks[0]["render"] == {"device": None, "compute_units": None, "work_group_size": None,
                                  "accel": DEFAULT_ACCEL, "build": DEFAULT_BUILDER}


def test_frames_say_what_they_are(recipe, tmp_path):
    job = Job(recipe, tuple(animate.turntable_shots(2)))
    paths = render_frames(job, tmp_path / "f", InProcess(), announce=lambda p: None)
    assert [p.name for p in paths] == ["frame_0000.png", "frame_0001.png"]
    assert Image.open(paths[1]).text[FRAME_KEY] == job.frame_digest(1) != job.frame_digest(0)
    assert jobs.frame_is_right(paths[1], job.frame_digest(1))
    assert not jobs.frame_is_right(paths[1], job.frame_digest(0))
    # Another seed is another frame; tiles and work-group sizes give the same bytes, so the same.
    other = Job(Recipe.from_dict({**SMALL, "seed": 1}), job.shots)
    assert other.frame_digest(1) != job.frame_digest(1)
    assert Job(recipe, job.shots, tiles=(2, 2), work_group_size=7).frame_digest(1) == job.frame_digest(1)
