"""Kinematic rig of one person: per-frame controls -> joint rotations, and a gait planner (numpy only).

Stable API (the interaction and group generators build on it). Angles in radians, distances in metres.

    traits = Traits.sample(rng)                  # one person's body size and movement style
    stance = Stance.neutral(xz, yaw, traits)     # feet planted side by side under the pelvis
    body = stand(stance, frames, fps, traits, rng)          # idle standing controls (Body)
    body = locomote(path_xz, facing, fps, traits, start=stance or None, phase=0.0)
                                                 # walk / jog / run / step-turn along any pelvis path
    body.stance(t)                               # Stance at frame t: where the next block starts
    body = concat([body_a, body_b])              # blocks in time
    rotations, root = pose(body)                 # (T, 22, 3, 3) joint 0 global, others local; (T, 3)
    person = body.person()                       # PersonMotion for a Clip

Body: the controls, every array has T rows (edit them freely, then call pose):
    pelvis (T,3)       world pelvis position. pose() lowers it (smoothly) only where a leg cannot reach
                       its ankle target, so planted feet never slide.
    yaw (T,)           heading about +Y: 0 faces +Z, +pi/2 faces +X; increasing yaw turns left
                       (counterclockwise seen from above).
    pelvis_tilt (T,3)  pelvis [pitch forward, roll (left hip down), twist left] relative to the heading.
    spine (T,3)        chest relative to pelvis [bend forward, lean left, twist left], spread over spine1..3.
    neck (T,3)         head [nod down, tilt left, turn left].
    ankle (T,2,3)      world ankle targets [left, right], reached by two-bone leg IK (hip-knee-ankle).
    foot_yaw (T,2)     world heading of each foot.
    foot_pitch (T,2)   foot pitch, positive = heel up / toes down (0: sole flat on the floor).
    knee_splay (T,2)   knee direction turned outward from the foot heading.
    wrist (T,2,3)      wrist targets in the chest frame (spine3 axes) relative to the same side's rest
                       shoulder, in scale-1 metres (pose() multiplies by the body scale).
    elbow_pole (T,2,3) chest-frame direction the elbow points to (two-bone arm IK hint).
    wrist_world (T,2,3), reach (T,2): world wrist targets and their blend weight over `wrist` (0..1);
                       with reach 1 the wrist lands exactly on wrist_world when it is within arm's reach.
    collar (T,2)       collar bone elevation [left, right] (radians) on top of the one a raised hand brings
                       (a shrug lifts the shoulders).

Helpers: arm_pose (shoulder flexion/abduction and elbow angles -> chest-frame wrist target and pole),
ankle_from_toe (foot placement from the toe joint), two_bone_ik, keyframes, window, smoothstep, min_jerk,
forward_xz / left_xz. Conventions: model/skeleton.py (Y up, a rest person faces +Z, their left is +X).
"""
from __future__ import annotations

from dataclasses import dataclass, fields, replace

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from model.data.corpus.clip import PersonMotion
from model.skeleton import (
    ANKLE_HEIGHT,
    JOINT_INDEX,
    NUM_JOINTS,
    STANDARD_OFFSETS,
    axis_angle_to_matrix,
    forward_kinematics,
    rest_offsets,
    rot_x,
    rot_y,
    rot_z,
    standing_pelvis_height,
)

LEFT, RIGHT = 0, 1
SIDES = ("left", "right")
OUTWARD = np.array([1.0, -1.0])  # +X is the left side's outward direction in the body frame
GRAVITY = 9.81

HIP = (JOINT_INDEX["left_hip"], JOINT_INDEX["right_hip"])
KNEE = (JOINT_INDEX["left_knee"], JOINT_INDEX["right_knee"])
ANKLE = (JOINT_INDEX["left_ankle"], JOINT_INDEX["right_ankle"])
COLLAR = (JOINT_INDEX["left_collar"], JOINT_INDEX["right_collar"])
SHOULDER = (JOINT_INDEX["left_shoulder"], JOINT_INDEX["right_shoulder"])
ELBOW = (JOINT_INDEX["left_elbow"], JOINT_INDEX["right_elbow"])
WRIST = (JOINT_INDEX["left_wrist"], JOINT_INDEX["right_wrist"])
SPINE = (JOINT_INDEX["spine1"], JOINT_INDEX["spine2"], JOINT_INDEX["spine3"])
SPINE_SHARE = (0.3, 0.3, 0.4)  # how a torso bend/lean/twist is spread over spine1..3
NECK, CHEST = JOINT_INDEX["neck"], JOINT_INDEX["spine3"]

# Scale-1 foot geometry in the foot frame (ankle origin, +Z toes): the toe ("foot") joint and the heel
# contact point; with the sole flat the heel touches the floor and the toe joint sits 3 cm above it.
TOE = STANDARD_OFFSETS[JOINT_INDEX["left_foot"]]
HEEL = np.array([0.0, -ANKLE_HEIGHT, -0.03])
TOE_HEIGHT = ANKLE_HEIGHT + TOE[1]
TOE_RADIUS = float(np.hypot(TOE[1], TOE[2]))  # ankle to toe joint
TOE_ANGLE = float(np.arctan2(-TOE[1], TOE[2]))  # of the toe-to-ankle line above the backward horizontal
THIGH = float(np.linalg.norm(STANDARD_OFFSETS[KNEE[0]]))
SHIN = float(np.linalg.norm(STANDARD_OFFSETS[ANKLE[0]]))
UPPER_ARM = float(np.linalg.norm(STANDARD_OFFSETS[ELBOW[0]]))
FOREARM = float(np.linalg.norm(STANDARD_OFFSETS[WRIST[0]]))
SHOULDER_REST = np.stack([STANDARD_OFFSETS[COLLAR[i]] + STANDARD_OFFSETS[SHOULDER[i]] for i in (0, 1)])
LEG_REACH = 0.997 * (THIGH + SHIN)  # a planted leg never locks fully straight
KNEE_SLACK = 0.012  # standing pelvis this much below full leg extension (soft knees)
KNEE_LIFT = 0.3  # upward part of the knee hint: knees point up when the leg is raised forward
SHRUG = 0.35  # collar elevation when the hand is raised far above the shoulder
TOE_AHEAD = 0.09  # standing and at mid-stance the toe joint is this far ahead of the pelvis (scale 1)


# ---------------------------------------------------------------- small helpers
def smoothstep(x):
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def min_jerk(x):
    """0..1 ease with zero velocity and acceleration at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)


def lerp(a, b, w):
    return a + (b - a) * w


def forward_xz(yaw):
    """Unit xz direction (..., 2) a person with this heading faces."""
    return np.stack([np.sin(yaw), np.cos(yaw)], -1)


def left_xz(yaw):
    """Unit xz direction (..., 2) to a person's left."""
    return np.stack([np.cos(yaw), -np.sin(yaw)], -1)


def window(frames: int, t0: float, t1: float, ramp: float) -> np.ndarray:
    """(frames,) weight: 0 before t0, smooth rise over `ramp` frames, 1, smooth fall ending at t1."""
    t = np.arange(frames, dtype=np.float64)
    ramp = max(min(ramp, (t1 - t0) / 2.0), 1e-6)
    return smoothstep((t - t0) / ramp) * smoothstep((t1 - t) / ramp)


def keyframes(t, times, values) -> np.ndarray:
    """Piecewise min-jerk interpolation of `values` (K, ...) at increasing `times` (K,), sampled at t (T,);
    held constant outside [times[0], times[-1]]."""
    t = np.asarray(t, dtype=np.float64)
    times = np.asarray(times, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    i = np.clip(np.searchsorted(times, t, side="right") - 1, 0, len(times) - 2)
    span = np.maximum(times[i + 1] - times[i], 1e-9)
    w = min_jerk((t - times[i]) / span).reshape(t.shape + (1,) * (values.ndim - 1))
    return values[i] + (values[i + 1] - values[i]) * w


def _euler(angles) -> np.ndarray:
    """[forward, left-roll, left-twist] (..., 3) -> rotation: twist about Y, then bend about X, then roll."""
    a = np.asarray(angles, dtype=np.float64)
    return rot_y(a[..., 2]) @ rot_x(a[..., 0]) @ rot_z(-a[..., 1])


def _xyz(xz, y) -> np.ndarray:
    return np.stack([xz[..., 0], np.broadcast_to(y, xz.shape[:-1]), xz[..., 1]], -1)


def foot_rotation(yaw, pitch) -> np.ndarray:
    return rot_y(yaw) @ rot_x(pitch)


def ankle_from_toe(toe, yaw, pitch, scale: float) -> np.ndarray:
    """Ankle (..., 3) of a foot whose toe joint would be at `toe` (..., 3) with the sole flat, pitched by
    `pitch`: heel up (pitch > 0) pivots about the toe joint, toes up (pitch < 0) about the heel."""
    toe = np.asarray(toe, dtype=np.float64)
    pitch = np.asarray(pitch, dtype=np.float64)
    flat = rot_y(yaw)
    pitched = foot_rotation(yaw, pitch)
    about_toe = toe - pitched @ (scale * TOE)
    heel = toe + flat @ (scale * (HEEL - TOE))
    about_heel = heel - pitched @ (scale * HEEL)
    return np.where((pitch >= 0.0)[..., None], about_toe, about_heel)


def toe_from_ankle(ankle, yaw, pitch, scale: float) -> np.ndarray:
    """Inverse of ankle_from_toe: the flat-foot toe joint position (..., 3)."""
    pitch = np.asarray(pitch, dtype=np.float64)
    pitched = foot_rotation(yaw, pitch)
    about_toe = ankle + pitched @ (scale * TOE)
    about_heel = ankle + pitched @ (scale * HEEL) + rot_y(yaw) @ (scale * (TOE - HEEL))
    return np.where((pitch >= 0.0)[..., None], about_toe, about_heel)


def arm_pose(side: int, flex, abduct, elbow):
    """Chest-frame wrist target and elbow pole (scale 1, relative to the rest shoulder) of an arm raised
    `flex` forward and `abduct` sideways from hanging down, the elbow bent by `elbow` (arrays broadcast).
    Sized for |flex| < ~1.3 (swinging, reaching forward); use explicit wrist targets above the head."""
    flex, abduct, elbow = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (flex, abduct, elbow)))
    upper = np.stack([OUTWARD[side] * np.sin(abduct), -np.cos(flex) * np.cos(abduct),
                      np.sin(flex) * np.cos(abduct)], -1)
    bend = np.stack([np.zeros_like(flex), np.sin(flex), np.cos(flex)], -1)  # forearm folds this way
    forearm = np.cos(elbow)[..., None] * upper + np.sin(elbow)[..., None] * bend
    return UPPER_ARM * upper + FOREARM * forearm, -bend


def two_bone_ik(base, target, pole, parent_rot, upper, lower, bend):
    """Analytic two-bone IK, vectorised over frames.

    base (T,3): world position of the chain root (hip, shoulder); target (T,3): wanted end position
    (ankle, wrist); pole (T,3): world direction the middle joint (knee, elbow) should point to;
    parent_rot (T,3,3): global rotation of the chain root's parent; upper, lower (3,): rest offsets of the
    middle joint and of the end joint; bend (3,): rest-frame direction the lower bone folds toward.
    Returns (root local rotation, middle local rotation, middle global rotation), each (T,3,3). A target
    out of reach is approached along the same line with the chain straight.
    """
    l1, l2 = float(np.linalg.norm(upper)), float(np.linalg.norm(lower))
    axis = target - base
    dist = np.linalg.norm(axis, axis=-1, keepdims=True)
    u = axis / np.maximum(dist, 1e-9)
    d = np.clip(dist, abs(l1 - l2) + 1e-6, (l1 + l2) * (1.0 - 1e-7))
    a = (l1 * l1 - l2 * l2 + d * d) / (2.0 * d)
    h = np.sqrt(np.maximum(l1 * l1 - a * a, 0.0))
    p = pole - np.sum(pole * u, -1, keepdims=True) * u
    p_norm = np.linalg.norm(p, axis=-1, keepdims=True)
    fallback = np.cross(u, parent_rot[..., :, 0])  # a pole along the chain: any perpendicular will do
    fallback /= np.maximum(np.linalg.norm(fallback, axis=-1, keepdims=True), 1e-9)
    p = np.where(p_norm > 1e-6, p / np.maximum(p_norm, 1e-12), fallback)
    along = (a * u + h * p) / l1  # upper bone direction
    fold = (h * u - a * p) / l1  # perpendicular to it, the side the lower bone folds to
    a0 = np.asarray(upper, dtype=np.float64) / l1
    c0 = np.asarray(bend, dtype=np.float64) - np.dot(bend, a0) * a0
    c0 /= np.linalg.norm(c0)
    n0 = np.cross(a0, c0)  # hinge axis: rotating about it moves a0 toward c0
    world = np.stack([along, fold, np.cross(along, fold)], -1)
    rest = np.stack([a0, c0, n0], -1)
    base_global = world @ rest.T
    base_local = np.swapaxes(parent_rot, -1, -2) @ base_global
    lower_dir = np.swapaxes(base_global, -1, -2) @ ((d * u - l1 * along) / l2)[..., None]
    w0 = np.asarray(lower, dtype=np.float64) / l2
    angle = np.arctan2(np.cross(w0, lower_dir[..., 0]) @ n0, lower_dir[..., 0] @ w0)
    middle_local = axis_angle_to_matrix(angle[..., None] * n0)
    return base_local, middle_local, base_global @ middle_local


def _dilated_smooth(x: np.ndarray, radius: int) -> np.ndarray:
    """A smooth curve that is >= x everywhere: running max, then running mean, over 2 radius + 1 frames."""
    width = 2 * radius + 1
    peak = sliding_window_view(np.pad(x, radius, mode="edge"), width).max(-1)
    return sliding_window_view(np.pad(peak, radius, mode="edge"), width).mean(-1)


# ---------------------------------------------------------------- person and controls
@dataclass(frozen=True)
class Traits:
    """One person's body size and movement style, drawn once per person."""

    scale: float = 1.0
    cadence: float = 1.0  # step frequency factor
    step_width: float = 0.17  # lateral distance of the feet when walking (scale-1 metres)
    toe_out: float = 0.10  # feet turned outward from the heading
    arm_swing: float = 1.0
    arm_abduct: float = 0.12  # arms held this far away from the sides
    elbow: float = 0.25  # relaxed elbow bend
    bob: float = 1.0  # pelvis bob and sway factor
    posture: float = 0.02  # habitual forward lean
    lift: float = 1.0  # swing foot height factor
    knee_splay: float = 0.05

    @classmethod
    def sample(cls, rng: np.random.Generator, scale: float | None = None) -> Traits:
        return cls(
            scale=float(rng.uniform(0.9, 1.1)) if scale is None else float(scale),
            cadence=float(rng.uniform(0.97, 1.03)),
            step_width=float(rng.uniform(0.13, 0.21)),
            toe_out=float(rng.uniform(0.02, 0.18)),
            arm_swing=float(rng.uniform(0.75, 1.25)),
            arm_abduct=float(rng.uniform(0.08, 0.18)),
            elbow=float(rng.uniform(0.15, 0.4)),
            bob=float(rng.uniform(0.8, 1.2)),
            posture=float(rng.uniform(-0.02, 0.06)),
            lift=float(rng.uniform(0.85, 1.2)),
            knee_splay=float(rng.uniform(0.0, 0.12)),
        )


@dataclass(frozen=True)
class Stance:
    """Where a person stands: pelvis xz, heading, flat-foot toe joint xz (2, 2) and foot headings (2,)."""

    xz: np.ndarray
    yaw: float
    toes: np.ndarray
    toe_yaw: np.ndarray

    @classmethod
    def neutral(cls, xz, yaw: float, traits: Traits) -> Stance:
        xz = np.asarray(xz, dtype=np.float64)
        half = 0.5 * traits.scale * (traits.step_width - 0.02)
        toes = xz + OUTWARD[:, None] * half * left_xz(yaw) + traits.scale * TOE_AHEAD * forward_xz(yaw)
        return cls(xz, float(yaw), toes, yaw + OUTWARD * traits.toe_out)


@dataclass
class Body:
    """Per-frame controls of one person; see the module docstring for the meaning of each field."""

    scale: float
    pelvis: np.ndarray
    yaw: np.ndarray
    pelvis_tilt: np.ndarray
    spine: np.ndarray
    neck: np.ndarray
    ankle: np.ndarray
    foot_yaw: np.ndarray
    foot_pitch: np.ndarray
    knee_splay: np.ndarray
    wrist: np.ndarray
    elbow_pole: np.ndarray
    wrist_world: np.ndarray
    reach: np.ndarray
    collar: np.ndarray

    @property
    def frames(self) -> int:
        return int(self.yaw.shape[0])

    @classmethod
    def blank(cls, frames: int, traits: Traits) -> Body:
        """Controls filled with zeros except relaxed arms hanging at the sides."""
        z = np.zeros
        wrist, pole = np.zeros((2, 3)), np.zeros((2, 3))
        for side in (LEFT, RIGHT):
            wrist[side], pole[side] = arm_pose(side, 0.05, traits.arm_abduct, traits.elbow)
        return cls(
            scale=traits.scale, pelvis=z((frames, 3)), yaw=z(frames), pelvis_tilt=z((frames, 3)),
            spine=z((frames, 3)), neck=z((frames, 3)), ankle=z((frames, 2, 3)), foot_yaw=z((frames, 2)),
            foot_pitch=z((frames, 2)), knee_splay=np.full((frames, 2), traits.knee_splay),
            wrist=np.repeat(wrist[None], frames, 0), elbow_pole=np.repeat(pole[None], frames, 0),
            wrist_world=z((frames, 2, 3)), reach=z((frames, 2)), collar=z((frames, 2)),
        )

    def _arrays(self):
        return [f.name for f in fields(self) if f.name != "scale"]

    def copy(self) -> Body:
        return replace(self, **{n: getattr(self, n).copy() for n in self._arrays()})

    def slice(self, start: int, stop: int) -> Body:
        return replace(self, **{n: getattr(self, n)[start:stop].copy() for n in self._arrays()})

    def toes(self) -> np.ndarray:
        """(T, 2, 3) flat-foot toe joint positions implied by the ankle targets."""
        return toe_from_ankle(self.ankle, self.foot_yaw, self.foot_pitch, self.scale)

    def stance(self, t: int = -1) -> Stance:
        """The stance at frame t: the pelvis and the feet where they are (for the next block)."""
        toes = self.toes()[t][:, [0, 2]]
        return Stance(self.pelvis[t, [0, 2]].copy(), float(self.yaw[t]), toes, self.foot_yaw[t].copy())

    def person(self) -> PersonMotion:
        rotations, root = pose(self)
        return PersonMotion(rotations=rotations, root=root, scale=self.scale)


def concat(bodies: list[Body]) -> Body:
    """Blocks one after another in time (each should start where the previous one ended)."""
    first = bodies[0]
    return replace(first, **{n: np.concatenate([getattr(b, n) for b in bodies]) for n in first._arrays()})


# ---------------------------------------------------------------- pose builder
def _root_rotation(body: Body) -> np.ndarray:
    return rot_y(body.yaw) @ _euler(body.pelvis_tilt)


def hip_positions(body: Body) -> np.ndarray:
    """(T, 2, 3) world hip joints [left, right] implied by the pelvis controls."""
    offsets = body.scale * STANDARD_OFFSETS[list(HIP)]
    return body.pelvis[:, None] + (_root_rotation(body)[:, None] @ offsets[..., None])[..., 0]


def _reachable_pelvis(body: Body) -> np.ndarray:
    """The pelvis lowered (smoothly, only where needed) so both hips can reach their ankle targets while
    the foot is on the floor (a foot in the air may fall short of its target)."""
    s = body.scale
    hips = hip_positions(body)
    reach = s * LEG_REACH
    horizontal = np.sum((hips - body.ankle)[..., [0, 2]] ** 2, -1)
    rise = np.sqrt(np.maximum(reach * reach - horizontal, (0.5 * reach) ** 2))
    limit = body.ankle[..., 1] + rise - (hips[..., 1] - body.pelvis[:, None, 1])
    foot = foot_rotation(body.foot_yaw, body.foot_pitch)
    toe_lift = body.ankle[..., 1] + (foot @ (s * TOE))[..., 1] - s * TOE_HEIGHT
    heel_lift = body.ankle[..., 1] + (foot @ (s * HEEL))[..., 1]
    limit = np.where(np.minimum(toe_lift, heel_lift) < 0.03 * s, limit, np.inf)
    excess = np.maximum(body.pelvis[:, 1] - limit.min(-1), 0.0)
    pelvis = body.pelvis.copy()
    pelvis[:, 1] -= _dilated_smooth(excess, 2) if excess.any() else 0.0
    return pelvis


def pose(body: Body) -> tuple[np.ndarray, np.ndarray]:
    """Joint rotations (T, 22, 3, 3) (joint 0 global, others local) and pelvis position (T, 3)."""
    s, T = body.scale, body.frames
    offsets = rest_offsets(s)
    root_rot = _root_rotation(body)
    pelvis = _reachable_pelvis(body)
    rotations = np.broadcast_to(np.eye(3), (T, NUM_JOINTS, 3, 3)).copy()
    rotations[:, 0] = root_rot
    for share, joint in zip(SPINE_SHARE, SPINE):
        rotations[:, joint] = _euler(body.spine * share)
    rotations[:, NECK] = _euler(body.neck)
    positions, global_rot = forward_kinematics(rotations, pelvis, offsets)

    for side in (LEFT, RIGHT):
        pole_yaw = body.foot_yaw[:, side] + OUTWARD[side] * body.knee_splay[:, side]
        pole = np.stack([np.sin(pole_yaw), np.full(T, KNEE_LIFT), np.cos(pole_yaw)], -1)
        hip, knee, knee_global = two_bone_ik(
            positions[:, HIP[side]], body.ankle[:, side], pole, root_rot,
            offsets[KNEE[side]], offsets[ANKLE[side]], bend=np.array([0.0, 0.0, -1.0]))
        rotations[:, HIP[side]], rotations[:, KNEE[side]] = hip, knee
        foot = foot_rotation(body.foot_yaw[:, side], body.foot_pitch[:, side])
        rotations[:, ANKLE[side]] = np.swapaxes(knee_global, -1, -2) @ foot

    chest_rot, chest_pos = global_rot[:, CHEST], positions[:, CHEST]
    for side in (LEFT, RIGHT):
        local = chest_pos + (chest_rot @ (s * (SHOULDER_REST[side] + body.wrist[:, side]))[..., None])[..., 0]
        reach = body.reach[:, side, None]
        target = (1.0 - reach) * local + reach * body.wrist_world[:, side]
        # Raising a hand above the shoulder lifts the collar bone too.
        height = (np.swapaxes(chest_rot, -1, -2) @ (target - chest_pos)[..., None])[:, 1, 0] / s
        shrug = SHRUG * smoothstep((height - SHOULDER_REST[side, 1] - 0.1) / 0.35)
        collar_local = rot_z(OUTWARD[side] * (shrug + body.collar[:, side]))
        collar_global = chest_rot @ collar_local
        shoulder = positions[:, COLLAR[side]] + (collar_global @ offsets[SHOULDER[side]][:, None])[..., 0]
        pole = (chest_rot @ body.elbow_pole[:, side][..., None])[..., 0]
        upper, elbow, _ = two_bone_ik(shoulder, target, pole, collar_global, offsets[ELBOW[side]],
                                      offsets[WRIST[side]], bend=np.array([0.0, 0.0, 1.0]))
        rotations[:, COLLAR[side]], rotations[:, SHOULDER[side]], rotations[:, ELBOW[side]] = (
            collar_local, upper, elbow)
    return rotations, pelvis


# ---------------------------------------------------------------- standing
def stance_pitch(toe_xz, foot_yaw, pelvis_xz, facing, scale: float, hip=None) -> np.ndarray:
    """Pitch of a planted foot. Behind the pelvis (along the heading) the heel lifts, pivoting on the toe
    joint (toe-off), at least as far as the leg needs to reach the ankle from `hip` (..., 3) when given;
    ahead, the toes lift (heel strike); near the pelvis the sole is flat."""
    toe_xz = np.asarray(toe_xz, dtype=np.float64)
    toe_forward = forward_xz(foot_yaw)
    ahead = np.sum((toe_xz - scale * TOE[2] * toe_forward - pelvis_xz) * forward_xz(facing), -1) / scale
    pitch = 2.2 * np.maximum(-ahead - 0.14, 0.0) - 1.0 * np.maximum(ahead - 0.14, 0.0)
    if hip is not None:
        # As the heel rises the ankle circles the toe joint: ankle = toe + r (-cos b forward + sin b up)
        # with b = pitch + TOE_ANGLE; solve |hip - ankle| <= reach for the least b.
        radius, reach = scale * TOE_RADIUS, 0.99 * scale * LEG_REACH
        rel = hip - _xyz(toe_xz, scale * TOE_HEIGHT)
        along, up = np.sum(rel[..., [0, 2]] * toe_forward, -1), rel[..., 1]
        k = (reach * reach - np.sum(rel * rel, -1) - radius * radius) / (2.0 * radius)
        rho = np.maximum(np.hypot(along, up), 1e-9)
        needed = np.arccos(np.clip(k / rho, -1.0, 1.0)) - np.arctan2(up, along) - TOE_ANGLE
        pitch = np.where(ahead < 0.0, np.maximum(pitch, needed), pitch)
    return np.clip(pitch, -0.3, 1.2)


def plant(body: Body, toes_xz, toe_yaw, frames=slice(None)) -> None:
    """Feet planted at flat-foot toe positions toes_xz (2, 2) with headings toe_yaw (2,) over `frames`,
    rolling onto the toes or heels as the pelvis (set it first) moves over them."""
    s = body.scale
    pelvis_xz = body.pelvis[frames][:, [0, 2]]
    facing = body.yaw[frames]
    hips = hip_positions(body)[frames]
    for side in (LEFT, RIGHT):
        pitch = stance_pitch(toes_xz[side], toe_yaw[side], pelvis_xz, facing, s, hips[:, side])
        toe = _xyz(np.broadcast_to(toes_xz[side], pelvis_xz.shape), s * TOE_HEIGHT)
        body.ankle[frames, side] = ankle_from_toe(toe, toe_yaw[side], pitch, s)
        body.foot_yaw[frames, side] = toe_yaw[side]
        body.foot_pitch[frames, side] = pitch


def stand(stance: Stance, frames: int, fps: int, traits: Traits, rng: np.random.Generator | None = None,
          glance: float = 0.35) -> Body:
    """Standing on the stance's feet; with rng, idle life: weight shifts, breathing and slow glances
    (head turns up to `glance` radians)."""
    s = traits.scale
    body = Body.blank(frames, traits)
    t = np.arange(frames) / fps
    body.yaw[:] = stance.yaw
    body.pelvis[:, [0, 2]] = stance.xz
    body.pelvis[:, 1] = standing_pelvis_height(s) - KNEE_SLACK * s
    body.spine[:, 0] = traits.posture
    if rng is not None:
        # Idle life fades in and out, so a stand joins the blocks before and after it seamlessly.
        life = window(frames, 0, frames - 1, 0.6 * fps)

        def wave(low, high, period):
            cycle = 2 * np.pi * t / rng.uniform(*period) + rng.uniform(0, 2 * np.pi)
            return life * rng.uniform(low, high) * np.sin(cycle)

        shift, sway = s * wave(0.005, 0.025, (3.0, 6.0)), s * wave(0.003, 0.01, (2.5, 5.0))
        body.pelvis[:, [0, 2]] += shift[:, None] * left_xz(stance.yaw) + sway[:, None] * forward_xz(stance.yaw)
        body.pelvis_tilt[:, 1] = -0.8 * shift / s  # the hip of the loaded leg rises
        body.spine[:, 1] = 0.5 * shift / s
        body.spine[:, 0] += wave(0.008, 0.015, (3.0, 5.0))  # breathing
        glances = np.sort(rng.uniform(0, t[-1], size=4))
        turns = np.r_[0.0, rng.uniform(-glance, glance, 4), 0.0]
        body.neck[:, 2] = life * keyframes(t, np.r_[0.0, glances, t[-1]], turns)
        body.neck[:, 0] = life * rng.uniform(-0.05, 0.1)
    plant(body, stance.toes, stance.toe_yaw)
    return body


# ---------------------------------------------------------------- gait planner
REST_DUTY = 0.64  # stance fraction of a stride at rest (0.56 at a fast walk): 0.14 of it twice on both feet
HOLD = 0.08  # a stop holds the phase within this much after a touch-down, when both feet are surely down
PLANT_AT = 0.42  # the pelvis passes over the foothold at this fraction of the stance
TURN_STEP = 0.3  # metres of "walking" per radian of turning on the spot (turning takes steps too)
MAX_TURN_PER_STEP = 0.9  # radians: turning faster takes quicker steps
MAX_SIDE_STEP = 0.3  # metres (scale 1): stepping sideways faster takes quicker steps


def sample_at(series: np.ndarray, t) -> np.ndarray:
    """series (T, ...) at fractional frames t, linear inside and linearly extrapolated outside."""
    t = np.asarray(t, dtype=np.float64)
    i0 = np.clip(np.floor(t).astype(int), 0, len(series) - 2)
    w = (t - i0).reshape(t.shape + (1,) * (series.ndim - 1))
    return series[i0] * (1.0 - w) + series[i0 + 1] * w


def _phase(step: np.ndarray, moving: np.ndarray, phase: float) -> np.ndarray:
    """Gait phase per frame (strides). Where the person stops, the phase runs on to the next moment with
    both feet down and holds there, so nobody stops with a foot in the air."""
    phi = np.empty(len(step))
    for t in range(len(step)):
        phi[t] = phase
        f = phase % 1.0
        if moving[t] or not (f < HOLD or 0.5 <= f < 0.5 + HOLD):
            phase += step[t]
    return phi


@dataclass
class _Gait:
    """Per-frame gait timing along a path: phase (strides; the left foot touches down at integers, the
    right at halves), stance share, run blend, amplitude gate and the quantities they came from."""

    path: np.ndarray
    facing: np.ndarray
    velocity: np.ndarray
    speed: np.ndarray
    sideways: np.ndarray
    drive: np.ndarray
    run: np.ndarray
    gate: np.ndarray
    steps_per_s: np.ndarray
    duty: np.ndarray
    pivot: np.ndarray
    phi: np.ndarray
    fps: int

    @classmethod
    def plan(cls, path, facing, fps: int, traits: Traits, phase: float) -> _Gait:
        s = traits.scale
        velocity = np.gradient(path, axis=0) * fps
        speed = np.linalg.norm(velocity, axis=-1)
        sideways = np.abs(np.sum(velocity * left_xz(facing), -1))
        turn_rate = np.abs(np.gradient(facing)) * fps
        drive = speed + TURN_STEP * turn_rate  # how much the feet have to step
        froude = drive / np.sqrt(s)  # relative to leg length: gait timing scales with body size
        run = smoothstep((speed / np.sqrt(s) - 1.7) / 0.3)
        walking, running = 1.3 + 0.455 * np.minimum(froude, 1.9), 2.2 + 0.2 * froude
        steps = traits.cadence / np.sqrt(s) * lerp(walking, running, run)
        steps = np.maximum.reduce([steps, turn_rate / MAX_TURN_PER_STEP, sideways / (s * MAX_SIDE_STEP)])
        return cls(
            path=path, facing=facing, velocity=velocity, speed=speed, sideways=sideways, drive=drive, run=run,
            gate=smoothstep(drive / 0.6),  # gait amplitudes fade out when standing still
            steps_per_s=steps,
            duty=lerp(REST_DUTY - 0.04 * np.minimum(froude, 1.9), np.maximum(0.46 - 0.04 * froude, 0.28), run),
            pivot=lerp(0.5, 1.0, smoothstep(turn_rate / 4.0)),  # fast turns pivot on the balls of the feet
            phi=_phase(steps / 2.0 / fps, drive > 0.08, phase), fps=fps,
        )

    def time_of(self, phase) -> np.ndarray:
        """Fractional frame at which the gait reaches `phase`, extrapolated up to 2 s beyond the clip."""
        T = len(self.phi)
        frames = np.arange(T, dtype=np.float64)
        strict = self.phi + 1e-9 * frames  # phases hold still during stops
        first, last = max(self.phi[1] - self.phi[0], 1e-4), max(self.phi[-1] - self.phi[-2], 1e-4)
        after = T - 1 + (phase - strict[-1]) / last
        t = np.where(phase < self.phi[0], (phase - self.phi[0]) / first,
                     np.where(phase > strict[-1], after, np.interp(phase, strict, frames)))
        return np.clip(t, -2.0 * self.fps, T - 1 + 2.0 * self.fps)


def _move_torso(body: Body, gait: _Gait, traits: Traits) -> None:
    """Pelvis over the stance foot (sway); walking it vaults over the planted leg, highest at mid-stance
    and lowest in double support; running it is lowest at mid-stance and highest in flight. The hip of
    the forward leg leads, the shoulders counter-rotate, the gaze stays level."""
    s, gate, run = traits.scale, gait.gate, gait.run
    mid = 2 * np.pi * (gait.phi - gait.duty / 2.0)  # 0 at the left foot's mid-stance, pi at the right's
    sway = gate * s * traits.bob * lerp(0.022, 0.008, run) * np.cos(mid)
    body.pelvis[:, [0, 2]] = gait.path + sway[:, None] * left_xz(gait.facing)
    vault = lerp(0.02 * (1.0 - np.cos(2 * mid)), 0.05 + 0.03 * np.cos(2 * mid), run)
    body.pelvis[:, 1] = standing_pelvis_height(s) - s * (KNEE_SLACK + gate * traits.bob * vault)
    body.yaw[:] = gait.facing
    stride = np.cos(2 * np.pi * gait.phi)  # +1 when the left leg is forward (left heel strike)
    pelvis_twist = -gate * lerp(0.09, 0.12, run) * stride
    chest_twist = gate * lerp(0.06, 0.14, run) * stride
    body.pelvis_tilt[:, 0] = gate * lerp(0.03, 0.1, run)
    body.pelvis_tilt[:, 1] = gate * lerp(0.05, 0.03, run) * np.cos(mid - np.pi)  # swing-side hip drops
    body.pelvis_tilt[:, 2] = pelvis_twist
    body.spine[:, 0] = traits.posture + gate * lerp(0.02, 0.12, run)
    body.spine[:, 2] = chest_twist - pelvis_twist
    body.neck[:, 0] = -0.6 * (body.spine[:, 0] - traits.posture + body.pelvis_tilt[:, 0])
    body.neck[:, 2] = -0.8 * chest_twist


def _step_foot(body: Body, gait: _Gait, traits: Traits, side: int, start: Stance | None) -> None:
    """One foot's footholds and swings. Foothold k is where the pelvis is PLANT_AT through stance k, half
    the step width to the side; planted, the foot rolls (stance_pitch) but its toe joint stays put."""
    s, run = traits.scale, gait.run
    offset = 0.5 * side
    k_frame = np.floor(gait.phi - offset).astype(int)
    u = gait.phi - offset - k_frame  # 0..1 through this foot's stride: stance, then swing
    ks = np.arange(k_frame.min() - 1, k_frame.max() + 3)
    # Stance share fixed per step (so stance and swing stay continuous), the one at lift-off time: a
    # runner speeding up pushes off sooner.
    step_duty = sample_at(gait.duty, gait.time_of(ks + offset + 0.25))
    for _ in range(2):
        step_duty = sample_at(gait.duty, gait.time_of(ks + offset + step_duty))
    t_mid = gait.time_of(ks + offset + PLANT_AT * step_duty)
    ref = sample_at(gait.facing, t_mid)
    # Moving sideways the feet step apart and close up again: widening the stance by the sideways travel
    # of one step keeps the closing foot from crossing the other.
    width = (s * lerp(traits.step_width, 0.07, sample_at(run, t_mid))
             + sample_at(gait.sideways / gait.steps_per_s, t_mid))
    toes = (sample_at(gait.path, t_mid) + (0.5 * OUTWARD[side] * width)[:, None] * left_xz(ref)
            + s * TOE_AHEAD * forward_xz(ref))
    toe_yaw = ref + OUTWARD[side] * traits.toe_out
    step = k_frame - ks[0]
    stance_share = step_duty[step]
    if start is not None and u[0] < stance_share[0]:
        toes[step[0]], toe_yaw[step[0]], ref[step[0]] = start.toes[side], start.toe_yaw[side], gait.facing[0]
    hips = hip_positions(body)[:, side]

    def planted(step, t):
        face = sample_at(gait.facing, t)
        yaw = toe_yaw[step] + sample_at(gait.pivot, t) * (face - ref[step])
        pitch = stance_pitch(toes[step], yaw, sample_at(gait.path, t), face, s, sample_at(hips, t))
        return ankle_from_toe(_xyz(toes[step], s * TOE_HEIGHT), yaw, pitch, s), yaw, pitch

    ankle, yaw, pitch = planted(step, np.arange(len(u), dtype=np.float64))
    a0, y0, p0 = planted(step, gait.time_of(k_frame + offset + stance_share))  # lift-off
    a1, y1, p1 = planted(step + 1, gait.time_of(k_frame + 1.0 + offset))  # touch-down
    sw = np.clip((u - stance_share) / (1.0 - stance_share), 0.0, 1.0)
    ease = smoothstep(sw)
    travel = (sw - lerp(0.05, 0.03, run)) / lerp(0.9, 0.94, run)  # lift, travel, set down
    across = lerp(0.5 * (min_jerk(travel) + smoothstep(travel)), smoothstep(travel), run)
    height = s * traits.lift * lerp(0.035 + 0.015 * np.minimum(gait.drive, 1.7), 0.26, run)
    arc = np.sin(np.pi * sw ** lerp(1.0, 0.7, run))  # running kicks the heel up early
    swing = a0 + (a1 - a0) * across[:, None]
    swing[:, 1] = lerp(a0[:, 1], a1[:, 1], ease) + height * arc
    swing_pitch = lerp(p0, p1, ease)
    # The toes clear the floor by a few centimetres however short and low the step.
    toe = swing[:, 1] + s * (TOE[1] * np.cos(swing_pitch) - TOE[2] * np.sin(swing_pitch))
    swing[:, 1] += np.maximum(s * (TOE_HEIGHT + 0.08 * np.sin(np.pi * sw)) - toe, 0.0)
    in_swing = u >= stance_share
    body.ankle[:, side] = np.where(in_swing[:, None], swing, ankle)
    body.foot_yaw[:, side] = np.where(in_swing, lerp(y0, y1, ease), yaw)
    body.foot_pitch[:, side] = np.where(in_swing, swing_pitch, pitch)


def _swing_arms(body: Body, gait: _Gait, traits: Traits) -> None:
    """Arms swing opposite to the legs (the left arm leads with the right leg), bent more when running,
    less when side-stepping or turning on the spot."""
    gate, run = gait.gate, gait.run
    heading_share = np.abs(np.sum(gait.velocity * forward_xz(gait.facing), -1)) / np.maximum(gait.speed, 1e-6)
    heading_share = np.where(gait.speed > 0.05, heading_share, 1.0)
    amplitude = gate * traits.arm_swing * lerp(0.12 + 0.22 * np.clip(gait.drive / 1.5, 0, 1), 0.65, run)
    amplitude *= lerp(0.3, 1.0, heading_share * smoothstep(gait.speed / 0.6))
    swing_phase = 2 * np.pi * (gait.phi - 0.5 - 0.04)
    for side in (LEFT, RIGHT):
        flex = amplitude * np.cos(swing_phase + np.pi * side) + gate * run * 0.3 + 0.05
        elbow = traits.elbow + gate * (0.25 * np.maximum(flex, 0.0) + run * 1.2)
        abduct = traits.arm_abduct + 0.08 * run
        body.wrist[:, side], body.elbow_pole[:, side] = arm_pose(side, flex, abduct, elbow)


def locomote(path_xz, facing, fps: int, traits: Traits, start: Stance | None = None,
             phase: float = 0.0) -> Body:
    """Walking, jogging or running along any pelvis path (straight, backward, sideways, curved, stepping
    on the spot while turning, stopping and starting), the gait chosen by the local speed: cadence and
    stance share follow the speed (walks keep a foot down, runs have a flight phase); where the path
    stops the feet come to rest side by side.

    path_xz (T, 2): pelvis ground track; facing (T,): heading per frame (need not follow the path).
    start: stance whose feet are planted at frame 0 (a start from standing: give a phase less than HOLD
    after a touch-down, e.g. 0.02 (the right foot steps first) or 0.52 (the left foot first)); None:
    already in stride, the first footholds are extrapolated. phase: gait phase at frame 0 (strides; the
    left foot touches down at integers, the right at halves).
    """
    path = np.asarray(path_xz, dtype=np.float64)
    gait = _Gait.plan(path, np.unwrap(np.asarray(facing, dtype=np.float64)), fps, traits, phase)
    body = Body.blank(len(path), traits)
    _move_torso(body, gait, traits)
    for side in (LEFT, RIGHT):
        _step_foot(body, gait, traits, side, start)
    _swing_arms(body, gait, traits)
    return body
