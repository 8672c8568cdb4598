import numpy as np
import pytest

from model.evaluation.metrics import (
    diversity,
    foot_skating_ratio,
    format_interval,
    frechet_distance,
    matching_distance,
    multimodality,
    pairwise_distances,
    r_precision,
    root_proximity_fraction,
    spatial_control_errors,
    summarize,
)
from model.skeleton import JOINT_INDEX


def test_pairwise_distances_match_direct_norms():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 7)), rng.normal(size=(4, 7))
    direct = np.linalg.norm(a[:, None] - b[None], axis=-1)
    np.testing.assert_allclose(pairwise_distances(a, b), direct, atol=1e-9)


def test_r_precision_is_one_for_identical_well_separated_pairs():
    rng = np.random.default_rng(1)
    embeddings = rng.normal(size=(96, 16)) * 10.0
    np.testing.assert_allclose(r_precision(embeddings, embeddings + 0.01), [1.0, 1.0, 1.0])


def test_r_precision_is_near_chance_for_unrelated_embeddings():
    rng = np.random.default_rng(2)
    text, motion = rng.normal(size=(32 * 300, 8)), rng.normal(size=(32 * 300, 8))
    top = r_precision(text, motion)
    np.testing.assert_allclose(top, [1 / 32, 2 / 32, 3 / 32], atol=0.006)
    assert top[0] < top[1] < top[2]


def test_r_precision_ranks_within_a_batch_and_drops_the_remainder():
    # Texts on a line 10 apart; the motions sit on the texts, but motion 1 is 4.9 off its text.
    text = np.arange(33, dtype=float)[:, None] * 10.0
    motion = text.copy()
    motion[1] = 14.9
    motion[32] = 1e6  # a miss in the 33rd pair, which fills no batch and is left out
    np.testing.assert_allclose(r_precision(text, motion), [1.0, 1.0, 1.0])
    motion[0] = 10.2  # now nearer to text 1 (0.2) than text 1's own motion (4.9); text 0 keeps rank 1
    np.testing.assert_allclose(r_precision(text, motion), [31 / 32, 1.0, 1.0])
    with pytest.raises(ValueError):
        r_precision(text[:10], motion[:10])


def test_frechet_distance_zero_for_same_set_symmetric_and_grows_with_shift():
    rng = np.random.default_rng(3)
    a = rng.normal(size=(500, 6)) @ rng.normal(size=(6, 6))
    b = rng.normal(size=(400, 6)) * 2.0
    assert abs(frechet_distance(a, a)) < 1e-8
    assert frechet_distance(a, b) == pytest.approx(frechet_distance(b, a), rel=1e-9)
    shifts = [frechet_distance(a, a + s) for s in (0.5, 1.0, 2.0)]
    # A pure shift adds exactly |shift|^2 per dimension to the mean term.
    np.testing.assert_allclose(shifts, [6 * 0.25, 6 * 1.0, 6 * 4.0], rtol=1e-6)


def test_frechet_distance_matches_scipy_sqrtm_route():
    scipy_linalg = pytest.importorskip("scipy.linalg")
    rng = np.random.default_rng(4)
    a, b = rng.normal(size=(300, 5)), rng.normal(size=(300, 5)) @ rng.normal(size=(5, 5)) + 0.3
    cov_a, cov_b = np.cov(a, rowvar=False), np.cov(b, rowvar=False)
    root = np.real(scipy_linalg.sqrtm(cov_a @ cov_b))
    expected = np.sum((a.mean(0) - b.mean(0)) ** 2) + np.trace(cov_a + cov_b - 2 * root)
    assert frechet_distance(a, b) == pytest.approx(expected, rel=1e-6)


def test_matching_distance_diversity_and_multimodality():
    text = np.zeros((4, 3))
    motion = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0], [0.0, 2.0, 0.0], [0.0, 0.0, 0.0]])
    assert matching_distance(text, motion) == pytest.approx((5 + 1 + 2 + 0) / 4)

    # Points on two far-apart clusters: random pairs mix them, so diversity is about half the gap.
    points = np.concatenate([np.zeros((300, 2)), np.full((300, 2), [10.0, 0.0])])
    assert diversity(points, rng=np.random.default_rng(0)) == pytest.approx(5.0, abs=0.8)
    with pytest.raises(ValueError):
        diversity(points[:100])

    # Each prompt's generations lie on a circle of radius r: distinct pairs are never 0 apart.
    angles = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    circle = np.stack([np.cos(angles), np.sin(angles)], -1)
    generations = np.stack([circle * 1.0, circle * 3.0])  # (2 prompts, 6 generations, 2)
    value = multimodality(generations, pairs=200, rng=np.random.default_rng(0))
    chords = np.linalg.norm(circle[:, None] - circle[None], axis=-1)
    mean_chord = chords[~np.eye(6, dtype=bool)].mean()
    assert value == pytest.approx(mean_chord * (1.0 + 3.0) / 2, rel=0.05)


def _standing(frames: int) -> np.ndarray:
    joints = np.zeros((frames, 22, 3))
    joints[:, :, 1] = 0.5
    for foot in (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]):
        joints[:, foot, 1] = 0.03
    return joints


def test_foot_skating_ratio_on_a_sliding_and_a_planted_foot():
    fps = 20
    planted = _standing(11)
    assert foot_skating_ratio([planted], fps) == 0.0

    sliding = _standing(11)
    # The left toe slides 5 cm a frame (1 m/s) over frames 0..5, then stays put: 5 of the 10 grounded
    # steps of that joint skate; the right toe's 10 grounded steps do not.
    left = JOINT_INDEX["left_foot"]
    sliding[:, left, 0] = np.minimum(np.arange(11), 5) * 0.05
    assert foot_skating_ratio([sliding], fps) == pytest.approx(5 / 20)
    # Slow sliding (0.4 m/s) is not skating; a lifted foot (swing phase) is not grounded at all.
    slow = _standing(11)
    slow[:, left, 0] = np.arange(11) * 0.02
    assert foot_skating_ratio([slow], fps) == 0.0
    lifted = sliding.copy()
    lifted[:6, left, 1] = 0.2
    assert foot_skating_ratio([lifted], fps) == 0.0
    # Pooled over sequences: 5 skating steps over 40 grounded steps.
    assert foot_skating_ratio([sliding, planted], fps) == pytest.approx(5 / 40)


def test_spatial_control_errors_on_constructed_offsets():
    frames = 10
    target = np.zeros((frames, 22, 3))
    mask = np.zeros((frames, 22), dtype=bool)
    mask[[0, 5, 9], JOINT_INDEX["pelvis"]] = True
    mask[[2], JOINT_INDEX["right_wrist"]] = True
    near = target.copy()
    near[mask] += [0.1, 0.0, 0.0]  # every keyframe 0.1 m off
    far = target.copy()
    far[mask] += [0.0, 0.3, 0.0]
    far[9, JOINT_INDEX["pelvis"]] = [0.0, 0.0, 0.6]  # one keyframe 0.6 m off
    far[1] = 5.0  # not controlled: must not count
    result = spatial_control_errors([near, far], [target, target], [mask, mask])
    assert result["average_error"] == pytest.approx((4 * 0.1 + 3 * 0.3 + 0.6) / 8)
    assert result["trajectory_error_0.2"] == 0.5  # only the far sequence has a keyframe > 0.2 m
    assert result["trajectory_error_0.5"] == 0.5
    assert result["location_error_0.2"] == pytest.approx(4 / 8)
    assert result["location_error_0.5"] == pytest.approx(1 / 8)
    # A sequence without keyframes is left out rather than counted as perfect.
    empty = np.zeros((frames, 22), dtype=bool)
    assert spatial_control_errors([near, far, far], [target] * 3, [mask, mask, empty]) == result


def test_root_proximity_fraction_counts_frames_with_any_close_pair():
    frames = 10
    persons = [np.zeros((frames, 22, 3)) for _ in range(3)]
    persons[1][:, :, 0] = 1.0
    persons[2][:, :, 0] = -1.0
    persons[2][:3, 0, 0] = 0.9  # person 3's pelvis 0.1 m from person 2's for 3 frames
    two = [np.zeros((frames, 22, 3)), np.full((frames, 22, 3), 2.0)]
    assert root_proximity_fraction([persons]) == pytest.approx(3 / 10)
    assert root_proximity_fraction([persons, two]) == pytest.approx(3 / 20)


def test_summarize_gives_the_normal_95_percent_half_width():
    values = [1.0, 2.0, 3.0, 4.0]
    mean, half = summarize(values)
    assert mean == 2.5
    assert half == pytest.approx(1.96 * np.std(values) / 2)
    assert format_interval(values, digits=2) == f"2.50 ±{half:.2f}"
