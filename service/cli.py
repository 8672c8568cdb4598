"""The `freemotion` command: one dispatcher over the commands of each package (model/data/cli.py: corpus,
preview; model/training/cli.py: train; model/evaluation/cli.py: evaluator; export/cli.py: export and the
bundle's tuning; this module: eval, which scores a bundle through the engine, serve, hash-key and
generate).
The measurement tools are `python -m tools` (tools/cli.py), outside the package. Each subcommand
imports its implementation only when it runs, so the serving process never imports torch or the
training code.

A subcommand is a pair: `_add_NAME(subparsers)` declares its arguments and sets `run=_run_NAME`.
"""

from __future__ import annotations

import argparse
import json
import sys

from export import cli as export_cli
from model.data import cli as data_cli
from model.evaluation import cli as evaluation_cli
from model.training import cli as training_cli


# ---------------------------------------------------------------- serve
def _add_serve(subparsers) -> None:
    p = subparsers.add_parser(
        "serve",
        help="serve the REST API (POST /v1/motions, /docs)",
        description="Serve the model bundle over HTTP (settings from FREEMOTION_* variables; "
        "FREEMOTION_BUNDLE picks the bundle, default the committed bundle/).",
    )
    p.add_argument("--host", help="interface to listen on (default FREEMOTION_HOST or 127.0.0.1)")
    p.add_argument("--port", type=int, help="port (default FREEMOTION_PORT or 8000)")
    p.add_argument(
        "--ray",
        action="store_true",
        help="serve on Ray Serve: replicas of the service behind Ray's proxy, on a local Ray instance or "
        "the cluster FREEMOTION_RAY_ADDRESS names (needs the ray extra: pip install freemotion[ray])",
    )
    p.set_defaults(run=_run_serve)


def _run_serve(args) -> int:
    import logging

    import uvicorn

    from service.app import create_app
    from service.server import serve_workers, uvicorn_config
    from service.settings import MEMORY_STORE, Settings

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    settings = Settings()
    if args.ray:
        return _run_ray(settings, args)
    if settings.workers > 1:
        if settings.job_store == MEMORY_STORE:
            raise SystemExit(
                f"freemotion serve: {settings.workers} workers need FREEMOTION_JOB_STORE, a Redis URL: with each "
                "worker's own memory a job or rig made by one worker is unknown to the others"
            )
        return serve_workers(settings, args.host, args.port)
    server = uvicorn.Server(uvicorn_config(create_app(settings), settings, args.host, args.port))
    server.run()
    return 0 if server.started else 1


def _run_ray(settings, args) -> int:
    import signal

    try:
        from service import ray_app
    except ImportError as error:
        raise SystemExit(f"freemotion serve --ray needs Ray Serve ({error}): pip install 'freemotion[ray]'") from None

    def interrupt(signum, frame):  # SIGTERM takes the application down as Ctrl-C does
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)
    try:
        ray_app.run(settings, args.host, args.port)
    except KeyboardInterrupt:
        pass
    return 0


# ---------------------------------------------------------------- hash-key
def _add_hash_key(subparsers) -> None:
    p = subparsers.add_parser(
        "hash-key",
        help="print the sha256 digest of an API key, for FREEMOTION_API_KEYS",
        description="Print the digest to list in FREEMOTION_API_KEYS for an API key "
        "(the server keeps digests only). With no KEY, a new random key is "
        "made and printed with its digest.",
    )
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
    p = subparsers.add_parser(
        "generate",
        help="generate a motion in-process (no server) into a file",
        description="Run the service's engine in this process: text and a person count in, "
        "a JSON, GLB or BVH file out (BVH of 2+ persons: a zip, one file each).",
    )
    p.add_argument("text", nargs="?", help="the scene or interaction description (or --segment, repeated)")
    p.add_argument(
        "--segment",
        action="append",
        dest="segments",
        metavar="TEXT:SECONDS",
        type=segment_option,
        help="a timeline in place of the text: this text for that many seconds, then the next --segment's",
    )
    p.add_argument("--persons", type=int, default=1, help="number of persons (default 1)")
    p.add_argument(
        "--person-text",
        action="append",
        dest="person_texts",
        metavar="TEXT",
        help="one individual description per person, in order (repeat it persons times)",
    )
    p.add_argument(
        "--duration",
        type=float,
        help="seconds (default 4; longer than the model's window is made in overlapping windows)",
    )
    p.add_argument("--seed", type=int, help="seed (drawn and printed when absent)")
    p.add_argument("--steps", type=int, help="sampler steps (default: the model's)")
    p.add_argument("--guidance", type=float, help="classifier-free guidance scale (default: the model's)")
    p.add_argument("--loop", action="store_true", default=None, help="make the clip loop (its end meets its start)")
    p.add_argument("--in-place", action="store_true", default=None, help="take the pelvis's horizontal travel out")
    p.add_argument("--rig", choices=["smpl", "mixamo"], help="joint names: the model's (default) or Mixamo's")
    p.add_argument(
        "--targets",
        type=json_option,
        help="joint targets as the API's `targets`, a JSON list, e.g. "
        '\'[{"person": 0, "joint": "pelvis", "time": 3.5, "position": [1, 0.93, 2.5]}]\'',
    )
    p.add_argument(
        "--mode", choices=["recursive", "parallel"], help="persons one after another (default) or all at once"
    )
    p.add_argument(
        "--contacts", choices=["auto", "none"], help="plan the contacts the text implies (auto, the default) or not"
    )
    p.add_argument(
        "--turns", choices=["auto", "none"], help="plan the turns the text implies (auto, the default) or not"
    )
    p.add_argument(
        "--heights",
        choices=["auto", "none"],
        help="plan how low the text takes the pelvis (sitting, kneeling: auto, the default) or not",
    )
    p.add_argument("--out", required=True, help="output file: .json, .glb, .bvh (one person) or .zip (BVH per person)")
    p.set_defaults(run=_run_generate)


def segment_option(value: str) -> dict:
    """--segment TEXT:SECONDS as a segment of the request (its last colon parts text and seconds)."""
    text, _, seconds = value.rpartition(":")
    try:
        duration = float(seconds)
    except ValueError:
        duration = None
    if not text or duration is None:
        raise argparse.ArgumentTypeError(f"{value!r} is not TEXT:SECONDS, e.g. 'a person waves:3'")
    return {"text": text, "duration": duration}


def json_option(value: str):
    try:
        return json.loads(value)
    except json.JSONDecodeError as error:
        raise argparse.ArgumentTypeError(f"not JSON ({error})") from None


def _run_generate(args) -> int:
    from pathlib import Path

    from pydantic import ValidationError

    from export.bundle import BundleError
    from service.engine import Engine
    from service.errors import fields_message, validation_fields
    from service.formats.encoding import encode
    from service.schemas import Limits, MotionRequest, resolve
    from service.settings import Settings

    out = Path(args.out)
    fmt = FORMAT_OF_SUFFIX.get(out.suffix.lower())
    if fmt is None:
        raise SystemExit(f"freemotion generate: --out must end in one of {', '.join(FORMAT_OF_SUFFIX)}")
    if fmt == "bvh" and (out.suffix.lower() == ".zip") != (args.persons > 1):
        raise SystemExit("freemotion generate: BVH is one .bvh file for one person, a .zip for more")
    options = (
        "text",
        "segments",
        "persons",
        "person_texts",
        "duration",
        "seed",
        "steps",
        "guidance",
        "loop",
        "in_place",
        "rig",
        "targets",
        "mode",
        "contacts",
        "turns",
        "heights",
    )
    fields = {key: value for key in options if (value := getattr(args, key)) is not None}

    def refuse(errors):
        raise SystemExit(f"freemotion generate: {fields_message(validation_fields(errors))}")

    try:
        request = MotionRequest(**fields, format=fmt)
    except ValidationError as error:
        refuse(error.errors())
    settings = Settings()
    try:
        engine = Engine(
            settings.bundle,
            threads=settings.threads,
            separation=settings.separation,
            grounding=settings.text_grounding,
            foot_locking=settings.foot_locking,
        )
    except BundleError as error:
        raise SystemExit(f"freemotion generate: {error}") from None
    if errors := Limits.served(engine, settings.max_persons, settings.max_steps, settings.max_duration).check(request):
        refuse(errors)
    motion = engine.generate(resolve(request, engine))
    out.write_bytes(encode(motion, fmt, engine.manifest, request.rig)[0])
    reached = f", targets within {max(t['error'] for t in motion.targets):.3f} m" if motion.targets else ""
    print(
        f"wrote {out}: {len(motion.joints)} persons, {motion.frames} frames at {motion.fps} fps, seed {motion.seed}, "
        f"{motion.timing['total_ms'] / 1000:.2f} s{reached}"
    )
    return 0


# ---------------------------------------------------------------- eval
def _add_eval(subparsers) -> None:
    p = subparsers.add_parser(
        "eval",
        help="evaluate a model bundle as served (text-to-motion, motion check, spatial control, groups, probes)",
        description="Score the bundle in --bundle through the service's own engine on the "
        "corpus's test split with the contrastive evaluator; prints markdown tables "
        "and writes them as JSON.",
    )
    p.add_argument("--corpus", required=True, help="corpus directory (InterHuman layout; test and val splits)")
    p.add_argument("--bundle", required=True, help="model bundle directory (freemotion export)")
    p.add_argument("--evaluator", required=True, help="evaluator checkpoint (evaluator.pt)")
    p.add_argument("--seeds", type=int, default=3, help="repeats over sampler seeds (default 3)")
    p.add_argument("--clips", type=int, default=96, help="clips per text-to-motion test set (default 96)")
    p.add_argument("--spatial-clips", type=int, default=32, help="clips per spatial-control set (default 32)")
    p.add_argument("--group-clips", type=int, default=16, help="clips per group size, 3 and 4 persons (default 16)")
    p.add_argument("--steps", type=int, help="sampler steps (default: the bundle's)")
    p.add_argument("--guidance", type=float, help="classifier-free guidance scale (default: the bundle's)")
    p.add_argument(
        "--no-parallel", dest="parallel", action="store_false", help="leave out the rows of the service's parallel mode"
    )
    p.add_argument("--threads", type=int, default=2, help="onnxruntime and torch threads (default 2)")
    p.add_argument(
        "--parts",
        help="comma-separated parts to run, for a quick check: motion, unseen, single, "
        "pair, spatial_single, spatial_pair, groups, probes (default all)",
    )
    p.add_argument("--out", default="eval.json", help="JSON results (default eval.json)")
    p.add_argument(
        "--embed",
        action="store_true",
        help="also write the results into the bundle's manifest (the eval record /v1/capabilities shows)",
    )
    p.add_argument(
        "--against",
        metavar="EVAL_JSON",
        help="an earlier eval's JSON (e.g. of the shipped bundle, same evaluator): adds a table of which "
        "figures are better or worse beyond the seed spread",
    )
    p.set_defaults(run=_run_eval)


def _run_eval(args) -> int:
    import json
    import os
    from pathlib import Path

    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # as for train
    from export.bundle import BundleError, embed_eval
    from model.evaluation import evaluate
    from service.engine import Engine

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
        cfg = evaluate.EvalConfig(
            seeds=args.seeds,
            clips=args.clips,
            spatial_clips=args.spatial_clips,
            group_clips=args.group_clips,
            steps=args.steps,
            guidance_scale=args.guidance,
            parallel=args.parallel,
            threads=args.threads,
            parts=parts,
        )
        results = evaluate.evaluate(args.corpus, Engine(args.bundle, threads=cfg.threads), args.evaluator, cfg)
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


# ---------------------------------------------------------------- entry point
COMMANDS = (_add_eval, _add_serve, _add_hash_key, _add_generate)


def dispatch(prog: str, description: str, commands, argv: list[str] | None = None) -> int:
    """Parse argv against the commands (each an _add_NAME) and run the one it names."""
    parser = argparse.ArgumentParser(prog=prog, description=description)
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in commands:
        add(subparsers)
    args = parser.parse_args(argv)
    return args.run(args)


def main(argv: list[str] | None = None) -> int:
    return dispatch(
        "freemotion",
        "FreeMotion: number-free text-to-motion.",
        (*data_cli.COMMANDS, *training_cli.COMMANDS, *evaluation_cli.COMMANDS, *export_cli.COMMANDS, *COMMANDS),
        argv,
    )


if __name__ == "__main__":
    sys.exit(main())
