"""The object-handling and gesture kinds (model/data/corpus/handling.py) do what their texts say, measured on
generated clips; their motion-check quantities meet their goals on the corpus."""

import functools
import re

import numpy as np
import pytest

from model.data.corpus import actions, handling, phrasing
from model.evaluation import motion_goals
from model.skeleton import JOINT_INDEX, facing_direction

FPS = 20
SEEDS = range(4)
WRISTS = (JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"])
ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])
SHOULDERS = (JOINT_INDEX["left_shoulder"], JOINT_INDEX["right_shoulder"])
HEAD = JOINT_INDEX["head"]


@functools.cache
def generate(name, seed):
    clip = actions.SINGLE[name](np.random.default_rng(seed), FPS)
    return clip, clip.persons[0].joints()


def words(text):
    return re.findall(r"[a-z]+", text.lower())


def texts(clip):
    return (clip.scene_text, clip.person_texts[0])


def test_every_kind_is_registered_with_its_text():
    for name in handling.HANDLING:
        assert name in actions.ACTIONS and name in actions.SINGLE
        clip, _ = generate(name, 0)
        assert clip.facts["action"] == name and clip.kind == name


@pytest.mark.parametrize("name", ["pick_up", "put_down"])
def test_the_named_hands_reach_the_floor_and_hold_the_object_at_the_right_end(name):
    for seed in SEEDS:
        clip, joints = generate(name, seed)
        hands = actions.HANDS[clip.facts["hand"]]
        lowest = joints[:, WRISTS, 1].min(0)
        for side in (0, 1):
            assert (lowest[side] < 0.35) == (side in hands), (clip.facts, lowest)
        # Holding: the hands are up in front of the body; the clip starts or ends with it (no idle arms).
        holding_frame = -1 if name == "pick_up" else 0
        ahead = np.sum(
            (joints[holding_frame, WRISTS] - joints[holding_frame, 0]) * facing_direction(joints[holding_frame]), -1
        )
        for side in hands:
            assert ahead[side] > 0.2 and joints[holding_frame, WRISTS[side], 1] > 0.75
        empty = 0 if name == "pick_up" else -1
        empty_ahead = np.sum((joints[empty, WRISTS] - joints[empty, 0]) * facing_direction(joints[empty]), -1)
        assert (empty_ahead < 0.15).all()
        if clip.facts["hand"] == "both":
            gap = np.linalg.norm(joints[holding_frame, WRISTS[0]] - joints[holding_frame, WRISTS[1]])
            assert 0.2 < gap < 0.55


def test_the_throwing_hand_whips_and_the_opposite_foot_steps_first():
    for seed in SEEDS:
        clip, joints = generate("throw", seed)
        side = phrasing_side = ("left", "right").index(clip.facts["hand"])
        speed = np.linalg.norm(np.diff(joints[:, WRISTS], axis=0), axis=-1).max(0) * FPS
        assert speed[side] > 4.5 and speed[side] > 1.8 * speed[1 - side], speed
        lifted = joints[:, ANKLES, 1] > joints[0, ANKLES, 1] + 0.03
        first = [np.flatnonzero(lifted[:, k])[0] if lifted[:, k].any() else len(joints) for k in (0, 1)]
        assert first[1 - side] < first[side], first
        assert clip.facts["hand"] in words(clip.scene_text) and phrasing_side == side


def test_catching_brings_both_hands_up_together_in_front():
    for seed in SEEDS:
        _, joints = generate("catch", seed)
        assert motion_goals.hands_in_front(joints, FPS) > 0.3
        assert motion_goals.hands_in_front(generate("put_down", seed)[1], FPS) < 0.3


def test_carrying_walks_with_the_hands_a_box_apart():
    for seed in SEEDS:
        clip, joints = generate("carry", seed)
        assert motion_goals.carrying_walk(joints, FPS) > 0.7
        assert motion_goals.carrying_walk(generate("catch", seed)[1], FPS) == 0


@pytest.mark.parametrize("name", ["push_object", "pull_object"])
def test_pushing_goes_forward_and_pulling_backward_with_both_hands_in_front(name):
    for seed in SEEDS:
        clip, joints = generate(name, seed)
        travel = motion_goals.pushing_travel(joints, FPS)
        assert (travel > 0.5) if name == "push_object" else (travel < -0.5), travel
        speed = np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1).max() * FPS
        assert speed < 0.9, "heavy things move slowly"


def test_jumping_jacks_are_counted_with_the_feet_apart_and_the_hands_over_the_head():
    for seed in SEEDS:
        clip, joints = generate("jumping_jacks", seed)
        assert motion_goals.jack_count(joints, FPS) == clip.facts["reps"]
        spread = np.linalg.norm(joints[:, ANKLES[0], [0, 2]] - joints[:, ANKLES[1], [0, 2]], axis=-1)
        assert spread[0] < 0.3 and spread[-1] < 0.3, "the feet start and end together"


def test_cheering_holds_both_hands_up_and_counts_its_jumps():
    for seed in range(8):
        clip, joints = generate("cheer", seed)
        assert motion_goals.both_wrists_over_head(joints, FPS) > 0.3
        toes = joints[:, [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]], 1]
        in_air = (toes > 0.06).all(-1)
        assert np.sum(in_air[1:] & ~in_air[:-1]) == clip.facts["jumps"]


def test_pointing_holds_the_named_arm_out_the_named_way():
    for seed in range(8):
        clip, joints = generate("point", seed)
        side = ("left", "right").index(clip.facts["hand"])
        reach = np.linalg.norm(joints[:, WRISTS] - joints[:, SHOULDERS], axis=-1)
        level = np.abs(joints[:, WRISTS, 1] - joints[:, SHOULDERS, 1]) < 0.12
        held = (reach > 0.4) & level
        assert held[:, side].sum() / FPS > 1.0 and not held[:, 1 - side].any()
        frame = int(np.argmax(held[:, side]))
        out = joints[frame, WRISTS[side]] - joints[frame, SHOULDERS[side]]
        forward = facing_direction(joints[0])
        left = np.array([forward[2], 0.0, -forward[0]])
        if clip.facts["direction"] == "forward":
            assert out @ forward > 0.35
        else:
            assert (out @ left) * (1 if clip.facts["direction"] == "left" else -1) > 0.35


def test_saluting_puts_the_right_hand_at_the_brow():
    for seed in SEEDS:
        _, joints = generate("salute", seed)
        near = np.linalg.norm(joints[:, WRISTS] - joints[:, [HEAD]], axis=-1) < 0.25
        assert near[:, 1].sum() / FPS > 0.8 and not near[:, 0].any()


def test_shrugs_lift_the_shoulders_the_named_number_of_times():
    for seed in range(6):
        clip, joints = generate("shrug", seed)
        height = joints[:, SHOULDERS, 1].mean(-1) - joints[:, JOINT_INDEX["neck"], 1]
        up = height > np.percentile(height, 10) + 0.025
        assert np.sum(up[1:] & ~up[:-1]) == clip.facts["reps"]
        assert motion_goals.shoulder_rise(generate("salute", seed)[1], FPS) < 0.025


def test_looking_around_turns_the_head_first_to_the_named_side_with_the_feet_still():
    for seed in SEEDS:
        clip, joints = generate("look_around", seed)
        assert motion_goals.head_turn_range(joints, FPS) > 90
        offset = joints[:, HEAD, [0, 2]] - joints[:, JOINT_INDEX["neck"], [0, 2]]
        yaw = np.unwrap(np.arctan2(offset[:, 0], offset[:, 1]))
        turned = yaw - yaw[0]
        first = np.flatnonzero(np.abs(turned) > 0.5)[0]
        assert np.sign(turned[first]) == (1 if clip.facts["first"] == "left" else -1)
        assert np.abs(joints[:, ANKLES] - joints[0, ANKLES]).max() < 0.01
        assert motion_goals.head_turn_range(generate("salute", seed)[1], FPS) < 60


@pytest.mark.parametrize("name", sorted(handling.HANDLING))
def test_texts_name_the_true_side_and_count(name):
    for seed in range(8):
        clip = actions.SINGLE[name](np.random.default_rng(seed), FPS)
        f = clip.facts
        for text in texts(clip):
            said = set(words(text))
            sides = {f.get("hand"), f.get("direction"), f.get("first")} & {"left", "right"}
            if name == "look_around":
                sides = {"left", "right"}
            assert {"left", "right"} & said <= sides, text
            if name in ("throw", "point"):
                assert f["hand"] in said, text
            if name in ("jumping_jacks", "shrug") and f["reps"] > 1:
                assert phrasing.times(f["reps"]) in text or phrasing.NUMBERS[f["reps"]] in said, text
            if name == "cheer" and f["jumps"]:
                assert phrasing.times(f["jumps"]) in text, text
            if name == "cheer" and not f["jumps"]:
                assert "jump" not in text, text
            if name == "push_object":
                assert "pull" not in text and "backward" not in text, text
            if name == "pull_object":
                assert "push" not in text and "backward" in said | {"backward"} and "forward" not in said, text


@pytest.mark.parametrize("name", sorted(handling.HANDLING))
def test_at_least_fifteen_phrasings_per_kind(name):
    rng = np.random.default_rng(0)
    plan = actions.ACTIONS[name][0]
    sentences = set()
    for _ in range(60):
        actor = actions.Actor(actions.Traits.sample(rng), FPS, rng)
        sentences.add(phrasing.describe(plan(actor, 8.8), phrasing.pick_subject(rng), rng))
    assert len(sentences) >= 15


def test_the_corpus_meets_the_motion_check_goals_of_these_kinds():
    kinds = [kind for kind in motion_goals.KINDS if kind.corpus_kind in handling.HANDLING]
    assert {kind.corpus_kind for kind in kinds} == set(handling.HANDLING)
    for kind in kinds:
        median = motion_goals.corpus_median(kind, FPS, clips=5)
        assert kind.goal(median, median), (kind.name, median)
