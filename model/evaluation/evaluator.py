"""The text-motion evaluator (torch): a small contrastive model in the spirit of InterGen's InterCLIP,
whose embeddings the evaluation metrics (model/evaluation/metrics.py) are computed on.

Motion encoder: the 258 features of each person and frame (the 262 without the four foot contacts),
normalised with the corpus statistics, grouped into tokens of `patch` frames per person (a 10 s clip of
two persons is 2 x 50 tokens, cheap enough for 2 CPU cores); a person-slot and a time embedding are
added, a learnable query token is prepended, and a few transformer layers read it all; the query's
output, projected and L2-normalised, is the embedding. Frame padding and an absent second person are
key-padding-masked, so one encoder reads 1- and 2-person clips. Text encoder: an MLP over the frozen
384-d MiniLM sentence embedding, L2-normalised. Trained with the symmetric cross-entropy of CLIP,
learnable temperature; clips in a batch that share a text are all positives of it (soft targets), as
a template corpus repeats sentences.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F

from model.data.loaders.interhuman import iter_interhuman
from model.evaluation.metrics import r_precision
from model.features import CONTACTS, load_stats

MOTION_DIM = CONTACTS.start  # 258: the features without the foot contacts
TEXT_CACHE = "text_embeddings.npz"


@dataclass(frozen=True)
class EvaluatorConfig:
    text_dim: int = 384  # MiniLM sentence embedding
    embed_dim: int = 512  # the shared embedding space
    d_model: int = 256
    layers: int = 4
    heads: int = 4
    ff_dim: int = 512
    dropout: float = 0.1
    patch: int = 8  # frames per motion token (0.4 s at 20 fps)
    max_frames: int = 200  # longer clips are cut to their first max_frames
    max_persons: int = 2
    temperature: float = 0.07  # initial; learnt

    @classmethod
    def tiny(cls) -> EvaluatorConfig:
        """For unit tests."""
        return cls(embed_dim=32, d_model=32, layers=1, heads=2, ff_dim=64, dropout=0.0)


class MotionEncoder(nn.Module):
    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        self.config = config
        d = config.d_model
        self.patch_in = nn.Linear(config.patch * MOTION_DIM, d)
        self.time_embedding = nn.Parameter(torch.randn(math.ceil(config.max_frames / config.patch), d) * 0.02)
        self.person_embedding = nn.Parameter(torch.randn(config.max_persons, d) * 0.02)
        self.query = nn.Parameter(torch.randn(d) * 0.02)
        layer = nn.TransformerEncoderLayer(
            d, config.heads, config.ff_dim, config.dropout, activation="gelu", batch_first=True, norm_first=True
        )
        self.transformer = nn.TransformerEncoder(layer, config.layers, enable_nested_tensor=False)
        self.norm = nn.LayerNorm(d)
        self.out = nn.Linear(d, config.embed_dim)

    def forward(self, motion: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
        """motion (B, P, T, 258) normalised, zero where not valid; valid (B, P, T) bool: real frames of
        present persons. T is a multiple of `patch`. Returns (B, embed_dim) unit vectors."""
        batch, persons, frames, _ = motion.shape
        patches = frames // self.config.patch
        tokens = self.patch_in(motion.reshape(batch, persons, patches, -1))
        tokens = tokens + self.time_embedding[:patches] + self.person_embedding[:persons, None]
        token_valid = valid.reshape(batch, persons, patches, -1).any(-1).reshape(batch, -1)
        tokens = torch.cat([self.query.expand(batch, 1, -1), tokens.reshape(batch, persons * patches, -1)], 1)
        ignore = torch.cat([torch.zeros(batch, 1, dtype=torch.bool), ~token_valid], 1)
        hidden = self.transformer(tokens, src_key_padding_mask=ignore)
        return F.normalize(self.out(self.norm(hidden[:, 0])), dim=-1)


class TextHead(nn.Module):
    def __init__(self, config: EvaluatorConfig):
        super().__init__()
        self.mlp = nn.Sequential(
            nn.Linear(config.text_dim, config.embed_dim),
            nn.GELU(),
            nn.Dropout(config.dropout),
            nn.Linear(config.embed_dim, config.embed_dim),
        )

    def forward(self, sentence: torch.Tensor) -> torch.Tensor:
        return F.normalize(self.mlp(sentence), dim=-1)


class Evaluator(nn.Module):
    """Both encoders, the temperature and the motion statistics (a checkpoint is self-contained)."""

    def __init__(self, config: EvaluatorConfig, mean: np.ndarray, std: np.ndarray):
        super().__init__()
        self.config = config
        self.motion_encoder = MotionEncoder(config)
        self.text_head = TextHead(config)
        self.log_scale = nn.Parameter(torch.tensor(math.log(1.0 / config.temperature)))
        self.register_buffer("mean", torch.as_tensor(np.asarray(mean)[:MOTION_DIM], dtype=torch.float32))
        self.register_buffer("std", torch.as_tensor(np.asarray(std)[:MOTION_DIM], dtype=torch.float32))

    def prepare(self, clips) -> tuple[torch.Tensor, torch.Tensor]:
        """Pad a list of clips (each a list of per-person (T, 258 or 262) raw features) into
        (B, P, T, 258) normalised motion and (B, P, T) validity, P the most persons of a clip (a batch
        of single persons skips the empty slot's tokens; masked, they would not change the result)."""
        config = self.config
        persons = max(len(clip) for clip in clips)
        if persons > config.max_persons:
            raise ValueError(f"the evaluator reads up to {config.max_persons} persons, got {persons}")
        frames = min(config.max_frames, max(len(clip[0]) for clip in clips))
        frames = math.ceil(frames / config.patch) * config.patch
        motion = torch.zeros(len(clips), persons, frames, MOTION_DIM)
        valid = torch.zeros(len(clips), persons, frames, dtype=torch.bool)
        for i, clip in enumerate(clips):
            for p, features in enumerate(clip):
                x = torch.as_tensor(np.asarray(features)[: config.max_frames, :MOTION_DIM], dtype=torch.float32)
                motion[i, p, : len(x)] = (x - self.mean) / self.std
                valid[i, p, : len(x)] = True
        return motion, valid

    def logits(self, motion_embeddings, text_embeddings) -> torch.Tensor:
        return self.log_scale.clamp(max=math.log(100.0)).exp() * motion_embeddings @ text_embeddings.T

    @torch.no_grad()
    def embed_motion(self, clips, batch_size: int = 64) -> np.ndarray:
        """(N, embed_dim) float32 embeddings of N clips, each a list of per-person (T, 262) features."""
        self.eval()
        out = [self.motion_encoder(*self.prepare(clips[i : i + batch_size])) for i in range(0, len(clips), batch_size)]
        return torch.cat(out).numpy()

    @torch.no_grad()
    def embed_text(self, sentence_embeddings) -> np.ndarray:
        """(N, embed_dim) float32 embeddings of (N, 384) MiniLM sentence embeddings."""
        self.eval()
        return self.text_head(torch.as_tensor(np.asarray(sentence_embeddings), dtype=torch.float32)).numpy()


def contrastive_loss(logits: torch.Tensor, text_ids: torch.Tensor) -> torch.Tensor:
    """Symmetric cross-entropy of (B, B) motion-to-text logits; every pair of clips whose texts are
    the same sentence is a positive (targets spread evenly over them)."""
    same = (text_ids[:, None] == text_ids[None, :]).float()
    targets = same / same.sum(1, keepdim=True)  # symmetric, so the transpose's targets are targets.T
    return (F.cross_entropy(logits, targets) + F.cross_entropy(logits.T, targets.T)) / 2


def save_evaluator(model: Evaluator, path, history: dict | None = None) -> None:
    torch.save({"config": asdict(model.config), "state": model.state_dict(), "history": history or {}}, path)


def load_evaluator(path) -> Evaluator:
    checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    state = checkpoint["state"]
    model = Evaluator(EvaluatorConfig(**checkpoint["config"]), state["mean"].numpy(), state["std"].numpy())
    model.load_state_dict(state)
    return model.eval()


# ---------------------------------------------------------------- text embeddings, cached
def sentence_embeddings(corpus_dir, texts, encoder=None) -> dict[str, np.ndarray]:
    """MiniLM embeddings of `texts`, read from DIR/text_embeddings.npz where cached; the missing ones
    are encoded (with `encoder`, or the packaged SentenceEncoder) and added to the cache."""
    path = Path(corpus_dir) / TEXT_CACHE
    cache = {}
    if path.exists():
        with np.load(path) as stored:
            cache = dict(zip(stored["texts"].tolist(), stored["embeddings"]))
    missing = sorted(set(texts) - set(cache))
    if missing:
        if encoder is None:
            from model.text_encoder import SentenceEncoder

            encoder = SentenceEncoder.from_package()
        cache.update(zip(missing, np.asarray(encoder.encode(missing), dtype=np.float32)))
        keys = sorted(cache)
        # A temporary of this writer's own, so that two evaluations of one corpus at once do not write
        # into one file; readers never see a half-written cache, and the last writer's cache stays.
        with tempfile.NamedTemporaryFile(dir=path.parent, prefix=".text_embeddings.", suffix=".npz", delete=False) as f:
            try:
                np.savez(f, texts=np.array(keys), embeddings=np.stack([cache[k] for k in keys]))
            except BaseException:
                os.unlink(f.name)
                raise
        os.replace(f.name, path)
    return {text: cache[text] for text in texts}


# ---------------------------------------------------------------- training
@dataclass
class Split:
    """The clips of one split the evaluator can read: raw features and one text id per clip line."""

    clips: list[list[np.ndarray]]
    texts: list[list[int]]  # per clip, indices into the shared sentence list (one per scene text)


def load_split(corpus_dir, split: str, max_persons: int, sentence_index: dict[str, int]) -> Split:
    """Clips of `split` with 1..max_persons persons and a scene text; registers unseen sentences in
    `sentence_index`."""
    clips, texts = [], []
    for record in iter_interhuman(corpus_dir, split):
        if len(record.features) <= max_persons and record.scene_texts:
            clips.append([f[:, :MOTION_DIM] for f in record.features])
            texts.append([sentence_index.setdefault(t, len(sentence_index)) for t in record.scene_texts])
    return Split(clips, texts)


def retrieval(model: Evaluator, split: Split, sentences: torch.Tensor) -> dict[str, float]:
    """Validation: R-precision top-1/2/3 in batches of 32 (the first text of each clip) and top1_all,
    the share of texts whose nearest motion over the whole split has that same sentence."""
    motion = model.embed_motion(split.clips)
    ids = np.array([t[0] for t in split.texts])
    text = model.embed_text(sentences[ids].numpy())
    nearest = np.argmax(text @ motion.T, axis=1)  # unit vectors: largest dot = smallest distance
    result = {"top1_all": float(np.mean(ids[nearest] == ids))}
    if len(motion) >= 32:
        result.update(zip(("r1", "r2", "r3"), r_precision(text, motion).tolist()))
    return result


def train_evaluator(
    corpus_dir,
    out_path,
    steps: int = 1200,
    batch: int = 64,
    seed: int = 0,
    config: EvaluatorConfig | None = None,
    lr: float = 5e-4,
    weight_decay: float = 0.01,
    eval_every: int = 250,
    encoder=None,
    log=print,
) -> dict:
    """Train on the corpus's train split (scene texts), validate on val, save to out_path.

    The motion statistics are the corpus's stats.npz; the sentence embeddings are computed once and
    cached next to the corpus. AdamW with a linear warm-up over 5 % of the steps, then cosine decay.
    Returns the history (also stored in the checkpoint): loss and elapsed seconds of every step, and
    the validation retrievals.
    """
    config = config or EvaluatorConfig()
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    sentence_index: dict[str, int] = {}
    train = load_split(corpus_dir, "train", config.max_persons, sentence_index)
    val = load_split(corpus_dir, "val", config.max_persons, sentence_index)
    if len(train.clips) < 2:
        raise ValueError(f"{corpus_dir}: fewer than two usable train clips")
    cached = sentence_embeddings(corpus_dir, list(sentence_index), encoder)
    sentences = torch.as_tensor(np.stack([cached[t] for t in sentence_index]))
    log(
        f"evaluator: {len(train.clips)} train / {len(val.clips)} val clips, {len(sentence_index)} sentences, "
        f"loaded in {time.perf_counter() - start:.1f} s"
    )

    mean, std = load_stats(Path(corpus_dir) / "stats.npz")
    model = Evaluator(config, mean, std)
    optimizer = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    warmup = max(1, steps // 20)

    def lr_factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        return 0.5 * (1 + math.cos(math.pi * (step - warmup) / max(1, steps - warmup)))

    schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lr_factor)
    history = {"step": [], "loss": [], "seconds": [], "val": []}
    batch = min(batch, len(train.clips))
    for step in range(1, steps + 1):
        model.train()
        chosen = rng.choice(len(train.clips), batch, replace=False)
        text_ids = torch.tensor([train.texts[i][rng.integers(len(train.texts[i]))] for i in chosen])
        motion_embeddings = model.motion_encoder(*model.prepare([train.clips[i] for i in chosen]))
        loss = contrastive_loss(model.logits(motion_embeddings, model.text_head(sentences[text_ids])), text_ids)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
        schedule.step()
        history["step"].append(step)
        history["loss"].append(loss.item())
        history["seconds"].append(time.perf_counter() - start)
        if val.clips and (step % eval_every == 0 or step == steps):
            scores = retrieval(model, val, sentences)
            history["val"].append({"step": step, **scores})
            window = history["loss"][-eval_every:]
            log(
                f"step {step}/{steps}  loss {np.mean(window):.3f}  temperature "
                f"{1 / model.log_scale.exp().item():.3f}  val "
                + "  ".join(f"{k} {v:.3f}" for k, v in scores.items())
                + f"  ({time.perf_counter() - start:.0f} s)"
            )
    save_evaluator(model, out_path, history)
    return history
