"""Network sizes of the FreeMotion denoisers (no torch here: the service reads the config too)."""

from __future__ import annotations

from dataclasses import dataclass

from model.features import FEATURE_DIM, MODEL_FPS
from model.skeleton import NUM_JOINTS


@dataclass(frozen=True)
class ModelConfig:
    feature_dim: int = FEATURE_DIM  # per-person, per-frame motion features
    text_dim: int = 384  # all-MiniLM-L6-v2 sentence embedding
    d_model: int = 128
    n_blocks: int = 4
    n_heads: int = 4
    ff_dim: int = 256
    dropout: float = 0.1
    max_frames: int = 200  # 10 s at 20 fps: the longest clip trained and served
    fps: int = MODEL_FPS
    hint_joints: int = NUM_JOINTS  # spatial control targets: (x, y, z) of every joint, plus a mask each
    person_mask_prob: float = 0.1  # masking module: chance to hide a conditioning person in training
    text_gain: float = 1.0  # the unit-norm sentence embedding is multiplied by this before its linear:
    # its entries are small, so a gain makes text a larger share of the condition
    partner_frames: bool = False  # the interaction module adds to each target frame the others' features of
    # that same frame (model/training/network.py InteractionModule); bundles
    # before it lack it

    def __post_init__(self):
        if self.d_model % self.n_heads or self.d_model % 2:
            raise ValueError("d_model must be even and a multiple of n_heads")

    @classmethod
    def cpu_default(cls) -> ModelConfig:
        """The shipped model (the field defaults): sized so that a 2-person request, one sampling loop of
        the generation module and one of the interaction module, each call a batch of 2 (classifier-free
        guidance), answers in about half a second on the service's two cores. The cost of a request is
        `request_flops`; the measured call times are in docs/performance.md.
        """
        return cls()

    @classmethod
    def release(cls) -> ModelConfig:
        """The FreeMotion release's size (CLIP ViT-L/14 text, 768-d; 300 frames at 30 fps).

        Its denoiser has 154.6M parameters: input Linear(262->1024), timestep MLP, text Linear(768->1024),
        8 blocks of [self-attention, second self-attention, FFN], each sublayer behind its own AdaLN
        projection, and the output head; the CLIP encoder and its 2-layer text transformer are outside it.
        Here the generation module leaves out the second self-attention it would only run over its own
        frames (104.2M at this size) and the interaction module's interactive blocks hold it, so the
        release's 154.6M = generation module + one second self-attention (with its AdaLN) per block.
        """
        return cls(text_dim=768, d_model=1024, n_blocks=8, n_heads=8, ff_dim=2048, max_frames=300, fps=30)

    @classmethod
    def tiny(cls) -> ModelConfig:
        """For unit tests: every code path, in milliseconds."""
        return cls(text_dim=16, d_model=32, n_blocks=2, n_heads=2, ff_dim=64, dropout=0.0, max_frames=40)


def denoiser_flops(cfg: ModelConfig, frames: int, others: int | None) -> int:
    """Floating-point operations (2 per multiply-add) of one batch row of one forward call: the generation
    module on `frames` frames (others=None), or the interaction module with `others` = K conditioning
    persons and hints, whose forward ends with a full generation-module call. Matrix products only: every
    Linear, and attention's scores and weighted values; norms, activations, softmax and adds are left out.
    """
    if others is not None and others < 0:
        raise ValueError("others must be None or >= 0")
    d = cfg.d_model

    def linear(n_in: int, n_out: int, rows: int = 1) -> int:
        return 2 * n_in * n_out * rows

    def attention(tokens: int) -> int:
        # q k^T and weights @ v: tokens^2 x head width multiply-adds each, per head, so tokens^2 x d in all.
        return 2 * (2 * tokens * tokens * d)

    adaln = linear(d, 2 * d)  # once per row: it reads the conditioning vector, not the frames

    def self_attention(tokens: int) -> int:
        return adaln + linear(d, 3 * d, tokens) + attention(tokens) + linear(d, d, tokens)

    def feed_forward(tokens: int) -> int:
        return adaln + linear(d, cfg.ff_dim, tokens) + linear(cfg.ff_dim, d, tokens)

    condition = 2 * linear(d, d) + linear(cfg.text_dim, d)  # timestep MLP and text, once per row
    generation = (
        condition
        + linear(cfg.feature_dim, d, frames)
        + cfg.n_blocks * (self_attention(frames) + feed_forward(frames))
        + linear(d, cfg.feature_dim, frames)
    )
    if others is None:
        return generation

    tokens = (1 + others) * frames  # the target's frames, then every other person's
    hint_encoder = linear(4 * cfg.hint_joints, d, frames) + 3 * linear(d, d, frames)
    interactive_block = self_attention(frames) + self_attention(tokens) + feed_forward(tokens)
    injection = linear(d, d, frames)
    partner = linear(cfg.feature_dim, d, others * frames) if cfg.partner_frames else 0
    control_branch = (
        condition
        + linear(cfg.feature_dim, d, tokens)
        + hint_encoder
        + partner
        + cfg.n_blocks * (interactive_block + injection)
    )
    return control_branch + generation


def request_flops(
    cfg: ModelConfig,
    frames: int,
    persons: int,
    steps: int,
    guided_steps: int | None = None,
    partnered_steps: tuple[int, int] = (0, 0),
) -> int:
    """Floating-point operations of one recursive request: every step runs the generation module for
    person 0 and the interaction module with K = k for person k = 1 .. persons - 1, on 2 rows (the
    classifier-free guidance pair) at each of the `guided_steps` (None: every step) and on 1 row at the
    others, as the sampler's guidance interval leaves them. Partner guidance adds the generation module
    beside each interaction call at `partnered_steps` (on 2 rows at the first count, on 1 at the second)."""
    guided = steps if guided_steps is None else guided_steps
    partnered_two, partnered_one = partnered_steps
    if not 0 <= guided <= steps or not 0 <= partnered_two + partnered_one <= steps:
        raise ValueError("guided_steps and partnered_steps must each lie in 0 .. steps")
    generation = denoiser_flops(cfg, frames, None)
    per_row = generation + sum(denoiser_flops(cfg, frames, k) for k in range(1, persons))
    partner_rows = 2 * partnered_two + partnered_one
    return (steps + guided) * per_row + (persons - 1) * partner_rows * generation
