"""The service through HTTP, on the shipped model bundle (bundle/): what a fresh clone serves."""

import io
import json
import logging
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from bundles import flipped_copy
from fastapi.testclient import TestClient
from readers import GlbReader, bvhio_world_positions

from export.bundle import GENERATION, MANIFEST, BundleError
from model.skeleton import JOINT_INDEX, JOINT_NAMES, PARENTS, facing_direction
from service.app import create_app
from service.cli import main
from service.engine import Engine
from service.schemas import MotionRequest, MotionResponse, resolve, visible_text_pattern
from service.settings import Settings

REPO = Path(__file__).resolve().parents[1]
TEXT = "two people shake hands"
FORMAT_TOLERANCE = 0.02  # metres: GLB and BVH reproduce the JSON joints this closely
TARGET_TOLERANCE = 0.02  # metres: the mean error explicit guidance must reach
LOCAL = "http://localhost"  # a Host the default allowed_hosts answers


@pytest.fixture(scope="module")
def client(shipped_bundle):
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url=LOCAL) as client:
        yield client


def post(client, body, **kwargs):
    return client.post("/v1/motions", json=body, **kwargs)


def joints_of(response, person):
    return np.array(response.json()["persons"][person]["joints"])


# ---------------------------------------------------------------- motions
@pytest.mark.parametrize("persons", [1, 2, 3])
def test_one_two_and_three_persons(client, persons):
    texts = ["a person waves with the right hand", "someone walks up and stops", "a person claps"][:persons]
    response = post(client, {"text": TEXT, "persons": persons, "person_texts": texts, "duration": 4, "seed": 5})
    assert response.status_code == 200 and response.headers["content-type"] == "application/json"
    motion = MotionResponse.model_validate(response.json())
    assert (motion.fps, motion.frames) == (20, 80)
    assert motion.joint_names == list(JOINT_NAMES) and motion.parents == list(PARENTS)
    assert [p.text for p in motion.persons] == texts
    joints = np.array([p.joints for p in motion.persons])
    assert joints.shape == (persons, 80, 22, 3) and np.isfinite(joints).all()
    np.testing.assert_allclose(joints[0, 0, 0, [0, 2]], 0.0, atol=1e-4)  # person 0 starts at the origin,
    assert 0.6 < joints[0, 0, 0, 1] < 1.2 and joints[..., 1].min() > -0.1  # upright, above the floor
    np.testing.assert_allclose(facing_direction(joints[0, 0]), [0.0, 0.0, 1.0], atol=1e-3)  # facing +Z
    for k in range(1, persons):  # each person is their own motion, standing elsewhere
        assert np.linalg.norm(joints[k, :, 0, [0, 2]] - joints[0, :, 0, [0, 2]], axis=0).mean() > 0.3
    assert len(motion.timing.persons_ms) == persons and motion.timing.total_ms > 0
    assert isinstance(motion.seed, int) and motion.targets == []


def test_targets_are_met(client):
    targets = [
        {"person": 1, "joint": "right_wrist", "frame": 40, "position": [0.3, 1.1, 0.5]},
        {"person": 1, "joint": JOINT_INDEX["pelvis"], "time": 0.52, "position": [0.2, 0.9, 1.3]},
        {"person": 0, "joint": "head", "frame": 79, "position": [0.0, 1.6, 0.4]},
        {"person": 0, "joint": "left_foot", "frame": 20, "position": [0.2, 0.05, 0.3]},
    ]
    base = {"text": TEXT, "persons": 2, "seed": 11}
    free, guided = post(client, base), post(client, {**base, "targets": targets})
    assert guided.status_code == 200
    reported = guided.json()["targets"]
    assert [r["resolved_frame"] for r in reported] == [40, 10, 79, 20]  # round(0.52 s * 20 fps)
    assert [r["joint_name"] for r in reported] == ["right_wrist", "pelvis", "head", "left_foot"]
    errors, unguided = [], []
    for target, result in zip(targets, reported):
        frame, joint = result["resolved_frame"], JOINT_INDEX[result["joint_name"]]
        achieved = joints_of(guided, target["person"])[frame, joint]
        assert result["error"] == pytest.approx(np.linalg.norm(achieved - target["position"]), abs=1e-4)
        errors.append(result["error"])
        unguided.append(np.linalg.norm(joints_of(free, target["person"])[frame, joint] - target["position"]))
    assert np.mean(errors) <= TARGET_TOLERANCE, errors
    assert np.mean(unguided) > 5 * TARGET_TOLERANCE  # the targets are not where the motion goes anyway


HANDSHAKE_FRAMES = range(30, 51, 5)


def handshake_contacts(owner: int) -> list[dict]:
    """A handshake as contact targets of person `owner`: the right wrists meet over HANDSHAKE_FRAMES."""
    return [
        {"person": owner, "joint": "right_wrist", "frame": f, "contact": {"person": 1 - owner, "joint": "right_wrist"}}
        for f in HANDSHAKE_FRAMES
    ]


@pytest.mark.parametrize("owner, mode", [(0, "recursive"), (1, "recursive"), (1, "parallel")])
def test_contact_targets_meet_with_the_pelvises_kept_apart(client, owner, mode):
    """A handshake as contacts: the right wrists meet over the middle of the clip, whichever person the
    request gives the contact to and in either mode, while the collision term keeps the pelvises apart."""
    targets = handshake_contacts(owner)
    response = post(client, {"text": TEXT, "persons": 2, "seed": 3, "targets": targets, "mode": mode})
    assert response.status_code == 200, response.text
    first, second = joints_of(response, 0), joints_of(response, 1)
    wrist = JOINT_INDEX["right_wrist"]
    frames = list(HANDSHAKE_FRAMES)
    apart = np.linalg.norm(first[frames, wrist] - second[frames, wrist], axis=-1)
    reported = [t["error"] for t in response.json()["targets"]]
    np.testing.assert_allclose(reported, apart, atol=1e-4)  # the error is the wrists' distance
    assert np.mean(reported) <= TARGET_TOLERANCE, reported
    pelvises = np.linalg.norm(first[:, 0, [0, 2]] - second[:, 0, [0, 2]], axis=-1)
    assert pelvises.min() > 0.25  # the collision radius is 0.3 m: hands meet at arm's length
    np.testing.assert_allclose(first[0, 0, [0, 2]], 0.0, atol=1e-4)  # contacts leave person 0 at the origin
    free = post(client, {"text": TEXT, "persons": 2, "seed": 3, "mode": mode, "contacts": "none"})
    assert np.linalg.norm(joints_of(free, 0)[40, wrist] - joints_of(free, 1)[40, wrist]) > 5 * TARGET_TOLERANCE


def test_separation_keeps_later_persons_off_earlier_roots(shipped_bundle):
    """The first seed whose scene crowds two pelvises within the 0.3 m radius without the separation
    term (which seeds do is the bundle's doing) has them apart with it."""
    engines = {separation: Engine(shipped_bundle, threads=1, separation=separation) for separation in (False, True)}

    def closest_pelvises(seed, separation):
        body = MotionRequest(text="three people stand in a group", persons=3, seed=seed, steps=10)
        request = resolve(body, engines[separation])
        roots = np.stack([j[:, 0, [0, 2]] for j in engines[separation].generate(request).joints])
        return min(np.linalg.norm(roots[a] - roots[b], axis=-1).min() for a in range(3) for b in range(a))

    free = ((seed, closest_pelvises(seed, False)) for seed in range(20))
    crowded, free_distance = next(((seed, d) for seed, d in free if d < 0.3), (None, None))
    assert crowded is not None, "no seed of 20 crowds the scene without separation: nothing to test"
    assert closest_pelvises(crowded, True) > max(free_distance + 0.1, 0.25)


def test_separation_yields_where_the_request_places_the_pelvis(shipped_bundle):
    """A pelvis target near another person is the user's placement: separation must not fight it there."""
    engine = Engine(shipped_bundle, threads=1)
    frames, place = 10, [0.0, 0.9, 0.0]
    guidance = engine.pipeline.guidance(
        engine.pipeline.target_arrays([(3, JOINT_INDEX["pelvis"], place)], frames), [np.zeros((frames, 22, 3))]
    )
    positions = np.zeros((1, frames, 22, 3))
    positions[..., 0, :] = place
    positions[..., 0, 0] = 0.1  # 10 cm from the other pelvis, 0.1 m off the target
    pelvis_grad = guidance.loss_and_grad(positions)[1][0, :, 0]
    np.testing.assert_allclose(pelvis_grad[3], [1.0, 0.0, 0.0], atol=1e-6)  # the target alone: back to x = 0
    assert pelvis_grad[2, 0] < 0  # elsewhere separation pushes away from the other pelvis (toward +x)


def test_glb_and_bvh_formats_and_the_accept_header(client):
    base = {"text": TEXT, "persons": 2, "seed": 3, "steps": 5, "duration": 1}
    glb = post(client, {**base, "format": "glb"})
    assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
    assert glb.content[:4] == b"glTF"
    assert post(client, base, headers={"Accept": "model/gltf-binary"}).content == glb.content
    assert post(client, {**base, "format": "json"}, headers={"Accept": "model/gltf-binary"}).content[:1] == b"{"
    archive = zipfile.ZipFile(io.BytesIO(post(client, {**base, "format": "bvh"}).content))
    assert archive.namelist() == ["person_1.bvh", "person_2.bvh"]
    single = post(client, {**base, "persons": 1, "format": "bvh"})
    assert single.text.startswith("HIERARCHY") and "attachment" in single.headers["content-disposition"]


def test_glb_and_bvh_reproduce_the_json_joints(client, tmp_path):
    """Independent readers (pygltflib, bvhio) rebuild the served joints from each file's rotations."""
    body = {"text": "two people walk toward each other and hug", "persons": 2, "seed": 21}
    served = [joints_of(post(client, body), k) for k in range(2)]
    glb = GlbReader(post(client, {**body, "format": "glb"}).content)
    with zipfile.ZipFile(io.BytesIO(post(client, {**body, "format": "bvh"}).content)) as archive:
        bvh = [archive.read(name).decode() for name in archive.namelist()]
    for k, joints in enumerate(served):
        # The GLB has one key more: the pose at exactly the duration, so its animation lasts 4 s, not 3.95.
        times = glb.tracks[glb.gltf.skins[k].joints[0], "translation"][0]
        np.testing.assert_allclose(times, np.arange(len(joints) + 1) / 20, atol=1e-6)
        assert times[-1] == pytest.approx(4.0)
        rebuilt_by_format = (
            ("glb", glb.skin_joints(k)[:-1]),
            ("bvh", bvhio_world_positions(bvh[k], tmp_path / f"{k}.bvh")),
        )
        for name, rebuilt in rebuilt_by_format:
            error = np.linalg.norm(rebuilt - joints, axis=-1)
            assert rebuilt.shape == joints.shape and error.max() < FORMAT_TOLERANCE, (name, k, error.max())
        assert "Frames: 80" in bvh[k] and "Frame Time: 0.0500000" in bvh[k]  # 80 frames of 1/20 s: the 4 s asked


def test_the_mixamo_rig_names_the_joints_in_every_format(client):
    body = {"text": TEXT, "persons": 2, "seed": 4, "steps": 5, "duration": 1}
    own, mixamo = post(client, body).json(), post(client, {**body, "rig": "mixamo"}).json()
    assert mixamo["joint_names"][:3] == ["mixamorig:Hips", "mixamorig:LeftUpLeg", "mixamorig:RightUpLeg"]
    assert mixamo["id"] == own["id"] and mixamo["persons"] == own["persons"]  # the same motion, renamed
    assert client.get("/v1/capabilities").json()["rigs"]["mixamo"] == mixamo["joint_names"]
    glb = GlbReader(post(client, {**body, "rig": "mixamo", "format": "glb"}).content).gltf
    roots = ["person_1", "person_1_body", "person_2", "person_2_body"]
    assert [glb.nodes[n].name for n in glb.scenes[0].nodes] == roots
    for skin in glb.skins:
        assert [glb.nodes[n].name for n in skin.joints] == mixamo["joint_names"]
    with zipfile.ZipFile(io.BytesIO(post(client, {**body, "rig": "mixamo", "format": "bvh"}).content)) as archive:
        text = archive.read("person_2.bvh").decode()
    assert "ROOT mixamorig:Hips" in text and "JOINT mixamorig:RightHand" in text and "pelvis" not in text


def test_parallel_mode_keeps_the_pelvises_apart_on_every_seed(shipped_engine):
    """Mode parallel's last step guides the persons in turn, each against the earlier persons' final x0,
    so what the separation term holds between two persons holds in the motion returned: a handshake's
    wrists meet over frames 30-50 at arm's length whatever the seed."""
    body = {"text": TEXT, "persons": 2, "targets": handshake_contacts(1), "mode": "parallel"}
    requests = [resolve(MotionRequest.model_validate({**body, "seed": seed}), shipped_engine) for seed in range(6)]
    for motion in shipped_engine.generate_many(requests):
        first, second = motion.joints
        assert np.mean([t["error"] for t in motion.targets]) <= TARGET_TOLERANCE
        assert np.linalg.norm(first[:, 0, [0, 2]] - second[:, 0, [0, 2]], axis=-1).min() > 0.25


def test_parallel_mode_makes_every_person_in_one_loop(client):
    body = {
        "text": "three people stand in a circle and talk",
        "persons": 3,
        "seed": 8,
        "mode": "parallel",
        "duration": 3,
    }
    response = post(client, body)
    assert response.status_code == 200
    motion = MotionResponse.model_validate(response.json())
    joints = np.array([p.joints for p in motion.persons])
    assert joints.shape == (3, 60, 22, 3) and np.isfinite(joints).all()
    np.testing.assert_allclose(joints[0, 0, 0, [0, 2]], 0.0, atol=1e-4)  # the scene moved as a whole
    np.testing.assert_allclose(facing_direction(joints[0, 0]), [0.0, 0.0, 1.0], atol=1e-3)
    for a in range(3):
        for b in range(a + 1, 3):
            assert np.linalg.norm(joints[a, :, 0, [0, 2]] - joints[b, :, 0, [0, 2]], axis=0).mean() > 0.3
    assert len(set(motion.timing.persons_ms)) == 1  # one shared loop
    recursive = post(client, {**body, "mode": "recursive"})
    assert recursive.json()["id"] != response.json()["id"]
    assert np.abs(joints_of(recursive, 2) - joints[2]).mean() > 1e-3
    assert without_timing(post(client, body)) == without_timing(response)  # deterministic too


# ---------------------------------------------------------------- determinism
def without_timing(response) -> str:
    body = response.json()
    body.pop("timing")
    return json.dumps(body)


def test_same_seed_is_byte_identical_and_other_seeds_differ(client):
    body = {
        "text": TEXT,
        "persons": 2,
        "seed": 42,
        "steps": 8,
        "targets": [{"person": 1, "joint": "left_wrist", "frame": 5, "position": [0.1, 1.0, 0.3]}],
    }
    first, second = post(client, body), post(client, body)
    # Everything up to the timing (the last key, the only one that may differ) is the same bytes.
    assert first.content.split(b'"timing"')[0] == second.content.split(b'"timing"')[0]
    assert without_timing(first) == without_timing(second) and first.json()["id"] == second.json()["id"]
    for fmt in ("glb", "bvh"):
        assert post(client, {**body, "format": fmt}).content == post(client, {**body, "format": fmt}).content
    other = post(client, {**body, "seed": 43})
    assert np.abs(joints_of(other, 0) - joints_of(first, 0)).mean() > 1e-3
    assert other.json()["id"] != first.json()["id"]


def test_a_drawn_seed_is_returned_and_reproduces_the_motion(client):
    body = {"text": "a person jumps", "steps": 5, "duration": 1}
    drawn = post(client, body)
    seeds = {drawn.json()["seed"], post(client, body).json()["seed"]}
    assert len(seeds) == 2  # drawn afresh per request
    again = post(client, {**body, "seed": drawn.json()["seed"]})
    assert without_timing(again) == without_timing(drawn)


# ---------------------------------------------------------------- bad input
def target(**change):
    return [{"person": 0, "joint": "head", "frame": 3, "position": [0.0, 1.6, 0.0], **change}]


BAD_REQUESTS = [
    ({}, "text"),
    ({"text": "a", "mode": "sequential"}, "mode"),
    ({"text": ""}, "text"),
    ({"text": "   "}, "text"),
    ({"text": "x" * 501}, "text"),
    ({"text": 5}, "text"),
    ({"text": "a", "persons": 0}, "persons"),
    ({"text": "a", "persons": 9}, "persons"),  # the default max_persons is 8
    ({"text": "a", "persons": "2"}, "persons"),
    ({"text": "a", "persons": 1.5}, "persons"),
    ({"text": "a", "persons": True}, "persons"),
    ({"text": "a", "persons": 2, "person_texts": ["only one"]}, "person_texts"),
    ({"text": "a", "person_texts": [""]}, "person_texts[0]"),
    ({"text": "a", "person_texts": "a"}, "person_texts"),
    ({"text": "a", "duration": 0.1}, "duration"),
    ({"text": "a", "duration": 60.5}, "duration"),  # the default max_duration is 60 s
    ({"text": "a", "duration": "4"}, "duration"),
    ({"text": "a", "seed": -1}, "seed"),
    ({"text": "a", "seed": 2**40}, "seed"),
    ({"text": "a", "steps": 0}, "steps"),
    ({"text": "a", "steps": 5000}, "steps"),  # over the default max_steps
    ({"text": "a", "guidance": -1}, "guidance"),
    ({"text": "a", "format": "fbx"}, "format"),
    ({"text": "a", "colour": "red"}, "colour"),
    ({"text": "a", "targets": target() * 65}, "targets"),
    ({"text": "a", "targets": target(joint="nose")}, "targets[0].joint"),
    ({"text": "a", "targets": target(joint=22)}, "targets[0].joint"),
    ({"text": "a", "targets": target(joint=-1)}, "targets[0].joint"),
    ({"text": "a", "targets": target(frame=80)}, "targets[0].frame"),  # 4 s at 20 fps: frames 0..79
    ({"text": "a", "duration": 1, "targets": target(frame=None, time=1.5)}, "targets[0].time"),
    ({"text": "a", "targets": target(person=1)}, "targets[0].person"),
    # Timelines.
    ({"segments": []}, "segments"),
    ({"segments": [{"text": "a", "duration": 10}] * 7}, "segments"),  # 70 s: past max_duration
    ({"segments": [{"text": "a", "duration": 0.5}]}, "segments[0].duration"),
    ({"segments": [{"text": "a", "duration": 10.5}]}, "segments[0].duration"),
    ({"segments": [{"text": "\u200b", "duration": 2}]}, "segments[0].text"),
    ({"segments": [{"duration": 2}]}, "segments[0].text"),
    ({"text": "a", "segments": [{"text": "a", "duration": 2}]}, "body"),
    ({"segments": [{"text": "a", "duration": 2}], "duration": 2}, "body"),
    ({}, "body"),
    ({"persons": 2, "segments": [{"text": "a", "duration": 2, "person_texts": ["x"]}]}, "segments"),
    (
        {"segments": [{"text": "a", "duration": 2}, {"text": "b", "duration": 1}], "targets": target(frame=60)},
        "targets[0].frame",
    ),  # 3 s at 20 fps: frames 0..59
    ({"segments": [{"text": "a", "duration": 2}], "targets": target(frame=None, time=2.5)}, "targets[0].time"),
    ({"text": "a", "persons": 2, "targets": target(person=2)}, "targets[0].person"),
    ({"text": "a", "targets": target(time=0.1)}, "targets[0]"),  # frame and time
    ({"text": "a", "targets": target(frame=None)}, "targets[0]"),  # neither
    ({"text": "a", "targets": target(position=[0.0, 1.0])}, "targets[0].position"),
    ({"text": "a", "targets": target(position=[0.0, "1", 0.0])}, "targets[0].position[1]"),
    ({"text": "a", "targets": target(size=2)}, "targets[0].size"),
    ({"text": "a", "targets": {"person": 0}}, "targets"),
    ({"text": "a", "persons": 2, "targets": target(contact={"person": 1, "joint": "head"})}, "targets[0]"),  # both
    ({"text": "a", "persons": 2, "targets": target(position=None, contact={"person": 0, "joint": 0})}, "targets[0]"),
    (
        {"text": "a", "persons": 2, "targets": target(position=None, contact={"person": 2, "joint": 0})},
        "targets[0].contact.person",
    ),
    (
        {"text": "a", "persons": 2, "targets": target(position=None, contact={"person": 1, "joint": "nose"})},
        "targets[0].contact.joint",
    ),
    # Finite but outside the scene: refused before any work, never a 500 after it.
    (
        {"text": "walk", "seed": 1, "targets": target(joint="pelvis", frame=5, position=[1.7e308, 0.0, 0.0])},
        "targets[0].position",
    ),
    ({"text": "a", "targets": target(position=[1e6, 1.0, 0.0])}, "targets[0].position"),
    ({"text": "a", "targets": target(position=[0.0, 1.0, -100.5])}, "targets[0].position"),
    ({"text": "a", "targets": target(position=[0.0, -0.01, 0.0])}, "targets[0].position"),
    ({"text": "a", "targets": target(position=[0.0, 3.5, 0.0])}, "targets[0].position"),
    # Texts with nothing visible in them.
    ({"text": "\u0001\u0002\u007f"}, "text"),
    ({"text": "\u200b\u200c\u200d\ufeff"}, "text"),
    ({"text": " \u00a0\u2003\n\t"}, "text"),
    ({"text": "a", "person_texts": ["\u200b"]}, "person_texts[0]"),
    ({"text": "\u3164\u115f\u1160\uffa0"}, "text"),  # Hangul fillers
    ({"text": "\u2800 \ue000\U000f0000"}, "text"),  # the braille blank, private use
    ({"text": "\uffff\ufffe\ufdd0"}, "text"),  # noncharacters
]
RAW_BAD_REQUESTS = [  # bodies json= cannot send
    (
        b'{"text": "a", "targets": [{"person": 0, "joint": 0, "frame": 0, "position": [NaN, 0, 0]}]}',
        "targets[0].position[0]",
        422,
    ),
    (
        b'{"text": "a", "targets": [{"person": 0, "joint": 0, "frame": 0, "position": [0, Infinity, 0]}]}',
        "targets[0].position[1]",
        422,
    ),
    (
        b'{"text": "a", "targets": [{"person": 0, "joint": 0, "frame": 0, "position": [0, 0, 1e999]}]}',
        "targets[0].position[2]",
        422,
    ),
    (b'{"text": "a", "duration": NaN}', "duration", 422),
    (b'{"text": "a", ', "body", 400),
    (b"\xff\xfe", "body", 400),
    (b"[1, 2]", "body", 422),
]


def assert_names_the_field(response, field, status):
    assert response.status_code == status, response.text
    error = response.json()["error"]
    assert error["code"] == status and field in error["message"], error
    assert error["request_id"] == response.headers["x-request-id"]


@pytest.mark.parametrize("body, field", BAD_REQUESTS, ids=[f"{i}-{f}" for i, (_, f) in enumerate(BAD_REQUESTS)])
def test_bad_requests_get_a_422_naming_the_field(client, body, field):
    assert_names_the_field(post(client, body), field, 422)


@pytest.mark.parametrize("content, field, status", RAW_BAD_REQUESTS)
def test_bad_json_gets_a_4xx_naming_the_field(client, content, field, status):
    response = client.post("/v1/motions", content=content, headers={"Content-Type": "application/json"})
    assert_names_the_field(response, field, status)


@pytest.mark.parametrize(
    "content_type",
    [
        "text/plain",
        "text/json",
        "application/x-www-form-urlencoded",
        "multipart/form-data; boundary=x",
        "application/jsonl",
    ],
)
def test_a_body_that_is_not_sent_as_json_is_a_415(client, content_type):
    response = client.post("/v1/motions", content=b'{"text": "a"}', headers={"Content-Type": content_type})
    assert_names_the_field(response, "body", 415)


def test_error_answers_stay_small_whatever_the_request_holds(client):
    many_keys = client.post("/v1/motions", json={"text": "a", **{f"key{i}": 1 for i in range(10_000)}})
    assert many_keys.status_code == 422 and len(many_keys.content) < 64 * 1024
    error = many_keys.json()["error"]
    assert error["message"].startswith("10000 fields break the contract") and len(error["fields"]) == 50
    long_names = client.post(
        "/v1/motions",
        json={"text": "a", "targets": [{"person": 0, "joint": "x" * 3000, "frame": 0, "position": [0, 1, 0]}] * 64},
    )
    assert long_names.status_code == 422 and len(long_names.content) < 64 * 1024
    assert "more characters" in long_names.json()["error"]["fields"][0]["rule"]
    long_id = client.get("/v1/jobs/" + "j" * 10_000)
    assert long_id.status_code == 404 and len(long_id.content) < 4096


def test_a_request_keeps_the_id_it_came_with_where_it_is_a_plain_token(client):
    given = client.post("/v1/motions", json={"text": "a", "persons": 99}, headers={"X-Request-ID": "gateway-42.a_b"})
    assert given.headers["x-request-id"] == "gateway-42.a_b" == given.json()["error"]["request_id"]
    assert given.headers.get_list("x-request-id") == ["gateway-42.a_b"]
    for unfit in ("a b", "x" * 65, "id\u00e9"):
        fresh = client.get("/healthz", headers={"X-Request-ID": unfit.encode("utf-8")})
        assert fresh.headers["x-request-id"] != unfit and len(fresh.headers["x-request-id"]) == 16


def test_a_body_without_a_content_type_is_a_415(client):
    request = client.build_request("POST", "/v1/motions", content=b'{"text": "a"}')
    assert "content-type" not in request.headers
    response = client.send(request)
    assert_names_the_field(response, "body", 415)
    assert "Content-Type: application/json" in response.json()["error"]["message"]


@pytest.mark.parametrize("content_type", ["application/json; charset=utf-8", "application/vnd.api+json"])
def test_json_media_types_are_parsed(client, content_type):
    response = client.post(
        "/v1/motions", content=b'{"text": "a", "steps": 2, "duration": 1}', headers={"Content-Type": content_type}
    )
    assert response.status_code == 200, response.text


def test_a_body_that_is_not_utf8_is_a_400_naming_the_body(client):
    response = client.post("/v1/motions", content=b'{"text": "\xff\xfe"}', headers={"Content-Type": "application/json"})
    assert_names_the_field(response, "body", 400)
    assert response.json()["error"]["fields"] == [
        {"field": "body", "rule": "the body must be valid JSON in UTF-8", "type": "json_invalid"}
    ]


def test_an_oversized_body_is_a_413_that_closes_the_connection(client):
    huge = json.dumps({"text": "a", "person_texts": ["b" * 400] * 1000}).encode()
    response = client.post("/v1/motions", content=huge, headers={"Content-Type": "application/json"})
    assert_names_the_field(response, "body", 413)
    assert response.headers["connection"] == "close"


def test_the_server_stays_healthy_after_bad_input(client):
    for body, _ in BAD_REQUESTS:
        post(client, body)
    assert client.get("/healthz").status_code == 200 and client.get("/readyz").status_code == 200
    assert post(client, {"text": "a person waves", "steps": 2, "duration": 1}).status_code == 200


def test_an_internal_error_is_a_500_with_the_logged_request_id(shipped_bundle, caplog):
    app = create_app(Settings(bundle=shipped_bundle))
    with TestClient(app, base_url=LOCAL, raise_server_exceptions=False) as client:

        def fail(calls):
            raise RuntimeError("the denoiser fell over")

        app.state.service.engine.denoisers.run = fail  # the light lane's sessions, in its batcher thread
        with caplog.at_level(logging.ERROR, logger="freemotion.service"):
            response = post(client, {"text": "a"})
        assert response.status_code == 500
        request_id = response.json()["error"]["request_id"]
        assert request_id == response.headers["x-request-id"] and request_id in response.json()["error"]["message"]
        assert any(request_id in record.getMessage() and record.exc_info for record in caplog.records)
        assert "the denoiser fell over" not in response.text  # internals stay in the log
        assert client.get("/healthz").status_code == 200


# ---------------------------------------------------------------- the other endpoints
def test_readyz_is_503_until_the_bundle_is_loaded(shipped_bundle):
    app = create_app(Settings(bundle=shipped_bundle))
    unstarted = TestClient(app, base_url=LOCAL)  # no `with`: the lifespan has not run
    assert unstarted.get("/healthz").status_code == 200
    assert unstarted.get("/readyz").status_code == 503
    assert post(unstarted, {"text": "a"}).status_code == 503
    with TestClient(app, base_url=LOCAL) as started:
        assert started.get("/readyz").json() == {"status": "ready"}


def test_capabilities(client, shipped_bundle):
    caps = client.get("/v1/capabilities").json()
    manifest = json.loads((shipped_bundle / MANIFEST).read_text())
    assert caps["fps"] == 20 and caps["joint_names"] == list(JOINT_NAMES) and caps["parents"] == list(PARENTS)
    assert caps["model"]["bundle_sha256"] == manifest["content_sha256"]
    assert caps["limits"]["max_persons"] == 8 and caps["limits"]["max_targets"] == 64
    assert caps["limits"]["max_duration"] == 60.0 and caps["limits"]["min_duration"] == 0.5
    assert caps["defaults"]["steps"] == manifest["sampler"]["steps"] and caps["defaults"]["duration"] == 4.0
    assert caps["defaults"]["guidance_interval"] == manifest["sampler"].get("guidance_interval")
    assert caps["defaults"]["partner_guidance"] == manifest["sampler"].get("partner_guidance", 1.0)
    assert caps["defaults"]["partner_intervals"] == manifest["sampler"].get("partner_intervals")
    assert set(caps["formats"]) == {"json", "glb", "bvh"}
    assert caps["limits"]["scene"] == {"max_abs_x": 100.0, "max_abs_z": 100.0, "min_y": 0.0, "max_y": 3.0}
    # The manifest's evaluation names files of the machine that measured it by absolute path: none is shown.
    assert absolute_paths(manifest["eval"]) and not absolute_paths(caps)
    assert caps["model"]["eval"]["config"] == manifest["eval"]["config"]


def absolute_paths(value) -> list[str]:
    if isinstance(value, dict):
        value = list(value.values())
    if isinstance(value, list):
        return [path for item in value for path in absolute_paths(item)]
    return [value] if isinstance(value, str) and value.startswith("/") else []


def test_settings_come_from_the_environment(shipped_bundle, monkeypatch):
    monkeypatch.setenv("FREEMOTION_BUNDLE", str(shipped_bundle))
    monkeypatch.setenv("FREEMOTION_MAX_PERSONS", "2")
    with TestClient(create_app(), base_url=LOCAL) as client:
        assert client.get("/v1/capabilities").json()["limits"]["max_persons"] == 2
        assert_names_the_field(post(client, {"text": "a", "persons": 3}), "persons", 422)


def test_metrics_count_requests_latency_and_errors_per_app(shipped_bundle):
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url=LOCAL) as client:
        post(client, {"text": "a person waves", "steps": 2, "duration": 1})
        post(client, {"text": ""})
        post(client, {"text": ""})
        text = client.get("/metrics").text
        assert 'freemotion_requests_total{code="200",method="POST",route="/v1/motions"} 1.0' in text
        assert 'freemotion_requests_total{code="422",method="POST",route="/v1/motions"} 2.0' in text
        assert 'freemotion_errors_total{code="422"} 2.0' in text
        assert 'freemotion_request_seconds_count{route="/v1/motions"} 3.0' in text
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url=LOCAL) as fresh:  # its own registry
        assert "freemotion_errors_total{" not in fresh.get("/metrics").text


def test_metrics_labels_come_from_fixed_sets(client):
    before = client.get("/metrics").text.count("\n")
    for i in range(40):
        client.request(f"M{i:05d}X", "/healthz")
        client.get(f"/no/such/path/{i}")
    text = client.get("/metrics").text
    assert 'method="OTHER",route="/healthz"' in text and 'route="unmatched"' in text
    assert "M00001X" not in text and "/no/such/path" not in text
    assert text.count("\n") - before < 40  # a few new series, not one per request


def test_openapi_names_the_keys_where_the_server_wants_them(shipped_bundle):
    settings = Settings(bundle=shipped_bundle, api_keys=["0" * 64])
    with TestClient(create_app(settings), base_url=LOCAL) as client:
        schema = client.get("/openapi.json").json()
    motions = schema["paths"]["/v1/motions"]["post"]
    assert {"401", "403"} <= set(motions["responses"]) and motions["security"]
    assert {"HTTPBearer", "APIKeyHeader"} <= set(schema["components"]["securitySchemes"])


def test_openapi_docs_work_offline(client):
    page = client.get("/docs")
    assert page.status_code == 200
    scripts = re.findall(r'<(?:script|link)[^>]+(?:src|href)="([^"]+)"', page.text)
    assert scripts and all(src.startswith("/") for src in scripts), scripts  # nothing from another host
    for src in scripts:
        asset = client.get(src)
        assert asset.status_code == 200 and len(asset.content) > 1000, src
    schema = client.get("/openapi.json").json()
    assert "/v1/motions" in schema["paths"] and "MotionRequest" in schema["components"]["schemas"]


def test_openapi_says_what_the_server_enforces(client):
    schema = client.get("/openapi.json").json()
    motions = schema["paths"]["/v1/motions"]["post"]["responses"]
    assert {"200", "400", "413", "415", "422", "429", "500", "503", "504"} <= set(motions)
    assert not {"401", "403"} & set(motions) and "securitySchemes" not in schema["components"]  # no keys here
    assert motions["422"]["content"]["application/json"]["schema"] == {"$ref": "#/components/schemas/ErrorBody"}
    assert "Retry-After" in motions["429"]["headers"] and "Retry-After" in motions["503"]["headers"]
    metrics = schema["paths"]["/metrics"]["get"]["responses"]["200"]["content"]
    assert list(metrics) == ["text/plain"]
    # Whole request schemas per person count, with a text or with segments: person_texts exactly that long (in
    # each segment too), targets among those persons, the duration at most max_duration.
    variants = {
        (v["properties"].get("persons", {}).get("const"), "segments" in v["required"]): v
        for v in schema["components"]["schemas"]["MotionRequest"]["anyOf"]
    }
    assert set(variants) == {(persons, timeline) for persons in (None, *range(1, 9)) for timeline in (False, True)}
    with_text, with_segments = variants[3, False], variants[3, True]
    assert with_text["properties"]["persons"]["maximum"] == 8
    assert [o["maximum"] for o in with_text["properties"]["steps"]["anyOf"] if "maximum" in o] == [200]
    texts = with_text["properties"]["person_texts"]["anyOf"][0]
    assert (texts["type"], texts["minItems"], texts["maxItems"]) == ("array", 3, 3)
    assert with_text["properties"]["duration"]["maximum"] == 60.0 and "text" in with_text["required"]
    targets = with_text["properties"]["targets"]["items"]["anyOf"]
    assert {t["properties"]["person"]["const"] for t in targets} == {0, 1, 2}
    segment = with_segments["properties"]["segments"]["items"]
    assert segment["properties"]["person_texts"]["anyOf"][0] == texts
    assert (segment["properties"]["duration"]["minimum"], segment["properties"]["duration"]["maximum"]) == (1, 10)
    assert "duration" not in with_segments["properties"] and with_segments["not"] == {"required": ["duration"]}
    assert re.search(visible_text_pattern(), "a") and not re.search(visible_text_pattern(), "\u200b \u0001\u3164\u2800")


# ---------------------------------------------------------------- the serving process
TORCH_FREE = """
import sys
sys.modules["torch"] = None  # any import of torch now fails
from fastapi.testclient import TestClient
from service.app import create_app
from service.settings import Settings

with TestClient(create_app(Settings(bundle=sys.argv[1])), base_url="http://localhost") as client:
    response = client.post("/v1/motions", json={"text": "two people shake hands", "persons": 2, "steps": 3,
                                                "duration": 1, "format": sys.argv[2]})
assert response.status_code == 200, response.text
loaded = [m for m in sys.modules if m.split(".")[0] == "torch" and sys.modules[m] is not None]
assert not loaded, loaded
print(len(response.content))
"""


@pytest.mark.parametrize("fmt", ["json", "glb"])
def test_the_serving_process_never_imports_torch(shipped_bundle, fmt):
    result = subprocess.run(
        [sys.executable, "-c", TORCH_FREE, str(shipped_bundle), fmt],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    assert int(result.stdout) > 1000


@pytest.mark.parametrize("name", [GENERATION, MANIFEST])
def test_a_changed_bundle_file_stops_the_app_from_starting(shipped_bundle, tmp_path, name):
    app = create_app(Settings(bundle=flipped_copy(shipped_bundle, tmp_path, name)))
    with pytest.raises(BundleError, match=name):
        with TestClient(app, base_url=LOCAL):
            pass


# ---------------------------------------------------------------- freemotion generate
def test_cli_generate_writes_each_format(shipped_bundle, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FREEMOTION_BUNDLE", str(shipped_bundle))
    args = [TEXT, "--persons", "2", "--seed", "7", "--steps", "5", "--duration", "1"]
    assert main(["generate", *args, "--out", str(tmp_path / "scene.json")]) == 0
    scene = MotionResponse.model_validate_json((tmp_path / "scene.json").read_text())
    assert len(scene.persons) == 2 and scene.seed == 7 and scene.frames == 20
    assert main(["generate", *args, "--out", str(tmp_path / "scene.glb")]) == 0
    assert (tmp_path / "scene.glb").read_bytes()[:4] == b"glTF"
    assert main(["generate", *args, "--out", str(tmp_path / "scene.zip")]) == 0
    assert len(zipfile.ZipFile(tmp_path / "scene.zip").namelist()) == 2
    assert "seed 7" in capsys.readouterr().out
    # The same engine as the service: the same request gives the same motion.
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url=LOCAL) as client:
        served = post(client, {"text": TEXT, "persons": 2, "seed": 7, "steps": 5, "duration": 1})
    assert without_timing(served) == json.dumps(
        {k: v for k, v in json.loads((tmp_path / "scene.json").read_text()).items() if k != "timing"}
    )


def test_cli_generate_takes_targets_and_the_mode(shipped_bundle, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FREEMOTION_BUNDLE", str(shipped_bundle))
    target = {"person": 1, "joint": "pelvis", "time": 0.8, "position": [1.0, 0.9, 1.5]}
    assert (
        main(
            [
                "generate",
                TEXT,
                "--persons",
                "2",
                "--seed",
                "3",
                "--steps",
                "5",
                "--duration",
                "1",
                "--mode",
                "parallel",
                "--contacts",
                "none",
                "--targets",
                json.dumps([target]),
                "--out",
                str(tmp_path / "scene.json"),
            ]
        )
        == 0
    )
    scene = MotionResponse.model_validate_json((tmp_path / "scene.json").read_text())
    assert scene.targets[0].error < 0.02 and scene.contacts == []
    assert "targets within" in capsys.readouterr().out
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url=LOCAL) as client:
        served = post(
            client,
            {
                "text": TEXT,
                "persons": 2,
                "seed": 3,
                "steps": 5,
                "duration": 1,
                "mode": "parallel",
                "contacts": "none",
                "targets": [target],
            },
        )
    assert served.json()["persons"] == json.loads((tmp_path / "scene.json").read_text())["persons"]
    with pytest.raises(SystemExit):
        main(["generate", TEXT, "--targets", "[{", "--out", str(tmp_path / "a.json")])
    with pytest.raises(SystemExit, match="targets"):
        main(["generate", TEXT, "--targets", '[{"joint": "pelvis"}]', "--out", str(tmp_path / "a.json")])


def test_cli_generate_refuses_bad_arguments_and_bad_bundles(shipped_bundle, tmp_path, monkeypatch):
    monkeypatch.setenv("FREEMOTION_BUNDLE", str(shipped_bundle))
    with pytest.raises(SystemExit, match="persons"):
        main(["generate", TEXT, "--persons", "0", "--out", str(tmp_path / "a.json")])
    with pytest.raises(SystemExit, match=r"\.zip"):
        main(["generate", TEXT, "--persons", "2", "--out", str(tmp_path / "a.bvh")])
    with pytest.raises(SystemExit, match="--out"):
        main(["generate", TEXT, "--out", str(tmp_path / "a.fbx")])
    monkeypatch.setenv("FREEMOTION_BUNDLE", str(flipped_copy(shipped_bundle, tmp_path, GENERATION)))
    with pytest.raises(SystemExit, match=GENERATION):
        main(["generate", TEXT, "--out", str(tmp_path / "a.json")])
