import numpy as np
import pytest
import torch

from model.features import denormalize, features_to_joints, normalize
from model.skeleton import FOOT_JOINTS, JOINT_INDEX, NUM_JOINTS, PARENTS, forward_kinematics, rot_y
from model.training.losses import (
    LossWeights,
    body_shape,
    bone_length,
    foot_contact,
    geometric_sample_weight,
    interaction,
    pose,
    reconstruction,
    velocity,
)

torch.set_num_threads(1)


def rest_pose():
    joints, _ = forward_kinematics(np.tile(np.eye(3), (NUM_JOINTS, 1, 1)), np.array([0.0, 0.97, 0.0]))
    return torch.tensor(joints, dtype=torch.float64)


def standing(batch=1, frames=6, offset=(0.0, 0.0, 0.0)):
    """(B, T, 22, 3) rest pose held still."""
    return (rest_pose() + torch.tensor(offset, dtype=torch.float64)).expand(batch, frames, -1, -1).clone()


def all_valid(batch=1, frames=6):
    return torch.ones(batch, frames, dtype=torch.bool)


def test_reconstruction_counts_valid_frames_only():
    target = torch.randn(2, 5, 262)
    valid = all_valid(2, 5)
    valid[1, 3:] = False
    pred = target + 2.0
    pred[~valid] = 100.0
    assert reconstruction(pred, target, valid).item() == pytest.approx(4.0)


def test_static_motion_has_zero_velocity_loss():
    pred, target = standing(), standing(offset=(1.0, 0.0, 0.3))  # far off, but neither moves
    assert velocity(pred, target, all_valid()).item() == 0.0


def test_velocity_loss_of_a_constant_drift():
    frames = 6
    drift = torch.zeros(1, frames, 1, 3, dtype=torch.float64)
    drift[..., 0] = 0.1 * torch.arange(frames, dtype=torch.float64)[:, None]
    pred, target = standing(frames=frames) + drift, standing(frames=frames)
    # Every x step is off by 0.1 m, y and z are right: mean of (0.01, 0, 0).
    assert velocity(pred, target, all_valid(frames=frames)).item() == pytest.approx(0.01 / 3)
    # A jump into a padded frame is not a step; a sample weighted out does not count.
    jumped, valid = pred.clone(), all_valid(frames=frames)
    jumped[:, -1] += 5.0
    valid[:, -1] = False
    assert velocity(jumped, target, valid).item() == pytest.approx(0.01 / 3)
    wild = torch.cat([pred, target + 10 * torch.randn_like(target)])
    assert velocity(
        wild, torch.cat([target, target]), all_valid(2, frames), sample_weight=torch.tensor([1.0, 0.0])
    ).item() == pytest.approx(0.01 / 3)


def test_stretched_bone_gives_the_exact_bone_length_loss():
    target = standing()
    pred = target.clone()
    elbow, wrist = JOINT_INDEX["left_elbow"], JOINT_INDEX["left_wrist"]
    forearm = target[0, 0, wrist] - target[0, 0, elbow]
    pred[..., wrist, :] += 0.1 * forearm / forearm.norm()  # one bone 0.1 m longer, nothing else changes
    assert bone_length(pred, target, all_valid()).item() == pytest.approx(0.01 / 21)
    assert bone_length(target + 3.0, target, all_valid()).item() == pytest.approx(0.0, abs=1e-20)


def test_body_shape_sees_a_narrowed_body_that_bone_lengths_miss():
    target = standing()
    leg = [
        j
        for j in range(NUM_JOINTS)
        if j == JOINT_INDEX["left_hip"]
        or PARENTS[j] in (JOINT_INDEX["left_hip"], JOINT_INDEX["left_knee"], JOINT_INDEX["left_ankle"])
    ]
    pelvis = target[0, 0, 0]
    swing = torch.tensor(np.array([[np.cos(0.3), np.sin(0.3), 0], [-np.sin(0.3), np.cos(0.3), 0], [0, 0, 1]]))
    narrowed = target.clone()  # the left leg swung in about the pelvis (the z axis): every bone keeps its length
    narrowed[..., leg, :] = (target[..., leg, :] - pelvis) @ swing.T + pelvis
    assert bone_length(narrowed, target, all_valid()).item() == pytest.approx(0.0, abs=1e-20)
    assert body_shape(narrowed, target, all_valid()).item() > 1e-4
    turned = target @ torch.tensor(rot_y(1.1)).T + torch.tensor([2.0, 0.0, -1.0], dtype=torch.float64)
    assert body_shape(turned, target, all_valid()).item() == pytest.approx(0.0, abs=1e-20)  # shape, not place
    valid = all_valid()
    valid[:, 2:] = False
    padded = target.clone()
    padded[:, 2:] *= 3.0
    assert body_shape(padded, target, valid).item() == pytest.approx(0.0, abs=1e-20)
    coincident = target.clone().requires_grad_(True)
    with torch.no_grad():
        coincident[..., JOINT_INDEX["left_foot"], :] = coincident[..., JOINT_INDEX["left_ankle"], :]
    body_shape(coincident, target, all_valid()).backward()
    assert torch.isfinite(coincident.grad).all()


def test_pose_sees_the_facing_that_shape_misses_and_ignores_the_place():
    target = standing()
    about_face = (target - target[..., :1, :]) @ torch.tensor(rot_y(np.pi)).T + target[..., :1, :]
    assert body_shape(about_face, target, all_valid()).item() == pytest.approx(0.0, abs=1e-20)
    assert bone_length(about_face, target, all_valid()).item() == pytest.approx(0.0, abs=1e-20)
    # Turned half round, every joint's offset from the pelvis flips its x and z: the exact mean square.
    offsets = (target - target[..., :1, :])[..., [0, 2]]
    assert pose(about_face, target, all_valid()).item() == pytest.approx(
        ((2 * offsets) ** 2).sum().item() / (6 * NUM_JOINTS * 3)
    )
    moved = target + torch.tensor([2.0, 0.3, -1.0], dtype=torch.float64)
    assert pose(moved, target, all_valid()).item() == pytest.approx(0.0, abs=1e-20)  # the pose, not the place
    skipped = torch.tensor([0.0])  # a sample too noisy for the geometric terms
    assert pose(about_face, target, all_valid(), skipped).item() == 0.0


def test_foot_contact_penalises_only_planted_feet():
    frames = 5
    pred = standing(frames=frames)
    left_foot = JOINT_INDEX["left_foot"]
    pred[0, :, left_foot, 0] += 0.05 * torch.arange(frames, dtype=torch.float64)  # slides 5 cm a frame
    channel = FOOT_JOINTS.index(left_foot)
    valid = all_valid(frames=frames)

    contacts = torch.zeros(1, frames, 4)
    contacts[..., channel] = 1.0
    assert foot_contact(pred, contacts, valid).item() == pytest.approx(0.05**2 / 3)
    assert foot_contact(pred, 1.0 - contacts, valid).item() == 0.0  # the other feet are still
    assert foot_contact(pred, torch.ones(1, frames, 4), valid).item() == pytest.approx(0.05**2 / 12)
    assert foot_contact(pred, contacts, valid, sample_weight=torch.zeros(1)).item() == 0.0


def test_foot_contact_of_a_frame_is_about_the_step_to_the_next():
    pred = standing(frames=4)
    right_foot = JOINT_INDEX["right_foot"]
    pred[0, 2:, right_foot, 2] += 0.04  # the only step that moves: frame 1 -> 2
    channel = FOOT_JOINTS.index(right_foot)
    for planted_frame, expected in ((0, 0.0), (1, 0.04**2 / 3), (2, 0.0), (3, 0.0)):
        contacts = torch.zeros(1, 4, 4)
        contacts[0, planted_frame, channel] = 1.0
        assert foot_contact(pred, contacts, all_valid(frames=4)).item() == pytest.approx(expected)


def point_person(batch, frames, x):
    """Every joint at (x, 1, 0): all 22 x 22 distances between two such persons are equal."""
    joints = torch.zeros(batch, frames, NUM_JOINTS, 3, dtype=torch.float64)
    joints[..., 0], joints[..., 1] = x, 1.0
    return joints


def test_distance_map_counts_pairs_the_prediction_puts_near():
    frames = 4
    cond = point_person(1, frames, 0.5)[:, None]  # K = 1
    target = point_person(1, frames, 0.2)  # true distance 0.3
    valid, cond_valid = all_valid(frames=frames), torch.ones(1, 1, frames, dtype=torch.bool)
    near = interaction(point_person(1, frames, 0.0), target, cond, valid, cond_valid)
    assert near["distance_map"].item() == pytest.approx((0.5 - 0.3) ** 2)
    far = interaction(point_person(1, frames, -0.7), target, cond, valid, cond_valid)  # 1.2 m: not near
    assert far["distance_map"].item() == 0.0
    mixed = point_person(1, frames, 0.0)
    mixed[:, 2:] = point_person(1, 2, -0.7)  # near on 2 frames only: same mean over the pairs counted
    assert interaction(mixed, target, cond, valid, cond_valid)["distance_map"].item() == pytest.approx(0.04)


def test_reach_counts_the_pairs_the_ground_truth_puts_near_however_far_the_prediction():
    frames = 4
    cond = point_person(1, frames, 0.5)[:, None]
    target = point_person(1, frames, 0.2)  # true distance 0.3: near
    valid, cond_valid = all_valid(frames=frames), torch.ones(1, 1, frames, dtype=torch.bool)
    far = interaction(point_person(1, frames, -0.7), target, cond, valid, cond_valid)  # predicted 1.2 m away
    assert far["distance_map"].item() == 0.0  # the distance map does not see it
    assert far["reach"].item() == pytest.approx((1.2 - 0.3) ** 2)
    apart = interaction(point_person(1, frames, -0.7), point_person(1, frames, -0.6), cond, valid, cond_valid)
    assert apart["reach"].item() == 0.0  # 1.1 m apart in the ground truth: not an interaction


def test_joint_affinity_pulls_joints_that_touch_in_the_ground_truth():
    frames = 3
    cond = point_person(1, frames, 0.5)[:, None]
    pred = point_person(1, frames, 0.0)  # predicted 0.5 m away
    valid, cond_valid = all_valid(frames=frames), torch.ones(1, 1, frames, dtype=torch.bool)
    touching = interaction(pred, point_person(1, frames, 0.45), cond, valid, cond_valid)  # true 0.05 m
    assert touching["joint_affinity"].item() == pytest.approx(0.25)
    apart = interaction(pred, point_person(1, frames, 0.2), cond, valid, cond_valid)  # true 0.3 m
    assert apart["joint_affinity"].item() == 0.0


def test_interaction_masks_padded_persons_frames_and_samples():
    frames = 4
    target = point_person(2, frames, 0.2)
    pred = point_person(2, frames, 0.0)
    cond = torch.stack([point_person(2, frames, 0.5), point_person(2, frames, 0.12)], 1)  # K = 2
    valid, cond_valid = all_valid(2, frames), torch.ones(2, 2, frames, dtype=torch.bool)
    cond_valid[:, 1] = False  # the second person is padding: its distances (0.12 vs 0.08) never count
    valid[:, 3] = False
    pred[:, 3] = 0.9  # nor does the target's padded frame
    pred[1] = -0.3  # nor a sample weighted out
    terms = interaction(pred, target, cond, valid, cond_valid, sample_weight=torch.tensor([1.0, 0.0]))
    assert terms["distance_map"].item() == pytest.approx(0.04)
    assert terms["joint_affinity"].item() == 0.0


def test_interaction_gradient_is_finite_where_joints_coincide():
    frames = 2
    cond = point_person(1, frames, 0.5)[:, None]
    pred = point_person(1, frames, 0.5).requires_grad_(True)  # distance exactly 0
    terms = interaction(
        pred, point_person(1, frames, 0.48), cond, all_valid(frames=frames), torch.ones(1, 1, frames, dtype=torch.bool)
    )
    LossWeights().total(terms).backward()
    assert torch.isfinite(pred.grad).all()


def test_geometric_terms_of_denormalised_features_and_their_weights():
    rng = np.random.default_rng(0)
    mean, std = rng.normal(size=262).astype(np.float32), rng.uniform(0.5, 2.0, size=262).astype(np.float32)
    joints = standing(1, 5).float()
    features = torch.zeros(1, 5, 262)
    features[..., :66] = joints.reshape(1, 5, 66)
    z = normalize(features, torch.from_numpy(mean), torch.from_numpy(std))  # works on torch tensors
    back = features_to_joints(denormalize(z, torch.from_numpy(mean), torch.from_numpy(std)))
    torch.testing.assert_close(back, joints, atol=1e-5, rtol=0)

    weights = LossWeights()
    assert (weights.velocity, weights.bone_length, weights.foot_contact, weights.body_shape) == (30.0, 10.0, 30.0, 30.0)
    assert (weights.reconstruction, weights.distance_map, weights.joint_affinity, weights.pose) == (1.0, 3.0, 3.0, 0.0)
    total = weights.total({"reconstruction": torch.tensor(2.0), "velocity": torch.tensor(0.5)})
    assert total.item() == pytest.approx(2.0 + 30.0 * 0.5)
    assert geometric_sample_weight(torch.tensor([0, 700, 701, 999])).tolist() == [1.0, 1.0, 0.0, 0.0]
