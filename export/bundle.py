"""The model bundle: a directory of ONNX models, the tokenizer and manifest.json (no torch here: the service
imports this to check a bundle before it loads it).

    text_encoder.onnx   MiniLM sentence encoder: input_ids, attention_mask (B, L) int64 -> embedding (B, 384)
    tokenizer.json      its tokenizer, set to truncate at the encoder's max length and pad to the longest text
    generation.onnx     x_t (B, T, 262) float32, t (B,) int64, text (B, 384) float32, valid (B, T) bool
                        -> x0 (B, T, 262)
    interaction.onnx    the same inputs and cond (B, K, T, 262), cond_valid (B, K, T) bool, hint (B, T, 66),
                        hint_mask (B, T, 22) bool -> x0; K >= 0; an all-false hint_mask is "no hints"
    text_bank.npz       optional: texts (N,) and their float16 embeddings (N, 384) of training texts, the bank
                        of model.text_grounding; listed where the manifest has a "text_grounding" record
    contacts.npz        optional: the contacts measured for the bank's texts (model.contacts.save_contacts),
                        which the service plans; listed where that record has "contacts". A file of its own:
                        measuring the contacts again rewrites it, not the bank
    manifest.json       everything else the service needs (see export.onnx_export.build_manifest), with the
                        sha256 and size of each file above and the sha256 of its own content
"""
from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.contacts import CONTACT_DISTANCE, CONTACT_FRAMES, MIN_SUPPORT, TORSO_CONTACT_DISTANCE, save_contacts
from model.diffusion import DEFAULT_GUIDANCE_SCALE, DEFAULT_STEPS
from model.text_grounding import TextBank

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
TEXT_ENCODER = "text_encoder.onnx"
TOKENIZER = "tokenizer.json"
GENERATION = "generation.onnx"
INTERACTION = "interaction.onnx"
FILES = (TEXT_ENCODER, TOKENIZER, GENERATION, INTERACTION)
TEXT_BANK = "text_bank.npz"
CONTACTS = "contacts.npz"


class BundleError(Exception):
    """A bundle that must not be served; the message names the offending file."""


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def file_record(path: Path) -> dict:
    return {"sha256": file_sha256(path), "size": path.stat().st_size}


def content_sha256(manifest: dict) -> str:
    """sha256 of the manifest's content (canonical JSON, without this hash itself): any changed value is
    caught, reformatting is not."""
    content = {key: value for key, value in manifest.items() if key != "content_sha256"}
    return hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def bundle_files(manifest: dict) -> tuple[str, ...]:
    """The files a bundle with this manifest consists of."""
    record = manifest.get("text_grounding") or {}
    return FILES + ((TEXT_BANK,) if record else ()) + ((CONTACTS,) if record.get("contacts") else ())


def write_manifest(bundle_dir, manifest: dict) -> dict:
    """Add the records of every file of the bundle (already written) and the content hash, write
    manifest.json. Returns the manifest as written."""
    bundle_dir = Path(bundle_dir)
    manifest = dict(manifest, format_version=FORMAT_VERSION,
                    files={name: file_record(bundle_dir / name) for name in bundle_files(manifest)})
    manifest = json.loads(json.dumps(manifest))  # numbers and lists exactly as a reader will parse them
    manifest["content_sha256"] = content_sha256(manifest)
    (bundle_dir / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
    return manifest


def verify_bundle(bundle_dir) -> dict:
    """Check the manifest and the size and sha256 of every file; return the manifest. Raises BundleError
    naming the first missing, changed or unlisted file."""
    bundle_dir = Path(bundle_dir)
    path = bundle_dir / MANIFEST
    if not path.is_file():
        where = "does not exist" if not bundle_dir.exists() else f"has no {MANIFEST}"
        raise BundleError(f"no model bundle: {bundle_dir} {where}. Set FREEMOTION_BUNDLE to a bundle directory: "
                          "the repository's bundle/ (a wheel or non-editable install does not carry it) or "
                          "one written by `freemotion export`")
    try:
        manifest = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise BundleError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(manifest, dict) or manifest.get("content_sha256") != content_sha256(manifest):
        raise BundleError(f"{path} was changed after export (its content sha256 does not match)")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise BundleError(f"{path}: format version {manifest.get('format_version')}, "
                          f"this code reads {FORMAT_VERSION}")
    for name in bundle_files(manifest):
        record, file = manifest["files"].get(name), bundle_dir / name
        if record is None:
            raise BundleError(f"{path} does not list {name}")
        if not file.is_file():
            raise BundleError(f"{file} is missing")
        if file.stat().st_size != record["size"]:
            raise BundleError(f"{file} has {file.stat().st_size} bytes, the manifest says {record['size']}")
        if file_sha256(file) != record["sha256"]:
            raise BundleError(f"{file} is corrupt: its sha256 does not match the manifest")
    return manifest


def embed_eval(bundle_dir, results: dict) -> dict:
    """Write `freemotion eval` results of this bundle into its manifest's eval record (the files stay as
    they are; the content hash is renewed). Refuses results measured on other files or sampler defaults."""
    manifest = verify_bundle(bundle_dir)
    measured = results.get("bundle", {})
    if (measured.get("files"), measured.get("sampler")) != (manifest["files"], manifest["sampler"]):
        raise BundleError(f"these results were measured on another bundle than {bundle_dir} "
                          "(other files or sampler defaults)")
    return write_manifest(bundle_dir, dict(manifest_content(manifest), eval=results))


def manifest_content(manifest: dict) -> dict:
    """The manifest without what write_manifest adds (the file records and the content hash)."""
    return {key: value for key, value in manifest.items() if key not in ("files", "content_sha256")}


def load_text_bank(bundle_dir, manifest: dict) -> TextBank | None:
    """The bundle's text bank with its contacts where it has them; None without a bank."""
    record = manifest.get("text_grounding")
    if not record:
        return None
    bundle_dir = Path(bundle_dir)
    return TextBank.load(bundle_dir / TEXT_BANK, int(record["neighbours"]), float(record.get("min_similarity", 0.0)),
                         bundle_dir / CONTACTS if record.get("contacts") else None)


def _write_contacts(bundle_dir: Path, bank: TextBank) -> dict | None:
    """The bank's contacts as the bundle's contacts file, and their part of the "text_grounding" record
    (with the rule they were measured by); None, and no file, for a bank without contacts."""
    if bank.contacts is None:
        (bundle_dir / CONTACTS).unlink(missing_ok=True)
        return None
    save_contacts(bundle_dir / CONTACTS, bank.contacts)
    return {"file": CONTACTS, "texts": sum(1 for contacts in bank.contacts if contacts),
            "rows": sum(len(contacts) for contacts in bank.contacts), "distance": CONTACT_DISTANCE,
            "torso_distance": TORSO_CONTACT_DISTANCE, "frames": CONTACT_FRAMES, "min_support": MIN_SUPPORT}


def add_text_bank(bundle_dir, bank: TextBank, source: dict) -> dict:
    """Write `bank` and its contacts into the bundle and name them in the manifest's "text_grounding"
    record (with `source`, where its texts came from). The eval record is cleared, its figures measured
    without this bank, unless the bundle's bank had the same texts and vectors: then the bank's file is
    left as it is, only the contacts are new, and the record (which names the files it measured) stays."""
    bundle_dir = Path(bundle_dir)
    manifest = verify_bundle(bundle_dir)
    old = load_text_bank(bundle_dir, manifest)
    same_texts = old is not None and old.texts == bank.texts and \
        np.array_equal(old.vectors.astype(np.float16), bank.vectors.astype(np.float16))
    if not same_texts:
        bank.save(bundle_dir / TEXT_BANK)
    record = {"file": TEXT_BANK, "texts": len(bank), "neighbours": bank.neighbours,
              "min_similarity": bank.min_similarity, "source": source}
    contacts = _write_contacts(bundle_dir, bank)
    if contacts is not None:
        record["contacts"] = contacts
    kept = manifest.get("eval") if same_texts else None
    return write_manifest(bundle_dir, dict(manifest_content(manifest), text_grounding=record, eval=kept))


def set_guidance_interval(bundle_dir, interval: tuple[int, int] | None) -> dict:
    """Serve the bundle with classifier-free guidance only at timesteps low <= t <= high (None: at every
    step), written into its manifest's sampler record. The eval record is cleared: its figures were
    measured with the old sampler."""
    manifest = verify_bundle(bundle_dir)
    sampler = {key: value for key, value in manifest["sampler"].items() if key != "guidance_interval"}
    if interval is not None:
        low, high = interval
        if not 0 <= low <= high < sampler["num_train_steps"]:
            raise ValueError(f"a guidance interval is 0 <= low <= high < {sampler['num_train_steps']}, not {interval}")
        sampler["guidance_interval"] = [int(low), int(high)]
    return write_manifest(bundle_dir, dict(manifest_content(manifest), sampler=sampler, eval=None))


def set_partner_guidance(bundle_dir, scale: float) -> dict:
    """Serve the bundle's interaction module with partner guidance `scale` (model.inference.partner_guided;
    1: as trained), written into its manifest's sampler record. The eval record is cleared: its figures
    were measured with the old sampler."""
    manifest = verify_bundle(bundle_dir)
    if not scale >= 1.0:
        raise ValueError(f"a partner guidance scale is at least 1 (1: none), not {scale}")
    sampler = {**manifest["sampler"], "partner_guidance": float(scale)}
    return write_manifest(bundle_dir, dict(manifest_content(manifest), sampler=sampler, eval=None))


@dataclass(frozen=True)
class ServedSampler:
    """The service's sampler defaults, written into the manifest at export; a request may override them."""

    steps: int = DEFAULT_STEPS
    solver: str = "ddim"  # a model.diffusion.SOLVERS name
    guidance_scale: float = DEFAULT_GUIDANCE_SCALE
