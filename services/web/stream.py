"""The live events for the page: bus subscriptions, encoded once, fanned out to every socket.

What goes out: every event (``events/*``, with a physics verdict added to a ``GroundTruthScene``
that ends an execution), the agent's conversation (``agent/messages``), and the robot's state and
progress thinned to :data:`STATE_PERIOD_S` — except that a state whose mode changed goes out at
once, so an e-stop shows on the page the moment the robot reports it.

Sinks are plain callables taking the frame's text; :mod:`.app` registers one per WebSocket (it
hands the text to the socket's asyncio loop). A message that cannot be encoded (a NaN) is
skipped, logged, and announced to the page as a ``StreamError`` frame.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Callable
from typing import Any

from .encoding import EncodingError, event_frame
from .verdict import LiveJudge

log = logging.getLogger(__name__)

#: Least seconds between two robot states (or progress reports) sent to the page.
STATE_PERIOD_S = 0.1

Sink = Callable[[str], None]


class EventStream:
    """Subscribes ``bus`` to what the page shows and sends each frame to every sink."""

    def __init__(self, bus: Any, judge: LiveJudge | None = None, period_s: float = STATE_PERIOD_S) -> None:
        self.bus = bus
        self.judge = judge or LiveJudge()
        self.period_s = period_s
        self._sinks: dict[int, Sink] = {}
        self._lock = threading.Lock()
        self._last: dict[str, float] = {}
        self._mode: str | None = None
        k = bus.keys
        self._subs = [
            bus.subscribe_received(k.events_all, self._on),
            bus.subscribe_received(k.agent_messages, self._on),
            bus.subscribe_received(k.robot_state, self._on, queue_size=1000),
            bus.subscribe_received(k.robot_progress, self._on, queue_size=1000),
        ]

    def add(self, sink: Sink) -> int:
        with self._lock:
            handle = id(sink)
            self._sinks[handle] = sink
        return handle

    def remove(self, handle: int) -> None:
        with self._lock:
            self._sinks.pop(handle, None)

    @property
    def mode(self) -> str | None:
        """The robot's mode in the latest state seen (what a new page shows first)."""
        return self._mode

    def _due(self, type_name: str, message: Any) -> bool:
        if type_name == "RobotState":
            changed = message.mode != self._mode
            self._mode = message.mode
            if changed:
                self._last[type_name] = time.monotonic()
                return True
        if type_name in ("RobotState", "ExecutionProgress"):
            now = time.monotonic()
            if now - self._last.get(type_name, 0.0) < self.period_s:
                return False
            self._last[type_name] = now
        return True

    def _on(self, item: Any) -> None:
        message, type_name = item.message, item.envelope.type
        if not self._due(type_name, message):
            return
        extra: dict[str, Any] = {}
        if type_name == "ExecutionStarted":
            self.judge.started(message.execution_id, message.skill)
        elif type_name == "GroundTruthScene" and str(message.reason).startswith("execution"):
            verdict = self.judge.verdict(message.execution_id, list(message.objects))
            if verdict is not None:
                extra["verdict"] = verdict
        try:
            frame = event_frame(item.key, type_name, message, item.envelope.created, extra)
        except EncodingError as exc:
            log.warning("not sent to the page: %s on %s: %s", type_name, item.key, exc)
            frame = json.dumps({"type": "StreamError", "key": item.key, "error": f"{type_name}: {exc}"})
        self.send(frame)

    def send(self, frame: str) -> None:
        with self._lock:
            sinks = list(self._sinks.values())
        for sink in sinks:
            try:
                sink(frame)
            except Exception:  # noqa: BLE001 - one closed socket must not stop the others
                log.debug("a page's sink failed", exc_info=True)

    def close(self) -> None:
        for sub in self._subs:
            sub.close()
