"""The unit every scene generator returns: one clip of 1..4 people in world coordinates, with text."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from model.skeleton import forward_kinematics, rest_offsets


@dataclass
class PersonMotion:
    """One person's motion: rotations (T, 22, 3, 3), joint 0 global and the rest local, and the pelvis
    position (T, 3) in metres, world frame (Y up, floor at y = 0)."""

    rotations: np.ndarray
    root: np.ndarray
    scale: float = 1.0

    @property
    def frames(self) -> int:
        return int(self.root.shape[0])

    def joints(self) -> np.ndarray:
        """(T, 22, 3) joint positions by forward kinematics with this person's bone lengths."""
        return forward_kinematics(self.rotations, self.root, rest_offsets(self.scale))[0]


@dataclass
class Clip:
    """A scene: the people, one scene (interaction) description and one description per person.

    `kind` names the generator (e.g. "walk", "shake_hands") for statistics and tests; `facts` holds
    the generator's choices (side, direction, repetitions...) so tests can check the text against them.
    """

    persons: list[PersonMotion]
    scene_text: str
    person_texts: list[str]
    kind: str
    fps: int
    facts: dict = field(default_factory=dict)

    def __post_init__(self):
        if len(self.person_texts) != len(self.persons):
            raise ValueError("one individual description per person is required")
        lengths = {p.frames for p in self.persons}
        if len(lengths) != 1:
            raise ValueError(f"all persons must have the same number of frames, got {sorted(lengths)}")
