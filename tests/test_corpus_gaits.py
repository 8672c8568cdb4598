"""The gaits and moves on the spot of model/data/corpus/gaits.py (sneak, limp, skip, hop, dance, turn), measured
on generated clips: what defines each kind, its texts, and its motion-check quantity."""

import re

import numpy as np
import pytest

from model.data.corpus import gaits, phrasing
from model.data.corpus.actions import SINGLE
from model.evaluation import motion_goals
from model.skeleton import JOINT_INDEX, facing_direction, standing_pelvis_height

FPS = 20
SEEDS = range(6)
KINDS = tuple(gaits.GAITS)
WRISTS = (JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"])
CHEST = JOINT_INDEX["spine3"]


def generate(name, seed):
    clip = SINGLE[name](np.random.default_rng(seed), FPS)
    return clip, clip.persons[0].joints()


def heading(joints):
    forward = facing_direction(joints)
    return np.unwrap(np.arctan2(forward[:, 0], forward[:, 2]))


def foot_heights(joints):
    return motion_goals._foot_heights(joints)


def flights(joints):
    """(start, end) frames of each stretch with both feet off the floor."""
    air = np.r_[False, (foot_heights(joints) > motion_goals.GROUND).all(-1), False]
    return list(zip(np.flatnonzero(air[1:] & ~air[:-1]), np.flatnonzero(~air[1:] & air[:-1])))


def moving(joints, fraction=0.8):
    """Frames where the pelvis (over half a second) moves at `fraction` of its top speed or more."""
    speed = np.linalg.norm(np.diff(joints[:, 0, [0, 2]], axis=0), axis=-1) * FPS
    smooth = np.convolve(speed, np.ones(FPS // 2) / (FPS // 2), mode="same")
    return np.flatnonzero(smooth >= fraction * smooth.max())


def test_sneaking_is_low_slow_and_bent_forward():
    for seed in SEEDS:
        clip, joints = generate("sneak", seed)
        frames = moving(joints)
        standing = standing_pelvis_height(clip.persons[0].scale)
        assert np.median(joints[frames, 0, 1]) <= 0.85 * standing
        travel = np.linalg.norm(joints[frames[-1], 0, [0, 2]] - joints[frames[0], 0, [0, 2]])
        assert 0.3 <= travel / ((frames[-1] - frames[0]) / FPS) <= 1.0
        forward = facing_direction(joints)[frames]
        chest_ahead = np.sum((joints[frames, CHEST] - joints[frames, 0]) * forward, -1)
        assert np.median(chest_ahead) > 0.07, "the torso bends forward"
        hands_up = joints[frames][:, WRISTS, 1] - joints[frames, :1, 1]
        assert np.median(hands_up) > 0.05, "the hands are held up in front, above the pelvis"


def test_a_limp_shortens_the_stance_on_the_named_leg():
    for seed in SEEDS:
        clip, joints = generate("limp", seed)
        sore = phrasing_side(clip.facts["leg"])
        down = (foot_heights(joints) < motion_goals.GROUND).sum(0)
        assert down[sore] < 0.88 * down[1 - sore], (clip.facts, down)
        assert motion_goals.stance_asymmetry(joints, FPS) >= 0.12
    _, walking = generate("walk", 0)
    assert motion_goals.stance_asymmetry(walking, FPS) < 0.06, "an even walk is not a limp"


def phrasing_side(word):
    return ("left", "right").index(word)


def test_skipping_leaves_the_floor_after_every_step_while_travelling():
    for seed in SEEDS:
        clip, joints = generate("skip", seed)
        airs = flights(joints)
        assert len(airs) == clip.facts["skips"], "one flight per step-hop"
        # The hop is off the foot that stepped: the lower foot in each flight alternates, first foot first.
        lower = [int(np.argmin(foot_heights(joints)[a:b].mean(0))) for a, b in airs]
        first = phrasing_side(clip.facts["first"])
        assert lower == [(first + k) % 2 for k in range(len(airs))]
        for a, b in airs:
            speed = np.linalg.norm(joints[b, 0, [0, 2]] - joints[a - 1, 0, [0, 2]]) * FPS / (b - a + 1)
            assert speed > 0.8, "skipping travels forward through the flights"


def test_hops_are_counted_on_the_named_leg_with_the_other_foot_held_up():
    for seed in SEEDS:
        clip, joints = generate("hop", seed)
        reps, leg = clip.facts["reps"], phrasing_side(clip.facts["leg"])
        airs = flights(joints)
        assert len(airs) == reps
        heights = foot_heights(joints)
        hopping = slice(airs[0][0] - FPS // 4, airs[-1][1] + FPS // 4)
        assert heights[hopping, 1 - leg].min() > motion_goals.RAISED, "the raised foot never touches down"
        assert heights[hopping, leg].min() < 0.04, "the named foot lands between hops"
        pelvis = joints[:, 0, 1]
        rising = pelvis > np.median(pelvis[hopping]) + 0.03
        assert np.sum(rising[1:] & ~rising[:-1]) == reps, "the pelvis rises and falls once per hop"
        assert motion_goals.one_leg_hops(joints, FPS) == reps
    _, jumping = generate("jump", 1)
    assert motion_goals.one_leg_hops(jumping, FPS) == 0, "a two-footed jump is no hop"


def test_dancing_moves_in_place_to_the_beat():
    styles = set()
    for seed in range(10):
        clip, joints = generate("dance", seed)
        styles.add(clip.facts["style"])
        assert 1.6 <= clip.facts["tempo"] <= 2.4
        assert np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]) < 0.15, "ends where it started"
        assert motion_goals.motion_in_place(joints, FPS) >= 0.25
        # The pelvis bobs on the beat: its height's strongest frequency is the tempo.
        height = joints[:, 0, 1] - joints[:, 0, 1].mean()
        spectrum = np.abs(np.fft.rfft(height * np.hanning(len(height)), n=8 * len(height)))
        frequencies = np.fft.rfftfreq(8 * len(height), 1 / FPS)
        frequency = frequencies[np.argmax(np.where(frequencies > 1.0, spectrum, 0.0))]  # above the dip into it
        assert abs(frequency - clip.facts["tempo"]) < 0.2 * clip.facts["tempo"], (clip.facts, frequency)
        if clip.facts["style"] in ("side step", "step touch"):
            side = foot_heights(joints)[:, 0] > 0.06
            assert side.any(), "the side steps lift the feet"
    assert len(styles) >= 3


def test_turns_face_the_named_side_by_the_named_amount():
    for seed in range(10):
        clip, joints = generate("turn", seed)
        angle = np.radians(clip.facts["angle"]) * (1 if clip.facts["direction"] == "left" else -1)
        turned = heading(joints)[-1] - heading(joints)[0]
        assert abs(turned - angle) <= 0.25 * abs(angle), (clip.facts, np.degrees(turned))
        assert np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]) < 0.25, "on the spot"


# ---------------------------------------------------------------- texts
def words(text):
    return re.findall(r"[a-z0-9]+", text.lower())


@pytest.mark.parametrize("name", KINDS)
def test_texts_are_varied_and_true(name):
    texts = set()
    for seed in range(12):
        clip = SINGLE[name](np.random.default_rng(seed), FPS)
        facts = clip.facts
        for text in (clip.scene_text, clip.person_texts[0]):
            texts.add(text)
            said = set(words(text))
            side = facts.get("leg") or (facts["direction"] if name == "turn" else None)
            if side:
                assert side in said and ({"left", "right"} - {side}).isdisjoint(said), text
            if name == "hop":
                n = facts["reps"]
                assert phrasing.times(n) in text or phrasing.NUMBERS[n] in said, text
            if name == "skip" and said & set(phrasing.NUMBERS[2:]) - {"one"}:
                assert phrasing.times(facts["skips"]) in text or phrasing.NUMBERS[facts["skips"]] in said, text
            if name == "turn":
                assert {"45", "90", "135"} & said <= {str(facts["angle"])}, text
                assert ("quarter" in said or "ninety" in said) <= (facts["angle"] == 90), text
            if name == "dance":
                keyword = {
                    "side step": "side",
                    "step touch": "clap",
                    "twist": "twist",
                    "disco": "disco",
                    "fist pump": "fist",
                }[facts["style"]]
                assert keyword in text.lower(), text
            assert not {"creep", "tiptoe", "prowl", "hobble", "frolic", "boogie"} & said
    assert len(texts) >= 15, texts


# ---------------------------------------------------------------- motion check
@pytest.mark.parametrize("kind", [k for k in motion_goals.KINDS if k.corpus_kind in KINDS], ids=lambda k: k.name)
def test_the_corpus_meets_each_motion_goal(kind):
    median = motion_goals.corpus_median(kind, FPS, clips=8)
    assert kind.goal(median, median), (kind.name, median)


def test_the_gait_quantities_tell_other_kinds_apart():
    walk, stand, run = (generate(name, 0)[1] for name in ("walk", "stand", "run"))
    assert motion_goals.crouch_ratio(walk, FPS) > 0.9 and motion_goals.crouch_ratio(stand, FPS) > 0.9
    assert motion_goals.flight_share(walk, FPS) == 0 and motion_goals.flight_share(run, FPS) > 0
    assert motion_goals.motion_in_place(walk, FPS) == 0 and motion_goals.motion_in_place(stand, FPS) < 0.1
    assert motion_goals.turn_amount(walk, FPS) < 20 and motion_goals.one_leg_hops(walk, FPS) == 0
