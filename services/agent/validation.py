"""Checking a tool call before anything acts on it (thesis 4.1.2: up to three attempts).

A call is checked for its shape (known tool, arguments of the right type, no unknown
arguments), then for meaning: each object it names must be in the current scene and must
name exactly one detected object, a skill may not use one object for two roles, each object
must be able to play its role (:mod:`.rolefit`: the kind of object the role was taught with,
and the kind its schema names), and CombineSkills must name existing skills, existing
fields, two different skills, and pass the skill engine's compatibility check. The error text
goes back to the model verbatim, so it says what was wrong and what would be right.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from pydantic import ValidationError

from shared.messages import SceneObject, ToolCall

from .grounding import Grounder
from .rolefit import role_kind
from .tools import STATIC_TOOLS, ToolRegistry

#: ``compat(sources) -> report``: the skill engine's analysis (``verdict``: "compatible" |
#: "needs_manipulation" | "incompatible", ``reasons``) or ``compatible: bool``.
CompatCheck = Callable[[list[tuple[str, str]]], dict[str, Any]]


class ToolValidationError(ValueError):
    """A tool call that must not run; the message is what the model is told.

    ``field`` and ``value`` name the argument that was refused, where one was (an object that is
    not detected or cannot play its role): a planner's next attempt can leave that object out."""

    def __init__(self, message: str, field: str | None = None, value: str | None = None) -> None:
        super().__init__(message)
        self.field = field
        self.value = value


@dataclass(frozen=True)
class Refusal:
    """One refused call of an attempt, as data: the tool, the refused argument (if one), why."""

    tool: str
    field: str | None
    value: str | None
    reason: str


@dataclass
class ValidatedCall:
    """A call that passed every check, with what acting on it needs."""

    call: ToolCall  # arguments normalised (exact scene names)
    #: a skill's objects by role (its schema's fields, in object_order): what the skill engine
    #: matches to its frames by name
    objects: dict[str, SceneObject] = field(default_factory=dict)
    sources: list[tuple[str, str]] = field(default_factory=list)  # CombineSkills: (skill, self.field)
    compat: dict[str, Any] | None = None

    @property
    def name(self) -> str:
        return self.call.name

    @property
    def frames(self) -> list[SceneObject]:
        """The skill's objects in object_order (what a person reads; the engine takes ``objects``)."""
        return list(self.objects.values())

    @property
    def moves_robot(self) -> bool:
        return self.call.name not in STATIC_TOOLS or self.call.name == "StartRobot"


def _pydantic_reason(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        loc = ".".join(str(x) for x in err.get("loc", ())) or "arguments"
        parts.append(f"{loc}: {err.get('msg')}")
    return "; ".join(parts)


def parse_arguments(raw: Any) -> dict[str, Any]:
    """Tool arguments as a dict; servers send a JSON string, some a dict; anything else is an error."""
    if raw is None or raw == "":
        return {}
    if isinstance(raw, dict):
        return raw
    if isinstance(raw, str):
        try:
            value = json.loads(raw)
        except json.JSONDecodeError as exc:
            raise ToolValidationError(
                f"the arguments are not valid JSON ({exc.msg} at character {exc.pos}): {raw[:200]!r}"
            ) from None
        if not isinstance(value, dict):
            raise ToolValidationError(f"the arguments must be a JSON object, got {type(value).__name__}")
        return value
    raise ToolValidationError(f"the arguments must be a JSON object, got {type(raw).__name__}")


def validate_call(
    name: str,
    arguments: Any,
    registry: ToolRegistry,
    scene: Sequence[SceneObject],
    compat: CompatCheck | None = None,
) -> ValidatedCall:
    """Check one call; raises :class:`ToolValidationError` saying why it cannot run."""
    args = parse_arguments(arguments)
    try:
        model = registry.model(name)
    except KeyError:
        raise ToolValidationError(
            f"there is no tool {name!r}; available tools: {', '.join(registry.names())}"
        ) from None
    try:
        parsed = model.model_validate(args)
    except ValidationError as exc:
        raise ToolValidationError(f"invalid arguments for {name}: {_pydantic_reason(exc)}") from None

    if name == "CombineSkills":
        return _validate_combine(parsed.model_dump(), registry, compat)
    if name in STATIC_TOOLS:
        return ValidatedCall(ToolCall(name=name, arguments=parsed.model_dump()))

    schema = registry.skills[name]
    grounder = Grounder(scene)
    detected = ", ".join(grounder.names) or "nothing"
    resolved: dict[str, str] = {}
    for f in schema.fields:
        value = getattr(parsed, f.name)
        hits = grounder.resolve_name(value)
        if not hits:
            raise ToolValidationError(
                f"{f.name}={value!r} is not a detected object; detected objects: {detected}",
                field=f.name,
                value=str(value),
            )
        if len(hits) > 1:
            raise ToolValidationError(
                f"{f.name}={value!r} could mean {' or '.join(hits)}; name one of them exactly"
            )
        resolved[f.name] = hits[0]
    seen: dict[str, str] = {}
    for fname, obj in resolved.items():
        if obj in seen:
            raise ToolValidationError(
                f"{fname} and {seen[obj]} are both {obj}; each role needs its own object"
            )
        seen[obj] = fname
    by_name = {o.name: o for o in scene}
    objects = {f.name: by_name[resolved[f.name]] for f in schema.fields}  # role -> object
    taught = registry.taught.get(name, {})
    for f in schema.fields:
        kind = role_kind(schema, f.name, taught.get(f.name, ()))
        player = objects[f.name]
        why = kind.misfit(player.object_class or player.name)
        if why is not None:
            fitting = [o.name for o in scene if kind.misfit(o.object_class or o.name) is None]
            options = ", ".join(n for n in fitting if n not in resolved.values()) or "none is detected"
            raise ToolValidationError(
                f"{f.name}={player.name!r} cannot play that role: {why}; detected objects that fit "
                f"{f.name}: {options}",
                field=f.name,
                value=player.name,
            )
    return ValidatedCall(ToolCall(name=name, arguments=resolved), objects=objects)


def _validate_combine(
    args: dict[str, Any], registry: ToolRegistry, compat: CompatCheck | None
) -> ValidatedCall:
    combo: dict[str, str] = args["combination_dict"]
    skills = registry.skills
    sources: list[tuple[str, str]] = []
    for skill, fld in combo.items():
        if skill not in skills:
            raise ToolValidationError(
                f"CombineSkills: there is no skill {skill!r}; skills: {', '.join(skills) or 'none'}"
            )
        bare = fld[5:] if fld.startswith("self.") else fld
        if bare not in skills[skill].field_names:
            options = ", ".join(skills[skill].object_order)
            raise ToolValidationError(f"CombineSkills: {skill} has no field {fld!r}; its fields: {options}")
        sources.append((skill, f"self.{bare}"))
    report: dict[str, Any] | None = None
    if compat is not None:
        report = compat(sources)
        verdict = report.get("verdict")
        ok = report.get("compatible", verdict != "incompatible" if verdict is not None else False)
        if not ok:
            reasons = report.get("reasons") or [
                report.get("error") or "the skill engine reports them incompatible"
            ]
            raise ToolValidationError(
                "CombineSkills: these frames cannot be combined: " + "; ".join(map(str, reasons))
            )
    return ValidatedCall(
        ToolCall(name="CombineSkills", arguments={"combination_dict": dict(sources)}),
        sources=sources,
        compat=report,
    )
