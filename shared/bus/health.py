"""Liveliness, readiness and health of a service: tokens, watched worker threads, and the
1 Hz :class:`ServiceStatus`."""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import zenoh

from shared.messages import Empty, HealthReply, ServiceStatus

from .errors import clip
from .state import BusParts
from .subscription import Subscription

log = logging.getLogger(__name__)


class HealthMixin(BusParts):
    """Liveliness, readiness, watched workers and status of a :class:`shared.bus.Bus`."""

    if TYPE_CHECKING:  # provided by :class:`shared.bus.core.Bus`
        _subscriptions: list[Subscription]
        _workers: dict[str, Callable[[], bool]]
        _watchers: list[Any]
        _ready: bool
        _liveliness: bool
        _token: Any
        _started: float
        _status_stop: threading.Event

    def watch_alive(self, service: str | None, callback: Callable[[str, bool], None]) -> Any:
        """Call ``callback(service, alive)`` when a service's liveliness token appears or goes.

        ``service=None`` watches all. Tokens that exist already are reported at once.
        """
        key = self.keys.alive(service) if service else self.keys.alive_all

        def on_sample(sample: zenoh.Sample) -> None:
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            try:
                callback(name, sample.kind == zenoh.SampleKind.PUT)
            except Exception:  # noqa: BLE001
                log.exception("liveliness callback failed")

        w = self.session.liveliness().declare_subscriber(key, on_sample, history=True)
        self._watchers.append(w)
        return w

    def alive_services(self, timeout: float = 1.0) -> set[str]:
        """Services whose liveliness token is present now."""
        names = set()
        for r in self.session.liveliness().get(self.keys.alive_all, timeout=timeout):
            if r.ok is not None:
                names.add(str(r.ok.key_expr).rsplit("/", 1)[-1])
        return names

    def wait_alive(self, service: str, timeout: float = 10.0) -> bool:
        """Wait until ``service`` is up (its token is visible)."""
        seen = threading.Event()
        w = self.watch_alive(service, lambda _s, alive: seen.set() if alive else None)
        try:
            return seen.wait(timeout)
        finally:
            try:
                w.undeclare()
                self._watchers.remove(w)
            except Exception:  # noqa: BLE001
                pass

    # -- readiness and health -----------------------------------------------------------
    @property
    def ready(self) -> bool:
        return self._ready

    def mark_ready(self) -> None:
        """The service answers its verbs now: declare the liveliness token (once; thread-safe).

        Only needed with ``Bus(..., ready=False)``; a Bus is ready from the start by default.
        """
        with self._lock:
            if self._ready or self._closed:
                return
            self._ready = True
            if self._liveliness and self._token is None:
                self._token = self.session.liveliness().declare_token(self.keys.alive(self.service))
        log.info("%s is ready", self.service)

    def register_worker(self, name: str, worker: threading.Thread | Callable[[], bool]) -> None:
        """Watch a thread the service relies on (a control loop, a capture loop): if it ends
        while the Bus is open, the service reports ``healthy: false`` with ``name`` among its
        ``dead_workers``. ``worker`` is a thread or a callable answering "still alive?"."""
        self._workers[name] = worker.is_alive if isinstance(worker, threading.Thread) else worker

    def unregister_worker(self, name: str) -> None:
        """Stop watching ``name`` (a worker that ends on purpose)."""
        self._workers.pop(name, None)

    def dead_workers(self) -> list[str]:
        """Names of the worker threads that died: subscriptions' and registered ones."""
        dead = [sub.worker_name for sub in self._subscriptions if sub.dead]
        for name, alive in list(self._workers.items()):
            try:
                ok = bool(alive())
            except Exception:  # noqa: BLE001 - a liveness probe that fails says "not alive"
                ok = False
            if not ok:
                dead.append(name)
        return dead

    def _answer_health(self, _req: Empty) -> HealthReply:
        return HealthReply(status=self.status())

    # -- status -------------------------------------------------------------------------
    def status(self) -> ServiceStatus:
        c = self.counters
        dead = self.dead_workers()
        return ServiceStatus(
            service=self.service,
            uptime=time.time() - self._started,
            received=c.received,
            invalid=c.invalid,
            dropped=c.dropped,
            published=c.published,
            handler_errors=c.handler_errors,
            ready=self._ready,
            healthy=not dead,
            dead_workers=[clip(d, 200) for d in dead[:256]],
        )

    def _status_loop(self, period: float) -> None:
        next_t = time.monotonic() + period
        while not self._status_stop.wait(max(0.0, next_t - time.monotonic())):
            next_t += period
            try:
                self.publish(self.keys.status(self.service), self.status(), drop_if_congested=True)
            except Exception:  # noqa: BLE001 - session closing
                if self._closed:
                    return
