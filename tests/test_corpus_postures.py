"""Postures off the feet (model/data/corpus/postures.py): sitting, standing up, lying, kneeling, crawling, falling
and stumbling do what their facts and texts say, measured on generated clips; the motion check's
quantities for them meet their goals on the corpus. Validity (bones, floor, sliding feet, speeds) and
text truth of every SINGLE kind are checked in test_corpus_actions.py."""

import re

import numpy as np
import pytest

from model.data.corpus.actions import SINGLE
from model.data.preview import scene_from_generator
from model.evaluation.motion_goals import (
    FALLEN,
    KINDS,
    UNSEEN_WORDING,
    UPRIGHT,
    corpus_median,
    fall_and_rise,
    lean_while_walking,
    lowest_knee,
    lowest_pelvis,
    lying_height,
    pelvis_gain,
    seat_height,
    travel_on_all_fours,
)
from model.skeleton import JOINT_INDEX, facing_direction, standing_pelvis_height

FPS = 20
SEEDS = range(6)
POSTURE_KINDS = ("sit_chair", "stand_up", "sit_floor", "lie_down", "kneel", "crawl", "fall", "stumble")
HEAD, NECK = JOINT_INDEX["head"], JOINT_INDEX["neck"]
KNEES = (JOINT_INDEX["left_knee"], JOINT_INDEX["right_knee"])
WRISTS = (JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"])
ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])


def generate(name, seed):
    clip = SINGLE[name](np.random.default_rng(seed), FPS)
    return clip, clip.persons[0].joints()


def standing_at_end(clip, joints):
    return joints[-1, 0, 1] > standing_pelvis_height(clip.persons[0].scale) - 0.05


def words(text):
    return re.findall(r"[a-z]+", text.lower())


def test_sitting_on_a_chair_holds_the_pelvis_at_seat_height_upright_on_still_feet():
    for seed in SEEDS:
        clip, joints = generate("sit_chair", seed)
        scale = clip.persons[0].scale
        seat = seat_height(joints, FPS)
        assert 0.4 * scale < seat < 0.56 * scale
        assert abs(joints[-1, 0, 1] - clip.facts["seat"] * scale) < 0.03  # ends seated on the seat
        trunk = joints[-1, NECK] - joints[-1, 0]
        assert np.arctan2(np.linalg.norm(trunk[[0, 2]]), trunk[1]) < 0.25, "sits upright"
        assert np.ptp(joints[:, ANKLES][..., [0, 2]], axis=0).max() < 0.02, "the feet stay planted"
        # The thighs are about level: knees no more than a few centimetres off the hips' height.
        hips = joints[-1, [JOINT_INDEX["left_hip"], JOINT_INDEX["right_hip"]], 1]
        assert np.abs(joints[-1, KNEES, 1] - hips).max() < 0.12


def test_standing_up_starts_seated_and_ends_standing_walking_on_when_said():
    for seed in SEEDS:
        clip, joints = generate("stand_up", seed)
        scale = clip.persons[0].scale
        assert joints[0, 0, 1] < 0.56 * scale and standing_at_end(clip, joints)
        assert pelvis_gain(joints, FPS) > 0.3
        travel = np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]])
        assert (travel > 0.9) == clip.facts["walk_on"], travel  # rising alone moves the hips ~0.4 m
        said = set(words(clip.scene_text)) | set(words(clip.person_texts[0]))
        assert bool(said & {"walks", "steps"}) == clip.facts["walk_on"]


@pytest.mark.parametrize("name", ["sit_floor", "lie_down", "kneel"])
def test_getting_up_again_is_done_exactly_when_the_facts_and_texts_say(name):
    for seed in SEEDS:
        clip, joints = generate(name, seed)
        assert standing_at_end(clip, joints) == clip.facts["stand_up"]
        for text in (clip.scene_text, clip.person_texts[0]):
            up = re.search(r"(back up|up again|stands up|to standing)", text) is not None
            assert up == clip.facts["stand_up"], text


def test_sitting_on_the_floor_cross_legged_or_legs_out():
    for seed in SEEDS:
        clip, joints = generate("sit_floor", seed)
        assert lowest_pelvis(joints, FPS) < 0.2
        seated = int(np.argmin(joints[:, 0, 1])) + int(1.2 * FPS)  # the legs settled after sitting down
        forward = facing_direction(joints[seated])
        ankles_ahead = (joints[seated, ANKLES] - joints[seated, 0]) @ forward
        if clip.facts["style"] == "legs_out":
            assert ankles_ahead.min() > 0.6, "legs stretched out in front"
            assert {"legs", "straight", "out", "extended"} & set(words(clip.scene_text))
        else:
            assert ankles_ahead.max() < 0.45
            # Each ankle crosses under the other knee (the ankles' sides swapped), the knees out wide and low.
            left = np.cross([0.0, 1.0, 0.0], forward)
            side = (joints[seated, ANKLES] - joints[seated, 0]) @ left
            assert side[0] < side[1], "the left ankle is on the right"
            knees = joints[seated, KNEES]
            assert np.linalg.norm(knees[0] - knees[1]) > 0.45 and knees[:, 1].max() < 0.3
            assert "cross" in clip.scene_text or "crossed" in clip.scene_text


def test_lying_down_puts_head_and_pelvis_on_the_floor_behind_the_feet():
    for seed in SEEDS:
        clip, joints = generate("lie_down", seed)
        assert lying_height(joints, FPS) < 0.25
        frame = int(np.argmin(np.maximum(joints[:, HEAD, 1], joints[:, 0, 1])))
        forward = facing_direction(joints[0])
        assert (joints[frame, HEAD] - joints[frame, ANKLES].mean(0)) @ forward < -1.0, "head away from the feet"


def test_kneeling_puts_the_named_knee_on_the_floor():
    for seed in range(8):
        clip, joints = generate("kneel", seed)
        knee = clip.facts["knee"]
        lowest = joints[:, KNEES, 1].min(0)
        assert lowest_knee(joints, FPS) < 0.1
        for side, name in enumerate(("left", "right")):
            assert (lowest[side] < 0.1) == (knee in (name, "both")), (knee, lowest)
        for text in (clip.scene_text, clip.person_texts[0]):
            said = set(words(text))
            if knee == "both":
                assert not {"left", "right"} & said and ("both" in said or "knees" in said), text
            else:
                assert knee in said and not ({"left", "right"} - {knee}) & said, text


def test_crawling_moves_hands_and_knees_in_turn_over_the_planned_distance():
    for seed in SEEDS:
        clip, joints = generate("crawl", seed)
        facts, scale = clip.facts, clip.persons[0].scale
        distance = facts["strides"] * facts["stride"] * scale
        # The hips also move forward while the hands are already down and the knees go down.
        assert distance - 0.05 < travel_on_all_fours(joints, FPS) < distance + 0.45
        down = (joints[:, WRISTS, 1] < 0.15).all(-1)
        # Down on all fours from half a second after the knees land (the hands settle meanwhile).
        knelt = int(np.argmax((joints[:, KNEES, 1] < 0.1).all(-1))) + FPS // 2
        on_floor = down[1:] & down[:-1] & (np.arange(len(joints) - 1) >= knelt)
        swinging = {}
        for name, limbs in (("hands", WRISTS), ("knees", KNEES)):
            speed = np.linalg.norm(np.diff(joints[:, limbs][..., [0, 2]], axis=0), axis=-1) * FPS
            moving = (speed > 0.25) & on_floor[:, None]
            swinging[name] = moving
            assert (np.sum(moving[1:] & ~moving[:-1], axis=0) == facts["strides"]).all(), name
        # One limb of a pair at a time: the two hands never swing together, nor the two knees.
        assert not swinging["hands"].all(-1).any() and not swinging["knees"].all(-1).any()
        assert joints[down][:, WRISTS, 1].max() > 0.08, "the hands lift off the floor to move"


def test_falling_goes_down_the_named_way_and_gets_up():
    for seed in range(8):
        clip, joints = generate("fall", seed)
        head = joints[:, HEAD, 1]
        assert head.min() < FALLEN and head[int(head.argmin()) :].max() > UPRIGHT
        assert fall_and_rise(joints, FPS) > 0 and standing_at_end(clip, joints)
        low = int(head.argmin())
        forward = facing_direction(joints[0])
        moved = (joints[low, HEAD] - joints[0, HEAD]) @ forward
        assert (moved > 0.3) if clip.facts["direction"] == "forward" else (moved < -0.3), moved
        assert clip.facts["direction"] in words(clip.scene_text) + words(clip.person_texts[0])


def test_a_stumble_lurches_forward_while_walking_and_walks_on():
    for seed in SEEDS:
        clip, joints = generate("stumble", seed)
        assert lean_while_walking(joints, FPS) > 0.3
        trip = clip.facts["trip"]
        trunk = joints[:, NECK] - joints[:, 0]
        lean = np.arctan2(np.sum(trunk * facing_direction(joints), -1), trunk[:, 1])
        lead = 0.6  # at most this long standing before the walk
        assert trip < np.argmax(lean) / FPS < trip + 1.0 + lead, "the lurch follows the trip"
        after = joints[-1, 0, [0, 2]] - joints[int((trip + 1.5) * FPS), 0, [0, 2]]
        assert np.linalg.norm(after) > 0.5, "walks on"
    walk = scene_from_generator("walk", 0, FPS).joints[0]
    assert lean_while_walking(walk, FPS) < 0.2, "a plain walk has no lurch"


@pytest.mark.parametrize("name", POSTURE_KINDS)
def test_at_least_fifteen_phrasings_per_kind(name):
    texts = set()
    for seed in range(12):
        clip = SINGLE[name](np.random.default_rng(seed), FPS)
        texts |= {clip.scene_text, clip.person_texts[0]}
    assert len(texts) >= 15


def test_the_motion_check_goals_hold_on_the_corpus_and_tell_postures_apart():
    kinds = {kind.name: kind for kind in KINDS}
    for name in POSTURE_KINDS:
        kind = kinds[name]
        median = corpus_median(kind, FPS)
        assert kind.goal(median, median), (name, median)
        assert len(UNSEEN_WORDING[name]) == 3
    stand = scene_from_generator("stand", 0, FPS).joints[0]
    for name in POSTURE_KINDS:
        kind = kinds[name]
        value = kind.measure(stand, FPS)
        assert not kind.goal(value, value), f"standing still passes the {name} goal"
