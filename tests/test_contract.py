"""The OpenAPI contract, fuzzed: schemathesis (its command line, every check, positive and negative
cases) against a real server on loopback, open and with API keys, which must pass with no failure.
Small limits keep each generated request cheap on the shipped bundle, and the jobs it leaves running
few. The phases are the bounded ones (examples and fuzzing, MAX_EXAMPLES each): the coverage phase
enumerates the request schema's variants and ran past ten minutes here."""

import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

MAX_EXAMPLES = 40  # per operation and phase: bounded, so a run stays short
KEY = "contract-test-key"


@pytest.mark.slow  # a minute or two of fuzzing: `pytest -m slow` (and .ci/run) runs it
@pytest.mark.parametrize("keys", [False, True], ids=["open", "with-api-keys"])
def test_schemathesis_finds_no_failure(keys, tmp_path, live_server):
    settings = {"api_keys": [hashlib.sha256(KEY.encode()).hexdigest()], "metrics_need_key": True} if keys else {}
    # A job has chunks only where it is made in several windows, which a fuzzed job seldom is: that its
    # chunks are mostly missing (404) is the API working, not test data missing. So is a fuzzed job id that
    # names no job: deleting it is a 404 (with the rigs' operations in the contract, the fuzzer's DELETEs
    # come out that way every time with a key).
    (tmp_path / "schemathesis.toml").write_text(
        '[[operations]]\ninclude-path = "/v1/jobs/{job_id}/chunks/{index}"\nwarnings = ["missing_auth"]\n'
        '[[operations]]\ninclude-path = "/v1/jobs/{job_id}"\ninclude-method = "DELETE"\nwarnings = ["missing_auth"]\n'
    )
    # Jobs outlive their requests: a few held at once, so that the fuzzed jobs cannot queue up minutes of
    # work in the background for the requests after them to wait behind.
    with live_server(max_persons=3, max_steps=3, max_batch=4, max_jobs=4, **settings) as server:
        env = {
            **os.environ,
            "SCHEMATHESIS_HOOKS": "contract_hooks",
            **({"CONTRACT_API_KEY": KEY} if keys else {}),
            "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]),
        }
        done = subprocess.run(
            [
                Path(sys.executable).with_name("schemathesis"),
                "run",
                f"{server.url}/openapi.json",
                "--checks",
                "all",
                "--max-examples",
                str(MAX_EXAMPLES),
                "--workers",
                "1",
                "--request-timeout",
                "60",
                "--max-response-time",
                "60",  # "all" holds responses to 10 s, a latency target: bench measures those
                "--phases",
                "examples,fuzzing",
                "--generation-deterministic",
                *(["--header", f"Authorization: Bearer {KEY}"] if keys else []),
            ],
            env=env,
            cwd=tmp_path,
            capture_output=True,
            text=True,
            timeout=900,
        )  # its reports go to cwd
    report = done.stdout[-6000:] + done.stderr[-2000:]
    assert done.returncode == 0 and "No issues found" in done.stdout, report
