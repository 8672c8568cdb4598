"""Timelines: a clip longer than the model's window, or several texts one after another, made in
overlapping windows (numpy only; model/inference.py's TimelineJob runs them).

A timeline is a list of segments, each a stretch of frames with its own texts. It is cut into windows
of at most the model's length, each conditioned on one segment's texts. Every window after the first
begins with `overlap` frames of the one before it: those frames are given to its sampler (known
frames, model.diffusion.inpainting), fading from kept to free across the overlap, so that the new
window continues the motion and a change of text is crossfaded there instead of cut. A segment longer
than one window is made in several, their new frames as even as the window length allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

OVERLAP_SECONDS = 1.0  # how much of the previous window each window continues


@dataclass(frozen=True)
class Segment:
    """A stretch of the timeline: `frames` frames conditioned, per person, on `vectors` (made of
    `texts`, grounded in `grounded_in`: as a Plan's fields of the same names)."""

    frames: int
    texts: list[str]
    vectors: list[np.ndarray]
    grounded_in: list[tuple[str, ...]]


@dataclass(frozen=True)
class Window:
    """Frames [start, stop) of the clip, made from `segment`'s texts; the first `overlap` of them were
    made by the window before and are given to this one."""

    start: int
    stop: int
    overlap: int
    segment: int

    @property
    def frames(self) -> int:
        return self.stop - self.start


def segment_starts(lengths: list[int]) -> list[int]:
    """The first frame of each segment of these lengths."""
    return [int(start) for start in np.cumsum([0, *lengths[:-1]])]


def layout(lengths: list[int], max_frames: int, overlap: int) -> list[Window]:
    """The windows of segments `lengths` frames long: each window's new frames lie in one segment, every
    window but the first starts `overlap` frames (at most as many as the window before made) before its
    new frames, and none is longer than `max_frames`. Where there is more than one window, the first has
    at most half of `max_frames`, so that the first chunk of a long motion is ready early."""
    if not 0 <= overlap < max_frames:
        raise ValueError(f"overlap {overlap} must be below the window's {max_frames} frames")
    one_window = len(lengths) == 1 and lengths[0] <= max_frames
    first_room = max_frames if one_window else max(overlap + 1, max_frames // 2)
    windows: list[Window] = []
    for segment, (first, length) in enumerate(zip(segment_starts(lengths), lengths)):
        made = 0
        while made < length:
            lead = 0 if not windows else min(overlap, windows[-1].frames)
            left = length - made
            if not windows:
                new = min(first_room, left)
            else:  # the rest of the segment in as few windows as fit, their new frames as even as can be
                new = min(max_frames - lead, math.ceil(left / math.ceil(left / (max_frames - overlap))))
            start = first + made
            windows.append(Window(start - lead, start + new, lead, segment))
            made += new
    return windows


def timeline_windows(lengths: list[int], max_frames: int, fps: int) -> list[Window]:
    """The windows a timeline of segments `lengths` frames long is made in at `fps`: `layout` with the
    overlap of OVERLAP_SECONDS (the service's cost estimate and the job lay them out alike)."""
    return layout(lengths, max_frames, round(OVERLAP_SECONDS * fps))


def spaced_frames(first: int, last: int, seconds: float, fps: float) -> list[int]:
    """The frames from `first` to `last` every `seconds` (at least one frame apart), `last` included: where
    a plan from the text (a contact's targets, a turn's headings, a height's pelvis) places its frames."""
    step = max(1, round(seconds * fps))
    return sorted({*range(first, last + 1, step), last})
