"""A bundle's denoiser weights read back into torch modules, so that training can go on from the model
that is served (`freemotion train --init-from BUNDLE`): the checkpoints of a run stay out of git, and
the bundle is what every clone has.

torch.onnx.export keeps a parameter under its state-dict name where it stays an initializer of its own.
A Linear's weight becomes the transposed right operand of a MatMul instead, under a generated name; the
node is named after the scopes of the modules that were called on the way ("/blocks.0/attn/qkv/MatMul").
A scope is the path relative to the scope above it, a module called again gets a numbered one
("/motion_1/"), and a module whose methods rather than its forward were called has none (the embedding's
Linears appear as "/motion/MatMul"), so a MatMul is matched to the shortest weight path that holds its
scopes in order. The exporter may also share one initializer between equal weights through Identity
nodes, which are followed.

Whatever the matching finds is checked the way an export is: the module with the weights read back
against onnxruntime on the file itself, on random padded inputs. A bundle of another network, or a
naming this code does not understand, fails that check with a clear error instead of training on
wrong weights.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import torch
from onnx import numpy_helper

from export.bundle import GENERATION, INTERACTION, verify_bundle
from export.onnx_export import (
    GENERATION_INPUTS,
    INTERACTION_INPUTS,
    MAX_RELATIVE_ERROR,
    ExportError,
    denoiser_parity,
)
from model.training.checkpoints import InitialWeights
from model.training.network import GenerationModule, InteractionModule


def scope_path(node_name: str) -> list[str]:
    """ "/hint_encoder/net/net.0/MatMul" -> ["hint_encoder", "net", "0"]: each scope below its parent's
    path replaces it, the op's own name goes."""
    path: list[str] = []
    for scope in node_name.strip("/").split("/")[:-1]:
        if path and scope.startswith(path[-1] + "."):
            path[-1] = scope
        else:
            path.append(scope)
    return ".".join(path).split(".") if path else []


def same_module(part: str, scope: str) -> bool:
    """A module called a second time gets a numbered scope: "motion_1" is "motion" again."""
    return scope == part or (scope.startswith(part + "_") and scope[len(part) + 1 :].isdigit())


def holds_in_order(scopes: list[str], key_path: list[str]) -> bool:
    remaining = iter(key_path)
    return all(any(same_module(part, scope) for part in remaining) for scope in scopes)


def read_state_dict(module: torch.nn.Module, path: Path) -> dict[str, torch.Tensor]:
    """The state dict of `module`'s structure with the values of the ONNX file at `path`."""
    graph = onnx.load(str(path)).graph
    values = {tensor.name: numpy_helper.to_array(tensor) for tensor in graph.initializer}
    aliases = {node.output[0]: node.input[0] for node in graph.node if node.op_type == "Identity"}
    expected = {key: tuple(tensor.shape) for key, tensor in module.state_dict().items()}
    state = {key: values[key] for key, shape in expected.items() if key in values and values[key].shape == shape}
    weights = {key: key.removesuffix(".weight").split(".") for key in expected if key.endswith(".weight")}
    for node in graph.node:
        name = node.input[1] if node.op_type == "MatMul" else None
        while name in aliases:
            name = aliases[name]
        if name not in values or values[name].ndim != 2:
            continue  # activations times activations (attention)
        scopes, weight = scope_path(node.name), values[name].T
        found = sorted(
            (len(parts), key)
            for key, parts in weights.items()
            if scopes
            and same_module(parts[-1], scopes[-1])
            and holds_in_order(scopes, parts)
            and expected[key] == weight.shape
        )
        if not found or (len(found) > 1 and found[0][0] == found[1][0]):
            raise ExportError(
                f"{path.name}: cannot tell which weight the MatMul {node.name!r} holds "
                f"({[key for _, key in found] or 'none matches'})"
            )
        key = found[0][1]
        if key in state and not np.array_equal(state[key], weight):
            raise ExportError(f"{path.name}: two different MatMul weights read as {key}")
        state[key] = weight
    missing = sorted(set(expected) - set(state))
    if missing:
        raise ExportError(
            f"{path.name} holds no value for {', '.join(missing[:5])}"
            + (f" and {len(missing) - 5} more" if len(missing) > 5 else "")
        )
    return {key: torch.from_numpy(np.array(state[key])) for key in expected}


def read_back(module: torch.nn.Module, path: Path, input_names, cases, seed: int) -> torch.nn.Module:
    module.load_state_dict(read_state_dict(module, path))
    module.eval()
    error = denoiser_parity(module, path, input_names, cases, np.random.default_rng(seed))
    if not error <= MAX_RELATIVE_ERROR:
        raise ExportError(
            f"{path.name}: the weights read back differ from the file's model by {error:.2e} "
            f"(relative): this bundle's network is not the one this code builds"
        )
    return module


def read_bundle(bundle_dir, seed: int = 0) -> InitialWeights:
    """Both denoisers of the bundle in `bundle_dir` (verified against its manifest first), each checked
    against onnxruntime at the shortest and the longest clip, as the weights training starts from."""
    bundle_dir = Path(bundle_dir)
    manifest = verify_bundle(bundle_dir)
    config = manifest.model_config
    lengths = (13, config.max_frames)
    generation = read_back(
        GenerationModule(config),
        bundle_dir / GENERATION,
        GENERATION_INPUTS,
        [(2, frames, 0) for frames in lengths],
        seed,
    )
    interaction = read_back(
        InteractionModule(GenerationModule(config)),
        bundle_dir / INTERACTION,
        INTERACTION_INPUTS,
        [(2, frames, persons) for frames in lengths for persons in (0, 1, 3)],
        seed,
    )
    return InitialWeights(
        config=config,
        generation=generation.state_dict(),
        interaction=interaction.state_dict(),
        mean=manifest.mean,
        std=manifest.std,
        source={"bundle": str(bundle_dir), "content_sha256": manifest.content_sha256},
    )
