"""Quality against sampler steps and solver, and what each costs a request, from `freemotion eval` runs.

Usage: python docs/sampler_steps.py RUN_DIR BUNDLE_DIR
Reads RUN_DIR/eval.json (DDIM 50, the seeds of the full evaluation: its spread is the noise level) and
RUN_DIR/eval_{solver}_{steps}.json (`freemotion eval --steps N` of the bundle exported with that solver;
1 seed each, seed 0: compared with the 50-step run's seed-0 value;
probe pass rates are over all seeds of each run),
times a 2-person 4-second request on BUNDLE_DIR with each setting, and prints the markdown table.
"""

import json
import sys
import time
from pathlib import Path

import numpy as np

from model.diffusion import SOLVERS
from model.evaluation.evaluate import FULL, SERVED
from model.evaluation.probes import pass_count
from service.engine import Engine
from service.schemas import MotionRequest

SETTINGS = [("ddim", 50), ("dpm++", 40), ("ddim", 25), ("dpm++", 25), ("ddim", 10), ("dpm++", 10)]
LATENCY_REPEATS = 3


def seed0(row: dict, metric: str) -> float:
    return row[metric]["values"][0]


def figures(results: dict) -> dict:
    single, pair = results["single"]["rows"][FULL], results["pair"]["rows"][FULL]
    passes, trials = pass_count(results["probes"])
    spatial = results["spatial_single"]["rows"]
    explicit = [rows[SERVED] for rows in spatial.values()]
    return {
        "single R-prec top1": seed0(single, "r_precision_top1"),
        "single FID": seed0(single, "fid"),
        "pair R-prec top1": seed0(pair, "r_precision_top1"),
        "pair FID": seed0(pair, "fid"),
        "probes passed": passes / trials,
        "target avg err (m)": float(np.mean([seed0(row, "average_error") for row in explicit])),
    }


def spread(results: dict) -> dict:
    """Half the range of the 50-step run's seeds: a difference below it is noise."""
    single, pair = results["single"]["rows"][FULL], results["pair"]["rows"][FULL]

    def half(row, metric):
        return float(np.ptp(row[metric]["values"]) / 2)

    return {
        "single R-prec top1": half(single, "r_precision_top1"),
        "single FID": half(single, "fid"),
        "pair R-prec top1": half(pair, "r_precision_top1"),
        "pair FID": half(pair, "fid"),
    }


def latency(engine: Engine, solver: str, steps: int) -> float:
    engine.pipeline.schedule = SOLVERS[solver]()
    times = []
    for seed in range(LATENCY_REPEATS):
        start = time.perf_counter()
        engine.generate(MotionRequest(text="two people shake hands", persons=2, seed=seed, steps=steps))
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main(run_dir: Path, bundle: Path) -> None:
    full = json.loads((run_dir / "eval.json").read_text())
    rows = {
        (s, n): json.loads((run_dir / f"eval_{s}_{n}.json").read_text())
        for s, n in SETTINGS[1:]
        if (run_dir / f"eval_{s}_{n}.json").exists()
    }
    rows = {("ddim", 50): full, **rows}
    engine = Engine(bundle)
    measured = {
        key: {**figures(results), "2-person 4 s request (s)": latency(engine, *key)} for key, results in rows.items()
    }
    columns = list(next(iter(measured.values())))
    print("| solver | steps | " + " | ".join(columns) + " |")
    print("|---|---|" + "---|" * len(columns))
    for (solver, steps), values in measured.items():
        cells = [f"{values[c]:.3f}" for c in columns]
        print(f"| {solver} | {steps} | " + " | ".join(cells) + " |")
    noise = spread(full)
    print(
        "\nSeed noise (half the range over the 50-step run's seeds): "
        + ", ".join(f"{k} {v:.3f}" for k, v in noise.items())
    )


if __name__ == "__main__":
    main(Path(sys.argv[1]), Path(sys.argv[2]))
