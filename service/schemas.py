"""The request and response of POST /v1/motions (pydantic v2).

Every rule of the request that needs nothing but the request is a validator here, so FastAPI answers a
422 that names the field before the engine sees it. The rules that depend on the served model and the
settings (max persons and steps, the clip length in frames) are `Limits.check`, which reports its
violations in the same shape. Models are strict: "3" is not a number, true is not an integer (2.0 is the
integer 2: JSON has one number type).
"""

from __future__ import annotations

import functools
import secrets
import sys
import unicodedata
from dataclasses import dataclass
from typing import Annotated, Literal, Protocol

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    StringConstraints,
    ValidationInfo,
    field_validator,
    model_validator,
)

from model.inference import MAX_SEED, MAX_TARGETS, SCENE_HALF_WIDTH, SCENE_HEIGHT
from model.request import GenerationRequest, SegmentRequest, TargetRequest
from model.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS

MAX_TEXT_CHARS = 500
MIN_DURATION, DEFAULT_DURATION = 0.5, 4.0
DEFAULT_MAX_DURATION = 60.0  # the max_duration setting's default: a whole request, in seconds
MIN_SEGMENT, MAX_SEGMENT = 1.0, 10.0  # seconds of one segment of a timeline
MAX_SEGMENTS = 100
MAX_GUIDANCE = 20.0
FORMATS = ("json", "glb", "bvh")

# Spaces, controls, format characters (the zero-width ones) and private-use characters (no font draws them);
# then the characters of other categories that draw nothing: the Hangul fillers, the braille blank, and the
# noncharacters (U+FDD0-U+FDEF and the last two of every plane).
INVISIBLE_CATEGORIES = ("Zs", "Zl", "Zp", "Cc", "Cf", "Co")
BLANK_CHARACTERS = frozenset(
    [
        0x115F,
        0x1160,
        0x3164,
        0xFFA0,
        0x2800,
        *range(0xFDD0, 0xFDF0),
        *(plane * 0x10000 + last for plane in range(17) for last in (0xFFFE, 0xFFFF)),
    ]
)


@functools.cache
def visible_text_pattern() -> str:
    """A regex that matches where a text has a visible character (the JSON schema's form of not_blank),
    built from this Python's Unicode tables; characters are literal, so it reads the same in any engine."""
    ranges, start = [], None
    for code in range(sys.maxunicode + 2):
        invisible = code <= sys.maxunicode and not visible(chr(code))
        if invisible and start is None:
            start = code
        elif not invisible and start is not None:
            ranges.append((start, code - 1))
            start = None

    def literal(code: int) -> str:
        char = chr(code)
        return "\\" + char if char in "\\]^-[" else char

    return "[^" + "".join(literal(a) if a == b else f"{literal(a)}-{literal(b)}" for a, b in ranges) + "]"


Text = Annotated[
    str,
    StringConstraints(min_length=1, max_length=MAX_TEXT_CHARS),
    Field(json_schema_extra=lambda schema: schema.update(pattern=visible_text_pattern())),
]
Finite = Annotated[float, Field(allow_inf_nan=False)]


def whole_number(value):
    """JSON has one number type: 2.0 is the integer 2 (as JSON Schema's "integer" says), 2.5 is not."""
    return int(value) if isinstance(value, float) and value.is_integer() else value


def integer(**bounds):
    """An integer (whole floats too) with bounds; the bounds come before the validator so that the JSON
    schema carries them."""
    return Annotated[int, Field(**bounds), BeforeValidator(whole_number)]


Integer = integer()
STRICT = ConfigDict(extra="forbid", strict=True)
Position = Annotated[
    list[Finite],
    Field(
        min_length=3,
        max_length=3,
        json_schema_extra={
            "prefixItems": [
                {"type": "number", "minimum": -SCENE_HALF_WIDTH, "maximum": SCENE_HALF_WIDTH},
                {"type": "number", "minimum": 0.0, "maximum": SCENE_HEIGHT},
                {"type": "number", "minimum": -SCENE_HALF_WIDTH, "maximum": SCENE_HALF_WIDTH},
            ]
        },
    ),
]


def visible(char: str) -> bool:
    """Not a space, a control, a format (the zero-width ones), private-use or blank character."""
    return unicodedata.category(char) not in INVISIBLE_CATEGORIES and ord(char) not in BLANK_CHARACTERS


def not_blank(text: str, field: str) -> str:
    if any(0xD800 <= ord(char) <= 0xDFFF for char in text):  # JSON's \ud800 escapes: no Unicode text
        raise ValueError(
            f"{field} has a lone surrogate (an unpaired \\ud800-\\udfff escape): it is not valid Unicode text"
        )
    if not any(map(visible, text)):
        raise ValueError(
            f"{field} must contain a visible character (not only spaces, control, zero-width, "
            "private-use or blank characters)"
        )
    return text


def in_scene(position: list[float], field: str = "position") -> list[float]:
    x, y, z = position
    if max(abs(x), abs(z)) > SCENE_HALF_WIDTH or not 0.0 <= y <= SCENE_HEIGHT:
        raise ValueError(
            f"{field} {position} is outside the scene: |x| and |z| at most {SCENE_HALF_WIDTH:g} m, "
            f"y from 0 (the floor) to {SCENE_HEIGHT:g} m"
        )
    return position


# Exactly one moment and one place, in JSON Schema (absent and null are the same).
ONE_MOMENT_AND_PLACE = {
    "allOf": [
        {
            "oneOf": [
                {"required": ["frame"], "properties": {"frame": {"type": "integer"}}},
                {"required": ["time"], "properties": {"time": {"type": "number"}}},
            ]
        },
        {
            "oneOf": [
                {"required": ["position"], "properties": {"position": {"type": "array"}}},
                {"required": ["contact"], "properties": {"contact": {"type": "object"}}},
            ]
        },
    ]
}


class JointRef(BaseModel):
    """One joint of one person."""

    model_config = STRICT

    person: Integer = Field(ge=0, description="0-based person index")
    joint: Integer | str = Field(
        description=f"joint name ({', '.join(JOINT_NAMES)}) or index 0..{NUM_JOINTS - 1}",
        json_schema_extra={
            "anyOf": [
                {"type": "integer", "minimum": 0, "maximum": NUM_JOINTS - 1},
                {"type": "string", "enum": list(JOINT_NAMES)},
            ]
        },
    )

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

    model_config = ConfigDict(**STRICT, json_schema_extra=ONE_MOMENT_AND_PLACE)

    frame: integer(ge=0) | None = Field(
        None, description="frame index, below the clip's frame count (duration x fps) (give frame or time, not both)"
    )
    time: Finite | None = Field(
        None,
        ge=0.0,
        description="seconds from the start (of the whole timeline), at most the "
        "duration (give frame or time, not both)",
    )
    position: Position | None = Field(
        None,
        description=f"[x, y, z] in metres, inside the scene: |x|, |z| <= {SCENE_HALF_WIDTH:g}, "
        f"0 <= y <= {SCENE_HEIGHT:g} (give position or contact, not both)",
    )
    contact: JointRef | None = Field(
        None,
        description="another person's joint that this joint meets at that moment, wherever it is "
        "(give position or contact, not both)",
    )

    @field_validator("position")
    @classmethod
    def position_in_scene(cls, position):
        return position if position is None else in_scene(position)

    @model_validator(mode="after")
    def exactly_one_moment_and_place(self):
        if (self.frame is None) == (self.time is None):
            raise ValueError("give exactly one of frame and time")
        if (self.position is None) == (self.contact is None):
            raise ValueError("give exactly one of position and contact")
        if self.contact is not None and self.contact.person == self.person:
            raise ValueError(
                f"contact.person is {self.person}, the target's own person: a contact is with another person"
            )
        return self


def person_texts_checked(texts: list[str] | None, persons: int | None, field: str) -> list[str] | None:
    if texts is None:
        return texts
    for i, text in enumerate(texts):
        not_blank(text, f"{field}[{i}]")
    if persons is not None and len(texts) != persons:
        raise ValueError(f"{field} has {len(texts)} entries: it must have exactly persons ({persons})")
    return texts


class Segment(BaseModel):
    """One stretch of a timeline: what the persons do for `duration` seconds."""

    model_config = STRICT

    text: Text = Field(description="the scene or interaction description of this stretch")
    duration: Finite = Field(ge=MIN_SEGMENT, le=MAX_SEGMENT, description="seconds")
    person_texts: list[Text] | None = Field(
        None, description="one description per person, exactly `persons` long; absent: each person uses `text`"
    )

    @field_validator("text")
    @classmethod
    def text_not_blank(cls, text):
        return not_blank(text, "text")


# Exactly one of text (with duration and person_texts) and segments, in JSON Schema (absent and null the same).
TEXT_OR_SEGMENTS = {
    "oneOf": [
        {"required": ["text"], "properties": {"text": {"type": "string"}, "segments": {"type": "null"}}},
        {
            "required": ["segments"],
            "not": {"required": ["duration"]},
            "properties": {"segments": {"type": "array"}, "text": {"type": "null"}, "person_texts": {"type": "null"}},
        },
    ]
}


RIG_ID_PATTERN = r"^[0-9a-f]{32}$"
RigId = Annotated[str, StringConstraints(pattern=RIG_ID_PATTERN)]
# Base64 (RFC 4648, padded): what POST /v1/rigs decodes.
BASE64_PATTERN = r"^(?:[A-Za-z0-9+/]{4})*(?:[A-Za-z0-9+/]{2}==|[A-Za-z0-9+/]{3}=)?$"
RigJointName = Annotated[str, StringConstraints(min_length=1, max_length=200)]


class RigUpload(BaseModel):
    """A humanoid rig: a GLB with a skin, or a BVH hierarchy."""

    model_config = STRICT

    format: Literal["glb", "bvh"] = Field(description="glb: a binary glTF with a skin; bvh: a BVH file")
    data: str = Field(
        min_length=1,
        pattern=BASE64_PATTERN,
        description=("the file, base64 (at most the server's max_rig_bytes before encoding)"),
    )
    joint_map: dict[Literal[JOINT_NAMES], RigJointName] | None = Field(
        None,
        max_length=NUM_JOINTS,
        description=(
            "{our joint: the rig's joint}, for names no known convention (Mixamo, Unreal UE4/UE5, VRM, SMPL) "
            "gives; it goes over the automatic mapping"
        ),
    )


class RigOut(BaseModel):
    id: str = Field(description="the content hash of the upload: the rig_id of motion requests")
    format: Literal["glb", "bvh"]
    convention: str = Field(description="how the joints were mapped: mixamo, ue, vrm, smpl, joint_map")
    joints: list[str] = Field(description="the rig's joints, parents first: the joint_names of its motions")
    parents: list[int] = Field(description="each joint's parent's index in joints, -1 for the root")
    mapped: dict[str, str] = Field(description="{our joint: the rig's joint} that takes its motion")
    unmapped: list[str] = Field(description="the rig's joints that keep their rest (fingers, twist bones, ends)")


# Our skeleton's Mixamo names or an uploaded rig, not both, in JSON Schema.
RIG_OR_RIG_ID = {
    "not": {"required": ["rig", "rig_id"], "properties": {"rig": {"const": "mixamo"}, "rig_id": {"type": "string"}}}
}


class MotionRequest(BaseModel):
    model_config = ConfigDict(**STRICT, json_schema_extra={**TEXT_OR_SEGMENTS, "allOf": [RIG_OR_RIG_ID]})

    text: Text | None = Field(None, description="the scene or interaction description (give text or segments)")
    persons: Integer = Field(1, ge=1, description="number of persons (at most the server's max_persons)")
    person_texts: list[Text] | None = Field(
        None, description="one description per person, exactly `persons` long; absent: each person uses `text`"
    )
    duration: Finite = Field(
        DEFAULT_DURATION,
        ge=MIN_DURATION,
        description=(
            "seconds, at most the server's max_duration (longer than the model's window: made in overlapping windows)"
        ),
    )
    segments: list[Segment] | None = Field(
        None,
        min_length=1,
        max_length=MAX_SEGMENTS,
        description=(
            "a timeline in place of text and duration: the segments play in order, each with its own texts; the "
            "whole lasts their durations' sum, at most the server's max_duration; a change of text is blended "
            "over the second before the segment starts"
        ),
    )
    seed: integer(ge=0, le=MAX_SEED) | None = Field(None, description="drawn (and returned) when absent")
    steps: integer(ge=1) | None = Field(None, description="sampler steps (default: the model's)")
    guidance: Finite | None = Field(
        None, ge=0.0, le=MAX_GUIDANCE, description="classifier-free guidance scale (default: the model's)"
    )
    targets: list[Target] = Field(default_factory=list, max_length=MAX_TARGETS)
    mode: Literal["recursive", "parallel"] = Field(
        "recursive",
        description="recursive: person k made after and given persons 0..k-1 (the paper's); "
        "parallel: all persons in one lockstep loop, each given the others' current estimates",
    )
    format: Literal["json", "glb", "bvh"] = "json"
    loop: bool = Field(
        False,
        description=(
            "the clip loops: its end is blended into its start, so that the frame after the last would be the "
            "first (the GLB's key at exactly the duration is the first pose); heading and travel go on as sampled"
        ),
    )
    rig: Literal["smpl", "mixamo"] = Field(
        "smpl",
        description=(
            "the skeleton's joint names in every format: smpl (the model's own: pelvis, left_hip, ...) or mixamo "
            "(mixamorig:Hips, mixamorig:LeftUpLeg, ...: Adobe Mixamo's names of the same 22 joints, same T-pose rest)"
        ),
    )
    in_place: bool = Field(
        False,
        description=(
            "the pelvis's horizontal travel is taken out (its sway kept), for engines that move the character "
            "themselves; false keeps the root motion"
        ),
    )
    contacts: Literal["auto", "none"] = Field(
        "auto",
        description=(
            "auto: the joints that touch in the training clips of the texts the scene text grounds in (a "
            "handshake's hands, a clap's) are made to meet, the persons kept as far apart as in those clips; "
            "none: no planned contacts. A request with targets plans none"
        ),
    )
    turns: Literal["auto", "none"] = Field(
        "auto",
        description=(
            "auto: where the training clips of the texts the scene text grounds in turn a person the same way (a "
            "quarter turn to the left, turning around, a spin), that person is turned as far, over the same share "
            "of their text's time; none: no planned turns. A request with targets, or a loop, plans none"
        ),
    )
    heights: Literal["auto", "none"] = Field(
        "auto",
        description=(
            "auto: where the training clips of the texts the scene text grounds in take a person's pelvis low "
            "(sitting, kneeling, lying, a crouch), that person's pelvis goes as low, over the same share of their "
            "text's time; none: no planned heights. A request with targets plans none"
        ),
    )
    # Not part of the motion's id (exclude): the same motion on another skeleton, as with rig.
    rig_id: RigId | None = Field(
        None,
        exclude=True,
        description=(
            "the id of a rig uploaded to POST /v1/rigs: the motion on that rig, in every format (JSON: its joints' "
            "names and world positions; GLB: its nodes, rotations from its rest; BVH: its hierarchy). Give rig or "
            "rig_id, not both"
        ),
    )

    @field_validator("text")
    @classmethod
    def text_not_blank(cls, text):
        return text if text is None else not_blank(text, "text")

    @field_validator("person_texts")
    @classmethod
    def one_text_per_person(cls, texts, info: ValidationInfo):
        return person_texts_checked(texts, info.data.get("persons"), "person_texts")

    @field_validator("segments")
    @classmethod
    def one_text_per_person_per_segment(cls, segments, info: ValidationInfo):
        for i, segment in enumerate(segments or []):
            person_texts_checked(segment.person_texts, info.data.get("persons"), f"segments[{i}].person_texts")
        return segments

    @model_validator(mode="after")
    def text_or_segments(self):
        if (self.text is None) == (self.segments is None):
            raise ValueError("give exactly one of text (with duration) and segments")
        if self.rig_id is not None and self.rig != "smpl":
            raise ValueError(
                f"rig is {self.rig!r} and rig_id is given: give rig (our skeleton's names) or rig_id "
                "(an uploaded rig), not both"
            )
        if self.segments is not None:  # absent and null are the same: a null person_texts is not given
            for field in ("duration", "person_texts"):
                if field in self.model_fields_set and getattr(self, field) is not None:
                    raise ValueError(f"{field} is given with segments: each segment has its own")
        return self

    @property
    def timeline(self) -> list[Segment]:
        """The request's segments; a text request is one segment of its text and duration."""
        return self.segments or [
            Segment.model_construct(text=self.text, duration=self.duration, person_texts=self.person_texts)
        ]

    @property
    def total_duration(self) -> float:
        return sum(segment.duration for segment in self.timeline)

    @field_validator("targets")
    @classmethod
    def targets_in_scene(cls, targets, info: ValidationInfo):
        persons, segments = info.data.get("persons"), info.data.get("segments")
        duration = sum(s.duration for s in segments) if segments else info.data.get("duration")
        for i, target in enumerate(targets):
            for field, ref in (("person", target), ("contact.person", target.contact)):
                if persons is not None and ref is not None and ref.person >= persons:
                    raise ValueError(
                        f"targets[{i}].{field} is {ref.person}, past the {persons} persons "
                        f"(0-based, at most {persons - 1})"
                    )
            if duration is not None and target.time is not None and target.time > duration:
                raise ValueError(f"targets[{i}].time is {target.time} s, past the duration ({duration} s)")
        return targets


def clip_frames(duration: float, fps: int) -> int:
    return max(1, round(duration * fps))


def segment_frames(request: MotionRequest, fps: int) -> list[int]:
    """The frames of each segment of the request's timeline; their sum is the clip's."""
    return [clip_frames(segment.duration, fps) for segment in request.timeline]


def target_frame(target: Target, fps: int, frames: int) -> int:
    return target.frame if target.frame is not None else min(round(target.time * fps), frames - 1)


class Defaults(Protocol):
    """What a request's defaults and limits come from: the served model (service.engine.Engine is one)."""

    fps: int
    max_frames: int
    default_steps: int
    default_guidance: float


def resolve(body: MotionRequest, defaults: Defaults) -> GenerationRequest:
    """The body in the model's units with every default filled in, once, before admission costs it:
    seconds as frames, joint names as indices, the model's steps and guidance where the body names none,
    and a seed drawn where it has none."""
    fps = defaults.fps
    frames = segment_frames(body, fps)
    segments = tuple(
        SegmentRequest(segment.text, count, tuple(segment.person_texts or [segment.text] * body.persons))
        for segment, count in zip(body.timeline, frames)
    )
    targets = tuple(
        TargetRequest(
            person=t.person,
            joint=t.joint_index,
            frame=target_frame(t, fps, sum(frames)),
            position=None if t.position is None else tuple(t.position),
            contact=None if t.contact is None else (t.contact.person, t.contact.joint_index),
            echo=t.model_dump(),
        )
        for t in body.targets
    )
    return GenerationRequest(
        segments=segments,
        persons=body.persons,
        seed=body.seed if body.seed is not None else secrets.randbelow(MAX_SEED + 1),
        steps=body.steps or defaults.default_steps,
        guidance=body.guidance if body.guidance is not None else defaults.default_guidance,
        mode=body.mode,
        targets=targets,
        plan_contacts=body.contacts != "none",
        plan_turns=body.turns != "none",
        plan_heights=body.heights != "none",
        loop=body.loop,
        in_place=body.in_place,
        timeline=body.segments is not None,
    )


@dataclass(frozen=True)
class Limits:
    """The rules that depend on the served model and the settings."""

    fps: int
    max_frames: int  # the model's window
    max_persons: int
    max_steps: int
    max_duration: float = DEFAULT_MAX_DURATION  # seconds of a whole request

    @classmethod
    def served(cls, model: Defaults, max_persons: int, max_steps: int, max_duration: float) -> Limits:
        """The limits of the served model (its frame rate and window) under the server's settings."""
        return cls(
            fps=model.fps,
            max_frames=model.max_frames,
            max_persons=max_persons,
            max_steps=max_steps,
            max_duration=max_duration,
        )

    def check(self, request: MotionRequest) -> list[dict]:
        """Violations as pydantic error dicts (type, loc, msg, input); empty if none."""
        errors = []

        def fail(loc: tuple, message: str, value) -> None:
            errors.append({"type": "limit", "loc": ("body", *loc), "msg": message, "input": value})

        if request.persons > self.max_persons:
            fail(
                ("persons",), f"persons must be at most {self.max_persons} (this server's max_persons)", request.persons
            )
        if request.steps is not None and request.steps > self.max_steps:
            fail(("steps",), f"steps must be at most {self.max_steps} (this server's max_steps)", request.steps)
        if request.segments is not None and request.total_duration > self.max_duration + 1e-9:
            fail(
                ("segments",),
                f"the segments last {request.total_duration:g} s in all: at most "
                f"{self.max_duration:g} s (this server's max_duration)",
                len(request.segments),
            )
        elif request.segments is None and request.duration > self.max_duration + 1e-9:
            fail(
                ("duration",),
                f"duration must be at most {self.max_duration:g} s (this server's max_duration)",
                request.duration,
            )
        frames = sum(segment_frames(request, self.fps))
        for i, target in enumerate(request.targets):
            if target.frame is not None and target.frame >= frames:
                fail(
                    ("targets", i, "frame"),
                    f"targets[{i}].frame is {target.frame}, past the clip's "
                    f"{frames} frames (0..{frames - 1} at {self.fps} fps)",
                    target.frame,
                )
        return errors


# ---------------------------------------------------------------- response (documents the JSON format)
class PersonOut(BaseModel):
    text: str
    grounded_in: list[str] = Field(
        description=(
            "the model's training texts this person's motion was conditioned on in place of the words (text "
            "grounding: the nearest ones, keeping sides, counts and directions); empty: the words themselves"
        )
    )
    joints: list[list[list[float]]] = Field(
        description=(
            "frames x 22 x 3, metres; on an uploaded rig (rig_id), frames x its joints x 3, their world positions"
        )
    )


class TargetOut(Target):
    joint_name: str
    resolved_frame: int = Field(description="the frame the target applies to")
    error: float = Field(
        description="distance of the generated joint from the target position (or from the contact joint), metres"
    )


class ContactOut(BaseModel):
    person: int = Field(description="the person whose joint was brought to the contact (the later of the two)")
    joint: str
    contact: dict = Field(description="{person, joint}: the joint it meets")
    frames: list[int] = Field(description="[first, last] frame of the planned contact")
    frame: int = Field(description="the frame of the contact where the joint comes closest to its planned point")
    error: float = Field(
        description=(
            "distance of the joint from its planned point at that frame, metres: the other joint, or for a hand on a "
            "torso that joint moved by the corpus's offset in the other person's body frame (the torso's front)"
        )
    )
    pelvis_distance: float = Field(description="horizontal distance of the two persons' pelvises at that frame, metres")
    planned_pelvis_distance: float | None = Field(
        description=("the pelvis distance of the training clips the contact was planned from; null within one person")
    )


class TurnOut(BaseModel):
    person: int
    frames: list[int] = Field(description="[first, last] frame of the planned turn: its text's segment")
    planned_degrees: float = Field(
        description="how far the training clips turn over those frames, degrees about +Y, positive to the left"
    )
    degrees: float = Field(description="how far the motion turns over those frames (its facing, hips and shoulders)")


class HeightOut(BaseModel):
    person: int
    frames: list[int] = Field(description="[first, last] frame of the planned heights: their text's segment")
    planned_lowest: float = Field(
        description="the lowest pelvis height of the training clips over those frames, a share of standing"
    )
    lowest: float = Field(description="the motion's lowest pelvis height over those frames, a share of standing")


class SegmentOut(BaseModel):
    start_frame: int
    frames: int
    texts: list[str] = Field(description="per person, the text of this segment")
    grounded_in: list[list[str]] = Field(description="per person, the training texts it was conditioned on")


class ChunkPerson(BaseModel):
    joints: list[list[list[float]]] = Field(description="frames x 22 x 3, metres")


class ChunkOut(BaseModel):
    """Frames of a motion made in windows, sent as soon as no later window changes them."""

    index: int = Field(description="0-based; chunks come in order, each where the one before ends")
    last: bool = Field(description="the chunk that ends the clip")
    first_frame: int
    frames: int
    persons: list[ChunkPerson] = Field(description="per person the joints of these frames, as the result has them")


class Timing(BaseModel):
    text_ms: float
    persons_ms: list[float]
    total_ms: float


class MotionResponse(BaseModel):
    id: str = Field(description="identifies the motion: the same request, seed and model give the same id")
    fps: int
    frames: int
    joint_names: list[str] = Field(description="our skeleton's joints (as `rig` names them), or the uploaded rig's")
    parents: list[int]
    rig_id: str | None = Field(None, description="the uploaded rig the motion is on, where the request named one")
    seed: int
    persons: list[PersonOut]
    targets: list[TargetOut]
    contacts: list[ContactOut] = Field(
        default_factory=list,
        description=("the contacts planned from the text (request option contacts), each measured on the motion"),
    )
    turns: list[TurnOut] = Field(
        default_factory=list,
        description="the turns planned from the text (request option turns), each measured on the motion",
    )
    heights: list[HeightOut] = Field(
        default_factory=list,
        description="the pelvis heights planned from the text (request option heights), each measured on the motion",
    )
    segments: list[SegmentOut] = Field(
        default_factory=list,
        description=("the timeline as made: one segment for a text request, each of the request's segments otherwise"),
    )
    timing: Timing


class JobStatus(BaseModel):
    id: str
    status: Literal["queued", "running", "done", "failed", "cancelled"]
    format: Literal["json", "glb", "bvh"]
    progress: dict = Field(
        description=(
            "queued: {position} (1 = next); running: {persons (being sampled, 0-based), persons_total, step, steps, "
            "window (0-based), windows, chunks (ready), fraction}; empty once it ended"
        )
    )
    chunks: int = Field(
        0,
        description=(
            "chunks ready at GET {url}/chunks/{index} (0-based): a motion made in several windows has them, about one "
            "a window"
        ),
    )
    url: str = Field(description="this status")
    expires_in: float | None = Field(description="seconds until the ended job is forgotten; null while it runs")
    result_url: str | None = Field(None, description="when done: the motion in the job's format")
    result: MotionResponse | None = Field(None, description="when done, for format json: the motion")
    error: dict | None = Field(None, description="when failed: {code, message}, the HTTP error its request got")


class ErrorField(BaseModel):
    field: str = Field(description="the offending field, e.g. targets[0].position; body for the whole body")
    rule: str = Field(description="the rule it breaks")
    type: str = Field(description="a machine-readable kind of error")


class ErrorDetail(BaseModel):
    code: int = Field(description="the HTTP status")
    message: str
    request_id: str = Field(description="also sent as X-Request-ID, and in the server's log lines")
    fields: list[ErrorField] | None = Field(None, description="on 400 and 422: every field and rule broken")


class ErrorBody(BaseModel):
    error: ErrorDetail
