"""`python -m tools guidance-report` on the shipped bundle: every kind of target is met, and the report prints
the naturalness, handshake and latency figures it promises."""

import numpy as np
import pytest

from service.settings import DEFAULT_BUNDLE
from tools.cli import main
from tools.guidance_report import (
    HANDSHAKE_PROMPTS,
    HANDSHAKE_SETTINGS,
    HEIGHT_PROMPTS,
    PLANNED_PROMPTS,
    TARGET_KINDS,
    TURN_PROMPTS,
    guidance_report,
)


@pytest.mark.slow  # the whole report, tens of seconds: `pytest -m slow` (and .ci/run) runs it
def test_report_measures_every_target_kind_on_the_shipped_bundle():
    printed = []
    results = guidance_report(DEFAULT_BUNDLE, seeds=1, steps=20, latency_repeats=1, print_fn=printed.append)
    assert [r["kind"] for r in results["targets"]] == [k.name for k in TARGET_KINDS]
    for row in results["targets"]:
        assert row["clips"] == len(next(k for k in TARGET_KINDS if k.name == row["kind"]).prompts)
        assert row["mean_error"] <= 0.02, row  # the service's promise, on every kind of target
        assert np.isfinite([row["skating_guided"], row["accel_guided"], row["accel_free"]]).all()
        assert row["accel_free"] > 0
    assert [(r["prompt"], r["contact"], r["separation"], r["mode"]) for r in results["handshake"]] == [
        (p, *setting) for p in HANDSHAKE_PROMPTS for setting in HANDSHAKE_SETTINGS
    ]
    for row in results["handshake"]:
        if row["contact"] == "targets":  # the hands meet, the collision term on or off
            assert row["met"] == 1.0 and row["wrist_min_max"] <= 0.02, row
    assert [r["prompt"] for r in results["planned"]] == list(PLANNED_PROMPTS)
    for row in results["planned"]:  # every touching prompt plans a contact, and nearly all meet
        assert row["contacts"] >= 1 and row["met"] >= row["contacts"] - 1, row
    assert [r["prompt"] for r in results["turns"]] == list(TURN_PROMPTS)
    for row in results["turns"]:  # every turning prompt plans a turn, and it is made
        assert np.isfinite(row["planned"]) and row["met"] == row["clips"], row
    assert [r["prompt"] for r in results["heights"]] == list(HEIGHT_PROMPTS)
    for row in results["heights"]:  # every low prompt plans a height, and it goes as low
        assert np.isfinite(row["planned"]) and row["met"] == row["clips"], row
    assert [r["persons"] for r in results["latency"]] == [1, 2, 3]
    assert all(r["median_s"] > 0 for r in results["latency"])
    report = printed[0]
    assert all(k.name in report for k in TARGET_KINDS) and "handshake" in report and "3 persons" in report
    assert "planned contacts" in report and "planned turns" in report and "planned heights" in report


def test_the_command_names_a_bad_bundle(tmp_path):
    with pytest.raises(SystemExit) as stopped:
        main(["guidance-report", "--bundle", str(tmp_path), "--seeds", "1"])
    assert "python -m tools guidance-report:" in str(stopped.value.code) and str(tmp_path) in str(stopped.value.code)
