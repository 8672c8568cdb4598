"""BVH captures of another skeleton -> SMPL-22 joints, rotations and 262-d features.

Steps: parse the file and run its own forward kinematics (channels per joint, Euler angles intrinsic in
the order listed); map its joints to SMPL-22 by name (CMU or Mixamo naming); find the length unit from
the skeleton's height; express each of our joints' global rotation as the global rotation of the BVH
joint that moves the corresponding bone, times a constant rest-alignment correction C_j (our rest
T-pose -> the BVH's rest pose); take local = parent_global^T @ global; resample to the model rate
(linear positions, slerp rotations); canonicalise all given files together (they share one world
frame, e.g. the two subjects of a CMU two-person capture) and build the features.

Parsed here rather than with bvhio: bvhio rebuilds every frame as per-joint Python objects (slow for
thousands of frames) and re-bases rest poses along +Y, while our FK needs the raw offsets and channel
angles as arrays; the tests check our FK against bvhio's world positions.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.features import canonicalize, motion_to_features
from model.data.loaders import (
    MODEL_FPS,
    Z_UP_TO_Y_UP,
    resample_positions,
    resample_rotations,
)
from model.skeleton import (
    BONES,
    JOINT_NAMES,
    MIRROR,
    NUM_JOINTS,
    PARENTS,
    STANDARD_OFFSETS,
    axis_angle_to_matrix,
    bone_lengths,
    rot_x,
    rot_y,
    rot_z,
)

_AXIS_ROTATIONS = {"X": rot_x, "Y": rot_y, "Z": rot_z}


# ---------------------------------------------------------------- parsing and the BVH's own FK
@dataclass
class Bvh:
    """A parsed file. End Sites are joints without channels, named "<parent>_end"."""

    names: list[str]
    parents: list[int]
    offsets: np.ndarray  # (J, 3)
    channels: list[list[str]]  # per joint, e.g. ["Zrotation", "Yrotation", "Xrotation"]
    motion: np.ndarray  # (F, total channels), angles in degrees
    frame_time: float

    @property
    def fps(self) -> float:
        """Frames per second; files store the frame time rounded (CMU: .0083333 for 1/120 s)."""
        rate = 1.0 / self.frame_time
        return float(round(rate)) if abs(rate - round(rate)) < 1e-3 * rate else rate


def parse_bvh(text: str) -> Bvh:
    hierarchy, motion = text.split("MOTION", 1)
    names, parents, offsets, channels = [], [], [], []
    stack: list[int] = []  # joints whose { } block is open
    tokens = iter(hierarchy.split())
    for token in tokens:
        if token in ("ROOT", "JOINT", "End"):
            name = next(tokens)
            names.append(f"{names[stack[-1]]}_end" if token == "End" else name)
            parents.append(stack[-1] if stack else -1)
            offsets.append(np.zeros(3))
            channels.append([])
        elif token == "{":
            stack.append(len(names) - 1)
        elif token == "}":
            stack.pop()
        elif token == "OFFSET":
            offsets[stack[-1]] = np.array([float(next(tokens)) for _ in range(3)])
        elif token == "CHANNELS":
            channels[stack[-1]] = [next(tokens) for _ in range(int(next(tokens)))]
    # MOTION: "Frames: N", "Frame Time: dt", then N rows of values.
    words = motion.split()
    frames, frame_time = int(words[1]), float(words[4])
    values = np.array(words[5:], dtype=np.float64).reshape(frames, sum(len(c) for c in channels))
    return Bvh(names, parents, np.array(offsets), channels, values, frame_time)


def read_bvh(path) -> Bvh:
    return parse_bvh(Path(path).read_text())


def bvh_forward_kinematics(bvh: Bvh, motion: np.ndarray | None = None):
    """World positions (F, J, 3) and global rotations (F, J, 3, 3) in the file's units and axes.
    Position channels replace the matching offset component (the usual convention: root only)."""
    motion = bvh.motion if motion is None else motion
    frames, joints = len(motion), len(bvh.names)
    positions = np.zeros((frames, joints, 3))
    rotations = np.zeros((frames, joints, 3, 3))
    column = 0
    for j, (parent, channels) in enumerate(zip(bvh.parents, bvh.channels)):
        translation = np.broadcast_to(bvh.offsets[j], (frames, 3)).copy()
        local = np.broadcast_to(np.eye(3), (frames, 3, 3))
        for channel in channels:
            axis, kind = channel[0].upper(), channel[1:].lower()
            if kind == "position":
                translation[:, "XYZ".index(axis)] = motion[:, column]
            else:  # intrinsic order as listed: R = R_first @ R_second @ R_third
                local = local @ _AXIS_ROTATIONS[axis](np.radians(motion[:, column]))
            column += 1
        if parent < 0:
            positions[:, j], rotations[:, j] = translation, local
        else:
            moved = np.einsum("fab,fb->fa", rotations[:, parent], translation)
            positions[:, j] = positions[:, parent] + moved
            rotations[:, j] = rotations[:, parent] @ local
    return positions, rotations


def rest_positions(bvh: Bvh) -> np.ndarray:
    """(J, 3) joint positions with every channel at zero: the skeleton's rest pose."""
    return bvh_forward_kinematics(bvh, np.zeros((1, bvh.motion.shape[1])))[0][0]


# ---------------------------------------------------------------- units
# Length units in use for BVH files, in metres; CMU's is 1/0.45 inch.
UNIT_CANDIDATES = {"m": 1.0, "cm": 0.01, "mm": 0.001, "inch": 0.0254, "cmu": 0.0254 / 0.45, "ft": 0.3048}
TYPICAL_STATURE = 1.7  # metres; any adult is within a factor 1.3 of it


def infer_unit_scale(rest: np.ndarray, up: int = 1) -> float:
    """Metres per file unit: the known unit under which the rest pose's height (end sites included)
    is most plausible for an adult. The candidates are a factor >= 2.2 apart, a factor the height of an
    adult never misses 1.7 m by, so the choice is unambiguous and the person's own height is kept."""
    extent = float(np.ptp(rest[:, up]))
    units = np.array(list(UNIT_CANDIDATES.values()))
    return float(units[np.argmin(np.abs(np.log(extent * units / TYPICAL_STATURE)))])


# ---------------------------------------------------------------- SMPL-22 mapping
@dataclass(frozen=True)
class Source:
    """Where a SMPL joint sits on the BVH skeleton: at `joint`, or `fraction` of the way along its
    bone towards its child `toward`. The bone from a SMPL joint to its children is moved by `joint`'s
    rotation (the child offset of a BVH joint turns with that joint), so `joint` also drives it."""

    joint: str
    toward: str | None = None
    fraction: float = 0.0


def _sided(table: dict[str, Source]) -> dict[str, Source]:
    """Add right_* entries from the left_* ones (Left -> Right, LHip -> RHip, ...)."""
    def swap(name):
        return None if name is None else name.replace("Left", "Right").replace("LHip", "RHip")
    rights = {k.replace("left_", "right_"): Source(swap(s.joint), swap(s.toward), s.fraction)
              for k, s in table.items() if k.startswith("left_")}
    return {name: {**table, **rights}[name] for name in JOINT_NAMES}


# CMU (31 joints): LHipJoint/LowerBack/Neck/LeftShoulder sit at zero offsets, the clavicle runs from
# Spine1 straight to the shoulder and the torso has one joint less than SMPL, so spine2 and the collars
# are points along CMU bones. spine3 is Neck rather than Spine1 (same place): Neck turns the neck bone,
# and the collars' local rotations then undo that turn, so only the short spine3->collar bones tilt.
CMU = _sided({
    "pelvis": Source("Hips"), "left_hip": Source("LeftUpLeg"), "spine1": Source("Spine"),
    "left_knee": Source("LeftLeg"), "spine2": Source("Spine", "Spine1", 0.5),
    "left_ankle": Source("LeftFoot"),
    "spine3": Source("Neck"), "left_foot": Source("LeftToeBase"), "neck": Source("Neck1"),
    "left_collar": Source("LeftShoulder", "LeftArm", 0.4), "head": Source("Head"),
    "left_shoulder": Source("LeftArm"), "left_elbow": Source("LeftForeArm"), "left_wrist": Source("LeftHand"),
})
# Mixamo and most game rigs: one joint per SMPL joint (names after an optional "mixamorig:" prefix).
MIXAMO = _sided({
    "pelvis": Source("Hips"), "left_hip": Source("LeftUpLeg"), "spine1": Source("Spine"),
    "left_knee": Source("LeftLeg"), "spine2": Source("Spine1"), "left_ankle": Source("LeftFoot"),
    "spine3": Source("Spine2"), "left_foot": Source("LeftToeBase"), "neck": Source("Neck"),
    "left_collar": Source("LeftShoulder"), "head": Source("Head"),
    "left_shoulder": Source("LeftArm"), "left_elbow": Source("LeftForeArm"), "left_wrist": Source("LeftHand"),
})
MAPPINGS = {"cmu": CMU, "mixamo": MIXAMO}


def _plain(name: str) -> str:
    return name.rsplit(":", 1)[-1].lower()


def choose_mapping(names: list[str]) -> dict[str, Source]:
    """The first mapping whose joint names all occur in the file (case and namespace ignored)."""
    present = {_plain(n) for n in names}
    for mapping in MAPPINGS.values():
        needed = {_plain(n) for s in mapping.values() for n in (s.joint, s.toward) if n}
        if needed <= present:
            return mapping
    raise ValueError(f"no known joint naming (CMU, Mixamo) fits this skeleton: {names}")


def _mapped(points: np.ndarray, index: dict[str, int], mapping: dict[str, Source]) -> np.ndarray:
    """(..., J, 3) BVH joint positions -> (..., 22, 3) SMPL joint positions."""
    out = []
    for name in JOINT_NAMES:
        source = mapping[name]
        p = points[..., index[_plain(source.joint)], :]
        if source.toward:
            p = p + source.fraction * (points[..., index[_plain(source.toward)], :] - p)
        out.append(p)
    return np.stack(out, axis=-2)


# ---------------------------------------------------------------- rest alignment
def _swing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Smallest rotation taking direction a onto direction b."""
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    axis = np.cross(a, b)
    angle = np.arctan2(np.linalg.norm(axis), np.dot(a, b))
    return axis_angle_to_matrix(axis / max(np.linalg.norm(axis), 1e-12) * angle)


def _frame(along: np.ndarray, across: np.ndarray) -> np.ndarray:
    """Orthonormal basis (columns): `across` made orthogonal to `along`, `along`, their cross product."""
    y = along / np.linalg.norm(along)
    x = across - np.dot(across, y) * y
    x = x / np.linalg.norm(x)
    return np.stack([x, y, np.cross(x, y)], axis=-1)


def rest_alignment(bvh_rest: np.ndarray) -> np.ndarray:
    """(22, 3, 3) C_j taking our rest bone directions from joint j onto the BVH rest pose's
    (bvh_rest: (22, 3) mapped SMPL joints in our axes), so that global_ours_j = global_bvh_j @ C_j.

    Branching joints (pelvis, spine3): the spine child's bone is matched exactly and the line between
    the left and right children fixes the turn about it (the side bones of two rest poses rarely agree:
    only one direction per joint can be exact). One child: the smallest extra turn beyond the parent's
    C that matches the bone, so twist follows the parent. A leaf copies its parent's C, so its local
    rotation is the BVH joint's own turn seen in our rest frame."""
    correction = np.empty((NUM_JOINTS, 3, 3))
    for j in range(NUM_JOINTS):  # parents come first
        children = [c for c in range(NUM_JOINTS) if PARENTS[c] == j]
        theirs = {c: bvh_rest[c] - bvh_rest[j] for c in children}
        if len(children) > 1:
            spine = next(c for c in children if MIRROR[c] == c)
            left = next(c for c in children if JOINT_NAMES[c].startswith("left_"))
            right = MIRROR[left]
            ours = STANDARD_OFFSETS
            correction[j] = (_frame(theirs[spine], theirs[left] - theirs[right])
                             @ _frame(ours[spine], ours[left] - ours[right]).T)
        elif children:
            parent = correction[PARENTS[j]]
            correction[j] = _swing(parent @ STANDARD_OFFSETS[children[0]], theirs[children[0]]) @ parent
        else:
            correction[j] = correction[PARENTS[j]]
    return correction


# ---------------------------------------------------------------- the importer
@dataclass
class BvhPerson:
    """One capture subject, in the canonical frame shared with the other files loaded alongside."""

    source: str
    joints: np.ndarray  # (T, 22, 3) metres
    rotations: np.ndarray  # (T, 22, 3, 3): joint 0 global, the others local, relative to our rest pose
    scale: float  # body size relative to the standard skeleton (least-squares fit of bone lengths)
    features: np.ndarray  # (T, 262) float32
    fps: float


def starts_with_rest_pose(positions: np.ndarray) -> bool:
    """True when frame 0 is a rest pose pasted in front of the motion (CMU's T-pose frame): the body
    jumps from frame 0 to frame 1 by far more than it ever moves between later frames."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=-1).max(-1)  # largest joint move per step
    return len(steps) > 2 and steps[0] > 5.0 * np.percentile(steps[1:], 99)


def body_scale(joints: np.ndarray) -> float:
    """Least-squares s with bone lengths ~ s * standard bone lengths."""
    measured = bone_lengths(joints).mean(0)
    standard = np.linalg.norm(STANDARD_OFFSETS[[c for _, c in BONES]], axis=-1)
    return float(measured @ standard / (standard @ standard))


def import_bvh(path, fps: float = MODEL_FPS, unit_scale: float | None = None,
               skip_first_frame: bool | None = None, up_axis: str = "y"):
    """One file -> world-frame (joints (T, 22, 3) metres, rotations (T, 22, 3, 3)) at `fps`.

    unit_scale: metres per file unit (None: inferred); skip_first_frame: drop frame 0 (None: when it
    is a pasted rest pose); up_axis: "y", or "z" for Z-up files.
    """
    bvh = read_bvh(path)
    axes, up = {"y": (np.eye(3), 1), "z": (Z_UP_TO_Y_UP, 2)}[up_axis.lower()]
    index = {_plain(n): i for i, n in enumerate(bvh.names)}
    mapping = choose_mapping(bvh.names)
    rest = rest_positions(bvh)
    unit = unit_scale or infer_unit_scale(rest, up)
    correction = rest_alignment(_mapped(rest @ axes.T, index, mapping))

    positions, rotations = bvh_forward_kinematics(bvh)
    joints = _mapped(positions @ axes.T * unit, index, mapping)
    if skip_first_frame is None:
        skip_first_frame = starts_with_rest_pose(joints)
    if skip_first_frame:
        joints, rotations = joints[1:], rotations[1:]
    drivers = [index[_plain(mapping[name].joint)] for name in JOINT_NAMES]
    global_rot = axes @ rotations[:, drivers] @ axes.T @ correction  # our global rotations
    local = global_rot.copy()
    local[:, 1:] = np.swapaxes(global_rot[:, list(PARENTS[1:])], -1, -2) @ global_rot[:, 1:]
    if bvh.fps != fps:
        joints = resample_positions(joints, bvh.fps, fps)
        local = resample_rotations(local, bvh.fps, fps)
    return joints, local


def load_bvh(paths, fps: float = MODEL_FPS, **options) -> list[BvhPerson]:
    """One or more BVH files sharing one world frame -> persons canonicalised together (person 1 at the
    origin facing +Z). Files of one capture are trimmed to the shortest. options: see import_bvh."""
    paths = [paths] if isinstance(paths, (str, Path)) else list(paths)
    motions = [import_bvh(p, fps, **options) for p in paths]
    frames = min(len(j) for j, _ in motions)
    canonical, _ = canonicalize([(j[:frames], r[:frames]) for j, r in motions])
    return [BvhPerson(Path(p).name, j, r, body_scale(j), motion_to_features(j, r, fps), fps)
            for p, (j, r) in zip(paths, canonical)]
