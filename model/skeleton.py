"""SMPL-22 skeleton, rotation helpers and forward kinematics (numpy only).

Conventions (shared by corpus, loaders, model, service): metres, Y up, right-handed; a person in the
rest pose faces +Z, so their left is +X. Rotations are 3x3 matrices acting on column vectors.
Joint 0's rotation is the global root orientation; every other rotation is local (parent-relative).
"""

from __future__ import annotations

import numpy as np

JOINT_NAMES = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)
NUM_JOINTS = len(JOINT_NAMES)
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}
PARENTS = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19)
CHAINS = ((0, 2, 5, 8, 11), (0, 1, 4, 7, 10), (0, 3, 6, 9, 12, 15), (9, 14, 17, 19, 21), (9, 13, 16, 18, 20))
BONES = tuple((PARENTS[j], j) for j in range(1, NUM_JOINTS))  # 21 (parent, child) pairs
# The joints spatial control is trained and evaluated on most (OmniControl's hint joints); training hints
# the others now and then too, so that any joint can be asked for.
HINT_JOINTS = tuple(
    JOINT_INDEX[name] for name in ("pelvis", "left_foot", "right_foot", "head", "left_wrist", "right_wrist")
)
FOOT_JOINTS = (7, 10, 8, 11)  # left ankle, left foot, right ankle, right foot: the contact channels
# Index of each joint's mirror twin (left <-> right); centre joints map to themselves.
MIRROR = tuple(
    JOINT_INDEX[n.replace("left_", "right_")]
    if n.startswith("left_")
    else JOINT_INDEX[n.replace("right_", "left_")]
    if n.startswith("right_")
    else i
    for i, n in enumerate(JOINT_NAMES)
)

# Rest-pose (T-pose) offsets of each joint from its parent for a standard adult: pelvis 0.97 m above
# the floor, head joint at 1.56 m (top of the head about 1.70 m), arms straight out along +-X.
# Left-side offsets are the right side's with x negated, so mirroring is exact.
_HALF_OFFSETS = {
    "pelvis": (0.0, 0.0, 0.0),
    "left_hip": (0.06, -0.09, 0.0),
    "spine1": (0.0, 0.11, -0.01),
    "left_knee": (0.0, -0.40, 0.0),
    "spine2": (0.0, 0.13, 0.0),
    "left_ankle": (0.0, -0.40, -0.02),
    "spine3": (0.0, 0.05, 0.01),
    "left_foot": (0.0, -0.05, 0.12),
    "neck": (0.0, 0.21, -0.02),
    "left_collar": (0.08, 0.12, -0.01),
    "head": (0.0, 0.09, 0.05),
    "left_shoulder": (0.11, 0.04, -0.01),
    "left_elbow": (0.26, 0.0, 0.0),
    "left_wrist": (0.25, 0.0, 0.0),
}
STANDARD_OFFSETS = np.array(
    [
        _HALF_OFFSETS[n]
        if n in _HALF_OFFSETS
        else (-_HALF_OFFSETS[n.replace("right_", "left_")][0],) + _HALF_OFFSETS[n.replace("right_", "left_")][1:]
        for n in JOINT_NAMES
    ],
    dtype=np.float64,
)
ANKLE_HEIGHT = 0.08  # ankle joint above the floor with the foot flat, at scale 1


def rest_offsets(scale: float = 1.0) -> np.ndarray:
    """Bone offsets (22, 3) of a person `scale` times the standard adult's size."""
    return STANDARD_OFFSETS * float(scale)


def standing_pelvis_height(scale: float = 1.0) -> float:
    """Pelvis height above the floor in the rest pose with the feet flat."""
    legs = -(
        STANDARD_OFFSETS[JOINT_INDEX["left_hip"], 1]
        + STANDARD_OFFSETS[JOINT_INDEX["left_knee"], 1]
        + STANDARD_OFFSETS[JOINT_INDEX["left_ankle"], 1]
    )
    return float(scale * (legs + ANKLE_HEIGHT))


# ---------------------------------------------------------------- rotations
def rot_x(angle) -> np.ndarray:
    a = np.asarray(angle, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([o, z, z, z, c, -s, z, s, c], -1).reshape(a.shape + (3, 3))


def rot_y(angle) -> np.ndarray:
    a = np.asarray(angle, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, z, s, z, o, z, -s, z, c], -1).reshape(a.shape + (3, 3))


def rot_z(angle) -> np.ndarray:
    a = np.asarray(angle, dtype=np.float64)
    c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
    return np.stack([c, -s, z, s, c, z, z, z, o], -1).reshape(a.shape + (3, 3))


def axis_angle_to_matrix(axis_angle) -> np.ndarray:
    """Rodrigues' formula for (..., 3) rotation vectors."""
    v = np.asarray(axis_angle, dtype=np.float64)
    angle = np.linalg.norm(v, axis=-1, keepdims=True)
    axis = v / np.maximum(angle, 1e-12)
    x, y, z = axis[..., 0], axis[..., 1], axis[..., 2]
    zero = np.zeros_like(x)
    k = np.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(v.shape[:-1] + (3, 3))
    a = angle[..., None]
    return np.eye(3) + np.sin(a) * k + (1.0 - np.cos(a)) * (k @ k)


def matrix_to_axis_angle(matrix) -> np.ndarray:
    """Inverse of axis_angle_to_matrix, stable near 0 and pi."""
    m = np.asarray(matrix, dtype=np.float64)
    cos = np.clip((np.trace(m, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    angle = np.arccos(cos)
    w = np.stack([m[..., 2, 1] - m[..., 1, 2], m[..., 0, 2] - m[..., 2, 0], m[..., 1, 0] - m[..., 0, 1]], -1)
    sin = np.sin(angle)
    small = sin[..., None] > 1e-6
    axis_from_w = w / np.maximum(2.0 * sin[..., None], 1e-12)
    # Near pi the antisymmetric part vanishes: take the axis from the symmetric part instead.
    sym = (m + np.swapaxes(m, -1, -2)) / 2.0 - cos[..., None, None] * np.eye(3)
    col = np.argmax(np.abs(np.diagonal(sym, axis1=-2, axis2=-1)), -1)
    axis_from_sym = np.take_along_axis(sym, col[..., None, None].repeat(3, -1), -2)[..., 0, :]
    axis_from_sym = axis_from_sym / np.maximum(np.linalg.norm(axis_from_sym, axis=-1, keepdims=True), 1e-12)
    sign = np.sign(np.sum(axis_from_sym * w, -1, keepdims=True) + 1e-30)
    axis = np.where(small, axis_from_w, axis_from_sym * sign)
    return axis * angle[..., None]


def matrix_to_6d(matrix) -> np.ndarray:
    """First two columns, row by row: [R00, R01, R10, R11, R20, R21]."""
    m = np.asarray(matrix)
    return m[..., :, :2].reshape(m.shape[:-2] + (6,))


def sixd_to_matrix(sixd) -> np.ndarray:
    """Gram-Schmidt of the two stored columns; exact inverse of matrix_to_6d on rotation matrices."""
    d = np.asarray(sixd, dtype=np.float64).reshape(np.shape(sixd)[:-1] + (3, 2))
    a, b = d[..., 0], d[..., 1]
    c0 = a / np.maximum(np.linalg.norm(a, axis=-1, keepdims=True), 1e-12)
    b = b - np.sum(c0 * b, -1, keepdims=True) * c0
    c1 = b / np.maximum(np.linalg.norm(b, axis=-1, keepdims=True), 1e-12)
    c2 = np.cross(c0, c1)
    return np.stack([c0, c1, c2], -1)


def yaw_of_direction(direction) -> np.ndarray:
    """Heading angle about +Y of an xz direction, 0 for +Z (rot_y(yaw) maps +Z onto it)."""
    d = np.asarray(direction, dtype=np.float64)
    return np.arctan2(d[..., 0], d[..., 2])


# ---------------------------------------------------------------- kinematics
def forward_kinematics(rotations, root_position, offsets=STANDARD_OFFSETS):
    """Joint positions (..., 22, 3) and global rotations (..., 22, 3, 3).

    rotations: (..., 22, 3, 3), joint 0 global, the others local; root_position: (..., 3) pelvis.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    offsets = np.asarray(offsets, dtype=np.float64)
    global_rot = np.empty_like(rotations)
    positions = np.empty(rotations.shape[:-2] + (3,), dtype=np.float64)
    global_rot[..., 0, :, :] = rotations[..., 0, :, :]
    positions[..., 0, :] = root_position
    for j in range(1, NUM_JOINTS):
        p = PARENTS[j]
        global_rot[..., j, :, :] = global_rot[..., p, :, :] @ rotations[..., j, :, :]
        positions[..., j, :] = positions[..., p, :] + global_rot[..., p, :, :] @ offsets[j]
    return positions, global_rot


def bone_lengths(joints) -> np.ndarray:
    """(..., 21) lengths of the bones in BONES order."""
    j = np.asarray(joints)
    parents = [p for p, _ in BONES]
    children = [c for _, c in BONES]
    return np.linalg.norm(j[..., children, :] - j[..., parents, :], axis=-1)


def facing_direction(joints) -> np.ndarray:
    """Unit xz forward (..., 3) from the hips and shoulders: up x (right - left)."""
    j = np.asarray(joints, dtype=np.float64)
    across = (
        j[..., JOINT_INDEX["right_hip"], :]
        - j[..., JOINT_INDEX["left_hip"], :]
        + j[..., JOINT_INDEX["right_shoulder"], :]
        - j[..., JOINT_INDEX["left_shoulder"], :]
    )
    across[..., 1] = 0.0
    forward = np.cross(np.array([0.0, 1.0, 0.0]), across)
    return forward / np.maximum(np.linalg.norm(forward, axis=-1, keepdims=True), 1e-12)


def heading(joints) -> np.ndarray:
    """(..., T) a person's facing angle about +Y over their frames (yaw_of_direction of facing_direction;
    radians, 0 for +Z, rising as they turn left), unwrapped along the frames: a spin keeps counting."""
    return np.unwrap(yaw_of_direction(facing_direction(joints)), axis=-1)


def body_axes(joints) -> np.ndarray:
    """(..., 3, 3) a person's body frame from their joints (..., 22, 3): rows left, up and forward (their
    facing, facing_direction), world unit vectors."""
    forward = facing_direction(joints)
    up = np.broadcast_to(np.array([0.0, 1.0, 0.0]), forward.shape)
    return np.stack([np.cross(up, forward), up, forward], axis=-2)
