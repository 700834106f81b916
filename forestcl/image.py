"""Images to files with Pillow (PNG with text chunks, animated GIF and WebP), written
atomically through `files.write_atomic`, and `show`, a picture for a notebook to draw.

Imports files and params; nothing from geometry/, model/, trace/ or app/.
"""

from __future__ import annotations

import io

import numpy as np
from PIL import Image
from PIL.PngImagePlugin import PngInfo

from .files import output_path, write_atomic
from .params import check_int

ANIMATION_FORMATS = {".gif": "GIF", ".webp": "WEBP"}


def _check_image(image, name: str = "image") -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3 or 0 in image.shape:
        raise ValueError(f"{name} must be a uint8 array of shape (height, width, 3), "
                         f"got {image.dtype} {image.shape}")
    return np.ascontiguousarray(image)


def _write(path, encode) -> str:
    buffer = io.BytesIO()
    encode(buffer)
    write_atomic({path: buffer.getvalue()})
    return str(path)


def save_png(image, path, text: dict[str, str] | None = None) -> str:
    """Write a uint8 (height, width, 3) image as PNG, with `text` as tEXt chunks (keyword:
    value); returns the path written."""
    image = _check_image(image)
    path = output_path(path, (".png",))
    info = None
    if text:
        info = PngInfo()
        for key, value in text.items():
            info.add_text(key, value)
    return _write(path, lambda f: Image.fromarray(image, "RGB").save(f, format="PNG", pnginfo=info))


def show(image) -> Image.Image:
    """A uint8 (height, width, 3) picture, as Renderer.render returns it, as a Pillow image:
    a notebook cell that ends in `forestcl.show(image)` draws it (Jupyter shows what has a
    `_repr_png_`, as Pillow's images do), and it resizes, crops and saves as Pillow's do."""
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
    images = [Image.fromarray(f, "RGB") for f in frames]
    fmt = ANIMATION_FORMATS[path.suffix.lower()]
    return _write(path, lambda f: images[0].save(
        f, format=fmt, save_all=True, append_images=images[1:], duration=round(1000 / fps),
        loop=loop))
