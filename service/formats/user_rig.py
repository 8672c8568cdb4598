"""A user's own humanoid rig, uploaded as a skinned GLB or a BVH hierarchy: its joints, their rest pose in
the world, and which of them are ours (the SMPL-22 joints of model/skeleton.py).

What is kept of an upload is the skeleton only: each joint's name, its parent, and its rest world
rotation and position in metres (a GLB's node transforms, the scale of nodes above the skin taken out; a
BVH's offsets with every channel at zero, its unit found from the skeleton's height). The rest pose can be
anything: an A-pose, bones along X (as Mixamo's and Unreal's are), rest rotations that are not identity;
service/formats/retarget.py aligns it to ours.

The joints map by themselves where the rig names them as one of the known conventions (Mixamo,
Unreal's mannequin UE4 and UE5, VRM's humanoid bones, SMPL's own names and ours), or by a VRM file's
humanoid extension; an explicit joint_map {our joint: their joint} goes over that. A rig must carry the
pelvis, the head and both leg and arm chains (hip, knee, ankle; shoulder, elbow, wrist), each below the
one before; what lacks them is a RigError naming what is missing. Every other bone (fingers, twist bones,
end bones) is unmapped and keeps its rest.
"""

from __future__ import annotations

import hashlib
import json
import re
from dataclasses import dataclass

import numpy as np
import pygltflib as gl

from model.data.loaders.bvh import infer_unit_scale, parse_bvh, rest_positions
from model.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS

MAX_RIG_JOINTS = 512  # joints of one rig; a game character has a few hundred at the most
MAX_EXTENT = 1000.0  # metres from the origin a joint may lie
MIN_BONE = 1e-4  # metres: a mapped bone shorter than this has no direction
REQUIRED = (
    "pelvis",
    "head",
    "left_hip",
    "left_knee",
    "left_ankle",
    "right_hip",
    "right_knee",
    "right_ankle",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
)
FORMATS = ("glb", "bvh")


class RigError(ValueError):
    """An upload that is not a usable rig; the message says why and `field` where (the route answers 422
    naming it)."""

    def __init__(self, message: str, field: str = "data"):
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class UserRig:
    """An uploaded rig's skeleton. Joints come parents first; rest_rotations (J, 3, 3) and rest_positions
    (J, 3) are each joint's rest transform in the world (metres, Y up, as uploaded); mapping: our joint's
    name -> the index of the rig's joint that takes its motion."""

    id: str
    format: str
    convention: str  # how the joints were mapped: mixamo, ue, vrm, smpl, joint_map
    names: tuple[str, ...]
    parents: tuple[int, ...]
    rest_rotations: np.ndarray
    rest_positions: np.ndarray
    mapping: dict[str, int]

    def description(self) -> dict:
        """The answer to its upload: id, joints, mapped {ours: theirs}, unmapped."""
        mapped = set(self.mapping.values())
        ours_first = sorted(self.mapping.items(), key=lambda item: JOINT_INDEX[item[0]])
        return {
            "id": self.id,
            "format": self.format,
            "convention": self.convention,
            "joints": list(self.names),
            "parents": list(self.parents),
            "mapped": {ours: self.names[j] for ours, j in ours_first},
            "unmapped": [name for j, name in enumerate(self.names) if j not in mapped],
        }

    def to_json(self) -> str:
        return json.dumps(
            {
                "id": self.id,
                "format": self.format,
                "convention": self.convention,
                "names": self.names,
                "parents": self.parents,
                "rest_rotations": self.rest_rotations.round(9).tolist(),
                "rest_positions": self.rest_positions.round(9).tolist(),
                "mapping": self.mapping,
            }
        )

    @classmethod
    def from_json(cls, text: str | bytes) -> UserRig:
        d = json.loads(text)
        return cls(
            d["id"],
            d["format"],
            d["convention"],
            tuple(d["names"]),
            tuple(d["parents"]),
            np.array(d["rest_rotations"]),
            np.array(d["rest_positions"]),
            dict(d["mapping"]),
        )


def rig_id(fmt: str, data: bytes, joint_map: dict | None) -> str:
    """The content hash of an upload: the same file with the same joint_map is the same rig."""
    digest = hashlib.sha256(fmt.encode() + b"\0" + json.dumps(joint_map or {}, sort_keys=True).encode() + b"\0")
    digest.update(data)
    return digest.hexdigest()[:32]


# ---------------------------------------------------------------- naming conventions
def plain(name: str) -> str:
    """A joint name compared across conventions: no namespace ("mixamorig:", "Armature|"), no Mixamo or
    SMPL-FBX prefix (three.js drops the ":" of "mixamorig:Hips"), lower case, letters and digits only."""
    name = re.split(r"[:|]", name)[-1].lower()
    name = re.sub(r"^(mixamorig\d*|m_avg_)", "", name)
    return re.sub(r"[^a-z0-9]", "", name)


def _sided(left: dict[str, list[str]], centre: dict[str, list[str]], swap) -> dict[str, list[str]]:
    """Candidates of every joint, most wanted first: the centre's, the left side's, and the right side's
    made from them by `swap`. Spine3 comes before spine2, so where both could take a bone the upper
    spine (the collars' parent) does."""
    table = dict(centre)
    for ours, names in left.items():
        table[ours] = names
        table[ours.replace("left_", "right_")] = [swap(n) for n in names]
    order = ["pelvis", "spine3", "spine2", "spine1"]
    return {ours: table[ours] for ours in order + [n for n in JOINT_NAMES if n not in order] if ours in table}


def _left_word(name: str) -> str:
    return name.replace("left", "right")


CONVENTIONS = {
    "mixamo": _sided(
        {
            "left_hip": ["leftupleg"],
            "left_knee": ["leftleg"],
            "left_ankle": ["leftfoot"],
            "left_foot": ["lefttoebase"],
            "left_collar": ["leftshoulder"],
            "left_shoulder": ["leftarm"],
            "left_elbow": ["leftforearm"],
            "left_wrist": ["lefthand"],
        },
        {
            "pelvis": ["hips"],
            "spine1": ["spine"],
            "spine2": ["spine1"],
            "spine3": ["spine2"],
            "neck": ["neck"],
            "head": ["head"],
        },
        _left_word,
    ),
    # UE4's mannequin has spine_01..03, UE5's spine_01..05 (its clavicles on spine_05).
    "ue": _sided(
        {
            "left_hip": ["thighl"],
            "left_knee": ["calfl"],
            "left_ankle": ["footl"],
            "left_foot": ["balll"],
            "left_collar": ["claviclel"],
            "left_shoulder": ["upperarml"],
            "left_elbow": ["lowerarml"],
            "left_wrist": ["handl"],
        },
        {
            "pelvis": ["pelvis"],
            "spine1": ["spine01"],
            "spine2": ["spine03", "spine02"],
            "spine3": ["spine05", "spine03"],
            "neck": ["neck01"],
            "head": ["head"],
        },
        lambda n: n[:-1] + "r",
    ),
    "vrm": _sided(
        {
            "left_hip": ["leftupperleg"],
            "left_knee": ["leftlowerleg"],
            "left_ankle": ["leftfoot"],
            "left_foot": ["lefttoes"],
            "left_collar": ["leftshoulder"],
            "left_shoulder": ["leftupperarm"],
            "left_elbow": ["leftlowerarm"],
            "left_wrist": ["lefthand"],
        },
        {
            "pelvis": ["hips"],
            "spine1": ["spine"],
            "spine2": ["chest"],
            "spine3": ["upperchest", "chest"],
            "neck": ["neck"],
            "head": ["head"],
        },
        _left_word,
    ),
    "smpl": _sided(
        {name: [plain(name), plain(name.replace("left_", "l_"))] for name in JOINT_NAMES if name.startswith("left_")},
        {name: [plain(name)] for name in JOINT_NAMES if not name.startswith(("left_", "right_"))},
        lambda n: n.replace("left", "right") if n.startswith("left") else "r" + n[1:],
    ),
}
# VRM 0.x and 1.0 name the humanoid bones alike (camelCase); their extension says which node is which.
VRM_BONES = {
    "hips": "pelvis",
    "spine": "spine1",
    "chest": "spine2",
    "upperChest": "spine3",
    "neck": "neck",
    "head": "head",
    **{
        f"{side}{bone}": f"{side}_{ours}"
        for side in ("left", "right")
        for bone, ours in (
            ("UpperLeg", "hip"),
            ("LowerLeg", "knee"),
            ("Foot", "ankle"),
            ("Toes", "foot"),
            ("Shoulder", "collar"),
            ("UpperArm", "shoulder"),
            ("LowerArm", "elbow"),
            ("Hand", "wrist"),
        )
    },
}


def _assigned(names: list[str], table: dict[str, list[str]]) -> dict[str, int]:
    """Our joints -> rig joints by a convention's candidates; a rig joint takes one of ours at most."""
    index = {}
    for j, name in enumerate(names):
        index.setdefault(plain(name), j)
    mapping, taken = {}, set()
    for ours, candidates in table.items():
        for candidate in candidates:
            j = index.get(candidate)
            if j is not None and j not in taken:
                mapping[ours] = j
                taken.add(j)
                break
    return mapping


def auto_mapping(names: list[str]) -> tuple[str, dict[str, int]]:
    """The convention that maps the most of our joints, and its mapping."""
    best = max(CONVENTIONS, key=lambda c: len(_assigned(names, CONVENTIONS[c])))
    return best, _assigned(names, CONVENTIONS[best])


def _vrm_mapping(gltf: gl.GLTF2, node_joint: dict[int, int]) -> dict[str, int]:
    """A VRM file's humanoid extension (0.x: a list of {bone, node}; 1.0: {bone: {node}}) as our joints."""
    extensions = gltf.extensions or {}
    bones = (extensions.get("VRMC_vrm") or {}).get("humanoid", {}).get("humanBones")
    if isinstance(bones, dict):
        pairs = [(bone, (entry or {}).get("node")) for bone, entry in bones.items() if isinstance(entry, dict)]
    else:
        bones = (extensions.get("VRM") or {}).get("humanoid", {}).get("humanBones") or []
        pairs = [(entry.get("bone"), entry.get("node")) for entry in bones if isinstance(entry, dict)]
    return {
        VRM_BONES[bone]: node_joint[node]
        for bone, node in pairs
        if bone in VRM_BONES and isinstance(node, int) and node in node_joint
    }


# ---------------------------------------------------------------- GLB and BVH skeletons
def _node_matrix(node: gl.Node) -> np.ndarray:
    if node.matrix is not None:
        if len(node.matrix) != 16:
            raise RigError(f"node {node.name!r} has a matrix of {len(node.matrix)} numbers, not 16")
        return np.array(node.matrix, dtype=np.float64).reshape(4, 4).T  # glTF matrices are column-major
    x, y, z, w = node.rotation if node.rotation is not None else (0.0, 0.0, 0.0, 1.0)
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    if not norm > 1e-9:
        raise RigError(f"node {node.name!r} has a zero rotation quaternion")
    x, y, z, w = np.array([x, y, z, w]) / norm
    rotation = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    matrix = np.eye(4)
    matrix[:3, :3] = rotation * np.array(node.scale if node.scale is not None else (1.0, 1.0, 1.0))[None, :]
    matrix[:3, 3] = node.translation if node.translation is not None else (0.0, 0.0, 0.0)
    return matrix


def _rotation_part(matrix: np.ndarray) -> np.ndarray:
    """The nearest rotation to a world matrix's 3x3 part (its scale taken out, by SVD)."""
    u, _, vt = np.linalg.svd(matrix[:3, :3])
    if np.linalg.det(u @ vt) < 0:
        raise RigError("a joint's world transform mirrors (a negative scale): such rigs are not supported")
    return u @ vt


def read_glb(data: bytes) -> tuple[list[str], list[int], np.ndarray, np.ndarray, dict[str, int]]:
    """The skin's joints of a GLB: names, parents, rest world rotations and positions, and the VRM
    humanoid's mapping where it has one."""
    try:
        gltf = gl.GLTF2.load_from_bytes(data)
    except Exception as error:  # pygltflib raises whatever its parsing met
        raise RigError(f"data is not a GLB file ({type(error).__name__}: {str(error)[:200]})") from None
    if not gltf.skins:
        raise RigError("the GLB has no skin: upload a character whose mesh is skinned to its skeleton")
    nodes = gltf.nodes or []
    skin = max(gltf.skins, key=lambda s: len(s.joints or []))
    joints = list(skin.joints or [])
    if not joints or any(not isinstance(n, int) or not 0 <= n < len(nodes) for n in joints):
        raise RigError("the GLB's skin names joints that are not nodes of the file")
    if len(set(joints)) > MAX_RIG_JOINTS:
        raise RigError(f"the skin has {len(set(joints))} joints: at most {MAX_RIG_JOINTS}")
    parent_node = {}
    for i, node in enumerate(nodes):
        for child in node.children or []:
            if not isinstance(child, int) or not 0 <= child < len(nodes) or child in parent_node:
                raise RigError("the GLB's node hierarchy is not a tree")
            parent_node[child] = i
    world = {}

    def world_of(i: int, depth: int = 0) -> np.ndarray:
        if depth > len(nodes):
            raise RigError("the GLB's node hierarchy has a cycle")
        if i not in world:
            above = parent_node.get(i)
            local = _node_matrix(nodes[i])
            world[i] = local if above is None else world_of(above, depth + 1) @ local
        return world[i]

    joint_set = set(joints)

    def joint_parent(i: int):
        above = parent_node.get(i)
        while above is not None and above not in joint_set:
            above = parent_node.get(above)
        return above

    order, placed = [], set()  # parents first
    for n in dict.fromkeys(joints):
        chain = []
        while n is not None and n not in placed:
            chain.append(n)
            n = joint_parent(n)
        for m in reversed(chain):
            placed.add(m)
            order.append(m)
    names = [nodes[n].name or f"node_{n}" for n in order]
    node_joint = {n: j for j, n in enumerate(order)}
    parents = [node_joint.get(joint_parent(n), -1) for n in order]
    matrices = np.array([world_of(n) for n in order])
    if not np.all(np.isfinite(matrices)):
        raise RigError("the GLB's joint transforms hold numbers that are not finite")
    rotations = np.array([_rotation_part(m) for m in matrices])
    return names, parents, rotations, matrices[:, :3, 3].copy(), _vrm_mapping(gltf, node_joint)


def read_bvh_rig(data: bytes) -> tuple[list[str], list[int], np.ndarray, np.ndarray]:
    """A BVH's hierarchy (its End Sites left out): rest world rotations are identity, positions the
    offsets' in metres."""
    try:
        text = data.decode("utf-8")
        if "MOTION" not in text:
            text += "\nMOTION\nFrames: 0\nFrame Time: 0.05\n"
        bvh = parse_bvh(text)
    except (UnicodeDecodeError, ValueError, IndexError, StopIteration, KeyError) as error:
        raise RigError(f"data is not a BVH hierarchy ({type(error).__name__}: {str(error)[:200]})") from None
    if not bvh.names:
        raise RigError("the BVH has no joints")
    if len(bvh.names) > 2 * MAX_RIG_JOINTS:
        raise RigError(f"the BVH has {len(bvh.names)} joints: at most {MAX_RIG_JOINTS}")
    rest = rest_positions(bvh)
    if not np.all(np.isfinite(rest)) or np.ptp(rest[:, 1]) <= 0:
        raise RigError("the BVH's offsets do not make a skeleton (no height, or numbers that are not finite)")
    rest = rest * infer_unit_scale(rest)
    kept = [j for j, channels in enumerate(bvh.channels) if channels or not bvh.names[j].endswith("_end")]
    new = {j: i for i, j in enumerate(kept)}
    parents = [new.get(bvh.parents[j], -1) for j in kept]
    return ([bvh.names[j] for j in kept], parents, np.broadcast_to(np.eye(3), (len(kept), 3, 3)).copy(), rest[kept])


# ---------------------------------------------------------------- the rig
def _ancestor(parents, joint: int, above: int) -> bool:
    while joint >= 0:
        joint = parents[joint]
        if joint == above:
            return True
    return False


def _checked_mapping(names, parents, mapping: dict[str, int]) -> None:
    missing = [ours for ours in REQUIRED if ours not in mapping]
    if missing:
        raise RigError(
            f"the rig lacks joints it needs: {', '.join(missing)} (a rig needs the pelvis, the head, "
            "and hip, knee and ankle of each leg, shoulder, elbow and wrist of each arm); name them "
            "in joint_map as {our joint: your joint}"
        )
    for ours, j in mapping.items():
        k = PARENTS[JOINT_INDEX[ours]]
        while k >= 0 and JOINT_NAMES[k] not in mapping:
            k = PARENTS[k]
        if k >= 0 and not _ancestor(parents, j, mapping[JOINT_NAMES[k]]):
            raise RigError(
                f"{ours} is {names[j]!r}, which is not below {JOINT_NAMES[k]} "
                f"({names[mapping[JOINT_NAMES[k]]]!r}) in the rig's hierarchy"
            )


def _bones_have_length(names, parents, positions, mapping) -> None:
    """Every mapped joint stands apart from the mapped joints next below it: a bone of no length has no
    direction to follow."""
    mapped = {j: ours for ours, j in mapping.items()}
    for j in range(len(names)):
        if j not in mapped:
            continue
        for k in range(len(names)):
            above = parents[k]
            while above >= 0 and above != j and above not in mapped:
                above = parents[above]
            if k in mapped and above == j and np.linalg.norm(positions[k] - positions[j]) < MIN_BONE:
                raise RigError(
                    f"{names[j]!r} ({mapped[j]}) and {names[k]!r} ({mapped[k]}) are at the same place: "
                    "a mapped bone needs a length"
                )


def _pelvis_tree(names, parents, rotations, positions, mapping):
    """Only the joints of the tree that holds the pelvis (a file may hold other roots: IK helpers)."""
    top = mapping["pelvis"]
    while parents[top] >= 0:
        top = parents[top]

    def root_of(j: int) -> int:
        while parents[j] >= 0:
            j = parents[j]
        return j

    kept = [j for j in range(len(names)) if root_of(j) == top]
    new = {j: i for i, j in enumerate(kept)}
    return (
        [names[j] for j in kept],
        [new.get(parents[j], -1) for j in kept],
        np.asarray(rotations, dtype=np.float64)[kept],
        np.asarray(positions, dtype=np.float64)[kept],
        {ours: new[j] for ours, j in mapping.items()},
    )


def build_rig(fmt: str, data: bytes, joint_map: dict[str, str] | None = None) -> UserRig:
    """An upload as a UserRig (RigError where it is not a usable rig, whatever the file holds)."""
    try:
        return _built(fmt, data, joint_map)
    except RigError:
        raise
    except (TypeError, ValueError, AttributeError, KeyError, IndexError, OverflowError, RecursionError) as error:
        raise RigError(f"the {fmt.upper()} file is malformed ({type(error).__name__}: {str(error)[:200]})") from None


def _built(fmt: str, data: bytes, joint_map: dict[str, str] | None) -> UserRig:
    vrm: dict[str, int] = {}
    if fmt == "glb":
        names, parents, rotations, positions, vrm = read_glb(data)
    elif fmt == "bvh":
        names, parents, rotations, positions = read_bvh_rig(data)
    else:
        raise RigError(f"format is {fmt!r}: one of {', '.join(FORMATS)}")
    if len(set(names)) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise RigError(f"joint names must be unique; these repeat: {', '.join(twice[:10])}")
    convention, mapping = ("vrm", vrm) if vrm else auto_mapping(names)
    if joint_map:
        index = {name: j for j, name in enumerate(names)}
        for ours, theirs in joint_map.items():
            if ours not in JOINT_INDEX:
                raise RigError(
                    f"joint_map names {ours!r}, which is not one of our joints ({', '.join(JOINT_NAMES)})", "joint_map"
                )
            if theirs not in index:
                raise RigError(f"joint_map.{ours} is {theirs!r}, which is no joint of the rig", f"joint_map.{ours}")
        twice = [theirs for theirs in set(joint_map.values()) if list(joint_map.values()).count(theirs) > 1]
        if twice:
            raise RigError(f"joint_map gives {twice[0]!r} to several of our joints: one each", "joint_map")
        for ours in joint_map:  # a joint given explicitly leaves whatever the convention gave it
            mapping.pop(ours, None)
        taken = {index[theirs] for theirs in joint_map.values()}
        mapping = {ours: j for ours, j in mapping.items() if j not in taken}
        mapping.update({ours: index[theirs] for ours, theirs in joint_map.items()})
        convention = "joint_map" if not mapping.keys() - joint_map.keys() else f"{convention}+joint_map"
    _checked_mapping(names, parents, mapping)
    names, parents, rotations, positions, mapping = _pelvis_tree(names, parents, rotations, positions, mapping)
    if not np.abs(positions).max() < MAX_EXTENT:
        raise RigError(
            f"the rig's joints lie up to {np.abs(positions).max():.3g} m from the origin: at most "
            f"{MAX_EXTENT:g} m (a glTF is in metres)"
        )
    _bones_have_length(names, parents, positions, mapping)
    return UserRig(
        rig_id(fmt, data, joint_map),
        fmt,
        convention,
        tuple(names),
        tuple(parents),
        np.asarray(rotations, dtype=np.float64),
        positions,
        mapping,
    )
