"""The Ray proxy's guard (service/ray_proxy.py) as ASGI middleware in front of a recording app, without Ray:
what reaches the replicas, and what it answers itself."""

import json

from starlette.applications import Starlette
from starlette.requests import Request
from starlette.responses import JSONResponse
from starlette.routing import Route
from starlette.testclient import TestClient

from service.ray_proxy import MAX_REPLAYED_BYTES, ProxyGuard


def recording_client() -> tuple[TestClient, list]:
    bodies = []

    async def motions(request: Request):
        bodies.append(await request.body())
        return JSONResponse({"ok": True})

    app = Starlette(routes=[Route("/v1/motions", motions, methods=["POST"])])
    return TestClient(ProxyGuard(app)), bodies


def chunks(total: int, size: int = 64 * 1024):
    for start in range(0, total, size):
        yield b" " * min(size, total - start)


def test_a_chunked_body_reaches_the_replica_whole_with_a_seed_drawn():
    client, bodies = recording_client()
    body = json.dumps({"text": "a person waves"}).encode()
    assert client.post("/v1/motions", content=iter([body[:5], body[5:]])).status_code == 200
    assert json.loads(bodies[0])["text"] == "a person waves" and isinstance(json.loads(bodies[0])["seed"], int)


def test_a_chunked_body_past_the_bound_is_refused_unread_by_the_replicas():
    client, bodies = recording_client()
    refused = client.post("/v1/motions", content=chunks(MAX_REPLAYED_BYTES + 1))
    assert refused.status_code == 413 and refused.headers["content-type"] == "application/json"
    assert refused.json()["error"]["code"] == 413 and str(MAX_REPLAYED_BYTES) in refused.json()["error"]["message"]
    assert bodies == []
    assert client.post("/v1/motions", content=chunks(MAX_REPLAYED_BYTES)).status_code == 200  # at the bound: read
