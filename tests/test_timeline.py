"""Timelines on the shipped bundle: segments in order, clips past the model's window, chunks streamed while
the rest is made (model/timeline.py, model/inference.py's TimelineJob, the stream and the jobs API)."""

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from model.diffusion import KnownFrames, fade_out
from model.skeleton import JOINT_INDEX
from model.timeline import layout
from service.app import create_app
from service.cli import main
from service.schemas import MotionRequest, MotionResponse, resolve
from service.settings import Settings

LOCAL = "http://localhost"
FEET = [JOINT_INDEX[name] for name in ("left_ankle", "right_ankle", "left_foot", "right_foot")]
RIGHT_WRIST = JOINT_INDEX["right_wrist"]
WALK_THEN_JUMP = [
    {"text": "a person walks forward", "duration": 4},
    {"text": "a person jumps on the spot", "duration": 3},
]


def frame_steps(joints) -> np.ndarray:
    """(T - 1,) the largest joint displacement from each frame to the next, metres."""
    return np.linalg.norm(np.diff(joints, axis=0), axis=-1).max(-1)


def horizontal_speed(joints, frames: slice) -> float:
    pelvis = joints[frames, 0][:, [0, 2]]
    return float(np.linalg.norm(np.diff(pelvis, axis=0), axis=-1).mean() * 20)


# ---------------------------------------------------------------- the layout and the known frames
def test_windows_cover_the_timeline_each_within_one_segment_and_the_model():
    for lengths in ([80, 60], [600], [200], [1200], [20, 20, 20], [200, 200], [37, 199, 1]):
        windows = layout(lengths, 200, 20)
        starts = np.cumsum([0, *lengths])
        assert windows[0].start == 0 and windows[0].overlap == 0 and windows[-1].stop == sum(lengths)
        for before, window in zip(windows, windows[1:]):
            assert window.start + window.overlap == before.stop  # new frames follow on
            assert window.overlap == min(20, before.frames)
        for window in windows:
            assert window.frames <= 200
            new = window.start + window.overlap
            assert starts[window.segment] <= new and window.stop <= starts[window.segment + 1]
    assert len(layout([200], 200, 20)) == 1 and len(layout([600], 200, 20)) == 4  # 600 = 100 + 3 x at most 180
    assert layout([600], 200, 20)[0].frames == 100  # the first of several windows is half one: an early chunk
    with pytest.raises(ValueError, match="overlap"):
        layout([300], 20, 20)


def test_known_frames_replace_then_fade_into_the_prediction():
    weights = fade_out(4)
    assert weights[0] == 1.0 and np.all(np.diff(weights) < 0) and weights[-1] > 0
    known = KnownFrames(np.ones((1, 4, 2), np.float32), weights)
    out = known(np.zeros((1, 6, 2), np.float32))
    assert np.allclose(out[0, :4, 0], weights) and np.all(out[0, 4:] == 0)
    with pytest.raises(ValueError, match="weights"):
        KnownFrames(np.ones((1, 4, 2)), fade_out(3))


# ---------------------------------------------------------------- what the engine makes
def test_two_segments_play_in_order_without_a_pop_at_the_seam(shipped_engine):
    for seed in (0, 1):
        request = resolve(MotionRequest.model_validate({"segments": WALK_THEN_JUMP, "seed": seed}), shipped_engine)
        motion = shipped_engine.generate(request)
        joints = motion.joints[0]
        assert motion.frames == 140
        assert [(s["start_frame"], s["frames"], s["texts"]) for s in motion.segments] == [
            (0, 80, ["a person walks forward"]),
            (80, 60, ["a person jumps on the spot"]),
        ]
        # It walks, then jumps: it travels in the first segment; in the second it stays and leaves the floor.
        assert horizontal_speed(joints, slice(0, 60)) > 0.5
        assert horizontal_speed(joints, slice(85, 140)) < 0.4
        standing = np.median(joints[:60, 0, 1])
        assert joints[:60, 0, 1].max() < standing + 0.1 < joints[80:, 0, 1].max()
        assert joints[80:, FEET, 1].min(-1).max() > 0.15  # both feet off the floor
        # The second window starts a second before its segment (windows[1].start): no step at either end of
        # the blend beyond the 95th percentile of the clip's steps elsewhere.
        second = shipped_engine.windows(request)[1]
        steps = frame_steps(joints)
        elsewhere = np.percentile(np.r_[steps[: second.start - 1], steps[80:]], 95)
        assert steps[second.start - 1] <= elsewhere and steps[79] <= elsewhere, (seed, steps[[second.start - 1, 79]])


def test_a_long_text_is_one_continuous_clip(shipped_engine):
    request = resolve(MotionRequest(text="a person walks forward", duration=30, seed=2), shipped_engine)
    windows = shipped_engine.windows(request)
    motion = shipped_engine.generate(request)
    joints = motion.joints[0]
    assert motion.frames == 600 and len(windows) > 3
    steps = frame_steps(joints)
    seams = {w.start - 1 for w in windows[1:]} | {w.start + w.overlap - 1 for w in windows[1:]}
    own = steps[[f for f in range(len(steps)) if f not in seams]].max()
    assert steps[sorted(seams)].max() <= own
    assert joints[-1, 0, 2] - joints[0, 0, 2] > 10.0  # it walks on forward, window after window
    assert np.allclose(joints[0, 0, [0, 2]], 0.0)  # the convention holds for a timeline too


@pytest.mark.parametrize("mode", ["recursive", pytest.param("parallel", marks=pytest.mark.slow)])
def test_an_approach_then_a_handshake_starts_apart_and_meets(shipped_engine, mode):
    requests = [
        resolve(
            MotionRequest.model_validate(
                {
                    "persons": 2,
                    "seed": seed,
                    "mode": mode,
                    "segments": [
                        {"text": "two people walk toward each other", "duration": 3},
                        {"text": "two people shake hands", "duration": 3},
                    ],
                }
            ),
            shipped_engine,
        )
        for seed in range(12)
    ]
    apart = met = 0
    for motion in shipped_engine.generate_many(requests):
        first, second = motion.joints
        apart += np.linalg.norm(first[0, 0, [0, 2]] - second[0, 0, [0, 2]]) > 1.0  # more than a handshake apart
        met += np.linalg.norm(first[60:, RIGHT_WRIST] - second[60:, RIGHT_WRIST], axis=-1).min() < 0.05
        assert [c["frames"][0] >= 60 for c in motion.contacts] == [True]  # planned from the second segment's text
    # Of 12 seeds: a walk toward each other sometimes starts nearer, and on one or two seeds the hands
    # stop 0.07-0.18 m short (this bundle and the one before it alike): 5 of 6 met before, as 10 of 12.
    assert apart >= 8 and met >= 10


def test_targets_anywhere_on_the_timeline_are_reached(shipped_engine):
    target = {"person": 0, "joint": "pelvis", "time": 25.0, "position": [2.0, 0.9, 12.0]}
    motion = shipped_engine.generate(
        resolve(
            MotionRequest.model_validate(
                {"text": "a person walks forward", "duration": 30, "seed": 3, "targets": [target]}
            ),
            shipped_engine,
        )
    )
    assert motion.targets[0]["resolved_frame"] == 500 and motion.targets[0]["error"] < 0.01


# ---------------------------------------------------------------- the stream, the jobs API, the client, the CLI
@pytest.fixture(scope="module")
def client():
    with TestClient(create_app(Settings()), base_url=LOCAL) as client:
        yield client


def events(response) -> list[tuple[str, dict]]:
    parsed, kind = [], None
    for line in response.text.splitlines():
        if line.startswith("event:"):
            kind = line.split(":", 1)[1].strip()
        elif line.startswith("data:"):
            parsed.append((kind, json.loads(line.split(":", 1)[1])))
    return parsed


def test_the_stream_sends_each_window_as_a_chunk_before_the_result(client):
    body = {"text": "a person jogs in a circle", "duration": 20, "seed": 4, "steps": 10}
    response = client.post("/v1/motions", json=body, headers={"Accept": "text/event-stream"})
    assert response.status_code == 200
    sent = events(response)
    kinds = [kind for kind, _ in sent]
    chunks = [data for kind, data in sent if kind == "chunk"]
    assert kinds[-1] == "result" and kinds.index("chunk") < kinds.index("result") and len(chunks) > 1
    assert [c["index"] for c in chunks] == list(range(len(chunks)))
    assert [c["last"] for c in chunks] == [False] * (len(chunks) - 1) + [True]
    assert [c["first_frame"] for c in chunks] == list(np.cumsum([0, *[c["frames"] for c in chunks[:-1]]]))
    result = MotionResponse.model_validate(sent[-1][1])
    streamed = np.concatenate([np.array(c["persons"][0]["joints"]) for c in chunks])
    assert streamed.shape == (400, 22, 3)
    assert np.abs(streamed - np.array(result.persons[0].joints)).max() < 1e-4  # what was played is the result
    # A motion of one window has no chunks: the result is all of it.
    short = client.post(
        "/v1/motions", json={"text": "a person waves", "steps": 5}, headers={"Accept": "text/event-stream"}
    )
    assert "chunk" not in [kind for kind, _ in events(short)]


def test_a_jobs_chunks_are_fetched_as_they_come(client):
    job = client.post("/v1/jobs", json={"segments": WALK_THEN_JUMP * 2, "seed": 5, "steps": 10}).json()
    while (status := client.get(job["url"]).json())["status"] not in ("done", "failed"):
        pass
    count = status["chunks"]
    assert status["status"] == "done" and count > 1
    chunks = [client.get(f"{job['url']}/chunks/{i}") for i in range(count)]
    assert all(c.status_code == 200 for c in chunks)
    frames = np.concatenate([np.array(c.json()["persons"][0]["joints"]) for c in chunks])
    assert frames.shape == (280, 22, 3)
    missing = client.get(f"{job['url']}/chunks/{count}")
    assert missing.status_code == 404 and f"0..{count - 1}" in missing.json()["error"]["message"]
    single = client.post("/v1/jobs", json={"text": "a person waves", "steps": 5}).json()
    while client.get(single["url"]).json()["status"] != "done":
        pass
    assert client.get(f"{single['url']}/chunks/0").status_code == 404


def test_the_cli_takes_segments(shipped_bundle, tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("FREEMOTION_BUNDLE", str(shipped_bundle))
    out = tmp_path / "timeline.json"
    assert (
        main(
            [
                "generate",
                "--segment",
                "a person walks forward:2",
                "--segment",
                "a person waves: hello:1.5",
                "--seed",
                "1",
                "--steps",
                "5",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    motion = MotionResponse.model_validate_json(out.read_text())
    assert motion.frames == 70 and [s.texts for s in motion.segments] == [
        ["a person walks forward"],
        ["a person waves: hello"],
    ]
    with pytest.raises(SystemExit):
        main(["generate", "--segment", "no seconds", "--out", str(out)])
    with pytest.raises(SystemExit, match="segments"):
        main(["generate", *["--segment", "a person walks:10"] * 7, "--out", str(out)])
