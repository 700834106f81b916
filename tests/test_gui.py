"""The window's server, through Starlette's test client, with real renders on the default device."""

import io
import json
import re
import shlex
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

pytest.importorskip("starlette", reason="the gui extra (starlette) is not installed")
from PIL import Image
from starlette.testclient import TestClient

from conftest import forestcl
from forestcl.app import config
from forestcl.app.cli import build_parser
from forestcl.app.gui import DEVICE_SETTINGS, SECTIONS, SLIDERS, create_app
from forestcl.app.recipe import Recipe
from forestcl.trace.registry import DEFAULT_ACCEL, DEFAULT_BUILDER

SMALL = {"trees": "3", "iterations": "40", "width": "160", "height": "90", "bounds": "-10,-10,10,10"}


@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(80, names=("testserver",))) as c:
        yield c


def submit(client, action="generate", preview=False, **changes):
    r = client.post("/api/jobs", json={"action": action, "preview": preview,
                                       "settings": {**SMALL, **changes}})
    assert r.status_code == 202, r.text
    return r.json()


def events(client, job):
    """Every event of a job, in order, as (name, data); the stream ends with the job."""
    with client.stream("GET", job["events"]) as stream:
        text = "".join(stream.iter_text())
    out = []
    for block in text.strip().split("\n\n"):
        name, data = block.split("\n")
        out.append((name.removeprefix("event: "), json.loads(data.removeprefix("data: "))))
    return out


def picture(client, url):
    r = client.get(url)
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    return np.asarray(Image.open(io.BytesIO(r.content)).convert("RGB"))


def test_the_page_and_its_files_are_served(client):
    page = client.get("/")
    assert page.status_code == 200 and 'id="generate"' in page.text and 'id="grow"' in page.text
    assert 'img id="picture"' in page.text and "<progress" in page.text
    files = [client.get(f"/static/{name}") for name in ("gui.js", "gui.css")]
    assert [f.status_code for f in files] == [200, 200]
    for text in (page.text, *(f.text for f in files)):
        assert not re.search(r"https?:|//[a-z]", text.replace("// ", ""))   # nothing from afar


def test_the_panel_describes_every_setting_once(client):
    panel = client.get("/api/settings").json()
    names = [s["name"] for section in panel["sections"] for s in section["settings"]]
    assert sorted(names) == sorted([*Recipe.from_dict({}).values, *DEVICE_SETTINGS])
    assert [s["title"] for s in panel["sections"]] == [title for title, _ in SECTIONS]
    rows = {s["name"]: s for section in panel["sections"] for s in section["settings"]}
    for name, (lo, hi, _) in SLIDERS.items():      # a slider never leaves what is allowed
        low, high, lo_open, hi_open = rows[name]["range"]
        assert (lo > low if lo_open else lo >= low) and (hi < high if hi_open else hi <= high), name
    assert rows["ratio"]["flag"] == "--ratio" and rows["leaf_color"]["kind"] == "colour"
    from forestcl import PRESETS
    assert panel["presets"]["oak"]["taper"] == PRESETS["oak"].params.taper    # shown where left to the preset
    assert panel["presets"]["oak"]["iterations"] == PRESETS["oak"].iterations


def test_generate_sends_progress_then_a_draft_then_the_final_picture(client, renderer):
    job = submit(client)
    got = events(client, job)
    names = [name for name, _ in got]
    assert names[-1] == "done" and names.count("draft") == 1 and names.count("final") == 1
    assert names.index("draft") < names.index("final")
    stages = [d["stage"] for name, d in got if name == "progress"]
    assert (stages.index("growth") < stages.index("mesh") < stages.index("build")
            < stages.index("render draft") < stages.index("render final"))
    growth = [d["done"] for name, d in got if name == "progress" and d["stage"] == "growth"]
    assert growth == list(range(1, 41))
    rows = [d["done"] for name, d in got if name == "progress" and d["stage"] == "render final"]
    assert rows[-1] == 90 and rows == sorted(rows)
    draft, final = (dict(got)[k] for k in ("draft", "final"))
    assert (draft["width"], draft["height"]) == (40, 22) and (final["width"], final["height"]) == (160, 90)
    image = picture(client, final["url"])
    assert image.shape == (90, 160, 3) and image.std() > 10          # a forest, not a blank
    assert picture(client, draft["url"]).shape == (22, 40, 3)
    # The same bytes as the recipe makes without the window.
    recipe = Recipe.from_dict(SMALL)
    np.testing.assert_array_equal(image, renderer.render(recipe.make_scene(recipe.make_forest())))


def test_grow_and_draw_grows_the_forest_and_the_saved_scene_says_so(client):
    first = dict(events(client, submit(client)))
    got = events(client, submit(client, "grow", iterations="20"))
    growth = [d["done"] for name, d in got if name == "progress" and d["stage"] == "growth"]
    assert growth == list(range(1, 21)) and got[-1][0] == "done"
    grown = picture(client, dict(got)["final"]["url"])
    assert not np.array_equal(grown, picture(client, first["final"]["url"]))
    toml = client.get("/api/export/scene.toml")
    assert toml.status_code == 200 and "iterations = 60" in toml.text    # 40, then 20 more
    # A view change draws the grown forest again without growing it.
    got = events(client, submit(client, "draw", iterations="20", fov="30"))
    assert not any(d.get("stage") in ("growth", "mesh", "build") for _, d in got)


def test_a_draw_in_the_wind_poses_the_forest_at_its_moment(client, renderer):
    still = dict(events(client, submit(client, "generate", preview=True)))["draft"]
    got = events(client, submit(client, "draw", preview=True, wind="25,90", time="2.5"))
    stages = [d["stage"] for name, d in got if name == "progress"]
    assert "pose" in stages and "growth" not in stages        # the same forest, posed
    swaying = dict(got)["draft"]
    assert swaying["camera"] == still["camera"]               # framed on the still forest
    image = picture(client, swaying["url"])
    assert not np.array_equal(image, picture(client, still["url"]))
    # The picture the recipe makes at that moment without the window.
    recipe = Recipe.from_dict({**SMALL, "wind": "25,90", "time": "2.5", "width": 40, "height": 22})
    np.testing.assert_array_equal(image, renderer.render(recipe.make_scene(recipe.make_forest())))


def test_exports_make_the_picture_again(client, tmp_path, renderer):
    final = dict(events(client, submit(client, camera="20,15,20", look_at="0,3,0")))["final"]
    assert final["camera"] == [20, 15, 20] and final["look_at"] == [0, 3, 0]
    png = client.get("/api/export/forest.png")
    assert png.headers["content-disposition"] == 'attachment; filename="forest.png"'
    np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(png.content))), picture(client, final["url"]))
    path = tmp_path / "scene.toml"
    path.write_bytes(client.get("/api/export/scene.toml").content)
    settings = config.load(path)
    assert settings.pop("accel") == DEFAULT_ACCEL and settings.pop("build") == DEFAULT_BUILDER
    recipe = Recipe.from_dict(settings)
    np.testing.assert_array_equal(picture(client, final["url"]),
                                  renderer.render(recipe.make_scene(recipe.make_forest())))
    argv = shlex.split(client.get("/api/export/command.txt").text)
    assert argv[:2] == ["forestcl", "render"]
    assert Recipe.from_args(build_parser().parse_args(argv[1:])) == recipe
    import trimesh
    glb = client.get("/api/export/forest.glb")
    assert glb.headers["content-type"] == "model/gltf-binary"
    scene = trimesh.load(io.BytesIO(glb.content), file_type="glb")
    assert len(scene.geometry) >= 3
    assert client.get("/api/export/passwd").status_code == 404


def test_loading_a_scene_file_gives_the_panel_its_settings(client):
    r = client.post("/api/load", content=b'trees = 7\nleaf-color = "red"\nlight = ["1,20,1:0.5"]\n'
                                         b'work-group-size = 16\n')
    assert r.status_code == 200
    assert r.json()["settings"] == {**Recipe.from_dict({"trees": 7, "leaf_color": "red",
                                                        "light": ["1,20,1:0.5"]}).to_dict(),
                                    "work_group_size": 16, "accel": DEFAULT_ACCEL, "build": DEFAULT_BUILDER}
    bad = client.post("/api/load", content=b"ratio = 2\n")
    assert bad.status_code == 400 and bad.json()["field"] == "ratio" and "(0, 1)" in bad.json()["error"]
    assert client.post("/api/load", content=b"trees = = 3").status_code == 400
    assert client.post("/api/load", content=b"\xff\xfe").status_code == 400


@pytest.mark.parametrize("settings, field, words", [
    ({"ratio": "1.5"}, "ratio", "--ratio: must be a number in (0, 1), got '1.5'"),
    ({"trees": "0"}, "trees", "-n/--trees: must be an integer in [1, 1073741824]"),
    ({"width": "20000"}, "width", "--width: must be an integer in [1, 16384]"),
    ({"leaf_color": "greenish"}, "leaf_color", "CSS colour"),
    ({"sky": "night"}, "sky", "invalid choice: 'night'"),
    ({"work_group_size": "0"}, "work_group_size", "--work-group-size: must be an integer in [1, 4096]"),
    ({"accel": "octree"}, "accel", "invalid choice"),
    ({"colour": "red"}, "colour", "unknown setting 'colour'"),
    ({"sun": "0,-1,0", "sun_elevation": "30"}, "sun", "both place the sun"),
])
def test_a_bad_value_is_refused_with_its_message_and_field(client, settings, field, words):
    r = client.post("/api/jobs", json={"action": "generate", "settings": {**SMALL, **settings}})
    assert r.status_code == 400
    assert r.json()["field"] == field and words in r.json()["error"]


def test_bad_requests_are_refused_and_the_server_goes_on(client):
    assert client.post("/api/jobs", content=b"not json").status_code == 400
    assert client.post("/api/jobs", json=[1, 2]).status_code == 400
    assert "action must be one of" in client.post("/api/jobs", json={"action": "rm"}).json()["error"]
    assert "too large" in client.post("/api/load", content=b"#" * (2 << 20)).json()["error"]
    assert client.get("/api/jobs/999999/events").status_code == 404
    assert client.get("/api/jobs/1/nothing.png").status_code == 404
    # A run that fails (the branch budget) is an error event; the next job works.
    got = events(client, submit(client, trees="400", feed="1000000", iterations="400", prototypes="unique"))
    assert got[-1][0] == "error" and "branches" in got[-1][1]["message"]
    assert events(client, submit(client))[-1][0] == "done"


def test_a_newer_job_supersedes_an_older_one(client):
    old = submit(client, width="640", height="360", spp="4")
    new = submit(client, seed="5")
    old_events, new_events = events(client, old), events(client, new)
    assert old_events[-1] == ("superseded", {"job": old["job"], "by": new["job"]})
    assert "final" not in dict(old_events) and new_events[-1][0] == "done"
    # Many at once: every one ends, only the last draws its final picture.
    jobs = [submit(client, seed=str(k)) for k in range(5)]
    ends = [events(client, job)[-1][0] for job in jobs]
    assert ends == ["superseded"] * 4 + ["done"]


def test_a_preview_draws_the_draft_only(client):
    got = events(client, submit(client, "draw", preview=True, camera="15,10,15"))
    assert [n for n, _ in got if n in ("draft", "final")] == ["draft"] and got[-1][0] == "done"


def test_requests_from_another_site_are_forbidden(client):
    assert client.get("/api/settings", headers={"Origin": "http://testserver"}).status_code == 200
    for headers in ({"Origin": "http://evil.example"}, {"Host": "evil.example"},
                    {"Host": "testserver:8080"}, {"Origin": "null"}):
        r = client.get("/api/settings", headers=headers)
        assert r.status_code == 403, headers
    assert client.post("/api/jobs", json={"settings": SMALL},
                       headers={"Origin": "http://evil.example"}).status_code == 403
    assert client.get("/", headers={"Host": "127.0.0.1"}).status_code == 200     # an address
    assert client.get("/", headers={"Host": "[::1]"}).status_code == 200


def test_nothing_to_export_before_a_picture():
    with TestClient(create_app(80, names=("testserver",))) as fresh:
        r = fresh.get("/api/export/forest.png")
        assert r.status_code == 404 and "Generate first" in r.json()["error"]


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_forestcl_gui_serves_the_page_on_this_machine_only():
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "forestcl", "gui", "--no-browser", "--port", str(port)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert f"http://127.0.0.1:{port}/" in proc.stdout.readline()
        for _ in range(100):
            try:
                page = urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5).read().decode()
                break
            except urllib.error.URLError:
                time.sleep(0.1)
        assert 'id="generate"' in page
        foreign = urllib.request.Request(f"http://127.0.0.1:{port}/api/settings",
                                         headers={"Host": f"rebound.example:{port}"})
        with pytest.raises(urllib.error.HTTPError, match="403"):
            urllib.request.urlopen(foreign, timeout=5)
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_forestcl_gui_refuses_a_bad_port_and_warns_on_an_open_host():
    r = forestcl("gui", "--port", "70000", timeout=60)
    assert r.returncode == 2 and "--port: must be an integer in [1, 65535]" in r.stderr
    proc = subprocess.Popen([sys.executable, "-m", "forestcl", "gui", "--no-browser", "--host", "0.0.0.0",
                             "--port", str(_free_port())], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        assert "WARNING: serving on 0.0.0.0" in proc.stderr.readline()
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def test_device_settings_make_a_new_renderer_with_the_same_picture(client):
    bvh = dict(events(client, submit(client)))["final"]
    got = events(client, submit(client, "draw", accel="flat", work_group_size="16"))
    stages = [d["stage"] for name, d in got if name == "progress"]
    assert stages[0] == "kernel build" and "build" in stages and got[-1][0] == "done"
    np.testing.assert_array_equal(picture(client, dict(got)["final"]["url"]), picture(client, bvh["url"]))
    assert "--work-group-size=16 --accel=flat" in client.get("/api/export/command.txt").text


def test_a_final_of_several_passes_is_refined_pass_by_pass(client, renderer):
    # 130 samples take three passes: the draft, then the picture after the first and the second
    # pass, then the final, whose rows the progress counts once per pass.
    job = submit(client, spp="130", width="48", height="27")
    got = events(client, job)
    names = [name for name, _ in got]
    assert names.count("draft") == 3 and names.index("final") > max(
        i for i, name in enumerate(names) if name == "draft")
    refined = [d for name, d in got if name == "draft"][1:]
    assert [d["url"].split("?")[1] for d in refined] == ["samples=43", "samples=86"]
    rows = [d["done"] for name, d in got if name == "progress" and d["stage"] == "render final"]
    assert rows[-1] == 27 * 3 and all(d["total"] == 27 * 3 for name, d in got
                                      if name == "progress" and d["stage"] == "render final")
    final = picture(client, dict(got)["final"]["url"])
    latest = picture(client, refined[-1]["url"])     # the last pass's picture replaced the first's
    assert latest.shape == final.shape and not np.array_equal(latest, final)
    recipe = Recipe.from_dict({**SMALL, "spp": "130", "width": "48", "height": "27"})
    np.testing.assert_array_equal(final, renderer.render(recipe.make_scene(recipe.make_forest())))
