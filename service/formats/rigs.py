"""The joint names a file's skeleton carries: the model's own (SMPL's 22 joints) or a game rig's.

"mixamo" names the same 22 joints as Adobe Mixamo's characters name them, so Mixamo-aware retargeting
(Blender's Mixamo tools, Unity's and Unreal's humanoid mappings, three.js examples) finds its bones.
Mixamo's skeleton has more bones (fingers, toe ends, head top); these 22 are the body's, and the rest
pose is the same T-pose either way: Y up, facing +Z, arms along +X and -X, every local rotation
identity, bone offsets those fitted to the person. three.js drops ":" from node names, so it shows
these bones as "mixamorigHips" and so on, as it does for any Mixamo file.
"""

from model.data.loaders.bvh import MIXAMO
from model.skeleton import JOINT_NAMES

# The names the BVH loader reads Mixamo files by (model/data/loaders/bvh.py), with Mixamo's own prefix.
RIGS = {"smpl": tuple(JOINT_NAMES), "mixamo": tuple(f"mixamorig:{MIXAMO[name].joint}" for name in JOINT_NAMES)}
