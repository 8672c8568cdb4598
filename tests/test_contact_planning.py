"""Contacts measured in corpus motion and planned for requests from the text bank (model/contacts.py,
service/engine.py): a handshake's hands meet with the persons kept an arm's length apart, a push's hands
land on the front of the partner's chest; the contacts are a bundle file of their own."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest
from bundles import flipped_copy
from fastapi.testclient import TestClient

from export.bundle import CONTACTS, BundleError, verify_bundle, write_manifest
from model.contacts import (
    DISTANCE_TOLERANCE,
    MIN_SUPPORT,
    TABLE_COLUMNS,
    TORSO,
    TORSO_CONTACT_DISTANCE,
    consensus,
    contact_point,
    load_contacts,
    measure_contacts,
)
from model.data.corpus.interactions import high_five, push, shake_hands
from model.skeleton import JOINT_INDEX
from service.app import create_app
from service.engine import Engine
from service.schemas import MotionRequest, resolve
from service.settings import Settings

HANDSHAKE = "two colleagues greet each other with a firm handshake"  # no corpus template says "firm"
MEET = 0.1  # metres: joints this close touch
ARM_LENGTH_APART = 0.5  # metres: the least pelvis distance of a handshake
WRISTS = {JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"]}
CHEST = JOINT_INDEX["spine3"]
PUSHES = ("a man shoves his friend away", "one person pushes the other backwards")  # held-out wordings


def handshake_clip(seed: int):
    return shake_hands(np.random.default_rng(seed), 20)


def test_a_generated_handshake_measures_one_wrist_contact_at_its_grip():
    clip = handshake_clip(0)
    contacts = measure_contacts([p.joints() for p in clip.persons])
    hand = JOINT_INDEX[f"{clip.facts['hand']}_wrist"]
    between = [c for c in contacts if c.person_a != c.person_b]
    assert [(c.person_a, c.joint_a, c.person_b, c.joint_b) for c in between] == [(0, hand, 1, hand)]
    contact = between[0]
    grip_start, grip_end = np.array(clip.facts["contact"]) / clip.persons[0].frames
    assert contact.start <= grip_start + 0.05 and contact.end >= grip_end - 0.05  # the grip, as a clip fraction
    assert 0.5 < contact.pelvis_distance < 0.9 and contact.joint_distance < MEET


def test_consensus_keeps_what_most_clips_show_and_mirrors_sides():
    clips = [measure_contacts([p.joints() for p in handshake_clip(seed).persons]) for seed in range(3)]
    agreed = consensus(clips)
    assert agreed and all(c.support >= MIN_SUPPORT for c in agreed)
    mirrored = agreed[0].mirrored()
    assert {mirrored.joint_a, mirrored.joint_b} <= WRISTS and mirrored.joint_a != agreed[0].joint_a


@pytest.mark.parametrize("kind, low, high", [(high_five, 0.6, 0.9), (shake_hands, 0.05, 0.35)])
def test_the_first_person_s_hand_keeps_its_place_on_their_body(kind, low, high):
    clip = kind(np.random.default_rng(0), 20)
    joints = [p.joints() for p in clip.persons]
    (contact,) = [c for c in measure_contacts(joints) if c.person_a != c.person_b]
    left, up, forward = contact.body_point
    assert low < up < high and forward > 0.2  # over the head or at the waist, before the body
    first, end = int(contact.start * clip.persons[0].frames), int(np.ceil(contact.end * clip.persons[0].frames))
    placed = contact_point(joints[0][first:end], JOINT_INDEX["pelvis"], contact.body_point)
    assert np.linalg.norm(placed - joints[0][first:end, contact.joint_a], axis=-1).max() < MEET  # a shake pumps
    assert contact.mirrored().body_point == (-left, up, forward)


def test_a_generated_push_measures_both_hands_on_the_front_of_the_chest():
    clip = push(np.random.default_rng(0), 20)
    joints = [p.joints() for p in clip.persons]
    pusher = clip.facts["roles"].index("pusher")
    contacts = measure_contacts(joints)
    # Stored as the later person's hands on the earlier one's chest, whoever pushed in the clip.
    assert sorted((c.person_a, c.joint_a, c.person_b, c.joint_b) for c in contacts) == sorted(
        (0, CHEST, 1, hand) for hand in WRISTS
    )
    for contact in contacts:
        assert MEET < contact.joint_distance < TORSO_CONTACT_DISTANCE  # not touching the joint: on the chest
        assert contact.offset[2] > MEET  # in front of the chest, in the pushed person's body frame
        first, end = int(contact.start * clip.persons[0].frames), int(np.ceil(contact.end * clip.persons[0].frames))
        hand = joints[pusher][first:end, contact.joint_b]
        placed = contact_point(joints[1 - pusher][first:end], CHEST, contact.offset)
        assert np.linalg.norm(placed - hand, axis=-1).max() < 0.03
        mirrored = contact.mirrored()
        assert mirrored.joint_b != contact.joint_b and mirrored.offset[0] == -contact.offset[0]


def planned(engine, body):
    return engine.generate(resolve(MotionRequest(**{"persons": 2, "seed": 0, **body}), engine))


def test_the_bundle_plans_and_meets_a_handshake_in_held_out_wording(shipped_engine):
    motion = planned(shipped_engine, {"text": HANDSHAKE})
    assert motion.contacts, "the shipped bank plans no contact for a handshake"
    for contact in motion.contacts:
        assert {JOINT_INDEX[contact["joint"]], JOINT_INDEX[contact["contact"]["joint"]]} <= WRISTS
        assert contact["error"] < MEET and contact["pelvis_distance"] >= ARM_LENGTH_APART
        frame, a = contact["frame"], motion.joints[0]
        b = motion.joints[1]
        measured = np.linalg.norm(a[frame, 0, [0, 2]] - b[frame, 0, [0, 2]])
        assert measured == pytest.approx(contact["pelvis_distance"], abs=1e-4)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_first_person_holds_up_the_hand_that_the_second_high_fives(shipped_engine, seed):
    motion = planned(shipped_engine, {"text": "two friends give each other a high five", "seed": seed})
    (contact,) = motion.contacts  # the right hands
    first = motion.joints[contact["contact"]["person"]][contact["frame"]]
    assert first[JOINT_INDEX[contact["contact"]["joint"]], 1] > first[JOINT_INDEX["neck"], 1]  # up high, not by the hip
    assert contact["error"] < MEET and contact["pelvis_distance"] >= ARM_LENGTH_APART


@pytest.mark.parametrize("text", PUSHES)
def test_the_bundle_plans_a_push_s_hands_onto_the_chest_front(shipped_engine, text):
    motion = planned(shipped_engine, {"text": text, "duration": 4})
    on_torso = [
        c for c in motion.contacts if JOINT_INDEX[c["joint"]] in WRISTS and JOINT_INDEX[c["contact"]["joint"]] in TORSO
    ]
    assert on_torso, f"the shipped bank plans no hand on the torso for {text!r}: {motion.contacts}"
    for contact in on_torso:
        hand = motion.joints[contact["person"]][contact["frame"], JOINT_INDEX[contact["joint"]]]
        torso = motion.joints[contact["contact"]["person"]][contact["frame"], JOINT_INDEX[contact["contact"]["joint"]]]
        assert contact["error"] < MEET and np.linalg.norm(hand - torso) > MEET  # on the chest, not inside it
        assert abs(contact["pelvis_distance"] - contact["planned_pelvis_distance"]) <= DISTANCE_TOLERANCE + 0.02


def test_a_changed_contacts_file_is_refused(shipped_bundle, tmp_path):
    with pytest.raises(BundleError, match=CONTACTS):
        verify_bundle(flipped_copy(shipped_bundle, tmp_path, CONTACTS))


def test_a_contacts_file_of_other_columns_is_refused_with_the_way_out(tmp_path):
    path = tmp_path / "contacts.npz"
    np.savez(path, contacts=np.zeros((1, len(TABLE_COLUMNS) - 3), np.float32), texts=np.int64(1))  # no body_x..z
    with pytest.raises(ValueError, match="text-bank --contacts-only"):
        load_contacts(path, 1)


def test_a_bundle_without_contacts_plans_nothing(shipped_bundle, tmp_path):
    bundle = tmp_path / "bundle"
    shutil.copytree(shipped_bundle, bundle)
    manifest = verify_bundle(bundle)
    record = {key: value for key, value in manifest.text_grounding.items() if key != "contacts"}
    write_manifest(bundle, replace(manifest, text_grounding=record))
    (bundle / CONTACTS).unlink()
    motion = planned(Engine(bundle), {"text": HANDSHAKE, "steps": 4, "duration": 2})
    assert motion.contacts == [] and motion.grounded_in[0]  # still grounded in the bank, nothing planned


def test_none_and_own_targets_plan_nothing(shipped_engine):
    assert planned(shipped_engine, {"text": HANDSHAKE, "contacts": "none"}).contacts == []
    own = {"person": 1, "joint": "pelvis", "time": 1.0, "position": [0.0, 0.9, 1.5]}
    assert planned(shipped_engine, {"text": HANDSHAKE, "targets": [own]}).contacts == []


def test_a_clap_plans_a_contact_within_one_person(shipped_engine):
    motion = shipped_engine.generate(resolve(MotionRequest(text="a girl claps her hands", seed=0), shipped_engine))
    assert motion.contacts and all(c["person"] == c["contact"]["person"] == 0 for c in motion.contacts)
    assert motion.contacts[0]["error"] < MEET


def test_a_contact_within_one_person_meets_where_one_arm_alone_falls_short(shipped_engine):
    """Both of its joints go halfway (a clap's hands), so that a sampled arm hanging far from the other
    need not reach across the body alone; a couple holding hands plans the hands of the two instead."""
    clap, couple = shipped_engine.generate_many(
        [
            resolve(MotionRequest(text="a man applauds", seed=0), shipped_engine),
            resolve(MotionRequest(text="a couple dances together holding hands", persons=2, seed=0), shipped_engine),
        ]
    )
    own = [c for c in clap.contacts if c["person"] == c["contact"]["person"]]
    assert own, "the sentences this wording grounds in plan a contact within one person"
    assert all(c["error"] < 0.01 for c in own)
    held = [c for c in couple.contacts if c["person"] != c["contact"]["person"]]
    assert held and all(c["error"] < 0.01 for c in held)


def test_three_persons_touch_only_where_the_scene_text_says(shipped_engine):
    motion = shipped_engine.generate(resolve(MotionRequest(text=HANDSHAKE, persons=3, seed=0), shipped_engine))
    pairs = {(c["contact"]["person"], c["person"]) for c in motion.contacts}
    assert pairs == {(0, 1)}  # a two-person text: the third stands apart


def test_the_api_lists_planned_contacts_and_refuses_a_bad_value(shipped_bundle):
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url="http://localhost") as client:
        body = {"text": HANDSHAKE, "persons": 2, "seed": 0, "duration": 2}
        scene = client.post("/v1/motions", json=body).json()
        assert scene["contacts"]
        assert {"error", "pelvis_distance", "planned_pelvis_distance"} <= set(scene["contacts"][0])
        assert client.post("/v1/motions", json={**body, "contacts": "none"}).json()["contacts"] == []
        refused = client.post("/v1/motions", json={**body, "contacts": "sometimes"})
        assert refused.status_code == 422 and refused.json()["error"]["fields"][0]["field"] == "contacts"
        assert client.get("/v1/capabilities").json()["defaults"]["contacts"] == "auto"
