"""The motion-check kinds worded with verbs the corpus never uses (checked on the generator's texts of
2026-12-21, and on the wider wording of commit 70286ab): how far the text conditioning generalises
beyond the training vocabulary. `python tools/unseen_wording.py BUNDLE [SEEDS]`, from a checkout; keep
these words out of the corpus, or the check stops measuring generalisation."""
import statistics
import sys

from model.motion_goals import KINDS, corpus_median
from service.engine import Engine
from service.schemas import MotionRequest

UNSEEN = {
    "walk": ("a man trudges forward", "someone plods ahead", "a person scurries forward"),
    "run": ("a woman zooms forward on foot", "someone scampers ahead at top speed", "a man hurtles forward"),
    "jump": ("a kid pops up off the floor", "the man vaults straight up", "someone launches upward off the ground"),
    "squat": ("a woman dips down low and comes up", "the man gets low by bending his legs",
              "someone lowers the hips toward the floor and rises"),
    "wave": ("a girl hails a friend with her hand up high", "someone salutes a friend, hand up over the head",
             "a man signals to a friend with a raised hand"),
}
bundle, seeds = sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 5
engine = Engine(bundle, threads=2)
print(f"unseen wordings, {bundle}, {seeds} seeds x 3 prompts, 4 s")
print("| kind | served median (min-max) | corpus median | goal met | per prompt medians |")
print("|---|---|---|---|---|")
for kind in KINDS:
    prompts = UNSEEN[kind.name]
    requests = [MotionRequest(text=p, duration=4.0, seed=s) for p in prompts for s in range(seeds)]
    values = [kind.measure(m.joints[0], engine.fps) for m in engine.generate_many(requests)]
    served, ref = statistics.median(values), corpus_median(kind, engine.fps)
    per = [statistics.median(values[i * seeds:(i + 1) * seeds]) for i in range(len(prompts))]
    print(f"| {kind.name} | {served:.2f} ({min(values):.2f}-{max(values):.2f}) | {ref:.2f} | "
          f"{'yes' if kind.goal(served, ref) else 'no'} | {' / '.join(f'{v:.2f}' for v in per)} |")
