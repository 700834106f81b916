"""Images to files: PNG with text chunks (8- or 16-bit, by our own few lines: Pillow cannot
write 16-bit colour, and its adaptive row filters take two to three times as long as deflating
the rows unfiltered, for files within a tenth of the size either way on rendered forests),
linear OpenEXR (the exr extra), animated GIF and WebP, each written atomically through `files`;
and `show`, a picture for a notebook to draw.

Imports files and params; nothing from geometry/, model/, trace/ or app/.
"""

from __future__ import annotations

import importlib.util
import io
import os
import struct
import zlib
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .files import output_path, write_atomic, write_through
from .params import check_int

ANIMATION_FORMATS = {".gif": "GIF", ".webp": "WEBP"}
EXR_DEPTHS = {16: "half", 32: "float"}   # bits a channel: OpenEXR's pixel types
EXR_NEEDS = "OpenEXR (pip install 'forestcl[exr]')"
# A PNG's rows are deflated in parts of this many bytes, on as many threads as there are
# cores: the same parts, so the same bytes, on any machine.
DEFLATE_PART = 1 << 20


def _check_image(image, name: str = "image", dtypes=(np.uint8,)) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype not in dtypes or image.ndim != 3 or image.shape[2] != 3 or 0 in image.shape:
        raise ValueError(f"{name} must be a {' or '.join(np.dtype(d).name for d in dtypes)} array "
                         f"of shape (height, width, 3), got {image.dtype} {image.shape}")
    return np.ascontiguousarray(image)


def srgb_encode(linear, bits: int = 8) -> np.ndarray:
    """Linear light in [0, 1] (clamped) as sRGB codes of `bits` (8: uint8, 16: uint16), rounded
    to the nearest code, as the kernels encode their 8-bit pictures."""
    c = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    encoded = np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)
    top = (1 << bits) - 1
    return np.rint(encoded * top).astype(np.uint8 if bits == 8 else np.uint16)


def _write(path, encode) -> str:
    buffer = io.BytesIO()
    encode(buffer)
    write_atomic({path: buffer.getvalue()})
    return str(path)


def save_png(image, path, text: dict[str, str] | None = None) -> str:
    """Write a uint8 or uint16 (height, width, 3) image as an 8- or 16-bit PNG, with `text` as
    text chunks (keyword: value); returns the path written."""
    image = _check_image(image, dtypes=(np.uint8, np.uint16))
    path = output_path(path, (".png",))
    return _write(path, lambda f: f.write(png_bytes(image, text)))


def show(image) -> "Image.Image":
    """A uint8 (height, width, 3) picture, as Renderer.render returns it, as a Pillow image:
    a notebook cell that ends in `forestcl.show(image)` draws it (Jupyter shows what has a
    `_repr_png_`, as Pillow's images do), and it resizes, crops and saves as Pillow's do."""
    from PIL import Image
    return Image.fromarray(_check_image(image), "RGB")


def save_animation(frames, path, fps: int = 10, loop: int = 0) -> str:
    """Write equal-sized uint8 (height, width, 3) frames as an animated GIF or WebP, chosen
    by the suffix; `loop` 0 repeats forever. Returns the path written."""
    frames = [_check_image(f, f"frames[{i}]") for i, f in enumerate(frames)]
    if not frames:
        raise ValueError("frames must hold at least one image")
    if any(f.shape != frames[0].shape for f in frames):
        raise ValueError(f"frames must all have one shape; got {sorted({f.shape for f in frames})}")
    fps = check_int("fps", fps, 1, 100)
    loop = check_int("loop", loop, 0, 65535)
    path = output_path(path, tuple(ANIMATION_FORMATS))
    from PIL import Image
    images = [Image.fromarray(f, "RGB") for f in frames]
    fmt = ANIMATION_FORMATS[path.suffix.lower()]
    return _write(path, lambda f: images[0].save(
        f, format=fmt, save_all=True, append_images=images[1:], duration=round(1000 / fps),
        loop=loop))


def png_bytes(image: np.ndarray, text: dict[str, str] | None = None) -> bytes:
    """A uint8 or uint16 (height, width, 3) image as an 8- or 16-bit RGB PNG: the signature,
    IHDR, a text chunk for each of `text` (tEXt, or iTXt for a value beyond Latin-1, as
    Pillow writes them), one IDAT of unfiltered rows (big-endian at 16 bits), IEND."""
    image = _check_image(image, dtypes=(np.uint8, np.uint16))
    height, width = image.shape[:2]
    bits = 8 * image.itemsize
    rows = np.zeros((height, 1 + 3 * width * image.itemsize), np.uint8)  # filter type 0 first
    rows[:, 1:] = image.astype(f">u{image.itemsize}").view(np.uint8).reshape(height, -1)
    return (b"\x89PNG\r\n\x1a\n"
            + _chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, bits, 2, 0, 0, 0))
            + b"".join(_text_chunk(key, value) for key, value in (text or {}).items())
            + _chunk(b"IDAT", _deflate(rows.tobytes())) + _chunk(b"IEND", b""))


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def _text_chunk(key: str, value: str) -> bytes:
    keyword = key.encode("latin-1")
    try:
        return _chunk(b"tEXt", keyword + b"\0" + value.encode("latin-1"))
    except UnicodeEncodeError:    # uncompressed, no language: flags 0 0, two empty fields
        return _chunk(b"iTXt", keyword + b"\0\0\0\0\0" + value.encode("utf-8"))


def _deflate(data: bytes) -> bytes:
    """A zlib stream of `data` at level 6, its parts of DEFLATE_PART bytes deflated at once
    (zlib lets go of the interpreter while it works): each part but the last ends on a byte
    boundary (a sync flush), so that the parts' streams join into one."""
    cuts = list(range(0, len(data), DEFLATE_PART)) + [len(data)]

    def part(k: int) -> bytes:
        z = zlib.compressobj(6, zlib.DEFLATED, -zlib.MAX_WBITS)
        last = k == len(cuts) - 2
        return z.compress(data[cuts[k]:cuts[k + 1]]) + z.flush(zlib.Z_FINISH if last else zlib.Z_SYNC_FLUSH)

    n_parts = len(cuts) - 1
    if n_parts == 1:
        parts = [part(0)]
    else:
        with ThreadPoolExecutor(min(n_parts, os.cpu_count() or 1)) as pool:
            parts = list(pool.map(part, range(n_parts)))
    # The zlib header of a default-level stream, and the Adler-32 of all of the data.
    return b"\x78\x9c" + b"".join(parts) + struct.pack(">I", zlib.adler32(data))


def save_layers(layers: dict, paths: dict) -> None:
    """Each layer (a numpy array) to its .npy path, all at once, atomically."""
    files = {}
    for name, layer in layers.items():
        buffer = io.BytesIO()
        np.save(buffer, np.ascontiguousarray(layer), allow_pickle=False)
        files[output_path(paths[name], (".npy",))] = buffer.getvalue()
    write_atomic(files)


def check_exr() -> None:
    """ValueError unless OpenEXR's package is installed (before any rendering)."""
    if importlib.util.find_spec("OpenEXR") is None:
        raise ValueError(f".exr needs {EXR_NEEDS}")


def exr_channels(name: str, layer: np.ndarray) -> dict[str, np.ndarray]:
    """An AOV as float32 EXR channels (ids are whole numbers, exact up to 2^24): `name.Z` for
    a depth, `name.id` for ids, `name.X/Y/Z` or, for a colour (albedo), `name.R/G/B`."""
    layer = np.asarray(layer)
    if layer.ndim == 2:
        return {f"{name}.{'Z' if layer.dtype.kind == 'f' else 'id'}": layer.astype(np.float32)}
    axes = "RGB" if name == "albedo" else "XYZ"
    return {f"{name}.{axis}": np.ascontiguousarray(layer[..., k], np.float32) for k, axis in enumerate(axes)}


def save_exr(image, path, bits: int = 16, layers: dict | None = None) -> str:
    """Write a float32 (height, width, 3) picture in linear light (Renderer.render(...,
    linear=True)) as an OpenEXR file of R, G, B channels, half (`bits` 16) or float (32),
    and `layers` ({name: (height, width[, 3]) array}, AOVs) as float channels named by
    exr_channels, ZIP-compressed; returns the path written."""
    image = _check_image(image, dtypes=(np.float32,))
    if bits not in EXR_DEPTHS:
        raise ValueError(f"bits must be one of {', '.join(map(str, EXR_DEPTHS))} for .exr, got {bits!r}")
    path = output_path(path, (".exr",))
    check_exr()
    import OpenEXR
    pixels = image.astype(np.float16 if bits == 16 else np.float32)
    channels = {name: np.ascontiguousarray(pixels[..., k]) for k, name in enumerate("RGB")}
    for name, layer in (layers or {}).items():
        if np.shape(layer)[:2] != image.shape[:2]:
            raise ValueError(f"layer {name!r} must be {image.shape[:2]} like the picture, "
                             f"got {np.shape(layer)}")
        channels.update(exr_channels(name, layer))
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    write_through(path, lambda name: OpenEXR.File(header, channels).write(name))
    return str(path)
