"""Requests that move nothing: greetings, thanks, questions about the robot, its skills and
what it sees, and the stop/start commands."""

from __future__ import annotations

import re
from collections.abc import Callable

from shared.skill_schema import SkillSchema

from .. import lexicon
from ..control import is_stop_request
from ..grounding import Grounder
from ..text import STOPWORDS, english_words, split_camel
from .plans import Plan, call, describe, say


def control(toks: list[str]) -> Plan | None:
    content = [t for t in toks if t not in STOPWORDS]
    if (
        content
        and content[0] in lexicon.STOP_WORDS_CMD
        or toks[:2] == ["emergency", "stop"]
        or is_stop_request(" ".join(toks))  # the same rule the agent applies before any backend
    ):
        return Plan([call("StopRobot")], "control")
    if content and content[0] in lexicon.START_WORDS_CMD and len(content) <= 3:
        return Plan([call("StartRobot")], "control")
    return None


def conversation(
    toks: list[str], action_concepts: set[str], skills: dict[str, SkillSchema], grounder: Grounder
) -> Plan | None:
    first = toks[0]
    polite_request = first in ("can", "could", "would", "will") and len(toks) > 1 and toks[1] == "you"
    asks_info = (
        first in lexicon.QUESTION_WORDS
        or first in lexicon.INFO_VERBS
        or (
            first in ("are", "do", "does", "is")
            and len(toks) > 1
            and toks[1] in ("you", "it", "i", "we", "they", "this", "that", "there")
        )
        or (polite_request and len(toks) > 2 and toks[2] in lexicon.INFO_VERBS)
    )
    if first in lexicon.GREETINGS or toks[:2] in (
        ["good", "morning"],
        ["good", "evening"],
        ["good", "afternoon"],
    ):
        rest = [
            t
            for t in toks[1:]
            if t not in STOPWORDS and t not in ("there", "robot", "sara", "morning", "evening", "afternoon")
        ]
        if not rest or not action_concepts:
            return say("Hello! I am the robot arm. " + capabilities(skills), "message")
    if first in ("thanks", "thank", "cheers") or toks[:2] == ["thank", "you"]:
        return say("You are welcome.", "message")
    if not asks_info:
        return None
    joined = " ".join(toks)
    if any(
        w in toks for w in ("see", "detect", "detected", "visible", "table", "object", "objects")
    ) and not any(s.lower() in joined for s in skills):
        seen = ", ".join(grounder.names) or "nothing"
        return say(f"I can see: {seen}.", "message")
    for name, schema in skills.items():
        if name.lower() in joined.replace(" ", "") or " ".join(split_camel(name)[1:]) in joined:
            return say(f"{name}: {schema.explanation} It needs: {', '.join(schema.field_names)}.", "message")
    if "you" in toks or "yourself" in toks or not action_concepts:
        return say(
            "I am a robot arm that learns skills from a few demonstrations. " + capabilities(skills),
            "message",
        )
    return say(capabilities(skills) + " Tell me what to do, and with which objects.", "message")


def capabilities(skills: dict[str, SkillSchema]) -> str:
    if not skills:
        return "I have not learned any skills yet."
    return "I can " + "; ".join(describe(s) for s in skills.values()) + "."


def no_skill_text(skills: dict[str, SkillSchema]) -> str:
    return (
        "None of my skills does that, and I am not sure what exactly you would like me to do. "
        + capabilities(skills)
        + " Which of these do you mean, and with which objects?"
    )


#: The most frequent English function words. An English request, however short or misspelt,
#: nearly always has one or more; a request in another language has at most one by chance
#: ("a" in Portuguese, "in" in German).
ENGLISH_FUNCTION_WORDS = frozenset(
    """the a an this that these those it its to of on onto into in inside at with and or from for
    my your me us you i we please can could would is are be what which then up down off over
    under some all there here now""".split()
)

_LETTERS = re.compile(r"[^\W\d_]+(?:'[^\W\d_]+)?")

ENGLISH_ONLY = (
    "Sorry, I understand English only. Please tell me in English what to do, "
    "for example: put the cracker box on the coffee can."
)


def other_language(text: str, known: Callable[[str], bool]) -> bool:
    """Whether a request is written in a language other than English.

    The sentence model and the role rules read English only, so a request in German or Spanish
    would otherwise end as "no skill fits" (wrong: the person asked for something the robot may
    well do). A word is foreign-looking when it has letters outside ASCII or is neither an
    English word nor a word the planner knows (objects, actions, skills) nor a misspelling of
    one (``known``). Foreign: at least two such words, and no English function word ("the",
    "on", "into", ...), or at most one and such words make up 40 % of the request.
    """
    toks = [w.lower() for w in _LETTERS.findall(text)]
    if len(toks) < 2:
        return False
    english = english_words()
    foreign = [t for t in toks if not t.isascii() or (t not in english and not known(t))]
    function = sum(t in ENGLISH_FUNCTION_WORDS for t in toks)
    if len(foreign) < 2:
        return False
    return function == 0 or (function <= 1 and len(foreign) / len(toks) >= 0.4)
