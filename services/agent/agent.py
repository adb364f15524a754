"""One conversation: a request in, validated tool calls out, and what they did.

Each request starts a perception -> tool call -> prediction -> execution cycle (thesis 4.3).
The backend proposes tool calls; each is validated (:mod:`.validation`) and a rejected
attempt goes back with the reason, three attempts in all, after which the person is told
what went wrong. Accepted calls act through a :class:`~.executor.RobotPort` when one is
given (without one, e.g. ``skillweave say --scene --skills``, nothing moves and the calls are
only reported). A combination adds the new skill as a tool at once, and a request that also
asks for the task ("combine A's grasp with B's insertion and check the ring", or an implicit
combination) goes on with it in the same turn: the new skill's call is validated and
role-checked like any other, then run. ``confirm`` is asked before anything that moves the robot.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from shared.messages import HiddenTable, SceneObject, ToolCall
from shared.skill_schema import SchemaError, SkillSchema, parse_schema

from .backends import Backend, Proposal, TurnContext, image_data_url
from .control import is_small_talk, is_stop_request
from .executor import ACCEPTED, EXECUTED, PortError, RobotPort, run_skill
from .hidden import hidden_note
from .openai_client import BackendError, RawToolCall
from .schema_gen import SchemaGenerationError, SchemaGenerator
from .tools import STATIC_TOOLS, ToolRegistry
from .validation import CompatCheck, Refusal, ToolValidationError, ValidatedCall, validate_call

log = logging.getLogger(__name__)

#: ``events(kind, payload)``: "CommandReceived" / "ToolCallMade" facts for the event log.
EventSink = Callable[[str, dict[str, Any]], None]
#: ``confirm(question) -> bool``: ask the person before motion.
Confirm = Callable[[str], bool]


@dataclass
class TurnResult:
    tool_calls: list[ToolCall] = field(default_factory=list)
    messages: list[str] = field(default_factory=list)
    executed: list[dict[str, Any]] = field(default_factory=list)
    outcome: str = "message"
    attempts: int = 0
    rejected: list[str] = field(default_factory=list)  # validation errors of rejected attempts

    @property
    def failed(self) -> bool:
        """Whether the turn failed: planning gave up, or an action (a motion, stop, start) did not
        happen as asked. A reply says ``ok`` only when this is false."""
        return self.outcome == "failed" or any(e.get("status") == "failed" for e in self.executed)

    def to_json(self) -> dict[str, Any]:
        return {
            "tool_calls": [c.model_dump() for c in self.tool_calls],
            "messages": self.messages,
            "outcome": self.outcome,
            "executed": self.executed,
            "attempts": self.attempts,
            "rejected": self.rejected,
        }


class Agent:
    def __init__(
        self,
        backend: Backend,
        registry: ToolRegistry,
        port: RobotPort | None = None,
        compat: CompatCheck | None = None,
        schema_generator: SchemaGenerator | None = None,
        max_attempts: int = 3,
        confirm: Confirm | None = None,
        events: EventSink | None = None,
        session: str = "default",
    ) -> None:
        self.backend = backend
        self.registry = registry
        self.port = port
        self.compat = compat if compat is not None else (_port_compat(port) if port is not None else None)
        self.schema_generator = schema_generator or SchemaGenerator()
        self.max_attempts = max_attempts
        self.confirm = confirm
        self.events = events
        self.session = session
        self.history: list[tuple[str, TurnResult]] = []
        self._hidden: HiddenTable | None = None  # of the request being planned

    # -- one request ------------------------------------------------------------------------
    def say(
        self,
        text: str,
        scene: Sequence[SceneObject] | None = None,
        image: bytes | None = None,
        dry_run: bool = False,
        wait: bool = True,
        hidden: HiddenTable | None = None,
    ) -> TurnResult:
        """Plan and act on one request. ``wait=False``: a motion is reported once the robot has
        accepted it ("still running") instead of when it has finished. ``hidden``: the table
        the camera could not see (with a captured scene, the port's ``hidden`` of it)."""
        self._emit("CommandReceived", {"text": text, "session": self.session})
        result = TurnResult()
        if is_stop_request(text):  # before any backend, and before perception: nothing may delay it
            self._stop_now(text, result)
            return self._done(text, result)
        if scene is None:
            if self.port is None:
                scene = []
            else:
                try:
                    scene, image = self.port.capture_scene(include_image=self.backend.name != "offline")
                    if hidden is None:
                        hidden = getattr(self.port, "hidden", None)
                except PortError as exc:
                    result.messages.append(f"I cannot see the table right now: {exc}")
                    result.outcome = "failed"
                    return self._done(text, result)
        ctx = TurnContext(
            text=text,
            scene=list(scene),
            registry=self.registry,
            image_data_url=image_data_url(image) if image else None,
            max_attempts=self.max_attempts,
        )
        self._hidden = hidden
        self._turn(ctx, result, dry_run, wait)
        return self._done(text, result)

    def _stop_now(self, text: str, result: TurnResult) -> None:
        """StopRobot for a request whose intent is to stop (:func:`~.control.is_stop_request`):
        no model is asked, so no model can answer it with a motion or be too slow to answer."""
        call = ValidatedCall(ToolCall(name="StopRobot", arguments={}))
        self._emit("ToolCallMade", {"call": call.call.model_dump(), "attempt": 0, "valid": True})
        result.tool_calls.append(call.call)
        result.outcome = "control"
        outcome = self._act(call, TurnContext(text=text, scene=[], registry=self.registry), result, False)
        handled = getattr(self.backend, "handled", None)
        if handled is not None:  # the backend's history stays true: the person asked, the robot stopped
            handled(text, [(RawToolCall(name="StopRobot", arguments={}, id="stop_0"), outcome)])

    def _done(self, text: str, result: TurnResult) -> TurnResult:
        self.history.append((text, result))
        return result

    def _turn(self, ctx: TurnContext, result: TurnResult, dry_run: bool, wait: bool = True) -> None:
        accepted = self._propose_valid(ctx, result)
        if accepted is None:
            return
        proposal, valid = accepted
        note = None if ctx.continuation else hidden_note(ctx.text, ctx.scene, self._hidden)
        if note is not None:
            if any(c.name in self.registry.skills for _, c in valid):
                # the object meant may be one the camera cannot see: ask instead of moving
                seen = ", ".join(o.name for o in ctx.scene) or "nothing"
                result.messages.append(
                    f"{note} Which one do you mean? I can see: {seen}. If it is hidden, "
                    "move it (or the arm) into view and ask again."
                )
                result.outcome = "clarification"
                return
        if proposal.outcome and not ctx.continuation:
            result.outcome = proposal.outcome
        elif not ctx.continuation:
            result.outcome = _outcome_of(valid)
        records: list[tuple[RawToolCall, str]] = []
        combined: str | None = None
        for raw, call in valid:
            result.tool_calls.append(call.call)
            outcome = self._act(call, ctx, result, dry_run, wait)
            records.append((raw, outcome))
            if call.name == "CombineSkills" and outcome.startswith("created "):
                combined = outcome.split()[1]
        self.backend.record(records)
        if note is not None:  # after what was said: "I cannot see the mug ... It may be hidden ..."
            result.messages.append(note)
        if (
            combined
            and not ctx.continuation
            and (proposal.replan_after_combine or self.backend.name != "offline")
        ):
            # the same request goes on with the new skill among the tools (the offline planner:
            # the part of the request after the combination, "... and check the ring"); its call
            # is validated and role-checked like any other
            again = TurnContext(
                text=proposal.then or ctx.text,
                scene=ctx.scene,
                registry=self.registry,
                image_data_url=ctx.image_data_url,
                max_attempts=self.max_attempts,
                continuation=True,
                combined=combined,
            )
            if not any(c.name == combined for _, c in valid):
                self._turn(again, result, dry_run, wait)

    def _propose_valid(
        self, ctx: TurnContext, result: TurnResult
    ) -> tuple[Proposal, list[tuple[RawToolCall, ValidatedCall]]] | None:
        last_error = ""
        for attempt in range(self.max_attempts):
            ctx.attempt = attempt
            result.attempts += 1
            try:
                proposal = self.backend.propose(ctx)
            except BackendError as exc:
                result.messages.append(f"I cannot reach my language model: {exc}")
                result.outcome = "failed"
                return None
            errors: list[tuple[RawToolCall, str]] = []
            refusals: list[Refusal] = []
            valid: list[tuple[RawToolCall, ValidatedCall]] = []
            if not proposal.calls:
                errors.append(
                    (
                        RawToolCall(name="", arguments=None),
                        "the answer contained no tool call; answer only with tool calls",
                    )
                )
            small_talk = is_small_talk(ctx.text)
            for raw in proposal.calls:
                try:
                    vc = validate_call(raw.name, raw.arguments, self.registry, ctx.scene, self.compat)
                    if small_talk and (vc.moves_robot or vc.name == "CombineSkills"):
                        raise ToolValidationError(
                            f"the person only greeted or thanked; {vc.name} would act, so answer with "
                            "TellUserAMessage instead"
                        )
                    valid.append((raw, vc))
                    self._emit(
                        "ToolCallMade", {"call": vc.call.model_dump(), "attempt": attempt + 1, "valid": True}
                    )
                except ToolValidationError as exc:
                    errors.append((raw, str(exc)))
                    refusals.append(Refusal(raw.name, exc.field, exc.value, str(exc)))
                    self._emit(
                        "ToolCallMade",
                        {
                            "call": {"name": raw.name or "?", "arguments": _jsonable(raw.arguments)},
                            "attempt": attempt + 1,
                            "valid": False,
                            "error": str(exc),
                        },
                    )
            if not errors:
                return proposal, valid
            last_error = "; ".join(e for _, e in errors)
            result.rejected.append(last_error)
            log.info("attempt %d rejected: %s", attempt + 1, last_error)
            ctx.feedback = errors
            ctx.refusals.extend(refusals)  # every refusal of this turn: a retry leaves them all out
        result.messages.append(
            f"Sorry, I could not work out a valid action after {self.max_attempts} attempts. "
            f"The last problem was: {last_error}"
        )
        result.outcome = "failed"
        return None

    # -- acting -----------------------------------------------------------------------------
    def _act(
        self, call: ValidatedCall, ctx: TurnContext, result: TurnResult, dry_run: bool, wait: bool = True
    ) -> str:
        args = call.call.arguments
        if call.name == "TellUserAMessage":
            result.messages.append(args["message"])
            return "said"
        if call.name == "NoToolsAvailable":
            result.messages.append(args["why_cannot_do_anything"])
            return "said"
        if call.name == "StopRobot":
            return self._port_call(result, "stop", lambda p: p.stop(), "stopped")
        if call.name == "StartRobot":
            if not self._confirmed("start the robot", result):
                return "the person declined"
            return self._port_call(result, "start", lambda p: p.start(), "started")
        if call.name == "CombineSkills":
            return self._combine(call, result)
        # a skill
        objects = ", ".join(f"{k}={v}" for k, v in args.items())
        if not dry_run and not self._confirmed(f"run {call.name} with {objects}", result):
            return "the person declined"
        if self.port is None:
            result.executed.append(
                {
                    "skill": call.name,
                    "frames": [o.name for o in call.frames],
                    "status": "not executed (no robot connection)",
                }
            )
            result.messages.append(
                f"I would run {call.name} with {objects}; no robot is connected, so nothing moved."
            )
            return f"{call.name} chosen; no robot connected"
        try:
            record = run_skill(self.port, call.name, call.objects, dry_run, wait=wait)
        except PortError as exc:
            result.messages.append(f"I could not carry out {call.name}: {exc}")
            result.executed.append({**exc.details, "skill": call.name, "status": "failed", "error": str(exc)})
            return f"failed: {exc}"
        result.executed.append(record)
        status = str(record.get("status", ""))
        if dry_run:
            result.messages.append(f"Planned: {call.name} with {objects}.")
        elif status == EXECUTED:  # "Done" only for a motion the robot reported finished
            result.messages.append(f"Done: {call.name} with {objects}.")
        elif status == ACCEPTED:
            result.messages.append(
                f"Started {call.name} with {objects}: the robot accepted it and is still moving "
                f"(execution {record.get('execution_id')})."
            )
        else:
            result.messages.append(f"{call.name} with {objects}: {status or 'no outcome reported'}.")
        return status or "done"

    def _confirmed(self, what: str, result: TurnResult) -> bool:
        if self.confirm is None:
            return True
        if self.confirm(f"I am about to {what}. Go ahead?"):
            return True
        result.messages.append("Okay, I will not do that.")
        return False

    def _port_call(
        self, result: TurnResult, verb: str, fn: Callable[[RobotPort], dict[str, Any]], done: str
    ) -> str:
        if self.port is None:
            result.executed.append({"action": verb, "status": "not sent (no robot connection)"})
            return f"{done} (no robot connected)"
        try:
            reply = fn(self.port)
        except PortError as exc:
            result.messages.append(f"I could not {verb} the robot: {exc}")
            result.executed.append({"action": verb, "status": "failed", "error": str(exc)})
            return f"failed: {exc}"
        result.executed.append({"action": verb, **reply})
        return done

    def _combine(self, call: ValidatedCall, result: TurnResult) -> str:
        sources = [(self.registry.skills[s], f) for s, f in call.sources]
        try:
            generated = self.schema_generator.combine(sources, taken=list(self.registry.skills))
        except (SchemaGenerationError, SchemaError) as exc:
            result.messages.append(f"I could not describe the combined skill: {exc}")
            return f"failed: {exc}"
        schema = generated.schema
        self._emit(
            "SchemaGenerated",
            {
                "skill": schema.action_name,
                "schema_yaml": schema.to_yaml(),
                "attempts": generated.attempts,
                "backend": generated.backend,
            },
        )
        if self.port is not None:
            try:
                reply = self.port.combine(call.sources, schema.action_name, schema.to_yaml())
            except PortError as exc:
                result.messages.append(f"The skill engine could not combine the skills: {exc}")
                return f"failed: {exc}"
            if reply.get("schema_yaml"):
                try:
                    schema = parse_schema(reply["schema_yaml"])
                except SchemaError:
                    pass
            result.executed.append({"action": "combine", "skill": schema.action_name, **reply})
            note = ""
        else:
            result.executed.append(
                {
                    "action": "combine",
                    "skill": schema.action_name,
                    "status": "schema only (no skill engine connected)",
                }
            )
            note = " (only as a tool here: no skill engine is connected to train it)"
        if call.compat is not None:
            result.executed[-1]["compatibility"] = {k: call.compat.get(k) for k in ("verdict", "reasons")}
        # the new skill's roles were taught where its sources' were: frame i is source i's field
        taught = {
            f: self.registry.taught.get(src, {}).get(fld[5:] if fld.startswith("self.") else fld, ())
            for f, (src, fld) in zip(schema.field_names, call.sources, strict=False)
        }
        self.registry.add(schema, taught=taught)
        parts = " and ".join(f"{f} of {s}" for s, f in call.sources)
        result.messages.append(
            f"None of my skills did this on its own, so I combined {parts} into {schema.action_name}{note}."
        )
        fields = ", ".join(schema.field_names)
        return (
            f"created {schema.action_name} with fields {fields}; it is a tool now: if the request also "
            f"asks for the task, call {schema.action_name} with the objects it names, otherwise tell "
            "the person the skill is ready"
        )

    def _emit(self, kind: str, payload: dict[str, Any]) -> None:
        if self.events is not None:
            try:
                self.events(kind, payload)
            except Exception:  # noqa: BLE001 - the event log must never break a conversation
                log.exception("event sink failed for %s", kind)


def _port_compat(port: RobotPort) -> CompatCheck:
    """The skill engine's compatibility check; an engine that cannot analyse the frames rejects them."""

    def check(sources: list[tuple[str, str]]) -> dict[str, Any]:
        try:
            return port.check_compat(sources)
        except PortError as exc:
            reasons = [f"the skill engine says: {exc}"]
            return {"verdict": "incompatible", "compatible": False, "reasons": reasons}

    return check


def _outcome_of(valid: list[tuple[RawToolCall, ValidatedCall]]) -> str:
    names = [v.name for _, v in valid]
    if "CombineSkills" in names:
        return "combination"
    if any(n not in STATIC_TOOLS for n in names):
        return "motion"
    if any(n in ("StopRobot", "StartRobot") for n in names):
        return "control"
    if "NoToolsAvailable" in names:
        return "no_skill"
    return "message"


def _jsonable(value: Any) -> Any:
    if isinstance(value, (dict, list, str, int, float, bool)) or value is None:
        return value
    return str(value)


def registry_from(schemas: dict[str, SkillSchema]) -> ToolRegistry:
    return ToolRegistry(schemas.values())
