"""The service's runtime: a verified model bundle in onnxruntime (the text encoder and the two denoiser
sessions, and the text bank and its contacts where the bundle has them), which plans validated requests and runs them as
model.inference jobs.

No torch anywhere on this path (tests/test_service.py imports it with torch made unimportable).
"""
from __future__ import annotations

import hashlib
import json
import secrets
import time
from dataclasses import replace
from functools import partial
from pathlib import Path

import numpy as np
import onnxruntime as ort
from tokenizers import Tokenizer

from export.bundle import GENERATION, INTERACTION, TEXT_ENCODER, TOKENIZER, BundleError, load_text_bank, verify_bundle
from model.contacts import plan_contacts
from model.diffusion import SOLVERS, is_guided
from model.inference import (
    GENERATION_MODULE,
    INTERACTION_MODULE,
    Job,
    ModelCall,
    Motion,
    Pipeline,
    Plan,
    PlannedTarget,
    generate,
    partner_guided,
    start_job,
)
from model.text_grounding import Grounding
from model.timeline import Segment, Window, segment_starts, timeline_windows
from service.schemas import DEFAULT_MAX_DURATION, MAX_SEED, Limits, MotionRequest, segment_frames, target_frame

CLIP_SHAPE = ("loop", "in_place")  # request options that reshape the sampled clip (model/clip_shaping.py)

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
    """A bundle's two denoiser sessions, a model.inference.Denoiser: the model calls of one batcher lane
    (each lane has its own, so that two lanes run at once without sharing a thread pool)."""

    def __init__(self, bundle_dir: Path, threads: int, memory_arena: bool = True, partner_guidance: float = 1.0):
        self.sessions = {GENERATION_MODULE: onnx_session(bundle_dir / GENERATION, threads, memory_arena),
                         INTERACTION_MODULE: onnx_session(bundle_dir / INTERACTION, threads, memory_arena)}
        self.partner_guidance = partner_guidance

    def run(self, calls: list[ModelCall]) -> list:
        """Each call's (x0_cond, x0_uncond), or x0_cond of a 1-row call, the interaction module's under
        the bundle's partner guidance (model.inference.partner_guided)."""
        return partner_guided(self.run_batched, calls, self.partner_guidance)

    def run_batched(self, calls: list[ModelCall]) -> list:
        """Each call's outputs, running compatible calls (same module and number of conditioning persons)
        as one onnxruntime batch, frames padded to the longest with the masks off."""
        results: list = [None] * len(calls)
        groups: dict[tuple, list[int]] = {}
        for i, call in enumerate(calls):
            groups.setdefault(call.batch_key, []).append(i)
        for (module, _), members in groups.items():
            longest = max(calls[i].frames for i in members)
            feeds = {name: np.concatenate([calls[i].padded(name, longest) for i in members])
                     for name in calls[members[0]].feeds}
            x0 = self.sessions[module].run(None, feeds)[0]
            row = 0
            for i in members:
                rows = x0[row:row + calls[i].rows, :calls[i].frames]
                results[i] = (rows[:1], rows[1:]) if calls[i].rows == 2 else rows
                row += calls[i].rows
        return results


class Engine:
    """grounding: condition on the bundle's training texts nearest a request's texts (model.text_grounding),
    where the bundle has a text bank; False conditions on the request's own embeddings."""

    def __init__(self, bundle_dir, threads: int = 2, separation: bool = True, grounding: bool = True,
                 foot_locking: bool = True):
        self.bundle_dir = bundle_dir = Path(bundle_dir)
        self.manifest = manifest = verify_bundle(bundle_dir)  # raises BundleError naming the bad file
        self.max_frames = manifest.model_config.max_frames
        sampler = manifest.sampler
        self.default_steps, self.default_guidance = sampler.steps, sampler.guidance_scale
        self.pipeline = Pipeline(
            mean=manifest.mean, std=manifest.std, fps=manifest.fps, feature_dim=manifest.model_config.feature_dim,
            solver=SOLVERS[sampler.solver](sampler.num_train_steps),
            # The interaction module trained with hints (spatial.pt) also takes the targets as input.
            hinted=manifest.spatial_control,
            separation=separation, foot_locking=foot_locking, guidance_interval=sampler.guidance_interval)
        self.tokenizer = Tokenizer.from_file(str(bundle_dir / TOKENIZER))
        self.text_encoder = onnx_session(bundle_dir / TEXT_ENCODER, threads)
        self.partner_guidance = sampler.partner_guidance
        self.denoisers = Denoisers(bundle_dir, threads, partner_guidance=self.partner_guidance)
        record = manifest.text_grounding
        self.text_bank = load_text_bank(bundle_dir, manifest) if grounding else None
        self.variant = {}  # settings that move the motion off the bundle's own: motion ids tell them apart
        if not separation:
            self.variant["separation"] = False
        if record and not grounding:
            self.variant["grounding"] = False
        if not foot_locking:
            self.variant["foot_locking"] = False

    @property
    def fps(self) -> int:
        return self.pipeline.fps

    @property
    def feature_dim(self) -> int:
        return self.pipeline.feature_dim

    def limits(self, max_persons: int, max_steps: int, max_duration: float = DEFAULT_MAX_DURATION) -> Limits:
        return Limits(fps=self.fps, max_frames=self.max_frames, max_persons=max_persons, max_steps=max_steps,
                      max_duration=max_duration)

    def windows(self, request: MotionRequest) -> list[Window]:
        """The windows the request's timeline is made in (model/timeline.py): one for a text that fits."""
        return timeline_windows(segment_frames(request, self.fps), self.max_frames, self.fps)

    # ------------------------------------------------------------ a request as a plan
    def embed(self, texts: list[str]) -> np.ndarray:
        """(N, 384) sentence embeddings, one padded batch."""
        encodings = self.tokenizer.encode_batch(texts)
        ids = np.array([e.ids for e in encodings], dtype=np.int64)
        mask = np.array([e.attention_mask for e in encodings], dtype=np.int64)
        return self.text_encoder.run(None, {"input_ids": ids, "attention_mask": mask})[0]

    def conditioning(self, request: MotionRequest) -> list[tuple[Segment, tuple[str, ...]]]:
        """Per segment of the request's timeline: per person, their text, (enc(person text) + enc(scene
        text)) / 2 (the manifest's rule) with each embedding grounded in the text bank where there is one,
        and the bank texts it was grounded in; and the bank texts the scene text was grounded in. Every
        distinct text is embedded once, in one batch."""
        timeline = request.timeline
        person_texts = [segment.person_texts or [segment.text] * request.persons for segment in timeline]
        unique = list(dict.fromkeys(text for segment, texts in zip(timeline, person_texts)
                                    for text in (segment.text, *texts)))
        embedded = self.embed(unique)
        groundings = self.text_bank.ground(unique, embedded) if self.text_bank is not None \
            else [Grounding(vector, ()) for vector in embedded]
        by_text = dict(zip(unique, groundings))
        segments = []
        for frames, segment, texts in zip(segment_frames(request, self.fps), timeline, person_texts):
            scene = by_text[segment.text]
            segments.append((Segment(frames, texts, [(by_text[t].vector + scene.vector) / 2 for t in texts],
                                     [tuple(dict.fromkeys(by_text[t].neighbours + scene.neighbours)) for t in texts]),
                             scene.neighbours))
        return segments

    def planned_contacts(self, request: MotionRequest, segments: list[tuple[Segment, tuple[str, ...]]]):
        """The contacts of the bank texts each segment's scene text grounds in (model.contacts.plan_contacts),
        on the whole clip's frames, unless the request turns planning off or brings targets of its own."""
        if request.contacts == "none" or request.targets or self.text_bank is None:
            return ()
        planned = []
        for start, (segment, scene_texts) in zip(segment_starts([s.frames for s, _ in segments]), segments):
            planned += [replace(contact, frames=tuple(start + f for f in contact.frames)) for contact in
                        plan_contacts(self.text_bank.contacts_of(scene_texts), request.persons, segment.frames,
                                      self.fps)]
        return tuple(planned)

    def motion_id(self, request: MotionRequest, seed: int) -> str:
        """Names the motion, not the call: the model, the request (its format and rig aside) and the seed."""
        # The clip's shape joins the key only where it is asked for, so the ids of plain requests stay.
        # A text request's key has no segments field, so that the ids of requests from before timelines stay.
        exclude = {"format", "rig", "seed", *CLIP_SHAPE, *(("segments",) if request.segments is None else ())}
        key = [self.manifest.content_sha256, request.model_dump(exclude=exclude), seed]
        shape = {name: getattr(request, name) for name in CLIP_SHAPE if getattr(request, name)}
        key += [variant for variant in (self.variant, shape) if variant]
        key = json.dumps(key, sort_keys=True)
        return hashlib.sha256(key.encode()).hexdigest()[:16]

    def plan(self, request: MotionRequest) -> Plan:
        """The request in the model's units: its texts embedded, a seed drawn where it has none, the
        steps and guidance defaulted to the bundle's, every target resolved to a frame and joint."""
        started = time.perf_counter()
        seed = request.seed if request.seed is not None else secrets.randbelow(MAX_SEED + 1)
        segments = self.conditioning(request)
        frames = sum(segment.frames for segment, _ in segments)
        first = segments[0][0]
        text_ms = 1000 * (time.perf_counter() - started)
        targets = tuple(PlannedTarget(
            person=t.person, joint=t.joint_index, frame=target_frame(t, self.fps, frames), position=t.position,
            contact=None if t.contact is None else (t.contact.person, t.contact.joint_index), echo=t.model_dump())
            for t in request.targets)
        return Plan(motion_id=self.motion_id(request, seed), seed=seed, persons=request.persons, frames=frames,
                    steps=request.steps or self.default_steps,
                    guidance_scale=request.guidance if request.guidance is not None else self.default_guidance,
                    mode=request.mode, texts=first.texts, vectors=first.vectors, grounded_in=first.grounded_in,
                    targets=targets, text_ms=text_ms, loop=request.loop, in_place=request.in_place,
                    contacts=self.planned_contacts(request, segments),
                    segments=tuple(segment for segment, _ in segments) if request.segments else (),
                    max_window=self.max_frames)

    def guided_steps(self, request: MotionRequest) -> int:
        """How many of the request's sampler steps run classifier-free guidance (two model rows a call;
        the others one)."""
        steps = request.steps or self.default_steps
        scale = request.guidance if request.guidance is not None else self.default_guidance
        return sum(is_guided(int(t), scale, self.pipeline.guidance_interval)
                   for t in self.pipeline.solver.timesteps(steps))

    # ------------------------------------------------------------ running plans
    def start_job(self, request: MotionRequest) -> Job:
        return start_job(self.pipeline, self.plan(request))

    def run(self, calls: list[ModelCall]) -> list:
        return self.denoisers.run(calls)

    def generate(self, request: MotionRequest) -> Motion:
        """The whole request in this thread (the batcher batches many jobs)."""
        return self.generate_many([request])[0]

    def generate_bodies(self, bodies: list[dict], in_flight: int = 32) -> list[Motion]:
        """generate_many of request bodies (JSON-like dicts, validated here as the API validates them): what
        the evaluation sends, so that it needs nothing of the service but this engine."""
        return self.generate_many([MotionRequest.model_validate(body) for body in bodies], in_flight)

    def generate_many(self, requests: list[MotionRequest], in_flight: int = 32) -> list[Motion]:
        """Many requests in this thread, `in_flight` jobs at a time, their model calls batched as the
        batcher batches them (the CLI tools that measure a bundle use this)."""
        return generate(self.run, [partial(self.start_job, request) for request in requests], in_flight)
