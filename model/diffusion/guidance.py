"""Guidance on the x0 prediction: classifier-free guidance, and explicit spatial guidance (joint targets,
separation from other persons) with analytic gradients on the position features (numpy only).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np

from model.features import MODEL_FPS, POSITIONS, foot_contacts
from model.heights import standing_height
from model.skeleton import BONES, FOOT_JOINTS, JOINT_INDEX, NUM_JOINTS, PARENTS, body_axes, heading, rot_y

DEFAULT_GUIDANCE_SCALE = 3.5


def classifier_free_guidance(x0_cond, x0_uncond, scale: float = DEFAULT_GUIDANCE_SCALE):
    """s * cond + (1 - s) * uncond: s = 1 is the conditional prediction, s > 1 extrapolates away from
    the unconditional one."""
    return scale * x0_cond + (1.0 - scale) * x0_uncond


# ---------------------------------------------------------------------------------------------------
# Explicit spatial guidance. Samples live in normalised feature space z = (x - mean) / std and the joint
# positions are x[..., 0:66] = z * std + mean, so a loss on positions has the z-gradient std * dL/dp on
# the position dims and zero elsewhere: no autograd, no network in the loop. The losses below return
# dL/dp in metres; the guidance descends in metres (see SpatialGuidance).


def joint_positions(z: np.ndarray, mean: np.ndarray, std: np.ndarray) -> np.ndarray:
    """(..., T, 22, 3) joint positions in metres from normalised features (..., T, 262)."""
    return (z[..., POSITIONS] * std[POSITIONS] + mean[POSITIONS]).reshape(z.shape[:-1] + (NUM_JOINTS, 3))


def nearest_within(points: np.ndarray, centres: np.ndarray, radius: float) -> np.ndarray:
    """(..., 3) the point of each ball of `radius` around `centres` nearest `points` (the point itself
    where it lies inside)."""
    offset = points - centres
    distance = np.linalg.norm(offset, axis=-1, keepdims=True)
    return centres + offset * (np.minimum(distance, radius) / np.maximum(distance, 1e-12))


@dataclass(frozen=True)
class Controlled:
    """A target mask's controlled (sample, frame, joint) entries and their targets, found once: guidance
    evaluates its losses on the same entries at every iteration of every step, and a mask is sparse."""

    b: np.ndarray
    t: np.ndarray
    j: np.ndarray
    points: np.ndarray  # (N, 3) metres, the targets of the entries

    @classmethod
    def of(cls, targets, mask) -> Controlled:
        """targets (B, T, 22, 3) metres; mask (B, T, 22) bool."""
        b, t, j = np.nonzero(mask)
        return cls(b, t, j, targets[b, t, j])

    def where(self, keep) -> Controlled:
        return Controlled(self.b[keep], self.t[keep], self.j[keep], self.points[keep])

    def placed_on_body(self, positions, radius: float = 0.0) -> Controlled:
        """The entries with their points read as places in the person's own body frame (body_axes: left,
        up, forward) from their pelvis, placed on `positions` (B, T, 22, 3) metres: where the body is now,
        so that a descent moves the joint to its place on the body and not the body. Each target is the
        point nearest the joint within `radius` of its place (nearest_within): a joint that is that near
        already is left as it is."""
        b, t = self.b, self.t
        frames = positions[b, t]  # (N, 22, 3)
        placed = frames[:, JOINT_INDEX["pelvis"]] + np.einsum("ni,nij->nj", self.points, body_axes(frames))
        return Controlled(b, t, self.j, nearest_within(positions[b, t, self.j], placed, radius))

    def target_loss_and_grad(self, positions, delta: float = 0.0):
        """OmniControl's loss, sum over the controlled entries of ||p - target||_2 (a norm, not squared:
        every controlled joint is pulled with the same strength however far it is), per sample.

        delta > 0 makes it a Huber loss: within delta of its target a joint's loss is d^2 / (2 delta) and
        its gradient (p - target) / delta, so a descent step of delta lands it on the target instead of
        oscillating one step around it.
        positions (B, T, 22, 3) metres. Returns loss (B,), dL/dp.
        """
        b, t, j = self.b, self.t, self.j
        diff = positions[b, t, j] - self.points
        dist = np.linalg.norm(diff, axis=-1)
        unit = diff / np.maximum(dist, 1e-9)[:, None]  # subgradient 0 on a joint that sits on its target
        if delta <= 0:
            loss, slope = dist, unit
        else:
            near = dist < delta
            loss = np.where(near, dist**2 / (2 * delta), dist - delta / 2)
            slope = np.where(near[:, None], diff / delta, unit)
        grad = np.zeros(positions.shape, np.result_type(positions, self.points))
        grad[b, t, j] = slope
        return np.bincount(b, loss, minlength=len(positions)), grad


MAX_TURN = np.pi / 2  # radians a planned heading's targets turn a body at most, at one evaluation
TRAVEL_WINDOW = 10  # frames over which a path's direction is read
TRAVEL_SPEED = 0.4  # m/s: a pelvis slower than this is not travelling anywhere
FORWARD = np.pi / 4  # radians: a path this near the facing where it starts goes forward


@dataclass(frozen=True)
class Facing:
    """Planned headings: at each planned (sample, frame), how far the body should have turned since a base
    frame (radians about +Y, positive to the left), give or take `tolerance`.

    A heading is not a joint's position, so each evaluation places targets for it: every joint of a
    planned frame but the pelvis, where the body would be turned about its pelvis by what its heading
    lacks beyond the tolerance, and the pelvis where the path leads if each of its steps turns with the
    body (a walk that turns bends its path instead of walking on sideways). A descent toward them turns
    the body and leaves its pose as the model made it; a frame turned within the tolerance gets targets
    where its joints are. A frame that lacks more than MAX_TURN is turned MAX_TURN at a time: a target is
    a place, and a turn of half a circle or more would name the same places as a shorter one the other way
    (a spin the wrong way round could not be unwound)."""

    b: np.ndarray
    t: np.ndarray
    turns: np.ndarray  # (N,) radians
    bases: np.ndarray  # (N,) the frame each turn counts from
    tolerance: float = 0.0
    fps: float = MODEL_FPS

    @classmethod
    def of(cls, turns, mask, bases, tolerance: float = 0.0, fps: float = MODEL_FPS) -> Facing:
        """turns (B, T) radians; mask (B, T) bool; bases (B, T) frames."""
        b, t = np.nonzero(mask)
        return cls(b, t, turns[b, t], bases[b, t], tolerance, fps)

    @cached_property
    def mask(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The entries' joints as Controlled's (sample, frame, joint) triples, (N * 22,) each (found once:
        every evaluation places targets on the same entries)."""
        joints = np.arange(NUM_JOINTS)
        return np.repeat(self.b, len(joints)), np.repeat(self.t, len(joints)), np.tile(joints, len(self.b))

    def placed(self, positions, step: float = 0.0) -> Controlled:
        """The planned frames' joints as targets on positions (B, T, 22, 3) metres, turned to the plan.

        step > 0: each frame turns at most as far as moves its joint furthest from the pelvis by `step`
        metres, so that every joint lies within a step of its target and a descent step of the Huber loss
        (Controlled.target_loss_and_grad's delta = step) lands all of them on it: the frame turns as a
        rigid body. Without it a hand a metre out lags behind the hips, and the limbs stretch."""
        yaw = heading(positions)  # (B, T), unwrapped along the frames: a spin's plan counts past half a turn
        lack = yaw[self.b, self.bases] + self.turns - yaw[self.b, self.t]
        frames = positions[self.b, self.t]  # (N, 22, 3)
        pelvis = frames[:, :1]
        most = np.full(len(lack), MAX_TURN)
        if step > 0:
            radius = np.linalg.norm((frames - pelvis)[..., ::2], axis=-1).max(axis=1)
            most = np.minimum(most, step / np.maximum(radius, 1e-6))
        lack = np.sign(lack) * np.minimum(np.maximum(np.abs(lack) - self.tolerance, 0.0), most)
        turned = pelvis + np.einsum("nij,nkj->nki", rot_y(lack), frames - pelvis)
        turned[:, 0] = self.bent_path(positions, yaw)
        b, t, j = self.mask
        return Controlled(b, t, j, turned.reshape(-1, 3))

    def bent_path(self, positions, yaw) -> np.ndarray:
        """(N, 3) the entries' pelvises on positions (B, T, 22, 3), facing `yaw` (B, T) (heading), where the
        path leads if it goes the way the body faces: each step (xz, frame to frame) between the first and
        the last entry turned from the path's direction (over TRAVEL_WINDOW frames) to the facing. Steps
        slower than TRAVEL_SPEED are left as they are (standing, a turn on the spot, has no direction to
        keep), and so is a path that starts off more than FORWARD from the facing (a walk backwards or
        sideways)."""
        targets = positions[self.b, self.t, 0].copy()
        for sample in np.unique(self.b):
            entries = self.b == sample
            frames = self.t[entries]  # increasing: np.nonzero's order
            path = positions[sample, :, 0, ::2]  # (T, 2) x, z
            last = len(path) - 1
            ahead, behind = (
                np.minimum(np.arange(len(path)) + TRAVEL_WINDOW // 2, last),
                np.maximum(np.arange(len(path)) - TRAVEL_WINDOW // 2, 0),
            )
            travel = path[ahead] - path[behind]
            moving = np.linalg.norm(travel, axis=-1) > TRAVEL_SPEED * (ahead - behind) / self.fps
            moving[: frames[0]] = moving[frames[-1] :] = False
            if not moving.any():
                continue
            direction = np.arctan2(travel[:, 0], travel[:, 1])
            turn = (yaw[sample] - direction + np.pi) % (2 * np.pi) - np.pi  # to the facing, the short way
            start = int(np.argmax(moving))  # where the person starts to travel
            if abs(turn[start]) > FORWARD:
                continue  # a walk backwards or sideways: its way relative to the facing is not the facing's
            turn = np.where(moving, turn, 0.0)[:-1]
            steps = np.diff(path, axis=0)
            cos, sin = np.cos(turn), np.sin(turn)
            turned = np.stack([cos * steps[:, 0] + sin * steps[:, 1], cos * steps[:, 1] - sin * steps[:, 0]], -1)
            bent = path[0] + np.concatenate([np.zeros((1, 2)), np.cumsum(turned, axis=0)])
            targets[entries, 0], targets[entries, 2] = bent[frames, 0], bent[frames, 1]
        return targets


LEGS_BELOW_HIPS = tuple(
    JOINT_INDEX[f"{side}_{part}"] for side in ("left", "right") for part in ("knee", "ankle", "foot")
)


@dataclass(frozen=True)
class Heights:
    """Planned pelvis heights: at each planned (sample, frame), the pelvis at most `shares` of the person's
    standing pelvis height (model.heights.standing_height) up.

    Each evaluation places targets for them: every joint of a planned frame above the knees, where the body
    would be if lowered by what its pelvis stands too high. The legs below the hips get
    none, so the model folds them under the lowered body (a sit, a kneel, a crouch) as it re-denoises. A
    plan lowers only where it is low (under `low_share`): a body lower than planned (a squat's bottom, which
    a plan's medians round off) stays as low, and where the plan stands a body may rise (a jump's flight).
    It raises only where it stands again after its last low frame (getting up at the end), a body more than
    `rise_slack` below it: the model would sit on."""

    b: np.ndarray
    t: np.ndarray
    shares: np.ndarray  # (N,) share of standing
    rising: np.ndarray  # (N,) bool: standing again after the plan's last low frame (a get-up's end)
    low_share: float = 1.0
    rise_slack: float = 0.0

    @classmethod
    def of(cls, shares, mask, low_share: float = 1.0, rise_slack: float = 0.0) -> Heights:
        """shares (B, T); mask (B, T) bool."""
        b, t = np.nonzero(mask)
        low = mask & (shares < low_share)
        frames = low.shape[1]
        last_low = np.where(low.any(axis=1), frames - 1 - np.argmax(low[:, ::-1], axis=1), frames)
        rising = (t > last_low[b]) & (shares[b, t] >= low_share)
        return cls(b, t, shares[b, t], rising, low_share, rise_slack)

    @cached_property
    def upper(self) -> np.ndarray:
        """The joints a planned height moves: all above the knees."""
        return np.array([j for j in range(NUM_JOINTS) if j not in LEGS_BELOW_HIPS])

    @cached_property
    def mask(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The entries' upper joints as Controlled's (sample, frame, joint) triples (found once)."""
        joints = self.upper
        return np.repeat(self.b, len(joints)), np.repeat(self.t, len(joints)), np.tile(joints, len(self.b))

    def drops(self, positions, step: float = 0.0) -> np.ndarray:
        """(N,) metres each planned frame's body is to come down (negative: up) on positions (B, T, 22, 3)
        metres, at most `step` either way (every joint then lies within a Huber step of its target, and the
        body moves as one)."""
        standing = np.array([standing_height(p) for p in positions])[self.b]
        share = positions[self.b, self.t, 0, 1] / standing
        drop = np.maximum(share - self.shares, 0.0) * (self.shares < self.low_share)
        drop -= np.maximum(self.shares - self.rise_slack - share, 0.0) * self.rising  # negative: a rise
        return np.clip(drop * standing, -step, step) if step > 0 else drop * standing

    def placed(self, positions, step: float = 0.0, turned: Controlled | None = None) -> Controlled:
        """The planned frames' upper joints as targets on positions (B, T, 22, 3) metres, lowered toward the
        plan (drops). `turned`: the targets of planned headings (Facing.placed) on some of the same frames,
        which come down with the body there, so that a frame planned to turn and to sit does both."""
        drop = self.drops(positions, step)
        frames = positions[self.b, self.t][:, self.upper].copy()  # (N, U, 3)
        frames[..., 1] -= drop[:, None]
        b, t, j = self.mask
        lowered = Controlled(b, t, j, frames.reshape(-1, 3))
        if turned is None:
            return lowered
        by_frame = np.zeros(positions.shape[:2])
        by_frame[self.b, self.t] = drop
        points = turned.points.copy()
        points[:, 1] -= by_frame[turned.b, turned.t] * np.isin(turned.j, self.upper)
        on_turned = np.zeros(positions.shape[:2], bool)
        on_turned[turned.b, turned.t] = True
        rest = lowered.where(~on_turned[b, t])
        kept = (turned.b, turned.t, turned.j, points), (rest.b, rest.t, rest.j, rest.points)
        return Controlled(*(np.concatenate(pair) for pair in zip(*kept)))


def separation_loss_and_grad(positions, other_roots_xz, radius, frame_mask=None):
    """Hinge sum over frames and other persons of (radius - d), d the pelvis xz distance, where d < radius.

    other_roots_xz (B, P, T, 2): pelvis xz trajectories of the P persons already generated (metres);
    frame_mask (B, T): this person's valid frames. Returns loss (B,), dL/dp (nonzero on pelvis x, z only).
    """
    offset = positions[:, None, :, 0, [0, 2]] - other_roots_xz  # (B, P, T, 2)
    dist = np.linalg.norm(offset, axis=-1)
    close = dist < radius
    if frame_mask is not None:
        close &= frame_mask[:, None, :]
    loss = np.where(close, radius - dist, 0.0).sum(axis=(1, 2))
    grad = np.zeros_like(positions)
    grad[..., 0, [0, 2]] = -(close[..., None] * offset / np.maximum(dist, 1e-9)[..., None]).sum(axis=1)
    return loss, grad


def distance_band_loss_and_grad(positions, band_roots_xz, low, high, delta: float = 0.0):
    """Hinge sum over frames and other persons of how far the pelvis xz distance d lies outside [low, high]:
    (low - d) where closer, (d - high) where further (InterControl's joint-distance constraints, on the
    pelvises: the distance two persons keep during a contact).

    band_roots_xz (B, Q, T, 2): the other persons' pelvis xz (metres); low, high (B, Q, T): the band per
    frame (0 and inf where free). delta > 0: within delta outside the band the gradient shrinks in
    proportion (as Controlled.target_loss_and_grad's Huber loss), so a descent step of delta lands on the band's
    edge instead of jumping across the band. Returns loss (B,), dL/dp (nonzero on pelvis x, z only).
    """
    offset = positions[:, None, :, 0, [0, 2]] - band_roots_xz  # (B, Q, T, 2)
    dist = np.linalg.norm(offset, axis=-1)
    outside = np.maximum(low - dist, 0.0) + np.maximum(dist - high, 0.0)
    loss = outside.sum(axis=(1, 2))
    strength = np.minimum(outside / delta, 1.0) if delta > 0 else (outside > 0).astype(float)
    sign = np.where(dist > high, strength, -strength)  # in along the offset when far, out when close
    grad = np.zeros_like(positions)
    grad[..., 0, [0, 2]] = (sign[..., None] * offset / np.maximum(dist, 1e-9)[..., None]).sum(axis=1)
    return loss, grad


@lru_cache
def reach_chains(joints_turned: int) -> tuple[np.ndarray, np.ndarray]:
    """Per joint j, the base of the chain that can bring it to a target by turning its `joints_turned`
    nearest non-root ancestors (the root itself when it has fewer), and (22, 21) 0/1 of the bones
    (BONES order: bone i ends at joint i + 1) between that base and j. Cached: read-only arrays."""
    bases, bones = np.zeros(NUM_JOINTS, dtype=int), np.zeros((NUM_JOINTS, NUM_JOINTS - 1))
    for joint in range(1, NUM_JOINTS):
        link = joint
        for _ in range(joints_turned):
            bones[joint, link - 1] = 1.0
            link = PARENTS[link]
            if link == 0:
                break
        bases[joint] = link
    bases.setflags(write=False)
    bones.setflags(write=False)
    return bases, bones


@dataclass(frozen=True)
class Reach:
    """A hinge sum over controlled entries, the pelvis aside, of (d - reach): d the distance from the
    joint's chain base (reach_chains) to the target, reach the length of the chain's bones (this
    person's, measured on the positions) less `margin`, so that the limb ends a little bent rather than
    locked straight. Where a target is out of the limb's reach the body has to move.

    Holds what does not change between evaluations: the entries, each one's chain base and the bones of
    their chains.
    """

    entries: Controlled
    bases: np.ndarray  # (N,) each entry's chain base
    parents: np.ndarray  # (bones,) the chains' bones, from parent joint
    children: np.ndarray  # to child joint
    chain_bones: np.ndarray  # (bones, 22) 0/1: the bones on each joint's chain
    margin: float

    @classmethod
    def of(cls, controlled: Controlled, joints_turned: int = 2, margin: float = 0.0) -> Reach:
        bases, bones = reach_chains(joints_turned)
        entries = controlled.where(controlled.j != 0)
        chained = bones[np.unique(entries.j)].any(axis=0)  # the bones of the controlled joints' chains
        parents, children = np.array(BONES)[chained].T
        return cls(entries, bases[entries.j], parents, children, bones[:, chained].T, margin)

    def loss_and_grad(self, positions):
        """Loss (B,), dL/dp (nonzero on pelvis x, z only: the body as a whole steps toward what it reaches
        for, carry_body moving the base with it; it does not levitate)."""
        b, t, j = self.entries.b, self.entries.t, self.entries.j
        lengths = np.linalg.norm(positions[:, :, self.children] - positions[:, :, self.parents], axis=-1)
        reach = np.median(lengths, axis=1) @ self.chain_bones - self.margin  # (B, 22)
        offset = self.entries.points - positions[b, t, self.bases]  # (N, 3) from each controlled joint's base
        dist = np.linalg.norm(offset, axis=-1)
        excess = dist - reach[b, j]
        out = excess > 0
        grad = np.zeros_like(positions)
        pull = offset[out, ::2] / np.maximum(dist[out], 1e-9)[:, None]
        np.add.at(grad[..., 0, ::2], (b[out], t[out]), -pull)  # pelvis x, z
        return np.bincount(b[out], excess[out], minlength=len(positions)), grad


def smooth_in_time(move, active, sigma: float, constant: float = 0.0, ridge: float = 1e-2):
    """The smooth per-joint trajectory change that makes the given moves at the active frames.

    move (B, T, J, C), active (B, T, J) bool. Per sample and joint, the mean of a Gaussian process over
    frames with kernel exp(-(dt / sigma)^2 / 2) + constant conditioned on the moves at its active
    frames (ridge: relative noise, keeps nearly coincident frames well-posed): near an active frame
    the joint moves with it, far from all it moves by `constant`'s share of them (0: not at all, 1: a
    shift of the whole clip). On the active frames it is K (K + ridge)^-1 of the move, a contraction,
    so gradient steps through it still descend.
    """
    return smoothed(move, smoothing_maps(active, sigma, constant, ridge))


def smoothing_maps(active, sigma: float, constant: float = 0.0, ridge: float = 1e-2) -> list[tuple]:
    """smooth_in_time's maps for one active set, (sample, joint, active frames, gaussian_process_mean)
    per sample and joint active anywhere: guidance conditions on the same frames over its iterations."""
    frames = active.shape[1]
    maps = []
    for b, j in zip(*np.nonzero(active.any(axis=1))):
        on = np.flatnonzero(active[b, :, j])
        maps.append((b, j, on, gaussian_process_mean(frames, tuple(on), sigma, constant, ridge)))
    return maps


def smoothed(move, maps: list[tuple]):
    """smooth_in_time of `move` under the maps of its active set (smoothing_maps)."""
    smooth = np.zeros_like(move)
    for b, j, on, mean in maps:
        smooth[b, :, j] = mean @ move[b, on, j]
    return smooth


@lru_cache(maxsize=64)
def gaussian_process_mean(frames: int, on: tuple[int, ...], sigma: float, constant: float, ridge: float):
    """smooth_in_time's (frames, len(on)) map from the moves at the active frames `on` to the trajectory
    change, kernel[:, on] (kernel[on, on] + ridge)^-1. Cached (read-only): guidance conditions on the
    same frames over its iterations and steps."""
    frame = np.arange(frames)
    kernel = np.exp(-0.5 * ((frame[:, None] - frame[None]) / sigma) ** 2) + constant
    conditioned = kernel[np.ix_(on, on)] + ridge * (1 + constant) * np.eye(len(on))
    mean = np.linalg.solve(conditioned, kernel[on, :]).T  # the kernel is symmetric
    mean.setflags(write=False)
    return mean


class PlantedFeet:
    """The FOOT_JOINTS' planted stretches of some positions (runs of contact frames by
    model.features.foot_contacts), found once: a correction may shift a planted foot, never slide it."""

    def __init__(self, positions, fps: float):
        contact = np.stack([foot_contacts(p, fps) > 0 for p in positions]).transpose(0, 2, 1)  # (B, 4, T)
        before = np.zeros_like(contact)
        before[..., 1:] = contact[..., :-1]
        starts = contact & ~before
        # (B, T, 4): each stretch its own positive number, 0 where not in contact
        self.labels = (np.cumsum(starts.ravel()).reshape(contact.shape) * contact).transpose(0, 2, 1)
        self.flat = self.labels.ravel()
        self.counts = np.maximum(np.bincount(self.flat), 1)
        self.planted = (self.flat > 0)[:, None]

    def hold(self, move) -> np.ndarray:
        """move (B, T, 22, 3) with each planted stretch's foot joint moving by its mean xz move over the
        stretch."""
        feet = move[:, :, FOOT_JOINTS, ::2]  # (B, T, 4, 2): x, z
        means = np.stack([np.bincount(self.flat, weights=feet[..., k].ravel()) / self.counts for k in range(2)], -1)
        held = np.where(self.planted, means[self.flat], feet.reshape(-1, 2)).reshape(feet.shape)
        out = move.copy()
        out[:, :, FOOT_JOINTS, ::2] = held
        return out


@dataclass
class SpatialGuidance:
    """Gradient steps on the predicted x0 toward joint targets, places on the person's own body and planned
    headings, away from other persons' roots and within distance bands of them.

    Called on the (classifier-free guided) x0 after every model call; `sample` then takes the DDIM step
    with the model's own noise estimate, so the correction enters x_{t-k} as signal and the network
    re-denoises around it: early corrections shape the whole motion, the last lands on the returned x0.
    (Recomputing the noise from the corrected x0 instead cancels most of the correction at high noise.)

    Descent is in metres, not in normalised units, so a step means the same whatever the corpus
    statistics: each iteration moves a controlled joint by step = scale * max(sigma^2, min_variance)
    metres along its unit gradient, sigma^2 the solver's posterior variance (OmniControl's schedule:
    long strides at high noise, a floor that keeps the last steps effective). The target loss is a
    Huber loss with delta = step, so a joint within one step of its target lands on it.

    carry_body: a pelvis xz correction translates every joint of its frame (the body moves as a whole,
    instead of the pelvis being torn out of the skeleton); other joints move alone.
    """

    mean: np.ndarray
    std: np.ndarray
    targets: np.ndarray | None = None  # (B, T, 22, 3) metres
    mask: np.ndarray | None = None  # (B, T, 22) bool
    other_roots_xz: np.ndarray | None = None  # (B, P, T, 2) metres
    frame_mask: np.ndarray | None = None  # (B, T) bool, valid frames of the person being generated
    band_roots_xz: np.ndarray | None = None  # (B, Q, T, 2) metres: pelvises this one keeps a distance band to
    band_low: np.ndarray | None = None  # (B, Q, T) metres, 0 where free
    band_high: np.ndarray | None = None  # (B, Q, T) metres, inf where free
    # Targets in the person's own body frame (Controlled.placed_on_body): a joint held at a place relative
    # to their pelvis and facing, wherever the body goes.
    body_points: np.ndarray | None = None  # (B, T, 22, 3) metres: left, up, forward of the pelvis
    body_mask: np.ndarray | None = None  # (B, T, 22) bool
    body_radius: float = 0.0  # metres: a joint this near its place on the body is left where it is
    # Planned headings (Facing): how far the body has turned since its base frame at the masked frames.
    turns: np.ndarray | None = None  # (B, T) radians, positive to the left
    turn_mask: np.ndarray | None = None  # (B, T) bool
    turn_bases: np.ndarray | None = None  # (B, T) the frame each planned heading counts from
    turn_tolerance: float = 0.0  # radians either side of a planned heading that leave the body as it is
    # Planned pelvis heights (Heights): the pelvis's share of standing at the masked frames.
    heights: np.ndarray | None = None  # (B, T) share of standing
    height_mask: np.ndarray | None = None  # (B, T) bool
    low_share: float = 1.0  # a planned height under this lowers a body above it; over it, nothing is lowered
    rise_slack: float = 0.0  # share of standing below a get-up's end (Heights.rising) that raises the body
    radius: float = 0.3  # metres; the evaluation counts roots closer than 0.3 m as a collision
    separation_weight: float = 1.0
    scale: float = 2.0
    iterations: int = 10
    min_variance: float = 0.01
    carry_body: bool = True
    final_iterations: int = 300
    tolerance: float = 1e-4
    body_seconds: float = 0.8
    body_constant: float = 1.0
    limb_seconds: float = 0.3
    # A target beyond what turning this many joints reaches moves the body (0: never). 2 is a limb's two
    # bones (a wrist's elbow and shoulder): within that reach the skeleton fit's IK, which may also turn a
    # third joint (model.kinematics.IK_CHAIN), lands the joint exactly.
    reach_joints: int = 2
    reach_margin: float = 0.03  # metres short of the chain's full length
    keep_planted: bool = True
    fps: float = MODEL_FPS

    def __post_init__(self):
        # What every evaluation reads and no iteration changes: the controlled entries and their chains,
        # the limbs' smoothing maps, and the frames that condition the body's move whatever it is.
        self.controlled = self.reach = self.on_body = self.facing = self.lowering = None
        self.limb_maps = None
        self.body_conditioned = None
        if self.targets is not None:
            self.controlled = Controlled.of(self.targets, self.mask)
            if self.reach_joints:
                self.reach = Reach.of(self.controlled, self.reach_joints, self.reach_margin)
            self.body_conditioned = self.mask[..., :1]  # a pelvis on its target keeps it: a move of 0 there
        if self.body_points is not None:
            self.on_body = Controlled.of(self.body_points, self.body_mask)
        masks = [m for m in (self.mask, self.body_mask) if m is not None]
        if self.turns is not None:
            self.facing = Facing.of(self.turns, self.turn_mask, self.turn_bases, self.turn_tolerance, self.fps)
            turned = np.zeros(self.turn_mask.shape + (NUM_JOINTS,), bool)
            turned[self.facing.mask] = True
            masks.append(turned)
            # the path bends at the planned frames and nowhere else: a move of 0 where it already leads there
            planned = self.turn_mask[..., None]
            self.body_conditioned = planned if self.body_conditioned is None else self.body_conditioned | planned
        if self.heights is not None:
            self.lowering = Heights.of(self.heights, self.height_mask, self.low_share, self.rise_slack)
            lowered = np.zeros(self.height_mask.shape + (NUM_JOINTS,), bool)
            lowered[self.lowering.mask] = True
            masks.append(lowered)
        if masks and self.limb_seconds > 0:
            self.limb_maps = smoothing_maps(np.logical_or.reduce(masks), self.limb_seconds * self.fps)
        if self.band_roots_xz is not None:
            # Every banded frame conditions the body's move, a move of 0 where the distance is in its band:
            # which frames those are then never flips with a rounding-level change of the x0 (the move's
            # support would, and the smooth move with it: batching then changed motion).
            banded = ((self.band_low > 0) | np.isfinite(self.band_high)).any(axis=1)[..., None]  # (B, T, 1)
            self.body_conditioned = banded if self.body_conditioned is None else self.body_conditioned | banded

    def loss_and_grad(self, positions, delta: float = 0.0):
        """Total loss (B,) and dL/dp (B, T, 22, 3) of positions in metres."""
        loss, grad = np.zeros(len(positions)), np.zeros_like(positions)
        terms = []
        if self.controlled is not None:
            terms.append((1.0, self.controlled.target_loss_and_grad(positions, delta)))
            if self.reach is not None:
                terms.append((1.0, self.reach.loss_and_grad(positions)))
        if self.on_body is not None:
            placed = self.on_body.placed_on_body(positions, self.body_radius)
            terms.append((1.0, placed.target_loss_and_grad(positions, delta)))
        turned = None if self.facing is None else self.facing.placed(positions, delta)
        if self.lowering is not None:  # on the frames planned to turn too, it lowers the turned targets
            terms.append((1.0, self.lowering.placed(positions, delta, turned).target_loss_and_grad(positions, delta)))
        elif turned is not None:
            terms.append((1.0, turned.target_loss_and_grad(positions, delta)))
        if self.other_roots_xz is not None:
            terms.append(
                (
                    self.separation_weight,
                    separation_loss_and_grad(positions, self.other_roots_xz, self.radius, self.frame_mask),
                )
            )
        if self.band_roots_xz is not None:
            terms.append(
                (1.0, distance_band_loss_and_grad(positions, self.band_roots_xz, self.band_low, self.band_high, delta))
            )
        for weight, (term_loss, term_grad) in terms:
            loss, grad = loss + weight * term_loss, grad + weight * term_grad
        return loss, grad

    def smooth_move(self, move):
        """Per-frame moves -> smooth trajectory changes: the body's (pelvis xz) over body_seconds with a
        shift of the whole clip allowed, every other joint coordinate locally over limb_seconds."""
        body = np.zeros_like(move)
        body[..., :1, [0, 2]] = move[..., :1, [0, 2]]
        limbs = move - body
        out = np.zeros_like(move)
        if self.body_seconds > 0:
            active = np.any(body[..., :1, :] != 0, -1)  # separation and reach frames
            if self.body_conditioned is not None:
                active |= self.body_conditioned
            out[..., :1, [0, 2]] = smooth_in_time(
                body[..., :1, [0, 2]], active, self.body_seconds * self.fps, self.body_constant
            )
        else:
            out += body
        if self.limb_maps is not None:
            out += smoothed(limbs, self.limb_maps)
        else:
            out += limbs
        return out

    def __call__(self, x0: np.ndarray, variance: float) -> np.ndarray:
        step = self.scale * max(variance, self.min_variance)
        positions = joint_positions(x0, self.mean, self.std)
        planted = None
        # sigma^2 is 0 only at the last step: its x0 is returned, no later model call re-denoises it.
        iterations = self.final_iterations if variance == 0 else self.iterations
        for _ in range(iterations):
            grad = self.loss_and_grad(positions, step)[1]
            if not grad.any():  # nothing to correct (the usual case of the separation term alone)
                break
            if planted is None and self.keep_planted:
                planted = PlantedFeet(positions, self.fps)
            move = self.smooth_move(-step * grad)
            if self.carry_body:
                move[..., 1:, [0, 2]] += move[..., :1, [0, 2]]
            if planted is not None:
                move = planted.hold(move)
            positions = positions + move
            if np.abs(move).max() < self.tolerance:
                break
        guided = x0.copy()
        flat = positions.reshape(x0.shape[:-1] + (3 * NUM_JOINTS,))
        guided[..., POSITIONS] = (flat - self.mean[POSITIONS]) / self.std[POSITIONS]
        return guided
