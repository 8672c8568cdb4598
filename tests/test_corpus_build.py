"""The corpus writer (layout, determinism, statistics), read back by the InterHuman loader, and the
`freemotion corpus` / `freemotion preview` commands."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from model.data.corpus.build import (
    GENERATOR_VERSION,
    REGISTRIES,
    REGISTRY_SHARES,
    build_corpus,
    choose_kind,
    split_ids,
)
from model.data.loaders.interhuman import iter_interhuman, read_split
from model.data.preview import PERSON_COLOURS
from model.features import FEATURE_DIM, compute_stats, load_stats
from model.skeleton import JOINT_NAMES, PARENTS
from service.cli import main

CLIPS, SEED = 40, 11


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    out = tmp_path_factory.mktemp("corpus")
    build_corpus(out, CLIPS, SEED, workers=1, progress=False)
    return out


def clip_rows(corpus):
    lines = (corpus / "clips.tsv").read_text().splitlines()
    assert lines[0].split("\t") == ["id", "kind", "persons", "frames"]
    return [dict(zip(("id", "kind", "persons", "frames"), line.split("\t"))) for line in lines[1:]]


def data_files(corpus):
    """Every file whose bytes a seed fixes: all but meta.json (timing) and stats.npz (zip timestamps)."""
    return {
        p.relative_to(corpus).as_posix(): p.read_bytes()
        for p in sorted(corpus.rglob("*"))
        if p.is_file() and p.name not in ("meta.json", "stats.npz")
    }


def test_layout_and_files(corpus):
    rows = clip_rows(corpus)
    assert len(rows) == CLIPS
    for row in rows:
        persons, frames = int(row["persons"]), int(row["frames"])
        assert 1 <= persons <= 4 and 40 <= frames <= 200
        for k in range(1, persons + 1):
            features = np.load(corpus / "motions_processed" / f"person{k}" / f"{row['id']}.npy")
            assert features.dtype == np.float32 and features.shape == (frames, FEATURE_DIM)
            assert np.isfinite(features).all()
            assert (corpus / "separate_annots" / f"text{k}" / f"{row['id']}.txt").read_text().strip()
        # exactly one motion and one text per person: nothing for person N + 1
        assert not (corpus / "motions_processed" / f"person{persons + 1}" / f"{row['id']}.npy").exists()
        assert not (corpus / "separate_annots" / f"text{persons + 1}" / f"{row['id']}.txt").exists()
        scene = (corpus / "annots" / f"{row['id']}.txt").read_text()
        assert scene.strip() and scene.count("\n") == 1
    assert {int(r["persons"]) for r in rows} >= {1, 2}
    assert len({r["kind"] for r in rows}) > 5
    assert (corpus / "ignore_list.txt").read_text() == ""


def test_person_one_is_canonical(corpus):
    """Person 1 starts above the origin facing +Z; nobody's joints go below the floor at y = 0."""
    for row in clip_rows(corpus):
        people = [
            np.load(corpus / "motions_processed" / f"person{k}" / f"{row['id']}.npy")[:, :66].reshape(-1, 22, 3)
            for k in range(1, int(row["persons"]) + 1)
        ]
        first = people[0][0]
        assert np.allclose(first[0, [0, 2]], 0.0, atol=1e-5)
        across = first[2] - first[1] + first[17] - first[16]  # right minus left
        assert across[0] < -0.1 and abs(across[2]) < 0.05 * abs(across[0])  # left is +X, so facing +Z
        assert -0.02 < people[0][..., 1].min() < 0.1
        assert min(joints[..., 1].min() for joints in people) > -0.02


def test_splits_disjoint_and_cover(corpus):
    rows = clip_rows(corpus)
    splits = {name: read_split(corpus, name) for name in ("train", "val", "test")}
    assert sum(map(len, splits.values())) == CLIPS
    assert set().union(*map(set, splits.values())) == {r["id"] for r in rows}
    assert len(splits["val"]) == len(splits["test"]) == 2  # 5 % each of 40
    ids = [f"{i:05d}" for i in range(2000)]
    large = split_ids(ids, 3)
    assert [len(large[n]) for n in ("train", "val", "test")] == [1800, 100, 100]
    assert large != split_ids(ids, 4)


def test_meta(corpus):
    meta = json.loads((corpus / "meta.json").read_text())
    assert meta["fps"] == 20 and meta["seed"] == SEED and meta["clips"] == CLIPS
    assert meta["generator_version"] == GENERATOR_VERSION
    assert meta["joint_names"] == list(JOINT_NAMES) and meta["parents"] == list(PARENTS)
    rows = clip_rows(corpus)
    assert sum(meta["counts"]["kinds"].values()) == sum(meta["counts"]["persons"].values()) == CLIPS
    assert meta["counts"]["persons"] == {
        str(n): sum(int(r["persons"]) == n for r in rows) for n in sorted({int(r["persons"]) for r in rows})
    }
    assert meta["frames"] == sum(int(r["frames"]) for r in rows)
    assert meta["elapsed_seconds"] > 0


def test_stats_are_those_of_the_train_split(corpus):
    mean, std = load_stats(corpus / "stats.npz")
    assert mean.shape == std.shape == (FEATURE_DIM,) and (std > 0).all()
    rows = {r["id"]: int(r["persons"]) for r in clip_rows(corpus)}
    train = [
        np.load(corpus / "motions_processed" / f"person{k}" / f"{i}.npy")
        for i in read_split(corpus, "train")
        for k in range(1, rows[i] + 1)
    ]
    expected_mean, expected_std = compute_stats(train)
    np.testing.assert_allclose(mean, expected_mean, atol=1e-6)
    np.testing.assert_allclose(std, expected_std, atol=1e-6)


def test_loader_reads_the_corpus_back(corpus):
    rows = {r["id"]: r for r in clip_rows(corpus)}
    records = list(iter_interhuman(corpus, "train"))
    assert [r.id for r in records] == read_split(corpus, "train")
    for record in records:
        row = rows[record.id]
        assert len(record.features) == len(record.person_texts) == int(row["persons"])
        on_disk = np.load(corpus / "motions_processed" / "person1" / f"{record.id}.npy")
        np.testing.assert_array_equal(record.features[0], on_disk)
        assert record.scene_texts == [(corpus / "annots" / f"{record.id}.txt").read_text().strip()]


def test_kind_names_identify_one_generator():
    """clips.tsv, meta.json's counts and `preview --kind` name a generator by its kind alone."""
    names = [kind for registry in REGISTRIES.values() for kind in registry]
    assert len(names) == len(set(names)), sorted(k for k in set(names) if names.count(k) > 1)


def test_mix_of_registries_and_every_kind_reachable():
    """The registries' shares over many draws (+-4 binomial sigmas), every registered kind drawn."""
    draws = 4000
    chosen = [choose_kind(np.random.default_rng([5, index])) for index in range(draws)]
    assert set(chosen) == {(name, kind) for name, registry in REGISTRIES.items() for kind in registry}
    for name, share in REGISTRY_SHARES.items():
        drawn = sum(registry == name for registry, _ in chosen)
        assert abs(drawn - share * draws) < 4 * np.sqrt(draws * share * (1 - share)), name


def test_registries_have_their_person_counts():
    for name, counts in (("single", {1}), ("pairs", {2}), ("groups", {3, 4})):
        for kind in sorted(REGISTRIES[name]):
            clip = REGISTRIES[name][kind](np.random.default_rng(0), 20)
            assert len(clip.persons) in counts and clip.kind == kind, kind


def test_deterministic_for_a_seed_whatever_the_workers(corpus, tmp_path):
    build_corpus(tmp_path / "again", CLIPS, SEED, workers=2, progress=False)
    reference = data_files(corpus)
    assert data_files(tmp_path / "again") == reference
    for a, b in zip(load_stats(corpus / "stats.npz"), load_stats(tmp_path / "again" / "stats.npz")):
        np.testing.assert_array_equal(a, b)
    build_corpus(tmp_path / "other", CLIPS, SEED + 1, workers=2, progress=False)
    other = data_files(tmp_path / "other")
    motions = [name for name in reference if name.endswith(".npy")]
    assert sum(other.get(name) == reference[name] for name in motions) < len(motions) / 10


def test_refuses_a_non_empty_directory(tmp_path):
    (tmp_path / "old.txt").write_text("x")
    with pytest.raises(FileExistsError):
        build_corpus(tmp_path, 2, 0, workers=1, progress=False)


def test_corpus_command(tmp_path, capsys):
    assert main(["corpus", "--out", str(tmp_path / "c"), "--clips", "6", "--seed", "2", "--workers", "1"]) == 0
    meta = json.loads((tmp_path / "c" / "meta.json").read_text())
    assert meta["clips"] == 6 and meta["seed"] == 2
    assert len(clip_rows(tmp_path / "c")) == 6
    assert "wrote 6 clips" in capsys.readouterr().out


def person_pixels(image: Image.Image, colour) -> int:
    """Pixels of `colour` in the frame panels (below the caption, which uses the colours too)."""
    panels = image.convert("RGB").crop((0, image.height - 360, image.width, image.height))
    pixels = np.asarray(panels).reshape(-1, 3).astype(int)
    return int((np.abs(pixels - colour).sum(-1) < 30).sum())


def test_preview_png_of_a_corpus_clip(corpus, tmp_path):
    row = max(clip_rows(corpus), key=lambda r: int(r["persons"]))
    out = tmp_path / "clip.png"
    assert main(["preview", "--corpus", str(corpus), "--id", row["id"], "--frames", "5", "--out", str(out)]) == 0
    image = Image.open(out)
    assert image.format == "PNG" and image.width == 5 * 360 and 360 < image.height < 600
    persons = int(row["persons"])
    for colour in PERSON_COLOURS[:persons]:
        assert person_pixels(image, colour) > 500  # every person is drawn in their colour
    for colour in PERSON_COLOURS[persons:]:
        assert person_pixels(image, colour) < 50  # and nobody else


def test_preview_of_feature_files(corpus, tmp_path):
    row = next(r for r in clip_rows(corpus) if int(r["persons"]) == 2)
    files = [str(corpus / "motions_processed" / f"person{k}" / f"{row['id']}.npy") for k in (1, 2)]
    out = tmp_path / "pair.png"
    assert main(["preview", "--npy", *files, "--text", "two people", "--frames", "3", "--out", str(out)]) == 0
    image = Image.open(out)
    assert image.width == 3 * 360
    assert person_pixels(image, PERSON_COLOURS[0]) > 300 and person_pixels(image, PERSON_COLOURS[1]) > 300


def test_preview_gif_of_a_generated_clip(tmp_path):
    kind = sorted(REGISTRIES["pairs"])[0]
    out = tmp_path / "pair.gif"
    assert main(["preview", "--kind", kind, "--seed", "3", "--out", str(out)]) == 0
    image = Image.open(out)
    clip = REGISTRIES["pairs"][kind](np.random.default_rng(3), 20)
    assert image.format == "GIF" and image.n_frames == clip.persons[0].frames
    assert image.info["duration"] == 50
    assert image.width == 360 and 360 < image.height < 600
    first = image.convert("RGB")
    image.seek(image.n_frames - 1)
    assert first.tobytes() != image.convert("RGB").tobytes()  # it moves
    assert 10_000 < out.stat().st_size < 5_000_000


def test_commands_do_not_import_torch(tmp_path):
    """The serving process shares this command line: corpus and preview must stay torch-free."""
    kind = sorted(REGISTRIES["single"])[0]
    script = (
        "import sys\nfrom service.cli import main\n"
        f"main(['corpus', '--out', {str(tmp_path / 'c')!r}, '--clips', '3', '--seed', '0', '--workers', '1'])\n"
        f"main(['preview', '--kind', {kind!r}, '--out', {str(tmp_path / 'p.png')!r}])\n"
        "assert 'torch' not in sys.modules, 'torch was imported'\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=Path(__file__).resolve().parents[1],
    )
    assert result.returncode == 0, result.stderr
    assert (tmp_path / "p.png").exists()
