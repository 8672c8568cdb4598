"""The joint names a file's skeleton carries: the model's own (SMPL's 22 joints) or a game rig's.

"mixamo" names the same 22 joints as Adobe Mixamo's characters name them, so Mixamo-aware retargeting
(Blender's Mixamo tools, Unity's and Unreal's humanoid mappings, three.js examples) finds its bones.
Mixamo's skeleton has more bones (fingers, toe ends, head top); these 22 are the body's, and the rest
pose is the same T-pose either way: Y up, facing +Z, arms along +X and -X, every local rotation
identity, bone offsets those fitted to the person. three.js drops ":" from node names, so it shows
these bones as "mixamorigHips" and so on, as it does for any Mixamo file.
"""
from model.skeleton import JOINT_NAMES

MIXAMO_BONES = {
    "pelvis": "Hips", "left_hip": "LeftUpLeg", "right_hip": "RightUpLeg", "spine1": "Spine",
    "left_knee": "LeftLeg", "right_knee": "RightLeg", "spine2": "Spine1", "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot", "spine3": "Spine2", "left_foot": "LeftToeBase", "right_foot": "RightToeBase",
    "neck": "Neck", "left_collar": "LeftShoulder", "right_collar": "RightShoulder", "head": "Head",
    "left_shoulder": "LeftArm", "right_shoulder": "RightArm", "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm", "left_wrist": "LeftHand", "right_wrist": "RightHand",
}
RIGS = {"smpl": tuple(JOINT_NAMES), "mixamo": tuple(f"mixamorig:{MIXAMO_BONES[name]}" for name in JOINT_NAMES)}
