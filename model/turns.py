"""Turns measured in motion: how far each person's facing turns over a clip, and when (numpy only: the
text-bank command measures the corpus, the service plans from the table).

A clip's turn is its person's heading (model.skeleton.heading: about +Y, positive to the left) relative to
their first frame, sampled at TURN_FRACTIONS of the clip, so that it carries over to a request of another
length. A person who ends within MIN_TURN of where they started facing has no turn: a walk's sway, a glance
or a step aside is not one.

Each text of the text bank gets the consensus of the turns of the corpus clips it stands for
(`turn_consensus`): a person's turn where at least MIN_SUPPORT of the clips turn them the same way, with
the median heading at each fraction. A mirrored text gets the mirrored turns (the other way round).

The service plans the turns of the bank texts a request's scene text grounds in (`plan_turns`), as
headings at planned frames that explicit guidance turns the body to (model.diffusion.guidance.Facing):
the model on its own turns rarely, by too little or the wrong way, though the grounded texts say how far.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, replace

import numpy as np

from model.bank_tables import load_per_person, save_per_person
from model.skeleton import heading
from model.timeline import spaced_frames

TURN_FRACTIONS = np.linspace(0.0, 1.0, 9)  # where in a clip its heading is kept
MIN_TURN = np.radians(30.0)  # a person turned less than this from the first to the last frame did not turn
MIN_SUPPORT = 0.5  # the share of a text's clips (or a request's bank texts) that must turn a person alike
TURN_SPACING = 0.25  # seconds between a planned turn's headings
TURN_TOLERANCE = np.radians(15.0)  # either side of a planned heading, the body is left as the model made it
TABLE_COLUMNS = ("text", "person", *(f"heading_{i}" for i in range(len(TURN_FRACTIONS))))


@dataclass(frozen=True)
class Turn:
    """Person `person` faces `headings` (radians, positive to the left) at TURN_FRACTIONS of the clip,
    relative to their first frame; `support`: the share of clips that show it (1 for one clip)."""

    person: int
    headings: tuple[float, ...]
    support: float = 1.0

    @property
    def total(self) -> float:
        """The turn from the first to the last frame (radians)."""
        return self.headings[-1]

    def mirrored(self) -> Turn:
        """The same turn the other way round (a mirrored clip's)."""
        return Turn(self.person, tuple(-h for h in self.headings), self.support)


def measure_turns(joints: list[np.ndarray]) -> list[Turn]:
    """The turns of one clip, persons' joints (T, 22, 3): each person's heading at TURN_FRACTIONS, for
    those turned at least MIN_TURN at the end."""
    turns = []
    for person, person_joints in enumerate(joints):
        yaw = heading(person_joints)
        frames = np.arange(len(yaw)) / max(len(yaw) - 1, 1)
        headings = np.interp(TURN_FRACTIONS, frames, yaw - yaw[0])
        if abs(headings[-1]) >= MIN_TURN:
            turns.append(Turn(person, tuple(float(h) for h in headings)))
    return turns


def turn_consensus(clips: list[list[Turn]], min_support: float = MIN_SUPPORT, nearest: bool = False) -> list[Turn]:
    """Per person, the turn at least `min_support` of the clips show the same way, with their share as
    support: per fraction the median heading of the clips that turn them that way, or with `nearest` the
    headings of the first of them (a request's bank texts come nearest first, and the nearest says how
    far: a quarter turn and one well past it are not a turn of three eighths). Where both ways have the
    support (half the clips turn one way, half the other: turning around), the way more clips turn, then
    the way of the earliest clip."""
    if not clips:
        return []
    agreed = []
    for person in sorted({t.person for turns in clips for t in turns}):
        turns = [t for turns in clips for t in turns if t.person == person]
        counts = Counter(float(np.sign(t.total)) for t in turns)  # in the order the clips first show them
        side = max(counts, key=counts.get)
        alike = [t for t in turns if np.sign(t.total) == side]
        support = len(alike) / len(clips)
        if support >= min_support:
            headings = alike[0].headings if nearest else np.median([t.headings for t in alike], axis=0)
            agreed.append(Turn(person, tuple(float(h) for h in headings), support))
    return agreed


def save_turns(path, per_text: list[tuple[Turn, ...]]) -> None:
    """The turns of a text bank's texts as the bundle's turns file (model.bank_tables), a row a turn
    (TABLE_COLUMNS)."""
    save_per_person(path, "turns", per_text, "headings", TABLE_COLUMNS)


def load_turns(path, texts: int) -> list[tuple[Turn, ...]]:
    """save_turns read back for a bank of `texts` texts; refuses a file written for another bank."""
    return load_per_person(path, "turns", TABLE_COLUMNS, texts, Turn)


# ---------------------------------------------------------------- planning a request's turns
@dataclass(frozen=True)
class PlannedTurn:
    """Person `person` turned `headings` (radians, positive to the left) from their heading at frame
    `base` (the first of the text's segment) at each of `frames`."""

    person: int
    base: int
    frames: tuple[int, ...]
    headings: tuple[float, ...]

    @property
    def total(self) -> float:
        return self.headings[-1]

    def moved(self, frames: int) -> PlannedTurn:
        """The same turn `frames` later (a segment's, placed in its timeline)."""
        return replace(self, base=self.base + frames, frames=tuple(f + frames for f in self.frames))


def plan_turns(texts_turns: list[tuple[Turn, ...]], persons: int, frames: int, fps: int) -> list[PlannedTurn]:
    """The turns of a request whose text grounds in bank texts with `texts_turns` (nearest first): their
    consensus (MIN_SUPPORT of the texts turn a person the same way, as far as the nearest of them turns
    them), for the request's persons, as headings every TURN_SPACING from the first frame to the last. The
    first frame's heading is the base the others count from, planned not to turn: guidance smooths a turn
    over nearby frames, and the base must not turn along."""
    picked = np.array(spaced_frames(0, frames - 1, TURN_SPACING, fps))
    fractions = picked / max(frames - 1, 1)
    planned = []
    for turn in turn_consensus([list(t) for t in texts_turns], nearest=True):
        if turn.person < persons and frames > 1:
            headings = np.interp(fractions, TURN_FRACTIONS, turn.headings)
            planned.append(
                PlannedTurn(turn.person, 0, tuple(int(f) for f in picked), tuple(float(h) for h in headings))
            )
    return planned


def turn_outcome(turn: PlannedTurn, joints: list[np.ndarray]) -> dict:
    """A planned turn as the response lists it, measured on the persons' final joints (T, 22, 3): the
    planned and the made turn from its base frame to its last (degrees, positive to the left)."""
    yaw = heading(joints[turn.person])
    return {
        "person": turn.person,
        "frames": [turn.base, turn.frames[-1]],
        "planned_degrees": round(float(np.degrees(turn.total)), 2),
        "degrees": round(float(np.degrees(yaw[turn.frames[-1]] - yaw[turn.base])), 2),
    }
