import numpy as np
import pytest

from model.features import (
    CONTACTS,
    DISPLACEMENTS,
    FEATURE_DIM,
    FOOT_CLEARANCE,
    STD_FLOOR,
    canonicalize,
    compute_stats,
    denormalize,
    features_to_joints,
    features_to_rotations,
    foot_contacts,
    load_stats,
    mirror,
    mirror_text,
    motion_to_features,
    normalize,
    recanonicalize_features,
    save_stats,
)
from model.skeleton import (
    FOOT_JOINTS,
    JOINT_INDEX,
    axis_angle_to_matrix,
    facing_direction,
    forward_kinematics,
    rest_offsets,
    rot_y,
)


def random_motion(rng, frames=12, scale=1.0, yaw=0.0, position=(0.0, 0.0)):
    """Random poses (root turned by `yaw`) through forward kinematics: (joints, rotations, offsets)."""
    rotations = axis_angle_to_matrix(rng.normal(scale=0.4, size=(frames, 22, 3)))
    rotations[:, 0] = rot_y(yaw) @ rotations[:, 0]
    root = np.array([position[0], 0.95, position[1]]) + np.cumsum(rng.normal(scale=0.02, size=(frames, 3)), 0)
    offsets = rest_offsets(scale)
    return forward_kinematics(rotations, root, offsets)[0], rotations, offsets


def test_round_trip_joints_rotations_and_displacements():
    rng = np.random.default_rng(0)
    joints, rotations, _ = random_motion(rng)
    features = motion_to_features(joints, rotations, fps=20)
    assert features.shape == (12, FEATURE_DIM) and features.dtype == np.float32
    np.testing.assert_array_equal(features_to_joints(features), joints.astype(np.float32))
    np.testing.assert_allclose(features_to_rotations(features), rotations[:, 1:], atol=1e-6)
    steps = features[:, DISPLACEMENTS].reshape(-1, 22, 3)
    np.testing.assert_allclose(steps[:-1], np.diff(joints, axis=0), atol=1e-6)
    np.testing.assert_array_equal(steps[-1], steps[-2])  # constant-velocity extrapolation
    single = motion_to_features(joints[:1], rotations[:1], fps=20)
    assert not single[:, DISPLACEMENTS].any()


def test_batch_shapes():
    rng = np.random.default_rng(1)
    batch = np.stack([motion_to_features(*random_motion(rng)[:2], fps=20) for _ in range(3)])
    assert features_to_joints(batch).shape == (3, 12, 22, 3)
    assert features_to_rotations(batch).shape == (3, 12, 21, 3, 3)
    np.testing.assert_array_equal(features_to_rotations(batch)[2], features_to_rotations(batch[2]))


def feet_moving(speed, fps, ankle_height=0.08, foot_height=0.03, frames=10):
    """Joints with the four foot joints gliding along +Z at `speed` m/s at the given heights."""
    joints = np.zeros((frames, 22, 3))
    joints[:, :, 1] = 1.0
    heights = [ankle_height, foot_height, ankle_height, foot_height]
    for joint, height in zip(FOOT_JOINTS, heights):
        joints[:, joint, 1] = height
        joints[:, joint, 2] = speed * np.arange(frames) / fps
    return joints


@pytest.mark.parametrize("fps", [20, 30])
def test_foot_contacts(fps):
    assert foot_contacts(feet_moving(0.0, fps), fps).all()  # planted
    assert not foot_contacts(feet_moving(2.0, fps), fps).any()  # sliding fast
    assert not foot_contacts(feet_moving(0.0, fps, 0.20, 0.15), fps).any()  # lifted
    # 0.8 m/s is under ~0.95 m/s at either rate (a per-frame rule would reject it at 20 fps).
    assert foot_contacts(feet_moving(0.8, fps), fps).all()
    # Separate thresholds: an ankle at 0.10 m touches (< 0.12), a foot joint at 0.10 m does not (> 0.05).
    np.testing.assert_array_equal(foot_contacts(feet_moving(0.0, fps, 0.10, 0.10), fps)[0], [1, 0, 1, 0])


def test_contacts_in_features_follow_one_foot():
    joints = feet_moving(0.0, 20)
    joints[5:, JOINT_INDEX["right_foot"], 1] = 0.3  # right toe lifts at frame 5
    contacts = motion_to_features(joints, np.tile(np.eye(3), (10, 22, 1, 1)), fps=20)[:, CONTACTS]
    np.testing.assert_array_equal(contacts[:, 3], [1, 1, 1, 1, 0, 0, 0, 0, 0, 0])  # frame 4 steps up
    assert contacts[:, :3].all()


def two_people(rng):
    a = random_motion(rng, yaw=0.7, position=(2.0, -1.0))
    b = random_motion(rng, scale=0.9, yaw=-2.0, position=(3.0, 0.5))
    return a, b


def test_canonicalize_puts_person_one_at_origin_facing_z():
    rng = np.random.default_rng(2)
    (ja, ra, oa), (jb, rb, ob) = two_people(rng)
    (ca, cra), (cb, crb) = canonicalize([(ja, ra), (jb, rb)])[0]
    np.testing.assert_allclose(ca[0, 0, [0, 2]], 0.0, atol=1e-12)
    np.testing.assert_allclose(facing_direction(ca[0]), [0.0, 0.0, 1.0], atol=1e-12)
    assert min(ca[..., 1].min(), cb[..., 1].min()) == pytest.approx(FOOT_CLEARANCE)
    # One rigid transform for both: every inter-joint distance across the two persons is kept.
    before = np.linalg.norm(ja[:, :, None] - jb[:, None], axis=-1)
    np.testing.assert_allclose(np.linalg.norm(ca[:, :, None] - cb[:, None], axis=-1), before, atol=1e-12)
    # Rotations stay consistent with the joints.
    np.testing.assert_allclose(forward_kinematics(cra, ca[:, 0], oa)[0], ca, atol=1e-12)
    np.testing.assert_allclose(forward_kinematics(crb, cb[:, 0], ob)[0], cb, atol=1e-12)
    np.testing.assert_array_equal(cra[:, 1:], ra[:, 1:])  # local rotations untouched


def test_canonicalize_is_idempotent_and_handles_groups_without_rotations():
    rng = np.random.default_rng(3)
    (ja, ra, _), (jb, rb, _) = two_people(rng)
    jc = random_motion(rng, yaw=1.0, position=(-1.0, 4.0))[0]
    once, _ = canonicalize([(ja, ra), (jb, rb), (jc, None)])
    twice, transform = canonicalize(once)
    assert transform.yaw == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(transform.offset, 0.0, atol=1e-12)
    for (j1, r1), (j2, r2) in zip(once, twice):
        np.testing.assert_allclose(j2, j1, atol=1e-12)
        assert (r1 is None) == (r2 is None)
    joints_only, _ = canonicalize([(ja, None), (jb, None), (jc, None)])
    for (j1, _), (j2, _) in zip(once, joints_only):
        np.testing.assert_allclose(j2, j1, atol=1e-12)


def test_canonicalize_known_floor_and_transform_reuse():
    rng = np.random.default_rng(4)
    (ja, ra, _), (jb, rb, _) = two_people(rng)
    (ca, _), (cb, _) = canonicalize([(ja, ra), (jb, rb)], floor=0.0)[0]
    np.testing.assert_allclose(ca[..., 1], ja[..., 1], atol=1e-12)  # heights untouched
    transform = canonicalize([(ja, ra), (jb, rb)], floor=0.0)[1]
    np.testing.assert_allclose(transform.points(jb[:, 0]), cb[:, 0], atol=1e-12)  # pelvis trajectory


def test_recanonicalize_features_equals_recomputing_a_window_in_its_own_frame():
    """A window from the middle of a scene, turned in feature space, is the scene canonicalised at the
    window's first frame (floor kept) with its features computed afresh."""
    rng = np.random.default_rng(6)
    (ja, ra, _), (jb, rb, _) = two_people(rng)
    window = slice(5, 12)
    features = [motion_to_features(j, r, 20)[window] for j, r in ((ja, ra), (jb, rb))]
    turned = recanonicalize_features(features)
    expected = canonicalize([(ja[window], ra[window]), (jb[window], rb[window])], floor=0.0)[0]
    for got, (joints, rotations), original in zip(turned, expected, features):
        np.testing.assert_allclose(got[:-1], motion_to_features(joints, rotations, 20)[:-1], atol=1e-5)
        np.testing.assert_array_equal(got[:, 132:], original[:, 132:])  # rotations, contacts untouched
    np.testing.assert_allclose(features_to_joints(turned[0])[0, 0, [0, 2]], 0.0, atol=1e-5)
    np.testing.assert_allclose(facing_direction(features_to_joints(turned[0])[0]), [0, 0, 1], atol=1e-5)


def test_mirror_matches_forward_kinematics_and_is_an_involution():
    rng = np.random.default_rng(5)
    joints, rotations, offsets = random_motion(rng, scale=1.1, yaw=0.5)
    mirrored_joints, mirrored_rotations = mirror(joints, rotations)
    np.testing.assert_allclose(
        forward_kinematics(mirrored_rotations, mirrored_joints[:, 0], offsets)[0], mirrored_joints, atol=1e-12
    )
    left, right = JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]
    np.testing.assert_allclose(mirrored_joints[:, right], joints[:, left] * [-1, 1, 1])
    back_joints, back_rotations = mirror(mirrored_joints, mirrored_rotations)
    np.testing.assert_allclose(back_joints, joints, atol=1e-12)
    np.testing.assert_allclose(back_rotations, rotations, atol=1e-12)
    assert mirror(joints)[1] is None


@pytest.mark.parametrize(
    "text, expected",
    [
        ("A person turns left, then Right.", "A person turns right, then Left."),
        ("LEFT hand up; leftward step; rightmost spot", "RIGHT hand up; rightward step; leftmost spot"),
        ("spins clockwise", "spins counterclockwise"),
        ("spins counterclockwise", "spins clockwise"),
        ("Counter-clockwise and anticlockwise", "Clockwise and clockwise"),
        ("Clockwise, left-handed", "Counterclockwise, right-handed"),
        ("a bright, upright, alright copyright", "a bright, upright, alright copyright"),
    ],
)
def test_mirror_text(text, expected):
    assert mirror_text(text) == expected


def test_mirror_text_twice_is_identity():
    text = "She steps left, spins clockwise, then Right and counterclockwise."
    assert mirror_text(mirror_text(text)) == text


def test_stats_floor_and_normalisation(tmp_path):
    rng = np.random.default_rng(6)
    clips = [rng.normal(size=(n, FEATURE_DIM)).astype(np.float32) for n in (5, 9)]
    for clip in clips:
        clip[:, 10] = 0.3  # a constant dimension
        clip[:, CONTACTS] = rng.random((len(clip), 4)) < 0.05
    mean, std = compute_stats(clips)
    assert mean.shape == std.shape == (FEATURE_DIM,)
    stacked = np.concatenate(clips)
    np.testing.assert_allclose(mean, stacked.mean(0), atol=1e-6)
    np.testing.assert_allclose(std[:10], stacked[:, :10].std(0), rtol=1e-5)
    assert std[10] == pytest.approx(STD_FLOOR[10]) and (std[CONTACTS] == 0.5).all()
    assert np.abs(normalize(stacked, mean, std)[:, CONTACTS]).max() <= 2.0
    np.testing.assert_allclose(compute_stats(stacked)[1], std, rtol=1e-6)
    np.testing.assert_allclose(denormalize(normalize(stacked, mean, std), mean, std), stacked, atol=1e-5)
    save_stats(tmp_path / "stats.npz", mean, std)
    loaded_mean, loaded_std = load_stats(tmp_path / "stats.npz")
    np.testing.assert_array_equal(loaded_mean, mean)
    np.testing.assert_array_equal(loaded_std, std)
