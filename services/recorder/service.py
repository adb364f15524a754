"""The recorder node: everything on ``sw/<robot_id>/**`` into MCAP; list/read queryables.

Thin on purpose: routing and files are :class:`services.recorder.recorder.Recorder`. What
the node adds is the bus side:

- **a handler that never dies**: whatever one message does to :meth:`Recorder.record`, the
  exception is caught here, counted (:attr:`RecorderService.failures`), logged and reported
  as an ``ErrorEvent``; the next message is recorded as usual;
- **episodes of dead producers are closed**: it watches every liveliness token of the
  robot id; when the token of the service that started the open episode goes (a robot
  killed mid-execution sends no ``EpisodeStopped``, ever), it waits until the messages
  that service sent before dying are written, then lets the recorder close the episode as
  ``interrupted`` (:meth:`Recorder.interrupt`).
"""

from __future__ import annotations

import logging
import os
import threading
import time
from typing import Any

from services.recorder.recorder import Recorder
from shared.bus import Bus, Received
from shared.cli import wait_until_stopped
from shared.config import RecorderConfig
from shared.eventlog import RecordingError
from shared.messages import Empty, EpisodeListReply, ReadEpisodeReply, ReadEpisodeRequest, Reply

log = logging.getLogger(__name__)


def _warm_meshes() -> None:
    """Load and decimate the catalogue's meshes for the Foxglove object view, once, off the
    recording thread (:func:`shared.eventlog.view_mesh` caches them)."""
    from shared import objects
    from shared.eventlog import view_mesh

    for name in objects.names():
        try:
            view_mesh(name)
        except Exception:  # noqa: BLE001 - a missing mesh only means a box in the view
            log.debug("no view mesh for %s", name, exc_info=True)


class RecorderService:
    """Subscribes to everything of one robot id and answers ``recorder/episodes`` and ``recorder/read``.

    ``drain_timeout``: the longest a producer's death waits for its queued messages to be
    written before its episode is closed anyway (a backlog that large is itself a fault).
    """

    #: Seconds between looks at the queue while a producer's death waits for its messages.
    TICK = 0.05

    def __init__(
        self,
        bus: Bus,
        directory: str | os.PathLike[str],
        *,
        drain_timeout: float = 5.0,
        **recorder_kwargs: Any,
    ) -> None:
        self.bus = bus
        self.recorder = Recorder(directory, **recorder_kwargs)
        self.drain_timeout = drain_timeout
        self.failures = 0  # messages whose recording raised (each counted, logged, reported)
        self.last_failure: str | None = None
        self.interrupted: list[tuple[str, str, float]] = []  # (episode id, producer, unix time closed)
        self._lock = threading.Lock()
        self._busy = False  # the worker is inside record()
        self._done_at = 0.0  # receive time of the last message handled
        self._gone: list[tuple[str, float]] = []  # (service, unix time its token went)
        self._wake = threading.Event()
        self._stop = threading.Event()
        self.subscription = bus.subscribe_received(bus.keys.all, self._on_message, queue_size=200_000)
        bus.queryable(bus.keys.recorder_episodes, Empty, self._episodes)
        bus.queryable(bus.keys.recorder_read, ReadEpisodeRequest, self._read)
        self._monitor = threading.Thread(target=self._monitor_loop, name="recorder-liveliness", daemon=True)
        self._monitor.start()
        if self.recorder.foxglove:  # the first scene must not wait ~0.3 s per object for its mesh
            threading.Thread(target=_warm_meshes, name="recorder-meshes", daemon=True).start()
        bus.watch_alive(None, self._on_alive)

    # -- recording ------------------------------------------------------------------------
    def _on_message(self, rec: Received) -> None:
        self._busy = True
        try:
            self.recorder.record(
                rec.key, rec.raw, envelope=rec.envelope, message=rec.message, log_time=rec.received_at
            )
        except Exception as exc:  # noqa: BLE001 - one message must never stop the recording
            self._failed(rec.key, exc)
        finally:
            self._done_at = rec.received_at
            self._busy = False

    def _failed(self, key: str, exc: Exception) -> None:
        with self._lock:
            self.failures += 1
            first = self.failures == 1
        self.last_failure = f"{type(exc).__name__}: {exc}"
        if first:
            log.exception("could not record a message on %s (recording goes on)", key)
        else:
            log.warning("could not record a message on %s: %s", key, self.last_failure)
        self.bus.counters.add("handler_errors")
        try:  # an ErrorEvent (rate-limited by the bus), which this recorder records too
            self.bus._report_invalid(key, "handler", f"recorder: {self.last_failure}")
        except Exception:  # noqa: BLE001 - reporting must never raise
            log.exception("could not report the failure")

    # -- producers that die ---------------------------------------------------------------
    def _on_alive(self, service: str, alive: bool) -> None:
        if alive:
            return
        with self._lock:
            self._gone.append((service, time.time()))
        self._wake.set()

    def _drained(self, since: float, idle: list[int]) -> bool:
        """Everything received before ``since`` is written: a later message was handled, or
        the queue was seen empty and the worker idle on two looks a tick apart with nothing
        received between them (a message being decoded would show as a changed count)."""
        if self._done_at >= since:
            return True
        if self.subscription.pending() == 0 and not self._busy:
            idle.append(self.subscription.received)
            return len(idle) >= 2 and idle[-1] == idle[-2]
        idle.clear()
        return False

    def _monitor_loop(self) -> None:
        idle: dict[tuple[str, float], list[int]] = {}
        while not self._stop.is_set():
            with self._lock:
                pending = list(self._gone)
            if not pending:
                self._wake.wait(1.0)
                self._wake.clear()
                continue
            for item in pending:
                service, gone_at = item
                waits = idle.setdefault(item, [])
                if not self._drained(gone_at, waits) and time.time() - gone_at < self.drain_timeout:
                    continue
                with self._lock:
                    self._gone.remove(item)
                idle.pop(item, None)
                self._close_episode_of(service, gone_at)
            self._stop.wait(self.TICK)

    def _close_episode_of(self, service: str, gone_at: float) -> None:
        try:
            episode = self.recorder.interrupt(
                service, f"interrupted: {service} is gone (its liveliness token went)", log_time=gone_at
            )
        except Exception as exc:  # noqa: BLE001 - the monitor thread must live on
            self._failed(f"alive/{service}", exc)
            return
        if episode is not None:
            self.interrupted.append((episode, service, time.time()))
            log.warning(
                "episode %s closed as interrupted: its producer %s died %.2f s ago",
                episode,
                service,
                time.time() - gone_at,
            )

    # -- queryables -----------------------------------------------------------------------
    def _episodes(self, _req: Empty) -> Reply:
        return EpisodeListReply(episodes=self.recorder.episodes())

    def _read(self, req: ReadEpisodeRequest) -> Reply:
        try:
            return self.recorder.read(req)
        except KeyError as exc:
            return ReadEpisodeReply(ok=False, error=str(exc.args[0]))
        except (RecordingError, OSError) as exc:
            return ReadEpisodeReply(ok=False, error=f"cannot read episode {req.episode_id!r}: {exc}")

    def close(self) -> None:
        """Drain what is queued, then finish the files."""
        self._stop.set()
        self._wake.set()
        self._monitor.join(timeout=2.0)
        self.subscription.close()
        self.recorder.close()


def run_service(conf: RecorderConfig) -> int:
    """``skillweave recorder``: record ``sw/<robot_id>/**`` into ``conf.dir`` until SIGTERM /
    Ctrl-C (``conf``, not the parsed flags: a test or a script starts it with a config built
    in code)."""
    import signal

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Bus.from_config("recorder", conf, ready=False) as bus:
        service = RecorderService(bus, conf.dir, foxglove=not conf.no_foxglove)
        bus.mark_ready()  # subscribed and serving episodes/read: health says ready from here on
        logging.getLogger("skillweave.recorder").info("recording %s into %s/", bus.keys.all, conf.dir)
        print(f"recorder: recording {bus.keys.all} into {conf.dir}/ (Ctrl-C stops)", flush=True)
        try:
            wait_until_stopped(stop)
        finally:
            service.close()
    return 0
