"""Text grounding: a request's sentence embedding replaced by the mean of its nearest training texts'.

The denoisers learnt to read the embeddings of the texts they were trained on. A wording they never saw
("trudges", "vaults") embeds elsewhere, where they return damped, averaged motion; the nearest training
sentences ("walks slowly", "jumps up") carry the motion. So the bundle carries a bank of training-text
embeddings (a sample of them: k-means medoids, real sentences, not centroids) and the service conditions
on the mean of a text's nearest bank entries instead of its own embedding.

A text too far from every training sentence (its nearest one below `min_similarity`, cosine) is not
about anything the model learnt; borrowing that sentence would make up an action, so such a text keeps
its own embedding, and the caller sees that nothing grounded it.

Some words must survive this: a request for the left hand must not borrow a right-hand sentence. Each
PROTECTED class (sides, counts, directions) that a request names restricts the neighbours to the bank
texts that name exactly the same words of that class; a text no bank entry matches keeps its own
embedding. numpy only: export builds the bank, the service reads it.

The bank may also carry each text's contacts and turns, measured in the corpus clips of that text
(model/contacts.py, model/turns.py), which the service plans for a request grounded in it; they are files
of their own, so that measuring them again leaves the bank's file as it is.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from model.contacts import Contact, CorpusMeasures, consensus, load_contacts
from model.heights import Height, height_consensus, load_heights
from model.turns import Turn, load_turns, turn_consensus

_NUMBERS = ("one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")
_ADVERBS = {"one": "once", "two": "twice", "three": "thrice"}


def _repetitions() -> dict[str, str]:
    """Each count of repetitions and its pattern: "twice", "two times" and "2 times" are one count."""
    patterns = {}
    for n, number in enumerate(_NUMBERS, 1):
        word = _ADVERBS.get(number, f"{number} times")
        patterns[word] = rf"\b(?:{number}|{n}) times?\b" + (rf"|\b{word}\b" if number in _ADVERBS else "")
    return patterns


# Per class, each canonical word and the pattern (on the lower-cased text) that names it. Counts are
# repetitions only: "the two" and "three people" count persons, which the request's persons field carries.
PROTECTED: dict[str, dict[str, str]] = {
    # "both hands" is a side too: a request for both arms must not borrow a one-arm sentence.
    "side": {
        "left": r"\bleft(?:wards?)?\b",
        "right": r"\bright(?:wards?)?\b",
        "both": r"\bboth (?:hands|arms|feet|legs|fists|palms)\b",
    },
    "count": _repetitions(),
    "direction": {
        "forward": r"\bforwards?\b",
        "backward": r"\bbackwards?\b",
        "sideways": r"\bsideways\b",
        "clockwise": r"(?<!counter)(?<!counter-)(?<!anti)(?<!anti-)\bclockwise\b",
        "counterclockwise": r"\b(?:counter|anti)-?clockwise\b",
    },
}
_PATTERNS = {name: {word: re.compile(pattern) for word, pattern in words.items()} for name, words in PROTECTED.items()}
_BITS = {name: {word: 1 << bit for bit, word in enumerate(words)} for name, words in PROTECTED.items()}


def protected_words(text: str) -> dict[str, frozenset[str]]:
    """Per PROTECTED class, the canonical words of that class the text names ("left-hand" names left)."""
    text = text.lower()
    return {
        name: frozenset(word for word, pattern in patterns.items() if pattern.search(text))
        for name, patterns in _PATTERNS.items()
    }


def _masks(text: str) -> tuple[int, ...]:
    """protected_words as one bit mask a class."""
    return tuple(sum(_BITS[name][word] for word in words) for name, words in protected_words(text).items())


def _unit(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.maximum(np.linalg.norm(vectors, axis=-1, keepdims=True), 1e-12)


@dataclass(frozen=True)
class Grounding:
    """One text's grounded embedding and the bank texts it was taken from (none: its own embedding)."""

    vector: np.ndarray
    neighbours: tuple[str, ...]


class TextBank:
    """Training texts and their unit embeddings; `neighbours` of them ground a request text whose nearest
    one is at least `min_similarity` away (cosine). `contacts`, `turns` and `heights`: per text, those of
    its corpus clips (None: the bank has none)."""

    def __init__(
        self,
        texts: list[str],
        vectors: np.ndarray,
        neighbours: int,
        min_similarity: float = 0.0,
        contacts: list[tuple[Contact, ...]] | None = None,
        turns: list[tuple[Turn, ...]] | None = None,
        heights: list[tuple[Height, ...]] | None = None,
    ):
        if len(texts) != len(vectors) or len(texts) == 0:
            raise ValueError(
                f"a text bank needs one vector a text, and at least one: {len(texts)} texts, {len(vectors)} vectors"
            )
        if any("\n" in text for text in texts):
            raise ValueError("a text bank holds one-line texts")
        if neighbours < 1:
            raise ValueError(f"neighbours must be >= 1, not {neighbours}")
        self.texts = list(texts)
        self.vectors = _unit(np.asarray(vectors, dtype=np.float32))
        self.neighbours = neighbours
        self.min_similarity = min_similarity
        self.contacts = _per_text("contacts", contacts, len(texts))
        self.turns = _per_text("turns", turns, len(texts))
        self.heights = _per_text("heights", heights, len(texts))
        self._index = {text: i for i, text in enumerate(self.texts)}
        self._masks = np.array([_masks(text) for text in self.texts], dtype=np.int64)  # (len, classes)
        self._by_dimension = np.ascontiguousarray(self.vectors.T)  # queries @ it: one BLAS call

    def __len__(self) -> int:
        return len(self.texts)

    def allowed(self, text: str) -> np.ndarray:
        """(len,) bool: the bank texts that name exactly the protected words `text` names, class by class."""
        wanted = np.array(_masks(text))
        named = wanted != 0  # a class the text does not name does not restrict
        return (self._masks[:, named] == wanted[named]).all(axis=1)

    def ground(self, texts: list[str], vectors: np.ndarray) -> list[Grounding]:
        """Each text's embedding replaced by the mean of its nearest allowed bank entries (cosine) that name
        the protected words the nearest one names, rescaled to the embedding's own norm."""
        vectors = np.asarray(vectors, dtype=np.float32)
        similarity = _unit(vectors) @ self._by_dimension
        grounded = []
        for text, vector, scores in zip(texts, vectors, similarity):
            allowed = self.allowed(text)
            if not allowed.any() or scores.max() < self.min_similarity:
                grounded.append(Grounding(vector, ()))
                continue
            scores = np.where(allowed, scores, -np.inf)
            # The neighbours name what the nearest names: "spins" must not average a left and a right spin.
            best = int(np.argmax(scores))
            scores[(self._masks != self._masks[best]).any(axis=1)] = -np.inf
            nearest = self._nearest(scores)
            mean = _unit(self.vectors[nearest].mean(axis=0)) * np.linalg.norm(vector)
            grounded.append(Grounding(mean.astype(np.float32), tuple(self.texts[i] for i in nearest)))
        return grounded

    def contacts_of(self, texts) -> list[tuple[Contact, ...]]:
        """The contacts of each of these bank texts (none where the bank carries no contacts)."""
        return self._measured(self.contacts, texts)

    def turns_of(self, texts) -> list[tuple[Turn, ...]]:
        """The turns of each of these bank texts (none where the bank carries no turns)."""
        return self._measured(self.turns, texts)

    def heights_of(self, texts) -> list[tuple[Height, ...]]:
        """The pelvis heights of each of these bank texts (none where the bank carries no heights)."""
        return self._measured(self.heights, texts)

    def _measured(self, per_text: list[tuple] | None, texts) -> list[tuple]:
        """Each of these bank texts' entry of a measure the bank carries per text (none where it has none)."""
        return [() if per_text is None else per_text[self._index[text]] for text in texts]

    def _nearest(self, scores: np.ndarray) -> np.ndarray:
        """The indices of the `neighbours` highest finite scores, highest first (ties: the lower index)."""
        count = min(self.neighbours, int(np.isfinite(scores).sum()))
        top = np.argpartition(-scores, count - 1)[:count]
        return top[np.lexsort((top, -scores[top]))]

    # ------------------------------------------------------------ the bundle's file
    def save(self, path) -> None:
        """The texts as UTF-8 lines and their vectors in float16 (the neighbour count and similarity floor
        are the manifest's; the contacts, turns and heights files of their own)."""
        lines = np.frombuffer("\n".join(self.texts).encode(), dtype=np.uint8)
        np.savez(path, texts=lines, vectors=self.vectors.astype(np.float16))

    @classmethod
    def load(
        cls,
        path: Path,
        neighbours: int,
        min_similarity: float = 0.0,
        contacts_path: Path | None = None,
        turns_path: Path | None = None,
        heights_path: Path | None = None,
    ) -> TextBank:
        """The bank saved at `path`, with the contacts, turns and heights saved at `contacts_path`,
        `turns_path` and `heights_path` (None: without them)."""
        with np.load(path, allow_pickle=False) as stored:
            texts = stored["texts"].tobytes().decode().split("\n")
            vectors = stored["vectors"].astype(np.float32)
        contacts = None if contacts_path is None else load_contacts(contacts_path, len(texts))
        turns = None if turns_path is None else load_turns(turns_path, len(texts))
        heights = None if heights_path is None else load_heights(heights_path, len(texts))
        return cls(texts, vectors, neighbours, min_similarity, contacts, turns, heights)


def _per_text(name: str, measured: list | None, texts: int) -> list[tuple] | None:
    """A bank's measure (contacts, turns, heights) as one tuple a text, None where it has none."""
    if measured is not None and len(measured) != texts:
        raise ValueError(f"a text bank's {name} are one entry a text: {len(measured)} for {texts} texts")
    return None if measured is None else [tuple(m) for m in measured]


def medoids(vectors: np.ndarray, size: int, seed: int = 0, iterations: int = 15) -> np.ndarray:
    """Indices of `size` rows that represent all of `vectors` (spherical k-means; per cluster the member
    nearest its centre, so the bank holds real sentences). Every row when there are no more than `size`."""
    vectors = _unit(np.asarray(vectors, dtype=np.float32))
    if len(vectors) <= size:
        return np.arange(len(vectors))
    centres = vectors[np.random.default_rng(seed).choice(len(vectors), size, replace=False)]
    for _ in range(iterations):
        assignment = np.argmax(vectors @ centres.T, axis=1)
        sums = np.zeros_like(centres)
        np.add.at(sums, assignment, vectors)
        filled = np.bincount(assignment, minlength=size) > 0
        centres[filled] = _unit(sums[filled])  # an emptied cluster keeps its old centre
    assignment = np.argmax(vectors @ centres.T, axis=1)
    closeness = np.einsum("nd,nd->n", vectors, centres[assignment])
    chosen = {}
    for row in np.argsort(-closeness, kind="stable"):
        chosen.setdefault(int(assignment[row]), int(row))
    return np.array(sorted(chosen.values()))


def build_text_bank(
    texts: list[str],
    vectors: np.ndarray,
    size: int,
    neighbours: int,
    min_similarity: float = 0.0,
    seed: int = 0,
    clips: CorpusMeasures | None = None,
) -> TextBank:
    """A bank of about `size` of `texts` and their embeddings: the medoids of each group of texts that
    name the same protected words, a group's share of `size` in proportion to its texts and at least
    one, so that every combination of sides, counts and directions in the texts stays in the bank.
    clips: per text, the contacts, turns and heights of each of its clips (model.contacts.corpus_measures); each
    bank text then carries their consensus."""
    vectors = np.asarray(vectors, dtype=np.float32)
    groups: dict[tuple[int, ...], list[int]] = {}
    for i, text in enumerate(texts):
        groups.setdefault(_masks(text), []).append(i)
    keep = []
    for members in groups.values():
        share = max(1, round(size * len(members) / len(texts)))
        keep += [members[i] for i in medoids(vectors[members], share, seed)]
    keep.sort()
    bank = TextBank([texts[i] for i in keep], vectors[keep], neighbours, min_similarity)
    return bank if clips is None else with_measures(bank, clips)


def with_measures(bank: TextBank, clips: CorpusMeasures) -> TextBank:
    """The bank, its texts and vectors as they are, each text carrying the consensus of the contacts, the
    turns and the heights of its clips (clips: per text, each clip's, model.contacts.corpus_measures)."""
    clip_contacts, clip_turns, clip_heights = clips
    return TextBank(
        bank.texts,
        bank.vectors,
        bank.neighbours,
        bank.min_similarity,
        [consensus(clip_contacts.get(text, [])) for text in bank.texts],
        [turn_consensus(clip_turns.get(text, [])) for text in bank.texts],
        [height_consensus(clip_heights.get(text, [])) for text in bank.texts],
    )
