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

FORMATS = (".glb", ".gltf", ".obj", ".ply")
_PART_NAMES = {BARK: "bark", LEAF: "leaves", GROUND: "ground", ROCK: "rock", SNOW: "snow"}


def _trimesh(triangles: np.ndarray) -> trimesh.Trimesh:
    """An indexed mesh from a triangle soup (shared vertices merged, no face dropped)."""
    verts = triangles.reshape(-1, 3)
    faces = np.arange(len(verts), dtype=np.int64).reshape(-1, 3)
    mesh = trimesh.Trimesh(vertices=verts, faces=faces, process=False)
    mesh.merge_vertices()
    return mesh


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
    ground_object = mesh.n_objects - 1
    for obj in range(mesh.n_objects):
        lo, hi = ranges[obj], ranges[obj + 1]
        if lo == hi:
            continue
        ids = mesh.material_ids[lo:hi]
        parent = "ground" if obj == ground_object else f"tree_{obj:04d}"
        scene.graph.update(frame_from=scene.graph.base_frame, frame_to=parent)
        for mat_id in np.unique(ids):
            part = _trimesh(mesh.triangles[lo:hi][ids == mat_id])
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
        ply = _trimesh(mesh.triangles)
        colors = np.array([m.color for m in mesh.materials]) * 255.0
        ply.visual.face_colors = np.column_stack(
            (np.round(colors[mesh.material_ids]).astype(np.uint8),
             np.full(len(mesh.material_ids), 255, np.uint8)))
        files[path] = trimesh.exchange.ply.export_ply(ply, encoding="binary")
    write_atomic(files)
    return str(path)
