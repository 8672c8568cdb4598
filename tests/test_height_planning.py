"""Pelvis heights measured in corpus motion and planned for requests from the text bank (model/heights.py,
model.diffusion.guidance.Heights, service/engine.py): a sit on the floor goes down to the floor, a kneel
and a crouch as low as the corpus's; a walk and a jump are left as the model makes them; the heights are a
bundle file."""

from __future__ import annotations

import numpy as np
import pytest
from bodies import as_features, corpus_joints, made, standing
from bundles import flipped_copy
from fastapi.testclient import TestClient

from export.bundle import HEIGHTS, BundleError, verify_bundle
from model.diffusion.guidance import Heights, SpatialGuidance
from model.evaluation.motion_goals import crouch_ratio, pelvis_rise
from model.features import FEATURE_DIM, MODEL_FPS, POSITIONS
from model.heights import (
    HEIGHT_FRACTIONS,
    LOW_SHARE,
    RISE_SLACK,
    Height,
    height_consensus,
    load_heights,
    measure_heights,
    plan_heights,
    save_heights,
    standing_height,
)
from model.inference import Pipeline
from model.skeleton import JOINT_INDEX, NUM_JOINTS, heading, standing_pelvis_height
from model.turns import TURN_FRACTIONS, Turn, plan_turns
from service.app import create_app
from service.settings import Settings

SITTING = tuple(np.interp(HEIGHT_FRACTIONS, [0.0, 0.4, 1.0], [1.0, 0.2, 0.2]))  # down to the floor by 40 %


def upright(frames: int) -> np.ndarray:
    """The rest pose (test_turn_planning.standing) with its feet on the floor."""
    body = standing(frames)
    body[..., 1] += standing_pelvis_height() - body[0, 0, 1]
    return body


def lowest_share(joints: np.ndarray) -> float:
    return float(joints[:, 0, 1].min() / standing_height(joints))


# ---------------------------------------------------------------- measuring and consensus
@pytest.mark.parametrize("kind, seed, below", [("sit_floor", 0, 0.4), ("kneel", 1, 0.75), ("sneak", 0, LOW_SHARE)])
def test_a_corpus_clip_that_goes_low_measures_how_low(kind, seed, below):
    joints, _ = corpus_joints(kind, seed)
    (height,) = measure_heights(joints)
    assert min(height.shares) < below and len(height.shares) == len(HEIGHT_FRACTIONS)
    assert min(height.shares) == pytest.approx(lowest_share(joints[0]), abs=0.1)


@pytest.mark.parametrize("kind", ["walk", "run", "jump", "wave"])
def test_standing_walking_and_jumping_measure_no_height(kind):
    joints, _ = corpus_joints(kind, 0)
    assert measure_heights(joints) == []


def test_the_standing_height_is_a_rest_pose_s_pelvis_height_for_the_body_s_size():
    body = standing(3)
    assert standing_height(body) == pytest.approx(standing_pelvis_height())
    assert standing_height(1.1 * body) == pytest.approx(1.1 * standing_pelvis_height())


def test_consensus_needs_half_the_clips_low_and_plans_the_nearest_text_s():
    sit, kneel = Height(0, SITTING), Height(0, tuple(np.full(len(HEIGHT_FRACTIONS), 0.6)))
    (agreed,) = height_consensus([[sit], [kneel], []])
    assert agreed.support == pytest.approx(2 / 3) and agreed.shares[-1] == pytest.approx(0.4)  # the median
    assert height_consensus([[sit], [], []]) == []
    (planned,) = plan_heights([(), (kneel,), (sit,)], persons=1, frames=40, fps=MODEL_FPS)
    assert planned.shares[-1] == pytest.approx(0.6)  # the nearest text's, not a mean of a kneel and a sit
    assert plan_heights([(Height(1, SITTING),)], persons=1, frames=40, fps=MODEL_FPS) == []


def test_a_pair_s_clips_that_take_either_person_low_plan_one_of_them():
    first_down, second_down = [Height(0, SITTING)], [Height(1, SITTING)]
    (agreed,) = height_consensus([first_down, second_down, second_down])
    assert agreed.person == 1 and agreed.support == pytest.approx(2 / 3)
    assert [h.person for h in height_consensus([first_down, second_down])] == [0]  # a tie: the first clip's


def test_a_plan_places_a_height_every_quarter_second_over_the_clip():
    (planned,) = plan_heights([(Height(0, SITTING),)], persons=1, frames=80, fps=MODEL_FPS)
    assert planned.frames[:2] == (0, 5) and planned.frames[-1] == 79
    assert planned.shares[0] == pytest.approx(1.0) and planned.shares[-1] == pytest.approx(0.2)
    assert planned.moved(10).frames[0] == 10


def test_the_heights_file_reads_back_and_refuses_another_bank(tmp_path):
    save_heights(tmp_path / HEIGHTS, [(), (Height(0, SITTING),)])
    (back,) = load_heights(tmp_path / HEIGHTS, 2)[1]
    assert back.person == 0 and back.shares == pytest.approx(SITTING)
    with pytest.raises(ValueError, match="heights of 2 texts"):
        load_heights(tmp_path / HEIGHTS, 3)


# ---------------------------------------------------------------- the guidance term
def sitting_down(frames: int) -> SpatialGuidance:
    """Guidance of one person, in metres (zero mean, unit std), planned to sit down on the floor."""
    (planned,) = plan_heights([(Height(0, SITTING),)], 1, frames, MODEL_FPS)
    shares, mask = Pipeline.height_arrays([planned], frames)
    return SpatialGuidance(
        np.zeros(FEATURE_DIM), np.ones(FEATURE_DIM), heights=shares, height_mask=mask, low_share=LOW_SHARE
    )


def test_guidance_lowers_the_body_above_the_knees_to_the_planned_height():
    frames = 40
    body = upright(frames)
    guided = sitting_down(frames)(as_features(body), 0.0)[0, :, POSITIONS].reshape(frames, NUM_JOINTS, 3)
    stand = standing_height(body)
    assert guided[-1, 0, 1] == pytest.approx(0.2 * stand, abs=0.02)
    assert guided[0, 0, 1] == pytest.approx(body[0, 0, 1], abs=0.02)  # the first frame stands
    head = JOINT_INDEX["head"]
    drop = body[-1, 0, 1] - guided[-1, 0, 1]
    assert body[-1, head, 1] - guided[-1, head, 1] == pytest.approx(drop, abs=0.02)  # the trunk comes down whole
    feet = [JOINT_INDEX[f"{side}_foot"] for side in ("left", "right")]
    assert np.allclose(guided[:, feet], body[:, feet])  # the feet stay on the floor


def test_a_plan_only_lowers_and_leaves_a_standing_plan_s_flight():
    body = upright(2)[None]
    stand = standing_height(body[0])
    standing_plan = Heights.of(np.array([[1.0, 1.0]]), np.array([[False, True]]), LOW_SHARE)
    lifted = body.copy()
    lifted[..., 1] += 0.3  # a jump's flight
    assert np.allclose(standing_plan.placed(lifted).points, lifted[0, 1, standing_plan.upper])
    kneeling_plan = Heights.of(np.array([[0.6, 0.6]]), np.array([[False, True]]), LOW_SHARE)
    lowered = kneeling_plan.placed(body).points
    assert lowered[0, 1] == pytest.approx(0.6 * stand, abs=1e-6)
    sitting = body.copy()
    sitting[:, :, kneeling_plan.upper, 1] -= 0.7 * stand  # lower than planned: left as low
    assert np.allclose(kneeling_plan.placed(sitting).points, sitting[0, 1, kneeling_plan.upper])


def test_a_get_up_s_end_raises_a_body_still_down_and_nothing_before_it():
    stand, sit = 1.0, 0.3
    shares = np.array([[stand, sit, sit, stand, stand]])  # sits, then stands up
    get_up = Heights.of(shares, np.ones_like(shares, bool), LOW_SHARE, RISE_SLACK)
    assert get_up.rising.tolist() == [False, False, False, True, True]
    body = upright(5)[None]
    standing = standing_height(body[0])
    body[:, :, get_up.upper, 1] -= 0.6 * standing  # down throughout
    drops = get_up.drops(body)
    assert drops[0] == 0.0 and np.allclose(drops[3:], -(stand - RISE_SLACK - 0.4) * standing)


def test_a_frame_planned_to_turn_and_to_sit_does_both():
    frames = 40
    (sit,) = plan_heights([(Height(0, SITTING),)], 1, frames, MODEL_FPS)
    (turn,) = plan_turns([(Turn(0, tuple(np.pi / 2 * TURN_FRACTIONS)),)], 1, frames, MODEL_FPS)
    shares, height_mask = Pipeline.height_arrays([sit], frames)
    turns, turn_mask, bases = Pipeline.turn_arrays([turn], frames)
    guidance = SpatialGuidance(
        np.zeros(FEATURE_DIM),
        np.ones(FEATURE_DIM),
        turns=turns,
        turn_mask=turn_mask,
        turn_bases=bases,
        heights=shares,
        height_mask=height_mask,
        low_share=LOW_SHARE,
    )
    body = upright(frames)
    x0 = as_features(body)
    for variance in [*np.geomspace(0.5, 0.01, 20), 0.0]:
        x0 = guidance(x0, variance)
    guided = x0[0, :, POSITIONS].reshape(frames, NUM_JOINTS, 3)
    assert np.degrees(heading(guided)[-1]) == pytest.approx(90.0, abs=5.0)
    assert guided[-1, 0, 1] == pytest.approx(0.2 * standing_height(body), abs=0.02)


# ---------------------------------------------------------------- the bundle's plans
@pytest.mark.parametrize(
    "text, below",
    [
        ("a woman settles down to sit on the ground", 0.45),
        ("the man gets down on one knee", 0.75),
        ("someone creeps along hunched over", 0.85),
    ],
)
def test_the_bundle_takes_held_out_wordings_as_low_as_planned(shipped_engine, text, below):
    motion = made(shipped_engine, {"text": text, "duration": 6})
    (height,) = motion.heights
    assert height["planned_lowest"] < below and height["lowest"] < below
    assert height["lowest"] == pytest.approx(lowest_share(motion.joints[0]), abs=0.05)


def test_a_walk_and_a_jump_plan_no_height_and_keep_their_motion(shipped_engine):
    for text in ("a person walks forward at a normal pace", "someone jumps up high"):
        body = {"text": text, "steps": 10}
        planned, unplanned = made(shipped_engine, body), made(shipped_engine, {**body, "heights": "none"})
        assert planned.heights == [] and np.array_equal(planned.joints[0], unplanned.joints[0])
    jump = made(shipped_engine, {"text": "someone jumps up high"}).joints[0]
    assert pelvis_rise(jump, MODEL_FPS) > 0.1


def test_none_and_own_targets_plan_no_height(shipped_engine):
    sit = {"text": "a man sits down on the floor", "steps": 10}
    own = {"person": 0, "joint": "pelvis", "time": 1.0, "position": [0.0, 0.9, 0.5]}
    for options in ({"heights": "none"}, {"targets": [own]}):
        assert made(shipped_engine, {**sit, **options}).heights == []


def test_a_crouched_walk_is_lower_with_planning_than_without(shipped_engine):
    sneak = {"text": "someone sneaks forward keeping low", "duration": 4}
    planned, unplanned = made(shipped_engine, sneak), made(shipped_engine, {**sneak, "heights": "none"})
    assert crouch_ratio(planned.joints[0], MODEL_FPS) < min(LOW_SHARE, crouch_ratio(unplanned.joints[0], MODEL_FPS))


def test_a_timeline_sits_in_the_segment_that_says_so(shipped_engine):
    segments = [
        {"text": "a person walks forward", "duration": 3},
        {"text": "she sits down on the floor", "duration": 3},
    ]
    motion = made(shipped_engine, {"segments": segments})
    (height,) = motion.heights
    assert height["frames"] == [3 * MODEL_FPS, 6 * MODEL_FPS - 1]
    assert lowest_share(motion.joints[0][: 3 * MODEL_FPS]) > LOW_SHARE > height["lowest"]


def test_a_changed_heights_file_is_refused(shipped_bundle, tmp_path):
    with pytest.raises(BundleError, match=HEIGHTS):
        verify_bundle(flipped_copy(shipped_bundle, tmp_path, HEIGHTS))


def test_the_api_lists_planned_heights_and_refuses_a_bad_value(shipped_bundle):
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url="http://localhost") as client:
        body = {"text": "somebody sits down cross-legged on the floor", "seed": 0, "duration": 3, "steps": 10}
        (height,) = client.post("/v1/motions", json=body).json()["heights"]
        assert height["person"] == 0 and set(height) == {"person", "frames", "planned_lowest", "lowest"}
        assert client.post("/v1/motions", json={**body, "heights": "none"}).json()["heights"] == []
        refused = client.post("/v1/motions", json={**body, "heights": "sometimes"})
        assert refused.status_code == 422 and refused.json()["error"]["fields"][0]["field"] == "heights"
        assert client.get("/v1/capabilities").json()["defaults"]["heights"] == "auto"
