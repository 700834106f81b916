"""Mesh -> files: glTF (.glb/.gltf) and PLY through trimesh, OBJ (+ .mtl) written here; every
format carries the shading normals, glTF and OBJ the uvs too (TEXCOORD_0, vt) and each leaf
material's outline as an alpha texture (geometry/leaves.py: the kernels' outline, alphaMode
MASK in glTF, map_d beside map_Kd in the .mtl, PNGs beside the .obj).

Every file is written through `files.write_atomic`, so an error never leaves a
half-written file behind.

Imports files, params, hashing, geometry.mesh and geometry.instances; nothing from model/,
trace/ or app/. trimesh, with scipy under it, takes most of a second to import, so it is
imported where a glTF or PLY is made, and Pillow where a leaf outline's texture is, not by
every command that imports this module (the command line does, for its formats; usd.py does,
for the parts it shares with glTF).
"""

from __future__ import annotations

import io
import json
import shutil
import struct
import tempfile
from pathlib import Path

import numpy as np

from ..files import output_path, write_atomic, write_through
from .instances import InstancedMesh
from .leaves import outline_texture
from .mesh import Mesh, decode_normals
from ..params import BARK, GROUND, LEAF, ROCK, SNOW
from ..hashing import mix64

FORMATS = (".glb", ".gltf", ".obj", ".ply")
# Texels an outline's coverage must reach to count (glTF's alphaCutoff; the textures are 0 or 1).
ALPHA_CUTOFF = 0.5
# .obj and .ply have no instancing: an instanced forest is flattened for them, up to this many
# triangles (beyond it, gigabytes of text and a long wait; .glb keeps the instancing).
MAX_FLAT_EXPORT_TRIANGLES = 10_000_000
# Instances whose glTF nodes are made at a time (_instance_nodes).
NODE_BATCH = 50_000
_PART_NAMES = {BARK: "bark", LEAF: "leaves", GROUND: "ground", ROCK: "rock", SNOW: "snow"}


def indexed(triangles: np.ndarray, normals: np.ndarray | None = None, uvs: np.ndarray | None = None):
    """A triangle soup (T, 3, 3) as shared vertices float32 (V, 3) and faces int64 (T, 3);
    with `normals` (uint32 (T, 3) codes) also the vertices' normals float32 (V, 3), and with
    `uvs` (float32 (T, 3, 2)) then their uvs float32 (V, 2).

    Vertices merge where their float32 coordinates (and normal codes and uvs) are bit for bit
    the same, which is how the mesh builder shares them. Rows are grouped by a 64-bit hash of
    their bits (a sort of integers, several times faster than trimesh's rounding merge), and
    the result is checked against the soup, so a hash collision costs time, never a wrong
    vertex.
    """
    columns = [np.ascontiguousarray(triangles, dtype=np.float32).reshape(-1, 3)]
    if normals is not None:
        columns.append(np.asarray(normals, np.uint32).reshape(-1, 1).view(np.float32))
    if uvs is not None:
        columns.append(np.asarray(uvs, np.float32).reshape(-1, 2))
    soup = np.column_stack(columns) if len(columns) > 1 else columns[0]
    if not len(soup):
        vertices, faces = soup, np.empty((0, 3), dtype=np.int64)
    else:
        bits = soup.view(np.uint32).astype(np.uint64)
        with np.errstate(over="ignore"):
            key = mix64((bits[:, 0] << np.uint64(32)) | bits[:, 1]) ^ bits[:, 2]
            for column in range(3, soup.shape[1]):
                key = mix64(key) ^ bits[:, column]
        vertices, inverse = _by_first_use(soup, np.unique(key, return_inverse=True)[1])
        if not np.array_equal(vertices.view(np.uint32)[inverse], soup.view(np.uint32)):
            exact = np.unique(soup.view(np.uint32), axis=0, return_inverse=True)[1]
            vertices, inverse = _by_first_use(soup, exact.ravel())
        faces = inverse.reshape(-1, 3)
    if normals is None and uvs is None:
        return vertices, faces
    out = [np.ascontiguousarray(vertices[:, :3]), faces]
    if normals is not None:
        out.append(decode_normals(np.ascontiguousarray(vertices[:, 3]).view(np.uint32)))
    if uvs is not None:
        out.append(np.ascontiguousarray(vertices[:, -2:]))
    return tuple(out)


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


def pieces(material_ids: np.ndarray, faces: np.ndarray):
    """(material id, the vertices its faces use, those faces renumbered from 0) per material of
    triangles with these material ids and faces: the parts of a file (no face dropped)."""
    for mat_id in np.unique(material_ids):
        used, local = np.unique(faces[material_ids == mat_id], return_inverse=True)
        yield int(mat_id), used, local.reshape(-1, 3)


def part_name(mesh, mat_id: int) -> str:
    if mesh.material_names:
        return mesh.material_names[mat_id]
    return _PART_NAMES.get(int(mat_id), f"material_{mat_id}")


def outline_rgba(m) -> "PIL.Image.Image | None":
    """A leaf material's outline as an RGBA image, None for any other material."""
    if m.outline == "card":
        return None
    from PIL import Image
    return Image.fromarray(outline_texture(m.outline, m.leaves_per_card), "RGBA")


def _material(mesh, mat_id: int) -> "trimesh.visual.material.PBRMaterial":
    """A leaf material masks its cards by its outline (alphaMode MASK), as an engine's
    alpha-tested cards do."""
    import trimesh
    m = mesh.materials[mat_id]
    outline = outline_rgba(m)
    masked = {} if outline is None else {"baseColorTexture": outline, "alphaMode": "MASK",
                                         "alphaCutoff": ALPHA_CUTOFF}
    return trimesh.visual.material.PBRMaterial(
        name=part_name(mesh, mat_id),
        baseColorFactor=[*(int(round(255 * c)) for c in m.color), 255],
        metallicFactor=0.0, roughnessFactor=1.0 - 0.8 * m.ks, doubleSided=True, **masked)


def _parts(mesh: Mesh, materials: dict, lo: int, hi: int, vertices, faces, normals, uvs):
    """(material id, trimesh with its vertices' normals and uvs) per material of triangles
    lo .. hi - 1."""
    import trimesh
    for mat_id, used, local in pieces(mesh.material_ids[lo:hi], faces[lo:hi]):
        part = trimesh.Trimesh(vertices=vertices[used], faces=local, vertex_normals=normals[used],
                               process=False)
        part.visual = trimesh.visual.TextureVisuals(uv=uvs[used], material=materials[mat_id])
        yield mat_id, part


def node_name(obj: int, last: int) -> str:
    """Objects are trees, tree_0000 ..., but for the last, the ground."""
    return "ground" if obj == last else f"tree_{obj:04d}"


def to_scene(mesh) -> "trimesh.Scene":
    """A trimesh Scene: a node per tree (tree_0000, ...) with a child per material, and the
    ground. An InstancedMesh's prototypes are shared geometry (prototype_00_bark, ...), each
    tree node carrying its instance's transform."""
    import trimesh
    scene = trimesh.Scene()
    if isinstance(mesh, InstancedMesh):
        return _instanced_scene(mesh, scene)
    materials = {i: _material(mesh, i) for i in np.unique(mesh.material_ids)}
    ranges = mesh.object_ranges()
    vertices, faces, normals, uvs = indexed(mesh.triangles, mesh.vertex_normals(), mesh.vertex_uvs())
    for obj in range(mesh.n_objects):
        lo, hi = ranges[obj], ranges[obj + 1]
        if lo == hi:
            continue
        parent = node_name(obj, mesh.n_objects - 1)
        scene.graph.update(frame_from=scene.graph.base_frame, frame_to=parent)
        for mat_id, part in _parts(mesh, materials, lo, hi, vertices, faces, normals, uvs):
            name = f"{parent}_{part_name(mesh, mat_id)}"
            scene.add_geometry(part, geom_name=name, node_name=name, parent_node_name=parent)
    return scene


def _instanced_scene(mesh: InstancedMesh, scene: "trimesh.Scene") -> "trimesh.Scene":
    geometry = _prototype_geometry(mesh, scene)
    # add_geometry made a node per geometry; only the instances' nodes are wanted.
    for node in list(scene.graph.nodes_geometry):
        scene.graph.transforms.remove_node(node)
    matrix = _matrices(mesh.transforms)
    for i, p in enumerate(mesh.prototype_ids):
        if not geometry[p]:
            continue
        parent = node_name(i, mesh.n_instances - 1)
        scene.graph.update(frame_from=scene.graph.base_frame, frame_to=parent, matrix=matrix[i])
        for part, name in geometry[p]:
            scene.graph.update(frame_from=parent, frame_to=f"{parent}_{part}", geometry=name)
    return scene


def _matrices(transforms: np.ndarray) -> np.ndarray:
    """float64 (N, 4, 4): instances' affines (N, 3, 4) as glTF's node matrices."""
    matrix = np.zeros((len(transforms), 4, 4))
    matrix[:, :3] = transforms
    matrix[:, 3, 3] = 1.0
    return matrix


def _prototype_geometry(mesh: InstancedMesh, scene: "trimesh.Scene") -> list:
    """An InstancedMesh's prototypes' parts added to `scene` as shared geometry
    (prototype_00_bark, ..., the ground's ground_ground, ...), each with a node of its own;
    per prototype, its parts' (part name, geometry name)."""
    ids = np.unique(np.concatenate([p.material_ids for p in mesh.prototypes]))
    materials = {i: _material(mesh, i) for i in ids}
    geometry = []
    last = len(mesh.prototypes) - 1
    for p, proto in enumerate(mesh.prototypes):
        vertices, faces, normals, uvs = indexed(proto.triangles, proto.vertex_normals(),
                                                proto.vertex_uvs())
        names = []
        prefix = "ground" if p == last and mesh.prototype_ids[-1] == last else f"prototype_{p:02d}"
        for mat_id, part in _parts(proto, materials, 0, len(proto.triangles), vertices, faces,
                                   normals, uvs):
            name = f"{prefix}_{part_name(mesh, mat_id)}"
            scene.add_geometry(part, geom_name=name)
            names.append((part_name(mesh, mat_id), name))
        geometry.append(names)
    return geometry


def _instanced_gltf(mesh: InstancedMesh, name: str, binary: bool) -> None:
    """Write an InstancedMesh as glTF (.glb where `binary`, else .gltf with its buffer
    embedded) at `name`, laid out as to_scene lays it (a node per instance carrying its
    transform, a child per part naming its prototype's shared mesh). trimesh writes the
    prototypes' meshes, materials and buffer; the instances' nodes are written here a batch
    at a time, as text, without a scene graph of them: a million instances are three million
    nodes, which a graph holds in gigabytes."""
    import trimesh
    scene = trimesh.Scene()
    geometry = _prototype_geometry(mesh, scene)
    if binary:
        glb = trimesh.exchange.gltf.export_glb(scene)
        size = struct.unpack_from("<I", glb, 12)[0]
        tree, buffer = json.loads(glb[20:20 + size]), glb[28 + size:]
    else:
        tree, buffer = json.loads(trimesh.exchange.gltf.export_gltf(scene, embed_buffers=True)["model.gltf"]), b""
    index = {m["name"]: k for k, m in enumerate(tree["meshes"])}
    tree.pop("nodes", None)
    tree.pop("scenes", None)
    tree["scene"] = 0
    with tempfile.TemporaryFile(dir=Path(name).parent) as text:
        text.write(json.dumps(tree)[:-1].encode() + b', "nodes": [')
        roots = _instance_nodes(mesh, geometry, index, text)
        text.write(b'], "scenes": [{"nodes": [' + ", ".join(map(str, roots)).encode() + b"]}]}")
        size = text.tell()
        text.seek(0)
        with open(name, "wb") as out:
            if binary:
                pad, bin_pad = -size % 4, -len(buffer) % 4
                out.write(struct.pack("<4sII", b"glTF", 2, 28 + size + pad + len(buffer) + bin_pad))
                out.write(struct.pack("<I4s", size + pad, b"JSON"))
            shutil.copyfileobj(text, out)
            if binary:
                out.write(b" " * pad + struct.pack("<I4s", len(buffer) + bin_pad, b"BIN\0"))
                out.write(buffer + b"\0" * bin_pad)


def _instance_nodes(mesh: InstancedMesh, geometry: list, index: dict, out) -> list:
    """The instances' glTF nodes, as JSON text into `out` (comma-separated), a batch of
    instances at a time: each a node with its transform (column by column, as float64 of its
    float32) and its parts as children, an instance of a prototype without parts none; returns
    the instances' node numbers, the scene's roots."""
    roots, node, last = [], 0, mesh.n_instances - 1
    for start in range(0, mesh.n_instances, NODE_BATCH):
        ids = mesh.prototype_ids[start:start + NODE_BATCH]
        matrix = _matrices(mesh.transforms[start:start + NODE_BATCH])
        columns = matrix.transpose(0, 2, 1).reshape(len(ids), 16).tolist()
        text, before = [], node
        for i, (p, column) in enumerate(zip(ids.tolist(), columns), start):
            parts = geometry[p]
            if not parts:
                continue
            parent = node_name(i, last)
            children = ", ".join(str(node + 1 + k) for k in range(len(parts)))
            text.append(f'{{"name": "{parent}", "children": [{children}], '
                        f'"matrix": [{", ".join(map(repr, column))}]}}')
            text += [f'{{"name": "{parent}_{part}", "mesh": {index[geom]}}}' for part, geom in parts]
            roots.append(node)
            node += 1 + len(parts)
        if text:
            out.write(((", " if before else "") + ", ".join(text)).encode())
    return roots


def _obj(mesh: Mesh, mtl_name: str, texture_name) -> tuple[bytes, bytes, dict[str, bytes]]:
    """The .obj text (an object per tree and material, with the vertex normals and uvs), its
    .mtl and, by file name (texture_name(material name)), the leaf materials' outline PNGs.
    Written here rather than through trimesh's scene export, which copies each part and so
    drops the normals it was given for ones it computes."""
    vertices, faces, normals, uvs = indexed(mesh.triangles, mesh.vertex_normals(), mesh.vertex_uvs())
    ranges = mesh.object_ranges()
    out = [f"mtllib {mtl_name}\n"]
    written = 0         # vertices before this part: .obj numbers them through the file, from 1
    for obj in range(mesh.n_objects):
        for mat_id, used, local in pieces(mesh.material_ids[ranges[obj]:ranges[obj + 1]],
                                              faces[ranges[obj]:ranges[obj + 1]]):
            name = part_name(mesh, mat_id)
            out.append(f"o {node_name(obj, mesh.n_objects - 1)}_{name}\nusemtl {name}\n")
            # Nine significant digits give back every float32 exactly.
            out += [f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in vertices[used].tolist()]
            out += [f"vn {x:.6f} {y:.6f} {z:.6f}\n" for x, y, z in normals[used].tolist()]
            out += [f"vt {u:.9g} {v:.9g}\n" for u, v in uvs[used].tolist()]
            out += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}\n"
                    for a, b, c in (local + written + 1).tolist()]
            written += len(used)
    materials, textures = [], {}
    for mat_id in np.unique(mesh.material_ids):
        m = mesh.materials[mat_id]
        name = part_name(mesh, mat_id)
        maps = ""
        outline = outline_rgba(m)
        if outline is not None:
            texture = texture_name(name)
            png = io.BytesIO()
            outline.save(png, format="PNG")
            textures[texture] = png.getvalue()
            maps = f"map_Kd {texture}\nmap_d {texture}\n"
        materials.append(f"newmtl {name}\n"
                         f"Ka {m.ka:.6f} {m.ka:.6f} {m.ka:.6f}\n"
                         f"Kd {m.color[0]:.6f} {m.color[1]:.6f} {m.color[2]:.6f}\n"
                         f"Ks {m.ks:.6f} {m.ks:.6f} {m.ks:.6f}\nNs {m.shininess:.6f}\n"
                         f"d 1\n{maps}illum 2\n\n")
    return "".join(out).encode(), "".join(materials).encode(), textures


def export_mesh(mesh, path) -> str:
    """Write a Mesh or InstancedMesh to `path` (.glb, .gltf, .obj with its .mtl and a PNG per
    leaf material, or .ply); return the path. glTF keeps an InstancedMesh's prototypes shared;
    .obj and .ply flatten it, up to MAX_FLAT_EXPORT_TRIANGLES."""
    import trimesh
    path = output_path(path, FORMATS)
    ext = path.suffix.lower()
    if isinstance(mesh, InstancedMesh) and ext in (".obj", ".ply"):
        if mesh.n_triangles > MAX_FLAT_EXPORT_TRIANGLES:
            raise ValueError(
                f"{ext} has no instancing: {mesh.n_instances:,} instances of "
                f"{len(mesh.prototypes)} prototypes flatten to {mesh.n_triangles:,} triangles, over "
                f"the {MAX_FLAT_EXPORT_TRIANGLES:,} allowed; write .glb or .gltf, which keep the "
                f"prototypes shared")
        mesh = mesh.flatten()
    files: dict[Path, bytes] = {}
    if ext in (".glb", ".gltf") and isinstance(mesh, InstancedMesh):
        write_through(path, lambda name: _instanced_gltf(mesh, name, binary=ext == ".glb"))
        return str(path)
    if ext in (".glb", ".gltf"):
        scene = to_scene(mesh)
        if ext == ".glb":
            files[path] = trimesh.exchange.gltf.export_glb(scene)
        else:
            # Embed the buffers so the .gltf is one self-contained file.
            files[path] = trimesh.exchange.gltf.export_gltf(scene, embed_buffers=True)["model.gltf"]
    elif ext == ".obj":
        mtl = output_path(path.with_suffix(".mtl"), (".mtl",), "the .mtl beside the .obj")
        files[path], files[mtl], textures = _obj(mesh, mtl.name, lambda name: f"{path.stem}_{name}.png")
        for name, png in textures.items():
            files[output_path(path.with_name(name), (".png",), "a texture beside the .obj")] = png
    else:
        vertices, faces, normals = indexed(mesh.triangles, mesh.vertex_normals())
        ply = trimesh.Trimesh(vertices=vertices, faces=faces, vertex_normals=normals, process=False)
        colors = np.array([m.color for m in mesh.materials]) * 255.0
        ply.visual.face_colors = np.column_stack(
            (np.round(colors[mesh.material_ids]).astype(np.uint8),
             np.full(len(mesh.material_ids), 255, np.uint8)))
        files[path] = trimesh.exchange.ply.export_ply(ply, encoding="binary", vertex_normal=True)
    write_atomic(files)
    return str(path)
