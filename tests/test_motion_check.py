"""`python -m tools motion-check` on the shipped bundle at a tiny size: every kind is measured on served and
corpus motion, the quantities mean what they say, and the table carries them."""

import re

import numpy as np
import pytest

from model.data.corpus.build import draw_clip
from model.data.preview import scene_from_generator
from model.evaluation.motion_goals import (
    KINDS,
    UNSEEN_WORDING,
    corpus_median,
    net_speed,
    pelvis_drop,
    pelvis_rise,
    wrist_over_head,
)
from service.settings import DEFAULT_BUNDLE
from tools.cli import main
from tools.motion_check import motion_check


def test_the_quantities_tell_the_corpus_kinds_apart():
    walk, run, jump, squat, wave, stand = (
        scene_from_generator(kind, 0, 20).joints[0] for kind in ("walk", "run", "jump", "squat", "wave", "stand")
    )
    assert 0.7 < net_speed(walk, 20) < 2.0 < net_speed(run, 20)
    assert net_speed(stand, 20) < 0.2 and pelvis_rise(stand, 20) < 0.05 and pelvis_drop(stand, 20) < 0.05
    assert pelvis_rise(jump, 20) > 0.12 and pelvis_drop(squat, 20) > 0.25
    assert wrist_over_head(wave, 20) > 0 and wrist_over_head(stand, 20) == 0


@pytest.mark.parametrize("kind", KINDS, ids=lambda kind: kind.name)
def test_the_corpus_meets_every_goal_it_sets(kind):
    """A goal the corpus's own clips miss would measure the measure, not the model."""
    reference = corpus_median(kind, 20)
    assert kind.goal(reference, reference), (kind.name, reference)


def test_a_still_figure_measures_zero():
    joints = np.zeros((40, 22, 3))
    joints[:, 15, 1] = 1.6  # the head above the wrists
    measures = (net_speed, pelvis_rise, pelvis_drop, wrist_over_head)
    assert [measure(joints, 20) for measure in measures] == [0, 0, 0, 0]


@pytest.mark.slow
def test_the_command_prints_every_kind_and_the_probes(capsys):
    assert (
        main(["motion-check", "--bundle", str(DEFAULT_BUNDLE), "--seeds", "1", "--steps", "4", "--guidance", "1,3.5"])
        == 0
    )
    printed = capsys.readouterr().out
    for kind in KINDS:
        rows = [line for line in printed.splitlines() if line.startswith(f"| {kind.name} |")]
        assert len(rows) == 2, kind.name  # one per guidance scale
        served, corpus, met = (rows[0].split(" | ")[i] for i in (3, 4, 6))
        # Some quantities are signed margins (a fall's, negative when missed); the corpus meets its goal.
        assert np.isfinite(float(served.split()[0])) and np.isfinite(float(corpus)) and met.strip(" |") in ("yes", "no")
    (rates,) = [line for line in printed.splitlines() if line.startswith("probes pass: ")]
    assert re.fullmatch(r"probes pass: single-person [\d.]+%, multi-person [\d.]+% \(goal >= 80 % each\)", rates)


def test_bad_guidance_is_refused():
    with pytest.raises(SystemExit, match="--guidance"):
        main(["motion-check", "--guidance", "high"])


def test_unseen_wording_uses_verbs_the_corpus_never_writes():
    """The held-out prompts stay held out: each has a pair of words the generator's texts never write."""

    def pairs(text):
        words = re.findall(r"[a-z]+", text.lower())
        return set(zip(words, words[1:]))

    written = set().union(
        *(
            pairs(text)
            for i in range(400)
            for clip in [draw_clip(0, i, 20)]
            for text in [clip.scene_text, *clip.person_texts]
        )
    )
    for kind in KINDS:
        prompts = UNSEEN_WORDING[kind.name]
        assert len(prompts) == 3 and not set(prompts) & set(kind.prompts)
        for prompt in prompts:
            assert pairs(prompt) - written, prompt


@pytest.mark.slow
def test_the_command_measures_the_unseen_wording(capsys):
    result = motion_check(DEFAULT_BUNDLE, seeds=1, steps=2, probes=False, unseen_wording=True, print_fn=print)
    assert [row["kind"] for row in result["rows"]] == [kind.name for kind in KINDS]
    assert "probes" not in result and "| walk |" in capsys.readouterr().out
