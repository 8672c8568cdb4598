"""Skeleton fit and inverse kinematics: a rigid skeleton fitted to generated joint positions, and IK that
brings named joints onto targets (numpy only; the engine runs both before any output is encoded).

The network predicts positions, so bone lengths wobble a little from frame to frame, while GLB and BVH
need fixed bone offsets and per-frame rotations. The offsets keep the standard rest directions
(T-pose, model/skeleton.py) scaled to the person's mean bone lengths. Rotations are solved down the
tree: each joint's global rotation aims its rest bone(s) from the *reconstructed* joint position at the
*observed* child positions, so fitting errors never accumulate along a chain and every bone direction
of a single-child joint is exact; only the length mismatch of the frame remains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from model.skeleton import (
    JOINT_INDEX,
    NUM_JOINTS,
    PARENTS,
    STANDARD_OFFSETS,
    axis_angle_to_matrix,
    bone_lengths,
    forward_kinematics,
    matrix_to_axis_angle,
)

CHILDREN = tuple(tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS))
BRANCHING = tuple(j for j in range(NUM_JOINTS) if len(CHILDREN[j]) > 1)


@dataclass(frozen=True)
class SkeletonFit:
    offsets: np.ndarray  # (22, 3) rest offsets from the parent, metres
    rotations: np.ndarray  # (T, 22, 3, 3): joint 0 global, the others local
    root: np.ndarray  # (T, 3) pelvis positions

    def joints(self) -> np.ndarray:
        return forward_kinematics(self.rotations, self.root, self.offsets)[0]


def person_offsets(joints) -> np.ndarray:
    """(22, 3) standard rest directions scaled to the mean bone lengths of (T, 22, 3) joints."""
    lengths = np.concatenate([[0.0], bone_lengths(joints).mean(0)])
    rest = np.linalg.norm(STANDARD_OFFSETS, axis=-1)
    return STANDARD_OFFSETS / np.maximum(rest, 1e-12)[:, None] * lengths[:, None]


def swing(source, target) -> np.ndarray:
    """(..., 3, 3) minimal rotations turning directions `source` onto `target` (pi about a
    perpendicular axis where they are opposite)."""
    a = source / np.linalg.norm(source, axis=-1, keepdims=True)
    b = target / np.maximum(np.linalg.norm(target, axis=-1, keepdims=True), 1e-12)
    axis = np.cross(a, b)
    sin, cos = np.linalg.norm(axis, axis=-1), np.sum(a * b, -1)
    opposite = (sin < 1e-9) & (cos < 0)
    if np.any(opposite):  # any axis perpendicular to a: a x (the world axis least aligned with a)
        least = np.eye(3)[np.argmin(np.abs(a), -1)]
        axis = np.where(opposite[..., None], np.cross(a, least), axis)
    axis = axis / np.maximum(np.linalg.norm(axis, axis=-1, keepdims=True), 1e-12)
    return axis_angle_to_matrix(axis * np.arctan2(sin, cos)[..., None])


def best_rotation(rest_vectors, observed_vectors) -> np.ndarray:
    """(T, 3, 3) proper rotations R minimising sum_i |R rest_i - observed_i|^2 (Kabsch, by SVD);
    rest_vectors (K, 3), observed_vectors (T, K, 3)."""
    covariance = np.einsum("tki,kj->tij", observed_vectors, rest_vectors)
    u, _, vt = np.linalg.svd(covariance)
    flip = np.ones(u.shape[:-1])
    flip[:, -1] = np.sign(np.linalg.det(u @ vt))
    return (u * flip[:, None, :]) @ vt


def _global_rotations(joints, offsets, hint) -> np.ndarray:
    """(T, 22, 3, 3) global rotations, solved down the tree (see the module docstring)."""
    frames = len(joints)
    global_rot = np.empty((frames, NUM_JOINTS, 3, 3))
    positions = np.empty_like(joints)  # reconstructed, so the next bone aims from where FK puts it
    for j in range(NUM_JOINTS):
        parent = PARENTS[j]
        if parent < 0:
            positions[:, j], guess = joints[:, j], hint[:, 0]
        else:
            positions[:, j] = positions[:, parent] + global_rot[:, parent] @ offsets[j]
            guess = global_rot[:, parent] @ hint[:, j]
        children = CHILDREN[j]
        aims = joints[:, children] - positions[:, j, None]
        if len(children) > 1:
            global_rot[:, j] = best_rotation(offsets[list(children)], aims)
        elif children:
            global_rot[:, j] = swing(guess @ offsets[children[0]], aims[:, 0]) @ guess
        else:
            global_rot[:, j] = guess
    return global_rot


def fit_skeleton(joints, rotation_hint=None, offsets=None) -> SkeletonFit:
    """joints (T, 22, 3) of one person -> a SkeletonFit whose forward kinematics reproduces them.

    offsets: the person's (22, 3) rest offsets where they are known already (another stretch of the same
    person's motion was fitted); each frame is then solved on its own, so a part of a clip fits as it
    does within the whole.

    rotation_hint: optional (T, 21, 3, 3) predicted local rotations of joints 1..21
    (features_to_rotations). They fix what positions cannot: the twist of single-child joints about
    their bone and the rotation of the leaves (head, wrists, feet); each is corrected by the minimal
    swing that aims its bone exactly. Without a hint twists are minimal and leaves are identity.
    Joints with several children (pelvis, spine3) take the best rigid fit of all their child bones.
    """
    joints = np.asarray(joints, dtype=np.float64)
    frames = len(joints)
    hint = np.broadcast_to(np.eye(3), (frames, NUM_JOINTS, 3, 3)).copy()
    if rotation_hint is not None:
        hint[:, 1:] = rotation_hint
    if offsets is None:
        offsets = person_offsets(joints)
        global_rot = _global_rotations(joints, offsets, hint)
        # The branching bones (pelvis to hips and spine, spine3 to neck and collars) take the person's
        # mean layout in their parent's frame: the standard directions would leave every frame off by
        # their mismatch (centimetres at the collars of generated motion); then the tree is solved again.
        for j in BRANCHING:
            observed = joints[:, CHILDREN[j]] - joints[:, j, None]
            offsets[list(CHILDREN[j])] = np.einsum("tji,tkj->ki", global_rot[:, j], observed) / frames
    global_rot = _global_rotations(joints, offsets, hint)
    local = global_rot.copy()
    for j in range(1, NUM_JOINTS):
        local[:, j] = np.swapaxes(global_rot[:, PARENTS[j]], -1, -2) @ global_rot[:, j]
    return SkeletonFit(offsets=offsets, rotations=local, root=joints[:, 0].copy())


# ---------------------------------------------------------------- targets on the rigid skeleton
IK_CHAIN = 3  # the nearest ancestors a target may turn (a wrist: elbow, shoulder, collar); never the root
TARGET_FADE = 8  # frames either side over which a target's correction fades out
BODY_FADE = 12  # frames either side over which moving the body for an out-of-reach target fades out
REACH_TOLERANCE = 1e-4  # metres; a joint further than this from its target after IK moves the body
ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])


def ancestors(joint: int) -> list[int]:
    """Non-root ancestors of a joint, nearest first."""
    chain = []
    while PARENTS[joint] > 0:
        joint = PARENTS[joint]
        chain.append(joint)
    return chain


def _bend(poses, roots, offsets, joint: int, positions) -> None:
    """Two-bone IK's first half, in place: turn the joint's parent (the elbow of a wrist) in the plane
    of the limb until the joint is as far from its grandparent as the target is (within reach), so
    that the grandparent's swing then lands on the target. Plain CCD crawls on a nearly straight limb.
    poses (N, 22, 3, 3), roots (N, 3), positions (N, 3): N independent frames at once."""
    parent, grand = PARENTS[joint], PARENTS[PARENTS[joint]]
    joints, global_rot = forward_kinematics(poses, roots, offsets)
    upper, lower = joints[:, parent] - joints[:, grand], joints[:, joint] - joints[:, parent]
    toward = positions - joints[:, grand]
    a, b = np.linalg.norm(upper, axis=-1), np.linalg.norm(lower, axis=-1)
    reach = np.clip(np.linalg.norm(toward, axis=-1), np.abs(a - b) + 1e-6, a + b - 1e-6)
    inner = np.arccos(np.clip(np.sum(-upper * lower, -1) / (a * b), -1.0, 1.0))
    wanted = np.arccos(np.clip((a * a + b * b - reach * reach) / (2 * a * b), -1.0, 1.0))
    axis = np.cross(upper, lower)
    straight = np.linalg.norm(axis, axis=-1) < 1e-9  # a straight limb bends toward the target
    axis = np.where(straight[:, None], np.cross(upper, toward), axis)
    length = np.linalg.norm(axis, axis=-1)
    angle = np.where(length < 1e-9, 0.0, inner - wanted)  # straight toward the target: no plane to bend in
    turn = axis_angle_to_matrix(axis / np.maximum(length, 1e-12)[:, None] * angle[:, None])
    poses[:, parent] = np.swapaxes(global_rot[:, PARENTS[parent]], -1, -2) @ turn @ global_rot[:, parent]


def _solve_ik(poses, roots, offsets, joint: int, positions) -> None:
    """In place on N frames' poses (N, 22, 3, 3) with roots (N, 3): bring the joint toward positions
    (N, 3) by turning its IK_CHAIN nearest ancestors (the parent bends the limb to the target's
    distance, the ones above swing it onto it)."""
    chain = ancestors(joint)[:IK_CHAIN]
    if len(chain) >= 2:
        _bend(poses, roots, offsets, joint, positions)
    for a in chain[1:] if len(chain) >= 2 else chain:
        joints, global_rot = forward_kinematics(poses, roots, offsets)
        turn = swing(joints[:, joint] - joints[:, a], positions - joints[:, a])
        poses[:, a] = np.swapaxes(global_rot[:, PARENTS[a]], -1, -2) @ turn @ global_rot[:, a]


def place_ankle(poses, roots, offsets, ankle: int, positions, orientations) -> None:
    """In place on N frames' poses (N, 22, 3, 3) with roots (N, 3): two-bone leg IK (knee bent, hip
    swung) bringing the ankle to positions (N, 3) as far as the leg reaches, then the ankle's global
    rotation set to orientations (N, 3, 3), so the foot below it lies as asked whatever the leg did."""
    _solve_ik(poses, roots, offsets, ankle, positions)
    global_now = forward_kinematics(poses, roots, offsets)[1]
    poses[:, ankle] = np.swapaxes(global_now[:, PARENTS[ankle]], -1, -2) @ orientations


def _move_body(rotations, root, offsets, frames, shifts) -> None:
    """In place: translate the body by shifts (N, 3) at the N distinct frames with each ankle kept
    where it was by two-bone leg IK, as far as the leg reaches, and its global rotation kept so the
    foot stays flat (a body lowered bends its knees; one raised past straight legs leaves the ground)."""
    poses = rotations[frames]
    before, global_before = forward_kinematics(poses, root[frames], offsets)
    root[frames] += shifts
    for ankle in ANKLES:
        place_ankle(poses, root[frames], offsets, ankle, before[:, ankle], global_before[:, ankle])
    rotations[frames] = poses


def _faded(frame: int, fade: int, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """The frames within `fade` of `frame` and their linear weights (1 at the frame)."""
    span = np.arange(max(0, frame - fade), min(frames, frame + fade + 1))
    return span, 1.0 - np.abs(span - frame) / (fade + 1)


def _kept_apart(shift, root, apart, frame: int) -> np.ndarray:
    """The share of a body shift that keeps the pelvis xz at least apart[1][q, frame] from each
    apart[0][q, frame] (other persons' pelvis xz, (Q, T, 2)): the largest t in [0, 1] of t * shift
    that crosses none of those circles (none of it toward a pelvis it is already too close to)."""
    share = 1.0
    for other, low in zip(apart[0][:, frame], apart[1][:, frame]):
        gap, step = root[[0, 2]] - other, shift[[0, 2]]
        a, b, c = step @ step, 2 * gap @ step, gap @ gap - low * low
        if a < 1e-18 or low <= 0 or np.linalg.norm(gap + step) >= low:
            continue
        share = min(share, 0.0 if c <= 0 else max(0.0, (-b - np.sqrt(max(b * b - 4 * a * c, 0.0))) / (2 * a)))
    return share * shift


def reach_targets(fit: SkeletonFit, targets, passes: int = 4, apart=None) -> SkeletonFit:
    """The fit with every target (frame, joint, position) reached: the pelvis by moving the root, any
    other joint by IK over its IK_CHAIN nearest ancestors (_solve_ik) and, where that chain cannot
    reach, by moving the body the rest of the way with the feet kept planted (_move_body), except on
    frames whose pelvis has a target of its own.

    The sampler's explicit guidance brings the network's joints to the targets; a rigid skeleton cannot
    follow their frame-to-frame bone-length wobble, so the fit leaves a few centimetres, which this
    removes. Each correction fades out linearly over TARGET_FADE frames either side (BODY_FADE where
    the body moves; fewer where another target of the person is closer), so nothing pops; the passes
    settle targets that share bones.

    apart: (other pelvises xz (Q, T, 2), least distances (Q, T)): moving the body for a target brings
    the pelvis no closer to those than that (a contact's planned distance wins over reaching it).
    """
    rotations, root = fit.rotations.copy(), fit.root.copy()
    frames = len(root)
    targets = [(int(f), int(j), np.asarray(p, dtype=np.float64)) for f, j, p in targets]
    pinned = {f for f, j, _ in targets if j == 0}  # frames whose pelvis has a target: the body stays put
    for _ in range(passes):
        for frame, joint, position in targets:
            nearest = min([abs(frame - f) for f, _, _ in targets if f != frame], default=TARGET_FADE + 1)
            span, weights = _faded(frame, min(TARGET_FADE, nearest - 1), frames)
            if joint == 0:
                root[span] += weights[:, None] * (position - root[frame])
                continue
            pose = rotations[[frame]]  # a copy, the IK's batch of one frame
            _solve_ik(pose, root[[frame]], fit.offsets, joint, position[None])
            for a in ancestors(joint)[:IK_CHAIN]:
                change = matrix_to_axis_angle(pose[0, a] @ rotations[frame, a].T)
                rotations[span, a] = axis_angle_to_matrix(weights[:, None] * change) @ rotations[span, a]
            miss = position - forward_kinematics(rotations[frame], root[frame], fit.offsets)[0][joint]
            if frame not in pinned and np.linalg.norm(miss) > REACH_TOLERANCE:  # slower than a limb's turn
                body_span, body_weights = _faded(frame, min(BODY_FADE, nearest - 1), frames)
                shifts = body_weights[:, None] * miss
                if apart is not None:
                    shifts = np.array([_kept_apart(shift, root[f], apart, f) for f, shift in zip(body_span, shifts)])
                _move_body(rotations, root, fit.offsets, body_span, shifts)
    return SkeletonFit(offsets=fit.offsets, rotations=rotations, root=root)
