import itertools
import json
from collections import Counter
from dataclasses import replace

import numpy as np
import pytest
import torch

from model.data.corpus.build import build_corpus
from model.features import (
    POSITIONS,
    features_to_joints,
    features_to_rotations,
    load_stats,
    mirror,
    mirror_text,
    motion_to_features,
    normalize,
)
from model.skeleton import JOINT_INDEX
from model.training import losses
from model.training.checkpoints import CHECKPOINTS, InitialWeights, load_checkpoint
from model.training.network import GenerationModule, InteractionModule
from model.training.train import (
    LOG_FILE,
    MODEL_CONFIGS,
    SOLVER,
    STAGE_LR,
    Example,
    ExampleDrawer,
    Scene,
    TrainConfig,
    condition_text,
    condition_texts,
    draw_hint_mask,
    draw_timesteps,
    load_training_data,
    loss_terms,
    make_batch,
    torch_denoiser,
    train,
)

torch.set_num_threads(1)
TINY = MODEL_CONFIGS["tiny"]()
# A few steps at a larger learning rate than the real run's, so 30 steps move the tiny model visibly.
FAST = TrainConfig(
    steps=30,
    batch=8,
    lr=2e-3,
    warmup_steps=0,
    log_every=1,
    val_every=10,
    val_batches=2,
    sample_prompts=2,
    sample_steps=5,
    threads=1,
)


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("corpus")
    build_corpus(root, 32, seed=0, workers=1, progress=False)
    return root


@pytest.fixture(scope="module")
def data(corpus):
    return load_training_data(corpus, TINY, FAST)


def read_log(run_dir):
    return [json.loads(line) for line in (run_dir / LOG_FILE).read_text().splitlines()]


def events(log, event, stage):
    return [r for r in log if r["event"] == event and r["stage"] == stage]


# ---------------------------------------------------------------- pieces
def mirror_by_kinematics(features):
    """The definition: mirror the joints and rotations (features.mirror), recompute the features."""
    local = features_to_rotations(features)
    rotations = np.concatenate([np.broadcast_to(np.eye(3), (len(local), 1, 3, 3)), local], axis=1)
    return motion_to_features(*mirror(features_to_joints(features), rotations), 20)


def test_feature_mirror_matches_mirroring_the_skeleton(data):
    checked = 0
    for scene in data.train[:6]:
        for z in scene.persons:
            raw = z * data.std + data.mean
            expected = normalize(mirror_by_kinematics(raw), data.mean, data.std)
            np.testing.assert_allclose(data.mirror(z), expected, atol=2e-4)
            np.testing.assert_allclose(data.mirror(data.mirror(z)), z, atol=2e-4)
            checked += 1
    assert checked >= 8
    assert not np.allclose(data.mirror(z), z, atol=0.1)


def test_batches_share_k_and_cover_one_to_three_others(data):
    scenes = data.train
    assert max(len(s.persons) for s in scenes) == 4  # the corpus has 4-person groups
    drawer, rng = ExampleDrawer("2", scenes, FAST), np.random.default_rng(0)
    seen = Counter()
    for _ in range(60):
        batch = drawer.draw_batch(rng, 8)
        ks = {len(e.others) for e in batch}
        assert len(ks) == 1
        seen[ks.pop()] += 1
        for e in batch:
            assert e.target not in e.others and len(set(e.others)) == len(e.others)
            assert max(e.others) < len(scenes[e.scene].persons)
    assert set(seen) == {1, 2, 3} and seen[1] > seen[3]
    spatial = ExampleDrawer("spatial", scenes, FAST)
    batches = [spatial.draw_batch(rng, 8) for _ in range(40)]
    assert any(len(b[0].others) == 0 for b in batches) and any(len(b[0].others) > 0 for b in batches)
    hinted = np.mean([e.hinted for b in batches for e in b])
    mirrored = np.mean([e.mirrored for b in batches for e in b])
    assert 0.6 < hinted < 0.95 and 0.35 < mirrored < 0.65


def test_hint_masks_pick_few_joints_at_some_frames():
    rng = np.random.default_rng(0)
    for _ in range(50):
        mask = draw_hint_mask(rng, 30)
        joints = np.flatnonzero(mask.any(0))
        assert 1 <= len(joints) <= 3 and mask.any()
        assert (mask[:, joints] == mask[:, joints[:1]]).all()  # the chosen joints share the keyframes


def test_condition_text_is_the_mean_and_a_single_text_gives_its_embedding(data):
    table = data.texts
    scene = next(s for s in data.train if len(s.persons) >= 2)
    both = condition_text(table, condition_texts(scene, 1, 0, scene_as_person=False))
    np.testing.assert_allclose(both, (table[scene.person_texts[1][0]] + table[scene.scene_texts[0]]) / 2)
    alone = condition_text(table, condition_texts(scene, 1, 0, scene_as_person=True))
    np.testing.assert_allclose(alone, table[scene.scene_texts[0]])


def test_make_batch_crops_pads_mirrors_noises_and_hints(data):
    source = next(s for s in data.train if mirror_text(s.person_texts[0][0]) != s.person_texts[0][0])
    scenes = [Scene([p[:30] for p in source.persons], source.scene_texts, source.person_texts), data.train[2]]
    examples = [Example(scene=0, target=0, hinted=True, mirrored=True), Example(scene=1, target=0, hinted=True)]
    cfg, t = replace(FAST, crop_frames=40, text_dropout=0.0, scene_as_person_text=0.0), np.array([3, 900])
    batch = make_batch(examples, scenes, data, np.random.default_rng(0), cfg, t)
    assert batch["x0"].shape[1] == 40 and batch["valid"][0].sum() == 30 and batch["valid"][1].all()
    assert (batch["x0"][0, 30:] == 0).all() and not batch["hint_mask"][0, 30:].any()
    np.testing.assert_allclose(batch["x0"][0, :30].numpy(), data.mirror(source.persons[0][:30]))
    texts = [mirror_text(source.person_texts[0][0]), mirror_text(source.scene_texts[0])]
    np.testing.assert_allclose(batch["text"][0].numpy(), (data.texts[texts[0]] + data.texts[texts[1]]) / 2)
    # x_t = sqrt(a_t) x0 + sqrt(1 - a_t) noise with each sample's own t: the implied noise is standard.
    a = torch.from_numpy(SOLVER.alphas_cumprod[t]).float()[:, None, None]
    noise = (batch["x_t"] - a.sqrt() * batch["x0"]) / (1 - a).sqrt()
    assert all(0.9 < noise[i].std() < 1.1 and abs(noise[i].mean()) < 0.05 for i in range(2))
    hinted = batch["hint_mask"].repeat_interleave(3, -1)
    assert (batch["hint"][~hinted] == 0).all()
    assert torch.equal(batch["hint"][hinted], batch["x0"][..., POSITIONS][hinted])


def test_sided_mirroring_keeps_the_corpus_side_of_texts_that_name_none(data):
    """A text with no side word mirrors to itself, so mirroring its clip would teach the model the
    other side for the same words (a left-handed handshake half of the time)."""

    def one_text(scene: Scene) -> Scene:  # a single text line, so the chosen text is known
        return Scene([p[:20] for p in scene.persons], scene.scene_texts[:1], [t[:1] for t in scene.person_texts])

    def names_a_side(scene: Scene) -> bool:
        return any(mirror_text(t) != t for t in scene.scene_texts[:1] + scene.person_texts[0][:1])

    sided = one_text(next(s for s in data.train if names_a_side(s)))
    plain = one_text(next(s for s in data.train if not names_a_side(s)))
    examples = [Example(scene=0, target=0, mirrored=True), Example(scene=1, target=0, mirrored=True)]
    cfg = replace(FAST, mirror="sided", text_dropout=0.0, scene_as_person_text=0.0)
    batch = make_batch(examples, [sided, plain], data, np.random.default_rng(0), cfg, np.array([3, 3]))
    np.testing.assert_allclose(batch["x0"][0].numpy(), data.mirror(sided.persons[0]))
    np.testing.assert_allclose(batch["x0"][1].numpy(), plain.persons[0])
    texts = [mirror_text(sided.person_texts[0][0]), mirror_text(sided.scene_texts[0])]
    np.testing.assert_allclose(batch["text"][0].numpy(), (data.texts[texts[0]] + data.texts[texts[1]]) / 2)
    everything = make_batch(examples, [sided, plain], data, np.random.default_rng(0), replace(cfg, mirror="all"))
    np.testing.assert_allclose(everything["x0"][1].numpy(), data.mirror(plain.persons[0]))
    drawer, rng = ExampleDrawer("1", data.train, replace(FAST, mirror="none")), np.random.default_rng(0)
    assert not any(drawer.draw(rng).mirrored for _ in range(50))
    with pytest.raises(ValueError, match="mirror is one of all, sided, none"):
        replace(FAST, mirror="left")


def test_windows_from_the_middle_of_a_clip_begin_canonical(data):
    """Every training window starts as a generated motion does: person 1 at the origin facing +Z, the
    other persons moved with them (their distances kept)."""
    index = max(range(len(data.train)), key=lambda i: len(data.train[i].persons) * 1000 + len(data.train[i].persons[0]))
    scene = data.train[index]
    cfg = replace(FAST, crop_frames=len(scene.persons[0]) // 2)
    examples = [Example(scene=index, target=1, others=(0,)) for _ in range(8)]
    batch = make_batch(examples, data.train, data, np.random.default_rng(1), cfg)
    joints = features_to_joints(batch["cond"][:, 0].numpy() * data.std + data.mean)
    np.testing.assert_allclose(joints[:, 0, 0, [0, 2]], 0.0, atol=1e-4)
    hips = joints[:, 0, JOINT_INDEX["left_hip"]] - joints[:, 0, JOINT_INDEX["right_hip"]]
    assert (hips[:, 0] > 0).all() and np.abs(hips[:, 2]).max() < 0.05  # left hip on +X: facing +Z
    target = features_to_joints(batch["x0"].numpy() * data.std + data.mean)
    apart = np.linalg.norm(target[:, :, 0] - joints[:, :, 0], axis=-1)  # (8, window) pelvis distances
    first, second = (features_to_joints(p * data.std + data.mean)[:, 0] for p in scene.persons[:2])
    whole_clip = np.linalg.norm(second - first, axis=-1)
    windows = np.lib.stride_tricks.sliding_window_view(whole_clip, apart.shape[1])
    assert all(np.abs(windows - row).max(axis=1).min() < 1e-4 for row in apart)  # some window of the clip


def test_torch_denoiser_returns_conditional_and_unconditional_halves():
    torch.manual_seed(0)
    model = GenerationModule(TINY)
    for p in model.parameters():  # off the zero init, so the text matters
        p.data.normal_(0, 0.1)
    model.eval()
    text, valid = torch.randn(2, TINY.text_dim), torch.ones(2, 12, dtype=torch.bool)
    x_t, t = np.random.default_rng(0).standard_normal((2, 12, 262)).astype(np.float32), np.array([5, 500])
    cond, uncond = torch_denoiser(model, text, valid)(x_t, t)
    with torch.no_grad():
        expected = model(torch.from_numpy(x_t), torch.from_numpy(t), text, valid).numpy()
        expected_uncond = model(torch.from_numpy(x_t), torch.from_numpy(t), torch.zeros_like(text), valid).numpy()
    np.testing.assert_allclose(cond, expected, atol=1e-5)
    np.testing.assert_allclose(uncond, expected_uncond, atol=1e-5)
    assert not np.allclose(cond, uncond, atol=1e-3)


def test_schedule_warms_up_then_decays_to_its_floor():
    cfg = TrainConfig(steps=1000, lr=1e-3, warmup_steps=100, lr_floor=0.1)
    rates = [cfg.learning_rate(step, 0.0) for step in range(1001)]
    assert rates[0] == pytest.approx(1e-5) and max(rates) == pytest.approx(rates[99], rel=1e-3)
    assert rates[99] > 0.97e-3 and rates[-1] == pytest.approx(1e-4)
    assert all(a >= b for a, b in zip(rates[99:], rates[100:]))  # no rise after the warm-up
    assert replace(cfg, lr_floor=0.0).learning_rate(1000, 0.0) == pytest.approx(0.0, abs=1e-12)


def test_timestep_power_leans_toward_noisy_steps_within_the_chain():
    rng = np.random.default_rng(0)
    uniform, noisy = draw_timesteps(rng, 20000, 1.0), draw_timesteps(rng, 20000, 0.5)
    for t in (uniform, noisy):
        assert t.min() >= 0 and t.max() <= SOLVER.num_train_steps - 1 and t.dtype == np.int64
    assert abs(uniform.mean() - 500) < 15
    assert abs(noisy.mean() - 667) < 15  # E[u^0.5] = 2/3
    assert np.mean(noisy >= 500) > 0.7


def test_interaction_terms_reach_the_noisy_samples_only_up_to_their_bound(data):
    """At t = 900 the geometric terms are off (t <= 700), and so are the interaction terms by default;
    interaction_max_t moves their bound alone."""
    rng = np.random.default_rng(0)
    examples = ExampleDrawer("2", data.train, FAST).draw_batch(rng, 4)
    batch = make_batch(examples, data.train, data, rng, FAST, np.full(4, 900))
    model = InteractionModule(GenerationModule(TINY))
    mean, std = torch.from_numpy(data.mean), torch.from_numpy(data.std)
    with torch.no_grad():
        default, below, at = (
            loss_terms(model, batch, mean, std, "2", **bound)
            for bound in ({}, {"interaction_max_t": 899}, {"interaction_max_t": 900})
        )
    for terms in (default, below, at):
        assert terms["velocity"] == 0 and terms["pose"] == 0 and terms["reconstruction"] > 0
    assert default["reach"] == below["reach"] == 0 and default["distance_map"] == 0
    assert at["reach"] > 0
    with pytest.raises(ValueError, match="a timestep"):
        replace(FAST, interaction_max_t=SOLVER.num_train_steps)


def test_loss_weights_weight_the_trained_loss(corpus, tmp_path):
    """The logged total is the configured weights' sum of the logged terms."""
    weights = replace(losses.LossWeights(), velocity=0.0, body_shape=1.0)
    cfg = replace(FAST, steps=2, val_every=2, log_every=1, loss_weights=weights)
    train(corpus, tmp_path, stages=("1",), model_config=TINY, cfg=cfg, progress=False)
    for record in events(read_log(tmp_path), "train", "1"):
        terms = {name: torch.tensor(value) for name, value in record.items() if hasattr(weights, name)}
        assert "velocity" in terms and record["loss"] == pytest.approx(weights.total(terms).item(), rel=1e-5)
    assert load_checkpoint(tmp_path / CHECKPOINTS["1"])["train_config"]["loss_weights"]["velocity"] == 0.0


# ---------------------------------------------------------------- end to end
def test_three_stages_lower_the_loss_and_write_checkpoints_and_log(corpus, tmp_path):
    run = tmp_path / "run"
    train(corpus, run, model_config=TINY, cfg=FAST, progress=False)
    log = read_log(run)
    for stage, name in CHECKPOINTS.items():
        checkpoint = load_checkpoint(run / name)
        assert checkpoint["step"] == 30 and checkpoint["finished"] and checkpoint["stage"] == stage
        assert checkpoint["model_config"]["text_dim"] == 384
        np.testing.assert_array_equal(checkpoint["mean"].numpy(), load_stats(corpus / "stats.npz")[0])
        assert [r["step"] for r in events(log, "train", stage)] == list(range(1, 31))
        val = events(log, "val", stage)
        assert [r["step"] for r in val] == [0, 10, 20, 30]
        (figures,) = events(log, "sample", stage)
        assert 0 <= figures["foot_skating"] <= 1 and np.isfinite(figures["bone_length_error"])
    assert {"distance_map", "joint_affinity"} <= set(events(log, "train", "2")[0])
    assert "hint_error" in events(log, "sample", "spatial")[0]
    # Validation batches are fixed (examples, noise, timesteps), so their loss is comparable: it falls.
    # Stage 2 learns slower (its signal is the interaction terms of a handful of touching pairs).
    for stage, margin in (("1", 0.9), ("2", 0.97)):
        val = [r["loss"] for r in events(log, "val", stage)]
        assert val[-1] < margin * val[0], (stage, val)
    train_loss = [r["loss"] for r in events(log, "train", "1")]
    assert np.mean(train_loss[-10:]) < 0.9 * np.mean(train_loss[:10]), train_loss
    with pytest.raises(FileExistsError):
        train(corpus, run, stages=("1",), model_config=TINY, cfg=FAST, progress=False)


def test_resume_after_a_time_budget_continues_exactly(corpus, tmp_path):
    """Stop each stage half-way on a time budget, resume it, and get the uninterrupted run's losses
    and weights (optimiser state, data stream and torch RNG - the masking module - all restored).
    Records average 3 steps."""
    cfg = replace(FAST, steps=12, val_every=4, log_every=3)
    whole, split = tmp_path / "whole", tmp_path / "split"
    train(corpus, whole, model_config=TINY, cfg=cfg, progress=False)
    for stage in CHECKPOINTS:
        # A fake clock, one second a step: a 6-second budget stops the stage after step 6.
        train(
            corpus,
            split,
            stages=(stage,),
            model_config=TINY,
            cfg=replace(cfg, minutes=0.1),
            clock=itertools.count().__next__,
            progress=False,
        )
        assert load_checkpoint(split / CHECKPOINTS[stage])["step"] == 6
        train(corpus, split, stages=(stage,), model_config=TINY, cfg=cfg, resume=True, progress=False)
        records = {name: events(read_log(name), "train", stage) for name in (whole, split)}
        assert [r["step"] for r in records[split]] == [3, 6, 9, 12]
        for a, b in zip(records[whole], records[split]):
            assert a.keys() == b.keys()
            numbers = [k for k in a if k not in ("event", "stage", "elapsed")]
            np.testing.assert_allclose([b[k] for k in numbers], [a[k] for k in numbers], rtol=1e-5)
        a, b = load_checkpoint(whole / CHECKPOINTS[stage]), load_checkpoint(split / CHECKPOINTS[stage])
        assert b["step"] == 12
        for key in a["model"]:
            torch.testing.assert_close(a["model"][key], b["model"][key])


def test_ema_weights_are_served_and_resume_exactly(corpus, tmp_path):
    """With ema_decay the checkpoint's model is the moving average (what validation, the next stage and
    the export read), the optimiser's weights ride along, and a resumed run ends where a whole one does."""
    cfg = replace(FAST, steps=8, val_every=4, log_every=4, ema_decay=0.5)
    whole, split = tmp_path / "whole", tmp_path / "split"
    train(corpus, whole, stages=("1",), model_config=TINY, cfg=cfg, progress=False)
    checkpoint = load_checkpoint(whole / CHECKPOINTS["1"])
    assert checkpoint["ema_updates"] == 8
    differs = [
        not torch.equal(checkpoint["model"][k], checkpoint["trained_model"][k])
        for k in checkpoint["model"]
        if checkpoint["model"][k].is_floating_point()
    ]
    assert any(differs)  # an average of the trajectory, not its last point
    train(
        corpus,
        split,
        stages=("1",),
        model_config=TINY,
        cfg=replace(cfg, minutes=0.1),
        clock=itertools.count().__next__,
        progress=False,
    )  # stopped after step 6
    train(corpus, split, stages=("1",), model_config=TINY, cfg=cfg, resume=True, progress=False)
    resumed = load_checkpoint(split / CHECKPOINTS["1"])
    for key in checkpoint["model"]:
        torch.testing.assert_close(resumed["model"][key], checkpoint["model"][key])
        torch.testing.assert_close(resumed["trained_model"][key], checkpoint["trained_model"][key])


def initial_weights(corpus) -> InitialWeights:
    """Trained-looking weights to start from: random modules, every parameter moved off its initial value."""
    torch.manual_seed(1)
    generation, interaction = GenerationModule(TINY), InteractionModule(GenerationModule(TINY))
    with torch.no_grad():
        for p in [*generation.parameters(), *interaction.parameters()]:
            p.add_(torch.randn_like(p) * 0.1)
    mean, std = load_stats(corpus / "stats.npz")
    return InitialWeights(
        TINY,
        generation.state_dict(),
        interaction.state_dict(),
        mean,
        std,
        {"bundle": "elsewhere", "content_sha256": "0" * 64},
    )


def test_stages_1_and_2_start_from_initial_weights(corpus, tmp_path):
    """At a learning rate of 0 nothing moves: stage 1 is the initial generation module, stage 2 its
    control branch on top of this run's stage 1, and every checkpoint names where it started."""
    initial = initial_weights(corpus)
    train(
        corpus,
        tmp_path,
        stages=("1", "2", "spatial"),
        cfg=replace(FAST, steps=2, lr=0.0),
        progress=False,
        initial=initial,
    )
    stage1, stage2 = (load_checkpoint(tmp_path / CHECKPOINTS[stage]) for stage in ("1", "2"))
    for key, value in initial.generation.items():
        torch.testing.assert_close(stage1["model"][key], value, rtol=0, atol=0)
        torch.testing.assert_close(stage2["model"]["generation." + key], value, rtol=0, atol=0)
    for key, value in initial.interaction.items():
        if not key.startswith("generation."):
            torch.testing.assert_close(stage2["model"][key], value, rtol=0, atol=0)
    for stage in CHECKPOINTS:
        assert load_checkpoint(tmp_path / CHECKPOINTS[stage])["init_from"] == initial.source
    scratch = tmp_path / "scratch"
    train(corpus, scratch, stages=("1",), model_config=TINY, cfg=replace(FAST, steps=2), progress=False)
    assert load_checkpoint(scratch / CHECKPOINTS["1"])["init_from"] is None


def test_a_run_from_initial_weights_keeps_their_feature_statistics(corpus, tmp_path):
    """The weights are only meaningful in the features they were trained on: a corpus with other
    statistics (a wider one) is normalised with the initial weights' statistics, which the checkpoint
    (and so the exported bundle) keeps."""
    initial = initial_weights(corpus)
    moved = replace(initial, mean=initial.mean + 0.01, std=initial.std * 1.5)
    train(corpus, tmp_path, stages=("1",), cfg=replace(FAST, steps=2), progress=False, initial=moved)
    checkpoint = load_checkpoint(tmp_path / CHECKPOINTS["1"])
    np.testing.assert_allclose(np.asarray(checkpoint["mean"]), moved.mean)
    np.testing.assert_allclose(np.asarray(checkpoint["std"]), moved.std)


def test_a_run_from_initial_weights_may_add_partner_frames_only(corpus, tmp_path):
    initial = initial_weights(corpus)
    with pytest.raises(ValueError, match="partner_frames only"):
        train(
            corpus,
            tmp_path,
            stages=("1",),
            model_config=replace(TINY, d_model=64),
            cfg=replace(FAST, steps=2),
            progress=False,
            initial=initial,
        )
    train(
        corpus,
        tmp_path,
        stages=("1", "2"),
        model_config=replace(TINY, partner_frames=True),
        cfg=replace(FAST, steps=2, lr=0.0),
        progress=False,
        initial=initial,
    )
    stage2 = load_checkpoint(tmp_path / CHECKPOINTS["2"])
    assert stage2["model_config"]["partner_frames"]
    assert not stage2["model"]["partner.weight"].any()  # zero-initialised, and nothing moved at lr 0


def test_cli_train_runs_a_stage_and_refuses_an_open_ended_run(corpus, tmp_path):
    from service.cli import main

    args = [
        "train",
        "--corpus",
        str(corpus),
        "--out",
        str(tmp_path),
        "--config",
        "tiny",
        "--batch",
        "4",
        "--threads",
        "1",
        "--stage",
        "1",
    ]
    with pytest.raises(SystemExit):
        main(args)  # neither --steps nor --minutes
    assert main(args + ["--steps", "3"]) == 0
    checkpoint = load_checkpoint(tmp_path / CHECKPOINTS["1"])
    assert checkpoint["step"] == 3 and checkpoint["train_config"]["lr"] == STAGE_LR["1"]  # no --lr: the stage's own
    assert main(args + ["--steps", "5", "--resume", "--lr", "5e-4"]) == 0
    checkpoint = load_checkpoint(tmp_path / CHECKPOINTS["1"])
    assert checkpoint["step"] == 5 and checkpoint["train_config"]["lr"] == 5e-4
    with pytest.raises(SystemExit, match="the terms are"):
        main(args + ["--steps", "3", "--loss-weight", "speed=3"])
    with pytest.raises(SystemExit, match="a timestep, 0 to 999"):
        main(args + ["--steps", "3", "--interaction-max-t", "1000"])
    with pytest.raises(SystemExit, match="mirror is one of"):
        main(args + ["--steps", "3", "--mirror", "left"])
    with pytest.raises(SystemExit, match="multiple of n_heads"):
        main(args + ["--steps", "3", "--d-model", "33"])
    with pytest.raises(SystemExit, match="takes the bundle's network"):
        main(args + ["--steps", "3", "--init-from", "bundle"])  # --config tiny is not the bundle's
    with pytest.raises(SystemExit, match="freemotion train: no model bundle"):
        main(
            [
                "train",
                "--corpus",
                str(corpus),
                "--out",
                str(tmp_path / "other"),
                "--steps",
                "3",
                "--init-from",
                str(tmp_path / "no_bundle"),
            ]
        )


def test_cli_train_sets_the_recipe_and_the_network_size(corpus, tmp_path):
    from service.cli import main

    assert (
        main(
            [
                "train",
                "--corpus",
                str(corpus),
                "--out",
                str(tmp_path),
                "--config",
                "tiny",
                "--batch",
                "4",
                "--threads",
                "1",
                "--stage",
                "1",
                "--steps",
                "2",
                "--warmup",
                "50",
                "--lr-floor",
                "0.2",
                "--timestep-power",
                "0.5",
                "--loss-weight",
                "velocity=3",
                "--loss-weight",
                "foot_contact=1",
                "--d-model",
                "48",
                "--blocks",
                "3",
                "--ff-dim",
                "96",
                "--text-gain",
                "4",
                "--interaction-max-t",
                "999",
                "--mirror",
                "sided",
            ]
        )
        == 0
    )
    checkpoint = load_checkpoint(tmp_path / CHECKPOINTS["1"])
    recipe, size = checkpoint["train_config"], checkpoint["model_config"]
    assert (recipe["warmup_steps"], recipe["lr_floor"], recipe["timestep_power"]) == (50, 0.2, 0.5)
    assert (recipe["loss_weights"]["velocity"], recipe["loss_weights"]["foot_contact"]) == (3.0, 1.0)
    assert recipe["interaction_max_t"] == 999 and recipe["mirror"] == "sided"
    assert recipe["loss_weights"]["body_shape"] == losses.LossWeights().body_shape
    assert (size["d_model"], size["n_blocks"], size["ff_dim"], size["text_gain"]) == (48, 3, 96, 4.0)
    assert checkpoint["model"]["embed.motion.weight"].shape == (48, size["feature_dim"])
