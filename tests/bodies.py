"""Bodies and requests for the tests of what the service plans from the text (turns, heights): a corpus
clip's joints, the rest pose, positions as features, and a request made through the engine."""

import numpy as np

from model.data.corpus.build import clip_features, find_generator
from model.features import FEATURE_DIM, MODEL_FPS, POSITIONS, features_to_joints
from model.skeleton import NUM_JOINTS, STANDARD_OFFSETS, forward_kinematics
from service.schemas import MotionRequest, resolve


def corpus_joints(kind: str, seed: int) -> tuple[list[np.ndarray], dict]:
    """The persons' joints (T, 22, 3) of a fresh corpus clip of `kind`, and the facts it was made from."""
    clip = find_generator(kind)(np.random.default_rng(seed), MODEL_FPS)
    return [features_to_joints(f.astype(np.float64)) for f in clip_features(clip)], clip.facts


def made(engine, body: dict):
    """The motion the engine makes of a request body, seed 0 unless it names one."""
    return engine.generate(resolve(MotionRequest(**{"seed": 0, **body}), engine))


def standing(frames: int) -> np.ndarray:
    """(frames, 22, 3) the rest pose facing +Z, its pelvis at 0.9 m."""
    rest = forward_kinematics(
        np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), np.array([0.0, 0.9, 0.0]), STANDARD_OFFSETS
    )
    return np.repeat(rest[0][None], frames, axis=0)


def as_features(joints: np.ndarray) -> np.ndarray:
    """(1, T, 262) features holding joints (T, 22, 3) as their positions, zero elsewhere."""
    x0 = np.zeros((1, len(joints), FEATURE_DIM))
    x0[0, :, POSITIONS] = joints.reshape(len(joints), -1)
    return x0
