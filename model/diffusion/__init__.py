"""The numpy diffusion core that training, evaluation and the service share.

schedule   the cosine noise schedule (alpha_bar over 1000 training steps)
solvers    DDIM and DPM-Solver++(2M): timesteps(n), then step(x0_pred, t, t_prev, x_t, state) per call
guidance   classifier-free guidance and explicit spatial guidance on the x0 prediction
inpainting KnownFrames: given frames kept by replacement on each step (a window continuing another)
loop       SamplingTask, one run as a state machine a batcher can interleave, and `sample`, the loop
"""

from model.diffusion.guidance import (
    DEFAULT_GUIDANCE_SCALE,
    SpatialGuidance,
    classifier_free_guidance,
    joint_positions,
    nearest_within,
)
from model.diffusion.inpainting import KnownFrames, fade_out
from model.diffusion.loop import SamplingTask, is_guided, sample
from model.diffusion.schedule import cosine_alphas_cumprod
from model.diffusion.solvers import DEFAULT_STEPS, SOLVERS, DDIMSolver, DPMSolverPP, Solver, StepOutput

__all__ = [
    "DEFAULT_GUIDANCE_SCALE",
    "DEFAULT_STEPS",
    "SOLVERS",
    "DDIMSolver",
    "DPMSolverPP",
    "Solver",
    "KnownFrames",
    "SamplingTask",
    "SpatialGuidance",
    "StepOutput",
    "classifier_free_guidance",
    "cosine_alphas_cumprod",
    "fade_out",
    "joint_positions",
    "is_guided",
    "nearest_within",
    "sample",
]
