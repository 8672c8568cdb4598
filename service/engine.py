"""The inference engine: a verified model bundle in onnxruntime, driven by the numpy sampler.

A request becomes one sampling task per person, in order: person 0 from the generation module, person k
from the interaction module conditioned on the finished persons 0..k-1 (their normalised x0, any number
of them). Person 0 is then moved rigidly to start at the origin facing +Z (the API's convention, which
the model only approximates) unless the request has targets for them: then the targets place them.
The network's joints are then fitted with a rigid skeleton (their bone lengths wobble a little) and the
targets reached exactly on it, so JSON, GLB and BVH carry the same motion. Every model call runs the
conditional and the unconditional (zero text) half of classifier-free guidance as one batch of 2.
Explicit guidance (model.diffusion SpatialGuidance) pulls the person toward their targets and, for
k >= 1, keeps their pelvis apart from the earlier persons' pelvises.

Deterministic: person k draws its noise from default_rng([seed, k]) and nothing else is random, so the
same request and seed give the same motion; a missing seed is drawn and returned.
No torch anywhere on this path (tests/test_service.py imports it with torch made unimportable).
"""
from __future__ import annotations

import hashlib
import json
import secrets
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import onnxruntime as ort
from tokenizers import Tokenizer

from export.bundle import GENERATION, INTERACTION, TEXT_ENCODER, TOKENIZER, BundleError, verify_bundle
from model.diffusion import SOLVERS, SamplingTask, SpatialGuidance, joint_positions
from model.features import (
    POSITIONS,
    denormalize,
    features_to_joints,
    features_to_rotations,
    first_frame_transform,
    normalize,
    transform_features,
)
from model.kinematics import SkeletonFit, fit_skeleton, reach_targets
from model.skeleton import JOINT_NAMES, NUM_JOINTS
from service.formats.bvh import write_bvh, write_bvh_zip
from service.formats.glb import write_glb
from service.schemas import MAX_SEED, Limits, MotionRequest, clip_frames, target_frame

OUTPUT_DECIMALS = 5  # joints are returned to 0.01 mm: every format encodes these same numbers


@dataclass
class Motion:
    """What the engine made of a request; service/app.py and the CLI encode it."""

    id: str
    seed: int
    fps: int
    texts: list[str]                 # per person, the individual text (the scene text where none was given)
    joints: list[np.ndarray]         # per person (frames, 22, 3) float64 metres, a rigid skeleton's
    rotations: list[np.ndarray]      # per person (frames, 21, 3, 3) its local rotations (GLB/BVH twists)
    targets: list[dict]              # the request's targets with joint_name, resolved_frame and error (m)
    timing: dict

    @property
    def frames(self) -> int:
        return len(self.joints[0])


GENERATION_MODULE, INTERACTION_MODULE = "generation", "interaction"
FRAME_AXIS = {"x_t": 1, "valid": 1, "cond": 2, "cond_valid": 2, "hint": 1, "hint_mask": 1}  # other inputs have none


@dataclass(frozen=True)
class ModelCall:
    """One denoiser call of one person: a batch of 2 rows (conditional, unconditional) for `module`."""

    module: str
    feeds: dict[str, np.ndarray]

    @property
    def frames(self) -> int:
        return self.feeds["valid"].shape[1]

    @property
    def batch_key(self) -> tuple[str, int]:
        """Calls with the same key run as one batch: the same module and number of conditioning persons."""
        return self.module, len(self.feeds["cond"][0]) if "cond" in self.feeds else 0

    def with_step(self, x_t: np.ndarray, t: np.ndarray) -> ModelCall:
        return ModelCall(self.module, {**self.feeds, "x_t": np.concatenate([x_t, x_t]), "t": np.concatenate([t, t])})

    def padded(self, name: str, frames: int) -> np.ndarray:
        """Input `name` with zeros (masks: False) appended up to `frames`."""
        array = self.feeds[name]
        if name not in FRAME_AXIS or array.shape[FRAME_AXIS[name]] == frames:
            return array
        widths = [(0, 0)] * array.ndim
        widths[FRAME_AXIS[name]] = (0, frames - array.shape[FRAME_AXIS[name]])
        return np.pad(array, widths)


def onnx_session(path: Path, threads: int, memory_arena: bool = True) -> ort.InferenceSession:
    """memory_arena False: every run allocates and frees its own buffers, so memory goes back after a
    large call instead of staying in onnxruntime's arena at the size of the largest call seen."""
    options = ort.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    options.enable_cpu_mem_arena = memory_arena
    try:
        return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as error:  # onnxruntime's own exception classes derive from Exception only
        raise BundleError(f"{path} does not load in onnxruntime: {error}") from None


class Denoisers:
    """A bundle's two denoiser sessions: the model calls of one scheduler lane (each lane has its own, so
    that two lanes run at once without sharing a thread pool)."""

    def __init__(self, bundle_dir: Path, threads: int, memory_arena: bool = True):
        self.sessions = {GENERATION_MODULE: onnx_session(bundle_dir / GENERATION, threads, memory_arena),
                         INTERACTION_MODULE: onnx_session(bundle_dir / INTERACTION, threads, memory_arena)}

    def run(self, calls: list[ModelCall]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Each call's (x0_cond, x0_uncond), running compatible calls (same module and number of
        conditioning persons) as one onnxruntime batch, frames padded to the longest with the masks off."""
        results: list = [None] * len(calls)
        groups: dict[tuple, list[int]] = {}
        for i, call in enumerate(calls):
            groups.setdefault(call.batch_key, []).append(i)
        for (module, _), members in groups.items():
            longest = max(calls[i].frames for i in members)
            feeds = {name: np.concatenate([calls[i].padded(name, longest) for i in members])
                     for name in calls[members[0]].feeds}
            x0 = self.sessions[module].run(None, feeds)[0]
            for row, i in enumerate(members):
                pair = x0[2 * row:2 * row + 2, :calls[i].frames]
                results[i] = (pair[:1], pair[1:])
        return results


class Engine:
    def __init__(self, bundle_dir, threads: int = 2, separation: bool = True):
        self.bundle_dir = bundle_dir = Path(bundle_dir)
        self.manifest = verify_bundle(bundle_dir)  # raises BundleError naming the bad file
        self.separation = separation
        config = self.manifest["model_config"]
        self.fps = int(self.manifest["fps"])
        self.max_frames = int(config["max_frames"])
        self.feature_dim = int(config["feature_dim"])
        self.mean = np.asarray(self.manifest["normalization"]["mean"], dtype=np.float32)
        self.std = np.asarray(self.manifest["normalization"]["std"], dtype=np.float32)
        sampler = self.manifest["sampler"]
        self.default_steps, self.default_guidance = int(sampler["steps"]), float(sampler["guidance_scale"])
        self.solver = sampler.get("solver", "ddim")  # bundles exported before the solver choice are DDIM
        self.schedule = SOLVERS[self.solver](int(sampler["num_train_steps"]))
        # The interaction module trained with hints (spatial.pt) also takes the targets as input.
        self.hinted = bool(self.manifest["denoisers"]["interaction"]["spatial_control"])
        self.tokenizer = Tokenizer.from_file(str(bundle_dir / TOKENIZER))
        self.text_encoder = onnx_session(bundle_dir / TEXT_ENCODER, threads)
        self.denoisers = Denoisers(bundle_dir, threads)

    def limits(self, max_persons: int, max_steps: int) -> Limits:
        return Limits(fps=self.fps, max_frames=self.max_frames, max_persons=max_persons, max_steps=max_steps)

    # ------------------------------------------------------------ the steps of a request
    def embed(self, texts: list[str]) -> np.ndarray:
        """(N, 384) sentence embeddings, one padded batch."""
        encodings = self.tokenizer.encode_batch(texts)
        ids = np.array([e.ids for e in encodings], dtype=np.int64)
        mask = np.array([e.attention_mask for e in encodings], dtype=np.int64)
        return self.text_encoder.run(None, {"input_ids": ids, "attention_mask": mask})[0]

    def conditioning(self, request: MotionRequest) -> tuple[list[str], list[np.ndarray]]:
        """Per person, their text and (enc(person text) + enc(scene text)) / 2 (the manifest's rule)."""
        texts = request.person_texts or [request.text] * request.persons
        unique = list(dict.fromkeys([request.text, *texts]))
        vectors = dict(zip(unique, self.embed(unique)))
        return texts, [(vectors[t] + vectors[request.text]) / 2 for t in texts]

    def target_arrays(self, targets: list[tuple], frames: int) -> tuple[np.ndarray, np.ndarray] | None:
        """(positions (1, T, 22, 3), mask (1, T, 22)) of one person's (frame, joint, position) targets, or
        None without any."""
        if not targets:
            return None
        positions, mask = np.zeros((1, frames, NUM_JOINTS, 3), np.float32), np.zeros((1, frames, NUM_JOINTS), bool)
        for frame, joint, position in targets:
            positions[0, frame, joint], mask[0, frame, joint] = position, True
        return positions, mask

    def person_feeds(self, text: np.ndarray, frames: int, others: list[np.ndarray], targets) -> ModelCall:
        """The model inputs of one person that stay fixed over their sampling loop: the generation module
        for the first, the interaction module given `others` (normalised (T, 262) each) after; every call
        is a batch of 2, the conditional and the unconditional (zero text) half."""
        feeds = {"text": np.stack([text, np.zeros_like(text)]).astype(np.float32),
                 "valid": np.ones((2, frames), bool)}
        if not others:
            return ModelCall(GENERATION_MODULE, feeds)
        cond = np.stack(others)[None].astype(np.float32)
        hint = np.zeros((1, frames, 3 * NUM_JOINTS), np.float32)
        hint_mask = np.zeros((1, frames, NUM_JOINTS), bool)  # all false: no hints
        if targets is not None and self.hinted:
            positions, hint_mask = targets
            hint = normalize(positions.reshape(1, frames, -1), self.mean[POSITIONS], self.std[POSITIONS])
            hint = (hint * np.repeat(hint_mask, 3, -1)).astype(np.float32)
        feeds.update(cond=np.concatenate([cond, cond]), cond_valid=np.ones((2, len(others), frames), bool),
                     hint=np.concatenate([hint, hint]), hint_mask=np.concatenate([hint_mask, hint_mask]))
        return ModelCall(INTERACTION_MODULE, feeds)

    def run(self, calls: list[ModelCall]) -> list[tuple[np.ndarray, np.ndarray]]:
        return self.denoisers.run(calls)

    def generate(self, request: MotionRequest) -> Motion:
        """The whole request in this thread (the scheduler batches many jobs)."""
        return self.generate_many([request])[0]

    def generate_many(self, requests: list[MotionRequest], in_flight: int = 32) -> list[Motion]:
        """Many requests in this thread, `in_flight` jobs at a time, their model calls batched as the
        scheduler batches them (the CLI tools that measure a bundle use this)."""
        motions: list = [None] * len(requests)
        waiting, active = list(enumerate(requests))[::-1], []
        while waiting or active:
            while waiting and len(active) < in_flight:
                index, request = waiting.pop()
                active.append((index, start_job(self, request)))
            calls = [job.next_calls() for _, job in active]
            outputs = self.run([call for job_calls in calls for call in job_calls])
            still = []
            for (index, job), job_calls in zip(active, calls):
                job.advance(outputs[:len(job_calls)])
                outputs = outputs[len(job_calls):]
                if job.done:
                    motions[index] = job.motion()
                else:
                    still.append((index, job))
            active = still
        return motions

    def guidance(self, targets, others_joints: list[np.ndarray]) -> SpatialGuidance | None:
        """Explicit guidance toward the targets and, on by default, apart from the earlier persons' roots.
        Where the request places this person's pelvis the target wins: no separation on those frames."""
        other_roots = None
        if self.separation and others_joints:
            other_roots = np.stack([j[:, 0, [0, 2]] for j in others_joints])[None]  # (1, P, T, 2)
        if targets is None and other_roots is None:
            return None
        positions, mask = targets if targets is not None else (None, None)
        separated_frames = None if mask is None else ~mask[:, :, 0]
        return SpatialGuidance(self.mean, self.std, positions, mask, other_roots_xz=other_roots,
                               frame_mask=separated_frames)

    def motion_id(self, request: MotionRequest, seed: int) -> str:
        """Names the motion, not the call: the model, the request (its format aside) and the seed."""
        key = json.dumps([self.manifest["content_sha256"], request.model_dump(exclude={"format", "seed"}), seed],
                         sort_keys=True)
        return hashlib.sha256(key.encode()).hexdigest()[:16]


class Job:
    """One request as a state machine over its model calls, so that a scheduler can hold many jobs and
    batch their calls: `next_calls()` are the model calls of the job's next step, `advance(outputs)`
    feeds their (x0_cond, x0_uncond) back; `motion()` once `done`. `start_job` picks the mode's class.

    This base class is the recursive mode (the paper's): person k's sampling task starts when person
    k-1 is finished and is conditioned on persons 0..k-1."""

    def __init__(self, engine: Engine, request: MotionRequest):
        self.engine, self.request = engine, request
        self.started = time.perf_counter()
        self.seed = request.seed if request.seed is not None else secrets.randbelow(MAX_SEED + 1)
        self.frames = clip_frames(request.duration, engine.fps)
        self.steps = request.steps or engine.default_steps
        self.guidance_scale = request.guidance if request.guidance is not None else engine.default_guidance
        self.texts, self.vectors = engine.conditioning(request)
        self.text_ms = 1000 * (time.perf_counter() - self.started)
        # Per person, (frame, joint, position) targets; a contact (frame, joint, (person, joint)) belongs to
        # the later of its two persons and is placed on the earlier one's joint (resolve_targets).
        self.target_lists = [[] for _ in range(request.persons)]
        for target in request.targets:
            frame = target_frame(target, engine.fps, self.frames)
            if target.contact is None:
                self.target_lists[target.person].append((frame, target.joint_index, target.position))
            else:
                earlier, (later, joint) = sorted([(target.person, target.joint_index),
                                                  (target.contact.person, target.contact.joint_index)])
                self.target_lists[later].append((frame, joint, earlier))
        self.resolved: list[list] = [[] for _ in range(request.persons)]  # per person, positions only
        self.targets: list = [None] * request.persons  # per person, target_arrays of `resolved`
        self.normalised, self.joints, self.rotations, self.persons_ms = [], [], [], []
        self.start()

    @property
    def done(self) -> bool:
        return len(self.joints) == self.request.persons

    @property
    def progress(self) -> float:
        """The fraction of the job's sampler steps taken, 0 to 1."""
        return min(1.0, (len(self.joints) + self.current.index / self.steps) / self.request.persons)

    def task(self, k: int, others_joints: list[np.ndarray]) -> SamplingTask:
        """Person k's sampling task: noise from default_rng([seed, k]), explicit guidance toward their
        targets and apart from `others_joints`."""
        engine = self.engine
        return SamplingTask((1, self.frames, engine.feature_dim), np.random.default_rng([self.seed, k]),
                            steps=self.steps, guidance_scale=self.guidance_scale,
                            spatial_guidance=engine.guidance(self.targets[k], others_joints), sampler=engine.schedule)

    def resolve_targets(self, k: int, joints: list[np.ndarray]) -> None:
        """Person k's targets as positions, each contact at its other person's joint in `joints` (per
        person (T, 22, 3), the earlier persons at least; a contact with a person not in it is left out)."""
        self.resolved[k] = [(f, j, p if not isinstance(p, tuple) else joints[p[0]][f, p[1]])
                            for f, j, p in self.target_lists[k] if not isinstance(p, tuple) or p[0] < len(joints)]
        self.targets[k] = self.engine.target_arrays(self.resolved[k], self.frames)

    def start(self) -> None:
        k = len(self.joints)
        self.person_started = time.perf_counter()
        self.resolve_targets(k, self.joints)
        self.feeds = self.engine.person_feeds(self.vectors[k], self.frames, self.normalised, self.targets[k])
        self.current = self.task(k, self.joints)

    def next_calls(self) -> list[ModelCall]:
        return [self.feeds.with_step(*self.current.model_input())]

    def advance(self, outputs: list) -> None:
        self.current.advance(outputs[0])
        if self.current.done:
            k = len(self.joints)
            fit, z = self.fitted(k, self.current.x0[0])
            if k == 0 and self.targets[0] is None:  # the convention: person 0 starts at the origin facing +Z
                transform = first_frame_transform(fit.joints()[0])
                fit, z = self.moved(fit, z, transform)
            self.keep(fit, z, 1000 * (time.perf_counter() - self.person_started))
            if not self.done:
                self.start()

    def fitted(self, k: int, z: np.ndarray) -> tuple[SkeletonFit, np.ndarray]:
        """Person k's rigid skeleton for their sampled features z, with their targets reached."""
        features = denormalize(z, self.engine.mean, self.engine.std).astype(np.float64)
        fit = fit_skeleton(features_to_joints(features), features_to_rotations(features))
        return reach_targets(fit, self.resolved[k]), z

    def moved(self, fit: SkeletonFit, z: np.ndarray, transform) -> tuple[SkeletonFit, np.ndarray]:
        """The fit and its features under a rigid transform of the scene."""
        engine = self.engine
        fit = replace(fit, root=transform.points(fit.root), rotations=transform.apply(fit.root, fit.rotations)[1])
        features = denormalize(z, engine.mean, engine.std).astype(np.float64)
        return fit, normalize(transform_features(features, transform), engine.mean, engine.std).astype(np.float32)

    def keep(self, fit: SkeletonFit, z: np.ndarray, ms: float) -> None:
        self.normalised.append(z)
        self.rotations.append(fit.rotations[:, 1:])
        self.persons_ms.append(ms)
        self.joints.append(np.round(fit.joints(), OUTPUT_DECIMALS))

    def motion(self) -> Motion:
        results = []
        for target in self.request.targets:
            frame = target_frame(target, self.engine.fps, self.frames)
            place = target.position if target.contact is None else \
                self.joints[target.contact.person][frame, target.contact.joint_index]
            error = np.linalg.norm(self.joints[target.person][frame, target.joint_index] - place)
            results.append({**target.model_dump(), "joint_name": JOINT_NAMES[target.joint_index],
                            "resolved_frame": frame, "error": round(float(error), OUTPUT_DECIMALS)})
        timing = {"text_ms": round(self.text_ms, 1), "persons_ms": [round(ms, 1) for ms in self.persons_ms],
                  "total_ms": round(1000 * (time.perf_counter() - self.started), 1)}
        return Motion(self.engine.motion_id(self.request, self.seed), self.seed, self.engine.fps, self.texts,
                      self.joints, self.rotations, results, timing)


class ParallelJob(Job):
    """mode "parallel" (beyond the paper, which names it future work): every person is denoised in
    lockstep, one sampling loop whose every step is a batch of all persons. The first step runs the
    generation module for each; after it, person k's interaction module is conditioned on the other
    persons' x0 estimates of the previous step, the separation term keeps k's pelvis off theirs and
    k's contacts are placed on their joints. Without position targets the whole scene is moved so
    that person 0 starts at the origin facing +Z."""

    def start(self) -> None:
        for k in range(self.request.persons):  # contacts join once there are estimates to place them on
            self.resolve_targets(k, [])
        self.in_contact = {k for k, targets in enumerate(self.target_lists)  # persons with contacts to place
                           if any(isinstance(place, tuple) for *_, place in targets)}
        self.tasks = [self.task(k, []) for k in range(self.request.persons)]
        self.estimates: list[np.ndarray] | None = None  # per person, the last x0 (T, 262)

    @property
    def progress(self) -> float:
        return self.tasks[0].index / self.steps

    def next_calls(self) -> list[ModelCall]:
        calls = []
        for k, task in enumerate(self.tasks):
            others = [] if self.estimates is None or len(self.tasks) == 1 else \
                [z for j, z in enumerate(self.estimates) if j != k]
            feeds = self.engine.person_feeds(self.vectors[k], self.frames, others, self.targets[k])
            calls.append(feeds.with_step(*task.model_input()))
        return calls

    def advance(self, outputs: list) -> None:
        if self.estimates is not None:
            joints = [joint_positions(z, self.engine.mean, self.engine.std) for z in self.estimates]
            for k, task in enumerate(self.tasks):
                if k in self.in_contact:
                    self.resolve_targets(k, joints)
                elif not self.engine.separation:
                    continue  # nothing in k's guidance depends on the estimates
                others = [j for i, j in enumerate(joints) if i != k] if self.engine.separation else []
                task.spatial_guidance = self.engine.guidance(self.targets[k], others)
        for task, output in zip(self.tasks, outputs):
            task.advance(output)
        self.estimates = [task.x0[0] for task in self.tasks]
        if not self.tasks[0].done:
            return
        fits, fitted_joints = [], []
        for k, z in enumerate(self.estimates):  # contacts on the earlier persons' final skeletons
            self.resolve_targets(k, fitted_joints)
            fits.append(self.fitted(k, z))
            fitted_joints.append(fits[-1][0].joints())
        if all(t.contact is not None for t in self.request.targets):  # contacts survive a move of the scene
            transform = first_frame_transform(fits[0][0].joints()[0])
            fits = [self.moved(fit, z, transform) for fit, z in fits]
        loop_ms = 1000 * (time.perf_counter() - self.started) - self.text_ms
        for fit, z in fits:
            self.keep(fit, z, loop_ms)  # one shared loop: every person's time is all of it


def start_job(engine: Engine, request: MotionRequest) -> Job:
    return (ParallelJob if request.mode == "parallel" else Job)(engine, request)


# ---------------------------------------------------------------- the output formats
MEDIA_TYPES = {"json": "application/json", "glb": "model/gltf-binary", "bvh": "text/plain", "zip": "application/zip"}


def motion_json(motion: Motion, manifest: dict) -> dict:
    skeleton = manifest["skeleton"]
    return {"id": motion.id, "fps": motion.fps, "frames": motion.frames, "joint_names": skeleton["joint_names"],
            "parents": skeleton["parents"], "seed": motion.seed,
            "persons": [{"text": text, "joints": joints.tolist()} for text, joints in zip(motion.texts, motion.joints)],
            "targets": motion.targets, "timing": motion.timing}


def encode(motion: Motion, fmt: str, manifest: dict) -> tuple[bytes, str, str]:
    """(bytes, media type, file name) of the motion in one of the request formats."""
    if fmt == "json":
        body = json.dumps(motion_json(motion, manifest), separators=(",", ":")).encode()
        return body, MEDIA_TYPES["json"], f"{motion.id}.json"
    if fmt == "glb":
        data = write_glb(motion.joints, motion.fps, rotation_hints=motion.rotations)
        return data, MEDIA_TYPES["glb"], f"{motion.id}.glb"
    if len(motion.joints) == 1:
        return (write_bvh(motion.joints[0], motion.fps, motion.rotations[0]).encode(), MEDIA_TYPES["bvh"],
                f"{motion.id}.bvh")
    return write_bvh_zip(motion.joints, motion.fps, motion.rotations), MEDIA_TYPES["zip"], f"{motion.id}.zip"
