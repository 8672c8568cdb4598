"""Run inside Blender (`blender --background --factory-startup --python tests/blender_import.py -- KIND
FILE OUT FPS`): imports a GLB (KIND glb) or a BVH (KIND bvh) with Blender's own importers and writes
to OUT, as JSON, what came in: per armature its name, bone names, action count, and the world
position of every bone's head at each frame, in our axes (Y up, metres).

Debian's Blender 3.4 meets a newer Python and numpy than it was made for; two shims, here and not in
Blender: its glTF importer uses `np.bool` (removed from numpy) and its BVH importer opens files with
mode "rU" (refused by Python 3.11).
"""

import builtins
import json
import sys

import numpy as np

if not hasattr(np, "bool"):
    np.bool = bool
_open = builtins.open


def open_without_universal_newlines(file, mode="r", *args, **kwargs):
    return _open(file, mode.replace("U", ""), *args, **kwargs)


builtins.open = open_without_universal_newlines

import bpy  # noqa: E402  (Blender's module, importable only inside Blender)

kind, path, out, fps = sys.argv[sys.argv.index("--") + 1 :]
bpy.ops.wm.read_factory_settings(use_empty=True)
scene = bpy.context.scene
scene.render.fps = int(fps)  # the glTF importer turns seconds into frames at the scene's rate
if kind == "glb":
    bpy.ops.import_scene.gltf(filepath=path)
else:
    bpy.ops.import_anim.bvh(
        filepath=path, global_scale=0.01, use_fps_scale=False, update_scene_fps=True, update_scene_duration=True
    )
armatures = [obj for obj in scene.objects if obj.type == "ARMATURE"]
actions = {obj.name: obj.animation_data.action for obj in armatures if obj.animation_data}
start, end = (int(round(value)) for value in next(iter(actions.values())).frame_range)
positions = {obj.name: [] for obj in armatures}
for frame in range(start, end + 1):
    scene.frame_set(frame)
    for obj in armatures:
        heads = [obj.matrix_world @ bone.head for bone in obj.pose.bones]
        positions[obj.name].append([[head.x, head.z, -head.y] for head in heads])  # Blender's Z up to our Y up
result = {
    "frames": [start, end],
    "armatures": [
        {
            "name": obj.name,
            "bones": [bone.name for bone in obj.pose.bones],
            "action": bool(actions.get(obj.name)),
            "meshes": sorted(child.name for child in obj.children if child.type == "MESH"),
            "positions": positions[obj.name],
        }
        for obj in armatures
    ],
}
with _open(out, "w") as file:
    json.dump(result, file)
