"""The :class:`Bus`: one Zenoh session of one service, typed publish/subscribe, invalid
input reported; verbs and health come from :mod:`.queryable` and :mod:`.health`."""

from __future__ import annotations

import logging
import re
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, TypeVar

import zenoh

from shared import codec
from shared.keys import Keys
from shared.messages import Empty, ErrorEvent, Event, Message

from .config import ENV_CONFIG, bus_port, make_zenoh_config
from .errors import BusError, clip
from .health import HealthMixin
from .queryable import QueryMixin
from .subscription import Counters, Received, Subscription

if TYPE_CHECKING:
    from shared.config import BusConfig

log = logging.getLogger(__name__)


#: At most this many ErrorEvents per second per process; the rest are only counted.
ERROR_EVENTS_PER_SECOND = 20

_NAME = re.compile(r"[A-Za-z0-9_-]+")


M = TypeVar("M", bound=Message)


def _matching(pub: zenoh.Publisher) -> bool:
    # the 1.10 stubs say bool; at run time it is a MatchingStatus with ``.matching``
    status: Any = pub.matching_status
    return bool(getattr(status, "matching", status))


class Bus(QueryMixin, HealthMixin):
    """One Zenoh session of one service; see the module docstring."""

    def __init__(
        self,
        service: str,
        robot_id: str = "arm0",
        *,
        config_file: str | None = None,
        mode: str | None = None,
        listen: list[str] | None = None,
        connect: list[str] | None = None,
        liveliness: bool = True,
        status_period: float | None = 1.0,
        error_events: bool = True,
        ready: bool = True,
        health: bool | None = None,
    ) -> None:
        """``ready=False``: hold the liveliness token only from :meth:`mark_ready` on (for a
        service that needs a while before it answers its verbs). ``health`` (default: when
        ``liveliness``): serve ``sw/<id>/<service>/health``."""
        for what, value in (("service", service), ("robot id", robot_id)):
            if not _NAME.fullmatch(value):
                raise ValueError(f"{what} {value!r} is not usable in a key expression (letters, digits, _ -)")
        self.service = service
        self.keys = Keys(robot_id)
        self.counters = Counters()
        self._error_events = error_events
        self._error_window = (0.0, 0)
        self._lock = threading.Lock()
        self._publishers: dict[tuple[str, bool], zenoh.Publisher] = {}
        self._subscriptions: list[Subscription] = []
        self._queryables: list[Any] = []
        self._watchers: list[Any] = []
        self._executors: list[ThreadPoolExecutor] = []
        self._workers: dict[str, Callable[[], bool]] = {}
        self._closed = False
        self._started = time.time()
        self._liveliness = liveliness
        self._ready = ready
        try:
            conf = make_zenoh_config(config_file, mode=mode, listen=listen, connect=connect)
            self.session = zenoh.open(conf)
        except Exception as exc:  # noqa: BLE001 - zenoh raises ZError for every configuration problem
            from shared.config import env

            source = config_file or env(ENV_CONFIG) or f"default peer on port {bus_port()}"
            raise BusError(f"cannot open a Zenoh session ({source}): {exc}") from None
        self._opened = time.monotonic()
        self._settle()
        self._token: Any = None
        if liveliness and ready:
            self._token = self.session.liveliness().declare_token(self.keys.alive(service))
        if liveliness if health is None else health:
            self.queryable(self.keys.health(service), Empty, self._answer_health)
        self._status_stop = threading.Event()
        self._status_thread: threading.Thread | None = None
        if status_period:
            self._status_thread = threading.Thread(
                target=self._status_loop, args=(status_period,), name="bus-status", daemon=True
            )
            self._status_thread.start()

    def _settle(self, quiet: float = 0.05, limit: float = 1.0) -> None:
        """Wait until the set of connected peers has been stable for ``quiet`` seconds (at most ``limit``).

        open() returns once connected to the well-known port; gossip then connects this
        process to every other peer (measured: ~25 ms for 5 peers). A command that asks
        something right after opening would otherwise miss the peers not yet connected.
        """
        start = last_change = time.monotonic()
        try:
            count = len(list(self.session.info.peers_zid()))
        except Exception:  # noqa: BLE001 - client mode / no info: nothing to wait for
            return
        while time.monotonic() - start < limit:
            time.sleep(0.005)
            n = len(list(self.session.info.peers_zid()))
            if n != count:
                count, last_change = n, time.monotonic()
            elif time.monotonic() - last_change >= quiet:
                return

    @classmethod
    def from_config(cls, service: str, conf: BusConfig, **kwargs: Any) -> Bus:
        """Open where ``conf`` says (its robot id and Zenoh config file): every service's config
        is a :class:`shared.config.BusConfig`, so a service opens its bus from its own config and
        the command line's ``--robot-id``/``--zenoh-config`` reach it only through that config."""
        return cls(service, conf.robot_id, config_file=conf.zenoh_config, **kwargs)

    # -- publish ------------------------------------------------------------------------
    def _publisher(self, key: str, drop: bool) -> zenoh.Publisher:
        pub = self._publishers.get((key, drop))
        if pub is None:
            with self._lock:
                pub = self._publishers.get((key, drop))
                if pub is None:
                    cc = zenoh.CongestionControl.DROP if drop else zenoh.CongestionControl.BLOCK
                    pub = self.session.declare_publisher(
                        key, encoding=zenoh.Encoding(codec.ENCODING), congestion_control=cc
                    )
                    self._publishers[(key, drop)] = pub
        return pub

    def publish(self, key: str, message: Message, *, drop_if_congested: bool = False) -> None:
        """Encode and publish. Default blocks when the link is congested (nothing lost);
        ``drop_if_congested=True`` suits high-rate streams where the latest sample is what counts."""
        data = codec.encode(message, source=self.service)
        self.publish_raw(key, data, drop_if_congested=drop_if_congested)

    def publish_raw(self, key: str, data: bytes, *, drop_if_congested: bool = False) -> None:
        """Publish already encoded bytes (replay republishes original envelopes this way)."""
        self._publisher(key, drop_if_congested).put(data)
        self.counters.add("published")

    def emit(self, event: Event) -> None:
        """Publish an event on ``sw/<robot_id>/events/<TYPE>``."""
        self.publish(self.keys.event(event.TYPE), event)

    def wait_matching(self, key: str, timeout: float = 5.0) -> bool:
        """Wait until some subscriber matches ``key`` (so a publisher loses nothing at start)."""
        pub = self._publisher(key, False)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if _matching(pub):
                return True
            time.sleep(0.01)
        return _matching(pub)

    # -- subscribe ----------------------------------------------------------------------
    def subscribe(
        self,
        key: str,
        msg_type: type[M] | None,
        callback: Callable[[M], None],
        *,
        queue_size: int = 10_000,
    ) -> Subscription:
        """Call ``callback(message)`` for every valid message on ``key`` (in a worker thread).

        With ``msg_type`` given, messages of other types are invalid. Invalid messages are
        counted and reported as :class:`ErrorEvent`; the subscriber keeps running.
        """
        sub = Subscription(self, key, msg_type, callback, with_info=False, queue_size=queue_size)
        self._subscriptions.append(sub)
        return sub

    def subscribe_received(
        self, key: str, callback: Callable[[Received], None], *, queue_size: int = 100_000
    ) -> Subscription:
        """Like :meth:`subscribe` for any type, passing a :class:`Received` (key, envelope, raw bytes)."""
        sub = Subscription(self, key, None, callback, with_info=True, queue_size=queue_size)
        self._subscriptions.append(sub)
        return sub

    def _report_invalid(self, key: str, kind: str, error: str) -> None:
        if kind != "handler":
            self.counters.add("invalid")
        log.warning("invalid message on %s (%s): %s", key, kind, clip(error, 500))
        if not self._error_events or self._closed:
            return
        now = time.monotonic()
        with self._lock:
            start, n = self._error_window
            if now - start >= 1.0:
                start, n = now, 0
            if n >= ERROR_EVENTS_PER_SECOND:
                self._error_window = (start, n)
                return
            self._error_window = (start, n + 1)
        try:
            self.emit(ErrorEvent(source=self.service, key=clip(key, 1000), kind=kind, error=clip(error)))
        except Exception:  # noqa: BLE001 - reporting must never raise
            log.exception("could not emit ErrorEvent")

    # -- lifetime -----------------------------------------------------------------------
    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._status_stop.set()
        if self._status_thread is not None:
            self._status_thread.join(timeout=2.0)
        for sub in self._subscriptions:
            sub.close()
        for pool in self._executors:
            pool.shutdown(wait=False, cancel_futures=True)
        for ent in [*self._queryables, *self._watchers, *self._publishers.values()]:
            try:
                ent.undeclare()
            except Exception:  # noqa: BLE001
                pass
        if self._token is not None:
            try:
                self._token.undeclare()
            except Exception:  # noqa: BLE001
                pass
        try:
            self.session.close()
        except Exception:  # noqa: BLE001
            pass

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
