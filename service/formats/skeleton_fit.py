"""Fit a rigid skeleton to generated joint positions (numpy only).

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
    NUM_JOINTS, PARENTS, STANDARD_OFFSETS, axis_angle_to_matrix, bone_lengths, forward_kinematics,
)

CHILDREN = tuple(tuple(c for c in range(NUM_JOINTS) if PARENTS[c] == j) for j in range(NUM_JOINTS))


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


def fit_skeleton(joints, rotation_hint=None) -> SkeletonFit:
    """joints (T, 22, 3) of one person -> a SkeletonFit whose forward kinematics reproduces them.

    rotation_hint: optional (T, 21, 3, 3) predicted local rotations of joints 1..21
    (features_to_rotations). They fix what positions cannot: the twist of single-child joints about
    their bone and the rotation of the leaves (head, wrists, feet); each is corrected by the minimal
    swing that aims its bone exactly. Without a hint twists are minimal and leaves are identity.
    Joints with several children (pelvis, spine3) take the best rigid fit of all their child bones.
    """
    joints = np.asarray(joints, dtype=np.float64)
    frames = len(joints)
    offsets = person_offsets(joints)
    hint = np.broadcast_to(np.eye(3), (frames, NUM_JOINTS, 3, 3)).copy()
    if rotation_hint is not None:
        hint[:, 1:] = rotation_hint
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
    local = global_rot.copy()
    for j in range(1, NUM_JOINTS):
        local[:, j] = np.swapaxes(global_rot[:, PARENTS[j]], -1, -2) @ global_rot[:, j]
    return SkeletonFit(offsets=offsets, rotations=local, root=joints[:, 0].copy())
