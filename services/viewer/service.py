"""The viewer bridge: everything on the bus for one robot → rerun, live.

Thin on purpose: the drawing is :mod:`services.viewer.rerun_log`; this module subscribes to
``sw/<robot_id>/**`` through :mod:`shared.bus` (which validates every message and reports
invalid ones as ``ErrorEvent`` instead of passing them on), hands each valid message to the
logger at the time it was created at its sender, and keeps counting when a drawing fails, so
one bad message never stops the view.

It also draws recordings: :func:`draw_recording` reads an MCAP episode with
:mod:`shared.eventlog` and logs its messages at their recorded times.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import dataclass
from pathlib import Path

from services.viewer.rerun_log import RerunLogger
from shared.bus import Bus, Received

log = logging.getLogger(__name__)


@dataclass
class BridgeCounters:
    received: int = 0
    drawn: int = 0
    failed: int = 0


class ViewerBridge:
    """Subscribes to every key of one robot and draws what arrives."""

    def __init__(self, bus: Bus, logger: RerunLogger) -> None:
        self.bus = bus
        self.logger = logger
        self.counters = BridgeCounters()
        self._lock = threading.Lock()
        if logger.draw_arm:  # load the arm's meshes now (about a second), not on the first robot state
            threading.Thread(target=_warm_up_arm, name="viewer-arm-model", daemon=True).start()
        self._subscription = bus.subscribe_received(bus.keys.all, self._on_received)

    def _on_received(self, item: Received) -> None:
        with self._lock:
            self.counters.received += 1
        try:
            drew = self.logger.log(item.message, item.envelope.created)
        except Exception as exc:  # noqa: BLE001 - one bad drawing must not end the view
            with self._lock:
                self.counters.failed += 1
            log.warning(
                "could not draw %s from %s: %s: %s", item.message.TYPE, item.key, type(exc).__name__, exc
            )
            return
        if drew:
            with self._lock:
                self.counters.drawn += 1

    def close(self) -> None:
        self._subscription.close()
        self.logger.finish()


def _warm_up_arm() -> None:
    """Build the cached arm model; a failure is reported when the first robot state is drawn."""
    from services.viewer.robot_model import arm_model

    try:
        arm_model()
    except Exception:  # noqa: BLE001, S110 - RerunLogger logs why the arm is not drawn
        pass


@dataclass
class RecordingDrawn:
    path: Path
    messages: int
    drawn: int
    failed: int


def draw_recording(path: str | Path, logger: RerunLogger) -> RecordingDrawn:
    """Draw every valid message of an MCAP recording at its log time (invalid records are skipped).

    Raises ``FileNotFoundError`` for a missing file and ``ValueError`` for one that is not MCAP.
    """
    from shared.eventlog import read_messages

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no such recording: {path}")
    with open(path, "rb") as f:
        if f.read(8) != b"\x89MCAP0\r\n":
            raise ValueError(f"{path} is not an MCAP file (bad magic)")
    n = drawn = failed = 0
    for logged in read_messages(path):
        n += 1
        try:
            drawn += logger.log(logged.message, logged.log_time)
        except Exception as exc:  # noqa: BLE001 - same rule as live: skip, count, go on
            failed += 1
            log.warning("could not draw %s on %s: %s", logged.type, logged.key, exc)
    logger.finish()
    return RecordingDrawn(path, n, drawn, failed)
