"""The service on Ray Serve (service/ray_app.py): `freemotion serve --ray` on a local Ray instance, its
proxy on loopback, 2 replicas of the shipped bundle at 1 thread each, the requests kept small. Compared
with the one-box server, pushed past Ray's queue, and one replica's process killed under load.

Marked slow (Ray and its replicas take tens of seconds to start); .ci/run runs it.
"""

import json
import os
import signal
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor

import httpx
import pytest
from servers import Server as OneBox
from servers import eventually

from service.ray_app import REPLICA_HEADER
from tools.bench import Server as ServeProcess
from tools.soak import replica_processes

pytestmark = pytest.mark.slow
MAX_ONGOING, MAX_QUEUED = 2, 8  # per replica, and Ray's queue in front of them
SMALL = {"text": "a person walks forward", "duration": 1.0, "steps": 2, "seed": 3}


@pytest.fixture(scope="module")
def ray_server(shipped_bundle):
    with ServeProcess(
        shipped_bundle,
        ray=True,
        ray_min_replicas=2,
        ray_max_replicas=2,
        threads=1,
        max_persons=2,
        ray_max_ongoing_requests=MAX_ONGOING,
        ray_max_queued_requests=MAX_QUEUED,
    ) as server:
        yield server


@pytest.fixture(scope="module")
def one_box():
    with OneBox(max_persons=2) as server:
        yield server


def comparable(response: httpx.Response):
    """The answer without what differs between two runs of one request: request ids and timings."""
    if not response.headers.get("content-type", "").startswith("application/json"):
        return response.content
    body = response.json()
    if isinstance(body, dict):
        body.pop("timing", None)
        body.get("error", {}).pop("request_id", None)
    return body


CASES = [
    ("GET", "/v1/capabilities", {}),
    ("GET", "/healthz", {}),
    ("GET", "/openapi.json", {}),
    ("GET", "/no/such/route", {}),
    ("POST", "/v1/motions", {"json": SMALL}),
    ("POST", "/v1/motions", {"json": {**SMALL, "persons": 2, "format": "glb"}}),
    ("POST", "/v1/motions", {"json": {**SMALL, "persons": 2, "format": "bvh", "rig": "mixamo"}}),
    ("POST", "/v1/motions", {"json": {**SMALL, "persons": 3}}),  # over max_persons: 422
    ("POST", "/v1/motions", {"json": {**SMALL, "duration": "long"}}),
    ("POST", "/v1/motions", {"content": b"{not json", "headers": {"content-type": "application/json"}}),
    ("POST", "/v1/motions", {"content": b"text=walk", "headers": {"content-type": "text/plain"}}),
    ("POST", "/v1/motions", {"content": b"x" * (300 * 1024), "headers": {"content-type": "application/json"}}),
    ("DELETE", "/v1/motions", {}),
]


@pytest.mark.parametrize("method, path, options", CASES, ids=[f"{m} {p} {i}" for i, (m, p, _) in enumerate(CASES)])
def test_ray_answers_as_the_one_box_server_does(ray_server, one_box, method, path, options):
    ray_answer = httpx.request(method, ray_server.url + path, timeout=60, **options)
    box_answer = httpx.request(method, one_box.url + path, timeout=60, **options)
    assert ray_answer.status_code == box_answer.status_code
    assert ray_answer.headers.get("content-type") == box_answer.headers.get("content-type")
    assert comparable(ray_answer) == comparable(box_answer)
    assert ray_answer.headers[REPLICA_HEADER]
    assert len(ray_answer.headers.get_list("x-request-id")) == 1  # Ray's proxy sends it, the app does not too


def test_the_progress_stream_ends_in_the_same_motion(ray_server, one_box):
    def streamed(url):
        with httpx.stream(
            "POST", url + "/v1/motions", json=SMALL, headers={"accept": "text/event-stream"}, timeout=60
        ) as response:
            assert response.status_code == 200
            kinds, data = [], None
            for line in response.iter_lines():
                if line.startswith("event:"):
                    kinds.append(line.split(":", 1)[1].strip())
                elif line.startswith("data:") and kinds[-1] == "result":
                    data = json.loads(line.split(":", 1)[1])
            data.pop("timing")
            return kinds[0], kinds[-1], data

    assert streamed(ray_server.url) == streamed(one_box.url)


def test_requests_spread_over_both_replicas(ray_server):
    with httpx.Client(base_url=ray_server.url, timeout=60) as client, ThreadPoolExecutor(4) as pool:
        answers = list(
            pool.map(lambda seed: client.post("/v1/motions", json={**SMALL, "steps": 10, "seed": seed}), range(24))
        )
    assert {answer.status_code for answer in answers} == {200}
    served = Counter(answer.headers[REPLICA_HEADER] for answer in answers)
    assert len(served) == 2, served


def test_past_rays_queue_clients_get_429_with_retry_after(ray_server):
    """More requests at once than the replicas take plus Ray's queue: the rest are refused at once."""
    burst = 2 * MAX_ONGOING + MAX_QUEUED + 8
    with (
        httpx.Client(base_url=ray_server.url, timeout=120, limits=httpx.Limits(max_connections=burst)) as client,
        ThreadPoolExecutor(burst) as pool,
    ):
        answers = list(
            pool.map(
                lambda seed: client.post("/v1/motions", json={**SMALL, "duration": 4.0, "steps": 30, "seed": seed}),
                range(burst),
            )
        )
    statuses = Counter(answer.status_code for answer in answers)
    assert set(statuses) == {200, 429}, statuses
    assert statuses[200] >= 2 * MAX_ONGOING
    for answer in answers:
        if answer.status_code == 429:  # Ray's own refusal, in the service's JSON error (service/ray_proxy.py)
            assert int(answer.headers["retry-after"]) >= 1 and answer.headers["connection"] == "close"
            assert answer.json()["error"]["code"] == 429 and answer.headers["content-type"] == "application/json"


def test_a_killed_replica_fails_its_requests_cleanly_and_comes_back(ray_server):
    """Clients keep posting while one replica's process is killed: the requests it held are sent again to
    the other (service/ray_proxy.py), so every request succeeds, none hangs, and Ray starts a replica in
    its place."""
    before = replica_processes()
    assert len(before) == 2
    with httpx.Client(base_url=ray_server.url, timeout=60) as client:
        ids_before = {client.get("/healthz").headers[REPLICA_HEADER] for _ in range(20)}
    answers, stop = [], time.monotonic() + 40

    def keep_posting(seed):
        with httpx.Client(base_url=ray_server.url, timeout=60) as client:
            while time.monotonic() < stop:
                started = time.monotonic()
                try:
                    answer = client.post(
                        "/v1/motions", json={k: v for k, v in SMALL.items() if k != "seed"} | {"steps": 10}
                    )  # no seed: the proxy draws one, so that a retry is the same motion
                    answers.append(
                        (started, time.monotonic() - started, answer.status_code, answer.headers.get(REPLICA_HEADER))
                    )
                except httpx.HTTPError as error:
                    answers.append((started, time.monotonic() - started, type(error).__name__, None))

    clients = [threading.Thread(target=keep_posting, args=(seed,)) for seed in range(3)]
    for thread in clients:
        thread.start()
    time.sleep(5)
    killed_at = time.monotonic()
    os.kill(before[0], signal.SIGKILL)
    for thread in clients:
        thread.join()

    statuses = Counter(status for _, _, status, _ in answers)
    assert set(statuses) == {200}, statuses  # none lost with the replica, no timeout, no refusal
    assert max(seconds for _, seconds, _, _ in answers) < 30
    late = {replica for started, _, status, replica in answers if started > killed_at + 25 and status == 200}
    assert len(late) == 2 and late - ids_before, (ids_before, late)  # a new replica serves beside the survivor
    assert len(replica_processes()) == 2 and before[0] not in replica_processes()


def ray_processes() -> set[int]:
    """The pids of this machine's Ray processes (its daemons, agents and workers, named so by Ray)."""
    found = set()
    for entry in os.listdir("/proc"):
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as cmdline:
                program = cmdline.read().split(b"\0")[0]
        except OSError:
            continue
        if b"ray" in program.lower() and b"pytest" not in program:
            found.add(int(entry))
    return found


def test_sigterm_takes_the_whole_ray_instance_down(shipped_bundle):
    """`freemotion serve --ray` on SIGTERM drains and stops the Ray it started, agents and all (they used
    to outlive it, ignoring SIGTERM)."""
    before = ray_processes()
    server = ServeProcess(shipped_bundle, ray=True, threads=1, max_persons=1)
    try:
        started = ray_processes() - before
        assert started
        server.process.send_signal(signal.SIGTERM)
        assert server.process.wait(60) == 0
        assert eventually(lambda: not (ray_processes() & started), 10), ray_processes() & started
    finally:
        server.close()
