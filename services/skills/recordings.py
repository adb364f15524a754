"""Demonstrations from MCAP episode recordings (``skillweave skills train --from REC.mcap``, ``retrain``).

Each demonstration episode written by the recorder holds a ``DemonstrationRecorded`` event
(end-effector poses, gripper, task, episode id and the scene at its start, whose objects the skill
engine turns into the task's frames: :mod:`services.skills.scene_frames`; recordings of older
robots carry the frames themselves, and are read as they are). This
module finds them in files or directories and turns them into validated
:class:`~services.skills.tpkmp.Demonstration` objects, distrusting what it reads:

* a file that cannot be read (a corrupt zstd chunk, not an MCAP at all) is skipped and named,
  with the reason, and the other files are still used;
* a ``DemonstrationRecorded`` whose envelope was not sent by the robot
  (:data:`TRUSTED_SOURCES`) is rejected: nothing else records demonstrations;
* a demonstration that cannot have happened (not finite, below the table, out of reach,
  too fast; :func:`~services.skills.plausibility.demonstration_problem`) is rejected, with why.

The router's access control already refuses a ``DemonstrationRecorded`` from anyone but the
robot (docs/deploy.md); these checks also hold for recordings made without it, or copied in.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from shared.messages import DemonstrationRecorded

from .errors import DemonstrationError
from .plausibility import demonstration_problem
from .scene_frames import recorded_frames
from .tpkmp import Demonstration

log = logging.getLogger("skillweave.skills.recordings")

#: Envelope sources trusted to record demonstrations (the robot service's bus name).
TRUSTED_SOURCES = frozenset({"robot"})

Paths = str | os.PathLike[str] | Iterable[str | os.PathLike[str]]


@dataclass
class DemoScan:
    """What a tolerant scan of recordings found: usable events, and what was left out and why."""

    events: list[DemonstrationRecorded] = field(default_factory=list)
    skipped_files: list[tuple[str, str]] = field(default_factory=list)  # (file, why)
    rejected: dict[str, str] = field(default_factory=dict)  # episode id -> why

    def warnings(self) -> list[str]:
        return [f"skipped {path}: {why}" for path, why in self.skipped_files] + [
            f"rejected the demonstration of episode {eid}: {why}" for eid, why in self.rejected.items()
        ]


def event_frames(event: DemonstrationRecorded, label: str = "demonstration") -> tuple[list[str], list[Any]]:
    """The frames (names, poses) a recorded demonstration is learned in: its recorded frames
    (older recordings), else the task frames of its task's objects in the scene at its start."""
    what = label if event.episode_id in label else f"{label} (episode {event.episode_id})"
    return recorded_frames(event.task, event.frames, event.scene, what=what)


def demo_from_event(event: DemonstrationRecorded, label: str = "demonstration") -> Demonstration:
    names, poses = event_frames(event, label)
    return Demonstration.create(
        event.t,
        event.pose,
        poses,
        event.gripper,
        frame_names=names,
        episode_id=event.episode_id,
        task=event.task,
        label=label,
    )


def demos_from_events(events: Sequence[DemonstrationRecorded]) -> list[Demonstration]:
    return [
        demo_from_event(e, label=f"demonstration {i} (episode {e.episode_id})") for i, e in enumerate(events)
    ]


def event_problem(event: DemonstrationRecorded, source: str) -> str | None:
    """Why this recorded demonstration is not to be trained on, or ``None``."""
    if source not in TRUSTED_SOURCES:
        return f"its envelope's source is {source!r}, not the robot (only the robot records demonstrations)"
    try:
        _names, poses = event_frames(event)
    except DemonstrationError as exc:
        return str(exc)
    return demonstration_problem(event.t, event.pose, poses, event.gripper)


def scan_recordings(paths: Paths, task: str | None = None) -> DemoScan:
    """Every trustworthy ``DemonstrationRecorded`` in the recordings, oldest first (see the module doc).

    Duplicates (a file and its repaired copy) are kept once. Raises :class:`DemonstrationError`
    only when a named file or directory does not exist.
    """
    from shared.eventlog import read_messages, recording_files

    try:
        files = recording_files(paths)
    except FileNotFoundError as exc:
        raise DemonstrationError(str(exc)) from None
    scan = DemoScan()
    found: list[tuple[float, DemonstrationRecorded]] = []
    seen: set[str] = set()
    for path in files:
        try:
            logged = list(read_messages(path, types=[DemonstrationRecorded.TYPE]))
        except Exception as exc:  # noqa: BLE001 - mcap/zstd/lz4 raise their own types for a corrupt file
            why = f"cannot be read ({type(exc).__name__}: {exc})"
            log.warning("skipping %s: %s", path, why)
            scan.skipped_files.append((str(path), why))
            continue
        for item in logged:
            event = item.message
            if not isinstance(event, DemonstrationRecorded):
                continue
            if task is not None and event.task != task:
                continue
            ident = f"{event.episode_id}:{item.envelope.id}"
            if ident in seen:
                continue
            seen.add(ident)
            problem = event_problem(event, item.envelope.source)
            if problem is not None:
                log.warning("rejecting episode %s in %s: %s", event.episode_id, path, problem)
                scan.rejected[event.episode_id] = problem
                continue
            found.append((item.log_time, event))
    found.sort(key=lambda x: x[0])
    scan.events = [e for _, e in found]
    for e in scan.events:  # a good copy elsewhere (e.g. the repaired file) wins over a rejected one
        scan.rejected.pop(e.episode_id, None)
    return scan


def load_demos_mcap(
    paths: Paths, task: str | None = None, warn: Callable[[str], None] | None = None
) -> list[Demonstration]:
    """Every trustworthy demonstration in the recordings (files or directories), oldest first.

    What was skipped or rejected goes to ``warn`` (one line each), and into the error when
    nothing usable is left.
    """
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = list(paths)
    scan = scan_recordings(paths, task=task)
    for line in scan.warnings():
        if warn is not None:
            warn(line)
    if not scan.events:
        where = ", ".join(str(p) for p in paths)
        problems = scan.warnings()
        raise DemonstrationError(
            f"no DemonstrationRecorded event to train on in {where}"
            + (f" for task {task!r}" if task else "")
            + (f" ({'; '.join(problems)})" if problems else "")
            + " (record demonstrations with the recorder running, or use --demos)"
        )
    return demos_from_events(scan.events)


def files_inside(root: str | os.PathLike[str], entries: Iterable[str]) -> list[Path]:
    """Resolve recording paths named by a (remote) caller, refusing any outside ``root``.

    Relative entries are taken inside ``root``; every entry and every ``.mcap`` file found
    under a directory entry is resolved (symlinks followed, ``..`` collapsed) and must lie
    inside ``root``. Raises :class:`DemonstrationError` naming the first that does not.
    """
    base = Path(root).resolve()
    out: list[Path] = []
    for entry in entries:
        p = Path(entry)
        candidate = (p if p.is_absolute() else Path(root) / p).resolve()
        if not candidate.is_relative_to(base):
            raise DemonstrationError(
                f"{entry!r} is outside the recordings folder {root}; recordings are read only from there"
            )
        if not candidate.exists():
            raise DemonstrationError(f"no recording {entry!r} in {root}")
        files = sorted(candidate.rglob("*.mcap")) if candidate.is_dir() else [candidate]
        for f in files:
            real = f.resolve()
            if not real.is_relative_to(base):
                raise DemonstrationError(
                    f"{f} (in {entry!r}) links outside the recordings folder {root}; refused"
                )
            out.append(real)
    return out
