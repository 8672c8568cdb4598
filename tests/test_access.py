"""Who may call the service and how: API keys with per-key limits, CORS, the Host guard, and a real
server's connection limits (slow headers closed after header_timeout)."""

import hashlib
import json
import signal
import socket
import threading
import time

import httpx
import pytest
from fastapi.testclient import TestClient
from servers import eventually

from service.app import create_app
from service.cli import main
from service.settings import DEFAULT_BUNDLE, Settings

KEY, OTHER_KEY = "s3cret-key-for-tests", "another-key"
LOCAL = "http://localhost"
QUICK = {"text": "a person waves", "duration": 1.0, "steps": 2}


def digest(key: str) -> str:
    return hashlib.sha256(key.encode()).hexdigest()


@pytest.fixture(scope="module")
def keyed():
    settings = Settings(
        bundle=DEFAULT_BUNDLE,
        api_keys=[digest(KEY), f"sha256:{digest(OTHER_KEY)}"],
        metrics_need_key=True,
        cors_origins=["https://app.example"],
        key_max_concurrent=1,
    )
    app = create_app(settings)
    with TestClient(app, base_url=LOCAL) as client:
        yield client, app


def test_without_a_key_401_with_a_wrong_one_403(keyed):
    client, _ = keyed
    missing = client.post("/v1/motions", json=QUICK)
    assert missing.status_code == 401 and missing.headers["www-authenticate"] == "Bearer"
    assert "API key" in missing.json()["error"]["message"]
    assert client.post("/v1/motions", json=QUICK, headers={"X-API-Key": "guess"}).status_code == 403
    assert client.get("/v1/capabilities", headers={"Authorization": "Bearer guess"}).status_code == 403
    assert client.get("/metrics").status_code == 401  # metrics_need_key


def test_a_valid_key_in_either_header(keyed):
    client, _ = keyed
    assert client.post("/v1/motions", json=QUICK, headers={"Authorization": f"Bearer {KEY}"}).status_code == 200
    assert client.post("/v1/motions", json=QUICK, headers={"X-API-Key": OTHER_KEY}).status_code == 200
    assert client.get("/metrics", headers={"X-API-Key": KEY}).status_code == 200


def test_health_and_readiness_stay_open(keyed):
    client, _ = keyed
    assert client.get("/healthz").status_code == 200 and client.get("/readyz").status_code == 200


def test_a_key_past_its_concurrent_motions_gets_429(keyed):
    client, app = keyed
    app.state.service.key_slots.in_flight[digest(KEY)] = 1  # one motion of this key in flight (key_max_concurrent 1)
    try:
        busy = client.post("/v1/motions", json=QUICK, headers={"X-API-Key": KEY})
        assert busy.status_code == 429 and busy.headers["retry-after"] == "1" and busy.headers["connection"] == "close"
        assert client.post("/v1/motions", json=QUICK, headers={"X-API-Key": OTHER_KEY}).status_code == 200
    finally:
        app.state.service.key_slots.in_flight.pop(digest(KEY))
    assert client.post("/v1/motions", json=QUICK, headers={"X-API-Key": KEY}).status_code == 200
    assert app.state.service.key_slots.in_flight == {}  # slots are given back


def test_cors_answers_allowed_origins_only(keyed):
    client, _ = keyed
    preflight = {"Access-Control-Request-Method": "POST", "Access-Control-Request-Headers": "x-api-key,content-type"}
    allowed = client.options("/v1/motions", headers={"Origin": "https://app.example", **preflight})
    assert allowed.status_code == 200 and allowed.headers["access-control-allow-origin"] == "https://app.example"
    assert "x-api-key" in allowed.headers["access-control-allow-headers"].lower()
    other = client.options("/v1/motions", headers={"Origin": "https://evil.example", **preflight})
    assert "access-control-allow-origin" not in other.headers
    simple = client.post("/v1/motions", json=QUICK, headers={"Origin": "https://app.example", "X-API-Key": KEY})
    assert simple.headers["access-control-allow-origin"] == "https://app.example"
    assert "x-request-id" in simple.headers["access-control-expose-headers"].lower()
    # A browser frontend may cancel its jobs, and only with its key.
    cancel = client.options(
        "/v1/jobs/some-id",
        headers={
            "Origin": "https://app.example",
            "Access-Control-Request-Method": "DELETE",
            "Access-Control-Request-Headers": "x-api-key",
        },
    )
    assert cancel.status_code == 200 and "DELETE" in cancel.headers["access-control-allow-methods"]
    assert client.delete("/v1/jobs/some-id", headers={"Origin": "https://app.example"}).status_code == 401


def test_no_cors_by_default_and_only_loopback_hosts():
    with TestClient(create_app(Settings(bundle=DEFAULT_BUNDLE)), base_url=LOCAL) as client:
        response = client.get("/healthz", headers={"Origin": "https://app.example"})
        assert "access-control-allow-origin" not in response.headers
        for host in ("localhost", "localhost:8000", "127.0.0.1:8000", "[::1]:8000"):
            assert client.get("/healthz", headers={"Host": host}).status_code == 200, host
        for host in ("evil.example", "127.0.0.1.evil.example", "localhost.evil.example:8000"):  # DNS rebinding
            assert client.get("/healthz", headers={"Host": host}).status_code == 400, host


def test_allowed_hosts_setting():
    settings = Settings(bundle=DEFAULT_BUNDLE, allowed_hosts=["motion.example", "*.internal.example"])
    with TestClient(create_app(settings), base_url="http://motion.example") as client:
        assert client.get("/healthz").status_code == 200
        assert client.get("/healthz", headers={"Host": "a.internal.example"}).status_code == 200
        assert client.get("/healthz", headers={"Host": "localhost"}).status_code == 400


def test_keys_are_digests_and_hash_key_prints_one(capsys):
    with pytest.raises(ValueError, match="digests"):
        Settings(api_keys=[KEY])  # a raw key in the setting is refused, not hashed silently
    assert main(["hash-key", KEY]) == 0
    assert capsys.readouterr().out.strip() == digest(KEY)
    assert main(["hash-key"]) == 0
    key, printed = [line.split()[-1] for line in capsys.readouterr().out.splitlines()]
    assert printed == digest(key) and len(key) >= 32


# ---------------------------------------------------------------- connections of a real server
def test_slow_header_connections_are_closed_after_the_header_timeout(live_server):
    with live_server(header_timeout=0.5) as server:
        slow = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(20)]
        for connection in slow:
            connection.sendall(b"GET /healthz HTTP/1.1\r\nHost: localhost\r\n")  # headers never finished
            connection.settimeout(5)
        started = time.monotonic()
        assert all(connection.recv(1024) == b"" for connection in slow)  # closed by the server
        assert time.monotonic() - started < 4
        for connection in slow:
            connection.close()
        with httpx.Client(base_url=server.url, timeout=10) as client:  # a prompt client is still served,
            assert client.get("/healthz").status_code == 200  # on a kept-alive connection too
            time.sleep(0.8)
            assert client.get("/healthz").status_code == 200


def test_a_header_past_16_kib_is_refused_however_it_arrives(live_server):
    with live_server() as server:
        for pieces in (1, 8):
            head = b"GET /healthz HTTP/1.1\r\nHost: localhost\r\nX-Big: " + b"a" * 100_000 + b"\r\n\r\n"
            connection = socket.create_connection(("127.0.0.1", server.port))
            connection.settimeout(5)
            try:
                for i in range(pieces):
                    connection.sendall(head[i * len(head) // pieces : (i + 1) * len(head) // pieces])
            except OSError:  # closed before the rest arrived
                pass
            answer = connection.recv(4096)
            assert answer.startswith(b"HTTP/1.1 431"), (pieces, answer[:80])
            connection.close()
        assert httpx.get(f"{server.url}/healthz", headers={"X-Fine": "a" * 8000}, timeout=10).status_code == 200


def test_a_request_with_both_transfer_encoding_and_content_length_is_refused(live_server):
    with live_server() as server:
        connection = socket.create_connection(("127.0.0.1", server.port))
        connection.settimeout(5)
        connection.sendall(
            b"POST /v1/motions HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\n"
            b"Content-Length: 4\r\nTransfer-Encoding: chunked\r\n\r\n"
            b"2\r\n{}\r\n0\r\n\r\nGET /healthz HTTP/1.1\r\nHost: localhost\r\n\r\n"
        )
        answer = connection.recv(4096)
        assert answer.startswith(b"HTTP/1.1 400") and b"Transfer-Encoding" in answer, answer[:200]
        assert b"/healthz" not in answer and connection.recv(4096) == b""  # nothing smuggled in after it
        connection.close()


def test_a_body_trickled_in_is_cut_at_the_body_timeout_and_frees_its_slot(live_server):
    with live_server(body_timeout=1.0, max_connections=4) as server:
        trickles = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(3)]
        for connection in trickles:
            connection.sendall(
                b"POST /v1/motions HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\n"
                b"Content-Length: 1000\r\n\r\n{"
            )
            connection.settimeout(5)
        started = time.monotonic()
        for _ in range(3):  # a byte now and then, never the whole body
            time.sleep(0.3)
            for connection in trickles:
                try:
                    connection.sendall(b" ")
                except OSError:
                    pass
        answers = [connection.recv(4096) for connection in trickles]
        assert all(answer.startswith(b"HTTP/1.1 408") for answer in answers), answers
        assert time.monotonic() - started < 4
        for connection in trickles:
            assert connection.recv(4096) == b""  # closed after the answer
            connection.close()
        assert httpx.get(f"{server.url}/healthz", timeout=10).status_code == 200  # the slots are free again


def test_connections_past_the_limit_get_503(live_server):
    with live_server(max_connections=4) as server:
        idle = [socket.create_connection(("127.0.0.1", server.port)) for _ in range(8)]
        try:
            time.sleep(0.3)
            response = httpx.get(f"{server.url}/healthz", timeout=10)
            assert response.status_code == 503
        finally:
            for connection in idle:
                connection.close()


@pytest.mark.slow  # a served process of its own, stopped by a real SIGTERM
def test_sigterm_ends_every_open_stream_with_its_result_or_a_503():
    from httpx_sse import connect_sse

    from tools.bench import Server as ServedProcess

    streams = {
        "short": {"text": "a person waves", "steps": 30},
        "long": {"text": "two people dance", "persons": 2, "duration": 30, "steps": 200},
    }
    events = {name: [] for name in streams}

    def read(name: str, url: str) -> None:
        with httpx.Client(base_url=url, timeout=120) as client:
            with connect_sse(client, "POST", "/v1/motions", json=streams[name]) as source:
                for message in source.iter_sse():
                    events[name].append((message.event, json.loads(message.data)))

    with ServedProcess(DEFAULT_BUNDLE, drain_timeout=4) as server:
        readers = [threading.Thread(target=read, args=(name, server.url)) for name in streams]
        for reader in readers:
            reader.start()
        assert eventually(lambda: all(any(kind == "step" for kind, _ in got) for got in events.values()), 60)
        server.process.send_signal(signal.SIGTERM)
        for reader in readers:
            reader.join(60)
    assert events["short"][-1][0] == "result"
    kind, data = events["long"][-1]
    assert kind == "error" and data["error"]["code"] == 503 and "shutting down" in data["error"]["message"]


def test_sigterm_lets_in_flight_requests_finish(live_server):
    with live_server(drain_timeout=30) as server, httpx.Client(base_url=server.url, timeout=60) as client:
        results = []
        worker = threading.Thread(
            target=lambda: results.append(
                client.post("/v1/motions", json={"text": "a person walks", "duration": 4.0, "steps": 100})
            )
        )
        worker.start()
        assert eventually(lambda: server.admission.in_flight() > 0, 30), "the request never reached the batcher"
        server.server.should_exit = True  # what uvicorn's SIGTERM handler sets
        worker.join(60)
        assert results and results[0].status_code == 200
