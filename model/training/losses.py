"""Training losses of the FreeMotion denoisers (torch).

The reconstruction term compares normalised features. The geometric terms take joint positions in
metres: de-normalise the features (`model.features.denormalize` works on torch tensors) and read them
with `model.features.features_to_joints`; foot contacts are the de-normalised CONTACTS channels.

Every term is a mean over the entries its masks select, pooled over the batch (0 when nothing is
selected). `valid` (B, T) marks real frames. `sample_weight` (B,) selects the samples that take the
geometric terms (`geometric_sample_weight(t)`); None means all of them.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from model.skeleton import BONES, FOOT_JOINTS, NUM_JOINTS

# Geometric terms only where x0 is predictable enough to have a shape: t <= 700 of 1000 steps.
GEOMETRIC_MAX_T = 700
NEAR = 1.0  # m: the distance map counts joint pairs the prediction puts closer than this
TOUCH = 0.1  # m: joint affinity pulls together joint pairs closer than this in the ground truth


@dataclass(frozen=True)
class LossWeights:
    """Reference weights (FreeMotion release), named as the loss functions and interaction()'s keys."""

    reconstruction: float = 1.0
    velocity: float = 30.0
    bone_length: float = 10.0
    body_shape: float = 30.0  # not in the release: see body_shape()
    foot_contact: float = 30.0
    pose: float = 0.0  # off in the shipped recipe: see pose()
    distance_map: float = 3.0  # stage 2 only
    joint_affinity: float = 3.0  # stage 2 only
    reach: float = 0.0  # stage 2 only; not in the release: see interaction()

    def total(self, terms: dict[str, torch.Tensor]) -> torch.Tensor:
        """Weighted sum of the terms computed, keyed by loss name."""
        return sum(getattr(self, name) * value for name, value in terms.items())


def geometric_sample_weight(t: torch.Tensor, max_t: int = GEOMETRIC_MAX_T) -> torch.Tensor:
    """1 for the samples noised to at most `max_t`, which take the geometric terms; 0 for the others."""
    return (t <= max_t).float()


def _masked_mean(values, mask):
    """Mean of `values` over the entries of `mask` (broadcast to values' shape; bool or weights)."""
    mask = mask.to(values.dtype).expand_as(values)
    return (values * mask).sum() / mask.sum().clamp_min(1e-8)


def _weights(valid, sample_weight):
    """(B, ...) bool -> float weights: `valid`, times the sample's weight."""
    weights = valid.float()
    if sample_weight is None:
        return weights
    return weights * sample_weight.float().reshape(-1, *[1] * (valid.dim() - 1))


def _steps(joints):
    """Per-frame displacement p[t+1] - p[t] along the frame axis (dim 1)."""
    return joints[:, 1:] - joints[:, :-1]


def _pairs(valid):
    """Frame pairs (t, t+1) that are both real."""
    return valid[:, 1:] & valid[:, :-1]


def reconstruction(pred, target, valid):
    """MSE in normalised feature space over all feature dims of the valid frames."""
    return _masked_mean((pred - target).square(), valid[..., None])


def velocity(pred_joints, target_joints, valid, sample_weight=None):
    """MSE of the per-frame joint displacements (m per frame), on pairs of valid frames."""
    error = (_steps(pred_joints) - _steps(target_joints)).square()
    return _masked_mean(error, _weights(_pairs(valid), sample_weight)[..., None, None])


_PARENTS = [parent for parent, _ in BONES]
_CHILDREN = [child for _, child in BONES]


def _bone_lengths(joints):
    return torch.linalg.vector_norm(joints[..., _CHILDREN, :] - joints[..., _PARENTS, :], dim=-1)


def bone_length(pred_joints, target_joints, valid, sample_weight=None):
    """MSE of the 21 bone lengths."""
    error = (_bone_lengths(pred_joints) - _bone_lengths(target_joints)).square()
    return _masked_mean(error, _weights(valid, sample_weight)[..., None])


_SHAPE_PAIRS = torch.triu_indices(NUM_JOINTS, NUM_JOINTS, offset=1)  # every two distinct joints


def _shape_distances(joints):
    """(B, T, J, 3) -> (B, T, J (J - 1) / 2) distances between every two joints of a frame."""
    flat = joints.flatten(0, 1)
    distances = torch.cdist(flat, flat)[:, _SHAPE_PAIRS[0], _SHAPE_PAIRS[1]]
    return distances.reshape(*joints.shape[:2], -1)


def body_shape(pred_joints, target_joints, valid, sample_weight=None):
    """MSE of the distances between every two joints of the person, per frame. Bone lengths leave the
    shape across the body free: trained without this term the small CPU model's hips ended 3-5 cm apart
    and its shoulders 14-16 cm (the corpus's 11 and 35 cm: its positions regressed toward the mean
    layout of all facings); with it, after the same 600 steps, 11.7 and 36.4 cm."""
    error = (_shape_distances(pred_joints) - _shape_distances(target_joints)).square()
    return _masked_mean(error, _weights(valid, sample_weight)[..., None])


def pose(pred_joints, target_joints, valid, sample_weight=None):
    """MSE of every joint's position relative to the pelvis, in world axes (m): the body's pose and its
    facing. The features store no root rotation, so the facing lives only in the joint positions, and the
    reconstruction term divides those by the corpus's standard deviation, which the clips' travel makes
    metres wide: there a body facing the wrong way costs little. Bone lengths and body shape are the same
    whichever way the body faces, so they do not see it either."""
    offsets = lambda joints: joints - joints[..., :1, :]  # noqa: E731
    error = (offsets(pred_joints) - offsets(target_joints)).square()
    return _masked_mean(error, _weights(valid, sample_weight)[..., None, None])


def foot_contact(pred_joints, contacts, valid, sample_weight=None):
    """Squared displacement of the predicted FOOT_JOINTS, pushed to 0 where the foot is planted.

    contacts (B, T, 4) in FOOT_JOINTS order, contact when > 0.5; frame t's contact describes the step
    t -> t+1, as in the features. Pass the ground truth's: a fixed target from the first step, where
    the prediction's own contact channels are noise until learnt (reconstruction then trains them to
    the ground truth's anyway).
    """
    step = _steps(pred_joints[..., FOOT_JOINTS, :]).square()  # (B, T-1, 4, 3)
    planted = _weights(_pairs(valid), sample_weight)[..., None] * (contacts[:, :-1] > 0.5)
    return _masked_mean(step, planted[..., None])


def _distances(joints, cond_joints):
    """(B, T, J, 3) target and (B, K, T, J, 3) others -> (B, K, T, J, J) joint-to-joint distances."""
    shape, joint_count = cond_joints.shape, cond_joints.shape[-2]
    target = joints[:, None].expand(shape).reshape(-1, joint_count, 3)
    distances = torch.cdist(target, cond_joints.reshape(-1, joint_count, 3))
    return distances.reshape(*shape[:3], joint_count, joint_count)


def interaction(pred_joints, target_joints, cond_joints, valid, cond_valid, sample_weight=None):
    """Stage 2 terms between the target and each conditioning person (ground truth), as a dict:

    distance_map: MSE of the target-to-other joint distances, on the pairs the prediction puts
    within NEAR (where interaction happens); joint_affinity: the predicted distance squared, on the
    pairs that touch (within TOUCH) in the ground truth; reach: the distance map's error on the pairs
    the ground truth puts within NEAR, which also reaches the pairs the prediction keeps far apart (the
    distance map gives those no gradient, so a model that has not yet brought two hands together is
    never told to).
    cond_joints (B, K, T, J, 3), cond_valid (B, K, T): frames count where both persons are real.
    """
    pred, true = _distances(pred_joints, cond_joints), _distances(target_joints, cond_joints)
    weights = _weights(valid[:, None] & cond_valid, sample_weight)[..., None, None]
    return {
        "distance_map": _masked_mean((pred - true).square(), weights * (pred < NEAR)),
        "joint_affinity": _masked_mean(pred.square(), weights * (true < TOUCH)),
        "reach": _masked_mean((pred - true).square(), weights * (true < NEAR)),
    }
