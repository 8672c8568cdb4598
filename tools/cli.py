"""`python -m tools COMMAND`, from a checkout: the measurement tools, which stay out of the serving
package (bench needs the dev extra, and its torch comparison the train extra).

A subcommand is a pair: `_add_NAME(subparsers)` declares its arguments and sets `run=_run_NAME`.
"""

from __future__ import annotations

import sys

from service.cli import dispatch


# ---------------------------------------------------------------- guidance-report
def _add_guidance_report(subparsers) -> None:
    p = subparsers.add_parser(
        "guidance-report",
        help="measure explicit guidance on a bundle (errors, naturalness, contacts, latency)",
        description="Generate with the engine over seeds and prompts: target errors per kind "
        "of target with foot skating and joint accelerations guided vs unguided, "
        "a handshake with the separation term on and off, the contacts planned for "
        "touching prompts and how many meet, and the latency of 1-3 "
        "person requests; prints the tables.",
    )
    p.add_argument("--bundle", help="model bundle directory (default FREEMOTION_BUNDLE or the committed bundle/)")
    p.add_argument("--seeds", type=int, default=4, help="seeds per prompt (default 4)")
    p.add_argument("--steps", type=int, help="sampler steps (default: the model's)")
    p.set_defaults(run=_run_guidance_report)


def _run_guidance_report(args) -> int:
    from export.bundle import BundleError
    from service.settings import Settings
    from tools.guidance_report import guidance_report

    settings = Settings()
    try:
        guidance_report(args.bundle or settings.bundle, seeds=args.seeds, steps=args.steps, threads=settings.threads)
    except BundleError as error:
        raise SystemExit(f"python -m tools guidance-report: {error}") from None
    return 0


# ---------------------------------------------------------------- motion-check
def _add_motion_check(subparsers) -> None:
    p = subparsers.add_parser(
        "motion-check",
        help="does a bundle's motion do what the text says? speeds, heights, probes, in minutes",
        description="Generate walk, run, jump, squat and wave prompts through the service's "
        "engine and compare net speed, pelvis rise and drop and wrist height with "
        "the corpus; then the semantic probes (tools/motion_check.py).",
    )
    p.add_argument("--bundle", help="model bundle directory (default FREEMOTION_BUNDLE or the committed bundle/)")
    p.add_argument("--seeds", type=int, default=3, help="seeds per prompt (default 3)")
    p.add_argument("--guidance", default="", help="comma-separated guidance scales to compare (default: the model's)")
    p.add_argument("--steps", type=int, help="sampler steps (default: the model's)")
    p.add_argument("--no-probes", action="store_true", help="skip the semantic probes")
    p.add_argument(
        "--unseen-wording",
        action="store_true",
        help="word the kinds with verbs the corpus never uses (model/evaluation/motion_goals.py UNSEEN_WORDING)",
    )
    p.set_defaults(run=_run_motion_check)


def _run_motion_check(args) -> int:
    from export.bundle import BundleError
    from service.settings import Settings
    from tools.motion_check import motion_check

    settings = Settings()
    try:
        scales = tuple(float(s) for s in args.guidance.split(",") if s.strip()) or (None,)
    except ValueError:
        raise SystemExit(
            f"python -m tools motion-check: --guidance takes numbers separated by commas, not {args.guidance!r}"
        ) from None
    try:
        motion_check(
            args.bundle or settings.bundle,
            seeds=args.seeds,
            guidance_scales=scales,
            steps=args.steps,
            probes=not args.no_probes,
            threads=settings.threads,
            unseen_wording=args.unseen_wording,
        )
    except BundleError as error:
        raise SystemExit(f"python -m tools motion-check: {error}") from None
    return 0


# ---------------------------------------------------------------- bench
def _add_bench(subparsers) -> None:
    p = subparsers.add_parser(
        "bench",
        help="benchmark the real server: latency, load with batching on/off, "
        "torch vs onnxruntime, GFLOP/s vs peak, memory",
        description="Start `freemotion serve` on loopback and measure everything in one run "
        "(tools/bench.py); print the table and write it to --out.",
    )
    p.add_argument("--bundle", help="model bundle directory (default FREEMOTION_BUNDLE or the committed bundle/)")
    p.add_argument("--out", default="docs/benchmarks.md", help="markdown file to write (default docs/benchmarks.md)")
    p.add_argument("--repeats", type=int, default=5, help="requests per person count for latency (default 5)")
    p.add_argument("--load-requests", type=int, default=32, help="requests per load level (default 32)")
    p.add_argument("--soak-requests", type=int, default=2000, help="requests of the memory soak (default 2000)")
    p.add_argument(
        "--admission",
        action="store_true",
        help="only the admission run: light-request latency alone and with 8 heavy requests in flight, "
        "the refusal of a request too large for the server, resident memory around heavy jobs "
        "(printed, not written)",
    )
    p.add_argument(
        "--against",
        metavar="BUNDLE",
        help="only a lever's figures: latency of 1-3 persons and throughput at 16 clients of --bundle "
        "against BUNDLE (e.g. the shipped one), in one run (printed, not written)",
    )
    p.add_argument(
        "--against-code",
        metavar="DIR",
        help="only a lever's figures as --against gives them, of this checkout's code against the code of "
        "the checkout at DIR (e.g. `git worktree add DIR HEAD~1`), both serving --bundle",
    )
    p.add_argument(
        "--timeline",
        action="store_true",
        help="only the timeline run: streamed 10, 20, 30 and 60 s requests of 1 and 2 persons, their "
        "windows, time to the first chunk and to the result (printed, not written)",
    )
    p.add_argument(
        "--ray",
        action="store_true",
        help="only the Ray Serve run: throughput at 16 clients of one process against 2 replicas x 1 "
        "thread on Ray Serve (printed, not written; needs the ray extra)",
    )
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="only the workers run: throughput at 16 clients and one request alone, of one process of 2 "
        "threads against N worker processes of 1 thread (FREEMOTION_WORKERS; needs redis-server) "
        "(printed, not written)",
    )
    p.set_defaults(run=_run_bench)


def _run_bench(args) -> int:
    import datetime
    from pathlib import Path

    from export.bundle import BundleError
    from service.settings import Settings

    try:
        from tools.bench import (
            format_report,
            run_admission_bench,
            run_against_bench,
            run_bench,
            run_ray_bench,
            run_timeline_bench,
            run_workers_bench,
        )
    except ImportError as error:  # its HTTP client comes with the dev extra
        raise SystemExit(f"python -m tools bench needs the dev extra (pip install -e '.[dev]'): {error}") from None
    if args.admission:
        run_admission_bench(args.bundle or Settings().bundle)
        return 0
    if args.ray:
        run_ray_bench(args.bundle or Settings().bundle)
        return 0
    if args.timeline:
        run_timeline_bench(args.bundle or Settings().bundle)
        return 0
    if args.against or args.against_code:
        bundle = Path(args.bundle or Settings().bundle).resolve()
        run_against_bench(bundle, Path(args.against).resolve() if args.against else bundle, args.against_code)
        return 0
    if args.workers:
        run_workers_bench(args.bundle or Settings().bundle, args.workers)
        return 0
    try:
        results = run_bench(
            args.bundle or Settings().bundle,
            repeats=args.repeats,
            load_requests=args.load_requests,
            soak_requests=args.soak_requests,
        )
    except BundleError as error:
        raise SystemExit(f"python -m tools bench: {error}") from None
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(
        f"# Serving benchmark\n\n`python -m tools bench`, run on {datetime.date.today()}. "
        "Where the time goes and why the unmet goals are out of reach: "
        f"[performance.md](performance.md).\n\n"
        f"{format_report(results)}\n"
    )
    print(f"wrote {out}")
    return 0


# ---------------------------------------------------------------- soak
def _add_soak(subparsers) -> None:
    p = subparsers.add_parser(
        "soak",
        help="the locust kit against a real server for many minutes: failures by kind, latency, memory",
        description="Start `freemotion serve` (or on Ray Serve, 2 replicas) and run "
        "tools/locustfile.py against it headless; print the requests, the failures "
        "by kind, p50/p95/p99 and the serving memory warm and at the end "
        "(tools/soak.py).",
    )
    p.add_argument("--bundle", help="model bundle directory (default FREEMOTION_BUNDLE or the committed bundle/)")
    p.add_argument("--minutes", type=float, default=30.0, help="length of the soak (default 30)")
    p.add_argument("--users", type=int, default=16, help="locust users (default 16)")
    p.add_argument("--ray", action="store_true", help="on Ray Serve, 2 replicas x 1 thread (needs the ray extra)")
    p.add_argument("--kill-every", type=float, metavar="SECONDS", help="with --ray, SIGKILL a replica this often")
    p.set_defaults(run=_run_soak)


def _run_soak(args) -> int:
    from service.settings import Settings
    from tools.soak import run_soak

    if args.kill_every and not args.ray:
        raise SystemExit("python -m tools soak: --kill-every kills Ray replicas: add --ray")
    run_soak(args.bundle or Settings().bundle, args.minutes, args.users, ray=args.ray, kill_every=args.kill_every)
    return 0


COMMANDS = (_add_guidance_report, _add_motion_check, _add_bench, _add_soak)


def main(argv: list[str] | None = None) -> int:
    return dispatch("python -m tools", "FreeMotion's measurement tools.", COMMANDS, argv)


if __name__ == "__main__":
    sys.exit(main())
