"""One inference path, shared by the service and the evaluation: a request's persons as sampling jobs
over a denoiser (numpy only: no onnxruntime, torch or HTTP here).

A Plan is a validated request in the model's units (frames, joint indices, embedded texts, a drawn
seed). A Job turns it into one sampling task per person, in order: person 0 from the generation module,
person k from the interaction module conditioned on the finished persons 0..k-1 (their normalised x0,
any number of them). Person 0 is then moved rigidly to start at the origin facing +Z (the API's
convention, which the model only approximates) unless the request has targets for them: then the
targets place them. The network's joints are then fitted with a rigid skeleton (their bone lengths
wobble a little), its feet planted where the model's own contact channels say (model/foot_locking.py)
and the targets reached exactly on it, so every output format carries the same motion. A guided
model call runs the conditional and the unconditional (zero text) half of classifier-free guidance
as one batch of 2; a step outside the guidance interval runs the conditional row alone.
Partner guidance (`partner_guided`, the bundle's choice) does the same for the other persons: the
interaction module's prediction is extrapolated from the generation module's of the person alone, at
the timesteps of its own intervals.
Explicit guidance (model.diffusion SpatialGuidance) pulls the person toward their targets and, for
k >= 1, keeps their pelvis apart from the earlier persons'; it also holds what the plan took from the
corpus clips of the texts the request grounds in: contacts (model/contacts.py), turns (model/turns.py) and
pelvis heights (model/heights.py).

Jobs never call a model themselves: `next_calls()` says what they need and `advance(outputs)` takes
the answers, so a batcher can hold many jobs and run their calls together on any Denoiser (the
service's onnxruntime sessions; `generate` is the loop with one caller).

Deterministic: person k draws its noise from default_rng([seed, k]) and nothing else is random, so the
same plan gives the same motion.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Protocol

import numpy as np

from model.clip_shaping import closing_pose, in_place, shaped
from model.contacts import HELD_RADIUS, NO_OFFSET, PlannedContact, contact_outcome, contact_point
from model.diffusion import (
    KnownFrames,
    SamplingTask,
    Solver,
    SpatialGuidance,
    classifier_free_guidance,
    fade_out,
    joint_positions,
    nearest_within,
)
from model.features import (
    CONTACTS,
    POSITIONS,
    Transform,
    denormalize,
    features_to_joints,
    features_to_rotations,
    first_frame_transform,
    normalize,
    transform_features,
)
from model.foot_locking import BLEND as LOCK_BLEND
from model.foot_locking import CONTACT_THRESHOLD, lock_feet, settled_before
from model.heights import LOW_SHARE, RISE_SLACK, PlannedHeight, height_outcome
from model.kinematics import BODY_FADE, SkeletonFit, fit_skeleton, reach_targets
from model.skeleton import JOINT_INDEX, JOINT_NAMES, NUM_JOINTS
from model.timeline import Segment, Window, segment_starts, timeline_windows
from model.turns import TURN_TOLERANCE, PlannedTurn, turn_outcome

OUTPUT_DECIMALS = 5  # joints are returned to 0.01 mm: every format encodes these same numbers
# What a plan may hold (the API states the same limits): seeds of numpy's generator, the targets of one
# request, and the scene a target may lie in, metres (person 0 starts at the origin, the floor is y = 0).
MAX_SEED = 2**32 - 1
MAX_TARGETS = 64
SCENE_HALF_WIDTH, SCENE_HEIGHT = 100.0, 3.0
GENERATION_MODULE, INTERACTION_MODULE = "generation", "interaction"


@dataclass(frozen=True)
class ModelCall:
    """One denoiser call of one person for `module`: a batch of 2 rows (conditional, unconditional), or
    the conditional row alone where the step is not guided."""

    module: str
    feeds: dict[str, np.ndarray]

    @property
    def frames(self) -> int:
        return self.feeds["valid"].shape[1]

    @property
    def batch_key(self) -> tuple[str, int, int]:
        """Calls with the same key run as one batch: the same module, number of conditioning persons and
        frames. Frames padded to a longer call's would change the rounding of the row's result, which
        explicit guidance can amplify into another motion; at equal frames a row comes out of any batch
        bit for bit as it does alone."""
        return self.module, len(self.feeds["cond"][0]) if "cond" in self.feeds else 0, self.frames

    @property
    def rows(self) -> int:
        return len(self.feeds["valid"])

    def with_step(self, x_t: np.ndarray, t: np.ndarray, guided: bool = True) -> ModelCall:
        """This person's call at one step (the feeds hold both rows): both, or the conditional one alone."""
        if guided:
            return ModelCall(
                self.module, {**self.feeds, "x_t": np.concatenate([x_t, x_t]), "t": np.concatenate([t, t])}
            )
        return ModelCall(self.module, {**{name: array[:1] for name, array in self.feeds.items()}, "x_t": x_t, "t": t})


class Denoiser(Protocol):
    def run(self, calls: list[ModelCall]) -> list:
        """Each call's (x0_cond, x0_uncond), or x0_cond of a 1-row call, in the order of the calls."""


# The generation module's inputs: an interaction call's without the other persons and the hints.
GENERATION_INPUTS = ("x_t", "t", "text", "valid")


Intervals = tuple[tuple[int, int], ...]


def partner_guided_at(t: int, scale: float, intervals: Intervals | None) -> bool:
    """Whether partner guidance runs at timestep t: a scale above 1, and t in one of the intervals
    (low, high), both ends included (None: every step)."""
    return scale != 1.0 and (intervals is None or any(low <= t <= high for low, high in intervals))


def partner_guided(
    run: Callable[[list[ModelCall]], list],
    calls: list[ModelCall],
    scale: float,
    intervals: Intervals | None = None,
) -> list:
    """`run(calls)` (a Denoiser's run) with the interaction module's predictions extrapolated away from
    the generation module's prediction of the same person alone, by `scale`: classifier-free guidance on
    the other persons, as the text's is on the text (the interaction module is the frozen generation
    module plus its control branch, so the generation module is the interaction module without the
    others). 1 is the interaction module as trained; above it, what the others change (where to stand,
    where a hand goes) is made stronger. Only calls at timesteps in `intervals` are guided (None: every
    one): where the persons stand is settled in the first, noisiest steps and where the hands meet in the
    last, so a few steps at each end buy most of it. Each guided interaction call adds a generation call
    on the same rows, run in the same batch as every other call."""
    partnered = [
        i
        for i, call in enumerate(calls)
        if call.module == INTERACTION_MODULE and partner_guided_at(int(call.feeds["t"][0]), scale, intervals)
    ]
    if not partnered:
        return run(calls)
    alone = [
        ModelCall(GENERATION_MODULE, {name: calls[i].feeds[name] for name in GENERATION_INPUTS}) for i in partnered
    ]
    outputs = run(calls + alone)
    results = outputs[: len(calls)]
    for i, without in zip(partnered, outputs[len(calls) :]):
        guided = [
            classifier_free_guidance(x0, x0_alone, scale) for x0, x0_alone in zip(as_rows(results[i]), as_rows(without))
        ]
        results[i] = tuple(guided) if isinstance(results[i], tuple) else guided[0]
    return results


def as_rows(output) -> tuple:
    """A Denoiser's output of one call as a tuple of its rows' predictions."""
    return output if isinstance(output, tuple) else (output,)


@dataclass(frozen=True)
class PlannedTarget:
    """One target of the request: joint `joint` of `person` at `frame`, at `position` (metres) or on the
    `contact` (person, joint); `echo` is the target as the request gave it, returned with its error."""

    person: int
    joint: int
    frame: int
    position: list[float] | None
    contact: tuple[int, int] | None
    echo: dict


@dataclass(frozen=True)
class Plan:
    """A validated request in the model's units; `text_ms` is the time its text embedding took."""

    motion_id: str
    seed: int
    persons: int
    frames: int
    steps: int
    guidance_scale: float
    mode: str  # "recursive" or "parallel"
    texts: list[str]  # per person, the individual text (the scene text where none was given)
    vectors: list[np.ndarray]  # per person, the text conditioning
    grounded_in: list[tuple[str, ...]]  # per person, the training texts it was taken from (none: the words)
    targets: tuple[PlannedTarget, ...]
    text_ms: float
    loop: bool = False  # the clip's end leads back into its start (model/clip_shaping.py)
    in_place: bool = False  # the pelvis's horizontal travel taken out
    contacts: tuple[PlannedContact, ...] = ()  # planned from the text (model/contacts.py): targets and bands
    turns: tuple[PlannedTurn, ...] = ()  # planned from the text (model/turns.py): headings
    heights: tuple[PlannedHeight, ...] = ()  # planned from the text (model/heights.py): pelvis heights
    # A timeline (model/timeline.py): its segments in order, their frames adding up to `frames`; texts,
    # vectors and grounded_in above are the first segment's. Empty: one segment of those.
    segments: tuple[Segment, ...] = ()
    max_window: int = 0  # the model's longest window in frames; a longer plan is made in windows


@dataclass
class Motion:
    """What a job made of a plan; the service encodes it as JSON, GLB or BVH."""

    id: str
    seed: int
    fps: int
    texts: list[str]
    grounded_in: list[tuple[str, ...]]
    joints: list[np.ndarray]  # per person (frames, 22, 3) float64 metres, a rigid skeleton's
    rotations: list[np.ndarray]  # per person (frames, 21, 3, 3) its local rotations (GLB/BVH twists)
    targets: list[dict]  # the request's targets with joint_name, resolved_frame and error (m)
    timing: dict
    closing: list[tuple[np.ndarray, np.ndarray]]  # per person the pose at the clip's end instant: joints
    # (22, 3) and local rotations (21, 3, 3); the GLB's last key
    contacts: list[dict] = field(default_factory=list)  # the plan's contacts, each with its error and distance (m)
    turns: list[dict] = field(default_factory=list)  # the plan's turns, each with the turn made (degrees)
    heights: list[dict] = field(default_factory=list)  # the plan's heights, each with the lowest made
    segments: list[dict] = field(default_factory=list)  # the timeline: per segment its first frame, frames, texts

    @property
    def frames(self) -> int:
        return len(self.joints[0])


@dataclass
class Pipeline:
    """The model side of generation, whatever runs the denoisers: the feature statistics, the solver
    and the rules that make one person's model inputs and explicit guidance."""

    mean: np.ndarray  # (262,) float32 feature statistics
    std: np.ndarray
    fps: int
    feature_dim: int
    solver: Solver  # shared by every task: each keeps its own run's state
    hinted: bool  # the interaction module takes the targets as hints (trained on them)
    separation: bool = True  # keep later persons' pelvises off the earlier ones'
    foot_locking: bool = True  # plant the feet where the model's contact channels say (model/foot_locking.py)
    guidance_interval: tuple[int, int] | None = None  # timesteps of classifier-free guidance (None: all)

    def transformed(self, z: np.ndarray, transform: Transform) -> np.ndarray:
        """Normalised features (T, 262) under a rigid transform of the scene."""
        features = denormalize(z, self.mean, self.std).astype(np.float64)
        return normalize(transform_features(features, transform), self.mean, self.std).astype(np.float32)

    @staticmethod
    def target_arrays(targets: list[tuple], frames: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(positions (1, T, 22, 3), mask (1, T, 22)) of one person's (frame, joint, position) targets, or
        None without any."""
        if not targets:
            return None
        positions, mask = np.zeros((1, frames, NUM_JOINTS, 3), np.float32), np.zeros((1, frames, NUM_JOINTS), bool)
        for frame, joint, position in targets:
            positions[0, frame, joint], mask[0, frame, joint] = position, True
        return positions, mask

    @staticmethod
    def turn_arrays(turns: list[PlannedTurn], frames: int) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
        """(headings (1, T), mask (1, T), base frames (1, T)) of one person's planned turns, or None
        without any."""
        if not turns:
            return None
        headings, mask, bases = np.zeros((1, frames)), np.zeros((1, frames), bool), np.zeros((1, frames), int)
        for turn in turns:
            headings[0, list(turn.frames)], mask[0, list(turn.frames)], bases[0, list(turn.frames)] = (
                turn.headings,
                True,
                turn.base,
            )
        return headings, mask, bases

    @staticmethod
    def height_arrays(heights: list[PlannedHeight], frames: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(shares (1, T), mask (1, T)) of one person's planned heights, or None without any."""
        if not heights:
            return None
        shares, mask = np.zeros((1, frames)), np.zeros((1, frames), bool)
        for height in heights:
            shares[0, list(height.frames)], mask[0, list(height.frames)] = height.shares, True
        return shares, mask

    def person_feeds(self, text: np.ndarray, frames: int, others: list[np.ndarray], targets) -> ModelCall:
        """The model inputs of one person that stay fixed over their sampling loop: the generation module
        for the first, the interaction module given `others` (normalised (T, 262) each) after; every call
        is a batch of 2, the conditional and the unconditional (zero text) half."""
        feeds = {"text": np.stack([text, np.zeros_like(text)]).astype(np.float32), "valid": np.ones((2, frames), bool)}
        if not others:
            return ModelCall(GENERATION_MODULE, feeds)
        cond = np.stack(others)[None].astype(np.float32)
        hint = np.zeros((1, frames, 3 * NUM_JOINTS), np.float32)
        hint_mask = np.zeros((1, frames, NUM_JOINTS), bool)  # all false: no hints
        if targets is not None and self.hinted:
            positions, hint_mask = targets
            hint = normalize(positions.reshape(1, frames, -1), self.mean[POSITIONS], self.std[POSITIONS])
            hint = (hint * np.repeat(hint_mask, 3, -1)).astype(np.float32)
        feeds.update(
            cond=np.concatenate([cond, cond]),
            cond_valid=np.ones((2, len(others), frames), bool),
            hint=np.concatenate([hint, hint]),
            hint_mask=np.concatenate([hint_mask, hint_mask]),
        )
        return ModelCall(INTERACTION_MODULE, feeds)

    def guidance(
        self, targets, others_joints: list[np.ndarray], bands=None, on_body=None, facing=None, lowering=None
    ) -> SpatialGuidance | None:
        """Explicit guidance toward the targets, the places `on_body` (target_arrays of points in the
        person's own body frame), the headings `facing` (turn_arrays) and the pelvis heights `lowering`
        (height_arrays), within the distance `bands`
        (roots, low, high: Job.bands) and, on by default, apart from the earlier persons' roots. Where the
        request places this person's pelvis the target wins: no separation on those frames."""
        other_roots = None
        if self.separation and others_joints:
            other_roots = np.stack([j[:, 0, [0, 2]] for j in others_joints])[None]  # (1, P, T, 2)
        if all(g is None for g in (targets, other_roots, bands, on_body, facing, lowering)):
            return None
        positions, mask = targets if targets is not None else (None, None)
        separated_frames = None if mask is None else ~mask[:, :, 0]
        band_roots, low, high = bands if bands is not None else (None, None, None)
        body_points, body_mask = on_body if on_body is not None else (None, None)
        turns, turn_mask, turn_bases = facing if facing is not None else (None, None, None)
        heights, height_mask = lowering if lowering is not None else (None, None)
        return SpatialGuidance(
            self.mean,
            self.std,
            positions,
            mask,
            other_roots_xz=other_roots,
            frame_mask=separated_frames,
            band_roots_xz=band_roots,
            band_low=low,
            band_high=high,
            body_points=body_points,
            body_mask=body_mask,
            body_radius=HELD_RADIUS,
            turns=turns,
            turn_mask=turn_mask,
            turn_bases=turn_bases,
            turn_tolerance=TURN_TOLERANCE,
            heights=heights,
            height_mask=height_mask,
            low_share=LOW_SHARE,
            rise_slack=RISE_SLACK,
        )


def within(targets: list[tuple], first: int, frames: int) -> list[tuple]:
    """The (frame, joint, place) targets on frames [first, first + frames), their frames counted from first."""
    return [(f - first, j, p) for f, j, p in targets if first <= f < first + frames]


class Job(ABC):
    """One plan as a state machine over its model calls: `next_calls()` are the model calls of the job's
    next step, `advance(outputs)` feeds their (x0_cond, x0_uncond) back; `motion()` once `done`.
    The modes are its subclasses, siblings that `start_job` picks from: RecursiveJob (the paper's),
    ParallelJob, and TimelineJob (windows, each made by one of the other two). What they share here:
    the plan's targets and contacts per person, their guidance, the final fit and the Motion."""

    window, window_count = 0, 1  # the window being made, of how many (a TimelineJob has several)
    chunks: tuple[Chunk, ...] = ()  # a TimelineJob's frames made so far; none here: the motion comes at once

    def __init__(self, pipeline: Pipeline, plan: Plan):
        self.pipeline, self.plan = pipeline, plan
        self.started, self.text_ms = time.perf_counter(), plan.text_ms
        self.seed, self.frames, self.steps = plan.seed, plan.frames, plan.steps
        # Per person, (frame, joint, position) targets; a contact (frame, joint, (person, joint, offset))
        # belongs to the later of its two persons and is placed on the earlier one's joint, moved by the
        # offset in their body frame (resolve_targets; model.contacts.contact_point).
        self.target_lists = [[] for _ in range(plan.persons)]
        for target in plan.targets:
            if target.contact is None:
                self.target_lists[target.person].append((target.frame, target.joint, target.position))
            else:
                earlier, (later, joint) = sorted([(target.person, target.joint), target.contact])
                self.target_lists[later].append((target.frame, joint, (*earlier, NO_OFFSET)))
        # Planned contacts join as contacts; apart from persons, each keeps its pelvis distance band, per
        # later person (earlier person, first frame, last frame, low, high).
        self.band_lists = [[] for _ in range(plan.persons)]
        for contact in plan.contacts:
            for frame in contact.frames:
                self.target_lists[contact.person_b].append(
                    (frame, contact.joint_b, (contact.person_a, contact.joint_a, contact.offset))
                )
            if contact.person_a != contact.person_b:
                self.band_lists[contact.person_b].append(
                    (contact.person_a, contact.frames[0], contact.frames[-1], contact.low, contact.high)
                )
        # Per person, (frame, joint, point) places in their own body frame (Controlled.placed_on_body): the
        # earlier person's joint of a planned contact, held where the corpus holds it, so that the later
        # person can reach it.
        self.body_lists = [[] for _ in range(plan.persons)]
        for contact in plan.contacts:
            if any(contact.body_point):
                self.body_lists[contact.person_a] += [(f, contact.joint_a, contact.body_point) for f in contact.frames]
        self.on_body = [pipeline.target_arrays(places, plan.frames) for places in self.body_lists]
        # Per person, their planned headings (Facing): the turns the texts their scene grounds in make.
        self.facing = [
            pipeline.turn_arrays([t for t in plan.turns if t.person == k], plan.frames) for k in range(plan.persons)
        ]
        # Per person, their planned pelvis heights (Heights): how low the texts their scene grounds in go.
        self.lowering = [
            pipeline.height_arrays([h for h in plan.heights if h.person == k], plan.frames) for k in range(plan.persons)
        ]
        self.resolved: list[list] = [[] for _ in range(plan.persons)]  # per person, positions only
        self.targets: list = [None] * plan.persons  # per person, target_arrays of `resolved`
        self.apart: list = [None] * plan.persons  # per person, reach_targets' `apart` of their bands
        self.normalised, self.joints, self.fits, self.persons_ms = [], [], [], []
        self.steps_taken = 0
        self.start()

    @property
    def done(self) -> bool:
        return len(self.joints) == self.plan.persons

    @abstractmethod
    def start(self) -> None:
        """Begin sampling (called once, by __init__)."""

    @abstractmethod
    def next_calls(self) -> list[ModelCall]:
        """The model calls of the job's next step."""

    @abstractmethod
    def advance(self, outputs: list) -> None:
        """Take the outputs of next_calls() (a Denoiser's, in their order) and step."""

    @property
    @abstractmethod
    def progress(self) -> float:
        """The fraction of the job's work done, 0 to 1; read from other threads, so it never goes back."""

    @property
    @abstractmethod
    def sampling(self) -> list[int]:
        """The persons being sampled now (0-based)."""

    @property
    @abstractmethod
    def step(self) -> int:
        """The sampler steps the persons being sampled have taken."""

    def noise(self, k: int) -> np.random.Generator:
        """Where person k's initial noise comes from."""
        return np.random.default_rng([self.seed, k])

    def known_frames(self, k: int) -> KnownFrames | None:
        """Frames of person k that are given before sampling (none here; a timeline's windows have them)."""
        return None

    def task(self, k: int, others_joints: list[np.ndarray]) -> SamplingTask:
        """Person k's sampling task: their noise, explicit guidance toward their targets and apart from
        `others_joints`, and their known frames."""
        pipeline = self.pipeline
        return SamplingTask(
            (1, self.frames, pipeline.feature_dim),
            self.noise(k),
            steps=self.steps,
            guidance_scale=self.plan.guidance_scale,
            spatial_guidance=pipeline.guidance(
                self.targets[k],
                others_joints,
                self.bands(k, others_joints),
                self.on_body[k],
                self.facing[k],
                self.lowering[k],
            ),
            solver=pipeline.solver,
            guidance_interval=pipeline.guidance_interval,
            known=self.known_frames(k),
        )

    def bands(self, k: int, joints: list[np.ndarray], widen: int = 0):
        """Person k's distance bands to the persons in `joints` as SpatialGuidance's (roots (1, Q, T, 2),
        low, high (1, Q, T)), each `widen` frames longer either side, or None without any."""
        bands = [band for band in self.band_lists[k] if band[0] < len(joints)]
        if not bands:
            return None
        low, high = np.zeros((1, len(bands), self.frames)), np.full((1, len(bands), self.frames), np.inf)
        for q, (_, first, last, band_low, band_high) in enumerate(bands):
            span = slice(max(0, first - widen), last + widen + 1)
            low[0, q, span], high[0, q, span] = band_low, band_high
        return np.stack([joints[other][:, 0, [0, 2]] for other, *_ in bands])[None], low, high

    def own_contacts(self, k: int, fit: SkeletonFit, first: int = 0) -> list[tuple]:
        """Person k's contacts with their own joints (a clap's hands) within the fit's frames (from the
        clip's frame `first`, numbered from it): both joints to their midpoint in the fit, so that each
        limb goes half the way (one limb alone may not reach across the body)."""
        joints = fit.joints()
        targets = []
        for f, j, p in within(self.target_lists[k], first, len(joints)):
            if isinstance(p, tuple) and p[0] == k:
                middle = (joints[f, j] + joints[f, p[1]]) / 2
                targets += [(f, j, middle), (f, p[1], middle)]
        return targets

    def body_places(self, k: int, fit: SkeletonFit, first: int = 0) -> list[tuple]:
        """Person k's places in their own body frame within the fit's frames (from the clip's frame `first`,
        numbered from it) as (frame, joint, position) targets on the fit's body: where the joint lies
        further than HELD_RADIUS from its place, the point within it nearest the joint."""
        joints = fit.joints()
        places = []
        for f, j, point in within(self.body_lists[k], first, len(joints)):
            place = contact_point(joints[f], JOINT_INDEX["pelvis"], point)
            if np.linalg.norm(joints[f, j] - place) > HELD_RADIUS:
                places.append((f, j, nearest_within(joints[f, j], place, HELD_RADIUS)))
        return places

    def resolve_targets(self, k: int, joints: list[np.ndarray]) -> None:
        """Person k's targets as positions, each contact at its other person's joint in `joints` (per
        person (T, 22, 3), the earlier persons at least; a contact with a person not in it is left out),
        moved by its offset."""
        self.resolved[k] = [
            (f, j, p if not isinstance(p, tuple) else contact_point(joints[p[0]][f], p[1], p[2]))
            for f, j, p in self.target_lists[k]
            if not isinstance(p, tuple) or p[0] < len(joints)
        ]
        self.targets[k] = self.pipeline.target_arrays(self.resolved[k], self.frames)
        bands = self.bands(k, joints, BODY_FADE)  # the final IK keeps the least distances where it moves the body
        self.apart[k] = None if bands is None else (bands[0][0], bands[1][0])

    def fitted(self, k: int, z: np.ndarray, first: int = 0, offsets=None) -> tuple[SkeletonFit, np.ndarray]:
        """Person k's rigid skeleton (of these rest `offsets` where given) for their sampled features z (the
        clip's frames from `first`), their feet planted on the stances of its contact channels (where the
        pipeline locks feet), with their targets on those frames reached."""
        pipeline = self.pipeline
        features = denormalize(z, pipeline.mean, pipeline.std).astype(np.float64)
        fit = fit_skeleton(features_to_joints(features), features_to_rotations(features), offsets)
        targets = within(self.resolved[k], first, len(z))
        if pipeline.foot_locking:
            fit = lock_feet(fit, features[:, CONTACTS], pipeline.fps, targets)
        apart = None if self.apart[k] is None else tuple(a[:, first : first + len(z)] for a in self.apart[k])
        on_body = self.own_contacts(k, fit, first) + self.body_places(k, fit, first)
        return reach_targets(fit, targets + on_body, apart=apart), z

    def moved(self, fit: SkeletonFit, z: np.ndarray, transform) -> tuple[SkeletonFit, np.ndarray]:
        """The fit and its features under a rigid transform of the scene."""
        fit = replace(fit, root=transform.points(fit.root), rotations=transform.apply(fit.root, fit.rotations)[1])
        return fit, self.pipeline.transformed(z, transform)

    def keep(self, fit: SkeletonFit, z: np.ndarray, ms: float) -> None:
        self.normalised.append(z)
        self.fits.append(fit)
        self.persons_ms.append(ms)
        self.joints.append(np.round(fit.joints(), OUTPUT_DECIMALS))

    def motion(self) -> Motion:
        """The finished persons, shaped as the plan asks (in place, looped; after sampling, so that
        later persons were conditioned on the motion as sampled), and the targets measured on them."""
        plan, joints, fits, segments = self.plan, self.joints, self.fits, plan_segments(self.plan)
        if plan.loop or plan.in_place:
            fits, closing = zip(*(shaped(fit, self.pipeline.fps, plan.loop, plan.in_place) for fit in self.fits))
            joints = [np.round(fit.joints(), OUTPUT_DECIMALS) for fit in fits]
        else:
            closing = [closing_pose(fit, loop=False, still=False) for fit in fits]
        results = []
        for target in plan.targets:
            place = (
                target.position
                if target.contact is None
                else joints[target.contact[0]][target.frame, target.contact[1]]
            )
            error = np.linalg.norm(joints[target.person][target.frame, target.joint] - place)
            results.append(
                {
                    **target.echo,
                    "joint_name": JOINT_NAMES[target.joint],
                    "resolved_frame": target.frame,
                    "error": round(float(error), OUTPUT_DECIMALS),
                }
            )
        timing = {
            "text_ms": round(self.text_ms, 1),
            "persons_ms": [round(ms, 1) for ms in self.persons_ms],
            "total_ms": round(self.text_ms + 1000 * (time.perf_counter() - self.started), 1),
        }
        return Motion(
            plan.motion_id,
            self.seed,
            self.pipeline.fps,
            plan.texts,
            plan.grounded_in,
            list(joints),
            [fit.rotations[:, 1:] for fit in fits],
            results,
            timing,
            [(np.round(end.joints()[0], OUTPUT_DECIMALS), end.rotations[0, 1:]) for end in closing],
            [contact_outcome(contact, joints) for contact in plan.contacts],
            turns=[turn_outcome(turn, joints) for turn in plan.turns],
            heights=[height_outcome(height, joints) for height in plan.heights],
            segments=[
                {
                    "start_frame": start,
                    "frames": segment.frames,
                    "texts": segment.texts,
                    "grounded_in": [list(g) for g in segment.grounded_in],
                }
                for start, segment in zip(segment_starts([s.frames for s in segments]), segments)
            ],
        )


class RecursiveJob(Job):
    """The recursive mode (the paper's): person k's sampling task starts when person k-1 is finished and
    is conditioned on persons 0..k-1."""

    def start(self) -> None:
        k = len(self.joints)
        self.person_started = time.perf_counter()
        self.resolve_targets(k, self.joints)
        self.feeds = self.pipeline.person_feeds(self.plan.vectors[k], self.frames, self.normalised, self.targets[k])
        self.current = self.task(k, self.joints)

    # Progress is counted in model steps taken, one counter, so that a reader in another thread (the
    # service's progress reports) never sees it go back while advance() moves to the next person.
    @property
    def progress(self) -> float:
        return self.steps_taken / (self.steps * self.plan.persons)

    @property
    def sampling(self) -> list[int]:
        return [] if self.steps_taken == self.steps * self.plan.persons else [self.steps_taken // self.steps]

    @property
    def step(self) -> int:
        return self.steps_taken % self.steps

    def next_calls(self) -> list[ModelCall]:
        return [self.feeds.with_step(*self.current.model_input(), guided=self.current.guided)]

    def advance(self, outputs: list) -> None:
        self.current.advance(outputs[0])
        self.steps_taken += 1
        if self.current.done:
            self.settle(len(self.joints), self.current.x0[0])
            if not self.done:
                self.start()

    def settle(self, k: int, z: np.ndarray) -> None:
        """Person k's sampled features z made their final motion (fitted, placed) and kept."""
        fit, z = self.fitted(k, z)
        if k == 0 and self.targets[0] is None:  # the convention: person 0 starts at the origin facing +Z
            transform = first_frame_transform(fit.joints()[0])
            fit, z = self.moved(fit, z, transform)
        self.keep(fit, z, 1000 * (time.perf_counter() - self.person_started))


class ParallelJob(Job):
    """mode "parallel" (beyond the paper, which names it future work): every person is denoised in
    lockstep, one sampling loop whose every step is a batch of all persons. The first step runs the
    generation module for each; after it, person k's interaction module is conditioned on the other
    persons' x0 estimates of the previous step, the separation term keeps k's pelvis off theirs and
    k's contacts are placed on their joints. Without position targets the whole scene is moved so
    that person 0 starts at the origin facing +Z."""

    def start(self) -> None:
        for k in range(self.plan.persons):  # contacts join once there are estimates to place them on
            self.resolve_targets(k, [])
        self.in_contact = {
            k
            for k, targets in enumerate(self.target_lists)  # persons with contacts to place
            if any(isinstance(place, tuple) for *_, place in targets)
        }
        self.tasks = [self.task(k, []) for k in range(self.plan.persons)]
        self.estimates: list[np.ndarray] | None = None  # per person, the last x0 (T, 262)

    @property
    def progress(self) -> float:
        return self.tasks[0].index / self.steps

    @property
    def sampling(self) -> list[int]:
        return [] if self.done else list(range(self.plan.persons))

    @property
    def step(self) -> int:
        return self.tasks[0].index

    def next_calls(self) -> list[ModelCall]:
        calls = []
        for k, task in enumerate(self.tasks):
            others = (
                []
                if self.estimates is None or len(self.tasks) == 1
                else [z for j, z in enumerate(self.estimates) if j != k]
            )
            feeds = self.pipeline.person_feeds(self.plan.vectors[k], self.frames, others, self.targets[k])
            calls.append(feeds.with_step(*task.model_input(), guided=task.guided))
        return calls

    def advance(self, outputs: list) -> None:
        pipeline = self.pipeline
        joints = (
            None
            if self.estimates is None
            else [joint_positions(z, pipeline.mean, pipeline.std) for z in self.estimates]
        )
        # The last step guides the persons in turn, each against the earlier persons' final x0: what the
        # separation term, a contact or a band holds between two persons then holds in the motion
        # returned, and not only against the other's estimate of the step before (every other step moves
        # all persons at once, on those estimates).
        last = self.tasks[0].index == len(self.tasks[0].timesteps) - 1
        for k, (task, output) in enumerate(zip(self.tasks, outputs)):
            if joints is not None:
                self.guide(k, task, joints)
            task.advance(output)
            if last and joints is not None:
                joints[k] = joint_positions(task.x0[0], pipeline.mean, pipeline.std)
        self.estimates = [task.x0[0] for task in self.tasks]
        if self.tasks[0].done:
            self.settle_all()

    def guide(self, k: int, task: SamplingTask, joints: list[np.ndarray]) -> None:
        """Person k's explicit guidance against the other persons' `joints` (every person's, k's own
        aside): the separation term, k's contacts placed on theirs, and k's distance bands."""
        pipeline = self.pipeline
        if k in self.in_contact:
            self.resolve_targets(k, joints)
        elif not pipeline.separation and not self.band_lists[k]:
            return  # nothing in k's guidance depends on the others
        others = [j for i, j in enumerate(joints) if i != k] if pipeline.separation else []
        task.spatial_guidance = pipeline.guidance(
            self.targets[k], others, self.bands(k, joints), self.on_body[k], self.facing[k], self.lowering[k]
        )

    def settle_all(self) -> None:
        """Every person's final motion from the last estimates, contacts placed on the earlier persons'."""
        fits, fitted_joints = [], []
        for k, z in enumerate(self.estimates):  # contacts on the earlier persons' final skeletons
            self.resolve_targets(k, fitted_joints)
            fits.append(self.fitted(k, z))
            fitted_joints.append(fits[-1][0].joints())
        if all(t.contact is not None for t in self.plan.targets):  # contacts survive a move of the scene
            transform = first_frame_transform(fits[0][0].joints()[0])
            fits = [self.moved(fit, z, transform) for fit, z in fits]
        loop_ms = 1000 * (time.perf_counter() - self.started)
        for fit, z in fits:
            self.keep(fit, z, loop_ms)  # one shared loop: every person's time is all of it


# ---------------------------------------------------------------- timelines (model/timeline.py)


@dataclass(frozen=True)
class Chunk:
    """Frames [first, first + frames) of a timeline's persons, ready before the rest is made."""

    first: int
    joints: list[np.ndarray]  # per person (frames, 22, 3) metres, as the final fit makes them

    @property
    def frames(self) -> int:
        return len(self.joints[0])


def plan_segments(plan: Plan) -> tuple[Segment, ...]:
    return plan.segments or (Segment(plan.frames, plan.texts, plan.vectors, plan.grounded_in),)


def window_plan(plan: Plan, window: Window, transform: Transform) -> Plan:
    """The part of a plan one window makes, in the window's frames and place (`transform`): its segment's
    texts, and the targets, planned contacts, turns and heights that fall within it (a turn whose base
    frame does, on its frames within it)."""
    segment, span = plan_segments(plan)[window.segment], range(window.start, window.stop)
    targets = tuple(
        replace(
            t,
            frame=t.frame - window.start,
            position=None if t.position is None else transform.points(t.position).tolist(),
        )
        for t in plan.targets
        if t.frame in span
    )
    contacts = tuple(
        replace(c, frames=tuple(f - window.start for f in c.frames if f in span))
        for c in plan.contacts
        if any(f in span for f in c.frames)
    )
    turns = tuple(
        replace(
            t,
            base=t.base - window.start,
            frames=tuple(f - window.start for f, _ in kept),
            headings=tuple(h for _, h in kept),
        )
        for t in plan.turns
        if t.base in span and (kept := [(f, h) for f, h in zip(t.frames, t.headings) if f in span])
    )
    heights = tuple(
        replace(h, frames=tuple(f - window.start for f, _ in kept), shares=tuple(s for _, s in kept))
        for h in plan.heights
        if (kept := [(f, s) for f, s in zip(h.frames, h.shares) if f in span])
    )
    return replace(
        plan,
        frames=window.frames,
        texts=segment.texts,
        vectors=segment.vectors,
        grounded_in=segment.grounded_in,
        targets=targets,
        contacts=contacts,
        turns=turns,
        heights=heights,
        segments=(),
        text_ms=0.0,
        loop=False,
        in_place=False,
    )


class Windowed:
    """What a timeline's window changes in a job: its noise is its own, its persons continue their known
    frames (from the window before), and they are kept as sampled, moved to the API's convention in
    the first window unless targets place them; the timeline fits the whole clip at the end."""

    def __init__(self, pipeline: Pipeline, plan: Plan, index: int, known: list, placed: bool):
        self.index, self.known, self.placed = index, known, placed
        super().__init__(pipeline, plan)

    def noise(self, k: int) -> np.random.Generator:
        return np.random.default_rng([self.seed, k, self.index])

    def known_frames(self, k: int) -> KnownFrames | None:
        return self.known[k]

    def keep_sampled(self, zs: list[np.ndarray], move: bool) -> None:
        """Keep these persons' features, moved first (`move`) so that the first starts at the origin
        facing +Z."""
        pipeline = self.pipeline
        if move:
            transform = first_frame_transform(joint_positions(zs[0][0], pipeline.mean, pipeline.std))
            zs = [pipeline.transformed(z, transform) for z in zs]
        for z in zs:
            self.normalised.append(z)
            self.joints.append(joint_positions(z, pipeline.mean, pipeline.std))
            self.persons_ms.append(1000 * (time.perf_counter() - self.started))


class WindowJob(Windowed, RecursiveJob):
    def settle(self, k: int, z: np.ndarray) -> None:
        self.keep_sampled([z], move=k == 0 and not self.placed)


class ParallelWindowJob(Windowed, ParallelJob):
    def settle_all(self) -> None:
        self.keep_sampled(self.estimates, move=not self.placed)


class TimelineJob(Job):
    """A plan longer than the model's window, or of several segments: its windows (model/timeline.py)
    one after another, each a window job (recursive or parallel as the plan asks) given the frames it
    overlaps, placed so that its first frame is person 0's canonical start as in training. Then each
    person's whole clip is fitted as a Job's person is. After each window, the frames no later window
    changes are fitted and kept as a Chunk (`chunks`), for a client to play before the rest is made."""

    def start(self) -> None:
        self.windows = timeline_windows(
            [segment.frames for segment in plan_segments(self.plan)], self.plan.max_window, self.pipeline.fps
        )
        self.sampled = [
            np.zeros((self.frames, self.pipeline.feature_dim), np.float32) for _ in range(self.plan.persons)
        ]  # normalised features in the clip's place
        self.chunks: list[Chunk] = []
        self.offsets: list = [None] * self.plan.persons  # per person, their skeleton's: the first window's fit
        self.window = 0
        self.start_window()

    @property
    def window_count(self) -> int:
        return len(self.windows)

    def start_window(self) -> None:
        window, pipeline, persons = self.windows[self.window], self.pipeline, self.plan.persons
        self.transform = (
            Transform(0.0, np.zeros(3))
            if not window.overlap
            else first_frame_transform(joint_positions(self.sampled[0][window.start], pipeline.mean, pipeline.std))
        )
        given = slice(window.start, window.start + window.overlap)
        weights = fade_out(window.overlap)
        known = [
            KnownFrames(pipeline.transformed(self.sampled[k][given], self.transform)[None], weights)
            if window.overlap
            else None
            for k in range(persons)
        ]
        parallel = self.plan.mode == "parallel"
        placed = self.window > 0 or (
            any(t.position is not None for t in self.plan.targets) if parallel else bool(self.target_lists[0])
        )
        self.current = (ParallelWindowJob if parallel else WindowJob)(
            pipeline, window_plan(self.plan, window, self.transform), self.window, known, placed
        )

    @property
    def progress(self) -> float:
        made = sum(w.frames for w in self.windows[: self.window])
        current = 0 if self.done else self.current.progress * self.windows[self.window].frames
        return (made + current) / sum(w.frames for w in self.windows) if not self.done else 1.0

    @property
    def sampling(self) -> list[int]:
        return [] if self.done else self.current.sampling

    @property
    def step(self) -> int:
        return self.current.step

    def next_calls(self) -> list[ModelCall]:
        return self.current.next_calls()

    def advance(self, outputs: list) -> None:
        self.current.advance(outputs)
        if not self.current.done:
            return
        window, back = self.windows[self.window], self.transform.inverse()
        for k, z in enumerate(self.current.normalised):
            self.sampled[k][window.start : window.stop] = self.pipeline.transformed(z, back)
        if self.window + 1 == len(self.windows):
            self.finish()
            return
        self.window += 1
        self.add_chunk(self.windows[self.window].start)
        self.start_window()

    @property
    def chunked(self) -> int:
        """Frames sent in chunks so far."""
        return self.chunks[-1].first + self.chunks[-1].frames if self.chunks else 0

    def add_chunk(self, final: int) -> None:
        """The frames from the last chunk's end that the whole clip's fit will give as they are now: the
        features before `final` no later window changes; the fit of everything made so far gives each
        frame as the whole clip's will, the skeleton's offsets being the first window's, except where a
        foot stance that may still grow (one not ended well before `final`) or a target past the frames
        kept reaches back. Those frames wait for the next chunk."""
        pipeline, frames = self.pipeline, self.windows[self.window - 1].stop
        fitted = []  # per person, the fit of the frames made so far, padded to the clip's length
        settled = final  # before the first stance of anyone's that may still change
        for k, z in enumerate(self.sampled):
            self.resolve_targets(k, fitted)  # contacts on the earlier persons' fits
            fit, _ = self.fitted(k, z[:frames], 0, self.offsets[k])
            if self.offsets[k] is None:
                self.offsets[k] = fit.offsets
            if self.plan.in_place:
                fit = in_place(fit, pipeline.fps)
            joints = np.zeros((self.frames, NUM_JOINTS, 3))
            joints[:frames] = fit.joints()
            fitted.append(joints)
            contacts = denormalize(z[:final], pipeline.mean, pipeline.std)[:, CONTACTS] > CONTACT_THRESHOLD
            settled = min(settled, settled_before(joints[:final], contacts, final, pipeline.fps))
        # A lock blends in before its stance; a target's or a contact's correction reaches BODY_FADE frames
        # back, and a contact sits on an earlier person's joint, itself corrected: a reach for each person.
        stop = settled - round(LOCK_BLEND * pipeline.fps) - 1 - BODY_FADE * self.plan.persons
        first = self.chunked
        if stop > first:
            self.chunks.append(Chunk(first, [np.round(j[first:stop], OUTPUT_DECIMALS) for j in fitted]))

    def finish(self) -> None:
        """Each person's whole clip fitted (on the first window's offsets, as the chunks were), their
        contacts placed on the earlier persons' final joints."""
        for k, z in enumerate(self.sampled):
            self.person_started = time.perf_counter()
            self.resolve_targets(k, self.joints)
            fit, z = self.fitted(k, z, offsets=self.offsets[k])
            self.keep(fit, z, 1000 * (time.perf_counter() - self.started))

    def motion(self) -> Motion:
        """The motion, and its frames past the last chunk as the last chunk."""
        motion = super().motion()
        if self.chunked < motion.frames:
            self.chunks.append(Chunk(self.chunked, [joints[self.chunked :] for joints in motion.joints]))
        return motion


def windowed(plan: Plan) -> bool:
    """Whether the plan is made in several windows: segments, or more frames than one window holds."""
    return len(plan.segments) > 1 or 0 < plan.max_window < plan.frames


def start_job(pipeline: Pipeline, plan: Plan) -> Job:
    if windowed(plan):
        return TimelineJob(pipeline, plan)
    return (ParallelJob if plan.mode == "parallel" else RecursiveJob)(pipeline, plan)


def step_jobs(
    run: Callable[[list[ModelCall]], list], jobs: Sequence[Job], failed: Callable[[Job, Exception], None] | None = None
) -> int:
    """One step of every job: their next model calls run together through `run` (a Denoiser's run) and
    each job advanced with its own outputs; returns how many calls ran together. This is the step of
    `generate` and of the service's batcher.
    With `failed`, a job whose own work raises is handed to it with the error and left out, and an error
    of the batched run goes to every job in the batch, so one request's failure never stops the others;
    without, errors propagate."""

    def guarded(job: Job, work: Callable):
        if failed is None:
            return work()
        try:
            return work()
        except Exception as error:
            failed(job, error)
            return None

    calls = [(job, job_calls) for job in jobs if (job_calls := guarded(job, job.next_calls)) is not None]
    batch = [call for _, job_calls in calls for call in job_calls]
    if not batch:
        return 0
    try:
        outputs = run(batch)
    except Exception as error:
        if failed is None:
            raise
        for job, _ in calls:
            failed(job, error)
        return len(batch)
    offset = 0
    for job, job_calls in calls:
        guarded(job, partial(job.advance, outputs[offset : offset + len(job_calls)]))
        offset += len(job_calls)
    return len(batch)


def generate(run: Callable[[list[ModelCall]], list], starts: list[Callable[[], Job]], in_flight: int = 32) -> list:
    """The motions of many jobs in this thread, `in_flight` at a time (each started when it enters), their
    model calls batched together through `run` (a Denoiser's run) as the service's batcher batches them."""
    motions: list = [None] * len(starts)
    waiting, active = list(enumerate(starts))[::-1], []
    while waiting or active:
        while waiting and len(active) < in_flight:
            index, start = waiting.pop()
            active.append((index, start()))
        step_jobs(run, [job for _, job in active])
        still = []
        for index, job in active:
            if job.done:
                motions[index] = job.motion()
            else:
                still.append((index, job))
        active = still
    return motions
