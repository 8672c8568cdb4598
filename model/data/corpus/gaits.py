"""Single-person gaits and moves on the spot (numpy only): sneak, limp, skip, hop, dance and turn.

Built on rig.py and actions.py; each kind is a plan/build pair like actions.ACTIONS (plan draws the facts,
build performs them) and a phrasing predicate written from the same facts:
    sneak   walk crouched: the gait planner's walk, lowered and bent forward, slow high steps, arms up
    limp    the gait planner's walk retimed so the named leg's stance is short, the pelvis dipping on it
    skip    step-hop on alternating feet with a flight after each step, arms swinging high
    hop     hop `reps` times on the named leg, the other foot held up off the floor
    dance   dance in place (or stepping side to side) to a beat in a named style (DANCE_MOVES), the torso
            and arm moves of interactions.groove
    turn    step around on the spot by a named side and angle (actions.turn_in_place)
Feet that leave the floor in a pattern the gait planner does not walk (hops, skips, dance steps) move by
footholds: planted intervals whose toe joint stays put (footwork).

Imported with the package (model/data/corpus/__init__.py): importing it registers its kinds into
actions.ACTIONS, SINGLE and LOCOMOTION and phrasing.PREDICATES (it builds on actions, so actions cannot
list them itself).
"""
from __future__ import annotations

from dataclasses import fields, replace

import numpy as np

from model.data.corpus import phrasing
from model.data.corpus.actions import (
    ACTIONS,
    LOCOMOTION,
    SINGLE,
    TURN_SIGN,
    Actor,
    blend_arm,
    hermite,
    mirror_arm,
    single_kind,
    turn_in_place,
    walk,
)
from model.data.corpus.interactions import groove
from model.data.corpus.phrasing import choose, counted, hand_words, times
from model.data.corpus.rig import (
    GRAVITY,
    HIP,
    LEFT,
    OUTWARD,
    RIGHT,
    SHIN,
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
    min_jerk,
    sample_at,
    smoothstep,
    stand,
    window,
)
from model.skeleton import STANDARD_OFFSETS

LEAVE_AT = 0.5  # a stepping foot lifts off this share of a beat before it lands


# ---------------------------------------------------------------- shared building blocks
def footwork(body: Body, side: int, holds, lifts, push: float) -> None:
    """One foot's ankle controls from its footholds. holds: (start frame, end frame, toe xz (2,), heading)
    in time order, the foot planted in between with its toe joint still (the heel rising to pitch `push`
    before a lift-off and coming down after a landing, pivoting on the toe joint); between hold k and k+1
    the foot is carried on an arc `lifts[k]` metres high, its toe pointing down by `push`."""
    s = body.scale
    t = np.arange(body.frames, dtype=np.float64)
    for k, (start, end, toe, yaw) in enumerate(holds):
        on = (t >= start) & (t <= end) if k else t <= end
        if k == len(holds) - 1:
            on = t >= start
        ramp = max(0.35 * (end - start), 1.0)
        rise = push * smoothstep((t - end + ramp) / ramp) if k < len(holds) - 1 else 0.0
        land = push * (1.0 - smoothstep((t - start) / ramp)) if k else 0.0
        pitch = np.maximum(rise, land)
        position = np.array([toe[0], s * TOE_HEIGHT, toe[1]])
        body.ankle[on, side] = ankle_from_toe(position, yaw, pitch, s)[on]
        body.foot_yaw[on, side] = yaw
        body.foot_pitch[on, side] = pitch[on]
    for k in range(len(holds) - 1):
        (_, lift_off, toe0, yaw0), (touch_down, _, toe1, yaw1) = holds[k], holds[k + 1]
        air = (t > lift_off) & (t < touch_down)
        w = (t[air] - lift_off) / (touch_down - lift_off)
        xz = lerp(np.asarray(toe0), np.asarray(toe1), min_jerk(w)[:, None])
        toe = np.stack([xz[:, 0], s * TOE_HEIGHT + 4.0 * lifts[k] * w * (1.0 - w), xz[:, 1]], -1)
        yaw = lerp(yaw0, yaw1, smoothstep(w))
        body.ankle[air, side] = ankle_from_toe(toe, yaw, np.full(len(w), push), s)
        body.foot_yaw[air, side] = yaw
        body.foot_pitch[air, side] = push


def bounce(t, flights, upright: float, launch: float, prep: float, recover: float) -> np.ndarray:
    """Pelvis height (t in seconds) through flights [(take-off, landing) s]: standing at `upright`, a dip
    of `prep` s into the first take-off at `launch` height, ballistic in each flight (landing back at
    `launch`), cushioned between flights, back up to `upright` within `recover` s of the last landing."""
    t = np.asarray(t, dtype=np.float64)
    speeds = [0.5 * GRAVITY * (land - off) for off, land in flights]
    y = np.full(len(t), upright)
    first = flights[0][0]
    part = (t >= first - prep) & (t < first)
    y[part] = hermite(t[part] - first + prep, prep, upright, 0.0, launch, speeds[0])
    for k, ((off, land), v) in enumerate(zip(flights, speeds)):
        air = (t >= off) & (t < land)
        y[air] = launch + v * (t[air] - off) - 0.5 * GRAVITY * (t[air] - off) ** 2
        following = flights[k + 1][0] if k + 1 < len(flights) else land + recover
        ground = (t >= land) & (t < following)
        end_height, end_speed = (launch, speeds[k + 1]) if k + 1 < len(flights) else (upright, 0.0)
        y[ground] = hermite(t[ground] - land, following - land, launch, -v, end_height, end_speed)
    return y


def take_off_height(scale: float, push: float) -> float:
    """Pelvis height with the supporting leg all but straight, up on the ball of the foot (pitch `push`)."""
    ankle = ankle_from_toe(np.array([0.0, scale * TOE_HEIGHT, 0.0]), 0.0, push, scale)[1]
    return float(ankle + scale * (0.95 * (THIGH + SHIN) - STANDARD_OFFSETS[HIP[LEFT], 1]))


def retime(body: Body, source) -> Body:
    """The body's controls at fractional source frames `source` (linear between frames)."""
    return replace(body, **{f.name: sample_at(getattr(body, f.name), source)
                            for f in fields(body) if f.name != "scale"})


def _mean_filter(x, frames: int) -> np.ndarray:
    return np.convolve(np.pad(x, frames // 2, mode="edge"), np.ones(frames) / frames, mode="valid")


def _ease(frames: int, ramp: float, ease_in: bool, ease_out: bool) -> np.ndarray:
    """(frames,) 1 throughout, rising from 0 over the first `ramp` frames / falling over the last ones."""
    return window(frames, 0 if ease_in else -ramp, frames - 1 if ease_out else frames - 1 + ramp, ramp)


# ---------------------------------------------------------------- gaits
def sneak(actor: Actor, stance: Stance, seconds: float, speed: float, depth: float, from_rest: bool = False,
          to_rest: bool = False) -> Body:
    """Walk forward crouched: the pelvis `depth` (scale-1 metres) lower, the torso bent forward with the
    head up, slow steps lifted high, the arms bent up in front; the crouch eases in and out when the walk
    starts and stops."""
    rng, traits = actor.rng, actor.traits
    careful = replace(traits, cadence=0.8 * traits.cadence, lift=1.6 * traits.lift, arm_swing=0.3 * traits.arm_swing)
    body = walk(Actor(careful, actor.fps, rng), stance, seconds, speed, from_rest=from_rest, to_rest=to_rest)
    low = _ease(body.frames, rng.uniform(0.6, 0.9) * actor.fps, from_rest, to_rest)
    lean = rng.uniform(0.3, 0.5)
    body.pelvis[:, 1] -= body.scale * depth * low
    body.pelvis_tilt[:, 0] += 0.6 * lean * low
    body.spine[:, 0] += 0.7 * lean * low
    body.neck[:, 0] -= 0.9 * lean * low  # eyes ahead
    body.knee_splay += 0.1 * low[:, None]
    flex, abduct, elbow = rng.uniform(0.5, 0.8), rng.uniform(0.25, 0.4), rng.uniform(1.2, 1.6)
    for side in (LEFT, RIGHT):
        blend_arm(body, side, low, *arm_pose(side, flex, abduct, elbow))
    return body


def limp(actor: Actor, stance: Stance, seconds: float, speed: float, leg: str, severity: float,
         from_rest: bool = False, to_rest: bool = False) -> Body:
    """Walk favouring the `leg` side: the gait planner's walk retimed so the time on that leg alone shrinks
    by `severity` (a share) and the time on the other grows, the pelvis dipping and the torso leaning over
    the sore leg while it carries the weight. The footholds are the walk's, so planted feet stay put."""
    rng = actor.rng
    body = walk(actor, stance, seconds, speed, from_rest=from_rest, to_rest=to_rest)
    s, sore = body.scale, SIDES.index(leg)
    down = body.toes()[:, :, 1] < s * TOE_HEIGHT + 0.005
    alone = (down & ~down[:, ::-1]).astype(np.float64)
    on_sore, on_good = (_mean_filter(alone[:, side], 3) for side in (sore, 1 - sore))
    body.pelvis[:, 1] -= s * rng.uniform(0.02, 0.035) * on_sore
    body.spine[:, 1] += OUTWARD[sore] * rng.uniform(0.08, 0.14) * on_sore
    body.neck[:, 1] -= OUTWARD[sore] * 0.05 * on_sore
    dwell = 1.0 - severity * on_sore + 0.6 * severity * on_good  # output frames per source frame
    clock = np.concatenate([[0.0], np.cumsum(dwell[:-1])])
    return retime(body, np.interp(np.arange(int(clock[-1]) + 1), clock, np.arange(body.frames)))


def skip(actor: Actor, stance: Stance, skips: int, speed: float, first: str) -> Body:
    """`skips` step-hops forward at `speed` m/s from standing, feet alternating (`first` foot first): step
    onto the foot, hop off it and land on it again (both feet off the floor), then the other foot swings
    through and steps; the arms swing high, opposite to the legs. Ends standing, feet side by side."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s = traits.scale
    half = rng.uniform(0.36, 0.44) * np.sqrt(s)  # seconds from one step to the next
    before, flight, both = rng.uniform(0.12, 0.15), rng.uniform(0.12, 0.17), rng.uniform(0.03, 0.06)
    ready, settle = rng.uniform(0.3, 0.5), rng.uniform(0.4, 0.6)
    swing = half - both
    steps = ready + swing + half * np.arange(skips)  # touch-downs of the stepping foot
    flights = [(c + before, c + before + flight) for c in steps]
    stop = steps[-1] + half  # the trailing foot joins the other
    T = actor.frames(stop + settle) + 1
    t = np.arange(T) / fps

    forward, across = forward_xz(stance.yaw), left_xz(stance.yaw)
    pace = (smoothstep((t - ready) / (swing + half))
            * (1.0 - smoothstep((t - flights[-1][1]) / (stop - flights[-1][1] + 0.5 * settle))))
    travel = np.concatenate([[0.0], np.cumsum(speed * pace[:-1]) / fps])

    def toe(time, side):
        ahead = np.interp(time * fps, np.arange(T), travel) + s * TOE_AHEAD
        return (stance.xz + ahead * forward + OUTWARD[side] * 0.5 * s * traits.step_width * across,
                stance.toe_yaw[side])

    lead = SIDES.index(first)
    holds = {side: [(0.0, (ready if side == lead else steps[0] + both) * fps, stance.toes[side],
                     stance.toe_yaw[side])] for side in (LEFT, RIGHT)}
    lifts = {LEFT: [], RIGHT: []}
    tuck, high = rng.uniform(0.02, 0.04) * s, rng.uniform(0.12, 0.2) * s * traits.lift
    for j, (c, (off, land)) in enumerate(zip(steps, flights)):
        side = lead if j % 2 == 0 else 1 - lead
        end = T - 1 if j == skips - 1 else (c + half + both) * fps
        holds[side] += [(c * fps, off * fps, *toe(c + 0.5 * before, side)),
                        (land * fps, end, *toe(T / fps if j == skips - 1 else 0.5 * (land + c + half + both), side))]
        lifts[side] += [high, 0.125 * GRAVITY * flight ** 2 + tuck]
    trailing = 1 - lead if skips % 2 else lead
    holds[trailing].append((stop * fps, T - 1, *toe(T / fps, trailing)))
    lifts[trailing].append(high)

    body = stand(stance, T, fps, traits)
    upright = body.pelvis[0, 1]
    push = rng.uniform(0.5, 0.7)
    launch = min(take_off_height(s, push), upright + 0.04 * s)
    body.pelvis[:, 1] = bounce(t, flights, upright, launch, swing + before, stop - flights[-1][1] + settle)
    sway = keyframes(t, [0.0, ready] + [c + 0.5 * half for c in steps] + [stop, t[-1]],
                     [0.0, 0.0] + [0.02 * s * OUTWARD[lead if j % 2 == 0 else 1 - lead] for j in range(skips)]
                     + [0.0, 0.0])
    body.pelvis[:, [0, 2]] = stance.xz + travel[:, None] * forward + sway[:, None] * across
    for side in (LEFT, RIGHT):
        footwork(body, side, holds[side], lifts[side], push)

    going = window(T, ready * fps, stop * fps, 0.5 * fps)
    body.spine[:, 0] += 0.08 * going
    body.pelvis_tilt[:, 0] += 0.05 * going
    body.neck[:, 0] -= 0.1 * going
    reach, back = rng.uniform(0.9, 1.2), rng.uniform(-0.5, -0.3)
    keys = [0.0, ready] + [off for off, _ in flights] + [stop, t[-1]]
    for side in (LEFT, RIGHT):
        # The arm opposite to the stepping foot swings forward and up as the body leaves the floor.
        values = [reach if (lead if j % 2 == 0 else 1 - lead) != side else back for j in range(skips)]
        flex = keyframes(t, keys, [0.05, 0.05] + values + [0.05, 0.05])
        elbow = traits.elbow + 0.6 * going
        body.wrist[:, side], body.elbow_pole[:, side] = arm_pose(side, flex, traits.arm_abduct + 0.05, elbow)
    return body


def hop(actor: Actor, stance: Stance, leg: str, reps: int, distance: float) -> Body:
    """`reps` hops on the `leg` foot, each `distance` metres forward (0: on the spot): the weight moves over
    that foot, the other foot is lifted and held up behind (following the bounce of the pelvis, never
    touching the floor), the hops land on the ball of the foot; then the foot is put down beside it."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s, side = traits.scale, SIDES.index(leg)
    free = 1 - side
    shift, lift = rng.uniform(0.35, 0.5), rng.uniform(0.25, 0.35)
    ground, flight, recover = rng.uniform(0.22, 0.3), rng.uniform(0.2, 0.27), rng.uniform(0.35, 0.5)
    offs = shift + lift + ground + (ground + flight) * np.arange(reps)
    flights = [(off, off + flight) for off in offs]
    put_down = flights[-1][1] + recover
    T = actor.frames(put_down + lift + shift + 0.1) + 1
    t = np.arange(T) / fps
    forward = forward_xz(stance.yaw)
    ahead = distance * forward

    body = stand(stance, T, fps, traits)
    upright = body.pelvis[0, 1]
    push = rng.uniform(0.4, 0.6)
    launch = min(take_off_height(s, push), upright + 0.03 * s)
    body.pelvis[:, 1] = bounce(t, flights, upright, launch, ground, recover)
    # Over the supporting foot, carried forward hop by hop (fastest in the air).
    over = smoothstep(t / shift) * (1.0 - smoothstep((t - put_down - lift) / shift))
    support = stance.toes[side] - s * TOE_AHEAD * forward
    mids = [shift + lift + 0.5 * ground] + [land + 0.5 * ground for _, land in flights]
    hopped = keyframes(t, mids, np.arange(reps + 1, dtype=np.float64))
    body.pelvis[:, [0, 2]] = lerp(stance.xz, lerp(stance.xz, support, 0.85), over[:, None]) + hopped[:, None] * ahead
    holds = [(0.0, offs[0] * fps, stance.toes[side], stance.toe_yaw[side])]
    holds += [(land * fps, (offs[k + 1] if k + 1 < reps else t[-1]) * fps, stance.toes[side] + (k + 1) * ahead,
               stance.toe_yaw[side]) for k, (_, land) in enumerate(flights)]
    footwork(body, side, holds, [0.125 * GRAVITY * flight ** 2 + 0.02 * s] * reps, push)

    # The free foot: lifted behind, bouncing with the pelvis, put down where it will stand.
    up = smoothstep((t - 0.6 * shift) / lift) * (1.0 - smoothstep((t - put_down) / lift))
    rest = np.where((t < put_down)[:, None], stance.toes[free], stance.toes[free] + reps * ahead)
    height, behind = rng.uniform(0.2, 0.32) * s, rng.uniform(0.05, 0.2) * s
    held = stance.toes[free] + hopped[:, None] * ahead - behind * forward
    xz = lerp(rest, held, up[:, None])
    toe_y = s * TOE_HEIGHT + up * (height + body.pelvis[:, 1] - launch)
    pitch = 0.6 * up
    body.ankle[:, free] = ankle_from_toe(np.stack([xz[:, 0], toe_y, xz[:, 1]], -1), stance.toe_yaw[free], pitch, s)
    body.foot_pitch[:, free] = pitch
    body.knee_splay[:, free] += 0.1 * up

    body.spine[:, 1] += OUTWARD[side] * 0.06 * over  # lean a little over the supporting leg
    for arm in (LEFT, RIGHT):
        blend_arm(body, arm, over, *arm_pose(arm, rng.uniform(0.1, 0.4), rng.uniform(0.35, 0.55), 0.7))
    return body


# ---------------------------------------------------------------- dancing
# Dance styles -> the interactions.groove arm style danced with them; the side steps and the twist add
# footwork, disco a pointing arm.
DANCE_MOVES = {"side step": "arms swinging", "step touch": "clapping", "twist": "arms swinging",
               "disco": "arms swinging", "fist pump": "fist pumping"}
DISCO_UP, DISCO_DOWN = np.array([0.2, 0.42, 0.2]), np.array([-0.25, -0.33, 0.2])  # chest frame, left arm
HAND_ON_HIP = np.array([0.1, -0.36, -0.04])


def _step_touch(body: Body, stance: Stance, beat: float, start: float, beats: int, first: int, step: float,
                lift: float) -> None:
    """Side steps on the beat, four beats a round: the `first` foot steps out, the other closes beside it,
    steps back out the other way, the first foot closes; the pelvis follows the feet."""
    across = OUTWARD[first] * left_xz(stance.yaw)
    out = {first: 0.0, 1 - first: 0.0}
    holds = {side: [(0.0, None, stance.toes[side], stance.toe_yaw[side])] for side in (LEFT, RIGHT)}
    lands, middles = [0.0], [0.0]
    for k in range(1, beats - (beats - 1) % 4):
        foot, offset = ((first, step), (1 - first, step), (1 - first, 0.0), (first, 0.0))[(k - 1) % 4]
        land = start + k * beat
        previous = holds[foot][-1]
        holds[foot][-1] = (previous[0], land - LEAVE_AT * beat, *previous[2:])
        holds[foot].append((land, None, stance.toes[foot] + offset * across, stance.toe_yaw[foot]))
        out[foot] = offset
        lands.append(land)
        middles.append(0.5 * (out[LEFT] + out[RIGHT]))
    frames = np.arange(body.frames)
    body.pelvis[:, [0, 2]] = stance.xz + keyframes(frames, lands, middles)[:, None] * across
    for side in (LEFT, RIGHT):
        final = [(a, body.frames - 1 if b is None else b, toe, yaw) for a, b, toe, yaw in holds[side]]
        footwork(body, side, final, [lift] * (len(final) - 1), 0.2)


def dance(actor: Actor, stance: Stance, style: str, tempo: float, beats: int, first: str) -> Body:
    """Dance `beats` beats at `tempo` beats per second in `style` (DANCE_MOVES): the knees bounce on the
    beat and the hips sway (groove); side steps travel left and right and come back; the twist swivels the
    hips and feet on the balls of the feet against a steady chest; disco points the `first` arm up and
    down across the body, the other hand on the hip."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s, lead_in, lead_out = traits.scale, rng.uniform(0.2, 0.5), rng.uniform(0.3, 0.6)
    beat = fps / tempo  # frames
    start, end = lead_in * fps, lead_in * fps + beats * beat
    T = int(round(end + lead_out * fps)) + 1
    body = stand(stance, T, fps, traits)
    side = SIDES.index(first)
    if style in ("side step", "step touch"):
        _step_touch(body, stance, beat, start, beats, side, rng.uniform(0.25, 0.4) * s, rng.uniform(0.04, 0.08) * s)
    groove(body, DANCE_MOVES[style], beat, start, end, fps, rng)
    on = window(T, start, end, 0.5 * fps)
    swing = np.sin(np.pi * (np.arange(T) - start) / beat)  # one extreme per beat
    if style == "twist":
        angle = rng.uniform(0.3, 0.45)
        body.pelvis[:, 1] -= s * rng.uniform(0.05, 0.09) * on
        body.pelvis_tilt[:, 2] += on * angle * swing
        body.spine[:, 2] -= on * 0.8 * angle * swing
        for foot in (LEFT, RIGHT):
            yaw = stance.toe_yaw[foot] + on * 0.8 * angle * swing
            toe = np.array([stance.toes[foot][0], s * TOE_HEIGHT, stance.toes[foot][1]])
            body.ankle[:, foot] = ankle_from_toe(toe, yaw, 0.3 * on, s)
            body.foot_yaw[:, foot], body.foot_pitch[:, foot] = yaw, 0.3 * on
    if style == "disco":
        up = (0.5 - 0.5 * np.cos(np.pi * (np.arange(T) - start) / beat))[:, None]
        blend_arm(body, side, on, mirror_arm(lerp(DISCO_DOWN, DISCO_UP, up), side), mirror_arm([1.0, -0.5, -0.5], side))
        blend_arm(body, 1 - side, on, mirror_arm(HAND_ON_HIP, 1 - side), mirror_arm([1.0, 0.0, -0.6], 1 - side))
    return body


# ---------------------------------------------------------------- plans and builds
def _plan_sneak(actor, budget):
    rng = actor.rng
    return {"action": "sneak", "direction": "forward",
            "speed": round(float(rng.uniform(0.45, 0.8) * np.sqrt(actor.traits.scale)), 3),
            "depth": round(float(rng.uniform(0.17, 0.25)), 3), "seconds": float(rng.uniform(min(4.0, budget), budget))}


def _build_sneak(actor, stance, facts, from_rest, to_rest):
    return sneak(actor, stance, facts["seconds"], facts["speed"], facts["depth"], from_rest, to_rest)


def _plan_limp(actor, budget):
    rng = actor.rng
    return {"action": "limp", "direction": "forward", "leg": str(rng.choice(SIDES)),
            "speed": round(float(rng.uniform(0.6, 1.0) * np.sqrt(actor.traits.scale)), 3),
            "severity": round(float(rng.uniform(0.3, 0.5)), 3),
            "seconds": float(rng.uniform(min(4.0, budget), min(budget, 7.5)))}


def _build_limp(actor, stance, facts, from_rest, to_rest):
    return limp(actor, stance, facts["seconds"], facts["speed"], facts["leg"], facts["severity"], from_rest, to_rest)


def _plan_skip(actor, budget):
    rng = actor.rng
    return {"action": "skip", "direction": "forward", "first": str(rng.choice(SIDES)),
            "skips": int(rng.integers(3, max(3, min(9, int((budget - 1.6) / 0.45))) + 1)),
            "speed": round(float(rng.uniform(1.2, 1.8) * np.sqrt(actor.traits.scale)), 3)}


def _build_skip(actor, stance, facts, from_rest, to_rest):
    return skip(actor, stance, facts["skips"], facts["speed"], facts["first"])


def _plan_hop(actor, budget):
    rng = actor.rng
    forward = bool(rng.random() < 0.4)
    return {"action": "hop", "leg": str(rng.choice(SIDES)),
            "reps": int(rng.integers(2, max(2, min(6, int((budget - 2.2) / 0.5))) + 1)),
            "distance": round(float(rng.uniform(0.15, 0.3)), 3) if forward else 0.0}


def _build_hop(actor, stance, facts, from_rest, to_rest):
    return hop(actor, stance, facts["leg"], facts["reps"], facts["distance"] * actor.traits.scale)


def _plan_dance(actor, budget):
    rng = actor.rng
    tempo = float(rng.uniform(1.6, 2.4))
    rounds = int(rng.integers(2, max(2, int((budget - 1.1) * tempo / 4)) + 1))
    return {"action": "dance", "style": str(rng.choice(list(DANCE_MOVES))), "tempo": round(tempo, 2),
            "beats": 4 * rounds + 1, "first": str(rng.choice(SIDES))}


def _build_dance(actor, stance, facts, from_rest, to_rest):
    return dance(actor, stance, facts["style"], facts["tempo"], facts["beats"], facts["first"])


def _plan_turn(actor, budget):
    rng = actor.rng
    angle = int(rng.choice([45, 90, 135], p=[0.25, 0.5, 0.25]))
    return {"action": "turn_by", "direction": str(rng.choice(SIDES)), "angle": angle,
            "turn_seconds": round(float(rng.uniform(0.6, 0.8) + angle / 180 * rng.uniform(0.6, 0.9)), 2)}


def _build_turn(actor, stance, facts, from_rest, to_rest):
    angle = TURN_SIGN[facts["direction"]] * np.radians(facts["angle"])
    return turn_in_place(actor, stance, facts["turn_seconds"] + 1.0, angle, facts["turn_seconds"])


# ---------------------------------------------------------------- texts
def _sneak_text(f, subj, rng):
    pos = subj.possessive
    return choose(rng, (
        "sneaks forward",
        "sneaks ahead, crouched low",
        "walks forward in a crouch",
        "sneaks forward, bent low",
        "moves forward crouching, step by step",
        "walks crouched over with careful steps",
        "sneaks forward quietly",
        "crouches low and sneaks forward",
        "walks forward slowly in a low crouch",
        f"sneaks ahead on bent knees, {pos} arms up",
        "is sneaking forward",
        "sneaks forward carefully, keeping low",
    ))


def _limp_text(f, subj, rng):
    leg, pos = f["leg"], subj.possessive
    return choose(rng, (
        f"limps forward on {pos} {leg} leg",
        f"limps, favouring {pos} {leg} leg",
        f"walks with a limp on the {leg} leg",
        f"limps forward, {pos} {leg} leg hurt",
        f"walks forward limping on {pos} {leg} leg",
        f"walks with a limp, favoring the {leg} leg",
        f"limps along, sparing {pos} {leg} leg",
        f"walks forward with an injured {leg} leg, limping",
        f"walks unevenly, limping on the {leg} leg",
        f"limps ahead because {pos} {leg} leg hurts",
    ))


def _skip_text(f, subj, rng):
    n, first, pos = f["skips"], f["first"], subj.possessive
    return choose(rng, (
        "skips forward",
        "skips ahead",
        f"skips forward {times(n)}",
        "skips along happily",
        f"skips forward, swinging {pos} arms",
        f"does {counted(n, 'skip')} forward",
        f"skips forward, starting with the {first} foot",
        "goes skipping forward",
        "is skipping ahead",
        "skips forward with a hop on every step",
        f"skips ahead {times(n)}, {pos} {first} foot first",
    ))


def _hop_text(f, subj, rng):
    n, leg, pos = f["reps"], f["leg"], subj.possessive
    if f["distance"] > 0:
        return choose(rng, (
            f"hops forward on {pos} {leg} leg {times(n)}",
            f"hops ahead {times(n)} on the {leg} foot",
            f"hops forward {times(n)} on one leg, the {leg} one",
            f"does {counted(n, 'hop')} forward on {pos} {leg} foot",
            f"hops forward on {hand_words(leg, subj, 'foot')}, {times(n)}",
        ))
    return choose(rng, (
        f"hops on {pos} {leg} leg {times(n)}",
        f"hops {times(n)} on {pos} {leg} foot",
        f"hops on one leg, the {leg} one, {times(n)}",
        f"stands on {pos} {leg} leg and hops {times(n)}",
        f"does {counted(n, 'hop')} on the {leg} leg",
        f"hops {times(n)} on the {leg} foot",
        f"balances on {pos} {leg} leg and hops {times(n)}",
        f"jumps on {pos} {leg} foot {times(n)}",
        f"hops in place on {pos} {leg} leg, {times(n)}",
    ))


def _dance_text(f, subj, rng):
    pos, style = subj.possessive, f["style"]
    beat = "to a fast beat" if f["tempo"] > 2.1 else "to a slow beat" if f["tempo"] < 1.8 else "to the beat"
    options = {
        "side step": (f"dances, stepping side to side and swinging {pos} arms", "does a side-step dance",
                      f"grooves side to side {beat}, swinging {pos} arms", f"dances side to side {beat}",
                      "side-steps left and right in a dance, arms swinging"),
        "step touch": (f"does a step-touch, clapping {pos} hands", "dances a step-touch and claps",
                       f"steps side to side clapping {beat}", "dances side to side, clapping on the beat",
                       "claps and steps from side to side in a dance"),
        "twist": ("does the twist", f"dances the twist {beat}", f"twists {pos} hips to the music",
                  f"dances, twisting {pos} hips from side to side", "does the twist dance on the spot"),
        "disco": ("does a disco dance, pointing up and down",
                  f"dances disco, pointing {pos} {f['first']} arm up and down",
                  f"strikes disco points up and down {beat}", f"dances disco with {pos} hand on {pos} hip",
                  "points up and down in a disco move"),
        "fist pump": ("dances and pumps a fist in the air", f"pumps {pos} fist {beat}",
                      f"bounces to the music, pumping {pos} fist", "dances on the spot pumping a fist",
                      f"dances {beat}, fist pumping"),
    }
    return choose(rng, options[style])


def _turn_text(f, subj, rng):
    side, angle, pos = f["direction"], f["angle"], subj.possessive
    options = [f"turns to the {side}", f"turns {angle} degrees to the {side}", f"turns {side} on the spot",
               f"turns in place to the {side}"]
    options += {
        45: [f"turns slightly to the {side}", f"turns a little to the {side}", f"turns {side} a bit",
             f"makes an eighth of a turn to the {side}"],
        90: [f"turns {side}", f"makes a quarter turn {side}", f"makes a quarter turn to the {side}",
             f"turns ninety degrees {side}", f"turns to face {pos} {side}", f"does a quarter turn to the {side}"],
        135: [f"turns most of the way around to the {side}", f"turns sharply to the {side}",
              f"turns {side}, well past a quarter turn"],
    }[angle]
    return choose(rng, options)


# ---------------------------------------------------------------- registration
GAITS = {
    "sneak": (_plan_sneak, _build_sneak),
    "limp": (_plan_limp, _build_limp),
    "skip": (_plan_skip, _build_skip),
    "hop": (_plan_hop, _build_hop),
    "dance": (_plan_dance, _build_dance),
    "turn": (_plan_turn, _build_turn),
}
ACTIONS.update(GAITS)
LOCOMOTION.update({"sneak", "limp"})
SINGLE.update({name: single_kind(name) for name in GAITS})
phrasing.PREDICATES.update({"sneak": _sneak_text, "limp": _limp_text, "skip": _skip_text, "hop": _hop_text,
                            "dance": _dance_text, "turn_by": _turn_text})
