"""A quick check that an OpenCL device traces forestcl's kernels correctly: the paper's `-u` for
any device, what to run first on a new GPU or driver (`forestcl selftest --device D`).

Checks, each against something that does not depend on the device:
  watertight   rays from inside a closed sphere, and onto its every vertex and edge midpoint from
               outside, all hit (the test of Woop, Benthin and Wald lets none slip through)
  reference    rays on a still life agree with a float64 brute-force test in numpy
  determinism  the same image bytes for several work-group sizes and every accel mode
  default device  (for another device) the image within a few levels of the plain run's
               device's: PoCL's CPU device, where its compiler works on this processor

Imports render.py, scene.py, geometry/ and params; nothing of app/.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pyopencl as cl
import trimesh

from ..geometry.mesh import Mesh, flat_normals, smooth_normals
from ..params import BARK, GROUND, LEAF, Material
from . import device as devices
from .render import Renderer
from .scene import Camera, Light, Scene, SunLight

MATERIALS = (Material(color=(0.45, 0.3, 0.2), ks=0.1, shininess=12.0),
             Material(color=(0.3, 0.6, 0.2), ka=0.3, kd=0.7, ks=0.4, shininess=40.0),
             Material(color=(0.5, 0.55, 0.35), ka=0.3, kd=0.7, ks=0.0))
# Another implementation's rounding may move an edge or a shadow by a pixel: at most this share
# of pixels may differ from the default device's by more than 2 levels.
PIXEL_TOLERANCE = 1e-3


def make_mesh(objects, ground_size: float = 6.0) -> Mesh:
    """Objects (trimesh, material id[, smooth]), then a ground quad at y = 0 as the last object;
    a smooth object is shaded by its welded vertices' normals, the others flat."""
    s = ground_size
    ground = np.array([[[-s, 0, -s], [s, 0, s], [s, 0, -s]], [[-s, 0, -s], [-s, 0, s], [s, 0, s]]])
    parts = [(m.triangles, mat, bool(smooth and smooth[0])) for m, mat, *smooth in objects]
    parts.append((ground, GROUND, False))
    triangles = np.concatenate([t for t, _, _ in parts]).astype(np.float32)
    material_ids = np.concatenate([np.full(len(t), mat) for t, mat, _ in parts]).astype(np.int32)
    object_ids = np.concatenate([np.full(len(t), i) for i, (t, _, _) in enumerate(parts)]).astype(np.int32)
    normals = np.concatenate([(smooth_normals if smooth else flat_normals)(t.astype(np.float32))
                              for t, _, smooth in parts])
    spheres = []
    for t, _, _ in parts:
        v = t.reshape(-1, 3)
        centre = (v.min(axis=0) + v.max(axis=0)) / 2
        spheres.append([*centre, np.linalg.norm(v - centre, axis=1).max()])
    return Mesh(triangles, material_ids, object_ids, np.array(spheres, np.float32), MATERIALS,
                normals=normals)


def still_life() -> Mesh:
    """A trunk, a crown and a box on a ground quad: small, with shadows, edges and highlights."""
    upright = trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0))
    trunk = trimesh.creation.cylinder(radius=0.25, height=2.0, transform=upright)
    trunk.apply_translation((-1.0, 1.0, 0.0))
    crown = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    crown.apply_translation((-1.0, 2.6, 0.0))
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    box.apply_translation((1.5, 0.5, 1.0))
    return make_mesh([(trunk, BARK), (crown, LEAF, True), (box, BARK)])


def still_life_scene(mesh: Mesh, width: int = 96, height: int = 64, **kw) -> Scene:
    camera = Camera(position=(4.0, 4.0, 7.0), look_at=(0.0, 1.0, 0.0), fov_deg=45.0)
    lights = (SunLight(direction=(-0.6, -1.0, -0.35), intensity=0.9),
              Light(position=(3.0, 5.0, 4.0), intensity=0.3, color=(0.9, 0.9, 1.0)))
    return Scene(mesh, camera=camera, lights=lights, width=width, height=height, **kw)


def brute_force(triangles: np.ndarray, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Nearest t > 0 per ray by Moller-Trumbore in float64 over every triangle (inf on a miss)."""
    v0, v1, v2 = (triangles[:, k].astype(np.float64) for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    best = np.full(len(origins), np.inf)
    for i in range(0, len(origins), 256):
        o = origins[i:i + 256, None].astype(np.float64)
        d = directions[i:i + 256, None].astype(np.float64)
        p = np.cross(d, e2)
        det = np.einsum("rtk,tk->rt", p, e1)
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / det
            s = o - v0
            u = np.einsum("rtk,rtk->rt", s, p) * inv
            q = np.cross(s, e1)
            v = np.einsum("rk,rtk->rt", d[:, 0], q) * inv
            t = np.einsum("rtk,tk->rt", q, e2) * inv
        hit = (det != 0) & (u >= 0) & (v >= 0) & (u + v <= 1) & (t > 0)
        best[i:i + 256] = np.where(hit, t, np.inf).min(axis=1)
    return best


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


def _watertight(renderer: Renderer) -> Check:
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=2.0)
    triangles = sphere.triangles.astype(np.float32)
    k = np.arange(20_000) + 0.5
    phi, z = np.pi * (3.0 - np.sqrt(5.0)) * k, 1.0 - 2.0 * k / len(k)
    inside = np.column_stack([np.sqrt(1 - z * z) * np.cos(phi), z, np.sqrt(1 - z * z) * np.sin(phi)])
    targets = np.concatenate([sphere.vertices, sphere.vertices[sphere.edges_unique].mean(axis=1)])
    outside = targets * 3.0 + np.array([0.01, 0.02, 0.03])
    # And a square of two triangles hit straight down exactly on their shared diagonal, where
    # both edge functions are exactly 0: a test that drops edges misses every one.
    square = np.float32([[[10, 0, 10], [20, 0, 10], [20, 0, 20]], [[10, 0, 10], [20, 0, 20], [10, 0, 20]]])
    k = np.arange(1, 64) / 64.0
    on_edge = np.column_stack([10 + 10 * k, np.full_like(k, 5.0), 10 + 10 * k])
    origins = np.concatenate([np.full_like(inside, 0.1), outside, on_edge]).astype(np.float32)
    directions = np.concatenate([inside, targets - outside,
                                 np.tile([0.0, -1.0, 0.0], (len(k), 1))]).astype(np.float32)
    t, _ = renderer.prepare(np.concatenate([triangles, square])).intersect(origins, directions)
    missed = int((~np.isfinite(t)).sum())
    return Check("watertight", missed == 0,
                 f"{len(t) - missed:,} of {len(t):,} rays through a closed sphere, its vertices "
                 f"and edges, and a shared edge hit")


def _reference(renderer: Renderer, mesh: Mesh) -> Check:
    rng = np.random.default_rng(7)
    n = 3000
    origins = rng.uniform((-4, 0.5, -4), (4, 5, 4), (n, 3)).astype(np.float32)
    targets = rng.uniform((-3, 0, -3), (3, 3.5, 3), (n, 3))
    directions = (targets - origins).astype(np.float32)
    t, _ = renderer.prepare(mesh.triangles).intersect(origins, directions)
    ref = brute_force(mesh.triangles, origins, directions)
    agree = np.isfinite(t) == np.isfinite(ref)
    both = np.isfinite(t) & np.isfinite(ref)
    close = np.abs(t[both] - ref[both]) <= 1e-4 * np.maximum(1.0, ref[both])
    ok = agree.mean() >= 0.999 and close.all()
    return Check("reference", ok, f"{agree.mean():.2%} of {n:,} rays agree with float64 on hit or "
                 f"miss, {close.mean():.2%} of the hits on t")


def _determinism(renderer: Renderer, scene: Scene) -> tuple[Check, np.ndarray]:
    reference = renderer.render(scene)
    limit = renderer.kernels["render"].get_work_group_info(
        cl.kernel_work_group_info.WORK_GROUP_SIZE, renderer.device)
    differ = []
    for options in [{"work_group_size": size} for size in (1, 7, 64) if size <= limit] + \
            [{"accel": "flat"}, {"accel": "spheres"}, {"build": "sah"}]:
        image = Renderer(device=renderer.device, **options).render(scene)
        if not np.array_equal(image, reference):
            differ.append(", ".join(f"{k} {v}" for k, v in options.items()))
    return Check("determinism", not differ,
                 "the same bytes for work-group sizes 1, 7, 64, accel flat and spheres, build sah"
                 if not differ else f"images differ with {'; '.join(differ)}"), reference


def _against_default(device, image: np.ndarray, scene: Scene) -> Check | None:
    """The image against the plain run's device's (PoCL's CPU device where its compiler
    works): None when that is the device under test."""
    default = devices.choose_device()
    if default == device:
        return None
    theirs = Renderer(device=default).render(scene)
    diff = np.abs(theirs.astype(int) - image).max(axis=2)
    share = float((diff > 2).mean())
    return Check("default device", share <= PIXEL_TOLERANCE,
                 f"{share:.3%} of pixels more than 2 levels from {default.name.strip()} "
                 f"[{default.platform.name.strip()}]'s (at most {PIXEL_TOLERANCE:.1%} allowed), "
                 f"largest difference {int(diff.max())}")


def run(device=None) -> tuple[Renderer, list[Check]]:
    """Every check on `device` (as Renderer takes it); DeviceError if it cannot even build."""
    renderer = Renderer(device=device)
    mesh = still_life()
    scene = still_life_scene(mesh, width=192, height=128)
    checks = [_watertight(renderer), _reference(renderer, mesh)]
    determinism, image = _determinism(renderer, scene)
    checks.append(determinism)
    default = _against_default(renderer.device, image, scene)
    if default is not None:
        checks.append(default)
    return renderer, checks
