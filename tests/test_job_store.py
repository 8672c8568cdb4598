"""The shared job store (service/job_store_redis.py) through the HTTP API: servers sharing one real
redis-server of the test's own (tools/redis_server.py), as replicas behind a load balancer do. A job made
on one is polled, fetched and deleted on another; deleting it there stops its work; finished jobs outlive
a restart; a job whose server is killed fails within its lease; max_jobs and each key's share hold
across servers; results expire; `freemotion serve`'s workers on one box share them too."""

import hashlib
import json
import os
import signal
import subprocess
import sys
import time

import httpx
import pytest
from fastapi.testclient import TestClient
from httpx_sse import connect_sse
from servers import Server, eventually

from service.app import create_app
from service.jobs import StoreUnreachable
from service.settings import DEFAULT_BUNDLE, Settings
from tools.bench import child_pids
from tools.redis_server import REDIS_SERVER, RedisServer

pytestmark = pytest.mark.server
SHORT = {"text": "a person waves", "duration": 2, "steps": 10}
SLOW = {"text": "three people dance together", "persons": 3, "steps": 200, "duration": 6.0}  # many seconds
LEASE = 2.0  # seconds: the servers here renew it every 0.5 s


def started_redis() -> RedisServer:
    if REDIS_SERVER is None:
        pytest.skip("redis-server is not installed (Debian: apt-get install redis-server)")
    return RedisServer()


@pytest.fixture(scope="module")
def redis_server():
    with started_redis() as server:
        yield server


@pytest.fixture
def fresh_redis():
    """A redis-server for one test, which may stop it."""
    with started_redis() as server:
        yield server


@pytest.fixture(scope="module")
def replicas(redis_server):
    """Two servers on database 0, and a client of each."""
    settings = {"job_store": redis_server.url(0), "job_lease": LEASE, "max_persons": 3}
    with (
        Server(**settings) as a,
        Server(**settings) as b,
        httpx.Client(base_url=a.url, timeout=60) as on_a,
        httpx.Client(base_url=b.url, timeout=60) as on_b,
    ):
        yield a, b, on_a, on_b


def status(client: httpx.Client, location: str, **options) -> str:
    return client.get(location, **options).json()["status"]


def test_a_job_made_on_one_server_is_polled_fetched_and_deleted_on_another(replicas):
    *_, on_a, on_b = replicas
    body = {**SHORT, "seed": 3}
    location = on_a.post("/v1/jobs", json=body).headers["location"]
    assert eventually(lambda: status(on_b, location) == "done", 30)
    done = on_b.get(location).json()
    plain = on_a.post("/v1/motions", json=body).json()
    assert done["result"]["id"] == plain["id"] and done["result"]["persons"] == plain["persons"]
    assert on_b.get(done["result_url"]).json() == done["result"] == on_a.get(location).json()["result"]
    assert 0 < done["expires_in"] <= 600 and done["progress"] == {} and done["chunks"] == 0

    glb = {**body, "format": "glb"}
    file_job = on_b.post("/v1/jobs", json=glb).headers["location"]
    assert eventually(lambda: status(on_a, file_job) == "done", 30)
    fetched = on_a.get(f"{file_job}/result")
    assert fetched.content == on_b.post("/v1/motions", json=glb).content
    assert fetched.headers["content-type"] == "model/gltf-binary" and ".glb" in fetched.headers["content-disposition"]

    assert on_b.delete(location).status_code == 204
    assert on_a.get(location).status_code == 404 and on_b.get(f"{location}/result").status_code == 404
    assert on_a.delete(location).status_code == 404
    assert on_a.get("/v1/jobs/" + "j" * 10_000).status_code == 404


def test_a_stream_on_one_server_is_a_job_on_the_other(replicas):
    *_, on_a, on_b = replicas
    with connect_sse(on_a, "POST", "/v1/motions", json=SHORT) as source:
        stream = [(message.event, message.json()) for message in source.iter_sse()]
    (kind, accepted), (last, result) = stream[0], stream[-1]
    assert kind == "accepted" and last == "result"
    seen = on_b.get(accepted["status_url"]).json()  # written before the stream's result was sent
    assert seen["status"] == "done" and seen["result"]["id"] == result["id"]


def test_a_long_motions_chunks_are_fetched_from_another_server(replicas):
    *_, on_a, on_b = replicas
    location = on_a.post("/v1/jobs", json={**SHORT, "duration": 12}).headers["location"]  # two windows
    assert eventually(lambda: status(on_b, location) == "done", 60)
    count = on_b.get(location).json()["chunks"]
    assert count > 1
    chunks = [on_b.get(f"{location}/chunks/{index}").json() for index in range(count)]
    assert [chunk["index"] for chunk in chunks] == list(range(count)) and chunks[-1]["last"]
    assert sum(chunk["frames"] for chunk in chunks) == 240
    missing = on_b.get(f"{location}/chunks/{count}")
    assert missing.status_code == 404 and f"0..{count - 1}" in missing.json()["error"]["message"]
    single = on_a.post("/v1/jobs", json=SHORT).headers["location"]
    assert eventually(lambda: status(on_b, single) == "done", 30)
    assert "one window" in on_b.get(f"{single}/chunks/0").json()["error"]["message"]


def test_deleting_a_job_on_another_server_stops_its_work(replicas):
    a, _, on_a, on_b = replicas
    location = on_a.post("/v1/jobs", json=SLOW).headers["location"]
    assert eventually(lambda: status(on_b, location) == "running", 30)
    assert on_b.get(location).json()["progress"]["steps"] == 200  # the progress A writes
    assert on_b.delete(location).status_code == 204
    assert a.wait_until_idle(5)  # A's next write found the job gone and cancelled its ticket
    assert on_a.get(location).status_code == 404


def test_finished_jobs_outlive_a_restart_and_running_ones_fail(live_server, fresh_redis):
    settings = {"job_store": fresh_redis.url(), "job_lease": LEASE, "max_persons": 3}
    with live_server(**settings) as first, httpx.Client(base_url=first.url, timeout=60) as client:
        done = client.post("/v1/jobs", json={**SHORT, "format": "bvh"}).headers["location"]
        assert eventually(lambda: status(client, done) == "done", 30)
        result = client.get(f"{done}/result").content
        running = client.post("/v1/jobs", json=SLOW).headers["location"]
        assert eventually(lambda: status(client, running) == "running", 30)
    with live_server(**settings) as second, httpx.Client(base_url=second.url, timeout=60) as client:
        assert client.get(f"{done}/result").content == result
        stopped = client.get(running).json()  # failed when its server shut down, not left to its lease
        assert stopped["status"] == "failed" and stopped["error"]["code"] == 503
        assert "shut down" in stopped["error"]["message"]
        fresh_redis.stop()
        unreachable = client.get(done)
        assert unreachable.status_code == 503 and unreachable.headers["retry-after"] == "1"
        assert "does not answer" in unreachable.json()["error"]["message"]
        assert client.post("/v1/jobs", json=SHORT).status_code == 503
        assert client.post("/v1/motions", json=SHORT).status_code == 200  # a plain request needs no store


def test_max_jobs_and_each_keys_share_hold_across_servers(redis_server):
    keys = ["alice-key", "bob-key"]
    settings = {
        "job_store": redis_server.url(1),
        "job_lease": LEASE,
        "max_persons": 3,
        "max_jobs": 2,
        "api_keys": [hashlib.sha256(key.encode()).hexdigest() for key in keys],
    }
    alice, bob = ({"X-API-Key": key} for key in keys)
    with (
        Server(**settings) as one,
        Server(**settings) as two,
        httpx.Client(base_url=one.url, timeout=60) as on_one,
        httpx.Client(base_url=two.url, timeout=60) as on_two,
    ):
        first = on_one.post("/v1/jobs", json=SHORT, headers=alice).headers["location"]
        assert eventually(lambda: status(on_two, first, headers=alice) == "done", 30)
        slow = on_two.post("/v1/jobs", json=SLOW, headers=bob).headers["location"]
        # Full: bob holds his even share (1 of 2), so alice's result stays and bob is refused, on either server.
        refused = on_one.post("/v1/jobs", json=SHORT, headers=bob)
        assert refused.status_code == 429 and "max_jobs" in refused.json()["error"]["message"]
        assert int(refused.headers["retry-after"]) >= 1
        assert on_two.get(first, headers=alice).status_code == 200
        assert on_one.get(slow, headers=alice).status_code == 404  # another key's job
        # Alice's own oldest result makes room for her next job.
        assert on_one.post("/v1/jobs", json=SHORT, headers=alice).status_code == 202
        assert on_two.get(first, headers=alice).status_code == 404
        assert on_one.delete(slow, headers=bob).status_code == 204 and two.wait_until_idle(5)
        assert one.wait_until_idle(30)


def test_a_keys_motions_in_flight_are_bounded_across_servers(redis_server):
    key = "carol-key"
    settings = {
        "job_store": redis_server.url(2),
        "job_lease": LEASE,
        "max_persons": 3,
        "key_max_concurrent": 1,
        "api_keys": [hashlib.sha256(key.encode()).hexdigest()],
    }
    carol = {"X-API-Key": key}
    with (
        Server(**settings) as one,
        Server(**settings) as two,
        httpx.Client(base_url=one.url, timeout=60) as on_one,
        httpx.Client(base_url=two.url, timeout=60) as on_two,
    ):
        slow = on_one.post("/v1/jobs", json=SLOW, headers=carol).headers["location"]  # holds her one slot
        for refused in (
            on_two.post("/v1/motions", json=SHORT, headers=carol),
            on_two.post("/v1/jobs", json=SHORT, headers=carol),
            on_one.post("/v1/motions", json=SHORT, headers=carol),
        ):
            assert refused.status_code == 429 and refused.headers["retry-after"] == "1"
            assert "key_max_concurrent" in refused.json()["error"]["message"]
        assert on_two.delete(slow, headers=carol).status_code == 204 and one.wait_until_idle(5)
        assert eventually(lambda: on_two.post("/v1/motions", json=SHORT, headers=carol).status_code == 200, 10)
        assert redis_server.client(2).zcard(f"freemotion:key:{settings['api_keys'][0]}:slots") == 0  # given back


def test_the_slot_of_a_killed_server_lapses_within_its_lease(redis_server):
    from tools.bench import Server as ServedProcess

    key = "dave-key"
    settings = {
        "job_store": redis_server.url(3),
        "job_lease": LEASE,
        "max_persons": 3,
        "key_max_concurrent": 1,
        "api_keys": json.dumps([hashlib.sha256(key.encode()).hexdigest()]),
    }
    dave = {"X-API-Key": key}
    with (
        ServedProcess(DEFAULT_BUNDLE, **settings) as doomed,
        Server(**{**settings, "api_keys": json.loads(settings["api_keys"])}) as survivor,
        httpx.Client(base_url=survivor.url, timeout=60) as client,
    ):
        assert httpx.post(f"{doomed.url}/v1/jobs", json=SLOW, headers=dave, timeout=60).status_code == 202
        assert client.post("/v1/motions", json=SHORT, headers=dave).status_code == 429
        doomed.process.kill()
        killed = time.monotonic()
        assert eventually(lambda: client.post("/v1/motions", json=SHORT, headers=dave).status_code == 200, 3 * LEASE)
        assert time.monotonic() - killed < 3 * LEASE


def test_a_keys_motions_go_on_without_the_redis_bounded_on_each_server(fresh_redis):
    key = "erin-key"
    digest = hashlib.sha256(key.encode()).hexdigest()
    settings = {
        "job_store": fresh_redis.url(),
        "job_lease": LEASE,
        "max_persons": 3,
        "key_max_concurrent": 1,
        "api_keys": [digest],
    }
    erin = {"X-API-Key": key}
    with Server(**settings) as server, httpx.Client(base_url=server.url, timeout=60) as client:
        fresh_redis.stop()
        assert client.post("/v1/motions", json=SHORT, headers=erin).status_code == 200
        alone = server.app.state.service.key_slots.alone
        assert alone.in_flight == {}  # given back
        alone.in_flight[digest] = 1  # a motion of hers in flight on this server
        assert client.post("/v1/motions", json=SHORT, headers=erin).status_code == 429
        del alone.in_flight[digest]


@pytest.fixture(scope="module")
def short_lived(redis_server):
    """`freemotion serve` in a process of its own on database 0, its results kept for 1 s: the last test
    that takes it kills it."""
    from tools.bench import Server as ServedProcess

    with (
        ServedProcess(
            DEFAULT_BUNDLE, job_store=redis_server.url(0), job_lease=LEASE, job_ttl=1.0, max_persons=3
        ) as server,
        httpx.Client(base_url=server.url, timeout=60) as client,
    ):
        yield server, client


def test_results_expire_after_job_ttl_on_every_server(replicas, short_lived, redis_server):
    *_, on_b = replicas
    _, client = short_lived
    redis = redis_server.client(0)
    location = client.post("/v1/jobs", json=SHORT).headers["location"]
    assert eventually(lambda: status(on_b, location) == "done", 30)
    job_id = location.rsplit("/", 1)[1]
    assert redis.keys(f"freemotion:job:{job_id}*")
    assert eventually(lambda: on_b.get(location).status_code == 404, 5)  # the ttl of the server that made it
    assert not redis.keys(f"freemotion:job:{job_id}*")
    assert client.post("/v1/jobs", json=SHORT).status_code == 202
    assert not redis.hexists("freemotion:jobs", job_id)  # the next submission dropped its entry


def test_a_job_whose_server_is_killed_fails_within_its_lease(replicas, short_lived):
    *_, on_b = replicas
    doomed, client = short_lived
    location = client.post("/v1/jobs", json=SLOW).headers["location"]
    assert eventually(lambda: status(on_b, location) == "running", 30)
    doomed.process.kill()
    killed = time.monotonic()
    assert eventually(lambda: status(on_b, location) == "failed", 2 * LEASE)
    assert time.monotonic() - killed < 2 * LEASE
    error = on_b.get(location).json()["error"]
    assert error["code"] == 503 and "send the request again" in error["message"]
    assert on_b.get(f"{location}/result").status_code == 503


def test_a_server_whose_redis_does_not_answer_does_not_start(fresh_redis):
    url = fresh_redis.url()
    fresh_redis.stop()
    app = create_app(Settings(bundle=DEFAULT_BUNDLE, job_store=url))
    with pytest.raises(StoreUnreachable, match=f"the job store at {url} does not answer"), TestClient(app):
        pass


@pytest.mark.parametrize("value", ["redis", "http://cache:6379", "redis://cache:port/0"])
def test_the_job_store_is_memory_or_a_redis_url(value):
    with pytest.raises(ValueError, match='job_store is "memory" or a Redis URL'):
        Settings(job_store=value)


def worker_pids(pid: int) -> set[int]:
    """The worker processes `freemotion serve` started: its children that multiprocessing spawned."""
    return {child for child in child_pids(pid) if "spawn_main" in open(f"/proc/{child}/cmdline").read()}


def test_workers_on_one_box_share_the_socket_the_jobs_and_outlive_a_killed_one(redis_server):
    from tools.bench import Server as ServedProcess

    settings = {"workers": 2, "threads": 1, "job_store": redis_server.url(5), "max_persons": 3}
    with ServedProcess(DEFAULT_BUNDLE, **settings) as served:
        assert eventually(lambda: len(worker_pids(served.process.pid)) == 2, 60)
        first = worker_pids(served.process.pid)
        location = httpx.post(f"{served.url}/v1/jobs", json=SHORT, timeout=60).headers["location"]
        # Each request on a new connection, whichever worker accepts it, finds the job.
        assert eventually(lambda: httpx.get(served.url + location, timeout=60).json()["status"] == "done", 30)
        assert all(httpx.get(served.url + location, timeout=60).status_code == 200 for _ in range(8))
        os.kill(min(first), signal.SIGKILL)
        assert all(httpx.post(f"{served.url}/v1/motions", json=SHORT, timeout=60).status_code == 200 for _ in range(3))
        assert eventually(lambda: len(worker_pids(served.process.pid) - first) == 1, 60)  # started again


def test_workers_without_a_shared_job_store_refuse_to_start():
    env = {**os.environ, "FREEMOTION_WORKERS": "2", "FREEMOTION_BUNDLE": str(DEFAULT_BUNDLE)}
    served = subprocess.run(
        [sys.executable, "-m", "service.cli", "serve", "--port", "0"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert served.returncode != 0 and "2 workers need FREEMOTION_JOB_STORE, a Redis URL" in served.stderr
