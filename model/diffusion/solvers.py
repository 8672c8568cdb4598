"""Solvers of the reverse diffusion: `timesteps(n)`, then one `step` per model call, each from an x0
prediction (the denoisers predict x0). DDIM (eta 0, no clipping) and DPM-Solver++(2M), second order on
the same schedule and timesteps, closer to the ODE's solution in few steps.

A solver holds the maths and no state of a run: what a multistep solver carries from one step to the
next comes back in StepOutput.state and goes in again with the next step, so one solver object serves
every run at once (SamplingTask keeps the state of its own).
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from model.diffusion.schedule import cosine_alphas_cumprod

DEFAULT_STEPS = 50  # sampler steps where neither the request nor the bundle names a number


class StepOutput(NamedTuple):
    prev_sample: np.ndarray
    pred_noise: np.ndarray
    state: tuple | None = None  # what the solver's next step of the same run takes back


class Solver(ABC):
    """The schedule's maths that every solver shares: evenly spaced timesteps (0, k, 2k, ... for
    k = T // steps), alpha_bar, the noise implied by an x0 prediction, q(x_t | x0); and `step`, which
    each solver takes its own way. `name` is how requests, the evaluation and the manifest call it."""

    name: str

    def __init__(self, num_train_steps: int = 1000):
        self.num_train_steps = num_train_steps
        self.alphas_cumprod = cosine_alphas_cumprod(num_train_steps)

    def timesteps(self, num_steps: int) -> np.ndarray:
        """The timesteps of a run of `num_steps` steps, descending; each step goes to the next one, the
        last to -1 (the clean end)."""
        if not 1 <= num_steps <= self.num_train_steps:
            raise ValueError(f"num_steps must be in 1..{self.num_train_steps}, got {num_steps}")
        return np.arange(num_steps)[::-1] * (self.num_train_steps // num_steps)

    def alpha_bar(self, t: int) -> float:
        """alpha_bar of a timestep; t < 0 is the clean end of the chain (alpha_bar 1), so the last step
        lands exactly on the predicted x0."""
        return float(self.alphas_cumprod[t]) if t >= 0 else 1.0

    def posterior_variance(self, t: int, t_prev: int) -> float:
        """Variance of q(x_{t_prev} | x_t, x0): what a DDPM (eta 1) step would add. Zero at the last step.
        Explicit guidance scales its steps by it, as OmniControl does with sigma^2."""
        a_t, a_prev = self.alpha_bar(t), self.alpha_bar(t_prev)
        return (1.0 - a_prev) / (1.0 - a_t) * (1.0 - a_t / a_prev)

    def predicted_noise(self, x0_pred: np.ndarray, t: int, sample: np.ndarray) -> np.ndarray:
        """The noise that takes x0_pred to sample at t. math.sqrt keeps float32 arrays float32."""
        a_t = self.alpha_bar(t)
        return (sample - math.sqrt(a_t) * x0_pred) / math.sqrt(1.0 - a_t)

    def add_noise(self, x0: np.ndarray, noise: np.ndarray, t: np.ndarray) -> np.ndarray:
        """q(x_t | x0) for a batch of timesteps t (B,): sqrt(alpha_bar) x0 + sqrt(1 - alpha_bar) noise."""
        a = self.alphas_cumprod[np.asarray(t)].reshape((-1,) + (1,) * (x0.ndim - 1)).astype(x0.dtype)
        return np.sqrt(a) * x0 + np.sqrt(1.0 - a) * noise

    @abstractmethod
    def step(
        self, x0_pred: np.ndarray, t: int, t_prev: int, sample: np.ndarray, pred_noise=None, state=None
    ) -> StepOutput:
        """x_t -> x_{t_prev} from the x0 prediction; `state` is what this solver's previous step of the same
        run returned in StepOutput.state (None at a run's first step)."""


class DDIMSolver(Solver):
    """DDIM with eta 0, x0 prediction."""

    name = "ddim"

    def step(
        self, x0_pred: np.ndarray, t: int, t_prev: int, sample: np.ndarray, pred_noise=None, state=None
    ) -> StepOutput:
        """x_t -> x_{t_prev}: keep the noise direction and move to the lower noise level around x0_pred.

        pred_noise defaults to the one implied by (sample, x0_pred). Explicit guidance passes the noise
        implied by the model's own prediction, so that its correction of x0 enters x_{t_prev} as signal
        (scaled by sqrt(alpha_bar_{t_prev})) instead of being mostly absorbed into the noise estimate.
        DDIM is one-step: it takes no state and returns none.
        """
        if pred_noise is None:
            pred_noise = self.predicted_noise(x0_pred, t, sample)
        a_prev = self.alpha_bar(t_prev)
        prev_sample = math.sqrt(a_prev) * x0_pred + math.sqrt(1.0 - a_prev) * pred_noise
        return StepOutput(prev_sample, pred_noise)


class DPMSolverPP(Solver):
    """DPM-Solver++(2M): second-order multistep on the x0 prediction, DDIM's schedule and timesteps.

    Each step extrapolates x0 linearly in lambda = log(sqrt(a) / sqrt(1 - a)) from this and the previous
    prediction, D = x0 + h / (2 h_last) (x0 - x0_last) with h the lambda gain of this step and h_last of
    the last, and takes the DDIM step on D. The first step, and the last (to alpha_bar 1, lambda
    infinite), are first order: DDIM's step. The previous prediction is the state: (t, x0_pred) of the
    step before, which the caller hands back.
    """

    name = "dpm++"

    def log_snr(self, t: int) -> float:
        a = self.alpha_bar(t)
        return 0.5 * math.log(a / (1.0 - a))

    def step(
        self, x0_pred: np.ndarray, t: int, t_prev: int, sample: np.ndarray, pred_noise=None, state=None
    ) -> StepOutput:
        """x_t -> x_{t_prev}. pred_noise as in DDIMSolver.step: its offset from the noise implied by
        x0_pred (explicit guidance) passes through as DDIM's does, so guidance acts the same with either
        solver; without it the step is DPM-Solver++(2M)'s from (x_t, x0_pred) and the state alone."""
        if pred_noise is None:
            pred_noise = self.predicted_noise(x0_pred, t, sample)
        x0_step, noise = x0_pred, pred_noise
        if state is not None and t_prev >= 0:  # second order after the run's first step, up to its last
            t_last, x0_last = state
            lam = self.log_snr(t)
            ratio = (self.log_snr(t_prev) - lam) / (2.0 * (lam - self.log_snr(t_last)))
            x0_step = x0_pred + ratio * (x0_pred - x0_last)
            # The noise implied at x_t moves with x0 (x_t fixed): the DDIM step on (D, noise) is the 2M update.
            a_t = self.alpha_bar(t)
            noise = pred_noise - math.sqrt(a_t / (1.0 - a_t)) * (x0_step - x0_pred)
        a_prev = self.alpha_bar(t_prev)
        prev_sample = math.sqrt(a_prev) * x0_step + math.sqrt(1.0 - a_prev) * noise
        return StepOutput(prev_sample, pred_noise, (t, x0_pred))


SOLVERS = {solver.name: solver for solver in (DDIMSolver, DPMSolverPP)}
