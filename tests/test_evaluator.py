import threading

import numpy as np
import pytest
import torch

from model.data.corpus.build import build_corpus
from model.data.loaders.interhuman import load_clip, read_split
from model.evaluation.evaluator import (
    TEXT_CACHE,
    Evaluator,
    EvaluatorConfig,
    contrastive_loss,
    load_evaluator,
    sentence_embeddings,
    train_evaluator,
)
from model.features import FEATURE_DIM

torch.set_num_threads(1)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    corpus = tmp_path_factory.mktemp("evaluator_corpus")
    build_corpus(corpus, 64, seed=5, workers=1, progress=False)
    out = corpus / "evaluator.pt"
    history = train_evaluator(
        corpus,
        out,
        steps=50,
        batch=16,
        seed=0,
        config=EvaluatorConfig.tiny(),
        lr=2e-3,
        eval_every=25,
        log=lambda message: None,
    )
    return corpus, out, history


def test_training_lowers_the_loss_and_validates(trained):
    _, _, history = trained
    losses = history["loss"]
    assert len(losses) == 50 and np.isfinite(losses).all()
    assert np.mean(losses[-10:]) < 0.5 * np.mean(losses[:10])
    assert [v["step"] for v in history["val"]] == [25, 50]
    assert 0.0 <= history["val"][-1]["top1_all"] <= 1.0


def test_the_evaluator_command_trains_and_saves(trained, tmp_path):
    from service.cli import main

    corpus, _, _ = trained
    out = tmp_path / "cli_evaluator.pt"
    assert (
        main(
            [
                "evaluator",
                "--corpus",
                str(corpus),
                "--out",
                str(out),
                "--steps",
                "3",
                "--batch",
                "8",
                "--config",
                "tiny",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    clips = [load_clip(corpus, clip_id).features for clip_id in read_split(corpus, "val")[:2]]
    assert load_evaluator(out).embed_motion(clips).shape == (2, EvaluatorConfig.tiny().embed_dim)


def test_sentences_are_cached_next_to_the_corpus(trained):
    corpus, _, _ = trained
    text = load_clip(corpus, read_split(corpus, "train")[0]).scene_texts[0]
    assert (corpus / TEXT_CACHE).exists()

    class Refuse:
        def encode(self, texts):
            raise AssertionError(f"re-encoded cached sentences {texts}")

    cached = sentence_embeddings(corpus, [text], encoder=Refuse())[text]
    assert cached.shape == (384,) and cached.dtype == np.float32

    class Count:
        calls = []

        def encode(self, texts):
            self.calls.append(list(texts))
            return np.ones((len(texts), 384), dtype=np.float32)

    counter = Count()
    new = "a sentence no generator writes"
    sentence_embeddings(corpus, [text, new], encoder=counter)
    assert counter.calls == [[new]]  # only the missing sentence, and now it is stored
    np.testing.assert_array_equal(sentence_embeddings(corpus, [new], encoder=Refuse())[new], np.ones(384))


def test_save_load_round_trip_gives_identical_embeddings(trained):
    corpus, out, _ = trained
    model = load_evaluator(out)
    again = load_evaluator(out)
    ids = read_split(corpus, "train")[:6]
    clips = [load_clip(corpus, clip_id).features for clip_id in ids]
    clips = [c for c in clips if len(c) <= 2]
    first, second = model.embed_motion(clips), again.embed_motion(clips)
    np.testing.assert_array_equal(first, second)
    assert first.shape == (len(clips), model.config.embed_dim)
    np.testing.assert_allclose(np.linalg.norm(first, axis=1), 1.0, atol=1e-5)
    sentences = np.random.default_rng(0).normal(size=(3, 384)).astype(np.float32)
    np.testing.assert_array_equal(model.embed_text(sentences), again.embed_text(sentences))
    # The checkpoint keeps the corpus statistics it normalises with.
    stats = np.load(corpus / "stats.npz")
    np.testing.assert_allclose(model.mean.numpy(), stats["mean"][:258])


def _random_evaluator():
    torch.manual_seed(0)
    mean, std = np.zeros(FEATURE_DIM, np.float32), np.ones(FEATURE_DIM, np.float32)
    return Evaluator(EvaluatorConfig.tiny(), mean, std).eval()


def test_padding_and_the_absent_person_are_masked():
    model = _random_evaluator()
    rng = np.random.default_rng(1)
    short = [rng.normal(size=(41, FEATURE_DIM)).astype(np.float32)]  # one person, 41 frames
    pair = [rng.normal(size=(120, FEATURE_DIM)).astype(np.float32) for _ in range(2)]
    alone = model.embed_motion([short])
    batched = model.embed_motion([short, pair])
    np.testing.assert_allclose(batched[0], alone[0], atol=1e-5)  # padded to 120 frames, second slot empty
    # The contacts are not read; the second person is.
    changed = [pair[0].copy(), pair[1]]
    changed[0][:, 258:] += 5.0
    np.testing.assert_allclose(model.embed_motion([changed]), batched[1:], atol=1e-6)
    assert not np.allclose(model.embed_motion([pair[:1]]), batched[1:], atol=1e-3)


def test_contrastive_loss_treats_repeated_sentences_as_positives():
    # Two clips share sentence 0: logits that cannot tell them apart are optimal, not penalised.
    ids = torch.tensor([0, 0, 1])
    blind = torch.tensor([[10.0, 10.0, -10.0], [10.0, 10.0, -10.0], [-10.0, -10.0, 10.0]])
    sharp = torch.tensor([[10.0, -10.0, -10.0], [-10.0, 10.0, -10.0], [-10.0, -10.0, 10.0]])
    assert contrastive_loss(blind, ids) < contrastive_loss(sharp, ids)
    # With distinct sentences it is the usual CLIP loss.
    distinct = torch.tensor([0, 1, 2])
    logits = torch.randn(3, 3)
    expected = (
        torch.nn.functional.cross_entropy(logits, torch.arange(3))
        + torch.nn.functional.cross_entropy(logits.T, torch.arange(3))
    ) / 2
    assert torch.allclose(contrastive_loss(logits, distinct), expected)


def test_two_writers_can_fill_the_cache_at_once(tmp_path):
    # Two evaluations of one corpus at once each add their missing sentences; neither may fail on the
    # other's half-written temporary file, and the cache stays readable.
    barrier = threading.Barrier(2)
    # A cache large enough that writing it takes many of the interpreter's thread switches.
    stored = [f"stored sentence {i}" for i in range(4000)]
    np.savez(tmp_path / TEXT_CACHE, texts=np.array(stored), embeddings=np.zeros((len(stored), 384), np.float32))

    class Together:
        def encode(self, texts):
            barrier.wait()  # both writers reach the cache's write together
            return np.full((len(texts), 384), len(texts[0]), dtype=np.float32)

    for round_ in range(3):
        errors, texts = [], [f"sentence {round_} of writer {w} " + "x" * w for w in range(2)]

        def write(text, errors=errors):
            try:
                assert sentence_embeddings(tmp_path, [text], encoder=Together())[text][0] == len(text)
            except Exception as error:  # reported below, from the test's own thread
                errors.append(error)

        writers = [threading.Thread(target=write, args=(text,)) for text in texts]
        for writer in writers:
            writer.start()
        for writer in writers:
            writer.join()
        assert errors == []
        with np.load(tmp_path / TEXT_CACHE) as stored:
            assert set(stored["texts"].tolist()) & set(texts)
    assert sorted(p.name for p in tmp_path.iterdir()) == [TEXT_CACHE]  # no temporary left behind
