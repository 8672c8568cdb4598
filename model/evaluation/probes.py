"""Semantic probes: prompts worded as a user would, each with a property of the generated joints that
a motion true to the prompt must have ("walks forward" -> the pelvis moves forward more than a metre).

The prompts are our own, not the corpus templates, so a model passes only by generalising its text
conditioning. A check reads the joints of every person (list of (T, 22, 3), metres, MODEL_FPS) in the
canonical frame (person 1 starts at the origin facing +Z, their left is +X; floor at y = 0) and returns
(passed, value): the pass/fail verdict and the principal measured quantity. A probe with several
conditions passes only when all hold; the value is the one named first in `expects`.
numpy only.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from model.features import MODEL_FPS
from model.skeleton import JOINT_INDEX, facing_direction, heading

PELVIS, HEAD, NECK, CHEST = (JOINT_INDEX[n] for n in ("pelvis", "head", "neck", "spine3"))
WRISTS = (JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"])
SHOULDERS = (JOINT_INDEX["left_shoulder"], JOINT_INDEX["right_shoulder"])
ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])
TOES = (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])
LEFT, RIGHT = 0, 1
UP = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class Probe:
    name: str
    prompt: str
    persons: int
    expects: str  # the checked property, in words
    check: Callable[[list[np.ndarray]], tuple[bool, float]]


# ---------------------------------------------------------------- measurements of one person
def travel(joints) -> np.ndarray:
    """Pelvis displacement (3,) from the first to the last frame."""
    return joints[-1, PELVIS] - joints[0, PELVIS]


def path_length(joints) -> float:
    """Length (m) of the pelvis's horizontal path."""
    return float(np.linalg.norm(np.diff(joints[:, PELVIS, [0, 2]], axis=0), axis=-1).sum())


def top_speed(joints, seconds: float = 1.0, fps: float = MODEL_FPS) -> float:
    """Fastest horizontal pelvis speed (m/s) sustained over `seconds`: the largest xz displacement
    over any window of that length, over its duration (a clip may start or end standing)."""
    window = min(int(round(seconds * fps)), len(joints) - 1)
    xz = joints[:, PELVIS, [0, 2]]
    return float(np.linalg.norm(xz[window:] - xz[:-window], axis=-1).max() * fps / window)


def turned(joints) -> float:
    """Net turn (degrees) from the first to the last frame, positive to the left."""
    yaw = heading(joints)
    return float(np.degrees(yaw[-1] - yaw[0]))


def final_facing_change(joints) -> float:
    """Angle (degrees, 0..180) between the first and the last frame's facing."""
    first, last = facing_direction(joints[[0, -1]])
    return float(np.degrees(np.arccos(np.clip(first @ last, -1.0, 1.0))))


def pelvis_drop(joints) -> np.ndarray:
    """(T,) how far the pelvis is below its first-frame height."""
    return joints[0, PELVIS, 1] - joints[:, PELVIS, 1]


def body_frame(joints, point) -> np.ndarray:
    """(T, 3) coordinates [left, up, forward] of world points (T, 3) relative to the chest, in the axes
    of each frame's facing."""
    forward = facing_direction(joints)
    left = np.cross(UP, forward)
    offset = point - joints[:, CHEST]
    return np.stack([np.sum(offset * left, -1), offset[:, 1], np.sum(offset * forward, -1)], -1)


def wrist_over_head(joints, side: int) -> np.ndarray:
    """(T,) bool: that wrist is above the head joint."""
    return joints[:, WRISTS[side], 1] > joints[:, HEAD, 1]


def wrist_over_shoulder(joints, side: int) -> np.ndarray:
    return joints[:, WRISTS[side], 1] > joints[:, SHOULDERS[side], 1]


def airborne(joints, clearance: float = 0.08) -> np.ndarray:
    """(T,) bool: both toe joints higher than `clearance` above the floor (standing: about 0.03 m)."""
    return np.all(joints[:, TOES, 1] > clearance, axis=1)


def count_meetings(distance, near: float, far: float) -> int:
    """How many times a distance track (T,) comes under `near` after having been over `far` (the
    first approach counts too), e.g. the claps of two hands."""
    meetings, apart = 0, True
    for d in distance:
        if apart and d < near:
            meetings, apart = meetings + 1, False
        elif d > far:
            apart = True
    return meetings


def joint_distance(a, b) -> np.ndarray:
    """(T,) distance between two (T, 3) joint tracks."""
    return np.linalg.norm(a - b, axis=-1)


# ---------------------------------------------------------------- single-person checks
def moves_forward(min_metres):
    def check(persons):
        dz = float(travel(persons[0])[2])
        return dz > min_metres, dz

    return check


def moves_backward(min_metres, max_turn=60.0):
    def check(persons):
        dz = float(travel(persons[0])[2])
        return dz < -min_metres and final_facing_change(persons[0]) < max_turn, dz

    return check


def steps_left(min_metres, max_turn=45.0):
    def check(persons):
        dx = float(travel(persons[0])[0])
        return dx > min_metres and final_facing_change(persons[0]) < max_turn, dx

    return check


def veers(direction, min_degrees, min_metres=1.0):
    """Turns to the left (+1) or right (-1) by more than min_degrees while travelling."""

    def check(persons):
        turn = turned(persons[0]) * direction
        moved = np.linalg.norm(travel(persons[0])[[0, 2]])
        return turn > min_degrees and moved > min_metres, turn

    return check


def circles(min_degrees, min_path=2.0):
    def check(persons):
        turn = abs(turned(persons[0]))
        return turn > min_degrees and path_length(persons[0]) > min_path, turn

    return check


def faster_than(min_speed):
    def check(persons):
        speed = top_speed(persons[0])
        return speed > min_speed, speed

    return check


def jumps(min_rise, min_forward=None):
    def check(persons):
        joints = persons[0]
        up = airborne(joints)
        rise = float(np.max(-pelvis_drop(joints)[up])) if up.any() else 0.0
        ok = rise > min_rise
        if min_forward is not None:
            ok = ok and travel(joints)[2] > min_forward
        return ok, rise

    return check


def squats(min_drop):
    def check(persons):
        drop = float(pelvis_drop(persons[0]).max())
        return drop > min_drop and not airborne(persons[0]).any(), drop

    return check


def waves(side, min_sway=0.1):
    """The `side` wrist goes over the head and sways sideways while over the shoulder; the other
    wrist stays under its shoulder."""

    def check(persons):
        joints = persons[0]
        raised = wrist_over_shoulder(joints, side)
        lateral = body_frame(joints, joints[:, WRISTS[side]])[raised, 0]
        sway = float(np.ptp(lateral)) if raised.any() else 0.0
        other_down = not wrist_over_shoulder(joints, 1 - side).any()
        return sway > min_sway and wrist_over_head(joints, side).any() and other_down, sway

    return check


def raises_both(min_seconds):
    def check(persons):
        both = wrist_over_head(persons[0], LEFT) & wrist_over_head(persons[0], RIGHT)
        seconds = float(both.sum()) / MODEL_FPS
        return seconds > min_seconds, seconds

    return check


def claps(min_claps):
    def check(persons):
        joints = persons[0]
        distance = joint_distance(joints[:, WRISTS[LEFT]], joints[:, WRISTS[RIGHT]])
        count = count_meetings(distance, near=0.1, far=0.2)
        return count >= min_claps, float(count)

    return check


def kicks(side, min_height, max_other=0.25):
    def check(persons):
        joints = persons[0]
        height = float(joints[:, ANKLES[side], 1].max())
        return height > min_height and joints[:, ANKLES[1 - side], 1].max() < max_other, height

    return check


def punches(min_reach, guard=0.3, max_travel=0.5):
    """One wrist shoots far in front of the chest at about shoulder height (0.08..0.35 m above the chest
    joint) while the other stays back (a jump or raising both arms swings both forward), standing."""

    def check(persons):
        joints = persons[0]
        left, right = (body_frame(joints, joints[:, w]) for w in WRISTS)
        reach = 0.0
        for hand, other in ((left, right), (right, left)):
            punching = (hand[:, 1] > 0.08) & (hand[:, 1] < 0.35) & (other[:, 2] < guard)
            if punching.any():
                reach = max(reach, float(hand[punching, 2].max()))
        standing = np.linalg.norm(travel(joints)[[0, 2]]) < max_travel
        return reach > min_reach and standing, reach

    return check


def forward_lean(joints) -> np.ndarray:
    """(T,) angle (degrees) of the pelvis-to-neck line from the vertical, positive leaning forward."""
    trunk = body_frame(joints, joints[:, NECK]) - body_frame(joints, joints[:, PELVIS])
    return np.degrees(np.arctan2(trunk[:, 2], trunk[:, 1]))


def longest_run(flags) -> int:
    """Length of the longest run of True in a (T,) bool track."""
    best = current = 0
    for flag in flags:
        current = current + 1 if flag else 0
        best = max(best, current)
    return best


def bows(min_degrees, min_seconds=0.5, max_pelvis_drop=0.12):
    """The trunk leans forward for a while with the hips up and the feet down (a squat or crouch
    lowers the hips; a jump's lean is brief and leaves the floor). The value is the deepest lean."""

    def check(persons):
        joints = persons[0]
        lean = forward_lean(joints)
        upright_legs = (pelvis_drop(joints) < max_pelvis_drop) & ~airborne(joints)
        bowing = longest_run((lean > min_degrees) & upright_legs) / MODEL_FPS
        deepest = float(lean[upright_legs].max()) if upright_legs.any() else 0.0
        return bowing > min_seconds, deepest

    return check


def turns_around(min_degrees):
    def check(persons):
        change = final_facing_change(persons[0])
        return change > min_degrees, change

    return check


def spins(min_degrees, max_drift=0.75):
    def check(persons):
        turn = abs(turned(persons[0]))
        drift = np.linalg.norm(travel(persons[0])[[0, 2]])
        return turn > min_degrees and drift < max_drift, turn

    return check


def walks_then_waves(min_forward):
    """Walks forward, and only after most of the walk raises a hand over the head."""

    def check(persons):
        joints = persons[0]
        dz = joints[:, PELVIS, 2] - joints[0, PELVIS, 2]
        raised = wrist_over_head(joints, LEFT) | wrist_over_head(joints, RIGHT)
        if dz[-1] < min_forward or not raised.any():
            return False, float(dz[-1])
        walked = int(np.argmax(dz > 0.8 * dz[-1]))  # first frame past 80 % of the travel
        return int(np.argmax(raised)) >= walked, float(dz[-1])

    return check


# ---------------------------------------------------------------- checks of two or more persons
def wrists_meet(side_a, side_b, max_distance):
    """Some frame with person 1's `side_a` wrist within max_distance of person 2's `side_b` wrist."""

    def check(persons):
        a, b = persons[:2]
        closest = float(joint_distance(a[:, WRISTS[side_a]], b[:, WRISTS[side_b]]).min())
        return closest < max_distance, closest

    return check


def high_five(max_distance):
    """Some wrist of each person meets the other's while both are over their shoulders; the value is
    the closest such approach (the closest of all, if the hands never go up together)."""

    def check(persons):
        a, b = persons[:2]
        closest, closest_high = np.inf, np.inf
        for sa in (LEFT, RIGHT):
            for sb in (LEFT, RIGHT):
                distance = joint_distance(a[:, WRISTS[sa]], b[:, WRISTS[sb]])
                high = wrist_over_shoulder(a, sa) & wrist_over_shoulder(b, sb)
                closest = min(closest, float(distance.min()))
                closest_high = min(closest_high, float(distance[high].min(initial=np.inf)))
        met = closest_high < max_distance
        return met, closest_high if met else closest

    return check


def any_wrists_meet(max_distance):
    def check(persons):
        a, b = persons[:2]
        closest = min(float(joint_distance(a[:, wa], b[:, wb]).min()) for wa in WRISTS for wb in WRISTS)
        return closest < max_distance, closest

    return check


def chests_close(max_distance):
    def check(persons):
        closest = float(joint_distance(persons[0][:, CHEST], persons[1][:, CHEST]).min())
        return closest < max_distance, closest

    return check


def pelvis_gap(persons) -> np.ndarray:
    return joint_distance(persons[0][:, PELVIS, :][:, [0, 2]], persons[1][:, PELVIS, :][:, [0, 2]])


def approach(min_decrease):
    def check(persons):
        gap = pelvis_gap(persons)
        decrease = float(gap[0] - gap[-1])
        return decrease > min_decrease, decrease

    return check


def travel_together(persons, min_metres, min_agreement=0.8) -> tuple[bool, np.ndarray]:
    """Everybody travels more than min_metres, all in about the same direction; returns that
    direction (unit xz) too."""
    moves = np.array([travel(p)[[0, 2]] for p in persons])
    lengths = np.linalg.norm(moves, axis=-1)
    if lengths.min() < min_metres:
        return False, np.zeros(2)
    units = moves / lengths[:, None]
    mean = units.mean(0) / np.linalg.norm(units.mean(0))
    return bool(np.all(units @ mean > min_agreement)), mean


def formation_alignment(persons, direction) -> float:
    """|cos| of the angle between the line through the persons at the middle frame (principal axis of
    their pelvis positions) and the direction of travel: 1 for single file, 0 for abreast."""
    middle = np.array([p[len(p) // 2, PELVIS, [0, 2]] for p in persons])
    centred = middle - middle.mean(0)
    axis = np.linalg.svd(centred, full_matrices=False)[2][0]
    return float(abs(axis @ direction))


def walk_together(min_metres):
    """The value is the shortest distance anybody travels."""

    def check(persons):
        shortest = float(min(np.linalg.norm(travel(p)[[0, 2]]) for p in persons))
        return travel_together(persons, min_metres)[0], shortest

    return check


def walk_in_formation(min_metres, single_file):
    """Everybody walks the same way, in a line along the way (single file) or across it (abreast)."""

    def check(persons):
        together, direction = travel_together(persons, min_metres)
        if not together:
            return False, 0.0
        alignment = formation_alignment(persons, direction)
        return (alignment > 0.8) if single_file else (alignment < 0.5), alignment

    return check


def all_fast(min_speed, min_metres):
    def check(persons):
        speed = min(top_speed(p) for p in persons)
        moved = min(np.linalg.norm(travel(p)[[0, 2]]) for p in persons)
        return speed > min_speed and moved > min_metres, speed

    return check


def pushes(max_reach, min_retreat):
    """One person's wrist reaches the other's chest, and afterwards the other moves away."""

    def check(persons):
        best = 0.0
        for pusher, pushed in ((persons[0], persons[1]), (persons[1], persons[0])):
            reach = np.minimum(
                joint_distance(pusher[:, WRISTS[LEFT]], pushed[:, CHEST]),
                joint_distance(pusher[:, WRISTS[RIGHT]], pushed[:, CHEST]),
            )
            if reach.min() < max_reach:
                contact = int(np.argmin(reach))
                gap = joint_distance(pusher[:, PELVIS][:, [0, 2]], pushed[:, PELVIS][:, [0, 2]])
                best = max(best, float(gap[contact:].max() - gap[contact]))
        return best > min_retreat, best

    return check


def strikes_at_head(max_distance, min_hand_gap=0.08, min_chest_gap=0.45):
    """A wrist of one comes near the other's head while the two are not touching hands (a high five)
    nor holding each other (a hug). The value is the closest such approach (of any, if none)."""

    def check(persons):
        closest, closest_apart = np.inf, np.inf
        for striker, target in ((persons[0], persons[1]), (persons[1], persons[0])):
            chests_apart = joint_distance(striker[:, CHEST], target[:, CHEST]) > min_chest_gap
            for wrist in WRISTS:
                hands_apart = np.all(
                    np.linalg.norm(striker[:, wrist, None] - target[:, WRISTS], axis=-1) > min_hand_gap, axis=1
                )
                distance = joint_distance(striker[:, wrist], target[:, HEAD])
                closest = min(closest, float(distance.min()))
                closest_apart = min(closest_apart, float(distance[chests_apart & hands_apart].min(initial=np.inf)))
        struck = closest_apart < max_distance
        return struck, closest_apart if struck else closest

    return check


def everyone(check_one, count=None):
    """A single-person check holding for every person (or at least `count` of them); the value is
    the number of persons for whom it holds."""

    def check(persons):
        passed = sum(check_one([p])[0] for p in persons)
        return passed >= (count or len(persons)), float(passed)

    return check


def raises_a_hand(persons):
    joints = persons[0]
    return bool((wrist_over_head(joints, LEFT) | wrist_over_head(joints, RIGHT)).any()), 0.0


def face_the_centre(max_degrees, min_spacing=0.5, max_travel=0.5):
    """At the middle frame everybody faces the group's centre; nobody crowds or walks off."""

    def check(persons):
        middle = [len(p) // 2 for p in persons]
        pelvis = np.array([p[t, PELVIS, [0, 2]] for p, t in zip(persons, middle)])
        facing = np.array([facing_direction(p[t])[[0, 2]] for p, t in zip(persons, middle)])
        inward = pelvis.mean(0) - pelvis
        inward /= np.maximum(np.linalg.norm(inward, axis=-1, keepdims=True), 1e-9)
        worst = float(np.degrees(np.arccos(np.clip(np.sum(inward * facing, -1), -1, 1))).max())
        gaps = np.linalg.norm(pelvis[:, None] - pelvis[None], axis=-1)[np.triu_indices(len(persons), 1)]
        still = max(np.linalg.norm(travel(p)[[0, 2]]) for p in persons) < max_travel
        return worst < max_degrees and gaps.min() > min_spacing and still, worst

    return check


PROBES = (
    # one person
    Probe(
        "walk_forward", "someone strolls ahead a few steps", 1, "pelvis moves > 1 m forward (+Z)", moves_forward(1.0)
    ),
    Probe(
        "walk_backward",
        "a person takes a few steps backwards",
        1,
        "pelvis moves > 0.5 m backward (-Z), still facing within 60 deg of the start",
        moves_backward(0.5),
    ),
    Probe(
        "sidestep_left",
        "the man shuffles sideways to his left",
        1,
        "pelvis moves > 0.5 m to the left (+X), facing within 45 deg of the start",
        steps_left(0.5),
    ),
    Probe(
        "veer_left",
        "a woman walks and curves off to the left",
        1,
        "turns > 45 deg to the left while travelling > 1 m",
        veers(+1, 45.0),
    ),
    Probe(
        "veer_right",
        "somebody walks and bends their path to the right",
        1,
        "turns > 45 deg to the right while travelling > 1 m",
        veers(-1, 45.0),
    ),
    Probe(
        "walk_circle",
        "a guy walks around in a big circle",
        1,
        "turns > 270 deg in total over a path > 2 m",
        circles(270.0),
    ),
    Probe("run", "a man sprints", 1, "pelvis faster than 2.5 m/s over some 1 s window", faster_than(2.5)),
    Probe(
        "jump",
        "the person hops up and down",
        1,
        "pelvis > 0.12 m above its start while both toes are > 0.08 m off the floor",
        jumps(0.12),
    ),
    Probe(
        "jump_forward",
        "someone leaps forward",
        1,
        "airborne pelvis rise > 0.12 m and > 0.3 m forward travel",
        jumps(0.12, min_forward=0.3),
    ),
    Probe("squat", "a woman squats down", 1, "pelvis drops > 0.25 m, feet stay down", squats(0.25)),
    Probe(
        "wave_left",
        "a guy waves hello with his left hand",
        1,
        "left wrist sways > 0.1 m sideways over the shoulder and goes over the head; right wrist "
        "stays under the shoulder",
        waves(LEFT),
    ),
    Probe(
        "wave_right",
        "someone waves with the right hand",
        1,
        "right wrist sways > 0.1 m sideways over the shoulder and goes over the head; left wrist "
        "stays under the shoulder",
        waves(RIGHT),
    ),
    Probe(
        "hands_up",
        "a person throws both arms up in the air",
        1,
        "both wrists over the head at once for > 0.25 s",
        raises_both(0.25),
    ),
    Probe(
        "clap",
        "somebody claps a few times",
        1,
        "the wrists come within 0.1 m (after > 0.2 m apart) at least twice",
        claps(2),
    ),
    Probe(
        "kick_right",
        "he kicks with his right foot",
        1,
        "right ankle rises above 0.4 m, left ankle stays below 0.25 m",
        kicks(RIGHT, 0.4),
    ),
    Probe(
        "punch",
        "a boxer throws a punch",
        1,
        "a wrist reaches > 0.38 m in front of the chest at shoulder height while the other stays "
        "< 0.3 m forward; pelvis stays within 0.5 m",
        punches(0.38),
    ),
    Probe(
        "bow",
        "the man bows politely",
        1,
        "trunk (pelvis to neck) leans > 12 deg forward for > 0.5 s, pelvis within 0.12 m of its "
        "height, feet down (value: deepest lean)",
        bows(12.0),
    ),
    Probe("turn_around", "someone turns around", 1, "final facing > 120 deg from the first", turns_around(120.0)),
    Probe(
        "spin",
        "a dancer spins on the spot",
        1,
        "turns > 300 deg in total, pelvis ends within 0.75 m of the start",
        spins(300.0),
    ),
    Probe(
        "walk_then_wave",
        "a person walks a few steps and then waves",
        1,
        "pelvis moves > 0.8 m forward and a wrist goes over the head only after 80 % of the walk",
        walks_then_waves(0.8),
    ),
    # two persons
    Probe(
        "handshake",
        "two friends greet each other with a handshake",
        2,
        "right wrists within 0.1 m at some frame",
        wrists_meet(RIGHT, RIGHT, 0.1),
    ),
    Probe(
        "high_five",
        "the two give each other a high five",
        2,
        "a wrist of each within 0.12 m, both over their shoulders",
        high_five(0.12),
    ),
    Probe("hug", "a couple embraces", 2, "chests within 0.4 m at some frame", chests_close(0.4)),
    Probe("approach", "two people walk up to each other", 2, "pelvis distance decreases by > 1 m", approach(1.0)),
    Probe(
        "side_by_side",
        "a pair strolls along next to each other",
        2,
        "both travel > 1 m the same way (cos > 0.8), abreast (|cos| of their line to the way < 0.5)",
        walk_in_formation(1.0, single_file=False),
    ),
    Probe(
        "follow",
        "one person follows behind the other",
        2,
        "both travel > 1 m the same way, one behind the other (|cos| > 0.8)",
        walk_in_formation(1.0, single_file=True),
    ),
    Probe(
        "chase",
        "a kid chases his friend",
        2,
        "both faster than 2 m/s over some 1 s window and > 2 m from their start",
        all_fast(2.0, 2.0),
    ),
    Probe(
        "push",
        "one guy shoves the other away",
        2,
        "a wrist comes within 0.25 m of the other's chest, who then moves > 0.3 m away",
        pushes(0.25, 0.3),
    ),
    Probe(
        "punch_at",
        "one of them swings a punch at the other",
        2,
        "a wrist within 0.28 m of the other's head, hands not touching (> 0.08 m), chests > 0.45 m apart",
        strikes_at_head(0.28),
    ),
    Probe(
        "hand_over",
        "someone passes an object to another person",
        2,
        "a wrist of each within 0.1 m",
        any_wrists_meet(0.1),
    ),
    Probe(
        "bow_to_each_other",
        "the two bow to one another",
        2,
        "both persons bow (trunk leans > 12 deg forward for > 0.5 s, hips up, feet down)",
        everyone(bows(12.0)),
    ),
    # groups
    Probe(
        "group_walk",
        "three people walk along together",
        3,
        "all travel > 1 m the same way (cos > 0.8)",
        walk_together(1.0),
    ),
    Probe(
        "queue",
        "three people walk in single file",
        3,
        "all travel > 1 m the same way, lined up along the way (|cos| > 0.8)",
        walk_in_formation(1.0, single_file=True),
    ),
    Probe(
        "circle",
        "four friends stand around in a circle chatting",
        4,
        "everybody faces the group's centre within 45 deg, pelvises > 0.5 m apart, nobody walks > 0.5 m",
        face_the_centre(45.0),
    ),
    Probe(
        "wave_at_one",
        "three people wave at a friend",
        3,
        "at least two persons raise a wrist over their head",
        everyone(raises_a_hand, count=2),
    ),
)
PROBES_BY_NAME = {probe.name: probe for probe in PROBES}


def run_probes(generate_fn, seeds, probes=PROBES) -> list[dict]:
    """Pass rate of every probe over `seeds`: generate_fn(prompt, persons, seed) -> list of (T, 22, 3)
    joints (canonical frame). One row per probe: name, prompt, persons, trials, passes, pass_rate,
    mean_value (mean of the measured quantity)."""
    rows = []
    for probe in probes:
        results = []
        for seed in seeds:
            joints = generate_fn(probe.prompt, probe.persons, seed)
            results.append(probe.check([np.asarray(j, dtype=np.float64) for j in joints]))
        passes = sum(bool(ok) for ok, _ in results)
        rows.append(
            {
                "name": probe.name,
                "prompt": probe.prompt,
                "persons": probe.persons,
                "trials": len(results),
                "passes": passes,
                "pass_rate": passes / len(results),
                "mean_value": float(np.mean([value for _, value in results])),
            }
        )
    return rows


def pass_count(rows) -> tuple[int, int]:
    """(passes, trials) summed over rows of run_probes."""
    return sum(row["passes"] for row in rows), sum(row["trials"] for row in rows)


def format_probe_table(rows) -> str:
    """The rows of run_probes as an aligned text table, with the overall pass rate last."""
    width = max(len(row["name"]) for row in rows)
    lines = [f"{'probe':<{width}}  persons  pass rate  value  prompt"]
    for row in rows:
        lines.append(
            f"{row['name']:<{width}}  {row['persons']:>7}  {row['passes']:>4}/{row['trials']:<4} "
            f"{row['mean_value']:>6.2f}  {row['prompt']}"
        )
    passes, trials = pass_count(rows)
    overall = passes / trials
    lines.append(f"{'overall':<{width}}  {'':>7}  {overall:>9.1%}")
    return "\n".join(lines)
