"""Digests of the service's responses to a fixed set of requests, to show that a change of code gives
byte-identical output: run it on two commits with the same bundle and compare the lines.

    python tools/response_digests.py [--bundle DIR] > digests.txt

Every request has a seed, so the motion is determined; what is not (the request id, the timings) is
left out of the digest: JSON bodies lose those keys, GLB files the same keys of their JSON chunk.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import struct

from fastapi.testclient import TestClient

from service.app import create_app
from service.settings import Settings

VOLATILE = {"id", "timing"}
REQUESTS = [
    {"text": "a person walks forward", "seed": 1},
    {"text": "a person runs forward", "seed": 2, "duration": 3.0, "steps": 20, "guidance": 2.5},
    {"text": "someone jumps twice", "seed": 3, "format": "bvh"},
    {"text": "a woman waves with her left hand", "seed": 4, "format": "glb"},
    {"text": "two people shake hands", "persons": 2, "seed": 5},
    {"text": "two people shake hands", "persons": 2, "seed": 5, "mode": "parallel"},
    {
        "text": "two friends hug",
        "persons": 2,
        "seed": 6,
        "format": "glb",
        "person_texts": ["a man hugs his friend", "a woman hugs her friend"],
    },
    {"text": "three people walk along together", "persons": 3, "seed": 7, "duration": 3.0},
    {
        "text": "a person walks to a spot",
        "seed": 8,
        "targets": [{"person": 0, "joint": "pelvis", "time": 3.0, "position": [1.0, 0.9, 2.0]}],
    },
    {
        "text": "two people give each other a high five",
        "persons": 2,
        "seed": 9,
        "targets": [
            {"person": 0, "joint": "right_wrist", "time": 2.0, "contact": {"person": 1, "joint": "left_wrist"}}
        ],
    },
    {
        "persons": 2,
        "seed": 10,
        "segments": [
            {"text": "two people walk toward each other", "duration": 3.0},
            {"text": "two people shake hands", "duration": 8.0},
        ],
    },
    {"text": "a person jogs in a circle", "seed": 11, "duration": 4.0, "loop": True, "format": "glb"},
]


def stable(value):
    if isinstance(value, dict):
        return {key: stable(item) for key, item in value.items() if key not in VOLATILE}
    if isinstance(value, list):
        return [stable(item) for item in value]
    return value


def digest(content: bytes, media_type: str) -> str:
    if media_type.startswith("application/json"):
        content = json.dumps(stable(json.loads(content)), sort_keys=True).encode()
    elif content[:4] == b"glTF":  # header, then chunks of (length, type, data)
        chunks, offset = [], 12
        while offset < len(content):
            length, kind = struct.unpack_from("<II", content, offset)
            data = content[offset + 8 : offset + 8 + length]
            if kind == 0x4E4F534A:  # JSON
                data = json.dumps(stable(json.loads(data)), sort_keys=True).encode()
            chunks.append(data)
            offset += 8 + length
        content = b"".join(chunks)
    return hashlib.sha256(content).hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", help="model bundle directory (default: the settings' bundle)")
    args = parser.parse_args()
    settings = Settings(**({"bundle": args.bundle} if args.bundle else {}))
    with TestClient(create_app(settings), base_url="http://localhost") as client:
        for body in REQUESTS:
            response = client.post("/v1/motions", json=body)
            print(
                response.status_code,
                digest(response.content, response.headers["content-type"]),
                json.dumps(body, sort_keys=True),
            )


if __name__ == "__main__":
    main()
