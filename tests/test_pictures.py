"""Pictures for pipelines: linear OpenEXR (half and float) and 16-bit PNG, each against the
8-bit PNG the kernel encodes; bad bit depths and a missing OpenEXR named; nothing half-written."""

import os
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from conftest import forestcl
from forestcl.image import save_exr, save_png, srgb_encode

OpenEXR = pytest.importorskip("OpenEXR", reason="the exr extra (OpenEXR) is not installed")

SMALL = ["-n", "3", "-i", "40", "--bounds=-10,-10,10,10", "--width", "96", "--height", "54",
         "--sky", "daylight", "--spp", "4"]


def exr_pixels(path):
    """R, G, B of an EXR as float32 (h, w, 3), read by OpenEXR, and their pixel type."""
    channels = OpenEXR.File(str(path), separate_channels=True).channels()
    assert sorted(channels) == ["B", "G", "R"]
    return np.stack([channels[c].pixels for c in "RGB"], axis=-1).astype(np.float32), channels["R"].pixels.dtype


def png16_pixels(path):
    """A 16-bit RGB PNG's pixels, decoded here from its chunks (Pillow reads them as 8-bit)."""
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    at, idat, header = 8, b"", None
    while at < len(data):
        size, kind = struct.unpack(">I4s", data[at:at + 8])
        body = data[at + 8:at + 8 + size]
        if kind == b"IHDR":
            header = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat += body
        at += 12 + size
    width, height, depth, colour = header[:4]
    assert (depth, colour) == (16, 2)
    rows = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(height, 1 + 6 * width)
    assert (rows[:, 0] == 0).all()                   # no filter, as written
    return rows[:, 1:].copy().view(">u2").reshape(height, width, 3).astype(np.uint16)


@pytest.fixture(scope="module")
def pictures(tmp_path_factory):
    """The same picture as the kernel's 8-bit PNG, a half and a float EXR and a 16-bit PNG."""
    folder = tmp_path_factory.mktemp("pictures")
    out = {}
    for name, how in (("png", []), ("exr", []), ("exr32", ["--bit-depth", "32"]),
                      ("png16", ["--bit-depth", "16"])):
        out[name] = folder / f"{name}.{name[:3]}"
        r = forestcl("render", *SMALL, *how, "-o", str(out[name]))
        assert r.returncode == 0, r.stderr
    return out


def test_the_exr_is_the_png_in_linear_light(pictures):
    png = np.asarray(Image.open(pictures["png"]).convert("RGB")).astype(int)
    half, kind = exr_pixels(pictures["exr"])
    assert kind == np.float16
    full, kind = exr_pixels(pictures["exr32"])
    assert kind == np.float32
    assert 0.0 <= full.min() and full.max() <= 1.0 and full.std() > 0.02      # linear light, a forest
    # Encoded as the kernel encodes, the float EXR is the PNG but for values on a rounding
    # edge, and the half one within a level.
    off = np.abs(srgb_encode(full).astype(int) - png)
    assert off.max() <= 1 and (off > 0).mean() < 1e-3
    assert np.abs(srgb_encode(half).astype(int) - png).max() <= 1
    assert np.abs(half - full).max() <= 1e-3


def test_a_16_bit_png_holds_the_picture_finer(pictures):
    png = np.asarray(Image.open(pictures["png"]).convert("RGB")).astype(int)
    fine = png16_pixels(pictures["png16"])
    assert np.abs(np.rint(fine / 257.0) - png).max() <= 1
    # More levels than 8 bits have: most pixels sit between two 8-bit codes.
    assert (fine % 257 != 0).mean() > 0.9
    # Pillow opens it too (as 8-bit).
    with Image.open(pictures["png16"]) as image:
        assert image.size == (96, 54)


def test_python_api_writes_a_linear_exr(tmp_path, renderer):
    import forestcl
    scene = forestcl.Scene(forestcl.Forest.generate(2, bounds=((-6, -6), (6, 6)), seed=2, iterations=30),
                           width=48, height=27)
    linear = renderer.render(scene, linear=True)
    assert linear.dtype == np.float32 and linear.shape == (27, 48, 3)
    save_exr(linear, tmp_path / "a.exr", bits=32)
    np.testing.assert_array_equal(exr_pixels(tmp_path / "a.exr")[0], linear)
    save_png(srgb_encode(linear, 16), tmp_path / "a.png")
    assert np.abs(png16_pixels(tmp_path / "a.png") / 257.0 - srgb_encode(linear)).max() <= 0.51
    with pytest.raises(ValueError, match="bits must be one of 16, 32"):
        save_exr(linear, tmp_path / "b.exr", bits=8)
    with pytest.raises(ValueError, match="float32 array of shape"):
        save_exr(srgb_encode(linear), tmp_path / "b.exr")
    assert sorted(os.listdir(tmp_path)) == ["a.exr", "a.png"]


@pytest.mark.parametrize("args, names", [
    (["-o", "x.exr", "--bit-depth", "8"], "--bit-depth 8: a .exr picture holds 16 or 32 bits"),
    (["-o", "x.png", "--bit-depth", "32"], "--bit-depth 32: a .png picture holds 8 or 16 bits"),
    (["-o", "x.tiff"], "-o/--output must end in one of .png, .exr"),
    (["-o", "x.png", "--bit-depth", "12"], "--bit-depth: invalid choice"),
])
def test_bad_pictures_are_one_line_naming_the_flag(tmp_path, args, names):
    r = forestcl("render", *SMALL, *args, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("forestcl: error: "), r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and names in r.stderr, r.stderr
    assert os.listdir(tmp_path) == []


def test_an_exr_without_openexr_names_the_extra(tmp_path):
    """As on a machine without the exr extra: OpenEXR cannot be imported."""
    hide = tmp_path / "hide"
    hide.mkdir()
    (hide / "sitecustomize.py").write_text("import sys\nsys.modules['OpenEXR'] = None\n")
    out = tmp_path / "out"
    out.mkdir()
    r = forestcl("render", *SMALL, "-o", str(out / "x.exr"), env={"PYTHONPATH": str(hide)})
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip() == "forestcl: error: .exr needs OpenEXR (pip install 'forestcl[exr]')"
    assert os.listdir(out) == []
