"""Contacts measured in motion: which joints of which persons touch, when, and how far apart the persons
stand meanwhile (numpy only: the text-bank command measures the corpus, the service plans from the table).

A contact is a pair of joints within CONTACT_DISTANCE of each other for at least CONTACT_FRAMES frames
in a row: between two persons (a handshake's wrists, a hugging wrist on the partner's back), or within
one person for joints that the rest pose holds far apart (a clap's wrists; never the neighbours of a
chain, which are always close). A hand on the partner's torso (a push's hands on the chest) stops at the
torso's front, further from the spine's joints than CONTACT_DISTANCE: between two persons whose joints
meet nowhere, a wrist makes a contact at a distance with the partner's torso joint it stays within
TORSO_CONTACT_DISTANCE of longest, and keeps its offset, where the hand sits relative to that joint in
the partner's body frame, so that planning puts the hand on the torso's front and not inside it. Its
timing is a fraction of the clip, so that it carries over to a request of another length, and the
persons' horizontal pelvis distance during it is kept: reaching for a contact must not pull two bodies
into each other. Where a hand meets the other person's joint, the earlier person's hand also keeps its place
in their own body frame (`body_point`): the person made first knows nothing of the later one, and a high
five's hand has to be up where the partner can reach it.

Each text of the text bank gets the consensus of the contacts of the corpus clips it stands for
(`consensus`): those found in at least MIN_SUPPORT of the clips, with the median timing and distances.
A mirrored text gets the mirrored contacts (left and right joints swapped).

The service places a later person on the earlier persons' motion, which it knows, and which of two persons
reaches for the other is mostly not in a text ("someone pushes another person"): so a contact at a
distance is kept as the later person's hand on the earlier person's torso, whichever of the two reached in
the clip, and the texts of both orders agree on it.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from model.bank_tables import load_table, save_table
from model.data.loaders.interhuman import iter_interhuman
from model.features import features_to_joints, mirror_text
from model.heights import Height, measure_heights
from model.skeleton import (
    JOINT_INDEX,
    JOINT_NAMES,
    MIRROR,
    NUM_JOINTS,
    STANDARD_OFFSETS,
    body_axes,
    forward_kinematics,
)
from model.timeline import spaced_frames
from model.turns import Turn, measure_turns

CONTACT_DISTANCE = 0.1  # metres between joint centres: a hand on a back sits this far from the spine joint
CONTACT_FRAMES = 3  # consecutive frames: a joint passing by another is not a contact
MIN_SUPPORT = 0.5  # the share of a text's clips that must show a contact for the text to have it
# Within one person, only joints at least this far apart in the rest pose can touch (the hands, a hand
# and the head or a knee): a chain's neighbours are always within CONTACT_DISTANCE of each other.
SELF_CONTACT_REST_DISTANCE = 0.3
# A hand on the front of a torso is the torso's depth from the spine's joints: this covers a push's hands
# on the chest, and stays short of a fist held up in front of the face or chest (a punch's guard).
TORSO_CONTACT_DISTANCE = 0.22
HANDS = tuple(JOINT_INDEX[name] for name in ("left_wrist", "right_wrist"))
TORSO = tuple(JOINT_INDEX[name] for name in ("pelvis", "spine1", "spine2", "spine3", "neck"))
NO_OFFSET = (0.0, 0.0, 0.0)
TABLE_COLUMNS = (
    "text",
    "person_a",
    "joint_a",
    "person_b",
    "joint_b",
    "start",
    "end",
    "joint_distance",
    "pelvis_distance",
    "support",
    "offset_x",
    "offset_y",
    "offset_z",
    "body_x",
    "body_y",
    "body_z",
)


def _rest_distances() -> np.ndarray:
    rest = forward_kinematics(np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), np.zeros(3), STANDARD_OFFSETS)[0]
    return np.linalg.norm(rest[:, None] - rest[None], axis=-1)


SELF_PAIRS = np.triu(_rest_distances() >= SELF_CONTACT_REST_DISTANCE, 1)  # (22, 22) joint pairs that may touch


def contact_point(joints: np.ndarray, joint: int, offset: tuple[float, float, float]) -> np.ndarray:
    """Where a contact on `joint` of a person with joints (..., 22, 3) lands: the joint itself, or moved
    by `offset` in their body frame (body_axes) for a contact at a distance."""
    if not any(offset):
        return joints[..., joint, :]
    return joints[..., joint, :] + np.asarray(offset) @ body_axes(joints)


@dataclass(frozen=True)
class Contact:
    """Joint `joint_a` of person `person_a` touches joint `joint_b` of person `person_b` (person_a <=
    person_b; equal: within one person) from `start` to `end`, fractions of the clip; the joints are
    `joint_distance` apart then (metres, median), and the pelvises `pelvis_distance` horizontally (0
    within one person). `support`: the share of clips that show it (1 for one clip). `offset`: for a
    contact at a distance, where joint_b (a hand) sits relative to joint_a (a torso joint) in person_a's
    body frame (body_axes: left, up, forward; metres, median); zero where the joints meet. `body_point`:
    where joint_a is a hand that meets the other person's joint, its place relative to person_a's pelvis in
    their own body frame (median); zero otherwise."""

    person_a: int
    joint_a: int
    person_b: int
    joint_b: int
    start: float
    end: float
    joint_distance: float
    pelvis_distance: float
    support: float = 1.0
    offset: tuple[float, float, float] = NO_OFFSET
    body_point: tuple[float, float, float] = NO_OFFSET

    @property
    def key(self) -> tuple[int, int, int, int]:
        return self.person_a, self.joint_a, self.person_b, self.joint_b

    def mirrored(self) -> Contact:
        """The same contact with left and right swapped (model.features.mirror's joints)."""
        a, b = int(MIRROR[self.joint_a]), int(MIRROR[self.joint_b])
        if self.person_a == self.person_b and a > b:
            a, b = b, a
        return replace(
            self, joint_a=a, joint_b=b, offset=mirrored_point(self.offset), body_point=mirrored_point(self.body_point)
        )


def mirrored_point(point: tuple[float, float, float]) -> tuple[float, float, float]:
    """A point in a body frame (left, up, forward) with left and right swapped."""
    x, y, z = point
    return (-x, y, z) if x else point


def _longest_run(flags: np.ndarray) -> tuple[int, int]:
    """(first, end) of the longest run of True in a 1-d bool array, end exclusive; (0, 0) without any."""
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    if len(edges) == 0:
        return 0, 0
    starts, ends = edges[::2], edges[1::2]
    longest = int(np.argmax(ends - starts))
    return int(starts[longest]), int(ends[longest])


def torso_contact(toucher: np.ndarray, hand: int, partner: np.ndarray, pelvis: np.ndarray):
    """A hand's contact at a distance with a partner's torso, persons' joints (T, 22, 3): the TORSO joint
    it stays within TORSO_CONTACT_DISTANCE of longest (then nearest), if for CONTACT_FRAMES frames, as
    (torso joint, first, end, median distance, median pelvis distance, median offset of the hand in the
    partner's body frame); None without one."""
    distance = np.linalg.norm(toucher[:, hand, None] - partner[:, TORSO], axis=-1)  # (T, torso joints)
    runs = [_longest_run(distance[:, i] < TORSO_CONTACT_DISTANCE) for i in range(len(TORSO))]
    best = max(
        range(len(TORSO)),
        key=lambda i: (runs[i][1] - runs[i][0], -np.median(distance[slice(*runs[i]), i]) if runs[i][1] else 0),
    )
    first, end = runs[best]
    if end - first < CONTACT_FRAMES:
        return None
    span, joint = slice(first, end), TORSO[best]
    return (
        joint,
        first,
        end,
        float(np.median(distance[span, best])),
        float(np.median(pelvis[span])),
        median_place(partner[span], toucher[span, hand], joint),
    )


def median_place(joints: np.ndarray, points: np.ndarray, anchor: int) -> tuple[float, float, float]:
    """The median place of `points` (T, 3) relative to joint `anchor` of a person in their body frame
    (body_axes), over their joints (T, 22, 3)."""
    local = np.einsum("tij,tj->ti", body_axes(joints), points - joints[:, anchor])
    return tuple(float(v) for v in np.median(local, axis=0))


def measure_contacts(joints: list[np.ndarray]) -> list[Contact]:
    """The contacts of one clip, persons' joints (T, 22, 3) each in one frame: per pair of joints, its
    longest stretch within CONTACT_DISTANCE if it lasts CONTACT_FRAMES frames (between two persons, with a
    hand's body_point over it); and for two persons whose joints meet nowhere, each hand's torso_contact
    with the other, kept as the later person's hand on the earlier person's torso (the module's docstring
    says why)."""
    frames = len(joints[0])
    contacts = []
    for a in range(len(joints)):
        for b in range(a, len(joints)):
            distance = np.linalg.norm(joints[a][:, :, None] - joints[b][:, None], axis=-1)  # (T, 22, 22)
            close = distance < CONTACT_DISTANCE
            if a == b:
                close &= SELF_PAIRS
            pelvis = np.linalg.norm(joints[a][:, 0, [0, 2]] - joints[b][:, 0, [0, 2]], axis=-1)
            for joint_a, joint_b in zip(*np.nonzero(close.sum(axis=0) >= CONTACT_FRAMES)):
                first, end = _longest_run(close[:, joint_a, joint_b])
                if end - first < CONTACT_FRAMES:
                    continue
                held_out = a != b and joint_a in HANDS  # a hand the partner has to find
                span = joints[a][first:end]
                contacts.append(
                    Contact(
                        a,
                        int(joint_a),
                        b,
                        int(joint_b),
                        first / frames,
                        end / frames,
                        float(np.median(distance[first:end, joint_a, joint_b])),
                        float(np.median(pelvis[first:end])),
                        body_point=median_place(span, span[:, joint_a], JOINT_INDEX["pelvis"])
                        if held_out
                        else NO_OFFSET,
                    )
                )
            if a == b or any((c.person_a, c.person_b) == (a, b) for c in contacts):
                continue  # bodies whose joints meet (a hug) are held by those contacts
            at_distance: dict[tuple, Contact] = {}
            for toucher, partner in ((a, b), (b, a)):
                for hand in HANDS:
                    found = torso_contact(joints[toucher], hand, joints[partner], pelvis)
                    if found is not None:
                        joint, first, end, joint_distance, pelvis_distance, offset = found
                        contact = Contact(
                            a,
                            joint,
                            b,
                            hand,
                            first / frames,
                            end / frames,
                            joint_distance,
                            pelvis_distance,
                            offset=offset,
                        )
                        kept = at_distance.get(contact.key)
                        if kept is None or kept.end - kept.start < contact.end - contact.start:
                            at_distance[contact.key] = contact  # both persons' hands: the longer one
            contacts += at_distance.values()
    return contacts


def consensus(clips: list[list[Contact]], min_support: float = MIN_SUPPORT) -> list[Contact]:
    """The contacts at least `min_support` of the clips show, each with the median of its timing and
    distances over those clips and its support; ordered by joint pair."""
    if not clips:
        return []
    found: dict[tuple, list[Contact]] = {}
    for contacts in clips:
        for contact in {c.key: c for c in contacts}.values():
            found.setdefault(contact.key, []).append(contact)
    agreed = []
    for key, contacts in sorted(found.items()):
        support = len(contacts) / len(clips)
        if support >= min_support:
            columns = np.array(
                [(c.start, c.end, c.joint_distance, c.pelvis_distance, *c.offset, *c.body_point) for c in contacts]
            )
            start, end, joint_distance, pelvis_distance, *points = (float(v) for v in np.median(columns, axis=0))
            agreed.append(
                Contact(
                    *key, start, end, joint_distance, pelvis_distance, support, tuple(points[:3]), tuple(points[3:])
                )
            )
    return agreed


def save_contacts(path, per_text: list[tuple[Contact, ...]]) -> None:
    """The contacts of a text bank's texts as the bundle's contacts file (model.bank_tables), a row a
    contact (TABLE_COLUMNS)."""
    rows = [
        (i, c.person_a, c.joint_a, c.person_b, c.joint_b, c.start, c.end, c.joint_distance, c.pelvis_distance)
        + (c.support, *c.offset, *c.body_point)
        for i, contacts in enumerate(per_text)
        for c in contacts
    ]
    save_table(path, "contacts", rows, TABLE_COLUMNS, len(per_text))


def load_contacts(path, texts: int) -> list[tuple[Contact, ...]]:
    """save_contacts read back for a bank of `texts` texts; refuses a file written for another bank."""
    remedy = ": measure them again with `freemotion text-bank --contacts-only`"
    per_text: list[list[Contact]] = [[] for _ in range(texts)]
    for row in load_table(path, "contacts", TABLE_COLUMNS, texts, remedy):
        text, person_a, joint_a, person_b, joint_b = (int(v) for v in row[:5])
        start, end, joint_distance, pelvis_distance, support, *points = (float(v) for v in row[5:])
        per_text[text].append(
            Contact(
                person_a,
                joint_a,
                person_b,
                joint_b,
                start,
                end,
                joint_distance,
                pelvis_distance,
                support,
                tuple(points[:3]),
                tuple(points[3:]),
            )
        )
    return [tuple(contacts) for contacts in per_text]


# Per text of a corpus split: each of its clips' contacts, turns (model/turns.py) and pelvis heights
# (model/heights.py).
CorpusMeasures = tuple[dict[str, list[list[Contact]]], dict[str, list[list[Turn]]], dict[str, list[list[Height]]]]


def corpus_measures(root, split: str = "train") -> CorpusMeasures:
    """Per text of the split's clips (scene and person texts), the measured contacts, turns and heights of each clip
    that has it, in one pass over the clips; a text's mirror (model.features.mirror_text, where it differs)
    gets the mirrored ones, as training reads the mirrored clip with the mirrored text."""
    measures: CorpusMeasures = ({}, {}, {})
    for record in iter_interhuman(Path(root), split):
        joints = [features_to_joints(f.astype(np.float64)) for f in record.features]
        clip = (measure_contacts(joints), measure_turns(joints), measure_heights(joints))
        for text in set(record.scene_texts).union(*record.person_texts):
            for by_text, measured in zip(measures, clip):
                by_text.setdefault(text, []).append(measured)
                if mirror_text(text) != text:
                    by_text.setdefault(mirror_text(text), []).append([m.mirrored() for m in measured])
    return measures


# ---------------------------------------------------------------- planning a request's contacts
DISTANCE_TOLERANCE = 0.1  # metres either side of the corpus's pelvis distance that a planned contact keeps
# Metres from its body_point within which the earlier person's hand is left as the model made it: the
# place only brings a hand that is elsewhere (by the hip, for a high five) to where the partner reaches it.
HELD_RADIUS = 0.1
TARGET_SPACING = 0.25  # seconds between the contact targets of one stretch


@dataclass(frozen=True)
class PlannedContact:
    """Joint `joint_b` of person `person_b` meets joint `joint_a` of person `person_a` (person_a <=
    person_b), moved by `offset` in person_a's body frame (contact_point; zero where the joints meet), at
    each of `frames`, their pelvises `low` to `high` apart horizontally meanwhile (persons apart; within
    one person no band). Where `body_point` is not zero, joint_a is held there meanwhile, relative to
    person_a's pelvis in their own body frame (Contact.body_point)."""

    person_a: int
    joint_a: int
    person_b: int
    joint_b: int
    frames: tuple[int, ...]
    pelvis_distance: float  # the corpus's, the middle of the band
    low: float
    high: float
    offset: tuple[float, float, float] = NO_OFFSET
    body_point: tuple[float, float, float] = NO_OFFSET

    def moved(self, frames: int) -> PlannedContact:
        """The same contact `frames` later (a segment's, placed in its timeline)."""
        return replace(self, frames=tuple(f + frames for f in self.frames))


def plan_contacts(
    texts_contacts: list[tuple[Contact, ...]], persons: int, frames: int, fps: int
) -> list[PlannedContact]:
    """The contacts of a request whose text grounds in bank texts with `texts_contacts`: their consensus
    (MIN_SUPPORT of the texts), those among the request's persons, each joint in one contact at most (the
    best supported, then the longest), as targets every TARGET_SPACING over its stretch of the clip."""
    agreed = [c for c in consensus([list(t) for t in texts_contacts]) if c.person_b < persons]
    agreed.sort(key=lambda c: (-c.support, c.start - c.end))
    used, planned = set(), []
    for c in agreed:
        ends = {(c.person_a, c.joint_a), (c.person_b, c.joint_b)}
        if ends & used:
            continue
        used |= ends
        first = min(int(c.start * frames), frames - 1)
        last = min(max(first, int(np.ceil(c.end * frames)) - 1), frames - 1)
        picked = spaced_frames(first, last, TARGET_SPACING, fps)
        low, high = (
            (0.0, np.inf)
            if c.person_a == c.person_b
            else (max(0.0, c.pelvis_distance - DISTANCE_TOLERANCE), c.pelvis_distance + DISTANCE_TOLERANCE)
        )
        planned.append(
            PlannedContact(
                c.person_a,
                c.joint_a,
                c.person_b,
                c.joint_b,
                tuple(picked),
                c.pelvis_distance,
                low,
                high,
                c.offset,
                c.body_point,
            )
        )
    return sorted(planned, key=lambda p: (p.person_a, p.person_b, p.frames[0], p.joint_a, p.joint_b))


def contact_outcome(contact: PlannedContact, joints: list[np.ndarray]) -> dict:
    """A planned contact as the response lists it, measured on the persons' final joints (T, 22, 3):
    at the contact's frame where joint_b comes closest to its planned point (contact_point), that distance
    (`error`) and the persons' horizontal pelvis distance, beside the planned one (null within one person)."""
    a, b = joints[contact.person_a], joints[contact.person_b]
    gaps = [
        float(np.linalg.norm(b[f, contact.joint_b] - contact_point(a[f], contact.joint_a, contact.offset)))
        for f in contact.frames
    ]
    closest = contact.frames[int(np.argmin(gaps))]
    within = contact.person_a == contact.person_b
    return {
        "person": contact.person_b,
        "joint": JOINT_NAMES[contact.joint_b],
        "contact": {"person": contact.person_a, "joint": JOINT_NAMES[contact.joint_a]},
        "frames": [contact.frames[0], contact.frames[-1]],
        "frame": closest,
        "error": round(min(gaps), 5),
        "pelvis_distance": round(float(np.linalg.norm(b[closest, 0, [0, 2]] - a[closest, 0, [0, 2]])), 5),
        "planned_pelvis_distance": None if within else round(contact.pelvis_distance, 5),
    }
