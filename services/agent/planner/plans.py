"""What the planner answers: a :class:`Plan` of tool calls with its outcome, and the question
it asked (:class:`Pending`) when it needs an answer to finish."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from shared.messages import ToolCall
from shared.skill_schema import SkillSchema

from ..text import split_camel

Outcome = Literal["motion", "clarification", "message", "no_skill", "combination", "control", "failed"]


@dataclass
class Pending:
    """A question the planner asked and the plan it would finish with the answer."""

    kind: Literal["object", "skill"]
    skill: str | None = None
    assignment: dict[str, str] = field(default_factory=dict)
    field_name: str | None = None
    candidates: tuple[str, ...] = ()
    text: str = ""


@dataclass
class Plan:
    calls: list[ToolCall]
    outcome: Outcome
    pending: Pending | None = None
    scores: dict[str, float] = field(default_factory=dict)
    #: after CombineSkills: plan the same request again with the new skill
    replan_after_combine: bool = False
    #: an explicit combination that also asks for the task: that part of the request, planned
    #: with the new skill once CombineSkills created it ("... and check the ring" -> "check the ring")
    then: str | None = None


def call(name: str, **arguments: Any) -> ToolCall:
    return ToolCall(name=name, arguments=arguments)


def say(message: str, outcome: Outcome) -> Plan:
    return Plan([call("TellUserAMessage", message=message)], outcome)


def describe(schema: SkillSchema) -> str:
    words_ = [w for w in split_camel(schema.action_name) if w != "skill"]
    return " ".join(words_) + " (" + ", ".join(f.replace("_", " ") for f in schema.field_names) + ")"
