"""A generation request resolved: every default filled in and every quantity in the model's units, with
nothing of HTTP. The service resolves each API body into one once, before admission costs it
(service/schemas.py `resolve`); the evaluation and the tools build them directly. The engine turns one
into a Plan (service/engine.py), embedding its texts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field


@dataclass(frozen=True)
class SegmentRequest:
    """One stretch of the timeline: `frames` frames of these texts."""

    text: str  # the scene text
    frames: int
    person_texts: tuple[str, ...]  # one per person (the scene text where none was given)


@dataclass(frozen=True)
class TargetRequest:
    """Joint `joint` of `person` at `frame`: at `position` (metres) or on the `contact` (person, joint);
    `echo` is the target as the caller gave it, returned with its error."""

    person: int
    joint: int
    frame: int
    position: tuple[float, float, float] | None = None
    contact: tuple[int, int] | None = None
    echo: dict = field(default_factory=dict, compare=False)


@dataclass(frozen=True)
class GenerationRequest:
    segments: tuple[SegmentRequest, ...]  # in order; a single text is one segment
    persons: int
    seed: int
    steps: int
    guidance: float
    mode: str = "recursive"  # or "parallel"
    targets: tuple[TargetRequest, ...] = ()
    plan_contacts: bool = True  # the contacts of the bank texts the scene text grounds in
    plan_turns: bool = True  # and their turns
    plan_heights: bool = True  # and their pelvis heights
    loop: bool = False
    in_place: bool = False
    timeline: bool = False  # asked as segments: the response lists them as asked

    @property
    def frames(self) -> int:
        return sum(segment.frames for segment in self.segments)

    def identity(self) -> dict:
        """What names the motion: everything but the seed and the clip's shape (loop, in place), which the
        motion id adds where asked for, and the targets' echoes."""
        key = asdict(self)
        for name in ("seed", "loop", "in_place"):
            key.pop(name)
        for target in key["targets"]:
            target.pop("echo")
        return key
