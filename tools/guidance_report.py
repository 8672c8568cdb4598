"""`python -m tools guidance-report`: what explicit guidance buys and costs on a model bundle (torch-free).

Re-measures, on whatever bundle it is given, over seeds and a handful of prompts (some worded unlike
any corpus template):
  targets      per kind of target (a pelvis path every 8 frames, a right-wrist reach, head keyframes,
               the second person's pelvis placed in a 2-person scene): mean and max target error, and
               the naturalness cost against the unguided motion of the same prompts and seeds (foot
               skating ratio and mean joint acceleration, guided / unguided);
  handshake    two people shaking hands with the separation (collision) term on and off, from the text
               alone and with contact targets (the right wrists meet mid-clip), in recursive and
               parallel mode: the closest same-side
               wrists (the contact must survive), the closest pelvises, frames with pelvises closer
               than 0.3 m;
  planned      the contacts planned from the text (model/contacts.py) for touching prompts: how many meet,
               the worst miss, and the pelvis distance kept against the corpus's;
  turns        the turns planned from the text (model/turns.py) for turning prompts: the planned and the
               made turn, how many land within TURN_REACH of the plan, against the same prompts with
               "turns": "none", and the foot skating ratio of both;
  heights      the pelvis heights planned from the text (model/heights.py) for sitting, kneeling, lying
               and crouching prompts: the planned and the made lowest pelvis (share of standing), how many
               come within HEIGHT_REACH of the plan or lower, against the same prompts with "heights":
               "none", and the foot skating ratio of both;
  latency      median time of 1-, 2- and 3-person 4-second requests.
Target positions come from the bundle's own statistics where a height is needed (the corpus's mean
pelvis and head heights), so the paths are plausible for any model trained on the corpus.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from model.contacts import CONTACT_DISTANCE
from model.evaluation.metrics import foot_skating_ratio, root_proximity_fraction
from model.heights import standing_height
from model.skeleton import JOINT_INDEX, heading
from model.turns import TURN_TOLERANCE
from service.engine import Engine
from service.schemas import MotionRequest, clip_frames, resolve

DURATION = 4.0  # seconds, every request but the height prompts
HEIGHT_DURATION = 6.0  # seconds of a height prompt: time to go down and stay there
WALK_SPEED = 1.2  # m/s along the synthesised pelvis paths
PATH_EVERY = 8  # frames between pelvis path targets
TURN_RADIUS = 2.5  # m, the curved path veers left on this circle
HANDSHAKE_REACH = 0.15  # m: same-side wrists closer than this at some frame count as having met
PLANNED_REACH = CONTACT_DISTANCE  # m: a planned contact whose error is under this met
TURN_REACH = float(np.degrees(TURN_TOLERANCE)) + 5.0  # degrees: a made turn this near the planned one met it
HEIGHT_REACH = 0.1  # share of standing: a made lowest pelvis this near the planned one, or lower, met it
LATENCY_REPEATS = 3

PELVIS, HEAD, RIGHT_WRIST = JOINT_INDEX["pelvis"], JOINT_INDEX["head"], JOINT_INDEX["right_wrist"]
WRISTS = (JOINT_INDEX["left_wrist"], RIGHT_WRIST)


def mean_height(engine, joint: int) -> float:
    """The corpus's mean height of a joint, read from the bundle's feature statistics."""
    return float(engine.pipeline.mean[3 * joint + 1])


def target(person: int, joint: int, frame: int, position) -> dict:
    return {"person": person, "joint": joint, "frame": int(frame), "position": [float(v) for v in position]}


# ---------------------------------------------------------------- target kinds
def straight_walk_targets(engine, frames: int) -> list[dict]:
    """The pelvis every PATH_EVERY frames along +Z from the origin at WALK_SPEED."""
    y = mean_height(engine, PELVIS)
    return [target(0, PELVIS, f, (0.0, y, WALK_SPEED * f / engine.fps)) for f in range(0, frames, PATH_EVERY)]


def curved_walk_targets(engine, frames: int) -> list[dict]:
    """The pelvis every PATH_EVERY frames on a left-veering arc (centre at +X) at WALK_SPEED."""
    y = mean_height(engine, PELVIS)
    out = []
    for f in range(0, frames, PATH_EVERY):
        angle = WALK_SPEED * f / engine.fps / TURN_RADIUS
        out.append(target(0, PELVIS, f, (TURN_RADIUS * (1 - np.cos(angle)), y, TURN_RADIUS * np.sin(angle))))
    return out


def reach_targets(engine, frames: int) -> list[dict]:
    """The right wrist (the person's right is -X) forward and up at mid-clip."""
    return [target(0, RIGHT_WRIST, frames // 2, (-0.25, mean_height(engine, PELVIS) + 0.35, 0.45))]


def bow_targets(engine, frames: int) -> list[dict]:
    """Head keyframes of a bow: upright, 35 cm lower and 30 cm forward at mid-clip, upright again."""
    y = mean_height(engine, HEAD)
    keys = ((0, (0.0, y, 0.05)), (frames // 2, (0.0, y - 0.35, 0.35)), (frames - 1, (0.0, y, 0.05)))
    return [target(0, HEAD, f, p) for f, p in keys]


def placement_targets(engine, frames: int) -> list[dict]:
    """The second person's pelvis 1.2 m in front of the first's start, at the start, middle and end."""
    y = mean_height(engine, PELVIS)
    return [target(1, PELVIS, f, (0.0, y, 1.2)) for f in (0, frames // 2, frames - 1)]


@dataclass(frozen=True)
class TargetKind:
    name: str
    persons: int
    prompts: tuple[str, ...]
    make_targets: Callable  # (engine, frames) -> target dicts, all for one person

    def person(self, engine, frames: int) -> int:
        return self.make_targets(engine, frames)[0]["person"]


TARGET_KINDS = (
    TargetKind(
        "pelvis path, straight",
        1,
        ("a person walks forward", "someone strolls toward the camera"),
        straight_walk_targets,
    ),
    TargetKind(
        "pelvis path, curved",
        1,
        ("a person walks and veers to the left", "a man paces back and forth"),
        curved_walk_targets,
    ),
    TargetKind(
        "right wrist reach",
        1,
        ("a person reaches forward with the right hand", "someone picks an apple from a tree"),
        reach_targets,
    ),
    TargetKind("head keyframes (bow)", 1, ("a person bows", "someone bends down to look at the floor"), bow_targets),
    TargetKind(
        "person 2 pelvis placed",
        2,
        ("two people talk to each other", "two friends chat face to face"),
        placement_targets,
    ),
)
HANDSHAKE_PROMPTS = ("two people shake hands", "two colleagues greet each other with a firm handshake")
PLANNED_PROMPTS = (  # two of each kind of touch the corpus holds, most worded unlike its templates
    *HANDSHAKE_PROMPTS,
    "two friends give each other a high five",
    "two friends slap hands up high",
    "the two celebrate with a high five",
    "two people hug",
    "two people embrace",
    "a man shoves his friend away",
    "one person pushes the other backwards",
    "one person hands an object to the other",
    "a woman passes a cup to her friend",
)
TURN_PROMPTS = (  # worded unlike the corpus's templates: sides, half turns, whole turns, turns on a walk
    "a man makes a quarter turn to his right",
    "the girl turns toward her left",
    "somebody turns all the way around",
    "she pivots to face the other way",
    "a kid twirls around twice",
    "he walks ahead and veers to the left",
)
HEIGHT_PROMPTS = (  # worded unlike the corpus's templates: down to the floor, to a seat, a knee, a crouch
    "a woman settles down to sit on the ground",
    "an old man lowers himself onto a chair",
    "the man gets down on one knee",
    "someone stretches out flat on the floor",
    "a person sneaks forward keeping low",
)


# ---------------------------------------------------------------- measures
def mean_acceleration(joints: np.ndarray, fps: float) -> float:
    """Mean over frames and joints of the second-difference acceleration magnitude (m/s^2)."""
    second = joints[2:] - 2 * joints[1:-1] + joints[:-2]
    return float(np.linalg.norm(second, axis=-1).mean() * fps**2)


def generate(engine, text: str, persons: int, seed: int, steps: int | None, targets=(), mode: str = "recursive"):
    """One motion with these targets only: no contacts planned from the text, so that "none" is the model
    alone."""
    return engine.generate(
        resolve(
            MotionRequest(
                text=text,
                persons=persons,
                duration=DURATION,
                seed=seed,
                steps=steps,
                targets=list(targets),
                mode=mode,
                contacts="none",
            ),
            engine,
        )
    )


def measure_kind(engine, kind: TargetKind, seeds: int, steps: int | None) -> dict:
    """Target errors and guided / unguided naturalness of one target kind over its prompts and seeds."""
    frames = clip_frames(DURATION, engine.fps)
    targets = kind.make_targets(engine, frames)
    person = kind.person(engine, frames)
    errors, guided, free = [], [], []
    for prompt in kind.prompts:
        for seed in range(seeds):
            motion = generate(engine, prompt, kind.persons, seed, steps, targets)
            errors += [t["error"] for t in motion.targets]
            guided.append(motion.joints[person])
            free.append(generate(engine, prompt, kind.persons, seed, steps).joints[person])
    skating = foot_skating_ratio(guided, engine.fps), foot_skating_ratio(free, engine.fps)
    accel = (
        np.mean([mean_acceleration(j, engine.fps) for j in guided]),
        np.mean([mean_acceleration(j, engine.fps) for j in free]),
    )
    return {
        "kind": kind.name,
        "targets": len(targets),
        "clips": len(guided),
        "mean_error": float(np.mean(errors)),
        "max_error": float(np.max(errors)),
        "skating_guided": skating[0],
        "skating_free": skating[1],
        "accel_guided": float(accel[0]),
        "accel_free": float(accel[1]),
    }


def hands_apart(a: np.ndarray, b: np.ndarray) -> float:
    """Over a clip, the closest the two persons' same-side wrists come (right to right or left to left:
    the corpus shakes either hand)."""
    return float(min(np.linalg.norm(a[:, w] - b[:, w], axis=-1).min() for w in WRISTS))


def handshake_contacts(frames: int) -> list[dict]:
    """Person 1's right wrist meets person 0's over the middle fifth of the clip, every 5 frames."""
    return [
        {"person": 1, "joint": RIGHT_WRIST, "frame": f, "contact": {"person": 0, "joint": RIGHT_WRIST}}
        for f in range(2 * frames // 5, 3 * frames // 5 + 1, 5)
    ]


HANDSHAKE_SETTINGS = (  # (contact targets, separation, mode)
    ("none", "on", "recursive"),
    ("none", "off", "recursive"),
    ("targets", "on", "recursive"),
    ("targets", "off", "recursive"),
    ("none", "on", "parallel"),
    ("targets", "on", "parallel"),
)


def measure_handshake(engines: dict, seeds: int, steps: int | None) -> list[dict]:
    """Per prompt and HANDSHAKE_SETTINGS (contact targets none: the model alone, or handshake_contacts):
    the closest same-side wrists and pelvises over each clip."""
    rows = []
    for prompt in HANDSHAKE_PROMPTS:
        for contact, separation, mode in HANDSHAKE_SETTINGS:
            engine = engines[separation]
            targets = handshake_contacts(clip_frames(DURATION, engine.fps)) if contact == "targets" else ()
            wrist, pelvis, scenes = [], [], []
            for seed in range(seeds):
                a, b = generate(engine, prompt, 2, seed, steps, targets, mode).joints
                wrist.append(hands_apart(a, b))
                pelvis.append(np.linalg.norm(a[:, PELVIS] - b[:, PELVIS], axis=-1).min())
                scenes.append([a, b])
            rows.append(
                {
                    "prompt": prompt,
                    "contact": contact,
                    "separation": separation,
                    "mode": mode,
                    "clips": seeds,
                    "wrist_min_mean": float(np.mean(wrist)),
                    "wrist_min_max": float(np.max(wrist)),
                    "met": float(np.mean(np.array(wrist) < HANDSHAKE_REACH)),
                    "pelvis_min_mean": float(np.mean(pelvis)),
                    "pelvis_close_frames": root_proximity_fraction(scenes),
                }
            )
    return rows


def measure_planned(engine, seeds: int, steps: int | None) -> list[dict]:
    """Per PLANNED_PROMPTS, 2 persons, contacts planned as served: the planned contacts over the seeds,
    how many came within PLANNED_REACH of their planned point, the worst error, and the median pelvis
    distance at the contacts between the persons against the corpus's."""
    rows = []
    for prompt in PLANNED_PROMPTS:
        contacts = []
        for seed in range(seeds):
            request = MotionRequest(text=prompt, persons=2, duration=DURATION, seed=seed, steps=steps)
            contacts += engine.generate(resolve(request, engine)).contacts
        errors = [c["error"] for c in contacts]
        between = [c for c in contacts if c["planned_pelvis_distance"] is not None]  # not a clap's own hands
        rows.append(
            {
                "prompt": prompt,
                "clips": seeds,
                "contacts": len(contacts),
                "met": sum(e < PLANNED_REACH for e in errors),
                "worst": max(errors, default=float("nan")),
                "pelvis": median_of(between, "pelvis_distance"),
                "planned_pelvis": median_of(between, "planned_pelvis_distance"),
            }
        )
    return rows


def measure_turns(engine, seeds: int, steps: int | None) -> list[dict]:
    """Per TURN_PROMPTS, 1 person, turns planned as served and with "turns": "none": the planned turn
    (degrees, the first clip's), the median made turn of each, how many planned clips came within
    TURN_REACH of their plan, and the foot skating ratio of each."""
    rows = []
    for prompt in TURN_PROMPTS:
        made = {}
        for turns in ("auto", "none"):
            requests = [
                resolve(MotionRequest(text=prompt, duration=DURATION, seed=seed, steps=steps, turns=turns), engine)
                for seed in range(seeds)
            ]
            made[turns] = engine.generate_many(requests)
        planned = [m.turns[0] for m in made["auto"] if m.turns]
        free = [float(np.degrees(np.diff(heading(m.joints[0])[[0, -1]]))[0]) for m in made["none"]]
        rows.append(
            {
                "prompt": prompt,
                "clips": seeds,
                "planned": planned[0]["planned_degrees"] if planned else float("nan"),
                "made": median_of(planned, "degrees"),
                "met": sum(abs(t["degrees"] - t["planned_degrees"]) <= TURN_REACH for t in planned),
                "made_none": float(np.median(free)),
                "skating": foot_skating_ratio([m.joints[0] for m in made["auto"]], engine.fps),
                "skating_none": foot_skating_ratio([m.joints[0] for m in made["none"]], engine.fps),
            }
        )
    return rows


def measure_heights(engine, seeds: int, steps: int | None) -> list[dict]:
    """Per HEIGHT_PROMPTS, 1 person, heights planned as served and with "heights": "none": the planned
    lowest pelvis (share of standing, the first clip's), the median made lowest of each, how many planned
    clips came within HEIGHT_REACH of their plan or lower, and the foot skating ratio of each."""
    rows = []
    for prompt in HEIGHT_PROMPTS:
        made = {}
        for heights in ("auto", "none"):
            requests = [
                resolve(
                    MotionRequest(text=prompt, duration=HEIGHT_DURATION, seed=seed, steps=steps, heights=heights),
                    engine,
                )
                for seed in range(seeds)
            ]
            made[heights] = engine.generate_many(requests)
        planned = [m.heights[0] for m in made["auto"] if m.heights]
        free = [float(m.joints[0][:, PELVIS, 1].min() / standing_height(m.joints[0])) for m in made["none"]]
        rows.append(
            {
                "prompt": prompt,
                "clips": seeds,
                "planned": planned[0]["planned_lowest"] if planned else float("nan"),
                "made": median_of(planned, "lowest"),
                "met": sum(h["lowest"] <= h["planned_lowest"] + HEIGHT_REACH for h in planned),
                "made_none": float(np.median(free)),
                "skating": foot_skating_ratio([m.joints[0] for m in made["auto"]], engine.fps),
                "skating_none": foot_skating_ratio([m.joints[0] for m in made["none"]], engine.fps),
            }
        )
    return rows


def median_of(contacts: list[dict], key: str) -> float:
    return float(np.median([c[key] for c in contacts])) if contacts else float("nan")


def measure_latency(engine, steps: int | None, repeats: int) -> list[dict]:
    rows = []
    for persons in (1, 2, 3):
        times = []
        for seed in range(repeats):
            start = time.perf_counter()
            generate(engine, "people walk around together", persons, seed, steps)
            times.append(time.perf_counter() - start)
        rows.append({"persons": persons, "median_s": float(np.median(times)), "repeats": repeats})
    return rows


# ---------------------------------------------------------------- the report
def format_report(results: dict) -> str:
    lines = [
        f"guidance report: {results['bundle']} ({results['content_sha256'][:12]}), {results['seeds']} seeds, "
        f"{results['steps']} steps, {DURATION:g} s clips at {results['fps']} fps",
        "",
        "targets (error in m; skating ratio and mean joint acceleration m/s^2: guided / unguided = ratio)",
        f"{'kind':<26}{'targets':>8}{'clips':>6}{'mean err':>10}{'max err':>9}{'skating':>26}{'acceleration':>26}",
    ]
    for r in results["targets"]:
        guided, free = r["skating_guided"], r["skating_free"]
        skating = f"{guided:.3f} / {free:.3f} = {ratio(guided, free)}"
        accel = f"{r['accel_guided']:.2f} / {r['accel_free']:.2f} = {ratio(r['accel_guided'], r['accel_free'])}"
        lines.append(
            f"{r['kind']:<26}{r['targets']:>8}{r['clips']:>6}{r['mean_error']:>10.4f}{r['max_error']:>9.4f}"
            f"{skating:>26}{accel:>26}"
        )
    lines += [
        "",
        f"handshake (2 persons; distances in m; met = clips whose same-side wrists come within {HANDSHAKE_REACH:g} m)",
        f"{'prompt':<56}{'contact':>8}{'separation':>11}{'mode':>10}{'wrist min':>10}{'worst':>7}{'met':>6}"
        f"{'pelvis min':>11}{'< 0.3 m':>9}",
    ]
    for r in results["handshake"]:
        lines.append(
            f"{r['prompt']:<56}{r['contact']:>8}{r['separation']:>11}{r['mode']:>10}"
            f"{r['wrist_min_mean']:>10.3f}"
            f"{r['wrist_min_max']:>7.3f}"
            f"{r['met']:>6.2f}{r['pelvis_min_mean']:>11.3f}{r['pelvis_close_frames']:>9.3f}"
        )
    lines += [
        "",
        f"planned contacts (2 persons, as served; met = error under {PLANNED_REACH:g} m; pelvis distance at the "
        "contacts, median, m)",
        f"{'prompt':<56}{'clips':>6}{'contacts':>9}{'met':>5}{'worst':>7}{'pelvis':>8}{'corpus':>8}",
    ]
    lines += [
        f"{r['prompt']:<56}{r['clips']:>6}{r['contacts']:>9}{r['met']:>5}{r['worst']:>7.3f}{r['pelvis']:>8.2f}"
        f"{r['planned_pelvis']:>8.2f}"
        for r in results["planned"]
    ]
    lines += [
        "",
        f"planned turns (1 person, as served and with turns none; degrees, positive to the left; met = within "
        f"{TURN_REACH:g} of the plan; foot skating ratio)",
        f"{'prompt':<56}{'clips':>6}{'planned':>9}{'made':>8}{'met':>5}{'none':>8}{'skating':>9}{'none':>7}",
    ]
    lines += [
        f"{r['prompt']:<56}{r['clips']:>6}{r['planned']:>9.1f}{r['made']:>8.1f}{r['met']:>5}{r['made_none']:>8.1f}"
        f"{r['skating']:>9.3f}{r['skating_none']:>7.3f}"
        for r in results["turns"]
    ]
    lines += [
        "",
        f"planned heights (1 person, {HEIGHT_DURATION:g} s, as served and with heights none; the lowest pelvis, "
        f"share of standing; met = within {HEIGHT_REACH:g} of the plan or lower; foot skating ratio)",
        f"{'prompt':<56}{'clips':>6}{'planned':>9}{'made':>8}{'met':>5}{'none':>8}{'skating':>9}{'none':>7}",
    ]
    lines += [
        f"{r['prompt']:<56}{r['clips']:>6}{r['planned']:>9.2f}{r['made']:>8.2f}{r['met']:>5}{r['made_none']:>8.2f}"
        f"{r['skating']:>9.3f}{r['skating_none']:>7.3f}"
        for r in results["heights"]
    ]
    lines += ["", f"latency ({DURATION:g} s requests, median of {results['latency'][0]['repeats']})"]
    lines += [
        f"  {r['persons']} person{'s' if r['persons'] > 1 else ' '}  {r['median_s']:.2f} s" for r in results["latency"]
    ]
    lines.append(f"\nmeasured in {results['elapsed_s']:.0f} s")
    return "\n".join(lines)


def ratio(guided: float, free: float) -> str:
    return f"{guided / free:.2f}" if free > 0 else "n/a"


def guidance_report(
    bundle_dir,
    seeds: int = 4,
    steps: int | None = None,
    latency_repeats: int = LATENCY_REPEATS,
    threads: int = 2,
    print_fn=print,
) -> dict:
    """Measure the engine of `bundle_dir` (separation on, its default, and off for the handshake block),
    print the report and return its figures."""
    start = time.perf_counter()
    engine = Engine(bundle_dir, threads=threads)
    without_separation = Engine(bundle_dir, threads=threads, separation=False)
    results = {
        "bundle": str(bundle_dir),
        "content_sha256": engine.manifest.content_sha256,
        "seeds": seeds,
        "steps": steps or engine.default_steps,
        "fps": engine.fps,
        "targets": [measure_kind(engine, kind, seeds, steps) for kind in TARGET_KINDS],
        "handshake": measure_handshake({"on": engine, "off": without_separation}, seeds, steps),
        "planned": measure_planned(engine, seeds, steps),
        "turns": measure_turns(engine, seeds, steps),
        "heights": measure_heights(engine, seeds, steps),
        "latency": measure_latency(engine, steps, latency_repeats),
    }
    results["elapsed_s"] = time.perf_counter() - start
    print_fn(format_report(results))
    return results
