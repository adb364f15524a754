"""Writing skill schemas (thesis 4.4.2, B.2): for a new skill, and for a combination of skills.

Schema generation runs on its own model connection, with its own system prompt and history,
separate from the conversation. Every draft goes through the schema rules
(:func:`shared.skill_schema.parse_schema`); a rejected draft goes back to the model with
the reason, up to three attempts in all. The offline generator needs no model: a combined
schema is built deterministically from the sources' schemas, a new skill's schema from the
name, description and fields given on the command line.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from shared.skill_schema import SchemaError, SkillSchema, parse_schema, validate_schema

from . import prompts
from .backends import image_data_url
from .openai_client import BackendError, ChatClient
from .text import split_camel, words


class SchemaGenerationError(RuntimeError):
    """No valid schema came out (after all attempts); ``attempts`` lists each draft's problem."""

    def __init__(self, message: str, attempts: Sequence[str] = ()) -> None:
        super().__init__(message)
        self.attempts = list(attempts)


@dataclass
class GeneratedSchema:
    schema: SkillSchema
    attempts: int
    backend: str


def strip_fences(text: str) -> str:
    """Models like to wrap YAML in a code fence despite being asked not to."""
    text = text.strip()
    m = re.match(r"^```[a-zA-Z]*\s*\n(.*?)\n?```\s*$", text, flags=re.DOTALL)
    return m.group(1) if m else text


def _camel(text: str) -> str:
    return "".join(w.capitalize() for w in words(text) if w.isalnum())


# -- offline ----------------------------------------------------------------------------------


def schema_from_description(name: str, description: str, fields: Sequence[tuple[str, str]]) -> SkillSchema:
    """A new skill's schema from what the person typed; the same rules as any generated schema.

    ``name`` may be given as "insert peg" or "SkillInsertPeg"; fields as (name, description).
    """
    action = name if name.startswith("Skill") else "Skill" + _camel(name)
    if not fields:
        raise SchemaError("a skill needs at least one object field (--field NAME:DESCRIPTION)")
    data = {
        "action_name": action,
        "explanation": description,
        "possible_fields": {"_".join(words(f)): {"type": "str", "description": d} for f, d in fields},
        "object_order": ["self." + "_".join(words(f)) for f, _ in fields],
    }
    return validate_schema(data)


def _first_sentence(text: str) -> str:
    s = re.split(r"(?<=[.!?])\s+", text.strip())
    keep = [x for x in s if "assume" not in x.lower() and "already" not in x.lower()]
    return (keep or s)[0].rstrip(".")


def combined_name(sources: Sequence[tuple[SkillSchema, str]], taken: Sequence[str] = ()) -> str:
    """A name from the sources: the first skill's first action, the last skill's last action."""
    parts: list[str] = []
    for i, (schema, _) in enumerate(sources):
        w = [x for x in split_camel(schema.action_name) if x != "skill"]
        if "and" in w:
            w = w[: w.index("and")] if i == 0 else w[len(w) - w[::-1].index("and") :]
        parts.append("".join(x.capitalize() for x in w))
    name = "Skill" + "And".join(parts)
    if name in taken:
        name = "Skill" + "Then".join(
            "".join(x.capitalize() for x in split_camel(s.action_name)[1:]) for s, _ in sources
        )
    base, k = name, 2
    while name in taken:
        name, k = f"{base}{k}", k + 1
    return name[:64]


def combine_schemas(
    sources: Sequence[tuple[SkillSchema, str]], name: str | None = None, taken: Sequence[str] = ()
) -> SkillSchema:
    """The combined skill's schema, deterministically: the chosen fields in order, merged texts."""
    if len(sources) < 2:
        raise SchemaError("a combination needs at least two (skill, field) sources")
    fields: dict[str, dict[str, str]] = {}
    steps = []
    for schema, fld in sources:
        spec = schema.field(fld)
        key = spec.name
        k = 2
        while key in fields:
            key, k = f"{spec.name}_{k}", k + 1
        fields[key] = {"type": "str", "description": spec.description}
        steps.append(
            f"the {key.replace('_', ' ')} is handled as in {schema.action_name} "
            f"({_first_sentence(schema.explanation).lower()})"
        )
    explanation = (
        "A skill combined from "
        + " and ".join(s.action_name for s, _ in sources)
        + ": first "
        + "; then ".join(steps)
        + "."
    )
    data: dict[str, Any] = {
        "action_name": name or combined_name(sources, taken),
        "explanation": explanation,
        "possible_fields": fields,
        "object_order": [f"self.{k}" for k in fields],
    }
    return validate_schema(data)


# -- with a model -------------------------------------------------------------------------------


class SchemaGenerator:
    """Schema drafts from a model on a connection of their own, checked and retried.

    ``client`` None -> offline only (combination and description paths work, images do not).
    """

    def __init__(self, client: ChatClient | None = None, max_attempts: int = 3) -> None:
        self.client = client
        self.max_attempts = max_attempts

    @property
    def backend(self) -> str:
        return "openai" if self.client is not None else "offline"

    def from_images(
        self, images: Sequence[bytes], hint: str = "", mime: str = "image/png"
    ) -> GeneratedSchema:
        if self.client is None:
            raise SchemaGenerationError(
                "a schema from images needs a vision-language model "
                "(--backend openai --base-url ... --model ...)"
            )
        if not images:
            raise SchemaGenerationError("no images given")
        content: list[dict[str, Any]] = [{"type": "text", "text": hint or "Write the schema of this skill."}]
        content += [{"type": "image_url", "image_url": {"url": image_data_url(b, mime)}} for b in images]
        return self._draft(prompts.SCHEMA_FROM_IMAGES, content)

    def combine(
        self, sources: Sequence[tuple[SkillSchema, str]], taken: Sequence[str] = ()
    ) -> GeneratedSchema:
        if self.client is None:
            return GeneratedSchema(combine_schemas(sources, taken=taken), attempts=1, backend="offline")
        lines = []
        for i, (schema, fld) in enumerate(sources, 1):
            lines.append(
                f"Source skill {i} (use its field self.{schema.field(fld).name}):\n{schema.to_yaml()}"
            )
        return self._draft(prompts.SCHEMA_FROM_COMBINATION, "\n".join(lines), taken=taken)

    def _draft(self, system: str, content: Any, taken: Sequence[str] = ()) -> GeneratedSchema:
        assert self.client is not None
        messages: list[dict[str, Any]] = [
            {"role": "system", "content": system},
            {"role": "user", "content": content},
        ]
        problems: list[str] = []
        for attempt in range(1, self.max_attempts + 1):
            try:
                reply = self.client.chat(messages)
            except BackendError as exc:
                raise SchemaGenerationError(f"schema generation failed: {exc}", problems) from exc
            text = strip_fences(reply.content)
            try:
                schema = parse_schema(text)
                if schema.action_name in taken:
                    raise SchemaError(
                        f"a skill called {schema.action_name} exists already; choose another name"
                    )
                return GeneratedSchema(schema, attempts=attempt, backend="openai")
            except SchemaError as exc:
                problems.append(str(exc))
                messages += [
                    {"role": "assistant", "content": reply.content},
                    {
                        "role": "user",
                        "content": f"That YAML is not valid: {exc}. Answer with the corrected YAML only.",
                    },
                ]
        raise SchemaGenerationError(
            f"no valid schema after {self.max_attempts} attempts; last problem: {problems[-1]}", problems
        )
