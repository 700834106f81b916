"""Mesh -> files through trimesh: glTF (.glb/.gltf), OBJ (+ .mtl) and PLY.

Every file is written through `files.write_atomic`, so an error never leaves a
half-written file behind.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import trimesh

from .files import output_path, write_atomic
from .mesh import Mesh
from .params import BARK, GROUND, LEAF, ROCK, SNOW
from .tree import mix64

FORMATS = (".glb", ".gltf", ".obj", ".ply")
_PART_NAMES = {BARK: "bark", LEAF: "leaves", GROUND: "ground", ROCK: "rock", SNOW: "snow"}


def indexed(triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A triangle soup (T, 3, 3) as shared vertices float32 (V, 3) and faces int64 (T, 3).

    Vertices merge where their float32 coordinates are bit for bit the same, which is how
    the mesh builder shares them. Rows are grouped by a 64-bit hash of their bits (a sort
    of integers, several times faster than trimesh's rounding merge), and the result is
    checked against the soup, so a hash collision costs time, never a wrong vertex.
    """
    soup = np.ascontiguousarray(triangles, dtype=np.float32).reshape(-1, 3)
    if not len(soup):
        return soup, np.empty((0, 3), dtype=np.int64)
    bits = soup.view(np.uint32).astype(np.uint64)
    with np.errstate(over="ignore"):
        key = mix64((bits[:, 0] << np.uint64(32)) | bits[:, 1]) ^ bits[:, 2]
    vertices, inverse = _by_first_use(soup, np.unique(key, return_inverse=True)[1])
    if not np.array_equal(vertices[inverse], soup):
        exact = np.unique(soup, axis=0, return_inverse=True)[1]
        vertices, inverse = _by_first_use(soup, exact.ravel())
    return vertices, inverse.reshape(-1, 3)


def _by_first_use(soup: np.ndarray, group: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """One vertex per group of soup rows, numbered in order of first use, as an indexed mesh
    is usually laid out (and as trimesh's merge numbers them, so equal parts keep equal
    index buffers that glTF export shares)."""
    first_use = np.full(group.max() + 1, len(group))
    np.minimum.at(first_use, group, np.arange(len(group)))
    is_first = np.zeros(len(group), dtype=bool)
    is_first[first_use] = True
    number = np.cumsum(is_first) - 1
    return soup[is_first], number[first_use][group]


def _trimesh(vertices: np.ndarray, faces: np.ndarray) -> trimesh.Trimesh:
    """A trimesh of the vertices that `faces` uses, renumbered from 0 (no face dropped)."""
    used, local = np.unique(faces, return_inverse=True)
    return trimesh.Trimesh(vertices=vertices[used], faces=local.reshape(-1, 3), process=False)


def _material(mesh: Mesh, mat_id: int) -> trimesh.visual.material.PBRMaterial:
    m = mesh.materials[mat_id]
    return trimesh.visual.material.PBRMaterial(
        name=_PART_NAMES.get(mat_id, f"material_{mat_id}"),
        baseColorFactor=[*(int(round(255 * c)) for c in m.color), 255],
        metallicFactor=0.0, roughnessFactor=1.0 - 0.8 * m.ks, doubleSided=True)


def to_scene(mesh: Mesh) -> trimesh.Scene:
    """A trimesh Scene: a node per tree (tree_0000, ...) with a child per material, and the ground."""
    scene = trimesh.Scene()
    materials = {i: _material(mesh, i) for i in np.unique(mesh.material_ids)}
    ranges = mesh.object_ranges()
    vertices, faces = indexed(mesh.triangles)
    ground_object = mesh.n_objects - 1
    for obj in range(mesh.n_objects):
        lo, hi = ranges[obj], ranges[obj + 1]
        if lo == hi:
            continue
        ids = mesh.material_ids[lo:hi]
        parent = "ground" if obj == ground_object else f"tree_{obj:04d}"
        scene.graph.update(frame_from=scene.graph.base_frame, frame_to=parent)
        for mat_id in np.unique(ids):
            part = _trimesh(vertices, faces[lo:hi][ids == mat_id])
            part.visual = trimesh.visual.TextureVisuals(material=materials[mat_id])
            name = f"{parent}_{_PART_NAMES.get(int(mat_id), mat_id)}"
            scene.add_geometry(part, geom_name=name, node_name=name, parent_node_name=parent)
    return scene


def export_mesh(mesh: Mesh, path) -> str:
    """Write `mesh` to `path` (.glb, .gltf, .obj with its .mtl, or .ply); return the path."""
    path = output_path(path, FORMATS)
    ext = path.suffix.lower()
    files: dict[Path, bytes] = {}
    if ext in (".glb", ".gltf"):
        scene = to_scene(mesh)
        if ext == ".glb":
            files[path] = trimesh.exchange.gltf.export_glb(scene)
        else:
            # Embed the buffers so the .gltf is one self-contained file.
            files[path] = trimesh.exchange.gltf.export_gltf(scene, embed_buffers=True)["model.gltf"]
    elif ext == ".obj":
        mtl = output_path(path.with_suffix(".mtl"), (".mtl",), "the .mtl beside the .obj")
        text, textures = trimesh.exchange.obj.export_obj(
            to_scene(mesh), include_normals=False, include_texture=True, return_texture=True,
            mtl_name=mtl.name)
        files[path] = text.encode()
        for name, data in textures.items():
            files[path.parent / name] = data
    else:
        vertices, faces = indexed(mesh.triangles)
        ply = trimesh.Trimesh(vertices=vertices, faces=faces, process=False)
        colors = np.array([m.color for m in mesh.materials]) * 255.0
        ply.visual.face_colors = np.column_stack(
            (np.round(colors[mesh.material_ids]).astype(np.uint8),
             np.full(len(mesh.material_ids), 255, np.uint8)))
        files[path] = trimesh.exchange.ply.export_ply(ply, encoding="binary")
    write_atomic(files)
    return str(path)
