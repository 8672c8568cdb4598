"""The exported files in an importer nobody here wrote: Blender's own glTF and BVH importers, run headless
(Debian's blender package; tests/blender_import.py is the script Blender runs). Skipped where Blender is
absent; .ci/run installs it."""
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
pytestmark = pytest.mark.skipif(BLENDER is None, reason="Blender is not installed (Debian: apt-get install blender "
                                                        "python3-numpy)")
SCRIPT = __file__.replace("test_importers.py", "blender_import.py")


def blender_import(kind: str, data: bytes, tmp_path) -> dict:
    source, out = tmp_path / f"motion.{kind}", tmp_path / f"{kind}.json"
    source.write_bytes(data)
    done = subprocess.run([BLENDER, "--background", "--factory-startup", "--python-exit-code", "1", "--python",
                           SCRIPT, "--", kind, str(source), str(out), str(MODEL_FPS)],
                          capture_output=True, text=True, timeout=300)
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
    glb = blender_import("glb", write_glb(persons, MODEL_FPS, rotation_hints=hints, joint_names=RIGS["mixamo"]),
                         tmp_path)
    assert [a["name"] for a in glb["armatures"]] == ["person_1", "person_2"]
    bvh = blender_import("bvh", write_bvh(persons[0], MODEL_FPS, hints[0], RIGS["mixamo"]).encode(), tmp_path)
    for armature, joints in [*zip(glb["armatures"], persons), (bvh["armatures"][0], persons[0])]:
        assert sorted(armature["bones"]) == sorted(RIGS["mixamo"]) and "mixamorig:Hips" in armature["bones"]
        order = [armature["bones"].index(name) for name in RIGS["mixamo"]]
        assert joint_errors(np.array(armature["positions"])[:, order], joints).max() < TOLERANCE
