import json
from collections import defaultdict
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch
from fastapi.testclient import TestClient

from export.bundle import BundleError, embed_eval, verify_bundle
from export.onnx_export import export_bundle
from model.data.corpus.build import build_corpus
from model.evaluation import evaluate as ev
from model.evaluation import motion_goals
from model.evaluation.evaluator import EvaluatorConfig, load_evaluator, train_evaluator
from model.evaluation.metrics import frechet_distance
from model.evaluation.probes import PROBES
from model.request import TargetRequest
from model.skeleton import HINT_JOINTS
from model.training.train import MODEL_CONFIGS, TrainConfig, train
from service.app import create_app
from service.engine import Engine
from service.schemas import MAX_TARGETS, MotionRequest
from service.settings import Settings

torch.set_num_threads(1)
TINY = MODEL_CONFIGS["tiny"]()
FAST = TrainConfig(
    steps=100,
    batch=8,
    lr=2e-3,
    warmup_steps=0,
    log_every=5,
    val_every=100,
    val_batches=1,
    sample_prompts=1,
    sample_steps=2,
    threads=1,
)
HELD_OUT = 24  # test and val clips per person count 1 and 2 (the writer's 5 % would give four or five)
CFG = ev.EvalConfig(
    seeds=1,
    clips=HELD_OUT,
    spatial_clips=4,
    group_clips=2,
    steps=10,
    batch=8,
    r_precision_batch=4,
    mm_prompts=2,
    mm_generations=2,
    probe_seconds=2.0,
    check_seeds=1,
    threads=1,
)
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
        splits["val"] += ids[test : test + val]
        splits["train"] += ids[test + val :]
    for name, ids in splits.items():
        (corpus / "split" / f"{name}.txt").write_text("".join(f"{i}\n" for i in sorted(ids)))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny corpus, a tiny run of all three stages exported to a bundle, and an evaluator."""
    corpus, run = tmp_path_factory.mktemp("eval_corpus"), tmp_path_factory.mktemp("eval_run")
    build_corpus(corpus, 160, seed=0, workers=1, progress=False)
    resplit(corpus)
    train(corpus, run, model_config=TINY, cfg=FAST, progress=False)
    bundle = tmp_path_factory.mktemp("eval_bundle")
    export_bundle(run, bundle, log=quiet)
    evaluator = run / "evaluator.pt"
    # Fewer embedding dimensions than held-out clips, so that FID's covariances are estimable.
    config = replace(EvaluatorConfig.tiny(), embed_dim=8)
    train_evaluator(corpus, evaluator, steps=40, batch=16, config=config, lr=2e-3, eval_every=40, log=quiet)
    return corpus, bundle, evaluator


@pytest.fixture(scope="module")
def results(trained):
    corpus, bundle, evaluator = trained
    return ev.evaluate(corpus, Engine(bundle, threads=CFG.threads), evaluator, CFG, log=quiet)


def all_values(rows):
    return [v for row in rows.values() for metric in row.values() for v in metric["values"]]


# ---------------------------------------------------------------- one inference path
@pytest.mark.slow
def test_the_eval_scores_exactly_what_the_server_serves(trained):
    """The eval's batched serving gives each request the motion the service's engine gives it alone, and
    the HTTP server for the same body and seed."""
    _, bundle, _ = trained
    server = ev.Server(Engine(bundle, threads=CFG.threads), CFG)
    requests = [
        server.request("a person walks forward", 30, 7),
        server.request("two people shake hands", 24, 8, persons=2, mode="parallel"),
        server.request("a person jumps", 16, 9, targets=(TargetRequest(0, 0, 3, (0.2, 0.9, 0.1)),)),
    ]
    bodies = [
        {"text": "a person walks forward", "duration": 1.5, "seed": 7},  # the same, as a user posts them
        {"text": "two people shake hands", "persons": 2, "duration": 1.2, "seed": 8, "mode": "parallel"},
        {
            "text": "a person jumps",
            "duration": 0.8,
            "seed": 9,
            "targets": [{"person": 0, "joint": "pelvis", "frame": 3, "position": [0.2, 0.9, 0.1]}],
        },
    ]
    bodies = [{**body, "steps": CFG.steps} for body in bodies]
    batched = server.serve(requests)
    engine = Engine(bundle, threads=1)
    for request, motion in zip(requests, batched):
        alone = engine.generate(request)
        assert motion.id == alone.id and len(motion.joints) == request.persons
        for ours, theirs in zip(motion.joints, alone.joints):
            np.testing.assert_allclose(ours, theirs, atol=1e-4)
    with TestClient(create_app(Settings(bundle=bundle, threads=1)), base_url="http://localhost") as client:
        for body, motion in zip(bodies, batched):
            served = client.post("/v1/motions", json=body).json()
            assert served["id"] == motion.id
            for person, ours in zip(served["persons"], motion.joints):
                np.testing.assert_allclose(person["joints"], ours, atol=1e-4)
    features = server.features(batched[0])[0]
    assert features.shape == (30, TINY.feature_dim)
    np.testing.assert_allclose(features[:, :66].reshape(30, 22, 3), batched[0].joints[0], atol=1e-5)


def test_request_seeds_are_fixed_per_stream():
    assert ev.request_seed(0, 1, 2) == ev.request_seed(0, 1, 2) != ev.request_seed(1, 1, 2)


# ---------------------------------------------------------------- 1. text-to-motion
@pytest.mark.slow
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


@pytest.mark.slow
def test_real_fid_is_small_next_to_noise(trained, results):
    """Real's FID (test clips against val clips) is the floor; motions of pure noise are far above it."""
    corpus, _, evaluator_path = trained
    evaluator = load_evaluator(evaluator_path)
    rng = np.random.default_rng(0)
    for part, persons in (("single", 1), ("pair", 2)):
        reference = ev.first_clips(corpus, "val", {persons: HELD_OUT}, TINY.max_frames)[persons]
        test = ev.first_clips(corpus, "test", {persons: HELD_OUT}, TINY.max_frames)[persons]
        scale = np.std(np.concatenate([p for c in test for p in c.persons]), axis=0)
        noise = [[rng.standard_normal(p.shape).astype(np.float32) * scale for p in c.persons] for c in test]
        noise_fid = frechet_distance(
            evaluator.embed_motion(noise), evaluator.embed_motion([c.persons for c in reference])
        )
        assert results[part]["rows"][ev.REAL]["fid"]["mean"] < 0.5 * noise_fid, part


@pytest.mark.slow
def test_held_out_clips_carry_the_texts_a_user_would_send(trained):
    corpus, _, _ = trained
    clips = ev.first_clips(corpus, "test", {1: 3, 2: 3}, 40)
    for persons, found in clips.items():
        assert len(found) == 3
        for clip in found:
            assert clip.scene_text and clip.frames <= 40 and len(clip.persons) == persons
            assert clip.person_texts is None or len(clip.person_texts) == persons
            np.testing.assert_allclose(clip.joints(0), clip.persons[0][:, :66].reshape(-1, 22, 3))


# ---------------------------------------------------------------- 2. spatial control
def test_targets_are_a_trajectory_within_the_api_limit_or_sparse_keyframes():
    joints = [np.zeros((200, 22, 3)), np.zeros((30, 22, 3)), np.zeros((30, 22, 3))]
    drawn = ev.draw_targets(joints, CFG)
    kind, mask = drawn[0]
    assert kind == ev.TRAJECTORY and mask[:, 0].sum() == MAX_TARGETS and mask[[0, -1], 0].all()
    assert mask.sum() == MAX_TARGETS
    (joint,) = np.flatnonzero(drawn[1][1].any(0))
    assert drawn[1][0] == ev.KEYFRAMES and joint in HINT_JOINTS and drawn[1][1].sum() == CFG.keyframes
    assert drawn[2][0] == ev.TRAJECTORY and drawn[2][1][:, 0].all()
    feet = np.zeros((2, 22, 3))
    feet[0, 10, 1] = -0.02  # a real foot a little under the floor: its target is on the floor
    targets = ev.targets_of(feet, np.eye(2, 22, 9, dtype=bool), person=1)
    assert [(t.person, t.joint, t.frame) for t in targets] == [(1, 9, 0), (1, 10, 1)]
    assert all(0 <= t.position[1] for t in targets)
    # as a user would send them: the API takes them, and they resolve to the same
    parsed = MotionRequest(text="x", persons=2, duration=0.5, targets=[t.echo for t in targets]).targets
    assert [(t.person, t.joint_index, t.frame, tuple(t.position)) for t in parsed] == [
        (t.person, t.joint, t.frame, t.position) for t in targets
    ]


@pytest.mark.slow
def test_served_motion_reaches_its_targets(results):
    for part, person in (("spatial_single", 1), ("spatial_pair", 2)):
        spatial = results[part]
        assert spatial["person"] == person and set(spatial["rows"]) == {ev.TRAJECTORY, ev.KEYFRAMES}
        for kind, rows in spatial["rows"].items():
            assert list(rows) == [ev.REAL, ev.SERVED]
            assert np.isfinite(all_values(rows)).all()
            # The engine's skeleton fit reaches every target, whatever the tiny model makes.
            assert rows[ev.SERVED]["average_error"]["mean"] < 0.02, (part, kind)
            assert rows[ev.SERVED]["location_error_0.2"]["mean"] == 0
            assert 0 <= rows[ev.SERVED]["foot_skating"]["mean"] <= 1 and 0 <= rows[ev.REAL]["foot_skating"]["mean"] <= 1


# ---------------------------------------------------------------- 3, 4, 5 and the report
@pytest.mark.slow
def test_groups_probes_and_motion_check(results):
    assert set(results["groups"]) == {"3", "4"}
    for group in results["groups"].values():
        assert group["clips"] == CFG.group_clips
        assert 0 <= group[ev.REAL] <= 1 and 0 <= group[ev.FULL]["mean"] <= 1 and 0 <= group[ev.PARALLEL]["mean"] <= 1
    for part in ("probes", "probes_parallel"):
        assert [row["name"] for row in results[part]] == [p.name for p in PROBES]
        assert all(row["trials"] == CFG.seeds and 0 <= row["pass_rate"] <= 1 for row in results[part])
    assert [row["kind"] for row in results["motion"]] == [kind.name for kind in motion_goals.KINDS]
    for row in results["motion"]:
        assert row["served_min"] <= row["served_median"] <= row["served_max"] and row["guidance"] == 3.5
    walk = results["motion"][0]
    assert 0.8 < walk["corpus_median"] < 2.0
    assert walk["met"] == (abs(walk["served_median"] / walk["corpus_median"] - 1) <= 0.2)
    # The same kinds in other verbs: other requests (their own seed stream), the same corpus reference.
    unseen = results["unseen"]
    assert [row["kind"] for row in unseen] == [kind.name for kind in motion_goals.KINDS]
    assert [row["corpus_median"] for row in unseen] == [row["corpus_median"] for row in results["motion"]]
    assert [row["served_median"] for row in unseen] != [row["served_median"] for row in results["motion"]]


@pytest.mark.slow
def test_report_names_the_bundle_and_every_part(trained, results):
    _, bundle, _ = trained
    manifest = verify_bundle(bundle)
    assert results["bundle"]["files"] == manifest.files and results["bundle"]["sampler"] == manifest.sampler.to_dict()
    assert {stage: info["step"] for stage, info in results["bundle"]["training"].items()} == {
        "1": FAST.steps,
        "2": FAST.steps,
        "spatial": FAST.steps,
    }
    report = ev.format_report(results)
    for title in (
        "Bundle",
        "Motion check",
        "verbs the corpus never uses",
        "Text-to-motion, single person",
        "Text-to-motion, two persons",
        "Spatial control, single person",
        "Groups",
        "Semantic probes",
        "single-person",
        "Wall time",
    ):
        assert title in report
    assert "10 ddim steps, guidance 3.5" in report
    assert all(p.name in report for p in PROBES)
    assert [line.startswith("| full model |") for line in report.splitlines()].count(True) == 2
    assert [line.startswith("| full model, parallel mode |") for line in report.splitlines()].count(True) == 1
    json.dumps(results)  # JSON-ready


@pytest.mark.slow
def test_cli_eval_passes_its_settings_writes_json_and_embeds(trained, results, monkeypatch, capsys, tmp_path):
    from service.cli import main

    corpus, bundle, evaluator = trained
    seen = {}

    def fake_evaluate(corpus_arg, bundle_arg, evaluator_arg, cfg):
        seen.update(corpus=corpus_arg, bundle=bundle_arg, evaluator=evaluator_arg, cfg=cfg)
        return results

    monkeypatch.setattr(ev, "evaluate", fake_evaluate)
    out = tmp_path / "eval.json"
    args = ["eval", "--corpus", str(corpus), "--bundle", str(bundle), "--evaluator", str(evaluator), "--out", str(out)]
    assert main(args + ["--seeds", "5", "--clips", "40", "--steps", "20", "--guidance", "2.5", "--no-parallel"]) == 0
    assert seen["bundle"].bundle_dir == Path(bundle) and seen["evaluator"] == str(evaluator)
    cfg = seen["cfg"]
    settings = (cfg.seeds, cfg.clips, cfg.steps, cfg.guidance_scale, cfg.threads, cfg.parallel)
    assert settings == (5, 40, 20, 2.5, 2, False)
    assert json.loads(out.read_text()) == json.loads(json.dumps(results))
    assert "### Text-to-motion, two persons" in capsys.readouterr().out
    assert verify_bundle(bundle).eval is None
    assert main(args + ["--embed"]) == 0
    assert verify_bundle(bundle).eval == json.loads(json.dumps(results))
    monkeypatch.undo()
    with pytest.raises(SystemExit, match="R-precision"):
        main(args + ["--clips", "8"])  # fewer clips than one R-precision batch of 32


@pytest.mark.slow
def test_parts_run_alone_and_report_only_themselves(trained):
    corpus, bundle, evaluator = trained
    partial = ev.evaluate(
        corpus,
        Engine(bundle, threads=CFG.threads),
        evaluator,
        replace(CFG, parts=("motion", "probes"), parallel=False),
        log=quiet,
    )
    assert set(partial["seconds"]) == {"motion", "probes", "total"}
    assert "single" not in partial and "groups" not in partial and "probes_parallel" not in partial
    report = ev.format_report(partial)
    assert "### Motion check" in report and "### Semantic probes" in report and "never uses" not in report
    assert "Text-to-motion" not in report and "Groups" not in report and "Spatial control" not in report
    with pytest.raises(ValueError, match="parts must be some of"):
        replace(CFG, parts=("single", "speed"))


@pytest.mark.slow
def test_cli_eval_runs_some_parts_and_never_embeds_them(trained, monkeypatch, tmp_path):
    from service.cli import main

    corpus, bundle, evaluator = trained
    seen = {}
    monkeypatch.setattr(ev, "evaluate", lambda *args: seen.setdefault("cfg", args[3]) and {})
    monkeypatch.setattr(ev, "format_report", lambda results: "")
    args = [
        "eval",
        "--corpus",
        str(corpus),
        "--bundle",
        str(bundle),
        "--evaluator",
        str(evaluator),
        "--out",
        str(tmp_path / "eval.json"),
        "--clips",
        "40",
    ]
    assert main(args + ["--parts", "single, probes"]) == 0
    assert seen["cfg"].parts == ("single", "probes")
    with pytest.raises(SystemExit, match="leave out --parts"):
        main(args + ["--parts", "single", "--embed"])
    with pytest.raises(SystemExit, match="parts must be some of"):
        main(args + ["--parts", "single,speed"])


@pytest.mark.slow
def test_embedding_refuses_results_of_another_bundle(trained, results):
    _, bundle, _ = trained
    other = json.loads(json.dumps(results))
    other["bundle"]["sampler"]["guidance_scale"] = 2.0
    with pytest.raises(BundleError, match="another bundle"):
        embed_eval(bundle, other)


def shifted(results, part, metric, row, delta):
    """A copy of `results` with one figure's values (and mean) moved by delta."""
    copy = json.loads(json.dumps(results))
    figure = copy[part]["rows"][row][metric]
    figure["values"] = [v + delta for v in figure["values"]]
    figure["mean"] += delta
    return copy


@pytest.mark.slow
def test_compare_calls_only_gaps_beyond_both_intervals(results):
    same = ev.compare(results, results, "same")
    assert same["comparable"] and {r["set"] for r in same["rows"]} == {"single", "pair"}
    assert {r["verdict"] for r in same["rows"]} == {"within the spread"}
    met = sum(r["met"] for r in results["unseen"])
    assert same["counts"]["unseen-wording goals met"] == [[met, len(motion_goals.KINDS)]] * 2
    passed, trials = same["counts"]["probes passed"][0]
    assert same["counts"]["probes passed"] == [[passed, trials]] * 2 and 0 <= passed <= trials
    worse_fid = shifted(results, "single", "fid", ev.FULL, 10.0)  # the baseline's FID far higher
    better_top1 = shifted(results, "pair", "r_precision_top1", ev.FULL, 2.0)  # its top1 far higher
    verdicts = {(r["set"], r["metric"]): r["verdict"] for r in ev.compare(results, worse_fid, "worse_fid")["rows"]}
    assert verdicts[("single", "fid")] == "better" and verdicts[("single", "r_precision_top1")] == "within the spread"
    verdicts = {(r["set"], r["metric"]): r["verdict"] for r in ev.compare(results, better_top1, "better_top1")["rows"]}
    assert verdicts[("pair", "r_precision_top1")] == "worse" and verdicts[("pair", "fid")] == "within the spread"
    other_evaluator = ev.compare(results, shifted(results, "single", "fid", ev.REAL, 0.01), "v4.json")
    assert not other_evaluator["comparable"]
    report = ev.format_report(dict(results, comparison=other_evaluator))
    assert "### Against v4.json" in report and "do not compare" in report
    only_single = {key: value for key, value in results.items() if key != "pair"}
    assert {r["set"] for r in ev.compare(results, only_single, "only_single")["rows"]} == {"single"}


@pytest.mark.slow
def test_cli_eval_against_reads_the_baseline_first(trained, results, monkeypatch, capsys, tmp_path):
    from service.cli import main

    corpus, bundle, evaluator = trained
    calls = []
    monkeypatch.setattr(ev, "evaluate", lambda *args: calls.append(args) or json.loads(json.dumps(results)))
    args = [
        "eval",
        "--corpus",
        str(corpus),
        "--bundle",
        str(bundle),
        "--evaluator",
        str(evaluator),
        "--out",
        str(tmp_path / "eval.json"),
    ]
    with pytest.raises(SystemExit, match="--against"):
        main(args + ["--against", str(tmp_path / "missing.json")])
    (tmp_path / "other.json").write_text('{"rows": []}')
    with pytest.raises(SystemExit, match="not the JSON of a freemotion eval"):
        main(args + ["--against", str(tmp_path / "other.json")])
    assert calls == []  # refused before minutes of evaluation
    baseline = tmp_path / "v4.json"
    baseline.write_text(json.dumps(shifted(results, "single", "fid", ev.FULL, 10.0)))
    assert main(args + ["--against", str(baseline), "--embed"]) == 0
    written = json.loads((tmp_path / "eval.json").read_text())
    assert written["comparison"]["baseline"] == str(baseline) and written["comparison"]["comparable"]
    assert f"### Against {baseline}" in capsys.readouterr().out
    assert "comparison" not in verify_bundle(bundle).eval
