"""`freemotion eval`: the evaluation of a trained run (torch, like the training code whose checkpoints
it reads). Every part is repeated over seeds (the sampler's noise; test clips and hints stay fixed)
and reported as mean +- 1.96 std / sqrt(n).

1. Text-to-motion, on the first `clips` clips of the test split with one person ("single") and with
   two ("pair"). The evaluator embeds each clip's first scene text and its motion (1 or 2 persons).
     Real                     the test clips' own motions;
     generation module only   (pair) each person generated alone by the generation module;
     full model               person 1 by the generation module, person k by the interaction module
                              given the generated persons 1..k-1 (the service's recursion). For one
                              person the full model is the generation module: one row.
     full model, parallel mode  (pair, with `parallel`) both persons in one lockstep loop, each given
                              the other's x0 of the previous step (the service's mode "parallel").
   FID of every row is against as many real clips of the val split, so Real's FID is the floor that
   two samples of real motion set. R-precision in batches of `r_precision_batch`, the clip order
   shuffled per seed; MM Dist; Diversity over min(300, N) pairs; MModality over `mm_generations`
   extra samples of each of the first `mm_prompts` clips.
2. Spatial control, on the first `spatial_clips` single clips (the person) and pair clips (person 2,
   given the real person 1). Hints from the real motion: even clips the pelvis on every frame, odd
   clips one random joint of pelvis/feet/head/wrists at `keyframes` random frames.
     implicit               the hint encoder (spatial.pt), no guidance;
     explicit               no hint input, SpatialGuidance toward the targets: the generation module
                            for one person, the interaction module with empty hints for person 2;
     implicit + explicit    both.
   Average error (m), trajectory and location error at 0.2 / 0.5 m, foot skating (also of the real
   motions). Without spatial.pt the implicit rows are left out, with a note.
3. Groups: the first `group_clips` 3- and 4-person test clips generated with the full model's
   recursion (and in parallel mode); the fraction of frames with two pelvises closer than 0.3 m, and
   the real clips'.
4. The semantic probes (model/probes.py) on the full model, `probe_seconds` long (and, with
   `parallel`, in parallel mode).

Generation conditions on (enc(individual text) + enc(scene text)) / 2 with the zero vector as the
unconditional branch, as in training; clips longer than the model's max_frames are cut to it (both the
generated and the real motion). The interaction module is the last trained one: spatial.pt's when it
exists (the spatial stage continues stage 2 on unhinted samples too), else stage2.pt's.
"""
from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from model import metrics
from model.config import ModelConfig
from model.evaluator import load_evaluator, sentence_embeddings
from model.features import POSITIONS, denormalize, features_to_joints, normalize
from model.loaders.interhuman import iter_interhuman
from model.network import GenerationModule, InteractionModule
from model.probes import PROBES, format_probe_table, run_probes
from model.skeleton import NUM_JOINTS
from model.train import (
    CHECKPOINTS, HINT_JOINTS, Scene, TextTable, condition_text, load_checkpoint, torch_denoiser,
)
from service.sampler import DEFAULT_GUIDANCE_SCALE, SOLVERS, SamplingTask, SpatialGuidance, sample

# Streams of np.random.default_rng([seed, STREAM, ...]): each part draws its own noise.
ORDER_STREAM, TEXT_STREAM, SPATIAL_STREAM, GROUP_STREAM, PROBE_STREAM, HINT_STREAM = range(1, 7)
TRAJECTORY, KEYFRAMES = "pelvis trajectory", "keyframes"
REAL, GENERATION_ONLY, FULL, PARALLEL = "Real", "generation module only", "full model", "full model, parallel mode"
IMPLICIT, EXPLICIT, BOTH = "implicit", "explicit", "implicit + explicit"
SPATIAL_METHODS = {IMPLICIT: (True, False), EXPLICIT: (False, True), BOTH: (True, True)}  # (hints in, guidance)


@dataclass(frozen=True)
class EvalConfig:
    seeds: int = 3
    clips: int = 96              # per text-to-motion set
    spatial_clips: int = 32      # per spatial set (hint kinds alternate over them)
    group_clips: int = 16        # per group size (3 and 4 persons)
    steps: int = 50              # sampler steps
    parallel: bool = True        # also the rows of mode "parallel" (pair, groups, multi-person probes)
    solver: str = "ddim"         # a service.sampler.SOLVERS name
    guidance_scale: float = DEFAULT_GUIDANCE_SCALE
    batch: int = 32              # persons per sampler call
    r_precision_batch: int = 32
    mm_prompts: int = 8
    mm_generations: int = 4
    keyframes: int = 5
    probe_seconds: float = 6.0   # 120 frames: the longest training window
    threads: int = 2
    split: str = "test"
    reference_split: str = "val"

    def __post_init__(self):
        if self.clips < self.r_precision_batch:
            raise ValueError(f"clips ({self.clips}) must be at least one R-precision batch "
                             f"({self.r_precision_batch})")
        if self.mm_generations < 2 or not 1 <= self.mm_prompts <= self.clips:
            raise ValueError("MModality needs 1..clips prompts and at least 2 generations each")


# ---------------------------------------------------------------- the trained run
@dataclass
class Run:
    generation: GenerationModule
    interaction: InteractionModule
    hinted: bool                 # spatial.pt was found: its hint encoder is trained
    config: ModelConfig
    mean: np.ndarray
    std: np.ndarray
    checkpoints: dict            # stage -> file, step, elapsed, finished


def load_run(run_dir) -> Run:
    """The generation module of stage1.pt and the interaction module of spatial.pt, else stage2.pt."""
    run_dir = Path(run_dir)
    found = {stage: run_dir / name for stage, name in CHECKPOINTS.items() if (run_dir / name).exists()}
    for stage in ("1", "2"):
        if stage not in found:
            raise FileNotFoundError(f"{run_dir / CHECKPOINTS[stage]} is missing: train stage {stage} first")
    checkpoints = {stage: load_checkpoint(path) for stage, path in found.items()}
    config = ModelConfig(**checkpoints["1"]["model_config"])
    for stage, checkpoint in checkpoints.items():
        if ModelConfig(**checkpoint["model_config"]) != config:
            raise ValueError(f"{found[stage]} has another model config than {found['1']}")
    generation = GenerationModule(config)
    generation.load_state_dict(checkpoints["1"]["model"])
    interaction = InteractionModule(GenerationModule(config))
    interaction.load_state_dict(checkpoints["spatial" if "spatial" in found else "2"]["model"])
    info = {stage: {"file": str(found[stage]), **{key: c[key] for key in ("step", "elapsed", "finished")}}
            for stage, c in checkpoints.items()}
    return Run(generation.eval(), interaction.eval(), "spatial" in found, config,
               checkpoints["1"]["mean"].numpy(), checkpoints["1"]["std"].numpy(), info)


# ---------------------------------------------------------------- sampling
@dataclass
class Person:
    """One person to generate."""

    text: np.ndarray                  # (text_dim,) conditioning vector
    frames: int
    others: tuple = ()                # normalised (frames, 262) motions of the persons it reacts to
    targets: np.ndarray | None = None  # (frames, 22, 3) metres
    mask: np.ndarray | None = None     # (frames, 22) bool: controlled joints


def generate(run: Run, persons: list[Person], rng, cfg: EvalConfig, hints: bool = False,
             guidance: bool = False) -> list[np.ndarray]:
    """Normalised (frames, 262) motions of `persons`, in batches of persons with the same number of
    others and similar lengths (padded to the longest, key-padding masked). hints: targets into the
    hint encoder; guidance: explicit guidance toward them. The generation module draws a person with
    neither others nor hints, the interaction module every other."""
    order = sorted(range(len(persons)), key=lambda i: (len(persons[i].others), persons[i].frames))
    out = [None] * len(persons)
    start = 0
    while start < len(order):
        others = len(persons[order[start]].others)
        chunk = [i for i in order[start:start + cfg.batch] if len(persons[i].others) == others]
        start += len(chunk)
        items = [persons[i] for i in chunk]
        batch, frames = len(items), max(p.frames for p in items)
        valid = np.zeros((batch, frames), dtype=bool)
        cond = np.zeros((batch, others, frames, run.config.feature_dim), dtype=np.float32)
        targets = np.zeros((batch, frames, NUM_JOINTS, 3), dtype=np.float32)
        mask = np.zeros((batch, frames, NUM_JOINTS), dtype=bool)
        for b, person in enumerate(items):
            valid[b, :person.frames] = True
            for k, other in enumerate(person.others):
                cond[b, k, :person.frames] = other
            if person.targets is not None:
                targets[b, :person.frames], mask[b, :person.frames] = person.targets, person.mask
        inputs = {"text": torch.from_numpy(np.stack([p.text for p in items]).astype(np.float32)),
                  "valid": torch.from_numpy(valid)}
        module = run.generation
        if others or hints:
            module = run.interaction
            cond_valid = np.repeat(valid[:, None], others, 1)  # the others share the target's frames
            inputs.update(cond=torch.from_numpy(cond), cond_valid=torch.from_numpy(cond_valid))
        if hints:
            position = normalize(targets.reshape(batch, frames, -1), run.mean[POSITIONS], run.std[POSITIONS])
            inputs.update(hint=torch.from_numpy((position * np.repeat(mask, 3, -1)).astype(np.float32)),
                          hint_mask=torch.from_numpy(mask))
        spatial = SpatialGuidance(run.mean, run.std, targets, mask, frame_mask=valid) if guidance else None
        z = sample(torch_denoiser(module, **inputs), (batch, frames, run.config.feature_dim), rng,
                   steps=cfg.steps, guidance_scale=cfg.guidance_scale, spatial_guidance=spatial,
                   sampler=SOLVERS[cfg.solver]())
        for i, person, motion in zip(chunk, items, z):
            out[i] = motion[:person.frames]
    return out


def generate_scenes(run: Run, texts: list[list[np.ndarray]], frames: list[int], rng, cfg: EvalConfig):
    """The full model: person 1 of every scene by the generation module, person k by the interaction
    module given the scene's persons 1..k-1 as generated. texts: per scene, one vector per person."""
    scenes = [[] for _ in texts]
    for k in range(max(len(t) for t in texts)):
        todo = [s for s, t in enumerate(texts) if len(t) > k]
        motions = generate(run, [Person(texts[s][k], frames[s], tuple(scenes[s])) for s in todo], rng, cfg)
        for s, motion in zip(todo, motions):
            scenes[s].append(motion)
    return scenes


def generate_scenes_parallel(run: Run, texts: list[list[np.ndarray]], frames: list[int], rng, cfg: EvalConfig):
    """The service's mode "parallel": the persons of a scene denoised in lockstep, the first step by the
    generation module, every later one by the interaction module given the scene's other persons' x0
    of the step before. Scenes with the same person count share a loop, whole scenes per batch."""
    scenes = [None] * len(texts)
    by_size = defaultdict(list)
    for s, scene in enumerate(texts):
        by_size[len(scene)].append(s)
    single = by_size.pop(1, [])  # one person: nobody to react to, the generation module alone
    if single:
        made = generate_scenes(run, [texts[s] for s in single], [frames[s] for s in single], rng, cfg)
        for s, scene in zip(single, made):
            scenes[s] = scene
    for size, members in sorted(by_size.items()):
        per_batch = max(1, cfg.batch // size)
        for start in range(0, len(members), per_batch):
            chunk = members[start:start + per_batch]
            length = max(frames[s] for s in chunk)
            valid = np.zeros((len(chunk), size, length), dtype=bool)
            for b, s in enumerate(chunk):
                valid[b, :, :frames[s]] = True
            text = torch.from_numpy(np.stack([v for s in chunk for v in texts[s]]).astype(np.float32))
            flat_valid = torch.from_numpy(valid.reshape(-1, length))
            others = [[j for j in range(size) if j != k] for k in range(size)]
            cond_valid = torch.from_numpy(valid[:, others].reshape(-1, size - 1, length))
            task = SamplingTask((len(chunk) * size, length, run.config.feature_dim), rng, steps=cfg.steps,
                                guidance_scale=cfg.guidance_scale, sampler=SOLVERS[cfg.solver]())
            while not task.done:
                if task.x0 is None:
                    denoise = torch_denoiser(run.generation, text, flat_valid)
                else:
                    estimates = task.x0.reshape(len(chunk), size, length, -1)
                    cond = torch.from_numpy(estimates[:, others].reshape(-1, size - 1, length, estimates.shape[-1]))
                    denoise = torch_denoiser(run.interaction, text, flat_valid, cond, cond_valid)
                task.advance(denoise(*task.model_input()))
            z = task.x0.reshape(len(chunk), size, length, -1)
            for b, s in enumerate(chunk):
                scenes[s] = [z[b, k, :frames[s]] for k in range(size)]
    return scenes


def generate_independently(run: Run, texts: list[list[np.ndarray]], frames: list[int], rng, cfg: EvalConfig):
    """Every person by the generation module alone, from their own text."""
    flat = [(s, text) for s, scene in enumerate(texts) for text in scene]
    motions = generate(run, [Person(text, frames[s]) for s, text in flat], rng, cfg)
    scenes = [[] for _ in texts]
    for (s, _), motion in zip(flat, motions):
        scenes[s].append(motion)
    return scenes


# ---------------------------------------------------------------- data
def first_clips(corpus, split: str, wanted: dict[int, int], run: Run) -> dict[int, list[Scene]]:
    """The first wanted[P] clips of `split` with P persons and a scene text, normalised with the run's
    statistics and cut to the model's max_frames."""
    found = {persons: [] for persons in wanted}
    for record in iter_interhuman(corpus, split, run.config.fps):
        persons = len(record.features)
        if record.scene_texts and persons in found and len(found[persons]) < wanted[persons]:
            found[persons].append(Scene([normalize(f[:run.config.max_frames], run.mean, run.std)
                                         for f in record.features], record.scene_texts, record.person_texts))
        if all(len(found[p]) >= n for p, n in wanted.items()):
            break
    return found


def conditioning(table: TextTable, scenes: list[Scene]) -> list[list[np.ndarray]]:
    return [[condition_text(table, scene, p, 0, scene_as_person=False) for p in range(len(scene.persons))]
            for scene in scenes]


def raw(run: Run, motions: list[np.ndarray]) -> list[np.ndarray]:
    return [denormalize(m, run.mean, run.std) for m in motions]


def joints_of(run: Run, motion: np.ndarray) -> np.ndarray:
    return features_to_joints(denormalize(motion, run.mean, run.std))


def summary(values) -> dict:
    mean, half_width = metrics.summarize(values)
    return {"values": [float(v) for v in values], "mean": mean, "ci95": half_width}


def summarize_rows(rows: dict) -> dict:
    return {name: {metric: summary(values) for metric, values in row.items()} for name, row in rows.items()}


# ---------------------------------------------------------------- 1. text-to-motion
def embedding_metrics(text, motion, reference, order, rng, cfg: EvalConfig) -> dict[str, float]:
    top = metrics.r_precision(text[order], motion[order], cfg.r_precision_batch)
    return {"r_precision_top1": top[0], "r_precision_top2": top[1], "r_precision_top3": top[2],
            "fid": metrics.frechet_distance(motion, reference),
            "mm_dist": metrics.matching_distance(text, motion),
            "diversity": metrics.diversity(motion, min(300, len(motion)), rng)}


def text_to_motion(run: Run, evaluator, table: TextTable, scenes: list[Scene], reference: list[Scene],
                   seeds, cfg: EvalConfig) -> dict:
    persons = len(scenes[0].persons)
    if len(scenes) < cfg.r_precision_batch or len(reference) < 2:
        raise ValueError(f"{persons}-person set: {len(scenes)} {cfg.split} clips (R-precision needs "
                         f"{cfg.r_precision_batch}) and {len(reference)} {cfg.reference_split} clips (FID needs 2)")
    texts, frames = conditioning(table, scenes), [len(s.persons[0]) for s in scenes]
    text = evaluator.embed_text(np.stack([table[s.scene_texts[0]] for s in scenes]))
    reference_motion = evaluator.embed_motion([raw(run, s.persons) for s in reference])
    real_motion = evaluator.embed_motion([raw(run, s.persons) for s in scenes])
    procedures = {FULL: generate_scenes} if persons == 1 else {GENERATION_ONLY: generate_independently,
                                                               FULL: generate_scenes}
    if persons > 1 and cfg.parallel:
        procedures[PARALLEL] = generate_scenes_parallel
    prompts = [i for i in range(cfg.mm_prompts) for _ in range(cfg.mm_generations)]
    rows = defaultdict(lambda: defaultdict(list))
    for seed in seeds:
        order = np.random.default_rng([seed, ORDER_STREAM]).permutation(len(scenes))
        measured = {REAL: embedding_metrics(text, real_motion, reference_motion, order,
                                            np.random.default_rng([seed, ORDER_STREAM]), cfg)}
        for name, procedure in procedures.items():
            rng = np.random.default_rng([seed, TEXT_STREAM, persons])
            motion = evaluator.embed_motion([raw(run, m) for m in procedure(run, texts, frames, rng, cfg)])
            measured[name] = embedding_metrics(text, motion, reference_motion, order, rng, cfg)
            repeats = procedure(run, [texts[i] for i in prompts], [frames[i] for i in prompts], rng, cfg)
            repeated = evaluator.embed_motion([raw(run, m) for m in repeats])
            measured[name]["mmodality"] = metrics.multimodality(
                repeated.reshape(cfg.mm_prompts, cfg.mm_generations, -1), rng=rng)
        for name, values in measured.items():
            for metric, value in values.items():
                rows[name][metric].append(value)
    return {"persons": persons, "clips": len(scenes), "reference_clips": len(reference),
            "mmodality_samples": f"{cfg.mm_prompts} prompts x {cfg.mm_generations}", "rows": summarize_rows(rows)}


# ---------------------------------------------------------------- 2. spatial control
def draw_hints(joints: list[np.ndarray], cfg: EvalConfig) -> list[tuple[str, np.ndarray]]:
    """(kind, (T, 22) mask) per clip: the pelvis on every frame for even clips; one of HINT_JOINTS at
    `keyframes` random frames for odd ones. Fixed (not per seed), so seeds differ only in noise."""
    hints = []
    for i, motion in enumerate(joints):
        mask = np.zeros((len(motion), NUM_JOINTS), dtype=bool)
        if i % 2 == 0:
            mask[:, 0] = True
            hints.append((TRAJECTORY, mask))
        else:
            rng = np.random.default_rng([HINT_STREAM, i])
            frames = rng.choice(len(motion), min(cfg.keyframes, len(motion)), replace=False)
            mask[frames, rng.choice(HINT_JOINTS)] = True
            hints.append((KEYFRAMES, mask))
    return hints


def spatial_control(run: Run, table: TextTable, scenes: list[Scene], target: int, seeds, cfg: EvalConfig) -> dict:
    """Person `target` of each scene, given the real persons before it, with hints from its real motion."""
    texts = conditioning(table, scenes)
    real = [joints_of(run, s.persons[target]) for s in scenes]
    hints = draw_hints(real, cfg)
    persons = [Person(texts[i][target], len(real[i]), tuple(s.persons[:target]), real[i], mask)
               for i, (s, (_, mask)) in enumerate(zip(scenes, hints))]
    methods = {name: flags for name, flags in SPATIAL_METHODS.items() if run.hinted or not flags[0]}
    kinds = {kind: [i for i, (k, _) in enumerate(hints) if k == kind] for kind in (TRAJECTORY, KEYFRAMES)}
    kinds = {kind: chosen for kind, chosen in kinds.items() if chosen}
    rows = {kind: defaultdict(lambda: defaultdict(list)) for kind in kinds}
    for seed in seeds:
        for kind, chosen in kinds.items():
            rows[kind][REAL]["foot_skating"].append(metrics.foot_skating_ratio([real[i] for i in chosen]))
        for name, (hinted, guided) in methods.items():
            rng = np.random.default_rng([seed, SPATIAL_STREAM, target])
            joints = [joints_of(run, m) for m in generate(run, persons, rng, cfg, hints=hinted, guidance=guided)]
            for kind, chosen in kinds.items():
                errors = metrics.spatial_control_errors([joints[i] for i in chosen], [real[i] for i in chosen],
                                                        [hints[i][1] for i in chosen])
                errors["foot_skating"] = metrics.foot_skating_ratio([joints[i] for i in chosen])
                for metric, value in errors.items():
                    rows[kind][name][metric].append(value)
    result = {"person": target + 1, "clips": {kind: len(chosen) for kind, chosen in kinds.items()},
              "rows": {kind: summarize_rows(kind_rows) for kind, kind_rows in rows.items()}}
    if not run.hinted:
        result["note"] = "no spatial.pt: the implicit rows need the trained hint encoder"
    return result


# ---------------------------------------------------------------- 3. groups
def groups(run: Run, table: TextTable, scenes_by_size: dict[int, list[Scene]], seeds, cfg: EvalConfig) -> dict:
    result = {}
    for size, scenes in scenes_by_size.items():
        if not scenes:
            continue
        frames = [len(s.persons[0]) for s in scenes]
        real = metrics.root_proximity_fraction([[joints_of(run, p) for p in s.persons] for s in scenes])
        procedures = {FULL: generate_scenes, **({PARALLEL: generate_scenes_parallel} if cfg.parallel else {})}
        result[str(size)] = {"clips": len(scenes), REAL: real}
        for name, procedure in procedures.items():
            generated = []
            for seed in seeds:
                rng = np.random.default_rng([seed, GROUP_STREAM, size])
                motions = procedure(run, conditioning(table, scenes), frames, rng, cfg)
                generated.append(metrics.root_proximity_fraction([[joints_of(run, p) for p in s] for s in motions]))
            result[str(size)][name] = summary(generated)
    return result


# ---------------------------------------------------------------- 4. probes
def probes(run: Run, prompt_vectors: dict[str, np.ndarray], seeds, cfg: EvalConfig,
           procedure=generate_scenes) -> list[dict]:
    """run_probes over the full model (`procedure`: its mode); every probe and seed is drawn up front,
    batched per seed."""
    frames = round(cfg.probe_seconds * run.config.fps)
    drawn = {}
    for seed in seeds:
        texts = [[prompt_vectors[p.prompt]] * p.persons for p in PROBES]
        rng = np.random.default_rng([seed, PROBE_STREAM])
        scenes = procedure(run, texts, [frames] * len(PROBES), rng, cfg)
        for probe, motions in zip(PROBES, scenes):
            drawn[probe.prompt, probe.persons, seed] = [joints_of(run, m) for m in motions]
    return run_probes(lambda prompt, persons, seed: drawn[prompt, persons, seed], seeds)


# ---------------------------------------------------------------- all of it
def evaluate(corpus, run_dir, evaluator_path, cfg: EvalConfig = EvalConfig(), encoder=None, log=print) -> dict:
    """Every part of the evaluation (module docstring); returns a JSON-ready dict."""
    start = time.perf_counter()
    torch.set_num_threads(cfg.threads)
    if not Path(evaluator_path).exists():
        raise FileNotFoundError(f"{evaluator_path} is missing: train the evaluator first")
    run = load_run(run_dir)
    evaluator = load_evaluator(evaluator_path)
    singles = max(cfg.clips, cfg.spatial_clips)
    test = first_clips(corpus, cfg.split, {1: singles, 2: singles, 3: cfg.group_clips, 4: cfg.group_clips}, run)
    reference = first_clips(corpus, cfg.reference_split, {1: cfg.clips, 2: cfg.clips}, run)
    table = TextTable(corpus, [s for scenes in test.values() for s in scenes], with_mirror=False, encoder=encoder)
    prompt_vectors = sentence_embeddings(corpus, [p.prompt for p in PROBES], encoder)
    seeds = range(cfg.seeds)
    results = {"config": asdict(cfg), "model_config": asdict(run.config), "checkpoints": run.checkpoints,
               "interaction_checkpoint": "spatial" if run.hinted else "2", "seconds": {}}

    def timed(part, fn, *args):
        began = time.perf_counter()
        results[part] = fn(*args)
        results["seconds"][part] = time.perf_counter() - began
        log(f"{part}: {results['seconds'][part]:.1f} s")

    timed("single", text_to_motion, run, evaluator, table, test[1][:cfg.clips], reference[1], seeds, cfg)
    timed("pair", text_to_motion, run, evaluator, table, test[2][:cfg.clips], reference[2], seeds, cfg)
    timed("spatial_single", spatial_control, run, table, test[1][:cfg.spatial_clips], 0, seeds, cfg)
    timed("spatial_pair", spatial_control, run, table, test[2][:cfg.spatial_clips], 1, seeds, cfg)
    timed("groups", groups, run, table, {size: test[size] for size in (3, 4)}, seeds, cfg)
    timed("probes", probes, run, prompt_vectors, seeds, cfg)
    if cfg.parallel:
        timed("probes_parallel", probes, run, prompt_vectors, seeds, cfg, generate_scenes_parallel)
    results["seconds"]["total"] = time.perf_counter() - start
    return results


# ---------------------------------------------------------------- report
T2M_COLUMNS = {"r_precision_top1": "R-prec top1", "r_precision_top2": "top2", "r_precision_top3": "top3",
               "fid": "FID", "mm_dist": "MM Dist", "diversity": "Diversity", "mmodality": "MModality"}
SPATIAL_COLUMNS = {"average_error": "avg err (m)", "trajectory_error_0.2": "traj err 0.2",
                   "trajectory_error_0.5": "traj err 0.5", "location_error_0.2": "loc err 0.2",
                   "location_error_0.5": "loc err 0.5", "foot_skating": "foot skating"}


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(row) + " |" for row in rows])


def cell(row: dict, metric: str) -> str:
    return metrics.format_interval(row[metric]["values"]) if metric in row else "-"


def format_report(results: dict) -> str:
    """The results of `evaluate` as markdown tables."""
    cfg, parts = results["config"], []
    n = cfg["seeds"]
    stages = [[stage, Path(c["file"]).name, str(c["step"]), f"{c['elapsed'] / 60:.1f}", str(c["finished"])]
              for stage, c in results["checkpoints"].items()]
    parts.append("### Checkpoints\n" + markdown_table(["stage", "file", "steps", "minutes", "finished"], stages)
                 + f"\n\nInteraction module from stage {results['interaction_checkpoint']}; {cfg['steps']} "
                   f"{cfg.get('solver', 'ddim')} steps, guidance {cfg['guidance_scale']}, {n} seeds (mean ±1.96 std/sqrt({n})).")
    for part, title in (("single", "single person"), ("pair", "two persons")):
        t2m = results[part]
        rows = [[name] + [cell(row, metric) for metric in T2M_COLUMNS] for name, row in t2m["rows"].items()]
        parts.append(f"### Text-to-motion, {title} ({t2m['clips']} {cfg['split']} clips; FID against "
                     f"{t2m['reference_clips']} {cfg['reference_split']} clips; "
                     f"MModality {t2m['mmodality_samples']})\n"
                     + markdown_table(["row"] + list(T2M_COLUMNS.values()), rows))
    for part, title in (("spatial_single", "single person"), ("spatial_pair", "person 2 given the real person 1")):
        spatial = results[part]
        rows = [[kind, name] + [cell(row, metric) for metric in SPATIAL_COLUMNS]
                for kind, kind_rows in spatial["rows"].items() for name, row in kind_rows.items()]
        clips = ", ".join(f"{count} with {kind}" for kind, count in spatial["clips"].items())
        note = f"\n\n{spatial['note']}" if "note" in spatial else ""
        parts.append(f"### Spatial control, {title} ({clips})\n"
                     + markdown_table(["hint", "row"] + list(SPATIAL_COLUMNS.values()), rows) + note)
    generated = [name for name in (FULL, PARALLEL) if all(name in g for g in results["groups"].values())]
    rows = [[size, str(g["clips"]), f"{g[REAL]:.3f}"] + [metrics.format_interval(g[name]["values"]) for name in generated]
            for size, g in results["groups"].items()]
    parts.append(f"### Groups: fraction of frames with two pelvises closer than {metrics.PROXIMITY} m\n"
                 + markdown_table(["persons", "clips", REAL, *generated], rows))
    for part, name in (("probes", FULL), ("probes_parallel", PARALLEL)):
        if part in results:
            parts.append(f"### Semantic probes ({name}, {cfg['probe_seconds']:g} s, {n} seeds)\n```\n"
                         + format_probe_table(results[part]) + "\n```")
    seconds = results["seconds"]
    parts.append("Wall time: " + ", ".join(f"{part} {s:.1f} s" for part, s in seconds.items() if part != "total")
                 + f"; total {seconds['total'] / 60:.1f} min.")
    return "\n\n".join(parts)
