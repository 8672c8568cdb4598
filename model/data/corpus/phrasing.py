"""Text for the procedural corpus: subjects, modifier words and single-person descriptions (pure Python).

Reusable by the interaction and group generators:
    subject = pick_subject(rng, scale)        # Subject("a man", "his", "him", "himself"); children when small
    times(3) -> "three times"; counted(2, "punch") -> "two punches"; hand_words("left", subject)
    predicate(facts, subject, rng) -> "waves his left hand twice"   (third person singular, no subject)
    describe(facts, subject, rng) -> "A man waves his left hand twice."
    sentence(subject, predicate) -> the subject and predicate as a capitalised sentence
    single_texts(facts, rng, scale) -> (scene_text, individual_text): two different phrasings
facts: the dicts built by model/data/corpus/actions.py ({"action": "wave", "hand": "left", "reps": 2, ...};
{"action": "sequence", "steps": [facts, facts]}). Every phrasing is true of its facts: sides say "left" /
"right", turns say "clockwise" / "counterclockwise" only (the mirror augmentation swaps exactly these
words), repetitions are counted exactly.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Subject:
    noun: str  # "a man"
    possessive: str  # "his"
    objective: str  # "him"
    reflexive: str  # "himself"

    def definite(self) -> str:
        """The noun for a second mention: "a man" -> "the man", "someone" -> "the person"."""
        for article in ("a ", "an "):
            if self.noun.startswith(article):
                return "the " + self.noun[len(article):]
        return self.noun if self.noun.startswith("the ") else "the person"


_THEY = ("their", "them", "themselves")
_HE = ("his", "him", "himself")
_SHE = ("her", "her", "herself")
ADULTS = tuple(Subject(noun, *pronouns) for noun, pronouns in (
    ("a person", _THEY), ("someone", _THEY), ("a man", _HE), ("a woman", _SHE), ("the person", _THEY),
    ("the man", _HE), ("the woman", _SHE), ("a guy", _HE), ("a lady", _SHE), ("an individual", _THEY),
    ("somebody", _THEY), ("a human", _THEY),
))
CHILDREN = tuple(Subject(noun, *pronouns) for noun, pronouns in (
    ("a child", _THEY), ("a kid", _THEY), ("a boy", _HE), ("a girl", _SHE), ("a young person", _THEY),
))
NUMBERS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine", "ten")


def pick_subject(rng, scale: float = 1.0) -> Subject:
    """A random subject; the smallest bodies are sometimes called children."""
    pool = CHILDREN if scale < 0.94 and rng.random() < 0.5 else ADULTS
    return pool[int(rng.integers(len(pool)))]


def times(n: int) -> str:
    return {1: "once", 2: "twice"}.get(n, f"{NUMBERS[n] if n < len(NUMBERS) else n} times")


def plural(noun: str) -> str:
    if noun.endswith("foot"):
        return noun[:-4] + "feet"
    return noun + ("es" if noun.endswith(("ch", "sh", "s", "x")) else "s")


def counted(n: int, noun: str) -> str:
    """counted(1, "punch") -> "one punch", counted(3, "punch") -> "three punches"."""
    word = NUMBERS[n] if n < len(NUMBERS) else str(n)
    return f"{word} {noun if n == 1 else plural(noun)}"


def hand_words(hand: str, subject: Subject, limb: str = "hand") -> str:
    """ "his left hand", "her right foot", "both hands"."""
    return f"both {plural(limb)}" if hand == "both" else f"{subject.possessive} {hand} {limb}"


def sentence(subject: Subject | str, predicate: str) -> str:
    noun = subject.noun if isinstance(subject, Subject) else subject
    text = " ".join(f"{noun} {predicate}".split())
    return text[0].upper() + text[1:] + "."


def choose(rng, options):
    return options[int(rng.integers(len(options)))]


# ---------------------------------------------------------------- predicates per action
PACE_WORDS = {
    "slow": ("slowly", "at a slow pace", "unhurriedly"),
    "normal": ("", "", "at a normal pace", "steadily"),
    "fast": ("quickly", "briskly", "fast", "at a fast pace"),
}
SPIN_WORDS = {"left": ("to the left", "counterclockwise"), "right": ("to the right", "clockwise")}


def _walk(f, subj, rng):
    pace = choose(rng, PACE_WORDS[f.get("pace", "normal")])
    if "circle" in f:
        way = f["circle"]
        return choose(rng, (
            f"walks in a circle {way} {pace}",
            f"walks {way} in a circle {pace}",
            f"walks around in a {way} circle",
            f"circles {way} on foot {pace}",
            f"walks in a {way} loop {pace}",
            f"walks a circle, going {way}",
        ))
    if "turn" in f:
        side = f["turn"]
        return choose(rng, (
            f"walks forward and turns {side}",
            f"walks {pace} while turning to the {side}",
            f"walks, curving to the {side}",
            f"turns {side} while walking {pace}",
            f"walks and veers to the {side}",
            f"makes a {side} turn while walking",
            f"walks ahead, bending {pace} to the {side}",
        ))
    direction = f["direction"]
    if direction == "forward":
        extra = {"slow": ["strolls forward", "walks forward at a leisurely pace"],
                 "fast": ["walks briskly forward", "walks forward in a hurry"]}
        return choose(rng, [
            f"walks forward {pace}",
            f"walks straight ahead {pace}",
            f"is walking forward {pace}",
            f"walks ahead {pace}",
            f"moves forward at a walk {pace}",
            f"takes a few steps forward {pace}",
        ] + extra.get(f["pace"], ["walks forward"]))
    if direction == "backward":
        return choose(rng, (
            f"walks backward {pace}",
            f"walks backwards {pace}",
            f"steps backward {pace}",
            f"backs up, walking backward {pace}",
            "moves backward with small steps",
            f"walks in reverse {pace}",
            f"takes a few steps backward {pace}",
        ))
    return choose(rng, (
        f"walks sideways to the {direction} {pace}",
        f"sidesteps to the {direction}",
        f"steps sideways to the {direction} {pace}",
        f"moves to the {direction} with side steps",
        f"shuffles sideways to the {direction}",
        f"walks to the {direction} sideways {pace}",
    ))


def _jog(f, subj, rng):
    return choose(rng, (
        "jogs forward",
        "is jogging forward",
        "jogs straight ahead",
        "jogs ahead at an easy pace",
        "goes for a jog",
        "runs forward at a jog",
        "jogs along",
    ))


def _run(f, subj, rng):
    options = [
        "runs forward",
        "is running forward",
        "runs straight ahead",
        "runs ahead",
        "breaks into a run forward",
        "runs forward quickly" if f["speed"] > 3.3 else "runs forward steadily",
    ]
    if f["speed"] > 3.5:
        options += ["sprints forward", "dashes ahead"]
    return choose(rng, options)


def _jump(f, subj, rng):
    n = f["reps"]
    if f["direction"] == "forward":
        return choose(rng, (
            f"jumps forward {times(n)}",
            f"leaps forward {times(n)}",
            f"does {counted(n, 'forward jump')}",
            f"jumps ahead {times(n)} with both feet",
            f"makes {counted(n, 'jump')} forward",
            f"jumps forward with both feet {times(n)}",
        ))
    return choose(rng, (
        f"jumps in place {times(n)}",
        f"jumps up {times(n)}",
        f"does {counted(n, 'jump')} in place",
        f"jumps on the spot {times(n)}",
        f"leaps straight up {times(n)}",
        f"jumps up and down {times(n)}" if n > 1 else "jumps straight up once",
    ))


def _squat(f, subj, rng):
    n, pos = f["reps"], subj.possessive
    return choose(rng, (
        f"squats {times(n)}",
        f"does {counted(n, 'squat')}",
        f"squats down and stands back up {times(n)}",
        f"performs {counted(n, 'squat')}",
        f"bends {pos} knees into a squat {times(n)}",
        f"does {counted(n, 'squat')} with {pos} arms stretched forward",
    ))


def _crouch(f, subj, rng):
    if f["stand_up"]:
        return choose(rng, (
            "crouches down and then stands back up",
            "crouches low, then rises again",
            "gets down into a crouch and gets back up",
            "ducks down into a crouch before standing up",
            "crouches for a moment, then stands up",
        ))
    return choose(rng, (
        "crouches down",
        "crouches low and stays there",
        "gets down into a crouch",
        f"lowers {subj.reflexive} into a crouch",
        "ducks down and stays crouched",
    ))


def _wave(f, subj, rng):
    n, hands = f["reps"], hand_words(f["hand"], subj)
    if f["hand"] == "both":
        return choose(rng, (
            f"waves {hands} {times(n)}",
            f"waves with {hands}",
            "raises both hands and waves",
            f"waves hello with {hands}",
            f"waves both arms {times(n)}",
            f"lifts {hands} and waves them",
        ))
    return choose(rng, (
        f"waves {hands} {times(n)}",
        f"waves with {hands}",
        f"raises {hands} and waves",
        f"waves hello with {hands}",
        f"gives a wave with {hands}",
        f"lifts {hands} and waves it {times(n)}",
    ))


def _clap(f, subj, rng):
    n, pos = f["reps"], subj.possessive
    return choose(rng, (
        f"claps {times(n)}",
        f"claps {pos} hands {times(n)}",
        f"gives {counted(n, 'clap')}",
        f"applauds, clapping {times(n)}",
        f"brings {pos} hands together {times(n)}",
        f"claps {pos} hands together {times(n)}",
    ))


def _punch(f, subj, rng):
    hand, n = f["hand"], f["reps"]
    if hand == "both":
        return choose(rng, (
            "punches with both hands, alternating",
            f"throws {counted(n, 'punch')}, alternating left and right",
            f"punches {times(n)}, switching hands",
            f"throws {counted(n, 'punch')} with both fists",
            f"boxes, punching with both fists {times(n)}",
        ))
    return choose(rng, (
        f"punches with {hand_words(hand, subj)} {times(n)}",
        f"throws {counted(n, hand + ' punch')}",
        f"punches forward with {hand_words(hand, subj, 'fist')} {times(n)}",
        f"jabs with {hand_words(hand, subj)} {times(n)}",
        f"throws {counted(n, 'punch')} with {hand_words(hand, subj, 'arm')}",
    ))


def _kick(f, subj, rng):
    foot, n = f["foot"], f["reps"]
    leg = hand_words(foot, subj, "leg")
    return choose(rng, (
        f"kicks with {hand_words(foot, subj, 'foot')} {times(n)}",
        f"kicks {leg} forward {times(n)}",
        f"does {counted(n, 'front kick')} with {leg}",
        f"kicks forward with the {foot} foot {times(n)}",
        f"throws {counted(n, 'kick')} with {leg}",
    ))


def _raise_hands(f, subj, rng):
    hand, pos = f["hand"], subj.possessive
    if hand == "both":
        return choose(rng, (
            "raises both hands",
            f"lifts both arms above {pos} head",
            "puts both hands up in the air",
            f"raises {pos} arms up high",
            "throws both hands up",
        ))
    hands, arm = hand_words(hand, subj), hand_words(hand, subj, "arm")
    return choose(rng, (
        f"raises {hands}",
        f"lifts {arm} up",
        f"puts {hands} up in the air",
        f"raises {arm} above {pos} head",
        f"holds {hands} up high",
    ))


def _bow(f, subj, rng):
    if f["angle"] < 0.55:
        return choose(rng, (
            "bows slightly",
            "gives a small bow",
            "bends forward slightly in a bow",
            "makes a slight bow",
            f"bows {subj.possessive} head and shoulders a little",
        ))
    if f["angle"] > 0.85:
        return choose(rng, ("bows deeply", "takes a deep bow", "bends forward in a deep bow", "bows low",
                             "makes a deep bow"))
    return choose(rng, ("bows", "takes a bow", "bows forward", "bends forward to bow", "bows politely"))


def _turn(f, subj, rng):
    side = f["direction"]
    return choose(rng, (
        f"turns around to the {side}",
        "turns around",
        f"turns to face the other way, turning {side}",
        f"turns {side} all the way around",
        f"does an about-face to the {side}",
        f"turns 180 degrees to the {side}",
        f"turns back around to the {side}",
    ))


def _spin(f, subj, rng):
    n = f["turns"]
    way, clock = SPIN_WORDS[f["direction"]]
    return choose(rng, (
        f"spins around {times(n)} {way}",
        f"spins {clock} {times(n)}",
        f"turns {counted(n, 'full circle')} {way}",
        f"does {counted(n, 'spin')} {way}",
        f"spins around {clock}, {times(n)}",
        f"twirls around {way} {times(n)}",
    ))


def _stretch(f, subj, rng):
    pos = subj.possessive
    if f["style"] == "side":
        first = f["first"]
        other = "right" if first == "left" else "left"
        return choose(rng, (
            f"stretches to the {first} and then to the {other}",
            f"does a side stretch, leaning {first} then {other}",
            f"stretches {pos} arms up and bends to the {first} and the {other}",
            f"leans to the {first} and the {other} to stretch",
            f"raises {pos} arms and stretches sideways, first to the {first}",
        ))
    if f["style"] == "arms_out":
        return choose(rng, (
            f"stretches {pos} arms out to the sides",
            f"spreads {pos} arms wide and stretches",
            f"stretches with {pos} arms held out",
            f"opens {pos} arms wide in a stretch",
            "extends both arms out sideways",
        ))
    return choose(rng, (
        f"stretches {pos} arms above {pos} head",
        "reaches up high and stretches",
        "stretches, raising both arms overhead",
        "does an overhead stretch",
        f"lifts {pos} arms up to stretch",
    ))


def _stand(f, subj, rng):
    if f["look_around"]:
        return choose(rng, (
            "stands and looks around",
            "stands still, looking around",
            "stands in place and glances around",
            "looks around while standing",
            "stands there looking left and right",
        ))
    return choose(rng, ("stands still", "stands in place", "is standing idle", "stands quietly",
                         "waits, standing still", "stays standing in one spot"))


PREDICATES = {"walk": _walk, "jog": _jog, "run": _run, "jump": _jump, "squat": _squat, "crouch": _crouch,
              "wave": _wave, "clap": _clap, "punch": _punch, "kick": _kick, "raise_hands": _raise_hands,
              "bow": _bow, "turn": _turn, "spin": _spin, "stretch": _stretch, "stand": _stand}


def predicate(facts: dict, subject: Subject, rng) -> str:
    """What the person does, as a third person singular verb phrase."""
    if facts["action"] == "sequence":
        first, second = (predicate(step, subject, rng) for step in facts["steps"])
        return choose(rng, (f"{first}, then {second}", f"{first} and then {second}",
                             f"first {first}, then {second}", f"{first}, and after that {second}"))
    return " ".join(PREDICATES[facts["action"]](facts, subject, rng).split())


def describe(facts: dict, subject: Subject, rng) -> str:
    if facts["action"] == "sequence" and rng.random() < 0.25:
        first, second = (predicate(step, subject, rng) for step in facts["steps"])
        return f"{sentence(subject, first)[:-1]}; after that, {subject.definite()} {second}."
    return sentence(subject, predicate(facts, subject, rng))


def single_texts(facts: dict, rng, scale: float = 1.0) -> tuple[str, str]:
    """Two different descriptions of one person's clip: (scene text, individual text)."""
    scene = describe(facts, pick_subject(rng, scale), rng)
    for _ in range(20):
        individual = describe(facts, pick_subject(rng, scale), rng)
        if individual != scene:
            break
    return scene, individual
