"""A soak: the load-test kit (tools/locustfile.py) against a real server for many minutes, on one box or
on Ray Serve with a replica killed now and then, and what it did: the requests, the failures by kind,
latency percentiles and the server's resident memory, warm and at the end.

    python -m tools soak --minutes 30 --users 16
    python -m tools soak --minutes 30 --users 16 --ray --kill-every 300

A 429 is the service shedding load (the kit names it "429 busy" and waits the Retry-After); any other
failure counts against the deployment. Under Ray the memory is the replicas' together: a killed
replica's successor starts cold.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from tools.bench import RAY_LAYOUTS, Server, rss_mb

LOCUSTFILE = Path(__file__).with_name("locustfile.py")
BUSY = "CatchResponseError('429 busy')"
WARM_SECONDS = 60.0  # the memory after this much of the soak (or a quarter of a shorter one) is the warm figure
LAYOUTS = {False: "one process, 2 threads", True: "Ray Serve, 2 replicas x 1 thread"}  # tools/bench.py's


def replica_processes() -> list[int]:
    """The pids of this machine's Ray Serve replicas of the service (Ray names its worker processes)."""
    pids = []
    for entry in os.listdir("/proc"):
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as cmdline:
                if cmdline.read().startswith(b"ray::ServeReplica:freemotion"):
                    pids.append(int(entry))
        except (OSError, ValueError):
            continue
    return pids


def serving_rss_mb(server: Server, ray: bool) -> float:
    """The memory that serves: the server process, or under Ray its replicas together."""
    if not ray:
        return server.rss_mb()
    return sum(mb for mb in map(rss_mb, replica_processes()) if mb == mb)  # a replica gone meanwhile is NaN


def killer(stop: threading.Event, every: float, kills: list) -> None:
    """SIGKILL one replica every `every` seconds (the oldest pid first), noting when and which."""
    while not stop.wait(every):
        pids = sorted(replica_processes())
        if pids:
            os.kill(pids[0], signal.SIGKILL)
            kills.append((time.monotonic(), pids[0]))


def run_soak(
    bundle, minutes: float, users: int, ray: bool = False, kill_every: float | None = None, print_fn=print
) -> dict:
    """The soak of `minutes` at `users` locust users; `kill_every` seconds (Ray only) a replica is killed."""
    warm = min(WARM_SECONDS, 15 * minutes)
    r = {
        "minutes": minutes,
        "users": users,
        "layout": LAYOUTS[ray],
        "kill_every": kill_every,
        "kills": [],
        "warm_s": warm,
    }
    with Server(bundle, **RAY_LAYOUTS[LAYOUTS[ray]]) as server, tempfile.TemporaryDirectory() as out:
        stop = threading.Event()
        if kill_every:
            threading.Thread(target=killer, args=(stop, kill_every, r["kills"]), daemon=True).start()
        locust = subprocess.Popen(
            [
                Path(sys.executable).with_name("locust"),
                "-f",
                str(LOCUSTFILE),
                "--host",
                server.url,
                "--headless",
                "--users",
                str(users),
                "--spawn-rate",
                str(users),
                "--run-time",
                f"{int(minutes * 60)}s",
                "--stop-timeout",
                "30",
                "--csv",
                str(Path(out) / "soak"),
                "--only-summary",
                "--exit-code-on-error",
                "0",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            cwd=out,
        )
        time.sleep(warm)
        r["rss_warm_mb"] = serving_rss_mb(server, ray)
        _, errors = locust.communicate()
        stop.set()
        r["rss_end_mb"] = serving_rss_mb(server, ray)
        if locust.returncode != 0:
            raise RuntimeError(f"locust failed: {errors[-2000:]}")
        with open(Path(out) / "soak_stats.csv") as file:
            total = next(row for row in csv.DictReader(file) if row["Name"] == "Aggregated")
        with open(Path(out) / "soak_failures.csv") as file:
            failures = list(csv.DictReader(file))
    r["requests"], r["failures"] = int(total["Request Count"]), int(total["Failure Count"])
    r["p50_ms"], r["p95_ms"], r["p99_ms"] = (float(total[p]) for p in ("50%", "95%", "99%"))
    r["failures_by_kind"] = {}
    for failure in failures:
        kind = "429 busy" if failure["Error"] == BUSY else failure["Error"]
        r["failures_by_kind"][kind] = r["failures_by_kind"].get(kind, 0) + int(failure["Occurrences"])
    print_fn(format_soak_report(r))
    return r


def format_soak_report(r: dict) -> str:
    killed = f", a replica killed every {r['kill_every']:g} s ({len(r['kills'])} kills)" if r["kill_every"] else ""
    unexpected = sum(n for kind, n in r["failures_by_kind"].items() if kind != "429 busy")
    rows = [
        f"{r['minutes']:g} minutes, {r['users']} locust users, {r['layout']}{killed}",
        "",
        "| measure | value |",
        "|---|---|",
        f"| requests | {r['requests']} |",
        f"| failures | {r['failures']} ({unexpected} not 429) |",
        *(f"| failures: {kind} | {n} |" for kind, n in sorted(r["failures_by_kind"].items())),
        f"| latency p50 / p95 / p99 | {r['p50_ms']:.0f} / {r['p95_ms']:.0f} / {r['p99_ms']:.0f} ms |",
        f"| resident memory | {r['rss_warm_mb']:.0f} MB warm (after {r['warm_s']:.0f} s), "
        f"{r['rss_end_mb']:.0f} MB at the end ({r['rss_end_mb'] - r['rss_warm_mb']:+.0f} MB) |",
    ]
    return "\n".join(rows)
