"""Two-person interactions and groups (model/data/corpus/interactions.py, groups.py, scene_text.py): valid
human motion for every person, contacts that really meet, and text that is true of the facts."""

import re
from functools import cache

import numpy as np
import pytest

from model.data.corpus import phrasing
from model.data.corpus.groups import GROUPS
from model.data.corpus.interactions import MIRRORED, PAIRS
from model.data.corpus.scene_text import describe
from model.evaluation.metrics import PROXIMITY, foot_skating_ratio
from model.skeleton import BONES, JOINT_INDEX, bone_lengths, facing_direction, rest_offsets

FPS = 20
SEEDS = (0, 1, 2)
CONTACT_SEEDS = range(6)
SCENES = {**PAIRS, **GROUPS}
WRIST = {"left": JOINT_INDEX["left_wrist"], "right": JOINT_INDEX["right_wrist"]}
SHOULDER = {"left": JOINT_INDEX["left_shoulder"], "right": JOINT_INDEX["right_shoulder"]}
CHEST, HEAD = JOINT_INDEX["spine3"], JOINT_INDEX["head"]
TOUCH = 0.05  # wrists closer than this are touching


@cache
def generate(name, seed):
    clip = SCENES[name](np.random.default_rng(seed), FPS)
    return clip, [person.joints() for person in clip.persons]


def horizontal(v):
    return np.linalg.norm(np.asarray(v)[..., [0, 2]], axis=-1)


def in_frame_of(joints, points):
    """points (T, 3) in the chest frame of a person (T, 22, 3): [left, up, forward] relative to spine3."""
    forward = facing_direction(joints)
    left = np.cross([0.0, 1.0, 0.0], forward)
    rel = points - joints[:, CHEST]
    return np.stack([np.sum(rel * left, -1), rel[:, 1], np.sum(rel * forward, -1)], -1)


def side_words(text):
    return set(re.findall(r"\b(left|right)\b", text.lower()))


# ---------------------------------------------------------------- every registry entry
@pytest.mark.parametrize("name", sorted(SCENES))
def test_every_entry_is_valid_motion_of_the_right_people(name):
    for seed in SEEDS:
        clip, joints = generate(name, seed)
        n = len(clip.persons)
        assert n == 2 if name in PAIRS else 3 <= n <= 4
        assert clip.kind == name and clip.fps == FPS
        assert len(clip.person_texts) == n == len(clip.facts["roles"])
        assert clip.scene_text and all(clip.person_texts) and clip.scene_text not in clip.person_texts
        assert 2 * FPS <= clip.persons[0].frames <= 10 * FPS
        for person, j in zip(clip.persons, joints):
            assert 0.9 <= person.scale <= 1.1
            rest = np.linalg.norm(rest_offsets(person.scale)[[c for _, c in BONES]], axis=-1)
            assert np.abs(bone_lengths(j) - rest).max() < 1e-9
            assert j[..., 1].min() > -0.02, "a joint goes through the floor"
            assert foot_skating_ratio([j], FPS) < 0.05, f"{name} seed {seed}: feet slide"
            assert np.linalg.norm(np.diff(j, axis=0), axis=-1).max() * FPS < 12.0, "a joint teleports"
        closest = min(horizontal(joints[a][:, 0] - joints[b][:, 0]).min() for a in range(n) for b in range(a + 1, n))
        assert closest > (0.25 if name == "hug" else PROXIMITY), f"{name} seed {seed}: bodies overlap"
    assert len({generate(name, s)[0].persons[0].scale for s in SEEDS}) == len(SEEDS), "sizes vary"


def test_groups_have_three_or_four_people():
    counts = [len(generate("stand_in_circle", seed)[0].persons) for seed in range(8)]
    assert set(counts) == {3, 4}


@pytest.mark.parametrize("name", ["shake_hands", "chase", "walk_in_line"])
def test_a_seed_determines_the_clip(name):
    a, b = (SCENES[name](np.random.default_rng(5), FPS) for _ in range(2))
    assert a.scene_text == b.scene_text and a.person_texts == b.person_texts and a.facts == b.facts
    for p, q in zip(a.persons, b.persons):
        assert np.array_equal(p.rotations, q.rotations) and np.array_equal(p.root, q.root)
    c = SCENES[name](np.random.default_rng(6), FPS)
    assert not np.array_equal(a.persons[0].root[:, [0, 2]], c.persons[0].root[:, [0, 2]])


def test_placement_and_timing_vary():
    starts = [generate("shake_hands", s)[1][0][0, 0, [0, 2]] for s in SEEDS]
    headings = [facing_direction(generate("shake_hands", s)[1][0][0]) for s in SEEDS]
    assert min(np.linalg.norm(a - b) for a, b in zip(starts, starts[1:])) > 0.1
    assert min(np.linalg.norm(a - b) for a, b in zip(headings, headings[1:])) > 0.1
    assert len({generate("shake_hands", s)[0].persons[0].frames for s in SEEDS}) > 1


# ---------------------------------------------------------------- contacts
def wrist_distance(joints, a_side, b_side):
    return np.linalg.norm(joints[0][:, WRIST[a_side]] - joints[1][:, WRIST[b_side]], axis=-1)


@pytest.mark.parametrize("seed", CONTACT_SEEDS)
def test_handshake_grips_with_the_named_hand(seed):
    clip, joints = generate("shake_hands", seed)
    hand, other = clip.facts["hand"], {"left": "right", "right": "left"}[clip.facts["hand"]]
    gap = wrist_distance(joints, hand, hand)
    assert gap.min() < TOUCH and np.sum(gap < TOUCH) >= FPS // 2  # held for half a second at least
    assert wrist_distance(joints, other, other).min() > 0.2  # the other hands stay apart
    start, end = clip.facts["contact"]
    assert (gap[start:end] < TOUCH).mean() > 0.9
    # The grip pumps up and down.
    assert np.ptp(joints[0][start:end, WRIST[hand], 1]) > 0.03


@pytest.mark.parametrize("seed", CONTACT_SEEDS)
def test_high_five_hands_meet_above_the_shoulders(seed):
    clip, joints = generate("high_five", seed)
    hand = clip.facts["hand"]
    pairs = [("left", "right"), ("right", "left")] if hand == "both" else [(hand, hand)]
    for a, b in pairs:
        gap = wrist_distance(joints, a, b)
        touch = gap < TOUCH
        assert touch.sum() >= 2, f"{a}-{b}: {gap.min():.3f}"
        frame = int(np.argmin(gap))
        shoulders = (joints[0][frame, SHOULDER[a], 1] + joints[1][frame, SHOULDER[b], 1]) / 2
        assert joints[0][frame, WRIST[a], 1] > shoulders + 0.1
    if hand != "both":
        other = {"left": "right", "right": "left"}[hand]
        assert joints[0][:, WRIST[other], 1].max() < joints[0][:, SHOULDER[other], 1].min()


@pytest.mark.parametrize("seed", CONTACT_SEEDS)
def test_hug_wraps_the_arms_behind_the_partner(seed):
    clip, joints = generate("hug", seed)
    start, end = clip.facts["contact"]
    span = slice(start, end)
    chest_gap = horizontal(joints[0][span, CHEST] - joints[1][span, CHEST])
    assert 0.18 < chest_gap.min() and chest_gap.max() < 0.38
    for me, partner in ((0, 1), (1, 0)):
        for side in ("left", "right"):
            local = in_frame_of(joints[partner][span], joints[me][span, WRIST[side]])
            assert (local[:, 2] < -0.05).all(), "wrists behind the partner's back"
            assert (np.abs(local[:, 0]) < 0.2).all() and (np.abs(local[:, 1]) < 0.3).all()


@pytest.mark.parametrize("seed", CONTACT_SEEDS)
def test_push_reaches_the_chest_and_the_other_staggers_back(seed):
    clip, joints = generate("push", seed)
    roles = clip.facts["roles"]
    pusher, pushed = joints[roles.index("pusher")], joints[roles.index("pushed")]
    contact = clip.facts["contact"][0]
    for side in ("left", "right"):
        local = in_frame_of(pushed[contact : contact + 1], pusher[contact : contact + 1, WRIST[side]])[0]
        assert 0.05 < local[2] < 0.2 and abs(local[0]) < 0.15 and abs(local[1]) < 0.15, local
    away = pushed[0, 0] - pusher[0, 0]
    away = away / horizontal(away)
    moved = np.sum((pushed[-1, 0] - pushed[contact, 0]) * away)
    assert moved > 0.4 and horizontal(pushed[contact, 0] - pushed[0, 0]) < 0.1
    toes = [JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"]]
    assert (np.sum((pushed[-1, toes] - pushed[contact, toes]) * away, -1) > 0.2).all(), "both feet step back"


@pytest.mark.parametrize("seed", CONTACT_SEEDS)
def test_punch_is_blocked_or_dodged(seed):
    clip, joints = generate("punch_and_defend", seed)
    f = clip.facts
    puncher, defender = joints[f["roles"].index("puncher")], joints[f["roles"].index("defender")]
    fist = puncher[:, WRIST[f["hand"]]]
    for hit in f["contact"]:
        before = max(hit - int(0.4 * FPS), 0)
        if f["response"] == "block":
            guard = defender[hit, list(WRIST.values())]
            assert np.linalg.norm(fist[hit] - guard.mean(0)) < 0.1, "the fist meets the raised forearms"
            assert (guard[:, 1] > defender[hit, CHEST, 1] + 0.1).all()
        else:
            assert np.linalg.norm(fist[hit] - defender[before, HEAD]) < 0.25, "aimed at the face"
            assert np.linalg.norm(fist[hit] - defender[hit, HEAD]) > 0.2, "the head got away"
            local = in_frame_of(defender[before : before + 1], defender[hit : hit + 1, HEAD])[0]
            rest = in_frame_of(defender[before : before + 1], defender[before : before + 1, HEAD])[0]
            shift = local - rest
            if f["dodge"] == "duck":
                assert shift[1] < -0.12
            else:
                assert shift[0] * (1 if f["dodge"] == "left" else -1) > 0.12, shift


@pytest.mark.parametrize("seed", CONTACT_SEEDS)
def test_hand_over_wrists_meet(seed):
    clip, joints = generate("hand_over", seed)
    f = clip.facts
    giver, receiver = (f["roles"].index(r) for r in ("giver", "receiver"))
    hands = f["hands"]
    gap = np.linalg.norm(joints[giver][:, WRIST[hands[giver]]] - joints[receiver][:, WRIST[hands[receiver]]], axis=-1)
    assert gap.min() < TOUCH and np.sum(gap < TOUCH) >= 4


# ---------------------------------------------------------------- who does what
def along(joints, leader, follower, frames):
    """How far `leader` is ahead of `follower` along the follower's facing, per frame."""
    forward = facing_direction(joints[follower][frames])
    return np.sum((joints[leader][frames, 0] - joints[follower][frames, 0]) * forward, -1)


@pytest.mark.parametrize("name", ["follow", "chase"])
def test_the_leader_is_ahead(name):
    for seed in SEEDS:
        clip, joints = generate(name, seed)
        roles = clip.facts["roles"]
        ahead, behind = (roles.index(r) for r in (("leader", "follower") if name == "follow" else ("fleer", "chaser")))
        moving = np.flatnonzero(horizontal(np.diff(joints[behind][:, 0], axis=0)) * FPS > 0.5)
        assert (along(joints, ahead, behind, moving) > 0.5).all()


def relative(joints, me, other, frames):
    """[left, forward] of `other`'s pelvis in `me`'s frame, per frame."""
    forward = facing_direction(joints[me][frames])
    left = np.cross([0.0, 1.0, 0.0], forward)
    rel = joints[other][frames, 0] - joints[me][frames, 0]
    return np.stack([np.sum(rel * left, -1), np.sum(rel * forward, -1)], -1)


def test_places_are_where_the_text_says():
    for seed in SEEDS:
        clip, joints = generate("walk_side_by_side", seed)
        frames = np.arange(0, clip.persons[0].frames, 5)
        for me, side in enumerate(clip.facts["partner_side"]):
            lateral = relative(joints, me, 1 - me, frames)[:, 0]
            assert (lateral * (1 if side == "left" else -1) > 0.3).all()
        clip, joints = generate("walk_together", seed)
        frames = np.arange(0, clip.persons[0].frames, 5)
        for me, place in enumerate(clip.facts["places"]):
            others = [relative(joints, me, k, frames) for k in range(len(joints)) if k != me]
            if place in ("left", "right"):  # everybody else on the other side
                sign = -1 if place == "left" else 1
                assert all((o[:, 0] * sign > 0.3).all() for o in others), place
            elif place != "middle":  # two rows: front/back, left/right
                row, side = place.split()
                partner = [o for o in others if abs(o[:, 1]).mean() < 0.4]  # the one in the same row
                assert len(partner) == 1 and (partner[0][:, 0] * (-1 if side == "left" else 1) > 0.3).all()
                assert all((o[:, 1] * (-1 if row == "front" else 1) > 0.3).all() for o in others if o is not partner[0])
        clip, joints = generate("walk_in_line", seed)
        frames = np.arange(0, clip.persons[0].frames, 5)
        for me, place in enumerate(clip.facts["places"]):
            ahead = [relative(joints, me, k, frames)[:, 1] for k in range(len(joints)) if k != me]
            if place == "front":
                assert all((a < -0.5).all() for a in ahead)
            elif place == "back":
                assert all((a > 0.5).all() for a in ahead)


def test_circling_goes_the_named_way():
    for seed in range(4):
        clip, joints = generate("circle_each_other", seed)
        rel = joints[0][:, 0] - joints[1][:, 0]
        angle = np.unwrap(np.arctan2(rel[:, 0], rel[:, 2]))  # increasing: counterclockwise seen from above
        sign = 1 if clip.facts["direction"] == "counterclockwise" else -1
        assert (angle[-1] - angle[0]) * sign > 1.0


def test_mirror_raises_the_opposite_arm():
    for seed in range(6):
        clip, joints = generate("mirror_each_other", seed)
        moves = clip.facts["moves"]
        leader = clip.facts["roles"].index("leader")
        assert moves[1 - leader] == [MIRRORED[m] for m in moves[leader]]
        for j, own in zip(joints, moves):
            for side in ("left", "right"):
                overhead = any(f"{side} arm overhead" in m or "both arms overhead" in m for m in own)
                assert (j[:, WRIST[side], 1] > j[:, HEAD, 1]).any() == overhead, (side, own)


# ---------------------------------------------------------------- text
ROLE_WORDS = {
    ("follow", "leader"): r"ahead|leads|in front|follow",
    ("follow", "follower"): r"follow|behind",
    ("chase", "chaser"): r"chase|after|catch",
    ("chase", "fleer"): r"away|chased|flee",
    ("push", "pusher"): r"\b(pushes|shoves)\b",
    ("push", "pushed"): r"pushed|shoved|stagger|stumble",
    ("punch_and_defend", "puncher"): r"punch|swing",
    ("punch_and_defend", "defender"): r"block|dodge|duck|lean|sway|defend|avoid",
    ("hand_over", "giver"): r"hand|give|pass",
    ("hand_over", "receiver"): r"take|receive|accept",
    ("mirror_each_other", "mirror"): r"mirror|cop|imitat",
    ("stand_in_circle", "speaker"): r"talk|speak|explain",
    ("stand_in_circle", "listener"): r"listen|looking",
    ("wave_at_one", "waver"): r"wave",
    ("hug", "hugger"): r"hug|embrace|arms around",
    ("shake_hands", "greeter"): r"shake|handshake",
    ("high_five", "greeter"): r"high five|high-five",
    ("dance_facing", "dancer"): r"danc|bounce",
    ("bow_to_each_other", "bower"): r"bow",
    ("wave_at_each_other", "waver"): r"wave",
    ("help_up", "helper"): r"pull|help",
    ("help_up", "sitter"): r"sit|floor|ground",
    ("pass_object", "giver"): r"toss|lob|throw",
    ("pass_object", "receiver"): r"catch",
    ("lead_by_hand", "leader"): r"lead|ahead|pull",
    ("lead_by_hand", "follower"): r"follow|led|behind",
    ("wrestle", "wrestler"): r"wrestl|grappl|grip|grab",
    ("ring_dance", "dancer"): r"hand",
    ("dance_hand_in_hand", "dancer"): r"hand",
    ("carry_together", "carrier"): r"carr|hold",
}


def allowed_sides(name, facts, k):
    """The left/right words person k's text may use (None: the scene text), from the facts."""
    turn = {facts["turn"]} if facts.get("turn") else set()
    if name in ("shake_hands", "high_five"):
        return {facts["hand"]} - {"both"}
    if name == "hug":
        return {facts["high_arm"]} if k is not None else set()
    if name == "punch_and_defend":
        dodge = {facts["dodge"]} - {"duck", None}
        if k is None:
            return {facts["hand"]} | dodge
        return {facts["hand"]} if facts["roles"][k] == "puncher" else dodge
    if name in ("hand_over", "wave_at_each_other", "wave_at_one"):
        return set() if k is None or facts["hands"][k] is None else {facts["hands"][k]} - {"both"}
    if name == "walk_side_by_side":
        return turn | ({"left", "right"} if k is not None else set())  # checked in detail below
    if name == "walk_together":
        return turn | (set() if k is None else set(facts["places"][k].split()) & {"left", "right"})
    if name == "dance_facing":  # the fist pump is the right fist's
        return {"right"} if k is None or facts["styles"][k] == "fist pumping" else set()
    if name == "mirror_each_other":
        return {"left", "right"} if k is None else set().union(*map(side_words, facts["moves"][k]))
    if name in ("help_up", "dance_hand_in_hand", "pass_object", "lead_by_hand"):  # held hands: the partner's too
        return turn | (set(facts["hands"]) - {"both"})
    return turn


@pytest.mark.parametrize("name", sorted(SCENES))
def test_text_is_true_of_the_facts(name):
    for seed in SEEDS:
        clip, _ = generate(name, seed)
        f = clip.facts
        for draw in range(12):  # many phrasings of the same facts
            if draw:
                scene, texts = describe(name, f, np.random.default_rng([seed, draw]))
            else:
                scene, texts = clip.scene_text, clip.person_texts
            assert side_words(scene) <= allowed_sides(name, f, None), scene
            for k, text in enumerate(texts):
                assert side_words(text) <= allowed_sides(name, f, k), text
                if (name, f["roles"][k]) in ROLE_WORDS:
                    assert re.search(ROLE_WORDS[name, f["roles"][k]], text.lower()), text
                if name == "mirror_each_other" and f["roles"][k] == "leader":
                    assert side_words(text) == set().union(*map(side_words, f["moves"][k]))
                if name == "walk_side_by_side":  # "on her left": the partner is there; "staying on the left": she is
                    for partner in re.findall(r"(?:on|to) (?:his|her|their) (left|right)", text):
                        assert partner == f["partner_side"][k], text
                    for own in re.findall(r"(?:staying on|walks on) the (left|right)", text):
                        assert own != f["partner_side"][k], text
                if "reps" in f and f["reps"][k]:
                    counts = re.findall(r"\b(once|twice|\w+ times)\b", text)
                    assert all(c == phrasing.times(f["reps"][k]) for c in counts), text
            if name == "circle_each_other":
                for text in [scene] + texts:
                    assert f["direction"] in text
                    assert ("counterclockwise" in text) == (f["direction"] == "counterclockwise")


ORDINAL = r"the (first|second) (?:person|one)"
ORDER_VERBS = {  # a verb right after an ordinal subject tells that person's role
    "chase": {
        "chases": "chaser",
        "runs after": "chaser",
        "tries to catch": "chaser",
        "runs away": "fleer",
        "is chased": "fleer",
    },
    "push": {"pushes": "pusher", "shoves": "pusher", "is pushed": "pushed"},
    "follow": {
        "walks ahead": "leader",
        "leads": "leader",
        "walks forward": "leader",
        "follows": "follower",
        "walks behind": "follower",
    },
    "hand_over": {"hands": "giver", "gives": "giver", "passes": "giver", "holds out": "giver", "takes": "receiver"},
}


@pytest.mark.parametrize("name", sorted(ORDER_VERBS))
def test_first_and_second_person_are_in_clip_order(name):
    checked = 0
    for seed in SEEDS:
        facts = generate(name, seed)[0].facts
        for draw in range(40):
            scene, _ = describe(name, facts, np.random.default_rng([seed, draw]))
            pattern = ORDINAL + r",? (?:who )?(" + "|".join(ORDER_VERBS[name]) + ")"
            for ordinal, verb in re.findall(pattern, scene.lower()):
                assert facts["roles"][("first", "second").index(ordinal)] == ORDER_VERBS[name][verb], scene
                checked += 1
    assert checked > 5


FILLER = set(
    "a an the two three four one of them people persons person pair couple friends group other another "
    "someone somebody first second man woman and".split()
)


@pytest.mark.parametrize("name", sorted(SCENES))
def test_at_least_five_phrasings(name):
    """Distinct wordings beyond the choice of subject, for the scene and for each person."""
    facts = generate(name, 0)[0].facts
    drawn = [describe(name, facts, np.random.default_rng([99, draw])) for draw in range(60)]

    def skeleton(text):
        nouns = sorted((s.noun for s in phrasing.ADULTS), key=len, reverse=True)
        for noun in nouns:
            if text.lower().startswith(noun + " "):
                text = text[len(noun) :]
                break
        return " ".join(w for w in re.findall(r"[a-z-]+", text.lower()) if w not in FILLER)

    assert len({skeleton(scene) for scene, _ in drawn}) >= 5
    for k in range(len(facts["roles"])):
        assert len({skeleton(texts[k]) for _, texts in drawn}) >= 5


def test_dance_styles_move_the_arms_as_named():
    for seed in range(6):
        clip, joints = generate("dance_facing", seed)
        for j, style in zip(joints, clip.facts["styles"]):
            above = [(j[:, WRIST[side], 1] > j[:, HEAD, 1]).any() for side in ("left", "right")]
            expected = {"arms raised": [True, True], "fist pumping": [False, True]}.get(style, [False, False])
            assert above == expected, style
            if style == "clapping":
                gap = np.linalg.norm(j[:, WRIST["left"]] - j[:, WRIST["right"]], axis=-1)
                assert gap.min() < 0.1 and gap.max() > 0.2
