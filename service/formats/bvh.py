"""BVH export: one file per person (a zip of them for a scene), fitted to the joint positions.

Units are centimetres (1 BVH unit = 1 cm), what MotionBuilder, Maya and most retargeting tools assume;
axes are ours (Y up, the person faces +Z). The hierarchy uses our joint names; the root has
Xposition Yposition Zposition Zrotation Yrotation Xrotation channels, every other joint Zrotation
Yrotation Xrotation, i.e. local = Rz @ Ry @ Rx (intrinsic, in the order listed), angles in degrees.
"""

from __future__ import annotations

import io
import stat
import zipfile

import numpy as np

from model.kinematics import CHILDREN, fit_skeleton
from model.skeleton import JOINT_INDEX, JOINT_NAMES, STANDARD_OFFSETS

UNITS_PER_METRE = 100.0
UNIX = 3  # the zip format's code of the system whose file modes external_attr holds
# End Site offsets of the leaves for a standard adult (metres): top of the head, hand tips, toe tips.
END_SITES = {
    "head": (0.0, 0.14, 0.0),
    "left_wrist": (0.09, 0.0, 0.0),
    "right_wrist": (-0.09, 0.0, 0.0),
    "left_foot": (0.0, 0.0, 0.06),
    "right_foot": (0.0, 0.0, 0.06),
}


def matrix_to_euler_zyx(matrix) -> np.ndarray:
    """(..., 3, 3) -> (..., 3) angles (z, y, x) in radians with matrix = rot_z(z) @ rot_y(y) @ rot_x(x)."""
    m = np.asarray(matrix, dtype=np.float64)
    cos_y = np.hypot(m[..., 2, 1], m[..., 2, 2])
    y = np.arctan2(-m[..., 2, 0], cos_y)
    locked = cos_y < 1e-9  # y = +-90 degrees: only z - x (or z + x) is defined; put it all on z
    z = np.where(locked, np.arctan2(-m[..., 0, 1], m[..., 1, 1]), np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    x = np.where(locked, 0.0, np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    return np.stack([z, y, x], -1)


def hierarchy_lines(offsets, end_sites, joint_names, children=CHILDREN, root: int = 0) -> list[str]:
    """The HIERARCHY section's lines of the tree below `root` (children: per joint its children), the
    leaves ending in their end_sites."""
    lines = []

    def joint(j: int, depth: int) -> None:
        pad = "  " * depth
        keyword = "ROOT" if depth == 0 else "JOINT"
        channels = "6 Xposition Yposition Zposition" if depth == 0 else "3"
        lines.extend(
            [
                f"{pad}{keyword} {joint_names[j]}",
                f"{pad}{{",
                f"{pad}  OFFSET {_numbers(offsets[j])}",
                f"{pad}  CHANNELS {channels} Zrotation Yrotation Xrotation",
            ]
        )
        for child in children[j]:
            joint(child, depth + 1)
        if not children[j]:
            lines.extend([f"{pad}  End Site", f"{pad}  {{", f"{pad}    OFFSET {_numbers(end_sites[j])}", f"{pad}  }}"])
        lines.append(f"{pad}}}")

    joint(root, 0)
    return lines


def _numbers(values) -> str:
    return " ".join(f"{v:.4f}" for v in values)


def depth_first(j: int = 0, children=CHILDREN):
    """Joint indices in the order their channels appear in the file."""
    yield j
    for child in children[j]:
        yield from depth_first(child, children)


def write_bvh(joints, fps: float, rotation_hint=None, joint_names=JOINT_NAMES) -> str:
    """(T, 22, 3) joints of one person (metres) -> BVH text whose forward kinematics reproduces them.
    rotation_hint: optional (T, 21, 3, 3) predicted local rotations (see fit_skeleton); joint_names: the
    rig's names of the 22 joints (service/formats/rigs.py)."""
    fit = fit_skeleton(joints, rotation_hint)
    size = np.linalg.norm(fit.offsets, axis=-1).sum() / np.linalg.norm(STANDARD_OFFSETS, axis=-1).sum()
    end_sites = {JOINT_INDEX[name]: np.array(site) * size * UNITS_PER_METRE for name, site in END_SITES.items()}
    offsets = fit.offsets * UNITS_PER_METRE
    offsets[0] = 0.0  # the root's place is in its position channels
    # Unwrapped along time, so tools interpolating the angles never swing the long way round.
    angles = np.degrees(np.unwrap(matrix_to_euler_zyx(fit.rotations), axis=0))
    rows = np.concatenate([fit.root * UNITS_PER_METRE, angles[:, list(depth_first())].reshape(len(angles), -1)], -1)
    return bvh_document(hierarchy_lines(offsets, end_sites, joint_names), rows, fps)


def bvh_document(hierarchy: list[str], rows, fps: float) -> str:
    """The file: its hierarchy's lines, then one row of channel values a frame."""
    lines = ["HIERARCHY", *hierarchy, "MOTION", f"Frames: {len(rows)}", f"Frame Time: {1.0 / fps:.7f}"]
    lines += [_numbers(row) for row in rows]
    return "\n".join(lines) + "\n"


def write_bvh_zip(persons, fps: float, rotation_hints=None, names=None, joint_names=JOINT_NAMES) -> bytes:
    """A zip holding one BVH per person, named person_1.bvh, person_2.bvh, ... (or names[i] + .bvh)."""
    hints = list(rotation_hints or [None] * len(persons))
    return bvh_zip([write_bvh(joints, fps, hint, joint_names) for joints, hint in zip(persons, hints)], names)


def bvh_zip(texts: list[str], names=None) -> bytes:
    """A zip of BVH texts, one a person, named person_1.bvh, ... (or names[i] + .bvh)."""
    names = list(names or [f"person_{i + 1}" for i in range(len(texts))])
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        for text, name in zip(texts, names):
            # A fixed timestamp keeps the archive byte-identical for identical motion; the files unpack
            # as ordinary readable files (rw-r--r--), not the owner-only mode zipfile gives by default.
            info = zipfile.ZipInfo(f"{name}.bvh", date_time=(2024, 1, 1, 0, 0, 0))
            info.create_system, info.external_attr = UNIX, (stat.S_IFREG | 0o644) << 16
            archive.writestr(info, text, compress_type=zipfile.ZIP_DEFLATED)
    return buffer.getvalue()
