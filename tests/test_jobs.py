"""Long requests on the shipped bundle: the progress stream read by a real SSE client (httpx-sse), and the
jobs API polled by many clients at once; cancelling, bounds and expiry."""

import asyncio
import hashlib
import threading
import time
from types import SimpleNamespace

import httpx
import pytest
from httpx_sse import connect_sse
from servers import Server, eventually

from service.jobs import MemoryJobStore, StoreFull

pytestmark = pytest.mark.server
TWO = {"text": "two people shake hands", "persons": 2, "steps": 20}
SLOW = {"text": "three people dance together", "persons": 3, "steps": 200, "duration": 6.0}  # about seconds


@pytest.fixture(scope="module")
def server():
    """One server for the tests that need no settings of their own."""
    with Server(max_persons=3) as server:
        yield server


@pytest.fixture
def client(server):
    with httpx.Client(base_url=server.url, timeout=120) as client:
        yield client


def events(client: httpx.Client, body: dict) -> list[tuple[str, dict]]:
    with connect_sse(client, "POST", "/v1/motions", json=body) as source:
        assert source.response.status_code == 200
        assert source.response.headers["content-type"].startswith("text/event-stream")
        return [(message.event, message.json()) for message in source.iter_sse()]


def test_the_stream_reports_each_person_and_step_then_the_motion(client):
    body = {**TWO, "seed": 5}
    stream = events(client, body)
    kinds = [kind for kind, _ in stream]
    assert kinds[0] == "accepted" and kinds[-1] == "result" and "error" not in kinds
    persons = [data for kind, data in stream if kind == "person"]
    assert persons == [{"persons": [0], "persons_total": 2}, {"persons": [1], "persons_total": 2}]
    steps = [data for kind, data in stream if kind == "step"]
    assert steps and all(s["steps"] == 20 and 0 <= s["step"] <= 20 for s in steps)
    fractions = [s["fraction"] for s in steps]
    assert fractions == sorted(fractions) and fractions[-1] > 0.5
    # The result is the plain request's response, and the stream's job keeps it for polling.
    plain = client.post("/v1/motions", json=body).json()
    result = stream[-1][1]
    assert result["id"] == plain["id"] and result["persons"] == plain["persons"]
    status = client.get(stream[0][1]["status_url"]).json()
    assert status["status"] == "done" and status["result"]["id"] == plain["id"]


@pytest.mark.parametrize("mode", ["recursive", "parallel"])
def test_every_persons_start_is_sent_even_when_quicker_than_a_look(client, mode):
    stream = events(client, {"text": "three people dance", "persons": 3, "steps": 1, "duration": 1, "mode": mode})
    persons = [data["persons"] for kind, data in stream if kind == "person"]
    assert persons == ([[0], [1], [2]] if mode == "recursive" else [[0, 1, 2]]) and stream[-1][0] == "result"


def test_a_streamed_glb_is_fetched_from_the_link(client):
    body = {"text": "a person jumps", "seed": 2, "steps": 10, "format": "glb"}
    kind, link = events(client, body)[-1]
    assert kind == "result" and link["media_type"] == "model/gltf-binary"
    fetched = client.get(link["url"])
    assert fetched.status_code == 200 and fetched.content == client.post("/v1/motions", json=body).content
    assert link["filename"] in fetched.headers["content-disposition"]


def test_the_stream_reports_the_place_in_the_queue(live_server):
    # One lane, one request at a time: the stream waits for the job before it.
    with (
        live_server(max_persons=3, max_batch=1, light_seconds=1000) as server,
        httpx.Client(base_url=server.url, timeout=120) as client,
    ):
        blocker = client.post("/v1/jobs", json={**TWO, "steps": 100})
        assert blocker.status_code == 202
        assert eventually(lambda: client.get(blocker.headers["location"]).json()["status"] == "running", 30)
        stream = events(client, {"text": "a person waves", "steps": 10})
        kinds = [kind for kind, _ in stream]
        assert kinds[:2] == ["accepted", "queued"] and stream[1][1] == {"position": 1}
        assert kinds.index("queued") < kinds.index("person") and kinds[-1] == "result"
        assert client.get(blocker.headers["location"]).json()["status"] == "done"  # first in, first out


def test_a_stream_client_that_goes_away_cancels_the_work(server, client):
    with connect_sse(client, "POST", "/v1/motions", json=SLOW) as source:
        messages = source.iter_sse()
        accepted = next(messages).json()
        assert next(kind for kind in (m.event for m in messages) if kind == "step")
    # Closed after the first step: the job is dropped long before its 600 sampler steps would end.
    assert server.wait_until_idle(10)
    assert client.get(accepted["status_url"]).status_code == 404


def test_jobs_under_concurrent_polling(server, client):
    seeds = range(6)

    async def run(url: str):
        async with httpx.AsyncClient(base_url=url, timeout=60) as client:

            async def one(seed: int):
                accepted = await client.post("/v1/jobs", json={**TWO, "seed": seed})
                assert accepted.status_code == 202, accepted.text
                location, seen = accepted.headers["location"], []
                while True:
                    status = (await client.get(location)).json()
                    seen.append(status)
                    if status["status"] not in ("queued", "running"):
                        break
                    await asyncio.sleep(0.01)
                return accepted.json(), seen

            return await asyncio.gather(*(one(seed) for seed in seeds))

    results = asyncio.run(run(server.url))
    order = {"queued": 0, "running": 1, "done": 2}
    for seed, (accepted, seen) in zip(seeds, results):
        assert accepted["status"] in ("queued", "running") and accepted["expires_in"] is None
        statuses = [order[s["status"]] for s in seen]
        assert statuses == sorted(statuses) and statuses[-1] == 2  # only forward, and done
        fractions = [s["progress"]["fraction"] for s in seen if s["status"] == "running"]
        assert fractions == sorted(fractions)
        done = seen[-1]
        assert 0 < done["expires_in"] <= 600 and done["progress"] == {}
        plain = client.post("/v1/motions", json={**TWO, "seed": seed}).json()
        assert done["result"]["id"] == plain["id"] and done["result"]["persons"] == plain["persons"]
        assert client.get(done["result_url"]).json() == done["result"]
    assert len({done["result"]["id"] for _, (*_, done) in results}) == len(seeds)


def test_deleting_a_job_cancels_it(server, client):
    location = client.post("/v1/jobs", json=SLOW).headers["location"]
    assert eventually(lambda: client.get(location).json()["status"] == "running", 30)
    unfinished = client.get(f"{location}/result")
    assert unfinished.status_code == 409 and unfinished.headers["retry-after"] == "1"
    assert client.delete(location).status_code == 204
    assert server.wait_until_idle(5)
    assert client.get(location).status_code == 404 and client.delete(location).status_code == 404


def test_the_job_store_is_bounded_and_results_expire(live_server):
    # One lane, one request at a time: the first job ends first.
    with (
        live_server(max_persons=3, max_batch=1, light_seconds=1000, max_jobs=2, job_ttl=1.0) as server,
        httpx.Client(base_url=server.url, timeout=60) as client,
    ):
        first, second = (
            client.post("/v1/jobs", json=body).headers["location"]
            for body in ({**TWO, "steps": 60}, {**TWO, "steps": 30})
        )
        full = client.post("/v1/jobs", json=TWO)
        assert full.status_code == 429 and int(full.headers["retry-after"]) >= 1
        assert "max_jobs" in full.json()["error"]["message"]
        assert eventually(lambda: client.get(second).json()["status"] == "done", 30)
        # Full of finished jobs: a new one makes room by dropping the one that ended first.
        third = client.post("/v1/jobs", json={**TWO, "steps": 5})
        assert third.status_code == 202
        assert client.get(first).status_code == 404 and client.get(second).status_code == 200
        assert eventually(lambda: client.get(second).status_code == 404, 5)  # its job_ttl passed
        assert server.wait_until_idle(30)


def test_one_key_cannot_push_another_keys_results_out():
    store, now = MemoryJobStore(max_jobs=4, ttl=600, timeout=60, manifest={}), time.time()

    def hold(name: str, owner: str, ended: float | None) -> None:  # a job record as make_room sees it
        store.jobs[name] = SimpleNamespace(id=name, owner=owner, ended=None if ended is None else now + ended)

    for name, owner, ended in (("b1", "bob", 1), ("a2", "alice", 2), ("a3", "alice", 3), ("a", "alice", None)):
        hold(name, owner, ended)
    asyncio.run(store.make_room("alice"))  # her own oldest result goes, not bob's older one
    assert set(store.jobs) == {"b1", "a3", "a"}
    hold("a4", "alice", 4)
    asyncio.run(store.make_room("carol"))  # under an even share (4 / 3): alice, past hers, gives up her oldest
    assert set(store.jobs) == {"b1", "a4", "a"}
    store.jobs.pop("a4")
    hold("a'", "alice", None)
    hold("c", "carol", None)  # bob 1 finished, alice 2 running, carol 1 running: nobody past a share of 1
    with pytest.raises(StoreFull):
        asyncio.run(store.make_room("dave"))  # bob's result stays: refused instead
    assert "b1" in store.jobs


def test_a_job_belongs_to_the_key_that_made_it(live_server):
    keys = ["alice-key", "bob-key"]
    digests = [hashlib.sha256(key.encode()).hexdigest() for key in keys]
    with live_server(api_keys=digests) as server, httpx.Client(base_url=server.url, timeout=60) as client:
        alice, bob = ({"X-API-Key": key} for key in keys)
        accepted = client.post("/v1/jobs", json={"text": "a person bows", "steps": 5}, headers=alice)
        location = accepted.headers["location"]
        assert client.get(location).status_code == 401
        assert client.get(location, headers=bob).status_code == 404
        assert client.delete(location, headers=bob).status_code == 404
        assert eventually(lambda: client.get(location, headers=alice).json()["status"] == "done", 30)


@pytest.mark.parametrize("path", ["/v1/jobs", "/v1/motions"])
def test_refusals_come_before_any_work(server, client, path):
    held = len(server.app.state.service.jobs.jobs)
    headers = {"Accept": "text/event-stream"}
    too_many = client.post(path, json={"text": "a crowd", "persons": 4}, headers=headers)
    assert too_many.status_code == 422 and too_many.json()["error"]["fields"][0]["field"] == "persons"
    assert server.admission.in_flight() == 0 and len(server.app.state.service.jobs.jobs) == held


def test_streams_and_jobs_run_beside_plain_requests(server, client):
    """A thread of plain requests while a stream runs: each gets its own motion."""
    plain = []
    worker = threading.Thread(
        target=lambda: plain.extend(
            client.post("/v1/motions", json={"text": "a person walks", "seed": s, "steps": 10}).status_code
            for s in range(4)
        )
    )
    worker.start()
    stream = events(client, {**TWO, "seed": 1})
    worker.join(60)
    assert plain == [200] * 4 and stream[-1][0] == "result"
    assert stream[0][1]["id"] in server.app.state.service.jobs.jobs  # the stream's job, kept for polling until job_ttl
