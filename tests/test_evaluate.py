import json
import shutil
from collections import defaultdict
from dataclasses import replace

import numpy as np
import pytest
import torch

from model import evaluate as ev
from model.corpus.build import build_corpus
from model.evaluator import EvaluatorConfig, load_evaluator, train_evaluator
from model.metrics import frechet_distance
from model.probes import PROBES
from model.train import CHECKPOINTS, HINT_JOINTS, MODEL_CONFIGS, TextTable, TrainConfig, train

torch.set_num_threads(1)
TINY = MODEL_CONFIGS["tiny"]()
FAST = TrainConfig(steps=100, batch=8, lr=2e-3, warmup_steps=0, log_every=5, val_every=100, val_batches=1,
                   sample_prompts=1, sample_steps=2, threads=1)
HELD_OUT = 24  # test and val clips per person count 1 and 2 (the writer's 5 % would give four or five)
CFG = ev.EvalConfig(seeds=1, clips=HELD_OUT, spatial_clips=4, group_clips=2, steps=10, batch=8,
                    r_precision_batch=4, mm_prompts=2, mm_generations=2, probe_seconds=2.0, threads=1)
quiet = lambda message: None  # noqa: E731


def resplit(corpus):
    """Held-out sets large enough for R-precision batches and FID: HELD_OUT test and val clips of 1
    and of 2 persons, group_clips test clips of 3 and of 4, the rest train."""
    rows = [line.split("\t") for line in (corpus / "clips.tsv").read_text().splitlines()[1:]]
    by_persons = defaultdict(list)
    for clip_id, _, persons, _ in rows:
        by_persons[int(persons)].append(clip_id)
    splits = defaultdict(list)
    for persons, ids in by_persons.items():
        test = HELD_OUT if persons <= 2 else CFG.group_clips
        val = HELD_OUT if persons <= 2 else 0
        assert len(ids) > test + val, (persons, len(ids))
        splits["test"] += ids[:test]
        splits["val"] += ids[test:test + val]
        splits["train"] += ids[test + val:]
    for name, ids in splits.items():
        (corpus / "split" / f"{name}.txt").write_text("".join(f"{i}\n" for i in sorted(ids)))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    corpus, run = tmp_path_factory.mktemp("eval_corpus"), tmp_path_factory.mktemp("eval_run")
    build_corpus(corpus, 160, seed=0, workers=1, progress=False)
    resplit(corpus)
    train(corpus, run, model_config=TINY, cfg=FAST, progress=False)
    evaluator = run / "evaluator.pt"
    # Fewer embedding dimensions than held-out clips, so that FID's covariances are estimable.
    config = replace(EvaluatorConfig.tiny(), embed_dim=8)
    train_evaluator(corpus, evaluator, steps=40, batch=16, config=config, lr=2e-3, eval_every=40, log=quiet)
    return corpus, run, evaluator


@pytest.fixture(scope="module")
def results(trained):
    return ev.evaluate(*trained, CFG, log=quiet)


def all_values(rows):
    return [v for row in rows.values() for metric in row.values() for v in metric["values"]]


# ---------------------------------------------------------------- 1. text-to-motion
def test_text_to_motion_rows_are_sane(results):
    assert list(results["single"]["rows"]) == [ev.REAL, ev.FULL]  # one person: full model = generation module
    assert list(results["pair"]["rows"]) == [ev.REAL, ev.GENERATION_ONLY, ev.FULL, ev.PARALLEL]
    for part in ("single", "pair"):
        rows = results[part]["rows"]
        assert results[part]["clips"] == HELD_OUT and results[part]["reference_clips"] == HELD_OUT
        assert np.isfinite(all_values(rows)).all()
        for name, row in rows.items():
            top = [row[f"r_precision_top{k}"]["mean"] for k in (1, 2, 3)]
            assert 0 <= top[0] <= top[1] <= top[2] <= 1
            assert row["fid"]["mean"] >= 0 and row["diversity"]["mean"] > 0 and row["mm_dist"]["mean"] > 0
            assert ("mmodality" in row) == (name != ev.REAL)
            assert len(row["fid"]["values"]) == CFG.seeds


def test_real_fid_is_small_next_to_noise(trained, results):
    """Real's FID (test clips against val clips) is the floor; motions of pure noise are far above it."""
    corpus, run_dir, evaluator_path = trained
    run, evaluator = ev.load_run(run_dir), load_evaluator(evaluator_path)
    rng = np.random.default_rng(0)
    for part, persons in (("single", 1), ("pair", 2)):
        reference = ev.first_clips(corpus, "val", {persons: HELD_OUT}, run)[persons]
        test = ev.first_clips(corpus, "test", {persons: HELD_OUT}, run)[persons]
        noise = [ev.raw(run, [rng.standard_normal(p.shape).astype(np.float32) for p in s.persons]) for s in test]
        noise_fid = frechet_distance(evaluator.embed_motion(noise),
                                     evaluator.embed_motion([ev.raw(run, s.persons) for s in reference]))
        assert results[part]["rows"][ev.REAL]["fid"]["mean"] < 0.5 * noise_fid, part


# ---------------------------------------------------------------- generation
def test_recursion_conditions_person_k_on_the_persons_before(trained):
    corpus, run_dir, _ = trained
    run = ev.load_run(run_dir)
    table_texts = np.random.default_rng(1).standard_normal((3, TINY.text_dim)).astype(np.float32)
    texts, frames = [[table_texts[0], table_texts[1]], [table_texts[2]]], [20, 15]
    first = ev.generate_scenes(run, texts, frames, np.random.default_rng(5), CFG)
    assert [len(s) for s in first] == [2, 1] and [m.shape for m in first[0]] == [(20, 262), (20, 262)]
    again = ev.generate_scenes(run, texts, frames, np.random.default_rng(5), CFG)
    np.testing.assert_array_equal(first[0][1], again[0][1])  # deterministic for a seed
    changed = ev.generate_scenes(run, [[table_texts[2], table_texts[1]], [table_texts[2]]], frames,
                                 np.random.default_rng(5), CFG)
    # Same noise, another person 1: person 2 reacts to it through the interaction module...
    assert not np.allclose(changed[0][1], first[0][1], atol=1e-4)
    alone = ev.generate_independently(run, texts, frames, np.random.default_rng(5), CFG)
    alone_changed = ev.generate_independently(run, [[table_texts[2], table_texts[1]], [table_texts[2]]], frames,
                                              np.random.default_rng(5), CFG)
    # ...while the generation module alone draws person 2 the same whatever person 1 is.
    np.testing.assert_allclose(alone_changed[0][1], alone[0][1], atol=1e-5)


def test_parallel_mode_conditions_every_person_on_the_others(trained):
    corpus, run_dir, _ = trained
    run = ev.load_run(run_dir)
    vectors = np.random.default_rng(2).standard_normal((4, TINY.text_dim)).astype(np.float32)
    texts, frames = [[vectors[0], vectors[1]], [vectors[2]], [vectors[0], vectors[1], vectors[3]]], [20, 15, 12]
    scenes = ev.generate_scenes_parallel(run, texts, frames, np.random.default_rng(5), CFG)
    assert [[m.shape for m in s] for s in scenes] == [[(20, 262)] * 2, [(15, 262)], [(12, 262)] * 3]
    assert all(np.isfinite(m).all() for s in scenes for m in s)
    again = ev.generate_scenes_parallel(run, texts, frames, np.random.default_rng(5), CFG)
    np.testing.assert_array_equal(again[2][2], scenes[2][2])
    # Another person 2 in the 2-person scene changes person 1 too: in lockstep, everyone reacts to everyone.
    changed = ev.generate_scenes_parallel(run, [[vectors[0], vectors[3]], *texts[1:]], frames,
                                          np.random.default_rng(5), CFG)
    assert not np.allclose(changed[0][0], scenes[0][0], atol=1e-4)


def test_hints_are_a_trajectory_or_sparse_keyframes():
    joints = [np.zeros((30, 22, 3)) for _ in range(6)]
    for i, (kind, mask) in enumerate(ev.draw_hints(joints, CFG)):
        if i % 2 == 0:
            assert kind == ev.TRAJECTORY and mask[:, 0].all() and mask.sum() == 30
        else:
            (joint,) = np.flatnonzero(mask.any(0))
            assert kind == ev.KEYFRAMES and joint in HINT_JOINTS and mask.sum() == CFG.keyframes


# ---------------------------------------------------------------- 2. spatial control
def test_explicit_guidance_lowers_the_target_error(results):
    for part, person in (("spatial_single", 1), ("spatial_pair", 2)):
        spatial = results[part]
        assert spatial["person"] == person and "note" not in spatial
        assert set(spatial["rows"]) == {ev.TRAJECTORY, ev.KEYFRAMES}
        for kind, rows in spatial["rows"].items():
            assert list(rows) == [ev.REAL, ev.IMPLICIT, ev.EXPLICIT, ev.BOTH]
            assert np.isfinite(all_values(rows)).all()
            error = {name: rows[name]["average_error"]["mean"] for name in (ev.IMPLICIT, ev.EXPLICIT, ev.BOTH)}
            # A tiny model's x0 barely follows x_t, so corrections of early steps fade; the last steps'
            # still pull every controlled joint by up to 0.2 m.
            assert error[ev.EXPLICIT] < error[ev.IMPLICIT] - 0.1, (part, kind, error)
            assert error[ev.BOTH] < error[ev.IMPLICIT] - 0.1, (part, kind, error)
            for name in error:
                for threshold in ("0.2", "0.5"):
                    assert 0 <= rows[name][f"location_error_{threshold}"]["mean"] <= 1
                assert rows[name]["trajectory_error_0.2"]["mean"] >= rows[name]["trajectory_error_0.5"]["mean"]
            assert 0 <= rows[ev.REAL]["foot_skating"]["mean"] <= 1


def test_without_spatial_checkpoint_implicit_rows_are_skipped(trained, tmp_path):
    corpus, run_dir, _ = trained
    for stage in ("1", "2"):
        shutil.copy(run_dir / CHECKPOINTS[stage], tmp_path / CHECKPOINTS[stage])
    run = ev.load_run(tmp_path)
    assert not run.hinted and set(run.checkpoints) == {"1", "2"}
    scenes = ev.first_clips(corpus, "test", {1: 2}, run)[1]
    spatial = ev.spatial_control(run, TextTable(corpus, scenes, with_mirror=False), scenes, 0, range(1),
                                 replace(CFG, steps=2))
    assert "spatial.pt" in spatial["note"]
    assert all(list(rows) == [ev.REAL, ev.EXPLICIT] for rows in spatial["rows"].values())
    (tmp_path / CHECKPOINTS["1"]).unlink()
    with pytest.raises(FileNotFoundError, match="stage1.pt"):
        ev.load_run(tmp_path)


# ---------------------------------------------------------------- 3, 4 and the report
def test_groups_and_probes(results):
    assert set(results["groups"]) == {"3", "4"}
    for group in results["groups"].values():
        assert group["clips"] == CFG.group_clips
        assert 0 <= group[ev.REAL] <= 1 and 0 <= group[ev.FULL]["mean"] <= 1 and 0 <= group[ev.PARALLEL]["mean"] <= 1
    for part in ("probes", "probes_parallel"):
        assert [row["name"] for row in results[part]] == [p.name for p in PROBES]
        assert all(row["trials"] == CFG.seeds and 0 <= row["pass_rate"] <= 1 for row in results[part])


def test_report_and_checkpoint_figures(results):
    assert {stage: c["step"] for stage, c in results["checkpoints"].items()} == dict.fromkeys(CHECKPOINTS, FAST.steps)
    assert results["interaction_checkpoint"] == "spatial"
    report = ev.format_report(results)
    for title in ("Checkpoints", "Text-to-motion, single person", "Text-to-motion, two persons",
                  "Spatial control, single person", "Groups", "Semantic probes", "Wall time"):
        assert title in report
    assert all(p.name in report for p in PROBES)
    assert [line.startswith("| full model |") for line in report.splitlines()].count(True) == 2
    assert [line.startswith("| full model, parallel mode |") for line in report.splitlines()].count(True) == 1
    assert "Semantic probes (full model, parallel mode" in report
    json.dumps(results)  # JSON-ready


def test_cli_eval_passes_its_settings_and_writes_json(trained, results, monkeypatch, capsys):
    from service.cli import main

    corpus, run_dir, evaluator = trained
    seen = {}

    def fake_evaluate(corpus_arg, run_arg, evaluator_arg, cfg):
        seen.update(corpus=corpus_arg, run=run_arg, evaluator=evaluator_arg, cfg=cfg)
        return results

    monkeypatch.setattr(ev, "evaluate", fake_evaluate)
    args = ["eval", "--corpus", str(corpus), "--run", str(run_dir), "--evaluator", str(evaluator)]
    assert main(args + ["--seeds", "5", "--clips", "40", "--steps", "20", "--guidance", "2.5", "--solver", "dpm++",
                        "--no-parallel"]) == 0
    assert seen["run"] == str(run_dir) and seen["evaluator"] == str(evaluator)
    cfg = seen["cfg"]
    assert (cfg.seeds, cfg.clips, cfg.steps, cfg.guidance_scale, cfg.threads) == (5, 40, 20, 2.5, 2)
    assert (cfg.solver, cfg.parallel) == ("dpm++", False)
    assert json.loads((run_dir / "eval.json").read_text()) == json.loads(json.dumps(results))
    assert "### Text-to-motion, two persons" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="R-precision"):
        main(args + ["--clips", "8"])  # fewer clips than one R-precision batch of 32
