"""The clip as a game engine wants it (model/clip_shaping.py), through the API on the shipped bundle:
root motion or in place, a loop whose end meets its start, and the exact duration asked for."""

import numpy as np
import pytest
from fastapi.testclient import TestClient
from readers import GlbReader

from service.app import create_app
from service.settings import Settings

WALK = {"text": "a person walks forward", "seed": 3}
FPS = 20


@pytest.fixture(scope="module")
def client(shipped_bundle):
    with TestClient(create_app(Settings(bundle=shipped_bundle)), base_url="http://localhost") as client:
        yield client


def motion(client, **options):
    response = client.post("/v1/motions", json={**WALK, **options})
    assert response.status_code == 200, response.text
    return response.json(), np.array(response.json()["persons"][0]["joints"])


def glb_joints(client, **options) -> np.ndarray:
    """The GLB's joints at every key, its closing key last."""
    return GlbReader(client.post("/v1/motions", json={**WALK, **options, "format": "glb"}).content).skin_joints(0)


def relative(joints):
    """Each joint from the pelvis, turned so that the pelvis faces +Z: the pose without root motion."""
    forward = joints[..., 2, :] - joints[..., 1, :]  # right hip -> left hip, a sideways axis...
    yaw = np.arctan2(forward[..., 2], -forward[..., 0])  # ...whose normal is the facing direction
    cos, sin = np.cos(-yaw)[..., None], np.sin(-yaw)[..., None]
    offsets = joints - joints[..., :1, :]
    x, z = offsets[..., 0], offsets[..., 2]
    return np.stack([cos * x + sin * z, offsets[..., 1], -sin * x + cos * z], -1)


def test_the_default_keeps_root_motion_and_lasts_the_duration(client):
    body, joints = motion(client)
    assert body["frames"] == len(joints) == 4 * FPS
    assert np.linalg.norm(joints[-1, 0, [0, 2]] - joints[0, 0, [0, 2]]) > 1.0  # a walk travels
    keys = glb_joints(client)
    assert len(keys) == len(joints) + 1  # the last key, at 4.0 s, is the pose the clip ends on
    np.testing.assert_allclose(keys[:-1], joints, atol=0.02)
    step = np.linalg.norm(keys[-1] - keys[-2], axis=-1).max()
    assert step < 2 * np.linalg.norm(np.diff(joints, axis=0), axis=-1).max()  # carried on, not a jump


def test_in_place_takes_the_travel_out_and_keeps_the_pose(client):
    _, travelling = motion(client)
    body, joints = motion(client, in_place=True)
    assert body["id"] != motion(client)[0]["id"]  # another motion, another id
    assert np.linalg.norm(joints[:, 0, [0, 2]] - joints[0, 0, [0, 2]], axis=-1).max() < 0.25
    np.testing.assert_allclose(joints[:, :, 1], travelling[:, :, 1], atol=1e-4)  # heights unchanged
    np.testing.assert_allclose(joints - joints[:, :1], travelling - travelling[:, :1], atol=1e-4)  # the pose too


@pytest.mark.parametrize("in_place", [False, True])
def test_a_loop_ends_where_it_starts(client, in_place):
    _, sampled = motion(client, in_place=in_place)
    _, joints = motion(client, loop=True, in_place=in_place)
    keys = glb_joints(client, loop=True, in_place=in_place)
    closing, first = keys[-1], keys[0]
    # The closing pose is the first one: all of it in place, the pose about the pelvis with root motion.
    np.testing.assert_allclose(relative(closing), relative(first), atol=0.02)
    if in_place:
        np.testing.assert_allclose(closing, first, atol=0.02)
    else:
        assert np.linalg.norm(closing[0, [0, 2]] - first[0, [0, 2]]) > 1.0  # the travel goes on
    # No jump where it wraps: the last frame runs into the closing pose like any other frame into the next.
    steps = np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(-1)
    assert np.linalg.norm(closing - keys[-2], axis=-1).max() <= steps.max()
    # Only the end is blended: the first three quarters are the clip as sampled.
    np.testing.assert_allclose(joints[: 3 * FPS], sampled[: 3 * FPS], atol=1e-4)
    assert np.abs(relative(joints[-1]) - relative(sampled[-1])).max() > 0.01


def test_targets_are_measured_on_the_shaped_clip(client):
    target = {"person": 0, "joint": "pelvis", "time": 3.5, "position": [0.0, 0.93, 3.0]}
    body, joints = motion(client, in_place=True, targets=[target])
    (reported,) = body["targets"]
    frame = reported["resolved_frame"]
    assert reported["error"] == pytest.approx(np.linalg.norm(joints[frame, 0] - target["position"]), abs=1e-4)
