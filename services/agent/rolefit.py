"""Which objects can play a skill's role: the role's kind, from its demonstrations and its schema.

Validation used to accept any detected object for any field, so a small model's
``SkillInsertRing(measurement_unit="cracker_box")`` moved the robot. A role now has a *kind*:
catalogue attributes (``shared/objects.yaml``) an object must have to play it, taken from

- the demonstrations: the classes that played the role when the skill was taught (the skill
  library records them, ``skill.yaml``'s ``frames[].name``). The role needs what those classes
  have in common of :data:`TAUGHT_KINDS`: a role taught with a cracker box takes any
  ``graspable`` object (skills generalise to other objects of a fitting kind, as the thesis
  relies on), a role taught with the ring measurement unit takes only a ``fixed`` one;
- the schema: a field whose name or description names a kind ("the container the contents
  are poured into") needs it (:data:`SCHEMA_KIND_WORDS`).

A role with neither (a schema with no library behind it, an object class the catalogue does not
know) accepts any object: what cannot be judged is not refused.
"""

from __future__ import annotations

import logging
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from shared import objects as catalogue
from shared.skill_schema import SkillSchema

log = logging.getLogger(__name__)

#: Attributes a role's demonstrations pass on: whether the object is loose or a fixture.
TAUGHT_KINDS = ("graspable", "fixed")
#: Words in a field's name or description that name a kind, and the attribute they mean.
SCHEMA_KIND_WORDS = {
    "container": "container",
    "containers": "container",
    "graspable": "graspable",
    "fixture": "fixed",
    "fixed": "fixed",
}
_WORD = re.compile(r"[a-z]+")
_INSTANCE = re.compile(r"^(.*[a-z])_\d+$")

#: ``skill -> field -> catalogue classes that played it in the demonstrations``.
Taught = dict[str, dict[str, tuple[str, ...]]]


def catalogue_class(name: str) -> str | None:
    """The catalogue class of an object or scene name (``master_chef_can_2`` -> ``master_chef_can``)."""
    n = name.strip().lower()
    if n in catalogue.CATALOGUE:
        return n
    m = _INSTANCE.match(n)
    if m and m.group(1) in catalogue.CATALOGUE:
        return m.group(1)
    return None


def kinds_of(object_class: str) -> frozenset[str] | None:
    """The catalogue attributes of a class; ``None`` for a class the catalogue does not know."""
    cls = catalogue_class(object_class)
    if cls is None:
        return None
    return frozenset(catalogue.CATALOGUE[cls].attributes)


@dataclass(frozen=True)
class RoleKind:
    """What an object needs to play one field of one skill, and where each need comes from."""

    skill: str
    field: str
    taught: tuple[str, ...]  # classes the role was demonstrated with
    from_taught: frozenset[str]  # kinds all of them share (of TAUGHT_KINDS)
    from_schema: frozenset[str]  # kinds the schema's field names

    @property
    def needs(self) -> frozenset[str]:
        return self.from_taught | self.from_schema

    def misfit(self, object_class: str) -> str | None:
        """Why an object of ``object_class`` cannot play this role, or ``None`` when it can."""
        have = kinds_of(object_class)
        if have is None or not self.needs:
            return None
        lacking = sorted(self.needs - have)
        if not lacking:
            return None
        why = []
        for kind in lacking:
            if kind in self.from_schema:
                why.append(f"the schema asks for a {_kind_text(kind)} object")
            else:
                taught = " and ".join(self.taught)
                why.append(f"it was taught with {taught} ({_kind_text(kind)})")
        what = ", ".join(sorted(have & set(TAUGHT_KINDS + ("container",)))) or "none of these kinds"
        cls = catalogue_class(object_class)
        nots = " or ".join(map(_kind_text, lacking))
        reasons = "; ".join(why)
        role = f"{self.skill}'s {self.field}"
        return f"{cls} cannot be {role}: {reasons}, and {cls} is not {nots} (it is {what})"


def _kind_text(kind: str) -> str:
    return {"fixed": "fixed (a fixture)"}.get(kind, kind)


def role_kind(schema: SkillSchema, field: str, taught: Iterable[str] = ()) -> RoleKind:
    """The kind of ``schema``'s ``field`` from the classes it was taught with and its own words."""
    spec = schema.field(field)
    words = _WORD.findall((spec.name.replace("_", " ") + " " + spec.description).lower())
    from_schema = frozenset(SCHEMA_KIND_WORDS[w] for w in words if w in SCHEMA_KIND_WORDS)
    classes = tuple(dict.fromkeys(c for c in (catalogue_class(t) for t in taught) if c))
    shared: frozenset[str] = frozenset()
    if classes:
        sets = [kinds_of(c) or frozenset() for c in classes]
        shared = frozenset.intersection(*sets) & frozenset(TAUGHT_KINDS)
    return RoleKind(schema.action_name, spec.name, classes, shared, from_schema)


def taught_classes(info: Mapping[str, Any], schema: SkillSchema) -> dict[str, tuple[str, ...]]:
    """Field -> classes it was taught with, from a skill's ``skill.yaml`` (as the skill library
    writes it: ``frames: [{field: self.x, name: cracker_box}, ...]`` and each demonstration's
    ``frames`` in object order)."""
    out: dict[str, list[str]] = {f: [] for f in schema.field_names}
    for fr in info.get("frames") or []:
        if isinstance(fr, Mapping) and isinstance(fr.get("field"), str) and isinstance(fr.get("name"), str):
            f = fr["field"][5:] if fr["field"].startswith("self.") else fr["field"]
            if f in out:
                out[f].append(fr["name"])
    for demo in info.get("demonstrations") or []:
        frames = demo.get("frames") if isinstance(demo, Mapping) else None
        if not isinstance(frames, list) or len(frames) != len(schema.field_names):
            continue
        for f, fr in zip(schema.field_names, frames, strict=True):
            if isinstance(fr, Mapping) and isinstance(fr.get("name"), str):
                out[f].append(fr["name"])
    return {f: tuple(dict.fromkeys(v)) for f, v in out.items() if v}


def load_taught(directory: str | Path, schemas: Mapping[str, SkillSchema]) -> Taught:
    """What each skill of the library folder was taught with (skills without a readable
    ``skill.yaml``, e.g. a folder of schemas only, are left out: their roles fit by schema)."""
    root = Path(directory)
    out: Taught = {}
    for name, schema in schemas.items():
        path = root / name / "skill.yaml"
        if not path.is_file():
            continue
        try:
            info = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            log.warning("cannot read %s for its demonstrations' objects: %s", path, exc)
            continue
        if isinstance(info, Mapping):
            classes = taught_classes(info, schema)
            if classes:
                out[name] = classes
    return out
