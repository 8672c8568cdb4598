"""The FreeMotion denoisers (torch): the generation module and the interaction module.

Both map a noisy motion x_t (B, T, 262 normalised features), its diffusion timestep t (B,) and a
sentence embedding (B, text_dim) to a prediction of the clean motion x0 (B, T, 262). They know nothing
of the noise schedule or the sampler. `valid` (B, T) marks real frames; padded frames are never
attended to, so outputs on valid frames do not depend on what the padding holds.

The generation module denoises one person alone. The interaction module is a ControlNet: a trainable
copy of the trained generation module (the control branch) reads the target together with any number
of already generated persons and adds its features into the frozen generation module, block by block,
through zero-initialised linears.
"""

from __future__ import annotations

import copy
import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from model.config import ModelConfig

# Additive attention bias of a padded key. Finite (not -inf), so a query whose keys are all padded gets
# uniform weights instead of NaN; exp(-1e9) is exactly 0 in float32, so valid rows are unaffected.
MASKED = -1e9


def sinusoidal(positions: torch.Tensor, dim: int) -> torch.Tensor:
    """(...,) frame indices or timesteps -> (..., dim) [sin, cos] features, periods 2 pi to 2 pi 10^4."""
    half = dim // 2
    freqs = torch.exp(torch.arange(half, device=positions.device) * (-math.log(10000.0) / half))
    angles = positions.float()[..., None] * freqs
    return torch.cat([angles.sin(), angles.cos()], -1)


def key_bias(valid: torch.Tensor, dtype: torch.dtype) -> torch.Tensor:
    """(B, S) bool -> (B, 1, 1, S) additive attention bias: 0 for valid keys, MASKED for padding."""
    return torch.where(valid, 0.0, MASKED).to(dtype)[:, None, None, :]


def zero_init(layer: nn.Linear) -> nn.Linear:
    nn.init.zeros_(layer.weight)
    nn.init.zeros_(layer.bias)
    return layer


class AdaLN(nn.Module):
    """LayerNorm without affine parameters, then x (1 + scale) + shift from the conditioning vector.
    The projection starts at zero: a fresh sublayer sees a plain LayerNorm."""

    def __init__(self, d_model: int):
        super().__init__()
        self.norm = nn.LayerNorm(d_model, eps=1e-6, elementwise_affine=False)
        self.modulation = zero_init(nn.Linear(d_model, 2 * d_model))

    def forward(self, h, emb):
        scale, shift = self.modulation(F.silu(emb))[:, None].chunk(2, -1)
        return self.norm(h) * (1 + scale) + shift


class SelfAttention(nn.Module):
    """Pre-norm sublayer: AdaLN, then multi-head self-attention under a key-padding bias."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.norm = AdaLN(cfg.d_model)
        self.qkv = nn.Linear(cfg.d_model, 3 * cfg.d_model)
        self.out = nn.Linear(cfg.d_model, cfg.d_model)
        self.n_heads = cfg.n_heads
        self.dropout = cfg.dropout

    def forward(self, h, emb, bias):
        batch, tokens, width = h.shape
        qkv = self.qkv(self.norm(h, emb)).reshape(batch, tokens, 3, self.n_heads, width // self.n_heads)
        q, k, v = qkv.permute(2, 0, 3, 1, 4)  # each (B, heads, tokens, head width)
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=bias, dropout_p=self.dropout if self.training else 0.0)
        return self.out(y.transpose(1, 2).reshape(batch, tokens, width))


class FeedForward(nn.Module):
    """Pre-norm sublayer: AdaLN, Linear, GELU, Linear. The last linear starts at zero, so together with
    the zero AdaLN projections a fresh network starts close to the identity on its residual stream."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.norm = AdaLN(cfg.d_model)
        self.up = nn.Linear(cfg.d_model, cfg.ff_dim)
        self.down = zero_init(nn.Linear(cfg.ff_dim, cfg.d_model))
        self.dropout = nn.Dropout(cfg.dropout)

    def forward(self, h, emb):
        return self.down(self.dropout(F.gelu(self.up(self.norm(h, emb)))))


class Block(nn.Module):
    """Generation-module block: self-attention over the person's own frames, then the FFN."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.attn = SelfAttention(cfg)
        self.ffn = FeedForward(cfg)

    def forward(self, h, emb, bias):
        h = h + self.attn(h, emb, bias)
        return h + self.ffn(h, emb)


class Embedding(nn.Module):
    """Motion tokens and the conditioning vector that every AdaLN reads."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.d_model = cfg.d_model
        self.motion = nn.Linear(cfg.feature_dim, cfg.d_model)
        self.timestep = nn.Sequential(
            nn.Linear(cfg.d_model, cfg.d_model), nn.SiLU(), nn.Linear(cfg.d_model, cfg.d_model)
        )
        self.text = nn.Linear(cfg.text_dim, cfg.d_model)
        self.text_gain = cfg.text_gain

    def tokens(self, x):
        """(..., T, feature_dim) -> (..., T, d): one token per frame, with its frame index encoded."""
        frames = torch.arange(x.shape[-2], device=x.device)
        return self.motion(x) + sinusoidal(frames, self.d_model)

    def condition(self, t, text):
        """(B,) timesteps (int or float) and (B, text_dim) text -> (B, d)."""
        return self.timestep(sinusoidal(t, self.d_model)) + self.text(text * self.text_gain)


class GenerationModule(nn.Module):
    """Single-person denoiser. `injections` (one (B, T, d) residual per block) is how the interaction
    module steers it: residual i is added to the hidden state after block i."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        self.cfg = cfg
        self.embed = Embedding(cfg)
        self.blocks = nn.ModuleList([Block(cfg) for _ in range(cfg.n_blocks)])
        self.head = zero_init(nn.Linear(cfg.d_model, cfg.feature_dim))

    def forward(self, x_t, t, text, valid, injections=None):
        emb = self.embed.condition(t, text)
        h = self.embed.tokens(x_t)
        bias = key_bias(valid, h.dtype)
        for i, block in enumerate(self.blocks):
            h = block(h, emb, bias)
            if injections is not None:
                h = h + injections[i]
        return self.head(h)


class InteractiveBlock(nn.Module):
    """Control-branch block, made from a trained generation block. Tokens: the target's T frames first,
    then the conditioning persons' frames. (1) the target attends to itself, (2) all tokens attend to
    all tokens as one set, (3) the FFN runs on every token.

    The joint attention (2) is new. It starts as a copy of the trained self-attention with its output
    projection zeroed: the branch then computes exactly the generation module's hidden states (the
    ControlNet premise, a trainable copy of the trained function), and when the projection grows, the
    queries and keys already carry the trained notion of which motion frames matter to each other.
    """

    def __init__(self, trained: Block):
        super().__init__()
        self.attn = copy.deepcopy(trained.attn)
        self.joint_attn = copy.deepcopy(trained.attn)
        zero_init(self.joint_attn.out)
        self.ffn = copy.deepcopy(trained.ffn)

    def forward(self, h, emb, target_bias, joint_bias, frames: int):
        target = h[:, :frames]
        target = target + self.attn(target, emb, target_bias)
        h = torch.cat([target, h[:, frames:]], 1)
        h = h + self.joint_attn(h, emb, joint_bias)
        return h + self.ffn(h, emb)


class HintEncoder(nn.Module):
    """Implicit spatial control (OmniControl's hint block): joint targets -> a residual on the control
    branch's target tokens, on hinted frames only. The mask is an input too: a normalised target can be
    exactly 0, the same as "no target". The last layer starts at zero, so hints start with no effect."""

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d, joints = cfg.d_model, cfg.hint_joints
        self.net = nn.Sequential(
            nn.Linear(4 * joints, d),
            nn.SiLU(),
            nn.Linear(d, d),
            nn.SiLU(),
            nn.Linear(d, d),
            nn.SiLU(),
            zero_init(nn.Linear(d, d)),
        )

    def forward(self, hint, hint_mask):
        """hint (B, T, 3 J) normalised joint positions; hint_mask (B, T, J) bool: joint j controlled."""
        mask = hint_mask.to(hint.dtype)
        # Uncontrolled slots are ignored whatever they hold.
        # dim 2, not -1: torch's TorchScript ONNX exporter turns a negative repeat_interleave dim positive in
        # place, which rewrites every other -1 constant of the trace (later concatenations break in onnxruntime).
        x = torch.cat([hint * mask.repeat_interleave(3, dim=2), mask], -1)
        hinted_frames = hint_mask.any(-1, keepdim=True).to(hint.dtype)
        return self.net(x) * hinted_frames


class InteractionModule(nn.Module):
    """Denoises one person given K >= 0 others (clean, normalised motions of the same T frames) and
    optional joint-position hints. Freezes the generation module it is given; K = 0 with hints is the
    spatial-control stage. Zero-initialised injections and hint encoder: at the start of stage 2 its
    output is exactly the generation module's.

    With cfg.partner_frames, each target token also gets the others' features of its own frame (one
    zero-initialised Linear, averaged over the others present). Joint attention has to learn to find
    the same frame among all the others' tokens before it can place a hand on a partner's hand; this
    path hands it over directly, and since target and others share the feature normalisation, a
    linear map of the sum already reads where the partner's joints are relative to the target's."""

    def __init__(self, generation: GenerationModule):
        super().__init__()
        cfg = generation.cfg
        self.cfg = cfg
        self.embed = copy.deepcopy(generation.embed)  # one input Linear and PE for target and others
        self.blocks = nn.ModuleList([InteractiveBlock(block) for block in generation.blocks])
        self.injections = nn.ModuleList([zero_init(nn.Linear(cfg.d_model, cfg.d_model)) for _ in range(cfg.n_blocks)])
        self.hint_encoder = HintEncoder(cfg)
        self.partner = zero_init(nn.Linear(cfg.feature_dim, cfg.d_model)) if cfg.partner_frames else None
        for p in self.trainable_parameters():  # the copies of an already frozen module must train
            p.requires_grad_(True)
        self.generation = generation.requires_grad_(False)
        self.generation.eval()

    def trainable_parameters(self) -> list[nn.Parameter]:
        """Stage 2 and the spatial stage: control branch, injections, hint encoder."""
        modules = (self.embed, self.blocks, self.injections, self.hint_encoder, self.partner)
        return [p for module in modules if module is not None for p in module.parameters()]

    def train(self, mode: bool = True):
        super().train(mode)
        self.generation.eval()  # frozen: no dropout noise in the features the control branch corrects
        return self

    def drop_persons(self, cond_valid):
        """Masking module: in training, hide each conditioning person entirely with p = person_mask_prob,
        so fewer (and no) others are seen too. Never at inference."""
        if not self.training:
            return cond_valid
        keep = torch.rand(cond_valid.shape[:2], device=cond_valid.device) >= self.cfg.person_mask_prob
        return cond_valid & keep[..., None]

    def partner_view(self, cond, present):
        """(B, T, d): per frame, the mean of the present others' features of that frame through `partner`."""
        weight = present.to(cond.dtype)[..., None]  # (B, K, T, 1)
        return (self.partner(cond) * weight).sum(1) / weight.sum(1).clamp_min(1.0)

    def forward(self, x_t, t, text, valid, cond, cond_valid, hint=None, hint_mask=None):
        """cond (B, K, T, feature_dim), cond_valid (B, K, T) bool; hint (B, T, 3 J), hint_mask (B, T, J)."""
        frames = x_t.shape[1]
        emb = self.embed.condition(t, text)
        target = self.embed.tokens(x_t)
        if hint is not None:
            target = target + self.hint_encoder(hint, hint_mask)
        present = self.drop_persons(cond_valid)
        if self.partner is not None:
            target = target + self.partner_view(cond, present)
        # The others as one unordered set: same embedding, no person index, any K.
        others = self.embed.tokens(cond).flatten(1, 2)
        keys_valid = torch.cat([valid, present.flatten(1)], 1)
        target_bias, joint_bias = key_bias(valid, target.dtype), key_bias(keys_valid, target.dtype)

        h = torch.cat([target, others], 1)
        injections = []
        for block, inject in zip(self.blocks, self.injections):
            h = block(h, emb, target_bias, joint_bias, frames)
            injections.append(inject(h[:, :frames]))
        return self.generation(x_t, t, text, valid, injections)
