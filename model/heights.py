"""Heights measured in motion: how low each person's pelvis goes over a clip, and when (numpy only: the
text-bank command measures the corpus, the service plans from the table).

A clip's height is its person's pelvis height above the floor as a share of their standing pelvis height
(a body of their size, model.skeleton.standing_pelvis_height), sampled at HEIGHT_FRACTIONS of the clip as
the median over the frames around each, so that it carries over to a request of another length and a
jump's flight or a stride's bob does not count. A person whose pelvis stays above LOW_SHARE of standing
throughout has no height: standing, walking and jumping keep the model's own.

Each text of the text bank gets the consensus of the heights of the corpus clips it stands for
(`height_consensus`): the persons at least MIN_SUPPORT of the clips take low, with the median share at
each fraction. Mirroring leaves heights as they are.

The service plans the heights of the bank texts a request's scene text grounds in (`plan_heights`), as
pelvis heights at planned frames that explicit guidance lowers and raises the body to
(model.diffusion.guidance.Lowering): the model on its own sits, kneels and crouches by too little, though
the grounded texts say how low.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from model.bank_tables import load_per_person, save_per_person
from model.skeleton import JOINT_INDEX, STANDARD_OFFSETS, standing_pelvis_height
from model.timeline import spaced_frames

HEIGHT_FRACTIONS = np.linspace(0.0, 1.0, 9)  # where in a clip its pelvis height is kept
LOW_SHARE = 0.8  # a person whose pelvis never comes below this share of standing kept their height
MIN_SUPPORT = 0.5  # the share of a text's clips (or a request's bank texts) that must take a person low
HEIGHT_SPACING = 0.25  # seconds between a planned height's frames
# Share of standing below a plan back at standing after its last low frame (a get-up's end) that raises the body
RISE_SLACK = 0.1
TABLE_COLUMNS = ("text", "person", *(f"share_{i}" for i in range(len(HEIGHT_FRACTIONS))))
_PELVIS = JOINT_INDEX["pelvis"]
_SPINE = [JOINT_INDEX[name] for name in ("pelvis", "spine1", "spine2", "spine3", "neck")]
_STANDARD_SPINE = float(np.linalg.norm(STANDARD_OFFSETS[_SPINE[1:]], axis=-1).sum())


def standing_height(joints: np.ndarray) -> float:
    """The standing pelvis height (m) of the body of joints (T, 22, 3), scaled by its spine's bones (pelvis
    to neck, their lengths added): a sit, a kneel or a lean bends them and leaves their lengths, and
    guidance moves them together (Heights), which leaves them too."""
    spine = np.linalg.norm(np.diff(joints[:, _SPINE], axis=1), axis=-1).sum(axis=1)
    return standing_pelvis_height(float(np.median(spine)) / _STANDARD_SPINE)


@dataclass(frozen=True)
class Height:
    """Person `person`'s pelvis is at `shares` of their standing pelvis height at HEIGHT_FRACTIONS of the
    clip; `support`: the share of clips that show it (1 for one clip)."""

    person: int
    shares: tuple[float, ...]
    support: float = 1.0

    def mirrored(self) -> Height:
        """A mirrored clip's: heights do not change sides."""
        return self


def measure_heights(joints: list[np.ndarray]) -> list[Height]:
    """The heights of one clip, persons' joints (T, 22, 3): each person's pelvis height over standing at
    HEIGHT_FRACTIONS (the median over the frames nearer that fraction than any other), for those whose
    pelvis comes below LOW_SHARE at one of them."""
    heights = []
    for person, person_joints in enumerate(joints):
        share = person_joints[:, _PELVIS, 1] / standing_height(person_joints)
        frames = np.arange(len(share)) / max(len(share) - 1, 1)
        half = 0.5 / (len(HEIGHT_FRACTIONS) - 1)
        shares = [float(np.median(share[np.abs(frames - f) <= half])) for f in HEIGHT_FRACTIONS]
        if min(shares) < LOW_SHARE:
            heights.append(Height(person, tuple(shares)))
    return heights


def height_consensus(
    clips: list[list[Height]], min_support: float = MIN_SUPPORT, nearest: bool = False
) -> list[Height]:
    """The heights of the persons the clips most often take low together (in a pair's clips of "one helps
    the other up" either may be the one on the floor, and the two are not both down), where at least
    `min_support` of the clips do, with their share as support: per person and fraction the median share
    of those clips, or with `nearest` the shares of the first of them (a request's bank texts come nearest
    first, and the nearest says when: a sit and a stand-up are not a crouch held throughout). On a tie, the
    persons of the earliest clip."""
    lows = [tuple(sorted(h.person for h in heights)) for heights in clips]
    counts = Counter(low for low in lows if low)  # in the order the clips first show them
    if not counts:
        return []
    persons = max(counts, key=counts.get)
    support = counts[persons] / len(clips)
    if support < min_support:
        return []
    alike = [h for heights, low in zip(clips, lows) if low == persons for h in heights]
    agreed = []
    for person in persons:
        shares = [h.shares for h in alike if h.person == person]
        chosen = shares[0] if nearest else np.median(shares, axis=0)
        agreed.append(Height(person, tuple(float(s) for s in chosen), support))
    return agreed


def save_heights(path, per_text: list[tuple[Height, ...]]) -> None:
    """The heights of a text bank's texts as the bundle's heights file (model.bank_tables), a row a height
    (TABLE_COLUMNS)."""
    save_per_person(path, "heights", per_text, "shares", TABLE_COLUMNS)


def load_heights(path, texts: int) -> list[tuple[Height, ...]]:
    """save_heights read back for a bank of `texts` texts; refuses a file written for another bank."""
    return load_per_person(path, "heights", TABLE_COLUMNS, texts, Height)


# ---------------------------------------------------------------- planning a request's heights
@dataclass(frozen=True)
class PlannedHeight:
    """Person `person`'s pelvis at `shares` of their standing pelvis height at each of `frames`."""

    person: int
    frames: tuple[int, ...]
    shares: tuple[float, ...]

    def moved(self, frames: int) -> PlannedHeight:
        """The same heights `frames` later (a segment's, placed in its timeline)."""
        return replace(self, frames=tuple(f + frames for f in self.frames))


def plan_heights(texts_heights: list[tuple[Height, ...]], persons: int, frames: int, fps: int) -> list[PlannedHeight]:
    """The heights of a request whose text grounds in bank texts with `texts_heights` (nearest first):
    their consensus (MIN_SUPPORT of the texts take the same persons low, as the nearest of them does), for the
    request's persons, every HEIGHT_SPACING from the first frame to the last."""
    picked = np.array(spaced_frames(0, frames - 1, HEIGHT_SPACING, fps))
    fractions = picked / max(frames - 1, 1)
    return [
        PlannedHeight(
            height.person,
            tuple(int(f) for f in picked),
            tuple(float(s) for s in np.interp(fractions, HEIGHT_FRACTIONS, height.shares)),
        )
        for height in height_consensus([list(h) for h in texts_heights], nearest=True)
        if height.person < persons and frames > 1
    ]


def height_outcome(height: PlannedHeight, joints: list[np.ndarray]) -> dict:
    """A planned height as the response lists it, measured on the persons' final joints (T, 22, 3): the
    lowest planned and the lowest made pelvis height over its frames (share of standing)."""
    person = joints[height.person]
    made = person[list(height.frames), _PELVIS, 1] / standing_height(person)
    return {
        "person": height.person,
        "frames": [height.frames[0], height.frames[-1]],
        "planned_lowest": round(min(height.shares), 3),
        "lowest": round(float(made.min()), 3),
    }
