"""USD export read back with usd-core: the PointInstancer's instances, prototypes and transforms
against the forest's, the unique trees' points against the mesh's, materials bound, the species
primvar, the .usdz package, and the one-line error without the usd extra."""

import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from forestcl import Forest, InstancedMesh, Terrain
from forestcl.geometry.usd import write_usd

pxr = pytest.importorskip("pxr", reason="the usd extra (usd-core) is not installed")
from pxr import Usd, UsdGeom, UsdShade  # noqa: E402

BOUNDS = ((-20.0, -20.0), (20.0, 20.0))
TIME = Usd.TimeCode.Default()


@pytest.fixture(scope="module")
def instanced():
    return Forest.generate(9, bounds=BOUNDS, seed=4, prototypes=3, preset="oak:0.5,birch:0.5",
                           terrain=Terrain("hills", bounds=BOUNDS, seed=4))


@pytest.fixture(scope="module")
def unique():
    return Forest.generate(3, bounds=BOUNDS, seed=2, iterations=80, preset="birch:0.5,oak:0.5")


def meshes_under(prim):
    return [UsdGeom.Mesh(p) for p in Usd.PrimRange(prim) if p.IsA(UsdGeom.Mesh)]


def points_of(prim) -> np.ndarray:
    """The distinct points of every mesh under prim, sorted."""
    points = np.concatenate([np.array(m.GetPointsAttr().Get(), np.float32) for m in meshes_under(prim)])
    return np.unique(points, axis=0)


def test_an_instanced_forest_is_a_point_instancer(instanced, tmp_path):
    path = tmp_path / "forest.usdc"
    assert instanced.export(path) == str(path)
    stage = Usd.Stage.Open(str(path))
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    trees = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Trees"))
    assert trees
    protos = trees.GetPrototypesRel().GetTargets()
    assert len(protos) == instanced.n_prototypes
    np.testing.assert_array_equal(trees.GetProtoIndicesAttr().Get(), instanced.prototype_of)
    # Object to world, as USD composes positions, orientations (half floats) and scales.
    world = np.array(trees.ComputeInstanceTransformsAtTime(TIME, TIME))
    assert world.shape == (instanced.n_trees, 4, 4)
    np.testing.assert_allclose(world[:, :3, :3].transpose(0, 2, 1), instanced.transforms[:, :, :3], atol=2e-3)
    np.testing.assert_allclose(world[:, 3, :3], instanced.transforms[:, :, 3], atol=1e-4)
    names = [sp.name for sp in instanced.mix.species]
    species = UsdGeom.PrimvarsAPI(trees).GetPrimvar("species")
    assert species.GetInterpolation() == UsdGeom.Tokens.vertex
    assert list(species.Get()) == [names[k] for k in instanced.species_of_tree]
    # Each prototype holds its mesh's points; the ground stands on its own.
    mesh = instanced.to_mesh()
    for p, target in enumerate(protos):
        expected = np.unique(mesh.prototypes[p].triangles.reshape(-1, 3), axis=0)
        np.testing.assert_array_equal(points_of(stage.GetPrimAtPath(target)), expected)
    ground = stage.GetPrimAtPath("/World/Ground")
    np.testing.assert_array_equal(points_of(ground), np.unique(mesh.prototypes[-1].triangles.reshape(-1, 3), axis=0))


def test_the_ground_covers_plants_are_instances_named_by_their_material(tmp_path):
    forest = Forest.generate(3, bounds=BOUNDS, seed=1, iterations=60, ground_cover=0.2)
    path = tmp_path / "forest.usdc"
    forest.export(path)
    stage = Usd.Stage.Open(str(path))
    trees = UsdGeom.PointInstancer(stage.GetPrimAtPath("/World/Trees"))
    mesh = forest.to_mesh()
    assert len(trees.GetProtoIndicesAttr().Get()) == mesh.n_instances - 1      # all but the ground
    species = list(UsdGeom.PrimvarsAPI(trees).GetPrimvar("species").Get())
    assert species[:3] == ["ordinary"] * 3
    plants = species[3:]
    assert plants and {name.split("_")[0] for name in plants} == {"cover"}


def test_every_mesh_has_its_material_normals_and_uvs(instanced, tmp_path):
    path = tmp_path / "forest.usda"
    instanced.export(path)
    stage = Usd.Stage.Open(str(path))
    leaves = 0
    for mesh in meshes_under(stage.GetPseudoRoot()):
        n = len(mesh.GetPointsAttr().Get())
        assert len(mesh.GetNormalsAttr().Get()) == n
        assert len(UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st").Get()) == n
        material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
        assert material, mesh.GetPath()
        assert material.GetPath().name == mesh.GetPath().name     # a part per material, by name
        surface = material.ComputeSurfaceSource()[0]
        assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
        opacity = surface.GetInput("opacity")
        if opacity and opacity.HasConnectedSource():
            # A leaf: its outline's alpha, from the PNG beside the file.
            texture = UsdShade.Shader(opacity.GetConnectedSources()[0][0].source.GetPrim())
            file = texture.GetInput("file").Get().path
            assert (tmp_path / file).is_file()
            leaves += 1
    assert leaves == instanced.n_prototypes     # a prototype is of one species: its cards
    assert {p.GetName() for p in stage.GetPrimAtPath("/World/Looks").GetChildren()} >= {"oak_leaves", "birch_leaves"}


def test_a_unique_forests_meshes_are_its_triangles(unique, tmp_path):
    path = tmp_path / "forest.usda"
    unique.export(path)
    stage = Usd.Stage.Open(str(path))
    mesh = unique.to_mesh()
    ranges = mesh.object_ranges()
    names = [sp.name for sp in unique.mix.species]
    for tree in range(unique.n_trees):
        prim = stage.GetPrimAtPath(f"/World/Trees/tree_{tree:04d}")
        expected = np.unique(mesh.triangles[ranges[tree]:ranges[tree + 1]].reshape(-1, 3), axis=0)
        np.testing.assert_array_equal(points_of(prim), expected)
        faces = sum(len(m.GetFaceVertexCountsAttr().Get()) for m in meshes_under(prim))
        assert faces == ranges[tree + 1] - ranges[tree]
        species = UsdGeom.PrimvarsAPI(prim).GetPrimvar("species")
        assert species.Get() == names[unique.species_of_tree[tree]]
    assert stage.GetPrimAtPath("/World/Ground").IsValid()


def test_usdz_packages_the_layer_and_its_textures(unique, tmp_path):
    path = tmp_path / "forest.usdz"
    unique.export(path)
    with zipfile.ZipFile(path) as package:
        names = package.namelist()
    assert names[0].endswith(".usdc") and sum(n.endswith(".png") for n in names) == 2
    assert os.listdir(tmp_path) == ["forest.usdz"]          # nothing beside it, no temporaries
    stage = Usd.Stage.Open(str(path))
    assert len(stage.GetPrimAtPath("/World/Trees").GetChildren()) == unique.n_trees


def test_shear_has_no_place_in_a_point_instancer(unique, tmp_path):
    tree = unique.to_mesh()
    shear = np.array([[[1.0, 0.5, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]])
    mesh = InstancedMesh((tree,), np.zeros(2, np.int64), np.concatenate([np.eye(3, 4)[None], shear]),
                         tree.materials)
    with pytest.raises(ValueError, match="instance 1 has shear"):
        write_usd(mesh, tmp_path / "x.usdc")
    assert os.listdir(tmp_path) == []


def test_without_usd_core_one_line_names_the_extra(tmp_path):
    """usd-core made unimportable in a fresh interpreter (sys.modules[name] = None is Python's
    way to say a module is absent): the command stops before growing anything."""
    out = tmp_path / "forest.usdc"
    code = ("import sys; sys.modules['pxr'] = None; from forestcl.app.cli import main; "
            f"sys.exit(main(['export', '-o', {str(out)!r}]))")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.splitlines() == ["forestcl: error: .usdc needs usd-core: pip install 'forestcl[usd]'"]
    assert os.listdir(tmp_path) == []
