"""The export command of `freemotion`: a trained run to the onnxruntime model bundle (torch, imported
only when it runs)."""

from __future__ import annotations

from export.bundle import SamplerConfig
from model.diffusion import SOLVERS


# ---------------------------------------------------------------- export
def _add_export(subparsers) -> None:
    p = subparsers.add_parser(
        "export",
        help="export a trained run to the onnxruntime model bundle",
        description="Export the denoisers of --run (stage1.pt; spatial.pt, else stage2.pt) and "
        "the MiniLM text encoder to ONNX, checked against torch, with tokenizer.json "
        "and manifest.json (config, skeleton, statistics, eval figures, sha256 of "
        "every file).",
    )
    p.add_argument(
        "--run",
        dest="run_dir",
        metavar="DIR",
        required=True,
        help="run directory: stage1.pt, stage2.pt and (optional) spatial.pt",
    )
    p.add_argument("--out", required=True, help="bundle directory (created if missing; its bundle files are replaced)")
    p.add_argument(
        "--int8-text",
        choices=("auto", "on", "off"),
        default="auto",
        help="int8 text encoder weights: auto keeps them if their cosine to torch is >= 0.999, else "
        "float32 (default); on fails instead; off exports float32",
    )
    served = SamplerConfig()
    p.add_argument(
        "--steps", type=int, default=served.steps, help=f"the service's default sampler steps (default {served.steps})"
    )
    p.add_argument(
        "--solver",
        choices=tuple(SOLVERS),
        default=served.solver,
        help=f"the service's sampler (default {served.solver})",
    )
    p.add_argument(
        "--guidance",
        type=float,
        default=served.guidance_scale,
        help=f"the service's classifier-free guidance scale (default {served.guidance_scale:g})",
    )
    p.set_defaults(run=_run_export)


def _run_export(args) -> int:
    from export.onnx_export import ExportError, export_bundle

    try:
        export_bundle(
            args.run_dir,
            args.out,
            int8_text=args.int8_text,
            sampler=SamplerConfig(steps=args.steps, solver=args.solver, guidance_scale=args.guidance),
        )
    except (ExportError, FileNotFoundError, ValueError) as error:
        raise SystemExit(f"freemotion export: {error}") from None
    return 0


# ---------------------------------------------------------------- text-bank
def _add_text_bank(subparsers) -> None:
    p = subparsers.add_parser(
        "text-bank",
        help="give a bundle the bank of training texts it grounds requests in",
        description="Write text_bank.npz into --bundle: medoids of the sentence embeddings of "
        "the training texts of --corpus (the train split, and its mirrored texts), "
        "and contacts.npz and turns.npz: the contacts and turns measured in each one's clips "
        "(model.contacts, model.turns); name them in the manifest. The service then conditions "
        "on the mean of a request "
        "text's nearest bank texts (model.text_grounding) and plans their contacts and turns. "
        "Clears the bundle's eval record unless the bank's texts and vectors stay "
        "as they were: then run `freemotion eval --embed` again.",
    )
    p.add_argument("--bundle", required=True, help="bundle directory (from `freemotion export`)")
    p.add_argument("--corpus", required=True, help="the corpus the bundle was trained on")
    p.add_argument("--size", type=int, default=8192, help="most texts in the bank (default 8192)")
    p.add_argument("--neighbours", type=int, default=2, help="bank texts averaged for a request text (default 2)")
    p.add_argument(
        "--min-similarity",
        type=float,
        default=0.5,
        help="a request text whose nearest bank text is less similar than this (cosine) keeps its own "
        "embedding (default 0.5)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the k-means that picks the texts (default 0)")
    p.add_argument(
        "--contacts-only",
        action="store_true",
        help="keep the bundle's bank (its file, and so its eval record) and only measure its texts' "
        "contacts, turns and pelvis heights in --corpus, rewriting contacts.npz, turns.npz and heights.npz; "
        "needs no text encoder",
    )
    p.set_defaults(run=_run_text_bank)


def _run_text_bank(args) -> int:
    import json
    from pathlib import Path

    import numpy as np

    from export.bundle import TEXT_BANK, BundleError, add_text_bank, load_text_bank, verify_bundle
    from model.contacts import corpus_measures
    from model.data.loaders.interhuman import split_texts
    from model.features import mirror_text
    from model.text_grounding import build_text_bank, with_measures

    corpus = Path(args.corpus)
    if args.contacts_only:
        try:
            manifest = verify_bundle(args.bundle)
            bank = load_text_bank(args.bundle, manifest, contacts=False)
            if bank is None:
                raise BundleError(f"{args.bundle} has no text bank to measure contacts for")
            manifest = add_text_bank(
                args.bundle, with_measures(bank, corpus_measures(corpus, "train")), manifest.text_grounding["source"]
            )
        except (BundleError, ValueError) as error:
            raise SystemExit(f"freemotion text-bank: {error}") from None
        print(
            f"{args.bundle}: of {len(bank)} bank texts {manifest.text_grounding['contacts']['texts']} with "
            f"contacts, {manifest.text_grounding['turns']['texts']} with turns and "
            f"{manifest.text_grounding['heights']['texts']} with heights, "
            f"eval record {'kept' if manifest.eval else 'cleared'}"
        )
        return 0
    from model.evaluation.evaluator import sentence_embeddings  # the text encoder: the train extra

    texts = split_texts(corpus, "train")
    if not texts:
        raise SystemExit(f"freemotion text-bank: {corpus} has no train split texts")
    texts = sorted(set(texts) | {mirror_text(text) for text in texts})  # training reads both
    embeddings = sentence_embeddings(corpus, texts)
    try:
        bank = build_text_bank(
            texts,
            np.stack([embeddings[t] for t in texts]),
            args.size,
            args.neighbours,
            args.min_similarity,
            args.seed,
            corpus_measures(corpus, "train"),
        )
        meta = json.loads((corpus / "meta.json").read_text()) if (corpus / "meta.json").is_file() else {}
        source = {
            "split": "train",
            "texts": len(texts),
            "kmeans_seed": args.seed,
            "corpus": {key: meta.get(key) for key in ("generator_version", "seed", "clips")},
        }
        manifest = add_text_bank(args.bundle, bank, source)
    except (BundleError, ValueError) as error:
        raise SystemExit(f"freemotion text-bank: {error}") from None
    print(
        f"{args.bundle}: {len(bank)} of {len(texts)} training texts, "
        f"{manifest.text_grounding['contacts']['texts']} with contacts, "
        f"{manifest.text_grounding['turns']['texts']} with turns, "
        f"{manifest.files[TEXT_BANK]['size'] / 1e6:.1f} MB, "
        f"eval record {'kept' if manifest.eval else 'cleared'}"
    )
    return 0


# ---------------------------------------------------------------- guidance-interval
def _add_guidance_interval(subparsers) -> None:
    p = subparsers.add_parser(
        "guidance-interval",
        help="set the timesteps a bundle is served with guidance at",
        description="Serve --bundle with classifier-free guidance only at timesteps LOW <= t <= "
        "HIGH (of the schedule's training steps, 0 the cleanest): the other steps "
        "run the conditional model row alone, half the rows. Clears the bundle's "
        "eval record: run `freemotion eval --embed` again.",
    )
    p.add_argument("--bundle", required=True, help="bundle directory (from `freemotion export`)")
    p.add_argument("interval", help="LOW,HIGH, e.g. 400,999; or `all` to guide every step again")
    p.set_defaults(run=_run_guidance_interval)


def _run_guidance_interval(args) -> int:
    from export.bundle import BundleError, set_guidance_interval

    try:
        manifest = set_guidance_interval(args.bundle, parsed_interval(args.interval))
    except (BundleError, ValueError) as error:
        raise SystemExit(f"freemotion guidance-interval: {error}") from None
    print(f"{args.bundle}: guidance at {manifest.sampler.guidance_interval or 'every step'}")
    return 0


def parsed_interval(text: str) -> tuple[int, int] | None:
    """LOW,HIGH as a pair of timesteps; `all` as None (every step)."""
    if text == "all":
        return None
    try:
        low, high = (int(bound) for bound in text.split(","))
    except ValueError:
        raise ValueError(f"an interval is LOW,HIGH or all, not {text}") from None
    return low, high


# ---------------------------------------------------------------- partner-guidance
def _add_partner_guidance(subparsers) -> None:
    p = subparsers.add_parser(
        "partner-guidance",
        help="set how strongly a bundle's interaction module follows the other persons",
        description="Serve --bundle with partner guidance SCALE: the interaction module's "
        "prediction is extrapolated away from the generation module's prediction "
        "of the same person alone (1: the interaction module as trained), at the "
        "timesteps of each --interval. Each such interaction call adds a generation call. "
        "Clears the bundle's eval record: run `freemotion eval --embed` again.",
    )
    p.add_argument("--bundle", required=True, help="bundle directory (from `freemotion export`)")
    p.add_argument("scale", type=float, help="at least 1, e.g. 2.0; 1 turns it off")
    p.add_argument(
        "--interval",
        action="append",
        default=[],
        help="LOW,HIGH: at timesteps LOW <= t <= HIGH only (of the schedule's training steps, 0 the "
        "cleanest); repeat it for more, e.g. --interval 0,199 --interval 800,999 for the last and "
        "the first steps of 50; none: every step",
    )
    p.set_defaults(run=_run_partner_guidance)


def _run_partner_guidance(args) -> int:
    from export.bundle import BundleError, set_partner_guidance

    try:
        intervals = [parsed_interval(text) for text in args.interval]
        if None in intervals:
            raise ValueError("an --interval is LOW,HIGH: leave it out to guide every step")
        manifest = set_partner_guidance(args.bundle, args.scale, intervals)
    except (BundleError, ValueError) as error:
        raise SystemExit(f"freemotion partner-guidance: {error}") from None
    sampler = manifest.sampler
    print(
        f"{args.bundle}: partner guidance {sampler.partner_guidance:g} at {sampler.partner_intervals or 'every step'}"
    )
    return 0


COMMANDS = (_add_export, _add_text_bank, _add_guidance_interval, _add_partner_guidance)
