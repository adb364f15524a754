"""Where tool calls come from: the embedded offline planner or an OpenAI-compatible server.

Both implement :class:`Backend`: ``propose`` gives the tool calls for one attempt of a turn
(with the previous attempt's validation errors as feedback), ``record`` tells the backend what
the accepted calls did so the conversation history stays true, and ``handled`` tells it about a
request the agent answered without asking it (a stop, :mod:`.control`).
"""

from __future__ import annotations

import base64
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from shared.messages import SceneObject

from . import prompts
from .openai_client import ChatClient, ClientConfig, RawToolCall
from .planner import OfflinePlanner, Pending
from .planner.plans import say
from .tools import ToolRegistry
from .validation import Refusal


@dataclass
class TurnContext:
    text: str
    scene: Sequence[SceneObject]
    registry: ToolRegistry
    image_data_url: str | None = None
    attempt: int = 0
    max_attempts: int = 3
    feedback: list[tuple[RawToolCall, str]] = field(default_factory=list)  # (call, why it was rejected)
    #: what validation refused in this turn's earlier attempts, as data (tool, field, object)
    refusals: list[Refusal] = field(default_factory=list)
    continuation: bool = False  # planning again within the same turn (after CombineSkills)
    #: the skill CombineSkills just created, when this is the continuation after it
    combined: str | None = None


@dataclass
class Proposal:
    calls: list[RawToolCall]
    outcome: str | None = None  # the offline planner knows what kind of answer it gave
    replan_after_combine: bool = False
    text: str = ""  # any text the model wrote besides its tool calls
    #: the part of the request to plan with the new skill after a combination (offline planner)
    then: str | None = None


class Backend(Protocol):
    name: str

    def propose(self, ctx: TurnContext) -> Proposal: ...

    def record(self, results: list[tuple[RawToolCall, str]]) -> None: ...

    def handled(self, text: str, results: list[tuple[RawToolCall, str]]) -> None: ...

    def reset(self) -> None: ...


def image_data_url(image: bytes, mime: str = "image/png") -> str:
    """An image as a data URL, the way chat-completions servers take images."""
    return f"data:{mime};base64,{base64.b64encode(image).decode('ascii')}"


class OfflineBackend:
    """The embedded planner as a backend; it remembers the question it asked last.

    A second or third attempt uses what validation refused: an object refused for a field is
    excluded from that field (the planner takes the next fitting object, or asks which one
    when none is left), and a call refused as a whole is never proposed again; the person is
    told why instead.
    """

    name = "offline"

    def __init__(self, planner: OfflinePlanner | None = None) -> None:
        self.planner = planner or OfflinePlanner()
        self.pending: Pending | None = None

    def propose(self, ctx: TurnContext) -> Proposal:
        pending = None if ctx.continuation else self.pending
        exclude: dict[tuple[str, str], set[str]] = {}
        for r in ctx.refusals:
            if r.field and r.value:
                exclude.setdefault((r.tool, r.field), set()).add(r.value)
        if ctx.attempt and pending is not None and any(r.tool == pending.skill for r in ctx.refusals):
            pending = None  # the answer to the question did not fit: plan the request afresh
        skills = ctx.registry.skills
        chosen = ctx.continuation and ctx.combined in skills
        if chosen:
            # the rest of a combine(-and-run) request is for the skill just made: only it is offered
            skills = {str(ctx.combined): skills[str(ctx.combined)]}
        plan = self.planner.plan(
            ctx.text,
            skills,
            ctx.scene,
            pending=pending,
            allow_combine=not ctx.continuation,
            exclude={k: frozenset(v) for k, v in exclude.items()},
            chosen=chosen,
        )
        refused = {(raw.name, _key(raw.arguments)): why for raw, why in ctx.feedback}
        repeated = [refused[k] for k in ((c.name, _key(c.arguments)) for c in plan.calls) if k in refused]
        if repeated:  # the same call again would be refused again: say why instead
            plan = say(f"I cannot do that: {repeated[0]}.", "failed")
        calls = [RawToolCall(name=c.name, arguments=dict(c.arguments), source="offline") for c in plan.calls]
        if not ctx.continuation:
            self.pending = plan.pending
        return Proposal(
            calls=calls, outcome=plan.outcome, replan_after_combine=plan.replan_after_combine, then=plan.then
        )

    def record(self, results: list[tuple[RawToolCall, str]]) -> None:
        return None

    def handled(self, text: str, results: list[tuple[RawToolCall, str]]) -> None:
        self.pending = None  # a stop cancels the question asked before it

    def reset(self) -> None:
        self.pending = None


class OpenAIBackend:
    """Tool calls from an OpenAI-compatible chat-completions server, with the conversation history."""

    name = "openai"

    def __init__(
        self,
        config: ClientConfig | None = None,
        client: ChatClient | None = None,
        system_prompt: str = prompts.SYSTEM_PROMPT,
        max_history: int = 40,
    ) -> None:
        self.client = client or ChatClient(config or ClientConfig.from_env())
        self.system_prompt = system_prompt
        self.max_history = max_history
        self.history: list[dict[str, Any]] = []
        self._last_assistant: dict[str, Any] | None = None

    def _messages(self) -> list[dict[str, Any]]:
        """System prompt plus the recent history, cut only at a user turn (a tool result without
        the assistant call it answers is refused by servers)."""
        start = max(0, len(self.history) - self.max_history)
        while start < len(self.history) and self.history[start]["role"] != "user":
            start += 1
        if start >= len(self.history) and self.history:  # one turn longer than the window: keep it whole
            start = max(i for i, m in enumerate(self.history) if m["role"] == "user")
        return [{"role": "system", "content": self.system_prompt}] + self.history[start:]

    def propose(self, ctx: TurnContext) -> Proposal:
        if ctx.attempt == 0 and not ctx.continuation:
            text = f"{ctx.text}\n\n{prompts.scene_text(ctx.scene)}"
            if ctx.image_data_url:
                content: Any = [
                    {"type": "text", "text": text},
                    {"type": "image_url", "image_url": {"url": ctx.image_data_url}},
                ]
            else:
                content = text
            self.history.append({"role": "user", "content": content})
        elif ctx.feedback:
            self._add_feedback(ctx)
        result = self.client.chat(self._messages(), tools=ctx.registry.openai_tools())
        calls = result.tool_calls
        for i, c in enumerate(calls):
            if c.id is None:
                c.id = f"call_{len(self.history)}_{i}"
        self._last_assistant = {"role": "assistant", "content": result.content or None}
        if calls:
            self._last_assistant["tool_calls"] = [
                {
                    "id": c.id,
                    "type": "function",
                    "function": {
                        "name": c.name,
                        "arguments": c.arguments if isinstance(c.arguments, str) else _json(c.arguments),
                    },
                }
                for c in calls
            ]
        return Proposal(calls=calls, text=result.content)

    def _add_feedback(self, ctx: TurnContext) -> None:
        if self._last_assistant is not None:
            self.history.append(self._last_assistant)
            self._last_assistant = None
        rejected = {c.id: err for c, err in ctx.feedback if c.id}
        last = self.history[-1] if self.history else {}
        if last.get("tool_calls"):
            for tc in last["tool_calls"]:
                err = rejected.get(tc["id"], "not run because another call of this answer was rejected")
                self.history.append(
                    {
                        "role": "tool",
                        "tool_call_id": tc["id"],
                        "content": prompts.retry_text(err, ctx.attempt - 1, ctx.max_attempts),
                    }
                )
        else:
            err = "; ".join(e for _, e in ctx.feedback)
            self.history.append(
                {"role": "user", "content": prompts.retry_text(err, ctx.attempt - 1, ctx.max_attempts)}
            )

    def handled(self, text: str, results: list[tuple[RawToolCall, str]]) -> None:
        """A request answered without the model (a stop): the history shows it as if the model
        had made these calls, so a later turn sees that the robot was stopped."""
        self._last_assistant = None
        ids = [c.id or f"call_{len(self.history)}_{i}" for i, (c, _) in enumerate(results)]
        self.history.append({"role": "user", "content": text})
        self.history.append(
            {
                "role": "assistant",
                "content": None,
                "tool_calls": [
                    {
                        "id": tc_id,
                        "type": "function",
                        "function": {"name": c.name, "arguments": _json(c.arguments or {})},
                    }
                    for tc_id, (c, _) in zip(ids, results, strict=True)
                ],
            }
        )
        for tc_id, (_, outcome) in zip(ids, results, strict=True):
            self.history.append({"role": "tool", "tool_call_id": tc_id, "content": outcome})

    def record(self, results: list[tuple[RawToolCall, str]]) -> None:
        if self._last_assistant is not None:
            self.history.append(self._last_assistant)
            self._last_assistant = None
        for call, outcome in results:
            self.history.append({"role": "tool", "tool_call_id": call.id or "", "content": outcome})

    def reset(self) -> None:
        self.history.clear()
        self._last_assistant = None


def _key(arguments: Any) -> str:
    """A call's arguments as one comparable string (dicts by sorted keys, anything else as is)."""
    if isinstance(arguments, dict):
        return _json(dict(sorted(arguments.items())))
    return str(arguments)


def _json(value: Any) -> str:
    import json

    return json.dumps(value, ensure_ascii=False)
