"""Single-person actions (numpy only): composable motion blocks, gesture overlays and the SINGLE registry.

Built on model/data/corpus/rig.py. Reusable by the interaction and group generators:

  Actor(traits, fps, rng): who performs. Full-body blocks start at a rig.Stance and return a rig.Body that
  ends standing still in the neutral pose (except a crouch without standing up), so they chain in time with
  then(body, lambda stance: block(actor, stance, ...)):
      idle(actor, stance, seconds)                   walk(actor, stance, seconds, speed, direction, ...)
      turn_in_place(actor, stance, seconds, angle, turn_seconds)
      spin(actor, stance, angle, turn_seconds)       jump(actor, stance, reps, distance, height)
      squat(actor, stance, reps, depth)              crouch(actor, stance, hold, stand_up)
      kick(actor, stance, foot, reps)
  Gesture overlays edit the arms / torso of any Body over frames [t0, t1) (a standing or walking person),
  easing in and out at the window's ends:
      wave(body, t0, t1, fps, rng, hand, reps)       clap(body, t0, t1, fps, rng, reps)
      punch(body, t0, t1, fps, rng, hand, reps)      raise_hands(body, t0, t1, fps, rng, hand)
      bow(body, t0, t1, fps, rng, angle)             stretch(body, t0, t1, fps, rng, style, first)
  hand: "left" | "right" | "both"; foot: "left" | "right"; angles in radians, positive turns to the left.
  blend_arm(body, side, weight, wrist, pole) moves an arm to a chest-frame target (sweeping around the
  shoulder), the building block of the gestures; for world targets (a partner's hand) set
  body.wrist_world / body.reach instead.

  ACTIONS[name] = (plan(actor, budget_s) -> facts, build(actor, stance, facts, from_rest, to_rest) -> Body):
  plan draws every choice into a facts dict (the text is written from it), build performs it. perform()
  runs a list of facts one after another. SINGLE[name](rng, fps) -> Clip with one person.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import partial

import numpy as np

from model.data.corpus import phrasing
from model.data.corpus.clip import Clip
from model.data.corpus.rig import (
    FOREARM,
    GRAVITY,
    HIP,
    KNEE_SLACK,
    LEFT,
    OUTWARD,
    RIGHT,
    SHIN,
    SHOULDER_REST,
    SIDES,
    THIGH,
    TOE_AHEAD,
    TOE_HEIGHT,
    UPPER_ARM,
    Body,
    Stance,
    Traits,
    ankle_from_toe,
    arm_pose,
    concat,
    forward_xz,
    hip_positions,
    keyframes,
    left_xz,
    lerp,
    locomote,
    min_jerk,
    plant,
    smoothstep,
    stand,
    window,
)
from model.skeleton import STANDARD_OFFSETS, standing_pelvis_height

HANDS = {"left": (LEFT,), "right": (RIGHT,), "both": (LEFT, RIGHT)}
DIRECTIONS = {"forward": 0.0, "backward": np.pi, "left": np.pi / 2, "right": -np.pi / 2}
TURN_SIGN = {"left": 1.0, "right": -1.0}  # turning left raises the heading (counterclockwise from above)


@dataclass
class Actor:
    """Who performs: body and style traits, the frame rate and the random source of the scene."""

    traits: Traits
    fps: int
    rng: np.random.Generator

    def frames(self, seconds: float) -> int:
        return max(2, int(round(seconds * self.fps)))


def then(body: Body, block) -> Body:
    """Append the block `block(stance) -> Body` that starts where `body` ends (its first frame, a copy of
    that pose, is dropped)."""
    return concat([body, block(body.stance(-1)).slice(1, None)])


# ---------------------------------------------------------------- arm blending
def mirror_arm(left_side, side: int) -> np.ndarray:
    """A chest-frame vector given for the left arm, for `side` (x is outward for the left arm)."""
    v = np.array(left_side, dtype=np.float64)
    v[..., 0] *= OUTWARD[side]
    return v


def slerp_arc(a, b, w):
    """Wrist targets moved from a to b (T, 3) around the shoulder: directions by slerp, lengths by lerp,
    so a raised arm sweeps out and up instead of folding through the shoulder."""
    la, lb = np.linalg.norm(a, axis=-1, keepdims=True), np.linalg.norm(b, axis=-1, keepdims=True)
    ua, ub = a / np.maximum(la, 1e-9), b / np.maximum(lb, 1e-9)
    angle = np.arccos(np.clip(np.sum(ua * ub, -1, keepdims=True), -1.0, 1.0))
    w = w[:, None]
    sin = np.sin(angle)
    arc = (np.sin((1 - w) * angle) * ua + np.sin(w * angle) * ub) / np.maximum(sin, 1e-9)
    direction = np.where(sin > 1e-4, arc, ua + (ub - ua) * w)
    return direction / np.linalg.norm(direction, axis=-1, keepdims=True) * lerp(la, lb, w)


def blend_arm(body: Body, side: int, weight, wrist, pole, via=None) -> None:
    """Move one arm toward chest-frame wrist target(s) and elbow pole(s) (3,) or (T, 3) by weight (T,);
    `via`: a waypoint passed at weight 0.5 (for big sweeps such as raising the arm overhead)."""
    weight = np.asarray(weight, dtype=np.float64)
    target = np.broadcast_to(wrist, body.wrist[:, side].shape)
    start = body.wrist[:, side].copy()
    if via is None:
        body.wrist[:, side] = slerp_arc(start, target, weight)
    else:
        via = np.broadcast_to(via, target.shape)
        first = slerp_arc(start, via, np.clip(2 * weight, 0, 1))
        second = slerp_arc(via, target, np.clip(2 * weight - 1, 0, 1))
        body.wrist[:, side] = np.where(weight[:, None] < 0.5, first, second)
    pole = np.broadcast_to(pole, target.shape)
    body.elbow_pole[:, side] = lerp(body.elbow_pole[:, side], pole, weight[:, None])


# ---------------------------------------------------------------- gesture overlays
def wave(body: Body, t0: float, t1: float, fps: int, rng, hand: str = "right", reps: int = 3) -> None:
    """Hand(s) raised beside the head, the forearm swinging side to side `reps` times."""
    frames = np.arange(body.frames)
    lift = rng.uniform(0.3, 0.45) * fps
    weight = window(body.frames, t0, t1, lift)
    progress = np.clip((frames - t0 - lift) / max(t1 - t0 - 2 * lift, 1.0), 0.0, 1.0)
    swing = rng.uniform(0.3, 0.5) * np.sin(2 * np.pi * reps * progress) + rng.uniform(0.0, 0.2)
    elbow = np.array([0.8, rng.uniform(-0.3, 0.0), rng.uniform(0.35, 0.6)])  # out to the side, a bit ahead
    elbow *= UPPER_ARM / np.linalg.norm(elbow)
    forearm = np.stack([np.sin(swing), np.cos(swing), np.full_like(swing, 0.25)], -1)
    wrist = elbow + FOREARM * forearm / np.linalg.norm(forearm, axis=-1, keepdims=True)
    for side in HANDS[hand]:
        blend_arm(body, side, weight, mirror_arm(wrist, side), mirror_arm([1.0, -0.3, 0.0], side))


def clap(body: Body, t0: float, t1: float, fps: int, rng, reps: int = 4) -> None:
    """Both hands brought together in front of the chest `reps` times."""
    frames = np.arange(body.frames)
    lift = rng.uniform(0.3, 0.45) * fps
    weight = window(body.frames, t0, t1, lift)
    progress = np.clip((frames - t0 - lift) / max(t1 - t0 - 2 * lift, 1.0), 0.0, 1.0)
    # Palms meet (wrists 5 cm apart) around progress (k + 1/2) / reps, exactly `reps` claps, and stay
    # together for a quarter of each clap.
    apart = np.clip((np.abs(np.cos(np.pi * reps * progress)) - 0.38) / 0.62, 0.0, 1.0) ** 0.8
    gap = 0.05 + rng.uniform(0.2, 0.35) * apart
    height, ahead = rng.uniform(-0.2, -0.05), rng.uniform(0.25, 0.33)
    for side in (LEFT, RIGHT):
        x = -SHOULDER_REST[LEFT, 0] + gap / 2  # the chest's midline, from the shoulder
        wrist = np.stack([x, np.full_like(gap, height), np.full_like(gap, ahead)], -1)
        blend_arm(body, side, weight, mirror_arm(wrist, side), mirror_arm([1.0, -0.6, -0.4], side))


def punch(body: Body, t0: float, t1: float, fps: int, rng, hand: str = "right", reps: int = 2) -> None:
    """Fists up in guard, then `reps` straight punches (alternating when hand is "both")."""
    T = body.frames
    guard_ramp = rng.uniform(0.3, 0.45) * fps
    weight = window(T, t0, t1, guard_ramp)
    start, span = t0 + guard_ramp, max(t1 - t0 - 2 * guard_ramp, 1.0)
    sides = HANDS[hand] if hand != "both" else tuple(np.roll((LEFT, RIGHT), int(rng.integers(2))))
    extension = np.zeros((T, 2))
    for k in range(reps):
        side = sides[k % len(sides)]
        hit = start + span * (k + 0.35) / reps
        out, back = rng.uniform(0.12, 0.16) * fps, rng.uniform(0.18, 0.25) * fps
        times = [hit - out, hit, hit + 0.04 * fps, hit + back]
        extension[:, side] += keyframes(np.arange(T), times, [0, 1, 1, 0])
    extension = np.minimum(extension, 1.0)
    guard, strike = np.array([-0.09, -0.02, 0.21]), np.array([-0.15, 0.0, 0.475])
    for side in (LEFT, RIGHT):
        e = extension[:, side, None]
        blend_arm(body, side, weight, mirror_arm(guard + (strike - guard) * e, side),
                  mirror_arm(np.array([0.3, -1.0, 0.0]) + np.array([0.5, 0.5, -0.5]) * e, side))
    # The punching shoulder drives forward: a right punch turns the chest to the left.
    body.spine[:, 2] += weight * 0.3 * (extension[:, RIGHT] - extension[:, LEFT])


def raise_hands(body: Body, t0: float, t1: float, fps: int, rng, hand: str = "both") -> None:
    """Arm(s) raised straight above the head, held, lowered."""
    weight = window(body.frames, t0, t1, rng.uniform(0.45, 0.8) * fps)
    up = np.array([rng.uniform(0.02, 0.12), 0.47, rng.uniform(0.0, 0.1)])
    for side in HANDS[hand]:
        blend_arm(body, side, weight, mirror_arm(up, side), mirror_arm([1.0, 0.2, -0.4], side),
                  via=mirror_arm([0.3, 0.0, 0.4], side))
    body.neck[:, 0] -= weight * rng.uniform(0.0, 0.2)  # glance up at the hands


def bow(body: Body, t0: float, t1: float, fps: int, rng, angle: float = 0.6) -> None:
    """Bend forward from the hips by `angle` (radians, torso), hold, come back up."""
    weight = window(body.frames, t0, t1, rng.uniform(0.5, 0.8) * fps)
    body.pelvis_tilt[:, 0] += weight * 0.4 * angle
    body.spine[:, 0] += weight * 0.6 * angle
    body.neck[:, 0] += weight * 0.3 * angle
    # The hips move back to keep the weight over the feet.
    body.pelvis[:, [0, 2]] -= (weight * 0.12 * angle * body.scale)[:, None] * forward_xz(body.yaw)
    for side in (LEFT, RIGHT):
        blend_arm(body, side, weight, *(mirror_arm(v, side) for v in arm_pose(LEFT, 0.2, 0.05, 0.15)))


def stretch(body: Body, t0: float, t1: float, fps: int, rng, style: str = "overhead",
            first: str = "left") -> None:
    """style "overhead": hands together high above the head; "side": the same, leaning to `first` side
    then the other; "arms_out": arms stretched out to the sides."""
    T = body.frames
    weight = window(T, t0, t1, rng.uniform(0.5, 0.8) * fps)
    if style == "arms_out":
        wrist, pole, via = np.array([0.49, 0.03, 0.05]), np.array([0.0, -0.3, -1.0]), None
    else:
        wrist, pole, via = np.array([-0.13, 0.47, 0.03]), np.array([1.0, 0.0, -0.3]), np.array([0.3, 0.0, 0.4])
    for side in (LEFT, RIGHT):
        blend_arm(body, side, weight, mirror_arm(wrist, side), mirror_arm(pole, side),
                  via=None if via is None else mirror_arm(via, side))
    body.spine[:, 0] -= weight * rng.uniform(0.04, 0.1)  # chest opens
    body.neck[:, 0] -= weight * rng.uniform(0.05, 0.2)
    if style == "side":
        lean = rng.uniform(0.25, 0.35) * TURN_SIGN[first]
        body.spine[:, 1] += keyframes(np.arange(T), np.linspace(t0, t1, 7), [0, 0, lean, 0, -lean, 0, 0])


GESTURES = {"wave": wave, "clap": clap, "punch": punch, "raise_hands": raise_hands, "bow": bow,
            "stretch": stretch}


# ---------------------------------------------------------------- full-body blocks
def idle(actor: Actor, stance: Stance, seconds: float, glance: float = 0.35) -> Body:
    return stand(stance, actor.frames(seconds), actor.fps, actor.traits, actor.rng, glance=glance)


def walk(actor: Actor, stance: Stance, seconds: float, speed: float, direction: str = "forward",
         turn: float = 0.0, curvature: float = 0.0, from_rest: bool = False, to_rest: bool = False) -> Body:
    """Walk (or jog/run: the gait follows the speed, m/s) `direction` relative to the heading; the heading
    turns by `turn` radians over the middle of the walk and by `curvature` radians per metre throughout.
    from_rest: start standing on the stance's feet and speed up; to_rest: slow down and stop."""
    rng, fps = actor.rng, actor.fps
    T = actor.frames(seconds)
    t = np.arange(T) / fps
    v = np.full(T, float(speed))
    if from_rest:
        v *= min_jerk(t / (rng.uniform(0.5, 0.8) * np.sqrt(1.0 + speed)))
    if to_rest:
        settle = rng.uniform(0.3, 0.6)
        v *= min_jerk((t[-1] - settle - t) / (rng.uniform(0.5, 0.8) * np.sqrt(1.0 + speed)))
    travelled = np.concatenate([[0.0], np.cumsum(v[:-1]) / fps])
    progress = travelled / max(travelled[-1], 1e-9)
    heading = stance.yaw + curvature * travelled + turn * smoothstep((progress - 0.2) / 0.6)
    step = v[:-1, None] * forward_xz(heading[:-1] + DIRECTIONS[direction]) / fps
    path = stance.xz + np.concatenate([np.zeros((1, 2)), np.cumsum(step, 0)])
    phase = rng.choice([0.02, 0.52]) if from_rest else rng.uniform()
    return locomote(path, heading, fps, actor.traits, start=stance if from_rest else None, phase=phase)


def turn_in_place(actor: Actor, stance: Stance, seconds: float, angle: float, turn_seconds: float) -> Body:
    """Step around on the spot by `angle` radians (positive: to the left) within `turn_seconds`."""
    T = actor.frames(seconds)
    t = np.arange(T) / actor.fps
    lead = actor.rng.uniform(0.1, 0.3)
    heading = stance.yaw + angle * min_jerk((t - lead) / turn_seconds)
    path = np.broadcast_to(stance.xz, (T, 2))
    phase = 0.52 if angle > 0 else 0.02  # the foot on the turning side opens first
    return locomote(path, heading, actor.fps, actor.traits, start=stance, phase=phase)


def spin(actor: Actor, stance: Stance, angle: float, turn_seconds: float) -> Body:
    """Spin on the spot by `angle` radians (positive: to the left, counterclockwise) within `turn_seconds`:
    the weight goes onto the ball of the foot on the turning side, which pivots, while the other foot is
    carried around just off the floor and set down beside it at the end; the arms pull in."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s = traits.scale
    ready, settle = rng.uniform(0.3, 0.45), rng.uniform(0.4, 0.6)
    T = actor.frames(ready + turn_seconds + settle) + 1
    t = np.arange(T) / fps
    heading = stance.yaw + angle * min_jerk((t - ready) / turn_seconds)
    pivot, free = (LEFT, RIGHT) if angle > 0 else (RIGHT, LEFT)
    body = stand(stance, T, fps, traits)
    body.yaw[:] = heading
    on_ball = window(T, 0.5 * ready * fps, (ready + turn_seconds + 0.5 * settle) * fps, 0.5 * ready * fps)
    carried = window(T, 0.6 * ready * fps, (ready + turn_seconds + 0.2 * settle) * fps, 0.3 * ready * fps)

    toe = stance.toes[pivot]
    spread = stance.toes[free] - toe  # the carried foot keeps its place beside the pivot foot
    across, along = spread @ left_xz(stance.yaw), spread @ forward_xz(stance.yaw)
    free_toe = toe + across * left_xz(heading) + along * forward_xz(heading)
    turned = heading - stance.yaw
    ahead = s * TOE_AHEAD * forward_xz(heading)
    between, over_pivot = (toe + free_toe) / 2 - ahead, toe - ahead + 0.2 * (free_toe - toe)
    body.pelvis[:, [0, 2]] = lerp(between, over_pivot, on_ball[:, None])
    for side, xz, yaw in ((pivot, np.broadcast_to(toe, (T, 2)), stance.toe_yaw[pivot] + turned),
                          (free, free_toe, stance.toe_yaw[free] + turned)):
        lifted = s * rng.uniform(0.04, 0.08) * carried * (side == free)
        position = np.stack([xz[:, 0], s * TOE_HEIGHT + lifted, xz[:, 1]], -1)
        body.foot_pitch[:, side] = 0.35 * on_ball
        body.foot_yaw[:, side] = yaw
        body.ankle[:, side] = ankle_from_toe(position, yaw, body.foot_pitch[:, side], s)
    for side in (LEFT, RIGHT):
        blend_arm(body, side, on_ball, *arm_pose(side, 0.5, 0.35, 1.6))
    return body


def hermite(t, duration, p0, v0, p1, v1):
    """Cubic from (p0, v0) to (p1, v1) over `duration`, at times t in [0, duration]."""
    x = np.clip(t / duration, 0.0, 1.0)
    return ((2 * x ** 3 - 3 * x ** 2 + 1) * p0 + (x ** 3 - 2 * x ** 2 + x) * duration * v0
            + (-2 * x ** 3 + 3 * x ** 2) * p1 + (x ** 3 - x ** 2) * duration * v1)


def jump(actor: Actor, stance: Stance, reps: int = 1, distance: float = 0.0, height: float = 0.2) -> Body:
    """Countermovement jump(s) `distance` metres forward (0: in place), the pelvis flying `height` metres
    above its take-off height; arms swing back, then up, the feet leave and meet the floor together."""
    body = _one_jump(actor, stance, distance, height, single=reps == 1)
    for _ in range(reps - 1):
        body = then(body, lambda start: _one_jump(actor, start, distance, height, single=False))
    return body


def _one_jump(actor: Actor, stance: Stance, distance: float, height: float, single: bool) -> Body:
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s = traits.scale
    prep, push, land = rng.uniform(0.35, 0.5), rng.uniform(0.15, 0.2), rng.uniform(0.2, 0.28)
    recover = rng.uniform(0.35, 0.5) if single else rng.uniform(0.25, 0.35)
    flight = 2.0 * np.sqrt(2.0 * height / GRAVITY)
    take_off, touch_down = prep + push, prep + push + flight
    T = actor.frames(touch_down + land + recover) + 1
    t = np.arange(T) / fps
    body = stand(stance, T, fps, traits)
    forward = forward_xz(stance.yaw)

    # Pelvis height: dip, drive up to the take-off height with the launch speed, ballistic flight,
    # absorb the landing, stand up.
    upright = standing_pelvis_height(s) - KNEE_SLACK * s
    dip, absorb = rng.uniform(0.12, 0.2) * s, rng.uniform(0.08, 0.15) * s
    toes_up = rng.uniform(0.8, 1.0)  # foot pitch at take-off: pushing off the balls of the feet
    launch_ankle = ankle_from_toe(np.array([0.0, s * TOE_HEIGHT, 0.0]), 0.0, toes_up, s)[1]
    launch = launch_ankle + s * (0.97 * (THIGH + SHIN) - STANDARD_OFFSETS[HIP[LEFT], 1])
    v0 = np.sqrt(2.0 * GRAVITY * height)
    y = np.select(
        [t < prep, t < take_off, t < touch_down, t < touch_down + land],
        [upright - dip * min_jerk(t / prep),
         hermite(t - prep, push, upright - dip, 0.0, launch, v0),
         launch + v0 * (t - take_off) - 0.5 * GRAVITY * (t - take_off) ** 2,
         hermite(t - touch_down, land, launch, -v0, upright - absorb, 0.0)],
        upright - absorb * (1.0 - min_jerk((t - touch_down - land) / recover)))
    # Forward travel: speeds up during the push, coasts in the air, brakes on landing.
    speed = smoothstep((t - prep) / push) * (1.0 - smoothstep((t - touch_down) / land))
    travel = distance * np.cumsum(speed) / max(np.sum(speed), 1e-9)
    crouched = (upright - np.minimum(y, upright)) / s
    body.pelvis[:, [0, 2]] = stance.xz + (travel - 0.4 * s * crouched)[:, None] * forward  # hips go back
    body.pelvis[:, 1] = y
    body.pelvis_tilt[:, 0] = 1.6 * crouched
    body.spine[:, 0] = traits.posture + 2.0 * crouched
    body.neck[:, 0] = -2.0 * crouched

    # Feet: planted until take-off (heels rising in the push), flying together, planted after landing.
    landing_toes = stance.toes + distance * forward
    plant(body, stance.toes, stance.toe_yaw, t < take_off)
    plant(body, landing_toes, stance.toe_yaw, t >= take_off)
    pushing = smoothstep((t - prep) / push)
    air = (t >= take_off) & (t < touch_down)
    airborne = np.clip((t - take_off) / flight, 0.0, 1.0)
    tuck = rng.uniform(0.05, 0.15) * s * np.sin(np.pi * airborne)
    settling = 1.0 - smoothstep((t - touch_down) / (0.6 * land))
    for side in (LEFT, RIGHT):
        pitch = np.where(t < take_off, np.maximum(body.foot_pitch[:, side], toes_up * pushing),
                         np.where(air, toes_up, np.maximum(body.foot_pitch[:, side], toes_up * settling)))
        toes = lerp(stance.toes[side], landing_toes[side], min_jerk(airborne)[:, None])
        toe = np.stack([toes[:, 0], s * TOE_HEIGHT + np.where(air, y - launch + tuck, 0.0), toes[:, 1]], -1)
        body.ankle[:, side] = ankle_from_toe(toe, stance.toe_yaw[side], pitch, s)
        body.foot_pitch[:, side] = pitch

    # Arms: back in the dip, forward and up through the take-off, down again after landing.
    keys = [0.0, 0.8 * prep, touch_down, touch_down + land, t[-1]]
    flex = keyframes(t, keys, [0.05, -0.5, 1.2, 0.5, 0.05])
    elbow = keyframes(t, keys, [traits.elbow, 0.3, 0.35, 0.5, traits.elbow])
    for side in (LEFT, RIGHT):
        body.wrist[:, side], body.elbow_pole[:, side] = arm_pose(side, flex, traits.arm_abduct, elbow)
    return body


def lower_body(actor: Actor, stance: Stance, amount, depth: float, back: float, lean: float, arms) -> Body:
    """A stand whose pelvis sinks `depth` m times amount(t) (0..1) with the hips going `back` m and the
    torso leaning forward by `lean`; arms(amount) -> (flex, abduct, elbow) of the arms."""
    traits, s = actor.traits, actor.traits.scale
    body = stand(stance, len(amount), actor.fps, traits)
    body.pelvis[:, 1] -= s * depth * amount
    body.pelvis[:, [0, 2]] -= (s * back * amount)[:, None] * forward_xz(stance.yaw)
    body.pelvis_tilt[:, 0] = 0.45 * lean * amount
    body.spine[:, 0] = traits.posture + 0.55 * lean * amount
    body.neck[:, 0] = -0.6 * lean * amount
    body.knee_splay[:] += 0.25 * amount[:, None]
    plant(body, stance.toes, stance.toe_yaw)
    flex, abduct, elbow = arms(amount)
    for side in (LEFT, RIGHT):
        body.wrist[:, side], body.elbow_pole[:, side] = arm_pose(side, flex, abduct, elbow)
    return body


def squat(actor: Actor, stance: Stance, reps: int = 2, depth: float = 0.38) -> Body:
    """`reps` squats: sit down with the arms reaching forward, stand back up."""
    rng, traits = actor.rng, actor.traits
    times, values = [0.0], [0.0]
    for _ in range(reps):
        durations = rng.uniform(0.7, 1.1), rng.uniform(0.0, 0.3), rng.uniform(0.7, 1.0), rng.uniform(0.1, 0.4)
        times += list(times[-1] + np.cumsum(durations))  # down, hold, up, pause
        values += [1.0, 1.0, 0.0, 0.0]
    t = np.arange(actor.frames(times[-1]) + 1) / actor.fps
    amount = keyframes(t, times, values)

    def arms(a):
        return lerp(0.05, 1.45, a), lerp(traits.arm_abduct, 0.1, a), lerp(traits.elbow, 0.1, a)

    return lower_body(actor, stance, amount, depth, back=0.14, lean=0.55, arms=arms)


def crouch(actor: Actor, stance: Stance, hold: float = 1.5, stand_up: bool = True) -> Body:
    """Crouch down low, forearms toward the knees, stay there `hold` seconds, maybe stand up again."""
    rng, traits = actor.rng, actor.traits
    down = rng.uniform(0.8, 1.2)
    times, values = [0.0, down, down + hold], [0.0, 1.0, 1.0]
    if stand_up:
        times, values = times + [down + hold + rng.uniform(0.8, 1.2)], values + [0.0]
    t = np.arange(actor.frames(times[-1]) + 1) / actor.fps
    amount = keyframes(t, times, values)

    def arms(a):
        return lerp(0.05, 0.7, a), lerp(traits.arm_abduct, 0.2, a), lerp(traits.elbow, 0.9, a)

    return lower_body(actor, stance, amount, rng.uniform(0.38, 0.46), back=0.12, lean=0.75, arms=arms)


def kick(actor: Actor, stance: Stance, foot: str = "right", reps: int = 1) -> Body:
    """`reps` front kicks with `foot`: weight over the other foot, knee up, snap the foot forward to about
    hip height, pull it back, put it down where it was."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s, side = traits.scale, SIDES.index(foot)
    forward = forward_xz(stance.yaw)
    shift, lift, snap, back, down = (rng.uniform(0.3, 0.4), rng.uniform(0.2, 0.26), rng.uniform(0.12, 0.17),
                                     rng.uniform(0.18, 0.24), rng.uniform(0.22, 0.3))
    rep = lift + snap + back + down
    T = actor.frames(2 * shift + reps * rep + 0.1) + 1
    t = np.arange(T) / fps
    body = stand(stance, T, fps, traits)
    support = stance.toes[1 - side] - s * 0.09 * forward  # the pelvis settles over the supporting foot
    over = smoothstep(t / shift) * (1.0 - smoothstep((t - shift - reps * rep) / shift))
    body.pelvis[:, [0, 2]] = lerp(stance.xz, lerp(stance.xz, support, 0.7), over[:, None])
    body.pelvis[:, 1] -= 0.03 * s * over
    plant(body, stance.toes, stance.toe_yaw)

    ground = body.ankle[0, side].copy()
    hip = hip_positions(body)[0, side]
    chamber = ground + np.r_[0.0, 0.3 * s, 0.0] + 0.15 * s * np.r_[forward[0], 0.0, forward[1]]
    reach, height = rng.uniform(0.55, 0.65) * s, rng.uniform(0.5, 0.8) * s
    strike = np.r_[hip[0] + reach * forward[0], height, hip[2] + reach * forward[1]]
    # Keyframes (time, ankle, foot pitch, extension) of each kick: chamber, snap out, pull back, put down.
    keys = [(0.0, ground, 0.0, 0.0), (shift, ground, 0.0, 0.0)]
    for k in range(reps):
        t0 = shift + k * rep
        keys += [(t0 + lift, chamber, 0.5, 0.5), (t0 + lift + snap, strike, 0.7, 1.0),
                 (t0 + lift + snap + back, chamber, 0.5, 0.5), (t0 + rep, ground, 0.0, 0.0)]
    times, points, pitches, extension = (list(column) for column in zip(*keys))
    kicking = (t > shift) & (t < shift + reps * rep)
    body.ankle[:, side] = np.where(kicking[:, None], keyframes(t, times, points), body.ankle[:, side])
    body.foot_pitch[:, side] = np.where(kicking, keyframes(t, times, pitches), body.foot_pitch[:, side])
    extended = keyframes(t, times, extension)
    body.spine[:, 0] -= 0.25 * extended  # lean back against the kick
    body.pelvis_tilt[:, 0] -= 0.1 * extended
    for arm in (LEFT, RIGHT):
        blend_arm(body, arm, over, *arm_pose(arm, 0.5, 0.3, 1.4))
    return body


# ---------------------------------------------------------------- plans: the choices behind each clip
def _pace(rng, ranges: dict, scale: float) -> tuple[str, float]:
    """Draw a pace word and a speed (m/s) from its normalised range; taller people move faster."""
    pace = str(rng.choice(list(ranges)))
    return pace, float(rng.uniform(*ranges[pace]) * np.sqrt(scale))


WALK_PACES = {"forward": {"slow": (0.95, 1.1), "normal": (1.15, 1.4), "fast": (1.45, 1.6)},
              "backward": {"slow": (0.5, 0.65), "normal": (0.7, 0.95)},
              "left": {"slow": (0.35, 0.5), "normal": (0.5, 0.75)},
              "right": {"slow": (0.35, 0.5), "normal": (0.5, 0.75)}}


def _plan_walk(actor, budget, direction=None):
    rng = actor.rng
    direction = direction or str(rng.choice(list(DIRECTIONS)))
    pace, speed = _pace(rng, WALK_PACES[direction], actor.traits.scale)
    return {"action": "walk", "direction": direction, "pace": pace, "speed": round(speed, 3),
            "seconds": float(rng.uniform(min(4.0, budget), budget))}


def _plan_walk_turn(actor, budget):
    rng = actor.rng
    pace, speed = _pace(rng, WALK_PACES["forward"], actor.traits.scale)
    return {"action": "walk", "direction": "forward", "pace": pace, "speed": round(speed, 3),
            "turn": str(rng.choice(["left", "right"])), "angle": int(rng.integers(60, 151)),
            "seconds": float(rng.uniform(min(4.0, budget), budget))}


def _plan_walk_circle(actor, budget):
    rng = actor.rng
    speed = float(rng.uniform(0.95, 1.2) * np.sqrt(actor.traits.scale))
    radius = float(rng.uniform(0.8, 1.4))
    laps = rng.uniform(0.8, 1.2)
    return {"action": "walk", "direction": "forward", "pace": "normal", "speed": round(speed, 3),
            "circle": str(rng.choice(["clockwise", "counterclockwise"])), "radius": round(radius, 2),
            "seconds": float(min(budget, laps * 2 * np.pi * radius / speed))}


def _build_walk(actor, stance, facts, from_rest, to_rest):
    turn = TURN_SIGN.get(facts.get("turn"), 0.0) * np.radians(facts.get("angle", 0))
    circling = {"clockwise": -1.0, "counterclockwise": 1.0}.get(facts.get("circle"), 0.0)
    curvature = circling / facts.get("radius", 1.0)
    return walk(actor, stance, facts["seconds"], facts["speed"], facts["direction"], turn, curvature,
                from_rest, to_rest)


def _plan_gait(action, speeds):
    def plan(actor, budget):
        speed = actor.rng.uniform(*speeds) * np.sqrt(actor.traits.scale)
        return {"action": action, "direction": "forward", "speed": round(float(speed), 3),
                "seconds": float(actor.rng.uniform(min(4.0, budget), budget))}
    return plan


def _plan_stand(actor, budget):
    look = bool(actor.rng.random() < 0.5)
    return {"action": "stand", "look_around": look,
            "seconds": float(actor.rng.uniform(min(2.0, budget), budget))}


def _build_stand(actor, stance, facts, from_rest, to_rest):
    return idle(actor, stance, facts["seconds"], glance=0.8 if facts["look_around"] else 0.15)


def _plan_jump(direction):
    def plan(actor, budget):
        rng = actor.rng
        reps = int(rng.integers(1, max(1, min(3, int(budget // 2.0))) + 1))
        return {"action": "jump", "direction": direction, "reps": reps,
                "height": round(float(rng.uniform(0.12, 0.28 if direction == "in_place" else 0.24)), 3),
                "distance": round(float(rng.uniform(0.4, 1.0)) if direction == "forward" else 0.0, 3)}
    return plan


def _build_jump(actor, stance, facts, from_rest, to_rest):
    return jump(actor, stance, facts["reps"], facts["distance"] * actor.traits.scale, facts["height"])


def _plan_squat(actor, budget):
    return {"action": "squat", "reps": int(actor.rng.integers(1, max(1, min(4, int(budget // 2.8))) + 1)),
            "depth": round(float(actor.rng.uniform(0.3, 0.45)), 3)}


def _build_squat(actor, stance, facts, from_rest, to_rest):
    return squat(actor, stance, facts["reps"], facts["depth"])


def _plan_crouch(actor, budget):
    stand_up = bool(actor.rng.random() < 0.6)
    hold = float(actor.rng.uniform(0.8 if stand_up else 1.5, max(2.0, budget - (2.6 if stand_up else 1.4))))
    return {"action": "crouch", "stand_up": stand_up, "hold": round(hold, 2)}


def _build_crouch(actor, stance, facts, from_rest, to_rest):
    return crouch(actor, stance, facts["hold"], facts["stand_up"])


def _plan_kick(actor, budget):
    return {"action": "kick", "foot": str(actor.rng.choice(SIDES)),
            "reps": int(actor.rng.integers(1, max(1, min(3, int((budget - 0.9) // 1.0))) + 1))}


def _build_kick(actor, stance, facts, from_rest, to_rest):
    return kick(actor, stance, facts["foot"], facts["reps"])


def _plan_turn(action):
    def plan(actor, budget):
        rng = actor.rng
        if action == "turn":
            return {"action": "turn", "direction": str(rng.choice(SIDES)), "angle": 180,
                    "turn_seconds": round(float(rng.uniform(1.4, 2.2)), 2)}
        turns = int(rng.integers(1, 3))
        return {"action": "spin", "direction": str(rng.choice(SIDES)), "angle": 360 * turns, "turns": turns,
                "turn_seconds": round(float(turns * rng.uniform(0.9, 1.4)), 2)}
    return plan


def _build_turn(actor, stance, facts, from_rest, to_rest):
    angle = TURN_SIGN[facts["direction"]] * np.radians(facts["angle"])
    if facts["action"] == "spin":
        return spin(actor, stance, angle, facts["turn_seconds"])
    return turn_in_place(actor, stance, facts["turn_seconds"] + 1.0, angle, facts["turn_seconds"])


GESTURE_RATES = {"wave": (1.5, 2.5), "clap": (1.5, 2.5), "punch": (1.2, 2.0)}  # repetitions per second


def _plan_gesture(action):
    def plan(actor, budget):
        rng = actor.rng
        facts = {"action": action}
        if action in ("wave", "raise_hands"):
            facts["hand"] = str(rng.choice(["left", "right", "both"], p=[0.4, 0.4, 0.2]))
        if action == "punch":
            facts["hand"] = str(rng.choice(["left", "right", "both"]))
        if action in GESTURE_RATES:
            both = facts.get("hand") == "both"
            low, high = {"wave": (2, 5), "clap": (2, 8), "punch": (2, 6) if both else (1, 4)}[action]
            facts["reps"] = int(rng.integers(low, high + 1))
            facts["seconds"] = min(budget, facts["reps"] / rng.uniform(*GESTURE_RATES[action]) + 0.9)
        else:
            facts["seconds"] = float(rng.uniform(min(2.0, budget), min(budget, 4.5)))
        if action == "bow":
            facts["angle"] = round(float(rng.uniform(0.35, 1.1)), 2)
        if action == "stretch":
            facts["style"] = str(rng.choice(["overhead", "side", "arms_out"]))
            if facts["style"] == "side":
                facts["first"] = str(rng.choice(SIDES))
                facts["seconds"] = max(facts["seconds"], min(budget, 3.5))
        return facts
    return plan


def _build_gesture(actor, stance, facts, from_rest, to_rest):
    body = idle(actor, stance, facts["seconds"])
    options = {k: facts[k] for k in ("hand", "reps", "angle", "style", "first") if k in facts}
    GESTURES[facts["action"]](body, 0, body.frames - 1, actor.fps, actor.rng, **options)
    return body


ACTIONS = {
    "stand": (_plan_stand, _build_stand),
    "walk": (lambda a, b: _plan_walk(a, b, "forward"), _build_walk),
    "walk_backward": (lambda a, b: _plan_walk(a, b, "backward"), _build_walk),
    "walk_sideways": (lambda a, b: _plan_walk(a, b, str(a.rng.choice(["left", "right"]))), _build_walk),
    "walk_turn": (_plan_walk_turn, _build_walk),
    "walk_circle": (_plan_walk_circle, _build_walk),
    "jog": (_plan_gait("jog", (2.0, 2.5)), _build_walk),
    "run": (_plan_gait("run", (2.8, 4.0)), _build_walk),
    "jump": (_plan_jump("in_place"), _build_jump),
    "jump_forward": (_plan_jump("forward"), _build_jump),
    "squat": (_plan_squat, _build_squat),
    "crouch": (_plan_crouch, _build_crouch),
    "kick": (_plan_kick, _build_kick),
    "turn_around": (_plan_turn("turn"), _build_turn),
    "spin": (_plan_turn("spin"), _build_turn),
    **{name: (_plan_gesture(name), _build_gesture) for name in GESTURES},
}
LOCOMOTION = {"walk", "walk_backward", "walk_sideways", "walk_turn", "walk_circle", "jog", "run"}
# Blocks that chain well as the first or second half of a "then" sequence.
SEQUENCE_STEPS = ("walk", "walk_backward", "walk_sideways", "jog", "run", "jump", "jump_forward", "squat",
                  "kick", "turn_around", "spin", "wave", "clap", "punch", "raise_hands", "bow", "stretch",
                  "stand")


def perform(actor: Actor, stance: Stance, steps: list[tuple[str, dict]], lead: float = 0.0,
            tail: float = 0.0) -> Body:
    """Run the (action name, facts) steps one after another, with idle lead-in / tail seconds. Locomotion
    starts in stride when it opens the clip and stops / starts from standing next to other steps."""
    body = idle(actor, stance, lead) if lead > 0 else None
    for i, (name, facts) in enumerate(steps):
        build = ACTIONS[name][1]
        to_rest = i < len(steps) - 1 or tail > 0
        if body is None:
            body = build(actor, stance, facts, False, to_rest)
        else:
            body = then(body, partial(build, actor, facts=facts, from_rest=True, to_rest=to_rest))
    if tail > 0:
        body = then(body, lambda start: idle(actor, start, tail))
    return body


def _random_start(actor: Actor) -> Stance:
    rng = actor.rng
    return Stance.neutral(rng.uniform(-2.0, 2.0, size=2), float(rng.uniform(-np.pi, np.pi)), actor.traits)


def _clip(actor: Actor, kind: str, steps: list[tuple[str, dict]], lead: float, tail: float) -> Clip:
    body = perform(actor, _random_start(actor), steps, lead, tail)
    pad = 2.0 - body.frames / actor.fps
    if pad > 0:  # every clip lasts at least 2 s
        body = then(body, lambda start: idle(actor, start, pad + 0.1))
    facts = steps[0][1] if len(steps) == 1 else {"action": "sequence", "steps": [f for _, f in steps]}
    scene, individual = phrasing.single_texts(facts, actor.rng, actor.traits.scale)
    return Clip(persons=[body.person()], scene_text=scene, person_texts=[individual], kind=kind,
                fps=actor.fps, facts=facts)


def single_kind(name: str):
    def generate(rng: np.random.Generator, fps: int) -> Clip:
        actor = Actor(Traits.sample(rng), fps, rng)
        facts = ACTIONS[name][0](actor, 8.8)
        lead = 0.0 if name in LOCOMOTION and rng.random() < 0.7 else float(rng.uniform(0.0, 0.6))
        tail = 0.0 if name in LOCOMOTION and rng.random() < 0.7 else float(rng.uniform(0.0, 0.6))
        if facts.get("stand_up") is False:  # the clip ends crouched: nothing may follow
            tail = 0.0
        if facts.get("holding") in ("before", "throughout"):  # holds an object from the start: the idle
            lead = 0.0  # arms of a lead-in would have to drop it
        if facts.get("holding") in ("after", "throughout"):  # holds an object at the end
            tail = 0.0
        if facts.get("start") == "seated":  # the clip begins seated: a standing lead-in cannot precede it
            lead = 0.0
        return _clip(actor, name, [(name, facts)], lead, tail)
    return generate


def _sequence(rng: np.random.Generator, fps: int) -> Clip:
    actor = Actor(Traits.sample(rng), fps, rng)
    first, second = rng.choice(SEQUENCE_STEPS, size=2, replace=False)
    steps = [(str(name), ACTIONS[str(name)][0](actor, 4.3)) for name in (first, second)]
    return _clip(actor, "sequence", steps, lead=float(rng.uniform(0.0, 0.3)), tail=float(rng.uniform(0.0, 0.3)))


SINGLE = {name: single_kind(name) for name in ACTIONS}
SINGLE["sequence"] = _sequence
