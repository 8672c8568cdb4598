"""Single-person postures off the feet (numpy only): sitting on a chair or on the floor, standing up, lying
down, kneeling, crawling, falling and stumbling, registered as POSTURES.

Built on model/data/corpus/rig.py like actions.py, but posed by keyframes: a Posture is the whole body in the
person's own frame (metres, x to the left, y up, z forward from the stance's pelvis); keyed() eases from
posture to posture (min-jerk, or accelerating into an impact for a fall) and body() turns the track into
rig controls. Feet are placed by their flat-foot toe joint and pitch (rig.ankle_from_toe), so a foot that
rolls onto its ball or heel keeps that point on the floor; a knee on the floor is placed by solving the
hip height for the thigh and the ankle for the shin (toes tucked under). There is no chair or floor
object: a seated pelvis rests at seat height, hands on the floor are wrist targets (rig reach).

    sit_chair(actor, stance, seat, hold)           stand_up(actor, stance, seat, seated, walk_on, to_rest)
    sit_floor(actor, stance, style, hold, stand_up) lie_down(actor, stance, hold, stand_up)
    kneel(actor, stance, knee, hold, stand_up)      crawl(actor, stance, strides, stride)
    fall(actor, stance, direction, down)            stumble(actor, stance, seconds, speed, trip, ...)

Imported with the package (model/data/corpus/__init__.py): importing it registers its kinds into
actions.ACTIONS and SINGLE and their texts into phrasing.PREDICATES (it builds on actions, so actions
cannot list them itself).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np

from model.data.corpus import phrasing
from model.data.corpus.actions import ACTIONS, SINGLE, Actor, single_kind, then, walk
from model.data.corpus.phrasing import choose
from model.data.corpus.rig import (
    HIP,
    KNEE_SLACK,
    LEFT,
    OUTWARD,
    RIGHT,
    SHIN,
    SIDES,
    THIGH,
    TOE_HEIGHT,
    Body,
    Stance,
    Traits,
    ankle_from_toe,
    arm_pose,
    forward_xz,
    left_xz,
    lerp,
    locomote,
    min_jerk,
    smoothstep,
    toe_from_ankle,
    window,
)
from model.skeleton import JOINT_INDEX, STANDARD_OFFSETS, rot_x, standing_pelvis_height

# Scale-1 heights of joints resting on the floor and of the seated pelvis.
KNEE_FLOOR = 0.06  # knee joint of a knee on the floor
PALM = 0.045  # wrist joint of a hand flat on the floor
FLOOR_SEAT = 0.17  # pelvis sitting on the floor
LYING = 0.11  # pelvis lying on the back
TUCK = 1.25  # foot pitch with the toes tucked under (ball of the foot on the floor, sole upright)
SHOULDERS = (JOINT_INDEX["left_shoulder"], JOINT_INDEX["right_shoulder"])
HIP_OFFSET = STANDARD_OFFSETS[list(HIP)]


def ease_in(x):
    """0..1 accelerating to the end: a body falling into its impact."""
    return np.clip(x, 0.0, 1.0) ** 2


# ---------------------------------------------------------------- postures and tracks
@dataclass(frozen=True)
class Posture:
    """The whole body in the person's own frame (see the module docstring); [left, right] rows per side.
    With a leading time axis the same fields are a track."""

    pelvis: np.ndarray  # (3,)
    tilt: np.ndarray  # (3,) rig pelvis_tilt
    spine: np.ndarray  # (3,)
    neck: np.ndarray  # (3,)
    toe: np.ndarray  # (2, 3) flat-foot toe joints (rig.ankle_from_toe)
    pitch: np.ndarray  # (2,) foot pitch
    turn: np.ndarray  # (2,) foot heading relative to the body's
    splay: np.ndarray  # (2,) rig knee_splay
    arm: np.ndarray  # (2, 3) chest-frame arms: shoulder flexion, abduction, elbow (rig.arm_pose)
    hand: np.ndarray  # (2, 3) wrist targets in the person's frame, used by their reach
    reach: np.ndarray  # (2,)

    def but(self, **changes) -> Posture:
        return replace(self, **{k: np.asarray(v, dtype=np.float64) for k, v in changes.items()})

    def side(self, side: int, **changes) -> Posture:
        """The posture with one side's rows of the named fields changed."""
        updated = {}
        for name, value in changes.items():
            array = getattr(self, name).copy()
            array[side] = value
            updated[name] = array
        return replace(self, **updated)

    def frames(self) -> int:
        return len(self.pelvis)


def _names():
    return [f.name for f in fields(Posture)]


def standing(traits: Traits, stance: Stance) -> Posture:
    """The neutral standing pose on the stance's feet, as rig.stand ends."""
    s = traits.scale
    rel = stance.toes - stance.xz
    toe = np.stack([rel @ left_xz(stance.yaw), np.full(2, s * TOE_HEIGHT), rel @ forward_xz(stance.yaw)], -1)
    arm = np.array([[0.05, traits.arm_abduct, traits.elbow]] * 2)
    return Posture(
        pelvis=np.array([0.0, standing_pelvis_height(s) - KNEE_SLACK * s, 0.0]), tilt=np.zeros(3),
        spine=np.array([traits.posture, 0.0, 0.0]), neck=np.zeros(3), toe=toe, pitch=np.zeros(2),
        turn=np.asarray(stance.toe_yaw - stance.yaw, dtype=np.float64), splay=np.full(2, traits.knee_splay),
        arm=arm, hand=np.zeros((2, 3)), reach=np.zeros(2))


def _interpolate(t, times, values, eases):
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = np.maximum(times[i + 1] - times[i], 1e-9)
    x = (t - times[i]) / span
    w = np.select([i == k for k in range(len(eases))], [ease(x) for ease in eases])
    w = w.reshape(t.shape + (1,) * (values.ndim - 1))
    return values[i] + (values[i + 1] - values[i]) * w


def keyed(actor: Actor, start: Posture, keys, lifts=()) -> Posture:
    """A track from `start` through keys [(seconds to reach it, Posture[, ease])], min-jerk by default;
    lifts [(side, key index, height)]: that foot is carried `height` metres up (a sine arc) on its way
    to key `index`."""
    times = np.cumsum([0.0] + [k[0] for k in keys])
    postures = [start] + [k[1] for k in keys]
    eases = [k[2] if len(k) > 2 else min_jerk for k in keys]
    t = np.arange(actor.frames(times[-1]) + 1) / actor.fps
    track = Posture(**{n: _interpolate(t, times, np.stack([getattr(p, n) for p in postures]), eases)
                       for n in _names()})
    for side, index, height in lifts:
        x = np.clip((t - times[index - 1]) / (times[index] - times[index - 1]), 0.0, 1.0)
        track.toe[:, side, 1] += height * np.sin(np.pi * x)
    return track


def join(tracks: list[Posture]) -> Posture:
    """Tracks one after another (each starts with the previous one's last frame, which is dropped)."""
    return Posture(**{n: np.concatenate([getattr(tracks[0], n)] + [getattr(t, n)[1:] for t in tracks[1:]])
                      for n in _names()})


def _world(xz, yaw, local):
    """Points in the frame of a person at `xz` facing `yaw` -> world coordinates."""
    local = np.asarray(local, dtype=np.float64)
    world_xz = xz + local[..., :1] * left_xz(yaw) + local[..., 2:] * forward_xz(yaw)
    return np.stack([world_xz[..., 0], local[..., 1], world_xz[..., 1]], -1)


def body(traits: Traits, stance: Stance, track: Posture) -> Body:
    """The rig controls of a track placed at the stance."""
    s, T = traits.scale, track.frames()
    result = Body.blank(T, traits)
    result.pelvis[:] = _world(stance.xz, stance.yaw, track.pelvis)
    result.yaw[:] = stance.yaw
    result.pelvis_tilt[:], result.spine[:], result.neck[:] = track.tilt, track.spine, track.neck
    result.foot_yaw[:] = stance.yaw + track.turn
    result.foot_pitch[:] = track.pitch
    result.ankle[:] = ankle_from_toe(_world(stance.xz, stance.yaw, track.toe), result.foot_yaw, track.pitch, s)
    result.knee_splay[:] = track.splay
    for side in (LEFT, RIGHT):
        result.wrist[:, side], result.elbow_pole[:, side] = arm_pose(side, *track.arm[:, side].T)
    result.wrist_world[:] = _world(stance.xz, stance.yaw, track.hand)
    result.reach[:] = track.reach
    return result


def _joints(traits: Traits, posture: Posture) -> np.ndarray:
    """(22, 3) joints of one posture in the person's own frame."""
    origin = Stance(np.zeros(2), 0.0, np.zeros((2, 2)), np.zeros(2))
    one = Posture(**{n: getattr(posture, n)[None] for n in _names()})
    return body(traits, origin, one).person().joints()[0]


# ---------------------------------------------------------------- posture builders
def _pelvis_for_hip(hip, side: int, pitch: float, s: float) -> np.ndarray:
    """The pelvis that puts `side`'s hip joint at `hip` with the pelvis pitched forward by `pitch`."""
    return hip - rot_x(pitch) @ (s * HIP_OFFSET[side])


def _foot_resting(x: float, z: float, pitch: float, turn: float, s: float) -> np.ndarray:
    """Flat-foot toe joint of a foot resting on the floor pitched `pitch`, its ankle above (x, z)."""
    toe = np.array([x, s * TOE_HEIGHT, z])
    ankle = ankle_from_toe(toe, turn, pitch, s)
    return toe + np.array([x - ankle[0], 0.0, z - ankle[2]])


def _knee_down(p: Posture, side: int, knee_xz, s: float) -> tuple[Posture, np.ndarray]:
    """The leg kneeling with its knee on the floor at knee_xz (x, z), the shin back along the floor and
    the toes tucked under; returns the posture and the knee point."""
    knee = np.array([knee_xz[0], s * KNEE_FLOOR, knee_xz[1]])
    ankle_height = ankle_from_toe(np.array([0.0, s * TOE_HEIGHT, 0.0]), 0.0, TUCK, s)[1]
    rise = ankle_height - knee[1]
    ankle = knee + np.array([0.0, rise, -np.sqrt((s * SHIN) ** 2 - rise ** 2)])
    toe = toe_from_ankle(ankle, 0.0, TUCK, s)
    return p.side(side, toe=toe, pitch=TUCK, turn=0.0), knee


def _knee_of_tucked_foot(p: Posture, side: int, s: float) -> np.ndarray:
    """Where the knee lands (x, z) when this foot rolls onto its tucked toes without moving its ball."""
    ankle = ankle_from_toe(p.toe[side], 0.0, TUCK, s)
    rise = ankle[1] - s * KNEE_FLOOR
    return np.array([ankle[0], ankle[2] + np.sqrt((s * SHIN) ** 2 - rise ** 2)])


def squat_low(p: Posture, s: float) -> Posture:
    """Deep squat on flat feet, hips back, torso forward, arms forward for balance."""
    return p.but(pelvis=[0.0, 0.5 * s, -0.15 * s], tilt=[0.5, 0, 0], spine=[0.45, 0, 0], neck=[-0.75, 0, 0],
                 arm=[[0.9, 0.25, 0.5]] * 2, reach=[0, 0])


def floor_sit(p: Posture, s: float, lean: float = -0.2) -> Posture:
    """Sitting on the floor behind the feet, knees up, forearms toward the knees."""
    return p.but(pelvis=[0.0, FLOOR_SEAT * s, -0.42 * s], tilt=[lean, 0, 0], spine=[0.3, 0, 0],
                 neck=[-0.15, 0, 0], arm=[[0.55, 0.25, 0.7]] * 2, reach=[0, 0])


def rock_forward(p: Posture, s: float) -> Posture:
    """Still on the floor, torso and arms thrown forward to bring the weight over the feet."""
    return p.but(pelvis=[0.0, (FLOOR_SEAT + 0.03) * s, -0.36 * s], tilt=[0.55, 0, 0], spine=[0.5, 0, 0],
                 neck=[-0.7, 0, 0], arm=[[1.2, 0.2, 0.3]] * 2)


def legs_out(sit: Posture, s: float, splay: float) -> Posture:
    """Sitting on the floor with the legs stretched out, heels on the floor, leaning back a little."""
    p = sit.but(tilt=[-0.3, 0, 0], spine=[0.2, 0, 0], neck=[0.0, 0, 0], arm=[[0.3, 0.35, 0.4]] * 2)
    hip_z = sit.pelvis[2] + 0.02 * s
    for side in (LEFT, RIGHT):
        x = OUTWARD[side] * (0.1 + splay) * s
        p = p.side(side, toe=_foot_resting(x, hip_z + 0.73 * s, -0.9, 0.0, s), pitch=-0.9, turn=0.0)
    return p


def cross_legged(sit: Posture, s: float, front: int) -> Posture:
    """Sitting cross-legged: each ankle under the other knee (`front`'s ankle nearer the front), the feet
    turned in, the knees out to the sides and low, hands on the knees."""
    p = sit.but(tilt=[-0.1, 0, 0], spine=[0.25, 0, 0], neck=[0.0, 0, 0], arm=[[0.45, 0.5, 0.7]] * 2)
    hip_z = sit.pelvis[2] + 0.02 * s
    for side in (LEFT, RIGHT):
        turn = -OUTWARD[side] * 1.25
        ahead = 0.3 if side == front else 0.22
        p = p.side(side, toe=_foot_resting(-OUTWARD[side] * 0.1 * s, hip_z + ahead * s, 0.15, turn, s),
                   pitch=0.15, turn=turn, splay=2.2)
    return p


def lying(sit: Posture, s: float) -> Posture:
    """On the back, legs out, arms along the sides, the head resting with the chin a little down."""
    p = sit.but(pelvis=[0.0, LYING * s, sit.pelvis[2] - 0.05 * s], tilt=[-(np.pi / 2 - 0.06), 0, 0],
                spine=[-0.02, 0, 0], neck=[0.25, 0, 0], arm=[[0.1, 0.35, 0.2]] * 2)
    hip_z = p.pelvis[2] + 0.09 * s
    for side in (LEFT, RIGHT):
        p = p.side(side, toe=_foot_resting(OUTWARD[side] * 0.11 * s, hip_z + 0.75 * s, -0.8, 0.0, s),
                   pitch=-0.8, turn=0.0)
    return p


def reclined(sit: Posture, s: float) -> Posture:
    """Halfway down onto the back (or back up), knees still bent, arms back toward the floor."""
    return sit.but(pelvis=[0.0, (FLOOR_SEAT - 0.02) * s, sit.pelvis[2] - 0.03 * s], tilt=[-0.9, 0, 0],
                   spine=[0.15, 0, 0], neck=[0.3, 0, 0], arm=[[-0.3, 0.4, 0.6]] * 2)


def all_fours(p: Posture, traits: Traits, knees) -> Posture:
    """On hands and knees: knees on the floor at knees[side] (x, z), thighs upright, torso level, hands
    flat on the floor under the shoulders, the head up."""
    s = traits.scale
    points = []
    for side in (LEFT, RIGHT):
        p, knee = _knee_down(p, side, knees[side], s)
        points.append(knee)
    pitch = 1.5
    hip_left = points[LEFT] + np.array([s * HIP_OFFSET[LEFT, 0] - points[LEFT][0], s * THIGH, 0.0])
    pelvis = _pelvis_for_hip(hip_left, LEFT, pitch, s)
    pelvis[0] = 0.5 * (points[LEFT][0] + points[RIGHT][0])
    p = p.but(pelvis=pelvis, tilt=[pitch, 0, 0], spine=[0.1, 0, 0], neck=[-0.9, 0, 0],
              arm=[[1.3, 0.15, 0.15]] * 2, splay=[0.0, 0.0], reach=[1.0, 1.0])
    shoulders = _joints(traits, p)[list(SHOULDERS)]
    hand = np.stack([shoulders[:, 0], np.full(2, PALM * s), shoulders[:, 2] + 0.04 * s], -1)
    return p.but(hand=hand)


def tall_kneel(p: Posture, traits: Traits, knees) -> Posture:
    """Kneeling upright on both knees at knees[side] (x, z), hands off the floor."""
    s = traits.scale
    for side in (LEFT, RIGHT):
        p, knee = _knee_down(p, side, knees[side], s)
    hip = np.array([s * HIP_OFFSET[LEFT, 0], s * (KNEE_FLOOR + THIGH), knees[LEFT][1] - 0.02 * s])
    return p.but(pelvis=_pelvis_for_hip(hip, LEFT, 0.05, s), tilt=[0.05, 0, 0], spine=[traits.posture, 0, 0],
                 neck=[0.0, 0, 0], arm=[[0.15, traits.arm_abduct, 0.4]] * 2, splay=[traits.knee_splay] * 2,
                 reach=[0.0, 0.0])


def one_knee(p: Posture, traits: Traits, side: int, knee_xz, ahead: float, behind: float) -> Posture:
    """Kneeling on `side`'s knee at knee_xz (x, z), the hip `behind` m behind the knee, the other foot flat
    on the floor `ahead` m in front of the hip, hands resting on the front knee."""
    s = traits.scale
    p, knee = _knee_down(p, side, knee_xz, s)
    hip = knee + np.array([s * HIP_OFFSET[side, 0] - knee[0], np.sqrt((s * THIGH) ** 2 - behind ** 2), -behind])
    pelvis = _pelvis_for_hip(hip, side, 0.1, s)
    front = 1 - side
    toe = _foot_resting(OUTWARD[front] * 0.09 * s, hip[2] + ahead, 0.0, OUTWARD[front] * traits.toe_out, s)
    p = p.side(front, toe=toe, pitch=0.0, turn=OUTWARD[front] * traits.toe_out, splay=traits.knee_splay)
    return p.but(pelvis=pelvis, tilt=[0.1, 0, 0], spine=[0.12, 0, 0], neck=[-0.1, 0, 0],
                 arm=np.array([[0.6, 0.15, 0.9], [0.6, 0.15, 0.9]]), reach=[0.0, 0.0])


def lunge(stand: Posture, kneel: Posture, traits: Traits, side: int) -> Posture:
    """Upright between standing and kneeling on `side`'s knee: that foot already on its ball where the
    knee will go down, the other where it stands."""
    s = traits.scale
    front = 1 - side
    z = 0.5 * (kneel.toe[side, 2] + kneel.toe[front, 2])
    p = kneel.side(side, toe=kneel.toe[side], pitch=0.8, turn=0.0)
    return p.but(pelvis=[0.02 * OUTWARD[front] * s, stand.pelvis[1] - 0.14 * s, z - 0.05 * s], tilt=[0.05, 0, 0],
                 spine=[traits.posture + 0.05, 0, 0], neck=[0.0, 0, 0], arm=stand.arm,
                 splay=[traits.knee_splay] * 2)


def seated(stand: Posture, traits: Traits, seat: float, back: float) -> Posture:
    """Sitting upright on a chair-height seat `back` m behind the feet, hands resting on the thighs."""
    s = traits.scale
    p = stand.but(pelvis=[0.0, seat, -back], tilt=[-0.05, 0, 0], spine=[0.08, 0, 0], neck=[0.05, 0, 0],
                  arm=[[0.6, 0.1, 1.0]] * 2)
    joints = _joints(traits, p)
    hips, knees = joints[list(HIP)], joints[[JOINT_INDEX["left_knee"], JOINT_INDEX["right_knee"]]]
    hand = lerp(hips, knees, 0.65) + np.array([0.0, 0.07 * s, 0.0])
    return p.but(hand=hand, reach=[1.0, 1.0])


def _glance(actor: Actor, p: Posture, amount: float = 0.4) -> Posture:
    """The posture with the head turned a little, for a hold to look alive."""
    rng = actor.rng
    return p.but(neck=p.neck + np.array([rng.uniform(-0.1, 0.1), 0.0, rng.uniform(-amount, amount)]))


def _shift(p: Posture, dz: float) -> Posture:
    """The posture moved dz metres forward."""
    step = np.array([0.0, 0.0, dz])
    return p.but(pelvis=p.pelvis + step, toe=p.toe + step, hand=p.hand + step)


# ---------------------------------------------------------------- blocks
def sit_chair(actor: Actor, stance: Stance, seat: float, hold: float) -> Body:
    """Sit down on a seat of chair height (pelvis `seat` m up, scale 1): lean forward, lower the hips back
    over the (invisible) seat, settle upright with the hands on the thighs, stay `hold` seconds."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    stand = standing(traits, stance)
    back = rng.uniform(0.36, 0.42) * s
    sitting = seated(stand, traits, seat * s, back)
    lean = stand.but(pelvis=[0.0, stand.pelvis[1] - 0.03 * s, -0.06 * s], tilt=[0.2, 0, 0],
                     spine=[traits.posture + 0.15, 0, 0], arm=[[0.4, 0.15, 0.5]] * 2)
    touch = sitting.but(pelvis=[0.0, (seat + 0.02) * s, -back + 0.04 * s], tilt=[0.4, 0, 0], spine=[0.35, 0, 0],
                        neck=[-0.4, 0, 0], reach=[0.5, 0.5])
    keys = [(rng.uniform(0.35, 0.5), lean), (rng.uniform(0.8, 1.1), touch), (rng.uniform(0.4, 0.6), sitting),
            (hold, _glance(actor, sitting))]
    return body(traits, stance, keyed(actor, stand, keys))


def stand_up(actor: Actor, stance: Stance, seat: float, seated_for: float, walk_on: dict | None,
             to_rest: bool) -> Body:
    """Start seated at chair height in front of the stance's feet, stay `seated_for` seconds, lean forward
    and stand up; walk_on {"seconds", "speed"}: then walk forward."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    stand = standing(traits, stance)
    sitting = seated(stand, traits, seat * s, rng.uniform(0.36, 0.42) * s)
    lean = sitting.but(pelvis=sitting.pelvis + np.array([0.0, 0.01 * s, 0.07 * s]), tilt=[0.45, 0, 0],
                       spine=[0.45, 0, 0], neck=[-0.45, 0, 0], arm=[[0.5, 0.15, 0.6]] * 2, reach=[0.0, 0.0])
    rising = stand.but(pelvis=[0.0, (seat + 0.22) * s, -0.14 * s], tilt=[0.4, 0, 0],
                       spine=[traits.posture + 0.3, 0, 0], neck=[-0.35, 0, 0], arm=[[0.3, 0.15, 0.4]] * 2)
    keys = [(seated_for, _glance(actor, sitting, 0.3)), (rng.uniform(0.5, 0.7), lean),
            (rng.uniform(0.6, 0.8), rising), (rng.uniform(0.6, 0.8), stand)]
    result = body(traits, stance, keyed(actor, sitting, keys))
    if walk_on:
        result = then(result, lambda start: walk(actor, start, walk_on["seconds"], walk_on["speed"],
                                                 from_rest=True, to_rest=to_rest))
    return result


def _floor_down(actor: Actor, stand: Posture) -> list:
    """Keys from standing to sitting on the floor, knees up."""
    rng, s = actor.rng, actor.traits.scale
    return [(rng.uniform(0.9, 1.2), squat_low(stand, s)), (rng.uniform(0.6, 0.9), floor_sit(stand, s))]


def _floor_up(actor: Actor, stand: Posture) -> list:
    """Keys from sitting on the floor, knees up, to standing: rock forward onto the feet, rise."""
    rng, s = actor.rng, actor.traits.scale
    return [(rng.uniform(0.5, 0.7), rock_forward(stand, s)), (rng.uniform(0.6, 0.8), squat_low(stand, s)),
            (rng.uniform(0.9, 1.2), stand)]


def sit_floor(actor: Actor, stance: Stance, style: str, hold: float, stand_up: bool) -> Body:
    """Sit down on the floor (style "cross_legged" or "legs_out"), stay `hold` seconds, maybe stand up."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    stand = standing(traits, stance)
    sit = floor_sit(stand, s)
    if style == "cross_legged":
        final = cross_legged(sit, s, int(rng.integers(2)))
    else:
        final = legs_out(sit, s, rng.uniform(0.0, 0.08))
    settle = rng.uniform(0.8, 1.1)
    keys = _floor_down(actor, stand) + [(settle, final), (hold, _glance(actor, final))]
    lifts = [(side, 3, 0.06 * s) for side in (LEFT, RIGHT)]
    if stand_up:
        keys += [(rng.uniform(0.8, 1.0), sit)] + _floor_up(actor, stand)
        lifts += [(side, 5, 0.06 * s) for side in (LEFT, RIGHT)]
    return body(traits, stance, keyed(actor, stand, keys, lifts))


def lie_down(actor: Actor, stance: Stance, hold: float, stand_up: bool) -> Body:
    """Sit down on the floor, lie back onto the back with the legs out, stay `hold` seconds, maybe get up
    again the same way."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    stand = standing(traits, stance)
    sit = floor_sit(stand, s)
    flat = lying(sit, s)
    keys = _floor_down(actor, stand) + [(rng.uniform(0.5, 0.7), reclined(sit, s)), (rng.uniform(0.6, 0.8), flat),
                                        (hold, _glance(actor, flat, 0.5))]
    lifts = [(side, 4, 0.05 * s) for side in (LEFT, RIGHT)]
    if stand_up:
        keys += [(rng.uniform(0.5, 0.7), reclined(sit, s)), (rng.uniform(0.5, 0.7), sit)] + _floor_up(actor, stand)
        lifts += [(side, 6, 0.05 * s) for side in (LEFT, RIGHT)]
    return body(traits, stance, keyed(actor, stand, keys, lifts))


def _kneeling(actor: Actor, stand: Posture, side: int) -> Posture:
    """Kneeling on `side`'s knee after a long step back with that foot (the other stays)."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    ahead, behind = rng.uniform(0.3, 0.36) * s, rng.uniform(-0.04, 0.06) * s
    front = 1 - side
    front_ankle_z = ankle_from_toe(stand.toe[front], stand.turn[front], 0.0, s)[2]
    knee_z = front_ankle_z - ahead - behind
    return one_knee(stand, traits, side, (OUTWARD[side] * 0.08 * s, knee_z), ahead, behind)


def kneel(actor: Actor, stance: Stance, knee: str, hold: float, stand_up: bool) -> Body:
    """Go down on one knee (`knee` "left" / "right": a long step back with that foot, then lower the knee)
    or on both ("both": then the other knee too), stay `hold` seconds, maybe stand up the same way."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    stand = standing(traits, stance)
    first = SIDES.index(knee) if knee != "both" else int(rng.integers(2))
    down = _kneeling(actor, stand, first)
    step = lunge(stand, down, traits, first)
    keys = [(rng.uniform(0.6, 0.8), step), (rng.uniform(0.7, 1.0), down)]
    lifts = [(first, 1, 0.07 * s)]
    final = down
    if knee == "both":
        knee_z = _knee_of_tucked_foot(down, first, s)[1]
        final = tall_kneel(down, traits, [(OUTWARD[side] * 0.08 * s, knee_z) for side in (LEFT, RIGHT)])
        keys.append((rng.uniform(0.7, 0.9), final))
        lifts.append((1 - first, 3, 0.08 * s))
    keys.append((hold, _glance(actor, final)))
    if stand_up:  # back the same way: (the other foot forward,) up onto the front foot, step up beside it
        back = ([down] if knee == "both" else []) + [step, stand]
        keys += [(rng.uniform(0.7, 0.9), posture) for posture in back]
        lifts.append((first, len(keys), 0.07 * s))
        if knee == "both":
            lifts.append((1 - first, len(keys) - 2, 0.08 * s))
    return body(traits, stance, keyed(actor, stand, keys, lifts))


def _crawling(actor: Actor, start: Posture, strides: int, stride: float, speed: float) -> Posture:
    """From all fours, crawl forward `strides` strides of `stride` metres: each hand and knee in turn
    lifts and moves one stride (left hand, right knee, right hand, left knee), the other three on the
    floor; the hips ride on the knees; `speed` m/s between the ramps up and down."""
    traits, fps = actor.traits, actor.fps
    s = traits.scale
    distance = strides * stride
    ramp = 0.5
    T = actor.frames(distance / speed + ramp) + 1
    t = np.arange(T) / fps
    v = speed * min_jerk(t / ramp) * min_jerk((t[-1] - t) / ramp)
    progress = np.concatenate([[0.0], np.cumsum(v[:-1]) / fps])
    progress *= distance / progress[-1]
    track = Posture(**{n: np.repeat(getattr(start, n)[None], T, 0) for n in _names()})
    duty = 0.72
    offsets = {"hand": (0.0, 0.5), "knee": (0.55, 0.05)}  # [left, right] phase leads, in strides

    def moved(offset, lift):
        u = progress / stride + offset
        k = np.floor(u)
        swing = smoothstep((u - k - duty) / (1.0 - duty))
        return stride * (k - np.floor(offset) + swing), lift * np.sin(np.pi * swing)

    pitch = start.tilt[0]
    for side in (LEFT, RIGHT):
        dz, up = moved(offsets["hand"][side], 0.06 * s)
        track.hand[:, side, 2] += dz
        track.hand[:, side, 1] += up
    knees = np.empty((T, 2, 3))
    for side in (LEFT, RIGHT):
        dz, up = moved(offsets["knee"][side], 0.06 * s)
        track.toe[:, side, 2] += dz
        track.toe[:, side, 1] += up
        knees[:, side] = _knee_of_tucked_foot(start, side, s)[[0, 0, 1]] * [1, 0, 1]
        knees[:, side, 1] = s * KNEE_FLOOR
        knees[:, side, 2] += dz
    # Pelvis forward with the progress, as high as the thighs allow over the knee spots on the floor
    # (the higher of the two; a knee in the air is carried up by its lifted foot).
    track.pelvis[:, 2] += progress
    hip = track.pelvis[:, None] + (rot_x(pitch) @ (s * HIP_OFFSET).T).T[None]
    apart = np.sum((hip - knees)[..., [0, 2]] ** 2, -1)
    height = knees[..., 1] + np.sqrt(np.maximum((s * THIGH) ** 2 - apart, 0.0))
    track.pelvis[:, 1] += (height - hip[..., 1]).max(-1)
    return track


def crawl(actor: Actor, stance: Stance, strides: int, stride: float, speed: float) -> Body:
    """Get down on hands and knees (squat, hands forward, knees down) and crawl forward `strides` strides
    of `stride` metres (scale 1) at `speed` m/s."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    stand = standing(traits, stance)
    low = squat_low(stand, s)
    knees = [_knee_of_tucked_foot(stand, side, s) for side in (LEFT, RIGHT)]
    fours = all_fours(stand, traits, knees)
    reaching = low.but(arm=[[1.3, 0.2, 0.2]] * 2, spine=[0.6, 0, 0])
    down = keyed(actor, stand, [(rng.uniform(0.8, 1.0), reaching), (rng.uniform(0.8, 1.0), fours)])
    return body(traits, stance, join([down, _crawling(actor, fours, strides, stride * s, speed)]))


def fall(actor: Actor, stance: Stance, direction: str, down: float) -> Body:
    """Lose balance and fall `direction` ("forward": onto the hands and knees; "backward": onto the seat
    and back), stay down `down` seconds, get up again."""
    rng, traits = actor.rng, actor.traits
    s = traits.scale
    stand = standing(traits, stance)
    impact = rng.uniform(0.35, 0.45)
    if direction == "backward":
        sit = floor_sit(stand, s)
        topple = stand.but(pelvis=[0.0, stand.pelvis[1] - 0.05 * s, -0.06 * s], tilt=[-0.15, 0, 0],
                           spine=[-0.1, 0, 0], neck=[0.2, 0, 0], arm=[[1.0, 0.4, 0.3]] * 2)
        landed = floor_sit(stand, s, lean=-0.5).but(arm=[[1.1, 0.5, 0.3]] * 2, neck=[0.35, 0, 0])
        rolled = reclined(sit, s).but(tilt=[-1.2, 0, 0], neck=[0.45, 0, 0], arm=[[0.6, 0.6, 0.4]] * 2)
        keys = [(rng.uniform(0.2, 0.3), topple), (impact, landed, ease_in), (rng.uniform(0.35, 0.5), rolled),
                (down, _glance(actor, rolled, 0.3)), (rng.uniform(0.7, 0.9), sit)] + _floor_up(actor, stand)
        return body(traits, stance, keyed(actor, stand, keys))
    knees = [_knee_of_tucked_foot(stand, side, s) for side in (LEFT, RIGHT)]
    fours = all_fours(stand, traits, knees)
    topple = stand.but(pelvis=[0.0, stand.pelvis[1] - 0.02 * s, 0.06 * s], tilt=[0.3, 0, 0], spine=[0.2, 0, 0],
                       neck=[-0.3, 0, 0], arm=[[0.9, 0.4, 0.3]] * 2, pitch=[0.4, 0.4])
    slumped = fours.but(pelvis=fours.pelvis - np.array([0.0, 0.02 * s, 0.0]), spine=[0.25, 0, 0])
    kneeling = tall_kneel(fours, traits, knees)
    side = int(rng.integers(2))  # the knee that stays down while the other foot steps forward
    half = one_knee(kneeling, traits, side, knees[side], rng.uniform(0.3, 0.36) * s, rng.uniform(-0.1, -0.04) * s)
    front = 1 - side
    moved = ankle_from_toe(half.toe[front], half.turn[front], 0.0, s)[2] - ankle_from_toe(
        stand.toe[front], stand.turn[front], 0.0, s)[2]
    finish = _shift(stand, moved)
    keys = [(rng.uniform(0.25, 0.35), topple), (impact, fours, ease_in), (rng.uniform(0.25, 0.35), slumped),
            (down, _glance(actor, slumped, 0.3)), (rng.uniform(0.8, 1.0), kneeling),
            (rng.uniform(0.8, 1.0), half), (rng.uniform(0.7, 0.9), lunge(finish, half, traits, side)),
            (rng.uniform(0.7, 0.9), finish)]
    lifts = [(front, 6, 0.08 * s), (side, 8, 0.07 * s)]
    return body(traits, stance, keyed(actor, stand, keys, lifts))


def stumble(actor: Actor, stance: Stance, seconds: float, speed: float, trip: float, from_rest: bool,
            to_rest: bool) -> Body:
    """Walk forward at `speed`; `trip` seconds in, the foot catches: the body lurches forward with the
    torso pitching and the hips dropping, a quick long step catches it with the arms thrown out, the
    walk slows for a moment and goes on."""
    rng, fps, traits = actor.rng, actor.fps, actor.traits
    s = traits.scale
    T = actor.frames(seconds)
    t = np.arange(T) / fps
    lurch = rng.uniform(0.45, 0.65)
    surge = window(T, trip * fps, (trip + 0.6) * fps, 0.25 * fps)
    slow = window(T, (trip + 0.5) * fps, (trip + 1.4) * fps, 0.4 * fps)
    v = speed * (1.0 + 0.35 * surge - 0.3 * slow)
    ramp = rng.uniform(0.5, 0.8) * np.sqrt(1.0 + speed)
    if from_rest:
        v *= min_jerk(t / ramp)
    if to_rest:
        v *= min_jerk((t[-1] - rng.uniform(0.3, 0.6) - t) / ramp)
    travelled = np.concatenate([[0.0], np.cumsum(v[:-1]) / fps])
    path = stance.xz + travelled[:, None] * forward_xz(stance.yaw)
    phase = rng.choice([0.02, 0.52]) if from_rest else rng.uniform()
    result = locomote(path, np.full(T, stance.yaw), fps, traits, start=stance if from_rest else None, phase=phase)
    pitch = window(T, (trip - 0.05) * fps, (trip + 0.9) * fps, 0.3 * fps)
    result.pelvis_tilt[:, 0] += 0.35 * lurch * pitch
    result.spine[:, 0] += 0.65 * lurch * pitch
    result.neck[:, 0] -= 0.6 * lurch * pitch
    result.pelvis[:, 1] -= 0.06 * s * pitch
    arms = window(T, trip * fps, (trip + 1.2) * fps, 0.2 * fps)
    for side in (LEFT, RIGHT):
        out, pole = arm_pose(side, rng.uniform(0.5, 0.9), rng.uniform(0.9, 1.2), 0.3)
        result.wrist[:, side] = lerp(result.wrist[:, side], out, arms[:, None])
        result.elbow_pole[:, side] = lerp(result.elbow_pole[:, side], pole, arms[:, None])
    return result


# ---------------------------------------------------------------- plans and registry
SEAT_HEIGHT = (0.46, 0.52)  # seated pelvis height, scale 1


def _plan_sit_chair(actor, budget):
    rng = actor.rng
    return {"action": "sit_chair", "stand_up": False, "seat": round(float(rng.uniform(*SEAT_HEIGHT)), 3),
            "hold": round(float(rng.uniform(1.5, budget - 2.3)), 2)}


def _build_sit_chair(actor, stance, facts, from_rest, to_rest):
    return sit_chair(actor, stance, facts["seat"], facts["hold"])


def _plan_stand_up(actor, budget):
    rng = actor.rng
    facts = {"action": "stand_up", "start": "seated", "seat": round(float(rng.uniform(*SEAT_HEIGHT)), 3),
             "seated": round(float(rng.uniform(0.4, 1.2)), 2), "walk_on": bool(rng.random() < 0.5)}
    if facts["walk_on"]:
        facts["speed"] = round(float(rng.uniform(1.0, 1.35) * np.sqrt(actor.traits.scale)), 3)
        facts["seconds"] = round(float(rng.uniform(2.0, 3.5)), 2)
    return facts


def _build_stand_up(actor, stance, facts, from_rest, to_rest):
    walk_on = {"seconds": facts["seconds"], "speed": facts["speed"]} if facts["walk_on"] else None
    return stand_up(actor, stance, facts["seat"], facts["seated"], walk_on, to_rest)


def _plan_floor(action, transitions):
    """Plan a hold on the floor: `transitions` (down, up) upper bounds of the seconds around it."""
    def plan(actor, budget):
        rng = actor.rng
        stand = bool(rng.random() < 0.5)
        facts = {"action": action, "stand_up": stand}
        if action == "sit_floor":
            facts["style"] = str(rng.choice(["cross_legged", "legs_out"]))
        if action == "kneel":
            facts["knee"] = str(rng.choice(["left", "right", "both"]))
        rest = budget - transitions[0] - (transitions[1] if stand else 0.0)
        facts["hold"] = round(float(rng.uniform(min(1.0, rest), rest)), 2)
        return facts
    return plan


def _build_sit_floor(actor, stance, facts, from_rest, to_rest):
    return sit_floor(actor, stance, facts["style"], facts["hold"], facts["stand_up"])


def _build_lie_down(actor, stance, facts, from_rest, to_rest):
    return lie_down(actor, stance, facts["hold"], facts["stand_up"])


def _build_kneel(actor, stance, facts, from_rest, to_rest):
    return kneel(actor, stance, facts["knee"], facts["hold"], facts["stand_up"])


CRAWL_DOWN = 2.0  # seconds at most to get down on all fours


def _plan_crawl(actor, budget):
    rng, s = actor.rng, actor.traits.scale
    speed, stride = float(rng.uniform(0.32, 0.45) * np.sqrt(s)), float(rng.uniform(0.26, 0.34))
    most = int((budget - CRAWL_DOWN - 0.6) * speed / (stride * s))
    return {"action": "crawl", "stand_up": False, "strides": int(rng.integers(min(3, most), min(6, most) + 1)),
            "stride": round(stride, 3), "speed": round(speed, 3)}


def _build_crawl(actor, stance, facts, from_rest, to_rest):
    return crawl(actor, stance, facts["strides"], facts["stride"], facts["speed"])


def _plan_fall(actor, budget):
    rng = actor.rng
    return {"action": "fall", "direction": str(rng.choice(["forward", "backward"])),
            "down": round(float(rng.uniform(0.4, 1.2)), 2)}


def _build_fall(actor, stance, facts, from_rest, to_rest):
    return fall(actor, stance, facts["direction"], facts["down"])


def _plan_stumble(actor, budget):
    rng = actor.rng
    seconds = float(rng.uniform(min(5.0, budget), budget))
    return {"action": "stumble", "speed": round(float(rng.uniform(1.1, 1.4) * np.sqrt(actor.traits.scale)), 3),
            "seconds": seconds, "trip": round(float(rng.uniform(1.5, seconds - 2.5)), 2)}


def _build_stumble(actor, stance, facts, from_rest, to_rest):
    return stumble(actor, stance, facts["seconds"], facts["speed"], facts["trip"], from_rest, to_rest)


POSTURES = {
    "sit_chair": (_plan_sit_chair, _build_sit_chair),
    "stand_up": (_plan_stand_up, _build_stand_up),
    "sit_floor": (_plan_floor("sit_floor", (3.2, 3.7)), _build_sit_floor),
    "lie_down": (_plan_floor("lie_down", (3.6, 4.1)), _build_lie_down),
    "kneel": (_plan_floor("kneel", (2.7, 2.7)), _build_kneel),
    "crawl": (_plan_crawl, _build_crawl),
    "fall": (_plan_fall, _build_fall),
    "stumble": (_plan_stumble, _build_stumble),
}


# ---------------------------------------------------------------- texts
def _sit_chair_text(f, subj, rng):
    pos, refl = subj.possessive, subj.reflexive
    return choose(rng, (
        "sits down on a chair", "sits down in a chair", f"lowers {refl} onto a chair", "sits down on a seat",
        "sits on a chair", f"bends {pos} knees and sits down on a chair", "sits down and stays seated",
        f"sits down on a chair, resting {pos} hands on {pos} thighs", "sits down as if on a chair",
        "goes from standing to sitting on a chair",
    ))


def _stand_up_text(f, subj, rng):
    pos = subj.possessive
    rise = choose(rng, (
        "stands up from a chair", "gets up from a chair", f"rises from {pos} seat", "stands up from sitting",
        "gets up out of a chair", "leans forward and stands up from a chair", "stands up from a seated position",
        "gets up from sitting on a chair",
    ))
    if not f["walk_on"]:
        return rise
    return rise + choose(rng, (" and walks forward", " and walks away", " and then walks ahead",
                                ", then takes a few steps forward", " and walks off"))


def _back_up(f, rng):
    """The end of a text whose person may get up again: said only when they do."""
    if not f["stand_up"]:
        return ""
    return choose(rng, (", then stands back up", " and gets back up", " before getting up again",
                         " and then stands up again", ", then rises to standing"))


def _sit_floor_text(f, subj, rng):
    pos, refl = subj.possessive, subj.reflexive
    if f["style"] == "cross_legged":
        sit = choose(rng, (
            "sits down cross-legged on the floor", f"sits on the floor with {pos} legs crossed",
            f"lowers {refl} to the floor and crosses {pos} legs", "sits cross-legged on the ground",
            "gets down and sits cross-legged", "sits down on the ground with crossed legs",
        ))
    else:
        sit = choose(rng, (
            f"sits down on the floor with {pos} legs stretched out", "sits on the ground, legs straight out in front",
            f"sits down on the floor and stretches {pos} legs out",
            f"lowers {refl} to the ground and sits with {pos} legs extended",
            "sits down on the floor, legs out straight", f"sits on the floor and straightens {pos} legs",
        ))
    return sit + _back_up(f, rng)


def _lie_down_text(f, subj, rng):
    pos, refl = subj.possessive, subj.reflexive
    return choose(rng, (
        f"lies down on {pos} back", "lies down on the floor", "lies down flat on the ground",
        f"gets down and lies on {pos} back", f"lowers {refl} to the floor and lies down",
        "lies down on the ground facing up", "sits down and then lies back on the floor",
        f"lies flat on {pos} back on the floor",
    )) + _back_up(f, rng)


def _kneel_text(f, subj, rng):
    pos, refl, knee = subj.possessive, subj.reflexive, f["knee"]
    if knee == "both":
        down = choose(rng, (
            "kneels down on both knees", f"gets down on {pos} knees", "kneels down on the floor",
            "goes down on both knees", f"drops to {pos} knees", "kneels on both knees",
        ))
    else:
        down = choose(rng, (
            f"kneels down on {pos} {knee} knee", f"goes down on {pos} {knee} knee", f"drops to {pos} {knee} knee",
            f"kneels on one knee, the {knee} one", f"gets down on {pos} {knee} knee",
            f"lowers {refl} onto {pos} {knee} knee", f"steps back and kneels on {pos} {knee} knee",
        ))
    return down + _back_up(f, rng)


def _crawl_text(f, subj, rng):
    pos = subj.possessive
    return choose(rng, (
        f"crawls forward on {pos} hands and knees", "gets down on all fours and crawls forward", "crawls forward",
        "crawls ahead on all fours", f"drops to {pos} hands and knees and crawls ahead",
        "crawls forward along the floor", "gets down and crawls forward on hands and knees",
        "moves forward on all fours",
    ))


def _fall_text(f, subj, rng):
    pos = subj.possessive
    if f["direction"] == "forward":
        return choose(rng, (
            "falls forward and gets back up", f"falls forward onto {pos} hands and knees, then gets up",
            "falls down forward, then stands up again", f"topples forward to the floor and gets back on {pos} feet",
            f"falls forward onto {pos} knees and gets up again",
            f"loses {pos} balance, falls forward and stands back up",
        ))
    return choose(rng, (
        "falls backward and gets back up", "falls backward onto the floor, then stands up again",
        f"loses {pos} balance and falls backward, then gets up",
        f"topples backward to the ground and gets back on {pos} feet", "falls over backward and stands up again",
        "falls backward onto the ground and gets up again",
    ))


def _stumble_text(f, subj, rng):
    pos, refl = subj.possessive, subj.reflexive
    return choose(rng, (
        "stumbles while walking and keeps going", f"trips while walking, catches {refl} and walks on",
        f"walks forward, stumbles, and regains {pos} balance", "stumbles forward, then keeps walking",
        "walks and trips but does not fall", f"catches {pos} balance after tripping while walking",
        "trips over something, recovers and carries on walking",
        f"walks ahead and stumbles, throwing {pos} arms out",
    ))


ACTIONS.update(POSTURES)
SINGLE.update({name: single_kind(name) for name in POSTURES})
phrasing.PREDICATES.update({"sit_chair": _sit_chair_text, "stand_up": _stand_up_text, "sit_floor": _sit_floor_text,
                            "lie_down": _lie_down_text, "kneel": _kneel_text, "crawl": _crawl_text,
                            "fall": _fall_text, "stumble": _stumble_text})
