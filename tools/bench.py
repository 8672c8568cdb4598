"""`python -m tools bench`: the serving benchmark. It starts the real server (`freemotion serve`, a subprocess
on loopback) and measures, in one run on this machine, so that every ratio compares like with like:

  latency      p50 / p95 of 1, 2, 3 and 5-person 4-second requests, default settings, one at a time,
               and of the same requests in mode "parallel";
  load         throughput and p95 latency at 1, 4 and 16 concurrent clients, batching on (max_batch 16)
               against off (max_batch 1), on 1-person 4-second requests;
  torch        the same sampler loop on onnxruntime against torch eager (the bundle's config; speed does
               not depend on the weights' values), when torch is installed;
  compute      the denoiser's GFLOP/s (floating-point operations counted from the config) against this
               machine's fp32 matrix-multiply peak, measured here with numpy; the requests/s that peak
               allows for a request's operations, and the achieved fraction of it at 16 clients;
  sessions     the generation module's call time under onnxruntime session variants (graph
               optimisation level, threads, spinning), each against the service's own;
  breakdown    where a 2-person request's time goes: text, model calls, the numpy loop, each format;
  memory       resident memory of the server after start-up, after the latency and load runs (warm)
               and after 2,000 more requests (flat if the last two agree); time to ready.

Prints one table and writes it, with the machine description, to --out (docs/benchmarks.md).
"""

from __future__ import annotations

import os
import platform
import signal
import socket
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from pathlib import Path

import httpx
import numpy as np
from httpx_sse import connect_sse
from threadpoolctl import threadpool_limits

from model.config import ModelConfig, denoiser_flops, request_flops
from model.inference import GENERATION_MODULE
from service.engine import WIDE_GENERATION_ROWS, Engine
from service.schemas import MotionRequest, clip_frames, resolve

DURATION = 4.0
LATENCY_PERSONS = (1, 2, 3, 5)
CLIENTS = (1, 4, 16)
BATCHING = {"on": 16, "off": 1}  # max_batch of the server under test
SOAK_REQUESTS = 2000
SOAK_BODY = {"text": "a person nods", "duration": 0.5, "steps": 2}  # small, so the soak measures memory, not compute


def child_pids(pid: int) -> list[int]:
    """The processes that process `pid` started (none once it is gone)."""
    try:
        return [int(child) for child in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def rss_mb(pid: int) -> float:
    """Resident memory of process `pid` in MB (NaN once it is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


class Server:
    """`freemotion serve` in a subprocess on a free loopback port, with FREEMOTION_* overrides; `ray`: the
    same on Ray Serve (`--ray`, a local Ray instance), ready once every one of its replicas answers."""

    def __init__(self, bundle, ray: bool = False, code: Path | None = None, **settings):
        """code: the checkout whose `freemotion serve` runs (this one by default)."""
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            self.port = probe.getsockname()[1]
        env = {
            **os.environ,
            "FREEMOTION_BUNDLE": str(bundle),
            **{f"FREEMOTION_{k.upper()}": str(v) for k, v in settings.items()},
        }
        started = time.perf_counter()
        # The server's log goes to a file: an undrained pipe fills after a few hundred requests' log
        # lines and then blocks the server's event loop on its next write. Its own session, so that
        # close() reaches every process it started (Ray's among them).
        self.log = tempfile.TemporaryFile()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "service.cli", "serve", "--port", str(self.port)] + ["--ray"] * ray,
            env=env,
            cwd=code,
            stdout=subprocess.DEVNULL,
            stderr=self.log,
            start_new_session=True,
        )
        self.url = f"http://127.0.0.1:{self.port}"
        replicas = int(settings.get("ray_min_replicas", 1)) if ray else 0
        while not self.answering(replicas):
            if self.process.poll() is not None or time.perf_counter() - started > 300:
                self.close()
                raise RuntimeError(f"the server did not start: {self.log_tail()}")
            time.sleep(0.05)
        self.ready_s = time.perf_counter() - started

    def answering(self, replicas: int) -> bool:
        """Whether /readyz answers 200 and, under Ray, from `replicas` different replicas (X-Replica)."""
        seen = set()
        for _ in range(max(1, 4 * replicas)):
            try:
                response = httpx.get(f"{self.url}/readyz", timeout=1)
            except httpx.TransportError:
                return False
            if response.status_code != 200:
                return False
            seen.add(response.headers.get("x-replica"))
            if len(seen) >= replicas:
                return True
        return False

    def log_tail(self, chars: int = 2000) -> str:
        self.log.seek(0)
        return self.log.read().decode(errors="replace")[-chars:]

    def rss_mb(self) -> float:
        return rss_mb(self.process.pid)

    def tree_rss_mb(self) -> float:
        """Resident memory of the server and every process it started (workers, their supervisor)."""
        pids, seen = [self.process.pid], 0.0
        while pids:
            pid = pids.pop()
            seen += rss_mb(pid)
            pids += child_pids(pid)
        return seen

    def close(self) -> None:
        self.process.terminate()
        try:
            self.process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            pass
        try:
            os.killpg(self.process.pid, signal.SIGKILL)  # whatever of its session is left
        except ProcessLookupError:
            pass
        self.process.wait()
        self.log.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def body(persons: int, seed: int) -> dict:
    return {"text": "people walk around and greet each other", "persons": persons, "duration": DURATION, "seed": seed}


def timed_post(client: httpx.Client, payload: dict) -> float:
    start = time.perf_counter()
    response = client.post("/v1/motions", json=payload)
    response.raise_for_status()
    return time.perf_counter() - start


def percentiles(times) -> tuple[float, float]:
    return float(np.percentile(times, 50)), float(np.percentile(times, 95))


# ---------------------------------------------------------------- measurements
def measure_latency(server: Server, repeats: int, person_counts=LATENCY_PERSONS) -> list[dict]:
    rows = []
    with httpx.Client(base_url=server.url, timeout=600) as client:
        timed_post(client, body(1, 0))  # warm-up
        for persons in person_counts:
            times = [timed_post(client, body(persons, seed)) for seed in range(repeats)]
            p50, p95 = percentiles(times)
            row = {"persons": persons, "p50_s": p50, "p95_s": p95, "requests": repeats}
            if persons > 1:
                parallel = [timed_post(client, {**body(persons, seed), "mode": "parallel"}) for seed in range(repeats)]
                row["parallel_p50_s"], row["parallel_p95_s"] = percentiles(parallel)
            rows.append(row)
    return rows


def measure_load(server: Server, clients: int, requests: int) -> dict:
    """`requests` 1-person requests from `clients` concurrent clients, each waiting for its answer."""
    with (
        httpx.Client(base_url=server.url, timeout=600, limits=httpx.Limits(max_connections=clients)) as client,
        ThreadPoolExecutor(clients) as pool,
    ):
        timed_post(client, body(1, 0))
        start = time.perf_counter()
        times = list(pool.map(lambda seed: timed_post(client, body(1, seed)), range(requests)))
        elapsed = time.perf_counter() - start
    return {
        "clients": clients,
        "requests": requests,
        "throughput": requests / elapsed,
        "p50_s": percentiles(times)[0],
        "p95_s": percentiles(times)[1],
    }


def matmul_peak_gflops(size: int = 2048, seconds: float = 2.0) -> float:
    """Best fp32 GFLOP/s of numpy's matrix multiply (its BLAS on every core, whatever an engine in this
    process holds it to) over a few seconds."""
    a, b = (np.random.default_rng(i).standard_normal((size, size), dtype=np.float32) for i in (0, 1))
    best, end = 0.0, time.perf_counter() + seconds
    with threadpool_limits(os.cpu_count(), user_api="blas"):
        while time.perf_counter() < end:
            start = time.perf_counter()
            a @ b
            best = max(best, 2 * size**3 / (time.perf_counter() - start) / 1e9)
    return best


def median_call_s(run, repeats: int = 30) -> float:
    run()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def generation_feeds(engine: Engine, rows: int, frames: int) -> dict:
    rng = np.random.default_rng(0)
    return {
        "x_t": rng.standard_normal((rows, frames, engine.feature_dim), dtype=np.float32),
        "t": np.full(rows, 500, np.int64),
        "text": rng.standard_normal((rows, 384), dtype=np.float32),
        "valid": np.ones((rows, frames), bool),
    }


def measure_denoiser(engine: Engine, config: ModelConfig, frames: int, repeats: int) -> list[dict]:
    """onnxruntime generation-module calls at the batch of one request (2: the guidance pair) and of 16."""
    rows = []
    for batch in (2, 32):
        feeds = generation_feeds(engine, batch, frames)
        session = engine.denoisers.session(GENERATION_MODULE, batch)  # the service's for this many rows
        seconds = median_call_s(partial(session.run, None, feeds), repeats)
        rows.append(
            {
                "rows": batch,
                "ms": 1000 * seconds,
                "gflops": batch * denoiser_flops(config, frames, None) / seconds / 1e9,
            }
        )
    return rows


SESSION_VARIANTS = {  # each a change from a 2-thread lane's wide session (service/engine.py Denoisers)
    f"2 threads, all graph optimisations, spinning (the service's from {WIDE_GENERATION_ROWS} rows)": {},
    "basic graph optimisations only": {"graph_optimization_level": "ORT_ENABLE_BASIC"},
    "no graph optimisations": {"graph_optimization_level": "ORT_DISABLE_ALL"},
    f"1 intra-op thread (the service's under {WIDE_GENERATION_ROWS} rows)": {"intra_op_num_threads": 1},
    "no thread spinning": {"config": {"session.intra_op.allow_spinning": "0"}},
}


def measure_session_variants(bundle, engine: Engine, frames: int, repeats: int) -> list[dict]:
    """The generation module's call time, 2 and 32 rows, under each onnxruntime session variant."""
    import onnxruntime as ort

    from export.bundle import GENERATION

    rows = []
    for name, change in SESSION_VARIANTS.items():
        options = ort.SessionOptions()
        options.intra_op_num_threads, options.inter_op_num_threads = change.get("intra_op_num_threads", 2), 1
        if "graph_optimization_level" in change:
            options.graph_optimization_level = getattr(ort.GraphOptimizationLevel, change["graph_optimization_level"])
        for key, value in change.get("config", {}).items():
            options.add_session_config_entry(key, value)
        session = ort.InferenceSession(str(Path(bundle) / GENERATION), options, providers=["CPUExecutionProvider"])
        timings = {
            batch: 1000 * median_call_s(partial(session.run, None, generation_feeds(engine, batch, frames)), repeats)
            for batch in (2, 32)
        }
        rows.append({"variant": name, "ms_2": timings[2], "ms_32": timings[32]})
    rows.append(
        {
            "variant": "service, IO binding (inputs bound in place, output preallocated)",
            **{
                f"ms_{batch}": 1000
                * median_call_s(
                    bound_call(
                        engine.denoisers.session(GENERATION_MODULE, batch), generation_feeds(engine, batch, frames)
                    ),
                    repeats,
                )
                for batch in (2, 32)
            },
        }
    )
    return rows


def bound_call(session, feeds: dict):
    """A call of `session` on `feeds` through an IO binding: no input copies, the output written into one
    preallocated array."""
    binding = session.io_binding()
    for name, value in feeds.items():
        binding.bind_cpu_input(name, value)
    out = np.empty(feeds["x_t"].shape, np.float32)
    binding.bind_output(session.get_outputs()[0].name, "cpu", 0, np.float32, list(out.shape), out.ctypes.data)

    def call() -> np.ndarray:
        session.run_with_iobinding(binding)
        return out  # the closure keeps the bound array alive

    return call


def measure_torch_vs_onnxruntime(
    engine: Engine, config: ModelConfig, frames: int, steps: int, repeats: int
) -> dict | None:
    """One 1-person sampling loop (the numpy sampler, `steps` calls of the guidance pair) on each."""
    try:
        import torch
    except ImportError:
        return None
    from model.diffusion import sample
    from model.training.network import GenerationModule
    from model.training.train import torch_denoiser

    torch.set_num_threads(int(os.environ.get("FREEMOTION_THREADS", 2)))
    module = GenerationModule(config).eval()
    text = np.random.default_rng(1).standard_normal((1, config.text_dim), dtype=np.float32)
    shape = (1, frames, engine.feature_dim)
    torch_fn = torch_denoiser(module, torch.from_numpy(text), torch.ones(1, frames, dtype=torch.bool))
    feeds = {"text": np.concatenate([text, np.zeros_like(text)]), "valid": np.ones((2, frames), bool)}

    def onnx_fn(x_t, t):
        x0 = engine.denoisers.sessions[GENERATION_MODULE].run(
            None, {"x_t": np.concatenate([x_t, x_t]), "t": np.concatenate([t, t]), **feeds}
        )[0]
        return x0[:1], x0[1:]

    def loop(fn):
        return median_call_s(lambda: sample(fn, shape, np.random.default_rng(2), steps=steps), repeats)

    onnx_s, torch_s = loop(onnx_fn), loop(torch_fn)
    return {"onnxruntime_s": onnx_s, "torch_s": torch_s, "ratio": torch_s / onnx_s, "steps": steps}


def measure_breakdown(engine: Engine, repeats: int = 3) -> dict:
    """Where a 2-person 4-second request's time goes, in process: text encoding, the model calls, the
    rest of the loop (classifier-free guidance, sampler steps, separation guidance, skeleton fit), and
    the encoding of each output format, milliseconds: the request of median total time of `repeats`."""
    from service.formats.encoding import encode

    model_s = 0.0
    run = engine.run

    def timed_run(calls):
        nonlocal model_s
        start = time.perf_counter()
        try:
            return run(calls)
        finally:
            model_s += time.perf_counter() - start

    engine.run = timed_run
    rows = []
    try:
        for seed in range(repeats):
            model_s = 0.0
            motion = engine.generate(resolve(MotionRequest(**body(2, seed)), engine))
            timing = motion.timing
            row = {"total": timing["total_ms"], "text": timing["text_ms"], "model calls": 1000 * model_s}
            row["sampler, guidance, fit"] = row["total"] - row["text"] - row["model calls"]
            for fmt in ("json", "glb", "bvh"):
                start = time.perf_counter()
                encode(motion, fmt, engine.manifest)
                row[f"encode {fmt}"] = 1000 * (time.perf_counter() - start)
            rows.append(row)
    finally:
        del engine.run
    return sorted(rows, key=lambda row: row["total"])[len(rows) // 2]  # the median request, whole


def soak(server: Server, requests: int, clients: int = 4) -> float:
    with httpx.Client(base_url=server.url, timeout=600) as client, ThreadPoolExecutor(clients) as pool:
        list(
            pool.map(
                lambda seed: client.post("/v1/motions", json={**SOAK_BODY, "seed": seed}).raise_for_status(),
                range(requests),
            )
        )
    return server.rss_mb()


# ---------------------------------------------------------------- the run and its table
def machine_description() -> str:
    model = (
        next(
            (
                line.split(":", 1)[1].strip()
                for line in Path("/proc/cpuinfo").read_text().splitlines()
                if line.startswith("model name")
            ),
            platform.processor(),
        )
        if Path("/proc/cpuinfo").exists()
        else ""
    )
    import onnxruntime

    return (
        f"{model}, {os.cpu_count()} cores, Python {platform.python_version()}, numpy {np.__version__}, "
        f"onnxruntime {onnxruntime.__version__}"
    )


def run_bench(
    bundle,
    repeats: int = 5,
    load_requests: int = 32,
    soak_requests: int = SOAK_REQUESTS,
    person_counts=LATENCY_PERSONS,
    client_counts=CLIENTS,
    call_repeats: int = 30,
    print_fn=print,
) -> dict:
    """call_repeats: timed calls per single-call figure (a median); the sampler loops run a sixth as often."""
    engine = Engine(bundle)
    config = engine.manifest.model_config
    frames = clip_frames(DURATION, engine.fps)
    results = {"machine": machine_description(), "bundle": str(bundle), "frames": frames, "steps": engine.default_steps}
    print_fn("measuring the matmul peak and the denoiser ...")
    results["peak_gflops"] = matmul_peak_gflops()
    results["denoiser"] = measure_denoiser(engine, config, frames, call_repeats)
    results["sessions"] = measure_session_variants(bundle, engine, frames, call_repeats)
    results["torch"] = measure_torch_vs_onnxruntime(
        engine, config, frames, engine.default_steps, max(1, call_repeats // 6)
    )
    request = resolve(MotionRequest(**body(1, 0)), engine)
    guided, partnered = engine.guided_steps(request), engine.partnered_steps(request)
    results["guided_steps"] = guided
    results["request_gflop"] = request_flops(config, frames, 1, engine.default_steps, guided) / 1e9
    results["floor_s"] = {
        persons: request_flops(config, frames, persons, engine.default_steps, guided, partnered)
        / 1e9
        / results["peak_gflops"]
        for persons in person_counts
    }
    results["breakdown"] = measure_breakdown(engine)
    del engine
    results["load"] = {}
    for setting, max_batch in BATCHING.items():
        with Server(bundle, max_batch=max_batch, max_queue=64) as server:
            if setting == "on":
                results["ready_s"], results["rss_start_mb"] = server.ready_s, server.rss_mb()
                print_fn("latency ...")
                results["latency"] = measure_latency(server, repeats, person_counts)
            print_fn(f"load, batching {setting} ...")
            results["load"][setting] = [
                measure_load(server, clients, max(load_requests // 4, clients * 2) if clients == 1 else load_requests)
                for clients in client_counts
            ]
            if setting == "on":
                print_fn(f"{soak_requests} requests for the memory soak ...")
                results["rss_warm_mb"] = server.rss_mb()  # onnxruntime's arenas grown to the largest batches
                results["rss_soak_mb"], results["soak_requests"] = soak(server, soak_requests), soak_requests
    limit = results["peak_gflops"] / results["request_gflop"]
    results["compute_limit_rps"] = limit
    results["achieved_fraction"] = results["load"]["on"][-1]["throughput"] / limit
    print_fn(format_report(results))
    return results


def format_report(r: dict) -> str:
    on, off = r["load"]["on"], r["load"]["off"]
    single_p50 = on[0]["p50_s"]
    lines = [
        f"Machine: {r['machine']}",
        f"Bundle: {r['bundle']}; {r['frames']} frames (4 s), {r['steps']} steps",
        "",
        "| latency, one request at a time | p50 (s) | p95 (s) | FLOP floor (s) | p50 / floor "
        "| parallel mode p50 (s) | p95 (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in r["latency"]:
        parallel = f"{row['parallel_p50_s']:.3f} | {row['parallel_p95_s']:.3f}" if "parallel_p50_s" in row else "- | -"
        floor = r["floor_s"][row["persons"]]
        lines.append(
            f"| {row['persons']} person{'s' if row['persons'] > 1 else ''} | {row['p50_s']:.3f} | "
            f"{row['p95_s']:.3f} | {floor:.3f} | {row['p50_s'] / floor:.1f} | {parallel} |"
        )
    lines += [
        "",
        "| clients | batching on: req/s | p95 (s) | batching off: req/s | p95 (s) | on / off |",
        "|---|---|---|---|---|---|",
    ]
    for a, b in zip(on, off):
        lines.append(
            f"| {a['clients']} | {a['throughput']:.2f} | {a['p95_s']:.2f} | {b['throughput']:.2f} | "
            f"{b['p95_s']:.2f} | {a['throughput'] / b['throughput']:.2f} |"
        )
    most = on[-1]
    lines += [
        "",
        f"p95 at {most['clients']} clients (batching on) / ({most['clients']} x the 1-client p50): "
        f"{most['p95_s']:.2f} / {most['clients'] * single_p50:.2f} = "
        f"{most['p95_s'] / (most['clients'] * single_p50):.2f}",
    ]
    if r["torch"]:
        t = r["torch"]
        lines.append(
            f"sampler loop, 1 person, {t['steps']} steps: onnxruntime {t['onnxruntime_s']:.3f} s, torch eager "
            f"{t['torch_s']:.3f} s: onnxruntime is {t['ratio']:.2f}x faster"
        )
    else:
        lines.append("sampler loop on torch eager: not measured (torch is not installed; the train extra has it)")
    lines += ["", "| a 2-person 4 s request, in process | ms |", "|---|---|"]
    lines += [f"| {part} | {ms:.1f} |" for part, ms in r["breakdown"].items()]
    lines += ["", "| onnxruntime session (generation module) | ms, 2 rows | ms, 32 rows |", "|---|---|---|"]
    lines += [f"| {row['variant']} | {row['ms_2']:.2f} | {row['ms_32']:.2f} |" for row in r["sessions"]]
    lines += ["", f"fp32 matmul peak (numpy, 2048^2): {r['peak_gflops']:.1f} GFLOP/s"]
    for row in r["denoiser"]:
        lines.append(
            f"generation module, {row['rows']} rows x {r['frames']} frames: {row['ms']:.2f} ms a call, "
            f"{row['gflops']:.1f} GFLOP/s = {100 * row['gflops'] / r['peak_gflops']:.0f} % of peak"
        )
    lines += [
        f"compute limit: {r['request_gflop']:.2f} GFLOP a 1-person request ({r['guided_steps']} of "
        f"{r['steps']} steps guided, 2 rows; the others 1) -> {r['compute_limit_rps']:.2f} req/s "
        f"at peak; achieved at {most['clients']} clients: {most['throughput']:.2f} req/s = "
        f"{100 * r['achieved_fraction']:.0f} % of it",
        f"resident memory: {r['rss_start_mb']:.0f} MB after start-up, {r['rss_warm_mb']:.0f} MB after the "
        f"latency and load runs, {r['rss_soak_mb']:.1f} MB after {r['soak_requests']} more requests "
        f"({r['rss_soak_mb'] - r['rss_warm_mb']:+.1f} MB over them); start to ready: {r['ready_s']:.1f} s",
    ]
    lines += ["", "| goal (issue 5, this machine) | wanted | measured | met |", "|---|---|---|---|"]
    lines += [
        f"| {goal} | {wanted} | {measured} | {'yes' if met else 'no'} |" for goal, wanted, measured, met in goals(r)
    ]
    return "\n".join(lines)


def goals(r: dict) -> list[tuple[str, str, str, bool]]:
    """(goal, wanted, measured, met) of each serving goal, from one run's results."""
    on, off = r["load"]["on"], r["load"]["off"]
    two = next((row for row in r["latency"] if row["persons"] == 2), None)
    ratios = [a["throughput"] / b["throughput"] for a, b in zip(on, off)]
    starve = on[-1]["p95_s"] / (on[-1]["clients"] * on[0]["p50_s"])
    peak = [100 * row["gflops"] / r["peak_gflops"] for row in r["denoiser"]]
    rows = [
        (
            "2-person p50",
            "<= 0.5 s",
            f"{two['p50_s']:.3f} s" if two else "not measured",
            bool(two) and two["p50_s"] <= 0.5,
        )
    ]
    for row in r["latency"]:
        if row["persons"] <= 3:  # the floor goals: within 1.5x alone, 2x with partners to condition on
            bound, ratio = (1.5 if row["persons"] == 1 else 2.0), row["p50_s"] / r["floor_s"][row["persons"]]
            rows.append(
                (f"{row['persons']}-person p50 / its FLOP floor", f"<= {bound:g}", f"{ratio:.1f}", ratio <= bound)
            )
    rows += [
        (
            f"throughput at {on[-1]['clients']} clients / compute limit",
            ">= 85 %",
            f"{100 * r['achieved_fraction']:.0f} %",
            r["achieved_fraction"] >= 0.85,
        ),
        ("batching on / off, every load level", ">= 1", " / ".join(f"{x:.2f}" for x in ratios), min(ratios) >= 1),
        (
            f"p95 at {on[-1]['clients']} clients / ({on[-1]['clients']} x 1-client p50)",
            "<= 1.5",
            f"{starve:.2f}",
            starve <= 1.5,
        ),
        (
            "denoiser GFLOP/s / matmul peak",
            ">= 70 %",
            " / ".join(f"{x:.0f} %" for x in peak)
            + " (rows "
            + " / ".join(str(row["rows"]) for row in r["denoiser"])
            + ")",
            max(peak) >= 70,
        ),
        (
            "resident memory, and its growth over the soak",
            "<= 1 GB, flat",
            f"{r['rss_soak_mb']:.0f} MB, {r['rss_soak_mb'] - r['rss_warm_mb']:+.1f} MB",
            r["rss_soak_mb"] <= 1024 and r["rss_soak_mb"] - r["rss_warm_mb"] < 0.05 * r["rss_warm_mb"],
        ),
    ]
    if r["torch"]:
        ratio = r["torch"]["ratio"]
        rows.insert(len(rows) - 2, ("onnxruntime / torch eager", ">= 1.25", f"{ratio:.2f}", ratio >= 1.25))
    return rows


# ---------------------------------------------------------------- admission: light work under heavy load
LIGHT_BODY = {"text": "a person waves", "duration": 4.0, "steps": 10}
HEAVY_BODY = {"text": "people walk around and greet each other", "persons": 4, "duration": 5.0, "steps": 40}
TOO_LARGE_BODY = {"text": "people walk around", "persons": 8, "duration": 10.0, "steps": 200}


# Large requests whose estimate admission is judged by: the most persons, long clips, many steps.
ESTIMATED_BODIES = (
    {"text": "people walk around and greet each other", "persons": 4, "duration": 10.0, "steps": 50},
    {"text": "people walk around and greet each other", "persons": 8, "duration": 10.0, "steps": 50},
    {"text": "people walk around and greet each other", "persons": 8, "duration": 10.0, "steps": 100},
    {"text": "two people walk side by side", "persons": 2, "duration": 60.0, "steps": 50},
)


def measure_estimates(bundle, bodies=ESTIMATED_BODIES) -> list[dict]:
    """Admission's estimate of each request against the seconds it takes alone, on the served path (the
    lane admission picks, its sessions and its batcher), one request at a time."""
    from service.admission import Admission
    from service.settings import Settings

    settings = Settings(bundle=bundle, request_timeout=3600.0, queue_timeout=3600.0)
    engine = Engine(bundle, threads=settings.threads)
    admission = Admission(engine, settings).start()
    rows = []
    try:
        for body in bodies:
            request = resolve(MotionRequest(**body, seed=0), engine)
            lane, estimate = admission.estimate(request)
            start = time.perf_counter()
            admission.submit(request).future.result()
            rows.append(
                {"body": body, "lane": lane.name, "estimate_s": estimate, "actual_s": time.perf_counter() - start}
            )
    finally:
        admission.stop()
    return rows


def run_admission_bench(bundle, heavy_requests: int = 8, light_repeats: int = 10, print_fn=print) -> dict:
    """Light-request latency alone and with `heavy_requests` heavy requests in flight, how fast a request
    too large for the deployment is refused, and resident memory before, right after and after the
    heavy jobs. The heavy requests are sized to pass admission. Then admission's estimates of large
    requests against the time each takes (measure_estimates)."""
    r = {"heavy_requests": heavy_requests, "light_body": LIGHT_BODY, "heavy_body": HEAVY_BODY}
    with Server(bundle) as server, httpx.Client(base_url=server.url, timeout=300) as client:
        for seed in range(2):  # warm-up
            timed_post(client, {**LIGHT_BODY, "seed": seed})
        r["rss_start_mb"] = server.rss_mb()
        r["light_alone_s"] = [timed_post(client, {**LIGHT_BODY, "seed": s}) for s in range(light_repeats)]
        start = time.perf_counter()
        refused = client.post("/v1/motions", json=TOO_LARGE_BODY)
        r["too_large"] = {"status": refused.status_code, "seconds": time.perf_counter() - start}
        with ThreadPoolExecutor(heavy_requests) as pool:
            heavy = [
                pool.submit(lambda s: client.post("/v1/motions", json={**HEAVY_BODY, "seed": s}), s)
                for s in range(heavy_requests)
            ]
            time.sleep(1.0)  # all admitted and running
            r["light_loaded_s"] = [timed_post(client, {**LIGHT_BODY, "seed": s}) for s in range(light_repeats)]
            r["heavy_running_after_light"] = sum(not f.done() for f in heavy)
            r["rss_peak_mb"] = server.rss_mb()
            statuses = [f.result().status_code for f in heavy]
        r["heavy_statuses"] = {code: statuses.count(code) for code in sorted(set(statuses))}
        r["heavy_total_s"] = time.perf_counter() - start
        r["rss_after_heavy_mb"] = server.rss_mb()
        time.sleep(2.0)
        r["rss_settled_mb"] = server.rss_mb()
    r["light_alone_p50_s"] = float(np.median(r["light_alone_s"]))
    r["light_loaded_p50_s"] = float(np.median(r["light_loaded_s"]))
    r["ratio"] = r["light_loaded_p50_s"] / r["light_alone_p50_s"]
    r["estimates"] = measure_estimates(bundle)
    print_fn(format_admission_report(r))
    return r


def format_admission_report(r: dict) -> str:
    return "\n".join(
        [
            f"light request {r['light_body']}, heavy request {r['heavy_body']} x {r['heavy_requests']}",
            "| measure | value |",
            "|---|---|",
            f"| light p50 alone | {r['light_alone_p50_s']:.3f} s |",
            f"| light p50 with {r['heavy_requests']} heavy in flight | {r['light_loaded_p50_s']:.3f} s "
            f"(heavy still running after the light ones: {r['heavy_running_after_light']}) |",
            f"| loaded / alone (goal <= 3) | {r['ratio']:.2f} |",
            f"| heavy statuses | {r['heavy_statuses']}, all done in {r['heavy_total_s']:.1f} s |",
            f"| too large (8 persons, 10 s, 200 steps) | {r['too_large']['status']} in "
            f"{1000 * r['too_large']['seconds']:.0f} ms |",
            f"| resident memory | {r['rss_start_mb']:.0f} MB warm, {r['rss_peak_mb']:.0f} MB with the heavy jobs, "
            f"{r['rss_after_heavy_mb']:.0f} MB right after, {r['rss_settled_mb']:.0f} MB 2 s later |",
            "",
            "Admission's estimate of large requests, each alone:",
            "",
            "| persons | seconds | steps | lane | estimate | actual | actual / estimate |",
            "|---|---|---|---|---|---|---|",
            *(
                f"| {e['body']['persons']} | {e['body']['duration']:g} | {e['body']['steps']} | {e['lane']} | "
                f"{e['estimate_s']:.1f} s | {e['actual_s']:.1f} s | {e['actual_s'] / e['estimate_s']:.2f} |"
                for e in r["estimates"]
            ),
        ]
    )


# ---------------------------------------------------------------- timelines: cost by windows, the first chunk
TIMELINE_SECONDS = (10, 20, 30, 60)
TIMELINE_TEXT = "a person walks forward"


def streamed_timeline(client: httpx.Client, payload: dict) -> dict:
    """One streamed request: seconds to its first chunk and to its result, and how many chunks came."""
    start, first, chunks = time.perf_counter(), None, 0
    with connect_sse(client, "POST", "/v1/motions", json=payload) as source:
        source.response.raise_for_status()
        for message in source.iter_sse():
            if message.event == "chunk":
                chunks += 1
                first = first if first is not None else time.perf_counter() - start
            elif message.event in ("result", "error"):
                break
    total = time.perf_counter() - start
    return {"first_chunk_s": total if first is None else first, "total_s": total, "chunks": chunks}


def run_timeline_bench(
    bundle, seconds=TIMELINE_SECONDS, person_counts=(1, 2), repeats: int = 3, print_fn=print
) -> dict:
    """Streamed requests of one text `seconds` long, one at a time: the windows each is made in, the time to
    its first chunk and to its result (medians of `repeats` seeds), the result's time per window, and the
    chunks it came in."""
    rows, engine = [], Engine(bundle)
    with Server(bundle, request_timeout=600) as server, httpx.Client(base_url=server.url, timeout=600) as client:
        client.post("/v1/motions", json={"text": TIMELINE_TEXT, "seed": 0})  # warm-up
        for persons in person_counts:
            for duration in seconds:
                body = {"text": TIMELINE_TEXT, "persons": persons, "duration": duration}
                runs = [streamed_timeline(client, {**body, "seed": seed}) for seed in range(repeats)]
                windows = len(engine.windows(resolve(MotionRequest(**body), engine)))
                first, total = (float(np.median([run[key] for run in runs])) for key in ("first_chunk_s", "total_s"))
                rows.append(
                    {
                        "persons": persons,
                        "seconds": duration,
                        "windows": windows,
                        "first_chunk_s": first,
                        "total_s": total,
                        "per_window_s": total / windows,
                        "chunks": runs[0]["chunks"],
                    }
                )
    lines = [
        f"'{TIMELINE_TEXT}', streamed (Accept: text/event-stream), one request at a time; medians of {repeats} seeds",
        "",
        "| persons | seconds | windows | chunks | first chunk (s) | result (s) | first / result | "
        "result per window (s) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['persons']} | {r['seconds']} | {r['windows']} | {r['chunks']} | {r['first_chunk_s']:.2f} | "
        f"{r['total_s']:.2f} | {r['first_chunk_s'] / r['total_s']:.2f} | {r['per_window_s']:.2f} |"
        for r in rows
    ]
    print_fn("\n".join(lines))
    return {"rows": rows}


# ---------------------------------------------------------------- Ray Serve: the overhead of replicas
RAY_LAYOUTS = {
    "one process, 2 threads": {"threads": 2},
    "Ray Serve, 2 replicas x 1 thread": {"ray": True, "ray_min_replicas": 2, "ray_max_replicas": 2, "threads": 1},
}


def run_ray_bench(bundle, clients: int = 16, requests: int = 96, print_fn=print) -> dict:
    """Throughput and latency of 1-person 4 s requests at `clients` concurrent clients, one after another
    on the same machine: the one-process server against the Ray Serve deployment of as many CPUs."""
    rows = {}
    for name, settings in RAY_LAYOUTS.items():
        print_fn(f"{name} ...")
        with Server(bundle, max_queue=64, ray_max_ongoing_requests=clients, **settings) as server:
            rows[name] = {**measure_load(server, clients, requests), "ready_s": server.ready_s}
    title = f"{clients} clients, {requests} requests of 1 person, 4 s"
    print_fn(layout_table(title, rows, {"start to ready (s)": lambda row: f"{row['ready_s']:.1f}"}))
    return rows


def layout_table(title: str, rows: dict, extra: dict) -> str:
    """Server layouts side by side: throughput, latency, the throughput over the first layout's, then
    the `extra` columns (header -> a row's cell)."""
    base = next(iter(rows.values()))["throughput"]
    header = ["layout", "req/s", "p50 (s)", "p95 (s)", "/ one process", *extra]
    lines = [title, "", "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for name, row in rows.items():
        cells = [name, f"{row['throughput']:.2f}", f"{row['p50_s']:.2f}", f"{row['p95_s']:.2f}"]
        cells += [f"{row['throughput'] / base:.2f}", *(cell(row) for cell in extra.values())]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def run_workers_bench(
    bundle, workers: int = 2, clients: int = 16, requests: int = 64, rounds: int = 3, print_fn=print
) -> dict:
    """One `freemotion serve` of 2 threads against `workers` worker processes of 1 thread each
    (FREEMOTION_WORKERS, sharing a redis-server of the bench's own), both up at once and measured in
    turns: throughput and latency of 1-person 4 s requests at `clients` concurrent clients (`rounds`
    rounds each, the order swapped every round), then the p50 of one request at a time, and each
    layout's resident memory (the workers' and their supervisor's)."""
    from tools.redis_server import REDIS_SERVER, RedisServer

    if REDIS_SERVER is None:
        raise SystemExit("python -m tools bench --workers needs redis-server (Debian: apt-get install redis-server)")
    names = ("one process, 2 threads", f"{workers} workers x 1 thread")
    with (
        RedisServer() as redis,
        Server(bundle, max_queue=64) as one,
        Server(bundle, max_queue=64, workers=workers, threads=1, job_store=redis.url(0)) as many,
    ):
        servers = dict(zip(names, (one, many)))
        for server in servers.values():  # every worker answering: one request each from as many clients
            measure_load(server, workers, 2 * workers)
        load = {name: [] for name in names}
        for turn in range(rounds):
            for name in names if turn % 2 == 0 else names[::-1]:
                load[name].append(measure_load(servers[name], clients, requests))
        alone = {}
        for name, server in servers.items():
            with httpx.Client(base_url=server.url, timeout=600) as client:
                alone[name] = percentiles([timed_post(client, body(1, seed)) for seed in range(8)])[0]
        memory = {name: server.tree_rss_mb() for name, server in servers.items()}
    rows = {
        name: {
            "throughput": float(np.mean([m["throughput"] for m in load[name]])),
            "p50_s": float(np.median([m["p50_s"] for m in load[name]])),
            "p95_s": float(np.median([m["p95_s"] for m in load[name]])),
            "alone_p50_s": alone[name],
            "rss_mb": memory[name],
        }
        for name in names
    }
    extra = {
        "one request alone, p50 (s)": lambda row: f"{row['alone_p50_s']:.3f}",
        "resident memory (MB)": lambda row: f"{row['rss_mb']:.0f}",
    }
    print_fn(
        layout_table(f"{clients} clients x {requests} requests of 1 person, 4 s, {rounds} rounds in turns", rows, extra)
    )
    return rows


# ---------------------------------------------------------------- a lever: one bundle against another
def run_against_bench(
    bundle,
    baseline,
    baseline_code: Path | None = None,
    repeats: int = 7,
    clients: int = 16,
    requests: int = 64,
    rounds: int = 2,
    print_fn=print,
) -> dict:
    """The serving goals' figures of `bundle` and of `baseline` (e.g. the shipped one) served by the code
    of `baseline_code` (another checkout; this one by default), both servers up at once and measured in
    turns, so that the machine's drift falls on both alike: p50 of 1, 2 and 3-person 4 s requests one
    at a time (each seed on one server, then the other, the order swapped every seed), and the
    throughput of 1-person requests from `clients` concurrent clients (each server `rounds` times in
    turn; the mean)."""
    names = ("baseline", "this")
    with (
        Server(baseline, code=baseline_code, max_queue=64) as base_server,
        Server(bundle, max_queue=64) as this_server,
    ):
        servers = dict(zip(names, (base_server, this_server)))
        latency = {name: {} for name in names}
        clients_of = {name: httpx.Client(base_url=server.url, timeout=600) for name, server in servers.items()}
        try:
            for client in clients_of.values():
                timed_post(client, body(1, 0))  # warm-up
            for persons in (1, 2, 3):
                for seed in range(repeats):
                    for name in names if seed % 2 == 0 else names[::-1]:
                        latency[name].setdefault(persons, []).append(timed_post(clients_of[name], body(persons, seed)))
        finally:
            for client in clients_of.values():
                client.close()
        load = {name: [] for name in names}
        for _ in range(rounds):
            for name in names:
                load[name].append(measure_load(servers[name], clients, requests)["throughput"])
    rows = {
        name: {
            "latency": {persons: float(np.median(times)) for persons, times in latency[name].items()},
            "throughput": float(np.mean(load[name])),
        }
        for name in names
    }
    base, this = rows["baseline"], rows["this"]
    lines = [
        f"{bundle} against {baseline}{f' served by {baseline_code}' if baseline_code else ''}: p50 of {repeats} "
        f"requests each, in turns; {clients} clients x {requests} "
        f"requests, {rounds} rounds in turns",
        "",
        "| figure | baseline | this | this / baseline |",
        "|---|---|---|---|",
    ]
    for persons, seconds in base["latency"].items():
        lines.append(
            f"| {persons}-person p50 (s) | {seconds:.3f} | {this['latency'][persons]:.3f} | "
            f"{this['latency'][persons] / seconds:.2f} |"
        )
    lines.append(
        f"| {clients} clients (req/s) | {base['throughput']:.2f} | {this['throughput']:.2f} | "
        f"{this['throughput'] / base['throughput']:.2f} |"
    )
    print_fn("\n".join(lines))
    return rows
