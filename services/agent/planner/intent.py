"""Requests that move nothing: greetings, thanks, questions about the robot, its skills and
what it sees, and the stop/start commands."""

from __future__ import annotations

from shared.skill_schema import SkillSchema

from .. import lexicon
from ..grounding import Grounder
from ..text import STOPWORDS, split_camel
from .plans import Plan, call, describe, say


def control(toks: list[str]) -> Plan | None:
    content = [t for t in toks if t not in STOPWORDS]
    if content and content[0] in lexicon.STOP_WORDS_CMD or toks[:2] == ["emergency", "stop"]:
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
