"""Partner kinds that hold on to each other (model/data/corpus/partners.py): the contacts are exact, the
bodies keep their distance, and each kind does what defines it; the motion check's corpus medians of
these kinds meet their goals."""

from functools import cache

import numpy as np
import pytest

from model.data.corpus.groups import GROUPS
from model.data.corpus.interactions import PAIRS
from model.evaluation.motion_goals import KINDS, corpus_median
from model.skeleton import JOINT_INDEX, facing_direction

FPS = 20
SEEDS = range(4)
TOUCH = 0.05
WRIST = {"left": JOINT_INDEX["left_wrist"], "right": JOINT_INDEX["right_wrist"]}
SHOULDERS = [JOINT_INDEX["left_shoulder"], JOINT_INDEX["right_shoulder"]]
CHEST = JOINT_INDEX["spine3"]
PARTNER_KINDS = (
    "help_up",
    "dance_hand_in_hand",
    "carry_together",
    "pass_object",
    "wrestle",
    "lead_by_hand",
    "ring_dance",
)


@cache
def generate(name, seed):
    clip = {**PAIRS, **GROUPS}[name](np.random.default_rng(seed), FPS)
    return clip, [person.joints() for person in clip.persons]


def gap(a, b):
    return np.linalg.norm(a - b, axis=-1)


def pelvis_gap(joints, a, b):
    return gap(joints[a][:, 0, [0, 2]], joints[b][:, 0, [0, 2]])


def held_pairs(hands):
    """(side of the first, side of the second) of each pair of held hands, from the per-person facts."""
    if hands[0] == "both" and hands[1] == "both":
        return [("left", "right"), ("right", "left")]
    return [(hands[0], hands[1])]


@pytest.mark.parametrize("seed", SEEDS)
def test_help_up_takes_a_hand_and_rises_from_the_floor(seed):
    clip, joints = generate("help_up", seed)
    f = clip.facts
    helper, sitter = (f["roles"].index(r) for r in ("helper", "sitter"))
    start, end = f["contact"]
    pull, up = f["rise"]
    for a, b in held_pairs([f["hands"][helper], f["hands"][sitter]]):
        held = gap(joints[helper][:, WRIST[a]], joints[sitter][:, WRIST[b]])
        assert (held[start:end] < TOUCH).all(), held[start:end].max()
    height = joints[sitter][:, 0, 1]
    assert height[:pull].max() < 0.3 and height[-1] > 0.8, "from sitting on the floor to standing"
    assert (joints[helper][start:end, 0, 1] > 0.7).all(), "the helper stays on their feet"
    assert pelvis_gap(joints, helper, sitter).min() > 0.45


@pytest.mark.parametrize("seed", SEEDS)
def test_dancers_hold_the_named_hands_face_to_face(seed):
    clip, joints = generate("dance_hand_in_hand", seed)
    f = clip.facts
    start, end = f["contact"]
    for a, b in held_pairs(f["hands"]):
        assert (gap(joints[0][start:end, WRIST[a]], joints[1][start:end, WRIST[b]]) < TOUCH).all()
    distance = pelvis_gap(joints, 0, 1)[start:end]
    assert 0.45 < distance.min() and distance.max() < 0.8
    facing = np.sum(facing_direction(joints[0][start:end]) * facing_direction(joints[1][start:end]), -1)
    assert (facing < -0.8).all(), "face to face"
    moved = gap(joints[0][start:end, 0, [0, 2]], joints[0][start, 0, [0, 2]]).max()
    assert moved > (0.04 if f["move"] == "sway" else 0.15)


@pytest.mark.parametrize("seed", SEEDS)
def test_carriers_hold_the_ends_at_waist_height_and_walk_the_same_way(seed):
    clip, joints = generate("carry_together", seed)
    back = clip.facts["backward"].index(True)
    front = 1 - back
    distance = pelvis_gap(joints, 0, 1)
    assert 1.3 < distance.min() and distance.max() < 2.1 and np.ptp(distance) < 0.1, "a rigid object between them"
    for k in (0, 1):
        wrists = joints[k][:, list(WRIST.values())]
        above = wrists[..., 1] - joints[k][:, :1, 1]
        assert (above > -0.05).all() and (above < 0.3).all(), "hands at waist height"
        assert (gap(wrists[:, 0], wrists[:, 1]) < 0.5).all(), "both hands on one end"
    travel = [joints[k][-1, 0, [0, 2]] - joints[k][0, 0, [0, 2]] for k in (0, 1)]
    assert np.linalg.norm(travel[0]) > 1.0 and np.dot(travel[0], travel[1]) > 0.9 * np.dot(travel[0], travel[0])
    # The backward walker faces against the way they go, the other along it.
    assert np.dot(facing_direction(joints[back][0])[[0, 2]], travel[back]) < 0
    assert np.dot(facing_direction(joints[front][0])[[0, 2]], travel[front]) > 0


@pytest.mark.parametrize("seed", SEEDS)
def test_the_receiver_catches_with_both_hands_up(seed):
    clip, joints = generate("pass_object", seed)
    f = clip.facts
    giver, receiver = (f["roles"].index(r) for r in ("giver", "receiver"))
    release, catch = f["contact"]
    hands = joints[receiver][catch, list(WRIST.values())]
    assert (hands[:, 1] > joints[receiver][catch, CHEST, 1]).all(), "hands up at the catch"
    before = joints[receiver][release - FPS // 2, list(WRIST.values()), 1]
    assert (before < joints[receiver][catch, CHEST, 1] - 0.2).all(), "and down before the throw"
    assert gap(hands[0], hands[1]) < 0.2
    throwing = joints[giver][:, WRIST[f["hands"][giver]]]
    assert np.ptp(throwing[release - FPS : release + 1, 1]) > 0.2, "the throwing arm swings"
    assert pelvis_gap(joints, 0, 1).min() > 1.4


@pytest.mark.parametrize("seed", SEEDS)
def test_wrestlers_grip_the_shoulders_at_close_range(seed):
    clip, joints = generate("wrestle", seed)
    start, end = clip.facts["contact"]
    span = slice(start + FPS // 2, end)
    for me, partner in ((0, 1), (1, 0)):
        for side, shoulder in (("left", SHOULDERS[1]), ("right", SHOULDERS[0])):
            assert (gap(joints[me][span, WRIST[side]], joints[partner][span, shoulder]) < TOUCH).all()
    distance = pelvis_gap(joints, 0, 1)[span]
    assert 0.5 < distance.min() and distance.max() < 0.8
    rel = joints[0][:, 0] - joints[1][:, 0]
    angle = np.unwrap(np.arctan2(rel[:, 0], rel[:, 2]))
    assert (angle[end] - angle[start]) * (1 if clip.facts["direction"] == "counterclockwise" else -1) > 0.5


@pytest.mark.parametrize("seed", SEEDS)
def test_the_leader_walks_ahead_holding_the_followers_hand(seed):
    clip, joints = generate("lead_by_hand", seed)
    f = clip.facts
    leader, follower = (f["roles"].index(r) for r in ("leader", "follower"))
    held = gap(joints[leader][:, WRIST[f["hands"][leader]]], joints[follower][:, WRIST[f["hands"][follower]]])
    assert (held < TOUCH).all()
    moving = np.flatnonzero(gap(np.diff(joints[follower][:, 0, [0, 2]], axis=0), 0) * FPS > 0.5)
    forward = facing_direction(joints[follower][moving])
    ahead = np.sum((joints[leader][moving, 0] - joints[follower][moving, 0]) * forward, -1)
    assert len(moving) > FPS and (ahead > 0.4).all()
    travel = [joints[k][-1, 0, [0, 2]] - joints[k][0, 0, [0, 2]] for k in (leader, follower)]
    assert np.dot(travel[0], travel[1]) > 0.8 * np.linalg.norm(travel[0]) * np.linalg.norm(travel[1])
    # The leader's hand is held back (behind the chest), the follower's forward.
    chest = [in_front(joints[k], WRIST[f["hands"][k]]) for k in (leader, follower)]
    assert np.median(chest[0]) < 0 < np.median(chest[1])


def in_front(joints, joint):
    """How far a joint is in front of the person's chest along their facing, per frame."""
    return np.sum((joints[:, joint] - joints[:, CHEST]) * facing_direction(joints), -1)


@pytest.mark.parametrize("seed", SEEDS)
def test_the_ring_holds_hands_all_round_and_goes_the_named_way(seed):
    clip, joints = generate("ring_dance", seed)
    n = len(joints)
    start = FPS  # the hands are joined within the first second
    for k in range(n):
        others = [j for i, j in enumerate(joints) if i != k]
        for side in ("left", "right"):
            closest = np.min(
                [gap(joints[k][start:, WRIST[side]][:, None], o[start:, list(WRIST.values())]).min(-1) for o in others],
                axis=0,
            )
            assert (closest < TOUCH).all(), f"person {k}'s {side} hand"
    assert min(pelvis_gap(joints, a, b).min() for a in range(n) for b in range(a + 1, n)) > 0.6
    centre = np.mean([j[:, 0] for j in joints], axis=0)
    rel = joints[0][:, 0] - centre
    angle = np.unwrap(np.arctan2(rel[:, 0], rel[:, 2]))
    assert (angle[-1] - angle[0]) * (1 if clip.facts["direction"] == "counterclockwise" else -1) > 0.5


@pytest.mark.parametrize("kind", [k for k in KINDS if k.corpus_kind in PARTNER_KINDS], ids=lambda k: k.name)
def test_the_corpus_meets_its_own_motion_goal(kind):
    assert kind.persons >= 2
    median = corpus_median(kind, FPS)
    assert kind.goal(median, median), (kind.name, median)


def test_a_motion_without_contact_misses_the_contact_goals():
    """Two people standing apart: no hands held, none on a shoulder, nobody rising."""
    clip, joints = generate("pass_object", 0)
    still = np.stack([j[:1].repeat(40, axis=0) for j in joints])
    for kind in KINDS:
        if kind.name in ("dance_hand_in_hand", "wrestle", "help_up", "lead_by_hand", "carry_together"):
            assert not kind.goal(kind.measure(still, FPS), 1.0), kind.name
