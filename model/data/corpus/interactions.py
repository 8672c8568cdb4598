"""Two-person interactions: every generator fn(rng, fps) -> Clip places two people in the world, moves
them with the rig (the gait planner takes every step) and overlays the interaction on the upper body.
Contacts are made by arm IK onto the partner's actual joints, so hands really meet.

Each generator builds its people in role order, then `finish` puts them in a random clip order and
writes the text from the facts: every per-person fact is a list in clip order (roles, hands, who
walks...), so the text and the tests read the same record.
"""
from __future__ import annotations

import numpy as np

from model.data.corpus.actions import blend_arm, bow, wave
from model.data.corpus.clip import Clip, PersonMotion
from model.data.corpus.rig import (
    FOREARM,
    LEFT,
    OUTWARD,
    RIGHT,
    SHOULDER,
    SIDES,
    TOE_HEIGHT,
    UPPER_ARM,
    WRIST,
    Body,
    Stance,
    Traits,
    concat,
    forward_xz,
    left_xz,
    locomote,
    plant,
    pose,
    smoothstep,
    stand,
    window,
)
from model.data.corpus.scene_text import describe
from model.skeleton import JOINT_INDEX, forward_kinematics, rest_offsets

CHEST, HEAD = JOINT_INDEX["spine3"], JOINT_INDEX["head"]
SETTLE = 0.6  # seconds the gait planner runs on after the path stops, so both feet come down
RAMP = 0.9  # seconds to speed up from standing to walking pace (and to slow down to a stop)


# ---------------------------------------------------------------- locomotion blocks
def walk_path(traits: Traits, stance: Stance, path, facing, frames: int, fps: int, rng: np.random.Generator,
              t0: int = 0) -> Body:
    """Stand until frame t0, follow `path` (W, 2) / `facing` (W,) with the gait planner (moved to start
    where the person stands, the heading turned smoothly from the stance's), then stand until `frames`."""
    blocks = []
    if t0 > 0:
        blocks.append(stand(stance, t0, fps, traits, rng))
        stance = blocks[-1].stance()
    path = np.asarray(path, dtype=np.float64)
    path = path - path[0] + stance.xz
    facing = np.unwrap(np.asarray(facing, dtype=np.float64))
    facing = facing - 2 * np.pi * np.round((facing[0] - stance.yaw) / (2 * np.pi))
    facing += (stance.yaw - facing[0]) * (1.0 - smoothstep(np.arange(len(facing)) / (0.5 * fps)))
    settle = int(SETTLE * fps)
    path = np.concatenate([path, np.repeat(path[-1:], settle, 0)])[: frames - t0]
    facing = np.concatenate([facing, np.repeat(facing[-1:], settle)])[: frames - t0]
    phase = float(rng.choice([0.06, 0.56]))  # right or left foot first, from double support
    blocks.append(locomote(path, facing, fps, traits, start=stance, phase=phase))
    if t0 + len(path) < frames:
        blocks.append(stand(blocks[-1].stance(), frames - t0 - len(path), fps, traits, rng))
    return concat(blocks)


def travel(frames: int, ramp: float) -> np.ndarray:
    """(frames,) progress 0 -> 1 with a smooth start and stop: the speed is a trapezoid."""
    progress = np.cumsum(window(frames, 0, frames - 1, ramp))
    return progress / max(progress[-1], 1e-9)


def walk_frames(distance: float, speed: float, fps: int) -> int:
    """Frames a walk of `distance` at cruise `speed` takes, from the first step until the path stops."""
    return max(int(round((distance / speed + RAMP) * fps)), 2)


def walk_to(traits: Traits, stance: Stance, goal_xz, frames: int, fps: int, t0: int, speed: float,
            rng: np.random.Generator, end_yaw: float | None = None) -> Body:
    """Stand until t0, walk straight to goal_xz at `speed`, stop and stand. The heading follows the walk
    and turns to end_yaw while stopping."""
    goal = np.asarray(goal_xz, dtype=np.float64)
    offset = goal - stance.xz
    distance = float(np.linalg.norm(offset))
    count = walk_frames(distance, speed, fps)
    path = stance.xz + travel(count, RAMP * fps)[:, None] * offset
    heading = float(np.arctan2(*offset)) if distance > 1e-6 else stance.yaw
    facing = np.full(count, heading)
    if end_yaw is not None:
        turn = np.angle(np.exp(1j * (end_yaw - heading)))
        facing += turn * smoothstep((np.arange(count) - (count - 0.7 * fps)) / (0.7 * fps))
    return walk_path(traits, stance, path, facing, frames, fps, rng, t0)


class Route:
    """A ground route by arc length u (metres): straight, with one smooth turn of `turn` radians between
    u = turn_at and turn_at + turn_length. Positions and headings at any u, also before its start."""

    def __init__(self, start_xz, heading: float, turn: float = 0.0, turn_at: float = 0.0,
                 turn_length: float = 1.0, length: float = 40.0, step: float = 0.02):
        self.u = np.arange(-10.0, length, step)
        self.heading = heading + turn * smoothstep((self.u - turn_at) / turn_length)
        xz = np.cumsum(forward_xz(self.heading) * step, 0)
        self.xz = xz - np.array([np.interp(0.0, self.u, xz[:, 0]), np.interp(0.0, self.u, xz[:, 1])]) + start_xz

    def at(self, u, lateral=0.0):
        """Positions (..., 2) and headings (...,) at arc lengths u, `lateral` metres to the left."""
        heading = np.interp(u, self.u, self.heading)
        xz = np.stack([np.interp(u, self.u, self.xz[:, 0]), np.interp(u, self.u, self.xz[:, 1])], -1)
        return xz + np.asarray(lateral)[..., None] * left_xz(heading), heading


def route_walk(traits: Traits, route: Route, u, fps: int, rng: np.random.Generator, lateral: float = 0.0) -> Body:
    """Follow `route` at arc lengths u (T,) (standing where u does not change), `lateral` metres to its
    left, facing along it. Starts from standing at u[0]."""
    xz, facing = route.at(u, lateral)
    stance = Stance.neutral(xz[0], float(facing[0]), traits)
    moving = np.flatnonzero(np.abs(np.diff(u)) > 1e-7)
    if len(moving) == 0:
        return stand(stance, len(u), fps, traits, rng)
    t0, t1 = int(moving[0]), int(moving[-1]) + 2
    return walk_path(traits, stance, xz[t0:t1], facing[t0:t1], len(u), fps, rng, t0)


# ---------------------------------------------------------------- overlays on the controls
def add(body: Body, name: str, delta, weight) -> None:
    """body.<name> += weight (T,) * delta (broadcast over frames)."""
    values = getattr(body, name)
    values += np.asarray(weight, dtype=np.float64).reshape((-1,) + (1,) * (values.ndim - 1)) * delta


def reach_to(body: Body, side: int, target, weight, pole=None) -> None:
    """World wrist target (T, 3) of one arm weighted in by `weight` (T,): at 1 the IK lands on it."""
    body.wrist_world[:, side] = target
    body.reach[:, side] = np.maximum(body.reach[:, side], weight)
    if pole is not None:
        blend_arm(body, side, weight, body.wrist[:, side], pole)


def shift_pelvis(body: Body, offset_xz, weight) -> None:
    """Move the pelvis by offset_xz ((T, 2) or (2,)) times `weight` (T,). Where both feet stand still on
    the floor they stay planted and roll (heel or toes up) as the pelvis moves over them; a stepping
    foot is left to the gait planner."""
    w = np.asarray(weight, dtype=np.float64)
    body.pelvis[:, [0, 2]] += w[:, None] * np.broadcast_to(offset_xz, (body.frames, 2))
    toes = body.toes()
    feet = np.concatenate([toes.reshape(body.frames, -1), body.foot_yaw], -1)
    run = np.cumsum(np.r_[True, np.any(np.abs(np.diff(feet, axis=0)) > 1e-9, axis=1)])
    grounded = np.all(np.abs(toes[:, :, 1] - body.scale * TOE_HEIGHT) < 1e-6, axis=1)
    for r in np.unique(run[(w > 0) & grounded]):
        span = np.flatnonzero((run == r) & (w > 0))
        plant(body, toes[span[0]][:, [0, 2]], body.foot_yaw[span[0]], slice(span[0], span[-1] + 1))


def lean_in(body: Body, distance: float, weight) -> None:
    """Shift the weight `distance` forward (negative: back) over the planted feet."""
    shift_pelvis(body, distance * forward_xz(body.yaw), weight)


# ---------------------------------------------------------------- geometry of two people
def final_pose(body: Body) -> tuple[PersonMotion, np.ndarray, np.ndarray]:
    """Pose a body whose controls are final: (its PersonMotion, joints (T, 22, 3), global rotations
    (T, 22, 3, 3)), so a partner can reach for its joints without posing it twice."""
    rotations, root = pose(body)
    joints, global_rot = forward_kinematics(rotations, root, rest_offsets(body.scale))
    return PersonMotion(rotations=rotations, root=root, scale=body.scale), joints, global_rot


def shoulders_at(body: Body, frame: int) -> np.ndarray:
    """(2, 3) world shoulder positions [left, right] at one frame (posing one frame is cheap)."""
    return final_pose(body.slice(frame, frame + 1))[1][0, list(SHOULDER)]


def arm_length(body: Body) -> float:
    return body.scale * (UPPER_ARM + FOREARM)


def meeting_point(bodies: list[Body], sides: tuple[int, int], frame: int, height: float) -> np.ndarray:
    """Where two hands (`sides` of bodies[0] and bodies[1]) meet at `frame`: midway between the two
    shoulders, `height` above them (negative: below), bounded so both arms reach with the elbows bent."""
    ends = [shoulders_at(body, frame)[side] for body, side in zip(bodies, sides)]
    arm = 0.92 * min(arm_length(b) for b in bodies)
    half = 0.5 * float(np.linalg.norm(ends[1] - ends[0]))
    height = np.sign(height) * min(abs(height), np.sqrt(max(arm * arm - half * half, 0.0)))
    return 0.5 * (ends[0] + ends[1]) + np.array([0.0, height, 0.0])


def face_to_face(rng: np.random.Generator, gap: float):
    """Random world placement of two people `gap` apart facing each other: positions and headings."""
    centre = rng.uniform(-2.0, 2.0, size=2)
    heading = float(rng.uniform(-np.pi, np.pi))
    axis = forward_xz(heading)
    return [centre - 0.5 * gap * axis, centre + 0.5 * gap * axis], [heading, heading + np.pi]


def meet(rng: np.random.Generator, fps: int, traits: list[Traits], gap: float, walks: list[bool],
         distance=(1.0, 2.5), lateral: float = 0.0):
    """Plan two people ending face to face `gap` apart (each `lateral` to their own left); those who
    walk come from `distance` metres back. Returns build(frames) -> [Body, Body] and the frame the
    last walker stops at (0 when nobody walks)."""
    goals, yaws = face_to_face(rng, gap)
    goals = [g + lateral * left_xz(y) for g, y in zip(goals, yaws)]
    plans, arrival = [], 0
    for k in range(2):
        if walks[k]:
            away = float(rng.uniform(*distance))
            start = goals[k] - away * forward_xz(yaws[k]) + rng.normal(scale=0.2, size=2)
            yaw = float(np.arctan2(*(goals[k] - start)) + rng.normal(scale=0.2))
            t0, speed = int(rng.uniform(0.0, 0.8) * fps), float(rng.uniform(0.95, 1.4))
            arrival = max(arrival, t0 + walk_frames(float(np.linalg.norm(goals[k] - start)), speed, fps))
            plans.append((Stance.neutral(start, yaw, traits[k]), t0, speed))
        else:
            plans.append((Stance.neutral(goals[k], yaws[k] + rng.normal(scale=0.05), traits[k]), None, None))

    def build(frames: int) -> list[Body]:
        return [stand(stance, frames, fps, traits[k], rng) if t0 is None else
                walk_to(traits[k], stance, goals[k], frames, fps, t0, speed, rng, end_yaw=yaws[k])
                for k, (stance, t0, speed) in enumerate(plans)]
    return build, arrival


def who_walks(rng: np.random.Generator, weights=(0.45, 0.2, 0.2, 0.15)) -> list[bool]:
    """Who walks up before the interaction: both, the first role, the second role, or nobody."""
    return [[True, True], [True, False], [False, True], [False, False]][rng.choice(4, p=list(weights))]


def clip_length(frames: float) -> int:
    """Clips are 2..10 s at 20 fps: 40..200 frames."""
    return int(np.clip(round(frames), 40, 200))


def walk_clip_length(rng: np.random.Generator, fps: int, walking: int, stops: bool, stand, cut) -> int:
    """Frames of a clip whose walk takes `walking` frames: it ends `stand` seconds (a range) after the
    walkers have come to a stop, or is cut `cut` seconds before the stop while they still walk."""
    if stops:
        return clip_length(walking + (SETTLE + rng.uniform(*stand)) * fps)
    return clip_length(walking - rng.uniform(*cut) * fps)


def _unit_xz(v) -> np.ndarray:
    d = np.array([v[0], 0.0, v[2]])
    return d / max(np.linalg.norm(d), 1e-9)


def reach_pole(side: int) -> np.ndarray:
    """Elbow hint of a hand reaching forward at waist to chest height: down, slightly out and back."""
    return np.array([0.15 * OUTWARD[side], -1.0, -0.25])


def finish(rng: np.random.Generator, kind: str, people: list[Body | PersonMotion], facts: dict, fps: int,
           per_person=("roles",)) -> Clip:
    """Pose the bodies (people already posed stay as they are), put them in a random clip order (the
    per-person facts with them) and write the text from the facts."""
    persons = [p.person() if isinstance(p, Body) else p for p in people]
    order = rng.permutation(len(persons))
    facts = {k: [v[i] for i in order] if k in per_person else v for k, v in facts.items()}
    scene, texts = describe(kind, facts, rng)
    return Clip([persons[i] for i in order], scene, texts, kind, fps, facts)


def two_people(rng: np.random.Generator) -> list[Traits]:
    return [Traits.sample(rng) for _ in range(2)]


# ---------------------------------------------------------------- moving together
def approach_each_other(rng: np.random.Generator, fps: int) -> Clip:
    traits = two_people(rng)
    build, arrival = meet(rng, fps, traits, rng.uniform(0.9, 1.6), [True, True], distance=(1.2, 3.0))
    bodies = build(clip_length(arrival + (SETTLE + rng.uniform(0.3, 2.0)) * fps))
    return finish(rng, "approach_each_other", bodies, {"roles": ["walker", "walker"]}, fps)


def random_turn(rng: np.random.Generator, chance: float = 0.5) -> float:
    """A route's turn in radians: none, or left (> 0) / right (< 0) by 30..90 degrees."""
    if rng.random() > chance:
        return 0.0
    return float(rng.choice([-1.0, 1.0]) * rng.uniform(0.5, 1.6))


def turn_word(turn: float):
    return None if turn == 0.0 else "left" if turn > 0 else "right"


def route_progress(fps: int, distance: float, speed: float, t0: int, frames: int) -> np.ndarray:
    """Arc length (frames,) of a walk from standing: still until t0, `distance` at `speed`, still after."""
    count = walk_frames(distance, speed, fps)
    u = np.concatenate([np.zeros(t0), distance * travel(count, RAMP * fps)])
    return np.concatenate([u, np.full(max(frames - len(u), 0), distance)])[:frames]


def walk_side_by_side(rng: np.random.Generator, fps: int) -> Clip:
    traits = two_people(rng)
    spacing, speed = rng.uniform(0.55, 0.9), rng.uniform(0.95, 1.4)
    distance = speed * rng.uniform(3.0, 6.5)
    turn = random_turn(rng)
    route = Route(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi), turn, rng.uniform(0.2, 0.5) * distance,
                  rng.uniform(1.5, 3.0))
    t0 = int(rng.uniform(0.0, 0.6) * fps)
    walking = t0 + walk_frames(distance, speed, fps)
    stops = bool(rng.random() < 0.6)
    frames = walk_clip_length(rng, fps, walking, stops, stand=(0.3, 1.5), cut=(0.5, 1.5))
    u = route_progress(fps, distance, speed, t0, frames)
    bodies = [route_walk(traits[k], route, u, fps, rng, lateral=(0.5 - k) * spacing) for k in range(2)]
    facts = {"roles": ["walker", "walker"], "partner_side": ["right", "left"], "turn": turn_word(turn),
             "stops": stops}
    return finish(rng, "walk_side_by_side", bodies, facts, fps, per_person=("roles", "partner_side"))


def follow(rng: np.random.Generator, fps: int) -> Clip:
    traits = two_people(rng)
    gap, speed = rng.uniform(1.0, 2.0), rng.uniform(0.95, 1.4)
    distance = speed * rng.uniform(3.0, 6.0)
    turn = random_turn(rng)
    route = Route(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi), turn, rng.uniform(0.3, 0.6) * distance,
                  rng.uniform(1.5, 3.0))
    delay = int(rng.uniform(0.3, 1.0) * fps)
    walking = delay + walk_frames(distance, speed, fps)
    stops = bool(rng.random() < 0.5)
    frames = walk_clip_length(rng, fps, walking, stops, stand=(0.3, 1.2), cut=(0.8, 1.6))
    leader = route_progress(fps, distance, speed, 0, frames)
    follower = route_progress(fps, distance, speed, delay, frames) - gap
    bodies = [route_walk(traits[0], route, leader, fps, rng), route_walk(traits[1], route, follower, fps, rng)]
    facts = {"roles": ["leader", "follower"], "turn": turn_word(turn), "stops": stops}
    return finish(rng, "follow", bodies, facts, fps)


def chase(rng: np.random.Generator, fps: int) -> Clip:
    traits = two_people(rng)
    fleer_speed = rng.uniform(2.6, 3.4)
    chaser_speed = fleer_speed + rng.uniform(0.2, 0.5)
    gap, reaction = rng.uniform(2.5, 4.0), int(rng.uniform(0.1, 0.5) * fps)
    # The chaser closes in but must not reach the fleer (1.2 m) before the clip ends.
    frames = clip_length(min(rng.uniform(3.0, 5.0), (gap - 1.2) / (chaser_speed - fleer_speed)) * fps)
    turn = random_turn(rng, 0.4)
    route = Route(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi), 0.6 * turn, rng.uniform(4.0, 8.0),
                  rng.uniform(4.0, 7.0))
    t = np.arange(frames)

    def run(speed, start):
        return np.cumsum(speed * smoothstep((t - start) / (0.9 * fps))) / fps

    u = [run(chaser_speed, reaction) - gap, run(fleer_speed, 0)]
    bodies = [route_walk(traits[k], route, u[k], fps, rng) for k in range(2)]
    facts = {"roles": ["chaser", "fleer"], "turn": turn_word(0.6 * turn)}
    return finish(rng, "chase", bodies, facts, fps)


def circle_each_other(rng: np.random.Generator, fps: int) -> Clip:
    """Side-stepping around the common centre while facing each other."""
    traits = two_people(rng)
    radius, speed = rng.uniform(0.7, 1.2), rng.uniform(0.45, 0.85)
    direction = float(rng.choice([-1.0, 1.0]))  # +1: counterclockwise seen from above
    t0 = int(rng.uniform(0.2, 0.8) * fps)
    moving = int(rng.uniform(3.0, 6.0) * fps)
    frames = clip_length(t0 + moving + (SETTLE + rng.uniform(0.2, 1.0)) * fps)
    sweep = direction * speed * moving / fps / radius * travel(moving, 0.8 * fps)
    theta = rng.uniform(-np.pi, np.pi) + np.concatenate([np.zeros(t0), sweep, np.full(frames - t0 - moving, sweep[-1])])
    centre = rng.uniform(-2, 2, 2)
    crab = rng.uniform(0.0, 0.5)  # turned a little toward the way they go
    bodies = []
    for k in range(2):
        angle = theta + np.pi * k
        path = centre + radius * forward_xz(angle)
        facing = angle + np.pi - direction * crab
        stance = Stance.neutral(path[0], float(facing[0]), traits[k])
        bodies.append(walk_path(traits[k], stance, path[t0:t0 + moving], facing[t0:t0 + moving], frames, fps, rng, t0))
    facts = {"roles": ["circler", "circler"], "direction": "counterclockwise" if direction > 0 else "clockwise"}
    return finish(rng, "circle_each_other", bodies, facts, fps)


# ---------------------------------------------------------------- greetings and contact
def _greeting(rng: np.random.Generator, fps: int, gap: float, walks=None):
    """Two people who end up facing each other `gap` (times their mean size) apart, some walking up:
    (traits, build, the first frame both can start the interaction, walks)."""
    traits = two_people(rng)
    walks = who_walks(rng) if walks is None else walks
    build, arrival = meet(rng, fps, traits, gap * 0.5 * (traits[0].scale + traits[1].scale), walks)
    return traits, build, max(arrival, rng.uniform(0.5, 1.2) * fps), walks


def shake_hands(rng: np.random.Generator, fps: int) -> Clip:
    traits, build, ready, walks = _greeting(rng, fps, rng.uniform(0.62, 0.7))
    hand = RIGHT if rng.random() < 0.85 else LEFT
    contact = ready + rng.uniform(0.1, 0.4) * fps
    hold, pumps = rng.uniform(1.0, 2.0) * fps, int(rng.integers(2, 5))
    frames = clip_length(contact + hold + rng.uniform(0.8, 2.0) * fps)
    bodies = build(frames)
    ramp = 0.45 * fps
    grip = window(frames, contact - ramp, contact + hold + ramp, ramp)
    for body in bodies:  # lean in, the shaking shoulder forward, a little nod
        add(body, "spine", np.array([0.1, 0.0, -0.15 * OUTWARD[hand]]), grip)
        add(body, "neck", np.array([0.12, 0.0, 0.1 * OUTWARD[hand]]), grip)
    middle = int(min(contact + hold / 2, frames - 1))
    size = 0.5 * (traits[0].scale + traits[1].scale)
    meeting = np.tile(meeting_point(bodies, (hand, hand), middle, -size * rng.uniform(0.38, 0.46)), (frames, 1))
    t = np.arange(frames)
    meeting[:, 1] += rng.uniform(0.025, 0.045) * np.sin(2 * np.pi * pumps * (t - contact) / hold) * window(
        frames, contact, contact + hold, 0.2 * fps)
    # The first hand goes to the meeting point, the second grips the first where it actually is.
    reach_to(bodies[0], hand, meeting, grip, pole=reach_pole(hand))
    towards = _unit_xz(bodies[1].pelvis[middle] - bodies[0].pelvis[middle])
    first, joints, _ = final_pose(bodies[0])
    reach_to(bodies[1], hand, joints[:, WRIST[hand]] + 0.025 * towards, grip, pole=reach_pole(hand))
    facts = {"roles": ["greeter", "greeter"], "walks": walks, "hand": SIDES[hand], "pumps": pumps,
             "contact": [int(contact), int(contact + hold)]}
    return finish(rng, "shake_hands", [first, bodies[1]], facts, fps, per_person=("roles", "walks"))


def high_five(rng: np.random.Generator, fps: int) -> Clip:
    traits, build, ready, walks = _greeting(rng, fps, rng.uniform(0.6, 0.7))
    hand = str(rng.choice(["right", "left", "both"], p=[0.6, 0.15, 0.25]))
    pairs = [(LEFT, RIGHT), (RIGHT, LEFT)] if hand == "both" else [(SIDES.index(hand),) * 2]
    contact = ready + rng.uniform(0.6, 0.9) * fps  # the hands go up first
    touch = rng.uniform(0.12, 0.22) * fps
    frames = clip_length(contact + touch + rng.uniform(1.0, 2.0) * fps)
    bodies = build(frames)
    raised = window(frames, contact - 0.7 * fps, contact + touch + 0.7 * fps, 0.4 * fps)
    slap = window(frames, contact - 0.25 * fps, contact + touch + 0.25 * fps, 0.25 * fps)
    size = 0.5 * (traits[0].scale + traits[1].scale)
    lift = size * rng.uniform(0.22, 0.32)
    for body in bodies:
        for side in {s for pair in pairs for s in pair}:
            # wind-up: the hand up beside the head, palm forward
            blend_arm(body, side, raised, np.array([0.15 * OUTWARD[side], 0.3, 0.08]),
                      np.array([OUTWARD[side], -0.6, -0.3]))
        add(body, "spine", np.array([0.06, 0.0, 0.0]), slap)
    middle = int(min(contact + touch / 2, frames - 1))
    points = [meeting_point(bodies, pair, middle, lift) for pair in pairs]
    for point, (a, _) in zip(points, pairs):
        reach_to(bodies[0], a, np.tile(point, (frames, 1)), slap)
    first, joints, _ = final_pose(bodies[0])
    towards = _unit_xz(bodies[1].pelvis[middle] - bodies[0].pelvis[middle])
    for a, b in pairs:
        reach_to(bodies[1], b, joints[:, WRIST[a]] + 0.03 * towards, slap)
    facts = {"roles": ["greeter", "greeter"], "walks": walks, "hand": hand,
             "contact": [int(contact), int(contact + touch)]}
    return finish(rng, "high_five", [first, bodies[1]], facts, fps, per_person=("roles", "walks"))


def _behind_partner(side: int, high: bool, scale: float) -> np.ndarray:
    """Where a hugging hand of `side` rests on the partner's back, in the partner's chest frame: arms
    cross to the partner's other side (facing each other, my right is their left)."""
    across = -OUTWARD[side]
    return scale * (np.array([0.04 * across, 0.06, -0.12]) if high else np.array([0.07 * across, -0.12, -0.11]))


def hug(rng: np.random.Generator, fps: int) -> Clip:
    traits = two_people(rng)
    walks = [[True, True], [True, False], [False, True]][rng.integers(3)]
    size = 0.5 * (traits[0].scale + traits[1].scale)
    build, arrival = meet(rng, fps, traits, size * rng.uniform(0.26, 0.31), walks, distance=(0.8, 2.0),
                          lateral=0.06 * size)
    start = arrival - rng.uniform(0.1, 0.3) * fps  # the arms open during the last steps
    hold = rng.uniform(1.5, 3.0) * fps
    frames = clip_length(start + hold + rng.uniform(1.0, 2.0) * fps)
    bodies = build(frames)
    ramp = 0.6 * fps
    embrace = window(frames, start, start + hold + 2 * ramp, ramp)
    high = int(rng.integers(2))  # the same side goes over the partner's shoulder for both
    t = np.arange(frames)
    # Rocking together from side to side: the same world direction for both.
    rock = rng.uniform(0.0, 0.03) * np.sin(2 * np.pi * (t - start) / rng.uniform(1.2, 2.0) / fps)
    sideways = left_xz(bodies[0].yaw)
    for body in bodies:
        add(body, "spine", np.array([0.12, 0.0, 0.0]), embrace)
        add(body, "neck", np.array([0.05, 0.1 * OUTWARD[1 - high], 0.35 * OUTWARD[1 - high]]), embrace)
        shift_pelvis(body, (rock * body.scale)[:, None] * sideways, embrace)
    # Arms around the partner's chest as it moves. The chest does not depend on the arms: pose the
    # second person, wrap the first around them, then pose the first (now final) and wrap the second.
    people = list(bodies)
    for me, partner in ((0, 1), (1, 0)):
        posed, joints, rotations = final_pose(bodies[partner])
        if partner == 0:
            people[0] = posed
        for side in (LEFT, RIGHT):
            target = joints[:, CHEST] + rotations[:, CHEST] @ _behind_partner(side, side == high, bodies[partner].scale)
            pole = np.array([OUTWARD[side], 0.3 if side == high else -0.2, -0.3])
            reach_to(bodies[me], side, target, embrace, pole=pole)
    facts = {"roles": ["hugger", "hugger"], "walks": walks, "high_arm": SIDES[high],
             "contact": [int(start + ramp), int(start + ramp + hold)]}
    return finish(rng, "hug", people, facts, fps, per_person=("roles", "walks"))


def push(rng: np.random.Generator, fps: int) -> Clip:
    """Both hands to the partner's chest; the partner staggers back a few steps (gait planner)."""
    traits, build, ready, walks = _greeting(rng, fps, rng.uniform(0.56, 0.62), [bool(rng.random() < 0.5), False])
    contact = ready + rng.uniform(0.4, 0.8) * fps
    back, tau = rng.uniform(0.5, 1.0) * traits[1].scale, rng.uniform(0.35, 0.5)
    frames = clip_length(contact + (3.5 * tau + SETTLE + rng.uniform(0.5, 1.5)) * fps)
    pusher, pushed = build(frames)
    # The pushed one: standing until the contact, then thrown back along the push.
    c = int(contact)
    axis = forward_xz(pushed.yaw[c])
    t = (np.arange(frames - c) / fps)
    path = pushed.pelvis[c, [0, 2]] - (back * (1 - np.exp(-t / tau)) * smoothstep(t / 0.15))[:, None] * axis
    moving = int(3.5 * tau * fps)
    stagger = walk_path(traits[1], pushed.stance(c), path[:moving], np.full(moving, pushed.yaw[c]), frames - c,
                        fps, rng)
    pushed = concat([pushed.slice(0, c), stagger])
    jolt = np.where(np.arange(frames) >= c, (np.arange(frames) - c) / (0.18 * fps), 0.0)
    jolt = jolt * np.exp(1.0 - jolt)  # rises to 1 within 0.18 s, then fades
    add(pushed, "spine", np.array([-0.25, 0.0, 0.0]), jolt)
    add(pushed, "neck", np.array([0.3, 0.0, 0.0]), jolt)
    for side in (LEFT, RIGHT):  # arms fly forward and out to catch the balance
        blend_arm(pushed, side, 0.8 * jolt, np.array([0.3 * OUTWARD[side], -0.25, 0.3]),
                  np.array([OUTWARD[side], -0.3, -0.5]))
    # The pusher: hands up, onto the chest as it gives way, then back down.
    hands = window(frames, contact - 0.35 * fps, contact + 0.5 * fps, 0.3 * fps)
    press = window(frames, contact - 0.2 * fps, contact + 0.45 * fps, 0.2 * fps)
    add(pusher, "spine", np.array([0.12, 0.0, 0.0]), press)
    lean_in(pusher, 0.07 * traits[0].scale, press)
    pushed, joints, rotations = final_pose(pushed)
    for side in (LEFT, RIGHT):
        blend_arm(pusher, side, hands, np.array([-0.05 * OUTWARD[side], -0.05, 0.3]), reach_pole(side))
        on_chest = traits[1].scale * np.array([-0.09 * OUTWARD[side], -0.03, 0.13])  # my right on their left
        reach_to(pusher, side, joints[:, CHEST] + rotations[:, CHEST] @ on_chest, press)
    facts = {"roles": ["pusher", "pushed"], "walks": walks, "contact": [c, int(contact + 0.25 * fps)]}
    return finish(rng, "push", [pusher, pushed], facts, fps, per_person=("roles", "walks"))


GUARD = np.array([-0.1, 0.02, 0.24])  # fist in front of the chin, chest frame from the rest shoulder (x outward)


def _guard(body: Body, weight) -> None:
    """Both fists up in front of the chin."""
    for side in (LEFT, RIGHT):
        blend_arm(body, side, weight, GUARD * [OUTWARD[side], 1, 1], np.array([0.4 * OUTWARD[side], -1.0, 0.0]))


def punch_and_defend(rng: np.random.Generator, fps: int) -> Clip:
    """One throws punches at the face; the other blocks with raised forearms or dodges (leans or ducks)."""
    traits, build, ready, _ = _greeting(rng, fps, rng.uniform(0.7, 0.8), [False, False])
    hand = RIGHT if rng.random() < 0.6 else LEFT
    response = str(rng.choice(["block", "dodge"]))
    dodge = str(rng.choice(["left", "right", "duck"])) if response == "dodge" else None
    count = int(rng.choice([1, 2], p=[0.6, 0.4]))
    # Fist arrivals, far enough apart for the defender to recover before the next one.
    hits = ready + 0.5 * fps + np.cumsum(rng.uniform(0.85, 1.1, size=count)) * fps
    frames = clip_length(hits[-1] + rng.uniform(1.0, 2.0) * fps)
    puncher, defender = build(frames)
    _guard(puncher, window(frames, ready - 0.3 * fps, hits[-1] + 0.8 * fps, 0.4 * fps))
    t = np.arange(frames)
    # The defence starts just before each punch lands.
    defend = np.max([window(frames, h - 0.35 * fps, h + 0.4 * fps, 0.2 * fps) for h in hits], axis=0)
    if response == "block":
        for side in (LEFT, RIGHT):
            blend_arm(defender, side, defend, np.array([-0.06 * OUTWARD[side], 0.16, 0.2]),
                      np.array([0.2 * OUTWARD[side], -1.0, 0.3]))
        add(defender, "neck", np.array([0.2, 0.0, 0.0]), defend)
        add(defender, "spine", np.array([0.08, 0.0, 0.0]), defend)
    elif dodge == "duck":
        # Down on bent knees with the hips back, so the head drops out of the way instead of forward.
        defender.pelvis[:, 1] -= 0.22 * traits[1].scale * defend
        lean_in(defender, -0.08 * traits[1].scale, defend)
        add(defender, "spine", np.array([0.3, 0.0, 0.0]), defend)
        add(defender, "neck", np.array([-0.2, 0.0, 0.0]), defend)
    else:
        lean = 1.0 if dodge == "left" else -1.0
        add(defender, "spine", np.array([0.05, 0.4 * lean, 0.0]), defend)
        add(defender, "neck", np.array([0.0, 0.2 * lean, 0.0]), defend)
        shift_pelvis(defender, 0.09 * traits[1].scale * lean * left_xz(defender.yaw), defend)
    # Each fist shoots out in 0.16 s, stays a moment and comes back.
    strike = smoothstep(np.max([np.interp(t, [h - 0.16 * fps, h, h + 0.08 * fps, h + 0.35 * fps], [0, 1, 1, 0])
                                for h in hits], axis=0))
    add(puncher, "spine", np.array([0.1, 0.0, -0.35 * OUTWARD[hand]]), strike)  # the punching shoulder leads
    lean_in(puncher, 0.1 * traits[0].scale, strike)
    defender, aim, _ = final_pose(defender)
    towards = _unit_xz(puncher.pelvis[0] - aim[0, 0])
    if response == "block":
        target = 0.5 * (aim[:, WRIST[0]] + aim[:, WRIST[1]]) + 0.05 * towards
    else:  # at the face where it was when the punch started
        target = np.zeros((frames, 3))
        for h in hits:
            span = slice(int(h - 0.4 * fps), frames)
            target[span] = aim[int(h - 0.4 * fps), HEAD] + 0.06 * towards
    reach_to(puncher, hand, target, strike, pole=np.array([0.5 * OUTWARD[hand], -1.0, 0.0]))
    facts = {"roles": ["puncher", "defender"], "hand": SIDES[hand], "response": response, "dodge": dodge,
             "punches": count, "contact": [int(h) for h in hits]}
    return finish(rng, "punch_and_defend", [puncher, defender], facts, fps)


def hand_over(rng: np.random.Generator, fps: int) -> Clip:
    """One holds out something, the other takes it: the wrists meet, then each hand goes its way."""
    traits, build, ready, walks = _greeting(rng, fps, rng.uniform(0.64, 0.72), [bool(rng.random() < 0.5), False])
    hands = [RIGHT if rng.random() < 0.8 else LEFT for _ in range(2)]
    offer = ready + rng.uniform(0.1, 0.5) * fps
    take = offer + rng.uniform(0.5, 0.8) * fps  # the wrists meet
    hold = rng.uniform(0.3, 0.6) * fps
    frames = clip_length(take + hold + rng.uniform(1.0, 2.0) * fps)
    giver, receiver = build(frames)
    g, r = hands
    for body in (giver, receiver):  # both look down at the hands
        add(body, "neck", np.array([0.25, 0.0, 0.0]), window(frames, offer, take + hold + 0.3 * fps, 0.3 * fps))
    # The giver carries it low in front, holds it out, and lets go once the receiver has it.
    blend_arm(giver, g, window(frames, -1, take + hold + 0.6 * fps, 0.4 * fps),
              np.array([-0.05 * OUTWARD[g], -0.38, 0.2]), reach_pole(g))
    giving = window(frames, offer, take + hold + 0.5 * fps, 0.5 * fps)
    receiving = window(frames, take - 0.45 * fps, take + hold + 0.45 * fps, 0.45 * fps)
    size = 0.5 * (traits[0].scale + traits[1].scale)
    middle = int(min(take + hold / 2, frames - 1))
    point = meeting_point([giver, receiver], (g, r), middle, -size * rng.uniform(0.38, 0.45))
    reach_to(giver, g, np.tile(point, (frames, 1)), giving, pole=reach_pole(g))
    towards = _unit_xz(receiver.pelvis[middle] - giver.pelvis[middle])
    giver, joints, _ = final_pose(giver)
    reach_to(receiver, r, joints[:, WRIST[g]] + 0.02 * towards, receiving, pole=reach_pole(r))
    # The receiver brings it in and holds it in front of the body.
    blend_arm(receiver, r, window(frames, take, frames + fps, 0.5 * fps),
              np.array([-0.08 * OUTWARD[r], -0.3, 0.25]), reach_pole(r))
    facts = {"roles": ["giver", "receiver"], "walks": walks, "hands": [SIDES[g], SIDES[r]],
             "contact": [int(take), int(take + hold)]}
    return finish(rng, "hand_over", [giver, receiver], facts, fps, per_person=("roles", "walks", "hands"))


def bow_to_each_other(rng: np.random.Generator, fps: int) -> Clip:
    _, build, ready, walks = _greeting(rng, fps, rng.uniform(1.1, 1.8), who_walks(rng, (0.2, 0.1, 0.1, 0.6)))
    deep = bool(rng.random() < 0.5)  # both bow alike: deeply (> 0.85 rad) or slightly (< 0.55 rad)
    angles = [rng.uniform(0.9, 1.1) if deep else rng.uniform(0.35, 0.5) for _ in range(2)]
    lengths = [rng.uniform(1.4, 2.2) * fps for _ in range(2)]
    together = bool(rng.random() < 0.6)
    first = int(rng.integers(2))
    starts = [ready + rng.uniform(0.1, 0.4) * fps] * 2
    if not together:  # the other answers the bow
        starts[1 - first] = starts[first] + rng.uniform(0.6, 1.0) * lengths[first]
    frames = clip_length(max(s + d for s, d in zip(starts, lengths)) + rng.uniform(0.5, 1.5) * fps)
    bodies = build(frames)
    for body, start, length, angle in zip(bodies, starts, lengths, angles):
        bow(body, start, start + length, fps, rng, angle)
    facts = {"roles": ["bower", "bower"], "walks": walks, "deep": deep,
             "starts": [True, True] if together else [k == first for k in range(2)]}
    return finish(rng, "bow_to_each_other", bodies, facts, fps, per_person=("roles", "walks", "starts"))


def wave_at_each_other(rng: np.random.Generator, fps: int) -> Clip:
    _, build, ready, _ = _greeting(rng, fps, rng.uniform(2.0, 5.0), [False, False])
    hands = [str(rng.choice(["right", "left", "both"], p=[0.6, 0.3, 0.1])) for _ in range(2)]
    reps = [int(rng.integers(2, 5)) for _ in range(2)]
    together = bool(rng.random() < 0.5)
    first = int(rng.integers(2))
    starts = [ready - rng.uniform(0.0, 0.3) * fps] * 2
    if not together:  # the other waves back
        starts[1 - first] = starts[first] + rng.uniform(0.6, 1.2) * fps
    lengths = [(rng.uniform(0.4, 0.6) * n + 0.8) * fps for n in reps]
    frames = clip_length(max(s + d for s, d in zip(starts, lengths)) + rng.uniform(0.6, 1.5) * fps)
    bodies = build(frames)
    for body, hand, n, start, length in zip(bodies, hands, reps, starts, lengths):
        wave(body, start, start + length, fps, rng, hand, n)
    facts = {"roles": ["waver", "waver"], "hands": hands, "reps": reps,
             "starts": [True, True] if together else [k == first for k in range(2)]}
    return finish(rng, "wave_at_each_other", bodies, facts, fps, per_person=("roles", "hands", "reps", "starts"))


DANCE_STYLES = ("arms raised", "arms swinging", "fist pumping", "clapping")


def groove(body: Body, style: str, beat: float, t0: float, t1: float, fps: int, rng: np.random.Generator) -> None:
    """Dance in place to a beat of `beat` frames: knees bounce on every beat, hips sway over two, the
    chest counter-twists, the arms move by `style`. The feet stay planted."""
    frames, s = body.frames, body.scale
    on = window(frames, t0, t1, 0.5 * fps)
    phase = 2 * np.pi * (np.arange(frames) - t0) / beat
    body.pelvis[:, 1] -= s * rng.uniform(0.025, 0.05) * on * (0.5 - 0.5 * np.cos(phase))
    sway = np.sin(phase / 2)
    shift_pelvis(body, (s * rng.uniform(0.03, 0.05) * sway)[:, None] * left_xz(body.yaw), on)
    add(body, "pelvis_tilt", np.array([0.0, -0.06, 0.05]), on * sway)
    add(body, "spine", np.array([0.0, 0.08, -0.12]), on * sway)
    add(body, "neck", np.array([0.08, 0.0, 0.0]), on * (0.5 - 0.5 * np.cos(phase)))
    for side in (LEFT, RIGHT):
        out = OUTWARD[side]
        if style == "arms raised":  # hands high, swaying with the hips
            wrist = np.stack([out * (0.12 + 0.08 * sway * out), np.full(frames, 0.5), np.full(frames, 0.1)], -1)
            pole = np.array([out, -0.2, 0.0])
        elif style == "arms swinging":  # bent arms swinging forward and back, in turn
            swing = np.sin(phase / 2 + np.pi * side)
            wrist = np.stack([out * np.full(frames, 0.12), -0.25 + 0.1 * swing, 0.2 + 0.12 * swing], -1)
            pole = np.array([0.3 * out, -1.0, -0.5])
        elif style == "fist pumping":  # one fist punches up on every beat, the other arm bent low
            up = (0.5 - 0.5 * np.cos(phase)) if side == RIGHT else np.zeros(frames)
            wrist = np.stack([np.full(frames, -0.02 * out), -0.1 + 0.55 * up, 0.22 - 0.1 * up], -1)
            pole = np.array([0.6 * out, -1.0, 0.0])
        else:  # clapping in front of the chest on every beat
            apart = 0.5 + 0.5 * np.cos(phase)
            wrist = np.stack([out * (-0.17 + 0.12 * apart), np.full(frames, -0.12), np.full(frames, 0.3)], -1)
            pole = np.array([out, -1.0, 0.0])
        blend_arm(body, side, on, wrist, pole)


def dance_facing(rng: np.random.Generator, fps: int) -> Clip:
    _, build, start, _ = _greeting(rng, fps, rng.uniform(0.9, 1.4), [False, False])
    tempo = rng.uniform(95, 130)  # beats per minute: one beat for both, they hear the same music
    beat = 60.0 / tempo * fps
    frames = clip_length(start + rng.uniform(3.0, 7.0) * fps)
    bodies = build(frames)
    styles = [str(rng.choice(DANCE_STYLES)) for _ in range(2)]
    for body, style in zip(bodies, styles):
        groove(body, style, beat, start, frames + fps, fps, rng)
    facts = {"roles": ["dancer", "dancer"], "styles": styles, "tempo": round(float(tempo))}
    return finish(rng, "dance_facing", bodies, facts, fps, per_person=("roles", "styles"))


# Mirror moves: chest-frame wrist targets [left, right] (from the rest shoulder, x outward for each side
# via OUTWARD) and torso [bend, lean left, twist left]; the mirror image swaps sides and negates the lean.
HANG = np.array([0.02, -0.5, 0.04])
MOVES = {
    "raises the left arm to the side": ([0.48, 0.02, 0.05], HANG, [0.0, -0.05, 0.0]),
    "raises the right arm to the side": (HANG, [0.48, 0.02, 0.05], [0.0, 0.05, 0.0]),
    "raises the left arm overhead": ([0.1, 0.58, 0.06], HANG, [0.0, -0.08, 0.0]),
    "raises the right arm overhead": (HANG, [0.1, 0.58, 0.06], [0.0, 0.08, 0.0]),
    "raises both arms overhead": ([0.1, 0.58, 0.06], [0.1, 0.58, 0.06], [-0.05, 0.0, 0.0]),
    "spreads both arms out": ([0.48, 0.02, 0.05], [0.48, 0.02, 0.05], [0.0, 0.0, 0.0]),
    "stretches both arms forward": ([-0.06, -0.02, 0.48], [-0.06, -0.02, 0.48], [0.05, 0.0, 0.0]),
    "leans to the left": ([0.1, -0.48, 0.0], HANG, [0.0, 0.35, 0.0]),
    "leans to the right": (HANG, [0.1, -0.48, 0.0], [0.0, -0.35, 0.0]),
}
MIRRORED = {m: m.replace("left", "#").replace("right", "left").replace("#", "right") for m in MOVES}


def _perform(body: Body, moves: list[str], times, fps: int) -> None:
    """Go through `moves`, each held between its times (a (M, 2) frame array), back to rest in between."""
    for move, (start, end) in zip(moves, times):
        left, right, torso = MOVES[move]
        w = window(body.frames, start - 0.5 * fps, end + 0.5 * fps, 0.5 * fps)
        for side, wrist in ((LEFT, left), (RIGHT, right)):
            target = np.asarray(wrist, dtype=np.float64) * [OUTWARD[side], 1.0, 1.0]
            high = target[1] > 0.2  # raised overhead by way of the front, as people do
            blend_arm(body, side, w, target, np.array([OUTWARD[side], 0.0 if high else -1.0, -0.2]),
                      via=np.array([0.3 * OUTWARD[side], 0.0, 0.4]) if high else None)
        add(body, "spine", np.asarray(torso), w)
        add(body, "neck", np.array([0.0, -0.4 * torso[1], 0.0]), w)


def mirror_each_other(rng: np.random.Generator, fps: int) -> Clip:
    """One makes a few poses; the other, facing them, copies each as a mirror image a moment later."""
    _, build, ready, _ = _greeting(rng, fps, rng.uniform(1.0, 1.6), [False, False])
    moves = [str(m) for m in rng.choice(list(MOVES), size=int(rng.integers(2, 4)), replace=False)]
    delay = rng.uniform(0.25, 0.5) * fps
    starts = ready + np.cumsum(rng.uniform(1.3, 1.9, size=len(moves))) * fps - 1.3 * fps
    times = np.stack([starts, starts + rng.uniform(0.3, 0.6, size=len(moves)) * fps], -1)
    frames = clip_length(times[-1, 1] + delay + rng.uniform(1.0, 1.6) * fps)
    leader, mirror = build(frames)
    _perform(leader, moves, times, fps)
    _perform(mirror, [MIRRORED[m] for m in moves], times + delay, fps)
    facts = {"roles": ["leader", "mirror"], "moves": [moves, [MIRRORED[m] for m in moves]]}
    return finish(rng, "mirror_each_other", [leader, mirror], facts, fps, per_person=("roles", "moves"))


PAIRS = {
    "approach_each_other": approach_each_other,
    "walk_side_by_side": walk_side_by_side,
    "follow": follow,
    "chase": chase,
    "circle_each_other": circle_each_other,
    "shake_hands": shake_hands,
    "high_five": high_five,
    "hug": hug,
    "push": push,
    "punch_and_defend": punch_and_defend,
    "hand_over": hand_over,
    "bow_to_each_other": bow_to_each_other,
    "wave_at_each_other": wave_at_each_other,
    "dance_facing": dance_facing,
    "mirror_each_other": mirror_each_other,
}
