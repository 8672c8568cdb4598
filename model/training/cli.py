"""The training command of `freemotion`: train. It imports torch and the training code only when it
runs.

A subcommand is a pair: `_add_NAME(subparsers)` declares its arguments and sets `run=_run_NAME`.
"""

from __future__ import annotations


# ---------------------------------------------------------------- train
def _add_train(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the denoisers (stage 1, stage 2, spatial control)",
        description="Train the generation module (stage 1), the interaction module (stage 2) "
        "and its spatial control (spatial) on a corpus; checkpoints and log.jsonl "
        "go to --out.",
    )
    p.add_argument("--corpus", required=True, help="corpus directory (InterHuman layout with stats.npz)")
    p.add_argument("--out", required=True, help="run directory: stage1.pt, stage2.pt, spatial.pt, log.jsonl")
    p.add_argument(
        "--stage",
        choices=("1", "2", "spatial", "all"),
        default="all",
        help="stage to train; all runs 1, 2, spatial in turn (default all)",
    )
    p.add_argument("--steps", type=int, help="optimiser steps per stage (the cosine schedule's length)")
    p.add_argument(
        "--minutes",
        type=float,
        help="wall-clock budget per stage: stops and saves when spent (without --steps the cosine schedule spans it)",
    )
    p.add_argument("--batch", type=int, default=32, help="batch size (default 32)")
    p.add_argument("--crop", type=int, default=120, help="longest training window in frames (default 120)")
    p.add_argument(
        "--config", choices=("cpu_default", "tiny"), default="cpu_default", help="network size (default cpu_default)"
    )
    p.add_argument("--seed", type=int, default=0, help="seed of initialisation and data order (default 0)")
    p.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    p.add_argument("--val-every", type=int, default=250, help="validation and checkpoint interval (default 250)")
    p.add_argument(
        "--lr", type=float, help="peak learning rate (default: each stage's own, model/training/train.py STAGE_LR)"
    )
    p.add_argument(
        "--ema-decay",
        type=float,
        default=0.0,
        help="decay of an exponential moving average of the weights, which the checkpoints then serve "
        "(default 0: none)",
    )
    p.add_argument("--warmup", type=int, default=200, help="linear warm-up steps (default 200)")
    p.add_argument(
        "--lr-floor",
        type=float,
        default=0.0,
        help="the cosine schedule ends at this fraction of the peak learning rate (default 0)",
    )
    p.add_argument(
        "--timestep-power",
        type=float,
        default=1.0,
        help="training timesteps t = 1000 u^p, u uniform: below 1 the noisier steps come up more often "
        "(default 1: uniform)",
    )
    p.add_argument(
        "--interaction-max-t",
        type=int,
        help="stages 2 and spatial: the interaction loss terms (distance map, joint affinity, reach) on the "
        "samples noised to at most this timestep; 999: every one (default: the other geometric terms' "
        "bound, model/training/losses.py GEOMETRIC_MAX_T)",
    )
    p.add_argument(
        "--mirror",
        help="mirror images half of the time: of every example (all, the default), only of those whose "
        "texts name a side (sided: a text with no side keeps the corpus's side), or none",
    )
    p.add_argument(
        "--loss-weight",
        action="append",
        default=[],
        metavar="TERM=WEIGHT",
        help="override one loss weight of model/training/losses.py LossWeights, e.g. velocity=3 (repeatable)",
    )
    p.add_argument("--d-model", type=int, help="transformer width (default: the --config's)")
    p.add_argument("--blocks", type=int, help="transformer blocks (default: the --config's)")
    p.add_argument("--ff-dim", type=int, help="feed-forward width (default: the --config's)")
    p.add_argument(
        "--text-gain",
        type=float,
        help="factor on the sentence embedding before the network's text linear (default: the --config's)",
    )
    p.add_argument(
        "--partner-frames",
        action="store_true",
        help="the interaction module also reads the others' features of each frame directly "
        "(model/config.py partner_frames; allowed with --init-from: the new layer starts at zero)",
    )
    p.add_argument(
        "--init-from",
        metavar="BUNDLE",
        help="start stages 1 and 2 from the weights of this model bundle (e.g. bundle, the shipped one) "
        "instead of from scratch; the network size is the bundle's (--partner-frames may be "
        "added), and its feature statistics normalise the corpus, which may be a wider one",
    )
    p.add_argument("--resume", action="store_true", help="continue from the checkpoints in --out")
    p.set_defaults(run=_run_train)


def _loss_weights(overrides: list[str]):
    from dataclasses import fields, replace

    from model.training.losses import LossWeights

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
    from model.training.train import MODEL_CONFIGS, STAGES, TrainConfig, train

    given = {"interaction_max_t": args.interaction_max_t, "mirror": args.mirror}  # else TrainConfig's defaults
    try:
        cfg = TrainConfig(
            steps=args.steps,
            minutes=args.minutes,
            batch=args.batch,
            crop_frames=args.crop,
            seed=args.seed,
            threads=args.threads,
            val_every=args.val_every,
            lr=args.lr,
            ema_decay=args.ema_decay,
            warmup_steps=args.warmup,
            lr_floor=args.lr_floor,
            timestep_power=args.timestep_power,
            loss_weights=_loss_weights(args.loss_weight),
            **{name: value for name, value in given.items() if value is not None},
        )
    except ValueError as error:  # TrainConfig's checks, e.g. a bound that is not a timestep
        raise SystemExit(f"freemotion train: {error}") from None
    sizes = {
        name: value
        for name, value in (
            ("d_model", args.d_model),
            ("n_blocks", args.blocks),
            ("ff_dim", args.ff_dim),
            ("text_gain", args.text_gain),
        )
        if value is not None
    }
    stages = STAGES if args.stage == "all" else (args.stage,)
    if args.init_from and (sizes or args.config != "cpu_default"):
        raise SystemExit(
            "freemotion train: --init-from takes the bundle's network: leave out --config, --d-model, "
            "--blocks, --ff-dim and --text-gain"
        )
    try:
        initial = read_bundle(args.init_from) if args.init_from else None
        network = initial.config if initial is not None else MODEL_CONFIGS[args.config]()
        model_config = replace(network, **sizes, **({"partner_frames": True} if args.partner_frames else {}))
        results = train(args.corpus, args.out, stages, model_config, cfg, resume=args.resume, initial=initial)
    except (FileExistsError, FileNotFoundError, ValueError, BundleError, ExportError) as error:
        raise SystemExit(f"freemotion train: {error}") from None
    except KeyboardInterrupt:
        return 130  # the stage saved its checkpoint: --resume continues it
    for stage, val in results.items():
        print(f"stage {stage}: val loss {val['loss']:.4f}" if val else f"stage {stage}: no validation data")
    return 0


COMMANDS = (_add_train,)
