"""The evaluator command of `freemotion`: evaluator, which trains the contrastive text-motion evaluator
that `freemotion eval` (service/cli.py, through the service's engine) scores bundles with. It imports
torch only when it runs.

A subcommand is a pair: `_add_NAME(subparsers)` declares its arguments and sets `run=_run_NAME`.
"""

from __future__ import annotations


# ---------------------------------------------------------------- evaluator
def _add_evaluator(subparsers) -> None:
    p = subparsers.add_parser(
        "evaluator",
        help="train the contrastive text-motion evaluator that eval uses",
        description="Train the contrastive text-motion evaluator on the corpus's train split "
        "(scene texts, 1-2 persons); validation retrieval is printed as it goes.",
    )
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

    from model.evaluation.evaluator import EvaluatorConfig, train_evaluator

    torch.set_num_threads(args.threads)
    config = EvaluatorConfig.tiny() if args.config == "tiny" else EvaluatorConfig()
    try:
        train_evaluator(args.corpus, args.out, steps=args.steps, batch=args.batch, seed=args.seed, config=config)
    except (FileNotFoundError, ValueError) as error:
        raise SystemExit(f"freemotion evaluator: {error}") from None
    return 0


COMMANDS = (_add_evaluator,)
