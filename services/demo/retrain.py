"""``skillweave retrain --from recordings/``: rebuild the skill library from the event log alone.

Why it is possible: the recordings hold every fact a skill was made of — each demonstration
(``DemonstrationRecorded``: poses, gripper, frames), each training (``SkillTrained``: the skill
name, the episodes in the order they were used and every hyper-parameter), each combination
(``SkillCombined``: sources in frame order, whether covariance manipulation was applied) and each
schema (``SchemaGenerated``). Training is deterministic for given demonstrations and
hyper-parameters (seeded mixture initialisation), so the rebuilt skills predict what the
originals predicted.

When the log holds demonstrations but no ``SkillTrained`` event (recordings made without the
skills service), one skill per task is trained with the engine's defaults and the demo's skill
names.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


class RetrainError(RuntimeError):
    """The recordings cannot rebuild the library (none found, an episode missing, a bad schema)."""


@dataclass
class RetrainReport:
    library: str
    trained: list[dict[str, Any]] = field(default_factory=list)
    combined: list[dict[str, Any]] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"rebuilt {len(self.trained) + len(self.combined)} skill(s) into {self.library}"]
        for t in self.trained:
            out.append(
                f"  trained  {t['name']} from {t['n_demos']} demonstration(s)"
                f"{' with its generated schema' if t['schema'] else ''}"
            )
        for c in self.combined:
            out.append(
                f"  combined {c['name']} from {', '.join(':'.join(s) for s in c['sources'])}"
                f" (manipulation {'on' if c['manipulated'] else 'off'})"
            )
        for s in self.skipped:
            out.append(f"  skipped  {s}")
        return out

    def to_json(self) -> dict[str, Any]:
        return {
            "library": self.library,
            "trained": self.trained,
            "combined": self.combined,
            "skipped": self.skipped,
        }


def read_log(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> list[tuple[float, Any]]:
    """Every demonstration, training, combination and schema event, in log-time order."""
    from shared.eventlog import read_messages, recording_files
    from shared.messages import DemonstrationRecorded, SchemaGenerated, SkillCombined, SkillTrained

    types = [DemonstrationRecorded.TYPE, SkillTrained.TYPE, SkillCombined.TYPE, SchemaGenerated.TYPE]
    try:
        files = recording_files(paths)
    except FileNotFoundError as exc:
        raise RetrainError(str(exc)) from None
    if not files:
        raise RetrainError(f"no .mcap recordings under {paths}")
    events: list[tuple[float, Any]] = []
    seen: set[str] = set()
    for f in files:
        for logged in read_messages(f, types=types):
            ident = logged.envelope.id
            if ident in seen:  # the same envelope recorded twice (e.g. a repaired copy)
                continue
            seen.add(ident)
            events.append((logged.log_time, logged.message))
    events.sort(key=lambda e: e[0])
    return events


def retrain(
    source: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    library: str | os.PathLike[str] | None = None,
    overwrite: bool = False,
    progress: Callable[[str], None] | None = None,
) -> RetrainReport:
    from services.skills.errors import SkillError
    from services.skills.library import SkillLibrary, combine_skills, train_skill
    from services.skills.recordings import demo_from_event
    from services.skills.schema import SchemaError, parse_schema
    from shared.messages import DemonstrationRecorded, SchemaGenerated, SkillCombined, SkillTrained

    say = progress or (lambda _m: None)
    lib = SkillLibrary(Path(library) if library is not None else None)
    events = read_log(source)
    demos: dict[str, DemonstrationRecorded] = {}
    schemas: dict[str, str] = {}
    for _, ev in events:
        if isinstance(ev, DemonstrationRecorded):
            demos[ev.episode_id] = ev
        elif isinstance(ev, SchemaGenerated):
            schemas[ev.skill] = ev.schema_yaml  # the latest schema of a skill wins
    if not demos:
        raise RetrainError(f"the recordings in {source} hold no DemonstrationRecorded event")
    report = RetrainReport(str(lib.path))

    def schema_of(name: str) -> Any:
        text = schemas.get(name)
        if text is None:
            return None
        try:
            return parse_schema(text)
        except SchemaError as exc:
            raise RetrainError(f"the recorded schema of {name} is invalid: {exc}") from None

    trainings = [ev for _, ev in events if isinstance(ev, (SkillTrained, SkillCombined))]
    if not any(isinstance(ev, SkillTrained) for ev in trainings):
        from services.demo.inproc import SKILL_OF_TASK

        by_task: dict[str, list[str]] = {}
        for ep, d in demos.items():
            by_task.setdefault(d.task, []).append(ep)
        trainings = [
            SkillTrained(
                name=SKILL_OF_TASK.get(task, "Skill" + task.title().replace("_", "")),
                n_demos=len(eps),
                episodes=eps,
                hyper={},
            )
            for task, eps in by_task.items()
        ] + [ev for ev in trainings if isinstance(ev, SkillCombined)]
    done: set[str] = set()
    for ev in trainings:
        if isinstance(ev, SkillTrained):
            missing = [e for e in ev.episodes if e not in demos]
            if missing:
                raise RetrainError(
                    f"{ev.name} was trained on episode(s) {', '.join(missing)}, which the recordings lack"
                )
            data = [demo_from_event(demos[e], label=f"episode {e}") for e in ev.episodes]
            sch = schema_of(ev.name)
            try:
                train_skill(
                    lib,
                    ev.name,
                    data,
                    schema=sch,
                    overwrite=overwrite or ev.name in done,
                    provenance={
                        "source": {
                            "retrained_from": [str(s) for s in _as_list(source)],
                            "episodes": list(ev.episodes),
                        }
                    },
                    **dict(ev.hyper),
                )
            except (SkillError, SchemaError) as exc:
                raise RetrainError(f"could not retrain {ev.name}: {exc}") from None
            done.add(ev.name)
            report.trained.append({"name": ev.name, "n_demos": len(data), "schema": sch is not None})
            say(f"retrained {ev.name} from {len(data)} demonstration(s)")
        else:
            sch = schema_of(ev.name)
            sources = [(str(s), str(f)) for s, f in ev.sources]
            try:
                combine_skills(
                    lib,
                    sources,
                    name=ev.name,
                    manipulate="on" if ev.manipulated else "off",
                    schema=sch,
                    overwrite=overwrite or ev.name in done,
                )
            except (SkillError, SchemaError) as exc:
                raise RetrainError(f"could not rebuild the combination {ev.name}: {exc}") from None
            done.add(ev.name)
            report.combined.append({"name": ev.name, "sources": sources, "manipulated": ev.manipulated})
            say(f"rebuilt {ev.name} from {len(sources)} frame(s)")
    return report


def _as_list(source: Any) -> list[Any]:
    if isinstance(source, (str, os.PathLike)):
        return [source]
    return list(source)
