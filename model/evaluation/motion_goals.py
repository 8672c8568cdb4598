"""Motion goals: does a motion do what the text says, at human speed? The kinds of the motion check
(`python -m tools motion-check`, and part of the evaluation), their prompts, measures and goals.

For each kind of motion (walk, run, jump, squat, wave) it generates, from prompts worded unlike the
corpus templates, over seeds and one or more guidance scales, and measures one quantity per clip:
  walk, run   net speed: the pelvis's horizontal displacement from the first to the last frame over
              the clip's duration (m/s); goal: the median within 20 % of the corpus's median
  jump        pelvis rise: highest pelvis height above the clip's median pelvis height (m); goal >= 0.12
  squat       pelvis drop: the clip's 90th-percentile pelvis height minus its lowest (m); goal >= 0.25
  wave        frames with a wrist above the head (fraction); goal: above the head on some frame
Single-person kinds handling objects and gesturing (model/data/corpus/handling.py) measure what defines them:
the lowest wrist (picking up, putting down), the peak wrist speed (throw), the hands held up together in
front (catch) or a box apart while walking (carry), the travel with both hands in front (push, pull),
jumping jacks counted, wrists over the head (cheer), an arm held out level (point), the right hand at the
head (salute), the shoulders' rise (shrug), the head's turn range (look around).
Gaits and moves on the spot (model/data/corpus/gaits.py): the pelvis height against standing (sneak), the
stance time of one leg against the other (limp), frames with both feet off the floor (skip), hops with
the other foot held up (hop), the wrists' motion while staying in place (dance), the facing change (turn).
Postures (model/data/corpus/postures.py): the pelvis's seat height held a second (sit on a chair), its gain
from start to end (stand up), its lowest height (sit on the floor), head and pelvis low together (lie
down), the lowest knee (kneel), the travel with both hands on the floor (crawl), the head down below
FALLEN and up again above UPRIGHT (fall), the trunk's forward lean while walking (stumble).
Kinds of several persons (`persons` > 1) measure all the persons' joints (P, T, 22, 3) together: hands
held (a wrist of one within TOUCH of a wrist of another), a hand on a partner's shoulder, the lower
person's pelvis rising to standing, both hands caught up together, a pair carrying something between them.
The same quantities are measured on fresh corpus clips of the kind (the procedural generator the model
trains on), for reference.
"""

from __future__ import annotations

import functools
import statistics
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from model.evaluation.probes import pass_count
from model.skeleton import JOINT_INDEX, STANDARD_OFFSETS, facing_direction, standing_pelvis_height

DURATION = 4.0  # seconds, the clips of every kind but those that need longer (Kind.duration)
CORPUS_CLIPS = 12  # per kind
PELVIS, HEAD = JOINT_INDEX["pelvis"], JOINT_INDEX["head"]
WRISTS = (JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"])
SHOULDERS = (JOINT_INDEX["left_shoulder"], JOINT_INDEX["right_shoulder"])
CHEST = JOINT_INDEX["spine3"]
NECK = JOINT_INDEX["neck"]
ANKLES = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])
TOUCH = 0.05  # m: two joints of different persons this close are in contact
TOUCH_GOAL = 0.1  # m: a served interaction's joints meet when they come this close (issue 24's goal)
MOVING = 0.3  # m/s of the pelvis: walking, not standing
TOES = (JOINT_INDEX["left_foot"], JOINT_INDEX["right_foot"])
KNEES, HIPS = (JOINT_INDEX["left_knee"], JOINT_INDEX["right_knee"]), (JOINT_INDEX["left_hip"], JOINT_INDEX["right_hip"])
GROUND = 0.05  # m: a foot whose lowest joint is below this is on the floor
RAISED = 0.1  # m: a foot held up off the floor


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


def _closest(joints: np.ndarray, mine, theirs) -> np.ndarray:
    """(P, T): per person and frame, the least distance from one of its `mine` joints to one of another
    person's `theirs` joints."""
    a, b = joints[:, :, list(mine)], joints[:, :, list(theirs)]
    gaps = np.linalg.norm(a[:, None, :, :, None] - b[None, :, :, None], axis=-1).min(axis=(-1, -2))  # (P, P, T)
    gaps[np.arange(len(joints)), np.arange(len(joints))] = np.inf
    return gaps.min(axis=1)


def closest_hands(joints: np.ndarray, fps: int) -> float:
    """The least distance between a wrist of one person and a wrist of another over the clip (m)."""
    return float(_closest(joints, WRISTS, WRISTS).min())


def hand_to_chest(joints: np.ndarray, fps: int) -> float:
    """The least distance from a wrist of one person to another's chest joint (spine3) over the clip (m)."""
    return float(_closest(joints, WRISTS, (CHEST,)).min())


def hands_held(joints: np.ndarray, fps: int) -> float:
    """Frames on which every person holds a hand of another (wrists within TOUCH), fraction."""
    return float((_closest(joints, WRISTS, WRISTS) < TOUCH).all(axis=0).mean())


def hand_on_shoulder(joints: np.ndarray, fps: int) -> float:
    """Frames on which every person has a wrist within TOUCH of another's shoulder, fraction."""
    return float((_closest(joints, WRISTS, SHOULDERS) < TOUCH).all(axis=0).mean())


def lowest_pelvis_rise(joints: np.ndarray, fps: int) -> float:
    """The pelvis rise of the person lowest in the first half: its last frame's height minus its lowest
    height then (m)."""
    half = joints[:, : max(len(joints[0]) // 2, 1), PELVIS, 1].min(axis=1)
    low = int(np.argmin(half))
    return float(joints[low, -1, PELVIS, 1] - half[low])


def hands_up_together(joints: np.ndarray, fps: int) -> float:
    """Highest a person holds both wrists together (within 0.3 m) above its own chest: the lower wrist's
    height above the chest joint (m), best person and frame; 0 when never."""
    wrists = joints[:, :, list(WRISTS)]
    together = np.linalg.norm(wrists[:, :, 0] - wrists[:, :, 1], axis=-1) < 0.3
    height = wrists[..., 1].min(axis=-1) - joints[:, :, CHEST, 1]
    return float(np.where(together, np.maximum(height, 0.0), 0.0).max())


def walking_together(joints: np.ndarray, fps: int) -> float:
    """Frames on which two persons walk the same way (pelvis velocities within 30 degrees, both above
    MOVING) 1 to 2.5 m apart, fraction: the first two persons."""
    velocity = np.gradient(joints[:2, :, PELVIS][..., [0, 2]], axis=1) * fps
    speed = np.linalg.norm(velocity, axis=-1)
    cosine = np.sum(velocity[0] * velocity[1], -1) / np.maximum(speed[0] * speed[1], 1e-9)
    apart = np.linalg.norm(joints[0, :, PELVIS][:, [0, 2]] - joints[1, :, PELVIS][:, [0, 2]], axis=-1)
    return float(
        ((speed > MOVING).all(axis=0) & (cosine > np.cos(np.radians(30))) & (apart > 1.0) & (apart < 2.5)).mean()
    )


def led_by_hand(joints: np.ndarray, fps: int) -> float:
    """Frames on which two persons walk the same way holding hands, fraction: the first two persons."""
    velocity = np.gradient(joints[:2, :, PELVIS][..., [0, 2]], axis=1) * fps
    speed = np.linalg.norm(velocity, axis=-1)
    cosine = np.sum(velocity[0] * velocity[1], -1) / np.maximum(speed[0] * speed[1], 1e-9)
    held = (_closest(joints[:2], WRISTS, WRISTS) < TOUCH).all(axis=0)
    return float(((speed > MOVING).all(axis=0) & (cosine > np.cos(np.radians(30))) & held).mean())


def lowest_wrist(joints: np.ndarray, fps: int) -> float:
    """The lowest either wrist gets (m above the floor)."""
    return float(joints[:, WRISTS, 1].min())


def peak_wrist_speed(joints: np.ndarray, fps: int) -> float:
    """The fastest either wrist moves between two frames (m/s)."""
    return float((np.linalg.norm(np.diff(joints[:, WRISTS], axis=0), axis=-1) * fps).max())


def _ahead_of_pelvis(joints: np.ndarray) -> np.ndarray:
    """(T, 2) how far each wrist is in front of the pelvis along the body's facing (m)."""
    forward = facing_direction(joints)
    return np.sum((joints[:, WRISTS] - joints[:, [PELVIS]]) * forward[:, None], -1)


def hands_in_front(joints: np.ndarray, fps: int) -> float:
    """Frames with both wrists held up together in front: above the pelvis by 0.15 m, within 0.35 m of
    each other, 0.2 m ahead of the pelvis (fraction)."""
    wrists = joints[:, WRISTS]
    up = (wrists[..., 1] > joints[:, [PELVIS], 1] + 0.15).all(-1)
    together = np.linalg.norm(wrists[:, 0] - wrists[:, 1], axis=-1) < 0.35
    return float((up & together & (_ahead_of_pelvis(joints) > 0.2).all(-1)).mean())


def carrying_walk(joints: np.ndarray, fps: int) -> float:
    """Frames travelling faster than 0.5 m/s with the wrists held a box apart (0.25-0.5 m) at waist to
    chest height (0.8-1.3 m), fraction."""
    speed = np.linalg.norm(np.gradient(joints[:, PELVIS, [0, 2]], axis=0), axis=-1) * fps
    height, apart = joints[:, WRISTS, 1], np.linalg.norm(joints[:, WRISTS[0]] - joints[:, WRISTS[1]], axis=-1)
    held = ((height > 0.8) & (height < 1.3)).all(-1) & (apart > 0.25) & (apart < 0.5)
    return float((held & (speed > 0.5)).mean())


def _travel_hands_ahead(joints: np.ndarray) -> float:
    """Pelvis travel along the body's facing (m, negative backward) on frames with both wrists 0.25 m
    or more in front of the pelvis."""
    step = np.sum(np.diff(joints[:, PELVIS, [0, 2]], axis=0) * facing_direction(joints)[1:, [0, 2]], -1)
    return float(np.sum(step * (_ahead_of_pelvis(joints)[1:] > 0.25).all(-1)))


def pushing_travel(joints: np.ndarray, fps: int) -> float:
    return _travel_hands_ahead(joints)


def pulling_travel(joints: np.ndarray, fps: int) -> float:
    return -_travel_hands_ahead(joints)


def jack_count(joints: np.ndarray, fps: int) -> float:
    """Times the ankles spread more than 0.4 m apart with both wrists above the head."""
    spread = np.linalg.norm(joints[:, ANKLES[0], [0, 2]] - joints[:, ANKLES[1], [0, 2]], axis=-1)
    jack = (spread > 0.4) & (joints[:, WRISTS, 1] > joints[:, [HEAD], 1]).all(-1)
    return float(np.sum(jack[1:] & ~jack[:-1]) + jack[0])


def both_wrists_over_head(joints: np.ndarray, fps: int) -> float:
    return float((joints[:, WRISTS, 1] > joints[:, [HEAD], 1]).all(-1).mean())


def arm_held_level(joints: np.ndarray, fps: int) -> float:
    """Seconds with an arm held out straight at shoulder height: a wrist 0.4 m or more from its
    shoulder and within 0.12 m of its height."""
    reach = np.linalg.norm(joints[:, WRISTS] - joints[:, SHOULDERS], axis=-1)
    level = np.abs(joints[:, WRISTS, 1] - joints[:, SHOULDERS, 1]) < 0.12
    return float(((reach > 0.4) & level).any(-1).sum() / fps)


def right_hand_at_head(joints: np.ndarray, fps: int) -> float:
    """Seconds with the right wrist within 0.25 m of the head joint."""
    return float((np.linalg.norm(joints[:, WRISTS[1]] - joints[:, HEAD], axis=-1) < 0.25).sum() / fps)


def shoulder_rise(joints: np.ndarray, fps: int) -> float:
    """How far the shoulders rise toward the head: the highest mean shoulder height over the neck joint
    minus its 10th percentile (m)."""
    height = joints[:, SHOULDERS, 1].mean(-1) - joints[:, NECK, 1]
    return float(height.max() - np.percentile(height, 10))


def head_turn_range(joints: np.ndarray, fps: int) -> float:
    """Range of the head's heading over the clip (degrees): the head joint sits in front of the neck
    joint, so their horizontal offset points where the face does."""
    offset = joints[:, HEAD, [0, 2]] - joints[:, NECK, [0, 2]]
    yaw = np.degrees(np.unwrap(np.arctan2(offset[:, 0], offset[:, 1])))
    return float(yaw.max() - yaw.min())


def _foot_heights(joints: np.ndarray) -> np.ndarray:
    """(T, 2) height of each foot's lowest joint (ankle or toe) above the floor."""
    return np.stack([joints[:, [ankle, toe], 1].min(-1) for ankle, toe in zip(ANKLES, TOES)], -1)


def crouch_ratio(joints: np.ndarray, fps: int) -> float:
    """The median pelvis height over the standing pelvis height of a body with these thigh bones."""
    thigh = np.linalg.norm(joints[:, KNEES[0]] - joints[:, HIPS[0]], axis=-1).mean()
    scale = thigh / np.linalg.norm(STANDARD_OFFSETS[KNEES[0]])
    return float(np.median(joints[:, PELVIS, 1]) / standing_pelvis_height(scale))


def stance_asymmetry(joints: np.ndarray, fps: int) -> float:
    """How much less one foot is on the floor (below GROUND) than the other: 1 - fewer / more frames."""
    down = (_foot_heights(joints) < GROUND).sum(0)
    return float(1.0 - down.min() / max(down.max(), 1))


def flight_share(joints: np.ndarray, fps: int) -> float:
    """Frames with both feet off the floor (every foot joint above GROUND), fraction."""
    return float((_foot_heights(joints) > GROUND).all(-1).mean())


def one_leg_hops(joints: np.ndarray, fps: int) -> float:
    """Flights (both feet off the floor) taken off one foot while the other is held up above RAISED,
    counted."""
    heights = _foot_heights(joints)
    air = (heights > GROUND).all(-1)
    take_offs = np.flatnonzero(air[1:] & ~air[:-1])  # the last frame on the floor
    return float(np.sum(heights[take_offs].max(-1) > RAISED))


def motion_in_place(joints: np.ndarray, fps: int) -> float:
    """The wrists' mean speed relative to the pelvis (m/s) for a body that stays in place (net pelvis
    travel under MOVING); 0 for one that travels."""
    if net_speed(joints, fps) >= MOVING:
        return 0.0
    relative = joints[:, WRISTS] - joints[:, [PELVIS]]
    return float(np.linalg.norm(np.diff(relative, axis=0), axis=-1).mean() * fps)


def turn_amount(joints: np.ndarray, fps: int) -> float:
    """How far the body's facing turns from the first to the last frame, either way (degrees)."""
    forward = facing_direction(joints)
    yaw = np.unwrap(np.arctan2(forward[:, 0], forward[:, 2]))
    return float(abs(np.degrees(yaw[-1] - yaw[0])))


SEATED_FOR = 1.0  # s: a seated pelvis stays down this long
HANDS_DOWN = 0.15  # m: a wrist below this is on (or just over) the floor
FALLEN, UPRIGHT = 0.6, 1.3  # m: a head below FALLEN is down on the floor, above UPRIGHT it is standing


def seat_height(joints: np.ndarray, fps: int) -> float:
    """The lowest height the pelvis stays at or under for SEATED_FOR seconds (m): a seat's height."""
    height = joints[:, PELVIS, 1]
    span = min(len(height), int(round(SEATED_FOR * fps)))
    return float(np.lib.stride_tricks.sliding_window_view(height, span).max(-1).min())


def pelvis_gain(joints: np.ndarray, fps: int) -> float:
    """How much higher the pelvis is over the last fifth of the clip than over the first fifth (m)."""
    height = joints[:, PELVIS, 1]
    part = max(1, len(height) // 5)
    return float(height[-part:].mean() - height[:part].mean())


def lowest_pelvis(joints: np.ndarray, fps: int) -> float:
    return float(joints[:, PELVIS, 1].min())


def lying_height(joints: np.ndarray, fps: int) -> float:
    """The lowest height that the head and the pelvis are both under at once (m)."""
    return float(np.maximum(joints[:, HEAD, 1], joints[:, PELVIS, 1]).min())


def lowest_knee(joints: np.ndarray, fps: int) -> float:
    return float(joints[:, KNEES, 1].min())


def travel_on_all_fours(joints: np.ndarray, fps: int) -> float:
    """The pelvis's horizontal path (m) over the frames with both wrists below HANDS_DOWN."""
    down = (joints[:, WRISTS, 1] < HANDS_DOWN).all(-1)
    steps = np.linalg.norm(np.diff(joints[:, PELVIS][:, [0, 2]], axis=0), axis=-1)
    return float(steps[down[1:] & down[:-1]].sum())


def fall_and_rise(joints: np.ndarray, fps: int) -> float:
    """The lesser of how far the head gets below FALLEN and how far above UPRIGHT it gets afterwards (m):
    positive for a fall to the floor and a get-up."""
    head = joints[:, HEAD, 1]
    low = int(head.argmin())
    return float(min(FALLEN - head[low], head[low:].max() - UPRIGHT))


def lean_while_walking(joints: np.ndarray, fps: int) -> float:
    """The largest forward lean (radians) of the pelvis-to-neck line toward the direction of travel, on
    frames where the pelvis moves faster than MOVING: a lurch."""
    velocity = np.gradient(joints[:, PELVIS][:, [0, 2]], axis=0) * fps
    speed = np.linalg.norm(velocity, axis=-1)
    moving = speed > MOVING
    if not moving.any():
        return 0.0
    trunk = joints[:, NECK] - joints[:, PELVIS]
    ahead = np.sum(trunk[:, [0, 2]] * velocity, -1) / np.maximum(speed, 1e-9)
    return float(np.arctan2(ahead, trunk[:, 1])[moving].max())


@dataclass(frozen=True)
class Kind:
    name: str
    corpus_kind: str
    prompts: tuple[str, ...]
    quantity: str
    measure: Callable[[np.ndarray, int], float]
    goal: Callable[[float, float], bool]  # (served median, corpus median) -> met
    goal_text: str
    persons: int = 1  # > 1: the request asks for this many and the measure reads all of them (P, T, 22, 3)
    duration: float = DURATION  # seconds a clip; longer for kinds that go down and come back up

    def measured(self, joints) -> np.ndarray:
        """What the measure reads of a motion's per-person joints: person 1's (T, 22, 3), or the first
        `persons` persons' (P, T, 22, 3)."""
        return np.asarray(joints[0]) if self.persons == 1 else np.stack(joints[: self.persons])


def within(fraction: float):
    return lambda served, corpus: abs(served - corpus) <= fraction * corpus


KINDS = (
    Kind(
        "walk",
        "walk",
        ("a person walks forward", "someone strolls straight ahead at an easy pace", "a man heads forward on foot"),
        "net speed (m/s)",
        net_speed,
        within(0.2),
        "within 20 % of the corpus median",
    ),
    Kind(
        "run",
        "run",
        ("a person runs forward", "a woman sprints ahead as fast as she can", "somebody dashes forward"),
        "net speed (m/s)",
        net_speed,
        within(0.2),
        "within 20 % of the corpus median",
    ),
    Kind(
        "jump",
        "jump",
        ("a person jumps", "the kid hops up in the air", "someone leaps up on the spot"),
        "pelvis rise (m)",
        pelvis_rise,
        lambda served, corpus: served >= 0.12,
        ">= 0.12 m",
    ),
    Kind(
        "squat",
        "squat",
        ("a person squats down", "someone bends their knees and lowers into a squat", "the man crouches down low"),
        "pelvis drop (m)",
        pelvis_drop,
        lambda served, corpus: served >= 0.25,
        ">= 0.25 m",
    ),
    Kind(
        "wave",
        "wave",
        (
            "a person waves with the right hand",
            "someone waves hello over their head",
            "a girl greets a friend with a wave",
        ),
        "wrist above head (frames)",
        wrist_over_head,
        lambda served, corpus: served > 0,
        "above the head",
    ),
    Kind(
        "shake_hands",
        "shake_hands",
        (
            "two colleagues greet each other with a firm handshake",
            "two people clasp hands in greeting",
            "a pair of strangers seal the deal by shaking hands",
        ),
        "closest hands (m)",
        closest_hands,
        lambda served, corpus: served <= TOUCH_GOAL,
        "<= 0.1 m",
        persons=2,
    ),
    Kind(
        "high_five",
        "high_five",
        (
            "two friends slap hands up high",
            "teammates celebrate by smacking palms overhead",
            "two kids give each other a high five after scoring",
        ),
        "closest hands (m)",
        closest_hands,
        lambda served, corpus: served <= TOUCH_GOAL,
        "<= 0.1 m",
        persons=2,
    ),
    Kind(
        "hug",
        "hug",
        (
            "two people embrace warmly",
            "old friends wrap their arms around each other",
            "a mother and her son hug tightly",
        ),
        "hand to partner's chest (m)",
        hand_to_chest,
        lambda served, corpus: served <= 0.2,
        "<= 0.2 m",
        persons=2,
    ),
    Kind(
        "push",
        "push",
        (
            "a man shoves his friend away",
            "one person pushes the other backwards",
            "an angry woman thrusts her palms into a man's chest",
        ),
        "hand to partner's chest (m)",
        hand_to_chest,
        lambda served, corpus: served <= 0.25,
        "<= 0.25 m",
        persons=2,
    ),
    Kind(
        "hand_over",
        "hand_over",
        ("a man passes a cup to his friend", "one person gives the other a book", "a waiter hands a plate to a guest"),
        "closest hands (m)",
        closest_hands,
        lambda served, corpus: served <= TOUCH_GOAL,
        "<= 0.1 m",
        persons=2,
    ),
    Kind(
        "help_up",
        "help_up",
        (
            "a person on the ground is hauled upright by a friend gripping a hand",
            "someone seated low gets yanked to their feet by another",
            "one person assists a fallen friend in rising by the hand",
        ),
        "lowest pelvis rise (m)",
        lowest_pelvis_rise,
        lambda served, corpus: served >= 0.4,
        ">= 0.4 m",
        persons=2,
        duration=8.0,
    ),
    Kind(
        "dance_hand_in_hand",
        "dance_hand_in_hand",
        (
            "a couple waltzes gripping hands",
            "two partners rock to music with fingers laced",
            "a pair jive palm in palm",
        ),
        "hands held (frames)",
        hands_held,
        lambda served, corpus: served >= 0.5,
        ">= 0.5",
        persons=2,
    ),
    Kind(
        "carry_together",
        "carry_together",
        (
            "two movers haul a sofa across the room",
            "a pair transports a heavy crate between them",
            "two workers lug a beam along",
        ),
        "walking together 1-2.5 m apart (frames)",
        walking_together,
        lambda served, corpus: served >= 0.3,
        ">= 0.3",
        persons=2,
    ),
    Kind(
        "pass_object",
        "pass_object",
        (
            "one player flings a frisbee and a teammate snags it",
            "somebody chucks a package over and a friend grabs it in the air",
            "a person pitches an orange to a buddy who snatches it",
        ),
        "hands up together above the chest (m)",
        hands_up_together,
        lambda served, corpus: served > 0,
        "> 0 m",
        persons=2,
    ),
    Kind(
        "wrestle",
        "wrestle",
        (
            "two fighters tussle, clutching each other's shoulders",
            "a pair of athletes scuffle in a clinch",
            "two kids roughhouse, clinching",
        ),
        "hand on partner's shoulder (frames)",
        hand_on_shoulder,
        lambda served, corpus: served >= 0.5,
        ">= 0.5",
        persons=2,
    ),
    Kind(
        "lead_by_hand",
        "lead_by_hand",
        (
            "a mother tows her child along by the wrist",
            "someone guides a friend through a crowd, fingers clasped",
            "a girl drags her brother forward by the hand",
        ),
        "walking the same way hand in hand (frames)",
        led_by_hand,
        lambda served, corpus: served >= 0.3,
        ">= 0.3",
        persons=2,
    ),
    Kind(
        "ring_dance",
        "ring_dance",
        (
            "three kids twirl in a linked circle",
            "friends form a chain loop and revolve together",
            "a trio clasps palms in a loop and rotates sideways",
        ),
        "hands held (frames)",
        hands_held,
        lambda served, corpus: served >= 0.5,
        ">= 0.5",
        persons=3,
    ),
    Kind(
        "pick_up",
        "pick_up",
        (
            "someone scoops a parcel up from near their shoes",
            "a man stoops to retrieve a dropped item",
            "a woman gathers a carton from the ground",
        ),
        "lowest wrist (m)",
        lowest_wrist,
        lambda served, corpus: served <= 0.3,
        "<= 0.3 m",
    ),
    Kind(
        "put_down",
        "put_down",
        (
            "a woman deposits a carton at her feet",
            "someone rests a parcel on the ground",
            "a man lays a package down by his shoes",
        ),
        "lowest wrist (m)",
        lowest_wrist,
        lambda served, corpus: served <= 0.3,
        "<= 0.3 m",
    ),
    Kind(
        "throw",
        "throw",
        (
            "a pitcher fires a fastball with his right arm",
            "a boy lets a rock fly from his left hand",
            "someone slings a stone far with the right arm",
        ),
        "peak wrist speed (m/s)",
        peak_wrist_speed,
        lambda served, corpus: served >= 5.0,
        ">= 5 m/s",
    ),
    Kind(
        "catch",
        "catch",
        (
            "someone traps an incoming ball in both palms",
            "a fielder secures a fly ball with two hands",
            "a girl receives a tossed ball in her hands",
        ),
        "both hands up together in front (frames)",
        hands_in_front,
        lambda served, corpus: served >= 0.3,
        ">= 0.3",
    ),
    Kind(
        "carry",
        "carry",
        (
            "a mover walks on bearing a carton in his arms",
            "a woman strides along cradling a parcel",
            "someone moves ahead on foot with a crate clasped at the waist",
        ),
        "walking with the hands a box apart (frames)",
        carrying_walk,
        lambda served, corpus: served >= 0.5,
        ">= 0.5",
    ),
    Kind(
        "push_object",
        "push_object",
        (
            "a man shoves a stalled car ahead",
            "someone forces a heavy cabinet onward",
            "a woman propels a loaded trolley ahead of her",
        ),
        "forward travel, hands in front (m)",
        pushing_travel,
        lambda served, corpus: served >= 0.5,
        ">= 0.5 m",
    ),
    Kind(
        "pull_object",
        "pull_object",
        (
            "a worker reels in a heavy sled while backing up",
            "someone draws a loaded wagon toward them, retreating",
            "a woman backs away gripping and reeling in a trolley",
        ),
        "backward travel, hands in front (m)",
        pulling_travel,
        lambda served, corpus: served >= 0.5,
        ">= 0.5 m",
    ),
    Kind(
        "jumping_jacks",
        "jumping_jacks",
        (
            "an athlete warms up with side-straddle hops",
            "someone springs feet wide with arms overhead and back, over and over",
            "a kid does a set of spread-eagle hops",
        ),
        "jacks (ankles apart, hands over the head)",
        jack_count,
        lambda served, corpus: served >= 2,
        ">= 2",
    ),
    Kind(
        "cheer",
        "cheer",
        (
            "a fan rejoices with fists raised",
            "someone whoops with arms flung skyward",
            "a girl exults, arms in a V above her head",
        ),
        "both wrists above the head (frames)",
        both_wrists_over_head,
        lambda served, corpus: served >= 0.3,
        ">= 0.3",
    ),
    Kind(
        "point",
        "point",
        (
            "a guide gestures toward a spot ahead using his right arm",
            "someone directs attention leftward with the left arm outstretched",
            "a man indicates a place in front of him with his right arm extended",
        ),
        "arm held out level (s)",
        arm_held_level,
        lambda served, corpus: served >= 1.0,
        ">= 1 s",
    ),
    Kind(
        "salute",
        "salute",
        (
            "a soldier honours an officer, right fingertips at the temple",
            "a cadet snaps his right palm to his eyebrow",
            "someone renders an army greeting with the right hand",
        ),
        "right hand at the head (s)",
        right_hand_at_head,
        lambda served, corpus: served >= 0.8,
        ">= 0.8 s",
    ),
    Kind(
        "shrug",
        "shrug",
        (
            "someone hunches the shoulders up, clueless",
            "a woman shows she has no clue, hands open",
            "a man hikes up his shoulders, unsure",
        ),
        "shoulder rise (m)",
        shoulder_rise,
        lambda served, corpus: served >= 0.03,
        ">= 0.03 m",
    ),
    Kind(
        "look_around",
        "look_around",
        (
            "someone scans the surroundings, twisting left and right",
            "a guard surveys the area, head swinging side to side",
            "a lost tourist peers about in every direction",
        ),
        "head turn range (degrees)",
        head_turn_range,
        lambda served, corpus: served >= 90,
        ">= 90 degrees",
    ),
    Kind(
        "sneak",
        "sneak",
        (
            "a burglar creeps ahead hunched low",
            "someone tiptoes forward bent over at the knees",
            "a cat burglar prowls forward keeping his body down",
        ),
        "pelvis height (share of standing)",
        crouch_ratio,
        lambda served, corpus: served <= 0.85,
        "<= 0.85",
    ),
    Kind(
        "limp",
        "limp",
        (
            "an injured runner hobbles forward on a bad left leg",
            "someone staggers ahead, lame in the right leg",
            "a man drags his sore left leg as he goes forward",
        ),
        "stance asymmetry (1 - fewer / more frames)",
        stance_asymmetry,
        lambda served, corpus: served >= 0.12,
        ">= 0.12",
    ),
    Kind(
        "skip",
        "skip",
        (
            "a girl frolics ahead with springy step-hops",
            "a child gambols forward merrily",
            "someone prances ahead, bouncing from foot to foot",
        ),
        "both feet off the floor (frames)",
        flight_share,
        lambda served, corpus: served >= 0.05,
        ">= 0.05",
    ),
    Kind(
        "hop",
        "hop",
        (
            "a child bounces on just the right foot, the other leg tucked up",
            "someone springs up and down on the left foot alone",
            "a girl plays hopscotch, springing on a single foot",
        ),
        "hops with one foot held up",
        one_leg_hops,
        lambda served, corpus: served >= 2,
        ">= 2",
    ),
    Kind(
        "dance",
        "dance",
        (
            "a person boogies alone at a party",
            "a woman jives by herself to a pop song",
            "a man busts some moves on the dance floor",
        ),
        "wrist motion staying in place (m/s)",
        motion_in_place,
        lambda served, corpus: served >= 0.25,
        ">= 0.25 m/s",
    ),
    Kind(
        "turn",
        "turn",
        (
            "a person rotates a quarter of the way round to the left",
            "someone swivels to face what was on their right",
            "a man wheels round ninety degrees toward his left",
        ),
        "facing change (degrees)",
        turn_amount,
        lambda served, corpus: abs(served - 90) <= 22.5,
        "90 +- 25 %",
    ),
    Kind(
        "sit_chair",
        "sit_chair",
        ("a person takes a seat", "someone settles into an armchair", "a woman plops down onto a stool"),
        "seat height held 1 s (m)",
        seat_height,
        lambda served, corpus: 0.35 <= served <= 0.6,
        "0.35 to 0.6 m",
        duration=6.0,
    ),
    Kind(
        "stand_up",
        "stand_up",
        (
            "a man rises off a bench",
            "someone who was seated gets to their feet",
            "a woman leaves her stool and is upright",
        ),
        "pelvis gain (m)",
        pelvis_gain,
        lambda served, corpus: served >= 0.3,
        ">= 0.3 m",
    ),
    Kind(
        "sit_floor",
        "sit_floor",
        (
            "a child plops down onto the carpet",
            "someone settles onto the rug",
            "a man rests on the ground in a yoga pose",
        ),
        "lowest pelvis (m)",
        lowest_pelvis,
        lambda served, corpus: served < 0.25,
        "< 0.25 m",
        duration=8.0,
    ),
    Kind(
        "lie_down",
        "lie_down",
        ("a person reclines flat on the rug", "someone rests supine on a bed", "a tired man sprawls out on the carpet"),
        "head and pelvis low (m)",
        lying_height,
        lambda served, corpus: served < 0.3,
        "< 0.3 m",
        duration=8.0,
    ),
    Kind(
        "kneel",
        "kneel",
        (
            "a knight genuflects before the queen",
            "someone proposes, down on bended knee",
            "a worshipper prays with kneecaps on the floor",
        ),
        "lowest knee (m)",
        lowest_knee,
        lambda served, corpus: served < 0.1,
        "< 0.1 m",
        duration=6.0,
    ),
    Kind(
        "crawl",
        "crawl",
        (
            "a baby creeps across the carpet",
            "a soldier moves ahead on palms and knees",
            "someone scrabbles along the rug like a toddler",
        ),
        "travel on all fours (m)",
        travel_on_all_fours,
        lambda served, corpus: served >= 0.3,
        ">= 0.3 m",
    ),
    Kind(
        "fall",
        "fall",
        (
            "a skater wipes out and picks himself up",
            "someone tumbles to the pavement and recovers",
            "a woman slips, hits the deck and rises",
        ),
        "fall-and-rise margin (m)",
        fall_and_rise,
        lambda served, corpus: served > 0,
        "head < 0.6 m, then > 1.3 m",
        duration=6.0,
    ),
    Kind(
        "stumble",
        "stumble",
        (
            "a walker stubs a toe on a kerb and totters on",
            "someone strolling catches a foot on a rock and staggers",
            "a hiker falters mid-stride yet continues",
        ),
        "lean while walking (rad)",
        lean_while_walking,
        lambda served, corpus: served >= 0.3,
        ">= 0.3 rad",
    ),
)

# The kinds worded with verbs the corpus never uses (checked on the generator's texts of 2026-12-21, and
# on the wider wording of commit 70286ab): how far the text conditioning generalises beyond the training
# vocabulary. Keep these words out of the corpus, or the check stops measuring generalisation.
UNSEEN_WORDING = {
    "walk": ("a man trudges forward", "someone plods ahead", "a person scurries forward"),
    "run": ("a woman zooms forward on foot", "someone scampers ahead at top speed", "a man hurtles forward"),
    "jump": ("a kid pops up off the floor", "the man vaults straight up", "someone launches upward off the ground"),
    "squat": (
        "a woman dips down low and comes up",
        "the man gets low by bending his legs",
        "someone lowers the hips toward the floor and rises",
    ),
    "wave": (
        "a girl hails a friend with her hand up high",
        "someone salutes a friend, hand up over the head",
        "a man signals to a friend with a raised hand",
    ),
    "shake_hands": (
        "two diplomats grip palms to close an agreement",
        "a coach and a player pump hands after the match",
        "two neighbours exchange a handclasp",
    ),
    "high_five": (
        "two players swat palms together above their heads",
        "a pair of buddies clap palms high in triumph",
        "two sprinters celebrate with an overhead palm slap",
    ),
    "hug": (
        "two siblings squeeze each other in a tight clinch",
        "reunited friends cling to one another",
        "two teammates share a bear hug",
    ),
    "push": (
        "a bully jostles a boy hard in the chest",
        "a player barges an opponent away with both palms",
        "someone rams both hands into another's torso",
    ),
    "hand_over": (
        "a courier delivers a parcel into a client's hands",
        "a girl offers her brother a toy and he takes it",
        "a clerk slides a ticket into a traveller's palm",
    ),
    "help_up": (
        "a woman hoists her seated pal off the carpet",
        "a man heaves a squatting buddy upright",
        "somebody tugs a seated friend onto their feet",
    ),
    "dance_hand_in_hand": (
        "two people twirl with palms pressed together",
        "a duo boogies clutching fingers",
        "partners shimmy while linking palms",
    ),
    "carry_together": (
        "two guys tote a canoe together",
        "a couple hauls a mattress down the hall",
        "two people ferry a crate side to side",
    ),
    "pass_object": (
        "a boy pitches a ball that his sister snags",
        "someone flings keys and a pal snatches them",
        "a man hurls a pillow and a woman grabs it midair",
    ),
    "wrestle": (
        "two men tussle in a clinch",
        "a pair scuffle and shove in a tight clinch",
        "two siblings roughhouse, clutching each other",
    ),
    "lead_by_hand": (
        "a dad tows his son by the wrist",
        "someone drags a pal forward by the fingers",
        "a girl steers her friend along clutching a palm",
    ),
    "ring_dance": (
        "four kids twirl in a linked loop",
        "a trio revolves in a chain of clasped palms",
        "friends spin around in a linked hoop",
    ),
    "pick_up": (
        "a girl recovers her fallen purse from the tiles",
        "the man hoicks a sack up from the pavement",
        "somebody fetches a crate resting on the deck",
    ),
    "put_down": (
        "a worker unloads a crate onto the tiles",
        "the girl parks her bag by her toes",
        "someone gently deposits a parcel onto the pavement",
    ),
    "throw": (
        "a quarterback rifles a pass with his right hand",
        "a girl whips a snowball with her left arm",
        "someone catapults a rock using the right arm",
    ),
    "catch": (
        "a goalie gathers in a shot against his chest",
        "someone nabs a falling ball with two hands",
        "a boy intercepts a lobbed ball between his palms",
    ),
    "carry": (
        "a courier paces on with a parcel hugged to his chest",
        "someone marches onward bearing a heavy crate",
        "a girl wanders along clasping a carton at waist height",
    ),
    "push_object": (
        "a worker rams a heavy crate onward",
        "someone budges a stuck wagon ahead",
        "a man inches behind a dresser, driving it on with his palms",
    ),
    "pull_object": (
        "a sailor winches a crate toward him, stepping back",
        "someone reels a cart in, retreating",
        "a girl brings a sledge toward herself while backpedalling",
    ),
    "jumping_jacks": (
        "a man bounces open and shut like a starfish",
        "a trainee springs legs wide then narrow",
        "someone warms up with scissor hops, hands meeting high",
    ),
    "cheer": (
        "a supporter hollers in triumph with arms aloft",
        "the boy goes wild with hands high after a win",
        "someone roots for the team, fists thrust skyward",
    ),
    "point": (
        "a tour guide aims her left forefinger at a landmark leftward",
        "a boy shows the way, right arm outstretched",
        "someone singles out a spot rightward with an extended right arm",
    ),
    "salute": (
        "a recruit stands rigid, right palm flat against the cap brim",
        "a scout pays respect with the right hand flat at the temple",
        "an officer acknowledges the troops, right fingers touching the forehead",
    ),
    "shrug": (
        "a teen acts baffled, shoulders hiked up and palms open",
        "someone conveys indifference with a quick hike",
        "a boy plays dumb, raising his shoulders to his ears",
    ),
    "look_around": (
        "a sentry sweeps her gaze from side to side",
        "a nervous man checks over both shoulders",
        "a kid glances about, swivelling his head",
    ),
    "sneak": (
        "a spy stalks ahead stooped down",
        "a thief slinks forward in a low hunch",
        "someone inches ahead stealthily, knees deeply flexed",
    ),
    "limp": (
        "a wounded soldier hobbles along, his right knee aching",
        "a woman lurches forward nursing a twisted left ankle",
        "someone drags a lame leg while heading forward",
    ),
    "skip": (
        "a boy trips along lightly on bouncy feet",
        "a kid bounds forward, step-hop, step-hop",
        "a little girl capers ahead happily",
    ),
    "hop": (
        "a boy springs repeatedly on his right foot alone",
        "a woman bounds on a single leg, the other one lifted",
        "someone balances on one foot and bobs up into the air again and again",
    ),
    "dance": (
        "a teen shakes it to a catchy tune",
        "someone rocks out alone at a club",
        "a girl jams to her favourite song by herself",
    ),
    "turn": (
        "a soldier pivots a quarter circle leftward",
        "a girl rotates her body to face the right",
        "someone swings round a quarter revolution to the left",
    ),
    "sit_chair": ("a man perches on a stool", "someone parks herself on a bench", "the woman drops into a recliner"),
    "stand_up": (
        "an old man hoists himself off the sofa",
        "someone springs upright from a bench",
        "a girl climbs out of her armchair",
    ),
    "sit_floor": (
        "a kid squats onto his bottom on the rug",
        "a yogi assumes a lotus pose on a mat",
        "someone plunks down on the lawn",
    ),
    "lie_down": (
        "a man stretches out supine on a mat",
        "someone reclines on the lawn, face to the sky",
        "a woman flops onto her back on the carpet",
    ),
    "kneel": (
        "a knight genuflects, his left knee touching down",
        "someone bends a knee to propose",
        "a gardener gets onto his kneecaps",
    ),
    "crawl": (
        "a toddler creeps over the rug",
        "a soldier slithers ahead on elbows and kneecaps",
        "someone scuttles on palms and kneecaps",
    ),
    "fall": (
        "a man takes a tumble and rights himself",
        "someone wipes out, then recovers",
        "a skier topples onto the snow and rises",
    ),
    "stumble": (
        "a jogger stubs a toe and staggers on",
        "someone falters mid-stride and carries on",
        "a man totters after catching his shoe on a kerb",
    ),
}
UNSEEN_KINDS = tuple(replace(kind, prompts=UNSEEN_WORDING[kind.name]) for kind in KINDS)


def corpus_median(kind: Kind, fps: int, clips: int = CORPUS_CLIPS) -> float:
    """The kind's quantity on fresh clips of the corpus generator (numpy only), their median; a kind
    worded otherwise (UNSEEN_KINDS) shares its reference, so it is drawn once."""
    return _generator_median(replace(kind, prompts=()), fps, clips)


@functools.cache
def _generator_median(kind: Kind, fps: int, clips: int) -> float:
    from model.data.preview import scene_from_generator

    return statistics.median(
        kind.measure(kind.measured(scene_from_generator(kind.corpus_kind, seed, fps).joints), fps)
        for seed in range(clips)
    )


def kind_row(kind: Kind, values: list[float], reference: float, guidance: float) -> dict:
    served = statistics.median(values)
    return {
        "kind": kind.name,
        "quantity": kind.quantity,
        "guidance": guidance,
        "served_median": served,
        "served_min": min(values),
        "served_max": max(values),
        "corpus_median": reference,
        "goal": kind.goal_text,
        "met": kind.goal(served, reference),
    }


def format_rows(rows: list[dict]) -> str:
    lines = [
        "| kind | quantity | guidance | served median (min-max) | corpus median | goal | met |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['kind']} | {r['quantity']} | {r['guidance']:g} | {r['served_median']:.2f} "
            f"({r['served_min']:.2f}-{r['served_max']:.2f}) | {r['corpus_median']:.2f} | {r['goal']} | "
            f"{'yes' if r['met'] else 'no'} |"
        )
    return "\n".join(lines)


def probe_rates(rows: list[dict]) -> str:
    """The pass rates of run_probes' rows, single-person and multi-person probes apart."""
    rates = []
    for label, single in (("single-person", True), ("multi-person", False)):
        group = [r for r in rows if (r["persons"] == 1) == single]
        passes, trials = pass_count(group)
        rates.append(f"{label} {passes / max(1, trials):.1%}")
    return ", ".join(rates)
