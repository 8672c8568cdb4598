"""Known frames: a sample whose first frames are given (a window that continues the one before it, as
in DoubleTake's handshake between windows), kept by replacement on each step's x0 prediction.

The replacement is weighted per frame: 1 puts the given frames in place of the prediction, 0 leaves the
prediction free, and weights between blend the two. With DDIM's deterministic step the next sample is
built from the replaced x0, so the noisy sample the model sees next carries the given frames and the
frames after them are made to follow; a weight that falls across the given frames crossfades into the
new motion, so that the sample's last x0 already holds the blend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def fade_out(frames: int) -> np.ndarray:
    """(frames,) weights falling from 1 at the first frame along half a cosine, toward 0 one frame past
    the last: the crossfade of an overlap."""
    return 0.5 * (1.0 + np.cos(np.pi * np.arange(frames) / max(frames, 1)))


@dataclass(frozen=True)
class KnownFrames:
    """values (B, T', D) normalised features of the first T' frames of a (B, T, D) sample, T' <= T, and
    weights (T',) in [0, 1]: how far each of those frames is replaced."""

    values: np.ndarray
    weights: np.ndarray

    def __post_init__(self):
        if self.values.shape[1] != len(self.weights):
            raise ValueError(f"known frames: {self.values.shape[1]} frames of values, {len(self.weights)} weights")

    def __call__(self, x0: np.ndarray) -> np.ndarray:
        """x0 (B, T, D) with its first frames blended toward the known ones."""
        frames = len(self.weights)
        weights = self.weights[None, :, None].astype(x0.dtype)
        out = x0.copy()
        out[:, :frames] = weights * self.values + (1 - weights) * x0[:, :frames]
        return out
