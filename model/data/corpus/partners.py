"""Partner kinds whose people hold on to each other: helping someone up off the floor, dancing hand in
hand, carrying a long object together, tossing something to a partner, wrestling, leading someone by the
hand, and a group holding hands in a ring. Built like model/data/corpus/interactions.py (people in role
order, `finish` shuffles them and writes the text from the facts); the pair kinds register themselves in
its PAIRS (the package imports this module), the ring is in groups.GROUPS; the texts are scene_text's
writers.

Contacts are exact: where two hands hold each other, both wrists are sent (rig reach 1) to one world
point per frame, midway between the two shoulders and bounded so both arms reach it with the elbows
bent (`grip_points`), a centimetre or two apart along the line between the people. A hand on a partner's
body reaches for the partner's posed joints (posed first), as interactions.hug does.
"""
from __future__ import annotations

import numpy as np

from model.data.corpus.actions import blend_arm
from model.data.corpus.clip import Clip
from model.data.corpus.interactions import (
    PAIRS,
    RAMP,
    SETTLE,
    Route,
    add,
    arm_length,
    clip_length,
    final_pose,
    finish,
    lean_in,
    meet,
    random_turn,
    reach_pole,
    reach_to,
    route_progress,
    route_walk,
    shift_pelvis,
    travel,
    turn_word,
    two_people,
    walk_clip_length,
    walk_frames,
    walk_path,
    walk_to,
    who_walks,
)
from model.data.corpus.rig import (
    LEFT,
    OUTWARD,
    RIGHT,
    SHOULDER,
    SIDES,
    Body,
    Stance,
    Traits,
    concat,
    forward_xz,
    keyframes,
    left_xz,
    stand,
    window,
)
from model.skeleton import JOINT_INDEX, standing_pelvis_height

NECK = JOINT_INDEX["neck"]
GRIP_GAP = 0.015  # each held wrist this far from the shared grip point, toward its own body
CROSSED = [(LEFT, RIGHT), (RIGHT, LEFT)]  # face to face, my left hand takes the partner's right


def shoulders(body: Body) -> np.ndarray:
    """(T, 2, 3) world shoulders [left, right] of a body as its controls stand now."""
    return final_pose(body)[1][:, list(SHOULDER)]


def grip_points(a: np.ndarray, b: np.ndarray, arm: float, drop) -> np.ndarray:
    """(T, 3) where two hands from shoulders a and b (T, 3) meet: midway, `drop` (scalar or (T,)) below
    the shoulders' mean height, less where the arms (length `arm`) could not reach that low."""
    half = 0.5 * np.linalg.norm(b - a, axis=-1)
    lowest = np.sqrt(np.maximum((0.92 * arm) ** 2 - half ** 2, 0.0))
    point = 0.5 * (a + b)
    point[:, 1] -= np.minimum(drop, lowest)
    return point


def hold_hands(bodies: list[Body], index: tuple[int, int], sides: tuple[int, int], weight, drop,
               ends=None) -> None:
    """Hand `sides[0]` of bodies[index[0]] holds hand `sides[1]` of bodies[index[1]] where `weight` (T,)
    is 1. ends: the two bodies' shoulders (T, 2, 3) if already posed."""
    a, b = (bodies[i] for i in index)
    ends = ends or (shoulders(a), shoulders(b))
    point = grip_points(ends[0][:, sides[0]], ends[1][:, sides[1]], min(arm_length(a), arm_length(b)), drop)
    apart = ends[1][:, sides[1]] - ends[0][:, sides[0]]
    apart /= np.maximum(np.linalg.norm(apart, axis=-1, keepdims=True), 1e-9)
    reach_to(a, sides[0], point - GRIP_GAP * apart, weight, pole=reach_pole(sides[0]))
    reach_to(b, sides[1], point + GRIP_GAP * apart, weight, pole=reach_pole(sides[1]))


def _unit(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _at_height(xz, y) -> np.ndarray:
    return np.stack([xz[..., 0], np.broadcast_to(y, xz.shape[:-1]), xz[..., 1]], -1)


# ---------------------------------------------------------------- helping someone up
def help_up(rng: np.random.Generator, fps: int) -> Clip:
    """One sits on the floor, knees up; the other walks up, bends and reaches down, they take hands and
    the helper pulls, leaning back, while the sitter rolls forward over the feet and stands up."""
    traits = two_people(rng)
    helper_t, sitter_t = traits
    s = sitter_t.scale
    size = 0.5 * (helper_t.scale + s)
    centre, yaw = rng.uniform(-2.0, 2.0, 2), float(rng.uniform(-np.pi, np.pi))
    standing = Stance.neutral(centre, yaw, sitter_t)  # where the sitter's feet are, and will stand
    seat = centre - s * rng.uniform(0.36, 0.42) * forward_xz(yaw)
    goal = centre + size * rng.uniform(0.52, 0.58) * forward_xz(yaw)
    away = rng.uniform(1.5, 3.0)
    start = goal + away * forward_xz(yaw + rng.uniform(-0.8, 0.8))
    heading = float(np.arctan2(*(goal - start)))
    t0, speed = int(rng.uniform(0.0, 0.6) * fps), float(rng.uniform(0.95, 1.3))
    arrival = t0 + walk_frames(float(np.linalg.norm(goal - start)), speed, fps) + SETTLE * fps
    hand = str(rng.choice(["right", "left", "both"], p=[0.55, 0.2, 0.25]))
    pairs = CROSSED if hand == "both" else [(SIDES.index(hand), 1 - SIDES.index(hand))]  # straight across
    grip = arrival + rng.uniform(0.2, 0.5) * fps  # the wrists meet
    pull = grip + rng.uniform(0.3, 0.5) * fps
    rise = rng.uniform(1.3, 1.9) * fps
    release = pull + rise + rng.uniform(0.3, 0.7) * fps
    frames = clip_length(release + rng.uniform(0.8, 1.5) * fps)
    t = np.arange(frames)

    helper = walk_to(helper_t, Stance.neutral(start, heading, helper_t), goal, frames, fps, t0, speed, rng,
                     end_yaw=yaw + np.pi)
    bend = keyframes(t, [grip - 1.2 * fps, grip, pull, pull + 0.6 * rise, pull + rise], [0, 1, 1, 0.2, 0])
    add(helper, "spine", np.array([rng.uniform(0.7, 0.85), 0.0, 0.0]), bend)
    add(helper, "pelvis_tilt", np.array([0.3, 0.0, 0.0]), bend)
    add(helper, "neck", np.array([0.25, 0.0, 0.0]), bend)
    helper.pelvis[:, 1] -= helper_t.scale * rng.uniform(0.06, 0.1) * bend  # knees bend a little
    heave = window(frames, pull - 0.1 * fps, pull + rise, 0.4 * fps)  # leaning back against the pull
    lean_in(helper, -0.06 * helper_t.scale, bend + 0.6 * heave)
    add(helper, "spine", np.array([-0.15, 0.0, 0.0]), heave)

    sitter = stand(standing, frames, fps, sitter_t, rng)
    up_xz = keyframes(t, [pull, pull + 0.5 * rise, pull + rise], [0.0, 0.75, 1.0])
    up_y = keyframes(t, [pull, pull + 0.45 * rise, pull + rise], [0.0, 0.35, 1.0])
    sitter.pelvis[:, [0, 2]] = seat + (sitter.pelvis[:, [0, 2]] - seat) * up_xz[:, None]
    low = s * rng.uniform(0.18, 0.21)
    sitter.pelvis[:, 1] = low + (sitter.pelvis[:, 1] - low) * up_y
    roll = keyframes(t, [pull, pull + 0.45 * rise, pull + rise], [0.0, 1.0, 0.0])
    seated = 1.0 - up_y
    add(sitter, "pelvis_tilt", np.array([0.75, 0.0, 0.0]), roll)
    add(sitter, "spine", np.array([0.4, 0.0, 0.0]), seated)  # leaning forward to the helper
    add(sitter, "spine", np.array([0.3, 0.0, 0.0]), roll)
    add(sitter, "neck", np.array([-0.35, 0.0, 0.0]), seated)  # looking up at the helper
    sitter.knee_splay += 0.2 * seated[:, None]
    reaching = window(frames, grip - 0.6 * fps, release + 0.5 * fps, 0.5 * fps)
    bodies = [helper, sitter]
    ends = (shoulders(helper), shoulders(sitter))
    for a, b in pairs:
        hold_hands(bodies, (0, 1), (a, b), reaching, size * 0.12, ends=ends)
    hands = ["both", "both"] if hand == "both" else [SIDES[pairs[0][0]], SIDES[pairs[0][1]]]
    facts = {"roles": ["helper", "sitter"], "hands": hands, "contact": [int(grip), int(release)],
             "rise": [int(pull), int(pull + rise)]}
    return finish(rng, "help_up", bodies, facts, fps, per_person=("roles", "hands"))


# ---------------------------------------------------------------- dancing hand in hand
def dance_hand_in_hand(rng: np.random.Generator, fps: int) -> Clip:
    """Face to face holding both hands (or one pair: my right, the partner's left), swaying together
    from side to side on the beat, stepping side to side together, or turning around together."""
    traits = two_people(rng)
    size = 0.5 * (traits[0].scale + traits[1].scale)
    gap = size * rng.uniform(0.55, 0.65)
    move = str(rng.choice(["sway", "step", "turn"]))
    walks = who_walks(rng, (0.2, 0.15, 0.15, 0.5)) if move == "sway" else [False, False]
    build, arrival = meet(rng, fps, traits, gap, walks)
    join = max(arrival, rng.uniform(0.4, 0.8) * fps)
    start = join + rng.uniform(0.4, 0.8) * fps
    beat = 60.0 / rng.uniform(90, 125) * fps
    count = int(rng.integers(2, 5))  # sways, steps to a side, or half turns
    length = count * 2 * beat if move != "turn" else count * rng.uniform(1.2, 1.8) * fps
    frames = clip_length(start + length + (SETTLE + rng.uniform(0.4, 1.2)) * fps)
    bodies = build(frames)
    t = np.arange(frames)
    yaw = float(bodies[0].yaw[int(start)])
    direction = None
    if move == "sway":  # the same world direction for both: one's left is the other's right
        on = window(frames, start - 0.3 * beat, start + length + 0.3 * beat, 0.6 * beat)
        sway = np.sin(np.pi * np.clip(t - start, 0, length) / beat)
        for body in bodies:
            shift_pelvis(body, (body.scale * rng.uniform(0.04, 0.06) * sway)[:, None] * left_xz(yaw), on)
            body.pelvis[:, 1] -= body.scale * 0.02 * on * np.abs(sway)
            add(body, "pelvis_tilt", np.array([0.0, -0.08, 0.0]), on * sway * np.sign(np.cos(body.yaw - yaw)))
    else:
        centre = 0.5 * (bodies[0].pelvis[int(start), [0, 2]] + bodies[1].pelvis[int(start), [0, 2]])
        moving = int(length)
        u = travel(moving, 0.3 * fps)
        if move == "step":  # out to the first one's left and back, then to the right and back ...
            reach = size * rng.uniform(0.25, 0.4)
            keys = np.arange(2 * count + 1) * beat
            values = reach * np.array([0.0] + [[1.0, 0.0, -1.0, 0.0][i % 4] for i in range(2 * count)])
            offset = keyframes(np.arange(moving), keys, values)[:, None] * left_xz(yaw)
        else:
            direction = float(rng.choice([-1.0, 1.0]))  # +1: counterclockwise seen from above
            sweep = direction * np.pi * count * u
        for k, body in enumerate(bodies):
            stance = body.stance(int(start))
            if move == "step":
                path, facing = stance.xz + offset, np.full(moving, stance.yaw)
            else:
                angle = yaw + np.pi * (1 - k) + sweep  # bearing of the person from the centre
                path = centre + 0.5 * gap * forward_xz(angle)
                facing = angle + np.pi
            bodies[k] = walk_path(traits[k], stance, path, facing, frames - int(start), fps, rng)
            bodies[k] = _joined(body, bodies[k], int(start))
    holding = str(rng.choice(["both", "right", "left"], p=[0.6, 0.2, 0.2]))
    pairs = CROSSED if holding == "both" else [(SIDES.index(holding), 1 - SIDES.index(holding))]
    held = window(frames, join - 0.5 * fps, frames + fps, 0.5 * fps)
    for a, b in pairs:
        hold_hands(bodies, (0, 1), (a, b), held, size * rng.uniform(0.25, 0.35))
    hands = ["both", "both"] if holding == "both" else [SIDES[pairs[0][0]], SIDES[pairs[0][1]]]
    facts = {"roles": ["dancer", "dancer"], "hands": hands, "move": move, "count": count,
             "direction": None if direction is None else "counterclockwise" if direction > 0 else "clockwise",
             "contact": [int(join), frames - 1]}
    return finish(rng, "dance_hand_in_hand", bodies, facts, fps, per_person=("roles", "hands"))


def _joined(before: Body, after: Body, at: int) -> Body:
    """`before` up to frame `at`, then `after` (which starts from before's stance at `at`)."""
    return concat([before.slice(0, at), after])


# ---------------------------------------------------------------- carrying a long object together
CARRIED = ("table", "bench", "long board", "plank", "ladder", "long box")


def carry_together(rng: np.random.Generator, fps: int) -> Clip:
    """A long object between two people facing each other, each holding an end with both hands at waist
    height: one walks backward, the other forward, the same way at the same pace, so the object (and
    the distance between them) stays rigid."""
    traits = two_people(rng)
    gap = rng.uniform(1.4, 2.0)  # pelvis to pelvis
    speed = rng.uniform(0.5, 0.8)
    distance = speed * rng.uniform(3.0, 6.0)
    route = Route(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi))
    t0 = int(rng.uniform(0.3, 0.8) * fps)
    walking = t0 + walk_frames(distance, speed, fps)
    stops = bool(rng.random() < 0.6)
    frames = walk_clip_length(rng, fps, walking, stops, stand=(0.3, 1.2), cut=(0.5, 1.5))
    u = route_progress(fps, distance, speed, t0, frames)
    bodies, ends = [], []
    width = rng.uniform(0.34, 0.46)
    for k, (ahead, turned) in enumerate(((gap, np.pi), (0.0, 0.0))):  # backward walker first, in front
        xz, heading = route.at(u + ahead)
        facing = heading + turned
        stance = Stance.neutral(xz[0], float(facing[0]), traits[k])
        moving = slice(t0, walking)
        bodies.append(walk_path(traits[k], stance, xz[moving], facing[moving], frames, fps, rng, t0))
        s = traits[k].scale
        end = xz + s * rng.uniform(0.25, 0.3) * forward_xz(facing)
        ends.append((end, facing, standing_pelvis_height(s) + s * rng.uniform(0.06, 0.12)))
    for body, (end, facing, height) in zip(bodies, ends):
        for side in (LEFT, RIGHT):
            grip = end + (0.5 * width * OUTWARD[side])[None] * left_xz(facing)
            reach_to(body, side, _at_height(grip, height), np.ones(frames), pole=reach_pole(side))
    facts = {"roles": ["carrier", "carrier"], "backward": [True, False], "object": str(rng.choice(CARRIED)),
             "stops": stops}
    return finish(rng, "carry_together", bodies, facts, fps, per_person=("roles", "backward"))


# ---------------------------------------------------------------- tossing something to a partner
def _keyed_arm(body: Body, side: int, times, wrists, poles, weight) -> None:
    """Blend one arm through chest-frame wrist keyframes (K, 3) (left-arm x, mirrored for the right)."""
    t = np.arange(body.frames)
    mirror = np.array([OUTWARD[side], 1.0, 1.0])
    blend_arm(body, side, weight, keyframes(t, times, np.asarray(wrists) * mirror),
              keyframes(t, times, np.asarray(poles) * mirror))


THROWS = {  # chest-frame wrist keyframes of the left arm (x outward): hold, wind-up, release, follow-through
    "underhand": ([0.0, -0.3, 0.25], [0.1, -0.45, -0.2], [0.0, -0.15, 0.42], [0.02, 0.1, 0.4]),
    "overhand": ([0.0, -0.3, 0.25], [0.12, 0.3, -0.12], [0.02, 0.22, 0.38], [-0.1, -0.25, 0.3]),
}


def pass_object(rng: np.random.Generator, fps: int) -> Clip:
    """One tosses something underhand (or throws it overhand, farther) to the other, who raises both
    hands to where it arrives, catches it and brings it in to the chest."""
    traits = two_people(rng)
    style = str(rng.choice(list(THROWS)))
    gap = rng.uniform(1.6, 2.4) if style == "underhand" else rng.uniform(2.4, 3.4)
    build, _ = meet(rng, fps, traits, gap, [False, False])
    hand = RIGHT if rng.random() < 0.8 else LEFT
    windup = rng.uniform(0.6, 1.2) * fps
    release = windup + rng.uniform(0.45, 0.6) * fps
    flight = rng.uniform(0.6, 0.85) * fps if style == "underhand" else rng.uniform(0.45, 0.6) * fps
    catch = release + flight
    frames = clip_length(catch + rng.uniform(1.2, 2.0) * fps)
    giver, receiver = build(frames)
    keys = THROWS[style]
    times = [windup - 0.5 * fps, windup + 0.25 * fps, release, release + 0.25 * fps]
    pole = [0.3, -1.0, -0.3]
    _keyed_arm(giver, hand, times, keys, [pole] * 4, window(frames, -1, release + 0.8 * fps, 0.4 * fps))
    swing = window(frames, windup, release + 0.3 * fps, 0.25 * fps)
    add(giver, "spine", np.array([0.1, 0.0, -0.25 * OUTWARD[hand]]), swing)  # the throwing shoulder leads
    lean_in(giver, 0.05 * traits[0].scale, swing)
    # The receiver's hands go up to meet it in front of the chest or face and bring it in.
    c = int(catch)
    towards = _unit(giver.pelvis[c, [0, 2]] - receiver.pelvis[c, [0, 2]])
    chest = shoulders(receiver)[c].mean(0)
    point = chest + np.array([0.0, rng.uniform(-0.05, 0.15), 0.0]) + 0.32 * np.array([towards[0], 0.0, towards[1]])
    side = np.array([towards[1], 0.0, -towards[0]])  # across the receiver's body
    up = window(frames, catch - 0.5 * fps, catch + 0.25 * fps, 0.4 * fps)
    for arm in (LEFT, RIGHT):
        offset = rng.uniform(0.05, 0.08) * side * (1 if arm == LEFT else -1)
        reach_to(receiver, arm, np.tile(point - offset, (frames, 1)), up, pole=np.array([OUTWARD[arm], -1.0, -0.2]))
        blend_arm(receiver, arm, window(frames, catch, frames + fps, 0.4 * fps),
                  np.array([-0.1 * OUTWARD[arm], -0.28, 0.22]), reach_pole(arm))
    facts = {"roles": ["giver", "receiver"], "hands": [SIDES[hand], "both"], "style": style,
             "contact": [int(release), c]}
    return finish(rng, "pass_object", [giver, receiver], facts, fps, per_person=("roles", "hands"))


# ---------------------------------------------------------------- wrestling
def wrestle(rng: np.random.Generator, fps: int) -> Clip:
    """Grappling close up: both bent forward on bent knees, hands on each other's shoulders, pushing
    back and forth while circling around each other."""
    traits = two_people(rng)
    size = 0.5 * (traits[0].scale + traits[1].scale)
    gap = size * rng.uniform(0.56, 0.72)
    direction = float(rng.choice([-1.0, 1.0]))
    engage = rng.uniform(0.5, 0.9) * fps
    moving = int(rng.uniform(3.0, 6.0) * fps)
    frames = clip_length(engage + moving + (SETTLE + rng.uniform(0.3, 0.8)) * fps)
    t0 = int(engage + 0.3 * fps)
    u = np.concatenate([np.zeros(t0), travel(moving, 0.6 * fps), np.ones(frames)])[:frames]
    theta = rng.uniform(-np.pi, np.pi) + direction * rng.uniform(0.8, 2.5) * u
    period = rng.uniform(1.4, 2.4) * fps
    shove = rng.uniform(0.15, 0.3) * np.sin(2 * np.pi * np.maximum(np.arange(frames) - t0, 0) / period)
    shove *= window(frames, t0, t0 + moving, 0.5 * fps)
    centre = rng.uniform(-2, 2, 2) + shove[:, None] * forward_xz(theta)
    bodies = []
    for k in range(2):
        angle = theta + np.pi * k
        path = centre + 0.5 * gap * forward_xz(angle)
        stance = Stance.neutral(path[0], float(angle[0] + np.pi), traits[k])
        span = slice(t0, t0 + moving)
        bodies.append(walk_path(traits[k], stance, path[span], angle[span] + np.pi, frames, fps, rng, t0))
    crouch = window(frames, engage - 0.6 * fps, frames + fps, 0.5 * fps)
    for body in bodies:
        body.pelvis[:, 1] -= body.scale * rng.uniform(0.06, 0.1) * crouch
        add(body, "spine", np.array([rng.uniform(0.2, 0.3), 0.0, 0.0]), crouch)
        add(body, "pelvis_tilt", np.array([0.15, 0.0, 0.0]), crouch)
        add(body, "neck", np.array([-0.2, 0.0, 0.0]), crouch)
    grab = window(frames, engage - 0.4 * fps, frames + fps, 0.4 * fps)
    # Hands on the shoulders: pose the second, put the first's hands on it, pose the first, then the second's.
    people = list(bodies)
    for me, partner in ((0, 1), (1, 0)):
        posed, joints, _ = final_pose(bodies[partner])
        if partner == 0:
            people[0] = posed
        back = bodies[me].pelvis - joints[:, 0]  # from the partner toward me: the front of their shoulder
        back[:, 1] = 0.0
        back /= np.maximum(np.linalg.norm(back, axis=-1, keepdims=True), 1e-9)
        for side in (LEFT, RIGHT):
            across = joints[:, SHOULDER[1 - side]]  # my left hand on the partner's right shoulder
            target = across + 0.035 * back + np.array([0.0, 0.025, 0.0])
            reach_to(bodies[me], side, target, grab, pole=np.array([0.6 * OUTWARD[side], -1.0, -0.2]))
    facts = {"roles": ["wrestler", "wrestler"],
             "direction": "counterclockwise" if direction > 0 else "clockwise", "contact": [int(engage), frames - 1]}
    return finish(rng, "wrestle", people, facts, fps)


# ---------------------------------------------------------------- leading someone by the hand
def lead_by_hand(rng: np.random.Generator, fps: int) -> Clip:
    """The leader walks a step ahead, a hand held back; the follower, a little to that side behind,
    holds it with the opposite hand reached forward. Both follow the same route at the same pace."""
    traits = two_people(rng)
    size = 0.5 * (traits[0].scale + traits[1].scale)
    side = RIGHT if rng.random() < 0.5 else LEFT  # the leader's hand
    behind, lateral = size * rng.uniform(0.55, 0.75), OUTWARD[side] * size * rng.uniform(0.3, 0.4)
    speed = rng.uniform(0.9, 1.3)
    distance = speed * rng.uniform(3.0, 6.0)
    turn = random_turn(rng)
    route = Route(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi), turn, rng.uniform(0.3, 0.6) * distance,
                  rng.uniform(2.0, 3.5))
    t0 = int(rng.uniform(0.3, 0.8) * fps)
    walking = t0 + walk_frames(distance, speed, fps)
    stops = bool(rng.random() < 0.6)
    frames = walk_clip_length(rng, fps, walking, stops, stand=(0.3, 1.2), cut=(0.5, 1.5))
    u = route_progress(fps, distance, speed, t0, frames)
    bodies = [route_walk(traits[0], route, u, fps, rng), route_walk(traits[1], route, u - behind, fps, rng,
                                                                      lateral=lateral)]
    add(bodies[0], "spine", np.array([0.0, 0.0, -0.2 * OUTWARD[side]]), np.ones(frames))  # turned back a bit
    hold_hands(bodies, (0, 1), (side, 1 - side), np.ones(frames), size * 0.35)
    facts = {"roles": ["leader", "follower"], "hands": [SIDES[side], SIDES[1 - side]], "turn": turn_word(turn),
             "stops": stops}
    return finish(rng, "lead_by_hand", bodies, facts, fps, per_person=("roles", "hands"))


# ---------------------------------------------------------------- a ring holding hands
def ring_dance(rng: np.random.Generator, fps: int) -> Clip:
    """Three or four people in a ring facing the centre, each holding the neighbours' hands (my right in
    the left of the one on my right), side-stepping around the ring together, then stopping."""
    traits: list[Traits] = [Traits.sample(rng) for _ in range(int(rng.integers(3, 5)))]
    n = len(traits)
    radius = rng.uniform(0.5, 0.6) if n == 3 else rng.uniform(0.58, 0.7)
    speed = rng.uniform(0.35, 0.6)
    direction = float(rng.choice([-1.0, 1.0]))  # +1: counterclockwise seen from above
    t0 = int(rng.uniform(0.6, 1.0) * fps)
    moving = int(rng.uniform(3.0, 6.0) * fps)
    frames = clip_length(t0 + moving + (SETTLE + rng.uniform(0.3, 1.0)) * fps)
    sweep = direction * speed * moving / fps / radius * travel(moving, RAMP * fps)
    centre = rng.uniform(-2, 2, 2)
    start = rng.uniform(-np.pi, np.pi) + 2 * np.pi * np.arange(n) / n
    bodies = []
    for k in range(n):
        angle = start[k] + sweep
        path = centre + radius * forward_xz(angle)
        stance = Stance.neutral(path[0], float(angle[0] + np.pi), traits[k])
        bodies.append(walk_path(traits[k], stance, path, angle + np.pi, frames, fps, rng, t0))
    held = window(frames, 0.2 * t0, frames + fps, 0.4 * t0)
    ends = [shoulders(body) for body in bodies]
    for k in range(n):  # the next one round the ring (counterclockwise) stands on my right
        right = (k + 1) % n
        hold_hands(bodies, (k, right), (RIGHT, LEFT), held, 0.5, ends=(ends[k], ends[right]))
    facts = {"roles": ["dancer"] * n, "direction": "counterclockwise" if direction > 0 else "clockwise"}
    return finish(rng, "ring_dance", bodies, facts, fps)


PAIRS.update({
    "help_up": help_up,
    "dance_hand_in_hand": dance_hand_in_hand,
    "carry_together": carry_together,
    "pass_object": pass_object,
    "wrestle": wrestle,
    "lead_by_hand": lead_by_hand,
})
