"""The noise schedule shared by training, the solvers and explicit guidance (numpy only)."""

from __future__ import annotations

import numpy as np


def cosine_alphas_cumprod(num_train_steps: int = 1000, offset: float = 0.008, max_beta: float = 0.999):
    """alpha_bar for t = 0..T-1 from the cosine schedule alpha_bar(t) = cos^2(((t/T + s)/(1 + s)) pi/2).

    The betas between consecutive alpha_bar values are clipped at max_beta (the raw last beta is 1) and
    the cumulative product is taken from the clipped betas, so the schedule is exactly that of a DDPM.
    """
    t = np.arange(num_train_steps + 1, dtype=np.float64) / num_train_steps
    alpha_bar = np.cos((t + offset) / (1.0 + offset) * np.pi / 2) ** 2
    betas = np.minimum(1.0 - alpha_bar[1:] / alpha_bar[:-1], max_beta)
    return np.cumprod(1.0 - betas)
