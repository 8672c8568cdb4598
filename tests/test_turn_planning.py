"""Turns measured in corpus motion and planned for requests from the text bank (model/turns.py,
model.diffusion.guidance.Facing, service/engine.py): a quarter turn turns a quarter, to the side named,
turning around turns half a circle; a walk is left as the model makes it; the turns are a bundle file."""

from __future__ import annotations

import numpy as np
import pytest
from bodies import as_features, corpus_joints, made, standing
from bundles import flipped_copy
from fastapi.testclient import TestClient

from export.bundle import TURNS, BundleError, verify_bundle
from model.diffusion.guidance import MAX_TURN, Facing, SpatialGuidance
from model.evaluation.probes import turned
from model.features import FEATURE_DIM, MODEL_FPS, POSITIONS
from model.inference import Pipeline
from model.skeleton import (
    NUM_JOINTS,
    bone_lengths,
    facing_direction,
    heading,
    yaw_of_direction,
)
from model.text_grounding import protected_words
from model.turns import (
    MIN_TURN,
    TURN_FRACTIONS,
    TURN_TOLERANCE,
    Turn,
    load_turns,
    measure_turns,
    plan_turns,
    save_turns,
    turn_consensus,
)
from service.app import create_app
from service.schemas import MotionRequest, resolve
from service.settings import Settings

SLACK = np.radians(3.0)  # what the final skeleton fit and foot locking may add to a guided heading


def degrees(turn: Turn) -> float:
    return float(np.degrees(turn.total))


# ---------------------------------------------------------------- measuring and consensus
@pytest.mark.parametrize("kind, seed", [("turn", 1), ("turn_around", 2), ("spin", 0)])
def test_a_corpus_turn_measures_its_angle_and_side(kind, seed):
    joints, facts = corpus_joints(kind, seed)
    (turn,) = measure_turns(joints)
    side = 1.0 if facts["direction"] == "left" else -1.0
    assert degrees(turn) == pytest.approx(side * facts["angle"], abs=5.0)
    assert turn.headings[0] == 0.0 and len(turn.headings) == len(TURN_FRACTIONS)


def test_a_walk_has_no_turn():
    joints, _ = corpus_joints("walk", 0)
    yaw = heading(joints[0])
    assert abs(yaw[-1] - yaw[0]) < MIN_TURN and measure_turns(joints) == []


def test_consensus_takes_the_way_most_clips_turn_and_mirrors():
    left, right = Turn(0, (0.0, 1.0, 1.5)), Turn(0, (0.0, -1.0, -1.6))
    (agreed,) = turn_consensus([[left], [left], [right]])
    assert agreed.total == 1.5 and agreed.support == pytest.approx(2 / 3)
    assert turn_consensus([[right], [left]])[0].total == -1.6  # a tie: the first clip's way (turning around)
    assert turn_consensus([[left], [], []]) == []  # one clip of three does not speak for the text
    assert left.mirrored().headings == (-0.0, -1.0, -1.5)


def test_a_plan_turns_as_far_as_the_nearest_text_that_turns_the_way_most_do():
    quarter, past = (
        Turn(0, tuple(np.radians(90.0) * TURN_FRACTIONS)),
        Turn(0, tuple(np.radians(135.0) * TURN_FRACTIONS)),
    )
    back = Turn(0, tuple(np.radians(-180.0) * TURN_FRACTIONS))
    (planned,) = plan_turns([(), (quarter,), (past,), (back,)], persons=1, frames=40, fps=20)
    assert planned.total == pytest.approx(np.radians(90.0))  # not a mean of a quarter and three eighths
    assert plan_turns([(quarter,), (), ()], persons=1, frames=40, fps=20) == []  # one text of three


def test_a_plan_spreads_the_turn_over_the_clip_for_the_request_s_persons():
    turn = Turn(1, tuple(np.radians(90.0) * TURN_FRACTIONS))
    assert plan_turns([(turn,)], persons=1, frames=80, fps=20) == []  # a two-person text's second person
    (planned,) = plan_turns([(turn,)], persons=2, frames=80, fps=20)
    assert planned.person == 1 and planned.base == 0
    assert planned.frames[:2] == (0, 5) and planned.frames[-1] == 79 and np.all(np.diff(planned.frames) > 0)
    assert planned.total == pytest.approx(np.radians(90.0)) and planned.headings[0] == 0.0
    assert planned.headings[1] == pytest.approx(np.radians(90.0) * 5 / 79)


def test_the_turns_file_reads_back_and_refuses_another_bank(tmp_path):
    per_text = [(), (Turn(0, tuple(np.linspace(0.0, -np.pi, len(TURN_FRACTIONS)))),)]
    save_turns(tmp_path / TURNS, per_text)
    (back,) = load_turns(tmp_path / TURNS, 2)[1]
    assert back.person == 0 and back.total == pytest.approx(-np.pi)
    with pytest.raises(ValueError, match="turns of 2 texts"):
        load_turns(tmp_path / TURNS, 3)


# ---------------------------------------------------------------- the guidance term
def quarter_turn_left(frames: int) -> SpatialGuidance:
    """Guidance of one person, in metres (zero mean, unit std), planned to turn a quarter to the left."""
    (planned,) = plan_turns([(Turn(0, tuple(np.pi / 2 * TURN_FRACTIONS)),)], 1, frames, MODEL_FPS)
    turns, mask, bases = Pipeline.turn_arrays([planned], frames)
    return SpatialGuidance(np.zeros(FEATURE_DIM), np.ones(FEATURE_DIM), turns=turns, turn_mask=mask, turn_bases=bases)


def test_guidance_turns_the_body_about_its_pelvis_to_the_planned_heading():
    frames, quarter = 40, np.pi / 2
    guidance = quarter_turn_left(frames)
    body = standing(frames)
    guided = guidance(as_features(body), 0.0)[0, :, POSITIONS].reshape(frames, NUM_JOINTS, 3)
    yaw = heading(guided)
    assert yaw[-1] - yaw[0] == pytest.approx(quarter, abs=SLACK) and abs(yaw[0]) < SLACK
    assert np.allclose(guided[:, 0], body[:, 0])  # turned about the pelvis, which stays
    assert np.allclose(bone_lengths(guided), bone_lengths(body), atol=0.01)


def test_a_walk_that_turns_bends_its_path_with_the_body():
    frames = 40
    guidance = quarter_turn_left(frames)
    walk = standing(frames)
    walk[..., 2] += np.arange(frames)[:, None] * 1.2 / MODEL_FPS  # straight ahead (+Z) at 1.2 m/s
    x0 = as_features(walk)
    for variance in [*np.geomspace(0.5, 0.01, 20), 0.0]:  # as a sampler's steps call it, noisiest first
        x0 = guidance(x0, variance)
    guided = x0[0, :, POSITIONS].reshape(frames, NUM_JOINTS, 3)
    x, z = guided[-1, 0, ::2] - guided[-6, 0, ::2]  # the last quarter second's travel
    assert np.degrees(heading(guided)[-1]) == pytest.approx(90.0, abs=5.0)
    assert np.degrees(np.arctan2(x, z) - heading(guided)[-1]) == pytest.approx(0.0, abs=10.0)  # ahead, not sideways
    assert x > 0.1  # the path bends to the left with the body


def test_a_planned_heading_within_the_tolerance_is_left_alone_and_a_far_one_turns_a_quarter_at_a_time():
    body = standing(2)[None]
    near = Facing(np.array([0]), np.array([1]), np.array([TURN_TOLERANCE / 2]), np.array([0]), TURN_TOLERANCE)
    assert np.allclose(near.placed(body).points, body[0, 1])
    far = Facing(np.array([0]), np.array([1]), np.array([3.0]), np.array([0]))  # more than half a circle
    turned_frame = far.placed(body).points
    assert yaw_of_direction(facing_direction(turned_frame)) == pytest.approx(MAX_TURN)


# ---------------------------------------------------------------- the bundle's plans
@pytest.mark.parametrize(
    "text, low, high",
    [
        ("a man makes a quarter turn to his right", -120.0, -60.0),
        ("somebody turns all the way around", -200.0, -150.0),  # the bank's sentences turn right
        ("she pivots to face the other way", -200.0, -150.0),
    ],
)
def test_the_bundle_turns_held_out_wordings_by_the_amount_and_side(shipped_engine, text, low, high):
    motion = made(shipped_engine, {"text": text})
    (turn,) = motion.turns
    assert low <= turn["planned_degrees"] <= high
    assert low <= turned(motion.joints[0]) <= high
    assert turn["degrees"] == pytest.approx(turned(motion.joints[0]), abs=0.01)


def test_a_walk_that_veers_goes_the_way_it_faces(shipped_engine):
    motion = made(shipped_engine, {"text": "he walks ahead and veers to the left"})
    (turn,) = motion.turns
    assert turn["degrees"] >= 60.0
    joints = motion.joints[0]
    x, z = joints[-1, 0, ::2] - joints[-MODEL_FPS, 0, ::2]  # the last second's travel
    gap = np.degrees(np.arctan2(x, z) - heading(joints)[-1])
    assert abs((gap + 180.0) % 360.0 - 180.0) < 30.0  # ahead, not sideways


def test_a_walk_plans_no_turn_and_is_made_as_without_planning(shipped_engine):
    walk = {"text": "a person walks forward at a normal pace", "steps": 10}
    planned, unplanned = made(shipped_engine, walk), made(shipped_engine, {**walk, "turns": "none"})
    assert planned.turns == [] and np.array_equal(planned.joints[0], unplanned.joints[0])


def test_none_own_targets_and_a_loop_plan_no_turn(shipped_engine):
    turn = {"text": "a man makes a quarter turn to his right", "steps": 10}
    own = {"person": 0, "joint": "pelvis", "time": 1.0, "position": [0.0, 0.9, 0.5]}
    for options in ({"turns": "none"}, {"targets": [own]}, {"loop": True}):
        assert made(shipped_engine, {**turn, **options}).turns == []


def test_persons_who_hold_each_other_turn_as_the_model_makes_them(shipped_engine):
    plan = shipped_engine.plan(resolve(MotionRequest(text="two wrestlers grapple", persons=2, seed=0), shipped_engine))
    assert plan.contacts and plan.turns == ()  # the grip says how they stand; a turn of one alone breaks it


def test_leftward_names_the_left_side():
    motion_texts = {"a soldier pivots leftward": "left", "she steps rightwards": "right"}
    for text, side in motion_texts.items():
        assert protected_words(text)["side"] == {side}


def test_a_timeline_turns_in_the_segment_that_says_so(shipped_engine):
    segments = [{"text": "a person walks forward", "duration": 3}, {"text": "the man turns around", "duration": 3}]
    motion = made(shipped_engine, {"segments": segments})
    (turn,) = motion.turns
    assert turn["frames"] == [3 * MODEL_FPS, 6 * MODEL_FPS - 1]
    assert abs(turn["degrees"]) >= 150.0


def test_a_changed_turns_file_is_refused(shipped_bundle, tmp_path):
    with pytest.raises(BundleError, match=TURNS):
        verify_bundle(flipped_copy(shipped_bundle, tmp_path, TURNS))


def test_the_api_lists_planned_turns_and_refuses_a_bad_value(shipped_bundle):
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url="http://localhost") as client:
        body = {"text": "someone makes a quarter turn to the left", "seed": 0, "duration": 3, "steps": 10}
        made_turn = client.post("/v1/motions", json=body).json()
        (turn,) = made_turn["turns"]
        assert (
            turn["person"] == 0
            and turn["planned_degrees"] > 0
            and set(turn)
            == {
                "person",
                "frames",
                "planned_degrees",
                "degrees",
            }
        )
        assert client.post("/v1/motions", json={**body, "turns": "none"}).json()["turns"] == []
        refused = client.post("/v1/motions", json={**body, "turns": "sometimes"})
        assert refused.status_code == 422 and refused.json()["error"]["fields"][0]["field"] == "turns"
        assert client.get("/v1/capabilities").json()["defaults"]["turns"] == "auto"
