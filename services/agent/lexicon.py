"""The offline planner's action words, grouped into concepts.

A request and a skill schema are both read as sets of concepts ("grasp", "place", "pour",
"on", "into", ...). The skill's concepts come from its own schema text, so a newly taught
skill is understood as far as its explanation uses these words; everything else is left to
the sentence embeddings.
"""

from __future__ import annotations

import functools

#: Verb-like concepts: what is done.
ACTIONS: dict[str, frozenset[str]] = {
    "grasp": frozenset(
        "grasp grasps grasped grasping grab grabs grabbed pick picks picked picking take takes "
        "taking lift lifts lifted lifting fetch collect seize grip clasp clutch".split()
    ),
    "place": frozenset(
        "place places placed placing put puts putting set sets stack stacks stacked stacking "
        "lay lays deposit drop drops rest stand".split()
    ),
    "pour": frozenset(
        "pour pours poured pouring fill fills filled filling empty empties emptied emptying tip "
        "tips tilt tilts tilting decant dump dumps spill contents flow".split()
    ),
    "insert": frozenset("insert inserts inserted inserting insertion slot plug mount".split()),
    "check": frozenset(
        "check checks checked checking measure measures measured measuring measurement inspect "
        "inspects inspection test tests testing quality gauge verify examine".split()
    ),
    "side": frozenset("side sideways sides lateral laterally".split()),
    "handover": frozenset("hand give gives pass deliver handover".split()),
    "move": frozenset(
        "move moves moving carry carries carried bring brings transport relocate shift".split()
    ),
    "rotate": frozenset("rotate rotates rotation twist flip spin".split()),
    "push": frozenset("push pushes slide shove".split()),
    "open": frozenset("open opens unscrew unlock close".split()),
    "clean": frozenset("clean wipe wash tidy organize organise arrange sort prepare cook shake stir".split()),
}

#: Relation concepts: where the moved object ends up.
RELATIONS: dict[str, frozenset[str]] = {
    "on": frozenset("on onto atop upon top under beneath below underneath".split()),  # X under Y: Y on X
    "into": frozenset("into in inside".split()),
}

#: Tokens that end the moved-object part of a request and start the target part.
RELATION_TOKENS = frozenset(
    {
        "on",
        "onto",
        "atop",
        "upon",
        "into",
        "in",
        "inside",
        "over",
        "to",
        "top",
        "next",
        "beside",
        "under",
        "beneath",
        "below",
        "underneath",
        "near",
        "with",
    }
)

#: A skill whose explanation says the robot must already hold something needs a grasp before it.
HELD_PRECONDITION = (
    "already hold",
    "already holding",
    "already holds",
    "already grasped",
    "is holding",
    "assumes that the robot is holding",
    "assumes the robot holds",
)

GREETINGS = frozenset("hi hello hey hallo howdy greetings yo servus moin".split())
QUESTION_WORDS = frozenset("what which who whom whose why how where when".split())
INFO_VERBS = frozenset("tell explain describe show list".split())
STOP_WORDS_CMD = frozenset("stop halt freeze abort cancel".split())
START_WORDS_CMD = frozenset("start resume restart continue wake".split())
COMBINE_WORDS = frozenset("combine combining combination merge merging fuse join".split())


def all_words() -> set[str]:
    out: set[str] = set()
    for group in (*ACTIONS.values(), *RELATIONS.values()):
        out |= group
    return out | GREETINGS | STOP_WORDS_CMD | START_WORDS_CMD | COMBINE_WORDS | INFO_VERBS


def stem(word: str) -> str:
    """A crude English stem ("deposits", "resting", "stacked", "gripped" -> "deposit", "rest",
    "stack", "grip"): a schema or a person uses whichever form of a verb comes to mind, and the
    lexicon cannot list every form."""
    base = word
    for suffix in ("ing", "ed", "es", "s"):
        if word.endswith(suffix) and len(word) - len(suffix) >= 3:
            if suffix == "s" and word.endswith(("ss", "us", "is")):
                break
            base = word[: -len(suffix)]
            if len(base) > 3 and base[-1] == base[-2] and base[-1] not in "aeiouls":
                base = base[:-1]  # "gripped" -> "grip", but "fill" stays "fill"
            break
    if len(base) > 3 and base.endswith("e"):
        base = base[:-1]  # "place", "placed", "placing" -> "plac"
    return base


@functools.cache
def _stems(group: frozenset[str]) -> frozenset[str]:
    return frozenset(stem(w) for w in group)


def in_group(token: str, group: frozenset[str]) -> bool:
    """Whether a token is one of a word group's words or another form of one of them."""
    return token in group or stem(token) in _stems(group)


def concepts_of(tokens: list[str], relations: bool = True) -> set[str]:
    out = {c for c, ws in ACTIONS.items() if any(in_group(t, ws) for t in tokens)}
    if relations:
        out |= {c for c, ws in RELATIONS.items() if any(t in ws for t in tokens)}
    return out
