"""Humanoid rigs unlike ours, built by the tests as a user would upload them: a skinned GLB or a BVH.

The skeleton stands in an A-pose (arms 35 degrees down) with short legs (hip to ankle 0.66 m, ours
0.80 m; the thigh shorter than the shin) and long arms (0.64 m shoulder to wrist, ours 0.51 m). It has
bones that are not ours: three joints of the index finger and a thumb on each hand, a twist bone on each
upper arm and forearm, a head top and toe ends. In the GLB every joint's rest rotation puts its local X
axis along its bone (as Mixamo's and Unreal's do), rolled about it by a different angle each, under an
"Armature" node scaled 0.01 (so translations are centimetres, as Mixamo's exports are). Names follow a
convention ("mixamo", "ue5": UE5's mannequin, whose spine has five joints, two of them between ours, and
a root bone on the floor), or names no convention knows: "custom", for an explicit joint_map, and "vrm",
whose GLB carries VRM 1.0's humanoid extension naming its bones.
"""

from __future__ import annotations

import numpy as np
import pygltflib as gl

from model.skeleton import axis_angle_to_matrix
from service.formats.glb import Binary, add_body, add_skin, matrix_to_quaternion
from service.formats.user_rig import VRM_BONES

A_POSE = np.radians(35.0)
CHARACTER_COLOUR = (0.15, 0.75, 0.25)  # green: the viewer test finds the character by it
ARM = np.array([np.cos(A_POSE), -np.sin(A_POSE), 0.0])  # the left arm's direction; the right's has -x


def _left(side: str, x: float) -> float:
    return x if side == "L" else -x


def skeleton() -> list[tuple[str, str | None, np.ndarray]]:
    """(generic name, parent, rest world position in metres), parents first; L/R sides, +X is left."""
    joints = [
        ("root", None, (0.0, 0.0, 0.0)),
        ("hips", "root", (0.0, 0.80, 0.0)),
        ("spine", "hips", (0.0, 0.90, -0.01)),
        ("spine_a", "spine", (0.0, 0.96, -0.01)),
        ("spine1", "spine_a", (0.0, 1.02, 0.0)),
        ("spine_b", "spine1", (0.0, 1.08, 0.0)),
        ("spine2", "spine_b", (0.0, 1.14, 0.0)),
        ("neck", "spine2", (0.0, 1.32, -0.01)),
        ("head", "neck", (0.0, 1.42, 0.02)),
        ("head_top", "head", (0.0, 1.60, 0.02)),
    ]
    for s in ("L", "R"):
        x = _left(s, 1.0)
        joints += [
            (f"upleg{s}", "hips", (0.09 * x, 0.74, 0.0)),
            (f"leg{s}", f"upleg{s}", (0.09 * x, 0.44, 0.01)),
            (f"foot{s}", f"leg{s}", (0.09 * x, 0.08, -0.02)),
            (f"toe{s}", f"foot{s}", (0.09 * x, 0.02, 0.11)),
            (f"toe_end{s}", f"toe{s}", (0.09 * x, 0.02, 0.19)),
        ]
        arm = ARM * [x, 1.0, 1.0]
        shoulder = np.array([0.05 * x, 1.28, -0.01])
        upper = np.array([0.17 * x, 1.28, -0.01])
        elbow, wrist = upper + 0.33 * arm, upper + 0.64 * arm
        joints += [
            (f"shoulder{s}", "spine2", shoulder),
            (f"arm{s}", f"shoulder{s}", upper),
            (f"arm_twist{s}", f"arm{s}", upper + 0.16 * arm),
            (f"forearm{s}", f"arm{s}", elbow),
            (f"forearm_twist{s}", f"forearm{s}", elbow + 0.15 * arm),
            (f"hand{s}", f"forearm{s}", wrist),
            (f"index1{s}", f"hand{s}", wrist + 0.09 * arm),
            (f"index2{s}", f"index1{s}", wrist + 0.13 * arm),
            (f"index3{s}", f"index2{s}", wrist + 0.16 * arm),
            (f"thumb1{s}", f"hand{s}", wrist + 0.03 * arm + [0.0, 0.0, 0.03]),
        ]
    return [(name, parent, np.array(position, dtype=np.float64)) for name, parent, position in joints]


MIXAMO = {
    "root": None,
    "hips": "Hips",
    "spine": "Spine",
    "spine_a": None,
    "spine1": "Spine1",
    "spine_b": None,
    "spine2": "Spine2",
    "neck": "Neck",
    "head": "Head",
    "head_top": "HeadTop_End",
    **{
        f"{k}{s}": f"{side}{v}"
        for s, side in (("L", "Left"), ("R", "Right"))
        for k, v in (
            ("upleg", "UpLeg"),
            ("leg", "Leg"),
            ("foot", "Foot"),
            ("toe", "ToeBase"),
            ("toe_end", "Toe_End"),
            ("shoulder", "Shoulder"),
            ("arm", "Arm"),
            ("arm_twist", "ArmTwist"),
            ("forearm", "ForeArm"),
            ("forearm_twist", "ForeArmTwist"),
            ("hand", "Hand"),
            ("index1", "HandIndex1"),
            ("index2", "HandIndex2"),
            ("index3", "HandIndex3"),
            ("thumb1", "HandThumb1"),
        )
    },
}
UE5 = {
    "root": "root",
    "hips": "pelvis",
    "spine": "spine_01",
    "spine_a": "spine_02",
    "spine1": "spine_03",
    "spine_b": "spine_04",
    "spine2": "spine_05",
    "neck": "neck_01",
    "head": "head",
    "head_top": "head_end",
    **{
        f"{k}{s}": f"{v}_{s.lower()}"
        for s in ("L", "R")
        for k, v in (
            ("upleg", "thigh"),
            ("leg", "calf"),
            ("foot", "foot"),
            ("toe", "ball"),
            ("toe_end", "ball_end"),
            ("shoulder", "clavicle"),
            ("arm", "upperarm"),
            ("arm_twist", "upperarm_twist_01"),
            ("forearm", "lowerarm"),
            ("forearm_twist", "lowerarm_twist_01"),
            ("hand", "hand"),
            ("index1", "index_01"),
            ("index2", "index_02"),
            ("index3", "index_03"),
            ("thumb1", "thumb_01"),
        )
    },
}
CUSTOM = {generic: f"Bone{i:02d}" for i, (generic, _, _) in enumerate(skeleton())}
VRM = {generic: f"J_Bip_{generic}" for generic, _, _ in skeleton()}  # no convention's: the VRM extension maps them
NAMINGS = {
    "mixamo": {k: (f"mixamorig:{v}" if v else None) for k, v in MIXAMO.items()},
    "ue5": UE5,
    "custom": CUSTOM,
    "vrm": VRM,
}
# Our joint -> the skeleton's generic joint, for tests that compare directions.
OURS = {
    "pelvis": "hips",
    "spine1": "spine",
    "spine2": "spine1",
    "spine3": "spine2",
    "neck": "neck",
    "head": "head",
    **{
        f"{side}_{ours}": f"{k}{s}"
        for s, side in (("L", "left"), ("R", "right"))
        for ours, k in (
            ("hip", "upleg"),
            ("knee", "leg"),
            ("ankle", "foot"),
            ("foot", "toe"),
            ("collar", "shoulder"),
            ("shoulder", "arm"),
            ("elbow", "forearm"),
            ("wrist", "hand"),
        )
    },
}


def named_skeleton(naming: str):
    """The skeleton's joints under a naming (those it has no name for left out, their children moved up)."""
    names = NAMINGS[naming]
    kept, parent_of = [], {}
    for generic, parent, position in skeleton():
        while parent is not None and names.get(parent) is None:
            parent = parent_of[parent]
        parent_of[generic] = parent
        if names.get(generic) is not None:
            kept.append((generic, parent, position))
    return [
        (generic, names[generic], None if parent is None else names[parent], position)
        for generic, parent, position in kept
    ]


def joint_map(naming: str) -> dict[str, str]:
    """{our joint: the rig's joint} for a naming."""
    return {ours: NAMINGS[naming][generic] for ours, generic in OURS.items()}


def rest_rotations(joints) -> dict[str, np.ndarray]:
    """Each joint's rest world rotation: local X along its bone to its first child (the leaves along
    their parent's), local Y as near world up (or forward, for upright bones) as that allows, then rolled
    about X by an angle of its own."""
    first_child = {}
    for _, name, parent, _ in joints:
        if parent is not None:
            first_child.setdefault(parent, name)
    position = {name: p for _, name, _, p in joints}
    rotations = {}
    for i, (_, name, parent, _) in enumerate(joints):
        if name in first_child:
            along = position[first_child[name]] - position[name]
        elif parent is not None:
            along = position[name] - position[parent]
        else:
            along = np.array([0.0, 1.0, 0.0])
        x = along / np.linalg.norm(along)
        up = np.array([0.0, 1.0, 0.0]) if abs(x[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
        y = up - (up @ x) * x
        y /= np.linalg.norm(y)
        frame = np.stack([x, y, np.cross(x, y)], -1)
        rotations[name] = frame @ axis_angle_to_matrix(np.array([np.radians(17.0 + 23.0 * i), 0.0, 0.0]))
    return rotations


def glb_rig(naming: str = "mixamo", skin: bool = True, armature_scale: float = 0.01) -> bytes:
    """The skeleton as a GLB: under an Armature node (scale armature_scale), joint nodes whose rest
    rotations put X along the bones, and with `skin` a skinned bone mesh over them."""
    joints = named_skeleton(naming)
    world_rot = rest_rotations(joints)
    position = {name: p for _, name, _, p in joints}
    gltf = gl.GLTF2(asset=gl.Asset(generator="FreeMotion tests"), scene=0, scenes=[gl.Scene(nodes=[0])])
    gltf.nodes.append(gl.Node(name="Armature", scale=[armature_scale] * 3, children=[]))
    first = len(gltf.nodes)
    index = {name: first + i for i, (_, name, _, _) in enumerate(joints)}
    for _, name, parent, p in joints:
        if parent is None:
            rotation, translation = world_rot[name], p / armature_scale
            gltf.nodes[0].children.append(index[name])
        else:
            inverse = world_rot[parent].T
            rotation, translation = inverse @ world_rot[name], inverse @ (p - position[parent]) / armature_scale
        gltf.nodes.append(
            gl.Node(
                name=name,
                children=[],
                translation=translation.tolist(),
                rotation=matrix_to_quaternion(rotation).tolist(),
            )
        )
        if parent is not None:
            gltf.nodes[index[parent]].children.append(index[name])
    if naming == "vrm":  # VRM 1.0's humanoid: each of its bones names a node
        gltf.extensionsUsed = ["VRMC_vrm"]
        gltf.extensions = {
            "VRMC_vrm": {
                "specVersion": "1.0",
                "humanoid": {
                    "humanBones": {
                        bone: {"node": index[NAMINGS["vrm"][OURS[ours]]]} for bone, ours in VRM_BONES.items()
                    }
                },
            }
        }
    if skin:
        binary = Binary(gltf)
        rotations = np.array([world_rot[name] for _, name, _, _ in joints])
        positions = np.array([p for _, _, _, p in joints])
        skin_index = add_skin(gltf, binary, "character", first, rotations, positions, armature_scale)
        bones = [(index[parent] - first, index[name] - first) for _, name, parent, _ in joints if parent is not None]
        gltf.scenes[0].nodes.append(add_body(gltf, binary, "character", CHARACTER_COLOUR, positions, bones, skin_index))
        binary.finish()
    return b"".join(gltf.save_to_bytes())


def bvh_rig(naming: str = "mixamo", leave_out: tuple[str, ...] = ()) -> str:
    """The skeleton as a BVH hierarchy in centimetres (a BVH's rest has no rotations), with one frame of
    zeros; leave_out: generic joints to drop with everything below them (a rig without a knee)."""
    joints = named_skeleton(naming)
    dropped = set()
    for generic, name, parent, _ in joints:
        if generic in leave_out or parent in dropped:
            dropped.add(name)
    joints = [j for j in joints if j[1] not in dropped]
    position = {name: p for _, name, _, p in joints}
    children = {name: [n for _, n, p, _ in joints if p == name] for _, name, _, _ in joints}
    lines, channels = [], 0

    def write(name: str, parent: str | None, depth: int) -> None:
        nonlocal channels
        pad = "  " * depth
        offset = (position[name] - (position[parent] if parent else 0.0)) * 100.0
        lines.extend(
            [
                f"{pad}{'ROOT' if parent is None else 'JOINT'} {name}",
                f"{pad}{{",
                f"{pad}  OFFSET {offset[0]:.4f} {offset[1]:.4f} {offset[2]:.4f}",
                f"{pad}  CHANNELS {'6 Xposition Yposition Zposition' if parent is None else '3'} "
                "Zrotation Yrotation Xrotation",
            ]
        )
        channels += 6 if parent is None else 3
        for child in children[name]:
            write(child, name, depth + 1)
        if not children[name]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET 0.0 2.0 0.0", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    write(joints[0][1], None, 0)
    zeros = " ".join(["0"] * channels)
    return "\n".join(["HIERARCHY", *lines, "MOTION", "Frames: 1", "Frame Time: 0.05", zeros]) + "\n"
