"""The corpus writer: draws clips from the scene registries and writes them in the InterHuman layout,
extended from two persons to N (motions_processed/personK, separate_annots/textK for K = 1..N), so one
loader reads this corpus and real InterHuman data alike.

    DIR/motions_processed/personK/{id}.npy   (T, 262) float32 features, canonical frame of person 1
    DIR/annots/{id}.txt                      the scene (interaction) description
    DIR/separate_annots/textK/{id}.txt       person K's individual description, line-aligned
    DIR/split/{train,val,test}.txt, DIR/ignore_list.txt (empty: no clip is excluded)
    DIR/clips.tsv, DIR/meta.json, DIR/stats.npz (mean/std of the train split, all persons)

Clip i is drawn from np.random.default_rng([seed, i]) alone, so a corpus is the same for a seed
whatever the number of worker processes.
"""
from __future__ import annotations

import json
import multiprocessing
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from tqdm import tqdm

from model.data.corpus.actions import SINGLE
from model.data.corpus.clip import Clip
from model.data.corpus.groups import GROUPS
from model.data.corpus.interactions import PAIRS
from model.features import FEATURE_DIM, MODEL_FPS, canonicalize, compute_stats, motion_to_features, save_stats
from model.skeleton import JOINT_NAMES, PARENTS

GENERATOR_VERSION = "2"  # bump whenever a generator changes what a seed produces
REGISTRIES = {"single": SINGLE, "pairs": PAIRS, "groups": GROUPS}
# Share of clips drawn from each registry (groups pick 3 or 4 persons themselves); within a registry
# every kind is equally likely.
REGISTRY_SHARES = {"single": 0.40, "pairs": 0.45, "groups": 0.15}
HELD_OUT_SHARE = 0.05  # of the clips for val and again for test; the rest is train
SPLIT_STREAM = 1  # seeds the split permutation apart from the clip streams [seed, index]


def find_generator(kind: str):
    """The scene generator fn(rng, fps) -> Clip registered under `kind`."""
    found = [registry[kind] for registry in REGISTRIES.values() if kind in registry]
    if len(found) != 1:
        known = sorted(k for registry in REGISTRIES.values() for k in registry)
        raise KeyError(f"kind {kind!r} is registered {len(found)} times; known kinds: {', '.join(known)}")
    return found[0]


def choose_kind(rng: np.random.Generator) -> tuple[str, str]:
    """(registry, kind): a registry by REGISTRY_SHARES, then one of its kinds uniformly."""
    names = list(REGISTRY_SHARES)
    name = names[rng.choice(len(names), p=list(REGISTRY_SHARES.values()))]
    kinds = sorted(REGISTRIES[name])
    return name, kinds[rng.integers(len(kinds))]


def draw_clip(seed: int, index: int, fps: int) -> Clip:
    """Clip `index` of the corpus for `seed`; the kind and the clip come from one stream."""
    rng = np.random.default_rng([seed, index])
    name, kind = choose_kind(rng)
    return REGISTRIES[name][kind](rng, fps)


def clip_features(clip: Clip) -> list[np.ndarray]:
    """(T, 262) features per person in the canonical frame of person 1 (generators put the floor at 0)."""
    canonical, _ = canonicalize([(p.joints(), p.rotations) for p in clip.persons], floor=0.0)
    return [motion_to_features(joints, rotations, clip.fps) for joints, rotations in canonical]


def _single_line(text: str) -> str:
    return " ".join(text.split()) + "\n"


def _write_clip(task) -> tuple[str, str, int, int]:
    """Worker: generate clip `index`, write its files, return its clips.tsv row."""
    out_dir, seed, index, fps, clip_id = task
    clip = draw_clip(seed, index, fps)
    for k, (features, text) in enumerate(zip(clip_features(clip), clip.person_texts), start=1):
        motion_dir = out_dir / "motions_processed" / f"person{k}"
        text_dir = out_dir / "separate_annots" / f"text{k}"
        motion_dir.mkdir(parents=True, exist_ok=True)
        text_dir.mkdir(parents=True, exist_ok=True)
        np.save(motion_dir / f"{clip_id}.npy", features)
        (text_dir / f"{clip_id}.txt").write_text(_single_line(text))
    (out_dir / "annots" / f"{clip_id}.txt").write_text(_single_line(clip.scene_text))
    return clip_id, clip.kind, len(clip.persons), clip.persons[0].frames


def split_ids(ids: list[str], seed: int) -> dict[str, list[str]]:
    """Deterministic ~90/5/5 train/val/test split of `ids`, each list sorted."""
    order = np.random.default_rng([seed, SPLIT_STREAM]).permutation(len(ids))
    held_out = round(HELD_OUT_SHARE * len(ids))
    parts = {"val": order[:held_out], "test": order[held_out:2 * held_out], "train": order[2 * held_out:]}
    return {name: sorted(ids[i] for i in part) for name, part in parts.items()}


def _train_features(out_dir: Path, rows, train_ids: set[str]):
    """Every person's features of every train clip, read back from what was written."""
    for clip_id, _, persons, _ in rows:
        if clip_id in train_ids:
            for k in range(1, persons + 1):
                yield np.load(out_dir / "motions_processed" / f"person{k}" / f"{clip_id}.npy")


def build_corpus(out_dir, clips: int, seed: int, workers: int = 2, fps: int = MODEL_FPS,
                 progress: bool = True) -> dict:
    """Write `clips` clips for `seed` into the empty or new directory `out_dir`; returns meta.json's dict."""
    start = time.perf_counter()
    out_dir = Path(out_dir)
    if out_dir.exists() and any(out_dir.iterdir()):
        raise FileExistsError(f"{out_dir} is not empty; a corpus is written into an empty directory")
    (out_dir / "annots").mkdir(parents=True, exist_ok=True)
    (out_dir / "split").mkdir(exist_ok=True)

    width = max(6, len(str(clips - 1)))
    ids = [f"{index:0{width}d}" for index in range(clips)]
    tasks = [(out_dir, seed, index, fps, clip_id) for index, clip_id in enumerate(ids)]
    bar = dict(total=clips, unit="clip", desc="corpus", file=sys.stderr, disable=not progress)
    if workers <= 1:
        rows = [_write_clip(task) for task in tqdm(tasks, **bar)]
    else:
        # imap keeps the order; chunks keep the inter-process traffic small next to the work.
        chunk = max(1, min(64, clips // (workers * 8)))
        with multiprocessing.Pool(workers) as pool:
            rows = list(tqdm(pool.imap(_write_clip, tasks, chunksize=chunk), **bar))

    splits = split_ids(ids, seed)
    for name, members in splits.items():
        (out_dir / "split" / f"{name}.txt").write_text("".join(f"{i}\n" for i in members))
    (out_dir / "ignore_list.txt").write_text("")
    (out_dir / "clips.tsv").write_text(
        "id\tkind\tpersons\tframes\n" + "".join("\t".join(map(str, row)) + "\n" for row in rows))
    mean, std = compute_stats(_train_features(out_dir, rows, set(splits["train"])))
    save_stats(out_dir / "stats.npz", mean, std)

    meta = {
        "format": "InterHuman layout extended to N persons (personK, textK for K = 1..N)",
        "generator_version": GENERATOR_VERSION,
        "seed": seed,
        "clips": clips,
        "fps": fps,
        "feature_dim": FEATURE_DIM,
        "joint_names": list(JOINT_NAMES),
        "parents": list(PARENTS),
        "frames": sum(row[3] for row in rows),
        "splits": {name: len(members) for name, members in splits.items()},
        "counts": {
            "kinds": dict(sorted(Counter(row[1] for row in rows).items())),
            "persons": {str(n): c for n, c in sorted(Counter(row[2] for row in rows).items())},
        },
        "workers": workers,
        "elapsed_seconds": round(time.perf_counter() - start, 2),
    }
    (out_dir / "meta.json").write_text(json.dumps(meta, indent=2) + "\n")
    return meta
