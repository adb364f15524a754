"""Which object goes into which field: the moved object and the target split by relation words
("put X on Y", "fill Y with X"), fields matched by what their descriptions say."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from shared.skill_schema import SkillSchema

from .. import lexicon
from ..grounding import Grounder, Mention
from ..text import STOPWORDS, Token, singular, words


@dataclass(frozen=True)
class FieldRole:
    name: str
    role: Literal["moved", "target"]
    fits: tuple[str, ...]  # detected objects the description names (empty: anything goes)


_MOVED_WORDS = {
    "grasp",
    "grasped",
    "pick",
    "picked",
    "stack",
    "stacked",
    "lift",
    "lifted",
    "carry",
    "carried",
    "move",
    "moved",
    "hand",
    "held",
    "insert",
    "inserted",
    "pour",
    "poured",
}
_TARGET_WORDS = {
    "target",
    "place",
    "base",
    "container",
    "destination",
    "location",
    "unit",
    "where",
    "into",
    "onto",
    "station",
    "receiver",
    "bin",
    "tray",
    "goal",
}


#: Relation words that, before any object, introduce the target ("onto the can with the box").
_LEADING_RELATIONS = frozenset({"on", "onto", "into", "atop", "upon", "inside"})
#: Relation words that name the target first ("X goes under Y": Y is moved onto X).
_BELOW = frozenset({"under", "beneath", "below", "underneath"})

#: Catalogue attributes that say what an object can be used as (not what it looks like).
KIND_ATTRIBUTES = frozenset({"container", "graspable", "fixed", "fixture"})


def field_roles(schema: SkillSchema, grounder: Grounder) -> list[FieldRole]:
    """Which fields take the moved object and which the target, and what each may be."""
    out = []
    n = len(schema.fields)
    for i, f in enumerate(schema.fields):
        name_w = set(words(f.name))
        desc_w = set(words(f.description))
        if name_w & _MOVED_WORDS - {"insert", "inserted", "pour", "poured"}:
            role: Literal["moved", "target"] = "moved"
        elif name_w & _TARGET_WORDS or (desc_w & {"where", "into", "container", "base", "onto"}):
            role = "target"
        elif desc_w & {"grasped", "grasp", "picked", "lifted", "stacked"} and "where" not in desc_w:
            role = "moved"
        else:
            role = "moved" if (i == 0 and n > 1) else "target"
        fits = best_fitting(grounder, f.name.replace("_", " ") + " " + f.description)
        out.append(FieldRole(f.name, role, tuple(fits)))
    return out


def best_fitting(grounder: Grounder, text: str) -> list[str]:
    """Detected objects that the words of a field most specifically describe."""
    want = (
        {singular(w) for w in words(text)}
        - STOPWORDS
        - {"object", "name", "detected", "list", "choose", "robot", "grasped", "used", "should", "thing"}
    )
    best: list[str] = []
    top = 0.0
    for ow in grounder.scene_words:
        # names and kinds decide what may play a field; an adjective in a description ("an open
        # receptacle") says what the writer had in mind, not what the person may choose
        nouns = {t for p in ow.phrases for t in p} | (ow.attributes & KIND_ATTRIBUTES)
        hits = float(len(want & nouns))
        if hits > top:
            best, top = [ow.name], hits
        elif hits == top and hits > 0:
            best.append(ow.name)
    return best


@dataclass
class Assignment:
    skill: str
    values: dict[str, str]
    missing: list[str]
    ambiguous: list[tuple[str, Mention, tuple[str, ...]]]
    unused: list[Mention]
    undetected: list[Mention]


def assign_fields(
    schema: SkillSchema,
    grounder: Grounder,
    tokens: Sequence[Token],
    mentions: list[Mention],
    exclude: Mapping[str, frozenset[str]] | None = None,
) -> Assignment:
    """Fill the skill's fields from the mentions (moved part, target part) and the scene.

    ``exclude``: field -> objects it may not take (validation refused them in an earlier
    attempt); a mention of only such objects leaves the field to the next one that fits."""
    excluded = exclude or {}
    roles = field_roles(schema, grounder)
    moved, target, loose = split_roles(tokens, mentions)
    values: dict[str, str] = {}
    ambiguous: list[tuple[str, Mention, tuple[str, ...]]] = []
    undetected = [m for m in mentions if m.undetected]
    usable = [m for m in mentions if not m.undetected]
    used: list[Mention] = []
    #: what each used mention was narrowed to: "the ring" for the grasped object is the bearing
    #: ring once the role fits only it, so it no longer stands for the ring measurement unit
    taken: list[tuple[str, ...]] = []

    def take(role: FieldRole, pool: list[Mention]) -> bool:
        # a mention that names only what another field is made for ("check" -> the measurement
        # unit) is that field's first; this one takes it only when nothing else is left
        others = {c for r in roles if r is not role for c in r.fits} - set(role.fits)
        pool = sorted(pool, key=lambda m: bool(m.candidates) and set(m.candidates) <= others)
        for m in pool:
            if m in used or m.undetected:
                continue
            cands = tuple(
                c for c in m.candidates if c not in values.values() and c not in excluded.get(role.name, ())
            )
            if not cands and m.candidates and excluded.get(role.name):
                continue  # every object it names was refused for this role
            if role.fits and not set(cands) & set(role.fits):
                continue
            if len(cands) > 1 and role.fits:
                narrowed = tuple(c for c in cands if c in role.fits)
                cands = narrowed or cands
            used.append(m)
            taken.append(cands)
            if len(cands) == 1:
                values[role.name] = cands[0]
            elif cands:
                ambiguous.append((role.name, m, cands))
                values[role.name] = ""
            return True
        return False

    for role in roles:
        pools = {"moved": [moved, loose], "target": [target, loose]}[role.role]
        if not any(take(role, [m for m in p if m in usable]) for p in pools):
            rest = [
                m for m in usable if m not in used and m not in (target if role.role == "moved" else moved)
            ]
            take(role, rest)
    missing = []
    for role in roles:
        if role.name in values:
            continue
        free = [
            c
            for c in role.fits
            if c not in values.values()
            and not any(c in t for t in taken)
            and c not in excluded.get(role.name, ())
        ]
        if len(free) == 1 and typed(schema, role.name):
            values[role.name] = free[0]
        else:
            missing.append(role.name)
    unused = [
        m
        for m in usable
        if m not in used and not any(m.candidates and set(m.candidates) <= {v} for v in values.values())
    ]
    values = {k: v for k, v in values.items() if v}
    return Assignment(schema.action_name, values, missing, ambiguous, unused, undetected)


def typed(schema: SkillSchema, fname: str) -> bool:
    """A field whose description names a kind of object (not just "an object")."""
    desc = set(words(fname + " " + schema.field(fname).description)) - STOPWORDS
    return bool(
        desc
        & {
            "container",
            "unit",
            "measurement",
            "ring",
            "bowl",
            "box",
            "can",
            "mug",
            "cup",
            "station",
            "tray",
            "bin",
            "plate",
        }
    )


def dedupe(mentions: list[Mention]) -> list[Mention]:
    out: list[Mention] = []
    for m in mentions:
        if any(m.start < o.end and o.start < m.end for o in out):
            continue
        out.append(m)
    return out


def split_roles(
    tokens: Sequence[Token], mentions: list[Mention]
) -> tuple[list[Mention], list[Mention], list[Mention]]:
    """Mentions before the first relation word (moved), after it (target); ``fill Y with X`` reversed."""
    toks = [t.text for t in tokens]
    if not mentions:
        return [], [], []
    first = mentions[0].start
    # the target first: "onto the coffee can with the box", "into the mug, pour the coffee"
    between = toks[mentions[0].end : mentions[-1].start]
    if (
        len(mentions) > 1
        and any(t in _LEADING_RELATIONS for t in toks[:first])
        and not any(t in lexicon.RELATION_TOKENS - {"with"} for t in between)
    ):
        return list(mentions[1:]), [mentions[0]], []
    # "the contents of the can" is what is poured, wherever it stands in the sentence
    if "contents" in toks:
        at = toks.index("contents")
        source = next((m for m in mentions if at + 2 <= m.start <= at + 3), None)
        if source is not None and toks[at + 1 : at + 2] == ["of"]:
            return [source], [m for m in mentions if m is not source], []
    rel = next(
        (
            i
            for i in range(first, len(toks))
            if toks[i] in lexicon.RELATION_TOKENS and not any(m.start <= i < m.end for m in mentions)
        ),
        None,
    )
    if rel is None:
        return [], [], list(mentions)
    before = [m for m in mentions if m.start < rel]
    after = [m for m in mentions if m.start > rel]
    if toks[rel] in _BELOW:  # "the bowl goes under the mug": the mug is what moves
        return after, before, []
    if toks[rel] == "with":
        if any(t in ("fill", "fills", "filled", "filling") for t in toks[:first]):
            return after, before, []
        return before, after, []
    return before, after, []
