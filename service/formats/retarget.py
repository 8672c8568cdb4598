"""Our motion on a user's rig (service/formats/user_rig.py), by direction: each mapped bone's world direction
follows ours, its twist comes from our rotations, and every bone that is not mapped keeps its rest.

A mapped bone runs from a mapped joint of the rig to its next mapped joint down the chain (the spine's for
the pelvis and the upper spine, which branch). Its rest alignment A turns the rig's rest direction onto
ours (our rest is the T-pose, every rotation identity): the minimal swing for a single bone, and for a
branching joint the best rigid turn of all its bones, then swung so its chain bone is exact. On each
frame the joint's world rotation is turned from rest by our joint's global rotation R times A, then by
the small swing that puts the bone exactly on our bone's direction (zero where our own bone is a direct
child). Leaves (head, hands, toes) take R times their parent's A. Since each rotation is a change from
the rig's own rest, any rest pose and any bone axes work: an A-pose, bones along X, rest rotations that
are not identity.

Root motion is ours scaled by the ratio of the rig's leg length to ours; the hips keep their rest height
above the floor plus our pelvis's change of height, scaled. Where legs differ in proportion (a short
shin, a long thigh), the direction-matched leg ends higher or lower than ours, so the body is then moved
vertically, frame by frame, by what puts the rig's feet where ours are (the same height above their
rest, scaled), weighted toward the feet on the floor: a foot contact of ours is one of the rig's. Moving
the whole body vertically leaves every direction as it is.

The floor of the rig's rest pose is y = 0 where its feet stand just above it (rest_floor), else it is
found from its ankles: they stand as high above it as ours do (ANKLE_HEIGHT), scaled. Output positions
are metres, Y up, that floor at y = 0.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pygltflib as gl

from model.inference import Motion
from model.kinematics import best_rotation, fit_skeleton, swing
from model.skeleton import ANKLE_HEIGHT, CHAINS, JOINT_INDEX, NUM_JOINTS, forward_kinematics
from service.formats.bvh import (
    UNITS_PER_METRE,
    bvh_document,
    bvh_zip,
    depth_first,
    hierarchy_lines,
    matrix_to_euler_zyx,
)
from service.formats.glb import PALETTE, Binary, add_body, add_skin, continuous, matrix_to_quaternion
from service.formats.user_rig import UserRig

FOOT_JOINTS = ("left_ankle", "left_foot", "right_ankle", "right_foot")
FOOT_LIFT = 0.02  # metres above its rest height over which a foot's say in the body's height falls by e
FLOOR_SLACK = 0.02  # metres a rig's lowest rest foot joint may lie off y = 0 for that to be its floor
STANDARD_LEG = 0.8  # our standard adult's hip-to-ankle length (model/skeleton.py), metres
SPINE_CHAIN = 2  # CHAINS' spine: the chain bone of the branching pelvis and spine3


@dataclass(frozen=True)
class RigMotion:
    """One person's motion on a rig: world positions (T, J, 3), each joint's world rotation's change from
    its rest (T, J, 3, 3), and the rest's positions in the same frame (J, 3), floor at y = 0."""

    positions: np.ndarray
    deltas: np.ndarray
    rest_positions: np.ndarray


def _descendants_first(rig: UserRig, j: int) -> list[int]:
    """The nearest mapped joints below rig joint j (the first mapped one down each path)."""
    mapped = set(rig.mapping.values())
    found, stack = [], [c for c in range(len(rig.names)) if rig.parents[c] == j]
    while stack:
        c = stack.pop(0)
        if c in mapped:
            found.append(c)
        else:
            stack.extend(k for k in range(len(rig.names)) if rig.parents[k] == c)
    return found


def _chain_child(ours: int, candidates: dict[int, int]) -> int | None:
    """Of the rig joints below (ours' joint index -> rig joint), the one that continues our chain: the
    next of ours down the spine for the pelvis and spine3, down the limb otherwise."""
    for chain in [CHAINS[SPINE_CHAIN]] + [c for i, c in enumerate(CHAINS) if i != SPINE_CHAIN]:
        if ours in chain:
            for after in chain[chain.index(ours) + 1 :]:
                if after in candidates:
                    return candidates[after]
    return None


def _unit(v):
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


@dataclass(frozen=True)
class _Bone:
    joint: int  # rig joint
    ours: int  # our joint
    child: int | None  # rig joint at the bone's end (None for a leaf)
    ours_child: int | None
    alignment: np.ndarray  # (3, 3) A: the rig's rest directions onto ours


def _bones(rig: UserRig, our_rest: np.ndarray) -> dict[int, _Bone]:
    """Each mapped rig joint's bone and rest alignment, parents first."""
    ours_of = {j: JOINT_INDEX[name] for name, j in rig.mapping.items()}
    rest = rig.rest_positions
    bones: dict[int, _Bone] = {}
    for j in range(len(rig.names)):
        if j not in ours_of:
            continue
        below = {ours_of[c]: c for c in _descendants_first(rig, j)}
        child = _chain_child(ours_of[j], below)
        if child is None:  # a leaf: it turns as its nearest mapped ancestor's rest alignment says
            a = rig.parents[j]
            while a >= 0 and a not in bones:
                a = rig.parents[a]
            alignment = bones[a].alignment if a >= 0 else np.eye(3)
            bones[j] = _Bone(j, ours_of[j], None, None, alignment)
            continue
        theirs = _unit(rest[list(below.values())] - rest[j])
        mine = _unit(our_rest[list(below.keys())] - our_rest[ours_of[j]])
        alignment = best_rotation(theirs, mine[None])[0] if len(below) > 1 else np.eye(3)
        main_theirs = _unit(rest[child] - rest[j])
        main_mine = _unit(our_rest[ours_of[child]] - our_rest[ours_of[j]])
        alignment = swing(alignment @ main_theirs, main_mine) @ alignment
        bones[j] = _Bone(j, ours_of[j], child, ours_of[child], alignment)
    return bones


def leg_length(positions, hip: int, knee: int, ankle: int) -> float:
    return float(np.linalg.norm(positions[knee] - positions[hip]) + np.linalg.norm(positions[ankle] - positions[knee]))


def _mean_leg(positions, index) -> float:
    return np.mean(
        [
            leg_length(positions, index[f"{side}_hip"], index[f"{side}_knee"], index[f"{side}_ankle"])
            for side in ("left", "right")
        ]
    )


def rest_floor(rig: UserRig, ankle_height: float) -> float:
    """The height of the floor the rig's rest pose stands on: y = 0 where its feet are just above it (a
    character exported standing on its origin, as Mixamo's, Unreal's and VRM's are), else where its
    ankles stand ankle_height above it (a BVH whose hips are at the origin)."""
    feet = [rig.mapping[name] for name in FOOT_JOINTS if name in rig.mapping]
    lowest = rig.rest_positions[feet, 1].min()
    if -FLOOR_SLACK <= lowest <= FLOOR_SLACK + 2 * ankle_height:
        return 0.0
    return float(rig.rest_positions[[rig.mapping["left_ankle"], rig.mapping["right_ankle"]], 1].mean() - ankle_height)


def retarget(rig: UserRig, joints, rotation_hint=None, offsets=None) -> RigMotion:
    """One person's joints (T, 22, 3) and predicted local rotations (T, 21, 3, 3) on the rig; offsets:
    the person's fitted bone offsets where another stretch of the motion was fitted already."""
    fit = fit_skeleton(joints, rotation_hint, offsets)
    ours, global_rot = forward_kinematics(fit.rotations, fit.root, fit.offsets)
    our_rest = forward_kinematics(np.eye(3)[None].repeat(NUM_JOINTS, 0), np.zeros(3), fit.offsets)[0]
    frames, count = len(ours), len(rig.names)
    ankles = [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]]
    our_leg = _mean_leg(our_rest, JOINT_INDEX)
    scale = _mean_leg(rig.rest_positions, rig.mapping) / our_leg
    our_ankle_height = ANKLE_HEIGHT * our_leg / STANDARD_LEG
    our_floor = our_rest[ankles, 1].mean() - our_ankle_height  # our rest pelvis stands at -our_floor
    rig_floor = rest_floor(rig, scale * our_ankle_height)
    rest = rig.rest_positions - np.array([0.0, rig_floor, 0.0])

    bones = _bones(rig, our_rest)
    deltas = np.empty((frames, count, 3, 3))
    for j in range(count):
        bone = bones.get(j)
        if bone is None:  # not mapped: keeps its rest, so turns with its parent
            deltas[:, j] = deltas[:, rig.parents[j]] if rig.parents[j] >= 0 else np.eye(3)
            continue
        turn = global_rot[:, bone.ours] @ bone.alignment
        if bone.child is not None:
            now = np.einsum("tab,b->ta", turn, rest[bone.child] - rest[j])
            turn = swing(now, ours[:, bone.ours_child] - ours[:, bone.ours]) @ turn
        deltas[:, j] = turn

    pelvis = rig.mapping["pelvis"]
    moved = np.zeros(count, bool)  # the pelvis and what hangs from it; the joints above it stay at rest
    positions = np.empty((frames, count, 3))
    for j in range(count):
        parent = rig.parents[j]
        moved[j] = j == pelvis or (parent >= 0 and moved[parent])
        if j == pelvis:
            positions[:, j] = scale * ours[:, 0] + [0.0, rest[j, 1] + scale * our_floor, 0.0]
        elif parent < 0 or not moved[parent]:
            positions[:, j] = rest[j]
        else:
            positions[:, j] = positions[:, parent] + np.einsum("tab,b->ta", deltas[:, parent], rest[j] - rest[parent])

    # The body's height: the rig's feet as far above their rest as ours, scaled; feet on the floor count most.
    wanted, weights = [], []
    for name in FOOT_JOINTS:
        if name in rig.mapping:
            j, k = rig.mapping[name], JOINT_INDEX[name]
            lift = ours[:, k, 1] - (our_rest[k, 1] - our_floor)
            wanted.append(rest[j, 1] + scale * lift - positions[:, j, 1])
            weights.append(np.exp(-np.maximum(lift, 0.0) / FOOT_LIFT) + 1e-9)
    wanted, weights = np.array(wanted), np.array(weights)
    positions[:, moved, 1] += ((wanted * weights).sum(0) / weights.sum(0))[:, None]
    return RigMotion(positions, deltas, rest)


def retargeted(motion: Motion, rig: UserRig, closing: bool = False) -> list[RigMotion]:
    """Every person of the motion on the rig; closing: with the pose at the clip's end instant as one
    frame more (the GLB's last key), fitted with the person's offsets so the other frames stay as they are."""
    people = []
    for p, joints in enumerate(motion.joints):
        hint = motion.rotations[p]
        if closing and motion.closing is not None:
            fit = fit_skeleton(joints, hint)
            end_joints, end_rotations = motion.closing[p]
            joints = np.concatenate([joints, end_joints[None]])
            hint = np.concatenate([hint, end_rotations[None]])
            people.append(retarget(rig, joints, hint, fit.offsets))
        else:
            people.append(retarget(rig, joints, hint))
    return people


# ---------------------------------------------------------------- the formats
def local_pose(rig: UserRig, positions, deltas) -> tuple[np.ndarray, np.ndarray]:
    """(T, J, 3, 3) local rotations and (T, J, 3) local translations of the rig's nodes, from world
    positions (T, J, 3) and changes from rest (T, J, 3, 3); a root joint's are its world ones."""
    world = deltas @ rig.rest_rotations
    local, translation = world.copy(), np.array(positions, dtype=np.float64)
    for j, parent in enumerate(rig.parents):
        if parent >= 0:
            inverse = np.swapaxes(world[:, parent], -1, -2)
            local[:, j] = inverse @ world[:, j]
            translation[:, j] = np.einsum("tab,tb->ta", inverse, positions[:, j] - positions[:, parent])
    return local, translation


def children_of(parents) -> tuple[tuple[int, ...], ...]:
    return tuple(tuple(c for c, p in enumerate(parents) if p == j) for j in range(len(parents)))


def rig_glb(motion: Motion, rig: UserRig, names=None) -> bytes:
    """A GLB of the motion on the rig: per person a node (person_1, ...) holding the rig's joints under
    their own names, at their rest transforms (the upload's rest rotations), with a skin and a bone mesh;
    one animation turns each mapped joint (rotations are the nodes' local ones, so the rig's rest is in
    them) and moves the pelvis. Unmapped joints get no track: they keep their rest."""
    people = retargeted(motion, rig, closing=True)
    names = list(names or [f"person_{i + 1}" for i in range(len(people))])
    gltf = gl.GLTF2(asset=gl.Asset(generator="FreeMotion"), scene=0, scenes=[gl.Scene(name="scene", nodes=[])])
    binary = Binary(gltf)
    animation = gl.Animation(name="motion")
    children = children_of(rig.parents)
    bones = [
        (p, j)
        for j, p in enumerate(rig.parents)
        if p >= 0 and np.linalg.norm(rig.rest_positions[j] - rig.rest_positions[p]) > 1e-3
    ]
    pelvis, mapped = rig.mapping["pelvis"], sorted(set(rig.mapping.values()))
    times = None
    for index, (person, name) in enumerate(zip(people, names)):
        rest_local, rest_translation = local_pose(
            rig, person.rest_positions[None], np.eye(3)[None, None].repeat(len(rig.names), 1)
        )
        node = len(gltf.nodes)
        gltf.nodes.append(gl.Node(name=name))
        first = len(gltf.nodes)
        rest_quaternions = matrix_to_quaternion(rest_local[0])
        for j, joint in enumerate(rig.names):
            gltf.nodes.append(
                gl.Node(
                    name=joint,
                    children=[first + c for c in children[j]],
                    translation=rest_translation[0, j].tolist(),
                    rotation=rest_quaternions[j].tolist(),
                )
            )
        roots = [first + j for j, p in enumerate(rig.parents) if p < 0]
        gltf.nodes[node].children = roots
        skin = add_skin(gltf, binary, name, first, rig.rest_rotations, person.rest_positions)
        body = add_body(gltf, binary, name, PALETTE[index % len(PALETTE)], person.rest_positions, bones, skin)
        gltf.scenes[0].nodes += [node, body]
        local, translation = local_pose(rig, person.positions, person.deltas)
        if times is None or len(local) != times[1]:
            times = (binary.accessor((np.arange(len(local)) / motion.fps).astype(np.float32), bounds=True), len(local))
        quaternions = continuous(matrix_to_quaternion(local))
        tracks = [(first + pelvis, "translation", translation[:, pelvis])]
        tracks += [(first + j, "rotation", quaternions[:, j]) for j in mapped]
        for target, path, values in tracks:
            animation.samplers.append(
                gl.AnimationSampler(
                    input=times[0], output=binary.accessor(values.astype(np.float32)), interpolation="LINEAR"
                )
            )
            animation.channels.append(
                gl.AnimationChannel(
                    sampler=len(animation.samplers) - 1, target=gl.AnimationChannelTarget(node=target, path=path)
                )
            )
    gltf.animations.append(animation)
    binary.finish()
    return b"".join(gltf.save_to_bytes())


def rig_bvh(person: RigMotion, rig: UserRig, fps: float) -> str:
    """The person's motion as a BVH of the rig's hierarchy (centimetres). A BVH's rest has no rotations,
    so its offsets are the rig's rest bones in the world and each channel's rotation is the joint's change
    from rest relative to its parent's; the leaves end in a quarter of their bone."""
    children = children_of(rig.parents)
    root = [j for j, p in enumerate(rig.parents) if p < 0][0]
    rest = person.rest_positions
    offsets = np.array([rest[j] - rest[p] if p >= 0 else np.zeros(3) for j, p in enumerate(rig.parents)])
    end_sites = {
        j: 0.25 * offsets[j] * UNITS_PER_METRE if rig.parents[j] >= 0 else np.array([0.0, 10.0, 0.0])
        for j in range(len(rig.names))
        if not children[j]
    }
    local = person.deltas.copy()
    for j, p in enumerate(rig.parents):
        if p >= 0:
            local[:, j] = np.swapaxes(person.deltas[:, p], -1, -2) @ person.deltas[:, j]
    order = list(depth_first(root, children))
    angles = np.degrees(np.unwrap(matrix_to_euler_zyx(local[:, order]), axis=0))
    rows = np.concatenate([person.positions[:, root] * UNITS_PER_METRE, angles.reshape(len(angles), -1)], -1)
    lines = hierarchy_lines(offsets * UNITS_PER_METRE, end_sites, rig.names, children, root)
    return bvh_document(lines, rows, fps)


def rig_files(motion: Motion, rig: UserRig, fmt: str) -> bytes:
    """The motion on the rig as a GLB, a BVH (one person) or a zip of BVHs."""
    if fmt == "glb":
        return rig_glb(motion, rig)
    texts = [rig_bvh(person, rig, motion.fps) for person in retargeted(motion, rig)]
    return texts[0].encode() if len(texts) == 1 else bvh_zip(texts)


def rig_joints(motion: Motion, rig: UserRig) -> list[np.ndarray]:
    """Each person's (T, J, 3) world positions of the rig's joints, metres."""
    return [person.positions for person in retargeted(motion, rig)]
