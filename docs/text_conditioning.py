"""Pooled MiniLM sentence embedding vs token features: which carries the facts a motion needs?

Linear probes predict the generator's facts (action kind; hand, foot or direction) of single-person
corpus clips from each text representation, scored on sentences held out by sentence.
Usage: python docs/text_conditioning.py CORPUS_DIR   (needs the train extra and scikit-learn)
"""

import csv
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from sklearn.linear_model import LogisticRegression

from model.data.corpus.build import draw_clip
from model.text_encoder import SentenceEncoder

CLIPS = 2500
SIDE_FACTS = ("hand", "foot", "direction", "turn", "circle")

corpus = Path(sys.argv[1])
meta = json.loads((corpus / "meta.json").read_text())
torch.set_num_threads(1)
with open(corpus / "clips.tsv") as f:
    single = [row["id"] for row in csv.DictReader(f, delimiter="\t") if row["persons"] == "1"][:CLIPS]
texts, kinds, sides = [], [], []
for clip_id in single:
    clip = draw_clip(meta["seed"], int(clip_id), meta["fps"])
    side = next((clip.facts[k] for k in SIDE_FACTS if k in clip.facts), "none")
    for text in (clip.person_texts[0], clip.scene_text):
        texts.append(text), kinds.append(clip.kind), sides.append(side)

encoder = SentenceEncoder.from_package()
start = time.perf_counter()
pooled = encoder.encode(texts)
pooled_seconds = time.perf_counter() - start
start = time.perf_counter()
token_summaries = []
for i in range(0, len(texts), 64):
    features, mask = encoder.encode_tokens(texts[i : i + 64])
    mask = mask[..., None]
    mean = (features * mask).sum(1) / mask.sum(1)
    token_summaries.append(np.concatenate([mean, np.where(mask, features, -np.inf).max(1)], 1))
tokens = np.concatenate(token_summaries)
token_seconds = time.perf_counter() - start

distinct = sorted(set(texts))
np.random.default_rng(0).shuffle(distinct)
held_out = set(distinct[: len(distinct) // 4])
test = np.array([t in held_out for t in texts])
print(
    f"{len(texts)} sentences ({len(distinct)} distinct, {len(held_out)} held out); "
    f"encoding: pooled {pooled_seconds:.1f} s, tokens {token_seconds:.1f} s"
)
for target, labels in (("action kind", kinds), ("side/direction", sides)):
    y = np.array(labels)
    for name, x in (("pooled sentence embedding (384)", pooled), ("token features mean+max (768)", tokens)):
        probe = LogisticRegression(max_iter=2000, C=10).fit(x[~test], y[~test])
        print(f"{target:15s} {name:34s} held-out accuracy {probe.score(x[test], y[test]):.3f}")
