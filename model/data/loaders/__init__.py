"""Real-data loaders (InterHuman-layout folders, BVH captures) and the helpers they share.

The loaders turn outside data into our 262-d features at the model frame rate:
    model.data.loaders.interhuman: iter_interhuman, load_clip, read_split (InterHuman layout, 492 or 262 columns)
    model.data.loaders.bvh:        load_bvh (any BVH skeleton with CMU or Mixamo joint names -> SMPL-22)
numpy only, like the rest of model/.
"""
from __future__ import annotations

import numpy as np

from model.features import MODEL_FPS  # noqa: F401  (the loaders resample to it)
from model.skeleton import axis_angle_to_matrix, matrix_to_axis_angle

# Z-up capture axes to ours (Y up): p' = Z_UP_TO_Y_UP @ p, i.e. (x, y, z) -> (x, z, -y).
Z_UP_TO_Y_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])


def resampled_frame_count(frames: int, source_fps: float, target_fps: float) -> int:
    """Frames at target_fps covering the same time span: the last sample at or before the last frame."""
    return int(np.floor((frames - 1) * target_fps / source_fps + 1e-9)) + 1


def _sample_points(frames: int, source_fps: float, target_fps: float):
    """Source frame pair (i0, i1) and blend weight w of each target frame."""
    times = np.arange(resampled_frame_count(frames, source_fps, target_fps)) * (source_fps / target_fps)
    i0 = np.minimum(np.floor(times + 1e-9).astype(int), frames - 1)
    i1 = np.minimum(i0 + 1, frames - 1)
    return i0, i1, np.clip(times - i0, 0.0, 1.0)


def resample_positions(positions, source_fps: float, target_fps: float) -> np.ndarray:
    """Linear interpolation over axis 0 of a (T, ..., 3) (or any (T, ...)) array."""
    x = np.asarray(positions, dtype=np.float64)
    i0, i1, w = _sample_points(len(x), source_fps, target_fps)
    w = w.reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - w) * x[i0] + w * x[i1]


def resample_rotations(rotations, source_fps: float, target_fps: float) -> np.ndarray:
    """Slerp over axis 0 of (T, ..., 3, 3) rotation matrices: R0 exp(w log(R0^T R1))."""
    r = np.asarray(rotations, dtype=np.float64)
    i0, i1, w = _sample_points(len(r), source_fps, target_fps)
    r0, r1 = r[i0], r[i1]
    relative = matrix_to_axis_angle(np.swapaxes(r0, -1, -2) @ r1)
    w = w.reshape((-1,) + (1,) * (relative.ndim - 1))
    return r0 @ axis_angle_to_matrix(w * relative)
