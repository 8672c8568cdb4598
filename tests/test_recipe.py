"""docs/training.md's training recipe, command by command, at tiny budgets: what a newcomer runs to make the
next model works from a fresh clone (the shipped bundle as the starting point, no checkpoints)."""

import re
import shlex
from pathlib import Path

import pytest

from export.bundle import verify_bundle
from service.cli import main
from service.settings import DEFAULT_BUNDLE

TRAINING = Path(__file__).resolve().parents[1] / "docs" / "training.md"


def recipe() -> list[list[str]]:
    """The commands of docs/training.md's full recipe block, each as the arguments of `freemotion`."""
    text = TRAINING.read_text()
    block = text[text.index("The full recipe") :].split("```")[1]
    return [shlex.split(line)[1:] for line in block.strip().splitlines()]


def tiny(args: list[str], runs: Path) -> list[str]:
    """A recipe command at a tiny budget, its run folders under `runs`."""
    line = shlex.join(args).replace("../runs", str(runs)).replace("--init-from bundle", f"--init-from {DEFAULT_BUNDLE}")
    line = re.sub(r"--clips \d+", "--clips 60", line)
    line = re.sub(r"--minutes \d+", "--steps 2 --batch 4 --threads 1 --val-every 1000", line)
    return shlex.split(line)


@pytest.mark.slow
def test_the_readme_recipe_runs_at_tiny_budgets(tmp_path):
    commands = recipe()
    assert [args[0] for args in commands] == [
        "corpus",
        "train",
        "train",
        "train",
        "export",
        "text-bank",
        "guidance-interval",
        "partner-guidance",
    ]
    trains = [args for args in commands if args[0] == "train"]
    assert all("--partner-frames" in args and "--mirror" in args for args in trains)
    for args in commands:
        assert main(tiny(args, tmp_path)) == 0, args
    manifest = verify_bundle(tmp_path / "bundle_v12")
    assert manifest.model_config.partner_frames and manifest.sampler.guidance_interval == (800, 999)
    assert (manifest.sampler.partner_guidance, manifest.sampler.partner_intervals) == (3.0, ((0, 199), (800, 999)))
    assert manifest.spatial_control
