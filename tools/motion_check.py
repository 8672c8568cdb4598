"""`python -m tools motion-check`: a bundle's motion against the motion goals (model/evaluation/motion_goals.py),
through the service's own engine (what is measured is what is served), and the semantic probes
(model/evaluation/probes.py): the proxy that answers in minutes.
"""

from __future__ import annotations

from model.evaluation.metrics import foot_skating_ratio, stance_onsets_per_second
from model.evaluation.motion_goals import (
    DURATION,
    KINDS,
    UNSEEN_KINDS,
    corpus_median,
    format_rows,
    kind_row,
    probe_rates,
)
from model.evaluation.probes import PROBES, format_probe_table, run_probes
from service.engine import Engine
from service.schemas import MotionRequest, resolve

PROBE_DURATION = 6.0  # the evaluation's probe length
FOOT_KINDS = ("walk", "run")  # kinds whose feet are measured too (foot skating, stance onsets)
FOOT_GOALS = "goals: skating <= 0.05, a run no more than a walk; a walk 1.5-2.3 onsets/s"


def motion_check(
    bundle,
    seeds: int = 3,
    guidance_scales: tuple[float | None, ...] = (None,),
    steps: int | None = None,
    probes: bool = True,
    threads: int = 2,
    unseen_wording: bool = False,
    print_fn=print,
) -> dict:
    """The kinds' table (and the probes' pass rates) for `bundle`; returns the rows and prints them.
    unseen_wording: the kinds worded as model.evaluation.motion_goals.UNSEEN_WORDING instead."""
    engine = Engine(bundle, threads=threads)
    kinds = UNSEEN_KINDS if unseen_wording else KINDS
    rows, feet = [], {}
    for kind in kinds:
        reference = corpus_median(kind, engine.fps)
        for scale in guidance_scales:
            requests = [
                resolve(
                    MotionRequest(
                        text=prompt,
                        persons=kind.persons,
                        duration=kind.duration,
                        seed=seed,
                        guidance=scale,
                        steps=steps,
                    ),
                    engine,
                )
                for prompt in kind.prompts
                for seed in range(seeds)
            ]
            motions = engine.generate_many(requests)
            values = [kind.measure(kind.measured(motion.joints), engine.fps) for motion in motions]
            if kind.name in FOOT_KINDS and kind.name not in feet:
                feet[kind.name] = foot_figures([motion.joints[0] for motion in motions], engine.fps)
            rows.append(kind_row(kind, values, reference, engine.default_guidance if scale is None else scale))
    result = {"bundle": str(bundle), "seeds": seeds, "rows": rows, "feet": feet}
    if probes:
        keys = [(probe.prompt, probe.persons, seed) for probe in PROBES for seed in range(seeds)]
        motions = engine.generate_many(
            [
                resolve(
                    MotionRequest(text=prompt, persons=persons, duration=PROBE_DURATION, seed=seed, steps=steps), engine
                )
                for prompt, persons, seed in keys
            ]
        )
        drawn = {key: motion.joints for key, motion in zip(keys, motions)}
        result["probes"] = run_probes(lambda prompt, persons, seed: drawn[prompt, persons, seed], range(seeds))
    print_fn(format_motion_check(result))
    return result


def foot_figures(clips: list, fps: int) -> dict:
    """Foot skating ratio of the clips (pooled) and their mean stance onsets a second (model.evaluation.metrics)."""
    return {
        "foot_skating": foot_skating_ratio(clips, fps),
        "stance_onsets_per_second": sum(stance_onsets_per_second(c, fps) for c in clips) / len(clips),
    }


def format_motion_check(result: dict) -> str:
    lines = [
        f"motion check of {result['bundle']}: {result['seeds']} seeds x 3 prompts per kind, {DURATION:g} s clips "
        f"(longer where a kind needs it)",
        format_rows(result["rows"]),
    ]
    if result.get("feet"):
        figures = "; ".join(
            f"{name} skating {f['foot_skating']:.3f}, {f['stance_onsets_per_second']:.2f} onsets/s"
            for name, f in result["feet"].items()
        )
        lines.append(f"feet (first guidance scale): {figures} ({FOOT_GOALS})")
    if "probes" in result:
        lines += [
            "",
            format_probe_table(result["probes"]),
            f"probes pass: {probe_rates(result['probes'])} (goal >= 80 % each)",
        ]
    return "\n".join(lines)
