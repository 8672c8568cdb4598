"""`python -m tools motion-check`: a bundle's motion against the motion goals (model/motion_goals.py),
through the service's own engine (what is measured is what is served), and the semantic probes
(model/probes.py): the proxy that answers in minutes.
"""
from __future__ import annotations

from model.motion_goals import DURATION, KINDS, UNSEEN_KINDS, corpus_median, format_rows, kind_row, probe_rates
from model.probes import PROBES, format_probe_table, run_probes
from service.engine import Engine
from service.schemas import MotionRequest

PROBE_DURATION = 6.0  # the evaluation's probe length


def motion_check(bundle, seeds: int = 3, guidance_scales: tuple[float | None, ...] = (None,),
                 steps: int | None = None, probes: bool = True, threads: int = 2, unseen_wording: bool = False,
                 print_fn=print) -> dict:
    """The kinds' table (and the probes' pass rates) for `bundle`; returns the rows and prints them.
    unseen_wording: the kinds worded as model.motion_goals.UNSEEN_WORDING instead."""
    engine = Engine(bundle, threads=threads)
    kinds = UNSEEN_KINDS if unseen_wording else KINDS
    rows = []
    for kind in kinds:
        reference = corpus_median(kind, engine.fps)
        for scale in guidance_scales:
            requests = [MotionRequest(text=prompt, duration=DURATION, seed=seed, guidance=scale, steps=steps)
                        for prompt in kind.prompts for seed in range(seeds)]
            values = [kind.measure(motion.joints[0], engine.fps) for motion in engine.generate_many(requests)]
            rows.append(kind_row(kind, values, reference, engine.default_guidance if scale is None else scale))
    result = {"bundle": str(bundle), "seeds": seeds, "rows": rows}
    if probes:
        keys = [(probe.prompt, probe.persons, seed) for probe in PROBES for seed in range(seeds)]
        motions = engine.generate_many([MotionRequest(text=prompt, persons=persons, duration=PROBE_DURATION,
                                                      seed=seed, steps=steps) for prompt, persons, seed in keys])
        drawn = {key: motion.joints for key, motion in zip(keys, motions)}
        result["probes"] = run_probes(lambda prompt, persons, seed: drawn[prompt, persons, seed], range(seeds))
    print_fn(format_motion_check(result))
    return result


def format_motion_check(result: dict) -> str:
    lines = [f"motion check of {result['bundle']}: {result['seeds']} seeds x 3 prompts per kind, {DURATION:g} s clips",
             format_rows(result["rows"])]
    if "probes" in result:
        lines += ["", format_probe_table(result["probes"]),
                  f"probes pass: {probe_rates(result['probes'])} (goal >= 80 % each)"]
    return "\n".join(lines)
