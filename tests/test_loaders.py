import json
from pathlib import Path

import numpy as np
import pytest

from model.data.loaders import (
    Z_UP_TO_Y_UP,
    resample_positions,
    resample_rotations,
    resampled_frame_count,
)
from model.data.loaders.bvh import (
    UNIT_CANDIDATES,
    bvh_forward_kinematics,
    import_bvh,
    infer_unit_scale,
    load_bvh,
    read_bvh,
    rest_positions,
    starts_with_rest_pose,
)
from model.data.loaders.interhuman import iter_interhuman, load_clip, read_split
from model.features import (
    CONTACTS,
    DISPLACEMENTS,
    FOOT_CLEARANCE,
    canonicalize,
    features_to_joints,
    features_to_rotations,
    motion_to_features,
)
from model.skeleton import (
    BONES,
    FOOT_JOINTS,
    JOINT_INDEX,
    JOINT_NAMES,
    NUM_JOINTS,
    PARENTS,
    STANDARD_OFFSETS,
    axis_angle_to_matrix,
    bone_lengths,
    facing_direction,
    forward_kinematics,
    matrix_to_6d,
    matrix_to_axis_angle,
    rest_offsets,
    rot_x,
    rot_y,
    rot_z,
)

CMU = Path(__file__).resolve().parents[2] / "shared" / "data" / "cmu"
needs_cmu = pytest.mark.skipif(not (CMU / "18_01.bvh").exists(), reason=f"CMU captures not found at {CMU}")


def angle_between(a, b):
    """Degrees between direction arrays (..., 3)."""
    cos = np.sum(a * b, -1) / np.linalg.norm(a, axis=-1) / np.linalg.norm(b, axis=-1)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def rotation_angle(a, b):
    """Degrees of the rotation between rotation-matrix arrays."""
    return np.degrees(np.linalg.norm(matrix_to_axis_angle(np.swapaxes(a, -1, -2) @ b), axis=-1))


class SmoothMotion:
    """A person moving smoothly in continuous time: Euler angles (Z, X, Y per joint) are sines, the
    pelvis walks in a straight line. Sampling it at any rate gives the ground truth for resampling."""

    def __init__(self, seed, yaw=0.0, start=(0.0, 0.0), speed=0.5):
        rng = np.random.default_rng(seed)
        self.amplitude = rng.uniform(0.1, 0.45, (NUM_JOINTS, 3))
        self.frequency = rng.uniform(0.3, 1.2, (NUM_JOINTS, 3))
        self.phase = rng.uniform(0, 2 * np.pi, (NUM_JOINTS, 3))
        self.yaw, self.start, self.speed = yaw, np.array(start, dtype=float), speed

    def angles(self, times):
        """(T, 22, 3) radians; joint 0 also carries the heading `yaw`."""
        a = self.amplitude * np.sin(2 * np.pi * self.frequency * times[:, None, None] + self.phase)
        a[:, 0] *= 0.1  # the pelvis sways a little, so the heading stays near `yaw`
        a[:, 0, 2] += self.yaw
        return a

    def sample(self, frames, fps):
        """Local rotations (T, 22, 3, 3) = Rz Rx Ry and pelvis positions (T, 3), metres, Y up."""
        times = np.arange(frames) / fps
        a = self.angles(times)
        rotations = rot_z(a[..., 0]) @ rot_x(a[..., 1]) @ rot_y(a[..., 2])
        heading = np.array([np.sin(self.yaw), 0.0, np.cos(self.yaw)])
        root = np.array([self.start[0], 0.95, self.start[1]]) + self.speed * times[:, None] * heading
        root[:, 1] += 0.02 * np.sin(2 * np.pi * times)
        return rotations, root


# ---------------------------------------------------------------- resampling
@pytest.mark.parametrize("frames,source,target", [(304, 120, 20), (303, 120, 20), (31, 30, 20), (7, 20, 30)])
def test_resampled_frame_count_covers_the_clip(frames, source, target):
    count = resampled_frame_count(frames, source, target)
    last_time = (frames - 1) / source
    assert (count - 1) / target <= last_time + 1e-9 < count / target


def test_resampling_is_linear_for_positions_and_slerp_for_rotations():
    source, target, frames = 30.0, 20.0, 31
    times = np.arange(frames) / source
    axis = np.array([0.3, 0.8, -0.5]) / np.linalg.norm([0.3, 0.8, -0.5])
    spin = axis_angle_to_matrix(axis * 2.0 * times[:, None])  # constant angular velocity, 2 rad/s
    line = np.stack([times, 1.0 - 2.0 * times, 0.5 * times], -1)[:, None]
    new_times = np.arange(resampled_frame_count(frames, source, target)) / target
    np.testing.assert_allclose(
        resample_positions(line, source, target)[:, 0],
        np.stack([new_times, 1.0 - 2.0 * new_times, 0.5 * new_times], -1),
        atol=1e-12,
    )
    # Slerp of a uniform spin is exact at every time, also between frames (linear blending is not).
    np.testing.assert_allclose(
        resample_rotations(spin[:, None], source, target)[:, 0],
        axis_angle_to_matrix(axis * 2.0 * new_times[:, None]),
        atol=1e-9,
    )


# ---------------------------------------------------------------- BVH importer on a known skeleton
MIXAMO_NAMES = {
    "pelvis": "Hips",
    "left_hip": "LeftUpLeg",
    "right_hip": "RightUpLeg",
    "spine1": "Spine",
    "left_knee": "LeftLeg",
    "right_knee": "RightLeg",
    "spine2": "Spine1",
    "left_ankle": "LeftFoot",
    "right_ankle": "RightFoot",
    "spine3": "Spine2",
    "left_foot": "LeftToeBase",
    "right_foot": "RightToeBase",
    "neck": "Neck",
    "left_collar": "LeftShoulder",
    "right_collar": "RightShoulder",
    "head": "Head",
    "left_shoulder": "LeftArm",
    "right_shoulder": "RightArm",
    "left_elbow": "LeftForeArm",
    "right_elbow": "RightForeArm",
    "left_wrist": "LeftHand",
    "right_wrist": "RightHand",
}
END_SITES = {"head": (0.0, 0.14, 0.0), "left_foot": (0.0, -0.03, 0.06), "right_foot": (0.0, -0.03, 0.06)}
FINGERS = {"left_wrist": (0.08, 0.0, 0.0), "right_wrist": (-0.08, 0.0, 0.0)}  # unmapped joints


def write_mixamo_bvh(path, motion: SmoothMotion, frames, fps, axes, rest_frame=False):
    """Our skeleton as a Mixamo-named BVH in centimetres whose coordinates are `axes` @ ours (the rest
    pose may face another way, the file may be Z up), channels Z X Y. Returns the ground truth: our
    local rotations (T, 22, 3, 3) and pelvis positions (T, 3) in metres, our axes."""
    rng = np.random.default_rng(7)
    lines, columns = ["HIERARCHY"], []  # columns: the channel owners in file order (joint or "finger")

    def vec(v):
        return " ".join(f"{x:.6f}" for x in axes @ np.asarray(v) * 100.0)

    def joint(j, depth):
        pad = "  " * depth
        kind = "ROOT" if j == 0 else "JOINT"
        lines.extend(
            [
                f"{pad}{kind} mixamorig:{MIXAMO_NAMES[JOINT_NAMES[j]]}",
                pad + "{",
                f"{pad}  OFFSET {vec(STANDARD_OFFSETS[j])}",
            ]
        )
        if j == 0:
            lines.append(f"{pad}  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation")
        else:
            lines.append(f"{pad}  CHANNELS 3 Zrotation Xrotation Yrotation")
        columns.append(j)
        for child in [c for c in range(NUM_JOINTS) if PARENTS[c] == j]:
            joint(child, depth + 1)
        name = JOINT_NAMES[j]
        if name in FINGERS:
            lines.extend(
                [
                    f"{pad}  JOINT mixamorig:{MIXAMO_NAMES[name]}Index1",
                    pad + "  {",
                    f"{pad}    OFFSET {vec(FINGERS[name])}",
                    f"{pad}    CHANNELS 3 Zrotation Xrotation Yrotation",
                    f"{pad}    End Site",
                    pad + "    {",
                    f"{pad}      OFFSET {vec((0.0, 0.0, 0.03))}",
                    pad + "    }",
                    pad + "  }",
                ]
            )
            columns.append("finger")
        if name in END_SITES:
            lines.extend([f"{pad}  End Site", pad + "  {", f"{pad}    OFFSET {vec(END_SITES[name])}", pad + "  }"])
        lines.append(pad + "}")

    joint(0, 0)
    times = np.arange(frames) / fps
    angles = np.degrees(motion.angles(times))
    root = motion.sample(frames, fps)[1]
    rows = []
    for f in range(frames):
        values = list(axes @ root[f] * 100.0)
        for column in columns:
            values += list(rng.uniform(-30, 30, 3)) if column == "finger" else list(angles[f, column])
        rows.append(values)
    if rest_frame:  # a CMU-like pasted first frame: every angle zero, the pelvis where it starts
        rows.insert(0, list(axes @ root[0] * 100.0) + [0.0] * (len(rows[0]) - 3))
    lines += ["MOTION", f"Frames: {len(rows)}", f"Frame Time: {1.0 / fps:.7f}"]
    lines += [" ".join(f"{v:.6f}" for v in row) for row in rows]
    Path(path).write_text("\n".join(lines) + "\n")
    # The file's local turn B = Rz Rx Ry (its coordinates) is axes^T B axes in ours.
    return axes.T @ (
        rot_z(np.radians(angles[..., 0])) @ rot_x(np.radians(angles[..., 1])) @ rot_y(np.radians(angles[..., 2]))
    ) @ axes, root


FACING_X = rot_y(np.pi / 2)  # a rest pose facing +X instead of +Z


@pytest.mark.parametrize("axes,up_axis", [(FACING_X, "y"), (Z_UP_TO_Y_UP.T @ FACING_X, "z")])
def test_bvh_of_our_own_skeleton_is_reproduced_exactly(tmp_path, axes, up_axis):
    motion = SmoothMotion(seed=3, yaw=0.7)
    local, root = write_mixamo_bvh(tmp_path / "a.bvh", motion, frames=61, fps=60, axes=axes)
    [person] = load_bvh(tmp_path / "a.bvh", fps=20, up_axis=up_axis)
    expected_joints = forward_kinematics(local, root)[0][::3]  # 60 -> 20 fps: every third frame
    [(expected_joints, expected_rotations)], _ = canonicalize([(expected_joints, local[::3])])
    assert len(person.joints) == 21  # and no T-pose frame dropped
    np.testing.assert_allclose(person.joints, expected_joints, atol=1e-5)
    assert rotation_angle(person.rotations, expected_rotations).max() < 1e-3
    assert person.scale == pytest.approx(1.0, abs=1e-5)  # centimetres inferred
    np.testing.assert_allclose(person.features, motion_to_features(person.joints, person.rotations, 20))


def test_pasted_rest_frame_is_detected_and_dropped(tmp_path):
    motion = SmoothMotion(seed=4)
    write_mixamo_bvh(tmp_path / "plain.bvh", motion, frames=61, fps=60, axes=np.eye(3))
    write_mixamo_bvh(tmp_path / "tpose.bvh", motion, frames=61, fps=60, axes=np.eye(3), rest_frame=True)
    plain, detected = import_bvh(tmp_path / "plain.bvh"), import_bvh(tmp_path / "tpose.bvh")
    np.testing.assert_allclose(detected[0], plain[0], atol=1e-6)
    kept = import_bvh(tmp_path / "tpose.bvh", skip_first_frame=False)[0]
    assert np.abs(kept[0] - plain[0][0]).max() > 0.1  # kept, frame 0 is the T-pose


@pytest.mark.parametrize("unit", list(UNIT_CANDIDATES))
@pytest.mark.parametrize("height", [1.5, 1.7, 1.95])
def test_unit_is_inferred_from_the_skeleton_height(unit, height):
    rest = forward_kinematics(np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), np.zeros(3))[0]
    top, sole = rest[JOINT_INDEX["head"]] + (0, 0.14, 0), rest[JOINT_INDEX["left_foot"]] + (0, -0.03, 0)
    rest = np.vstack([rest, top, sole])
    rest *= height / np.ptp(rest[:, 1])
    meters_per_unit = UNIT_CANDIDATES[unit]
    assert infer_unit_scale(rest / meters_per_unit) == meters_per_unit
    assert infer_unit_scale((rest / meters_per_unit) @ Z_UP_TO_Y_UP, up=2) == meters_per_unit


# ---------------------------------------------------------------- real CMU captures
@pytest.fixture(scope="module")
def shake_hands():
    return load_bvh([CMU / "18_01.bvh", CMU / "19_01.bvh"])


@needs_cmu
def test_our_fk_of_the_bvh_matches_bvhio():
    bvhio = pytest.importorskip("bvhio")
    bvh = read_bvh(CMU / "18_01.bvh")
    positions = bvh_forward_kinematics(bvh)[0]
    hierarchy = bvhio.readAsHierarchy(str(CMU / "18_01.bvh"))
    for frame in (0, 101, len(bvh.motion) - 1):
        hierarchy.loadPose(frame)
        for joint, _, _ in hierarchy.layout():
            np.testing.assert_allclose(
                positions[frame, bvh.names.index(joint.Name)], np.array(joint.PositionWorld), atol=1e-3
            )  # bvhio is float32


@needs_cmu
@pytest.mark.parametrize("name", ["01_01", "18_01", "19_01", "20_11", "21_11"])
def test_cmu_first_frame_is_the_pasted_t_pose(name):
    bvh = read_bvh(CMU / f"{name}.bvh")
    assert infer_unit_scale(rest_positions(bvh)) == UNIT_CANDIDATES["cmu"]
    positions = bvh_forward_kinematics(bvh)[0] * UNIT_CANDIDATES["cmu"]
    assert starts_with_rest_pose(positions)
    assert not starts_with_rest_pose(positions[1:])


@needs_cmu
def test_cmu_frame_count_bones_height_and_feet(shake_hands):
    for person, name in zip(shake_hands, ("18_01", "19_01")):
        frames = len(read_bvh(CMU / f"{name}.bvh").motion)
        assert len(person.joints) == resampled_frame_count(frames - 1, 120, 20) == 51
        assert person.features.shape == (51, 262) and person.features.dtype == np.float32
        assert bone_lengths(person.joints).std(0).max() < 1e-4  # a rigid skeleton
        head = person.joints[:, JOINT_INDEX["head"], 1]
        assert 1.4 < np.median(head) < 1.9  # standing and walking the whole clip
        assert 0.85 < np.median(person.joints[:, 0, 1]) < 1.15
        feet = person.joints[:, FOOT_JOINTS, 1]
        assert FOOT_CLEARANCE - 1e-6 <= feet.min() < 0.08  # the toes touch the floor, none below it
        for ankle in (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"]):
            speed = np.linalg.norm(np.diff(person.joints[:, ankle], axis=0), axis=-1) * 20
            standing = person.joints[:-1][speed < 0.2, ankle, 1]
            assert len(standing) > 10 and standing.max() < 0.15  # a still foot is on the floor
        assert person.features[:, CONTACTS].max(0)[[0, 2]].all()  # both ankles get contacts


@needs_cmu
def test_cmu_rotations_drive_our_skeleton_along_the_bones(shake_hands):
    """FK of our skeleton (scaled to the person) with the produced rotations: each bone points where the
    capture's does. Exact where a joint has one child bone; at the branching pelvis and spine3 only
    the spine bone can match the rest pose, and the capture's LowerBack/Neck turns are extra."""
    branching = {0, JOINT_INDEX["spine3"]}
    for person in shake_hands:
        fk = forward_kinematics(person.rotations, person.joints[:, 0], rest_offsets(person.scale))[0]
        for parent, child in BONES:
            bone = person.joints[:, child] - person.joints[:, parent]
            error = angle_between(fk[:, child] - fk[:, parent], bone)
            if parent not in branching:
                assert error.max() < 0.1, JOINT_NAMES[child]
            elif JOINT_NAMES[child] in ("spine1", "neck"):
                assert error.max() < 20.0, JOINT_NAMES[child]
            else:  # hips and collars: the two skeletons' rest poses differ there
                assert error.max() < 60.0, JOINT_NAMES[child]


@needs_cmu
def test_cmu_handshake_pair_shares_one_canonical_frame(shake_hands):
    one, two = (p.joints for p in shake_hands)
    np.testing.assert_allclose(one[0, 0, [0, 2]], 0.0, atol=1e-9)
    np.testing.assert_allclose(facing_direction(one[0]), [0.0, 0.0, 1.0], atol=1e-9)
    start = two[0, 0] - one[0, 0]
    assert 1.5 < np.hypot(start[0], start[2]) < 2.5 and start[2] > 1.5  # in front of person 1 ...
    assert facing_direction(two[0]) @ facing_direction(one[0]) < -0.9  # ... facing them
    wrist = JOINT_INDEX["right_wrist"]
    right_wrists = np.linalg.norm(one[:, wrist] - two[:, wrist], axis=-1)
    shake = int(np.argmin(right_wrists))
    assert 10 < shake < 40  # mid-clip: they walk up, shake hands, walk away
    assert 0.5 < np.linalg.norm(one[shake, 0, [0, 2]] - two[shake, 0, [0, 2]]) < 1.5
    assert right_wrists[shake] < 0.45 and right_wrists[0] > 1.5
    left = JOINT_INDEX["left_wrist"]
    left_wrists = np.linalg.norm(one[:, left] - two[:, left], axis=-1)
    assert right_wrists[shake] < left_wrists[shake] - 0.3  # it is the right hands that meet


@needs_cmu
def test_cmu_high_five_and_jumps_load():
    high_five = load_bvh([CMU / "20_11.bvh", CMU / "21_11.bvh"])
    wrist = JOINT_INDEX["right_wrist"]
    assert np.linalg.norm(high_five[0].joints[:, wrist] - high_five[1].joints[:, wrist], axis=-1).min() < 0.25
    [jumper] = load_bvh(CMU / "01_01.bvh")
    assert len(jumper.joints) == resampled_frame_count(2752 - 1, 120, 20)
    assert bone_lengths(jumper.joints).std(0).max() < 1e-4
    assert 1.4 < np.median(jumper.joints[:, JOINT_INDEX["head"], 1]) < 1.9
    assert jumper.joints[:, FOOT_JOINTS, 1].min() < 0.08 and jumper.joints[:, FOOT_JOINTS, 1].max() > 0.25


# ---------------------------------------------------------------- InterHuman layout
RAW_JUNK_POSITIONS, RAW_JUNK_ROTATIONS = 40 * 3, 30 * 6  # SMPL-H joints we do not use


def raw_interhuman(motion: SmoothMotion, frames, fps=30, seed=0):
    """(T, 492) as InterHuman stores it: Z-up positions of 62 joints, then 6D local rotations of 51."""
    local, root = motion.sample(frames, fps)
    joints_z_up = forward_kinematics(local, root)[0] @ Z_UP_TO_Y_UP  # p_z = W^T p_y
    junk = np.random.default_rng(seed).normal(size=(frames, RAW_JUNK_POSITIONS + RAW_JUNK_ROTATIONS))
    return np.concatenate(
        [
            joints_z_up.reshape(frames, -1),
            junk[:, :RAW_JUNK_POSITIONS],
            matrix_to_6d(local[:, 1:]).reshape(frames, -1),
            junk[:, RAW_JUNK_POSITIONS:],
        ],
        axis=-1,
    ).astype(np.float32)


def write_clip(root: Path, clip_id, motions, scene_texts, person_texts=None):
    for k, motion in enumerate(motions, 1):
        (root / "motions_processed" / f"person{k}").mkdir(parents=True, exist_ok=True)
        np.save(root / "motions_processed" / f"person{k}" / f"{clip_id}.npy", motion)
    (root / "annots").mkdir(exist_ok=True)
    (root / "annots" / f"{clip_id}.txt").write_text("\n".join(scene_texts) + "\n")
    for k, lines in enumerate(person_texts or [], 1):
        (root / "separate_annots" / f"text{k}").mkdir(parents=True, exist_ok=True)
        (root / "separate_annots" / f"text{k}" / f"{clip_id}.txt").write_text("\n".join(lines) + "\n")


def write_splits(root: Path, splits, ignored):
    (root / "split").mkdir(exist_ok=True)
    for name, ids in splits.items():
        (root / "split" / f"{name}.txt").write_text("".join(f"{i}\n" for i in ids))
    (root / "ignore_list.txt").write_text("".join(f"{i}\n" for i in ignored))


SCENE = ["two people shake hands.", "they greet each other with a handshake.", "a handshake."]
PERSON_TEXTS = [
    ["he reaches out his right hand.", "one extends a hand.", "a hand goes out."],
    ["she takes the hand.", "the other shakes it.", "a hand is taken."],
]


@pytest.fixture
def interhuman(tmp_path):
    """A raw InterHuman folder: clip 1 (annotated, two persons 2 m apart facing each other), clip 2
    (no separate_annots), clip 3 (ignored)."""
    one = SmoothMotion(seed=10, yaw=0.4, start=(0.5, -0.3))
    two = SmoothMotion(seed=11, yaw=0.4 + np.pi, start=(0.5 + 2 * np.sin(0.4), -0.3 + 2 * np.cos(0.4)))
    write_clip(tmp_path, "1", [raw_interhuman(one, 31), raw_interhuman(two, 31, seed=1)], SCENE, PERSON_TEXTS)
    write_clip(tmp_path, "2", [raw_interhuman(two, 25), raw_interhuman(one, 26)], SCENE[:1])
    write_clip(tmp_path, "3", [raw_interhuman(one, 20)], SCENE[:1])
    write_splits(tmp_path, {"train": ["1", "3"], "val": ["2"], "test": []}, ignored=["3"])
    return tmp_path, one, two


def test_splits_ignore_list_and_texts(interhuman):
    root = interhuman[0]
    assert read_split(root, "train") == ["1"] and read_split(root, "val") == ["2"]
    assert read_split(root, "test") == []
    [record] = list(iter_interhuman(root, "train"))
    assert record.id == "1" and record.scene_texts == SCENE and record.person_texts == PERSON_TEXTS
    [other] = list(iter_interhuman(root, "val"))
    assert other.person_texts == [[], []] and len(other.features) == 2
    assert {len(f) for f in other.features} == {resampled_frame_count(25, 30, 20)}  # trimmed to one clock


def test_raw_interhuman_becomes_canonical_features_at_20_fps(interhuman):
    root, one, two = interhuman
    record = load_clip(root, "1")
    assert [f.shape for f in record.features] == [(21, 262)] * 2  # 31 frames at 30 fps = 1 s
    truth = []  # ground truth at 60 fps: the 30 fps file's frames and the 20 fps frames are all in it
    for motion in (one, two):
        local, root_position = motion.sample(61, 60)
        truth.append((forward_kinematics(local, root_position)[0], local))
    (_, _), transform = canonicalize([(joints[::2], None) for joints, _ in truth])  # as the loader sees it
    for features, (joints, local) in zip(record.features, truth):
        expected = transform.points(joints[::3])
        loaded = features_to_joints(features)
        np.testing.assert_allclose(loaded[::2], expected[::2], atol=1e-5)  # 20 fps frames on 30 fps frames
        assert np.abs(loaded - expected).max() < 0.01  # and halfway between frames, interpolated
        assert rotation_angle(features_to_rotations(features), local[::3, 1:]).max() < 1.0
        steps = features[:-1, DISPLACEMENTS].reshape(-1, 22, 3)
        np.testing.assert_allclose(steps, np.diff(loaded, axis=0), atol=1e-5)
    first, second = (features_to_joints(f) for f in record.features)
    np.testing.assert_allclose(first[0, 0, [0, 2]], 0.0, atol=1e-6)
    np.testing.assert_allclose(facing_direction(first[0]), [0.0, 0.0, 1.0], atol=1e-5)
    ahead = second[0, 0] - first[0, 0]
    assert np.hypot(ahead[0], ahead[2]) == pytest.approx(2.0, abs=1e-5) and ahead[2] > 1.9  # placement kept
    lowest = min(first[..., 1].min(), second[..., 1].min())
    assert FOOT_CLEARANCE - 1e-6 <= lowest < FOOT_CLEARANCE + 0.02  # floor from the 30 fps frames


@pytest.fixture
def corpus(tmp_path):
    """Our own corpus layout: three persons of 262-d features at 40 fps, text1..text3."""
    features = []
    for seed in range(3):
        local, root = SmoothMotion(seed=20 + seed, start=(seed, 0.0)).sample(41, 40)
        features.append(motion_to_features(forward_kinematics(local, root)[0], local, 40))
    texts = [[f"person {k} waves.", f"person {k} says hello."] for k in (1, 2, 3)]
    write_clip(tmp_path, "g1", features, ["three people wave.", "a group greets."], texts)
    write_splits(tmp_path, {"train": ["g1"]}, ignored=[])
    return tmp_path, features, texts


def test_our_262_features_are_read_as_they_are(corpus):
    root, features, texts = corpus
    [record] = list(iter_interhuman(root, "train"))  # no meta.json: taken to be at the model rate
    assert len(record.features) == 3 and record.person_texts == texts
    for loaded, saved in zip(record.features, features):
        np.testing.assert_array_equal(loaded, saved)


def test_our_262_features_are_resampled_by_meta_fps(corpus):
    root, features, _ = corpus
    (root / "meta.json").write_text(json.dumps({"fps": 40}))
    record = load_clip(root, "g1")  # to the model's 20 fps
    for loaded, saved in zip(record.features, features):
        assert loaded.shape == (21, 262)
        np.testing.assert_allclose(features_to_joints(loaded), features_to_joints(saved)[::2], atol=1e-6)
        assert rotation_angle(features_to_rotations(loaded), features_to_rotations(saved)[::2]).max() < 1e-3
        np.testing.assert_allclose(loaded[:-1, DISPLACEMENTS], np.diff(loaded[:, :66], axis=0), atol=1e-6)


def test_bad_files_are_refused(tmp_path):
    write_clip(tmp_path, "x", [np.zeros((10, 300), dtype=np.float32)], ["?"])
    with pytest.raises(ValueError, match="492 or 262"):
        load_clip(tmp_path, "x")
    with pytest.raises(FileNotFoundError):
        load_clip(tmp_path, "missing")
