"""Mesh export through trimesh: round trips, materials, nodes, and nothing written on error."""

import os

import numpy as np
import pytest
import trimesh
from scipy.spatial import cKDTree

import forestcl.geometry.export
from forestcl import Forest
from forestcl.geometry.export import indexed
from forestcl.files import write_atomic
from forestcl.geometry.mesh import decode_normals


@pytest.fixture(scope="module")
def forest():
    return Forest.generate(3, bounds=((-12, -12), (12, 12)), seed=2, iterations=100)


def faces(loaded) -> int:
    if isinstance(loaded, trimesh.Scene):
        return sum(len(g.faces) for g in loaded.geometry.values())
    return len(loaded.faces)


@pytest.mark.parametrize("ext", ["glb", "gltf", "obj", "ply"])
def test_round_trip_keeps_every_triangle(forest, tmp_path, ext):
    path = tmp_path / f"forest.{ext}"
    assert forest.export(path) == str(path)
    assert faces(trimesh.load(path)) == len(forest.to_mesh().triangles)
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]


def check_indexed(soup, vertices, faces):
    assert vertices.dtype == np.float32 and faces.shape == (len(soup), 3)
    np.testing.assert_array_equal(vertices[faces], soup)  # every corner where it was
    assert len(vertices) == len(np.unique(soup.reshape(-1, 3), axis=0))  # each point once
    used = faces.ravel()
    first = np.unique(used, return_index=True)[1]
    assert (np.diff(used[np.sort(first)]) == 1).all()  # numbered in order of first use


def obj_vertices(path):
    """(position, normal, uv) of every face corner of an .obj, as written (a loader may merge)."""
    v, vt, vn, corners = [], [], [], []
    for line in open(path):
        word, *rest = line.split() or [""]
        if word in ("v", "vt", "vn"):
            {"v": v, "vt": vt, "vn": vn}[word].append([float(x) for x in rest])
        elif word == "f":
            corners += [tuple(int(i) - 1 for i in c.split("/")) for c in rest]
    index = np.array(corners)
    return (np.array(v, np.float32)[index[:, 0]], np.array(vn)[index[:, 2]],
            np.array(vt, np.float32)[index[:, 1]])


@pytest.mark.parametrize("ext", ["glb", "obj", "ply"])
def test_round_trip_keeps_the_shading_normals(forest, tmp_path, ext):
    mesh = forest.to_mesh()
    path = tmp_path / f"forest.{ext}"
    forest.export(path)
    if ext == "obj":
        vertices = [obj_vertices(path)[:2]]
    else:
        loaded = trimesh.load(path, process=False)
        parts = loaded.geometry.values() if isinstance(loaded, trimesh.Scene) else [loaded]
        vertices = [(part.vertices.astype(np.float32), part.vertex_normals) for part in parts]
    # Every vertex's normal is the mesh's normal at a corner with that position.
    check_written_per_corner(mesh, decode_normals(mesh.vertex_normals()).reshape(-1, 3),
                             vertices, 2e-3)


def check_written_per_corner(mesh, values, written, tolerance):
    """Each written vertex's value is within `tolerance` of `values` (one per corner of the
    mesh's triangles) at some corner with that position (as written: an .obj's text rounds
    positions), and every corner's position was written. `written`: (positions, values) pairs,
    one per exported part."""
    corners = mesh.triangles.reshape(-1, 3)
    tree = cKDTree(corners)
    checked = 0
    for positions, got in written:
        for near, value in zip(tree.query_ball_point(positions, 1e-4), got):
            assert near and np.abs(values[near] - value).max(axis=1).min() < tolerance
            checked += 1
    assert checked >= len(np.unique(corners, axis=0))


def test_indexed_merges_exactly_equal_corners(forest):
    soup = forest.to_mesh().triangles
    check_indexed(soup, *indexed(soup))
    # Corners a rounding merge would join stay apart when their bits differ.
    tri = np.array([[(0, 0, 0), (1, 0, 0), (0, 1, 0)]], dtype=np.float32)
    near = tri.copy()
    near[0, 0, 0] = np.nextafter(np.float32(0), np.float32(1))
    vertices, faces = indexed(np.concatenate((tri, near, tri)))
    assert len(vertices) == 4 and (faces[0] == faces[2]).all() and faces[1, 0] != faces[0, 0]
    assert indexed(np.empty((0, 3, 3), np.float32))[1].shape == (0, 3)


def test_indexed_survives_hash_collisions(forest, monkeypatch):
    # A hash of nothing but z makes every corner at one height collide: the check must
    # catch it and merge exactly instead.
    monkeypatch.setattr(forestcl.geometry.export, "mix64", lambda x: np.zeros_like(x))
    soup = forest.to_mesh().triangles
    check_indexed(soup, *indexed(soup))


def test_glb_has_a_node_per_tree_and_three_materials(forest, tmp_path):
    path = tmp_path / "forest.glb"
    forest.export(path)
    scene = trimesh.load(path)
    nodes = set(scene.graph.nodes)
    assert {f"tree_{i:04d}" for i in range(forest.n_trees)} <= nodes
    names = {g.visual.material.name for g in scene.geometry.values()}
    assert names == {"bark", "leaves", "ground"}
    leaf = next(g for n, g in scene.geometry.items() if n.endswith("_leaves"))
    np.testing.assert_allclose(np.asarray(leaf.visual.material.baseColorFactor[:3]) / 255.0,
                               forest.params.leaf_color, atol=1 / 255)
    # The tree's parts hang under the tree's node.
    assert scene.graph.transforms.parents["tree_0001_bark"] == "tree_0001"


@pytest.mark.parametrize("ext", ["glb", "gltf"])
def test_an_instanced_forest_is_written_as_the_scene_to_scene_makes(tmp_path, monkeypatch, ext):
    # Its nodes are written as text, a batch of instances at a time (here two): the file
    # loads as the scene graph trimesh would have written, node for node.
    monkeypatch.setattr(forestcl.geometry.export, "NODE_BATCH", 2)
    forest = Forest.generate(7, bounds=((-12, -12), (12, 12)), prototypes=3, seed=2, iterations=60)
    mesh = forest.to_mesh()
    loaded = trimesh.load(forest.export(tmp_path / f"forest.{ext}"))
    want = forestcl.geometry.export.to_scene(mesh)
    assert set(loaded.graph.nodes) == set(want.graph.nodes)
    assert len(loaded.graph.nodes) == 1 + 3 * forest.n_trees + 2      # bark, leaves; the ground
    for node in want.graph.nodes - {want.graph.base_frame}:
        (matrix, geometry), (want_matrix, want_geometry) = loaded.graph.get(node), want.graph.get(node)
        np.testing.assert_array_equal(matrix, want_matrix)
        assert geometry == want_geometry
        assert loaded.graph.transforms.parents[node] == want.graph.transforms.parents[node]
    for name, part in want.geometry.items():
        np.testing.assert_array_equal(loaded.geometry[name].faces, part.faces)
        np.testing.assert_allclose(loaded.geometry[name].vertices, part.vertices)
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp") or p.startswith(".")]


def test_obj_writes_its_mtl(forest, tmp_path):
    forest.export(tmp_path / "f.obj")
    mtl = (tmp_path / "f.mtl").read_text()
    assert "newmtl bark" in mtl and "newmtl leaves" in mtl and "newmtl ground" in mtl
    assert "mtllib f.mtl" in (tmp_path / "f.obj").read_text()


def test_ply_carries_material_colours(forest, tmp_path):
    forest.export(tmp_path / "f.ply")
    mesh = trimesh.load(tmp_path / "f.ply")
    colours = {tuple(c[:3]) for c in mesh.visual.face_colors}
    assert len(colours) == 3


@pytest.mark.parametrize("name", ["forest.stl", "forest", "forest.png"])
def test_unsupported_extension(forest, tmp_path, name):
    with pytest.raises(ValueError, match="must end in one of .glb, .gltf, .obj, .ply"):
        forest.export(tmp_path / name)
    assert os.listdir(tmp_path) == []


def test_missing_folder(forest, tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        forest.export(tmp_path / "nope" / "forest.glb")


def test_failed_write_leaves_old_files_and_no_temporaries(tmp_path):
    good = tmp_path / "a.obj"
    good.write_bytes(b"old")
    blocker = tmp_path / "a.mtl"
    blocker.mkdir()  # renaming a file onto a folder fails
    with pytest.raises(OSError):
        write_atomic({good: b"new obj", blocker: b"new mtl"})
    assert sorted(os.listdir(tmp_path)) == ["a.mtl", "a.obj"]


@pytest.mark.parametrize("ext", ["glb", "obj"])
def test_round_trip_keeps_the_uvs(forest, tmp_path, ext):
    """Every written corner's uv is the mesh's at a corner with that position: a leaf card's
    are its card coordinates, the ground's its world (x, z)."""
    mesh = forest.to_mesh()
    assert mesh.uvs is not None
    path = tmp_path / f"forest.{ext}"
    forest.export(path)
    if ext == "obj":
        positions, _, uvs = obj_vertices(path)
        written = [(positions, uvs)]
    else:
        loaded = trimesh.load(path, process=False)
        written = [(g.vertices.astype(np.float32), g.visual.uv) for g in loaded.geometry.values()]
    leaves = mesh.material_ids == 1
    assert {tuple(uv) for uv in mesh.uvs[leaves].reshape(-1, 2).tolist()} == {(0, 0), (1, 0), (1, 1), (0, 1)}
    ground = mesh.material_ids == 2
    np.testing.assert_array_equal(mesh.uvs[ground], mesh.triangles[ground][..., ::2])
    check_written_per_corner(mesh, mesh.uvs.reshape(-1, 2), written, 1e-4)


def gltf_json(path):
    """The JSON chunk of a .glb and its binary chunk."""
    import json
    import struct
    data = open(path, "rb").read()
    length, = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + length]), data[20 + length + 8:]


def test_the_leaves_are_an_alpha_masked_outline_in_gltf_and_obj(tmp_path):
    """Blender's glTF importer reads alphaMode MASK with a baseColorTexture as an alpha-clipped
    material; OBJ importers read map_d. The texture is the kernels' outline (test_leaves)."""
    import io
    from PIL import Image
    from forestcl.geometry.leaves import outline_texture
    forest = Forest.generate(3, bounds=((-12, -12), (12, 12)), seed=2, iterations=150,
                             preset={"oak": 1, "birch": 1})
    path = tmp_path / "forest.glb"
    forest.export(path)
    doc, binary = gltf_json(path)
    leaves = {m["name"]: m for m in doc["materials"] if m["name"].endswith("leaves")}
    assert set(leaves) == {"oak_leaves", "birch_leaves"}
    material = dict(zip(forest.material_names(), forest.materials()))
    assert material["oak_leaves"].outline == "lobed" and material["birch_leaves"].outline == "serrate"

    def texture(name):
        return outline_texture(material[name].outline, material[name].leaves_per_card)

    for name in ("oak_leaves", "birch_leaves"):
        m = leaves[name]
        assert m["alphaMode"] == "MASK" and m["alphaCutoff"] == 0.5 and m["doubleSided"]
        image = doc["images"][doc["textures"][m["pbrMetallicRoughness"]["baseColorTexture"]["index"]]["source"]]
        view = doc["bufferViews"][image["bufferView"]]
        png = binary[view.get("byteOffset", 0):view.get("byteOffset", 0) + view["byteLength"]]
        np.testing.assert_array_equal(np.asarray(Image.open(io.BytesIO(png)).convert("RGBA")),
                                      texture(name))
    for other in doc["materials"]:
        if other["name"] not in leaves:
            assert other.get("alphaMode", "OPAQUE") == "OPAQUE" and "baseColorTexture" not in other["pbrMetallicRoughness"]
    # Every primitive has its uvs, and a leaf primitive's are card coordinates.
    by_index = {i: m["name"] for i, m in enumerate(doc["materials"])}
    leaf_primitives = 0
    for mesh in doc["meshes"]:
        for primitive in mesh["primitives"]:
            assert "TEXCOORD_0" in primitive["attributes"]
            if by_index[primitive["material"]].endswith("leaves"):
                accessor = doc["accessors"][primitive["attributes"]["TEXCOORD_0"]]
                assert accessor["min"] == [0, 0] and accessor["max"] == [1, 1]
                leaf_primitives += 1
    assert leaf_primitives >= 2
    loaded = trimesh.load(path)
    leafy = [g for g in loaded.geometry.values() if g.visual.material.name.endswith("leaves")]
    assert leafy and all(g.visual.material.alphaMode == "MASK" and g.visual.uv is not None for g in leafy)

    obj = tmp_path / "forest.obj"
    forest.export(obj)
    mtl = (tmp_path / "forest.mtl").read_text()
    for name in ("oak_leaves", "birch_leaves"):
        block = mtl.split(f"newmtl {name}\n")[1].split("newmtl")[0]
        assert f"map_Kd forest_{name}.png" in block and f"map_d forest_{name}.png" in block
        np.testing.assert_array_equal(np.asarray(Image.open(tmp_path / f"forest_{name}.png")),
                                      texture(name))
    assert mtl.count("map_d") == 2
