"""The service's runtime: a verified model bundle in onnxruntime (the text encoder and the two denoiser
sessions, and the text bank and its contacts, turns and heights where the bundle has them), which plans resolved
requests (model.request.GenerationRequest) and runs them as model.inference jobs. Nothing of HTTP: the routes
resolve their bodies (service/schemas.py resolve) before admission.

No torch anywhere on this path (tests/test_service.py imports it with torch made unimportable).
"""

from __future__ import annotations

import hashlib
import json
import time
from functools import partial
from pathlib import Path

import numpy as np
import onnxruntime as ort
from threadpoolctl import threadpool_limits
from tokenizers import Tokenizer

from export.bundle import GENERATION, INTERACTION, TEXT_ENCODER, TOKENIZER, BundleError, load_text_bank, verify_bundle
from model.contacts import plan_contacts
from model.diffusion import SOLVERS, is_guided
from model.heights import plan_heights
from model.inference import (
    GENERATION_MODULE,
    INTERACTION_MODULE,
    Intervals,
    Job,
    ModelCall,
    Motion,
    Pipeline,
    Plan,
    PlannedTarget,
    generate,
    partner_guided,
    partner_guided_at,
    start_job,
)
from model.request import GenerationRequest
from model.text_grounding import Grounding
from model.timeline import Segment, Window, segment_starts, timeline_windows
from model.turns import PlannedTurn, plan_turns

CLIP_SHAPE = ("loop", "in_place")  # request options that reshape the sampled clip (model/clip_shaping.py)
WIDE_GENERATION_ROWS = 8  # a generation-module batch of this many rows runs on the lane's threads (Denoisers)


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
    (each lane has its own, so that two lanes run at once without sharing a thread pool).

    The generation module runs a batch of fewer than WIDE_GENERATION_ROWS rows on one thread whatever
    `threads` says: so thin a call loses more to a second thread's wake-ups than it gains, and an idle
    pool would spin beside the interaction module's when the two alternate (partner guidance). Wider
    batches, and every interaction-module call (several times wider a row), run on `threads`
    (docs/performance.md). Both sessions give the same bytes.
    """

    def __init__(
        self,
        bundle_dir: Path,
        threads: int,
        memory_arena: bool = True,
        partner_guidance: float = 1.0,
        partner_intervals: Intervals | None = None,
    ):
        self.sessions = {
            GENERATION_MODULE: onnx_session(bundle_dir / GENERATION, 1, memory_arena),
            INTERACTION_MODULE: onnx_session(bundle_dir / INTERACTION, threads, memory_arena),
        }
        self.wide_generation = (
            onnx_session(bundle_dir / GENERATION, threads, memory_arena)
            if threads > 1
            else self.sessions[GENERATION_MODULE]
        )
        self.partner_guidance, self.partner_intervals = partner_guidance, partner_intervals

    def run(self, calls: list[ModelCall]) -> list:
        """Each call's (x0_cond, x0_uncond), or x0_cond of a 1-row call, the interaction module's under
        the bundle's partner guidance (model.inference.partner_guided)."""
        return partner_guided(self.run_batched, calls, self.partner_guidance, self.partner_intervals)

    def session(self, module: str, rows: int) -> ort.InferenceSession:
        wide = module == GENERATION_MODULE and rows >= WIDE_GENERATION_ROWS
        return self.wide_generation if wide else self.sessions[module]

    def run_batched(self, calls: list[ModelCall]) -> list:
        """Each call's outputs, running compatible calls (ModelCall.batch_key: same module, number of
        conditioning persons and frames) as one onnxruntime batch."""
        results: list = [None] * len(calls)
        groups: dict[tuple, list[int]] = {}
        for i, call in enumerate(calls):
            groups.setdefault(call.batch_key, []).append(i)
        for (module, _, _), members in groups.items():
            feeds = {name: np.concatenate([calls[i].feeds[name] for i in members]) for name in calls[members[0]].feeds}
            x0 = self.session(module, len(feeds["x_t"])).run(None, feeds)[0]
            row = 0
            for i in members:
                rows = x0[row : row + calls[i].rows]
                results[i] = (rows[:1], rows[1:]) if calls[i].rows == 2 else rows
                row += calls[i].rows
        return results


def held(turn: PlannedTurn, contacts) -> bool:
    """Whether the turning person touches another person meanwhile (a wrestle's grip, a dance hand in
    hand): the contact says how they stand to each other, and a turn of one alone would break it."""
    span = range(turn.base, turn.frames[-1] + 1)
    return any(
        c.person_a != c.person_b and turn.person in (c.person_a, c.person_b) and any(f in span for f in c.frames)
        for c in contacts
    )


class Engine:
    """grounding: condition on the bundle's training texts nearest a request's texts (model.text_grounding),
    where the bundle has a text bank; False conditions on the request's own embeddings."""

    def __init__(
        self, bundle_dir, threads: int = 2, separation: bool = True, grounding: bool = True, foot_locking: bool = True
    ):
        self.bundle_dir = bundle_dir = Path(bundle_dir)
        # numpy's BLAS on one thread, for the process: the sampler's numpy half multiplies small matrices,
        # and BLAS's idle threads spin on the cores that onnxruntime's threads then wait for.
        threadpool_limits(1, user_api="blas")
        self.manifest = manifest = verify_bundle(bundle_dir)  # raises BundleError naming the bad file
        self.max_frames = manifest.model_config.max_frames
        sampler = manifest.sampler
        self.default_steps, self.default_guidance = sampler.steps, sampler.guidance_scale
        self.pipeline = Pipeline(
            mean=manifest.mean,
            std=manifest.std,
            fps=manifest.fps,
            feature_dim=manifest.model_config.feature_dim,
            solver=SOLVERS[sampler.solver](sampler.num_train_steps),
            # The interaction module trained with hints (spatial.pt) also takes the targets as input.
            hinted=manifest.spatial_control,
            separation=separation,
            foot_locking=foot_locking,
            guidance_interval=sampler.guidance_interval,
        )
        self.tokenizer = Tokenizer.from_file(str(bundle_dir / TOKENIZER))
        # One thread: a request's few short texts gain next to nothing from a second, and the encoder runs
        # on the request's own thread beside the lanes, where an idle pool of its own would spin on their
        # cores.
        self.text_encoder = onnx_session(bundle_dir / TEXT_ENCODER, 1)
        self.partner_guidance, self.partner_intervals = sampler.partner_guidance, sampler.partner_intervals
        self.denoisers = self.new_denoisers(threads)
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

    def windows(self, request: GenerationRequest) -> list[Window]:
        """The windows the request's timeline is made in (model/timeline.py): one for a text that fits."""
        return timeline_windows([segment.frames for segment in request.segments], self.max_frames, self.fps)

    # ------------------------------------------------------------ a request as a plan
    def embed(self, texts: list[str]) -> np.ndarray:
        """(N, 384) sentence embeddings, one padded batch."""
        encodings = self.tokenizer.encode_batch(texts)
        ids = np.array([e.ids for e in encodings], dtype=np.int64)
        mask = np.array([e.attention_mask for e in encodings], dtype=np.int64)
        return self.text_encoder.run(None, {"input_ids": ids, "attention_mask": mask})[0]

    def conditioning(self, request: GenerationRequest) -> list[tuple[Segment, tuple[str, ...]]]:
        """Per segment of the request's timeline: per person, their text, (enc(person text) + enc(scene
        text)) / 2 (the manifest's rule) with each embedding grounded in the text bank where there is one,
        and the bank texts it was grounded in; and the bank texts the scene text was grounded in. Every
        distinct text is embedded once, in one batch."""
        unique = list(
            dict.fromkeys(text for segment in request.segments for text in (segment.text, *segment.person_texts))
        )
        embedded = self.embed(unique)
        groundings = (
            self.text_bank.ground(unique, embedded)
            if self.text_bank is not None
            else [Grounding(vector, ()) for vector in embedded]
        )
        by_text = dict(zip(unique, groundings))
        segments = []
        for segment in request.segments:
            scene, texts = by_text[segment.text], list(segment.person_texts)
            segments.append(
                (
                    Segment(
                        segment.frames,
                        texts,
                        [(by_text[t].vector + scene.vector) / 2 for t in texts],
                        [tuple(dict.fromkeys(by_text[t].neighbours + scene.neighbours)) for t in texts],
                    ),
                    scene.neighbours,
                )
            )
        return segments

    @staticmethod
    def per_segment(segments: list[tuple[Segment, tuple[str, ...]]], plan_segment) -> tuple:
        """plan_segment(segment, the bank texts its scene text grounds in) for each segment of the timeline,
        each planned contact, turn or height moved to the segment's place in the clip."""
        planned = []
        for start, (segment, scene_texts) in zip(segment_starts([s.frames for s, _ in segments]), segments):
            planned += [item.moved(start) for item in plan_segment(segment, scene_texts)]
        return tuple(planned)

    def planned_contacts(self, request: GenerationRequest, segments: list[tuple[Segment, tuple[str, ...]]]):
        """The contacts of the bank texts each segment's scene text grounds in (model.contacts.plan_contacts),
        unless the request turns planning off or brings targets of its own."""
        if not request.plan_contacts or request.targets or self.text_bank is None:
            return ()
        bank, persons, fps = self.text_bank, request.persons, self.fps
        return self.per_segment(
            segments, lambda segment, texts: plan_contacts(bank.contacts_of(texts), persons, segment.frames, fps)
        )

    def planned_turns(self, request: GenerationRequest, segments: list[tuple[Segment, tuple[str, ...]]]):
        """The turns of the bank texts each segment's scene text grounds in (model.turns.plan_turns), each
        from its segment's first frame, unless the request turns planning off, brings targets of its own
        or loops (a looped clip ends facing where it starts)."""
        if not request.plan_turns or request.targets or request.loop or self.text_bank is None:
            return ()
        bank, persons, fps = self.text_bank, request.persons, self.fps
        return self.per_segment(
            segments, lambda segment, texts: plan_turns(bank.turns_of(texts), persons, segment.frames, fps)
        )

    def planned_heights(self, request: GenerationRequest, segments: list[tuple[Segment, tuple[str, ...]]]):
        """The pelvis heights of the bank texts each segment's scene text grounds in
        (model.heights.plan_heights), unless the request turns planning off or brings targets of its own."""
        if not request.plan_heights or request.targets or self.text_bank is None:
            return ()
        bank, persons, fps = self.text_bank, request.persons, self.fps
        return self.per_segment(
            segments, lambda segment, texts: plan_heights(bank.heights_of(texts), persons, segment.frames, fps)
        )

    def motion_id(self, request: GenerationRequest) -> str:
        """Names the motion, not the call: the model, the resolved request and its seed, the clip's shape
        where it is asked for, and a server setting that moves the motion off the bundle's own."""
        shape = {name: getattr(request, name) for name in CLIP_SHAPE if getattr(request, name)}
        key = [self.manifest.content_sha256, request.identity(), request.seed]
        key += [variant for variant in (self.variant, shape) if variant]
        return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]

    def plan(self, request: GenerationRequest) -> Plan:
        """The request as the jobs take it: its texts embedded and grounded, its contacts planned."""
        started = time.perf_counter()
        segments = self.conditioning(request)
        first = segments[0][0]
        text_ms = 1000 * (time.perf_counter() - started)
        targets = tuple(
            PlannedTarget(
                person=t.person,
                joint=t.joint,
                frame=t.frame,
                contact=t.contact,
                echo=t.echo,
                position=None if t.position is None else list(t.position),
            )
            for t in request.targets
        )
        contacts = self.planned_contacts(request, segments)
        return Plan(
            motion_id=self.motion_id(request),
            seed=request.seed,
            persons=request.persons,
            frames=request.frames,
            steps=request.steps,
            guidance_scale=request.guidance,
            mode=request.mode,
            texts=first.texts,
            vectors=first.vectors,
            grounded_in=first.grounded_in,
            targets=targets,
            text_ms=text_ms,
            loop=request.loop,
            in_place=request.in_place,
            contacts=contacts,
            turns=tuple(turn for turn in self.planned_turns(request, segments) if not held(turn, contacts)),
            heights=self.planned_heights(request, segments),
            segments=tuple(segment for segment, _ in segments) if request.timeline else (),
            max_window=self.max_frames,
        )

    def new_denoisers(self, threads: int, memory_arena: bool = True) -> Denoisers:
        """Sessions of the bundle's two denoisers for one batcher lane, under its partner guidance."""
        return Denoisers(self.bundle_dir, threads, memory_arena, self.partner_guidance, self.partner_intervals)

    def partnered_steps(self, request: GenerationRequest) -> tuple[int, int]:
        """How many of the request's sampler steps add partner guidance's generation call to each
        interaction call: (those with classifier-free guidance's two rows, those with one)."""
        two_rows = one_row = 0
        for t in self.pipeline.solver.timesteps(request.steps):
            if partner_guided_at(int(t), self.partner_guidance, self.partner_intervals):
                if is_guided(int(t), request.guidance, self.pipeline.guidance_interval):
                    two_rows += 1
                else:
                    one_row += 1
        return two_rows, one_row

    def guided_steps(self, request: GenerationRequest) -> int:
        """How many of the request's sampler steps run classifier-free guidance (two model rows a call;
        the others one)."""
        return sum(
            is_guided(int(t), request.guidance, self.pipeline.guidance_interval)
            for t in self.pipeline.solver.timesteps(request.steps)
        )

    # ------------------------------------------------------------ running plans
    def start_job(self, request: GenerationRequest) -> Job:
        return start_job(self.pipeline, self.plan(request))

    def run(self, calls: list[ModelCall]) -> list:
        return self.denoisers.run(calls)

    def generate(self, request: GenerationRequest) -> Motion:
        """The whole request in this thread (the batcher batches many jobs)."""
        return self.generate_many([request])[0]

    def generate_many(self, requests: list[GenerationRequest], in_flight: int = 32) -> list[Motion]:
        """Many requests in this thread, `in_flight` jobs at a time, their model calls batched as the
        batcher batches them (the evaluation and the CLI tools that measure a bundle use this)."""
        return generate(self.run, [partial(self.start_job, request) for request in requests], in_flight)
