"""Training of the FreeMotion denoisers (torch), in three stages on one corpus:

    "1"        the generation module: every person of every clip, alone, with their own text;
    "2"        the interaction module (generation module frozen, control branch copied from it): a target
               person of a clip of 2+ given a random non-empty subset of the others (K = 1..3);
    "spatial"  the interaction module again, now with joint-position hints on most samples, and
               K = 0 samples too, so that a single person can be controlled.

Files in the run directory:
    stage1.pt, stage2.pt, spatial.pt   torch checkpoints: {"stage", "step", "elapsed", "finished",
        "model" (state dict: GenerationModule for stage 1, InteractionModule, generation module
        included, for the others), "optimizer", "rng" {"numpy", "torch"}, "model_config",
        "train_config" (dataclass dicts), "mean", "std" (corpus statistics, (262,) tensors), "val_loss",
        "init_from" (the bundle the run started from, `--init-from`, or None)}
    log.jsonl   one JSON object a line, "event" says which: "train" (step, stage, each loss term and the
        weighted total averaged since the previous record, lr, elapsed s), "val" (the same terms on
        fixed validation batches), "sample" (end of a stage: motions drawn with the numpy DDIM sampler
        from a few validation texts, their foot skating and bone-length error; hint error in the
        spatial stage)

Augmentation: the mirror image (FeatureMirror, texts through mirror_text) half of the time (of every
example, or with TrainConfig.mirror "sided" only of those whose texts name a side), and a
random window of at most crop_frames frames of longer clips, turned into its own first frame's
canonical frame (person 1 at the origin facing +Z, as every generated motion begins); a batch is
padded to its longest window.

Conditioning text: (enc(individual text) + enc(scene text)) / 2, so a single text t at inference gives
exactly enc(t); with probability `scene_as_person_text` the scene text stands in for the individual
text (the service's case when a request has no per-person texts); with probability `text_dropout` the
zero vector (classifier-free guidance's unconditional branch). Sentence embeddings come from the
corpus's cache (model.evaluation.evaluator.sentence_embeddings), computed once with MiniLM.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from model.config import ModelConfig
from model.data.loaders.interhuman import iter_interhuman
from model.diffusion import DEFAULT_GUIDANCE_SCALE, DDIMSolver, sample
from model.evaluation.evaluator import sentence_embeddings
from model.evaluation.metrics import foot_skating_ratio, spatial_control_errors
from model.features import (
    CONTACTS,
    DISPLACEMENTS,
    FEATURE_DIM,
    POSITIONS,
    ROTATIONS,
    denormalize,
    features_to_joints,
    load_stats,
    mirror_text,
    normalize,
    recanonicalize_features,
)
from model.skeleton import FOOT_JOINTS, HINT_JOINTS, JOINT_INDEX, MIRROR, NUM_JOINTS, bone_lengths, matrix_to_6d
from model.training import losses
from model.training.checkpoints import CHECKPOINTS, InitialWeights, load_checkpoint
from model.training.network import GenerationModule, InteractionModule

STAGES = ("1", "2", "spatial")
MIRROR_MODES = ("all", "sided", "none")  # TrainConfig.mirror
LOG_FILE = "log.jsonl"
MODEL_CONFIGS = {
    "cpu_default": ModelConfig.cpu_default,
    "tiny": lambda: replace(ModelConfig.tiny(), text_dim=ModelConfig.text_dim),  # real MiniLM embeddings too
}
VAL_STREAM = 101  # seeds the fixed validation batches apart from the training streams
SOLVER = DDIMSolver()  # the service's noise schedule: training q-samples with its add_noise
# The peak learning rate of each stage when none is given (docs/training_experiments.md): stage 1 from
# scratch takes the highest that stayed stable; stages 2 and spatial start from trained weights.
STAGE_LR = {"1": 3e-3, "2": 1e-3, "spatial": 1e-3}


@dataclass(frozen=True)
class TrainConfig:
    steps: int | None = None  # per stage; also the length of the cosine schedule
    minutes: float | None = None  # per stage: stop (and save) once this much wall time is spent
    batch: int = 32
    crop_frames: int = 120  # longest training window (6 s); shorter clips are taken whole
    lr: float | None = None  # peak learning rate; None: STAGE_LR's for each stage
    weight_decay: float = 2e-5
    warmup_steps: int = 200  # at most a tenth of `steps`
    lr_floor: float = 0.0  # the cosine decays to lr * lr_floor instead of 0
    timestep_power: float = 1.0  # t = N u^p for u uniform in [0, 1): p < 1 draws noisier steps more often
    loss_weights: losses.LossWeights = losses.LossWeights()
    # Stages 2 and spatial: the interaction terms on the samples noised to at most this (999: every one).
    # Where two persons stand is settled at the noisy end, past the other geometric terms' bound.
    interaction_max_t: int = losses.GEOMETRIC_MAX_T
    ema_decay: float = 0.0  # > 0: keep an exponential moving average of the weights; it is what the
    # checkpoint's "model" holds (validated, exported, continued by the next stage)
    grad_clip: float = 0.5
    text_dropout: float = 0.1
    scene_as_person_text: float = 0.3
    # Mirror images (mirrored texts) half of the time: "all" examples, only those whose texts name a
    # side ("sided": a side-free text keeps the corpus's own side, e.g. a right-handed handshake), "none".
    mirror: str = "all"
    hint_share: float = 0.8  # spatial stage: samples with hints
    single_share: float = 0.5  # spatial stage: K = 0 samples (one person alone)
    log_every: int = 10
    val_every: int = 250  # also the checkpoint interval
    val_batches: int = 4
    sample_prompts: int = 4
    sample_steps: int = 20
    guidance_scale: float = DEFAULT_GUIDANCE_SCALE
    seed: int = 0
    threads: int = 2

    def __post_init__(self):
        if self.steps is None and self.minutes is None:
            raise ValueError("give steps or minutes (per stage)")
        if self.mirror not in MIRROR_MODES:
            raise ValueError(f"mirror is one of {', '.join(MIRROR_MODES)}: not {self.mirror!r}")
        if not 0 <= self.interaction_max_t < SOLVER.num_train_steps:
            raise ValueError(
                f"interaction_max_t is a timestep, 0 to {SOLVER.num_train_steps - 1}: not {self.interaction_max_t}"
            )

    def finished(self, step: int, elapsed: float) -> bool:
        return (self.steps is not None and step >= self.steps) or (
            self.minutes is not None and elapsed >= 60.0 * self.minutes
        )

    def learning_rate(self, step: int, elapsed: float) -> float:
        """Linear warm-up, then cosine decay to lr * lr_floor over `steps`; over the time budget when steps
        are not set (with both, the budget only stops the stage)."""
        if self.steps is not None:
            warmup, progress = min(self.warmup_steps, self.steps // 10), step / self.steps
        else:
            warmup, progress = self.warmup_steps, elapsed / (60.0 * self.minutes)
        ramp = min(1.0, (step + 1) / max(1, warmup))
        cosine = 0.5 * (1 + math.cos(math.pi * min(progress, 1.0)))
        return self.lr * ramp * (self.lr_floor + (1 - self.lr_floor) * cosine)


# ---------------------------------------------------------------- data
@dataclass
class Scene:
    """One clip as training reads it."""

    persons: list[np.ndarray]  # (T, 262) float32 normalised features per person
    scene_texts: list[str]
    person_texts: list[list[str]]  # per person, line-aligned with scene_texts ([] if not annotated)


class FeatureMirror:
    """The mirror image (x -> -x, left <-> right) of normalised features, as one gather and an affine
    map. On raw features mirroring is a signed permutation of the 262 dims: positions and displacements
    take the twin joint's with x negated, 6D rotations the twin joint's M R M (M = diag(-1, 1, 1): a sign
    per entry), contacts the twin foot joint's: exactly what features.mirror and motion_to_features give
    through joints and rotations. So training mirrors on the fly instead of holding a mirrored copy
    of the corpus (the features of a full corpus run to gigabytes)."""

    def __init__(self, mean: np.ndarray, std: np.ndarray):
        flip = np.array([-1.0, 1.0, 1.0])
        twin = np.array(MIRROR)
        xyz = (3 * twin[:, None] + np.arange(3)).ravel()
        sixd = (6 * (twin[1:, None] - 1) + np.arange(6)).ravel()  # the rotations are of joints 1..21
        contacts = np.array([FOOT_JOINTS.index(MIRROR[j]) for j in FOOT_JOINTS])
        source = np.concatenate(
            [POSITIONS.start + xyz, DISPLACEMENTS.start + xyz, ROTATIONS.start + sixd, CONTACTS.start + contacts]
        )
        sixd_sign = matrix_to_6d(np.outer(flip, flip))  # (M R M)_ij = flip_i flip_j R_ij
        sign = np.concatenate(
            [np.tile(flip, 2 * NUM_JOINTS), np.tile(sixd_sign, NUM_JOINTS - 1), np.ones(len(contacts))]
        )
        # z = (x - mean) / std and x' = sign * x[source], so z' = scale * z[source] + shift.
        self.source = source
        self.scale = (sign * std[source] / std).astype(np.float32)
        self.shift = ((sign * mean[source] - mean) / std).astype(np.float32)

    def __call__(self, z: np.ndarray) -> np.ndarray:
        return z[..., self.source] * self.scale + self.shift


def load_scenes(root, split: str, mean, std, fps: float) -> list[Scene]:
    """Every clip of `split` that has a scene text, normalised."""
    return [
        Scene([normalize(f, mean, std) for f in record.features], record.scene_texts, record.person_texts)
        for record in iter_interhuman(root, split, fps)
        if record.scene_texts
    ]


class TextTable:
    """Sentence embeddings of every text of some scenes (and of its mirror_text), looked up by text."""

    def __init__(self, corpus, scenes: list[Scene], with_mirror: bool, encoder=None):
        texts = {text for scene in scenes for text in scene.scene_texts + sum(scene.person_texts, [])}
        if with_mirror:
            texts |= {mirror_text(text) for text in texts}
        texts = sorted(texts)
        cached = sentence_embeddings(corpus, texts, encoder)
        self.index = {text: i for i, text in enumerate(texts)}
        self.vectors = np.stack([cached[text] for text in texts]).astype(np.float32)

    def __getitem__(self, text: str) -> np.ndarray:
        return self.vectors[self.index[text]]


@dataclass
class TrainingData:
    train: list[Scene]
    val: list[Scene]
    texts: TextTable
    mirror: FeatureMirror
    mean: np.ndarray
    std: np.ndarray


@dataclass(frozen=True)
class Example:
    scene: int
    target: int
    others: tuple[int, ...] = ()
    hinted: bool = False
    mirrored: bool = False


class ExampleDrawer:
    """Draws one stage's training examples from a list of scenes."""

    def __init__(self, stage: str, scenes: list[Scene], cfg: TrainConfig):
        self.stage, self.cfg = stage, cfg
        self.persons = [(s, p) for s, scene in enumerate(scenes) for p in range(len(scene.persons))]
        self.groups = [s for s, scene in enumerate(scenes) if len(scene.persons) >= 2]
        self.sizes = [len(scene.persons) for scene in scenes]

    def available(self) -> bool:
        return bool(self.groups if self.stage == "2" else self.persons)

    def _alone(self, rng) -> Example:
        return Example(*self.persons[rng.integers(len(self.persons))])

    def _with_others(self, rng) -> Example:
        scene = self.groups[rng.integers(len(self.groups))]
        size = self.sizes[scene]
        target = int(rng.integers(size))
        rest = [p for p in range(size) if p != target]
        # Uniform K, then a random subset of that size: K = 3 is as common as K = 1 in 4-person clips.
        others = rng.choice(rest, int(rng.integers(1, size)), replace=False)
        return Example(scene, target, tuple(int(p) for p in others))

    def draw(self, rng) -> Example:
        if self.stage == "1":
            example = self._alone(rng)
        elif self.stage == "2":
            example = self._with_others(rng)
        else:
            alone = not self.groups or rng.random() < self.cfg.single_share
            example = self._alone(rng) if alone else self._with_others(rng)
            example = replace(example, hinted=bool(rng.random() < self.cfg.hint_share))
        return replace(example, mirrored=bool(self.cfg.mirror != "none" and rng.random() < 0.5))

    def draw_batch(self, rng, size: int) -> list[Example]:
        """`size` examples with the same number of others. A batch is padded to its largest K and
        attention cost grows with the square of the token count, so one K = 3 example would make a
        whole batch cost what a K = 3 batch costs (6x a K = 1 one). The first example draws K from the
        per-example distribution; the rest are drawn until they match it, i.e. from the distribution
        conditional on that K: over many batches every example is as likely as in a mixed batch."""
        first = self.draw(rng)
        batch = [first]
        while len(batch) < size:
            example = self.draw(rng)
            if len(example.others) == len(first.others):
                batch.append(example)
        return batch


def draw_hint_mask(rng, frames: int) -> np.ndarray:
    """(frames, 22) bool: 1-3 joints (mostly HINT_JOINTS, any joint a fifth of the time) at a random
    number of random frames, from a single keyframe to the whole trajectory."""
    pool = HINT_JOINTS if rng.random() < 0.8 else range(NUM_JOINTS)
    joints = rng.choice(pool, int(rng.integers(1, 4)), replace=False)
    keyframes = rng.choice(frames, int(rng.integers(1, frames + 1)), replace=False)
    mask = np.zeros((frames, NUM_JOINTS), dtype=bool)
    mask[np.ix_(keyframes, joints)] = True
    return mask


def condition_texts(scene: Scene, person: int, line: int, scene_as_person: bool) -> tuple[str, str]:
    """The person's text of one line and the scene's; the scene text twice where no individual text exists."""
    scene_text = scene.scene_texts[line]
    texts = scene.person_texts[person]
    return (scene_text if scene_as_person or line >= len(texts) else texts[line]), scene_text


def condition_text(table: TextTable, texts: tuple[str, str], mirrored: bool = False) -> np.ndarray:
    """(enc(individual text) + enc(scene text)) / 2, of the mirrored texts for a mirror image."""
    person_text, scene_text = (mirror_text(text) for text in texts) if mirrored else texts
    return (table[person_text] + table[scene_text]) / 2


def draw_timesteps(rng, size: int, power: float) -> np.ndarray:
    """Training timesteps: uniform over the chain for power 1; power < 1 leans toward the noisy end,
    where the motion's global course (and so most of what the text decides) is laid down."""
    if power == 1.0:
        return rng.integers(0, SOLVER.num_train_steps, size)
    steps = np.floor(SOLVER.num_train_steps * rng.random(size) ** power).astype(np.int64)
    return np.minimum(steps, SOLVER.num_train_steps - 1)


def make_batch(
    examples: list[Example], scenes: list[Scene], data: TrainingData, rng, cfg: TrainConfig, timesteps=None
) -> dict:
    """Crop (windows of at most cfg.crop_frames), mirror, pad to the longest example, draw timesteps and
    noise, and q-sample x_t; numpy, then torch.

    Keys: x0, x_t (B, T, 262), t (B,), text (B, 384), valid (B, T), cond (B, K, T, 262), cond_valid
    (B, K, T) with K the most others of any example (padded persons invalid), hint (B, T, 66) and
    hint_mask (B, T, 22) (normalised target positions at the hinted joints and frames).
    """
    crops = []
    for example in examples:
        frames = len(scenes[example.scene].persons[0])
        length = min(frames, cfg.crop_frames)
        crops.append((int(rng.integers(frames - length + 1)), length))
    batch, longest = len(examples), max(length for _, length in crops)
    most_others = max(len(example.others) for example in examples)
    x0 = np.zeros((batch, longest, FEATURE_DIM), dtype=np.float32)
    valid = np.zeros((batch, longest), dtype=bool)
    cond = np.zeros((batch, most_others, longest, FEATURE_DIM), dtype=np.float32)
    cond_valid = np.zeros((batch, most_others, longest), dtype=bool)
    hint_mask = np.zeros((batch, longest, NUM_JOINTS), dtype=bool)
    text = np.zeros((batch, data.texts.vectors.shape[1]), dtype=np.float32)
    for i, (example, (start, length)) in enumerate(zip(examples, crops)):
        scene = scenes[example.scene]
        windows = {
            person: scene.persons[person][start : start + length]
            for person in dict.fromkeys([0, example.target, *example.others])
        }
        if start > 0:  # a window from the middle of the clip: into its own first frame's canonical frame
            raw = recanonicalize_features([denormalize(w, data.mean, data.std) for w in windows.values()])
            windows = {person: normalize(w, data.mean, data.std) for person, w in zip(windows, raw)}
        line = int(rng.integers(len(scene.scene_texts)))
        texts = condition_texts(scene, example.target, line, rng.random() < cfg.scene_as_person_text)
        mirrored = example.mirrored and (cfg.mirror == "all" or any(mirror_text(t) != t for t in texts))
        if mirrored:
            windows = {person: data.mirror(w) for person, w in windows.items()}
        x0[i, :length] = windows[example.target]
        valid[i, :length] = True
        for k, other in enumerate(example.others):
            cond[i, k, :length] = windows[other]
            cond_valid[i, k, :length] = True
        if example.hinted:
            hint_mask[i, :length] = draw_hint_mask(rng, length)
        if rng.random() >= cfg.text_dropout:
            text[i] = condition_text(data.texts, texts, mirrored)
    if timesteps is None:
        timesteps = draw_timesteps(rng, batch, cfg.timestep_power)
    noise = rng.standard_normal(x0.shape, dtype=np.float32)
    arrays = dict(
        x0=x0,
        x_t=SOLVER.add_noise(x0, noise, timesteps),
        t=np.asarray(timesteps, dtype=np.int64),
        text=text,
        valid=valid,
        cond=cond,
        cond_valid=cond_valid,
        hint=x0[..., POSITIONS] * np.repeat(hint_mask, 3, -1),
        hint_mask=hint_mask,
    )
    return {key: torch.from_numpy(np.ascontiguousarray(value)) for key, value in arrays.items()}


# ---------------------------------------------------------------- model and loss
def predict(model, x_t, t, text, valid, cond=None, cond_valid=None, hint=None, hint_mask=None):
    """x0 prediction of either module (the generation module ignores the others and the hints)."""
    if isinstance(model, GenerationModule):
        return model(x_t, t, text, valid)
    return model(x_t, t, text, valid, cond, cond_valid, hint, hint_mask)


def loss_terms(
    model,
    batch: dict,
    mean: torch.Tensor,
    std: torch.Tensor,
    stage: str,
    interaction_max_t: int = losses.GEOMETRIC_MAX_T,
) -> dict:
    """The loss terms of model/training/losses.py on one batch (weight them with LossWeights.total); the
    interaction terms on the samples noised to at most `interaction_max_t`."""
    hints = {"hint": batch["hint"], "hint_mask": batch["hint_mask"]} if stage == "spatial" else {}
    pred = predict(
        model, batch["x_t"], batch["t"], batch["text"], batch["valid"], batch["cond"], batch["cond_valid"], **hints
    )
    x0, valid = batch["x0"], batch["valid"]
    target = denormalize(x0, mean, std)
    pred_joints, target_joints = features_to_joints(denormalize(pred, mean, std)), features_to_joints(target)
    geometric = losses.geometric_sample_weight(batch["t"])
    terms = {
        "reconstruction": losses.reconstruction(pred, x0, valid),
        "velocity": losses.velocity(pred_joints, target_joints, valid, geometric),
        "bone_length": losses.bone_length(pred_joints, target_joints, valid, geometric),
        "body_shape": losses.body_shape(pred_joints, target_joints, valid, geometric),
        "foot_contact": losses.foot_contact(pred_joints, target[..., CONTACTS], valid, geometric),
        "pose": losses.pose(pred_joints, target_joints, valid, geometric),
    }
    if stage != "1":  # K = 0 batches of the spatial stage give 0 (no pairs), so every record has the keys
        cond_joints = features_to_joints(denormalize(batch["cond"], mean, std))
        interacting = losses.geometric_sample_weight(batch["t"], interaction_max_t)
        terms.update(
            losses.interaction(pred_joints, target_joints, cond_joints, valid, batch["cond_valid"], interacting)
        )
    return terms


def build_model(stage: str, run_dir: Path, model_config: ModelConfig, initial: InitialWeights | None = None):
    """A fresh generation module (stage 1), or an interaction module built on the previous stage's
    checkpoint: stage 2 copies the trained generation module into its control branch, the spatial
    stage continues the stage-2 interaction module. With `initial`, stage 1 starts from its generation
    module and stage 2's control branch (everything but the frozen generation module) from its
    interaction module."""
    if stage == "1":
        model = GenerationModule(model_config)
        if initial is not None:
            model.load_state_dict(initial.generation)
        return model
    previous = run_dir / CHECKPOINTS[STAGES[STAGES.index(stage) - 1]]
    if not previous.exists():
        raise FileNotFoundError(f"stage {stage} starts from {previous}: train the stage before it first")
    checkpoint = load_checkpoint(previous)
    if ModelConfig(**checkpoint["model_config"]) != model_config:
        raise ValueError(f"{previous} was trained with {checkpoint['model_config']}, not {asdict(model_config)}")
    generation = GenerationModule(model_config)
    if stage == "2":
        generation.load_state_dict(checkpoint["model"])
        model = InteractionModule(generation)
        if initial is not None:
            control = {key: value for key, value in initial.interaction.items() if not key.startswith("generation.")}
            model.load_state_dict({**model.state_dict(), **control})
        return model
    model = InteractionModule(generation)
    model.load_state_dict(checkpoint["model"])
    return model


def trainable_parameters(model) -> list[torch.nn.Parameter]:
    if isinstance(model, InteractionModule):
        return model.trainable_parameters()
    return list(model.parameters())


# ---------------------------------------------------------------- validation through the sampler
def torch_denoiser(model, text, valid, cond=None, cond_valid=None, hint=None, hint_mask=None):
    """The numpy sampler's denoise_fn for a torch module: the conditional and the unconditional (zero
    text; others and hints kept) halves as one batch of 2B, returned as the pair."""

    def twice(x):
        return None if x is None else torch.cat([x, x])

    text2 = torch.cat([text, torch.zeros_like(text)])
    fixed = dict(
        valid=twice(valid), cond=twice(cond), cond_valid=twice(cond_valid), hint=twice(hint), hint_mask=twice(hint_mask)
    )

    @torch.no_grad()
    def denoise(x_t: np.ndarray, t: np.ndarray):
        out = predict(model, twice(torch.from_numpy(x_t)), twice(torch.from_numpy(t)), text2, **fixed).numpy()
        return out[: len(x_t)], out[len(x_t) :]

    return denoise


def sample_validation(model, stage: str, data: TrainingData, cfg: TrainConfig) -> dict | None:
    """Draw motions for the first few validation clips and measure them against the real ones.

    Stage 1: person 1 from their text; stage 2: the last person given the real others; spatial:
    person 1 alone, their real pelvis trajectory as the hint. Returns foot skating (samples and real),
    mean absolute bone-length error (m) against the real person and, with hints, the hint error (m).
    """
    scenes = data.val
    chosen = [s for s in range(len(scenes)) if stage != "2" or len(scenes[s].persons) >= 2][: cfg.sample_prompts]
    if not chosen:
        return None
    examples = [
        Example(
            s,
            len(scenes[s].persons) - 1 if stage == "2" else 0,
            tuple(range(len(scenes[s].persons) - 1)) if stage == "2" else (),
        )
        for s in chosen
    ]
    lengths = [min(len(scenes[e.scene].persons[0]), cfg.crop_frames) for e in examples]
    rng = np.random.default_rng([cfg.seed, VAL_STREAM])
    batch = make_batch(
        examples,
        scenes,
        data,
        rng,
        replace(cfg, scene_as_person_text=0.0, text_dropout=0.0),
        timesteps=np.zeros(len(examples), int),
    )
    inputs = {key: batch[key] for key in ("text", "valid", "cond", "cond_valid")}
    if stage == "spatial":
        hint_mask = torch.zeros_like(batch["hint_mask"])
        hint_mask[..., JOINT_INDEX["pelvis"]] = batch["valid"]
        inputs.update(hint=batch["x0"][..., POSITIONS] * hint_mask.repeat_interleave(3, -1), hint_mask=hint_mask)
    model.eval()
    generated = sample(
        torch_denoiser(model, **inputs),
        tuple(batch["x0"].shape),
        rng,
        steps=cfg.sample_steps,
        guidance_scale=cfg.guidance_scale,
    )
    to_joints = lambda z, n: features_to_joints(denormalize(np.asarray(z)[:n], data.mean, data.std))  # noqa: E731
    fake = [to_joints(g, n) for g, n in zip(generated, lengths)]
    real = [to_joints(x, n) for x, n in zip(batch["x0"].numpy(), lengths)]
    result = {
        "prompts": [scenes[e.scene].scene_texts[0] for e in examples],
        "foot_skating": foot_skating_ratio(fake),
        "foot_skating_real": foot_skating_ratio(real),
        "bone_length_error": float(
            np.mean([np.abs(bone_lengths(f) - bone_lengths(r)).mean() for f, r in zip(fake, real)])
        ),
    }
    if stage == "spatial":
        masks = [m[:n].numpy() for m, n in zip(inputs["hint_mask"], lengths)]
        result["hint_error"] = spatial_control_errors(fake, real, masks)["average_error"]
    return result


# ---------------------------------------------------------------- the loop
class RunLog:
    def __init__(self, path: Path):
        self.path = path

    def write(self, event: str, **fields) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps({"event": event, **fields}) + "\n")


def _mean_terms(records: list[dict]) -> dict:
    return {key: float(np.mean([r[key] for r in records])) for key in records[0]}


@torch.no_grad()
def validation_loss(
    model, batches: list[dict], mean, std, stage: str, weights: losses.LossWeights, interaction_max_t: int
) -> dict:
    model.eval()
    records = []
    for batch in batches:
        terms = loss_terms(model, batch, mean, std, stage, interaction_max_t)
        records.append({"loss": weights.total(terms).item(), **{k: v.item() for k, v in terms.items()}})
    return _mean_terms(records)


def train_stage(
    stage: str,
    data: TrainingData,
    run_dir: Path,
    model_config: ModelConfig,
    cfg: TrainConfig,
    resume: bool,
    clock=time.perf_counter,
    progress: bool = True,
    initial: InitialWeights | None = None,
) -> dict:
    """Train one stage to its step count or time budget, checkpointing every val_every steps and at the
    end (also on Ctrl-C). Returns the last validation record ({} without validation data)."""
    path, log = run_dir / CHECKPOINTS[stage], RunLog(run_dir / LOG_FILE)
    cfg = replace(cfg, lr=STAGE_LR[stage] if cfg.lr is None else cfg.lr)
    mean_t, std_t = torch.from_numpy(data.mean), torch.from_numpy(data.std)
    weights = cfg.loss_weights

    torch.manual_seed(cfg.seed + STAGES.index(stage))
    model = build_model(stage, run_dir, model_config, initial)
    parameters = trainable_parameters(model)
    optimizer = torch.optim.AdamW(parameters, lr=cfg.lr, weight_decay=cfg.weight_decay)
    averaged = (
        torch.optim.swa_utils.AveragedModel(
            model, multi_avg_fn=torch.optim.swa_utils.get_ema_multi_avg_fn(cfg.ema_decay), use_buffers=True
        )
        if cfg.ema_decay > 0
        else None
    )
    served = averaged.module if averaged is not None else model  # what validation and the checkpoint's model see
    rng = np.random.default_rng([cfg.seed, STAGES.index(stage)])
    step, elapsed, val = 0, 0.0, {}
    if path.exists():
        if not resume:
            raise FileExistsError(f"{path} exists: resume to continue it (--resume), or use a new run directory")
        checkpoint = load_checkpoint(path)
        model.load_state_dict(checkpoint.get("trained_model", checkpoint["model"]))
        if averaged is not None:
            averaged.module.load_state_dict(checkpoint["model"])
            averaged.n_averaged.fill_(checkpoint.get("ema_updates", step))
        optimizer.load_state_dict(checkpoint["optimizer"])
        rng.bit_generator.state = checkpoint["rng"]["numpy"]
        torch.set_rng_state(checkpoint["rng"]["torch"])
        step, elapsed, val = checkpoint["step"], checkpoint["elapsed"], checkpoint["val_loss"]
    if cfg.finished(step, elapsed):
        print(f"stage {stage}: {path} is complete (step {step}, {elapsed / 60:.1f} min)")
        return val

    drawer = ExampleDrawer(stage, data.train, cfg)
    if not drawer.available():
        raise ValueError(f"stage {stage}: the training split has no suitable clips")
    # Fixed examples, crops, noise and timesteps (spread over the whole chain), as they are (no mirror
    # images) and with their texts: a loss comparable across steps.
    val_cfg = replace(cfg, mirror="none", text_dropout=0.0)
    val_drawer, val_rng = ExampleDrawer(stage, data.val, val_cfg), np.random.default_rng([cfg.seed, VAL_STREAM])
    spread = np.linspace(0, SOLVER.num_train_steps - 1, cfg.batch).astype(int)
    val_batches = [
        make_batch(val_drawer.draw_batch(val_rng, cfg.batch), data.val, data, val_rng, val_cfg, spread)
        for _ in range(cfg.val_batches if val_drawer.available() else 0)
    ]

    def save():
        averages = (
            {} if averaged is None else {"trained_model": model.state_dict(), "ema_updates": int(averaged.n_averaged)}
        )
        torch.save(
            {
                "stage": stage,
                "step": step,
                "elapsed": elapsed,
                "finished": cfg.finished(step, elapsed),
                "model": served.state_dict(),
                **averages,
                "optimizer": optimizer.state_dict(),
                "rng": {"numpy": rng.bit_generator.state, "torch": torch.get_rng_state()},
                "model_config": asdict(model_config),
                "train_config": asdict(cfg),
                "mean": mean_t,
                "std": std_t,
                "val_loss": val,
                "init_from": None if initial is None else initial.source,
            },
            path,
        )

    def validate():
        nonlocal val
        if val_batches:
            val = validation_loss(served, val_batches, mean_t, std_t, stage, weights, cfg.interaction_max_t)
            log.write("val", stage=stage, step=step, elapsed=round(elapsed, 2), **val)
            shown["val"] = f"{val['loss']:.3f}"
            bar.set_postfix(shown)
        save()

    bar = tqdm(total=cfg.steps, initial=step, desc=f"stage {stage}", unit="step", disable=not progress)
    recent, started, shown = [], clock() - elapsed, {"loss": "-", "val": f"{val['loss']:.3f}" if val else "-"}
    if step == 0:
        validate()  # the starting point; stage 2 and spatial start at the previous stage's function
    try:
        while not cfg.finished(step, elapsed):
            model.train()
            lr = cfg.learning_rate(step, elapsed)
            for group in optimizer.param_groups:
                group["lr"] = lr
            batch = make_batch(drawer.draw_batch(rng, cfg.batch), data.train, data, rng, cfg)
            terms = loss_terms(model, batch, mean_t, std_t, stage, cfg.interaction_max_t)
            total = weights.total(terms)
            optimizer.zero_grad(set_to_none=True)
            total.backward()
            torch.nn.utils.clip_grad_norm_(parameters, cfg.grad_clip)
            optimizer.step()
            if averaged is not None:
                averaged.update_parameters(model)
            step, elapsed = step + 1, clock() - started
            recent.append({"loss": total.item(), **{k: v.item() for k, v in terms.items()}})
            bar.update()
            done = cfg.finished(step, elapsed)
            if step % cfg.log_every == 0 or done:
                means = _mean_terms(recent)
                log.write("train", stage=stage, step=step, lr=lr, elapsed=round(elapsed, 2), **means)
                shown["loss"] = f"{means['loss']:.3f}"
                bar.set_postfix(shown)
                recent = []
            if step % cfg.val_every == 0 or done:
                validate()
    except KeyboardInterrupt:
        save()
        bar.close()
        print(f"stage {stage}: interrupted, saved {path} at step {step}")
        raise
    bar.close()
    figures = sample_validation(served, stage, data, cfg)
    if figures:
        log.write("sample", stage=stage, step=step, elapsed=round(elapsed, 2), **figures)
    return val


def load_training_data(
    corpus,
    model_config: ModelConfig,
    cfg: TrainConfig,
    encoder=None,
    stats: tuple[np.ndarray, np.ndarray] | None = None,
) -> TrainingData:
    """Train and val scenes, the embeddings of their texts (and mirrored texts), normalised with `stats`
    (mean, std), by default the corpus's own."""
    mean, std = stats if stats is not None else load_stats(Path(corpus) / "stats.npz")
    train = load_scenes(corpus, "train", mean, std, model_config.fps)
    val = load_scenes(corpus, "val", mean, std, model_config.fps)
    table = TextTable(corpus, train + val, cfg.mirror != "none", encoder)
    if table.vectors.shape[1] != model_config.text_dim:
        raise ValueError(f"text embeddings are {table.vectors.shape[1]}-d, the model takes {model_config.text_dim}")
    return TrainingData(train, val, table, FeatureMirror(mean, std), mean, std)


def train(
    corpus,
    run_dir,
    stages=STAGES,
    model_config: ModelConfig | None = None,
    cfg: TrainConfig | None = None,
    resume: bool = False,
    encoder=None,
    clock=time.perf_counter,
    progress: bool = True,
    initial: InitialWeights | None = None,
) -> dict:
    """Run `stages` in order into `run_dir`, from scratch or from `initial`: its network (which the run may
    extend by partner_frames only) and its feature statistics, which normalise the corpus in place of
    the corpus's own, because the weights are only meaningful in the features they were trained on (so a
    run from a bundle may train on a wider corpus than the bundle's). `clock` is the wall clock the
    minutes budget reads (a parameter so a test can stop a stage at a chosen step). Returns the last val
    loss of each stage."""
    model_config = model_config or (initial.config if initial is not None else ModelConfig.cpu_default())
    if initial is not None and replace(model_config, partner_frames=initial.config.partner_frames) != initial.config:
        raise ValueError(
            f"{initial.source['bundle']} holds the network {asdict(initial.config)}: a run from it "
            f"may add partner_frames only, not {asdict(model_config)}"
        )
    cfg = cfg or TrainConfig(steps=1000)
    cfg = replace(cfg, crop_frames=min(cfg.crop_frames, model_config.max_frames))
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    torch.set_num_threads(cfg.threads)
    start = time.perf_counter()
    data = load_training_data(
        corpus, model_config, cfg, encoder, stats=None if initial is None else (initial.mean, initial.std)
    )
    print(
        f"loaded {len(data.train)} train and {len(data.val)} val clips, {len(data.texts.index)} texts "
        f"in {time.perf_counter() - start:.1f} s"
    )
    return {
        stage: train_stage(stage, data, run_dir, model_config, cfg, resume, clock, progress, initial)
        for stage in stages
    }
