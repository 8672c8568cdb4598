"""The request and response of POST /v1/motions (pydantic v2).

Every rule of the request that needs nothing but the request is a validator here, so FastAPI answers a
422 that names the field before the engine sees it. The rules that depend on the served model and the
settings (max persons and steps, the clip length in frames) are `Limits.check`, which reports its
violations in the same shape. Models are strict: "3" is not a number, true is not an integer.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

from pydantic import (
    BaseModel, ConfigDict, Field, StringConstraints, ValidationInfo, field_validator, model_validator,
)

from model.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS

MAX_TEXT_CHARS = 500
MAX_TARGETS = 64
MIN_DURATION, MAX_DURATION, DEFAULT_DURATION = 0.5, 10.0, 4.0
MAX_GUIDANCE = 20.0
MAX_SEED = 2**32 - 1
FORMATS = ("json", "glb", "bvh")

Text = Annotated[str, StringConstraints(min_length=1, max_length=MAX_TEXT_CHARS)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
STRICT = ConfigDict(extra="forbid", strict=True)


def not_blank(text: str, field: str) -> str:
    if not text.strip():
        raise ValueError(f"{field} must contain a non-space character")
    return text


class JointRef(BaseModel):
    """One joint of one person."""

    model_config = STRICT

    person: int = Field(ge=0, description="0-based person index")
    joint: int | str = Field(description=f"joint name ({', '.join(JOINT_NAMES)}) or index 0..{NUM_JOINTS - 1}")

    @field_validator("joint")
    @classmethod
    def known_joint(cls, joint):
        if isinstance(joint, str) and joint not in JOINT_INDEX:
            raise ValueError(f"unknown joint name {joint!r}: one of {', '.join(JOINT_NAMES)}")
        if isinstance(joint, int) and not 0 <= joint < NUM_JOINTS:
            raise ValueError(f"joint index {joint} is out of range 0..{NUM_JOINTS - 1}")
        return joint

    @property
    def joint_index(self) -> int:
        return JOINT_INDEX[self.joint] if isinstance(self.joint, str) else self.joint


class Target(JointRef):
    """Where one joint of one person should be at one moment: at a position, or touching another
    person's joint (a contact: a handshake is two right wrists at the same frames)."""

    frame: int | None = Field(None, ge=0, description="frame index (give frame or time, not both)")
    time: Finite | None = Field(None, ge=0.0, description="seconds from the start (give frame or time, not both)")
    position: list[Finite] | None = Field(None, min_length=3, max_length=3,
                                          description="[x, y, z] in metres (give position or contact, not both)")
    contact: JointRef | None = Field(
        None, description="another person's joint that this joint meets at that moment, wherever it is "
                          "(give position or contact, not both)")

    @model_validator(mode="after")
    def exactly_one_moment_and_place(self):
        if (self.frame is None) == (self.time is None):
            raise ValueError("give exactly one of frame and time")
        if (self.position is None) == (self.contact is None):
            raise ValueError("give exactly one of position and contact")
        if self.contact is not None and self.contact.person == self.person:
            raise ValueError(f"contact.person is {self.person}, the target's own person: a contact is with "
                             "another person")
        return self


class MotionRequest(BaseModel):
    model_config = STRICT

    text: Text = Field(description="the scene or interaction description")
    persons: int = Field(1, ge=1, description="number of persons (at most the server's max_persons)")
    person_texts: list[Text] | None = Field(
        None, description="one description per person, exactly `persons` long; absent: each person uses `text`")
    duration: Finite = Field(DEFAULT_DURATION, ge=MIN_DURATION, le=MAX_DURATION, description="seconds")
    seed: int | None = Field(None, ge=0, le=MAX_SEED, description="drawn (and returned) when absent")
    steps: int | None = Field(None, ge=1, description="sampler steps (default: the model's)")
    guidance: Finite | None = Field(None, ge=0.0, le=MAX_GUIDANCE,
                                    description="classifier-free guidance scale (default: the model's)")
    targets: list[Target] = Field(default_factory=list, max_length=MAX_TARGETS)
    mode: Literal["recursive", "parallel"] = Field(
        "recursive", description="recursive: person k made after and given persons 0..k-1 (the paper's); "
                                 "parallel: all persons in one lockstep loop, each given the others' current estimates")
    format: Literal["json", "glb", "bvh"] = "json"

    @field_validator("text")
    @classmethod
    def text_not_blank(cls, text):
        return not_blank(text, "text")

    @field_validator("person_texts")
    @classmethod
    def one_text_per_person(cls, texts, info: ValidationInfo):
        if texts is None:
            return texts
        for i, text in enumerate(texts):
            not_blank(text, f"person_texts[{i}]")
        persons = info.data.get("persons")
        if persons is not None and len(texts) != persons:
            raise ValueError(f"person_texts has {len(texts)} entries: it must have exactly persons ({persons})")
        return texts

    @field_validator("targets")
    @classmethod
    def targets_in_scene(cls, targets, info: ValidationInfo):
        persons, duration = info.data.get("persons"), info.data.get("duration")
        for i, target in enumerate(targets):
            for field, ref in (("person", target), ("contact.person", target.contact)):
                if persons is not None and ref is not None and ref.person >= persons:
                    raise ValueError(f"targets[{i}].{field} is {ref.person}, past the {persons} persons "
                                     f"(0-based, at most {persons - 1})")
            if duration is not None and target.time is not None and target.time > duration:
                raise ValueError(f"targets[{i}].time is {target.time} s, past the duration ({duration} s)")
        return targets


def clip_frames(duration: float, fps: int) -> int:
    return max(1, round(duration * fps))


def target_frame(target: Target, fps: int, frames: int) -> int:
    return target.frame if target.frame is not None else min(round(target.time * fps), frames - 1)


@dataclass(frozen=True)
class Limits:
    """The rules that depend on the served model and the settings."""

    fps: int
    max_frames: int
    max_persons: int
    max_steps: int

    @property
    def max_duration(self) -> float:
        return min(MAX_DURATION, self.max_frames / self.fps)

    def check(self, request: MotionRequest) -> list[dict]:
        """Violations as pydantic error dicts (type, loc, msg, input); empty if none."""
        errors = []

        def fail(loc: tuple, message: str, value) -> None:
            errors.append({"type": "limit", "loc": ("body", *loc), "msg": message, "input": value})

        if request.persons > self.max_persons:
            fail(("persons",), f"persons must be at most {self.max_persons} (this server's max_persons)",
                 request.persons)
        if request.steps is not None and request.steps > self.max_steps:
            fail(("steps",), f"steps must be at most {self.max_steps} (this server's max_steps)", request.steps)
        if request.duration > self.max_duration + 1e-9:
            fail(("duration",), f"duration must be at most {self.max_duration:g} s for this model",
                 request.duration)
        frames = clip_frames(request.duration, self.fps)
        for i, target in enumerate(request.targets):
            if target.frame is not None and target.frame >= frames:
                fail(("targets", i, "frame"), f"targets[{i}].frame is {target.frame}, past the clip's "
                     f"{frames} frames (0..{frames - 1} at {self.fps} fps)", target.frame)
        return errors


# ---------------------------------------------------------------- response (documents the JSON format)
class PersonOut(BaseModel):
    text: str
    joints: list[list[list[float]]] = Field(description="frames x 22 x 3, metres")


class TargetOut(Target):
    joint_name: str
    resolved_frame: int = Field(description="the frame the target applies to")
    error: float = Field(description="distance of the generated joint from the target position (or from the "
                                     "contact joint), metres")


class Timing(BaseModel):
    text_ms: float
    persons_ms: list[float]
    total_ms: float


class MotionResponse(BaseModel):
    id: str = Field(description="identifies the motion: the same request, seed and model give the same id")
    fps: int
    frames: int
    joint_names: list[str]
    parents: list[int]
    seed: int
    persons: list[PersonOut]
    targets: list[TargetOut]
    timing: Timing
