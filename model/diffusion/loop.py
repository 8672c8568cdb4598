"""The sampling loop: a solver and the guidance composed into one run from pure noise (numpy only).
The model is a callable that predicts x0 and knows nothing of sampling: training validates through a
torch callable, the service through onnxruntime sessions.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from model.diffusion.guidance import DEFAULT_GUIDANCE_SCALE, SpatialGuidance, classifier_free_guidance
from model.diffusion.inpainting import KnownFrames
from model.diffusion.solvers import DEFAULT_STEPS, DDIMSolver, Solver


def is_guided(t: int, guidance_scale: float, guidance_interval: tuple[int, int] | None) -> bool:
    """Whether the step at timestep t combines a conditional and an unconditional prediction."""
    if guidance_scale == 1.0:
        return False
    return guidance_interval is None or guidance_interval[0] <= t <= guidance_interval[1]


class SamplingTask:
    """One sampling run as a state machine, so that a batcher can interleave many and batch their model
    calls: `model_input()` is the (x_t, t) of the next denoiser call, `advance(out)` takes its output
    (one x0, or the pair (x0_cond, x0_uncond)) and takes the solver's step; `done` after the last one,
    when `x0` is the result (B, T, 262), normalised features. `sample` is this loop with one caller.

    guidance_interval (low, high): classifier-free guidance only at timesteps low <= t <= high, the
    conditional prediction alone elsewhere (None: every step). `guided` says whether the next call needs
    the unconditional half: a step outside the interval needs one model row instead of two. (After
    Kynkaanniemi et al. 2024, "Applying guidance in a limited interval". Which interval pays depends on
    the model: the bundle's manifest names its own, chosen by evaluation.)

    known: frames of the sample that are given (model.diffusion.inpainting), kept on every step's x0
    after the spatial guidance, so that the given frames win where both act.

    The task holds everything of its run (the timesteps, the solver's state between steps), so tasks
    with different step counts share one solver. Deterministic for a given rng: it only draws the
    initial noise (eta 0).
    """

    def __init__(
        self,
        shape: tuple,
        rng: np.random.Generator,
        steps: int = DEFAULT_STEPS,
        guidance_scale: float = DEFAULT_GUIDANCE_SCALE,
        spatial_guidance: SpatialGuidance | None = None,
        solver: Solver | None = None,
        guidance_interval: tuple[int, int] | None = None,
        known: KnownFrames | None = None,
    ):
        self.solver = solver or DDIMSolver()
        self.known = known
        self.guidance_interval = guidance_interval
        self.timesteps = [int(t) for t in self.solver.timesteps(steps)]
        self.solver_state = None
        self.guidance_scale, self.spatial_guidance = guidance_scale, spatial_guidance
        self.x = rng.standard_normal(shape).astype(np.float32)
        self.x0: np.ndarray | None = None
        self.index = 0

    @property
    def done(self) -> bool:
        return self.index == len(self.timesteps)

    @property
    def guided(self) -> bool:
        """Whether the next step combines a conditional and an unconditional prediction."""
        return is_guided(self.timesteps[self.index], self.guidance_scale, self.guidance_interval)

    def model_input(self) -> tuple[np.ndarray, np.ndarray]:
        return self.x, np.full(len(self.x), self.timesteps[self.index], dtype=np.int64)

    def advance(self, out) -> None:
        t = self.timesteps[self.index]
        t_prev = self.timesteps[self.index + 1] if self.index + 1 < len(self.timesteps) else -1
        guided = self.guided
        if isinstance(out, tuple):
            x0 = classifier_free_guidance(out[0], out[1], self.guidance_scale) if guided else out[0]
        elif guided:
            raise ValueError("denoise_fn returned one prediction for a guided step: return (cond, uncond)")
        else:
            x0 = out
        noise = self.solver.predicted_noise(x0, t, self.x)
        if self.spatial_guidance is not None:
            x0 = self.spatial_guidance(x0, self.solver.posterior_variance(t, t_prev))
        if self.known is not None:
            x0 = self.known(x0)
        step = self.solver.step(x0, t, t_prev, self.x, pred_noise=noise, state=self.solver_state)
        self.x, self.solver_state = step.prev_sample, step.state
        self.x0 = x0
        self.index += 1


def sample(
    denoise_fn: Callable,
    shape: tuple,
    rng: np.random.Generator,
    steps: int = DEFAULT_STEPS,
    guidance_scale: float = DEFAULT_GUIDANCE_SCALE,
    spatial_guidance: SpatialGuidance | None = None,
    solver: Solver | None = None,
    guidance_interval: tuple[int, int] | None = None,
) -> np.ndarray:
    """Run the solver (DDIM unless given another) from pure noise and return the last x0 prediction
    (B, T, 262), normalised features.

    denoise_fn(x_t (B, T, 262), t (B,) int64) returns either one x0 array (allowed where the step is
    not guided: guidance_scale 1, or t outside guidance_interval) or a pair (x0_cond, x0_uncond) which
    is combined with guidance_scale.
    Returning the pair lets the caller run both halves as one batch of 2B (one onnxruntime call) and
    split it; on a step outside guidance_interval only the first is used. Deterministic for a given rng
    (see SamplingTask).
    """
    task = SamplingTask(shape, rng, steps, guidance_scale, spatial_guidance, solver, guidance_interval)
    while not task.done:
        task.advance(denoise_fn(*task.model_input()))
    return task.x0
