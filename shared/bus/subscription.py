"""Subscribers: a bounded queue and a worker thread each, so nothing a sender does stops
the receiver; the per-process counters they update."""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import zenoh

from shared import codec
from shared.messages import Envelope, Message

if TYPE_CHECKING:
    from .core import Bus

log = logging.getLogger(__name__)


@dataclass
class Counters:
    """Per-process message counters, published at 1 Hz as :class:`ServiceStatus`."""

    received: int = 0
    invalid: int = 0
    dropped: int = 0
    published: int = 0
    handler_errors: int = 0
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def add(self, name: str, n: int = 1) -> None:
        with self._lock:
            setattr(self, name, getattr(self, name) + n)


@dataclass(frozen=True)
class Received:
    """One valid message as a subscriber sees it (for tools that need more than the payload)."""

    key: str
    envelope: Envelope
    message: Message
    raw: bytes
    received_at: float  # unix seconds at this process


class Subscription:
    """A subscriber with its own bounded queue and worker thread (the Zenoh thread only enqueues).

    When the queue is full the newest sample is dropped and counted as ``dropped``.
    """

    def __init__(
        self,
        bus: Bus,
        key: str,
        msg_type: type[Message] | None,
        callback: Callable[[Any], None],
        *,
        with_info: bool,
        queue_size: int,
    ) -> None:
        self.key = key
        self._bus = bus
        self._type = msg_type
        self._callback = callback
        self._with_info = with_info
        self._queue: queue.Queue[tuple[str, bytes, float] | None] = queue.Queue(maxsize=queue_size)
        self.received = 0
        self.invalid = 0
        self.dropped = 0
        self._closed = False
        self._thread = threading.Thread(target=self._run, name=f"sub:{key}", daemon=True)
        self._thread.start()
        self._sub = bus.session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if self._closed:
            return
        try:
            item = (str(sample.key_expr), sample.payload.to_bytes(), time.time())
            self._queue.put_nowait(item)
        except queue.Full:
            self.dropped += 1
            self._bus.counters.add("dropped")
        except Exception:  # noqa: BLE001 - never raise into Zenoh's thread
            log.exception("could not queue a sample on %s", self.key)

    def _run(self) -> None:
        """Take samples off the queue until closed. Nothing a sample or the callback does ends
        this loop: a payload that fails to decode is ``invalid``, a callback that raises (even
        ``SystemExit``) is a ``handler`` error; both are counted and reported as ErrorEvents."""
        while True:
            item = self._queue.get()
            if item is None:
                return
            try:
                self._process(*item)
            except BaseException as exc:  # noqa: BLE001 - the worker outlives whatever one sample does
                try:
                    log.error("subscriber on %s: %s: %s", self.key, type(exc).__name__, exc)
                    self._bus.counters.add("handler_errors")
                    self._bus._report_invalid(item[0], "handler", f"{type(exc).__name__}: {exc}")
                except BaseException:  # noqa: BLE001, S110 - reporting is best effort; keep serving
                    pass

    def _process(self, key: str, raw: bytes, t_recv: float) -> None:
        self.received += 1
        self._bus.counters.add("received")
        try:
            envelope = codec.decode_envelope(raw)
            message = codec.message_from_envelope(envelope, self._type)
        except codec.DecodeError as exc:
            self.invalid += 1
            self._bus._report_invalid(key, exc.kind, str(exc))
            return
        except Exception as exc:  # noqa: BLE001 - the codec promises DecodeError; a bug there is still invalid
            self.invalid += 1
            self._bus._report_invalid(key, "internal", f"{type(exc).__name__}: {exc}")
            return
        try:
            if self._with_info:
                self._callback(Received(key, envelope, message, raw, t_recv))
            else:
                self._callback(message)
        except Exception as exc:  # noqa: BLE001 - a failing callback must not kill the worker
            log.exception("subscriber callback for %s failed", key)
            self._bus.counters.add("handler_errors")
            self._bus._report_invalid(key, "handler", f"{type(exc).__name__}: {exc}")

    @property
    def worker_name(self) -> str:
        return self._thread.name

    @property
    def dead(self) -> bool:
        """The worker thread ended although nobody closed the subscription."""
        return not self._closed and not self._thread.is_alive()

    def pending(self) -> int:
        return self._queue.qsize()

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            self._sub.undeclare()
        except Exception:  # noqa: BLE001 - session may already be closed
            pass
        self._queue.put(None)
        self._thread.join(timeout=5.0)
