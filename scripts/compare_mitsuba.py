#!/usr/bin/env python3
"""forestcl's paths against Mitsuba 3's path tracer on a box lit by a sun and a constant sky.

The box is open at the front and over the front half of its roof: a grey floor, back wall and
roof, a red wall on the left and a green one on the right, the sun shining in from the front
right over the roof's edge, so the picture has direct sun, sky light through the openings,
shadow lit only by light from the walls, and colour carried from wall to floor. forestcl
renders it with `bounces=3` (each camera ray's path meets four surfaces, each lit by the sun,
the sky reached by the bounce that escapes or, at the last, by the sky rays); Mitsuba 3
(`scalar_rgb`, the bench extra) with its `path` integrator at max_depth 5 (the same four
surfaces), a `constant` emitter and a `directional` one, on the same triangles and camera
(benchmark.py's mesh and sensor). The two pictures are compared in 8-bit sRGB levels: the mean
absolute difference (noise and bias together) and the mean signed one, forestcl less Mitsuba
(bias alone, as the noise averages out).

The shading terms are matched so that both render the same light: a material's ambient albedo
ka times its colour is the diffuse reflectance of the sky and bounced light, and forestcl's
sun gives kd times the colour times the cosine, which for a Lambertian surface of that
reflectance is the irradiance pi kd / ka times the sun's power. With these reflectances and
lights no path's sample reaches 1 (at most about 0.82), where forestcl clamps.

  python scripts/compare_mitsuba.py                                # 64 spp against 1024
  python scripts/compare_mitsuba.py --spp 64 1024 4096 --reference-spp 4096 --noise --out box/
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

# benchmark.py puts this checkout first on the path: the forestcl below is this one's.
from benchmark import mitsuba_mesh, mitsuba_sensor
from forestcl import Camera, Material, Mesh, Renderer, Scene, SunLight, save_png
from forestcl.geometry.mesh import bounding_spheres
from forestcl.trace.sky import SRGB_LEVELS

SKY = 0.25                   # the constant sky's radiance, linear
SUN_POWER = 0.6              # the sun's colour times intensity, linear
SUN_ELEVATION, SUN_AZIMUTH = 40.0, 150.0
GREY, RED, GREEN = (0.6, 0.6, 0.6), (0.6, 0.15, 0.1), (0.15, 0.45, 0.15)   # linear reflectances
BOUNCES = 3
MAX_DEPTH = BOUNCES + 2      # Mitsuba counts the emitter seen as one more


def linear_to_srgb(c):
    c = np.asarray(c, np.float64)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055)


def quad(a, b, c, d):
    return [[a, b, c], [a, c, d]]


def box() -> list[tuple[list, tuple]]:
    """The box's quads by reflectance: 10 wide (x), 10 deep (z, the back wall at 0), 6 high."""
    return [
        (quad((0, 0, 0), (10, 0, 0), (10, 0, 10), (0, 0, 10)), GREY),          # floor
        (quad((0, 0, 0), (0, 6, 0), (10, 6, 0), (10, 0, 0)), GREY),            # back wall
        (quad((0, 6, 0), (0, 6, 5), (10, 6, 5), (10, 6, 0)), GREY),            # roof, the back half
        (quad((0, 0, 0), (0, 0, 10), (0, 6, 10), (0, 6, 0)), RED),             # left wall
        (quad((10, 0, 0), (10, 6, 0), (10, 6, 10), (10, 0, 10)), GREEN),       # right wall
    ]


def forestcl_scene(spp: int, width: int, height: int) -> Scene:
    parts = box()
    tris = np.array([t for quads, _ in parts for t in quads], np.float32)
    material_ids = np.repeat(np.arange(len(parts), dtype=np.int32), [len(q) for q, _ in parts])
    # ka 1: the colour is the reflectance; kd 1: the sun adds colour x cosine x power.
    materials = tuple(Material(color=tuple(linear_to_srgb(r)), ka=1.0, kd=1.0, ks=0.0) for _, r in parts)
    mesh = Mesh(tris, material_ids, np.zeros(len(tris), np.int32),
                bounding_spheres(tris, np.array([0, len(tris)])), materials)
    sun = SunLight.from_angles(SUN_ELEVATION, SUN_AZIMUTH, intensity=SUN_POWER)
    return Scene(mesh, camera=Camera((5.0, 4.0, 16.0), (5.0, 2.5, 3.0), fov_deg=40.0), lights=[sun],
                 background=tuple(float(linear_to_srgb(SKY)) for _ in range(3)), width=width,
                 height=height, spp=spp, bounces=BOUNCES, shading="flat", exposure=0.0)


def mitsuba_render(scene: Scene, spp: int, seed: int = 0) -> np.ndarray:
    """Mitsuba 3's picture of the same box, linear RGB float (height, width, 3)."""
    import mitsuba as mi
    mi.set_variant("scalar_rgb")
    parts = box()
    shapes = {}
    for k, (quads, reflectance) in enumerate(parts):
        bsdf = {"type": "twosided",    # forestcl's triangles are lit from either side
                "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": list(reflectance)}}}
        shapes[f"part{k}"] = mitsuba_mesh(np.array(quads, np.float32), f"part{k}", bsdf)
    sun = scene.lights[0]
    irradiance = math.pi * SUN_POWER      # kd / ka = 1
    loaded = mi.load_dict({
        "type": "scene",
        "integrator": {"type": "path", "max_depth": MAX_DEPTH},
        "sensor": mitsuba_sensor(scene, spp),
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": [SKY] * 3}},
        "sun": {"type": "directional", "direction": list(sun.direction),
                "irradiance": {"type": "rgb", "value": [irradiance] * 3}},
        **shapes,
    })
    return np.array(mi.render(loaded, spp=spp, seed=seed))[..., :3]


def srgb_levels(linear: np.ndarray) -> np.ndarray:
    """8-bit sRGB codes, rounded as forestcl's kernel rounds (sky.SRGB_LEVELS)."""
    return (np.searchsorted(SRGB_LEVELS, np.clip(linear, 0.0, 1.0).astype(np.float32), side="right")
            - 1).clip(0, 255).astype(np.uint8)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--spp", type=int, nargs="+", default=[64], help="forestcl's samples per pixel (64)")
    ap.add_argument("--reference-spp", type=int, default=1024, help="Mitsuba's samples per pixel (1024)")
    ap.add_argument("--width", type=int, default=160, help="picture width (160)")
    ap.add_argument("--height", type=int, default=120, help="picture height (120)")
    ap.add_argument("--device", help="forestcl's OpenCL device (as for forestcl render)")
    ap.add_argument("--noise", action="store_true",
                    help="also render Mitsuba's picture again with another seed and print how far "
                         "the two are apart: the part of the mean difference that is the "
                         "reference's own noise")
    ap.add_argument("--out", type=Path, help="a folder to write the pictures to, as PNG")
    args = ap.parse_args()
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)

    start = time.perf_counter()
    reference = srgb_levels(mitsuba_render(forestcl_scene(1, args.width, args.height), args.reference_spp))
    print(f"Mitsuba 3 path, max_depth {MAX_DEPTH}, {args.reference_spp} spp, {args.width}x{args.height}: "
          f"{time.perf_counter() - start:.1f} s")
    if args.out:
        save_png(reference, args.out / f"mitsuba_{args.reference_spp}.png")
    if args.noise:
        again = srgb_levels(mitsuba_render(forestcl_scene(1, args.width, args.height),
                                           args.reference_spp, seed=1))
        diff = again.astype(np.float64) - reference
        print(f"Mitsuba's {args.reference_spp} spp against itself with another seed: mean "
              f"|difference| {np.abs(diff).mean():.2f} levels, signed {diff.mean():+.3f}")
    renderer = Renderer(device=args.device)
    for spp in args.spp:
        start = time.perf_counter()
        image = renderer.render(forestcl_scene(spp, args.width, args.height))
        seconds = time.perf_counter() - start
        diff = image.astype(np.float64) - reference
        print(f"forestcl bounces={BOUNCES}, {spp:5d} spp ({seconds:6.1f} s) against Mitsuba's "
              f"{args.reference_spp}: mean |difference| {np.abs(diff).mean():.2f} levels, "
              f"signed {diff.mean():+.3f}")
        if args.out:
            save_png(image, args.out / f"forestcl_{spp}.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
