"""Admission by cost (service/admission.py) on the shipped bundle: estimates that grow with the work,
refusals before any work, two lanes so light requests finish while heavy ones run, the queue deadline,
and memory that returns after a large job. The latency figures themselves come from
`freemotion bench --admission` (docs/benchmarks.md)."""

import copy
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import httpx
import pytest
from servers import eventually

from model.inference import GENERATION_MODULE, INTERACTION_MODULE
from service.admission import NUMPY_MARGIN, Admission, CostModel, tokens
from service.batcher import Batcher, Busy, QueueTimeout
from service.engine import Engine
from service.schemas import MotionRequest, resolve
from service.settings import DEFAULT_BUNDLE, Settings
from tools.bench import Server as ServerProcess

LIGHT = {"text": "a person waves", "duration": 2.0, "steps": 10}
HEAVY = {"text": "people walk around", "persons": 4, "duration": 5.0, "steps": 40}
TOO_LARGE = {"text": "people walk around", "persons": 8, "duration": 10.0, "steps": 200}
RESIDENT_LIMIT_MB = 1024  # docs/performance.md: the bound at the default limits


@pytest.fixture(scope="module")
def admission(shipped_engine, shipped_bundle):
    # light_seconds far from both LIGHT's and HEAVY's estimates, which move with this machine's speed at
    # calibration (and HEAVY's with the bundle's guidance interval).
    return Admission(shipped_engine, Settings(bundle=shipped_bundle, light_seconds=0.5))


def seconds(admission, **body) -> float:
    """The light lane's estimate: one cost model. The lanes' sessions differ (threads, arena), so
    estimate() on sizes either side of light_seconds compares two cost models, and on a loaded machine
    the single-threaded heavy lane can be the faster one."""
    request = resolve(MotionRequest(text="a", **body), admission.engine)
    windows = [window.frames for window in admission.engine.windows(request)]
    return admission.light.cost.request_seconds(request, windows)


def test_estimates_grow_with_persons_frames_and_steps(admission):
    base = seconds(admission)
    assert 0 < base < seconds(admission, persons=2) < seconds(admission, persons=3)
    assert base < seconds(admission, duration=8.0) and base < seconds(admission, steps=100)
    per_50_steps = seconds(admission, steps=100) - seconds(admission, steps=50)
    assert per_50_steps > 0 and seconds(admission, steps=150) - seconds(admission, steps=100) == pytest.approx(
        per_50_steps
    )  # linear in the steps
    for module, points in admission.light.cost.points.items():  # measured, every call takes some time
        assert len(points) >= 2 and all(t > 0 for _, t in points), module


def test_the_heavy_lane_measures_the_largest_request_it_takes(admission):
    """The interaction module at the most conditioning persons a request may have, which no power law of
    the smaller calls predicts; the light lane never takes such a request and does not time it."""
    longest, most = admission.engine.max_frames, admission.settings.max_persons - 1
    heavy, light = (dict(lane.cost.points[INTERACTION_MODULE]) for lane in (admission.heavy, admission.light))
    assert tokens(INTERACTION_MODULE, most, longest) in heavy and tokens(INTERACTION_MODULE, most, longest) not in light
    assert heavy[tokens(INTERACTION_MODULE, most, longest)] > heavy[tokens(INTERACTION_MODULE, 3, longest)]


def test_the_cost_model_interpolates_between_and_beyond_its_points():
    cost = CostModel({"generation": ((10, 1.0), (100, 10.0)), "interaction": ((10, 1.0), (20, 4.0))})
    assert cost.call_seconds("generation", 0, 5) == pytest.approx(0.5)
    assert cost.call_seconds("generation", 0, 50) == pytest.approx(5.0)
    assert cost.call_seconds("interaction", 1, 10) == pytest.approx(4.0)  # 20 tokens: a measured point
    assert cost.call_seconds("interaction", 3, 10) == pytest.approx(16.0)  # past the last: its power, 2
    single = CostModel({"generation": ((40, 2.0),), "interaction": ((80, 4.0),)})  # a 2-second model
    assert single.call_seconds("generation", 0, 20) == pytest.approx(1.0)
    assert single.call_seconds("interaction", 1, 80) == pytest.approx(8.0)


def test_requests_go_to_the_lane_their_cost_calls_for(admission):
    assert admission.estimate(resolve(MotionRequest(**LIGHT), admission.engine))[0] is admission.light
    lane, estimate = admission.estimate(resolve(MotionRequest(**HEAVY), admission.engine))
    assert lane is admission.heavy and estimate > admission.settings.light_seconds


def test_a_request_too_large_for_the_server_is_refused_at_once(live_server):
    # A timeout far below TOO_LARGE's estimate (minutes on any machine), so that the refusal does not
    # depend on how fast this machine was at calibration.
    with live_server(request_timeout=20) as server, httpx.Client(base_url=server.url, timeout=60) as client:
        started = time.monotonic()
        response = client.post("/v1/motions", json=TOO_LARGE)
        assert response.status_code == 422 and time.monotonic() - started < 2
        error = response.json()["error"]
        assert "request_timeout" in error["message"] and error["fields"][0]["type"] == "too_costly"
        assert server.admission.in_flight() == 0  # nothing was queued


def test_light_requests_finish_while_heavy_ones_run(live_server):
    # Deadlines far past the heavy requests' cost on any machine: this test is about the lanes, and a
    # slow machine must not turn the heavy requests into refusals.
    # light_seconds well between the two sizes' estimates, whatever the machine's speed.
    with (
        live_server(request_timeout=3600, queue_timeout=3600, light_seconds=0.5) as server,
        httpx.Client(base_url=server.url, timeout=3600) as client,
    ):
        engine = server.admission.engine
        lanes = [server.admission.estimate(resolve(MotionRequest(**body), engine))[0] for body in (LIGHT, HEAVY)]
        assert lanes == [server.admission.light, server.admission.heavy], [lane.name for lane in lanes]
        with ThreadPoolExecutor(3) as pool:
            heavy = [pool.submit(client.post, "/v1/motions", json={**HEAVY, "seed": s}) for s in range(3)]
            assert eventually(lambda: server.admission.heavy.batcher.in_flight() == 3, 60), [
                f.result().text for f in heavy if f.done()
            ]
            for seed in range(3):
                light = client.post("/v1/motions", json={**LIGHT, "seed": seed})
                assert light.status_code == 200 and len(light.json()["persons"]) == 1
            assert server.admission.heavy.batcher.in_flight() > 0  # the light ones overtook them
            assert [f.result().status_code for f in heavy] == [200, 200, 200]


def test_a_backlog_past_the_deadline_is_refused_with_retry_after(live_server):
    with (
        live_server(queue_timeout=1.0, request_timeout=3600, light_seconds=0.5) as server,
        httpx.Client(base_url=server.url, timeout=3600) as client,
    ):
        lane, estimate = server.admission.estimate(resolve(MotionRequest(**HEAVY), server.admission.engine))
        assert lane is server.admission.heavy and estimate > 1.0  # so the second one would wait past queue_timeout
        with ThreadPoolExecutor(1) as pool:
            first = pool.submit(client.post, "/v1/motions", json=HEAVY)
            assert eventually(lambda: server.admission.heavy.batcher.in_flight() > 0, 60), (
                first.result().text if first.done() else "the first request never reached the batcher"
            )
            response = client.post("/v1/motions", json={**HEAVY, "seed": 2})
            assert response.status_code == 503 and int(response.headers["retry-after"]) >= 1
            assert "busy" in response.json()["error"]["message"]
            assert first.result().status_code == 200


def test_a_request_that_waits_past_the_queue_deadline_fails():
    engine = Engine(DEFAULT_BUNDLE)
    batcher = Batcher(engine, max_batch=1, queue_timeout=0.2)
    # The busy request holds the one slot far longer than the queue deadline on any machine (a 4 s,
    # 100-step one came within it once the fit got faster).
    busy = batcher.submit(engine.plan(resolve(MotionRequest(text="a", duration=10.0, steps=200), engine)))
    waiting = batcher.submit(engine.plan(resolve(MotionRequest(text="a", duration=1.0, steps=2), engine)))
    batcher.start()
    try:
        with pytest.raises(QueueTimeout, match="queue_timeout"):
            waiting.future.result(timeout=60)
        assert busy.future.result(timeout=60).frames == 200  # the one in its slot finishes
    finally:
        batcher.stop()


@pytest.mark.server
def test_resident_memory_returns_after_a_large_job():
    # The large job in the heavy lane (no arena) whatever this machine's speed: its 4 steps, none of them
    # guided at the bundle's interval, may be estimated under the default light_seconds.
    with (
        ServerProcess(DEFAULT_BUNDLE, light_seconds=0.5) as server,
        httpx.Client(base_url=server.url, timeout=300) as client,
    ):
        assert client.post("/v1/motions", json={**LIGHT, "seed": 0}).status_code == 200
        warm = server.rss_mb()
        large = client.post("/v1/motions", json={**TOO_LARGE, "steps": 4, "seed": 1})
        assert large.status_code == 200 and len(large.json()["persons"]) == 8
        time.sleep(1.0)
        after = server.rss_mb()
    assert after < RESIDENT_LIMIT_MB and after < warm + 100, (warm, after)


def test_requests_arriving_together_each_see_the_ones_before(shipped_engine, shipped_bundle):
    # Not started: what is admitted waits in its lane, so the backlog is all that was admitted. The deadline
    # is set from this admission's own estimate: another Admission calibrates its own, a little off it.
    admission = Admission(shipped_engine, Settings(bundle=shipped_bundle, queue_timeout=1000))
    one = admission.estimate(resolve(MotionRequest(**HEAVY), admission.engine))[1]
    admission.settings = admission.settings.model_copy(update={"request_timeout": 3.5 * one})
    with ThreadPoolExecutor(8) as pool:
        outcomes = list(pool.map(lambda seed: admitted(admission, {**HEAVY, "seed": seed}), range(8)))
    lane, _ = admission.estimate(resolve(MotionRequest(**HEAVY), admission.engine))
    assert outcomes.count(True) == len(lane.batcher._waiting) <= 4  # the backlog and one more fit the deadline
    assert outcomes.count(False) >= 4  # refused at once, not after the queue deadline


def admitted(admission: Admission, body: dict) -> bool:
    try:
        admission.submit(resolve(MotionRequest(**body), admission.engine))
    except Busy:
        return False
    return True


def test_a_long_motion_is_costed_by_its_windows(admission):
    one_window = seconds(admission, duration=10)
    long = resolve(MotionRequest(text="a", duration=30), admission.engine)
    windows = [window.frames for window in admission.engine.windows(long)]
    assert len(windows) == 4 and sum(windows) > 600  # the overlaps are made twice
    assert 2.5 * one_window < seconds(admission, duration=30) < 4.5 * one_window
    assert seconds(admission, duration=60) == pytest.approx(2 * seconds(admission, duration=30), rel=0.25)


def test_unguided_steps_are_costed_as_the_single_rows_they_run(admission):
    cost = admission.light.cost
    assert set(cost.one_row) == set(cost.points) and all(0.5 <= r <= 1 for r in cost.one_row.values())
    request = resolve(MotionRequest(text="a", persons=2), admission.engine)
    steps, windows = request.steps, [window.frames for window in admission.engine.windows(request)]
    every_step = cost.request_seconds(request, windows)
    assert cost.request_seconds(request, windows, guided_steps=steps) == every_step
    assert cost.request_seconds(request, windows, guided_steps=10) < every_step
    flat = CostModel(cost.points)  # no 1-row measure: costed as guided
    assert flat.request_seconds(request, windows, guided_steps=0) == pytest.approx(every_step)
    # The engine counts the guided steps from the bundle's interval and the request's scale.
    engine = copy.copy(admission.engine)
    engine.pipeline = replace(admission.engine.pipeline, guidance_interval=None)
    assert engine.guided_steps(request) == steps
    engine.pipeline = replace(admission.engine.pipeline, guidance_interval=(600, 999))
    assert engine.guided_steps(request) == steps * 2 // 5  # DDIM 50: timesteps 980, 960, ... 0
    assert engine.guided_steps(resolve(MotionRequest(text="a", guidance=1.0), engine)) == 0


def test_partner_guidance_is_costed_as_the_generation_calls_it_adds(admission):
    cost = admission.light.cost
    pair = resolve(MotionRequest(text="a", persons=2), admission.engine)
    alone = resolve(MotionRequest(text="a"), admission.engine)
    windows = [window.frames for window in admission.engine.windows(pair)]
    generation_row = cost.call_seconds(GENERATION_MODULE, 0, windows[0]) * cost.one_row[GENERATION_MODULE]
    plain = cost.request_seconds(pair, windows, guided_steps=10)
    partnered = cost.request_seconds(pair, windows, guided_steps=10, partnered_steps=(0, 10))
    assert partnered - plain == pytest.approx(NUMPY_MARGIN * 10 * generation_row)
    # One person has no interaction call to guide.
    assert cost.request_seconds(alone, windows, 10, (0, 10)) == cost.request_seconds(alone, windows, 10)
    # The engine counts the steps from the bundle's scale and interval.
    engine = copy.copy(admission.engine)
    engine.partner_guidance, engine.partner_intervals = 1.0, None
    assert engine.partnered_steps(pair) == (0, 0)
    engine.partner_guidance = 2.0
    assert sum(engine.partnered_steps(pair)) == pair.steps
    engine.partner_intervals = ((0, 199),)
    assert engine.partnered_steps(pair) == (0, pair.steps // 5)  # DDIM 50: timesteps 980, 960, ... 0
    engine.partner_intervals = ((0, 199), (800, 999))  # the guided steps too, on both rows
    assert engine.partnered_steps(pair) == (engine.guided_steps(pair), pair.steps // 5)
