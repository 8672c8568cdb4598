"""Groups of three or four: walking together, standing in a circle talking, walking in single file,
and all waving at one of them. Built like the two-person interactions (model/data/corpus/interactions.py):
people in role order, then `finish` shuffles them into the clip order and writes the text from facts.
"""
from __future__ import annotations

import numpy as np

from model.data.corpus.actions import blend_arm, wave
from model.data.corpus.clip import Clip
from model.data.corpus.interactions import (
    Route,
    add,
    clip_length,
    finish,
    random_turn,
    route_progress,
    route_walk,
    turn_word,
    walk_clip_length,
    walk_frames,
)
from model.data.corpus.partners import ring_dance
from model.data.corpus.rig import LEFT, OUTWARD, RIGHT, Body, Stance, Traits, forward_xz, left_xz, stand, window


def _people(rng: np.random.Generator) -> list[Traits]:
    return [Traits.sample(rng) for _ in range(int(rng.integers(3, 5)))]


def _heading_to(source, target) -> float:
    return float(np.arctan2(*(np.asarray(target) - np.asarray(source))))


def walk_together(rng: np.random.Generator, fps: int) -> Clip:
    """Side by side in a row, or (four) two rows of two, along a route that may turn."""
    traits = _people(rng)
    n = len(traits)
    spacing, speed = rng.uniform(0.6, 0.85), rng.uniform(0.95, 1.35)
    rows = n == 4 and rng.random() < 0.4
    if rows:  # front left, front right, back left, back right
        lateral = np.array([0.5, -0.5, 0.5, -0.5]) * spacing
        along = np.array([0.0, 0.0, -1.0, -1.0]) * rng.uniform(0.9, 1.2)
        places = ["front left", "front right", "back left", "back right"]
    else:  # a row, from the left end to the right end
        lateral = (np.arange(n)[::-1] - (n - 1) / 2) * spacing
        along = np.zeros(n)
        places = ["left"] + ["middle"] * (n - 2) + ["right"]
    distance = speed * rng.uniform(3.0, 6.0)
    turn = random_turn(rng)
    route = Route(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi), turn, rng.uniform(0.3, 0.5) * distance,
                  rng.uniform(2.0, 3.5))
    t0 = [int(rng.uniform(0.0, 0.35) * fps) for _ in range(n)]
    walking = max(t0) + walk_frames(distance, speed, fps)
    stops = bool(rng.random() < 0.6)
    frames = walk_clip_length(rng, fps, walking, stops, stand=(0.3, 1.2), cut=(0.5, 1.5))
    bodies = [route_walk(traits[k], route, along[k] + route_progress(fps, distance, speed, t0[k], frames),
                         fps, rng, lateral=lateral[k]) for k in range(n)]
    facts = {"roles": ["walker"] * n, "places": places, "formation": "rows" if rows else "row",
             "turn": turn_word(turn), "stops": stops}
    return finish(rng, "walk_together", bodies, facts, fps, per_person=("roles", "places"))


def talk(body: Body, t0: float, t1: float, fps: int, rng: np.random.Generator) -> None:
    """Talking with the hands: forearms up in front of the waist, beating small strokes in turn."""
    t = np.arange(body.frames)
    on = window(body.frames, t0, t1, 0.4 * fps)
    rate = rng.uniform(1.5, 2.5)
    for side in (LEFT, RIGHT):
        beat = np.sin(2 * np.pi * rate * t / fps + np.pi * side + rng.uniform(0, 1))
        wrist = np.stack([np.full(body.frames, -0.02 * OUTWARD[side]), -0.3 + 0.05 * beat, 0.26 + 0.04 * beat], -1)
        blend_arm(body, side, on * rng.uniform(0.6, 1.0), wrist, np.array([0.4 * OUTWARD[side], -1.0, -0.3]))
    add(body, "neck", np.array([0.06, 0.0, 0.0]), on * np.sin(2 * np.pi * rate / 2 * t / fps) ** 2)


def stand_in_circle(rng: np.random.Generator, fps: int) -> Clip:
    """Standing in a circle facing the centre; one or two of them talk with their hands in turn and
    everybody looks at whoever talks."""
    traits = _people(rng)
    n = len(traits)
    centre = rng.uniform(-2, 2, 2)
    radius = rng.uniform(0.75, 1.1) if n == 3 else rng.uniform(0.85, 1.2)
    angles = rng.uniform(-np.pi, np.pi) + 2 * np.pi * np.arange(n) / n + rng.normal(scale=0.12, size=n)
    spots = centre + radius * forward_xz(angles)
    yaws = [_heading_to(spot, centre) + rng.normal(scale=0.08) for spot in spots]
    frames = clip_length(rng.uniform(3.0, 8.0) * fps)
    bodies = [stand(Stance.neutral(spot, yaw, traits[k]), frames, fps, traits[k], rng)
              for k, (spot, yaw) in enumerate(zip(spots, yaws))]
    speakers = [int(k) for k in rng.choice(n, size=int(rng.integers(1, 3)), replace=False)]
    turns = np.linspace(0.3 * fps, frames - 0.3 * fps, len(speakers) + 1)
    for speaker, t0, t1 in zip(speakers, turns[:-1], turns[1:]):
        talk(bodies[speaker], t0, t1, fps, rng)
        on = window(frames, t0, t1, 0.5 * fps)
        for k, body in enumerate(bodies):  # the others turn their heads to the speaker
            if k != speaker:
                look = np.angle(np.exp(1j * (_heading_to(spots[k], spots[speaker]) - yaws[k])))
                body.neck[:, 2] += on * (np.clip(look, -0.8, 0.8) - body.neck[:, 2])
    facts = {"roles": ["speaker" if k in speakers else "listener" for k in range(n)]}
    return finish(rng, "stand_in_circle", bodies, facts, fps)


def walk_in_line(rng: np.random.Generator, fps: int) -> Clip:
    """Single file: everybody walks the same route, one behind the other, each starting a moment after
    the one in front (so the gaps never shrink)."""
    traits = _people(rng)
    n = len(traits)
    spacing, speed = rng.uniform(0.9, 1.4), rng.uniform(0.95, 1.35)
    distance = speed * rng.uniform(3.0, 6.0)
    turn = random_turn(rng)
    route = Route(rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi), turn, rng.uniform(0.3, 0.6) * distance,
                  rng.uniform(1.5, 3.0))
    delay = rng.uniform(0.2, 0.5) * fps
    walking = int((n - 1) * delay) + walk_frames(distance, speed, fps)
    stops = bool(rng.random() < 0.5)
    frames = walk_clip_length(rng, fps, walking, stops, stand=(0.3, 1.0), cut=(0.8, 1.5))
    bodies = [route_walk(traits[k], route, route_progress(fps, distance, speed, int(k * delay), frames)
                         - k * spacing, fps, rng) for k in range(n)]
    places = ["front"] + ["middle"] * (n - 2) + ["back"]
    facts = {"roles": ["walker"] * n, "places": places, "turn": turn_word(turn), "stops": stops}
    return finish(rng, "walk_in_line", bodies, facts, fps, per_person=("roles", "places"))


def wave_at_one(rng: np.random.Generator, fps: int) -> Clip:
    """The others stand side by side facing one person a few metres away and wave at them; that person
    waves back or just stands and watches."""
    traits = _people(rng)
    n = len(traits)
    target = rng.uniform(-2, 2, 2)
    heading = float(rng.uniform(-np.pi, np.pi))  # the target faces the group
    middle = target + rng.uniform(2.5, 5.0) * forward_xz(heading)
    spacing = rng.uniform(0.6, 0.9)
    spots = [target] + [middle + (k - (n - 2) / 2) * spacing * left_xz(heading) for k in range(n - 1)]
    yaws = [heading + rng.normal(scale=0.05)] + [_heading_to(spot, target) for spot in spots[1:]]
    hands = [None] + [str(rng.choice(["right", "left", "both"], p=[0.6, 0.3, 0.1])) for _ in range(n - 1)]
    reps = [None] + [int(rng.integers(2, 5)) for _ in range(n - 1)]
    starts = [0.0] + [rng.uniform(0.3, 1.2) * fps for _ in range(n - 1)]
    waves_back = bool(rng.random() < 0.6)
    if waves_back:
        hands[0], reps[0] = str(rng.choice(["right", "left"])), int(rng.integers(2, 4))
        starts[0] = max(starts[1:]) + rng.uniform(0.3, 0.8) * fps
    lengths = [None if n_ is None else (rng.uniform(0.4, 0.6) * n_ + 0.8) * fps for n_ in reps]
    end = max(s + d for s, d in zip(starts, lengths) if d is not None)
    frames = clip_length(end + rng.uniform(0.5, 1.5) * fps)
    bodies = [stand(Stance.neutral(spot, yaw, traits[k]), frames, fps, traits[k], rng)
              for k, (spot, yaw) in enumerate(zip(spots, yaws))]
    for body, hand, n_, start, length in zip(bodies, hands, reps, starts, lengths):
        if hand is not None:
            wave(body, start, start + length, fps, rng, hand, n_)
    facts = {"roles": ["target"] + ["waver"] * (n - 1), "hands": hands, "reps": reps, "waves_back": waves_back}
    return finish(rng, "wave_at_one", bodies, facts, fps, per_person=("roles", "hands", "reps"))


GROUPS = {
    "walk_together": walk_together,
    "stand_in_circle": stand_in_circle,
    "walk_in_line": walk_in_line,
    "wave_at_one": wave_at_one,
    "ring_dance": ring_dance,
}
