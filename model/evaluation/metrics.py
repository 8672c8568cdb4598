"""Evaluation metrics of text-to-motion (numpy only).

Embedding metrics take the evaluator's (N, D) text and motion embeddings, row i of one matching row i of
the other: R-precision, FID, MM Dist, Diversity, MModality (InterGen/T2M conventions). Joint metrics take
(T, 22, 3) joint positions in metres at the model frame rate: spatial-control errors, foot skating, stance
onsets and the root proximity of groups. `summarize` turns repeats into mean +- 1.96 std / sqrt(n).
"""

from __future__ import annotations

import numpy as np

from model.features import MODEL_FPS
from model.skeleton import FOOT_JOINTS, JOINT_INDEX


def pairwise_distances(a, b) -> np.ndarray:
    """(N, M) Euclidean distances between the rows of a (N, D) and b (M, D)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    squared = np.sum(a * a, 1)[:, None] + np.sum(b * b, 1)[None, :] - 2.0 * a @ b.T
    return np.sqrt(np.maximum(squared, 0.0))


def r_precision(text_embeddings, motion_embeddings, batch_size: int = 32, top_k: int = 3) -> np.ndarray:
    """(top_k,) fraction of texts whose own motion ranks within the first 1..top_k motions of its batch.

    The rows are cut in order into batches of `batch_size` (a remainder smaller than a batch is left
    out, as a smaller batch would be an easier test); within a batch each text ranks the batch's motions
    by Euclidean distance, the matching motion being the one in the same row. Ties count against it.
    """
    text, motion = np.asarray(text_embeddings), np.asarray(motion_embeddings)
    batches = len(text) // batch_size
    if batches == 0:
        raise ValueError(f"R-precision needs at least {batch_size} pairs, got {len(text)}")
    hits = np.zeros(top_k)
    for b in range(batches):
        rows = slice(b * batch_size, (b + 1) * batch_size)
        distances = pairwise_distances(text[rows], motion[rows])
        own = np.diag(distances)
        rank = np.sum(distances <= own[:, None], axis=1) - 1  # other motions at least as close
        hits += [np.sum(rank < k) for k in range(1, top_k + 1)]
    return hits / (batches * batch_size)


def matching_distance(text_embeddings, motion_embeddings) -> float:
    """MM Dist: mean Euclidean distance between each text and its own motion."""
    difference = np.asarray(text_embeddings, dtype=np.float64) - np.asarray(motion_embeddings, dtype=np.float64)
    return float(np.mean(np.linalg.norm(difference, axis=1)))


def _psd_sqrt(matrix: np.ndarray) -> np.ndarray:
    """Square root of a symmetric positive semi-definite matrix (rounding negatives to 0)."""
    values, vectors = np.linalg.eigh((matrix + matrix.T) / 2.0)
    return (vectors * np.sqrt(np.maximum(values, 0.0))) @ vectors.T


def frechet_distance(a, b) -> float:
    """FID between the Gaussians fitted to two embedding sets (N, D) and (M, D).

    ||mu_a - mu_b||^2 + tr(S_a) + tr(S_b) - 2 tr((S_a S_b)^1/2). The last trace equals the sum of the
    square roots of the eigenvalues of S_a^1/2 S_b S_a^1/2, which is symmetric positive semi-definite:
    two symmetric eigen-decompositions instead of the square root of the non-symmetric product
    (scipy.linalg.sqrtm), so no complex round-off to discard and no scipy dependency.
    """
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    root_a = _psd_sqrt(cov_a)
    cross = np.linalg.eigvalsh(root_a @ cov_b @ root_a)
    trace_sqrt = np.sum(np.sqrt(np.maximum(cross, 0.0)))
    mean_term = np.sum(np.square(a.mean(0) - b.mean(0)))
    return float(mean_term + np.trace(cov_a) + np.trace(cov_b) - 2.0 * trace_sqrt)


def diversity(embeddings, pairs: int = 300, rng: np.random.Generator | None = None) -> float:
    """Mean distance between `pairs` random pairs: two draws of `pairs` rows without replacement."""
    x = np.asarray(embeddings, dtype=np.float64)
    if len(x) < pairs:
        raise ValueError(f"diversity over {pairs} pairs needs at least {pairs} embeddings, got {len(x)}")
    rng = rng or np.random.default_rng(0)
    first, second = rng.choice(len(x), pairs, replace=False), rng.choice(len(x), pairs, replace=False)
    return float(np.mean(np.linalg.norm(x[first] - x[second], axis=1)))


def multimodality(embeddings, pairs: int = 10, rng: np.random.Generator | None = None) -> float:
    """MModality: mean distance between two different generations of the same prompt.

    embeddings: (prompts, generations, D), generations >= 2; `pairs` random pairs of distinct
    generations per prompt.
    """
    x = np.asarray(embeddings, dtype=np.float64)
    prompts, generations = x.shape[:2]
    if generations < 2:
        raise ValueError("MModality needs at least two generations per prompt")
    rng = rng or np.random.default_rng(0)
    first = rng.integers(generations, size=(prompts, pairs))
    second = (first + rng.integers(1, generations, size=(prompts, pairs))) % generations  # never first
    rows = np.arange(prompts)[:, None]
    return float(np.mean(np.linalg.norm(x[rows, first] - x[rows, second], axis=-1)))


# ---------------------------------------------------------------- spatial control
def spatial_control_errors(joints, targets, masks, thresholds=(0.2, 0.5)) -> dict[str, float]:
    """Errors at the controlled keyframes (OmniControl's metrics), pooled over sequences.

    joints, targets: per sequence (T, 22, 3) generated and requested positions; masks: per sequence
    (T, 22) bool, True where a joint is controlled at a frame (a "keyframe"). Returns
      average_error: mean distance (m) over all keyframes,
      trajectory_error_{thr}: fraction of sequences with any keyframe off by more than thr,
      location_error_{thr}: fraction of keyframes off by more than thr.
    Sequences without a keyframe are left out.
    """
    errors = []
    for generated, target, mask in zip(joints, targets, masks):
        mask = np.asarray(mask, dtype=bool)
        if mask.any():
            errors.append(np.linalg.norm(np.asarray(generated) - np.asarray(target), axis=-1)[mask])
    if not errors:
        raise ValueError("no controlled keyframe in any sequence")
    pooled = np.concatenate(errors)
    result = {"average_error": float(pooled.mean())}
    for thr in thresholds:
        result[f"trajectory_error_{thr:g}"] = float(np.mean([np.any(e > thr) for e in errors]))
        result[f"location_error_{thr:g}"] = float(np.mean(pooled > thr))
    return result


SKATING_HEIGHT = 0.05  # m: a foot joint this low is taken to be on the floor
SKATING_SPEED = 0.5  # m/s: horizontal speed above which a grounded foot joint skates


def foot_skating_ratio(joints, fps: float = MODEL_FPS) -> float:
    """Fraction of grounded foot steps that skate, pooled over sequences and the FOOT_JOINTS.

    A step is one foot joint between two adjacent frames; it is grounded when the joint is below
    SKATING_HEIGHT in both frames, and it skates when it is grounded and its horizontal (xz) speed over
    the step exceeds SKATING_SPEED. Ratio = skating steps / grounded steps (0 when nothing is grounded).
    The ankles (0.08 m up when standing flat) are rarely grounded by this rule; the toe joints carry it.
    """
    grounded_total, skating_total = 0, 0
    for sequence in joints:
        feet = np.asarray(sequence, dtype=np.float64)[:, FOOT_JOINTS]
        low = feet[..., 1] < SKATING_HEIGHT
        grounded = low[1:] & low[:-1]
        speed = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
        grounded_total += int(grounded.sum())
        skating_total += int(np.sum(grounded & (speed > SKATING_SPEED)))
    return skating_total / grounded_total if grounded_total else 0.0


STANCE_HEIGHT = 0.08  # m: a foot (toe) joint this low ...
STANCE_SPEED = 0.25  # m/s: ... and horizontally this slow stands on the floor
FEET = (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])


def stance_onsets_per_second(joints, fps: float = MODEL_FPS) -> float:
    """Stance onsets a second of one (T, 22, 3) clip, both feet together: an onset is a foot (toe) joint
    coming to stand, below STANCE_HEIGHT and slower than STANCE_SPEED over a step after a step that was
    not. A walk sets each foot down about once a stride; a foot that flickers between standing and
    sliding counts every time it comes back."""
    feet = np.asarray(joints, dtype=np.float64)[:, FEET]
    speed = np.linalg.norm(np.diff(feet[..., [0, 2]], axis=0), axis=-1) * fps
    standing = (speed < STANCE_SPEED) & (feet[1:, :, 1] < STANCE_HEIGHT)  # (T - 1, 2) steps
    onsets = np.sum(standing[1:] & ~standing[:-1])
    return float(onsets * fps / (len(feet) - 1))


PROXIMITY = 0.3  # m between two pelvises: closer than this, two bodies interpenetrate


def root_proximity_fraction(scenes, threshold: float = PROXIMITY) -> float:
    """Fraction of frames, pooled over scenes, in which some two persons' pelvises are closer than
    `threshold` (3D distance). scenes: per scene a list of the persons' (T, 22, 3) joints."""
    close_frames, frames = 0, 0
    pelvis = JOINT_INDEX["pelvis"]
    for persons in scenes:
        roots = np.stack([np.asarray(p)[:, pelvis] for p in persons], axis=1)  # (T, P, 3)
        distances = np.linalg.norm(roots[:, :, None] - roots[:, None, :], axis=-1)
        upper = np.triu_indices(roots.shape[1], k=1)
        close_frames += int(np.sum(np.any(distances[:, upper[0], upper[1]] < threshold, axis=1)))
        frames += len(roots)
    return close_frames / frames


# ---------------------------------------------------------------- repeats
def summarize(values) -> tuple[float, float]:
    """(mean, 95% half-width) of repeated measurements: mean +- 1.96 std / sqrt(n), std with ddof 0
    as in the InterGen evaluation."""
    x = np.asarray(values, dtype=np.float64)
    return float(x.mean()), float(1.96 * x.std() / np.sqrt(len(x)))


def format_interval(values, digits: int = 3) -> str:
    mean, half_width = summarize(values)
    return f"{mean:.{digits}f} ±{half_width:.{digits}f}"
