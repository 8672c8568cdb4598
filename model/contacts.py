"""Contacts measured in motion: which joints of which persons touch, when, and how far apart the persons
stand meanwhile (numpy only: the text-bank command measures the corpus, the service plans from the table).

A contact is a pair of joints within CONTACT_DISTANCE of each other for at least CONTACT_FRAMES frames
in a row: between two persons (a handshake's wrists, a hugging wrist on the partner's back), or within
one person for joints that the rest pose holds far apart (a clap's wrists; never the neighbours of a
chain, which are always close). Its timing is a fraction of the clip, so that it carries over to a
request of another length, and the persons' horizontal pelvis distance during it is kept: reaching
for a contact must not pull two bodies into each other.

Each text of the text bank gets the consensus of the contacts of the corpus clips it stands for
(`consensus`): those found in at least MIN_SUPPORT of the clips, with the median timing and distances.
A mirrored text gets the mirrored contacts (left and right joints swapped).
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from model.features import features_to_joints, mirror_text
from model.loaders.interhuman import iter_interhuman
from model.skeleton import JOINT_NAMES, MIRROR, NUM_JOINTS, STANDARD_OFFSETS, forward_kinematics

CONTACT_DISTANCE = 0.1  # metres between joint centres: a hand on a back sits this far from the spine joint
CONTACT_FRAMES = 3  # consecutive frames: a joint passing by another is not a contact
MIN_SUPPORT = 0.5  # the share of a text's clips that must show a contact for the text to have it
# Within one person, only joints at least this far apart in the rest pose can touch (the hands, a hand
# and the head or a knee): a chain's neighbours are always within CONTACT_DISTANCE of each other.
SELF_CONTACT_REST_DISTANCE = 0.3
TABLE_COLUMNS = ("text", "person_a", "joint_a", "person_b", "joint_b", "start", "end", "joint_distance",
                 "pelvis_distance", "support")


def _rest_distances() -> np.ndarray:
    rest = forward_kinematics(np.broadcast_to(np.eye(3), (NUM_JOINTS, 3, 3)), np.zeros(3), STANDARD_OFFSETS)[0]
    return np.linalg.norm(rest[:, None] - rest[None], axis=-1)


SELF_PAIRS = np.triu(_rest_distances() >= SELF_CONTACT_REST_DISTANCE, 1)  # (22, 22) joint pairs that may touch


@dataclass(frozen=True)
class Contact:
    """Joint `joint_a` of person `person_a` touches joint `joint_b` of person `person_b` (person_a <=
    person_b; equal: within one person) from `start` to `end`, fractions of the clip; the joints are
    `joint_distance` apart then (metres, median), and the pelvises `pelvis_distance` horizontally (0
    within one person). `support`: the share of clips that show it (1 for one clip)."""

    person_a: int
    joint_a: int
    person_b: int
    joint_b: int
    start: float
    end: float
    joint_distance: float
    pelvis_distance: float
    support: float = 1.0

    @property
    def key(self) -> tuple[int, int, int, int]:
        return self.person_a, self.joint_a, self.person_b, self.joint_b

    def mirrored(self) -> Contact:
        """The same contact with left and right swapped (model.features.mirror's joints)."""
        a, b = int(MIRROR[self.joint_a]), int(MIRROR[self.joint_b])
        if self.person_a == self.person_b and a > b:
            a, b = b, a
        return replace(self, joint_a=a, joint_b=b)


def _longest_run(flags: np.ndarray) -> tuple[int, int]:
    """(first, end) of the longest run of True in a 1-d bool array, end exclusive; (0, 0) without any."""
    padded = np.concatenate([[False], flags, [False]])
    edges = np.flatnonzero(padded[1:] != padded[:-1])
    if len(edges) == 0:
        return 0, 0
    starts, ends = edges[::2], edges[1::2]
    longest = int(np.argmax(ends - starts))
    return int(starts[longest]), int(ends[longest])


def measure_contacts(joints: list[np.ndarray]) -> list[Contact]:
    """The contacts of one clip, persons' joints (T, 22, 3) each in one frame: per pair of joints, its
    longest stretch within CONTACT_DISTANCE if it lasts CONTACT_FRAMES frames."""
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
                contacts.append(Contact(a, int(joint_a), b, int(joint_b), first / frames, end / frames,
                                        float(np.median(distance[first:end, joint_a, joint_b])),
                                        float(np.median(pelvis[first:end]))))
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
            columns = np.array([(c.start, c.end, c.joint_distance, c.pelvis_distance) for c in contacts])
            start, end, joint_distance, pelvis_distance = np.median(columns, axis=0)
            agreed.append(Contact(*key, float(start), float(end), float(joint_distance), float(pelvis_distance),
                                  support))
    return agreed


def contact_table(per_text: list[list[Contact]]) -> np.ndarray:
    """(rows, TABLE_COLUMNS) float32: every text's contacts, the text's index in the first column."""
    rows = [(i, c.person_a, c.joint_a, c.person_b, c.joint_b, c.start, c.end, c.joint_distance, c.pelvis_distance,
             c.support) for i, contacts in enumerate(per_text) for c in contacts]
    return np.array(rows, dtype=np.float32).reshape(-1, len(TABLE_COLUMNS))


def table_contacts(table: np.ndarray, texts: int) -> list[tuple[Contact, ...]]:
    """contact_table read back: per text, its contacts."""
    per_text: list[list[Contact]] = [[] for _ in range(texts)]
    for row in np.asarray(table, dtype=np.float64):
        text, person_a, joint_a, person_b, joint_b = (int(v) for v in row[:5])
        per_text[text].append(Contact(person_a, joint_a, person_b, joint_b, *(float(v) for v in row[5:])))
    return [tuple(contacts) for contacts in per_text]


def corpus_contacts(root, split: str = "train") -> dict[str, list[list[Contact]]]:
    """Per text of the split's clips (scene and person texts), the measured contacts of each clip that
    has it; a text's mirror (model.features.mirror_text, where it differs) gets the mirrored contacts, as
    training reads the mirrored clip with the mirrored text."""
    by_text: dict[str, list[list[Contact]]] = {}
    for record in iter_interhuman(Path(root), split):
        contacts = measure_contacts([features_to_joints(f.astype(np.float64)) for f in record.features])
        texts = set(record.scene_texts).union(*record.person_texts)
        for text in texts:
            by_text.setdefault(text, []).append(contacts)
            if mirror_text(text) != text:
                by_text.setdefault(mirror_text(text), []).append([c.mirrored() for c in contacts])
    return by_text


# ---------------------------------------------------------------- planning a request's contacts
DISTANCE_TOLERANCE = 0.1  # metres either side of the corpus's pelvis distance that a planned contact keeps
TARGET_SPACING = 0.25  # seconds between the contact targets of one stretch


@dataclass(frozen=True)
class PlannedContact:
    """Joint `joint_b` of person `person_b` meets joint `joint_a` of person `person_a` (person_a <=
    person_b) at each of `frames`, their pelvises `low` to `high` apart horizontally meanwhile (persons
    apart; within one person no band)."""

    person_a: int
    joint_a: int
    person_b: int
    joint_b: int
    frames: tuple[int, ...]
    pelvis_distance: float  # the corpus's, the middle of the band
    low: float
    high: float


def plan_contacts(texts_contacts: list[tuple[Contact, ...]], persons: int, frames: int,
                  fps: int) -> list[PlannedContact]:
    """The contacts of a request whose text grounds in bank texts with `texts_contacts`: their consensus
    (MIN_SUPPORT of the texts), those among the request's persons, each joint in one contact at most (the
    best supported, then the longest), as targets every TARGET_SPACING over its stretch of the clip."""
    agreed = [c for c in consensus([list(t) for t in texts_contacts]) if c.person_b < persons]
    agreed.sort(key=lambda c: (-c.support, c.start - c.end))
    used, planned = set(), []
    spacing = max(1, round(TARGET_SPACING * fps))
    for c in agreed:
        ends = {(c.person_a, c.joint_a), (c.person_b, c.joint_b)}
        if ends & used:
            continue
        used |= ends
        first = min(int(c.start * frames), frames - 1)
        last = min(max(first, int(np.ceil(c.end * frames)) - 1), frames - 1)
        picked = sorted({*range(first, last + 1, spacing), last})
        low, high = (0.0, np.inf) if c.person_a == c.person_b else \
            (max(0.0, c.pelvis_distance - DISTANCE_TOLERANCE), c.pelvis_distance + DISTANCE_TOLERANCE)
        planned.append(PlannedContact(c.person_a, c.joint_a, c.person_b, c.joint_b, tuple(picked),
                                      c.pelvis_distance, low, high))
    return sorted(planned, key=lambda p: (p.person_a, p.person_b, p.frames[0], p.joint_a, p.joint_b))


def contact_outcome(contact: PlannedContact, joints: list[np.ndarray]) -> dict:
    """A planned contact as the response lists it, measured on the persons' final joints (T, 22, 3):
    at the contact's frame where its joints come closest, their distance (`error`) and the persons'
    horizontal pelvis distance, beside the planned one (null within one person)."""
    a, b = joints[contact.person_a], joints[contact.person_b]
    gaps = [float(np.linalg.norm(b[f, contact.joint_b] - a[f, contact.joint_a])) for f in contact.frames]
    closest = contact.frames[int(np.argmin(gaps))]
    within = contact.person_a == contact.person_b
    return {"person": contact.person_b, "joint": JOINT_NAMES[contact.joint_b],
            "contact": {"person": contact.person_a, "joint": JOINT_NAMES[contact.joint_a]},
            "frames": [contact.frames[0], contact.frames[-1]], "frame": closest, "error": round(min(gaps), 5),
            "pelvis_distance": round(float(np.linalg.norm(b[closest, 0, [0, 2]] - a[closest, 0, [0, 2]])), 5),
            "planned_pelvis_distance": None if within else round(contact.pelvis_distance, 5)}
