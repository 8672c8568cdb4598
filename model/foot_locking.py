"""Foot locking: the model's own foot-contact channels plant the feet of a fitted skeleton (numpy only;
model/inference.py runs it on every person after the skeleton fit, before the targets are reached).

A diffusion model's feet slide a little while they should stand, and the contact channels it predicts
flicker at the edges of a step. After footskate cleanup (Kovar, Schreiner and Gleicher, 2002):
  1. stances: per leg, the frames where its ankle or foot channel says contact and the foot is not
     swinging (its ankle or toe slower than STANCE_SPEED over the floor: a channel left on through a step
     would hold the foot while the body moves on), debounced (gaps too short for a step filled, blips
     too short for one dropped), and kept where the foot is near the floor and stays within
     STANCE_SLIDE of its place;
  2. a place per stance: the foot turned and pitched as the stance's foot on average, its middle where
     the stance's ankle and toe were on average, its lowest point on the floor (planted_foot); where
     only the foot (toe) channel says contact, the heel rises as the model lifts it, the foot pivoting
     about its toe, which stays;
  3. the legs solved onto it by two-bone IK (model.kinematics.place_ankle: bone lengths are the fit's,
     the pelvis stays), the ankle's global rotation holding the foot still;
  4. the lock blended in over a few frames before a stance and out after it, so a foot comes down
     onto its place and lifts off from it without a jump; where a planted leg cannot reach its place
     the pelvis is lowered just enough (at most MAX_DROP), smoothly over the neighbouring frames; a
     place further off (a foot the model slides far while in contact) is reached as far as the leg goes.
A leg is not locked on frames where the request targets one of its joints (knee, ankle, foot): the
targets, reached after this, win there, the lock fading out around them.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

from model.features import FOOT_CLEARANCE
from model.kinematics import SkeletonFit, place_ankle, swing
from model.skeleton import (
    ANKLE_HEIGHT,
    JOINT_INDEX,
    STANDARD_OFFSETS,
    axis_angle_to_matrix,
    forward_kinematics,
    matrix_to_axis_angle,
    rot_y,
    yaw_of_direction,
)

# Per leg: the joints (hip, knee, ankle, foot) and its two contact channels in the features' FOOT_JOINTS order.
LEGS = tuple(
    (tuple(JOINT_INDEX[f"{side}_{name}"] for name in ("hip", "knee", "ankle", "foot")), channels)
    for side, channels in (("left", (0, 1)), ("right", (2, 3)))
)
CONTACT_THRESHOLD = 0.5  # the channels are {0, 1} labels the model predicts; above this is contact
MAX_GAP = 0.1  # seconds: a contact gap this short is filled (no foot lifts off and lands again in it)
MIN_STANCE = 0.15  # seconds: shorter contact is a blip, not a step
STANCE_HEIGHT = 0.1  # m: a stance whose toe joint never comes this low is no footstep (the foot stays up)
STANCE_SPEED = 2.0  # m/s: a foot moving faster over the floor is swinging, whatever its channels say
STANCE_SLIDE = 0.75  # m: a foot that strays further from its stance's place has left it (a channel left on
# while the foot moves on): holding it there would pull the leg that far
PLANT = 1.0  # seconds: a stance's place is where its foot stands over its first second
BLEND = 0.15  # seconds before and after a stance over which its lock blends in and out
REACH = 0.995  # of the leg's length: a planted ankle further from its hip lowers the pelvis
MAX_DROP = 0.05  # m: the pelvis comes down at most this far for a planted leg


def runs(mask) -> list[tuple[int, int]]:
    """(start, stop) of each run of True in a (T,) bool mask."""
    edges = np.diff(np.concatenate([[0], np.asarray(mask, dtype=np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def gaps_filled(contact, gap: int) -> np.ndarray:
    """A (T,) bool contact channel with its gaps of at most `gap` frames between two contacts filled."""
    contact = np.asarray(contact, dtype=bool).copy()
    held = runs(contact)
    for (_, stop), (start, _) in zip(held, held[1:]):
        if start - stop <= gap:
            contact[stop:start] = True
    return contact


def stances(contact, fps: float) -> list[tuple[int, int]]:
    """(start, stop) frames of the footsteps in a (T,) bool contact channel: gaps of at most MAX_GAP
    between two contacts filled, then runs shorter than MIN_STANCE dropped."""
    return [
        (start, stop)
        for start, stop in runs(gaps_filled(contact, round(MAX_GAP * fps)))
        if stop - start >= round(MIN_STANCE * fps)
    ]


def footing(joints, contacts, fps: float, leg, channels) -> np.ndarray:
    """(T,) where a leg may stand: its ankle or foot channel says contact (contacts (T, 4) bool) and the
    foot, ankle or toe, moves slower than STANCE_SPEED over the floor."""
    ankle, foot = leg[2], leg[3]
    if len(joints) < 2:  # a single frame does not move
        return contacts[:, list(channels)].any(-1)
    speed = np.linalg.norm(np.gradient(joints[:, [ankle, foot]][..., [0, 2]], axis=0), axis=-1).min(-1) * fps
    return contacts[:, list(channels)].any(-1) & (speed < STANCE_SPEED)


def leg_stances(joints, standing, fps: float, leg) -> list[tuple[int, int]]:
    """(start, stop) of a leg's stances: the debounced runs of `standing` (footing) whose toe comes near
    the floor in the stance's first PLANT seconds, each ended where the foot strays STANCE_SLIDE from
    where it stood then (what follows is a stance of its own). A stance depends only on its own frames
    and the ones before, so a clip fits frame for frame as any longer clip it begins."""
    foot, plant, shortest = leg[3], round(PLANT * fps), round(MIN_STANCE * fps)
    middle_xz = joints[:, [leg[2], foot]][..., [0, 2]].mean(1)
    found = []
    for start, stop in stances(standing, fps):
        while stop - start >= shortest:
            head = slice(start, min(stop, start + plant))
            strayed = np.flatnonzero(
                np.linalg.norm(middle_xz[start:stop] - middle_xz[head].mean(0), axis=-1) > STANCE_SLIDE
            )
            end = start + max(1, strayed[0]) if len(strayed) else stop
            if end - start >= shortest and joints[head, foot, 1].min() <= STANCE_HEIGHT:
                found.append((start, end))
            start = end
    return found


def settled_before(joints, contacts, final: int, fps: float) -> int:
    """Where the foot locking of a clip stops being final, its (T, 22, 3) joints and (T, 4) contact
    channels (bool) being final before frame `final` only: at the latest a stance may still end or join
    the changing frames across a gap; where a stance that reaches them is not PLANT seconds old yet (its
    place may move), or where frames that may still become a stance begin, at its start."""
    known = final - 1  # a foot's speed at the last known frame looks at the next
    gap, plant = round(MAX_GAP * fps), max(round(PLANT * fps), round(MIN_STANCE * fps))
    settled = known - gap - 1
    if settled <= 0:
        return 0
    for leg, channels in LEGS:
        standing = footing(joints[:known], contacts[:known], fps, leg, channels)
        found = leg_stances(joints[:known], standing, fps, leg)
        for start, stop in runs(gaps_filled(standing, gap)):
            if stop < known - gap - 1:
                continue  # ended: it changes no more
            pieces = [piece for piece in found if piece[0] >= start]
            if pieces and pieces[-1][1] == stop and stop - pieces[-1][0] >= plant:
                continue  # placed for good; only its end is to come
            settled = min(
                settled, pieces[-1][0] if pieces and pieces[-1][1] == stop else pieces[-1][1] if pieces else start
            )
    return settled


def stance_weight(start: int, stop: int, frames: int, blend: int) -> np.ndarray:
    """(frames,) weight of a stance's lock: 1 on its frames, easing to 0 over `blend` frames either side."""
    frame = np.arange(frames)
    outside = np.maximum(start - frame, frame - (stop - 1)).clip(0) / (blend + 1)
    x = np.clip(1.0 - outside, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)  # smoothstep: the foot eases into and out of its place


def planted_foot(joints, offsets, leg) -> tuple[np.ndarray, np.ndarray]:
    """(ankle position (3,), ankle global rotation (3, 3)) of a stance's foot held on the floor: joints
    (S, 22, 3) of the stance's frames. The foot (ankle to toe joint) keeps the stance's mean heading
    and pitch, without roll; its middle goes where the stance's ankle and toe were on average; its
    lowest point is on the floor: the toe joint at the standing clearance of a person of this leg's
    length, or the ankle at its standing height where the toe is raised."""
    hip, knee, ankle, foot = leg
    heading = np.mean(joints[:, foot] - joints[:, ankle], axis=0)
    yawed = rot_y(yaw_of_direction(heading) - yaw_of_direction(offsets[foot]))
    orientation = swing(yawed @ offsets[foot], heading) @ yawed  # a pitch in the foot's vertical plane
    toe = orientation @ offsets[foot]
    scale = (
        np.linalg.norm(offsets[[knee, ankle]], axis=-1).sum()
        / np.linalg.norm(STANDARD_OFFSETS[[knee, ankle]], axis=-1).sum()
    )
    middle = np.mean(joints[:, [ankle, foot]], axis=(0, 1))
    height = max(FOOT_CLEARANCE * scale - toe[1], ANKLE_HEIGHT * scale)
    return np.array([middle[0] - toe[0] / 2, height, middle[2] - toe[2] / 2]), orientation


def eased(mask, radius: int) -> np.ndarray:
    """(T,) a bool mask as 0..1 that ramps over `radius` frames either side of each change."""
    kernel = np.concatenate([np.arange(1, radius + 2), np.arange(radius, 0, -1)]).astype(np.float64)
    padded = np.pad(np.asarray(mask, dtype=np.float64), radius, mode="edge")
    return np.convolve(padded, kernel / kernel.sum(), mode="valid")


def released_weight(frames: int, targeted: list[int], blend: int) -> np.ndarray:
    """(frames,) factor on a leg's lock: 0 on the frames where one of its joints has a target, easing
    back to 1 over `blend` frames either side."""
    factor = np.ones(frames)
    for frame in targeted:
        factor = np.minimum(factor, 1.0 - stance_weight(frame, frame + 1, frames, blend))
    return factor


def smooth_drop(drop, radius: int) -> np.ndarray:
    """A (T,) pelvis drop at least `drop` everywhere and without jumps: at each frame the largest of the
    drops within `radius` frames, each eased off with its distance as a stance's lock is."""
    ease = stance_weight(radius, radius + 1, 2 * radius + 1, radius)  # 1 at the middle, 0 past the radius
    return (sliding_window_view(np.pad(drop, radius), 2 * radius + 1) * ease).max(-1)


def needed_drop(hip, ankle, length: float) -> np.ndarray:
    """(T,) how far the pelvis must come straight down for a leg of `length` from hip (T, 3) to reach
    ankle (T, 3); 0 where it reaches already, the whole height where no drop brings it within reach."""
    across = np.linalg.norm(hip[:, [0, 2]] - ankle[:, [0, 2]], axis=-1)
    return (hip[:, 1] - ankle[:, 1] - np.sqrt(np.maximum(length**2 - across**2, 0.0))).clip(0.0)


def lock_feet(fit: SkeletonFit, contacts, fps: float, targets=()) -> SkeletonFit:
    """The fit with each stance of the (T, 4) contact channels (FOOT_JOINTS order) planted, as the
    module docstring says; targets: the person's (frame, joint, ...) targets (a leg they name is left
    free on their frames)."""
    joints, global_rot = forward_kinematics(fit.rotations, fit.root, fit.offsets)
    frames, blend = len(joints), round(BLEND * fps)
    contacts = np.asarray(contacts) > CONTACT_THRESHOLD
    rotations, root = fit.rotations.copy(), fit.root.copy()
    goals, weights, drop = [], [], np.zeros(frames)
    for leg, channels in LEGS:
        hip, knee, ankle, foot = leg
        weight, place = np.zeros(frames), joints[:, ankle].copy()
        total, weighted = np.zeros(frames), np.zeros((frames, 3))  # the stances' places, by their weights
        orientation = global_rot[:, ankle].copy()
        heel_up = eased(~contacts[:, channels[0]], blend)  # the toe alone in contact: the heel rises
        for start, stop in leg_stances(joints, footing(joints, contacts, fps, leg, channels), fps, leg):
            flat_ankle, flat = planted_foot(joints[start : min(stop, start + round(PLANT * fps))], fit.offsets, leg)
            # The toe stays where the flat foot has it; the foot pivots about it as far as the heel is up.
            nearest = np.clip(np.arange(frames), start, stop - 1)
            pitch = matrix_to_axis_angle(global_rot[nearest, ankle] @ flat.T)
            turn = axis_angle_to_matrix(heel_up[nearest, None] * pitch) @ flat
            position = flat_ankle + flat @ fit.offsets[foot] - turn @ fit.offsets[foot]
            stance = stance_weight(start, stop, frames, blend)
            total += stance
            weighted += stance[:, None] * position
            nearer = stance > weight  # where two stances' blends meet, the nearer one turns the foot
            weight[nearer], orientation[nearer] = stance[nearer], turn[nearer]
        held = total > 0  # where two stances' blends meet, the foot goes from one place to the other
        place[held] = weighted[held] / total[held, None]
        weight *= released_weight(frames, [int(f) for f, j, *_ in targets if j in leg[1:]], blend)
        # The goal: the lock's place and foot, weighted against the foot where the fit has it.
        position = joints[:, ankle] + weight[:, None] * (place - joints[:, ankle])
        change = matrix_to_axis_angle(orientation @ np.swapaxes(global_rot[:, ankle], -1, -2))
        goals.append((ankle, position, axis_angle_to_matrix(weight[:, None] * change) @ global_rot[:, ankle]))
        weights.append(weight)
        length = REACH * np.linalg.norm(fit.offsets[[knee, ankle]], axis=-1).sum()
        needed = needed_drop(joints[:, hip], position, length)
        drop = np.maximum(drop, np.where(weight == 1, needed, 0.0).clip(max=MAX_DROP))
    drop = smooth_drop(drop, blend)
    locked = np.flatnonzero((np.max(weights, axis=0) > 0) | (drop > 0))
    root[locked, 1] -= drop[locked]
    poses = rotations[locked]
    for ankle, position, orientation in goals:
        place_ankle(poses, root[locked], fit.offsets, ankle, position[locked], orientation[locked])
    rotations[locked] = poses
    return SkeletonFit(offsets=fit.offsets, rotations=rotations, root=root)
