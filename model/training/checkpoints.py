"""A training run's files: the checkpoint of each stage in the run directory, what training writes and
`freemotion export` reads (torch), and the weights a run may start from instead of from scratch."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from model.config import ModelConfig
from model.training.network import GenerationModule, InteractionModule

CHECKPOINTS = {"1": "stage1.pt", "2": "stage2.pt", "spatial": "spatial.pt"}


def load_checkpoint(path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


@dataclass
class Run:
    generation: GenerationModule
    interaction: InteractionModule
    hinted: bool  # spatial.pt was found: its hint encoder is trained
    config: ModelConfig
    mean: np.ndarray
    std: np.ndarray
    checkpoints: dict  # stage -> file, step, elapsed, finished, init_from


def load_run(run_dir) -> Run:
    """The generation module of stage1.pt and the interaction module of spatial.pt, else stage2.pt."""
    run_dir = Path(run_dir)
    found = {stage: run_dir / name for stage, name in CHECKPOINTS.items() if (run_dir / name).exists()}
    for stage in ("1", "2"):
        if stage not in found:
            raise FileNotFoundError(f"{run_dir / CHECKPOINTS[stage]} is missing: train stage {stage} first")
    checkpoints = {stage: load_checkpoint(path) for stage, path in found.items()}
    config = ModelConfig(**checkpoints["1"]["model_config"])
    for stage, checkpoint in checkpoints.items():
        if ModelConfig(**checkpoint["model_config"]) != config:
            raise ValueError(f"{found[stage]} has another model config than {found['1']}")
    generation = GenerationModule(config)
    generation.load_state_dict(checkpoints["1"]["model"])
    interaction = InteractionModule(GenerationModule(config))
    interaction.load_state_dict(checkpoints["spatial" if "spatial" in found else "2"]["model"])
    info = {
        stage: {
            "file": str(found[stage]),
            **{key: c[key] for key in ("step", "elapsed", "finished")},
            "init_from": c.get("init_from"),
        }
        for stage, c in checkpoints.items()
    }
    return Run(
        generation.eval(),
        interaction.eval(),
        "spatial" in found,
        config,
        checkpoints["1"]["mean"].numpy(),
        checkpoints["1"]["std"].numpy(),
        info,
    )


@dataclass(frozen=True)
class InitialWeights:
    """Where stages 1 and 2 start instead of from scratch (export.onnx_weights.read_bundle reads them
    from a bundle): the served modules' state dicts, the network and corpus statistics they were
    trained with, and where they came from (recorded in the checkpoints)."""

    config: ModelConfig
    generation: dict
    interaction: dict
    mean: np.ndarray
    std: np.ndarray
    source: dict
