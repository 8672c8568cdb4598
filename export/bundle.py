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
    turns.npz           optional: the turns measured for the bank's texts (model.turns.save_turns), which
                        the service plans; listed where that record has "turns", and rewritten with contacts.npz
    heights.npz         optional: the pelvis heights measured for the bank's texts (model.heights.save_heights),
                        which the service plans; listed where that record has "heights", rewritten with them
    manifest.json       everything else the service needs (see export.onnx_export.build_manifest), with the
                        sha256 and size of each file above and the sha256 of its own content
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from model.config import ModelConfig
from model.contacts import CONTACT_DISTANCE, CONTACT_FRAMES, MIN_SUPPORT, TORSO_CONTACT_DISTANCE, save_contacts
from model.diffusion import DEFAULT_GUIDANCE_SCALE, DEFAULT_STEPS
from model.heights import HEIGHT_FRACTIONS, LOW_SHARE, save_heights
from model.heights import MIN_SUPPORT as HEIGHT_SUPPORT
from model.text_grounding import TextBank
from model.turns import MIN_SUPPORT as TURN_SUPPORT
from model.turns import MIN_TURN, TURN_FRACTIONS, save_turns

FORMAT_VERSION = 1
MANIFEST = "manifest.json"
TEXT_ENCODER = "text_encoder.onnx"
TOKENIZER = "tokenizer.json"
GENERATION = "generation.onnx"
INTERACTION = "interaction.onnx"
FILES = (TEXT_ENCODER, TOKENIZER, GENERATION, INTERACTION)
TEXT_BANK = "text_bank.npz"
CONTACTS = "contacts.npz"
TURNS = "turns.npz"
HEIGHTS = "heights.npz"
# "text_grounding" record key: what was measured
MEASURED_FILES = {"contacts": CONTACTS, "turns": TURNS, "heights": HEIGHTS}


class BundleError(Exception):
    """A bundle that must not be served; the message names the offending file."""


@dataclass(frozen=True)
class SamplerConfig:
    """The manifest's "sampler" record: the noise schedule the denoisers were trained on, and the
    service's defaults (a request may override the steps and the guidance scale)."""

    steps: int = DEFAULT_STEPS
    solver: str = "ddim"  # a model.diffusion.SOLVERS name
    guidance_scale: float = DEFAULT_GUIDANCE_SCALE
    guidance_interval: tuple[int, int] | None = None  # timesteps of classifier-free guidance (None: every one)
    partner_guidance: float = 1.0  # model.inference.partner_guided's scale (1: the interaction module as trained)
    # timesteps of partner guidance: intervals (low, high), both ends included (None: every step)
    partner_intervals: tuple[tuple[int, int], ...] | None = None
    num_train_steps: int = 1000
    schedule: str = "cosine"
    prediction: str = "x0"
    eta: float = 0.0

    @classmethod
    def from_dict(cls, record: dict) -> SamplerConfig:
        """Bundles exported before a field existed read as its default: DDIM, guidance at every step, no
        partner guidance."""
        known = {key: value for key, value in record.items() if key in cls.__dataclass_fields__}
        if known.get("guidance_interval") is not None:
            known["guidance_interval"] = (int(known["guidance_interval"][0]), int(known["guidance_interval"][1]))
        if known.get("partner_intervals") is not None:
            known["partner_intervals"] = tuple((int(low), int(high)) for low, high in known["partner_intervals"])
        return cls(**known)

    def to_dict(self) -> dict:
        record = {
            "schedule": self.schedule,
            "prediction": self.prediction,
            "num_train_steps": self.num_train_steps,
            "solver": self.solver,
            "steps": self.steps,
            "guidance_scale": self.guidance_scale,
            "eta": self.eta,
        }
        if self.guidance_interval is not None:
            record["guidance_interval"] = list(self.guidance_interval)
        if self.partner_guidance != 1.0:
            record["partner_guidance"] = self.partner_guidance
        if self.partner_intervals is not None:
            record["partner_intervals"] = [list(interval) for interval in self.partner_intervals]
        return record


@dataclass(frozen=True)
class SkeletonRecord:
    """The skeleton every output names: joints, their parents, and the rest offsets (metres)."""

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    rest_offsets: list  # (22, 3) as the JSON holds it

    @classmethod
    def from_dict(cls, record: dict) -> SkeletonRecord:
        return cls(tuple(record["joint_names"]), tuple(record["parents"]), record["rest_offsets"])

    def to_dict(self) -> dict:
        return {"joint_names": list(self.joint_names), "parents": list(self.parents), "rest_offsets": self.rest_offsets}


@dataclass(frozen=True)
class Manifest:
    """A bundle's manifest.json, typed: what `freemotion export` writes and every reader uses. `to_dict` is
    the JSON record; write_manifest adds `files`, `format_version` and `content_sha256`. Records that
    only a person or the evaluation reads (training, eval, text encoder, text grounding) stay JSON."""

    model_config: ModelConfig
    fps: int
    skeleton: SkeletonRecord
    normalization: dict  # {"mean": [...], "std": [...]}: the feature statistics, (262,) each
    text_conditioning: str
    text_encoder: dict
    denoisers: dict
    sampler: SamplerConfig
    training: dict
    eval: dict | None = None
    text_grounding: dict | None = None  # the text bank's record, where the bundle has one
    files: dict = field(default_factory=dict)  # name -> {"sha256", "size"}
    format_version: int = FORMAT_VERSION
    content_sha256: str = ""

    @property
    def mean(self) -> np.ndarray:
        return np.asarray(self.normalization["mean"], dtype=np.float32)

    @property
    def std(self) -> np.ndarray:
        return np.asarray(self.normalization["std"], dtype=np.float32)

    @property
    def spatial_control(self) -> bool:
        """Whether the interaction module takes targets as hints (its spatial stage was trained)."""
        return bool(self.denoisers["interaction"]["spatial_control"])

    @classmethod
    def from_dict(cls, record: dict) -> Manifest:
        """The manifest of a record of this code's format version (BundleError for another: a bundle's
        format changes only with a migration here)."""
        if record.get("format_version") != FORMAT_VERSION:
            raise BundleError(
                f"{MANIFEST}: format version {record.get('format_version')}, this code reads {FORMAT_VERSION}"
            )
        config = {
            key: value for key, value in record["model_config"].items() if key in ModelConfig.__dataclass_fields__
        }
        return cls(
            ModelConfig(**config),
            int(record["fps"]),
            SkeletonRecord.from_dict(record["skeleton"]),
            record["normalization"],
            record["text_conditioning"],
            record["text_encoder"],
            record["denoisers"],
            SamplerConfig.from_dict(record["sampler"]),
            record["training"],
            record.get("eval"),
            record.get("text_grounding"),
            record.get("files", {}),
            record["format_version"],
            record.get("content_sha256", ""),
        )

    def to_dict(self) -> dict:
        record = {
            "model_config": asdict(self.model_config),
            "fps": self.fps,
            "skeleton": self.skeleton.to_dict(),
            "normalization": self.normalization,
            "text_conditioning": self.text_conditioning,
            "text_encoder": self.text_encoder,
            "denoisers": self.denoisers,
            "sampler": self.sampler.to_dict(),
            "training": self.training,
            "eval": self.eval,
            "format_version": self.format_version,
        }
        if self.text_grounding is not None:
            record["text_grounding"] = self.text_grounding
        record["files"] = self.files
        record["content_sha256"] = self.content_sha256
        return record

    def files_of(self) -> tuple[str, ...]:
        """The files a bundle with this manifest consists of."""
        record = self.text_grounding or {}
        measured = tuple(name for key, name in MEASURED_FILES.items() if record.get(key))
        return FILES + ((TEXT_BANK,) if record else ()) + measured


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


def write_manifest(bundle_dir, manifest: Manifest) -> Manifest:
    """Add the records of every file of the bundle (already written) and the content hash, write
    manifest.json. Returns the manifest as written."""
    bundle_dir = Path(bundle_dir)
    files = {name: file_record(bundle_dir / name) for name in manifest.files_of()}
    record = replace(manifest, files=files, format_version=FORMAT_VERSION, content_sha256="").to_dict()
    record = json.loads(json.dumps(record))  # numbers and lists exactly as a reader will parse them
    record["content_sha256"] = content_sha256(record)
    (bundle_dir / MANIFEST).write_text(json.dumps(record, indent=1) + "\n")
    return Manifest.from_dict(record)


def verify_bundle(bundle_dir) -> Manifest:
    """Check the manifest and the size and sha256 of every file; return the manifest. Raises BundleError
    naming the first missing, changed or unlisted file."""
    bundle_dir = Path(bundle_dir)
    path = bundle_dir / MANIFEST
    if not path.is_file():
        where = "does not exist" if not bundle_dir.exists() else f"has no {MANIFEST}"
        raise BundleError(
            f"no model bundle: {bundle_dir} {where}. Set FREEMOTION_BUNDLE to a bundle directory: "
            "the repository's bundle/ (a wheel or non-editable install does not carry it) or "
            "one written by `freemotion export`"
        )
    try:
        manifest = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise BundleError(f"{path} is not valid JSON: {error}") from None
    if not isinstance(manifest, dict) or manifest.get("content_sha256") != content_sha256(manifest):
        raise BundleError(f"{path} was changed after export (its content sha256 does not match)")
    try:
        manifest = Manifest.from_dict(manifest)
    except BundleError as error:
        raise BundleError(f"{bundle_dir}/{error}") from None
    except (KeyError, TypeError, ValueError, IndexError) as error:
        raise BundleError(f"{path} lacks a record or has one of the wrong shape: {error!r}") from None
    for name in manifest.files_of():
        record, file = manifest.files.get(name), bundle_dir / name
        if record is None:
            raise BundleError(f"{path} does not list {name}")
        if not file.is_file():
            raise BundleError(f"{file} is missing")
        if file.stat().st_size != record["size"]:
            raise BundleError(f"{file} has {file.stat().st_size} bytes, the manifest says {record['size']}")
        if file_sha256(file) != record["sha256"]:
            raise BundleError(f"{file} is corrupt: its sha256 does not match the manifest")
    return manifest


def embed_eval(bundle_dir, results: dict) -> Manifest:
    """Write `freemotion eval` results of this bundle into its manifest's eval record (the files stay as
    they are; the content hash is renewed). Refuses results measured on other files or sampler defaults."""
    manifest = verify_bundle(bundle_dir)
    measured = results.get("bundle", {})
    if (measured.get("files"), measured.get("sampler")) != (manifest.files, manifest.sampler.to_dict()):
        raise BundleError(
            f"these results were measured on another bundle than {bundle_dir} (other files or sampler defaults)"
        )
    return write_manifest(bundle_dir, replace(manifest, eval=results))


def load_text_bank(bundle_dir, manifest: Manifest, contacts: bool = True) -> TextBank | None:
    """The bundle's text bank with its contacts, turns and heights where it has them (and `contacts` asks for them:
    measuring them again reads only the bank); None without a bank."""
    record = manifest.text_grounding
    if not record:
        return None
    bundle_dir = Path(bundle_dir)
    return TextBank.load(
        bundle_dir / TEXT_BANK,
        int(record["neighbours"]),
        float(record.get("min_similarity", 0.0)),
        *(bundle_dir / name if contacts and record.get(key) else None for key, name in MEASURED_FILES.items()),
    )


def _measured_files(bank: TextBank) -> dict[str, tuple]:
    """Per "text_grounding" record key (MEASURED_FILES), what the bank measured in its texts' clips: the
    bank's per-text entries (None: it has none), how they are saved, and the rule they were measured by."""
    return {
        "contacts": (
            bank.contacts,
            save_contacts,
            {
                "distance": CONTACT_DISTANCE,
                "torso_distance": TORSO_CONTACT_DISTANCE,
                "frames": CONTACT_FRAMES,
                "min_support": MIN_SUPPORT,
            },
        ),
        "turns": (
            bank.turns,
            save_turns,
            {
                "fractions": len(TURN_FRACTIONS),
                "min_turn_degrees": round(float(np.degrees(MIN_TURN)), 6),
                "min_support": TURN_SUPPORT,
            },
        ),
        "heights": (
            bank.heights,
            save_heights,
            {"fractions": len(HEIGHT_FRACTIONS), "low_share": LOW_SHARE, "min_support": HEIGHT_SUPPORT},
        ),
    }


def _write_measured(bundle_dir: Path, bank: TextBank) -> dict[str, dict]:
    """The bank's contacts, turns and heights as the bundle's files, and their parts of the "text_grounding"
    record (with the rule each was measured by); no file and no part for what the bank does not carry."""
    records = {}
    for key, (per_text, save, rule) in _measured_files(bank).items():
        name = MEASURED_FILES[key]
        if per_text is None:
            (bundle_dir / name).unlink(missing_ok=True)
            continue
        save(bundle_dir / name, per_text)
        records[key] = {
            "file": name,
            "texts": sum(1 for measured in per_text if measured),
            "rows": sum(len(measured) for measured in per_text),
            **rule,
        }
    return records


def add_text_bank(bundle_dir, bank: TextBank, source: dict) -> Manifest:
    """Write `bank`, its contacts, turns and heights into the bundle and name them in the manifest's
    "text_grounding" record (with `source`, where its texts came from). The eval record is cleared, its
    figures measured without this bank, unless the bundle's bank had the same texts and vectors: then the
    bank's file is left as it is, only what was measured for it is new, and the record (which names the
    files it measured) stays."""
    bundle_dir = Path(bundle_dir)
    manifest = verify_bundle(bundle_dir)
    old = load_text_bank(bundle_dir, manifest, contacts=False)
    same_texts = (
        old is not None
        and old.texts == bank.texts
        and np.array_equal(old.vectors.astype(np.float16), bank.vectors.astype(np.float16))
    )
    if not same_texts:
        bank.save(bundle_dir / TEXT_BANK)
    record = {
        "file": TEXT_BANK,
        "texts": len(bank),
        "neighbours": bank.neighbours,
        "min_similarity": bank.min_similarity,
        "source": source,
    }
    record.update(_write_measured(bundle_dir, bank))
    kept = manifest.eval if same_texts else None
    return write_manifest(bundle_dir, replace(manifest, text_grounding=record, eval=kept))


def set_guidance_interval(bundle_dir, interval: tuple[int, int] | None) -> Manifest:
    """Serve the bundle with classifier-free guidance only at timesteps low <= t <= high (None: at every
    step), written into its manifest's sampler record. The eval record is cleared: its figures were
    measured with the old sampler."""
    manifest = verify_bundle(bundle_dir)
    sampler = replace(manifest.sampler, guidance_interval=checked_interval(interval, manifest.sampler))
    return write_manifest(bundle_dir, replace(manifest, sampler=sampler, eval=None))


def checked_interval(interval: tuple[int, int] | None, sampler: SamplerConfig) -> tuple[int, int] | None:
    """A sampler interval of timesteps (low, high) as ints, or ValueError if it does not lie in the
    schedule; None (every step) as it is."""
    if interval is None:
        return None
    low, high = interval
    if not 0 <= low <= high < sampler.num_train_steps:
        raise ValueError(f"an interval of timesteps is 0 <= low <= high < {sampler.num_train_steps}, not {interval}")
    return int(low), int(high)


def set_partner_guidance(bundle_dir, scale: float, intervals: list[tuple[int, int]] | None = None) -> Manifest:
    """Serve the bundle's interaction module with partner guidance `scale` (model.inference.partner_guided;
    1: as trained) at the timesteps low <= t <= high of each of `intervals` (None or empty: every
    step), written into its manifest's sampler record. The eval record is cleared: its figures were
    measured with the old sampler."""
    manifest = verify_bundle(bundle_dir)
    if not scale >= 1.0:
        raise ValueError(f"a partner guidance scale is at least 1 (1: none), not {scale}")
    checked = tuple(sorted(checked_interval(interval, manifest.sampler) for interval in intervals or ())) or None
    sampler = replace(manifest.sampler, partner_guidance=float(scale), partner_intervals=checked)
    return write_manifest(bundle_dir, replace(manifest, sampler=sampler, eval=None))
