"""InterHuman-layout folders -> per-person 262-d features at the model frame rate.

Layout (spec section 1), extended to any number of persons k = 1..N:
    DIR/motions_processed/person{k}/{id}.npy   (T, 492) raw InterHuman or (T, 262) our features
    DIR/annots/{id}.txt                         scene (interaction) descriptions, one per line
    DIR/separate_annots/text{k}/{id}.txt        person k's descriptions, line-aligned with annots
    DIR/split/{train,val,test}.txt, DIR/ignore_list.txt   one id per line
    DIR/meta.json                               optional {"fps": ...}
The column count tells the two motion kinds apart. 492: SMPL-H joint positions (Z up) and local 6D
rotations at 30 fps by default; converted to Y up, canonicalised as one scene and turned into features.
262: our procedural corpus, already canonical; used as they are (only resampled if the rate differs).
"""
from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.features import (
    FEATURE_DIM,
    canonicalize,
    features_to_joints,
    features_to_rotations,
    motion_to_features,
)
from model.data.loaders import (
    MODEL_FPS,
    Z_UP_TO_Y_UP,
    resample_positions,
    resample_rotations,
)
from model.skeleton import NUM_JOINTS, sixd_to_matrix

RAW_COLUMNS = 492
RAW_POSITIONS = slice(0, NUM_JOINTS * 3)  # the 22 body joints of the 62 SMPL-H joints
RAW_ROTATIONS = slice(62 * 3, 62 * 3 + (NUM_JOINTS - 1) * 6)  # local 6D of joints 1..21
RAW_FPS = 30


@dataclass
class MotionRecord:
    """One clip: features (T, 262) float32 per person, all of one length, in one canonical frame."""

    id: str
    features: list[np.ndarray]
    scene_texts: list[str]
    person_texts: list[list[str]]  # per person, line-aligned with scene_texts ([] if not annotated)


def read_lines(path: Path) -> list[str]:
    """Stripped non-empty lines; [] for a missing file (InterGen's InterHuman has no separate_annots)."""
    if not path.exists():
        return []
    return [line.strip() for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]


def read_split(root, split: str) -> list[str]:
    """Ids listed in split/{split}.txt, minus those in ignore_list.txt."""
    root = Path(root)
    ignored = set(read_lines(root / "ignore_list.txt"))
    return [clip_id for clip_id in read_lines(root / "split" / f"{split}.txt") if clip_id not in ignored]


def person_files(root, clip_id: str) -> list[Path]:
    """motions_processed/person1..personN/{id}.npy, as many as exist without a gap."""
    files, k = [], 1
    while (path := Path(root) / "motions_processed" / f"person{k}" / f"{clip_id}.npy").exists():
        files.append(path)
        k += 1
    return files


def source_fps(root, columns: int) -> float:
    """meta.json's "fps" if given, else InterHuman's 30 for raw data and the model rate for ours."""
    meta = Path(root) / "meta.json"
    fps = json.loads(meta.read_text()).get("fps") if meta.exists() else None
    return float(fps or (RAW_FPS if columns == RAW_COLUMNS else MODEL_FPS))


def raw_to_motion(raw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T, 492) raw InterHuman -> joints (T, 22, 3) in our Y-up axes, local rotations (T, 21, 3, 3).
    Local rotations are relative to the parent's frame, so the change of world axes leaves them alone."""
    frames = len(raw)
    joints = raw[:, RAW_POSITIONS].reshape(frames, NUM_JOINTS, 3).astype(np.float64) @ Z_UP_TO_Y_UP.T
    return joints, sixd_to_matrix(raw[:, RAW_ROTATIONS].reshape(frames, NUM_JOINTS - 1, 6))


def _with_root(local_rotations: np.ndarray) -> np.ndarray:
    """(T, 21, 3, 3) -> (T, 22, 3, 3) with an identity root: the features do not store the root
    orientation (it follows from the joint positions), so any placeholder does."""
    identity = np.broadcast_to(np.eye(3), (len(local_rotations), 1, 3, 3))
    return np.concatenate([identity, local_rotations], axis=1)


def _features(joints, local_rotations, from_fps: float, to_fps: float) -> np.ndarray:
    if from_fps != to_fps:
        joints = resample_positions(joints, from_fps, to_fps)
        local_rotations = resample_rotations(local_rotations, from_fps, to_fps)
    return motion_to_features(joints, _with_root(local_rotations), to_fps)


def load_motions(root, clip_id: str, fps: float = MODEL_FPS) -> list[np.ndarray]:
    """Every person's (T, 262) float32 features of one clip at `fps`."""
    files = person_files(root, clip_id)
    if not files:
        raise FileNotFoundError(f"no motions_processed/person1/{clip_id}.npy under {root}")
    arrays = [np.load(path) for path in files]
    columns = {a.shape[-1] for a in arrays}
    if len(columns) != 1 or not columns <= {RAW_COLUMNS, FEATURE_DIM}:
        raise ValueError(f"{clip_id}: expected {RAW_COLUMNS} or {FEATURE_DIM} columns, got {sorted(columns)}")
    columns = columns.pop()
    frames = min(len(a) for a in arrays)  # persons of one capture share the clock; trim stray frames
    arrays = [a[:frames] for a in arrays]
    from_fps = source_fps(root, columns)
    if columns == FEATURE_DIM:
        if from_fps == fps:
            return [a.astype(np.float32) for a in arrays]
        return [_features(features_to_joints(a), features_to_rotations(a), from_fps, fps) for a in arrays]
    motions = [raw_to_motion(a) for a in arrays]
    canonical, _ = canonicalize([(joints, None) for joints, _ in motions])
    return [_features(joints, local, from_fps, fps) for (joints, _), (_, local) in zip(canonical, motions)]


def load_clip(root, clip_id: str, fps: float = MODEL_FPS) -> MotionRecord:
    root = Path(root)
    features = load_motions(root, clip_id, fps)
    person_texts = [read_lines(root / "separate_annots" / f"text{k}" / f"{clip_id}.txt")
                    for k in range(1, len(features) + 1)]
    return MotionRecord(clip_id, features, read_lines(root / "annots" / f"{clip_id}.txt"), person_texts)


def iter_interhuman(root, split: str = "train", fps: float = MODEL_FPS) -> Iterator[MotionRecord]:
    """The clips of one split, one at a time (InterHuman is ~7.8k clips: no need to hold them all)."""
    for clip_id in read_split(root, split):
        yield load_clip(root, clip_id, fps)


def split_texts(root, split: str = "train") -> list[str]:
    """Every scene and person text of the clips of one split, each once, sorted (read without the motions)."""
    root = Path(root)
    texts = set()
    for clip_id in read_split(root, split):
        texts.update(read_lines(root / "annots" / f"{clip_id}.txt"))
        k = 1
        while (path := root / "separate_annots" / f"text{k}" / f"{clip_id}.txt").is_file():
            texts.update(read_lines(path))
            k += 1
    return sorted(texts)
