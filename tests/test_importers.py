"""The exported files in an importer nobody here wrote: Blender's own glTF and BVH importers, run headless
(Debian's blender package; tests/blender_import.py is the script Blender runs). Skipped where Blender is
absent; .ci/run installs it."""

import base64
import json
import shutil
import subprocess

import numpy as np
import pytest
from test_formats import TOLERANCE, corpus_persons, joint_errors

from model.features import MODEL_FPS
from model.skeleton import JOINT_NAMES
from service.formats.bvh import write_bvh
from service.formats.glb import write_glb
from service.formats.rigs import RIGS

BLENDER = shutil.which("blender")
pytestmark = pytest.mark.skipif(
    BLENDER is None, reason="Blender is not installed (Debian: apt-get install blender python3-numpy)"
)
SCRIPT = __file__.replace("test_importers.py", "blender_import.py")


def blender_import(kind: str, data: bytes, tmp_path) -> dict:
    source, out = tmp_path / f"motion.{kind}", tmp_path / f"{kind}.json"
    source.write_bytes(data)
    done = subprocess.run(
        [
            BLENDER,
            "--background",
            "--factory-startup",
            "--python-exit-code",
            "1",
            "--python",
            SCRIPT,
            "--",
            kind,
            str(source),
            str(out),
            str(MODEL_FPS),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    return json.loads(out.read_text())


@pytest.fixture(scope="module")
def handshake():
    return corpus_persons("shake_hands")


def imported_joints(armature: dict, prefix: str = "") -> np.ndarray:
    """(F, 22, 3) in our joint order, by bone name."""
    order = [armature["bones"].index(prefix + name) for name in JOINT_NAMES]
    return np.array(armature["positions"])[:, order]


def test_blender_imports_a_two_person_glb_as_two_armatures(handshake, tmp_path):
    persons = [joints for joints, _ in handshake]
    scene = blender_import("glb", write_glb(persons, MODEL_FPS, rotation_hints=[r for _, r in handshake]), tmp_path)
    armatures = scene["armatures"]
    assert [a["name"] for a in armatures] == ["person_1", "person_2"]
    for k, (armature, joints) in enumerate(zip(armatures, persons)):
        prefix = f"person_{k + 1}_"
        assert len(armature["bones"]) == len(JOINT_NAMES) and armature["action"]
        assert armature["meshes"] == [f"person_{k + 1}_body"]
        imported = imported_joints(armature, prefix)
        assert imported.shape == joints.shape  # one Blender frame per frame of the clip
        assert joint_errors(imported, joints).max() < TOLERANCE


def test_blender_imports_the_bvh(handshake, tmp_path):
    joints, rotations = handshake[0]
    (armature,) = blender_import("bvh", write_bvh(joints, MODEL_FPS, rotations).encode(), tmp_path)["armatures"]
    imported = imported_joints(armature)
    assert imported.shape == joints.shape
    assert joint_errors(imported, joints).max() < TOLERANCE


def test_blender_finds_the_mixamo_bones(handshake, tmp_path):
    """The mixamo rig: Blender's importers name the bones as Mixamo does, one armature a person."""
    persons, hints = [joints for joints, _ in handshake], [r for _, r in handshake]
    glb = blender_import(
        "glb", write_glb(persons, MODEL_FPS, rotation_hints=hints, joint_names=RIGS["mixamo"]), tmp_path
    )
    assert [a["name"] for a in glb["armatures"]] == ["person_1", "person_2"]
    bvh = blender_import("bvh", write_bvh(persons[0], MODEL_FPS, hints[0], RIGS["mixamo"]).encode(), tmp_path)
    for armature, joints in [*zip(glb["armatures"], persons), (bvh["armatures"][0], persons[0])]:
        assert sorted(armature["bones"]) == sorted(RIGS["mixamo"]) and "mixamorig:Hips" in armature["bones"]
        order = [armature["bones"].index(name) for name in RIGS["mixamo"]]
        assert joint_errors(np.array(armature["positions"])[:, order], joints).max() < TOLERANCE


@pytest.fixture(scope="module")
def on_the_rigs(shipped_bundle):
    """Motion on two uploaded test rigs (tests/rig_builder.py): a handshake of two persons on UE5's mannequin
    names in a GLB, a walk on Mixamo's in a BVH; per format the JSON answer and the file."""
    from fastapi.testclient import TestClient
    from rig_builder import bvh_rig, glb_rig

    from service.app import create_app
    from service.settings import Settings

    bodies = {
        "glb": {"text": "two people shake hands", "persons": 2, "seed": 5, "duration": 2},
        "bvh": {"text": "a person walks forward", "seed": 5, "duration": 2},
    }
    served = {}
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url="http://localhost") as client:
        for fmt, data in (("glb", glb_rig("ue5")), ("bvh", bvh_rig("mixamo").encode())):
            upload = client.post("/v1/rigs", json={"format": fmt, "data": base64.b64encode(data).decode()})
            assert upload.status_code == 201, upload.text
            request = {**bodies[fmt], "rig_id": upload.json()["id"]}
            served[fmt] = (
                client.post("/v1/motions", json=request).json(),
                client.post("/v1/motions", json={**request, "format": fmt}).content,
            )
    return served


@pytest.mark.parametrize("kind", ["glb", "bvh"])
def test_blender_plays_the_motion_on_the_users_rig_where_the_json_puts_it(on_the_rigs, kind, tmp_path):
    served, data = on_the_rigs[kind]
    armatures = blender_import(kind, data, tmp_path)["armatures"]
    assert len(armatures) == len(served["persons"])  # one armature a person
    for armature, person in zip(armatures, served["persons"]):
        assert sorted(armature["bones"]) == sorted(served["joint_names"]) and armature["action"]
        order = [armature["bones"].index(name) for name in served["joint_names"]]
        imported = np.array(armature["positions"])[:, order]
        joints = np.array(person["joints"])
        assert len(imported) >= len(joints)  # the GLB has one key more: the clip's end instant
        assert joint_errors(imported[: len(joints)], joints).max() < TOLERANCE
