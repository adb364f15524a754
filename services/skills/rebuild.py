"""Rebuild the skill library from the event log alone (the library is a materialised view).

One implementation behind both ``skillweave retrain --from recordings/`` (the documented
command) and its alias ``skillweave skills rebuild --from recordings/``.

Why it is possible: the recorder keeps every bus event in MCAP files, and they hold every
fact a skill was made of. Replaying, in log order,

* ``SkillTrained`` — train on the ``DemonstrationRecorded`` episodes it names, in that order,
  with its hyper-parameters and schema (the event's own schema, else the latest
  ``SchemaGenerated`` of that skill);
* ``SkillCombined`` — combine the named frames, covariance manipulation on or off as recorded,
  with its schema;
* ``SchemaGenerated`` — a newer schema for an existing skill;
* ``SkillDeleted`` — remove the skill;

reproduces the library: training is deterministic (seeded mixture initialisation), so a
rebuilt skill predicts what the original predicted. When the log holds demonstrations but no
``SkillTrained`` event (recordings made without the skills service), one skill per task is
trained with the engine's defaults and named ``Skill`` + the task in CamelCase
(``grasp_and_place`` → ``SkillGraspAndPlace``). Skills trained from the command line without
the bus leave no events and are not rebuilt (their provenance is in their skill.yaml).

A skill the replay would write that already exists in the target library is refused before
anything is written unless ``overwrite``; a skill that cannot be rebuilt (its demonstrations
are missing, its schema is invalid) is reported in ``failed`` and the replay goes on.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable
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
from shared.skill_schema import SchemaError, SkillSchema, parse_schema

from .errors import DemonstrationError, SkillError
from .library import SkillLibrary, combine_skills, train_skill
from .recordings import demo_from_event, event_problem

log = logging.getLogger("skillweave.skills.rebuild")

EVENT_TYPES = (
    DemonstrationRecorded.TYPE,
    SkillTrained.TYPE,
    SkillCombined.TYPE,
    SkillDeleted.TYPE,
    SchemaGenerated.TYPE,
)
#: The :class:`TPKMP` parameters a ``SkillTrained.hyper`` may carry (anything else is ignored).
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

Source = str | os.PathLike[str] | Iterable[str | os.PathLike[str]]


class RebuildError(DemonstrationError):
    """The recordings cannot rebuild the library at all (none found, no demonstration in them,
    or a skill the replay would write already exists and ``overwrite`` is off)."""


@dataclass
class RebuildReport:
    """What the replay did. ``trained`` / ``combined`` list skill names in replay order;
    ``details`` holds, per name, how it was made (demonstration count and schema, or sources
    and manipulation)."""

    library: str = ""
    trained: list[str] = field(default_factory=list)
    combined: list[str] = field(default_factory=list)
    deleted: list[str] = field(default_factory=list)
    schemas_updated: list[str] = field(default_factory=list)
    failed: list[tuple[str, str]] = field(default_factory=list)  # (skill, why)
    details: dict[str, dict[str, Any]] = field(default_factory=dict)
    #: recordings left out: unreadable files and untrusted or impossible demonstrations
    skipped: list[tuple[str, str]] = field(default_factory=list)  # (file or "episode ID", why)

    def lines(self) -> list[str]:
        out = [f"rebuilt {len(self.trained) + len(self.combined)} skill(s) into {self.library}"]
        for name in self.trained:
            d = self.details[name]
            out.append(
                f"  trained  {name} from {d['n_demos']} demonstration(s)"
                f"{' with its recorded schema' if d['schema'] else ''}"
            )
        for name in self.combined:
            d = self.details[name]
            out.append(
                f"  combined {name} from {', '.join(':'.join(s) for s in d['sources'])}"
                f" (manipulation {'on' if d['manipulated'] else 'off'})"
            )
        for name in self.schemas_updated:
            out.append(f"  schema   {name} updated to its latest SchemaGenerated")
        for name in self.deleted:
            out.append(f"  deleted  {name}")
        for name, why in self.failed:
            out.append(f"  FAILED   {name}: {why}")
        for what, why in self.skipped:
            out.append(f"  SKIPPED  {what}: {why}")
        return out

    def to_dict(self) -> dict[str, Any]:
        return {
            "library": self.library,
            "trained": [{"name": n} | self.details[n] for n in self.trained],
            "combined": [{"name": n} | self.details[n] for n in self.combined],
            "deleted": self.deleted,
            "schemas_updated": self.schemas_updated,
            "failed": [list(f) for f in self.failed],
            "skipped": [list(f) for f in self.skipped],
        }


def read_events(paths: Source, skipped: list[tuple[str, str]] | None = None) -> list[Any]:
    """Every skill-relevant event of the recordings, in log-time order (duplicates dropped).

    Distrustful, like :mod:`services.skills.recordings`: a file that cannot be read is left
    out, and a ``DemonstrationRecorded`` not sent by the robot or physically impossible is
    dropped; each goes into ``skipped`` as ``(what, why)`` and the rest is still replayed.
    """
    from shared.eventlog import read_merged, recording_files

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = list(paths)
    left_out = skipped if skipped is not None else []
    try:
        files = recording_files(paths)
    except FileNotFoundError as exc:
        raise RebuildError(str(exc)) from None
    if not files:
        raise RebuildError(f"no .mcap recordings under {', '.join(str(p) for p in paths)}")
    events: list[Any] = []
    rejected: dict[str, str] = {}
    for logged in read_merged(files, types=EVENT_TYPES, skipped=left_out):
        message = logged.message
        if isinstance(message, DemonstrationRecorded):
            problem = event_problem(message, logged.envelope.source)
            if problem is not None:
                log.warning("rejecting episode %s: %s", message.episode_id, problem)
                rejected[message.episode_id] = problem
                continue
        events.append(message)
    kept = {ev.episode_id for ev in events if isinstance(ev, DemonstrationRecorded)}
    left_out += [(f"episode {eid}", why) for eid, why in rejected.items() if eid not in kept]
    return events


def default_skill_name(task: str) -> str:
    """``grasp_and_place`` → ``SkillGraspAndPlace`` (the demo's names for its tasks)."""
    return "Skill" + "".join(part.capitalize() for part in task.split("_") if part)


def _replay_plan(events: list[Any], demos: dict[str, DemonstrationRecorded]) -> list[Any]:
    """The events to replay; without any ``SkillTrained``, one training per recorded task."""
    if any(isinstance(ev, SkillTrained) for ev in events):
        return [ev for ev in events if not isinstance(ev, DemonstrationRecorded)]
    by_task: dict[str, list[str]] = {}
    for episode, demo in demos.items():
        by_task.setdefault(demo.task, []).append(episode)
    fallback: list[Any] = [
        SkillTrained(name=default_skill_name(task), n_demos=len(eps), episodes=eps, hyper={})
        for task, eps in by_task.items()
    ]
    return fallback + [ev for ev in events if not isinstance(ev, DemonstrationRecorded)]


def rebuild_library(
    recordings: Source,
    library: SkillLibrary | str | os.PathLike[str] | None,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
) -> RebuildReport:
    """Replay the skill events of ``recordings`` (folders or .mcap files) into ``library``.

    Raises :class:`RebuildError` when nothing can be rebuilt (no recordings, no demonstration)
    or, unless ``overwrite``, when a skill the replay writes already exists in ``library``.
    A single skill that cannot be rebuilt is reported in ``failed`` and the replay goes on.
    """
    say = progress or (lambda _m: None)
    lib = (
        library
        if isinstance(library, SkillLibrary)
        else SkillLibrary(Path(library) if library is not None else None)
    )
    sources = [recordings] if isinstance(recordings, (str, os.PathLike)) else list(recordings)
    sources_label = [str(s) for s in sources]
    skipped: list[tuple[str, str]] = []
    events = read_events(sources, skipped)
    demos = {e.episode_id: e for e in events if isinstance(e, DemonstrationRecorded)}
    if not demos:
        raise RebuildError(
            f"the recordings in {', '.join(sources_label)} hold no DemonstrationRecorded event to train on"
            + (f" ({'; '.join(f'{w}: {y}' for w, y in skipped)})" if skipped else "")
        )
    plan = _replay_plan(events, demos)
    if not overwrite:
        written = sorted({ev.name for ev in plan if isinstance(ev, (SkillTrained, SkillCombined))})
        clash = [n for n in written if lib.exists(n)]
        if clash:
            raise RebuildError(
                f"skill(s) {', '.join(clash)} already exists in {lib.path}; pass --overwrite to replace"
            )
    latest_schema: dict[str, str] = {}
    for ev in events:
        if isinstance(ev, SchemaGenerated):
            latest_schema[ev.skill] = ev.schema_yaml

    def schema_for(name: str, recorded: str | None) -> SkillSchema | None:
        text = recorded or latest_schema.get(name)
        return parse_schema(text) if text else None

    report = RebuildReport(library=str(lib.path), skipped=skipped)
    rejected = {w[len("episode ") :]: why for w, why in skipped if w.startswith("episode ")}
    for ev in plan:
        try:
            if isinstance(ev, SkillTrained):
                missing = [eid for eid in ev.episodes if eid not in demos]
                refused = [
                    f"episode {eid} was rejected: {rejected[eid]}" for eid in missing if eid in rejected
                ]
                if refused:
                    raise DemonstrationError("; ".join(refused))
                if not ev.episodes or missing:
                    raise DemonstrationError(
                        f"demonstrations of episode(s) {', '.join(missing) or '(none named)'} "
                        "are not in the recordings"
                    )
                params = {k: v for k, v in ev.hyper.items() if k in _TRAIN_PARAMS}
                schema = schema_for(ev.name, ev.schema_yaml)
                data = [demo_from_event(demos[eid], f"episode {eid}") for eid in ev.episodes]
                train_skill(
                    lib,
                    ev.name,
                    data,
                    schema=schema,
                    overwrite=True,  # clashes with the library were refused above
                    provenance={"source": {"rebuilt_from": sources_label, "episodes": list(ev.episodes)}},
                    **params,
                )
                _record(report.trained, ev.name)
                report.details[ev.name] = {"n_demos": len(data), "schema": schema is not None}
                say(f"retrained {ev.name} from {len(data)} demonstration(s)")
            elif isinstance(ev, SkillCombined):
                schema = schema_for(ev.name, ev.schema_yaml)
                frames = [(str(s), str(f)) for s, f in ev.sources]
                combine_skills(
                    lib,
                    frames,
                    name=ev.name,
                    manipulate="on" if ev.manipulated else "off",
                    schema=schema,
                    overwrite=True,
                )
                _record(report.combined, ev.name)
                report.details[ev.name] = {"sources": frames, "manipulated": ev.manipulated}
                say(f"rebuilt {ev.name} from {len(frames)} frame(s)")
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
                        _record(report.schemas_updated, ev.skill)
            elif isinstance(ev, SkillDeleted):
                if lib.exists(ev.name):
                    lib.delete(ev.name)
                report.deleted.append(ev.name)
                say(f"deleted {ev.name}")
        except (SkillError, SchemaError) as exc:
            name = getattr(ev, "name", getattr(ev, "skill", "?"))
            log.warning("could not rebuild %s: %s", name, exc)
            report.failed.append((str(name), str(exc)))
    return report


def _record(names: list[str], name: str) -> None:
    """Keep a name once, at its latest position (a skill trained twice is listed once)."""
    if name in names:
        names.remove(name)
    names.append(name)
