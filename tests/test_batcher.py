"""Step-level batching across requests (service/batcher.py) on the shipped bundle, and the service's
backpressure through a real server: 429 under a flood, 504 past the deadline, disconnects dropped."""

import copy
import socket
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import httpx
import numpy as np
import pytest
from servers import eventually

from model.inference import start_job, step_jobs
from service.admission import CostModel
from service.batcher import Batcher, QueueFull
from service.schemas import MotionRequest, MotionResponse, resolve

REQUESTS = [  # different person counts, durations, step counts and targets: all batched together
    {"text": "two people shake hands", "persons": 2, "duration": 4, "seed": 1, "contacts": "none"},
    {"text": "a person walks forward", "duration": 2.5, "seed": 2},
    {"text": "three friends dance together", "persons": 3, "duration": 3, "seed": 3, "steps": 20},
    {
        "text": "a person waves",
        "persons": 2,
        "duration": 6,
        "seed": 4,
        "targets": [{"person": 1, "joint": "right_wrist", "frame": 30, "position": [0.3, 1.4, 0.6]}],
    },
    {"text": "two people walk side by side", "persons": 2, "duration": 2, "seed": 6, "mode": "parallel"},
]
SLOW = {"text": "people walk around", "persons": 3, "duration": 10, "steps": 200, "seed": 5}


def test_guided_and_unguided_rows_batch_together(shipped_engine):
    """A guidance interval makes 1-row calls beside 2-row ones (and a request at guidance 1 makes only
    1-row calls); in one batch each call still gets its own rows back."""
    engine = copy.copy(shipped_engine)
    engine.pipeline = replace(shipped_engine.pipeline, guidance_interval=(400, 1000))
    bodies = [
        {**REQUESTS[0], "steps": 10},
        {**REQUESTS[1], "steps": 10, "guidance": 1.0},
        {**REQUESTS[3], "steps": 10},
        {**REQUESTS[4], "steps": 10},
    ]
    rows = []
    run = engine.denoisers.run
    engine.run = lambda calls: rows.append([call.rows for call in calls]) or run(calls)
    alone = [engine.generate(resolve(MotionRequest(**body), engine)) for body in bodies]
    assert {1, 2} <= {n for batch in rows for n in batch}
    rows.clear()
    together = engine.generate_many([resolve(MotionRequest(**body), engine) for body in bodies])
    assert any(set(batch) == {1, 2} for batch in rows)  # mixed in one call
    for one, many in zip(alone, together):
        for a, b in zip(one.joints, many.joints):
            assert np.abs(a - b).max() < 1e-3
    unguided = shipped_engine.generate(resolve(MotionRequest(**bodies[0]), shipped_engine))
    assert np.abs(unguided.joints[1] - alone[0].joints[1]).max() > 1e-3  # the interval changes the motion


def test_batched_and_unbatched_generation_give_the_same_motion(shipped_engine):
    requests = [resolve(MotionRequest(**body), shipped_engine) for body in REQUESTS]
    alone = [shipped_engine.generate(r) for r in requests]
    batcher = Batcher(shipped_engine, max_batch=8, max_queue=8)
    tickets = [batcher.submit(shipped_engine.plan(r)) for r in requests]  # all wait for the thread: one batch
    batcher.start()
    try:
        batched = [t.future.result(timeout=300) for t in tickets]
    finally:
        batcher.stop()
    sizes = batcher.batch_size.collect()[0].samples
    observed = {s.name: s.value for s in sizes if "le" not in s.labels}
    assert observed["freemotion_batch_size_sum"] / observed["freemotion_batch_size_count"] > 2  # really batched
    for one, many in zip(alone, batched):
        assert one.seed == many.seed and one.id == many.id
        for a, b in zip(one.joints, many.joints):
            assert np.array_equal(a, b)  # bit for bit: calls batch only at equal frames
        assert [t["error"] for t in one.targets] == [t["error"] for t in many.targets]


def test_wide_generation_batches_run_on_the_lanes_threads_with_the_same_bytes(shipped_engine):
    """Thin generation-module calls stay on one thread, wide batches take the lane's threads, and the two
    sessions agree to the bit, so that the motion never depends on how many rows were batched."""
    from threadpoolctl import threadpool_info

    from model.inference import GENERATION_MODULE, INTERACTION_MODULE
    from service.engine import WIDE_GENERATION_ROWS
    from tools.bench import generation_feeds

    denoisers = shipped_engine.denoisers
    thin, wide = (denoisers.session(GENERATION_MODULE, rows) for rows in (1, WIDE_GENERATION_ROWS))
    assert thin is not wide and denoisers.session(INTERACTION_MODULE, 1) is denoisers.sessions[INTERACTION_MODULE]
    feeds = generation_feeds(shipped_engine, WIDE_GENERATION_ROWS, 40)
    assert np.array_equal(thin.run(None, feeds)[0], wide.run(None, feeds)[0])
    # numpy's BLAS is held to one thread, so that its idle threads never spin on onnxruntime's cores.
    assert {pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas"} == {1}


@pytest.mark.parametrize("seed", [1, 2])
def test_planned_contacts_batched_with_other_lengths_come_out_as_alone(shipped_engine, seed):
    """A handshake's planned contacts (many contact frames and a pelvis band) steer sampling hard enough
    to amplify a rounding-level change of a model call into another path for the second person (seed 1
    did, 0.49 m, while calls were padded to the longest of a batch). Batched beside a 6-second 2-person
    request, whose interaction calls have other frames, the handshake comes out bit for bit as alone."""
    handshake = resolve(MotionRequest(text="two people shake hands", persons=2, duration=4, seed=seed), shipped_engine)
    other_length = resolve(MotionRequest(**REQUESTS[3]), shipped_engine)
    rows = []
    run = shipped_engine.denoisers.run
    engine = copy.copy(shipped_engine)
    engine.run = lambda calls: rows.append(len(calls)) or run(calls)
    alone = shipped_engine.generate(handshake)
    batched = engine.generate_many([handshake, other_length])[0]
    assert max(rows) == 2  # the two requests' calls went through the denoiser together
    assert alone.contacts and alone.contacts == batched.contacts
    for a, b in zip(alone.joints, batched.joints):
        assert np.array_equal(a, b)


def test_the_batcher_runs_plans_and_never_embeds_text(shipped_engine, monkeypatch):
    """Texts are embedded when a request is planned, before it queues: no tick waits for the text encoder."""
    plan = shipped_engine.plan(resolve(MotionRequest(**REQUESTS[0]), shipped_engine))

    def no_embedding(texts):
        raise AssertionError(f"the batcher embedded {texts}")

    monkeypatch.setattr(shipped_engine, "embed", no_embedding)
    batcher = Batcher(shipped_engine, max_batch=2, max_queue=2).start()
    try:
        motion = batcher.submit(plan).future.result(timeout=300)
    finally:
        batcher.stop()
    assert (
        motion.id == plan.motion_id
        and motion.frames == plan.frames
        and motion.timing["text_ms"] == round(plan.text_ms, 1)
    )


def test_one_jobs_failure_in_a_step_fails_it_alone_and_a_failed_batch_fails_all(shipped_engine):
    """step_jobs, the step of the batcher and of generate: a job whose own work raises is reported and
    left out while the others step on; an error of the batched model run reaches every job in it."""
    jobs = [
        start_job(shipped_engine.pipeline, shipped_engine.plan(resolve(MotionRequest(**body), shipped_engine)))
        for body in REQUESTS[:3]
    ]

    def broken(outputs):
        raise RuntimeError("this job's own failure")

    jobs[1].advance = broken
    failures = []
    ran = step_jobs(shipped_engine.run, jobs, lambda job, error: failures.append((job, str(error))))
    assert ran == 3 and failures == [(jobs[1], "this job's own failure")]
    assert jobs[0].step == jobs[2].step == 1 and jobs[1].step == 0

    def no_model(calls):
        raise RuntimeError("the model run failed")

    failures.clear()
    step_jobs(no_model, [jobs[0], jobs[2]], lambda job, error: failures.append((job, str(error))))
    assert failures == [(jobs[0], "the model run failed"), (jobs[2], "the model run failed")]
    with pytest.raises(RuntimeError, match="the model run failed"):  # without a handler, errors propagate
        step_jobs(no_model, [jobs[0]])


def test_a_full_queue_refuses_at_once(shipped_engine):
    batcher = Batcher(shipped_engine, max_batch=1, max_queue=2)  # not started: nothing leaves the queue
    plan = shipped_engine.plan(resolve(MotionRequest(**REQUESTS[1]), shipped_engine))
    batcher.submit(plan), batcher.submit(plan)
    with pytest.raises(QueueFull) as refused:
        batcher.submit(plan)
    assert refused.value.retry_after >= 1 and "2 requests are already waiting" in str(refused.value)
    assert batcher.in_flight() == 2


# ---------------------------------------------------------------- through a real server
def test_a_flood_gets_429_with_retry_after_and_every_accepted_request_is_valid(live_server):
    body = {"text": "a person jumps", "duration": 2, "steps": 10}
    with live_server(max_batch=1, max_queue=2) as server, httpx.Client(base_url=server.url, timeout=120) as client:
        with ThreadPoolExecutor(12) as pool:
            responses = list(pool.map(lambda seed: client.post("/v1/motions", json={**body, "seed": seed}), range(12)))
        codes = [r.status_code for r in responses]
        assert set(codes) == {200, 429} and codes.count(200) >= 3, codes
        for response in responses:
            if response.status_code == 429:
                assert int(response.headers["retry-after"]) >= 1 and response.headers["connection"] == "close"
                assert "busy" in response.json()["error"]["message"]
            else:
                motion = MotionResponse.model_validate(response.json())
                assert np.isfinite(np.array(motion.persons[0].joints)).all() and motion.frames == 40
        assert client.get("/healthz").status_code == 200
        assert client.post("/v1/motions", json={**body, "seed": 99}).status_code == 200


def underestimating(cost: CostModel, factor: float) -> CostModel:
    return CostModel(
        {module: tuple((n, seconds * factor) for n, seconds in points) for module, points in cost.points.items()}
    )


def test_the_deadline_answers_504_and_frees_the_slot(live_server):
    with live_server(request_timeout=0.5) as server, httpx.Client(base_url=server.url, timeout=120) as client:
        # Admission would refuse SLOW at once (422): the deadline is the backstop where its estimate is wrong.
        for lane in (server.admission.light, server.admission.heavy):
            lane.cost = underestimating(lane.cost, 1e-3)
        started = time.monotonic()
        response = client.post("/v1/motions", json=SLOW)
        assert response.status_code == 504 and time.monotonic() - started < 5
        assert "request_timeout" in response.json()["error"]["message"]
        assert server.wait_until_idle(5)


def test_a_client_that_disconnects_frees_its_capacity(live_server):
    body = httpx.Request("POST", "/v1/motions", json=SLOW).content
    with live_server() as server:
        with socket.create_connection(("127.0.0.1", server.port)) as connection:
            connection.sendall(
                b"POST /v1/motions HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/json\r\n"
                b"Content-Length: %d\r\n\r\n%s" % (len(body), body)
            )
            assert eventually(lambda: server.admission.in_flight() > 0, 30), "the request never reached the batcher"
        # The 3-person 10 s request at 200 steps takes far longer than this when it is not dropped.
        assert server.wait_until_idle(3)
        with httpx.Client(base_url=server.url, timeout=120) as client:
            assert client.post("/v1/motions", json=REQUESTS[1]).status_code == 200
