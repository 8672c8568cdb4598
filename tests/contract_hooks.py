"""schemathesis hooks for tests/test_contract.py (loaded through SCHEMATHESIS_HOOKS).

Three rules of POST /v1/motions (and of POST /v1/jobs, which takes the same body) compare or add
values, which JSON Schema cannot say: a target's frame lies below duration x fps, its time at most the
duration, and a timeline's segments last at most max_duration in all. The contract states them in
words; here a generated body that the schema allows is brought inside them, so that schemathesis tests
what the schema promises (and a schema-valid body it sends is one the server must accept). Values the
schema itself forbids are left as they are, so negative cases stay negative. A body without steps (or
with null steps) gets the fewest, to keep every request cheap.
"""

import base64
import os
import re

import httpx
import schemathesis

FPS, DEFAULT_DURATION, MAX_DURATION = 20, 4.0, 60.0  # the server's fps and max_duration (the defaults)


@schemathesis.hook
def before_call(context, case, kwargs):
    """Every phase's request passes here (a map_body hook misses the coverage phase)."""
    if case.operation.path in ("/v1/motions", "/v1/jobs") and isinstance(case.body, dict):
        within_max_duration(case.body)
        within_the_clip(case.body)
        cheap(case.body)
        on_a_held_rig(case)
    if case.operation.path == "/v1/rigs" and isinstance(case.body, dict):
        a_real_rig(case.body)


# A rig_id the schema allows (32 hex digits) names a rig only once it is uploaded, and a rig's data is any
# base64 to the schema: a schema-valid upload gets the test rig's file (tests/rig_builder.py), and a
# schema-valid rig_id the id of that rig, uploaded to the server under test.
RIG_ID = re.compile(r"[0-9a-f]{32}")
BASE64 = re.compile(r"(?:[A-Za-z0-9+/]{4})*(?:[A-Za-z0-9+/]{2}==|[A-Za-z0-9+/]{3}=)?")
HELD_RIGS = {}  # base URL -> the id of the test rig held there


def rig_file(fmt: str) -> bytes:
    from rig_builder import bvh_rig, glb_rig

    return glb_rig("mixamo") if fmt == "glb" else bvh_rig("mixamo").encode()


def a_real_rig(body: dict) -> dict:
    from rig_builder import joint_map

    data, fmt, mapping = body.get("data"), body.get("format"), body.get("joint_map")
    if fmt in ("glb", "bvh") and isinstance(data, str) and data and BASE64.fullmatch(data):
        body["data"] = base64.b64encode(rig_file(fmt)).decode()
    names = joint_map("mixamo")
    if isinstance(mapping, dict) and all(
        key in names and isinstance(value, str) and 0 < len(value) <= 200 for key, value in mapping.items()
    ):
        body["joint_map"] = {key: names[key] for key in mapping}
    return body


def on_a_held_rig(case) -> None:
    rig_id = case.body.get("rig_id")
    if not isinstance(rig_id, str) or not RIG_ID.fullmatch(rig_id):
        return
    base = case.operation.base_url.rstrip("/")
    if base not in HELD_RIGS:
        key = os.environ.get("CONTRACT_API_KEY")
        upload = {"format": "glb", "data": base64.b64encode(rig_file("glb")).decode()}
        answer = httpx.post(
            f"{base}/v1/rigs", json=upload, headers={"Authorization": f"Bearer {key}"} if key else {}, timeout=60
        )
        HELD_RIGS[base] = answer.json()["id"]
    case.body["rig_id"] = HELD_RIGS[base]


def cheap(body: dict) -> dict:
    """A body without steps (absent or null) runs the model's default (tens of steps) however small the
    server's max_steps: give it the fewest, so every generated request stays cheap, a minute-long timeline
    of several persons too (test_service covers the default)."""
    if body.get("steps") is None:
        body["steps"] = 1
    return body


def segment_seconds(segments) -> list:
    """The durations of a list of well-formed segments ([] where any is not)."""
    if not isinstance(segments, list) or not all(isinstance(s, dict) for s in segments):
        return []
    seconds = [s.get("duration") for s in segments]
    return seconds if all(isinstance(d, (int, float)) and not isinstance(d, bool) for d in seconds) else []


def within_max_duration(body: dict) -> dict:
    """A timeline that lasts longer than max_duration in all loses segments from its end until it fits."""
    segments = body.get("segments")
    while isinstance(segments, list) and len(segments) > 1 and sum(segment_seconds(segments)) > MAX_DURATION:
        segments.pop()
    return body


def within_the_clip(body: dict) -> dict:
    seconds = segment_seconds(body.get("segments"))
    duration = sum(seconds) if seconds else body.get("duration", DEFAULT_DURATION)
    targets = body.get("targets")
    if not isinstance(duration, (int, float)) or isinstance(duration, bool) or not isinstance(targets, list):
        return body
    frames = sum(max(1, round(d * FPS)) for d in seconds) if seconds else max(1, round(duration * FPS))
    for target in targets:
        if not isinstance(target, dict):
            continue
        frame, time = target.get("frame"), target.get("time")
        whole = isinstance(frame, int) or (isinstance(frame, float) and frame.is_integer())  # 2.0 is 2
        if whole and not isinstance(frame, bool) and frame >= frames:
            target["frame"] = int(frame) % frames
        if isinstance(time, (int, float)) and not isinstance(time, bool) and 0 <= duration < time:
            target["time"] = time % duration if duration > 0 else 0.0
    return body
