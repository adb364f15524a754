"""Skill schemas: the YAML that tells the agent what a skill does and which objects it takes.

Format (thesis appendix B)::

    action_name: SkillGraspAndPlace
    explanation: >
      Grasp an object from the top and place it on another object.
    possible_fields:
      object_to_grasp: {type: str, description: "the object to pick up"}
      object_to_place: {type: str, description: "the object to put it on"}
    object_order: [self.object_to_grasp, self.object_to_place]

Validation applies the thesis' rules (Listing B.4: mandatory keys, ``Skill`` + CamelCase
name, non-empty explanation, snake_case fields of type ``str`` with descriptions,
``object_order`` entries ``self.<field>`` naming existing fields) plus the project's own:
the action name must be a safe file name (it is a directory under ``skills/``), no
unknown keys at any level, every field appears in ``object_order`` exactly once, and
sizes are bounded. Every failure raises :class:`SchemaError` naming the problem.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

REQUIRED_KEYS = ("action_name", "explanation", "possible_fields", "object_order")
OPTIONAL_KEYS = ("synonyms",)  # extra wording the offline planner may match on
FIELD_KEYS = ("type", "description")

MAX_NAME_LENGTH = 64
MAX_EXPLANATION_LENGTH = 4000
MAX_FIELDS = 8
#: A whole schema (YAML text): the explanation, 8 fields and synonyms fit in far less.
MAX_SCHEMA_CHARS = 64_000

_SKILL_NAME = re.compile(r"Skill[A-Z][a-zA-Z0-9]*")
_SNAKE = re.compile(r"[a-z]+(_[a-z0-9]+)*")


class SchemaError(ValueError):
    """A schema breaks a rule; the message says which."""


@dataclass(frozen=True)
class FieldSpec:
    name: str
    description: str
    type: str = "str"


@dataclass(frozen=True)
class SkillSchema:
    """A validated skill schema. ``fields`` is in ``object_order`` (= frame order)."""

    action_name: str
    explanation: str
    fields: tuple[FieldSpec, ...]
    synonyms: tuple[str, ...] = field(default=())

    @property
    def object_order(self) -> list[str]:
        return [f"self.{f.name}" for f in self.fields]

    @property
    def field_names(self) -> list[str]:
        return [f.name for f in self.fields]

    def field(self, name: str) -> FieldSpec:
        """A field by name, with or without the ``self.`` prefix."""
        bare = name[5:] if name.startswith("self.") else name
        for f in self.fields:
            if f.name == bare:
                return f
        raise SchemaError(
            f"skill {self.action_name} has no field {name!r} (fields: {', '.join(self.field_names)})"
        )

    def frame_index(self, name: str) -> int:
        return self.field_names.index(self.field(name).name)

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "action_name": self.action_name,
            "explanation": self.explanation,
            "possible_fields": {f.name: {"type": f.type, "description": f.description} for f in self.fields},
            "object_order": self.object_order,
        }
        if self.synonyms:
            out["synonyms"] = list(self.synonyms)
        return out

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False, allow_unicode=True, width=100)


def is_skill_name(name: str) -> bool:
    return bool(_SKILL_NAME.fullmatch(name)) and len(name) <= MAX_NAME_LENGTH


def validate_schema(data: Any) -> SkillSchema:
    """Check a parsed schema (a dict) against every rule; return the typed schema."""
    if not isinstance(data, dict):
        raise SchemaError(f"a schema must be a mapping, got {type(data).__name__}")
    unknown = [k for k in data if k not in REQUIRED_KEYS + OPTIONAL_KEYS]
    if unknown:
        raise SchemaError(
            f"unknown key(s) {', '.join(map(repr, unknown))}; "
            f"allowed: {', '.join(REQUIRED_KEYS + OPTIONAL_KEYS)}"
        )
    for key in REQUIRED_KEYS:
        if key not in data:
            raise SchemaError(f"missing mandatory field: {key}")

    name = data["action_name"]
    if not isinstance(name, str) or not _SKILL_NAME.fullmatch(name):
        raise SchemaError(
            f"action_name {name!r} must be CamelCase and start with 'Skill' (e.g. SkillGraspAndPlace)"
        )
    if len(name) > MAX_NAME_LENGTH:
        raise SchemaError(f"action_name is {len(name)} characters; at most {MAX_NAME_LENGTH}")

    explanation = data["explanation"]
    if not isinstance(explanation, str) or not explanation.strip():
        raise SchemaError("field 'explanation' must be a non-empty string")
    if len(explanation) > MAX_EXPLANATION_LENGTH:
        raise SchemaError(f"explanation is {len(explanation)} characters; at most {MAX_EXPLANATION_LENGTH}")

    pf = data["possible_fields"]
    if not isinstance(pf, dict) or not pf:
        raise SchemaError("field 'possible_fields' must be a non-empty mapping")
    if len(pf) > MAX_FIELDS:
        raise SchemaError(f"{len(pf)} possible_fields; at most {MAX_FIELDS}")
    specs: dict[str, FieldSpec] = {}
    for key, val in pf.items():
        if not isinstance(key, str) or not _SNAKE.fullmatch(key):
            raise SchemaError(f"possible_fields key {key!r} is not in snake_case")
        if not isinstance(val, dict):
            raise SchemaError(f"possible_fields[{key!r}] must be a mapping with 'type' and 'description'")
        bad = [k for k in val if k not in FIELD_KEYS]
        if bad:
            raise SchemaError(
                f"possible_fields[{key!r}] has unknown key(s) {', '.join(map(repr, bad))}; "
                "allowed: type, description"
            )
        if val.get("type") != "str":
            raise SchemaError(f"possible_fields[{key!r}]['type'] must be 'str'")
        desc = val.get("description")
        if not isinstance(desc, str) or not desc.strip():
            raise SchemaError(f"possible_fields[{key!r}]['description'] must be a non-empty string")
        specs[key] = FieldSpec(name=key, description=desc.strip())

    order = data["object_order"]
    if not isinstance(order, list) or not order:
        raise SchemaError("field 'object_order' must be a non-empty list")
    ordered: list[FieldSpec] = []
    for item in order:
        if not isinstance(item, str):
            raise SchemaError(f"object_order entry {item!r} is not a string")
        if not item.startswith("self."):
            raise SchemaError(f"object_order entry {item!r} must start with 'self.'")
        ref = item[len("self.") :]
        if ref not in specs:
            raise SchemaError(f"object_order entry {item!r} references unknown field {ref!r}")
        if any(f.name == ref for f in ordered):
            raise SchemaError(f"object_order lists {item!r} twice")
        ordered.append(specs[ref])
    missing = [k for k in specs if all(f.name != k for f in ordered)]
    if missing:
        raise SchemaError(f"possible_fields {', '.join(map(repr, missing))} missing from object_order")

    synonyms = data.get("synonyms", [])
    if not isinstance(synonyms, list) or not all(isinstance(s, str) and s.strip() for s in synonyms):
        raise SchemaError("field 'synonyms' must be a list of non-empty strings")

    return SkillSchema(
        action_name=name,
        explanation=" ".join(explanation.split()),
        fields=tuple(ordered),
        synonyms=tuple(s.strip() for s in synonyms),
    )


#: Deepest bracket nesting a YAML file of the library may have (a schema needs 2, skill.yaml 5).
MAX_YAML_NESTING = 64


def flow_nesting(text: str) -> int:
    """Deepest ``[``/``{`` nesting outside quotes: PyYAML recurses once per level and spends
    seconds on thousands of them before a RecursionError, so deep input is refused up front."""
    depth = deepest = 0
    quote = ""
    for ch in text:
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth = max(0, depth - 1)
    return deepest


def parse_schema(text: str) -> SkillSchema:
    """Parse YAML text and validate it (what a VLM's output goes through)."""
    if len(text) > MAX_SCHEMA_CHARS:
        raise SchemaError(f"the schema is {len(text)} characters; at most {MAX_SCHEMA_CHARS}")
    if flow_nesting(text) > MAX_YAML_NESTING:
        raise SchemaError("YAML parsing error: nested too deeply (a schema is a flat mapping)")
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise SchemaError(f"YAML parsing error: {exc}") from None
    except RecursionError:  # e.g. thousands of nested brackets: PyYAML recurses per level
        raise SchemaError("YAML parsing error: nested too deeply (a schema is a flat mapping)") from None
    return validate_schema(data)


def load_schema(path: str | Path) -> SkillSchema:
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise SchemaError(f"cannot read schema {p}: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise SchemaError(f"schema {p} is not UTF-8 text (byte {exc.start})") from None
    try:
        return parse_schema(text)
    except SchemaError as exc:
        raise SchemaError(f"{p}: {exc}") from None
