"""The `freemotion` command: one dispatcher over the commands of each package (model/cli.py: corpus,
preview, train, evaluator, eval; export/cli.py: export; this module: serve, hash-key and generate).
The measurement tools are `python -m tools` (tools/cli.py), outside the package. Each subcommand
imports its implementation only when it runs, so the serving process never imports torch or the
training code.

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
    from service.engine import Engine
    from service.errors import validation_fields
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


# ---------------------------------------------------------------- entry point
COMMANDS = (_add_serve, _add_hash_key, _add_generate)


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
