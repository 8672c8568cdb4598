"""Text grounding: the protected words, the bank's neighbours, its file in a bundle, the text-bank command
and the engine that serves it (on a copy of the shipped bundle with a bank of real sentences)."""

import json
import shutil

import numpy as np
import pytest
from bundles import flipped_copy
from fastapi.testclient import TestClient

from export.bundle import CONTACTS, MANIFEST, TEXT_BANK, BundleError, add_text_bank, load_text_bank, verify_bundle
from model.data.corpus.build import clip_features, find_generator
from model.features import MODEL_FPS, mirror_text
from model.text_grounding import TextBank, build_text_bank, medoids, protected_words
from service.app import create_app
from service.cli import main
from service.engine import Engine
from service.schemas import MotionRequest, resolve
from service.settings import Settings

DIM = 384


def unit(*axes) -> np.ndarray:
    """A unit vector over the first axes of a DIM-d space, weighted as given."""
    vector = np.zeros(DIM, dtype=np.float32)
    vector[: len(axes)] = axes
    return vector / np.linalg.norm(vector)


# ---------------------------------------------------------------- protected words
@pytest.mark.parametrize(
    "text, side, count, direction",
    [
        ("A guy waves hello with his left-hand", {"left"}, set(), set()),
        ("someone claps twice", set(), {"twice"}, set()),
        ("someone claps 2 times, then jumps three times", set(), {"twice", "thrice"}, set()),
        ("he kicks five times with the right leg", {"right"}, {"five times"}, set()),
        ("the two bow to each other", set(), set(), set()),  # persons, not repetitions
        ("three people walk forwards", set(), set(), {"forward"}),
        ("she takes a few steps backwards", set(), set(), {"backward"}),
        ("spins counter-clockwise", set(), set(), {"counterclockwise"}),
        ("turns anticlockwise, then clockwise", set(), set(), {"counterclockwise", "clockwise"}),
        ("a man walks in a circle", set(), set(), set()),
        ("a person raises both arms above his head", {"both"}, set(), set()),
        ("both of them wave with the left hand", {"left"}, set(), set()),  # both persons: not a side
    ],
)
def test_protected_words_name_sides_repetitions_and_directions(text, side, count, direction):
    assert protected_words(text) == {"side": side, "count": count, "direction": direction}


# ---------------------------------------------------------------- the bank's neighbours
@pytest.fixture
def bank():
    texts = [
        "a person waves with the left hand",
        "a person waves with the right hand",
        "a person walks forward",
        "a person walks forward slowly",
        "a person jumps twice",
    ]
    vectors = [unit(1, 0.2), unit(1, 0.1), unit(0, 1), unit(0, 1, 0.1), unit(0, 0, 1)]
    return TextBank(texts, np.stack(vectors), neighbours=2)


def test_ground_takes_the_mean_of_the_nearest_texts_at_the_requests_norm(bank):
    [grounded] = bank.ground(["a man trudges"], [2 * unit(0.1, 1, 0.05)])
    assert grounded.neighbours == ("a person walks forward slowly", "a person walks forward")  # nearest first
    expected = unit(0, 1) + unit(0, 1, 0.1)
    np.testing.assert_allclose(grounded.vector, 2 * expected / np.linalg.norm(expected), atol=1e-6)


def test_a_named_side_only_borrows_texts_of_that_side(bank):
    # Nearer the right-hand text, but the request asks for the left hand.
    [left] = bank.ground(["someone waves the left hand"], [unit(1, 0.1)])
    assert left.neighbours == ("a person waves with the left hand",)


def test_without_a_named_side_the_neighbours_name_the_side_of_the_nearest(bank):
    [wave] = bank.ground(["someone waves"], [unit(1, 0.12)])
    assert wave.neighbours == ("a person waves with the right hand",)  # not averaged with the left hand


def test_a_text_no_bank_entry_matches_keeps_its_own_embedding(bank):
    vector = unit(0, 0, 1, 1)
    [grounded] = bank.ground(["someone jumps four times"], [vector])
    assert grounded.neighbours == ()
    np.testing.assert_array_equal(grounded.vector, vector)


def test_a_text_far_from_every_bank_text_keeps_its_own_embedding(bank):
    far = TextBank(bank.texts, bank.vectors, neighbours=2, min_similarity=0.5)
    vector = unit(0.3, 0.3, 0.3, 1)  # cosine 0.29 to the nearest bank text
    [grounded] = far.ground(["the quarterly report is due"], [vector])
    assert grounded.neighbours == ()
    np.testing.assert_array_equal(grounded.vector, vector)
    [near] = far.ground(["a man trudges"], [unit(0.1, 1, 0.05)])
    assert near.neighbours == ("a person walks forward slowly", "a person walks forward")


def test_bank_file_round_trips_in_float16(bank, tmp_path):
    bank.save(tmp_path / TEXT_BANK)
    loaded = TextBank.load(tmp_path / TEXT_BANK, neighbours=3, min_similarity=0.4)
    assert loaded.texts == bank.texts and (loaded.neighbours, loaded.min_similarity) == (3, 0.4)
    np.testing.assert_allclose(loaded.vectors, bank.vectors, atol=1e-3)


def test_bank_refuses_mismatched_or_multi_line_texts():
    with pytest.raises(ValueError, match="one vector a text"):
        TextBank(["a", "b"], np.ones((1, DIM)), 1)
    with pytest.raises(ValueError, match="one-line"):
        TextBank(["a\nb"], np.ones((1, DIM)), 1)


def test_medoids_are_distinct_rows_one_for_each_cluster():
    rng = np.random.default_rng(0)
    centres = rng.normal(size=(4, DIM))
    vectors = np.concatenate([c + 0.01 * rng.normal(size=(25, DIM)) for c in centres])
    chosen = medoids(vectors, 4)
    assert len(set(chosen.tolist())) == 4
    assert sorted(c // 25 for c in chosen) == [0, 1, 2, 3]  # one member of each cluster
    np.testing.assert_array_equal(medoids(vectors[:3], 4), [0, 1, 2])


def test_build_keeps_every_combination_of_protected_words():
    rng = np.random.default_rng(1)
    texts = [f"a person walks, variant {i}" for i in range(200)] + ["a person waves the left hand twice"]
    bank = build_text_bank(texts, rng.normal(size=(len(texts), DIM)), size=20, neighbours=2)
    assert 20 <= len(bank) <= 21 and "a person waves the left hand twice" in bank.texts
    assert set(bank.texts) <= set(texts)


# ---------------------------------------------------------------- in a bundle, served
SENTENCES = [
    "A person walks forward.",
    "A person jumps up once.",
    "A person waves with their left hand.",
    "A person waves with their right hand.",
    "Two people shake hands.",
]


@pytest.fixture(scope="module")
def grounded_bundle(shipped_bundle, shipped_engine, tmp_path_factory):
    """A copy of the shipped bundle without its own bank and with one of five real sentences."""
    out = tmp_path_factory.mktemp("grounded") / "bundle"
    shutil.copytree(shipped_bundle, out)
    bank = TextBank(SENTENCES, shipped_engine.embed(SENTENCES), neighbours=1)
    add_text_bank(out, bank, {"test": "five sentences"})
    return out


def test_add_text_bank_lists_the_file_and_clears_the_eval(grounded_bundle):
    manifest = verify_bundle(grounded_bundle)
    assert TEXT_BANK in manifest.files and manifest.eval is None
    assert manifest.text_grounding == {
        "file": TEXT_BANK,
        "texts": 5,
        "neighbours": 1,
        "min_similarity": 0.0,
        "source": {"test": "five sentences"},
    }


def test_a_changed_bank_is_refused(grounded_bundle, tmp_path):
    with pytest.raises(BundleError, match=TEXT_BANK):
        Engine(flipped_copy(grounded_bundle, tmp_path, TEXT_BANK))


def test_engine_conditions_on_the_nearest_sentence(grounded_bundle):
    grounded, plain = Engine(grounded_bundle), Engine(grounded_bundle, grounding=False)
    request = resolve(MotionRequest(text="a man trudges ahead", seed=3), grounded)
    [vector] = grounded.plan(request).vectors
    walk = grounded.embed(["A person walks forward."])[0]
    np.testing.assert_allclose(vector / np.linalg.norm(vector), walk / np.linalg.norm(walk), atol=2e-3)
    np.testing.assert_allclose(plain.plan(request).vectors[0], plain.embed([request.segments[0].text])[0], atol=1e-6)
    assert grounded.plan(request).motion_id != plain.plan(request).motion_id  # another motion, another id
    left_hand = resolve(MotionRequest(text="somebody greets a friend with the left hand", seed=3), grounded)
    [left] = grounded.plan(left_hand).vectors
    left_text = grounded.embed(["A person waves with their left hand."])[0]
    assert float(left @ left_text) / np.linalg.norm(left) / np.linalg.norm(left_text) > 0.999


def test_responses_name_the_texts_a_person_was_grounded_in(grounded_bundle):
    body = {
        "text": "two men greet each other",
        "person_texts": ["a man trudges ahead", "a man waves the left hand"],
        "persons": 2,
        "duration": 1.0,
        "steps": 4,
        "seed": 1,
    }
    for grounding, expected in (
        (
            True,
            [
                ["A person walks forward.", "Two people shake hands."],
                ["A person waves with their left hand.", "Two people shake hands."],
            ],
        ),
        (False, [[], []]),
    ):
        with TestClient(
            create_app(Settings(bundle=grounded_bundle, text_grounding=grounding)), base_url="http://localhost"
        ) as client:
            assert client.get("/v1/capabilities").json()["defaults"]["text_grounding"] is grounding
            response = client.post("/v1/motions", json=body)
            assert response.status_code == 200, response.text
            assert [person["grounded_in"] for person in response.json()["persons"]] == expected


# ---------------------------------------------------------------- the text-bank command
def write_corpus(root, rng):
    """A corpus layout with cached embeddings of its texts, and generated motions (a handshake for the
    handshake clip, whose contacts the command measures)."""
    splits = {"train": ["000", "001"], "test": ["002"]}
    texts = {
        "000": (["A man waves with his left hand."], ["A man waves with his left hand."]),
        "001": (["Two people shake hands."], ["One offers a hand.", "The other takes it."]),
        "002": (["A held-out test sentence."], []),
    }
    (root / "split").mkdir(parents=True)
    (root / "annots").mkdir()
    for split, ids in splits.items():
        (root / "split" / f"{split}.txt").write_text("\n".join(ids) + "\n")
    for clip, (scene, persons) in texts.items():
        (root / "annots" / f"{clip}.txt").write_text("\n".join(scene) + "\n")
        for k, text in enumerate(persons, 1):
            (root / "separate_annots" / f"text{k}").mkdir(parents=True, exist_ok=True)
            (root / "separate_annots" / f"text{k}" / f"{clip}.txt").write_text(text + "\n")
    every = sorted(
        {t for scene, persons in texts.values() for t in scene + persons}
        | {mirror_text(t) for scene, persons in texts.values() for t in scene + persons}
    )
    np.savez(
        root / "text_embeddings.npz",
        texts=np.array(every),
        embeddings=rng.normal(size=(len(every), DIM)).astype(np.float32),
    )
    (root / "meta.json").write_text(json.dumps({"generator_version": "test", "seed": 5, "clips": 3}))
    for clip, kind in (("000", "wave"), ("001", "shake_hands"), ("002", "wave")):
        for k, features in enumerate(clip_features(find_generator(kind)(np.random.default_rng(0), MODEL_FPS)), 1):
            (root / "motions_processed" / f"person{k}").mkdir(parents=True, exist_ok=True)
            np.save(root / "motions_processed" / f"person{k}" / f"{clip}.npy", features)


def test_text_bank_command_banks_the_train_texts_and_their_mirrors(shipped_bundle, tmp_path, capsys):
    corpus, bundle = tmp_path / "corpus", tmp_path / "bundle"
    write_corpus(corpus, np.random.default_rng(0))
    shutil.copytree(shipped_bundle, bundle)
    assert main(["text-bank", "--bundle", str(bundle), "--corpus", str(corpus), "--neighbours", "3"]) == 0
    manifest = json.loads((bundle / MANIFEST).read_text())
    bank = load_text_bank(bundle, verify_bundle(bundle))
    assert sorted(bank.texts) == [
        "A man waves with his left hand.",
        "A man waves with his right hand.",
        "One offers a hand.",
        "The other takes it.",
        "Two people shake hands.",
    ]
    assert (manifest["text_grounding"]["neighbours"], manifest["text_grounding"]["min_similarity"]) == (3, 0.5)
    assert manifest["text_grounding"]["source"]["corpus"] == {"generator_version": "test", "seed": 5, "clips": 3}
    assert "5 of 5 training texts" in capsys.readouterr().out
    handshake = bank.contacts_of(["Two people shake hands."])[0]
    assert [c.person_b for c in handshake] == [1] and bank.contacts_of(["A man waves with his left hand."]) == [()]
    assert {TEXT_BANK, CONTACTS} <= set(verify_bundle(bundle).files)


def test_text_bank_contacts_only_rewrites_the_contacts_file_alone(shipped_bundle, tmp_path):
    corpus, bundle = tmp_path / "corpus", tmp_path / "bundle"
    write_corpus(corpus, np.random.default_rng(0))
    shutil.copytree(shipped_bundle, bundle)
    bank_bytes = (bundle / TEXT_BANK).read_bytes()
    assert main(["text-bank", "--bundle", str(bundle), "--corpus", str(corpus), "--contacts-only"]) == 0
    assert (bundle / TEXT_BANK).read_bytes() == bank_bytes
    manifest = verify_bundle(bundle)
    bank = load_text_bank(bundle, manifest)
    # Measured again in this corpus, whose only contacts are its handshake clip's.
    handshake = {"Two people shake hands.", "One offers a hand.", "The other takes it."}
    assert {text for text, contacts in zip(bank.texts, bank.contacts) if contacts} == handshake & set(bank.texts)
    assert manifest.eval == json.loads((shipped_bundle / MANIFEST).read_text())["eval"]


def test_text_bank_command_rejects_a_corpus_without_train_texts(shipped_bundle, tmp_path):
    (tmp_path / "corpus" / "split").mkdir(parents=True)
    (tmp_path / "corpus" / "split" / "train.txt").write_text("")
    with pytest.raises(SystemExit, match="no train split texts"):
        main(["text-bank", "--bundle", str(shipped_bundle), "--corpus", str(tmp_path / "corpus")])
