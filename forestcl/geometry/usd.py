"""Mesh -> USD (.usda text, .usdc crate, .usdz package) through usd-core (the usd extra).

The stage, Y up and a unit a metre, holds /World with:

- /World/Looks: a Material per material of the mesh, a UsdPreviewSurface (its colour,
  roughness from its specular share, not metallic); a leaf material reads its outline (the
  PNG the glTF export carries, geometry/leaves.py) through a UsdUVTexture whose scale is the
  colour, its alpha the opacity, cut at export.ALPHA_CUTOFF as the kernels cut.
- /World/Trees: an instanced forest's PointInstancer (positions, orientations, scales and
  proto indices of every instance but the ground's, its prototypes under
  /World/Trees/Prototypes) or, for unique trees, an Xform per tree (tree_0000, ...) with
  their triangles in world space. Each mesh is a part of one material, as in the glTF
  export, with its vertex normals, uvs (primvars:st) and bound material; leaf cards are
  double-sided.
- /World/Ground: the ground's meshes, where its instance places them.

Species are the primvar `species` (token): per instance (interpolation vertex) on the
PointInstancer, constant on each unique tree's Xform; a plant of the ground cover carries its
material's name. A 100,000-tree forest is its few prototypes and 100,000 positions, turns and
scales, a few MB in .usdc.

Nothing is written until the whole stage is: USD writes it in a temporary folder, the files
are then renamed into place (files.write_atomic). Without usd-core, `require_usd` says which
extra to install.

Imports files, geometry.export, geometry.instances and geometry.mesh (and pxr, when asked
to write); nothing from model/, trace/ or app/.
"""

from __future__ import annotations

import io
import tempfile
from pathlib import Path

import numpy as np

from ..files import output_path, write_atomic
from .export import ALPHA_CUTOFF, indexed, node_name, outline_rgba, part_name, pieces
from .instances import InstancedMesh
from .mesh import Mesh

FORMATS = (".usda", ".usdc", ".usdz")
# How far a transform's linear part may be from a rotation times scales along its axes, which
# is all a PointInstancer holds (a forest's transforms turn and scale; shear has no place).
SHEAR_TOLERANCE = 1e-4


def require_usd(ext: str):
    """The pxr package, or ValueError naming the extra that brings it."""
    try:
        import pxr.Usd  # noqa: F401
        import pxr.UsdGeom, pxr.UsdShade, pxr.UsdUtils  # noqa: F401,E401
    except ImportError:
        raise ValueError(f"{ext} needs usd-core: pip install 'forestcl[usd]'") from None
    import pxr
    return pxr


def rotations_and_scales(linear: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear parts (N, 3, 3) as unit quaternions float64 (N, 4) (real part first) and scales
    along the object's axes (N, 3): linear = R diag(scale), or ValueError where one has
    shear or a mirror."""
    m = np.asarray(linear, np.float64)
    scale = np.linalg.norm(m, axis=1)
    r = m / scale[:, None, :]
    off = np.abs(np.einsum("nji,njk->nik", r, r) - np.eye(3)).max(axis=(1, 2))
    bad = np.flatnonzero((off > SHEAR_TOLERANCE) | (np.linalg.det(r) < 0))
    if len(bad):
        raise ValueError(f"transforms must be a turn and scales along the axes for USD's "
                         f"PointInstancer; instance {int(bad[0])} has shear or a mirror")
    # Shepperd's method: from the largest of the four squared components, for precision.
    t = np.stack([1 + r[:, 0, 0] + r[:, 1, 1] + r[:, 2, 2], 1 + r[:, 0, 0] - r[:, 1, 1] - r[:, 2, 2],
                  1 - r[:, 0, 0] + r[:, 1, 1] - r[:, 2, 2], 1 - r[:, 0, 0] - r[:, 1, 1] + r[:, 2, 2]], 1)
    k = np.argmax(t, axis=1)
    s = 2.0 * np.sqrt(np.maximum(t[np.arange(len(r)), k], 1e-300))
    a, b, c = r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]
    d, e, f = r[:, 0, 1] + r[:, 1, 0], r[:, 0, 2] + r[:, 2, 0], r[:, 1, 2] + r[:, 2, 1]
    q = np.select([k[:, None] == i for i in range(4)], [
        np.stack([s * s / 4, a, b, c], 1), np.stack([a, s * s / 4, d, e], 1),
        np.stack([b, d, s * s / 4, f], 1), np.stack([c, e, f, s * s / 4], 1)]) / s[:, None]
    return q * np.where(q[:, :1] < 0, -1.0, 1.0), scale


class _Writer:
    """One stage being written: its materials, and meshes of a Mesh's parts."""

    def __init__(self, pxr, stage, mesh, texture_name):
        self.pxr, self.stage, self.mesh = pxr, stage, mesh
        self.texture_name = texture_name
        self.textures: dict[str, bytes] = {}     # file name -> PNG, written beside the layer
        self.looks: dict[int, object] = {}

    def name(self, mat_id: int) -> str:
        return self.pxr.Tf.MakeValidIdentifier(part_name(self.mesh, mat_id))

    def material(self, mat_id: int):
        """The Material of mat_id under /World/Looks, made on first use."""
        if mat_id in self.looks:
            return self.looks[mat_id]
        Sdf, UsdShade, Gf = self.pxr.Sdf, self.pxr.UsdShade, self.pxr.Gf
        m = self.mesh.materials[mat_id]
        look = UsdShade.Material.Define(self.stage, f"/World/Looks/{self.name(mat_id)}")
        surface = UsdShade.Shader.Define(self.stage, look.GetPath().AppendChild("surface"))
        surface.CreateIdAttr("UsdPreviewSurface")
        surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0 - 0.8 * m.ks)
        surface.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(0.0)
        colour = Gf.Vec3f(*map(float, m.color))
        outline = outline_rgba(m)
        if outline is None:
            surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(colour)
        else:
            png = io.BytesIO()
            outline.save(png, format="PNG")
            file = self.texture_name(self.name(mat_id))
            self.textures[file] = png.getvalue()
            st = UsdShade.Shader.Define(self.stage, look.GetPath().AppendChild("st"))
            st.CreateIdAttr("UsdPrimvarReader_float2")
            st.CreateInput("varname", Sdf.ValueTypeNames.Token).Set("st")
            texture = UsdShade.Shader.Define(self.stage, look.GetPath().AppendChild("outline"))
            texture.CreateIdAttr("UsdUVTexture")
            texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(f"./{file}")
            texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
            # The texture's grey veins times the material's colour, as glTF's baseColorFactor.
            texture.CreateInput("scale", Sdf.ValueTypeNames.Float4).Set(Gf.Vec4f(*colour, 1.0))
            texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
                st.ConnectableAPI(), "result")
            rgb = texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
            alpha = texture.CreateOutput("a", Sdf.ValueTypeNames.Float)
            surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
            surface.CreateInput("opacity", Sdf.ValueTypeNames.Float).ConnectToSource(alpha)
            surface.CreateInput("opacityThreshold", Sdf.ValueTypeNames.Float).Set(ALPHA_CUTOFF)
        look.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
        self.looks[mat_id] = look
        return look

    def parts(self, parent: str, part: Mesh, lo: int = 0, hi: int | None = None) -> None:
        """Triangles lo .. hi - 1 of `part` as a Mesh per material under `parent`."""
        Vt, UsdGeom, UsdShade = self.pxr.Vt, self.pxr.UsdGeom, self.pxr.UsdShade
        hi = len(part.triangles) if hi is None else hi
        vertices, faces, normals, uvs = indexed(part.triangles[lo:hi], part.vertex_normals()[lo:hi],
                                                part.vertex_uvs()[lo:hi])
        for mat_id, used, local in pieces(part.material_ids[lo:hi], faces):
            prim = UsdGeom.Mesh.Define(self.stage, f"{parent}/{self.name(mat_id)}")
            points = np.ascontiguousarray(vertices[used], np.float32)
            prim.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
            prim.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([points.min(0), points.max(0)])))
            prim.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(local), 3, np.int32)))
            prim.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(local.astype(np.int32).ravel()))
            prim.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(normals[used], np.float32)))
            prim.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
            prim.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
            prim.CreateDoubleSidedAttr(True)
            UsdGeom.PrimvarsAPI(prim).CreatePrimvar(
                "st", self.pxr.Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.vertex).Set(
                Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(uvs[used], np.float32)))
            UsdShade.MaterialBindingAPI.Apply(prim.GetPrim()).Bind(self.material(mat_id))

    def species(self, prim, names) -> None:
        """The primvar species on prim: one name for all of it, or a list, one per instance."""
        Sdf, UsdGeom = self.pxr.Sdf, self.pxr.UsdGeom
        if isinstance(names, str):
            kind, interpolation = Sdf.ValueTypeNames.Token, UsdGeom.Tokens.constant
        else:
            kind, interpolation, names = Sdf.ValueTypeNames.TokenArray, UsdGeom.Tokens.vertex, self.pxr.Vt.TokenArray(names)
        UsdGeom.PrimvarsAPI(prim).CreatePrimvar("species", kind, interpolation).Set(names)


def _instanced(w: _Writer, mesh: InstancedMesh, species: list[str]) -> None:
    pxr = w.pxr
    UsdGeom, Vt, Gf = pxr.UsdGeom, pxr.Vt, pxr.Gf
    ground = mesh.prototype_ids[-1]
    # The ground's own prototype stays out of the instancer: it is /World/Ground.
    own_ground = int(np.sum(mesh.prototype_ids == ground)) == 1
    trees = np.arange(mesh.n_instances - 1 if own_ground else mesh.n_instances)
    protos = [p for p in range(len(mesh.prototypes)) if not (own_ground and p == ground)]
    number = np.full(len(mesh.prototypes), -1)
    number[protos] = np.arange(len(protos))
    instancer = UsdGeom.PointInstancer.Define(w.stage, "/World/Trees")
    UsdGeom.Scope.Define(w.stage, "/World/Trees/Prototypes")
    targets = []
    for p in protos:
        path = f"/World/Trees/Prototypes/prototype_{p:02d}"
        UsdGeom.Xform.Define(w.stage, path)
        w.parts(path, mesh.prototypes[p])
        targets.append(path)
    instancer.CreatePrototypesRel().SetTargets([pxr.Sdf.Path(t) for t in targets])
    m = mesh.transforms[trees].astype(np.float64)
    quats, scales = rotations_and_scales(m[:, :, :3])
    instancer.CreateProtoIndicesAttr(Vt.IntArray.FromNumpy(number[mesh.prototype_ids[trees]].astype(np.int32)))
    instancer.CreatePositionsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(m[:, :, 3], np.float32)))
    instancer.CreateOrientationsAttr(Vt.QuathArray([Gf.Quath(*q) for q in quats.tolist()]))
    instancer.CreateScalesAttr(Vt.Vec3fArray.FromNumpy(scales.astype(np.float32)))
    # The trees' species, then each plant of the ground cover by its material's name.
    labels = list(species[:len(trees)]) + [
        part_name(mesh, int(mesh.prototypes[p].material_ids[0])) if len(mesh.prototypes[p].material_ids) else ""
        for p in mesh.prototype_ids[len(species):len(trees)]]
    w.species(instancer, labels)
    time = pxr.Usd.TimeCode.Default()
    instancer.CreateExtentAttr(instancer.ComputeExtentAtTime(time, time))
    if own_ground:
        xform = UsdGeom.Xform.Define(w.stage, "/World/Ground")
        matrix = np.eye(4)
        matrix[:3] = mesh.transforms[-1]
        xform.AddTransformOp().Set(Gf.Matrix4d(matrix.T.tolist()))   # USD's rows are ours transposed
        w.parts("/World/Ground", mesh.prototypes[ground])


def _unique(w: _Writer, mesh: Mesh, species: list[str]) -> None:
    UsdGeom = w.pxr.UsdGeom
    UsdGeom.Xform.Define(w.stage, "/World/Trees")
    ranges = mesh.object_ranges()
    last = mesh.n_objects - 1
    for obj in range(mesh.n_objects):
        if ranges[obj] == ranges[obj + 1]:
            continue
        path = "/World/Ground" if obj == last else f"/World/Trees/{node_name(obj, last)}"
        xform = UsdGeom.Xform.Define(w.stage, path)
        if obj < len(species):
            w.species(xform, species[obj])
        w.parts(path, mesh, int(ranges[obj]), int(ranges[obj + 1]))


def write_usd(mesh, path, species=()) -> str:
    """Write a Mesh or InstancedMesh (the ground its last object or instance) to `path`, .usda,
    .usdc or .usdz, with `species` the names of the first objects or instances (the trees);
    returns the path. ValueError without usd-core."""
    path = output_path(path, FORMATS)
    ext = path.suffix.lower()
    pxr = require_usd(ext)
    species = [str(s) for s in species]
    with tempfile.TemporaryDirectory(prefix=".forestcl-usd-", dir=path.parent) as tmp:
        layer = Path(tmp) / f"{path.stem}{'.usdc' if ext == '.usdz' else ext}"
        stage = pxr.Usd.Stage.CreateNew(str(layer))
        pxr.UsdGeom.SetStageUpAxis(stage, pxr.UsdGeom.Tokens.y)
        pxr.UsdGeom.SetStageMetersPerUnit(stage, 1.0)
        world = pxr.UsdGeom.Xform.Define(stage, "/World")
        stage.SetDefaultPrim(world.GetPrim())
        pxr.UsdGeom.Scope.Define(stage, "/World/Looks")
        w = _Writer(pxr, stage, mesh, lambda name: f"{path.stem}_{name}.png")
        (_instanced if isinstance(mesh, InstancedMesh) else _unique)(w, mesh, species)
        stage.GetRootLayer().Save()
        for name, png in w.textures.items():
            (Path(tmp) / name).write_bytes(png)
        if ext == ".usdz":
            # The package carries the layer and the textures it references.
            package = Path(tmp) / path.name
            if not pxr.UsdUtils.CreateNewUsdzPackage(pxr.Sdf.AssetPath(str(layer)), str(package)):
                raise OSError(f"usd-core could not package {path.name}")
            files = {path: package.read_bytes()}
        else:
            files = {path: layer.read_bytes()}
            files.update({output_path(path.with_name(name), (".png",), "a texture beside the USD file"):
                          png for name, png in w.textures.items()})
        write_atomic(files)
    return str(path)
