"""The `freemotion` command. Each subcommand imports its implementation only when it runs, so the
serving process never imports torch or the training code.

A subcommand is a pair: `_add_NAME(subparsers)` declares its arguments and sets `run=_run_NAME`.
"""
from __future__ import annotations

import argparse
import sys

from export.bundle import ServedSampler
from model.diffusion import SOLVERS
from model.features import MODEL_FPS  # numpy only: keeps the CLI torch-free


# ---------------------------------------------------------------- corpus
def _add_corpus(subparsers) -> None:
    p = subparsers.add_parser("corpus", help="write the procedural training corpus",
                              description="Write N procedural clips (1-4 people with text) in the InterHuman layout.")
    p.add_argument("--out", required=True, help="output directory (new or empty)")
    p.add_argument("--clips", type=int, required=True, help="number of clips")
    p.add_argument("--seed", type=int, required=True, help="the corpus is a function of this seed")
    p.add_argument("--workers", type=int, default=2, help="worker processes (default 2)")
    p.add_argument("--fps", type=int, default=MODEL_FPS, help=f"frame rate (default {MODEL_FPS})")
    p.set_defaults(run=_run_corpus)


def _run_corpus(args) -> int:
    from model.corpus.build import build_corpus

    meta = build_corpus(args.out, args.clips, args.seed, workers=args.workers, fps=args.fps)
    print(f"wrote {meta['clips']} clips ({meta['frames']} frames, persons {meta['counts']['persons']}) "
          f"to {args.out} in {meta['elapsed_seconds']:.1f} s")
    return 0


# ---------------------------------------------------------------- preview
def _add_preview(subparsers) -> None:
    p = subparsers.add_parser("preview", help="render a clip as stick figures (PNG strip or GIF)",
                              description="Render a clip of any number of people to a PNG strip or an animated GIF.")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--corpus", help="corpus directory (with --id)")
    source.add_argument("--kind", help="generate a fresh clip of this kind (with --seed)")
    source.add_argument("--npy", nargs="+", metavar="FILE", help="(T, 262) feature files, one per person")
    source.add_argument("--motion", metavar="FILE", help="a JSON motion (POST /v1/motions, freemotion generate)")
    p.add_argument("--id", help="clip id in --corpus")
    p.add_argument("--seed", type=int, default=0, help="seed for --kind (default 0)")
    p.add_argument("--text", default="", help="caption for --npy (--motion: default its texts)")
    p.add_argument("--fps", type=int, default=MODEL_FPS, help=f"frame rate for --kind and --npy (default {MODEL_FPS})")
    p.add_argument("--frames", type=int, default=6, help="frames side by side in a PNG (default 6)")
    p.add_argument("--gif", action="store_true", help="write an animated GIF (also implied by a .gif --out)")
    p.add_argument("--out", default="preview.png", help="output image (default preview.png)")
    p.set_defaults(run=_run_preview)


def _run_preview(args) -> int:
    import numpy as np

    from model import preview

    if args.corpus:
        if not args.id:
            raise SystemExit("freemotion preview: --corpus needs --id")
        scene = preview.scene_from_corpus(args.corpus, args.id)
    elif args.kind:
        scene = preview.scene_from_generator(args.kind, args.seed, args.fps)
    elif args.motion:
        scene = preview.scene_from_motion(args.motion, args.text)
    else:
        features = [np.load(path) for path in args.npy]
        scene = preview.scene_from_features(features, args.text, [""] * len(features), args.fps)
    path = preview.save_preview(scene, args.out, frames=args.frames, gif=args.gif or None)
    print(f"wrote {path}")
    return 0


# ---------------------------------------------------------------- train
def _add_train(subparsers) -> None:
    p = subparsers.add_parser("train", help="train the denoisers (stage 1, stage 2, spatial control)",
                              description="Train the generation module (stage 1), the interaction module (stage 2) "
                                          "and its spatial control (spatial) on a corpus; checkpoints and log.jsonl "
                                          "go to --out.")
    p.add_argument("--corpus", required=True, help="corpus directory (InterHuman layout with stats.npz)")
    p.add_argument("--out", required=True, help="run directory: stage1.pt, stage2.pt, spatial.pt, log.jsonl")
    p.add_argument("--stage", choices=("1", "2", "spatial", "all"), default="all",
                   help="stage to train; all runs 1, 2, spatial in turn (default all)")
    p.add_argument("--steps", type=int, help="optimiser steps per stage (the cosine schedule's length)")
    p.add_argument("--minutes", type=float, help="wall-clock budget per stage: stops and saves when spent "
                                                 "(without --steps the cosine schedule spans it)")
    p.add_argument("--batch", type=int, default=32, help="batch size (default 32)")
    p.add_argument("--crop", type=int, default=120, help="longest training window in frames (default 120)")
    p.add_argument("--config", choices=("cpu_default", "tiny"), default="cpu_default",
                   help="network size (default cpu_default)")
    p.add_argument("--seed", type=int, default=0, help="seed of initialisation and data order (default 0)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.add_argument("--val-every", type=int, default=250, help="validation and checkpoint interval (default 250)")
    p.add_argument("--lr", type=float, help="peak learning rate (default: each stage's own, model/train.py STAGE_LR)")
    p.add_argument("--ema-decay", type=float, default=0.0,
                   help="decay of an exponential moving average of the weights, which the checkpoints then serve "
                        "(default 0: none)")
    p.add_argument("--warmup", type=int, default=200, help="linear warm-up steps (default 200)")
    p.add_argument("--lr-floor", type=float, default=0.0,
                   help="the cosine schedule ends at this fraction of the peak learning rate (default 0)")
    p.add_argument("--timestep-power", type=float, default=1.0,
                   help="training timesteps t = 1000 u^p, u uniform: below 1 the noisier steps come up more often "
                        "(default 1: uniform)")
    p.add_argument("--loss-weight", action="append", default=[], metavar="TERM=WEIGHT",
                   help="override one loss weight of model/losses.py LossWeights, e.g. velocity=3 (repeatable)")
    p.add_argument("--d-model", type=int, help="transformer width (default: the --config's)")
    p.add_argument("--blocks", type=int, help="transformer blocks (default: the --config's)")
    p.add_argument("--ff-dim", type=int, help="feed-forward width (default: the --config's)")
    p.add_argument("--text-gain", type=float, help="factor on the sentence embedding before the network's text "
                                                   "linear (default: the --config's)")
    p.add_argument("--init-from", metavar="BUNDLE",
                   help="start stages 1 and 2 from the weights of this model bundle (e.g. bundle, the shipped one) "
                        "instead of from scratch; the network size is the bundle's, the corpus must have the "
                        "statistics it was trained with")
    p.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    p.set_defaults(run=_run_train)


def _loss_weights(overrides: list[str]):
    from dataclasses import fields, replace

    from model.losses import LossWeights

    names = {field.name for field in fields(LossWeights)}
    values = {}
    for item in overrides:
        name, _, value = item.partition("=")
        if name not in names:
            raise SystemExit(f"freemotion train: --loss-weight {item!r}: the terms are {', '.join(sorted(names))}")
        try:
            values[name] = float(value)
        except ValueError:
            raise SystemExit(f"freemotion train: --loss-weight {item!r}: the weight must be a number") from None
    return replace(LossWeights(), **values)


def _run_train(args) -> int:
    if args.steps is None and args.minutes is None:
        raise SystemExit("freemotion train: give --steps or --minutes (per stage)")
    import os

    # Idle OpenMP threads sleep instead of spinning (read when torch loads): next to another torch
    # process on 2 shared cores, spinning made a step 8x slower. OMP_WAIT_POLICY=ACTIVE overrides.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    from dataclasses import replace

    from export.bundle import BundleError
    from export.onnx_export import ExportError
    from export.onnx_weights import read_bundle
    from model.train import MODEL_CONFIGS, STAGES, TrainConfig, train

    cfg = TrainConfig(steps=args.steps, minutes=args.minutes, batch=args.batch, crop_frames=args.crop,
                      seed=args.seed, threads=args.threads, val_every=args.val_every, lr=args.lr,
                      ema_decay=args.ema_decay, warmup_steps=args.warmup, lr_floor=args.lr_floor,
                      timestep_power=args.timestep_power, loss_weights=_loss_weights(args.loss_weight))
    sizes = {name: value for name, value in (("d_model", args.d_model), ("n_blocks", args.blocks),
                                             ("ff_dim", args.ff_dim), ("text_gain", args.text_gain))
             if value is not None}
    stages = STAGES if args.stage == "all" else (args.stage,)
    if args.init_from and (sizes or args.config != "cpu_default"):
        raise SystemExit("freemotion train: --init-from takes the bundle's network: leave out --config, --d-model, "
                         "--blocks, --ff-dim and --text-gain")
    try:
        initial = read_bundle(args.init_from) if args.init_from else None
        model_config = replace(MODEL_CONFIGS[args.config](), **sizes)
        results = train(args.corpus, args.out, stages, model_config, cfg, resume=args.resume, initial=initial)
    except (FileExistsError, FileNotFoundError, ValueError, BundleError, ExportError) as error:
        raise SystemExit(f"freemotion train: {error}") from None
    except KeyboardInterrupt:
        return 130  # the stage saved its checkpoint: --resume continues it
    for stage, val in results.items():
        print(f"stage {stage}: val loss {val['loss']:.4f}" if val else f"stage {stage}: no validation data")
    return 0


# ---------------------------------------------------------------- eval
def _add_eval(subparsers) -> None:
    p = subparsers.add_parser("eval", help="evaluate a model bundle as served (text-to-motion, motion check, spatial "
                                           "control, groups, probes)",
                              description="Score the bundle in --bundle through the service's own engine on the "
                                          "corpus's test split with the contrastive evaluator; prints markdown tables "
                                          "and writes them as JSON.")
    p.add_argument("--corpus", required=True, help="corpus directory (InterHuman layout; test and val splits)")
    p.add_argument("--bundle", required=True, help="model bundle directory (freemotion export)")
    p.add_argument("--evaluator", required=True, help="evaluator checkpoint (evaluator.pt)")
    p.add_argument("--seeds", type=int, default=3, help="repeats over sampler seeds (default 3)")
    p.add_argument("--clips", type=int, default=96, help="clips per text-to-motion test set (default 96)")
    p.add_argument("--spatial-clips", type=int, default=32, help="clips per spatial-control set (default 32)")
    p.add_argument("--group-clips", type=int, default=16, help="clips per group size, 3 and 4 persons (default 16)")
    p.add_argument("--steps", type=int, help="sampler steps (default: the bundle's)")
    p.add_argument("--guidance", type=float, help="classifier-free guidance scale (default: the bundle's)")
    p.add_argument("--no-parallel", dest="parallel", action="store_false",
                   help="leave out the rows of the service's parallel mode")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime and torch threads (default 2)")
    p.add_argument("--parts", help="comma-separated parts to run, for a quick check: motion, single, pair, "
                                   "spatial_single, spatial_pair, groups, probes (default all)")
    p.add_argument("--out", default="eval.json", help="JSON results (default eval.json)")
    p.add_argument("--embed", action="store_true",
                   help="also write the results into the bundle's manifest (the eval record /v1/capabilities shows)")
    p.add_argument("--against", metavar="EVAL_JSON",
                   help="an earlier eval's JSON (e.g. of the shipped bundle, same evaluator): adds a table of which "
                        "figures are better or worse beyond the seed spread")
    p.set_defaults(run=_run_eval)


def _run_eval(args) -> int:
    import json
    import os
    from pathlib import Path

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as for train
    from export.bundle import BundleError, embed_eval
    from model import evaluate

    parts = evaluate.PARTS if args.parts is None else tuple(p.strip() for p in args.parts.split(",") if p.strip())
    if args.embed and set(parts) != set(evaluate.PARTS):
        raise SystemExit("freemotion eval: --embed writes a whole evaluation into the bundle: leave out --parts")
    baseline = None
    if args.against is not None:  # read before the evaluation, which takes minutes
        try:
            baseline = json.loads(Path(args.against).read_text())
        except (OSError, ValueError) as error:
            raise SystemExit(f"freemotion eval: --against {args.against}: {error}") from None
        if not isinstance(baseline, dict) or "config" not in baseline or "bundle" not in baseline:
            raise SystemExit(f"freemotion eval: --against {args.against} is not the JSON of a freemotion eval")
    try:
        cfg = evaluate.EvalConfig(seeds=args.seeds, clips=args.clips, spatial_clips=args.spatial_clips,
                                  group_clips=args.group_clips, steps=args.steps, guidance_scale=args.guidance,
                                  parallel=args.parallel, threads=args.threads, parts=parts)
        results = evaluate.evaluate(args.corpus, args.bundle, args.evaluator, cfg)
    except (BundleError, FileNotFoundError, ValueError) as error:
        raise SystemExit(f"freemotion eval: {error}") from None
    if baseline is not None:
        results["comparison"] = evaluate.compare(results, baseline, args.against)
    print(evaluate.format_report(results))
    Path(args.out).write_text(json.dumps(results, indent=1))
    print(f"wrote {args.out}")
    if args.embed:
        embed_eval(args.bundle, {key: value for key, value in results.items() if key != "comparison"})
        print(f"wrote the results into {Path(args.bundle) / 'manifest.json'}")
    return 0


# ---------------------------------------------------------------- evaluator
def _add_evaluator(subparsers) -> None:
    p = subparsers.add_parser("evaluator", help="train the contrastive text-motion evaluator that eval uses",
                              description="Train the contrastive text-motion evaluator on the corpus's train split "
                                          "(scene texts, 1-2 persons); validation retrieval is printed as it goes.")
    p.add_argument("--corpus", required=True, help="corpus directory (InterHuman layout with stats.npz)")
    p.add_argument("--out", required=True, help="evaluator checkpoint to write (e.g. runs/evaluator.pt)")
    p.add_argument("--steps", type=int, default=1200, help="optimiser steps (default 1200)")
    p.add_argument("--batch", type=int, default=64, help="clips per batch (default 64)")
    p.add_argument("--seed", type=int, default=0, help="seed (default 0)")
    p.add_argument("--config", choices=("default", "tiny"), default="default", help="network size (default default)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.set_defaults(run=_run_evaluator)


def _run_evaluator(args) -> int:
    import torch

    from model.evaluator import EvaluatorConfig, train_evaluator

    torch.set_num_threads(args.threads)
    config = EvaluatorConfig.tiny() if args.config == "tiny" else EvaluatorConfig()
    try:
        train_evaluator(args.corpus, args.out, steps=args.steps, batch=args.batch, seed=args.seed, config=config)
    except (FileNotFoundError, ValueError) as error:
        raise SystemExit(f"freemotion evaluator: {error}") from None
    return 0


# ---------------------------------------------------------------- export
def _add_export(subparsers) -> None:
    p = subparsers.add_parser("export", help="export a trained run to the onnxruntime model bundle",
                              description="Export the denoisers of --run (stage1.pt; spatial.pt, else stage2.pt) and "
                                          "the MiniLM text encoder to ONNX, checked against torch, with tokenizer.json "
                                          "and manifest.json (config, skeleton, statistics, eval figures, sha256 of "
                                          "every file).")
    p.add_argument("--run", dest="run_dir", metavar="DIR", required=True,
                   help="run directory: stage1.pt, stage2.pt and (optional) spatial.pt")
    p.add_argument("--out", required=True, help="bundle directory (created if missing; its bundle files are replaced)")
    p.add_argument("--int8-text", choices=("auto", "on", "off"), default="auto",
                   help="int8 text encoder weights: auto keeps them if their cosine to torch is >= 0.999, else "
                        "float32 (default); on fails instead; off exports float32")
    served = ServedSampler()
    p.add_argument("--steps", type=int, default=served.steps,
                   help=f"the service's default sampler steps (default {served.steps})")
    p.add_argument("--solver", choices=tuple(SOLVERS), default=served.solver,
                   help=f"the service's sampler (default {served.solver})")
    p.add_argument("--guidance", type=float, default=served.guidance_scale,
                   help=f"the service's classifier-free guidance scale (default {served.guidance_scale:g})")
    p.set_defaults(run=_run_export)


def _run_export(args) -> int:
    from export.onnx_export import ExportError, export_bundle

    try:
        export_bundle(args.run_dir, args.out, int8_text=args.int8_text,
                      sampler=ServedSampler(steps=args.steps, solver=args.solver, guidance_scale=args.guidance))
    except (ExportError, FileNotFoundError, ValueError) as error:
        raise SystemExit(f"freemotion export: {error}") from None
    return 0


# ---------------------------------------------------------------- serve
def _add_serve(subparsers) -> None:
    p = subparsers.add_parser("serve", help="serve the REST API (POST /v1/motions, /docs)",
                              description="Serve the model bundle over HTTP (settings from FREEMOTION_* variables; "
                                          "FREEMOTION_BUNDLE picks the bundle, default the committed bundle/).")
    p.add_argument("--host", help="interface to listen on (default FREEMOTION_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default FREEMOTION_PORT or 8000)")
    p.set_defaults(run=_run_serve)


def _run_serve(args) -> int:
    import logging

    import uvicorn

    from service.app import create_app
    from service.server import uvicorn_config
    from service.settings import Settings

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    settings = Settings()
    server = uvicorn.Server(uvicorn_config(create_app(settings), settings, args.host, args.port))
    server.run()
    return 0 if server.started else 1


# ---------------------------------------------------------------- hash-key
def _add_hash_key(subparsers) -> None:
    p = subparsers.add_parser("hash-key", help="print the sha256 digest of an API key, for FREEMOTION_API_KEYS",
                              description="Print the digest to list in FREEMOTION_API_KEYS for an API key "
                                          "(the server keeps digests only). With no KEY, a new random key is "
                                          "made and printed with its digest.")
    p.add_argument("key", nargs="?", help="the key (default: a new random one)")
    p.set_defaults(run=_run_hash_key)


def _run_hash_key(args) -> int:
    import hashlib
    import secrets

    key = args.key or secrets.token_urlsafe(32)
    if not args.key:
        print(f"key:    {key}")
    print(("digest: " if not args.key else "") + hashlib.sha256(key.encode()).hexdigest())
    return 0


# ---------------------------------------------------------------- generate
FORMAT_OF_SUFFIX = {".json": "json", ".glb": "glb", ".bvh": "bvh", ".zip": "bvh"}


def _add_generate(subparsers) -> None:
    p = subparsers.add_parser("generate", help="generate a motion in-process (no server) into a file",
                              description="Run the service's engine in this process: text and a person count in, "
                                          "a JSON, GLB or BVH file out (BVH of 2+ persons: a zip, one file each).")
    p.add_argument("text", help="the scene or interaction description")
    p.add_argument("--persons", type=int, default=1, help="number of persons (default 1)")
    p.add_argument("--person-text", action="append", dest="person_texts", metavar="TEXT",
                   help="one individual description per person, in order (repeat it persons times)")
    p.add_argument("--duration", type=float, default=4.0, help="seconds (default 4)")
    p.add_argument("--seed", type=int, help="seed (drawn and printed when absent)")
    p.add_argument("--steps", type=int, help="sampler steps (default: the model's)")
    p.add_argument("--guidance", type=float, help="classifier-free guidance scale (default: the model's)")
    p.add_argument("--out", required=True, help="output file: .json, .glb, .bvh (one person) or .zip (BVH per person)")
    p.set_defaults(run=_run_generate)


def _run_generate(args) -> int:
    from pathlib import Path

    from pydantic import ValidationError

    from export.bundle import BundleError
    from service.app import validation_fields
    from service.engine import Engine
    from service.formats.encoding import encode
    from service.schemas import MotionRequest
    from service.settings import Settings

    out = Path(args.out)
    fmt = FORMAT_OF_SUFFIX.get(out.suffix.lower())
    if fmt is None:
        raise SystemExit(f"freemotion generate: --out must end in one of {', '.join(FORMAT_OF_SUFFIX)}")
    if fmt == "bvh" and (out.suffix.lower() == ".zip") != (args.persons > 1):
        raise SystemExit("freemotion generate: BVH is one .bvh file for one person, a .zip for more")
    fields = {key: value for key in ("text", "persons", "person_texts", "duration", "seed", "steps", "guidance")
              if (value := getattr(args, key)) is not None}
    def refuse(errors):
        rules = "; ".join(f"{f['field']}: {f['rule']}" for f in validation_fields(errors))
        raise SystemExit(f"freemotion generate: {rules}")

    try:
        request = MotionRequest(**fields, format=fmt)
    except ValidationError as error:
        refuse(error.errors())
    settings = Settings()
    try:
        engine = Engine(settings.bundle, threads=settings.threads, separation=settings.separation)
    except BundleError as error:
        raise SystemExit(f"freemotion generate: {error}") from None
    if errors := engine.limits(settings.max_persons, settings.max_steps).check(request):
        refuse(errors)
    motion = engine.generate(request)
    out.write_bytes(encode(motion, fmt, engine.manifest)[0])
    print(f"wrote {out}: {len(motion.joints)} persons, {motion.frames} frames at {motion.fps} fps, seed {motion.seed}, "
          f"{motion.timing['total_ms'] / 1000:.2f} s")
    return 0


# ---------------------------------------------------------------- guidance-report
def _add_guidance_report(subparsers) -> None:
    p = subparsers.add_parser("guidance-report", help="measure explicit guidance on a bundle (errors, naturalness, "
                                                      "handshake contact, latency)",
                              description="Generate with the engine over seeds and prompts: target errors per kind "
                                          "of target with foot skating and joint accelerations guided vs unguided, "
                                          "a handshake with the separation term on and off, and the latency of 1-3 "
                                          "person requests; prints the tables.")
    p.add_argument("--bundle", help="model bundle directory (default FREEMOTION_BUNDLE or the committed bundle/)")
    p.add_argument("--seeds", type=int, default=4, help="seeds per prompt (default 4)")
    p.add_argument("--steps", type=int, help="sampler steps (default: the model's)")
    p.set_defaults(run=_run_guidance_report)


def _run_guidance_report(args) -> int:
    from export.bundle import BundleError
    from service.guidance_report import guidance_report
    from service.settings import Settings

    settings = Settings()
    try:
        guidance_report(args.bundle or settings.bundle, seeds=args.seeds, steps=args.steps, threads=settings.threads)
    except BundleError as error:
        raise SystemExit(f"freemotion guidance-report: {error}") from None
    return 0


# ---------------------------------------------------------------- motion-check
def _add_motion_check(subparsers) -> None:
    p = subparsers.add_parser("motion-check", help="does a bundle's motion do what the text says? speeds, heights, "
                                                   "probes, in about a minute",
                              description="Generate walk, run, jump, squat and wave prompts through the service's "
                                          "engine and compare net speed, pelvis rise and drop and wrist height with "
                                          "the corpus; then the semantic probes (service/motion_check.py).")
    p.add_argument("--bundle", help="model bundle directory (default FREEMOTION_BUNDLE or the committed bundle/)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per prompt (default 3)")
    p.add_argument("--guidance", default="", help="comma-separated guidance scales to compare (default: the model's)")
    p.add_argument("--steps", type=int, help="sampler steps (default: the model's)")
    p.add_argument("--no-probes", action="store_true", help="skip the semantic probes")
    p.set_defaults(run=_run_motion_check)


def _run_motion_check(args) -> int:
    from export.bundle import BundleError
    from service.motion_check import motion_check
    from service.settings import Settings

    settings = Settings()
    try:
        scales = tuple(float(s) for s in args.guidance.split(",") if s.strip()) or (None,)
    except ValueError:
        raise SystemExit("freemotion motion-check: --guidance takes numbers separated by commas, "
                         f"not {args.guidance!r}") from None
    try:
        motion_check(args.bundle or settings.bundle, seeds=args.seeds, guidance_scales=scales, steps=args.steps,
                     probes=not args.no_probes, threads=settings.threads)
    except BundleError as error:
        raise SystemExit(f"freemotion motion-check: {error}") from None
    return 0


# ---------------------------------------------------------------- bench
def _add_bench(subparsers) -> None:
    p = subparsers.add_parser("bench", help="benchmark the real server: latency, load with batching on/off, "
                                            "torch vs onnxruntime, GFLOP/s vs peak, memory",
                              description="Start `freemotion serve` on loopback and measure everything in one run "
                                          "(service/bench.py); print the table and write it to --out.")
    p.add_argument("--bundle", help="model bundle directory (default FREEMOTION_BUNDLE or the committed bundle/)")
    p.add_argument("--out", default="docs/benchmarks.md", help="markdown file to write (default docs/benchmarks.md)")
    p.add_argument("--repeats", type=int, default=5, help="requests per person count for latency (default 5)")
    p.add_argument("--load-requests", type=int, default=32, help="requests per load level (default 32)")
    p.add_argument("--soak-requests", type=int, default=2000, help="requests of the memory soak (default 2000)")
    p.add_argument("--admission", action="store_true",
                   help="only the admission run: light-request latency alone and with 8 heavy requests in flight, "
                        "the refusal of a request too large for the server, resident memory around heavy jobs "
                        "(printed, not written)")
    p.set_defaults(run=_run_bench)


def _run_bench(args) -> int:
    import datetime
    from pathlib import Path

    from export.bundle import BundleError
    from service.settings import Settings

    try:
        from service.bench import format_report, run_admission_bench, run_bench
    except ImportError as error:  # its HTTP client comes with the dev extra
        raise SystemExit(f"freemotion bench needs the dev extra (pip install -e '.[dev]'): {error}") from None
    if args.admission:
        run_admission_bench(args.bundle or Settings().bundle)
        return 0
    try:
        results = run_bench(args.bundle or Settings().bundle, repeats=args.repeats,
                            load_requests=args.load_requests, soak_requests=args.soak_requests)
    except BundleError as error:
        raise SystemExit(f"freemotion bench: {error}") from None
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(f"# Serving benchmark\n\n`freemotion bench`, run on {datetime.date.today()}. Where the time goes "
                   f"and why the unmet goals are out of reach: [performance.md](performance.md).\n\n"
                   f"{format_report(results)}\n")
    print(f"wrote {out}")
    return 0


# ---------------------------------------------------------------- entry point
SUBCOMMANDS = (_add_corpus, _add_preview, _add_train, _add_evaluator, _add_eval, _add_export, _add_serve,
               _add_hash_key, _add_generate, _add_guidance_report, _add_motion_check, _add_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="freemotion", description="FreeMotion: number-free text-to-motion.")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in SUBCOMMANDS:
        add(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
