"""The data commands of `freemotion`: corpus and preview. Each imports its implementation only when it
runs.

A subcommand is a pair: `_add_NAME(subparsers)` declares its arguments and sets `run=_run_NAME`.
"""
from __future__ import annotations

from model.features import MODEL_FPS  # numpy only: keeps the command line torch-free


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
    from model.data.corpus.build import build_corpus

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

    from model.data import preview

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


COMMANDS = (_add_corpus, _add_preview)
