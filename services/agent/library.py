"""The agent's view of the skill library: the schemas under ``skills/<SkillName>/schema.yaml``.

The agent needs only the schemas (they become its dynamic tools); models, predictions and
combinations belong to the skill engine. Reading the folder directly keeps the offline path
(``skillweave say --library DIR``) free of any running service.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from pathlib import Path

from shared.skill_schema import SchemaError, SkillSchema, load_schema

log = logging.getLogger(__name__)


def load_library(directory: str | os.PathLike[str], strict: bool = False) -> dict[str, SkillSchema]:
    """Every valid schema under ``directory`` keyed by action name.

    A broken schema is skipped with a warning (one bad skill must not take the robot's whole
    vocabulary down) unless ``strict``, where it raises :class:`SchemaError`. A schema whose
    action name differs from its folder name is rejected: the folder is how the skill engine
    finds the model.
    """
    root = Path(directory)
    if not root.is_dir():
        raise SchemaError(f"skill library {root} is not a directory")
    out: dict[str, SkillSchema] = {}
    for path in sorted(root.glob("*/schema.yaml")):
        try:
            schema = load_schema(path)
            if schema.action_name != path.parent.name:
                raise SchemaError(
                    f"{path}: action_name {schema.action_name!r} differs from its folder {path.parent.name!r}"
                )
        except SchemaError as exc:
            if strict:
                raise
            log.warning("skipping skill: %s", exc)
            continue
        out[schema.action_name] = schema
    return out


def schemas_by_name(schemas: Iterable[SkillSchema]) -> dict[str, SkillSchema]:
    return {s.action_name: s for s in schemas}
