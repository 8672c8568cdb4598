"""Text for two-person and group scenes: one scene (interaction) description and one individual
description per person, as FreeMotion's annotation has, written from a generator's facts.

    describe(kind, facts, rng) -> (scene_text, [text of person 1, person 2, ...])

Per-person facts are lists in clip order (facts["roles"][k] is person k's role), so "the first person"
is person 1 and every individual text describes its own person. Every phrasing is true of the facts:
hands and sides say "left" / "right" as drawn (the mirror augmentation swaps exactly these words and
"clockwise" / "counterclockwise"), counts are exact, and who chases, follows or pushes whom is kept.
Reuses the single-person subjects and wording of model/data/corpus/phrasing.py.
"""
from __future__ import annotations

from model.data.corpus.phrasing import (
    NUMBERS,
    Subject,
    choose,
    counted,
    hand_words,
    pick_subject,
    predicate,
    sentence,
    times,
)


def _subjects(rng, count: int) -> list[Subject]:
    """A different subject for each person ("a man", "someone", ...)."""
    chosen: list[Subject] = []
    while len(chosen) < count:
        subject = pick_subject(rng)
        if subject.noun not in {s.noun for s in chosen}:
            chosen.append(subject)
    return chosen


def _pair(rng, subjects: list[Subject]) -> str:
    """A plural subject for two people; "a man and a woman" only when their own texts agree."""
    options = ["two people", "a pair of people", "two persons", "a couple of people", "two friends"]
    nouns = {s.noun.split()[-1] for s in subjects}
    if nouns == {"man", "woman"}:
        options.append("a man and a woman")
    return choose(rng, options)


def _group(rng, count: int) -> str:
    word = NUMBERS[count]
    return choose(rng, (f"{word} people", f"a group of {word} people", f"{word} friends", f"{word} persons",
                         f"a group of {word}"))


def _partner(rng, subject: Subject | None = None) -> str:
    """The other person, from one person's point of view (never the same words as its own subject)."""
    options = [p for p in ("someone", "another person", "the other person", "a partner", "the other one", "somebody")
               if subject is None or p != subject.noun]
    return choose(rng, options)


def _capital(text: str) -> str:
    text = " ".join(text.split())
    return text[0].upper() + text[1:] + ("" if text.endswith(".") else ".")


def _two(rng, roles: list[str], a_role: str, templates) -> str:
    """Fill a template that names the person with `a_role` as {a} and the other as {b} (once each): by
    clip order ("the first person" ... "the second one") or without order, the first mention as "one
    person" / "someone" and the second as "the other" / "another person"."""
    template = choose(rng, templates)
    a_first = template.index("{a}") < template.index("{b}")
    if rng.random() < 0.4:
        ordinal = ("first", "second") if roles[0] == a_role else ("second", "first")
        names = [f"the {ordinal[0]} person", f"the {ordinal[1]} one"]
        a_name, b_name = names if a_first else (f"the {ordinal[0]} one", f"the {ordinal[1]} person")
    else:
        lead, other = choose(rng, (("one person", "the other"), ("one of them", "the other one"),
                                    ("someone", "another person"), ("a person", "another person")))
        a_name, b_name = (lead, other) if a_first else (other, lead)
    return template.format(a=a_name, b=b_name)


def _approach_words(rng, walks: bool) -> str:
    """A lead-in for someone who walked up first, or nothing."""
    if not walks:
        return ""
    return choose(rng, ("walks forward and", "walks over and", "steps forward and", "comes closer and",
                         "walks up and"))


def _turn_words(rng, turn, stops: bool, plural: bool = True) -> str:
    """The end of a walking sentence: a turn and a stop, as the facts say."""
    turn_verb, stop_verb = ("turn", "stop") if plural else ("turns", "stops")
    if turn is None:
        return f" and then {stop_verb}" if stops else ""
    ending = choose(rng, (f" and {turn_verb} {turn}", f", turning to the {turn}", f", curving {turn}"))
    return ending + (f", then {stop_verb}" if stops else "")





# ---------------------------------------------------------------- two people
def _approach_each_other(facts, rng, subjects):
    scene = choose(rng, ("{p} walk toward each other", "{p} approach each other and stop face to face",
                          "{p} walk up to each other from opposite directions", "{p} walk towards one another and meet",
                          "{p} come toward each other and stop in front of each other"))
    texts = []
    for s in subjects:
        other = _partner(rng, s)
        texts.append(sentence(s, choose(rng, (
            f"walks toward {other} and stops in front of them", f"walks forward to meet {other}",
            f"approaches {other} coming from the opposite direction",
            f"walks up to {other} coming the other way and stops", f"walks forward and stops facing {other}"))))
    return scene.format(p=_pair(rng, subjects)), texts


def _walk_side_by_side(facts, rng, subjects):
    scene = choose(rng, (
        "{p} walk side by side", "{p} walk forward next to each other", "{p} walk together side by side",
        "{p} walk along next to one another", "{p} stroll side by side"))
    scene = scene.format(p=_pair(rng, subjects)) + _turn_words(rng, facts["turn"], facts["stops"])
    texts = []
    for s, side in zip(subjects, facts["partner_side"]):
        other, own_side = _partner(rng, s), "left" if side == "right" else "right"
        walk = choose(rng, (
            f"walks forward with {other} on {s.possessive} {side}",
            f"walks next to {other}, who is on {s.possessive} {side}",
            f"walks side by side with {other} to {s.possessive} {side}",
            f"walks alongside {other}, staying on the {own_side}", f"walks on the {own_side} of {other}"))
        texts.append(sentence(s, walk + _turn_words(rng, facts["turn"], facts["stops"], plural=False)))
    return scene, texts


def _follow(facts, rng, subjects):
    scene = _two(rng, facts["roles"], "leader", (
        "{a} walks ahead and {b} follows behind", "{b} follows {a}, walking behind",
        "{a} leads the way while {b} follows", "{b} walks behind {a}, following",
        "{a} walks forward and {b} follows"))
    scene += _turn_words(rng, facts["turn"], facts["stops"])
    texts = []
    for s, role in zip(subjects, facts["roles"]):
        other = _partner(rng, s)
        if role == "leader":
            text = choose(rng, (
                f"walks forward while {other} follows behind", f"leads the way, walking ahead of {other}",
                f"walks ahead of {other}, who follows", f"walks in front, followed by {other}",
                f"walks forward with {other} following"))
        else:
            text = choose(rng, (f"follows {other}, walking behind them", f"walks behind {other}, following them",
                                 "follows the person in front", f"walks after {other}, staying behind them",
                                 f"follows {other} a few steps behind"))
        texts.append(sentence(s, text + _turn_words(rng, facts["turn"], facts["stops"], plural=False)))
    return scene, texts


def _chase(facts, rng, subjects):
    scene = _two(rng, facts["roles"], "chaser", (
        "{a} chases {b}", "{a} runs after {b}", "{b} runs away and {a} gives chase", "{b} is chased by {a}",
        "{a} tries to catch {b}, who runs away"))
    curve = "" if facts["turn"] is None else f", curving {facts['turn']}"
    texts = []
    for s, role in zip(subjects, facts["roles"]):
        other = _partner(rng, s)
        if role == "chaser":
            text = choose(rng, (
                f"chases {other}, running after them", f"runs after {other}",
                f"sprints after {other} running ahead", f"chases {other}", f"runs to catch up with {other}"))
        else:
            text = choose(rng, (
                f"runs away from {other} chasing them", "runs ahead while being chased",
                f"flees, running from {other}", f"is chased by {other} and runs away",
                f"runs away as fast as {s.possessive} legs allow"))
        texts.append(sentence(s, text + curve))
    return scene + ("" if facts["turn"] is None else f", both curving to the {facts['turn']}"), texts


def _circle_each_other(facts, rng, subjects):
    way = facts["direction"]
    scene = choose(rng, ("{p} circle around each other {w}", "{p} face each other and move around in a circle {w}",
                          "{p} side-step around each other {w}", "{p} circle each other {w}, facing each other",
                          "{p} slowly circle one another {w}"))
    texts = []
    for s in subjects:
        other = _partner(rng, s)
        texts.append(sentence(s, choose(rng, (
            f"circles {way} around {other} while facing them", f"side-steps {way} in a circle, facing {other}",
            f"moves around {other} in a {way} circle", f"faces {other} and circles {way} around them",
            f"steps sideways around {other}, going {way}"))))
    return scene.format(p=_pair(rng, subjects), w=way), texts


def _shake_hands(facts, rng, subjects):
    hand = facts["hand"]
    lead = "walk up to each other and " if all(facts["walks"]) else "meet and " if any(facts["walks"]) else ""
    hands = f" with their {hand} hands" if hand != "right" or rng.random() < 0.5 else ""
    scene = choose(rng, (
        f"{{p}} {lead}shake hands{hands}", f"{{p}} {lead}shake {hand} hands",
        f"{{p}} {lead}greet each other with a handshake{hands}", f"{{p}} {lead}shake each other's hand{hands}",
        f"{{p}} {lead}exchange a handshake{hands}"))
    texts = []
    for s, walks in zip(subjects, facts["walks"]):
        own, other = hand_words(hand, s), _partner(rng, s)
        text = choose(rng, (f"shakes hands with {other} using {own}", f"shakes {other}'s hand with {own}",
                             f"reaches out {own} and shakes hands with {other}", f"shakes {other}'s {hand} hand",
                             f"greets {other} with a handshake, using {own}"))
        texts.append(sentence(s, f"{_approach_words(rng, walks)} {text}"))
    return scene.format(p=_pair(rng, subjects)), texts


def _high_five(facts, rng, subjects):
    hand = facts["hand"]
    hands = "both hands" if hand == "both" else f"their {hand} hands"
    lead = "walk up to each other and " if all(facts["walks"]) else ""
    scene = choose(rng, (
        f"{{p}} {lead}give each other a high five with {hands}", f"{{p}} {lead}high-five with {hands}",
        f"{{p}} {lead}raise {hands} and slap them together", f"{{p}} {lead}do a high five using {hands}",
        f"{{p}} {lead}slap {hands} together in a high five"))
    texts = []
    for s, walks in zip(subjects, facts["walks"]):
        own, other = hand_words(hand, s), _partner(rng, s)
        text = choose(rng, (f"gives {other} a high five with {own}", f"raises {own} and high-fives {other}",
                             f"high-fives {other} with {own}", f"slaps {own} against {other}'s in a high five",
                             f"lifts {own} up high and gives {other} a high five"))
        texts.append(sentence(s, f"{_approach_words(rng, walks)} {text}"))
    return scene.format(p=_pair(rng, subjects)), texts


def _hug(facts, rng, subjects):
    walks = facts["walks"]
    if all(walks):
        scene = choose(rng, ("{p} walk up to each other and hug", "{p} walk toward each other and embrace",
                              "{p} approach each other and share a hug", "{p} come together and hug each other",
                              "{p} walk closer and wrap their arms around each other")).format(p=_pair(rng, subjects))
    else:
        scene = _two(rng, ["walker" if w else "stander" for w in walks], "walker", (
            "{a} walks up to {b} and they hug", "{a} approaches {b} for a hug",
            "{a} comes over to {b} and they embrace", "{a} walks to {b} and they hug each other",
            "{b} stands and {a} walks over to hug"))
    high = facts["high_arm"]
    texts = []
    for s, walk in zip(subjects, walks):
        other = _partner(rng, s)
        text = choose(rng, (
            f"hugs {other}", f"wraps both arms around {other}", f"embraces {other}",
            f"hugs {other} with {s.possessive} {high} arm over their shoulder", f"gives {other} a hug"))
        texts.append(sentence(s, f"{_approach_words(rng, walk)} {text}"))
    return scene, texts


def _push(facts, rng, subjects):
    scene = _two(rng, facts["roles"], "pusher", (
        "{a} pushes {b}, who stumbles backward", "{a} shoves {b}, who staggers back a few steps",
        "{a} pushes {b} away with both hands", "{b} is pushed by {a} and staggers back",
        "{a} pushes {b} in the chest, making them stumble back"))
    texts = []
    for s, role, walks in zip(subjects, facts["roles"], facts["walks"]):
        other = _partner(rng, s)
        if role == "pusher":
            text = choose(rng, (f"pushes {other} with both hands", f"shoves {other} in the chest with both hands",
                                 f"pushes {other} away", f"pushes {other} hard, making them stagger back",
                                 f"shoves {other} backward"))
            text = f"{_approach_words(rng, walks)} {text}"
        else:
            text = choose(rng, (
                "gets pushed and staggers backward", "is shoved in the chest and stumbles back a few steps",
                f"is pushed by {other} and takes a few steps back", "staggers backward after being pushed",
                f"stumbles back when {other} pushes {s.objective}"))
        texts.append(sentence(s, text))
    return scene, texts


def _punch_and_defend(facts, rng, subjects):
    hand, n, response, dodge = facts["hand"], facts["punches"], facts["response"], facts["dodge"]
    throws = choose(rng, (
        f"throws {counted(n, 'punch')} at", f"punches {times(n)} at", f"throws {counted(n, hand + ' punch')} at",
        f"swings the {hand} fist {times(n)} at"))
    if response == "block":
        answer = choose(rng, ("blocks with both forearms", "blocks with raised arms", "raises both arms to block",
                               "guards the face and blocks"))
    elif dodge == "duck":
        answer = choose(rng, ("ducks under the punch", "ducks to avoid the punch", "dodges by ducking down"))
    else:
        answer = choose(rng, (
            f"dodges by leaning to the {dodge}", f"leans {dodge} to dodge",
            f"avoids the punch by leaning to the {dodge}"))
    scene = _two(rng, facts["roles"], "puncher", (
        f"{{a}} {throws} {{b}}, who {answer}", f"{{a}} {throws} the face of {{b}}, who {answer}",
        f"{{b}} {answer} as {{a}} {throws[:-3]}"))
    texts = []
    for s, role in zip(subjects, facts["roles"]):
        other = _partner(rng, s)
        if role == "puncher":
            fist = hand_words(hand, s, "fist")
            text = choose(rng, (
                f"punches at {other}'s face with {fist} {times(n)}",
                f"throws {counted(n, 'punch')} at {other} with {hand_words(hand, s)}",
                f"swings {fist} at {other} {times(n)}",
                f"punches toward {other}'s head {times(n)} with {hand_words(hand, s, 'arm')}",
                f"attacks {other} with {counted(n, hand + ' punch')}"))
        elif response == "block":
            blocks = "a punch" if n == 1 else counted(n, "punch")
            text = choose(rng, (
                f"raises {s.possessive} forearms to block {blocks}",
                f"blocks {blocks} with {s.possessive} arms up in front of {s.possessive} face",
                f"defends against {blocks} by holding up both arms",
                f"covers {s.possessive} face and blocks {blocks}", f"blocks {blocks} from {other}"))
        elif dodge == "duck":
            text = choose(rng, (
                "ducks to avoid a punch", f"ducks under {other}'s punch", "bends down quickly to dodge a punch",
                f"ducks as {other} swings at {s.objective}", "dodges a punch by ducking"))
        else:
            text = choose(rng, (
                f"dodges a punch by leaning to the {dodge}", f"leans {dodge} to avoid {other}'s punch",
                f"sways to the {dodge} as a punch comes",
                f"avoids a punch, leaning {s.possessive} upper body to the {dodge}",
                f"leans away to the {dodge} when {other} punches"))
        texts.append(sentence(s, text))
    return scene, texts


def _hand_over(facts, rng, subjects):
    scene = _two(rng, facts["roles"], "giver", (
        "{a} hands something to {b}", "{a} gives an object to {b}", "{a} passes something to {b}, who takes it",
        "{b} takes something that {a} holds out", "{a} holds out an item for {b} to take"))
    texts = []
    for s, role, hand, walks in zip(subjects, facts["roles"], facts["hands"], facts["walks"]):
        own, other = hand_words(hand, s), _partner(rng, s)
        if role == "giver":
            text = choose(rng, (
                f"holds out something in {own} and gives it to {other}", f"hands an object to {other} with {own}",
                f"passes something to {other} using {own}", f"gives {other} an item, holding it out in {own}",
                f"hands over something with {own}"))
            text = f"{_approach_words(rng, walks)} {text}"
        else:
            text = choose(rng, (
                f"takes something from {other} with {own}", f"reaches out {own} and receives an object",
                f"accepts an item {other} hands {s.objective}, taking it with {own}",
                f"takes what {other} holds out, using {own}",
                f"receives something with {own} and holds it in front of {s.reflexive}"))
        texts.append(sentence(s, text))
    return scene, texts


def _bow_to_each_other(facts, rng, subjects):
    depth = "deeply" if facts["deep"] else "slightly"
    together = all(facts["starts"])
    if together:
        scene = choose(rng, (
            "{p} bow to each other", "{p} bow {d} to each other", "{p} face each other and bow {d}",
            "{p} greet each other with a bow", "{p} bow {d} at the same time")).format(p=_pair(rng, subjects), d=depth)
    else:
        scene = _two(rng, ["first" if s else "second" for s in facts["starts"]], "first", (
            "{a} bows and {b} bows back", f"{{a}} bows {depth} to {{b}}, who bows in return",
            "{a} bows first, then {b} returns the bow", f"{{b}} bows back after {{a}} bows {depth}",
            "{a} bows, and {b} answers with a bow"))
    texts = []
    for s, starts, walks in zip(subjects, facts["starts"], facts["walks"]):
        bowing, other = predicate({"action": "bow", "angle": 1.0 if facts["deep"] else 0.4}, s, rng), _partner(rng, s)
        if together:
            text = choose(rng, (
                f"{bowing} to {other}", f"{bowing} to {other} in front of {s.objective}",
                f"faces {other} and {bowing}", f"{bowing}, facing {other}", f"{bowing} to greet {other}"))
        elif starts:
            text = choose(rng, (f"{bowing} to {other} first", f"{bowing} to {other}, who bows back",
                                 f"greets {other} and {bowing}", f"{bowing} to {other} before they bow"))
        else:
            text = choose(rng, (f"bows back to {other}", f"returns a bow from {other}",
                                 f"{bowing} in return after {other} bows", f"answers {other}'s bow and {bowing}"))
        texts.append(sentence(s, f"{_approach_words(rng, walks)} {text}"))
    return scene, texts


def _wave_at_each_other(facts, rng, subjects):
    if all(facts["starts"]):
        scene = choose(rng, (
            "{p} wave at each other", "{p} standing apart wave to each other",
            "{p} wave hello to each other from a distance", "{p} greet each other with a wave",
            "{p} face each other and wave")).format(p=_pair(rng, subjects))
    else:
        scene = _two(rng, ["first" if s else "second" for s in facts["starts"]], "first", (
            "{a} waves and {b} waves back", "{a} waves at {b}, who waves back", "{b} waves back after {a} waves",
            "{a} waves hello and {b} answers with a wave", "{a} waves to {b} from a distance and gets a wave back"))
    texts = []
    for s, hand, n, starts in zip(subjects, facts["hands"], facts["reps"], facts["starts"]):
        waving, other = predicate({"action": "wave", "hand": hand, "reps": n}, s, rng), _partner(rng, s)
        if all(facts["starts"]) or starts:
            text = choose(rng, (f"{waving} at {other}", f"{waving} at {other} a few metres away",
                                 f"{waving} to greet {other}", f"{waving} toward {other}"))
        else:
            text = choose(rng, (f"{waving} back at {other}", f"answers {other}'s wave and {waving}",
                                 f"{waving} in return to {other}"))
        texts.append(sentence(s, text))
    return scene, texts


STYLE_WORDS = {
    "arms raised": ("with {pos} arms raised above {pos} head", "holding {pos} hands up high",
                    "with both hands in the air"),
    "arms swinging": ("swinging {pos} bent arms", "swinging {pos} arms back and forth", "with {pos} arms swinging"),
    "fist pumping": ("pumping {pos} right fist in the air", "punching the air with {pos} right fist",
                     "pumping {pos} right arm up"),
    "clapping": ("clapping {pos} hands", "clapping to the beat", "clapping {pos} hands in front of {pos} chest"),
}


def _dance_facing(facts, rng, subjects):
    beat = "to a fast beat" if facts["tempo"] >= 118 else "to a slow beat" if facts["tempo"] <= 105 else "to the music"
    scene = choose(rng, (
        "{p} dance facing each other", "{p} dance together face to face", "{p} dance {b} facing each other",
        "{p} face each other and dance in place", "{p} bounce and sway {b}, facing each other"))
    texts = []
    for s, style in zip(subjects, facts["styles"]):
        moves, other = choose(rng, STYLE_WORDS[style]).format(pos=s.possessive), _partner(rng, s)
        text = choose(rng, (
            f"dances in place facing {other}, {moves}", f"bounces to the music {moves}", f"dances {beat}, {moves}",
            f"dances opposite {other}, {moves}", f"sways and bounces {beat}, {moves}"))
        texts.append(sentence(s, text))
    return scene.format(p=_pair(rng, subjects), b=beat), texts


def _moves(moves: list[str]) -> str:
    return moves[0] if len(moves) == 1 else ", then ".join(moves[:-1]) + " and then " + moves[-1]


def _mirror_each_other(facts, rng, subjects):
    scene = _two(rng, facts["roles"], "leader", (
        "{a} makes a few poses and {b} mirrors them", "{b} copies the movements of {a} like a mirror",
        "{b} imitates {a} as a mirror image", "{a} moves and {b} mirrors each movement",
        "facing {a}, {b} mirrors every pose"))
    texts = []
    for s, role, moves in zip(subjects, facts["roles"], facts["moves"]):
        other = _partner(rng, s)
        if role == "leader":
            text = choose(rng, (
                f"{_moves(moves)}, while {other} mirrors {s.objective}", f"{_moves(moves)} in front of {other}",
                f"{_moves(moves)} as {other} copies {s.objective}", _moves(moves)))
        else:
            text = choose(rng, (f"mirrors {other} facing {s.objective}: {s.definite()} {_moves(moves)}",
                                 f"copies {other} like a mirror and {_moves(moves)}",
                                 f"{_moves(moves)}, mirroring the person in front of {s.objective}",
                                 f"imitates {other} as a mirror image, so {s.definite()} {_moves(moves)}"))
        texts.append(sentence(s, text))
    return scene, texts


# ---------------------------------------------------------------- groups
def _walk_together(facts, rng, subjects):
    n = len(subjects)
    rows = facts["formation"] == "rows"
    if rows:
        scene = choose(rng, (
            "{g} walk together in two rows of two", "{g} walk forward in pairs, two in front and two behind",
            "{g} walk together, two in front and two behind", "{g} walk as a group in two rows",
            "{g} walk together in pairs"))
    else:
        scene = choose(rng, ("{g} walk together", "{g} walk side by side", "{g} walk forward in a row",
                              "{g} walk along together", "{g} walk next to each other"))
    scene = scene.format(g=_group(rng, n)) + _turn_words(rng, facts["turn"], facts["stops"])
    texts = []
    for s, place in zip(subjects, facts["places"]):
        if place in ("left", "right"):
            where = choose(rng, (
                f"at the {place} end of the row", f"on the far {place}", f"on the {place} side of the group"))
        elif place == "middle":
            where = choose(rng, ("in the middle of the row", "between the others", "in the middle of the group"))
        else:
            row, side = place.split()
            where = choose(rng, (
                f"in the {row} row on the {side}", f"on the {side} in the {row}",
                f"at the {row} {side} of the group"))
        text = choose(rng, (
            f"walks with a group, {where},", f"walks forward with others, {where},",
            f"walks together with {n - 1} other people, {where},", f"walks {where}",
            f"walks along with some friends, {where},"))
        texts.append(sentence(s, (text + _turn_words(rng, facts["turn"], facts["stops"], plural=False)).rstrip(",")))
    return scene, texts


def _stand_in_circle(facts, rng, subjects):
    n = len(subjects)
    talk = ("one of them talks with their hands" if facts["roles"].count("speaker") == 1
            else "two of them take turns talking")
    scene = choose(rng, (
        "{g} stand in a circle", "{g} stand in a circle and talk",
        "{g} stand facing each other in a circle while {t}", "{g} stand together in a circle chatting",
        "{g} stand in a ring facing the middle, and {t}"))
    texts = []
    for s, role in zip(subjects, facts["roles"]):
        if role == "speaker":
            text = choose(rng, (
                f"stands in a circle with others and talks, gesturing with {s.possessive} hands",
                f"talks to a group while moving {s.possessive} hands",
                "stands with a few people and speaks, gesturing",
                "explains something to the group with hand gestures",
                "stands in a circle and talks, moving both hands"))
        else:
            text = choose(rng, (
                f"stands in a circle and listens, turning {s.possessive} head toward the speaker",
                "stands with a group and listens to someone", "stands in a circle, looking at whoever is talking",
                "listens to the others, standing in a circle", "stands still in a group and listens"))
        texts.append(sentence(s, text))
    return scene.format(g=_group(rng, n), t=talk), texts


def _walk_in_line(facts, rng, subjects):
    n = len(subjects)
    scene = choose(rng, (
        "{g} walk in single file", "{g} walk one behind the other", "{g} walk in a line, following the leader",
        "{g} walk in a row, each following the one in front", "{g} walk in a queue, one after another"))
    scene = scene.format(g=_group(rng, n)) + _turn_words(rng, facts["turn"], facts["stops"])
    texts = []
    for s, place in zip(subjects, facts["places"]):
        if place == "front":
            text = choose(rng, (
                "walks at the front of a line of people", "leads a line of people",
                "walks first, with others following", "walks ahead while the others follow in a line",
                "is at the head of the line, walking forward"))
        elif place == "back":
            text = choose(rng, (
                "walks at the back of the line", "walks last, following the others",
                "follows at the end of a line of people", "is the last one in the line",
                "walks behind everyone else in the line"))
        else:
            text = choose(rng, (
                "walks in the middle of a line, following the person ahead",
                "follows someone in a line, with someone behind", "walks in line between two people",
                "walks in a queue, following the person in front"))
        texts.append(sentence(s, text + _turn_words(rng, facts["turn"], facts["stops"], plural=False)))
    return scene, texts


def _wave_at_one(facts, rng, subjects):
    n = len(subjects)
    others = choose(rng, (f"{NUMBERS[n - 1]} people", f"a group of {NUMBERS[n - 1]}", f"{NUMBERS[n - 1]} friends",
                           f"{NUMBERS[n - 1]} people standing together"))
    answer = choose(rng, (
        ", who waves back", " and that person waves back", ", and the person waves back")) if facts["waves_back"] else \
        choose(rng, (", who just stands there", " while that person watches", ", who stands still"))
    scene = choose(rng, (
        "{o} wave at one person{a}", "{o} wave to a person standing in front of them{a}",
        "{o} wave at the same person{a}", "{o} greet one person with a wave{a}", "{o} wave hello at one person{a}"))
    texts = []
    for s, role, hand, reps in zip(subjects, facts["roles"], facts["hands"], facts["reps"]):
        if role == "target" and not facts["waves_back"]:
            text = choose(rng, (
                f"stands still while a group waves at {s.objective}", "stands and watches some people wave at them",
                f"stands in front of a group that waves at {s.objective}", "just stands while others wave at them"))
        elif role == "target":
            waving = predicate({"action": "wave", "hand": hand, "reps": reps}, s, rng)
            text = choose(rng, (
                f"{waving} back at a group waving at {s.objective}", f"sees some people waving and {waving} back",
                f"answers a group's waves and {waving}", f"{waving} to the people waving at {s.objective}"))
        else:
            waving = predicate({"action": "wave", "hand": hand, "reps": reps}, s, rng)
            text = choose(rng, (
                f"{waving} at a person standing a few metres away", f"{waving} at someone together with others",
                f"stands with a group and {waving} at one person",
                f"{waving} toward someone in front of {s.objective}"))
        texts.append(sentence(s, text))
    return scene.format(o=others, a=answer), texts


# ---------------------------------------------------------------- partners holding on (model/data/corpus/partners.py)
def _help_up(facts, rng, subjects):
    using = choose(rng, ("", " by both hands" if facts["hands"][0] == "both" else " by the hand"))
    scene = _two(rng, facts["roles"], "helper", (
        "{a} helps {b} up off the floor" + using, "{a} pulls {b}, who is sitting on the floor, up to standing",
        "{b} sits on the ground and {a} helps them stand up", "{a} walks over and pulls {b} up from the floor" + using,
        "{b} is sitting on the floor until {a} takes their hand and pulls them to their feet",
        "{a} gives {b} a hand and pulls them up off the ground"))
    texts = []
    for s, role, hand in zip(subjects, facts["roles"], facts["hands"]):
        own, other = hand_words(hand, s), _partner(rng, s)
        if role == "helper":
            text = choose(rng, (
                f"walks up to {other} sitting on the floor, holds out {own} and pulls them up",
                f"walks over, bends down and pulls {other} up to standing with {own}",
                f"helps {other} get up off the floor, pulling with {own}",
                f"reaches down with {own} and helps {other} up from the ground",
                f"comes over to {other} on the floor and pulls them to their feet"))
        else:
            text = choose(rng, (
                f"sits on the floor, takes {other}'s hand with {own} and gets pulled up to standing",
                f"is sitting on the ground, reaches up with {own} and stands up with help",
                f"gets up off the floor holding on to {other} with {own}",
                f"sits on the floor until {other} pulls {s.objective} up by {own}",
                f"is helped up from the ground by {other}, holding on with {own}"))
        texts.append(sentence(s, text))
    return scene, texts


def _dance_hand_in_hand(facts, rng, subjects):
    move, n, way = facts["move"], facts["count"], facts["direction"]
    both = facts["hands"][0] == "both"
    holding = choose(rng, ("holding both hands", "hand in hand with both hands", "with both hands joined")) if both \
        else choose(rng, ("holding hands", "holding one hand", "hand in hand"))
    doing = {
        "sway": choose(rng, (f"sway from side to side {times(n)}", "sway side to side to the music",
                              f"rock from side to side {times(n)} together")),
        "step": choose(rng, ("step side to side together", f"step to one side and back {times(n)}",
                              "take steps side to side in time")),
        "turn": choose(rng, (f"turn around together {way}", f"go round each other {way}",
                              f"circle {way} together")),
    }[move]
    scene = choose(rng, ("{p} face each other {h} and {d}", "{p} dance {h} and {d}",
                          "{p} stand face to face {h} and {d}", "facing each other {h}, {p} {d}",
                          "{p} {d}, dancing {h}"))
    texts = []
    for s, hand, partner_hand in zip(subjects, facts["hands"], facts["hands"][::-1]):
        other = _partner(rng, s)
        grip = f"holding both of {other}'s hands" if both else \
            f"holding {other}'s {partner_hand} hand in {s.possessive} {hand} hand"
        single = {
            "sway": choose(rng, (f"sways from side to side {times(n)}", "sways side to side to the music")),
            "step": choose(rng, ("steps side to side", f"steps to one side and back {times(n)}")),
            "turn": choose(rng, (f"turns around {way} with {other}", f"goes round {way} with {other}")),
        }[move]
        texts.append(sentence(s, choose(rng, (
            f"dances facing {other}, {grip}, and {single}", f"{single} {grip}", f"faces {other}, {grip}, and {single}",
            f"{single} while {grip}", f"dances {grip} and {single}"))))
    return scene.format(p=_pair(rng, subjects), h=holding, d=doing), texts


def _carry_together(facts, rng, subjects):
    thing = facts["object"]
    stop = " and then stop" if facts["stops"] else ""
    scene = choose(rng, (
        f"{{p}} carry a {thing} between them{stop}",
        f"{{p}} carry a {thing} together, one of them walking backward{stop}",
        f"{{p}} hold the ends of a {thing} and carry it along{stop}", f"{{p}} move a {thing} together{stop}",
        f"{{p}} lift a {thing} by its ends and walk with it{stop}"))
    texts = []
    for s, backward in zip(subjects, facts["backward"]):
        other = _partner(rng, s)
        stop = " and stops" if facts["stops"] else ""
        if backward:
            text = choose(rng, (
                f"walks backward holding one end of a {thing} while {other} holds the other{stop}",
                f"carries a {thing} with {other}, walking backward{stop}",
                f"holds a {thing} in both hands and steps backward, guiding it{stop}",
                f"walks backward carrying one end of a {thing}{stop}"))
        else:
            text = choose(rng, (
                f"walks forward holding one end of a {thing} while {other} holds the other{stop}",
                f"carries a {thing} with {other}, walking forward{stop}",
                f"holds the back end of a {thing} in both hands and walks forward{stop}",
                f"helps {other} carry a {thing}, walking forward{stop}"))
        texts.append(sentence(s, text))
    return scene.format(p=_pair(rng, subjects)), texts


def _pass_object(facts, rng, subjects):
    underhand = facts["style"] == "underhand"
    verb = choose(rng, ("tosses", "lobs")) if underhand else "throws"
    thing = choose(rng, ("a ball", "something", "an object", "a small item", "a bottle"))
    scene = _two(rng, facts["roles"], "giver", (
        f"{{a}} {verb} {thing} to {{b}}, who catches it", f"{{b}} catches {thing} that {{a}} {verb} over",
        f"{{a}} {verb} {thing} over to {{b}}", f"{{a}} {verb} {thing} and {{b}} catches it with both hands",
        f"{{b}} raises both hands and catches {thing} from {{a}}"))
    texts = []
    for s, role, hand in zip(subjects, facts["roles"], facts["hands"]):
        other = _partner(rng, s)
        how = "underhand" if underhand else "overhand"
        if role == "giver":
            own = hand_words(hand, s)
            text = choose(rng, (
                f"{verb} {thing} to {other} with {own}", f"{verb} {thing} {how} to {other}",
                f"swings {own} and {verb} {thing} to {other}", f"{verb} {thing} {how} with {own}",
                f"passes {thing} to {other}, throwing it {how}"))
        else:
            text = choose(rng, (
                f"catches {thing} {other} throws, with both hands", f"raises both hands and catches {thing}",
                f"catches {thing} from {other} and holds it", f"reaches up and catches what {other} throws",
                f"catches {thing} thrown by {other} and brings it to {s.possessive} chest"))
        texts.append(sentence(s, text))
    return scene, texts


def _wrestle(facts, rng, subjects):
    way = facts["direction"]
    scene = choose(rng, (
        "{p} wrestle, gripping each other by the shoulders", f"{{p}} grapple, pushing and circling {way}",
        "{p} wrestle each other, hands on each other's shoulders", f"{{p}} push against each other and turn {way}",
        "{p} grapple at close range, shoving back and forth"))
    texts = []
    for s in subjects:
        other = _partner(rng, s)
        texts.append(sentence(s, choose(rng, (
            f"wrestles with {other}, both hands on their shoulders", f"grapples with {other}, circling {way}",
            f"grabs {other} by the shoulders and pushes back and forth", f"crouches and wrestles {other}",
            f"grips {other}'s shoulders and shoves, moving around {way}"))))
    return scene.format(p=_pair(rng, subjects)), texts


def _lead_by_hand(facts, rng, subjects):
    ending = _turn_words(rng, facts["turn"], facts["stops"], plural=False)
    leader = facts["hands"][facts["roles"].index("leader")]
    scene = _two(rng, facts["roles"], "leader", (
        "{a} leads {b} by the hand", "{a} walks ahead holding {b}'s hand, leading the way",
        "{b} is led by the hand by {a}", "{a} pulls {b} along by the hand",
        "{b} follows {a}, holding hands"))
    scene += _turn_words(rng, facts["turn"], facts["stops"])
    texts = []
    for s, role, hand in zip(subjects, facts["roles"], facts["hands"]):
        other, own = _partner(rng, s), hand_words(hand, s)
        if role == "leader":
            text = choose(rng, (
                f"leads {other} by the hand, walking ahead", f"walks ahead holding {other}'s hand in {own}",
                f"reaches back with {own} and leads {other} along", f"pulls {other} along by the hand",
                f"walks in front, leading {other} with {own}"))
        else:
            text = choose(rng, (
                f"is led by the hand by {other}, walking behind", f"follows {other}, holding their {leader} hand",
                f"walks behind {other} holding hands, with {own} reached forward", f"follows {other} by the hand",
                f"holds on to {other} with {own} and follows"))
        texts.append(sentence(s, text + ending))
    return scene, texts


def _ring_dance(facts, rng, subjects):
    way = facts["direction"]
    scene = choose(rng, (
        "{g} hold hands in a circle and move around {w}", "{g} join hands in a ring and side-step {w}",
        "{g} stand in a circle holding hands and circle {w}", "holding hands in a ring, {g} step around {w}",
        "{g} make a circle hand in hand and go around {w}"))
    texts = []
    for s in subjects:
        texts.append(sentence(s, choose(rng, (
            f"holds hands with the people on both sides and steps {way} around the circle",
            f"side-steps {way} in a ring, holding hands", f"holds hands in a circle and moves around {way}",
            f"joins hands with two others and circles {way}", f"goes around {way} in a ring of people holding hands"))))
    return scene.format(g=_group(rng, len(subjects)), w=way), texts


WRITERS = {
    "approach_each_other": _approach_each_other, "walk_side_by_side": _walk_side_by_side, "follow": _follow,
    "chase": _chase, "circle_each_other": _circle_each_other, "shake_hands": _shake_hands, "high_five": _high_five,
    "hug": _hug, "push": _push, "punch_and_defend": _punch_and_defend, "hand_over": _hand_over,
    "bow_to_each_other": _bow_to_each_other,
    "wave_at_each_other": _wave_at_each_other, "dance_facing": _dance_facing, "mirror_each_other": _mirror_each_other,
    "walk_together": _walk_together, "stand_in_circle": _stand_in_circle, "walk_in_line": _walk_in_line,
    "wave_at_one": _wave_at_one,
    "help_up": _help_up, "dance_hand_in_hand": _dance_hand_in_hand, "carry_together": _carry_together,
    "pass_object": _pass_object, "wrestle": _wrestle, "lead_by_hand": _lead_by_hand, "ring_dance": _ring_dance,
}


def describe(kind: str, facts: dict, rng) -> tuple[str, list[str]]:
    """(scene text, one individual text per person in clip order) for a scene of `kind`."""
    subjects = _subjects(rng, len(facts["roles"]))
    scene, texts = WRITERS[kind](facts, rng, subjects)
    return _capital(scene), [" ".join(t.split()) for t in texts]
