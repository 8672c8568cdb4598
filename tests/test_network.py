import dataclasses

import pytest
import torch
from torch.nn.attention import SDPBackend, sdpa_kernel
from torch.utils.flop_counter import FlopCounterMode

from model.config import ModelConfig, denoiser_flops, request_flops
from model.training.network import GenerationModule, InteractionModule

torch.set_num_threads(1)
CFG = ModelConfig.tiny()
B, T = 2, 12


def perturbed(params, scale=0.1):
    """Move every parameter off its initial value, zero-initialised ones included, as training would."""
    with torch.no_grad():
        for p in params:
            p.add_(torch.randn_like(p) * scale)


def trained_generation(cfg=CFG, seed=0):
    torch.manual_seed(seed)
    generation = GenerationModule(cfg)
    perturbed(generation.parameters())
    return generation.eval()


def trained_interaction(cfg=CFG, seed=0):
    interaction = InteractionModule(trained_generation(cfg, seed))
    perturbed(interaction.trainable_parameters())
    return interaction.eval()


def inputs(k, frames=T, seed=1):
    g = torch.Generator().manual_seed(seed)
    valid = torch.ones(B, frames, dtype=torch.bool)
    valid[1, frames - 4 :] = False
    cond_valid = torch.ones(B, k, frames, dtype=torch.bool)
    cond_valid[0, :, frames - 3 :] = False
    return dict(
        x_t=torch.randn(B, frames, CFG.feature_dim, generator=g),
        t=torch.tensor([5, 700]),
        text=torch.randn(B, CFG.text_dim, generator=g),
        valid=valid,
        cond=torch.randn(B, k, frames, CFG.feature_dim, generator=g),
        cond_valid=cond_valid,
    )


def generation_inputs(batch):
    return {key: batch[key] for key in ("x_t", "t", "text", "valid")}


def hints(frames=T, hinted=(2, 7), joint=0):
    hint = torch.zeros(B, frames, 3 * CFG.hint_joints)
    mask = torch.zeros(B, frames, CFG.hint_joints, dtype=torch.bool)
    for f in hinted:
        mask[:, f, joint] = True
        hint[:, f, 3 * joint : 3 * joint + 3] = torch.tensor([0.5, -1.0, 2.0])
    return hint, mask


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_shapes_for_one_to_four_persons(k):
    interaction = trained_interaction()
    batch = inputs(k)
    out = interaction(**batch)
    assert out.shape == (B, T, CFG.feature_dim) and torch.isfinite(out).all()
    hint, hint_mask = hints()
    assert interaction(**batch, hint=hint, hint_mask=hint_mask).shape == (B, T, CFG.feature_dim)
    assert interaction.generation(**generation_inputs(batch)).shape == (B, T, CFG.feature_dim)


def test_float_and_int_timesteps_agree():
    generation = trained_generation()
    batch = generation_inputs(inputs(0))
    as_float = dict(batch, t=batch["t"].float())
    torch.testing.assert_close(generation(**batch), generation(**as_float))


def test_text_gain_scales_the_sentence_embedding_and_keeps_the_null_text():
    plain = trained_generation()
    gained = GenerationModule(dataclasses.replace(CFG, text_gain=4.0)).eval()
    gained.load_state_dict(plain.state_dict())
    batch = generation_inputs(inputs(0))
    torch.testing.assert_close(gained(**batch), plain(**dict(batch, text=4.0 * batch["text"])))
    null = dict(batch, text=torch.zeros_like(batch["text"]))  # classifier-free guidance's unconditional branch
    torch.testing.assert_close(gained(**null), plain(**null))
    assert not torch.allclose(gained(**batch), plain(**batch), atol=1e-3)


def test_generation_ignores_padding_content_and_length():
    generation = trained_generation()
    batch = generation_inputs(inputs(0))
    valid = batch["valid"]
    reference = generation(**batch)
    noisy = batch["x_t"].clone()
    noisy[~valid] = 1e3 * torch.randn(int((~valid).sum()), CFG.feature_dim)
    torch.testing.assert_close(generation(**dict(batch, x_t=noisy))[valid], reference[valid])
    # Extra padded frames at the end change nothing either (frame encodings count from frame 0).
    longer = dict(
        batch,
        x_t=torch.cat([batch["x_t"], torch.randn(B, 5, CFG.feature_dim)], 1),
        valid=torch.cat([valid, torch.zeros(B, 5, dtype=torch.bool)], 1),
    )
    torch.testing.assert_close(generation(**longer)[:, :T][valid], reference[valid])


def test_interaction_ignores_padding_of_target_and_others():
    interaction = trained_interaction()
    batch = inputs(2)
    valid, cond_valid = batch["valid"], batch["cond_valid"]
    reference = interaction(**batch)
    x_t, cond = batch["x_t"].clone(), batch["cond"].clone()
    x_t[~valid] = 50.0
    cond[~cond_valid] = -50.0
    changed = interaction(**dict(batch, x_t=x_t, cond=cond))
    torch.testing.assert_close(changed[valid], reference[valid])
    # ...but the others' valid frames do matter.
    cond[cond_valid] += 1.0
    assert not torch.allclose(interaction(**dict(batch, cond=cond))[valid], reference[valid], atol=1e-3)


def test_others_are_an_unordered_set():
    interaction = trained_interaction()
    batch = inputs(3)
    swapped = dict(batch, cond=batch["cond"][:, [2, 0, 1]], cond_valid=batch["cond_valid"][:, [2, 0, 1]])
    torch.testing.assert_close(interaction(**swapped), interaction(**batch))


@pytest.mark.parametrize("k", [0, 1, 3])
def test_zero_init_starts_stage_two_exactly_at_the_generation_module(k):
    generation = trained_generation()
    interaction = InteractionModule(generation).train()  # training mode: person masking is live too
    batch = inputs(k)
    hint, hint_mask = hints()
    expected = generation(**generation_inputs(batch))
    assert expected.abs().mean() > 0.1  # a non-trivial function, not the all-zero fresh head
    assert torch.equal(interaction(**batch), expected)
    assert torch.equal(interaction(**batch, hint=hint, hint_mask=hint_mask), expected)


def test_control_branch_starts_as_a_copy_of_the_generation_module():
    """The joint attention starts with a zero output projection: the target's hidden states after every
    control block are the generation module's, whatever the others hold."""
    generation = trained_generation()
    interaction = InteractionModule(generation).eval()
    batch = inputs(2)
    seen = {"generation": [], "control": []}
    hooks = [
        block.register_forward_hook(lambda m, a, out: seen["generation"].append(out)) for block in generation.blocks
    ]
    hooks += [
        block.register_forward_hook(lambda m, a, out: seen["control"].append(out[:, :T]))
        for block in interaction.blocks
    ]
    interaction(**batch)
    for hook in hooks:
        hook.remove()
    assert len(seen["control"]) == CFG.n_blocks
    for control, gen in zip(seen["control"], seen["generation"]):
        torch.testing.assert_close(control, gen)


def test_person_masking_only_in_training():
    always = dataclasses.replace(CFG, person_mask_prob=1.0)
    interaction = trained_interaction(always)
    batch = inputs(2)
    alone = interaction(**dict(batch, cond=batch["cond"][:, :0], cond_valid=batch["cond_valid"][:, :0]))
    with_others = interaction(**batch)
    assert torch.equal(interaction(**batch), with_others)  # inference is deterministic
    assert not torch.allclose(with_others, alone, atol=1e-3)  # ...and sees the others
    interaction.train()
    assert interaction.generation.training is False
    torch.testing.assert_close(interaction(**batch), alone)  # every other person hidden
    interaction.train(False)
    assert torch.equal(interaction(**batch), with_others)


def test_person_masking_rate():
    interaction = trained_interaction().train()
    cond_valid = torch.ones(2000, 3, 4, dtype=torch.bool)
    kept = interaction.drop_persons(cond_valid)
    assert torch.equal(kept.all(-1), kept.any(-1))  # whole persons, never single frames
    assert abs((~kept[..., 0]).float().mean().item() - CFG.person_mask_prob) < 0.02


def test_stage_two_trains_only_control_branch_injections_and_hints():
    generation = trained_generation()
    interaction = InteractionModule(generation).train()
    trainable = {id(p) for p in interaction.trainable_parameters()}
    frozen = {id(p) for p in generation.parameters()}
    assert trainable.isdisjoint(frozen)
    assert trainable | frozen == {id(p) for p in interaction.parameters()}
    assert all(p.requires_grad == (id(p) in trainable) for p in interaction.parameters())

    batch = inputs(1)
    hint, hint_mask = hints()
    optimizer = torch.optim.SGD(interaction.trainable_parameters(), lr=0.1)
    # Zero layers open one after another: the injections at step 1, then the joint attention's output
    # projection and the hint encoder's last layer, then what lies behind them.
    for _ in range(3):
        optimizer.zero_grad()
        interaction(**batch, hint=hint, hint_mask=hint_mask).square().mean().backward()
        assert all(p.grad is None for p in generation.parameters())
        optimizer.step()
    assert all(p.grad.abs().sum() > 0 for p in interaction.trainable_parameters())


def test_partner_frames_start_closed_and_read_each_frame_of_the_others_present():
    """The same-frame path starts at zero (stage 2 still begins exactly at the generation module) and
    trains; what it adds to target frame f is the mean over the others present of their frame f."""
    cfg = dataclasses.replace(CFG, partner_frames=True)
    generation = trained_generation(cfg)
    interaction = InteractionModule(generation).eval()
    batch = inputs(2)
    assert torch.equal(interaction(**batch), generation(**generation_inputs(batch)))
    assert {id(p) for p in interaction.partner.parameters()} <= {id(p) for p in interaction.trainable_parameters()}
    torch.nn.init.normal_(interaction.partner.weight)
    cond, present = batch["cond"], torch.ones_like(batch["cond_valid"])
    present[:, 1, :3] = False  # the second other is absent on the first 3 frames
    view = interaction.partner_view(cond, present)
    both = (interaction.partner(cond[:, 0]) + interaction.partner(cond[:, 1])) / 2
    torch.testing.assert_close(view[:, 3:], both[:, 3:])
    torch.testing.assert_close(view[:, :3], interaction.partner(cond[:, 0, :3]))
    moved = cond.clone()
    moved[:, :, 5] += 1.0
    changed = (interaction.partner_view(moved, present) - view).abs().sum(-1)
    assert changed[:, 5].min() > 0 and changed[:, [f for f in range(T) if f != 5]].max() == 0
    assert InteractionModule(trained_generation()).partner is None  # off by default, as earlier bundles are


def test_hints_act_only_on_hinted_frames_input():
    interaction = trained_interaction()
    batch = inputs(0)
    hint, hint_mask = hints()
    plain = interaction(**batch)
    assert torch.equal(interaction(**batch, hint=hint, hint_mask=torch.zeros_like(hint_mask)), plain)
    assert not torch.allclose(interaction(**batch, hint=hint, hint_mask=hint_mask), plain, atol=1e-3)
    # Uncontrolled slots are ignored, and a controlled joint at exactly 0 still counts as a target.
    garbage = hint.clone()
    garbage[..., 3:] = 7.0
    torch.testing.assert_close(
        interaction(**batch, hint=garbage, hint_mask=hint_mask), interaction(**batch, hint=hint, hint_mask=hint_mask)
    )
    assert not torch.allclose(interaction(**batch, hint=torch.zeros_like(hint), hint_mask=hint_mask), plain, atol=1e-3)


def test_no_nan_with_fully_padded_persons():
    interaction = trained_interaction().train()
    batch = inputs(2)
    batch["cond_valid"][:] = False  # every other person is padding
    batch["valid"][0] = False  # and so is the first sample's target
    hint, hint_mask = hints()
    out = interaction(**batch, hint=hint, hint_mask=hint_mask)
    assert torch.isfinite(out).all()
    out.square().mean().backward()
    assert all(torch.isfinite(p.grad).all() for p in interaction.trainable_parameters())
    assert torch.isfinite(interaction.generation(**generation_inputs(batch))).all()


def test_release_parameter_count():
    """154.6M = the release's denoiser: our generation module plus the second self-attention of each
    block, which the interactive blocks hold (see ModelConfig.release)."""
    with torch.device("meta"):  # shapes only: no memory, no initialisation time
        generation = GenerationModule(ModelConfig.release())
        interaction = InteractionModule(generation)
    count = lambda module: sum(p.numel() for p in module.parameters())  # noqa: E731
    release = count(generation) + sum(count(block.joint_attn) for block in interaction.blocks)
    assert abs(release - 154.6e6) < 0.1e6
    assert count(interaction) == count(generation) + sum(p.numel() for p in interaction.trainable_parameters())


# --- floating-point operation counts (model.config.denoiser_flops) against torch's FlopCounterMode ---

NON_SQUARE = ModelConfig(text_dim=16, d_model=48, n_blocks=3, n_heads=4, ff_dim=80, dropout=0.0, max_frames=40)


def counted_flops(module, **batch):
    """FlopCounterMode's total for one forward call. On CPU, F.scaled_dot_product_attention runs
    aten._scaled_dot_product_flash_attention_for_cpu, which FlopCounterMode has no formula for (it counts 0);
    the math backend spells attention out as the two bmm's of scores and weighted values, which it counts."""
    with torch.no_grad(), sdpa_kernel(SDPBackend.MATH), FlopCounterMode(display=False) as counter:
        module(**batch)
    return counter.get_total_flops()


def one_row(cfg, k, frames, device="cpu"):
    """A batch of 1 with k others and hints, as the service calls the interaction module."""
    batch = {key: value[:1].to(device) for key, value in inputs(k, frames).items()}
    hint, hint_mask = hints(frames)
    return dict(
        batch,
        text=torch.randn(1, cfg.text_dim, device=device),
        hint=hint[:1].to(device),
        hint_mask=hint_mask[:1].to(device),
    )


@pytest.mark.parametrize(
    "cfg, frames, device",
    [
        (CFG, T, "cpu"),
        (NON_SQUARE, T, "cpu"),
        (dataclasses.replace(NON_SQUARE, partner_frames=True), T, "cpu"),
        # the shipped size: shapes only, so full size is free
        (ModelConfig.cpu_default(), 80, "meta"),
    ],
)
def test_denoiser_flops_match_torch_flop_counter(cfg, frames, device):
    with torch.device(device):
        generation = GenerationModule(cfg).eval()
        interaction = InteractionModule(generation).eval()
    assert counted_flops(generation, **generation_inputs(one_row(cfg, 0, frames, device))) == denoiser_flops(
        cfg, frames, None
    )
    for k in (0, 1, 2):
        assert counted_flops(interaction, **one_row(cfg, k, frames, device)) == denoiser_flops(cfg, frames, k)


def test_default_cpu_attention_kernel_is_invisible_to_the_flop_counter():
    """Why counted_flops forces the math backend: with the default CPU kernel, FlopCounterMode sees only
    the Linears (or, should a later torch add a formula for the CPU kernel, everything)."""
    generation = GenerationModule(CFG).eval()
    with torch.no_grad(), FlopCounterMode(display=False) as counter:
        generation(**generation_inputs(one_row(CFG, 0, T)))
    attention = CFG.n_blocks * 4 * T * T * CFG.d_model  # scores and weighted values, 2 FLOP a multiply-add
    total = denoiser_flops(CFG, T, None)
    assert counter.get_total_flops() in (total - attention, total)


def test_request_flops_is_the_sum_of_its_denoiser_calls():
    for persons in (1, 2, 3):
        calls = [denoiser_flops(NON_SQUARE, T, None)] + [denoiser_flops(NON_SQUARE, T, k) for k in range(1, persons)]
        assert request_flops(NON_SQUARE, T, persons, steps=7) == 7 * 2 * sum(calls)
        # outside the guidance interval a step runs one row, not the pair
        assert request_flops(NON_SQUARE, T, persons, steps=7, guided_steps=2) == (2 * 2 + 5) * sum(calls)
    with pytest.raises(ValueError):
        request_flops(NON_SQUARE, T, 1, steps=7, guided_steps=8)


def test_partner_guidance_adds_a_generation_call_beside_each_interaction_call():
    generation = denoiser_flops(NON_SQUARE, T, None)
    for persons in (1, 2, 3):
        plain = request_flops(NON_SQUARE, T, persons, steps=7, guided_steps=2)
        partnered = request_flops(NON_SQUARE, T, persons, steps=7, guided_steps=2, partnered_steps=(1, 3))
        assert partnered - plain == (persons - 1) * (2 * 1 + 3) * generation  # the pair's rows, then single rows
    with pytest.raises(ValueError):
        request_flops(NON_SQUARE, T, 2, steps=7, partnered_steps=(4, 4))


def test_cpu_default_request_is_tens_of_gflop():
    """The figure ModelConfig.cpu_default quotes: 2 persons, 4 s (80 frames), 50 steps."""
    assert 10e9 < request_flops(ModelConfig.cpu_default(), 80, persons=2, steps=50) < 100e9
