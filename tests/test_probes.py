"""Every probe passes on corpus motion of the matching kind and fails on people standing still."""

import itertools
import re
from functools import cache

import numpy as np
import pytest

from model.data.corpus.actions import ACTIONS, SINGLE, Actor, perform
from model.data.corpus.build import clip_features
from model.data.corpus.clip import Clip
from model.data.corpus.groups import GROUPS
from model.data.corpus.interactions import PAIRS
from model.data.corpus.rig import Stance, Traits
from model.evaluation.probes import (
    PROBES,
    PROBES_BY_NAME,
    count_meetings,
    final_facing_change,
    format_probe_table,
    run_probes,
    top_speed,
    turned,
)
from model.features import features_to_joints
from model.skeleton import forward_kinematics, rot_y

FPS = 20
SEEDS = range(6)


def sequence(names):
    """A clip performing the single actions `names` one after another (ACTIONS' plan and perform)."""

    def generate(rng, fps):
        actor = Actor(Traits.sample(rng), fps, rng)
        steps = [(name, ACTIONS[name][0](actor, 4.3)) for name in names]
        body = perform(actor, Stance.neutral(np.zeros(2), 0.0, actor.traits), steps)
        return Clip([body.person()], "", [""], "sequence", fps)

    return generate


def facts_are(**wanted):
    return lambda facts: all(facts.get(key) == value for key, value in wanted.items())


# Probe -> (generator of the matching kind, condition on its facts or None).
SOURCES = {
    "walk_forward": (SINGLE["walk"], None),
    "walk_backward": (SINGLE["walk_backward"], None),
    "sidestep_left": (SINGLE["walk_sideways"], facts_are(direction="left")),
    "veer_left": (SINGLE["walk_turn"], facts_are(turn="left")),
    "veer_right": (SINGLE["walk_turn"], facts_are(turn="right")),
    "walk_circle": (SINGLE["walk_circle"], None),
    "run": (SINGLE["run"], None),
    "jump": (SINGLE["jump"], None),
    "jump_forward": (SINGLE["jump_forward"], None),
    "squat": (SINGLE["squat"], None),
    "wave_left": (SINGLE["wave"], facts_are(hand="left")),
    "wave_right": (SINGLE["wave"], facts_are(hand="right")),
    "hands_up": (SINGLE["raise_hands"], facts_are(hand="both")),
    "clap": (SINGLE["clap"], None),
    "kick_right": (SINGLE["kick"], facts_are(foot="right")),
    "punch": (SINGLE["punch"], None),
    "bow": (SINGLE["bow"], None),
    "turn_around": (SINGLE["turn_around"], None),
    "spin": (SINGLE["spin"], None),
    "walk_then_wave": (sequence(["walk", "wave"]), None),
    "handshake": (PAIRS["shake_hands"], facts_are(hand="right")),
    "high_five": (PAIRS["high_five"], None),
    "hug": (PAIRS["hug"], None),
    "approach": (PAIRS["approach_each_other"], None),
    "side_by_side": (PAIRS["walk_side_by_side"], facts_are(turn=None)),
    "follow": (PAIRS["follow"], facts_are(turn=None)),
    "chase": (PAIRS["chase"], None),
    "push": (PAIRS["push"], None),
    "punch_at": (PAIRS["punch_and_defend"], None),
    "hand_over": (PAIRS["hand_over"], None),
    "bow_to_each_other": (PAIRS["bow_to_each_other"], None),
    "group_walk": (GROUPS["walk_together"], None),
    "queue": (GROUPS["walk_in_line"], None),
    "circle": (GROUPS["stand_in_circle"], None),
    "wave_at_one": (GROUPS["wave_at_one"], None),
}


@cache
def ground_truth(name: str, seed: int) -> tuple[tuple[np.ndarray, ...], tuple[str, ...]]:
    """Joints (canonical frame, as the corpus writer stores them) and texts of the `seed`-th clip of the
    probe's kind whose facts and person count match the probe."""
    probe = PROBES_BY_NAME[name]
    generate, condition = SOURCES[name]
    for attempt in itertools.count():
        clip = generate(np.random.default_rng([seed, attempt]), FPS)
        if len(clip.persons) == probe.persons and (condition is None or condition(clip.facts)):
            joints = tuple(features_to_joints(f).astype(np.float64) for f in clip_features(clip))
            return joints, (clip.scene_text, *clip.person_texts)
        assert attempt < 200, f"no clip matching probe {name}"


def from_ground_truth(prompt, persons, seed):
    name = next(p.name for p in PROBES if p.prompt == prompt)
    joints = ground_truth(name, seed)[0]
    assert len(joints) == persons
    return list(joints)


@cache
def standing(seed: int) -> np.ndarray:
    return features_to_joints(clip_features(SINGLE["stand"](np.random.default_rng([99, seed]), FPS))[0])


def standing_still(prompt, persons, seed):
    """`persons` idle people a metre apart in a row, all facing +Z."""
    return [standing(seed) + [float(k), 0.0, 0.0] for k in range(persons)]


def test_every_probe_has_a_ground_truth_source_and_distinct_prompt():
    assert set(SOURCES) == set(PROBES_BY_NAME)
    assert len({p.prompt for p in PROBES}) == len(PROBES)
    assert 20 <= len(PROBES) <= 40
    assert {p.persons for p in PROBES} == {1, 2, 3, 4}


@pytest.mark.parametrize("probe", PROBES, ids=lambda p: p.name)
def test_probe_passes_on_corpus_motion_of_its_kind(probe):
    [row] = run_probes(from_ground_truth, SEEDS, probes=[probe])
    assert row["trials"] == len(SEEDS)
    assert row["pass_rate"] >= 0.8, row


@pytest.mark.parametrize("probe", PROBES, ids=lambda p: p.name)
def test_probe_fails_when_standing_still(probe):
    [row] = run_probes(standing_still, range(3), probes=[probe])
    assert row["passes"] == 0, row


@pytest.mark.parametrize(
    "probe_name, other",
    [
        ("wave_left", "wave_right"),
        ("wave_right", "wave_left"),
        ("veer_left", "veer_right"),
        ("veer_right", "veer_left"),
        ("walk_forward", "walk_backward"),
        ("walk_backward", "walk_forward"),
        ("jump_forward", "jump"),
        ("bow", "squat"),
        ("squat", "bow"),
        ("punch", "jump"),
        ("hug", "handshake"),
        ("high_five", "handshake"),
        ("punch_at", "high_five"),
        ("side_by_side", "follow"),
        ("follow", "side_by_side"),
        ("queue", "group_walk"),
    ],
)
def test_probe_tells_its_motion_from_a_similar_one(probe_name, other):
    """Left from right, forward from backward, a bow from a squat: the checks read what differs."""
    probe = PROBES_BY_NAME[probe_name]
    results = [probe.check(list(ground_truth(other, seed)[0])) for seed in SEEDS]
    assert not any(ok for ok, _ in results), (probe_name, other, results)


def _words(text: str) -> str:
    return " ".join(re.findall(r"[a-z]+", text.lower()))


def test_prompts_are_not_corpus_sentences():
    """The probes test generalisation: no prompt is a sentence the matching clips were written with."""
    for probe in PROBES:
        texts = {_words(t) for seed in SEEDS for t in ground_truth(probe.name, seed)[1]}
        assert _words(probe.prompt) not in texts, probe.name


def test_measurements_on_constructed_motion():
    # A rigid T-pose turning 200 degrees to the left about its pelvis while gliding along +Z at 3 m/s.
    frames = 41
    yaw = np.radians(np.linspace(0.0, 200.0, frames))
    rotations = np.broadcast_to(np.eye(3), (frames, 22, 3, 3)).copy()
    rotations[:, 0] = rot_y(yaw)
    root = np.stack([np.zeros(frames), np.full(frames, 0.97), np.arange(frames) * 3.0 / FPS], -1)
    joints = forward_kinematics(rotations, root)[0]
    assert turned(joints) == pytest.approx(200.0, abs=1e-6)
    assert final_facing_change(joints) == pytest.approx(160.0, abs=1e-6)
    assert top_speed(joints) == pytest.approx(3.0)
    # Standing for the first half only halves the mean speed, not the speed over the best window.
    root[:20, 2] = 0.0
    root[20:, 2] = (np.arange(21)) * 3.0 / FPS
    assert top_speed(forward_kinematics(rotations, root)[0]) == pytest.approx(3.0)

    # Two claps: the hands meet twice with a real separation between, jitter under `far` is ignored.
    distance = np.array([0.5, 0.05, 0.08, 0.15, 0.06, 0.4, 0.3, 0.02, 0.5])
    assert count_meetings(distance, near=0.1, far=0.2) == 2


def test_pass_table_lists_every_probe_and_the_overall_rate():
    rows = [
        {
            "name": "walk_forward",
            "prompt": "p1",
            "persons": 1,
            "trials": 4,
            "passes": 3,
            "pass_rate": 0.75,
            "mean_value": 1.5,
        },
        {"name": "hug", "prompt": "p2", "persons": 2, "trials": 4, "passes": 1, "pass_rate": 0.25, "mean_value": 0.3},
    ]
    table = format_probe_table(rows).splitlines()
    assert len(table) == 4 and table[1].startswith("walk_forward") and "3/4" in table[1]
    assert table[-1].split() == ["overall", "50.0%"]
