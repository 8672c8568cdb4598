"""Realism and truthfulness of the single-person motion synthesizer (model/data/corpus/rig.py, actions.py,
phrasing.py), measured on generated clips."""

import re

import numpy as np
import pytest

from model.data.corpus import actions, phrasing, rig
from model.data.corpus.actions import SINGLE
from model.skeleton import (
    BONES,
    JOINT_INDEX,
    bone_lengths,
    facing_direction,
    rest_offsets,
    standing_pelvis_height,
)

FPS = 20
SEEDS = (0, 1, 2)
LOW, SLIDE = 0.05, 0.5  # skating: a foot joint below 5 cm moving faster than 0.5 m/s
ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])
TOES = (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])
FOOT = ANKLES + TOES
WRISTS = (JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"])


def generate(name, seed):
    clip = SINGLE[name](np.random.default_rng(seed), FPS)
    return clip, clip.persons[0].joints()


def horizontal_speed(points):
    """(T-1,) speed in m/s of xz positions (T, 2|3) between consecutive frames."""
    xz = points[..., [0, -1]] if points.shape[-1] == 3 else points
    return np.linalg.norm(np.diff(xz, axis=0), axis=-1) * FPS


def skating_ratio(joints):
    """Skating frames over stance frames, all foot joints: stance = below 5 cm in both frames of a pair."""
    low = (joints[1:, FOOT, 1] < LOW) & (joints[:-1, FOOT, 1] < LOW)
    speed = np.linalg.norm(np.diff(joints[:, FOOT][..., [0, 2]], axis=0), axis=-1) * FPS
    return np.sum(low & (speed > SLIDE)) / max(np.sum(low), 1)


def airborne(joints, scale):
    """(T, 2) a foot is off the floor when its toe joint is above 5 cm and its heel is up too (ankle more
    than 2 cm above its flat-foot height)."""
    toe_up = joints[:, TOES, 1] > LOW
    heel_up = joints[:, ANKLES, 1] > rig.ANKLE_HEIGHT * scale + 0.02
    return toe_up & heel_up


def cruise(joints):
    """Frames where the pelvis (averaged over one second) moves at >= 90% of its top speed."""
    speed = horizontal_speed(joints[:, 0])
    smooth = np.convolve(speed, np.ones(FPS) / FPS, mode="same")
    return np.flatnonzero(smooth >= 0.9 * smooth.max())


def cruise_speed(joints):
    frames = cruise(joints)
    distance = np.linalg.norm(joints[frames[-1], 0, [0, 2]] - joints[frames[0], 0, [0, 2]])
    return distance / ((frames[-1] - frames[0]) / FPS)


def steps_per_second(joints, scale, frames):
    """Touch-downs of either foot per second, from the first to the last touch-down inside `frames`."""
    down = ~airborne(joints, scale)
    touch = [f for f in frames[1:] for side in (0, 1) if down[f, side] and not down[f - 1, side]]
    touch = np.sort(touch)
    return (len(touch) - 1) / ((touch[-1] - touch[0]) / FPS)


# ---------------------------------------------------------------- every registry entry
@pytest.mark.parametrize("name", sorted(SINGLE))
def test_every_action_is_valid_human_motion(name):
    for seed in SEEDS:
        clip, joints = generate(name, seed)
        person = clip.persons[0]
        assert clip.fps == FPS and clip.kind == name and len(clip.persons) == 1
        assert 2 * FPS <= person.frames <= 10 * FPS
        assert clip.scene_text and clip.person_texts[0] and clip.scene_text != clip.person_texts[0]
        assert 0.9 <= person.scale <= 1.1
        rotations = person.rotations
        assert np.allclose(rotations @ np.swapaxes(rotations, -1, -2), np.eye(3), atol=1e-9)
        assert np.allclose(np.linalg.det(rotations), 1.0)
        # Forward kinematics keeps every bone at its rest length.
        rest = np.linalg.norm(rest_offsets(person.scale)[[c for _, c in BONES]], axis=-1)
        assert np.abs(bone_lengths(joints) - rest).max() < 1e-9
        assert joints[..., 1].min() > -0.02, "a joint goes through the floor"
        assert skating_ratio(joints) < 0.05, f"{name} seed {seed}: feet slide"
        # No teleporting joints: nothing moves faster than a sprinter's swinging foot.
        assert np.linalg.norm(np.diff(joints, axis=0), axis=-1).max() * FPS < 12.0


@pytest.mark.parametrize("name", ["walk", "jump", "wave", "sequence"])
def test_a_seed_determines_the_clip(name):
    a, b = (SINGLE[name](np.random.default_rng(7), FPS) for _ in range(2))
    assert a.scene_text == b.scene_text and a.person_texts == b.person_texts and a.facts == b.facts
    assert np.array_equal(a.persons[0].rotations, b.persons[0].rotations)
    assert np.array_equal(a.persons[0].root, b.persons[0].root)
    c = SINGLE[name](np.random.default_rng(8), FPS)
    assert not np.array_equal(a.persons[0].root[:, [0, 2]], c.persons[0].root[:, [0, 2]])


# ---------------------------------------------------------------- gaits
@pytest.mark.parametrize("seed", range(5))
def test_walking_speed_cadence_and_arm_swing(seed):
    clip, joints = generate("walk", seed)
    scale = clip.persons[0].scale
    frames = cruise(joints)
    assert 0.9 <= cruise_speed(joints) <= 1.7
    assert 1.6 <= steps_per_second(joints, scale, frames) <= 2.2
    assert not airborne(joints, scale).all(-1).any(), "a walk never leaves the floor with both feet"
    # Arms swing opposite to the legs: wrist forward offset against the same side's ankle forward offset.
    forward = facing_direction(joints)[frames]
    for wrist, ankle in zip(WRISTS, ANKLES):
        arm = np.sum((joints[frames, wrist] - joints[frames, 0]) * forward, -1)
        leg = np.sum((joints[frames, ankle] - joints[frames, 0]) * forward, -1)
        assert np.corrcoef(arm, leg)[0, 1] < -0.5


@pytest.mark.parametrize("name", ["run", "jog"])
def test_running_has_a_flight_phase(name):
    for seed in SEEDS:
        clip, joints = generate(name, seed)
        scale = clip.persons[0].scale
        frames = cruise(joints)
        flight = airborne(joints, scale)[frames].all(-1).mean()
        assert 0.1 <= flight <= 0.45, f"{name}: both feet off the floor {flight:.0%} of the stride"
        speed = cruise_speed(joints)
        assert (2.5 <= speed <= 4.5) if name == "run" else (1.8 <= speed <= 2.7)
        assert 2.3 <= steps_per_second(joints, scale, frames) <= 3.4


@pytest.mark.parametrize("name", ["jump", "jump_forward"])
def test_jumps_rise_and_leave_the_floor(name):
    for seed in SEEDS:
        clip, joints = generate(name, seed)
        scale = clip.persons[0].scale
        rise = joints[:, 0, 1].max() - standing_pelvis_height(scale)
        assert 0.15 <= rise <= 0.5
        in_air = airborne(joints, scale).all(-1)
        onsets = np.sum(in_air[1:] & ~in_air[:-1])
        assert onsets == clip.facts["reps"], "one flight per jump"
        travel = np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]])
        expected = clip.facts["reps"] * clip.facts["distance"] * scale
        assert abs(travel - expected) < 0.1


def test_squats_and_crouches_go_down_and_back_up():
    for seed in SEEDS:
        clip, joints = generate("squat", seed)
        pelvis = joints[:, 0, 1] - standing_pelvis_height(clip.persons[0].scale)
        low = pelvis < -0.2
        assert np.sum(low[1:] & ~low[:-1]) == clip.facts["reps"]
        assert pelvis[-1] > -0.03
        clip, joints = generate("crouch", seed)
        pelvis = joints[:, 0, 1] - standing_pelvis_height(clip.persons[0].scale)
        assert pelvis.min() < -0.3
        assert (pelvis[-1] > -0.03) == clip.facts["stand_up"]


def test_turns_and_circles_end_facing_the_right_way():
    def heading(joints, frame):
        d = facing_direction(joints[frame])
        return np.arctan2(d[0], d[2])

    for seed in SEEDS:
        for name in ("turn_around", "spin", "walk_turn"):
            clip, joints = generate(name, seed)
            side = clip.facts.get("turn", clip.facts.get("direction"))
            angle = np.radians(clip.facts["angle"]) * (1 if side == "left" else -1)
            turned = heading(joints, -1) - heading(joints, 0)
            assert abs(np.angle(np.exp(1j * (turned - angle)))) < 0.35, name
        clip, joints = generate("walk_circle", seed)
        turning = np.angle(np.exp(1j * np.diff([heading(joints, f) for f in range(len(joints))])))
        assert np.sign(turning.sum()) == (1 if clip.facts["circle"] == "counterclockwise" else -1)


def test_gestures_move_the_named_hand():
    for seed in range(6):
        for name in ("wave", "raise_hands", "punch"):
            clip, joints = generate(name, seed)
            if name == "punch":  # how far the fist gets ahead of the chest
                ahead = joints[:, WRISTS] - joints[:, [JOINT_INDEX["spine3"]]]
                active = np.sum(ahead * facing_direction(joints)[:, None], -1).max(0) - 0.3
            else:  # how high the hand rises
                active = joints[:, WRISTS, 1].max(0) - joints[0, WRISTS, 1] - 0.15
            hand = clip.facts["hand"]
            for side in (0, 1):
                assert (active[side] > 0.1) == (hand in (rig.SIDES[side], "both")), (name, hand, active)
        clip, joints = generate("kick", seed)
        kicking = rig.SIDES.index(clip.facts["foot"])
        height = joints[:, ANKLES, 1].max(0)
        assert height[kicking] > 0.35 and height[1 - kicking] < 0.2


def test_claps_are_counted_by_the_hands_meeting():
    for seed in SEEDS:
        clip, joints = generate("clap", seed)
        gap = np.linalg.norm(joints[:, WRISTS[0]] - joints[:, WRISTS[1]], axis=-1)
        touching = gap < 0.08
        assert np.sum(touching[1:] & ~touching[:-1]) == clip.facts["reps"]


# ---------------------------------------------------------------- rig contract for the scene generators
def test_reach_puts_the_wrist_exactly_on_a_world_target():
    traits = rig.Traits()
    body = rig.stand(rig.Stance.neutral(np.zeros(2), 0.0, traits), 30, FPS, traits)
    body.yaw[:] = 0.0
    target = np.array([-0.15, 1.2, 0.33])  # ahead of the right shoulder, within reach
    body.wrist_world[:, rig.RIGHT] = target
    body.reach[:, rig.RIGHT] = 1.0
    joints = body.person().joints()
    assert np.abs(joints[:, WRISTS[rig.RIGHT]] - target).max() < 1e-9
    elbow = joints[:, JOINT_INDEX["right_elbow"]]
    assert (elbow[:, 1] < joints[:, JOINT_INDEX["right_shoulder"], 1]).all(), "elbow points down, not up"


@pytest.mark.parametrize("shape", ["straight", "circle", "backward"])
def test_locomote_keeps_planted_feet_still_on_any_path(shape):
    rng = np.random.default_rng(3)
    traits = rig.Traits.sample(rng)
    t = np.arange(120) / FPS
    if shape == "circle":
        path = 1.5 * np.stack([np.sin(0.7 * t), 1 - np.cos(0.7 * t)], -1)
        facing = np.pi / 2 - 0.7 * t
    else:
        path = np.stack([np.zeros_like(t), 1.2 * t], -1)
        facing = np.full_like(t, 0.0 if shape == "straight" else np.pi)
    body = rig.locomote(path, facing, FPS, traits, phase=0.2)
    joints = body.person().joints()
    assert skating_ratio(joints) < 0.02
    planted = body.toes()[:, :, 1] < 0.04
    assert planted.any(0).all() and (~planted).any(0).all(), "each foot both steps and stands"
    # The ankles land on their targets wherever a foot is down (the IK reaches, the pelvis gives way).
    assert np.abs(joints[:, ANKLES] - body.ankle)[planted].max() < 1e-6
    assert np.abs(joints[:, 0, [0, 2]] - path).max() < 0.05


def test_idle_arms_hang_at_the_sides_with_knees_forward():
    traits = rig.Traits()
    body = rig.stand(rig.Stance.neutral(np.zeros(2), 0.0, traits), 10, FPS, traits)
    joints = body.person().joints()[0]
    for wrist, shoulder in zip(WRISTS, (JOINT_INDEX["left_shoulder"], JOINT_INDEX["right_shoulder"])):
        assert joints[shoulder, 1] - joints[wrist, 1] > 0.45  # hanging, not a T-pose
    squat = actions.squat(actions.Actor(traits, FPS, np.random.default_rng(0)), body.stance(), reps=1)
    deep = squat.person().joints()[len(squat.yaw) // 2]
    for knee, ankle in ((JOINT_INDEX["left_knee"], ANKLES[0]), (JOINT_INDEX["right_knee"], ANKLES[1])):
        assert deep[knee, 2] - deep[ankle, 2] > 0.15  # knees bend forward (+Z faces forward)


# ---------------------------------------------------------------- text true of the facts
def words(text):
    return re.findall(r"[a-z]+", text.lower())


@pytest.mark.parametrize("name", sorted(SINGLE))
def test_text_is_true_of_the_facts(name):
    for seed in range(8):
        clip = SINGLE[name](np.random.default_rng(seed), FPS)
        for text in (clip.scene_text, clip.person_texts[0]):
            steps = clip.facts["steps"] if clip.facts["action"] == "sequence" else [clip.facts]
            said = words(text)
            if len(steps) == 2:
                assert "then" in said or "after" in said
            for facts in steps:
                check_words(facts, said, text, alone=len(steps) == 1)


def check_words(facts, said, text, alone):
    side = facts.get("hand") or facts.get("foot") or facts.get("turn")
    if facts["action"] in ("wave", "punch", "kick", "raise_hands") or "turn" in facts:
        if side == "both":
            assert "both" in said or "hands" in said or {"left", "right"} <= set(said), text
        else:
            assert side in said, text
            if alone and facts["action"] != "punch":
                assert {"left", "right"} - {side} - set(said) == {"left", "right"} - {side}, text
    if facts["action"] == "walk" and "circle" not in facts and "turn" not in facts:
        direction = facts["direction"]
        synonyms = {"forward": {"forward", "ahead"}, "backward": {"backward", "backwards", "reverse"}}
        assert synonyms.get(direction, {direction}) & set(said), text
    if "circle" in facts:
        assert facts["circle"] in said, text
    if facts["action"] == "spin":
        clock = {"left": "counterclockwise", "right": "clockwise"}[facts["direction"]]
        assert facts["direction"] in said or clock in said, text
    if "reps" in facts and facts["action"] in ("jump", "squat", "clap"):
        n = facts["reps"]
        assert phrasing.times(n) in text or phrasing.NUMBERS[n] in said, text
    if alone and facts["action"] == "stand" and not facts["look_around"]:
        assert "look" not in text and "glance" not in text


def test_phrasing_helpers():
    rng = np.random.default_rng(0)
    assert phrasing.times(1) == "once" and phrasing.times(2) == "twice" and phrasing.times(3) == "three times"
    assert phrasing.counted(1, "punch") == "one punch" and phrasing.counted(4, "punch") == "four punches"
    man = phrasing.Subject("a man", "his", "him", "himself")
    assert phrasing.hand_words("left", man) == "his left hand"
    assert phrasing.hand_words("both", man) == "both hands"
    assert phrasing.describe({"action": "wave", "hand": "left", "reps": 2}, man, rng).startswith("A man ")
    assert man.definite() == "the man"
    adults = {phrasing.pick_subject(rng, 1.0).noun for _ in range(200)}
    assert adults.isdisjoint(s.noun for s in phrasing.CHILDREN)
    assert phrasing.sentence(man, "claps  twice") == "A man claps twice."


PHRASED = [
    {"action": "walk", "direction": "forward", "pace": "normal"},
    {"action": "walk", "direction": "backward", "pace": "slow"},
    {"action": "walk", "direction": "left", "pace": "normal"},
    {"action": "walk", "direction": "forward", "turn": "right"},
    {"action": "walk", "direction": "forward", "circle": "clockwise"},
    {"action": "jog"},
    {"action": "run", "speed": 3.0},
    {"action": "jump", "direction": "in_place", "reps": 2},
    {"action": "jump", "direction": "forward", "reps": 1},
    {"action": "squat", "reps": 3},
    {"action": "crouch", "stand_up": True},
    {"action": "crouch", "stand_up": False},
    {"action": "wave", "hand": "left", "reps": 2},
    {"action": "wave", "hand": "both", "reps": 3},
    {"action": "clap", "reps": 4},
    {"action": "punch", "hand": "right", "reps": 2},
    {"action": "punch", "hand": "both", "reps": 4},
    {"action": "kick", "foot": "left", "reps": 1},
    {"action": "raise_hands", "hand": "left"},
    {"action": "raise_hands", "hand": "both"},
    {"action": "bow", "angle": 0.4},
    {"action": "bow", "angle": 0.7},
    {"action": "bow", "angle": 1.0},
    {"action": "turn", "direction": "left"},
    {"action": "spin", "direction": "right", "turns": 2},
    {"action": "stretch", "style": "overhead"},
    {"action": "stretch", "style": "side", "first": "left"},
    {"action": "stretch", "style": "arms_out"},
    {"action": "stand", "look_around": True},
    {"action": "stand", "look_around": False},
]


@pytest.mark.parametrize("facts", PHRASED, ids=lambda f: "-".join(str(v) for v in f.values()))
def test_at_least_five_phrasings_per_action(facts):
    rng = np.random.default_rng(0)
    woman = phrasing.Subject("a woman", "her", "her", "herself")
    assert len({phrasing.predicate(facts, woman, rng) for _ in range(100)}) >= 5
