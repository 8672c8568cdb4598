"""`freemotion eval --bundle DIR`: the evaluation of a model bundle through the service's own engine
(its model.inference jobs on the bundle's onnxruntime sessions: the skeleton fit, the separation term,
the recentring and the targets reached on the fitted skeleton), so that every figure is of the motion
users get. The engine comes in from the command (a ServingEngine: this module imports nothing of the
service). Requests are built from the corpus's held-out clips as a user would send them, JSON-like
bodies with the scene text and the per-person texts, and their model calls batched across requests as
the service's batcher does.
Every part is repeated over seeds (each request's seed is drawn from the eval seed; test clips and
targets stay fixed) and reported as mean +- 1.96 std / sqrt(n).

1. Text-to-motion, on the first `clips` clips of the test split with one person ("single") and with
   two ("pair"). The evaluator embeds each clip's first scene text and its motion (1 or 2 persons),
   the served motion through the features of its joints (model.features.motion_to_features).
     Real                     the test clips' own motions;
     generation module only   (pair) each person served alone, in a one-person request of their text;
     full model               the request of the clip, mode "recursive" (the paper's);
     full model, parallel mode  (pair, with `parallel`) the same request, mode "parallel".
   FID of every row is against as many real clips of the val split, so Real's FID is the floor that
   two samples of real motion set. R-precision in batches of `r_precision_batch`, the clip order
   shuffled per seed; MM Dist; Diversity over min(300, N) pairs; MModality over `mm_generations`
   extra samples of each of the first `mm_prompts` clips.
2. Spatial control, on the first `spatial_clips` single clips (the person) and pair clips (person 2
   of a two-person request; person 1 is generated from their text). Targets from the real motion: even
   clips the pelvis at up to MAX_TARGETS evenly spaced frames (the API's limit), odd clips one random
   joint of pelvis/feet/head/wrists at `keyframes` random frames. The bundle serves them as the API
   does: explicit guidance, the hint encoder where the bundle has one, and the skeleton fit that reaches
   them. Average error (m), trajectory and location error at 0.2 / 0.5 m, foot skating (also of the
   real motions).
3. Groups: the first `group_clips` 3- and 4-person test clips served in both modes; the fraction of
   frames with two pelvises closer than 0.3 m, and the real clips'.
4. The semantic probes (model/evaluation/probes.py), `probe_seconds` long, in both modes.
5. The motion check (model/evaluation/motion_goals.py): walk and run speed, jump rise, squat drop and wave
   height of prompts worded unlike the corpus, against the corpus's own ("motion"); and the same kinds
   worded in verbs the corpus never uses ("unseen": how far the text conditioning generalises).

Clips longer than the bundle's max_frames are cut to it (the generated and the real motion alike).
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import torch

from model.data.loaders.interhuman import iter_interhuman
from model.evaluation import metrics, motion_goals
from model.evaluation.evaluator import load_evaluator, sentence_embeddings
from model.evaluation.probes import PROBES, format_probe_table, pass_count, run_probes
from model.features import features_to_joints, motion_to_features
from model.inference import MAX_SEED, MAX_TARGETS, SCENE_HEIGHT, Motion
from model.request import GenerationRequest, SegmentRequest, TargetRequest
from model.skeleton import HINT_JOINTS, JOINT_NAMES, NUM_JOINTS

# Streams of np.random.default_rng([seed, STREAM, ...]): each part draws its own request seeds.
(ORDER_STREAM, TEXT_STREAM, SPATIAL_STREAM, GROUP_STREAM, PROBE_STREAM, HINT_STREAM, CHECK_STREAM, UNSEEN_STREAM) = (
    range(1, 9)
)
TRAJECTORY, KEYFRAMES = "pelvis trajectory", "keyframes"
REAL, GENERATION_ONLY, FULL, PARALLEL = "Real", "generation module only", "full model", "full model, parallel mode"
SERVED = "served"
MODES = {FULL: "recursive", PARALLEL: "parallel"}


# The evaluation's parts, in the order they run (`parts` picks some for a quick check).
PARTS = ("motion", "unseen", "single", "pair", "spatial_single", "spatial_pair", "groups", "probes")


@dataclass(frozen=True)
class EvalConfig:
    seeds: int = 3
    clips: int = 96  # per text-to-motion set
    spatial_clips: int = 32  # per spatial set (target kinds alternate over them)
    group_clips: int = 16  # per group size (3 and 4 persons)
    steps: int | None = None  # sampler steps; None: the bundle's default, as served
    guidance_scale: float | None = None  # None: the bundle's default, as served
    parallel: bool = True  # also the rows of mode "parallel" (pair, groups, probes)
    batch: int = 32  # requests in flight at once, their model calls batched
    r_precision_batch: int = 32
    mm_prompts: int = 8
    mm_generations: int = 4
    keyframes: int = 5
    probe_seconds: float = 6.0  # 120 frames: the longest training window
    check_seeds: int = 10  # the motion checks' seeds per prompt: with fewer, a median near a goal flips
    threads: int = 2
    split: str = "test"
    reference_split: str = "val"
    parts: tuple[str, ...] = PARTS

    def __post_init__(self):
        unknown = sorted(set(self.parts) - set(PARTS))
        if unknown or not self.parts:
            raise ValueError(
                f"parts must be some of {', '.join(PARTS)}" + (f", not {', '.join(unknown)}" if unknown else "")
            )
        if self.clips < self.r_precision_batch:
            raise ValueError(f"clips ({self.clips}) must be at least one R-precision batch ({self.r_precision_batch})")
        if self.mm_generations < 2 or not 1 <= self.mm_prompts <= self.clips:
            raise ValueError("MModality needs 1..clips prompts and at least 2 generations each")


# ---------------------------------------------------------------- serving
class SamplerRecord(Protocol):
    def to_dict(self) -> dict: ...


class BundleManifest(Protocol):
    """What the evaluation reports of the bundle it scores (export.bundle.Manifest is one)."""

    files: dict
    training: dict
    sampler: SamplerRecord


class ServingEngine(Protocol):
    """What the evaluation needs of the service's engine (service.engine.Engine is one)."""

    bundle_dir: Path
    fps: int
    max_frames: int
    default_steps: int
    default_guidance: float
    manifest: BundleManifest

    def generate_many(self, requests: list[GenerationRequest], in_flight: int) -> list[Motion]: ...


class Server:
    """The engine with the evaluation's sampler settings: requests in, served motions out."""

    def __init__(self, engine: ServingEngine, cfg: EvalConfig):
        self.engine, self.cfg = engine, cfg

    @property
    def fps(self) -> int:
        return self.engine.fps

    def request(
        self,
        text: str,
        frames: int,
        seed: int,
        persons: int = 1,
        person_texts: list[str] | None = None,
        mode: str = "recursive",
        targets: tuple[TargetRequest, ...] = (),
    ) -> GenerationRequest:
        """What a user's request for this clip resolves to: the served model's steps and guidance unless the
        evaluation names its own, planned contacts as served."""
        cfg, engine = self.cfg, self.engine
        return GenerationRequest(
            segments=(SegmentRequest(text, frames, tuple(person_texts or [text] * persons)),),
            persons=persons,
            seed=seed,
            steps=cfg.steps or engine.default_steps,
            guidance=cfg.guidance_scale if cfg.guidance_scale is not None else engine.default_guidance,
            mode=mode,
            targets=tuple(targets),
        )

    def serve(self, requests: list[GenerationRequest]) -> list[Motion]:
        return self.engine.generate_many(requests, self.cfg.batch)

    def features(self, motion: Motion) -> list[np.ndarray]:
        """Per person, the (T, 262) features of the served joints (the evaluator's input)."""
        root = np.broadcast_to(np.eye(3), (motion.frames, 1, 3, 3))
        return [
            motion_to_features(joints, np.concatenate([root, rotations], axis=1), self.fps)
            for joints, rotations in zip(motion.joints, motion.rotations)
        ]


def request_seed(*stream) -> int:
    return int(np.random.default_rng(list(stream)).integers(MAX_SEED + 1))


# ---------------------------------------------------------------- data
@dataclass
class Clip:
    """One held-out clip: per person raw (T, 262) features, its texts."""

    persons: list[np.ndarray]
    scene_text: str
    person_texts: list[str] | None  # the first line of each person's annotation, if every person has one

    @property
    def frames(self) -> int:
        return len(self.persons[0])

    def joints(self, person: int) -> np.ndarray:
        return features_to_joints(self.persons[person].astype(np.float64))


def first_clips(corpus, split: str, wanted: dict[int, int], max_frames: int) -> dict[int, list[Clip]]:
    """The first wanted[P] clips of `split` with P persons and a scene text, cut to max_frames."""
    found = {persons: [] for persons in wanted}
    for record in iter_interhuman(corpus, split):
        persons = len(record.features)
        if record.scene_texts and persons in found and len(found[persons]) < wanted[persons]:
            texts = [lines[0] for lines in record.person_texts if lines]
            found[persons].append(
                Clip(
                    [f[:max_frames] for f in record.features],
                    record.scene_texts[0],
                    texts if len(texts) == persons else None,
                )
            )
        if all(len(found[p]) >= n for p, n in wanted.items()):
            break
    return found


def summary(values) -> dict:
    mean, half_width = metrics.summarize(values)
    return {"values": [float(v) for v in values], "mean": mean, "ci95": half_width}


def summarize_rows(rows: dict) -> dict:
    return {name: {metric: summary(values) for metric, values in row.items()} for name, row in rows.items()}


# ---------------------------------------------------------------- 1. text-to-motion
def embedding_metrics(text, motion, reference, order, rng, cfg: EvalConfig) -> dict[str, float]:
    top = metrics.r_precision(text[order], motion[order], cfg.r_precision_batch)
    return {
        "r_precision_top1": top[0],
        "r_precision_top2": top[1],
        "r_precision_top3": top[2],
        "fid": metrics.frechet_distance(motion, reference),
        "mm_dist": metrics.matching_distance(text, motion),
        "diversity": metrics.diversity(motion, min(300, len(motion)), rng),
    }


def served_scenes(server: Server, procedure: str, clips: list[Clip], seed: int, stream: int) -> list[list[np.ndarray]]:
    """Per clip, the served persons' features: one request per clip in the procedure's mode, or (generation
    module only) one single-person request per person."""
    if procedure == GENERATION_ONLY:
        flat = [(c, p) for c, clip in enumerate(clips) for p in range(len(clip.persons))]
        requests = [
            server.request(
                clips[c].scene_text,
                clips[c].frames,
                request_seed(seed, stream, c, p),
                person_texts=clips[c].person_texts and [clips[c].person_texts[p]],
            )
            for c, p in flat
        ]
        scenes = [[] for _ in clips]
        for (c, _), motion in zip(flat, server.serve(requests)):
            scenes[c] += server.features(motion)
        return scenes
    requests = [
        server.request(
            clip.scene_text,
            clip.frames,
            request_seed(seed, stream, c),
            len(clip.persons),
            clip.person_texts,
            MODES[procedure],
        )
        for c, clip in enumerate(clips)
    ]
    return [server.features(motion) for motion in server.serve(requests)]


def text_to_motion(
    server: Server, evaluator, text_vectors, clips: list[Clip], reference: list[Clip], seeds, cfg: EvalConfig
) -> dict:
    persons = len(clips[0].persons)
    if len(clips) < cfg.r_precision_batch or len(reference) < 2:
        raise ValueError(
            f"{persons}-person set: {len(clips)} {cfg.split} clips (R-precision needs "
            f"{cfg.r_precision_batch}) and {len(reference)} {cfg.reference_split} clips (FID needs 2)"
        )
    text = evaluator.embed_text(np.stack([text_vectors[c.scene_text] for c in clips]))
    reference_motion = evaluator.embed_motion([c.persons for c in reference])
    real_motion = evaluator.embed_motion([c.persons for c in clips])
    procedures = [FULL] if persons == 1 else [GENERATION_ONLY, FULL] + ([PARALLEL] if cfg.parallel else [])
    repeated_clips = [clips[i] for i in range(cfg.mm_prompts) for _ in range(cfg.mm_generations)]
    rows = defaultdict(lambda: defaultdict(list))
    for seed in seeds:
        order = np.random.default_rng([seed, ORDER_STREAM]).permutation(len(clips))
        rng = np.random.default_rng([seed, ORDER_STREAM])
        measured = {REAL: embedding_metrics(text, real_motion, reference_motion, order, rng, cfg)}
        for name in procedures:
            motion = evaluator.embed_motion(served_scenes(server, name, clips, seed, TEXT_STREAM))
            measured[name] = embedding_metrics(text, motion, reference_motion, order, rng, cfg)
            repeated = evaluator.embed_motion(served_scenes(server, name, repeated_clips, seed, TEXT_STREAM + 100))
            measured[name]["mmodality"] = metrics.multimodality(
                repeated.reshape(cfg.mm_prompts, cfg.mm_generations, -1), rng=rng
            )
        for name, values in measured.items():
            for metric, value in values.items():
                rows[name][metric].append(value)
    return {
        "persons": persons,
        "clips": len(clips),
        "reference_clips": len(reference),
        "mmodality_samples": f"{cfg.mm_prompts} prompts x {cfg.mm_generations}",
        "rows": summarize_rows(rows),
    }


# ---------------------------------------------------------------- 2. spatial control
def draw_targets(joints: list[np.ndarray], cfg: EvalConfig) -> list[tuple[str, np.ndarray]]:
    """(kind, (T, 22) mask) per clip: the pelvis at up to MAX_TARGETS evenly spaced frames for even clips;
    one of HINT_JOINTS at `keyframes` random frames for odd ones. Fixed (not per seed), so seeds differ
    only in noise."""
    drawn = []
    for i, motion in enumerate(joints):
        mask = np.zeros((len(motion), NUM_JOINTS), dtype=bool)
        if i % 2 == 0:
            frames = np.linspace(0, len(motion) - 1, min(len(motion), MAX_TARGETS)).round().astype(int)
            mask[np.unique(frames), 0] = True
            drawn.append((TRAJECTORY, mask))
        else:
            rng = np.random.default_rng([HINT_STREAM, i])
            frames = rng.choice(len(motion), min(cfg.keyframes, len(motion)), replace=False)
            mask[frames, rng.choice(HINT_JOINTS)] = True
            drawn.append((KEYFRAMES, mask))
    return drawn


def scene_clamped(joints: np.ndarray) -> np.ndarray:
    """Real joints as targets: heights clamped into the scene (a foot may dip below the floor)."""
    positions = joints.copy()
    positions[..., 1] = positions[..., 1].clip(0.0, SCENE_HEIGHT)
    return positions


def targets_of(joints: np.ndarray, mask: np.ndarray, person: int) -> tuple[TargetRequest, ...]:
    """Targets for the masked joints at their real positions, as a user's would be."""
    positions = scene_clamped(joints)
    return tuple(
        TargetRequest(
            person,
            int(j),
            int(f),
            tuple(positions[f, j].tolist()),
            echo={"person": person, "joint": JOINT_NAMES[j], "frame": int(f), "position": positions[f, j].tolist()},
        )
        for f, j in zip(*np.nonzero(mask))
    )


def spatial_control(server: Server, clips: list[Clip], target: int, seeds, cfg: EvalConfig) -> dict:
    """Person `target` of a request of each clip's first target + 1 persons, with targets from its real
    motion (person 1 of a pair request is generated from their text)."""
    real = [clip.joints(target) for clip in clips]
    drawn = draw_targets(real, cfg)
    references = [scene_clamped(joints) for joints in real]
    targets = [targets_of(joints, mask, target) for joints, (_, mask) in zip(real, drawn)]
    kinds = {kind: [i for i, (k, _) in enumerate(drawn) if k == kind] for kind in (TRAJECTORY, KEYFRAMES)}
    kinds = {kind: chosen for kind, chosen in kinds.items() if chosen}
    rows = {kind: defaultdict(lambda: defaultdict(list)) for kind in kinds}
    for seed in seeds:
        requests = []
        for i, clip in enumerate(clips):
            texts = clip.person_texts and clip.person_texts[: target + 1]
            requests.append(
                server.request(
                    clip.scene_text,
                    clip.frames,
                    request_seed(seed, SPATIAL_STREAM, target, i),
                    target + 1,
                    texts,
                    targets=targets[i],
                )
            )
        joints = [motion.joints[target] for motion in server.serve(requests)]
        for kind, chosen in kinds.items():
            rows[kind][REAL]["foot_skating"].append(metrics.foot_skating_ratio([real[i] for i in chosen], server.fps))
            errors = metrics.spatial_control_errors(
                [joints[i] for i in chosen], [references[i] for i in chosen], [drawn[i][1] for i in chosen]
            )
            errors["foot_skating"] = metrics.foot_skating_ratio([joints[i] for i in chosen], server.fps)
            for metric, value in errors.items():
                rows[kind][SERVED][metric].append(value)
    return {
        "person": target + 1,
        "clips": {kind: len(chosen) for kind, chosen in kinds.items()},
        "rows": {kind: summarize_rows(kind_rows) for kind, kind_rows in rows.items()},
    }


# ---------------------------------------------------------------- 3. groups
def groups(server: Server, clips_by_size: dict[int, list[Clip]], seeds, cfg: EvalConfig) -> dict:
    result = {}
    procedures = [FULL] + ([PARALLEL] if cfg.parallel else [])
    for size, clips in clips_by_size.items():
        if not clips:
            continue
        real = metrics.root_proximity_fraction([[clip.joints(p) for p in range(size)] for clip in clips])
        result[str(size)] = {"clips": len(clips), REAL: real}
        for name in procedures:
            generated = []
            for seed in seeds:
                requests = [
                    server.request(
                        clip.scene_text,
                        clip.frames,
                        request_seed(seed, GROUP_STREAM, size, c),
                        size,
                        clip.person_texts,
                        MODES[name],
                    )
                    for c, clip in enumerate(clips)
                ]
                generated.append(metrics.root_proximity_fraction([m.joints for m in server.serve(requests)]))
            result[str(size)][name] = summary(generated)
    return result


# ---------------------------------------------------------------- 4. probes
def probes(server: Server, seeds, cfg: EvalConfig, mode: str = "recursive") -> list[dict]:
    """run_probes over the served motion in `mode`; every probe and seed is drawn up front, in one batch."""
    frames = round(cfg.probe_seconds * server.fps)
    keys = [(probe.prompt, probe.persons, seed) for seed in seeds for probe in PROBES]
    requests = [
        server.request(prompt, frames, request_seed(seed, PROBE_STREAM, i), persons, mode=mode)
        for i, (prompt, persons, seed) in enumerate(keys)
    ]
    drawn = {key: motion.joints for key, motion in zip(keys, server.serve(requests))}
    return run_probes(lambda prompt, persons, seed: drawn[prompt, persons, seed], seeds)


# ---------------------------------------------------------------- 5. the motion check
def motion_kinds(server: Server, cfg: EvalConfig, kinds=motion_goals.KINDS, stream: int = CHECK_STREAM) -> list[dict]:
    """motion_check's kinds at the evaluation's guidance scale, every seed's clip a fresh request seed."""
    rows = []
    for kind in kinds:
        frames = round(kind.duration * server.fps)
        requests = [
            server.request(prompt, frames, request_seed(stream, p, s), kind.persons)
            for p, prompt in enumerate(kind.prompts)
            for s in range(cfg.check_seeds)
        ]
        values = [kind.measure(kind.measured(motion.joints), server.fps) for motion in server.serve(requests)]
        guidance = server.engine.default_guidance if cfg.guidance_scale is None else cfg.guidance_scale
        rows.append(motion_goals.kind_row(kind, values, motion_goals.corpus_median(kind, server.fps), guidance))
    return rows


# ---------------------------------------------------------------- all of it
def evaluate(
    corpus, engine: ServingEngine, evaluator_path, cfg: EvalConfig = EvalConfig(), encoder=None, log=print
) -> dict:
    """The parts of the evaluation (module docstring) that cfg.parts names, of the bundle `engine` serves
    (made with cfg.threads); returns a JSON-ready dict."""
    start = time.perf_counter()
    torch.set_num_threads(cfg.threads)
    if not Path(evaluator_path).exists():
        raise FileNotFoundError(f"{evaluator_path} is missing: train the evaluator first")
    server = Server(engine, cfg)
    evaluator = load_evaluator(evaluator_path)
    singles = max(cfg.clips, cfg.spatial_clips)
    max_frames = server.engine.max_frames
    test = first_clips(corpus, cfg.split, {1: singles, 2: singles, 3: cfg.group_clips, 4: cfg.group_clips}, max_frames)
    reference = first_clips(corpus, cfg.reference_split, {1: cfg.clips, 2: cfg.clips}, max_frames)
    scene_texts = sorted({c.scene_text for clips in test.values() for c in clips})
    text_vectors = sentence_embeddings(corpus, scene_texts, encoder)
    seeds = range(cfg.seeds)
    manifest = server.engine.manifest
    results = {
        "config": asdict(cfg),
        "bundle": {
            "path": str(Path(engine.bundle_dir).resolve()),
            "files": manifest.files,
            "training": manifest.training,
            "sampler": manifest.sampler.to_dict(),
        },
        "seconds": {},
    }

    def timed(part, fn, *args):
        if part.removesuffix("_parallel") not in cfg.parts:
            return
        began = time.perf_counter()
        results[part] = fn(*args)
        results["seconds"][part] = time.perf_counter() - began
        log(f"{part}: {results['seconds'][part]:.1f} s")

    timed("motion", motion_kinds, server, cfg)
    timed("unseen", motion_kinds, server, cfg, motion_goals.UNSEEN_KINDS, UNSEEN_STREAM)
    timed("single", text_to_motion, server, evaluator, text_vectors, test[1][: cfg.clips], reference[1], seeds, cfg)
    timed("pair", text_to_motion, server, evaluator, text_vectors, test[2][: cfg.clips], reference[2], seeds, cfg)
    timed("spatial_single", spatial_control, server, test[1][: cfg.spatial_clips], 0, seeds, cfg)
    timed("spatial_pair", spatial_control, server, test[2][: cfg.spatial_clips], 1, seeds, cfg)
    timed("groups", groups, server, {size: test[size] for size in (3, 4)}, seeds, cfg)
    timed("probes", probes, server, seeds, cfg)
    if cfg.parallel:
        timed("probes_parallel", probes, server, seeds, cfg, "parallel")
    results["seconds"]["total"] = time.perf_counter() - start
    return results


# ---------------------------------------------------------------- report
T2M_COLUMNS = {
    "r_precision_top1": "R-prec top1",
    "r_precision_top2": "top2",
    "r_precision_top3": "top3",
    "fid": "FID",
    "mm_dist": "MM Dist",
    "diversity": "Diversity",
    "mmodality": "MModality",
}
SPATIAL_COLUMNS = {
    "average_error": "avg err (m)",
    "trajectory_error_0.2": "traj err 0.2",
    "trajectory_error_0.5": "traj err 0.5",
    "location_error_0.2": "loc err 0.2",
    "location_error_0.5": "loc err 0.5",
    "foot_skating": "foot skating",
}


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def cell(row: dict, metric: str) -> str:
    return metrics.format_interval(row[metric]["values"]) if metric in row else "-"


# ---------------------------------------------------------------- against an earlier evaluation
# The figures a new bundle must beat: +1 where higher is better, -1 where lower is.
COMPARED = {"r_precision_top1": 1, "fid": -1}


def compare(results: dict, baseline: dict, baseline_name: str) -> dict:
    """The full model of `results` against that of `baseline` (an earlier `evaluate` result, such as the
    shipped bundle's, shown as `baseline_name`): for each text-to-motion set both hold and each COMPARED
    metric, both intervals and a verdict, "better" or "worse" where the 95 % intervals do not overlap and
    "within the spread" where they do; the probe pass rates and motion goals met beside them. `comparable` is False when
    the Real rows differ: the two were scored with another evaluator or other clips, and their figures
    do not compare."""
    rows, comparable = [], True
    for part in ("single", "pair"):
        if part not in results or part not in baseline:
            continue
        real, real_before = results[part]["rows"][REAL]["fid"]["mean"], baseline[part]["rows"][REAL]["fid"]["mean"]
        comparable &= bool(np.isclose(real, real_before, rtol=1e-6, atol=1e-9))
        new, old = results[part]["rows"][FULL], baseline[part]["rows"][FULL]
        for metric, sign in COMPARED.items():
            a, b = new[metric], old[metric]
            overlap = abs(a["mean"] - b["mean"]) <= a["ci95"] + b["ci95"]
            verdict = "within the spread" if overlap else ("better" if sign * (a["mean"] - b["mean"]) > 0 else "worse")
            rows.append({"set": part, "metric": metric, "new": a, "baseline": b, "verdict": verdict})
    counts = {}
    if "probes" in results and "probes" in baseline:
        counts["probes passed"] = [list(pass_count(res["probes"])) for res in (results, baseline)]
    for part, name in (("motion", "motion goals met"), ("unseen", "unseen-wording goals met")):
        if part in results and part in baseline:
            counts[name] = [[sum(r["met"] for r in res[part]), len(res[part])] for res in (results, baseline)]
    return {"baseline": baseline_name, "comparable": comparable, "rows": rows, "counts": counts}


def format_comparison(comparison: dict) -> str:
    """`compare`'s result as a markdown section."""
    rows = [
        [
            row["set"],
            T2M_COLUMNS[row["metric"]],
            metrics.format_interval(row["new"]["values"]),
            metrics.format_interval(row["baseline"]["values"]),
            row["verdict"],
        ]
        for row in comparison["rows"]
    ]
    rows += [
        [
            "-",
            name,
            f"{new[0]} of {new[1]} ({new[0] / new[1]:.0%})",
            f"{old[0]} of {old[1]} ({old[0] / old[1]:.0%})",
            "-",
        ]
        for name, (new, old) in comparison["counts"].items()
    ]
    columns = ["set", "figure", "this bundle", "baseline", "verdict"]
    text = f"### Against {comparison['baseline']}\n" + markdown_table(columns, rows)
    if not comparison["comparable"]:
        text += (
            "\n\nThe Real rows differ: the baseline was scored with another evaluator or other clips, "
            "so these figures do not compare. Score both with the same evaluator."
        )
    return text


def format_report(results: dict) -> str:
    """The results of `evaluate` as markdown tables."""
    cfg, bundle, parts = results["config"], results["bundle"], []
    n = cfg["seeds"]
    stages = [
        [stage, info["checkpoint"], str(info["step"]), f"{info['elapsed_s'] / 60:.1f}"]
        for stage, info in bundle["training"].items()
    ]
    sampler = bundle["sampler"]
    parts.append(
        f"### Bundle {bundle['path']} (generation.onnx {bundle['files']['generation.onnx']['sha256'][:12]})\n"
        + markdown_table(["stage", "checkpoint", "steps", "minutes"], stages)
        + f"\n\nServed through the engine: {cfg['steps'] or sampler['steps']} {sampler['solver']} steps, "
        f"guidance {sampler['guidance_scale'] if cfg['guidance_scale'] is None else cfg['guidance_scale']}, "
        f"{n} seeds "
        f"(mean ±1.96 std/sqrt({n}))."
    )
    if "motion" in results:
        parts.append("### Motion check\n" + motion_goals.format_rows(results["motion"]))
    if "unseen" in results:
        parts.append("### Motion check, verbs the corpus never uses\n" + motion_goals.format_rows(results["unseen"]))
    for part, title in (("single", "single person"), ("pair", "two persons")):
        if part not in results:
            continue
        t2m = results[part]
        rows = [[name] + [cell(row, metric) for metric in T2M_COLUMNS] for name, row in t2m["rows"].items()]
        parts.append(
            f"### Text-to-motion, {title} ({t2m['clips']} {cfg['split']} clips; FID against "
            f"{t2m['reference_clips']} {cfg['reference_split']} clips; "
            f"MModality {t2m['mmodality_samples']})\n" + markdown_table(["row"] + list(T2M_COLUMNS.values()), rows)
        )
    for part, title in (("spatial_single", "single person"), ("spatial_pair", "person 2 of a two-person request")):
        if part not in results:
            continue
        spatial = results[part]
        rows = [
            [kind, name] + [cell(row, metric) for metric in SPATIAL_COLUMNS]
            for kind, kind_rows in spatial["rows"].items()
            for name, row in kind_rows.items()
        ]
        clips = ", ".join(f"{count} with {kind}" for kind, count in spatial["clips"].items())
        parts.append(
            f"### Spatial control, {title} ({clips})\n"
            + markdown_table(["targets", "row"] + list(SPATIAL_COLUMNS.values()), rows)
        )
    if "groups" in results:
        generated = [name for name in (FULL, PARALLEL) if all(name in g for g in results["groups"].values())]
        rows = [
            [size, str(g["clips"]), f"{g[REAL]:.3f}"]
            + [metrics.format_interval(g[name]["values"]) for name in generated]
            for size, g in results["groups"].items()
        ]
        parts.append(
            f"### Groups: fraction of frames with two pelvises closer than {metrics.PROXIMITY} m\n"
            + markdown_table(["persons", "clips", REAL, *generated], rows)
        )
    for part, name in (("probes", FULL), ("probes_parallel", PARALLEL)):
        if part in results:
            parts.append(
                f"### Semantic probes ({name}, {cfg['probe_seconds']:g} s, {n} seeds)\n```\n"
                + format_probe_table(results[part])
                + f"\n```\n{motion_goals.probe_rates(results[part])} pass."
            )
    if "comparison" in results:
        parts.append(format_comparison(results["comparison"]))
    seconds = results["seconds"]
    parts.append(
        "Wall time: "
        + ", ".join(f"{part} {s:.1f} s" for part, s in seconds.items() if part != "total")
        + f"; total {seconds['total'] / 60:.1f} min."
    )
    return "\n\n".join(parts)
