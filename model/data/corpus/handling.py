"""Single-person kinds handling a (mimed) object, and more full-body gestures (numpy only).

Built on the blocks of model/data/corpus/actions.py; importing it (the package does) merges its kinds into
ACTIONS and SINGLE. The object is not in the skeleton: the hands show it (a box's width apart, a floor
point they reach for, a throw's arc and release).

  Objects: pick_up, put_down (bend or squat to a point on the floor in front), throw (overhand, stepping
  with the opposite foot), catch (hands up in front, absorb, hold), carry (walk holding a box in front),
  push_object, pull_object (lean in / back with both hands on it, stepping slowly forward / backward).
  Gestures: jumping_jacks, cheer, point, salute, shrug, look_around.

  hops(actor, stance, landings, height) is the small two-footed hop block of the jumping jacks and the
  cheer's jumps: landings is the list of (toes (2, 2), toe_yaw (2,)) each hop lands on.

A fact "holding" ("after", "before", "throughout") says the object is held at the end / the start / all
along: the single-clip generator then adds no idle tail / lead, whose arms would drop the object.
"""
from __future__ import annotations

import numpy as np

from model.data.corpus import phrasing
from model.data.corpus.actions import (
    ACTIONS,
    HANDS,
    SINGLE,
    Actor,
    blend_arm,
    hermite,
    idle,
    lower_body,
    mirror_arm,
    single_kind,
    slerp_arc,
    then,
    walk,
)
from model.data.corpus.phrasing import choose, counted, hand_words, times
from model.data.corpus.rig import (
    GRAVITY,
    HIP,
    KNEE,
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
    Body,
    Stance,
    ankle_from_toe,
    arm_pose,
    forward_xz,
    keyframes,
    left_xz,
    lerp,
    locomote,
    min_jerk,
    smoothstep,
    stand,
    window,
)
from model.skeleton import STANDARD_OFFSETS, standing_pelvis_height

MIDLINE = -SHOULDER_REST[LEFT, 0]  # chest-frame x of the body's midline from the left shoulder (x outward)
HOLD_POLE = np.array([0.6, -1.0, -0.3])  # elbows down and out behind a held object (left arm; mirror it)


def _box_grip(side: int, width: float, height: float, ahead: float) -> np.ndarray:
    """Chest-frame wrist target holding a box `width` wide in both hands, `height` below / `ahead` of the
    shoulder."""
    return mirror_arm([MIDLINE + width / 2, height, ahead], side)


def _arc_keys(t, times, points) -> np.ndarray:
    """Chest-frame wrist path through `points` (K, 3) at `times` (K,): min-jerk in time, each leg an arc
    around the shoulder (directions by slerp), so a swinging arm stays long instead of folding."""
    points = np.asarray(points, dtype=np.float64)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    w = min_jerk((t - np.asarray(times)[i]) / np.maximum(np.diff(times)[i], 1e-9))
    return slerp_arc(points[i], points[i + 1], w)


# ---------------------------------------------------------------- picking up and putting down
BEND_STYLES = {  # pelvis drop (m), hips back (m), torso lean (radians) at the bottom
    "squat": ((0.52, 0.58), 0.12, (0.95, 1.1)),
    "bend": ((0.42, 0.48), 0.22, (1.3, 1.45)),
}


def _floor_grip(stance: Stance, side: int, hand: str, facts: dict, scale: float) -> np.ndarray:
    """World wrist target on the object in front of the feet: both hands a box's width apart, one hand
    in front of its own foot."""
    across = OUTWARD[side] * (facts["width"] / 2 if hand == "both" else 0.12)
    xz = stance.xz + scale * (facts["ahead"] * forward_xz(stance.yaw) + across * left_xz(stance.yaw))
    return np.array([xz[0], scale * facts["grip"], xz[1]])


def _held(side: int, hand: str, facts: dict):
    """Chest-frame wrist target and elbow pole of the hand(s) holding the object at waist height."""
    if hand == "both":
        return _box_grip(side, facts["width"], -0.36, 0.3), mirror_arm(HOLD_POLE, side)
    return arm_pose(side, 0.4, 0.15, 1.25)


def _to_the_floor(actor: Actor, stance: Stance, facts: dict, lifting: bool) -> Body:
    """Bend (or squat) down to the object on the floor in front and stand up again; lifting: the hands
    come up holding it, else they go down holding it and come back empty."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    (low, high), back, (lean_low, lean_high) = BEND_STYLES[facts["style"]]
    hold, down, grasp, up = (rng.uniform(0.5, 1.0), rng.uniform(0.9, 1.3), rng.uniform(0.2, 0.5),
                             rng.uniform(1.0, 1.4))
    before = hold if not lifting else rng.uniform(0.1, 0.3)
    after = hold if lifting else rng.uniform(0.2, 0.4)
    times = np.cumsum([0.0, before, down, grasp, up, after])
    t = np.arange(actor.frames(times[-1]) + 1) / actor.fps
    amount = keyframes(t, times, [0, 0, 1, 1, 0, 0])

    def arms(a):  # a free hand goes to the knee as the torso bends
        return lerp(0.05, 0.9, a), np.full_like(a, traits.arm_abduct), lerp(traits.elbow, 1.2, a)

    body = lower_body(actor, stance, amount, rng.uniform(low, high), back, rng.uniform(lean_low, lean_high), arms)
    if facts["hand"] != "both":  # the free hand rests on its thigh just above the knee
        free = 1 - SIDES.index(facts["hand"])
        joints = body.person().joints()
        thigh = lerp(joints[:, KNEE[free]], joints[:, HIP[free]], 0.2) + np.array([0.0, 0.05 * s, 0.0])
        body.wrist_world[:, free] = thigh
        body.reach[:, free] = smoothstep((amount - 0.3) / 0.5)
    reaching = keyframes(t, [times[1] + 0.4 * down, times[2], times[3], times[3] + 0.7 * up], [0, 1, 1, 0])
    holding = (t >= times[3]) if lifting else (t < times[2] + 0.5 * grasp)
    for side in HANDS[facts["hand"]]:
        body.wrist_world[:, side] = _floor_grip(stance, side, facts["hand"], facts, s)
        body.reach[:, side] = reaching
        blend_arm(body, side, holding.astype(np.float64), *_held(side, facts["hand"], facts))
    return body


def _plan_handle(action):
    def plan(actor, budget):
        rng = actor.rng
        hand = str(rng.choice(["both", "left", "right"], p=[0.5, 0.25, 0.25]))
        facts = {"action": action, "hand": hand, "style": str(rng.choice(list(BEND_STYLES))),
                 "object": str(rng.choice(["box", "crate", "package"] if hand == "both" else
                                          ["ball", "bottle", "cup", "phone"])),
                 "width": round(float(rng.uniform(0.28, 0.44)), 3),
                 "ahead": round(float(rng.uniform(0.3, 0.4)), 3), "grip": round(float(rng.uniform(0.15, 0.25)), 3),
                 "holding": "after" if action == "pick_up" else "before"}
        return facts
    return plan


def _build_handle(actor, stance, facts, from_rest, to_rest):
    return _to_the_floor(actor, stance, facts, lifting=facts["action"] == "pick_up")


# ---------------------------------------------------------------- throwing and catching
def _touch_down(body: Body, side: int) -> int:
    """The last frame the foot `side` comes down onto the floor."""
    up = body.ankle[:, side, 1] > body.ankle[-1, side, 1] + 0.01 * body.scale
    return int(np.flatnonzero(up)[-1]) + 1 if up.any() else 0


def throw(actor: Actor, stance: Stance, hand: str) -> Body:
    """Overhand throw: the arm winds back and up, the opposite foot steps forward, the chest turns through
    and the hand whips over the shoulder to release ahead as the foot lands, then follows through across
    the body; the other foot steps up beside it."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s, side = traits.scale, SIDES.index(hand)
    other = 1 - side
    wind, settle = rng.uniform(0.7, 1.0), rng.uniform(0.9, 1.3)
    T = actor.frames(wind + 0.8 + settle) + 1
    t = np.arange(T) / fps
    distance = s * rng.uniform(0.25, 0.4)
    travel = distance * min_jerk((t - wind + 0.2) / 0.8)
    path = stance.xz + travel[:, None] * forward_xz(stance.yaw)
    body = locomote(path, np.full(T, stance.yaw), fps, traits, start=stance, phase=0.02 if side == LEFT else 0.52)
    release = _touch_down(body, other) / fps + rng.uniform(0.0, 0.06)
    whip = rng.uniform(0.2, 0.24)
    cocked, follow = release - whip, release + rng.uniform(0.25, 0.35)
    start, end = max(cocked - rng.uniform(0.5, 0.7), 0.0), follow + rng.uniform(0.4, 0.6)
    keys = [start, cocked, release, follow, end]
    path = _arc_keys(t, keys, [mirror_arm(p, side) for p in ([0.12, -0.42, -0.18], [0.22, 0.18, -0.22],
                                                          [0.02, 0.26, 0.44], [-0.22, -0.3, 0.3],
                                                          [-0.22, -0.3, 0.3])])
    pole = keyframes(t, keys, [mirror_arm(p, side) for p in ([0.3, -1.0, -0.3], [1.0, -0.3, -0.6], [1.0, 0.0, 0.0],
                                                          [0.5, -1.0, 0.0], [0.5, -1.0, 0.0])])
    weight = keyframes(t, [start, 0.5 * (start + cocked), follow, end], [0, 1, 1, 0])
    blend_arm(body, side, weight, path, pole)
    # The other arm points at the target during the wind-up, then tucks in to the chest.
    guide = keyframes(t, [start, cocked, follow, end], [0, 1, 0.7, 0])
    tuck = keyframes(t, [start, cocked, follow], [0.0, 0.0, 1.0])
    flex, elbow = lerp(1.0, 0.4, tuck), lerp(0.4, 1.6, tuck)
    blend_arm(body, other, guide, *arm_pose(other, flex, 0.2, elbow))
    # The chest turns away in the wind-up and through at the release, leaning back then forward.
    turn = OUTWARD[side] * keyframes(t, keys, [0.0, 0.4, -0.15, -0.3, 0.0])  # + turns that shoulder back
    body.spine[:, 2] += turn
    body.pelvis_tilt[:, 2] += 0.4 * turn
    body.spine[:, 0] += keyframes(t, keys, [0.0, -0.12, 0.2, 0.3, 0.0])
    return body


def _plan_throw(actor, budget):
    rng = actor.rng
    return {"action": "throw", "hand": str(rng.choice(SIDES, p=[0.3, 0.7])),
            "object": str(rng.choice(["ball", "stone", "baseball"]))}


def _build_throw(actor, stance, facts, from_rest, to_rest):
    return throw(actor, stance, facts["hand"])


def catch(actor: Actor, stance: Stance, high: bool) -> Body:
    """Both hands come up in front (at face height when high, else chest height), meet the object, give
    with it toward the chest while the knees soften, and hold it there."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    ready, wait, absorb, hold = (rng.uniform(0.4, 0.7), rng.uniform(0.3, 0.8), rng.uniform(0.2, 0.3),
                                 rng.uniform(0.8, 1.6))
    times = np.cumsum([0.0, ready, wait, absorb])
    body = idle(actor, stance, times[-1] + hold, glance=0.05)
    t = np.arange(body.frames) / fps
    height = rng.uniform(0.05, 0.15) if high else rng.uniform(-0.2, -0.1)
    apart = rng.uniform(0.16, 0.24)
    out = [_box_grip(LEFT, apart, height, rng.uniform(0.4, 0.45)),
           _box_grip(LEFT, apart, height - 0.08, rng.uniform(0.24, 0.3))]
    weight = keyframes(t, times[:2], [0, 1])
    give = keyframes(t, times[2:], [0, 1])
    for side in (LEFT, RIGHT):
        wrist = mirror_arm(lerp(out[0], out[1], give[:, None]), side)
        blend_arm(body, side, weight, wrist, mirror_arm(HOLD_POLE, side))
    body.pelvis[:, 1] -= traits.scale * rng.uniform(0.03, 0.06) * np.sin(np.pi * give)
    body.spine[:, 0] += 0.1 * weight - 0.08 * np.sin(np.pi * give)
    body.neck[:, 0] += (-0.25 if high else 0.1) * weight
    return body


def _plan_catch(actor, budget):
    rng = actor.rng
    return {"action": "catch", "high": bool(rng.random() < 0.4), "object": str(rng.choice(["ball", "package"])),
            "holding": "after"}


def _build_catch(actor, stance, facts, from_rest, to_rest):
    return catch(actor, stance, facts["high"])


# ---------------------------------------------------------------- carrying, pushing, pulling
def carry(actor: Actor, stance: Stance, seconds: float, speed: float, width: float) -> Body:
    """Walk forward holding a box `width` wide in both hands in front, at waist to chest height; the
    chest leans back a little against its weight."""
    rng = actor.rng
    body = walk(actor, stance, seconds, speed)
    height, ahead = rng.uniform(-0.4, -0.22), rng.uniform(0.3, 0.38)
    for side in (LEFT, RIGHT):
        blend_arm(body, side, np.ones(body.frames), _box_grip(side, width, height, ahead), mirror_arm(HOLD_POLE, side))
    body.spine[:, 0] -= rng.uniform(0.03, 0.08)
    body.spine[:, 2] *= 0.4  # the held box keeps the chest from swinging with the arms
    return body


def _plan_carry(actor, budget):
    rng = actor.rng
    return {"action": "carry", "object": str(rng.choice(["box", "crate", "package"])),
            "speed": round(float(rng.uniform(0.9, 1.25) * np.sqrt(actor.traits.scale)), 3),
            "width": round(float(rng.uniform(0.28, 0.44)), 3),
            "seconds": float(rng.uniform(min(4.0, budget), budget)), "holding": "throughout"}


def _build_carry(actor, stance, facts, from_rest, to_rest):
    return carry(actor, stance, facts["seconds"], facts["speed"], facts["width"])


def shove(actor: Actor, stance: Stance, seconds: float, speed: float, direction: str) -> Body:
    """Both hands on something heavy at chest (pushing) or waist (pulling) height, leaning into it or
    back from it, stepping slowly `direction` ("forward": push, "backward": pull); the hands go to it
    before the first step and come off after the last."""
    rng, fps = actor.rng, actor.fps
    body = walk(actor, stance, seconds, speed, direction, from_rest=True, to_rest=True)
    on = window(body.frames, 0, body.frames - 1, rng.uniform(0.4, 0.6) * fps)
    pushing = direction == "forward"
    height, ahead = (rng.uniform(-0.15, -0.05), rng.uniform(0.34, 0.4)) if pushing else \
        (rng.uniform(-0.3, -0.2), rng.uniform(0.38, 0.44))
    width = rng.uniform(0.3, 0.45)
    for side in (LEFT, RIGHT):
        blend_arm(body, side, on, _box_grip(side, width, height, ahead), mirror_arm([0.5, -1.0, -0.2], side))
    lean = rng.uniform(0.2, 0.35) if pushing else -rng.uniform(0.12, 0.22)
    body.spine[:, 0] += on * lean
    body.pelvis_tilt[:, 0] += on * 0.4 * lean
    body.spine[:, 2] *= 1.0 - 0.6 * on  # both hands on the object: the chest hardly counter-turns
    return body


def _plan_shove(action, direction, speeds):
    def plan(actor, budget):
        rng = actor.rng
        return {"action": action, "direction": direction,
                "object": str(rng.choice(["box", "cart", "crate"] if direction == "forward" else
                                         ["box", "cart", "crate", "sled"])),
                "speed": round(float(rng.uniform(*speeds)), 3),
                "seconds": float(rng.uniform(min(3.5, budget), min(budget, 6.5)))}
    return plan


def _build_shove(actor, stance, facts, from_rest, to_rest):
    return shove(actor, stance, facts["seconds"], facts["speed"], facts["direction"])


# ---------------------------------------------------------------- hopping: jumping jacks and cheering
def hops(actor: Actor, stance: Stance, landings, height: float) -> tuple[Body, np.ndarray]:
    """Small two-footed hops on the balls of the feet, landing k on the feet `landings[k]` = (toes (2, 2),
    toe_yaw (2,)), the pelvis `height` m over its take-off height in flight and giving at each landing;
    a dip before the first and a settle to standing after the last. Returns the body and the times (s)
    of the landings."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s = traits.scale
    prep, contact, settle = rng.uniform(0.3, 0.45), rng.uniform(0.2, 0.28), rng.uniform(0.35, 0.5)
    flight = 2.0 * np.sqrt(2.0 * height / GRAVITY)
    v0 = np.sqrt(2.0 * GRAVITY * height)
    take_offs = prep + np.arange(len(landings)) * (flight + contact)
    lands = take_offs + flight
    T = actor.frames(lands[-1] + contact + settle) + 1
    t = np.arange(T) / fps
    body = stand(stance, T, fps, traits)
    upright = standing_pelvis_height(s) - KNEE_SLACK * s
    toes_up = rng.uniform(0.6, 0.8)
    launch_ankle = ankle_from_toe(np.array([0.0, s * TOE_HEIGHT, 0.0]), 0.0, toes_up, s)[1]
    launch = launch_ankle + s * (0.97 * (THIGH + SHIN) - STANDARD_OFFSETS[HIP[LEFT], 1])
    dip = rng.uniform(0.06, 0.1) * s
    # Pelvis height: dip and drive up, ballistic flights, springing contacts between them, settle.
    y = hermite(t, prep, upright, 0.0, launch, v0) - dip * np.sin(np.pi * np.clip(t / prep, 0, 1)) ** 2
    feet = [(stance.toes, stance.toe_yaw)] + list(landings)
    toes, yaws = np.repeat(stance.toes[None], T, 0), np.repeat(stance.toe_yaw[None], T, 0)
    airborne = np.zeros(T, dtype=bool)
    for k, (take_off, land) in enumerate(zip(take_offs, lands)):
        air = (t >= take_off) & (t < land)
        airborne |= air
        y = np.where(air, launch + v0 * (t - take_off) - 0.5 * GRAVITY * (t - take_off) ** 2, y)
        last = k == len(lands) - 1
        on = t >= land
        if last:
            ground = hermite(t - land, contact, launch, -v0, upright - dip, 0.0)
            ground = np.where(t - land < contact, ground,
                              upright - dip * (1 - min_jerk((t - land - contact) / settle)))
        else:
            ground = hermite(t - land, contact, launch, -v0, launch, v0)
        y = np.where(on & ((t < land + contact) | last), ground, y)
        across = min_jerk((t - take_off) / flight)[:, None, None]
        moving = (t >= take_off)[:, None, None]
        toes = np.where(moving, lerp(feet[k][0], feet[k + 1][0], across), toes)
        yaws = np.where(moving[..., 0], lerp(feet[k][1], feet[k + 1][1], across[..., 0]), yaws)
    body.pelvis[:, 1] = y
    bent = (upright - np.minimum(y, upright)) / s
    body.pelvis_tilt[:, 0] = 0.8 * bent
    body.spine[:, 0] += 1.0 * bent
    springing = 1.0 - smoothstep((t - lands[-1]) / contact)  # on the balls of the feet until the last landing
    pitch = toes_up * np.where(airborne, 1.0, springing * smoothstep(t / prep) * lerp(0.6, 1.0, np.abs(
        np.cos(np.pi * np.clip((t - lands[np.clip(np.searchsorted(lands, t) - 1, 0, None)]) / contact, 0, 1)))))
    for side in (LEFT, RIGHT):
        lift = np.where(airborne, y - launch, 0.0)
        toe = np.stack([toes[:, side, 0], s * TOE_HEIGHT + lift, toes[:, side, 1]], -1)
        body.ankle[:, side] = ankle_from_toe(toe, yaws[:, side], pitch, s)
        body.foot_yaw[:, side] = yaws[:, side]
        body.foot_pitch[:, side] = pitch
    return body, lands


def jumping_jacks(actor: Actor, stance: Stance, reps: int) -> Body:
    """`reps` jumping jacks: hop the feet apart with the arms swinging out and up to meet over the head,
    hop them back together with the arms down at the sides."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    half = s * rng.uniform(0.26, 0.33)
    apart = (stance.xz + OUTWARD[:, None] * half * left_xz(stance.yaw) + s * TOE_AHEAD * forward_xz(stance.yaw),
             stance.toe_yaw + OUTWARD * (traits.toe_out + 0.2))
    together = (stance.toes, stance.toe_yaw)
    body, lands = hops(actor, stance, [apart, together] * reps, rng.uniform(0.04, 0.07))
    t = np.arange(body.frames) / actor.fps
    spread = keyframes(t, np.r_[lands[0] - 0.45, lands + 0.1], np.r_[0.0, np.tile([1.0, 0.0], reps)])
    up = np.array([rng.uniform(0.03, 0.1), 0.47, rng.uniform(0.0, 0.08)])
    for side in (LEFT, RIGHT):
        blend_arm(body, side, spread, mirror_arm(up, side), mirror_arm([1.0, 0.2, -0.4], side),
                  via=mirror_arm([0.52, 0.0, 0.05], side))
    return body


def cheer(actor: Actor, stance: Stance, seconds: float, style: str, jumps: int) -> Body:
    """Both arms up over the head, the fists pumping (style "pump") or the hands waving side to side
    ("wave"), with `jumps` small hops in place."""
    rng, fps = actor.rng, actor.fps
    if jumps:
        body, _ = hops(actor, stance, [(stance.toes, stance.toe_yaw)] * jumps, rng.uniform(0.05, 0.1))
        body = body if body.frames >= actor.frames(seconds) else _idle_after(actor, body, seconds)
    else:
        body = idle(actor, stance, seconds, glance=0.1)
    T = body.frames
    t = np.arange(T) / fps
    weight = window(T, 0, T - 1, rng.uniform(0.35, 0.5) * fps)
    beat = 2 * np.pi * rng.uniform(1.6, 2.4) * t
    for side in (LEFT, RIGHT):
        if style == "pump":
            lift = 0.5 + 0.5 * np.sin(beat + np.pi * side * (rng.random() < 0.5))
            wrist = np.stack([np.full(T, 0.2), 0.25 + 0.22 * lift, 0.06 + 0.04 * lift], -1)
        else:
            sway = np.sin(beat / 2)
            wrist = np.stack([0.22 + 0.12 * sway * OUTWARD[side], np.full(T, 0.44), np.full(T, 0.08)], -1)
        blend_arm(body, side, weight, mirror_arm(wrist, side), mirror_arm([1.0, 0.0, -0.4], side),
                  via=mirror_arm([0.4, 0.0, 0.3], side))
    body.neck[:, 0] -= weight * rng.uniform(0.1, 0.25)  # chin up
    return body


def _idle_after(actor: Actor, body: Body, seconds: float) -> Body:
    """`body` followed by standing until the whole lasts `seconds`."""
    return then(body, lambda start: idle(actor, start, seconds - body.frames / actor.fps + 1.0 / actor.fps))


def _plan_jacks(actor, budget):
    return {"action": "jumping_jacks", "reps": int(actor.rng.integers(3, 9))}


def _build_jacks(actor, stance, facts, from_rest, to_rest):
    return jumping_jacks(actor, stance, facts["reps"])


def _plan_cheer(actor, budget):
    rng = actor.rng
    return {"action": "cheer", "style": str(rng.choice(["pump", "wave"])),
            "jumps": int(rng.choice([0, 2, 3, 4], p=[0.5, 0.2, 0.15, 0.15])),
            "seconds": float(rng.uniform(2.5, min(budget, 4.5)))}


def _build_cheer(actor, stance, facts, from_rest, to_rest):
    return cheer(actor, stance, facts["seconds"], facts["style"], facts["jumps"])


# ---------------------------------------------------------------- gestures on a standing body
def point(body: Body, t0: float, t1: float, fps: int, rng, hand: str = "right", direction: str = "forward") -> None:
    """The arm raised straight out at shoulder height, pointing `direction` ("forward", or "left" /
    "right": out to its own side, the head turning that way), held, lowered."""
    side = SIDES.index(hand)
    weight = window(body.frames, t0, t1, rng.uniform(0.4, 0.6) * fps)
    aim = rng.uniform(-0.05, 0.1)
    if direction == "forward":
        wrist, pole = [MIDLINE * rng.uniform(0.0, 0.3), aim, 0.48], [0.5, -1.0, 0.0]
    else:
        wrist, pole = [0.48, aim, rng.uniform(0.0, 0.12)], [0.0, -1.0, -0.4]
        body.neck[:, 2] += weight * OUTWARD[side] * rng.uniform(0.5, 0.8)
        body.spine[:, 2] += weight * OUTWARD[side] * rng.uniform(0.05, 0.15)
    blend_arm(body, side, weight, mirror_arm(wrist, side), mirror_arm(pole, side))


SALUTE_WRIST = np.array([-0.06, 0.14, 0.13])  # right wrist at the brow, elbow out (left-arm axes, mirrored)


def salute(body: Body, t0: float, t1: float, fps: int, rng) -> None:
    """Standing straight, the right hand snaps up to the brow, elbow out at shoulder height, held, and
    comes down; the left arm hangs straight."""
    weight = window(body.frames, t0, t1, rng.uniform(0.3, 0.45) * fps)
    wrist = SALUTE_WRIST + np.array([0.0, rng.uniform(-0.02, 0.02), rng.uniform(-0.02, 0.02)])
    blend_arm(body, RIGHT, weight, mirror_arm(wrist, RIGHT), mirror_arm([1.0, -0.1, 0.2], RIGHT))
    blend_arm(body, LEFT, weight, *arm_pose(LEFT, 0.0, 0.03, 0.05))
    body.spine[:, 0] -= weight * 0.04  # chest up
    body.neck[:, :2] *= 1.0 - weight[:, None]  # eyes front


def shrug(body: Body, t0: float, t1: float, fps: int, rng, reps: int = 1) -> None:
    """`reps` shrugs: the shoulders pull up as the forearms turn out in front, palms up, then drop."""
    T = body.frames
    span = (t1 - t0) / reps
    amount = np.zeros(T)
    for k in range(reps):
        start = t0 + k * span
        up, hold = rng.uniform(0.18, 0.25) * span, rng.uniform(0.15, 0.3) * span
        amount += keyframes(np.arange(T), [start, start + up, start + up + hold, start + 2 * up + hold + 0.15 * span],
                            [0, 1, 1, 0])
    lift = rng.uniform(0.35, 0.5)
    body.collar += lift * amount[:, None]
    for side in (LEFT, RIGHT):
        blend_arm(body, side, amount, *arm_pose(side, 0.2, 0.35, 1.35))
    body.neck[:, 1] += amount * rng.uniform(-0.15, 0.15)  # head tilts
    body.neck[:, 0] -= amount * 0.05


def look_around(body: Body, t0: float, t1: float, fps: int, rng, first: str = "left", behind: bool = False) -> None:
    """Turn the head and upper body to look to the `first` side, then the other, then face ahead again;
    behind: far round, over the shoulder. The feet stay planted, the hips turn a little."""
    turn = rng.uniform(1.7, 2.0) if behind else rng.uniform(1.0, 1.4)
    sign = 1.0 if first == "left" else -1.0
    times = np.linspace(t0, t1, 8)
    angle = turn * sign * keyframes(np.arange(body.frames), times, [0, 1, 1, 0, -1, -1, 0, 0])
    body.neck[:, 2] += 0.45 * angle
    body.spine[:, 2] += 0.35 * angle
    body.pelvis_tilt[:, 2] += 0.2 * angle


def _plan_gesture(action):
    def plan(actor, budget):
        rng = actor.rng
        facts = {"action": action}
        if action == "point":
            facts["hand"] = str(rng.choice(SIDES))
            facts["direction"] = str(rng.choice(["forward", facts["hand"]]))
            facts["seconds"] = float(rng.uniform(2.5, 4.5))
        elif action == "salute":
            facts["hand"] = "right"
            facts["seconds"] = float(rng.uniform(2.2, 4.0))
        elif action == "shrug":
            facts["reps"] = int(rng.choice([1, 2, 3], p=[0.5, 0.3, 0.2]))
            facts["seconds"] = float(facts["reps"] * rng.uniform(1.1, 1.5) + 0.4)
        else:
            facts["first"] = str(rng.choice(SIDES))
            facts["behind"] = bool(rng.random() < 0.4)
            facts["seconds"] = float(rng.uniform(4.0, min(budget, 6.5)))
        return facts
    return plan


GESTURES = {"point": point, "salute": salute, "shrug": shrug, "look_around": look_around}


def _build_gesture(actor, stance, facts, from_rest, to_rest):
    body = idle(actor, stance, facts["seconds"], glance=0.1)
    options = {k: facts[k] for k in ("hand", "direction", "reps", "first", "behind") if k in facts}
    if facts["action"] == "salute":
        options.pop("hand")
    GESTURES[facts["action"]](body, 0, body.frames - 1, actor.fps, actor.rng, **options)
    return body


HANDLING = {  # plan, build like actions.ACTIONS
    "pick_up": (_plan_handle("pick_up"), _build_handle),
    "put_down": (_plan_handle("put_down"), _build_handle),
    "throw": (_plan_throw, _build_throw),
    "catch": (_plan_catch, _build_catch),
    "carry": (_plan_carry, _build_carry),
    "push_object": (_plan_shove("push_object", "forward", (0.3, 0.55)), _build_shove),
    "pull_object": (_plan_shove("pull_object", "backward", (0.25, 0.45)), _build_shove),
    "jumping_jacks": (_plan_jacks, _build_jacks),
    "cheer": (_plan_cheer, _build_cheer),
    **{name: (_plan_gesture(name), _build_gesture) for name in GESTURES},
}


# ---------------------------------------------------------------- text, written from the facts
def _thing(f):
    return f"the {f['object']}" if "object" in f else "it"


def _pick_up(f, subj, rng):
    a, thing, pos = f"a {f['object']}", _thing(f), subj.possessive
    hands = "both hands" if f["hand"] == "both" else hand_words(f["hand"], subj)
    bend = "squats down" if f["style"] == "squat" else "bends down"
    if f["action"] == "put_down":
        return choose(rng, (
            f"puts down {a} with {hands}", f"{bend} and puts {a} on the floor",
            f"sets {a} down on the floor with {hands}", f"lowers {a} to the ground with {hands}",
            f"{bend} to set {a} on the floor, then stands up", f"places {a} on the ground in front of {subj.objective}",
            f"puts {a} down on the floor, holding it with {hands}", f"{bend} to leave {a} on the ground",
        ))
    return choose(rng, (
        f"picks up {a} with {hands}", f"{bend} and picks up {a}", f"lifts {a} off the floor with {hands}",
        f"{bend} to pick {a} up from the floor", f"picks {a} up off the ground and holds it",
        f"reaches down with {hands} and picks up {a}", f"takes {a} from the floor with {hands}",
        f"{bend}, takes {thing} from the floor and stands up holding it in {pos} hands"
        if f["hand"] == "both" else f"{bend}, takes {thing} from the floor and stands up with it",
    ))


def _throw(f, subj, rng):
    a, hand, arm = f"a {f['object']}", hand_words(f["hand"], subj), hand_words(f["hand"], subj, "arm")
    return choose(rng, (
        f"throws {a} with {hand}", f"throws {a} overhand with {hand}", f"winds up and throws with {arm}",
        f"throws {a} forward with {hand}", f"tosses {a} overhand using {arm}",
        f"steps forward and throws {a} with {hand}", f"throws {a} far ahead with {arm}",
        f"throws {a} hard with {hand}, stepping into it",
    ))


def _catch(f, subj, rng):
    a, pos = f"a {f['object']}", subj.possessive
    where = f"above {pos} head" if f["high"] else f"in front of {pos} chest"
    return choose(rng, (
        f"catches {a} with both hands", f"catches {a} {where}", f"raises both hands and catches {a}",
        f"puts {pos} hands up and catches {a} {where}", f"catches {a} and holds on to it",
        f"catches {a} with both hands {where}", f"holds up {pos} hands to catch {a}",
        f"makes a two-handed catch {where}",
    ))


def _carry(f, subj, rng):
    a, pos = f"a {f['object']}", subj.possessive
    return choose(rng, (
        f"carries {a} while walking forward", f"walks forward carrying {a}", f"walks ahead holding {a} in both hands",
        f"carries {a} in front of {subj.reflexive}", f"walks forward with {a} in {pos} arms",
        f"holds {a} with both hands and walks forward", f"is carrying {a} forward with both hands",
        f"walks along carrying {a} in front of {pos} body",
    ))


def _shove(f, subj, rng):
    a, pos = f"a heavy {f['object']}", subj.possessive
    if f["direction"] == "forward":
        return choose(rng, (
            f"pushes {a} forward", f"pushes {a} forward with both hands", f"leans in and pushes {a} ahead",
            f"slowly pushes {a} forward, stepping after it", "pushes something heavy forward with both hands",
            f"puts both hands on {a} and pushes it forward", f"walks forward slowly, pushing {a}",
            f"leans {pos} weight into {a} and pushes it forward",
        ))
    return choose(rng, (
        f"pulls {a} backward", f"pulls {a} with both hands, walking backward",
        f"leans back and pulls {a} toward {subj.reflexive}", f"pulls {a} along backward with both hands",
        "pulls something heavy backward with both hands", f"walks backward slowly, pulling {a}",
        f"grips {a} with both hands and pulls it backward", f"leans back, pulling {a} backward step by step",
    ))


def _jumping_jacks(f, subj, rng):
    n, pos = f["reps"], subj.possessive
    return choose(rng, (
        f"does {counted(n, 'jumping jack')}", f"performs {counted(n, 'jumping jack')}",
        f"does jumping jacks {times(n)}", f"jumps {pos} feet apart and together {times(n)}, arms over {pos} head",
        f"does {counted(n, 'jumping jack')} in a row",
        f"does {counted(n, 'jumping jack')}, swinging {pos} arms up over {pos} head",
        f"exercises with {counted(n, 'jumping jack')}", f"does jumping jacks, {counted(n, 'rep')} in all",
    ))


def _cheer(f, subj, rng):
    pos, n = subj.possessive, f["jumps"]
    arms, arms_ing = ((f"pumps {pos} fists in the air", f"pumping {pos} fists") if f["style"] == "pump" else
                      (f"waves both arms over {pos} head", f"waving {pos} arms over {pos} head"))
    if n:
        return choose(rng, (
            f"cheers and jumps {times(n)}", f"{arms} and jumps {times(n)}",
            f"jumps {times(n)} with both arms up, cheering", f"cheers with {pos} arms raised, jumping {times(n)}",
            f"celebrates, jumping {times(n)} with {pos} arms in the air", f"jumps for joy {times(n)}",
        ))
    return choose(rng, (
        "cheers with both arms up", arms, f"cheers, {arms_ing}",
        f"celebrates with {pos} arms in the air", "raises both arms and cheers",
        f"cheers happily with {pos} hands over {pos} head", "celebrates, arms raised high",
    ))


def _point(f, subj, rng):
    hand, arm, pos = hand_words(f["hand"], subj), hand_words(f["hand"], subj, "arm"), subj.possessive
    if f["direction"] == "forward":
        return choose(rng, (
            f"points forward with {hand}", f"points straight ahead with {arm}", f"holds out {arm}, pointing forward",
            f"points ahead with {pos} {f['hand']} index finger", f"raises {arm} and points forward",
            f"points at something in front of {subj.objective} with {hand}",
        ))
    way = f["direction"]
    return choose(rng, (
        f"points to the {way} with {hand}", f"points {way} with {arm}", f"holds {arm} out to the {way}, pointing",
        f"looks and points to the {way} with {hand}", f"raises {arm} to point to the {way}",
        f"points at something to {pos} {way} with {hand}",
    ))


def _salute(f, subj, rng):
    hand, pos = hand_words("right", subj), subj.possessive
    return choose(rng, (
        "salutes", f"salutes with {hand}", "gives a military salute", f"stands straight and salutes with {hand}",
        f"raises {hand} to {pos} brow in a salute", "salutes and then lowers the hand",
        f"brings {hand} up to {pos} forehead to salute", "stands at attention and salutes",
    ))


def _shrug(f, subj, rng):
    n, pos = f["reps"], subj.possessive
    if n == 1:
        return choose(rng, (
            "shrugs", f"shrugs {pos} shoulders", "gives a shrug", f"shrugs once with {pos} palms up",
            f"lifts {pos} shoulders in a shrug", "shrugs as if to say no idea",
        ))
    return choose(rng, (
        f"shrugs {times(n)}", f"shrugs {pos} shoulders {times(n)}", f"gives {counted(n, 'shrug')}",
        f"shrugs {times(n)} with {pos} palms up", f"lifts {pos} shoulders {times(n)}",
    ))


def _look_around(f, subj, rng):
    first = f["first"]
    other = "right" if first == "left" else "left"
    pos = subj.possessive
    if f["behind"]:
        return choose(rng, (
            f"looks behind {subj.reflexive} over the {first} shoulder, then over the {other}",
            f"turns to look back to the {first} and then to the {other}",
            f"looks around behind {subj.reflexive}, first to the {first}",
            f"twists round to look behind, {first} side first, then {other}",
            f"looks back over {pos} {first} shoulder and then {pos} {other} shoulder",
        ))
    return choose(rng, (
        f"looks to the {first} and then to the {other}", f"turns {pos} head to the {first}, then to the {other}",
        f"looks around, first {first} then {other}", f"stands and looks {first} and {other}",
        f"turns to look {first}, then {other}", f"looks {first} and then {other} while standing",
    ))


PREDICATES = {"pick_up": _pick_up, "put_down": _pick_up, "throw": _throw, "catch": _catch, "carry": _carry,
              "push_object": _shove, "pull_object": _shove, "jumping_jacks": _jumping_jacks, "cheer": _cheer,
              "point": _point, "salute": _salute, "shrug": _shrug, "look_around": _look_around}

ACTIONS.update(HANDLING)
SINGLE.update({name: single_kind(name) for name in HANDLING})
phrasing.PREDICATES.update(PREDICATES)
