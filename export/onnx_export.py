"""`freemotion export`: the checkpoints of a training run -> the model bundle (export/bundle.py) that the
service runs in onnxruntime.

The denoisers are traced with torch.onnx.export (TorchScript exporter, opset 17) with dynamic batch,
frames and conditioning persons (K = 0 included); the generation module comes from stage1.pt, the
interaction module from spatial.pt, else stage2.pt (model.training.train.load_run).
Every export is checked against torch before it is kept: the denoisers on random padded inputs
(relative error <= 1e-4), the text encoder on a padded batch of user-worded prompts (cosine >= 0.999).

The text encoder in float32 is most of the bundle. onnxruntime's quantize_dynamic (int8 weights and
activations) moves its embeddings too far from torch's, so the int8 export here quantises the weights
only: each 2-D weight (the MatMul weights and the embedding tables) is stored as int8 with one float32
scale per block of 32 entries along its 384-wide axis, and a Cast-Mul-Reshape in front restores
float32, which onnxruntime constant-folds when it loads the model. Computation stays float32; the
sizes and cosines are in docs/performance.md.
"""

from __future__ import annotations

import shutil
import tempfile
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import TensorProto, helper, numpy_helper

from export.bundle import (
    CONTACTS,
    GENERATION,
    INTERACTION,
    MANIFEST,
    TEXT_BANK,
    TEXT_ENCODER,
    TOKENIZER,
    TURNS,
    Manifest,
    SamplerConfig,
    SkeletonRecord,
    write_manifest,
)
from model.diffusion import DDIMSolver
from model.evaluation.probes import PROBES
from model.skeleton import JOINT_NAMES, PARENTS, STANDARD_OFFSETS
from model.text_encoder import SentenceEncoder
from model.training.checkpoints import CHECKPOINTS, Run, load_run

OPSET = 17
MAX_RELATIVE_ERROR = 1e-4  # denoisers, onnxruntime against torch on valid frames
MIN_TEXT_COSINE = 0.999  # text encoder, onnxruntime against torch float32, per text of a padded batch
INT8_BLOCK = 32  # weight entries that share one int8 scale
INT8_CHOICES = ("auto", "on", "off")

GENERATION_INPUTS = ("x_t", "t", "text", "valid")
INTERACTION_INPUTS = GENERATION_INPUTS + ("cond", "cond_valid", "hint", "hint_mask")
TEXT_INPUTS = ("input_ids", "attention_mask")
DYNAMIC_AXES = {
    "x_t": {0: "batch", 1: "frames"},
    "t": {0: "batch"},
    "text": {0: "batch"},
    "valid": {0: "batch", 1: "frames"},
    "cond": {0: "batch", 1: "persons", 2: "frames"},
    "cond_valid": {0: "batch", 1: "persons", 2: "frames"},
    "hint": {0: "batch", 1: "frames"},
    "hint_mask": {0: "batch", 1: "frames"},
    "x0": {0: "batch", 1: "frames"},
    "input_ids": {0: "batch", 1: "tokens"},
    "attention_mask": {0: "batch", 1: "tokens"},
    "embedding": {0: "batch"},
}
TEXT_CONDITIONING = (
    "mean of individual and scene embeddings: (enc(person text) + enc(scene text)) / 2, the scene "
    "text standing in for a missing person text (a lone text t gives enc(t)); the zero vector is "
    "the unconditional input of classifier-free guidance"
)


class ExportError(Exception):
    """An export that must not become a bundle (parity failed, figures of other checkpoints)."""


def session(path) -> ort.InferenceSession:
    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def onnx_export(module: torch.nn.Module, args: tuple, path, input_names, output_name: str) -> None:
    if module.training:
        raise ValueError("export a module in eval mode: dropout and person masking are traced as they run")
    with warnings.catch_warnings():
        # The legacy exporter's deprecation notices, and a tracer note on unpacking q, k, v from a fixed dim.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        torch.onnx.export(
            module,
            args,
            str(path),
            input_names=list(input_names),
            output_names=[output_name],
            dynamic_axes={name: DYNAMIC_AXES[name] for name in (*input_names, output_name)},
            opset_version=OPSET,
            dynamo=False,
        )


# ---------------------------------------------------------------- denoisers
def random_denoiser_inputs(cfg, batch: int, frames: int, persons: int, rng: np.random.Generator) -> dict:
    """onnxruntime feeds of the interaction module (the generation module takes the first four): sample 0
    is padded, and with 2+ conditioning persons its last one is a padded person (no valid frame). Texts
    are unit vectors, as the L2-normalised sentence embeddings are: a standard normal draw (norm ~20)
    drives the network far outside anything it is served, where float32 rounding alone exceeds the
    parity bound of a well-trained model."""
    lengths = rng.integers(1, frames + 1, batch)
    lengths[0] = rng.integers(1, frames)
    valid = np.arange(frames) < lengths[:, None]
    cond_valid = np.repeat(valid[:, None], persons, 1)
    if persons >= 2:
        cond_valid[0, -1] = False
    hint_mask = rng.random((batch, frames, cfg.hint_joints)) < 0.1
    text = rng.standard_normal((batch, cfg.text_dim), dtype=np.float32)
    return {
        "x_t": rng.standard_normal((batch, frames, cfg.feature_dim), dtype=np.float32),
        "t": rng.integers(0, DDIMSolver().num_train_steps, batch),
        "text": text / np.linalg.norm(text, axis=1, keepdims=True),
        "valid": valid,
        "cond": rng.standard_normal((batch, persons, frames, cfg.feature_dim), dtype=np.float32),
        "cond_valid": cond_valid,
        "hint": (
            rng.standard_normal((batch, frames, 3 * cfg.hint_joints), dtype=np.float32) * np.repeat(hint_mask, 3, -1)
        ),
        "hint_mask": hint_mask,
    }


def relative_error(got: np.ndarray, expected: np.ndarray, valid: np.ndarray) -> float:
    """Largest deviation on valid frames, relative to the largest value there (NaN if either has a NaN)."""
    scale = max(float(np.abs(expected[valid]).max()), np.finfo(np.float32).tiny)
    return float(np.abs(got - expected)[valid].max() / scale)


def denoiser_parity(module, path, input_names, cases, rng) -> float:
    """Worst relative error of the ONNX model at `path` against `module` over (batch, frames, persons) cases."""
    try:
        ort_session = session(path)
    except Exception as error:  # onnxruntime's own exception classes derive from Exception only
        raise ExportError(f"{path.name} does not load in onnxruntime: {error}") from error
    errors = []
    for batch, frames, persons in cases:
        feeds = random_denoiser_inputs(module.cfg, batch, frames, persons, rng)
        feeds = {name: feeds[name] for name in input_names}
        with torch.no_grad():
            expected = module(*(torch.from_numpy(feeds[name]) for name in input_names)).numpy()
        got = ort_session.run(None, feeds)[0]
        errors.append(relative_error(got, expected, feeds["valid"]))
    return float(np.max(errors))  # NaN stays NaN


def export_denoisers(run: Run, out_dir: Path, rng: np.random.Generator) -> dict:
    """generation.onnx and interaction.onnx, each checked on frames = 13 and max_frames, K = 0..3."""
    cfg, records = run.config, {}
    lengths = (13, cfg.max_frames)
    example = random_denoiser_inputs(cfg, 2, lengths[0], 2, rng)
    for name, module, inputs, cases in (
        (GENERATION, run.generation, GENERATION_INPUTS, [(3, frames, 0) for frames in lengths]),
        (
            INTERACTION,
            run.interaction,
            INTERACTION_INPUTS,
            [(3, frames, persons) for frames in lengths for persons in range(4)],
        ),
    ):
        onnx_export(module, tuple(torch.from_numpy(example[key]) for key in inputs), out_dir / name, inputs, "x0")
        error = denoiser_parity(module, out_dir / name, inputs, cases, rng)
        if not error <= MAX_RELATIVE_ERROR:
            raise ExportError(
                f"{name}: onnxruntime differs from torch by {error:.2e} (relative), more than {MAX_RELATIVE_ERROR:.0e}"
            )
        records[name] = error
    return records


# ---------------------------------------------------------------- text encoder
def parity_texts() -> list[str]:
    """The probe prompts (worded as users word them) and one long text, so that most rows are padding."""
    prompts = [probe.prompt for probe in PROBES]
    return prompts + [", then ".join(prompts[:4])]


def text_cosine(encoder: SentenceEncoder, path) -> float:
    """Worst cosine between onnxruntime and torch embeddings of parity_texts(), one padded batch."""
    ids, mask = encoder.tokenize(parity_texts())
    with torch.no_grad():
        expected = encoder(torch.from_numpy(ids), torch.from_numpy(mask)).numpy()
    got = session(path).run(None, {"input_ids": ids, "attention_mask": mask})[0]
    cosine = (got * expected).sum(1) / (np.linalg.norm(got, axis=1) * np.linalg.norm(expected, axis=1))
    return float(cosine.min())


def blockwise_int8(weight: np.ndarray, axis: int) -> tuple[np.ndarray, np.ndarray]:
    """Symmetric int8 values and float32 scales, one scale per INT8_BLOCK consecutive entries along axis;
    both in the blocked shape (axis split into blocks, block), so values * scales is the weight again."""
    shape = weight.shape
    blocked = weight.reshape(shape[:axis] + (shape[axis] // INT8_BLOCK, INT8_BLOCK) + shape[axis + 1 :])
    scale = np.abs(blocked).max(axis=axis + 1, keepdims=True) / 127.0
    scale = np.where(scale > 0, scale, 1.0).astype(np.float32)
    return np.round(blocked / scale).astype(np.int8), scale


def quantize_weights_int8(src, dst) -> None:
    """Weight-only int8 (module docstring): every 2-D MatMul weight (K, N) in blocks along K, every
    embedding table (rows, d) in blocks along d."""
    model = onnx.load(str(src))
    graph = model.graph
    initializers = {init.name: init for init in graph.initializer}
    block_axis = {}
    for node in graph.node:
        if node.op_type == "MatMul" and node.input[1] in initializers:
            block_axis[node.input[1]] = 0
        elif node.op_type == "Gather" and node.input[0] in initializers:
            block_axis[node.input[0]] = 1
    dequantize = []
    for name, axis in block_axis.items():
        weight = numpy_helper.to_array(initializers[name])
        if weight.ndim != 2 or weight.shape[axis] % INT8_BLOCK:
            continue
        values, scale = blockwise_int8(weight, axis)
        graph.initializer.remove(initializers[name])
        graph.initializer.extend(
            [
                numpy_helper.from_array(values, f"{name}.int8"),
                numpy_helper.from_array(scale, f"{name}.scale"),
                numpy_helper.from_array(np.array(weight.shape, dtype=np.int64), f"{name}.shape"),
            ]
        )
        dequantize += [
            helper.make_node("Cast", [f"{name}.int8"], [f"{name}.float"], to=TensorProto.FLOAT),
            helper.make_node("Mul", [f"{name}.float", f"{name}.scale"], [f"{name}.blocked"]),
            helper.make_node("Reshape", [f"{name}.blocked", f"{name}.shape"], [name]),
        ]
    nodes = dequantize + list(graph.node)  # the weights are computed before anything reads them
    del graph.node[:]
    graph.node.extend(nodes)
    onnx.checker.check_model(model)
    onnx.save(model, str(dst))


def export_text_encoder(encoder: SentenceEncoder, out_dir: Path, int8: str) -> dict:
    """text_encoder.onnx (int8 if asked for, or on "auto" if its cosine holds) and tokenizer.json."""
    if int8 not in INT8_CHOICES:
        raise ValueError(f"int8 must be one of {INT8_CHOICES}, got {int8!r}")
    with tempfile.TemporaryDirectory() as tmp:
        fp32, quantized = Path(tmp) / "fp32.onnx", Path(tmp) / "int8.onnx"
        ids, mask = encoder.tokenize(["a person waves", "two people shake hands"])
        onnx_export(encoder, (torch.from_numpy(ids), torch.from_numpy(mask)), fp32, TEXT_INPUTS, "embedding")
        record = {"requested_int8": int8, "min_cosine": MIN_TEXT_COSINE, "fp32_cosine": text_cosine(encoder, fp32)}
        if not record["fp32_cosine"] >= MIN_TEXT_COSINE:
            raise ExportError(f"{TEXT_ENCODER}: float32 export has cosine {record['fp32_cosine']:.6f} against torch")
        chosen = fp32
        if int8 != "off":
            quantize_weights_int8(fp32, quantized)
            record["int8_cosine"] = text_cosine(encoder, quantized)
            if record["int8_cosine"] >= MIN_TEXT_COSINE:
                chosen = quantized
            elif int8 == "on":
                raise ExportError(
                    f"{TEXT_ENCODER}: int8 cosine {record['int8_cosine']:.6f} is under "
                    f"{MIN_TEXT_COSINE} (--int8-text auto falls back to float32)"
                )
        shutil.copyfile(chosen, out_dir / TEXT_ENCODER)
    encoder.tokenizer.save(str(out_dir / TOKENIZER), pretty=False)  # with the encoder's truncation and padding
    record["weights"] = "int8" if chosen is quantized else "fp32"
    return dict(
        record, dim=encoder.dim, max_length=encoder.max_length, pooling="mean over attended tokens, L2-normalised"
    )


# ---------------------------------------------------------------- the bundle
def build_manifest(run: Run, text_record: dict, parity: dict, sampler: SamplerConfig) -> Manifest:
    """The manifest without its file records; "eval" stays empty until `freemotion eval --embed` scores
    the bundle."""
    return Manifest(
        model_config=run.config,
        fps=run.config.fps,
        skeleton=SkeletonRecord(JOINT_NAMES, PARENTS, STANDARD_OFFSETS.tolist()),
        normalization={"mean": run.mean.tolist(), "std": run.std.tolist()},
        text_conditioning=TEXT_CONDITIONING,
        text_encoder={"file": TEXT_ENCODER, "tokenizer": TOKENIZER, **text_record},
        denoisers={
            "generation": {"file": GENERATION, "checkpoint": CHECKPOINTS["1"], "relative_error": parity[GENERATION]},
            "interaction": {
                "file": INTERACTION,
                "checkpoint": CHECKPOINTS["spatial" if run.hinted else "2"],
                "spatial_control": run.hinted,
                "relative_error": parity[INTERACTION],
            },
        },
        sampler=replace(sampler, num_train_steps=DDIMSolver().num_train_steps),
        training={
            stage: {
                "checkpoint": CHECKPOINTS[stage],
                "step": info["step"],
                "elapsed_s": info["elapsed"],
                "finished": info["finished"],
                "init_from": info["init_from"],
            }
            for stage, info in run.checkpoints.items()
        },
    )


def export_bundle(
    run_dir, out_dir, int8_text: str = "auto", seed: int = 0, log=print, sampler: SamplerConfig | None = None
) -> Manifest:
    """Export the run in `run_dir` into the bundle directory `out_dir`; returns the manifest."""
    run = load_run(run_dir)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / MANIFEST).unlink(missing_ok=True)  # an export that fails half-way leaves no bundle behind
    # another run's bank and what was measured for it; `freemotion text-bank` adds this one's
    for name in (TEXT_BANK, CONTACTS, TURNS):
        (out_dir / name).unlink(missing_ok=True)
    parity = export_denoisers(run, out_dir, np.random.default_rng(seed))
    for name, error in parity.items():
        log(f"{name}: relative error {error:.1e} against torch")
    text_record = export_text_encoder(SentenceEncoder.from_package(), out_dir, int8_text)
    log(
        f"{TEXT_ENCODER}: {text_record['weights']} (cosine float32 {text_record['fp32_cosine']:.6f}"
        + (f", int8 {text_record['int8_cosine']:.6f})" if "int8_cosine" in text_record else ")")
    )
    manifest = write_manifest(out_dir, build_manifest(run, text_record, parity, sampler or SamplerConfig()))
    for name, record in manifest.files.items():
        log(f"{out_dir / name}: {record['size'] / 1e6:.1f} MB")
    return manifest
