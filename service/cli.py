"""The `freemotion` command: one dispatcher over the commands of each package (model/cli.py: corpus,
preview, train, evaluator, eval; export/cli.py: export; this module: serve, hash-key, generate and the
bundle measurements). Each subcommand imports its implementation only when it runs, so the serving
process never imports torch or the training code.

A subcommand is a pair: `_add_NAME(subparsers)` declares its arguments and sets `run=_run_NAME`.
"""
from __future__ import annotations

import argparse
import sys

from export import cli as export_cli
from model import cli as model_cli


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
COMMANDS = (_add_serve, _add_hash_key, _add_generate, _add_guidance_report, _add_motion_check, _add_bench)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="freemotion", description="FreeMotion: number-free text-to-motion.")
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (*model_cli.COMMANDS, *export_cli.COMMANDS, *COMMANDS):
        add(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())
