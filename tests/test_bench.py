"""`python -m tools bench` (and soak) end to end, on the shipped bundle with a real server, at a tiny size: every
measurement it promises is taken and lands in the table (the figures themselves go to docs/benchmarks.md)."""

from pathlib import Path

import pytest

from service.settings import DEFAULT_BUNDLE
from tools.bench import format_report, goals, run_bench

pytestmark = pytest.mark.server  # run_bench starts `freemotion serve` in a subprocess


@pytest.mark.slow  # the whole benchmark, tens of seconds: `pytest -m slow` (and .ci/run) runs it
def test_bench_measures_everything_in_one_run():
    printed = []
    r = run_bench(
        DEFAULT_BUNDLE,
        repeats=1,
        load_requests=2,
        soak_requests=10,
        person_counts=(1, 2),
        client_counts=(1, 2),
        call_repeats=3,
        print_fn=printed.append,
    )
    assert [row["persons"] for row in r["latency"]] == [1, 2]
    assert all(row["p50_s"] > 0 for row in r["latency"])
    assert r["latency"][1]["parallel_p50_s"] > 0 and "parallel_p50_s" not in r["latency"][0]
    for setting in ("on", "off"):
        assert [row["clients"] for row in r["load"][setting]] == [1, 2]
        assert all(row["throughput"] > 0 and row["p95_s"] >= row["p50_s"] > 0 for row in r["load"][setting])
    assert r["peak_gflops"] > 0 and all(row["gflops"] > 0 for row in r["denoiser"])
    assert r["request_gflop"] > 1 and r["compute_limit_rps"] > 0 and r["achieved_fraction"] > 0
    # the shipped guidance interval leaves most steps unguided: one row there, so fewer FLOPs than 2 rows a step
    assert 0 < r["guided_steps"] < r["steps"]
    assert 0 < r["floor_s"][1] < r["floor_s"][2] < r["latency"][1]["p50_s"]
    assert r["torch"] is None or r["torch"]["ratio"] > 0  # torch comes with the train extra
    assert len(r["sessions"]) == 6 and all(row["ms_2"] > 0 for row in r["sessions"])
    parts = r["breakdown"]
    assert parts["model calls"] > 0 and parts["sampler, guidance, fit"] > 0 and parts["encode glb"] > 0
    assert parts["total"] == pytest.approx(parts["text"] + parts["model calls"] + parts["sampler, guidance, fit"])
    # Start-up RSS includes the admission calibration's buffers, which malloc_trim may hand back before the
    # warm reading, so the two are not ordered; both stay inside the documented 1 GB bound.
    assert r["ready_s"] > 0 and 50 < r["rss_start_mb"] < 1024 and 50 < r["rss_warm_mb"] < 1024
    assert r["rss_soak_mb"] > 50
    assert printed[-1] == format_report(r) and "resident memory" in printed[-1]
    assert [row[0] for row in goals(r)][:4] == [
        "2-person p50",
        "1-person p50 / its FLOP floor",
        "2-person p50 / its FLOP floor",
        "throughput at 2 clients / compute limit",
    ]
    assert "| FLOP floor (s) | p50 / floor |" in printed[-1]
    assert all(row[3] in (True, False) for row in goals(r)) and "| goal (issue 5" in printed[-1]


@pytest.mark.slow
def test_a_lever_is_measured_against_its_baseline_in_one_run(tmp_path):
    import shutil

    from service.cli import main
    from tools.bench import run_against_bench

    lever = tmp_path / "bundle"
    shutil.copytree(DEFAULT_BUNDLE, lever)
    main(["guidance-interval", "--bundle", str(lever), "800,999"])
    printed = []
    checkout = Path(__file__).parents[1]  # the baseline's code: a checkout (here this one, from its own folder)
    rows = run_against_bench(
        lever, DEFAULT_BUNDLE, checkout, repeats=2, clients=2, requests=2, rounds=1, print_fn=printed.append
    )
    assert f"served by {checkout}" in printed[-1]
    for name in ("baseline", "this"):
        assert sorted(rows[name]["latency"]) == [1, 2, 3] and all(s > 0 for s in rows[name]["latency"].values())
        assert rows[name]["throughput"] > 0
    assert "| 2-person p50 (s) |" in printed[-1] and "| 2 clients (req/s) |" in printed[-1]


@pytest.mark.slow
def test_one_process_is_measured_against_ray_replicas():
    from tools.bench import RAY_LAYOUTS, run_ray_bench

    printed = []
    rows = run_ray_bench(DEFAULT_BUNDLE, clients=2, requests=4, print_fn=printed.append)
    assert list(rows) == list(RAY_LAYOUTS)
    assert all(row["throughput"] > 0 and row["ready_s"] > 0 for row in rows.values())
    assert "| Ray Serve, 2 replicas x 1 thread |" in printed[-1]


@pytest.mark.slow
def test_the_timeline_bench_measures_every_length():
    from tools.bench import run_timeline_bench

    printed = []
    rows = run_timeline_bench(DEFAULT_BUNDLE, seconds=(10, 25), person_counts=(1,), repeats=1, print_fn=printed.append)[
        "rows"
    ]
    assert [(r["seconds"], r["windows"]) for r in rows] == [(10, 1), (25, 4)]  # 500 frames: 100 + 3 x 134
    short, long = rows
    assert short["chunks"] == 0 and long["chunks"] >= 2  # one window sends its result alone
    assert 0 < long["first_chunk_s"] < long["total_s"]
    assert "| 1 | 25 | 4 |" in printed[-1]


@pytest.mark.slow
def test_a_short_soak_reports_its_requests_failures_latency_and_memory():
    from tools.soak import run_soak

    printed = []
    r = run_soak(DEFAULT_BUNDLE, minutes=0.5, users=4, print_fn=printed.append)
    assert r["requests"] >= 10 and r["p95_ms"] >= r["p50_ms"] > 0
    assert set(r["failures_by_kind"]) <= {"429 busy"}, r["failures_by_kind"]  # only the service shedding load
    assert 0 < r["rss_warm_mb"] < 2000 and r["rss_end_mb"] > 0
    assert "| requests |" in printed[0] and "one process, 2 threads" in printed[0]
