"""Demonstrations from MCAP episode recordings (``skillweave skills train --from REC.mcap``).

Each demonstration episode written by the recorder holds a ``DemonstrationRecorded`` event
(end-effector poses, gripper, the object frames in object order, task, episode id); the
foundation's reader (:func:`shared.eventlog.load_demonstrations`) finds them in files or
directories, tolerating crashed files. This module turns them into validated
:class:`~services.skills.tpkmp.Demonstration` objects.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Sequence

from shared.messages import DemonstrationRecorded

from .errors import DemonstrationError
from .tpkmp import Demonstration


def demo_from_event(event: DemonstrationRecorded, label: str = "demonstration") -> Demonstration:
    if not event.frames:
        raise DemonstrationError(f"{label} (episode {event.episode_id}) has no object frames")
    return Demonstration.create(
        event.t,
        event.pose,
        [f.pose for f in event.frames],
        event.gripper,
        frame_names=[f.name for f in event.frames],
        episode_id=event.episode_id,
        task=event.task,
        label=label,
    )


def demos_from_events(events: Sequence[DemonstrationRecorded]) -> list[Demonstration]:
    return [
        demo_from_event(e, label=f"demonstration {i} (episode {e.episode_id})") for i, e in enumerate(events)
    ]


def load_demos_mcap(
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]], task: str | None = None
) -> list[Demonstration]:
    """Every demonstration in the recordings (files or directories), oldest first."""
    from shared.eventlog import load_demonstrations

    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    paths = list(paths)
    try:
        events = load_demonstrations(paths, task=task)
    except FileNotFoundError as exc:
        raise DemonstrationError(str(exc)) from None
    except OSError as exc:
        raise DemonstrationError(f"cannot read recordings: {exc}") from None
    if not events:
        where = ", ".join(str(p) for p in paths)
        raise DemonstrationError(
            f"no DemonstrationRecorded event in {where}"
            + (f" for task {task!r}" if task else "")
            + " (record demonstrations with the recorder running, or use --demos)"
        )
    return demos_from_events(events)
