"""Republish a recording with its original timing.

Deadlines are absolute (``start + (log_time - first) / speed`` on the monotonic clock), so
the time spent publishing never accumulates into drift; a late message is sent at once.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from shared.eventlog import read_envelopes

#: Not replayed by default: the original processes' counters would pose as live ones.
SKIPPED_TYPES = ("ServiceStatus",)


@dataclass
class ReplayStats:
    published: int
    skipped: int
    duration: float  # wall seconds
    recording_span: float  # seconds of log time covered
    max_lateness: float  # worst seconds behind a deadline
    stopped: bool


def remap_key(key: str, robot_id: str | None) -> str:
    """``sw/<old>/rest`` → ``sw/<robot_id>/rest`` (keys are always ``sw/<robot_id>/...``)."""
    if not robot_id:
        return key
    parts = key.split("/", 2)
    if len(parts) < 3:
        return key
    return f"{parts[0]}/{robot_id}/{parts[2]}"


def replay(
    path: str | os.PathLike[str],
    publish: Callable[[str, bytes], None],
    *,
    speed: float = 1.0,
    robot_id: str | None = None,
    stop: threading.Event | None = None,
    skip_types: Iterable[str] = SKIPPED_TYPES,
    clock: Callable[[], float] = time.monotonic,
    wait: Callable[[float], bool] | None = None,
) -> ReplayStats:
    """Publish every envelope of ``path`` through ``publish(key, raw)`` at ``speed`` × real time.

    ``clock`` and ``wait(seconds) -> stopped`` default to the monotonic clock and ``stop.wait``
    (tests pass a simulated clock).
    """
    if not speed > 0:
        raise ValueError(f"speed must be positive, got {speed}")
    stop = stop or threading.Event()
    wait = wait or stop.wait
    skip = set(skip_types)
    published = skipped = 0
    max_late = 0.0
    first: float | None = None
    last = 0.0
    start = clock()
    for logged in read_envelopes(path):
        if first is None:  # deadlines count from when the first message is ready, not from opening the file
            first = logged.log_time
            start = clock()
        last = logged.log_time
        if logged.type in skip:
            skipped += 1
            continue
        deadline = start + (logged.log_time - first) / speed
        delay = deadline - clock()
        if delay > 0:
            if wait(delay):
                break
        else:
            max_late = max(max_late, -delay)
        if stop.is_set():
            break
        publish(remap_key(logged.key, robot_id), logged.raw)
        published += 1
    return ReplayStats(
        published,
        skipped,
        clock() - start,
        (last - first) if first is not None else 0.0,
        max_late,
        stop.is_set(),
    )
