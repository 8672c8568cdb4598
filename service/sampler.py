"""Diffusion sampling for the FreeMotion denoisers (numpy only: training validates with it through a torch
callable, the service through onnxruntime sessions).

The model is a callable that predicts x0 and knows nothing of sampling. This module holds the cosine
noise schedule, the DDIM update (eta 0, x0 prediction, no clipping), classifier-free guidance on x0 and
explicit spatial guidance (joint targets, separation from other persons) with analytic gradients on the
position features, and a `sample` loop tying them together.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from model.features import POSITIONS
from model.skeleton import NUM_JOINTS

DEFAULT_GUIDANCE_SCALE = 3.5


def cosine_alphas_cumprod(num_train_steps: int = 1000, offset: float = 0.008, max_beta: float = 0.999):
    """alpha_bar for t = 0..T-1 from the cosine schedule alpha_bar(t) = cos^2(((t/T + s)/(1 + s)) pi/2).

    The betas between consecutive alpha_bar values are clipped at max_beta (the raw last beta is 1) and
    the cumulative product is taken from the clipped betas, so the schedule is exactly that of a DDPM.
    """
    t = np.arange(num_train_steps + 1, dtype=np.float64) / num_train_steps
    alpha_bar = np.cos((t + offset) / (1.0 + offset) * np.pi / 2) ** 2
    betas = np.minimum(1.0 - alpha_bar[1:] / alpha_bar[:-1], max_beta)
    return np.cumprod(1.0 - betas)


class StepOutput(NamedTuple):
    prev_sample: np.ndarray
    pred_noise: np.ndarray


class DDIMSampler:
    """DDIM with eta 0 over evenly spaced timesteps (0, k, 2k, ... for k = T // steps), x0 prediction."""

    def __init__(self, num_train_steps: int = 1000):
        self.num_train_steps = num_train_steps
        self.alphas_cumprod = cosine_alphas_cumprod(num_train_steps)
        self.set_timesteps(50)

    def set_timesteps(self, num_steps: int) -> np.ndarray:
        if not 1 <= num_steps <= self.num_train_steps:
            raise ValueError(f"num_steps must be in 1..{self.num_train_steps}, got {num_steps}")
        self.stride = self.num_train_steps // num_steps
        self.timesteps = np.arange(num_steps)[::-1] * self.stride
        return self.timesteps

    def alpha_bar(self, t: int) -> float:
        """alpha_bar of a timestep; t < 0 is the clean end of the chain (alpha_bar 1), so the last step
        lands exactly on the predicted x0."""
        return float(self.alphas_cumprod[t]) if t >= 0 else 1.0

    def posterior_variance(self, t: int) -> float:
        """Variance of q(x_{t-k} | x_t, x0) over one stride k: what a DDPM (eta 1) step would add. Zero at
        the last step. Explicit guidance scales its steps by it, as OmniControl does with sigma^2."""
        a_t, a_prev = self.alpha_bar(t), self.alpha_bar(t - self.stride)
        return (1.0 - a_prev) / (1.0 - a_t) * (1.0 - a_t / a_prev)

    def predicted_noise(self, x0_pred: np.ndarray, t: int, sample: np.ndarray) -> np.ndarray:
        """The noise that takes x0_pred to sample at t. math.sqrt keeps float32 arrays float32."""
        a_t = self.alpha_bar(t)
        return (sample - math.sqrt(a_t) * x0_pred) / math.sqrt(1.0 - a_t)

    def step(self, x0_pred: np.ndarray, t: int, sample: np.ndarray, pred_noise=None) -> StepOutput:
        """x_t -> x_{t-k}: keep the noise direction and move to the lower noise level around x0_pred.

        pred_noise defaults to the one implied by (sample, x0_pred). Explicit guidance passes the noise
        implied by the model's own prediction, so that its correction of x0 enters x_{t-k} as signal
        (scaled by sqrt(alpha_bar_{t-k})) instead of being mostly absorbed into the noise estimate.
        """
        if pred_noise is None:
            pred_noise = self.predicted_noise(x0_pred, t, sample)
        a_prev = self.alpha_bar(t - self.stride)
        prev_sample = math.sqrt(a_prev) * x0_pred + math.sqrt(1.0 - a_prev) * pred_noise
        return StepOutput(prev_sample, pred_noise)

    def add_noise(self, x0: np.ndarray, noise: np.ndarray, t: np.ndarray) -> np.ndarray:
        """q(x_t | x0) for a batch of timesteps t (B,): sqrt(alpha_bar) x0 + sqrt(1 - alpha_bar) noise."""
        a = self.alphas_cumprod[np.asarray(t)].reshape((-1,) + (1,) * (x0.ndim - 1)).astype(x0.dtype)
        return np.sqrt(a) * x0 + np.sqrt(1.0 - a) * noise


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


def target_loss_and_grad(positions, targets, mask):
    """OmniControl's loss, sum over controlled (frame, joint) of ||p - target||_2 (a norm, not squared:
    every controlled joint is pulled with the same strength however far it is), per sample.

    positions, targets (B, T, 22, 3) metres; mask (B, T, 22) bool. Returns loss (B,), dL/dp.
    """
    diff = (positions - targets) * mask[..., None]
    dist = np.linalg.norm(diff, axis=-1)
    unit = diff / np.maximum(dist, 1e-9)[..., None]  # subgradient 0 on a joint that sits on its target
    return dist.sum(axis=(1, 2)), unit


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


@dataclass
class SpatialGuidance:
    """Gradient steps on the predicted x0 toward joint targets and away from other persons' roots.

    Called on the (classifier-free guided) x0 after every model call; `sample` then takes the DDIM step
    with the model's own noise estimate, so the correction enters x_{t-k} as signal and the network
    re-denoises around it: early corrections shape the whole motion, the last lands on the returned x0.
    (Recomputing the noise from the corrected x0 instead cancels most of it at high noise: on the toy
    denoiser of the tests the mean target error then only fell from 1.42 m to 0.61 m, against 0.02 m.)

    Descent is in metres, not in normalised units, so a step means the same whatever the corpus
    statistics: each iteration moves a controlled joint by step = scale * max(sigma^2, min_variance)
    metres along its unit gradient, sigma^2 the sampler's posterior variance (OmniControl's schedule:
    long strides at high noise, a floor that keeps the last steps effective). The norm loss makes a
    joint oscillate within one step of its target, hence the small floor.

    carry_body: a pelvis xz correction translates every joint of its frame (the body moves as a whole,
    instead of the pelvis being torn out of the skeleton); other joints move alone.
    """

    mean: np.ndarray
    std: np.ndarray
    targets: np.ndarray | None = None  # (B, T, 22, 3) metres
    mask: np.ndarray | None = None  # (B, T, 22) bool
    other_roots_xz: np.ndarray | None = None  # (B, P, T, 2) metres
    frame_mask: np.ndarray | None = None  # (B, T) bool, valid frames of the person being generated
    radius: float = 0.3  # metres; the evaluation counts roots closer than 0.3 m as a collision
    separation_weight: float = 1.0
    scale: float = 2.0
    iterations: int = 10
    min_variance: float = 0.01
    carry_body: bool = True

    def loss_and_grad(self, positions):
        """Total loss (B,) and dL/dp (B, T, 22, 3) of positions in metres."""
        loss, grad = np.zeros(len(positions)), np.zeros_like(positions)
        if self.targets is not None:
            target_loss, target_grad = target_loss_and_grad(positions, self.targets, self.mask)
            loss, grad = loss + target_loss, grad + target_grad
        if self.other_roots_xz is not None:
            sep_loss, sep_grad = separation_loss_and_grad(
                positions, self.other_roots_xz, self.radius, self.frame_mask)
            loss, grad = loss + self.separation_weight * sep_loss, grad + self.separation_weight * sep_grad
        return loss, grad

    def __call__(self, x0: np.ndarray, variance: float) -> np.ndarray:
        step = self.scale * max(variance, self.min_variance)
        positions = joint_positions(x0, self.mean, self.std)
        for _ in range(self.iterations):
            move = -step * self.loss_and_grad(positions)[1]
            if self.carry_body:
                move[..., 1:, [0, 2]] += move[..., :1, [0, 2]]
            positions = positions + move
        guided = x0.copy()
        flat = positions.reshape(x0.shape[:-1] + (3 * NUM_JOINTS,))
        guided[..., POSITIONS] = (flat - self.mean[POSITIONS]) / self.std[POSITIONS]
        return guided


def sample(
    denoise_fn: Callable,
    shape: tuple,
    rng: np.random.Generator,
    steps: int = 50,
    guidance_scale: float = DEFAULT_GUIDANCE_SCALE,
    spatial_guidance: SpatialGuidance | None = None,
    sampler: DDIMSampler | None = None,
) -> np.ndarray:
    """Run DDIM from pure noise and return the last x0 prediction (B, T, 262), normalised features.

    denoise_fn(x_t (B, T, 262), t (B,) int64) returns either one x0 array (no classifier-free guidance;
    then guidance_scale must be 1) or a pair (x0_cond, x0_uncond) which is combined with guidance_scale.
    Returning the pair lets the caller run both halves as one batch of 2B (one onnxruntime call) and
    split it. Deterministic for a given rng: it only draws the initial noise (eta 0).
    """
    sampler = sampler or DDIMSampler()
    sampler.set_timesteps(steps)
    x = rng.standard_normal(shape).astype(np.float32)
    for t in sampler.timesteps:
        t = int(t)
        out = denoise_fn(x, np.full(shape[0], t, dtype=np.int64))
        if isinstance(out, tuple):
            x0 = classifier_free_guidance(out[0], out[1], guidance_scale)
        elif guidance_scale != 1.0:
            raise ValueError("denoise_fn returned one prediction but guidance_scale != 1: return (cond, uncond)")
        else:
            x0 = out
        noise = sampler.predicted_noise(x0, t, x)
        if spatial_guidance is not None:
            x0 = spatial_guidance(x0, sampler.posterior_variance(t))
        x = sampler.step(x0, t, x, pred_noise=noise).prev_sample
    return x0
