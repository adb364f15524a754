"""Rebuild the skill library from the event log alone (the library is a materialised view).

The recorder keeps every bus event in MCAP files. Replaying, in log order,
``SkillTrained`` (train on the ``DemonstrationRecorded`` episodes it names, with its
hyper-parameters and schema), ``SkillCombined`` (combine the named frames, manipulated or
not, with its schema), ``SchemaGenerated`` (a newer schema for an existing skill) and
``SkillDeleted`` reproduces the library: training is deterministic, so a rebuilt skill
predicts exactly what the original did. Skills trained from the command line without the
bus leave no events and are not rebuilt (their provenance is in their skill.yaml).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.messages import (
    DemonstrationRecorded,
    SchemaGenerated,
    SkillCombined,
    SkillDeleted,
    SkillTrained,
)

from .errors import DemonstrationError, SkillError
from .library import SkillLibrary, combine_skills, train_skill
from .recordings import demo_from_event
from .schema import SchemaError, parse_schema

log = logging.getLogger("skillweave.skills.rebuild")

EVENT_TYPES = (
    DemonstrationRecorded.TYPE,
    SkillTrained.TYPE,
    SkillCombined.TYPE,
    SkillDeleted.TYPE,
    SchemaGenerated.TYPE,
)
_TRAIN_PARAMS = {
    "n_components",
    "n_points",
    "lam",
    "lam_c",
    "kernel",
    "length_scale",
    "kernel_variance",
    "samples_per_demo",
    "cov_shrinkage",
    "reg_covar",
    "max_iter",
    "tol",
    "gmm_init",
    "seed",
}


@dataclass
class RebuildReport:
    trained: list[str] = field(default_factory=list)
    combined: list[str] = field(default_factory=list)
    deleted: list[str] = field(default_factory=list)
    schemas_updated: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)  # (skill, why)

    def to_dict(self) -> dict[str, Any]:
        return {
            "trained": self.trained,
            "combined": self.combined,
            "deleted": self.deleted,
            "schemas_updated": self.schemas_updated,
            "failed": [list(f) for f in self.failed],
        }


def _events(paths: Iterable[str | os.PathLike[str]]) -> list[tuple[float, int, Any]]:
    from shared.eventlog import read_messages, recording_files

    try:
        files = recording_files(list(paths))
    except FileNotFoundError as exc:
        raise DemonstrationError(str(exc)) from None
    out: list[tuple[float, int, Any]] = []
    seen: set[str] = set()
    for path in files:
        for logged in read_messages(path, types=EVENT_TYPES):
            ident = logged.envelope.id
            if ident in seen:  # the same event in a file and its repaired copy
                continue
            seen.add(ident)
            out.append((logged.log_time, len(out), logged.message))
    out.sort(key=lambda x: (x[0], x[1]))
    return out


def rebuild_library(
    recordings: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    library: SkillLibrary | str | Path | None,
) -> RebuildReport:
    """Replay the skill events of the recordings into ``library`` (existing skills of the same
    name are replaced). A skill that cannot be rebuilt (e.g. its demonstrations are missing) is
    reported in ``failed`` and the replay goes on."""
    lib = library if isinstance(library, SkillLibrary) else SkillLibrary(library)
    if isinstance(recordings, (str, os.PathLike)):
        recordings = [recordings]
    events = _events(recordings)
    demos = {e.episode_id: e for _, _, e in events if isinstance(e, DemonstrationRecorded)}
    report = RebuildReport()
    for _, _, ev in events:
        try:
            if isinstance(ev, SkillTrained):
                missing = [eid for eid in ev.episodes if eid not in demos]
                if not ev.episodes or missing:
                    raise DemonstrationError(
                        f"demonstrations of episode(s) {', '.join(missing) or '(none named)'} "
                        "are not in the recordings"
                    )
                params = {k: v for k, v in ev.hyper.items() if k in _TRAIN_PARAMS}
                schema = parse_schema(ev.schema_yaml) if ev.schema_yaml else None
                train_skill(
                    lib,
                    ev.name,
                    [demo_from_event(demos[eid], f"episode {eid}") for eid in ev.episodes],
                    schema=schema,
                    overwrite=True,
                    provenance={"source": {"rebuilt_from_events": True}},
                    **params,
                )
                report.trained.append(ev.name)
            elif isinstance(ev, SkillCombined):
                schema = parse_schema(ev.schema_yaml) if ev.schema_yaml else None
                combine_skills(
                    lib,
                    [(s, f) for s, f in ev.sources],
                    name=ev.name,
                    manipulate="on" if ev.manipulated else "off",
                    schema=schema,
                    overwrite=True,
                )
                report.combined.append(ev.name)
            elif isinstance(ev, SchemaGenerated):
                if lib.exists(ev.skill):
                    skill = lib.load(ev.skill)
                    new = parse_schema(ev.schema_yaml)
                    if (
                        new.action_name == skill.name
                        and len(new.fields) == skill.n_frames
                        and new != skill.schema
                    ):
                        skill.schema = new
                        lib.save(skill, overwrite=True)
                        report.schemas_updated.append(ev.skill)
            elif isinstance(ev, SkillDeleted):
                if lib.exists(ev.name):
                    lib.delete(ev.name)
                report.deleted.append(ev.name)
        except (SkillError, SchemaError) as exc:
            name = getattr(ev, "name", getattr(ev, "skill", "?"))
            log.warning("could not rebuild %s: %s", name, exc)
            report.failed.append((str(name), str(exc)))
    return report
