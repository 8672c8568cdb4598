"""GLB and BVH export on real corpus motion, read back by independent readers (pygltflib, bvhio)."""

import io
import json
import re
import shutil
import stat
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from readers import GlbReader, bvhio_world_positions, quaternion_to_matrix

from model.data.corpus.build import clip_features, find_generator
from model.features import MODEL_FPS, features_to_joints, features_to_rotations
from model.kinematics import (
    CHILDREN,
    TARGET_FADE,
    best_rotation,
    fit_skeleton,
    reach_targets,
    swing,
)
from model.skeleton import (
    BONES,
    JOINT_INDEX,
    JOINT_NAMES,
    NUM_JOINTS,
    PARENTS,
    STANDARD_OFFSETS,
    axis_angle_to_matrix,
    bone_lengths,
    forward_kinematics,
    rot_x,
    rot_y,
    rot_z,
)
from service.formats.bvh import matrix_to_euler_zyx, write_bvh, write_bvh_zip
from service.formats.glb import matrix_to_quaternion, write_glb
from service.formats.rigs import RIGS

TOLERANCE = 0.02  # metres: the bar for every exported format
FRAMES = 4 * MODEL_FPS  # the service's default 4 s


def corpus_persons(kind: str, seed: int = 3):
    """[(joints (T, 22, 3), local rotations (T, 21, 3, 3))] of one generated scene, canonical frame."""
    features = clip_features(find_generator(kind)(np.random.default_rng(seed), MODEL_FPS))
    return [(features_to_joints(f)[:FRAMES].astype(np.float64), features_to_rotations(f)[:FRAMES]) for f in features]


def wobble_bones(joints, rng, relative=0.0075):
    """Joints whose every bone length varies by `relative` (std) from frame to frame, like network
    output (0.75 %: 3 mm on a thigh); directions are kept and the tree is rebuilt from the pelvis.
    The fit error is this mismatch summed along nearly straight chains: at 1 % the ankles reach ~1.9 cm."""
    noisy = joints.copy()
    for parent, child in BONES:
        bone = joints[:, child] - joints[:, parent]
        noisy[:, child] = noisy[:, parent] + bone * (1.0 + rng.normal(scale=relative, size=(len(bone), 1)))
    return noisy


@pytest.fixture(scope="module")
def walk():
    return corpus_persons("walk")[0]


@pytest.fixture(scope="module")
def handshake():
    return corpus_persons("shake_hands")


@pytest.fixture(scope="module")
def noisy_handshake(handshake):
    rng = np.random.default_rng(7)
    return [wobble_bones(joints, rng) for joints, _ in handshake]


def joint_errors(a, b):
    return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)


# ---------------------------------------------------------------- skeleton fit
def test_rotation_helpers():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    turned = np.einsum("tij,tj->ti", swing(a, b), a)
    np.testing.assert_allclose(
        turned / np.linalg.norm(turned, axis=-1, keepdims=True),
        b / np.linalg.norm(b, axis=-1, keepdims=True),
        atol=1e-9,
    )
    flipped = swing(a[:1], -a[:1])[0]  # opposite directions: a half turn, still a rotation
    np.testing.assert_allclose(flipped @ a[0], -a[0], atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(flipped), 1.0, atol=1e-9)
    rest = rng.normal(size=(3, 3))
    truth = axis_angle_to_matrix(rng.normal(size=(20, 3)))
    np.testing.assert_allclose(best_rotation(rest, np.einsum("tij,kj->tki", truth, rest)), truth, atol=1e-9)


@pytest.mark.parametrize("use_hint", [True, False])
def test_fit_is_exact_on_a_rigid_skeleton(walk, use_hint):
    joints, hint = walk
    fit = fit_skeleton(joints, hint if use_hint else None)
    assert fit.rotations.shape == (FRAMES, NUM_JOINTS, 3, 3)
    assert joint_errors(fit.joints(), joints).max() < 1e-5
    # Offsets: the standard rest directions at the person's bone lengths (the corpus skeleton is the
    # standard one; the branching bones' mean layout recovers it to the float32 data's precision).
    np.testing.assert_allclose(np.linalg.norm(fit.offsets[1:], axis=-1), bone_lengths(joints).mean(0), atol=1e-6)
    unit = lambda v: v / np.linalg.norm(v, axis=-1, keepdims=True)  # noqa: E731
    np.testing.assert_allclose(unit(fit.offsets[1:]), unit(STANDARD_OFFSETS[1:]), atol=1e-6)
    leaves = [j for j in range(NUM_JOINTS) if not CHILDREN[j]]
    if use_hint:  # the corpus rotations are recovered, twists and leaves included
        np.testing.assert_allclose(fit.rotations[:, 1:], hint, atol=1e-4)
    else:
        np.testing.assert_allclose(
            fit.rotations[:, leaves], np.broadcast_to(np.eye(3), (FRAMES, len(leaves), 3, 3)), atol=1e-12
        )


def test_fit_on_wobbling_bone_lengths(handshake, noisy_handshake):
    for (_, hint), joints in zip(handshake, noisy_handshake):
        fit = fit_skeleton(joints, hint)
        error = joint_errors(fit.joints(), joints)
        assert error.max() < TOLERANCE and error.mean() < 0.005
        # Single-child joints aim their bone exactly: the child's residual lies along the fitted bone.
        positions = fit.joints()
        for j in range(NUM_JOINTS):
            if len(CHILDREN[j]) == 1:
                c = CHILDREN[j][0]
                bone = positions[:, c] - positions[:, j]
                aim = joints[:, c] - positions[:, j]
                sine = np.linalg.norm(np.cross(bone, aim), axis=-1) / (
                    np.linalg.norm(bone, axis=-1) * np.linalg.norm(aim, axis=-1)
                )
                assert sine.max() < 1e-9, JOINT_NAMES[j]
        # Errors grow along a chain by no more than each bone's length mismatch (triangle inequality):
        # nothing is lost beyond what fixed bone lengths make unavoidable.
        mismatch = np.abs(bone_lengths(joints) - np.linalg.norm(fit.offsets[1:], axis=-1))
        for b, (parent, child) in enumerate(BONES):
            if len(CHILDREN[parent]) == 1:
                assert np.all(error[:, child] <= error[:, parent] + mismatch[:, b] + 1e-9), JOINT_NAMES[child]


def test_fit_is_exact_for_a_person_built_unlike_the_standard_skeleton(walk):
    """The branching bones (hips, spine, neck, collars) take the person's own layout: network output
    rarely has the standard hip width or collar height, and a fixed layout would miss it every frame."""
    joints, hint = walk
    offsets = STANDARD_OFFSETS.copy()
    for name, change in (
        ("left_hip", [0.03, -0.02, 0.01]),
        ("right_hip", [-0.03, -0.02, 0.01]),
        ("left_collar", [0.0, -0.04, 0.02]),
        ("right_collar", [0.0, -0.04, 0.02]),
    ):
        offsets[JOINT_INDEX[name]] += change
    rotations = np.concatenate([fit_skeleton(joints, hint).rotations[:, :1], hint], axis=1)
    built = forward_kinematics(rotations, joints[:, 0], offsets)[0]
    assert joint_errors(fit_skeleton(built, hint).joints(), built).max() < 1e-6


def test_reach_targets_meets_them_locally_on_the_rigid_skeleton(walk):
    joints, hint = walk
    fit = fit_skeleton(joints, hint)
    start = fit.joints()
    targets = [
        (40, JOINT_INDEX["right_wrist"], start[40, JOINT_INDEX["right_wrist"]] + [0.04, 0.03, -0.02]),
        (40, JOINT_INDEX["left_foot"], start[40, JOINT_INDEX["left_foot"]] + [0.0, 0.03, 0.03]),
        (60, 0, start[60, 0] + [0.05, 0.0, -0.04]),
        (61, 0, start[61, 0] + [0.05, 0.0, -0.04]),
    ]  # a trajectory: no fade between its frames
    reached = reach_targets(fit, targets).joints()
    for frame, joint, position in targets:
        assert np.linalg.norm(reached[frame, joint] - position) < 1e-3
    np.testing.assert_allclose(bone_lengths(reached), bone_lengths(start), atol=1e-9)  # still rigid
    changed = joint_errors(reached, start).max(axis=1)
    assert changed[: 40 - TARGET_FADE].max() < 1e-9 and changed[62 + TARGET_FADE :].max() < 1e-9  # only nearby
    assert changed[40 - TARGET_FADE] > 0 and changed[40 - TARGET_FADE] < changed[40]  # faded in, no pop


@pytest.mark.parametrize("drop", [0.6, -0.08])
def test_a_head_target_past_the_spine_moves_the_body_with_the_feet_kept(walk, drop):
    """A head far lower than the neck and spine reach (a deep bow) lowers the body and bends the knees;
    one a little higher than the straightened spine rises onto straighter legs: either way the head
    lands and the ankles stay where they were as far as the legs reach."""
    joints, hint = walk
    fit = fit_skeleton(joints, hint)
    start = fit.joints()
    head, ankles = JOINT_INDEX["head"], [JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]]
    goal = start[40, head] + [0.0, -drop, 0.25 * max(drop, 0)]
    moved = reach_targets(fit, [(40, head, goal)])
    reached = moved.joints()
    assert np.linalg.norm(reached[40, head] - goal) < 1e-3
    assert abs(moved.root[40, 1] - fit.root[40, 1]) > 0.02  # the chain alone could not reach it
    rise = moved.root[40, 1] - fit.root[40, 1]
    if rise < 0:  # lowered: the knees bend and the ankles stay exactly
        np.testing.assert_allclose(reached[40, ankles], start[40, ankles], atol=1e-3)
    else:  # raised: the legs straighten as far as they go and take up part of the rise
        assert (reached[40, ankles, 1] - start[40, ankles, 1]).max() < 0.75 * rise
    np.testing.assert_allclose(bone_lengths(reached), bone_lengths(start), atol=1e-9)


# ---------------------------------------------------------------- GLB
def test_quaternions_and_euler_angles_round_trip():
    rng = np.random.default_rng(1)
    matrices = axis_angle_to_matrix(rng.normal(scale=1.5, size=(100, 3)))
    quaternions = matrix_to_quaternion(matrices)
    np.testing.assert_allclose([quaternion_to_matrix(q) for q in quaternions], matrices, atol=1e-9)
    locked = rot_z(0.3) @ rot_y(np.pi / 2) @ rot_x(-0.2)  # gimbal lock still gives the same matrix
    for m in [*matrices, locked]:
        z, y, x = matrix_to_euler_zyx(m)
        np.testing.assert_allclose(rot_z(z) @ rot_y(y) @ rot_x(x), m, atol=1e-9)


VALIDATOR = Path(__file__).with_name("gltf_validator")  # `npm ci` there installs the Khronos validator


@pytest.mark.skipif(
    not (VALIDATOR / "node_modules" / "gltf-validator").is_dir() or shutil.which("node") is None,
    reason="the glTF-Validator is not installed: npm ci --prefix tests/gltf_validator",
)
def test_the_khronos_gltf_validator_finds_no_error_and_no_warning(handshake, tmp_path):
    hints = [h for _, h in handshake]
    files = {
        "smpl.glb": write_glb([j for j, _ in handshake], MODEL_FPS, rotation_hints=hints),
        "mixamo.glb": write_glb([j for j, _ in handshake], MODEL_FPS, rotation_hints=hints, joint_names=RIGS["mixamo"]),
    }
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
    done = subprocess.run(
        ["node", str(VALIDATOR / "validate.js"), *(str(tmp_path / name) for name in files)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    )
    reports = [json.loads(line) for line in done.stdout.splitlines()]
    assert reports == [{"errors": 0, "warnings": 0, "messages": []}] * len(files), reports


def test_glb_reproduces_the_joints(handshake, noisy_handshake):
    data = write_glb(noisy_handshake, MODEL_FPS, rotation_hints=[h for _, h in handshake])
    assert data[:4] == b"glTF"
    reader = GlbReader(data)
    gltf = reader.gltf
    assert len(gltf.skins) == len(gltf.meshes) == 2 and len(gltf.animations) == 1
    # At the scene's root, per person a node holding that person's skeleton, and the body (a skinned
    # mesh's node must be a root one: glTF-Validator's NODE_SKINNED_MESH_NON_ROOT).
    names = ["person_1", "person_1_body", "person_2", "person_2_body"]
    assert [gltf.nodes[n].name for n in gltf.scenes[0].nodes] == names
    for person, (skin, joints) in enumerate(zip(gltf.skins, noisy_handshake)):
        person_node, mesh_node = gltf.scenes[0].nodes[2 * person : 2 * person + 2]
        assert gltf.nodes[mesh_node].skin == person and gltf.nodes[person_node].children == [skin.joints[0]]
        assert [gltf.nodes[n].name for n in skin.joints] == [f"person_{person + 1}_{name}" for name in JOINT_NAMES]
        for j, node in enumerate(skin.joints):  # the joint hierarchy is ours
            assert reader.parent.get(node) == (skin.joints[PARENTS[j]] if j else person_node)
        times, _ = reader.tracks[skin.joints[0], "translation"]
        np.testing.assert_allclose(times, np.arange(FRAMES) / MODEL_FPS, atol=1e-6)
        error = joint_errors(reader.skin_joints(person), joints)
        assert error.max() < TOLERANCE and error.mean() < 0.005, (error.max(), error.mean())

        # Skin: the bind pose of the inverse bind matrices is the nodes' rest pose.
        inverse_bind = reader.array(skin.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
        rest = np.array([reader.world(n) for n in skin.joints])
        np.testing.assert_allclose(inverse_bind @ rest, np.broadcast_to(np.eye(4), rest.shape), atol=1e-5)
        # Mesh: 8 faces a bone, each with its outward unit normal on its three vertices.
        primitive = gltf.meshes[gltf.nodes[mesh_node].mesh].primitives[0]
        vertices = reader.array(primitive.attributes.POSITION)
        normals = reader.array(primitive.attributes.NORMAL)
        owners = reader.array(primitive.attributes.JOINTS_0)[:, 0].astype(int)
        np.testing.assert_array_equal(reader.array(primitive.attributes.WEIGHTS_0)[:, 0], 1.0)
        assert primitive.indices is None and len(vertices) == 24 * len(BONES)
        np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-6)
        faces, face_normals = vertices.reshape(-1, 3, 3), normals[::3]
        np.testing.assert_array_equal(normals.reshape(-1, 3, 3), np.repeat(face_normals[:, None], 3, 1))
        for b, (parent, child) in enumerate(BONES):
            centre = (rest[parent, :3, 3] + rest[child, :3, 3]) / 2
            bone_faces = slice(8 * b, 8 * b + 8)
            outward = faces[bone_faces].mean(1) - centre
            assert (np.einsum("fi,fi->f", face_normals[bone_faces], outward) > 0).all()
        # Linear blend skinning puts each bone's octahedron tips on its two joints every frame.
        for f in (0, FRAMES // 2, FRAMES - 1):
            skinning = np.array([reader.world(n, f) for n in skin.joints]) @ inverse_bind
            skinned = np.einsum("vij,vj->vi", skinning[owners], np.c_[vertices, np.ones(len(vertices))])[:, :3]
            for b, (parent, child) in enumerate(BONES):
                tips = skinned[[24 * b + 5, 24 * b + 2]]  # the pair's parent tip and child tip
                assert (owners[24 * b : 24 * b + 24] == parent).all()
                assert joint_errors(tips, joints[f, [parent, child]]).max() < TOLERANCE


def test_glb_is_deterministic_and_sized(handshake):
    persons = [j for j, _ in handshake]
    first, again = write_glb(persons, MODEL_FPS), write_glb(persons, MODEL_FPS)
    assert first == again and len(first) < 200_000
    assert write_glb(persons[:1], MODEL_FPS, names=["alice"]) != first
    names = [node.name for node in GlbReader(write_glb(persons[:1], MODEL_FPS, names=["alice"])).gltf.nodes]
    assert names[:2] == ["alice", "alice_pelvis"] and names[-1] == "alice_body"


def test_glb_node_names_survive_three_js(handshake):
    """three.js's PropertyBinding.sanitizeNodeName drops these characters and turns spaces into "_"; a
    name it changes is one getObjectByName no longer finds."""
    persons = [j for j, _ in handshake] * 2
    for node in GlbReader(write_glb(persons, MODEL_FPS)).gltf.nodes:
        assert re.fullmatch(r"[A-Za-z0-9_]+", node.name), node.name


# ---------------------------------------------------------------- BVH
def test_bvh_reproduces_the_joints(walk, tmp_path):
    joints, hint = walk
    rng = np.random.default_rng(11)
    noisy = wobble_bones(joints, rng)
    text = write_bvh(noisy, MODEL_FPS, hint)
    header = text.split("MOTION")[0]
    assert header.count("CHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation") == 1
    assert header.count("CHANNELS 3 Zrotation Yrotation Xrotation") == NUM_JOINTS - 1
    assert header.count("End Site") == sum(not c for c in CHILDREN)
    assert f"Frames: {FRAMES}\nFrame Time: 0.0500000\n" in text
    world = bvhio_world_positions(text, tmp_path / "walk.bvh")
    assert world.shape == (FRAMES, NUM_JOINTS, 3)
    error = joint_errors(world, noisy)
    assert error.max() < TOLERANCE and error.mean() < 0.005, (error.max(), error.mean())
    exact = joint_errors(bvhio_world_positions(write_bvh(joints, MODEL_FPS), tmp_path / "exact.bvh"), joints)
    assert exact.max() < 1e-4  # a rigid skeleton comes back to float32 and print precision


def test_bvh_zip_holds_one_file_per_person(noisy_handshake, tmp_path):
    data = write_bvh_zip(noisy_handshake, MODEL_FPS)
    assert data == write_bvh_zip(noisy_handshake, MODEL_FPS)  # byte-identical for identical motion
    with zipfile.ZipFile(io.BytesIO(data)) as archive:
        assert archive.namelist() == ["person_1.bvh", "person_2.bvh"]
        texts = [archive.read(name).decode() for name in archive.namelist()]
        # The Unix mode that unzip gives the unpacked files: ordinary files everyone may read.
        modes = [info.external_attr >> 16 for info in archive.infolist()]
        assert all(info.create_system == 3 for info in archive.infolist())
    assert all(stat.S_ISREG(mode) and stat.S_IMODE(mode) == 0o644 for mode in modes), list(map(oct, modes))
    for k, (text, joints) in enumerate(zip(texts, noisy_handshake)):
        error = joint_errors(bvhio_world_positions(text, tmp_path / f"p{k}.bvh"), joints)
        assert error.max() < TOLERANCE
