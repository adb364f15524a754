"""Schemas the engine makes itself: a default one when training got none, and the schema and
name of a combination."""

from __future__ import annotations

import re
from collections.abc import Sequence

from shared.skill_schema import (
    SkillSchema,
    validate_schema,
)

_SNAKE_BAD = re.compile(r"[^a-z0-9]+")


def default_schema(name: str, frame_names: Sequence[str]) -> SkillSchema:
    """A valid schema when none is given: fields ``object_1..P`` named after the demonstrations' objects."""
    pf = {}
    for i, fn in enumerate(frame_names):
        pf[f"object_{i + 1}"] = {
            "type": "str",
            "description": (
                f"The object used as frame {i + 1} (in the demonstrations: {fn}). "
                "Choose an object from the list of detected objects."
            ),
        }
    return validate_schema(
        {
            "action_name": name,
            "explanation": (
                f"A skill learned from demonstrations with {len(frame_names)} object(s), used in the order "
                + ", ".join(f"object_{i + 1}" for i in range(len(frame_names)))
                + ". No description was given when it was trained."
            ),
            "possible_fields": pf,
            "object_order": [f"self.object_{i + 1}" for i in range(len(frame_names))],
        }
    )


def _camel_stem(name: str) -> str:
    return name[5:] if name.startswith("Skill") else name


def combined_name(sources: Sequence[tuple[str, str]]) -> str:
    stems: list[str] = []
    for skill, _ in sources:
        st = _camel_stem(skill)
        if not stems or stems[-1] != st:
            stems.append(st)
    name = "Skill" + "Then".join(stems)
    return name[:64]


def combined_schema(name: str, parts: Sequence[tuple[SkillSchema, str]]) -> SkillSchema:
    """A schema for a combination: the chosen fields in order, descriptions and explanations merged."""
    pf: dict[str, dict[str, str]] = {}
    order = []
    sentences = []
    for schema, fld in parts:
        spec = schema.field(fld)
        key = spec.name
        k = 2
        while key in pf:
            key = f"{spec.name}_{k}"
            k += 1
        pf[key] = {"type": "str", "description": spec.description}
        order.append(f"self.{key}")
        sentences.append(f"from {schema.action_name} (its {spec.name}): {schema.explanation}")
    explanation = (
        "A combination of skills, used in this order. "
        + " Then, ".join(f"{i + 1}. {s}" for i, s in enumerate(sentences))
    )[:3990]
    return validate_schema(
        {"action_name": name, "explanation": explanation, "possible_fields": pf, "object_order": order}
    )
