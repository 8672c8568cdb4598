"""Motion goals: does a motion do what the text says, at human speed? The kinds of the motion check
(`python -m tools motion-check`, and part of the evaluation), their prompts, measures and goals.

For each kind of motion (walk, run, jump, squat, wave) it generates, from prompts worded unlike the
corpus templates, over seeds and one or more guidance scales, and measures one quantity per clip:
  walk, run   net speed: the pelvis's horizontal displacement from the first to the last frame over
              the clip's duration (m/s); goal: the median within 20 % of the corpus's median
  jump        pelvis rise: highest pelvis height above the clip's median pelvis height (m); goal >= 0.12
  squat       pelvis drop: the clip's 90th-percentile pelvis height minus its lowest (m); goal >= 0.25
  wave        frames with a wrist above the head (fraction); goal: above the head on some frame
The same quantities are measured on fresh corpus clips of the kind (the procedural generator the model
trains on), for reference.
"""
from __future__ import annotations

import functools
import statistics
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from model.probes import pass_count
from model.skeleton import JOINT_INDEX

DURATION = 4.0  # seconds, every clip
CORPUS_CLIPS = 12  # per kind
PELVIS, HEAD = JOINT_INDEX["pelvis"], JOINT_INDEX["head"]
WRISTS = (JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"])


def net_speed(joints: np.ndarray, fps: int) -> float:
    travel = joints[-1, PELVIS, [0, 2]] - joints[0, PELVIS, [0, 2]]
    return float(np.linalg.norm(travel) * fps / (len(joints) - 1))


def pelvis_rise(joints: np.ndarray, fps: int) -> float:
    height = joints[:, PELVIS, 1]
    return float(height.max() - np.median(height))


def pelvis_drop(joints: np.ndarray, fps: int) -> float:
    height = joints[:, PELVIS, 1]
    return float(np.percentile(height, 90) - height.min())


def wrist_over_head(joints: np.ndarray, fps: int) -> float:
    return float((joints[:, WRISTS, 1].max(axis=1) > joints[:, HEAD, 1]).mean())


@dataclass(frozen=True)
class Kind:
    name: str
    corpus_kind: str
    prompts: tuple[str, ...]
    quantity: str
    measure: Callable[[np.ndarray, int], float]
    goal: Callable[[float, float], bool]  # (served median, corpus median) -> met
    goal_text: str


def within(fraction: float):
    return lambda served, corpus: abs(served - corpus) <= fraction * corpus


KINDS = (
    Kind("walk", "walk", ("a person walks forward", "someone strolls straight ahead at an easy pace",
                          "a man heads forward on foot"),
         "net speed (m/s)", net_speed, within(0.2), "within 20 % of the corpus median"),
    Kind("run", "run", ("a person runs forward", "a woman sprints ahead as fast as she can",
                        "somebody dashes forward"),
         "net speed (m/s)", net_speed, within(0.2), "within 20 % of the corpus median"),
    Kind("jump", "jump", ("a person jumps", "the kid hops up in the air", "someone leaps up on the spot"),
         "pelvis rise (m)", pelvis_rise, lambda served, corpus: served >= 0.12, ">= 0.12 m"),
    Kind("squat", "squat", ("a person squats down", "someone bends their knees and lowers into a squat",
                            "the man crouches down low"),
         "pelvis drop (m)", pelvis_drop, lambda served, corpus: served >= 0.25, ">= 0.25 m"),
    Kind("wave", "wave", ("a person waves with the right hand", "someone waves hello over their head",
                          "a girl greets a friend with a wave"),
         "wrist above head (frames)", wrist_over_head, lambda served, corpus: served > 0, "above the head"),
)

# The kinds worded with verbs the corpus never uses (checked on the generator's texts of 2026-12-21, and
# on the wider wording of commit 70286ab): how far the text conditioning generalises beyond the training
# vocabulary. Keep these words out of the corpus, or the check stops measuring generalisation.
UNSEEN_WORDING = {
    "walk": ("a man trudges forward", "someone plods ahead", "a person scurries forward"),
    "run": ("a woman zooms forward on foot", "someone scampers ahead at top speed", "a man hurtles forward"),
    "jump": ("a kid pops up off the floor", "the man vaults straight up", "someone launches upward off the ground"),
    "squat": ("a woman dips down low and comes up", "the man gets low by bending his legs",
              "someone lowers the hips toward the floor and rises"),
    "wave": ("a girl hails a friend with her hand up high", "someone salutes a friend, hand up over the head",
             "a man signals to a friend with a raised hand"),
}
UNSEEN_KINDS = tuple(replace(kind, prompts=UNSEEN_WORDING[kind.name]) for kind in KINDS)


def corpus_median(kind: Kind, fps: int, clips: int = CORPUS_CLIPS) -> float:
    """The kind's quantity on fresh clips of the corpus generator (numpy only), their median; a kind
    worded otherwise (UNSEEN_KINDS) shares its reference, so it is drawn once."""
    return _generator_median(kind.corpus_kind, kind.measure, fps, clips)


@functools.cache
def _generator_median(corpus_kind: str, measure: Callable[[np.ndarray, int], float], fps: int, clips: int) -> float:
    from model.preview import scene_from_generator

    return statistics.median(measure(scene_from_generator(corpus_kind, seed, fps).joints[0], fps)
                             for seed in range(clips))


def kind_row(kind: Kind, values: list[float], reference: float, guidance: float) -> dict:
    served = statistics.median(values)
    return {"kind": kind.name, "quantity": kind.quantity, "guidance": guidance, "served_median": served,
            "served_min": min(values), "served_max": max(values), "corpus_median": reference,
            "goal": kind.goal_text, "met": kind.goal(served, reference)}


def format_rows(rows: list[dict]) -> str:
    lines = ["| kind | quantity | guidance | served median (min-max) | corpus median | goal | met |",
             "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['kind']} | {r['quantity']} | {r['guidance']:g} | {r['served_median']:.2f} "
                     f"({r['served_min']:.2f}-{r['served_max']:.2f}) | {r['corpus_median']:.2f} | {r['goal']} | "
                     f"{'yes' if r['met'] else 'no'} |")
    return "\n".join(lines)


def probe_rates(rows: list[dict]) -> str:
    """The pass rates of run_probes' rows, single-person and multi-person probes apart."""
    rates = []
    for label, single in (("single-person", True), ("multi-person", False)):
        group = [r for r in rows if (r["persons"] == 1) == single]
        passes, trials = pass_count(group)
        rates.append(f"{label} {passes / max(1, trials):.1%}")
    return ", ".join(rates)
