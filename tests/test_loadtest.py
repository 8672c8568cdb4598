"""The load-test kit (tools/locustfile.py) run as its users would run it: locust headless for 30 seconds
against a live server on loopback, with a queue small enough that it saturates. 429s are the service
shedding load, and expected; nothing else may fail."""

import csv
import subprocess
import sys
from pathlib import Path

import pytest

LOCUSTFILE = Path(__file__).resolve().parents[1] / "tools" / "locustfile.py"
pytestmark = pytest.mark.slow  # `pytest -m slow` runs it, as .ci/run does after the default suite


def test_a_30_second_locust_run_fails_only_with_429(live_server, tmp_path):
    with live_server(max_persons=2, max_queue=4, max_batch=2) as server:
        done = subprocess.run(
            [
                Path(sys.executable).with_name("locust"),
                "-f",
                str(LOCUSTFILE),
                "--host",
                server.url,
                "--headless",
                "--users",
                "12",
                "--spawn-rate",
                "12",
                "--run-time",
                "30s",
                "--stop-timeout",
                "10",
                "--csv",
                str(tmp_path / "run"),
                "--only-summary",
                "--exit-code-on-error",
                "0",
            ],
            capture_output=True,
            text=True,
            timeout=120,
            cwd=tmp_path,
        )
        assert done.returncode == 0, done.stderr[-3000:]
        assert server.wait_until_idle(30)
    with open(tmp_path / "run_stats.csv") as file:
        rows = {row["Name"]: row for row in csv.DictReader(file)}
    total = rows["Aggregated"]
    assert int(total["Request Count"]) >= 50, total
    names = set(rows) - {"Aggregated"}
    assert {"1 person json", "2 persons json", "2 persons glb", "1 person bvh", "1 person + target"} <= names
    with open(tmp_path / "run_failures.csv") as file:
        failures = list(csv.DictReader(file))
    busy = "CatchResponseError('429 busy')"
    assert [failure for failure in failures if failure["Error"] != busy] == []
    assert failures, "the run never saturated the queue"
    assert int(total["Request Count"]) - int(total["Failure Count"]) >= 30  # served, not only refused
