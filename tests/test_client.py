"""The typed client (service/client.py) against a live server on the shipped bundle: sync and async, files,
the progress stream, jobs, errors, and retries on 429 that wait the Retry-After the server sends."""

import asyncio
import hashlib
import time
import zipfile

import httpx
import pytest
from readers import GlbReader
from servers import Server

from service.client import AsyncClient, Client, Event, ServiceError
from service.schemas import ChunkOut, MotionResponse

KEY = "client-test-key"
pytestmark = pytest.mark.server


@pytest.fixture(scope="module")
def server():
    with Server(max_persons=2) as server:
        yield server


class CountingTransport(httpx.HTTPTransport):
    """The real transport, remembering each answer's status and when it came."""

    def __init__(self):
        super().__init__()
        self.answers = []

    def handle_request(self, request):
        response = super().handle_request(request)
        self.answers.append((response.status_code, time.monotonic()))
        return response


def test_the_sync_client_generates_saves_streams_and_runs_jobs(server, tmp_path):
    with Client(server.url) as client:
        assert client.capabilities()["fps"] == 20
        motion = client.generate("two people shake hands", persons=2, seed=4, steps=10)
        assert isinstance(motion, MotionResponse) and len(motion.persons) == 2 and motion.seed == 4
        raw = httpx.post(
            f"{server.url}/v1/motions",
            json={"text": "two people shake hands", "persons": 2, "seed": 4, "steps": 10},
            timeout=60,
        ).json()
        # the JSON names rig_id only for a motion on an uploaded rig; the typed response has it as None
        assert motion.rig_id is None and "rig_id" not in raw
        assert motion.model_dump(mode="json", exclude={"timing", "rig_id"}) == {
            k: v for k, v in raw.items() if k != "timing"
        }

        glb = client.save("two people shake hands", tmp_path / "scene.glb", persons=2, seed=4, steps=10)
        assert len(GlbReader(glb.read_bytes()).gltf.skins) == 2
        with zipfile.ZipFile(client.save("two people hug", tmp_path / "scene.zip", persons=2, steps=5)) as archive:
            assert archive.namelist() == ["person_1.bvh", "person_2.bvh"]
        assert client.save("a person bows", tmp_path / "bow.bvh", steps=5).read_text().startswith("HIERARCHY")
        with pytest.raises(ValueError, match="suffix"):
            client.save("a person bows", tmp_path / "bow.fbx")

        stream = list(client.stream("two people shake hands", persons=2, seed=4, steps=10))
        assert all(isinstance(event, Event) for event in stream) and stream[0].kind == "accepted"
        assert {"person", "step"} <= {event.kind for event in stream}
        assert stream[-1].kind == "result" and stream[-1].data.id == motion.id
        assert stream[-1].data.persons == motion.persons

        job = client.submit("a person jumps", seed=3, steps=10, format="glb")
        assert job.status in ("queued", "running", "done")
        deadline = time.monotonic() + 30
        while (job := client.job(job.id)).status != "done" and time.monotonic() < deadline:
            time.sleep(0.02)
        assert job.result_url and GlbReader(client.job_result(job.id)).gltf.animations
        client.cancel(job.id)
        with pytest.raises(ServiceError) as gone:
            client.job(job.id)
        assert gone.value.status == 404 and gone.value.request_id


def test_a_timeline_streams_typed_chunks_and_a_jobs_chunks_are_fetched(server):
    timeline = [{"text": "a person walks forward", "duration": 6}, {"text": "a person waves", "duration": 5}]
    with Client(server.url) as client:
        stream = list(client.stream(segments=timeline, seed=2, steps=10))
        chunks = [event.data for event in stream if event.kind == "chunk"]
        assert chunks and all(isinstance(chunk, ChunkOut) for chunk in chunks) and chunks[-1].last
        result = stream[-1].data
        assert sum(chunk.frames for chunk in chunks) == result.frames == 220
        assert [s.texts for s in result.segments] == [["a person walks forward"], ["a person waves"]]
        job = client.submit(segments=timeline, seed=2, steps=10)
        deadline = time.monotonic() + 60
        while (job := client.job(job.id)).status != "done" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert job.chunks == len(chunks)
        assert client.job_chunk(job.id, 0) == chunks[0]


def test_errors_name_the_status_and_the_fields(server):
    with Client(server.url) as client:
        with pytest.raises(ServiceError) as refused:
            client.generate("a crowd", persons=3)
        assert refused.value.status == 422 and refused.value.fields[0]["field"] == "persons"
    with Client(server.url) as client:  # the server's own answers to bodies its schema refuses
        answers = [
            client.http.post("/v1/motions", json=body).json()["error"]
            for body in ({"text": "a person walks", "duration": -1}, {"text": ""})
        ]
    offline = Client("http://127.0.0.1:9")  # nothing listens: the body is checked before it is sent
    for options, answer in zip(({"text": "a person walks", "duration": -1}, {"text": ""}), answers):
        with pytest.raises(ServiceError) as refused:
            offline.generate(**options)
        assert refused.value.status == 422 and refused.value.request_id is None
        assert (refused.value.message, refused.value.fields) == (answer["message"], answer["fields"])


def test_the_async_client_makes_many_motions_at_once(server):
    async def backend(url: str) -> list[MotionResponse]:
        async with AsyncClient(url) as client:
            stream = [event async for event in client.stream("a person waves", seed=9, steps=10)]
            assert stream[-1].kind == "result"
            return await asyncio.gather(
                *(client.generate("a person waves", seed=seed, steps=10) for seed in range(8))
            ), stream[-1].data

    motions, streamed = asyncio.run(backend(server.url))
    assert [m.seed for m in motions] == list(range(8)) and len({m.id for m in motions}) == 8
    assert isinstance(streamed, MotionResponse) and streamed.seed == 9


def test_a_429_is_retried_after_the_seconds_the_server_asks(live_server):
    digest = hashlib.sha256(KEY.encode()).hexdigest()
    with live_server(api_keys=[digest], key_max_concurrent=1, max_persons=3) as server:
        transport = CountingTransport()
        with Client(server.url, api_key=KEY, retries=30, transport=transport) as client:
            busy = client.submit("three people dance", persons=3, steps=120)  # holds the key's one slot
            motion = client.generate("a person walks", seed=1, steps=5)
            assert client.job(busy.id).status == "done" and motion.seed == 1
        statuses = [status for status, _ in transport.answers]
        refused = [at for status, at in transport.answers if status == 429]
        assert refused, statuses  # the key's slot was taken when generate first asked
        retried = next(at for status, at in transport.answers[transport.answers.index((429, refused[0])) + 1 :])
        assert retried - refused[0] >= 0.95  # the server's Retry-After: 1
        assert statuses.count(200) >= 2 and 500 not in statuses
