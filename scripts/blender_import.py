"""Open an exported forest in Blender's own importers and say what Blender read.

    pip install bpy        # Blender as a Python module (about 800 MB; Python 3.11 for bpy 4.5)
    forestcl export -n 3 --bounds=-10,-10,10,10 -o forest.glb
    python scripts/blender_import.py forest.glb [--render close.png]

Run it with a Python that has bpy; forestcl itself is not needed there. For a glTF (.glb,
.gltf) or an OBJ it prints each mesh object's faces, uv layers and materials, and for each
material whether its alpha comes from a texture (the leaves' outline: glTF alphaMode MASK
arrives as a cutoff node, OBJ map_d as the texture's alpha) and where its base colour comes
from. It exits 1 if a leaf mesh has no uv layer or its material's alpha is not textured. With
--render it renders, with Cycles, the leaves of the first tree from two units away (leaves
that show their outlines, not quads, if the import carried the look).
"""

from __future__ import annotations

import argparse
import sys

import bpy
from mathutils import Vector


def import_file(path: str) -> None:
    bpy.ops.wm.read_factory_settings(use_empty=True)
    if path.endswith((".glb", ".gltf")):
        bpy.ops.import_scene.gltf(filepath=path)
    elif path.endswith(".obj"):
        bpy.ops.wm.obj_import(filepath=path)
    else:
        sys.exit(f"blender_import: {path}: expected .glb, .gltf or .obj")


def alpha_source(material) -> str:
    """What feeds the Principled BSDF's alpha: 'texture' when an image does (through any
    chain of nodes), 'constant' otherwise."""
    if not material.use_nodes:
        return "constant"
    bsdf = next((n for n in material.node_tree.nodes if n.type == "BSDF_PRINCIPLED"), None)
    if bsdf is None:
        return "constant"
    stack = [bsdf.inputs["Alpha"]]
    while stack:
        for link in stack.pop().links:
            node = link.from_node
            if node.type == "TEX_IMAGE":
                return f"texture {node.image.name} {tuple(node.image.size)}"
            stack.extend(node.inputs)
    return "constant"


def report() -> bool:
    """Print what was read; True if every leaf mesh has uvs and an alpha texture."""
    ok = True
    for ob in sorted(bpy.data.objects, key=lambda o: o.name):
        if ob.type != "MESH":
            continue
        me = ob.data
        materials = [m.name for m in me.materials if m]
        print(f"{ob.name}: {len(me.polygons)} faces, uv layers {[l.name for l in me.uv_layers]}, "
              f"materials {materials}")
        if "leaves" in ob.name:
            ok &= bool(me.uv_layers) and all(alpha_source(m).startswith("texture")
                                             for m in me.materials if m)
    for m in sorted(bpy.data.materials, key=lambda m: m.name):
        print(f"material {m.name}: alpha {alpha_source(m)}")
    return ok


def render_closeup(out: str) -> None:
    """Cycles, 480 × 360, 32 samples: the first tree's leaves from two units, in sunlight."""
    leaves = next(o for o in sorted(bpy.data.objects, key=lambda o: o.name)
                  if o.type == "MESH" and "leaves" in o.name)
    me = leaves.data
    world = [leaves.matrix_world @ v.co for v in me.vertices]
    centre = sum(world, Vector()) / len(world)
    # The leaf nearest the crown's side, seen from two units further out.
    side = max(world, key=lambda p: (p - centre).x)
    target = side - Vector((0.3, 0.0, 0.0))
    scene = bpy.context.scene
    cam = bpy.data.objects.new("camera", bpy.data.cameras.new("camera"))
    scene.collection.objects.link(cam)
    cam.location = target + Vector((2.0, 0.0, 0.3))
    cam.rotation_euler = (target - cam.location).to_track_quat("-Z", "Y").to_euler()
    cam.data.angle = 0.87
    scene.camera = cam
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.data.energy = 4.0
    sun.rotation_euler = (0.8, 0.2, 0.9)
    scene.collection.objects.link(sun)
    scene.world = bpy.data.worlds.new("sky")
    scene.world.color = (0.45, 0.6, 0.85)
    scene.render.engine = "CYCLES"
    scene.cycles.samples = 32
    scene.render.resolution_x, scene.render.resolution_y = 480, 360
    scene.render.filepath = out
    bpy.ops.render.render(write_still=True)
    print(f"rendered {out}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("path", help="an exported .glb, .gltf or .obj")
    ap.add_argument("--render", metavar="PNG", help="also render the leaves close up")
    args = ap.parse_args()
    import_file(args.path)
    ok = report()
    if args.render:
        render_closeup(args.render)
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
