"""Motion on a user's own rig (issue 29): uploads, their refusals, and the retargeted motion in every format,
on the shipped bundle, with rigs the tests build (tests/rig_builder.py: an A-pose, bones along X, rest
rotations that are not identity, short legs and long arms, fingers and twist bones)."""

import base64
import io
import json
import re
import shutil
import subprocess
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fastapi.testclient import TestClient
from readers import GlbReader, bvhio_world_positions
from rig_builder import bvh_rig, glb_rig, joint_map, named_skeleton

from model.kinematics import fit_skeleton
from model.skeleton import JOINT_INDEX, JOINT_NAMES
from service.app import create_app
from service.client import Client, ServiceError
from service.formats.user_rig import UserRig, build_rig, plain
from service.rig_store import MemoryRigStore
from service.settings import Settings
from tools.redis_server import REDIS_SERVER, RedisServer

LOCAL = "http://localhost"
DIRECTION_TOLERANCE = 2.0  # degrees: the bar for every mapped bone on every frame
FOOT_TOLERANCE = 0.02  # metres: a planted foot of ours is one of the rig's, this close to its rest height
WALK = {"text": "a person walks forward", "seed": 11, "duration": 4}


@pytest.fixture(scope="module")
def client(shipped_bundle):
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url=LOCAL) as client:
        yield client


def upload(client, data: bytes, fmt: str = "glb", **extra):
    return client.post("/v1/rigs", json={"format": fmt, "data": base64.b64encode(data).decode(), **extra})


RIGS = {
    "mixamo-glb": (lambda: glb_rig("mixamo"), "glb", None),
    "ue5-glb": (lambda: glb_rig("ue5"), "glb", None),
    "custom-glb": (lambda: glb_rig("custom"), "glb", joint_map("custom")),
    "mixamo-bvh": (lambda: bvh_rig("mixamo").encode(), "bvh", None),
    "vrm-glb": (lambda: glb_rig("vrm"), "glb", None),
}


@pytest.fixture(scope="module")
def uploaded(client):
    """Each test rig, uploaded: its answer."""
    answers = {}
    for name, (make, fmt, mapping) in RIGS.items():
        response = upload(client, make(), fmt, **({"joint_map": mapping} if mapping else {}))
        assert response.status_code == 201, response.text
        answers[name] = response.json()
    return answers


@pytest.fixture(scope="module")
def ours(client):
    response = client.post("/v1/motions", json=WALK)
    assert response.status_code == 200
    return response.json()


# ---------------------------------------------------------------- the test rigs are unlike ours
def test_the_test_rig_has_rest_rotations_bone_axes_and_proportions_unlike_ours():
    rig = build_rig("glb", glb_rig("mixamo"))
    index = {name: j for j, name in enumerate(rig.names)}
    identity = [np.allclose(r, np.eye(3), atol=1e-3) for r in rig.rest_rotations]
    assert not any(identity)
    for j, parent in enumerate(rig.parents):  # each bone runs along its parent's local X axis
        if parent >= 0 and rig.names[j] in {f"mixamorig:{n}" for n in ("LeftLeg", "LeftForeArm", "RightHand")}:
            bone = rig.rest_positions[j] - rig.rest_positions[parent]
            assert rig.rest_rotations[parent][:, 0] @ bone / np.linalg.norm(bone) == pytest.approx(1.0)

    def apart(a: str, b: str) -> float:
        rest = rig.rest_positions
        return float(np.linalg.norm(rest[index[f"mixamorig:{a}"]] - rest[index[f"mixamorig:{b}"]]))

    legs, arm = apart("LeftFoot", "LeftLeg"), apart("LeftHand", "LeftArm")
    assert legs < 0.40 and arm > 0.6  # our shin 0.40 m, our arm 0.51 m
    assert {"mixamorig:LeftHandIndex3", "mixamorig:LeftForeArmTwist"} <= set(rig.names)


# ---------------------------------------------------------------- uploads
def test_uploads_map_the_known_conventions_and_an_explicit_joint_map(uploaded, client):
    for name, answer in uploaded.items():
        assert len(answer["mapped"]) == 22 and len(answer["id"]) == 32, name
        assert set(answer["mapped"].values()) | set(answer["unmapped"]) == set(answer["joints"])
    assert uploaded["mixamo-glb"]["convention"] == "mixamo"
    assert uploaded["mixamo-glb"]["mapped"]["left_knee"] == "mixamorig:LeftLeg"
    assert "mixamorig:LeftHandIndex1" in uploaded["mixamo-glb"]["unmapped"]
    assert uploaded["ue5-glb"]["convention"] == "ue"
    assert uploaded["ue5-glb"]["mapped"]["spine3"] == "spine_05" and "spine_04" in uploaded["ue5-glb"]["unmapped"]
    assert uploaded["ue5-glb"]["mapped"]["right_wrist"] == "hand_r"
    assert uploaded["custom-glb"]["convention"] == "joint_map"
    assert uploaded["vrm-glb"]["convention"] == "vrm" and uploaded["vrm-glb"]["mapped"]["spine3"] == "J_Bip_spine2"
    again = upload(client, glb_rig("mixamo"))  # the same file is the same rig
    assert again.status_code == 201 and again.json()["id"] == uploaded["mixamo-glb"]["id"]
    held = client.get(f"/v1/rigs/{uploaded['ue5-glb']['id']}")
    assert held.status_code == 200 and held.json() == uploaded["ue5-glb"]
    assert client.get("/v1/rigs/" + "0" * 32).status_code == 404


def test_capabilities_name_the_conventions_and_the_upload_limit(client):
    capabilities = client.get("/v1/capabilities").json()
    assert capabilities["rig_conventions"] == ["mixamo", "ue", "vrm", "smpl"]
    assert capabilities["limits"]["max_rig_bytes"] == Settings().max_rig_bytes


def test_names_are_compared_across_namespaces_and_three_js_stripping():
    assert plain("mixamorig:LeftUpLeg") == plain("mixamorigLeftUpLeg") == plain("LeftUpLeg") == "leftupleg"
    assert plain("Armature|thigh_l") == "thighl" and plain("L_Hip") == "lhip"


@pytest.mark.parametrize(
    "make, fmt, field, words",
    [
        (lambda: bvh_rig("mixamo", leave_out=("legL",)), "bvh", "data", "left_knee"),
        (lambda: glb_rig("mixamo", skin=False), "glb", "data", "no skin"),
        (lambda: b"glTF not really", "glb", "data", "not a GLB"),
        (lambda: b"HIERARCHY\nROOT Hips\n{ OFFSET 0 0 0 }\n", "bvh", "data", "skeleton"),
        (lambda: b"\xff\xfe", "bvh", "data", "BVH"),
        (lambda: glb_rig("custom"), "glb", "data", "joint_map"),
        (
            lambda: re.sub(r"(JOINT mixamorig:LeftLeg\n\s*\{\n\s*OFFSET) [^\n]*", r"\1 0 0 0", bvh_rig("mixamo")),
            "bvh",
            "data",
            "same place",
        ),
    ],
)
def test_a_rig_that_cannot_take_the_motion_is_a_422_with_the_reason(client, make, fmt, field, words):
    data = make()
    response = upload(client, data if isinstance(data, bytes) else data.encode(), fmt)
    assert response.status_code == 422, response.text
    error = response.json()["error"]
    assert words in error["message"] and error["fields"][0]["field"] == field, error


@pytest.mark.parametrize(
    "body, field",
    [
        ({"format": "glb", "data": "not base64!"}, "data"),
        ({"format": "fbx", "data": "AAAA"}, "format"),
        (
            {"format": "glb", "data": base64.b64encode(glb_rig("custom")).decode(), "joint_map": {"knee": "Bone01"}},
            "joint_map.knee.[key]",
        ),
        (
            {"format": "glb", "data": base64.b64encode(glb_rig("custom")).decode(), "joint_map": {"left_knee": "Nope"}},
            "joint_map.left_knee",
        ),
        ({"format": "glb", "data": "AAAA", "extra": 1}, "extra"),
    ],
)
def test_bad_upload_fields_are_422s_naming_them(client, body, field):
    response = client.post("/v1/rigs", json=body)
    assert response.status_code == 422, response.text
    assert response.json()["error"]["fields"][0]["field"] == field, response.json()


def test_an_upload_past_max_rig_bytes_is_a_413(shipped_bundle):
    client = TestClient(create_app(Settings(bundle=shipped_bundle, max_rig_bytes=4096)), base_url=LOCAL)
    big = base64.b64encode(bytes(8000)).decode()
    response = client.post("/v1/rigs", json={"format": "glb", "data": big})
    assert response.status_code == 413 and "max_rig_bytes" in response.json()["error"]["message"]
    huge = client.post("/v1/rigs", json={"format": "glb", "data": "A" * 200_000})  # past the body's own limit
    assert huge.status_code == 413


def test_a_motion_naming_an_unknown_rig_or_both_rigs_is_a_422(client, uploaded):
    unknown = client.post("/v1/motions", json={**WALK, "rig_id": "f" * 32})
    assert unknown.status_code == 422 and unknown.json()["error"]["fields"][0]["field"] == "rig_id"
    both = client.post("/v1/motions", json={**WALK, "rig": "mixamo", "rig_id": uploaded["mixamo-glb"]["id"]})
    assert both.status_code == 422 and "not both" in both.json()["error"]["message"]
    bad = client.post("/v1/jobs", json={**WALK, "rig_id": "nope"})
    assert bad.status_code == 422 and bad.json()["error"]["fields"][0]["field"] == "rig_id"


def test_the_memory_store_is_bounded_and_forgets_after_its_ttl():
    import asyncio

    store = MemoryRigStore(max_rigs=2, ttl=0.2)
    rigs = [UserRig(f"{i:032x}", "bvh", "smpl", ("a",), (-1,), np.eye(3)[None], np.zeros((1, 3)), {}) for i in range(3)]

    async def run():
        for rig in rigs:
            await store.put(rig)
        held = [await store.get(rig.id) is not None for rig in rigs]
        time.sleep(0.3)
        return held, await store.get(rigs[2].id)

    held, expired = asyncio.run(run())
    assert held == [False, True, True] and expired is None


# ---------------------------------------------------------------- the motion on the rig
def rig_positions(client, rig_id: str, fmt: str = "json", **extra):
    response = client.post("/v1/motions", json={**WALK, "rig_id": rig_id, "format": fmt, **extra})
    assert response.status_code == 200, response.text
    return response


def bone_angles(positions, names, ours_joints, mapping):
    """Per mapped bone of the rig (its joint to the next mapped joint down the chain), the angle in
    degrees between its world direction and ours on every frame."""
    rig = {name: j for j, name in enumerate(names)}
    angles = {}
    for our_parent, our_child in (
        (JOINT_NAMES[p], JOINT_NAMES[c])
        for c, p in enumerate([-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19])
        if p >= 0
    ):
        if our_parent in ("pelvis", "spine3") and our_child not in ("spine1", "neck"):
            continue  # a branching joint's bone is the one down its chain; the others start its children
        theirs = positions[:, rig[mapping[our_child]]] - positions[:, rig[mapping[our_parent]]]
        mine = ours_joints[:, JOINT_INDEX[our_child]] - ours_joints[:, JOINT_INDEX[our_parent]]
        cos = np.sum(theirs * mine, -1) / np.linalg.norm(theirs, axis=-1) / np.linalg.norm(mine, axis=-1)
        angles[our_parent + "-" + our_child] = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))
    return angles


@pytest.mark.parametrize("rig", list(RIGS))
def test_every_mapped_bone_follows_our_direction_on_every_frame(client, uploaded, ours, rig):
    served = rig_positions(client, uploaded[rig]["id"]).json()
    assert served["joint_names"] == uploaded[rig]["joints"] and served["id"] == ours["id"]
    positions = np.array(served["persons"][0]["joints"])
    assert positions.shape == (ours["frames"], len(served["joint_names"]), 3)
    angles = bone_angles(
        positions, served["joint_names"], np.array(ours["persons"][0]["joints"]), uploaded[rig]["mapped"]
    )
    assert len(angles) == 17  # 21 bones less those from the pelvis to the hips and from spine3 to the collars
    worst = max(a.max() for a in angles.values())
    assert worst < DIRECTION_TOLERANCE, {bone: round(float(a.max()), 3) for bone, a in angles.items()}


def test_unmapped_bones_keep_their_rest(client, uploaded):
    served = rig_positions(client, uploaded["mixamo-glb"]["id"]).json()
    names, positions = served["joint_names"], np.array(served["persons"][0]["joints"])
    rest = {name: p for _, name, _, p in named_skeleton("mixamo")}
    pairs = (("LeftHandIndex3", "LeftHandIndex1"), ("RightArmTwist", "RightArm"), ("HeadTop_End", "Head"))
    for finger, hand in ((f"mixamorig:{a}", f"mixamorig:{b}") for a, b in pairs):
        # An unmapped bone turns with its parent only: its distance from a joint on its chain stays the rest's.
        length = np.linalg.norm(positions[:, names.index(finger)] - positions[:, names.index(hand)], axis=-1)
        np.testing.assert_allclose(length, np.linalg.norm(rest[finger] - rest[hand]), atol=1e-6)


def test_feet_stay_on_the_floor_and_root_travel_scales_with_leg_length(client, uploaded, ours):
    served = rig_positions(client, uploaded["mixamo-glb"]["id"]).json()
    names, positions = served["joint_names"], np.array(served["persons"][0]["joints"])
    mine = np.array(ours["persons"][0]["joints"])
    rig = build_rig("glb", glb_rig("mixamo"))
    m = rig.mapping
    rig_leg = np.mean(
        [
            np.linalg.norm(rig.rest_positions[m[f"{s}_knee"]] - rig.rest_positions[m[f"{s}_hip"]])
            + np.linalg.norm(rig.rest_positions[m[f"{s}_ankle"]] - rig.rest_positions[m[f"{s}_knee"]])
            for s in ("left", "right")
        ]
    )
    fit = fit_skeleton(mine)
    our_leg = np.mean(
        [
            np.linalg.norm(fit.offsets[JOINT_INDEX[f"{s}_knee"]])
            + np.linalg.norm(fit.offsets[JOINT_INDEX[f"{s}_ankle"]])
            for s in ("left", "right")
        ]
    )
    pelvis = names.index(uploaded["mixamo-glb"]["mapped"]["pelvis"])
    travel = np.linalg.norm(positions[-1, pelvis, [0, 2]] - positions[0, pelvis, [0, 2]])
    our_travel = np.linalg.norm(mine[-1, 0, [0, 2]] - mine[0, 0, [0, 2]])
    assert our_travel > 1.0 and travel / our_travel == pytest.approx(rig_leg / our_leg, rel=1e-3)
    rest = {name: p for _, name, _, p in named_skeleton("mixamo")}
    for foot in ("left_ankle", "left_foot", "right_ankle", "right_foot"):
        ours_height = mine[:, JOINT_INDEX[foot], 1]
        planted = ours_height < ours_height.min() + 0.015  # our foot on the floor
        theirs = positions[:, names.index(uploaded["mixamo-glb"]["mapped"][foot]), 1]
        rest_height = rest[uploaded["mixamo-glb"]["mapped"][foot]][1]
        assert planted.sum() >= 5
        assert np.abs(theirs[planted] - rest_height).max() < FOOT_TOLERANCE, foot
        assert theirs.min() > rest_height - FOOT_TOLERANCE, foot  # never through the floor


def test_the_glb_animates_the_rigs_own_nodes_with_the_jsons_world_positions(client, uploaded):
    rig_id = uploaded["ue5-glb"]["id"]
    served = rig_positions(client, rig_id).json()
    names, positions = served["joint_names"], np.array(served["persons"][0]["joints"])
    reader = GlbReader(rig_positions(client, rig_id, "glb").content)
    gltf = reader.gltf
    skin = gltf.skins[0]
    assert [gltf.nodes[n].name for n in skin.joints] == names
    animated = {gltf.nodes[node].name for node, _ in reader.tracks}
    assert animated == set(uploaded["ue5-glb"]["mapped"].values())  # unmapped bones: no track, their rest
    frames = len(next(iter(reader.tracks.values()))[0])
    assert frames == served["frames"] + 1  # the end instant's pose, as our own GLB has
    rebuilt = np.array([[reader.world(n, f)[:3, 3] for n in skin.joints] for f in range(frames - 1)])
    assert np.abs(rebuilt - positions).max() < 1e-3
    rest_rotation = np.array(gltf.nodes[skin.joints[names.index("thigh_l")]].rotation)
    assert abs(rest_rotation[3]) < 0.999  # the rig's own rest, not identity


def test_the_bvh_has_the_rigs_hierarchy_and_the_jsons_world_positions(client, uploaded, tmp_path):
    rig_id = uploaded["mixamo-bvh"]["id"]
    served = rig_positions(client, rig_id).json()
    text = rig_positions(client, rig_id, "bvh").text
    assert text.startswith("HIERARCHY\nROOT mixamorig:Hips") and "JOINT mixamorig:LeftHandIndex3" in text
    rebuilt = bvhio_world_positions(text, tmp_path / "rig.bvh", served["joint_names"])
    assert np.abs(rebuilt - np.array(served["persons"][0]["joints"])).max() < 1e-3
    two = rig_positions(client, uploaded["mixamo-glb"]["id"], "bvh", text="two people shake hands", persons=2)
    assert zipfile.ZipFile(io.BytesIO(two.content)).namelist() == ["person_1.bvh", "person_2.bvh"]


def test_a_job_with_a_rig_id_returns_the_motion_on_the_rig(client, uploaded):
    rig = uploaded["mixamo-glb"]
    created = client.post("/v1/jobs", json={**WALK, "rig_id": rig["id"]})
    assert created.status_code == 202, created.text
    for _ in range(600):
        status = client.get(created.headers["Location"]).json()
        if status["status"] == "done":
            break
        time.sleep(0.05)
    assert status["result"]["joint_names"] == rig["joints"]


def test_with_a_redis_job_store_a_rig_uploaded_to_one_server_serves_on_another(shipped_bundle):
    if REDIS_SERVER is None:
        pytest.skip("redis-server is not installed (Debian: apt-get install redis-server)")
    with RedisServer() as server:
        settings = Settings(bundle=shipped_bundle, job_store=server.url(5), max_rigs=2)
        with (
            TestClient(create_app(settings), base_url=LOCAL) as a,
            TestClient(create_app(settings), base_url=LOCAL) as b,
        ):
            answers = [upload(a, glb_rig(naming)).json() for naming in ("mixamo", "ue5")]
            served = b.post("/v1/motions", json={**WALK, "duration": 1, "rig_id": answers[0]["id"]})
            assert served.status_code == 200 and served.json()["joint_names"] == answers[0]["joints"]
            assert b.get(f"/v1/rigs/{answers[1]['id']}").json() == answers[1]
            assert upload(b, bvh_rig("mixamo").encode(), "bvh").status_code == 201  # a third: the oldest goes
            assert a.get(f"/v1/rigs/{answers[0]['id']}").status_code == 404
            assert server.client(5).zcard("freemotion:rigs") == 2
            assert 0 < server.client(5).pttl(f"freemotion:rig:{answers[1]['id']}") <= settings.rig_ttl * 1000


def test_the_client_uploads_a_rig_and_puts_a_motion_on_it(client, tmp_path):
    path = tmp_path / "hero.glb"
    path.write_bytes(glb_rig("ue5"))
    typed = Client(LOCAL)
    typed.http.close()
    typed.http = client  # a TestClient is an httpx.Client: the typed client's calls go to the app in process
    rig = typed.upload_rig(path)
    assert rig.convention == "ue" and rig.mapped["left_knee"] == "calf_l"
    motion = typed.generate(**{**WALK, "duration": 1}, rig_id=rig.id)
    assert motion.joint_names == rig.joints and motion.rig_id == rig.id
    with pytest.raises(ServiceError) as refused:
        typed.upload_rig(bvh_rig("mixamo", leave_out=("legR",)).encode(), "bvh")
    assert refused.value.status == 422 and "right_knee" in refused.value.message
    with pytest.raises(ServiceError) as invalid:  # refused before it is sent
        typed.upload_rig(b"x", "fbx")
    assert invalid.value.fields[0]["field"] == "format"


def test_the_readme_and_the_api_doc_show_an_upload_and_a_request_with_a_rig_id():
    root = Path(__file__).resolve().parents[1]
    for doc in (root / "README.md", root / "docs" / "api.md"):
        text = doc.read_text()
        assert "localhost:8000/v1/rigs" in text and "rig_id" in text and "base64 -w0 hero.glb" in text, doc
    assert "upload_rig" in (root / "docs" / "api.md").read_text()


VALIDATOR = Path(__file__).with_name("gltf_validator")  # `npm ci` there installs the Khronos validator


@pytest.mark.skipif(
    not (VALIDATOR / "node_modules" / "gltf-validator").is_dir() or shutil.which("node") is None,
    reason="the glTF-Validator is not installed: npm ci --prefix tests/gltf_validator",
)
def test_the_khronos_gltf_validator_finds_no_error_in_a_glb_on_a_rig(client, uploaded, tmp_path):
    path = tmp_path / "two.glb"
    path.write_bytes(
        rig_positions(client, uploaded["ue5-glb"]["id"], "glb", text="two people shake hands", persons=2).content
    )
    done = subprocess.run(
        ["node", str(VALIDATOR / "validate.js"), str(path)], capture_output=True, text=True, timeout=120, check=True
    )
    report = json.loads(done.stdout.splitlines()[0])
    assert report["errors"] == 0 and report["warnings"] == 0, report


def test_a_progress_stream_with_a_rig_id_ends_with_the_motion_on_the_rig(client, uploaded):
    rig = uploaded["custom-glb"]
    with client.stream(
        "POST",
        "/v1/motions",
        json={**WALK, "duration": 1, "rig_id": rig["id"]},
        headers={"Accept": "text/event-stream"},
    ) as response:
        assert response.status_code == 200
        text = "".join(response.iter_text())
    result = text.split("event: result")[1].split("data: ", 1)[1].split("\n")[0]
    assert json.loads(result)["joint_names"] == rig["joints"]
