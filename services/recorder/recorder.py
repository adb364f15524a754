"""The event store's logic, without a bus: route envelopes into one MCAP file per episode.

An ``EpisodeStarted`` event opens ``<dir>/<UTC stamp>_<kind>_<episode_id>.mcap`` and the
matching ``EpisodeStopped`` closes it; a new ``EpisodeStarted`` while one is open closes the
old one as ``interrupted``. Everything outside an episode goes to a session file
``<dir>/<UTC stamp>_session.mcap`` opened on first use. A recorder restarted mid-episode
learns of the running episode from ``RobotState.episode_id`` and records the rest of it into
``<stamp>_resumed_<episode_id>.mcap`` (reads of the episode merge its files).

Each episode remembers its *producer*: the envelope ``source`` of its ``EpisodeStarted``
(or of the ``RobotState`` it was resumed from). When the producer dies mid-episode nobody
will ever send its ``EpisodeStopped``; :meth:`Recorder.interrupt` (called by the service
when the producer's liveliness token goes) then writes one itself, ``outcome="interrupted"``
with envelope source ``recorder``, and closes the file, so what follows lands in the
session file instead of growing a dead episode.
An execution's plan comes before its episode: the agent's ``ToolCallMade``, the skill
engine's ``PlanComputed`` and the robot's ``ExecutionStarted`` are out a few ms before the
robot's ``EpisodeStarted``. Outside an episode such plan events (:data:`PLAN_TYPES`) are
written to the session file at once and kept for up to ``carry_window`` s: when the
execution's episode opens (the ``EpisodeStarted`` of ``exec_<execution_id>`` of a kept
``ExecutionStarted``) they are copied into its file first, so the file alone holds the plan
with the motion; a recorder killed meanwhile loses none of them. Readers that merge files
(retrain) drop the copy by envelope id.
The service (``service.py``) feeds this from the bus; tests and tools can feed it directly.
"""

from __future__ import annotations

import heapq
import logging
import os
import re
import threading
import time
from pathlib import Path
from typing import Any

from shared import codec
from shared.eventlog import (
    EPISODE_METADATA,
    EpisodeWriter,
    RecordingError,
    read_messages,
    summarize,
)
from shared.keys import Keys
from shared.messages import (
    CommandReceived,
    Envelope,
    EpisodeInfo,
    EpisodeStarted,
    EpisodeStopped,
    ExecutionStarted,
    Message,
    ReadEpisodeReply,
    ReadEpisodeRequest,
    RobotState,
)

log = logging.getLogger(__name__)

_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")

#: Envelope ``source`` of the records the recorder writes itself (an ``EpisodeStopped`` it
#: wrote for an episode whose producer died): never confused with the producer's own.
RECORDER_SOURCE = "recorder"

#: Events of an execution's plan that precede its episode (held back to go into it).
PLAN_TYPES = frozenset({"CommandReceived", "ToolCallMade", "PlanComputed", "ExecutionStarted"})

_Held = tuple[str, bytes, Envelope, Message, float]  # key, raw, envelope, message, log time


def _stamp(t: float) -> str:
    return time.strftime("%Y%m%dT%H%M%S", time.gmtime(t)) + f"{t % 1:.3f}"[1:].replace(".", "_")


def safe_name(text: str) -> str:
    """A file-name-safe form of an id (ids come from the bus: never trust them as paths)."""
    return _SAFE.sub("-", text)[:80] or "unnamed"


class Recorder:
    """Writes what it is given into episode and session files under ``directory``."""

    def __init__(
        self,
        directory: str | os.PathLike[str],
        *,
        flush_period: float = 0.5,
        foxglove: bool = True,
        resume_after: float = 0.3,
        carry_window: float = 10.0,
    ) -> None:
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self.flush_period = flush_period
        self.foxglove = foxglove
        self._lock = threading.RLock()
        self.episode: EpisodeWriter | None = None
        self.episode_id: str | None = None
        #: Who emitted the open episode's start (envelope source), and the key its stop goes on.
        self.episode_source: str | None = None
        self._stop_key: str | None = None
        self.session: EpisodeWriter | None = None
        self.written = 0
        self._stopped: dict[str, None] = {}  # episode ids seen stopping (ordered: oldest dropped first)
        self._summaries: dict[Path, tuple[float, int, dict[str, Any]]] = {}
        self.unreadable: dict[Path, str] = {}  # files in the directory that are not recordings
        #: Messages held back while a state names an episode this recorder never saw start:
        #: if its ``EpisodeStarted`` follows within ``resume_after`` s (a producer that says
        #: the id a moment before it announces it), nothing is resumed and they go to the
        #: session; otherwise the episode is resumed with them (the recorder was restarted).
        self._pending: list[_Held] = []
        self._pending_id: str | None = None
        self.resume_after = resume_after
        #: Plan events seen outside an episode, held for the execution episode they precede.
        self._plan: list[_Held] = []
        self._plan_held_at = 0.0  # monotonic time of the newest held
        self.carry_window = carry_window

    # -- writing ----------------------------------------------------------------------------
    def _open(self, name: str, episode: dict[str, Any], carried: list[_Held] | None = None) -> EpisodeWriter:
        path = self.directory / name
        n = 1
        while path.exists():
            path = self.directory / f"{Path(name).stem}-{n}.mcap"
            n += 1
        log.info("recording %s", path)
        if carried:
            episode = {**episode, "carried": str(len(carried))}
        writer = EpisodeWriter(path, episode=episode, flush_period=self.flush_period, foxglove=self.foxglove)
        for key, raw, envelope, message, t in carried or ():  # before anything else: times never go back
            writer.write_raw(key, raw, log_time=t, envelope=envelope, message=message)
        return writer

    def record(
        self,
        key: str,
        raw: bytes,
        *,
        envelope: Envelope | None = None,
        message: Message | None = None,
        log_time: float | None = None,
    ) -> None:
        """Write one envelope (already validated by the caller, or decoded here)."""
        if envelope is None:
            envelope = codec.decode_envelope(raw)
        if message is None:
            message = codec.message_from_envelope(envelope)
        t = time.time() if log_time is None else log_time
        with self._lock:
            if self._plan and (
                t - self._plan[0][4] >= self.carry_window or isinstance(message, CommandReceived)
            ):
                self._release_plan()  # no execution came of it (or a new command is here)
            if isinstance(message, EpisodeStarted):
                self._flush_pending()  # states that named it before its start: before it, in the session
                if self.episode is not None:
                    self._interrupt_locked(f"interrupted: episode {message.episode_id} started", t)
                carried = self._carry(message)
                kind = message.kind
                self.episode = self._open(
                    f"{_stamp(t)}_{kind}_{safe_name(message.episode_id)}.mcap",
                    {
                        "episode_id": message.episode_id,
                        "kind": kind,
                        "task": message.task,
                        "skill": message.skill,
                        "start": f"{t:.6f}",
                    },
                    carried,
                )
                self.episode_id = message.episode_id
                self.episode_source = envelope.source
                self._stop_key = _stop_key(key)
                self.episode.write_raw(key, raw, log_time=t, envelope=envelope, message=message)
            elif isinstance(message, EpisodeStopped) and (
                (self.episode is not None and message.episode_id == self.episode_id)
                or (self.episode is None and message.episode_id == self._pending_id)
            ):
                if self.episode is None:  # it ends within the resume window: it was real
                    self._resume_pending()
                assert self.episode is not None
                self.episode.write_raw(key, raw, log_time=t, envelope=envelope, message=message)
                self._close_episode({"outcome": message.outcome, "reason": message.reason, "end": f"{t:.6f}"})
            else:
                if (
                    self.episode is None
                    and isinstance(message, RobotState)
                    and message.episode_id
                    and message.episode_id not in self._stopped
                    and message.episode_id != self._pending_id
                ):
                    self._flush_pending()
                    self._pending_id = message.episode_id
                if self.episode is None and self._pending_id is not None:
                    self._pending.append((key, raw, envelope, message, t))
                    if t - self._pending[0][4] >= self.resume_after:
                        self._resume_pending()
                elif self.episode is not None:
                    self.episode.write_raw(key, raw, log_time=t, envelope=envelope, message=message)
                else:
                    self._to_session((key, raw, envelope, message, t))
            if isinstance(message, EpisodeStopped):
                self._mark_stopped(message.episode_id)
            self.written += 1

    def _mark_stopped(self, episode_id: str) -> None:
        """Remember a finished episode, so a late ``RobotState`` naming it never resumes it."""
        self._stopped[episode_id] = None
        while len(self._stopped) > 10_000:
            del self._stopped[next(iter(self._stopped))]

    def _flush_pending(self) -> None:
        """The episode a state named turned out not to need resuming: its messages go to the
        session (plan events to the plan held back for the coming execution)."""
        pending, self._pending, self._pending_id = self._pending, [], None
        for item in pending:
            self._to_session(item)

    def _to_session(self, item: _Held) -> None:
        """What arrives outside an episode goes to the session file at once; plan events are
        also kept (for ``carry_window`` s) to be copied into the execution episode they precede.
        Why at once and not only later: a recorder killed while holding them would lose them,
        and a reader of the session must not wait up to the window to see a command."""
        key, raw, envelope, message, t = item
        self._session().write_raw(key, raw, log_time=t, envelope=envelope, message=message)
        if message.TYPE in PLAN_TYPES:
            self._plan.append(item)
            self._plan_held_at = time.monotonic()

    def _release_plan(self) -> None:
        """Kept plan events that no execution episode claimed are forgotten (they are in the
        session file already)."""
        self._plan = []

    def _carry(self, started: EpisodeStarted) -> list[_Held]:
        """The held plan events that belong to the episode starting now: everything held up to
        the ``ExecutionStarted`` of its execution (the robot names the episode
        ``exec_<execution_id>``). Nothing for another kind of episode, or when its execution's
        start was not seen: those go to the session."""
        held = self._plan
        cut = next(
            (
                i
                for i, item in enumerate(held)
                if isinstance(item[3], ExecutionStarted)
                and started.episode_id in (item[3].execution_id, f"exec_{item[3].execution_id}")
            ),
            None,
        )
        if started.kind != "execution" or cut is None:
            self._release_plan()
            return []
        before = held[: cut + 1]
        carried = [it for i, it in enumerate(before) if i == cut or not isinstance(it[3], ExecutionStarted)]
        self._plan = [it for i, it in enumerate(before) if i != cut and isinstance(it[3], ExecutionStarted)]
        self._release_plan()  # other executions' starts, unclaimed: the session
        self._plan = held[cut + 1 :]  # after its start: keep waiting (e.g. the next command's plan)
        return carried

    def _resume_pending(self) -> None:
        """States named an episode whose start never came within ``resume_after``: resume it
        (from the newest of them) with everything held back since the first."""
        pending, self._pending, self._pending_id = self._pending, [], None
        key, _raw, envelope, state, _t = next(p for p in reversed(pending) if isinstance(p[3], RobotState))
        assert isinstance(state, RobotState)
        self._resume(state, envelope.source, _stop_key(key), pending[0][4])
        assert self.episode is not None
        for key, raw, envelope, message, t in pending:
            self.episode.write_raw(key, raw, log_time=t, envelope=envelope, message=message)

    def _resume(self, state: RobotState, source: str, stop_key: str, t: float) -> None:
        """The robot says an episode is running that this recorder never saw start (it was
        restarted mid-episode): record the rest into a continuation file of that episode.

        The kind is what the state tells: teaching is a demonstration, a running execution
        an execution (the robot reports the execution's episode id while it runs)."""
        episode_id = state.episode_id or ""
        kind = "demonstration" if state.mode == "teach" else "execution" if state.execution_id else "resumed"
        log.warning("episode %s is running but its start was not seen: recording the rest of it", episode_id)
        self.episode = self._open(
            f"{_stamp(t)}_resumed_{safe_name(episode_id)}.mcap",
            {
                "episode_id": episode_id,
                "kind": kind,
                "resumed": "true",
                "execution_id": state.execution_id,
                "start": f"{t:.6f}",
            },
        )
        self.episode_id = episode_id
        self.episode_source = source
        self._stop_key = stop_key

    def interrupt(self, producer: str, reason: str, *, log_time: float | None = None) -> str | None:
        """Close the open episode if ``producer`` started it (its liveliness is gone): an
        ``EpisodeStopped(outcome="interrupted")`` from ``recorder`` goes into the file first.

        Returns the id of the episode closed, or None when the open episode (if any) is
        somebody else's. ``log_time`` (default now) is when the producer was seen to go.
        """
        with self._lock:
            if self.episode is None and self._pending_id is not None:
                held = [p for p in self._pending if isinstance(p[3], RobotState)]
                if held and held[0][2].source == producer:  # died within the resume window
                    episode_id = self._pending_id
                    self._flush_pending()
                    self._mark_stopped(episode_id)
                return None
            if self.episode is None or self.episode_source != producer:
                return None
            return self._interrupt_locked(reason, time.time() if log_time is None else log_time)

    def _interrupt_locked(self, reason: str, t: float) -> str | None:
        episode, episode_id = self.episode, self.episode_id
        if episode is None or episode_id is None:
            return None
        t = max(t, episode.last_log_time or t)  # keeps the stop last in log-time order
        stopped = EpisodeStopped(episode_id=episode_id, outcome="interrupted", reason=reason)
        try:
            episode.write_raw(
                self._stop_key or Keys("arm0").event(EpisodeStopped.TYPE),
                codec.encode(stopped, source=RECORDER_SOURCE),
                log_time=t,
                message=stopped,
            )
        except Exception:  # noqa: BLE001 - the file is still closed below
            log.exception("could not write the interrupted stop of %s", episode_id)
        self._close_episode(
            {"outcome": "interrupted", "reason": reason, "end": f"{t:.6f}", "closed_by": RECORDER_SOURCE}
        )
        self._mark_stopped(episode_id)
        return episode_id

    def _session(self) -> EpisodeWriter:
        if self.session is None:
            t = time.time()
            stamp = _stamp(t)
            self.session = self._open(
                f"{stamp}_session.mcap",
                {"episode_id": f"session_{stamp}", "kind": "session", "start": f"{t:.6f}"},
            )
        return self.session

    def _close_episode(self, end: dict[str, Any]) -> None:
        if self.episode is not None:
            self.episode.close(end=end)
            log.info("closed %s (%d messages, %s)", self.episode.path, self.episode.count, end.get("outcome"))
        self.episode = None
        self.episode_id = None
        self.episode_source = None
        self._stop_key = None

    def flush(self) -> None:
        with self._lock:
            if self._plan and time.monotonic() - self._plan_held_at >= self.carry_window:
                self._release_plan()  # nothing arrived for a while: do not hold them forever
            for w in (self.episode, self.session):
                if w is not None:
                    w.flush()

    def close(self) -> None:
        with self._lock:
            self._flush_pending()
            self._release_plan()
            if self.episode is not None:
                self._close_episode({"outcome": "interrupted", "reason": "recorder stopped"})
            if self.session is not None:
                self.session.close()
                self.session = None

    # -- reading ----------------------------------------------------------------------------
    def _summary(self, path: Path) -> dict[str, Any]:
        st = path.stat()
        cached = self._summaries.get(path)
        if cached is not None and cached[0] == st.st_mtime and cached[1] == st.st_size:
            return cached[2]
        s = summarize(path)
        self._summaries[path] = (st.st_mtime, st.st_size, s)
        return s

    def episodes(self) -> list[EpisodeInfo]:
        """Every recording in the directory (including ones being written and crashed ones)."""
        self.flush()
        with self._lock:
            open_writers = {w.path: w for w in (self.episode, self.session) if w is not None}
            live = {path: info_from_writer(w) for path, w in open_writers.items()}
        out = []
        for path in sorted(self.directory.glob("*.mcap")):
            if path in live:  # being written: no need to read the file back
                out.append(live[path])
                continue
            try:
                s = self._summary(path)
            except (OSError, ValueError) as exc:
                if path not in self.unreadable:  # once per file, not on every listing
                    log.warning("cannot read %s: %s", path, exc)
                self.unreadable[path] = str(exc)
                continue
            self.unreadable.pop(path, None)
            out.append(info_from_summary(path, s))
        return out

    def find(self, episode_id: str) -> list[Path]:
        """Every file of an episode (a recorder restarted mid-episode leaves two), oldest first."""
        paths = [
            Path(info.path)
            for info in self.episodes()
            if info.episode_id == episode_id or Path(info.path).stem == episode_id
        ]
        if not paths:
            bad = [err for path, err in self.unreadable.items() if path.stem == episode_id]
            if bad:  # the file is there but is not a recording: say that, not "no recording"
                raise RecordingError(bad[0])
            raise KeyError(f"no recording of episode {episode_id!r} in {self.directory}")
        return paths

    def read(self, request: ReadEpisodeRequest) -> ReadEpisodeReply:
        """The episode's messages in log-time order, across all its files.

        Raises ``KeyError`` for an unknown episode, :class:`RecordingError` for a file of it
        that cannot be read (not MCAP, or damaged)."""
        paths = self.find(request.episode_id)
        messages: list[dict[str, Any]] = []
        truncated = False
        streams = [read_messages(p, types=request.types or None) for p in paths]
        for logged in heapq.merge(*streams, key=lambda m: m.log_time):
            if len(messages) >= request.limit:
                truncated = True
                break
            messages.append(
                {
                    "key": logged.key,
                    "type": logged.type,
                    "log_time": logged.log_time,
                    "payload": logged.message.model_dump(mode="python", by_alias=True),
                }
            )
        return ReadEpisodeReply(messages=messages, truncated=truncated)


def _stop_key(key: str) -> str:
    """Where the episode's ``EpisodeStopped`` travels: ``sw/<robot_id>/events/EpisodeStopped``
    of the robot id the episode's own messages came on."""
    parts = key.split("/")
    return Keys(parts[1] if len(parts) > 2 else "arm0").event(EpisodeStopped.TYPE)


def info_from_writer(w: EpisodeWriter) -> EpisodeInfo:
    ep = w.episode
    return EpisodeInfo(
        episode_id=ep.get("episode_id", w.path.stem),
        path=str(w.path),
        kind=ep.get("kind", "unknown"),
        task=ep.get("task"),
        start=w.first_log_time,
        end=w.last_log_time,
        messages=w.count,
        complete=False,
    )


def info_from_summary(path: Path, s: dict[str, Any]) -> EpisodeInfo:
    ep = s.get("episode") or {}
    return EpisodeInfo(
        episode_id=ep.get("episode_id", path.stem),
        path=str(path),
        kind=ep.get("kind", "unknown"),
        task=ep.get("task"),
        start=s.get("start"),
        end=s.get("end_time"),
        messages=int(s.get("messages", 0)),
        complete=bool(s.get("complete")),
    )


__all__ = ["EPISODE_METADATA", "PLAN_TYPES", "RECORDER_SOURCE", "Recorder", "info_from_summary", "safe_name"]
