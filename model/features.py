"""Per-person motion features (262 floats per frame), canonical frame, mirroring and normalisation.

Layout per frame: [0:66] joint positions, [66:132] displacement p[t+1] - p[t], [132:258] local 6D
rotations of joints 1..21 (matrix_to_6d layout), [258:262] foot contacts of FOOT_JOINTS. The root
orientation is not stored: it follows from the joint positions. numpy only (the service reuses it).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from model.skeleton import (
    ANKLE_HEIGHT,
    FOOT_JOINTS,
    JOINT_INDEX,
    MIRROR,
    NUM_JOINTS,
    STANDARD_OFFSETS,
    facing_direction,
    matrix_to_6d,
    rot_y,
    sixd_to_matrix,
    yaw_of_direction,
)

# Frame rate of the corpus and of the model (cheaper training on 2 CPU cores than 30 fps; see docs/corpus.md).
MODEL_FPS = 20
FEATURE_DIM = 262
POSITIONS = slice(0, 66)
DISPLACEMENTS = slice(66, 132)
ROTATIONS = slice(132, 258)
CONTACTS = slice(258, 262)

# The spec's contact rule is "squared per-frame displacement < 0.001" at 30 fps, i.e. a step under
# sqrt(0.001) m per 1/30 s. Expressed as a speed it no longer depends on the frame rate (we run at 20 fps).
CONTACT_SPEED = float(np.sqrt(0.001) * 30.0)  # ~0.95 m/s
CONTACT_HEIGHTS = np.array([0.12, 0.05, 0.12, 0.05])  # ankle, foot, ankle, foot (FOOT_JOINTS order)
# Height of the foot (toe-ball) joint above the floor when standing flat (0.03 m at scale 1): the
# estimated floor sits this far below the lowest joint, so canonical data keeps the corpus convention.
FOOT_CLEARANCE = float(ANKLE_HEIGHT + STANDARD_OFFSETS[JOINT_INDEX["left_foot"], 1])


def _displacements(joints: np.ndarray) -> np.ndarray:
    """p[t+1] - p[t]; the last frame repeats the previous step (constant velocity), zero for T = 1."""
    step = np.zeros_like(joints)
    step[:-1] = joints[1:] - joints[:-1]
    if len(joints) > 1:
        step[-1] = step[-2]
    return step


def foot_contacts(joints, fps: float) -> np.ndarray:
    """(T, 4) {0, 1}: FOOT_JOINTS slower than CONTACT_SPEED and below their CONTACT_HEIGHTS."""
    feet = np.asarray(joints, dtype=np.float64)[:, FOOT_JOINTS]
    speed = np.linalg.norm(_displacements(feet), axis=-1) * fps
    return ((speed < CONTACT_SPEED) & (feet[..., 1] < CONTACT_HEIGHTS)).astype(np.float64)


def motion_to_features(joints, rotations, fps: float) -> np.ndarray:
    """(T, 22, 3) joints and (T, 22, 3, 3) rotations (canonical frame) -> (T, 262) float32."""
    joints = np.asarray(joints, dtype=np.float64)
    frames = len(joints)
    return np.concatenate(
        [
            joints.reshape(frames, -1),
            _displacements(joints).reshape(frames, -1),
            matrix_to_6d(np.asarray(rotations)[:, 1:]).reshape(frames, -1),
            foot_contacts(joints, fps),
        ],
        axis=-1,
    ).astype(np.float32)


def features_to_joints(features):
    """(..., T, 262) -> (..., T, 22, 3) joint positions."""
    return features[..., POSITIONS].reshape(*features.shape[:-1], NUM_JOINTS, 3)


def features_to_rotations(features) -> np.ndarray:
    """(..., T, 262) -> (..., T, 21, 3, 3) local rotations of joints 1..21."""
    features = np.asarray(features)
    return sixd_to_matrix(features[..., ROTATIONS].reshape(*features.shape[:-1], NUM_JOINTS - 1, 6))


# ---------------------------------------------------------------- canonical frame
@dataclass(frozen=True)
class Transform:
    """Rigid map p -> rot_y(yaw) @ (p - offset): a translation, then a turn about +Y."""

    yaw: float
    offset: np.ndarray  # (3,)

    def points(self, points) -> np.ndarray:
        """Any (..., 3) positions (joints, pelvis trajectory)."""
        return (np.asarray(points, dtype=np.float64) - self.offset) @ rot_y(self.yaw).T

    def apply(self, joints, rotations=None):
        """(joints, rotations) in the new frame; only the global root rotation (joint 0) turns."""
        if rotations is not None:
            rotations = np.array(rotations, dtype=np.float64)
            rotations[..., 0, :, :] = rot_y(self.yaw) @ rotations[..., 0, :, :]
        return self.points(joints), rotations

    def inverse(self) -> Transform:
        """The map back: p -> rot_y(-yaw) @ p + offset, written in this class's form."""
        return Transform(yaw=-self.yaw, offset=-(rot_y(self.yaw) @ self.offset))


def canonicalize(persons, floor: float | None = None):
    """Put a scene into person 1's frame: one rigid transform for everybody, so placement is kept.

    persons: list of (joints (T, 22, 3), rotations (T, 22, 3, 3) or None). Afterwards the floor is at
    y = 0, person 1's first-frame pelvis is above the origin and faces +Z. The floor is common to the
    scene (unlike the spec's per-person floor, which would lift or drop people relative to each other,
    e.g. someone carried): `floor` if known (the corpus: 0), else FOOT_CLEARANCE under the lowest joint.
    Returns (list of (joints, rotations), Transform).
    """
    first = np.asarray(persons[0][0], dtype=np.float64)
    if floor is None:
        floor = min(float(np.min(np.asarray(j)[..., 1])) for j, _ in persons) - FOOT_CLEARANCE
    transform = first_frame_transform(first[0], floor)
    return [transform.apply(j, r) for j, r in persons], transform


def first_frame_transform(pose, floor: float = 0.0) -> Transform:
    """The map that puts this (22, 3) pose's pelvis above the origin, facing +Z, the floor at y = 0."""
    pose = np.asarray(pose, dtype=np.float64)
    return Transform(
        yaw=-float(yaw_of_direction(facing_direction(pose))), offset=np.array([pose[0, 0], floor, pose[0, 2]])
    )


def transform_features(features, transform: Transform) -> np.ndarray:
    """Raw (T, 262) features in another frame: positions move, displacements turn; local rotations
    and contacts do not depend on the frame."""
    features = np.array(features, dtype=np.float64)
    frames = len(features)
    features[:, POSITIONS] = transform.points(features_to_joints(features)).reshape(frames, -1)
    steps = features[:, DISPLACEMENTS].reshape(frames, NUM_JOINTS, 3)
    features[:, DISPLACEMENTS] = (steps @ rot_y(transform.yaw).T).reshape(frames, -1)
    return features.astype(np.float32)


def recanonicalize_features(persons: list[np.ndarray]) -> list[np.ndarray]:
    """Raw (T, 262) features of a scene's persons, turned into the canonical frame of their own first
    frame (person 1's), the floor kept: for windows cut from the middle of a canonical clip, so that
    every training window begins as a request's motion does."""
    transform = first_frame_transform(features_to_joints(persons[0][0]))
    return [transform_features(features, transform) for features in persons]


# ---------------------------------------------------------------- mirroring
_FLIP_X = np.diag([-1.0, 1.0, 1.0])


def mirror(joints, rotations=None):
    """Reflect x -> -x and swap left/right joints. Rotations become M R M (M = diag(-1, 1, 1)) of the
    twin joint: with the symmetric rest offsets, forward kinematics then gives the mirrored joints."""
    joints = np.asarray(joints, dtype=np.float64)[..., MIRROR, :] * np.array([-1.0, 1.0, 1.0])
    if rotations is not None:
        rotations = _FLIP_X @ np.asarray(rotations, dtype=np.float64)[..., MIRROR, :, :] @ _FLIP_X
    return joints, rotations


_SWAPS = {"left": "right", "right": "left", "clockwise": "counterclockwise"}
# Word start required ("bright", "upright" stay); "leftward(s)", "rightmost", "left-handed" swap.
# The counter/anti forms are matched whole, so "counterclockwise" never gains a second "counter".
_MIRROR_WORDS = re.compile(
    r"\b(?:(left|right)(?=(?:wards?|most|hand(?:ed)?|s)?\b)|((?:counter|anti)-?clockwise|clockwise)\b)", re.IGNORECASE
)


def _same_case(word: str, like: str) -> str:
    if like.isupper() and len(like) > 1:
        return word.upper()
    return word.capitalize() if like[0].isupper() else word


def mirror_text(text: str) -> str:
    """Swap left <-> right and clockwise <-> counterclockwise (also counter-clockwise, anticlockwise)."""

    def swap(match: re.Match) -> str:
        word = match.group(0)
        key = word.lower()
        return _same_case(_SWAPS.get(key, "clockwise"), word)  # counter-/anti- forms -> clockwise

    return _MIRROR_WORDS.sub(swap, text)


# ---------------------------------------------------------------- normalisation
# Lower bound of each dimension's std, so near-constant dims (a joint that never turns about some axis,
# a pelvis that hardly moves vertically) do not blow up to huge z on unseen data: 1 cm for positions,
# 1 mm per frame for displacements (2 cm/s at 20 fps, well under real motion's spread), 0.01 for 6D
# entries (about half a degree). Contacts get 0.5, the largest std a {0, 1} channel can have: every
# contact channel is scaled alike and |z| <= 2 whatever the contact rate.
STD_FLOOR = np.concatenate([np.full(66, 1e-2), np.full(66, 1e-3), np.full(126, 1e-2), np.full(4, 0.5)])


def compute_stats(features) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and floored std (262,) float32 of a stacked (..., 262) array or an iterable
    of (T, 262) arrays; accumulated in float64 one array at a time, so a large corpus need not be stacked."""
    arrays = [features] if isinstance(features, np.ndarray) else features
    count, total, total_sq = 0, np.zeros(FEATURE_DIM), np.zeros(FEATURE_DIM)
    for array in arrays:
        rows = np.asarray(array, dtype=np.float64).reshape(-1, FEATURE_DIM)
        count += len(rows)
        total += rows.sum(0)
        total_sq += np.square(rows).sum(0)
    mean = total / count
    std = np.sqrt(np.maximum(total_sq / count - np.square(mean), 0.0))
    return mean.astype(np.float32), np.maximum(std, STD_FLOOR).astype(np.float32)


def save_stats(path, mean, std) -> None:
    np.savez(path, mean=np.asarray(mean, dtype=np.float32), std=np.asarray(std, dtype=np.float32))


def load_stats(path) -> tuple[np.ndarray, np.ndarray]:
    with np.load(path) as stats:
        return stats["mean"], stats["std"]


def normalize(x, mean, std):
    return (x - mean) / std


def denormalize(z, mean, std):
    return z * std + mean
