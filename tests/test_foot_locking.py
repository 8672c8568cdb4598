"""Foot locking (model/foot_locking.py): stances of the contact channels hold their place, the skeleton
keeps its bone lengths, the lock eases in and out, targets still win, and the served model's jog skates
less with it than without."""

from dataclasses import replace

import numpy as np
import pytest

from model.data.corpus.build import clip_features, find_generator
from model.evaluation.metrics import foot_skating_ratio, stance_onsets_per_second
from model.features import CONTACTS, features_to_joints, features_to_rotations
from model.foot_locking import BLEND, LEGS, lock_feet, settled_before, stances
from model.kinematics import fit_skeleton
from model.skeleton import JOINT_INDEX, bone_lengths
from service.engine import Engine
from service.schemas import MotionRequest, resolve

FPS = 20
FEET = [JOINT_INDEX[name] for name in ("left_ankle", "right_ankle", "left_foot", "right_foot")]


@pytest.fixture(scope="module")
def sliding_walk():
    """A corpus walk's fit, its contact channels, and the fit with the body wobbling over the floor, so
    that every planted foot slides."""
    features = clip_features(find_generator("walk")(np.random.default_rng(0), FPS))[0].astype(np.float64)
    fit = fit_skeleton(features_to_joints(features), features_to_rotations(features))
    seconds = np.arange(len(fit.root)) / FPS
    wobble = 0.04 * np.stack(
        [np.sin(2 * np.pi * seconds / 0.9), 0 * seconds, np.cos(2 * np.pi * seconds / 0.7) - 1], -1
    )
    return fit, features[:, CONTACTS], replace(fit, root=fit.root + wobble)


def stance_toes(joints, contacts):
    """Per debounced stance, the toe joint's positions over it."""
    return [
        joints[start:stop, leg[3]]
        for leg, channels in LEGS
        for start, stop in stances((contacts[:, list(channels)] > 0.5).any(-1), FPS)
    ]


def travel(positions) -> float:
    return float(np.linalg.norm(positions - positions[0], axis=-1).max())


def test_short_gaps_are_filled_and_blips_dropped():
    contact = np.array([1, 1, 1, 0, 1, 1, 1, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 1, 1, 1], bool)
    assert stances(contact, FPS) == [(0, 7), (17, 21)]


def test_sliding_feet_are_planted_on_the_floor_with_the_bones_kept(sliding_walk):
    fit, contacts, sliding = sliding_walk
    before, after = sliding.joints(), lock_feet(sliding, contacts, FPS).joints()
    assert min(travel(toe) for toe in stance_toes(before, contacts)) > 0.03  # every stance slides
    toes = stance_toes(after, contacts)
    assert max(travel(toe) for toe in toes) < 1e-3
    assert all(0.0 < toe[:, 1].min() and toe[:, 1].max() < 0.05 for toe in toes)  # on the floor, not in it
    np.testing.assert_allclose(bone_lengths(after), bone_lengths(before), atol=1e-9)


def test_the_lock_eases_in_and_out(sliding_walk):
    fit, contacts, sliding = sliding_walk
    before, after = sliding.joints(), lock_feet(sliding, contacts, FPS).joints()
    correction = after[:, FEET] - before[:, FEET]
    largest = np.linalg.norm(correction, axis=-1).max()
    assert largest > 0.05
    # Switched on and off at once, the correction would jump by all of it from one frame to the next.
    assert np.linalg.norm(np.diff(correction, axis=0), axis=-1).max() < 0.75 * largest


def test_a_contact_channel_left_on_through_the_steps_holds_no_foot_back(sliding_walk):
    # A model's channels may say contact for the whole clip: the feet are held only while they stand, and
    # no foot is held at a stance's average place while the body walks metres away from it.
    fit, contacts, sliding = sliding_walk
    always = np.ones_like(contacts)
    before, after = sliding.joints(), lock_feet(sliding, always, FPS).joints()
    assert travel(before[:, 0, [0, 2]]) > 2.0  # the walk goes metres
    assert np.linalg.norm(after[:, FEET] - before[:, FEET], axis=-1).max() < 0.3


def test_a_clip_locks_its_feet_as_any_clip_it_begins(sliding_walk):
    # What streaming a long motion in chunks rests on: frames before settled_before lock alike whatever
    # the frames after `final` turn out to be.
    fit, contacts, sliding = sliding_walk
    rng = np.random.default_rng(0)
    frames, blend = len(sliding.root), round(BLEND * FPS)
    for final in (frames // 3, frames // 2, 2 * frames // 3):
        root, later = sliding.root.copy(), contacts.copy()
        root[final:] += [0.3, 0.0, -0.2]
        later[final:] = rng.random(later[final:].shape) > 0.5
        other = replace(sliding, root=root)
        settled = settled_before(other.joints()[:final], later[:final] > 0.5, final, FPS) - blend - 1
        assert settled > final - 2 * FPS  # a walk's stances end every step: little is held back
        np.testing.assert_allclose(
            lock_feet(other, later, FPS).joints()[:settled],
            lock_feet(sliding, contacts, FPS).joints()[:settled],
            atol=1e-9,
        )


def test_targets_are_still_reached(shipped_engine):
    request = resolve(
        MotionRequest.model_validate(
            {
                "text": "a person walks forward",
                "duration": 4.0,
                "seed": 0,
                "targets": [
                    {"person": 0, "joint": "left_foot", "time": 1.0, "position": [0.1, 0.03, 0.8]},
                    {"person": 0, "joint": "pelvis", "time": 2.0, "position": [0.2, 0.9, 2.0]},
                    {"person": 0, "joint": "right_wrist", "time": 3.0, "position": [0.0, 1.4, 3.0]},
                ],
            }
        ),
        shipped_engine,
    )
    motion = shipped_engine.generate(request)
    assert max(target["error"] for target in motion.targets) < 1e-4
    assert bone_lengths(motion.joints[0]).std(axis=0).max() < 1e-4  # one rigid skeleton (output rounding)


def test_the_served_jog_skates_less_with_locking(shipped_engine, shipped_bundle):
    requests = [
        resolve(MotionRequest(text="a woman jogs forward", duration=4.0, seed=seed), shipped_engine)
        for seed in range(3)
    ]
    free = Engine(shipped_bundle, foot_locking=False)
    locked_motions, free_motions = shipped_engine.generate_many(requests), free.generate_many(requests)
    locked, unlocked = [m.joints[0] for m in locked_motions], [m.joints[0] for m in free_motions]
    assert foot_skating_ratio(locked) < foot_skating_ratio(unlocked) / 2
    assert np.mean([stance_onsets_per_second(j) for j in locked]) <= np.mean(
        [stance_onsets_per_second(j) for j in unlocked]
    )
    assert free.variant == {"foot_locking": False}
    assert {m.id for m in locked_motions}.isdisjoint(m.id for m in free_motions)  # the ids tell them apart
