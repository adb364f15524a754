"""The skillweave bus: typed messages over Eclipse Zenoh between independent processes.

Why a helper at all: every process needs the same things — one way to open a session that
finds the others on this machine without multicast, typed publish/subscribe where invalid
input is counted and reported instead of crashing the receiver, verbs (queryables) whose
failures come back to the caller as errors, liveliness tokens, and 1 Hz counters.

API::

    from shared.bus import Bus, BusTimeout, RemoteError
    from shared.messages import RobotState, ModeRequest, Reply

    with Bus("robot", robot_id="arm0") as bus:                 # peer on loopback
        bus.publish(bus.keys.robot_state, state)                # typed publish (msgpack)
        bus.subscribe(bus.keys.robot_state, RobotState, print)  # validates; bad input -> ErrorEvent
        bus.queryable(bus.keys.robot_mode, ModeRequest, lambda req: Reply())  # raise -> error reply
        reply = bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"), Reply, timeout=2.0)
        bus.emit(EpisodeStarted(...))                           # -> sw/arm0/events/EpisodeStarted
        bus.watch_alive("agent", lambda service, alive: ...)    # liveliness of another process

Nothing a sender does can stop a receiver: every payload that fails to decode is counted as
``invalid`` and reported as an ``ErrorEvent``; a callback or handler that raises (anything at all)
is counted and reported too, and its worker thread goes on with the next message. A worker thread
that died anyway (or a thread a service registered with :meth:`Bus.register_worker`) makes the
service report ``healthy: false``.

Readiness: ``Bus(service, ready=False)`` holds no liveliness token until :meth:`Bus.mark_ready`
(a service says so once it answers its verbs); every service's Bus answers
``sw/<id>/<service>/health`` with a :class:`HealthReply` (ready, healthy, dead workers, counters),
which ``skillweave health SERVICE`` asks.

Every queryable also answers ``?format=json`` (``sw/arm0/skills/list?format=json``) with the
same envelope as plain JSON (arrays as nested lists with their dtype named), for tools that are
not this project's Python code; the wire spec of every message is ``spec/wire/v1/``.

``get`` raises :class:`BusTimeout` when no reply came within ``timeout`` seconds,
:class:`NoResponder` (a ``BusTimeout``) at once when no queryable matches the key, and
:class:`RemoteError` when the handler failed or answered ``ok=False`` (``.reply`` holds it).

How processes find each other (measured on this machine, zenoh 1.10.2): every peer asks to
listen on ``tcp/127.0.0.1:<port>`` (default 7447, env ``SKILLWEAVE_BUS_PORT``) *and* on an
ephemeral loopback port, and connects to ``tcp/127.0.0.1:<port>``; failures of either are not
fatal. The first process gets the well-known port, the others connect to it, and gossip
scouting (multicast off) tells them about each other's ephemeral ports so they form a full
mesh — peers do not forward for each other, so the mesh matters. When the holder of the
well-known port exits, the mesh stays up and the next process to start takes the port over;
the others reconnect to it. Nothing leaves 127.0.0.1. ``open()`` returns once connected to
the well-known port; the constructor then waits (≤ 1 s, typically ~25 ms) until gossip has
connected it to the rest, and a ``get`` from a session younger than 0.5 s that finds nobody
retries briefly — so a one-shot command can ask at once.

Client or router mode (or anything else Zenoh can do: TLS, ACL) comes from a Zenoh JSON5
file: ``--zenoh-config FILE`` or env ``ZENOH_CONFIG``; ``skillweave router`` runs a router.

Tests and parallel runs isolate themselves with their own ``SKILLWEAVE_BUS_PORT`` (see
:func:`free_port`) and a unique robot id; child processes inherit the environment.
"""

from __future__ import annotations

import json
import logging
import queue
import re
import socket
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any, TypeVar

import zenoh
from pydantic import ValidationError

from shared import codec, wire_schema
from shared.keys import Keys
from shared.keys import timeout as verb_timeout
from shared.messages import Empty, Envelope, ErrorEvent, Event, HealthReply, Message, Reply, ServiceStatus

log = logging.getLogger(__name__)

DEFAULT_PORT = 7447
ENV_PORT = "SKILLWEAVE_BUS_PORT"
ENV_CONFIG = "ZENOH_CONFIG"

#: At most this many ErrorEvents per second per process; the rest are only counted.
ERROR_EVENTS_PER_SECOND = 20

_NAME = re.compile(r"[A-Za-z0-9_-]+")

#: Error texts in replies and ErrorEvents are cut to this many characters.
MAX_ERROR_CHARS = 2000


def _clip(text: str, limit: int = MAX_ERROR_CHARS) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Reply)


class BusError(RuntimeError):
    """A bus operation failed."""


class BusTimeout(BusError):
    """No reply arrived within the timeout."""


class NoResponder(BusTimeout):
    """Nobody serves this key (the query finished with no reply at all)."""


class RemoteError(BusError):
    """The remote handler failed or answered ``ok=False``; ``reply`` is what it sent (if decodable)."""

    def __init__(self, message: str, reply: Reply | None = None, key: str = "") -> None:
        super().__init__(message)
        self.reply = reply
        self.key = key


def free_port() -> int:
    """A currently free TCP port on 127.0.0.1 (for tests: ``SKILLWEAVE_BUS_PORT``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bus_port() -> int:
    from shared.config import env_int  # every variable is read there

    return env_int(ENV_PORT)


def make_zenoh_config(
    config_file: str | None = None,
    *,
    mode: str | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    port: int | None = None,
) -> zenoh.Config:
    """Build the Zenoh config.

    With a file (argument, else env ``ZENOH_CONFIG``) the file is used as is, with ``mode``/
    ``listen``/``connect`` applied on top when given. Without one: peer on loopback, multicast
    scouting off, gossip on, listen on the well-known port (if free) and an ephemeral one,
    connect to the well-known port.
    """
    from shared.config import env

    config_file = config_file or env(ENV_CONFIG)
    if config_file:
        conf = zenoh.Config.from_file(config_file)
        if mode:
            conf.insert_json5("mode", f'"{mode}"')
        if listen is not None:
            conf.insert_json5("listen/endpoints", _json_list(listen))
        if connect is not None:
            conf.insert_json5("connect/endpoints", _json_list(connect))
        return conf
    port = port or bus_port()
    well_known = f"tcp/127.0.0.1:{port}"
    mode = mode or "peer"
    if listen is None:
        listen = [well_known] if mode == "router" else [well_known, "tcp/127.0.0.1:0"]
    if connect is None:
        connect = [] if mode == "router" else [well_known]
    conf = zenoh.Config()
    conf.insert_json5("mode", f'"{mode}"')
    conf.insert_json5("listen/endpoints", _json_list(listen))
    conf.insert_json5("connect/endpoints", _json_list(connect))
    if mode != "router":
        conf.insert_json5("listen/exit_on_failure", "false")
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", "0")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    # open() waits this long for scouting when it has no connection; the first process has
    # nobody to find (joiners connect to the well-known port inside open() either way)
    conf.insert_json5("scouting/delay", "0")
    return conf


def _matching(pub: zenoh.Publisher) -> bool:
    # the 1.10 stubs say bool; at run time it is a MatchingStatus with ``.matching``
    status: Any = pub.matching_status
    return bool(getattr(status, "matching", status))


def _json_list(items: list[str]) -> str:
    return "[" + ",".join(f'"{i}"' for i in items) + "]"


# -- JSON for tools that are not this project's code (``?format=json``) -------------------------

#: Values of the ``format`` selector parameter every queryable understands.
REPLY_FORMATS = ("msgpack", "json")
_ENVELOPE_KEYS = frozenset(("type", "version", "id", "created", "source", "payload"))


def reply_format(query: zenoh.Query) -> str:
    """The format a query asks for: ``msgpack`` (default) or ``json`` (``?format=json``).

    ``ValueError`` naming the known formats for any other value."""
    value = query.parameters.get("format")
    if value is None or value.strip() == "":
        return "msgpack"
    fmt = value.strip().lower()
    if fmt not in REPLY_FORMATS:
        shown = value if len(value) <= 40 else value[:37] + "..."
        raise ValueError(
            f"unknown format {shown!r} in the selector of {query.key_expr}: "
            f"use ?format=json (plain JSON) or ?format=msgpack (the default)"
        )
    return fmt


def _json_request(query: zenoh.Query, fmt: str) -> bool:
    """A request payload is JSON when its encoding says so, or when the query asks for JSON
    and its payload is not marked msgpack (a tool's ``z_get -p '{...}'`` sends ``zenoh/bytes``)."""
    encoding = str(query.encoding)
    if encoding.startswith("application/json"):
        return True
    return fmt == "json" and not encoding.startswith("application/msgpack")


def _too_deep(obj: Any, limit: int = codec.MAX_DEPTH) -> bool:
    """Whether maps/lists nest deeper than ``limit`` (iterative, as the codec checks msgpack)."""
    stack: list[tuple[Any, int]] = [(obj, 1)]
    while stack:
        node, depth = stack.pop()
        for child in node.values() if isinstance(node, dict) else node:
            if isinstance(child, (dict, list)):
                if depth >= limit:
                    return True
                stack.append((child, depth + 1))
    return False


def decode_json_request(raw: bytes, expected: type[M] | None = None) -> M:
    """A JSON request as its model, checked as strictly as a msgpack one (raises only
    :class:`codec.DecodeError`).

    ``raw`` is either the request's payload object (``{"include_image": true}``; fields with a
    default may be left out) or its whole envelope (``{"type": "CaptureRequest", "version": 1,
    "payload": {...}}``, strict like a msgpack envelope). Arrays may be nested lists or
    ``{"dtype", "shape", "data"}`` objects (lists or base64). Then the same checks as for
    msgpack: nesting depth, envelope types, message type and version, field validation, and the
    type's ``MAX_BYTES`` (of the request as it would travel in msgpack)."""
    if len(raw) > codec.MAX_MESSAGE_BYTES:
        raise codec.DecodeError(
            f"JSON request of {len(raw)} bytes exceeds the limit {codec.MAX_MESSAGE_BYTES}", kind="oversized"
        )
    try:
        obj = json.loads(raw)
    except RecursionError:
        raise codec.DecodeError("JSON request nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise codec.DecodeError(f"not a JSON request: {exc}"[:2000]) from None
    if not isinstance(obj, dict):
        raise codec.DecodeError(f"a JSON request must be an object, got {type(obj).__name__}")
    cls: type[Message] = expected if expected is not None and expected.TYPE else Empty
    if "type" in obj and "payload" in obj and obj.keys() <= _ENVELOPE_KEYS:
        env: dict[str, Any] = obj
    else:
        env = {"type": cls.TYPE, "version": cls.VERSION, "payload": obj}
    if _too_deep(env):
        raise codec.DecodeError(f"message nested deeper than {codec.MAX_DEPTH} levels")
    try:
        if isinstance(env.get("payload"), dict):
            env = {**env, "payload": wire_schema.from_json_value(env["payload"])}
        envelope = Envelope.model_validate(env)
    except ValidationError as exc:
        raise codec.DecodeError(
            f"malformed envelope: {exc.errors()[0].get('msg')}"[:2000], "validation"
        ) from None
    except Exception as exc:  # noqa: BLE001 - a malformed array object, or whatever numpy raises
        raise codec.DecodeError(
            f"invalid JSON request: {type(exc).__name__}: {exc}"[:2000], "validation"
        ) from None
    message: M = codec.message_from_envelope(envelope, expected)
    try:
        codec.encode(message)
    except codec.MessageTooLarge as exc:
        raise codec.DecodeError(str(exc), kind="oversized") from None
    except Exception as exc:  # noqa: BLE001 - a validated message that cannot travel is still invalid
        raise codec.DecodeError(
            f"invalid request: {type(exc).__name__}: {exc}"[:2000], "validation"
        ) from None
    return message


def reply_json(data: bytes) -> bytes:
    """The msgpack envelope ``data`` (as :func:`codec.encode` made it) as plain JSON: the same
    ``type, version, id, created, source, payload``, every array ``{"dtype", "shape", "data"}``
    with ``data`` as nested lists (``null`` for NaN/inf: ``arrays="lists"`` of
    :mod:`shared.wire_schema`), so ``json.loads`` alone reads it. The schema of each type is
    ``spec/wire/v1/messages/<TYPE>.json``."""
    envelope = codec.decode_envelope(data)
    text = wire_schema.envelope_to_json(envelope.model_dump(), arrays="lists")
    if len(text) > codec.MAX_MESSAGE_BYTES:
        raise codec.MessageTooLarge(
            f"{envelope.type} is {len(text)} bytes as JSON, over {codec.MAX_MESSAGE_BYTES}"
        )
    return text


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


class Bus:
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

    #: A session younger than this retries a get that found nobody (the mesh may still be forming).
    YOUNG_SECONDS = 0.5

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
    def from_args(cls, service: str, args: Any, **kwargs: Any) -> Bus:
        """Open from the global CLI flags (``--robot-id``, ``--zenoh-config``)."""
        robot_id = getattr(args, "robot_id", "arm0")
        return cls(service, robot_id, config_file=getattr(args, "zenoh_config", None), **kwargs)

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
        log.warning("invalid message on %s (%s): %s", key, kind, _clip(error, 500))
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
            self.emit(ErrorEvent(source=self.service, key=_clip(key, 1000), kind=kind, error=_clip(error)))
        except Exception:  # noqa: BLE001 - reporting must never raise
            log.exception("could not emit ErrorEvent")

    # -- queryables and get -------------------------------------------------------------
    def queryable(
        self,
        key: str,
        request_type: type[M] | None,
        handler: Callable[[M], Reply],
        *,
        workers: int = 1,
    ) -> Any:
        """Serve ``key``: ``handler(request) -> Reply`` runs in a worker thread.

        A request that fails validation, a handler that raises, or one that returns something
        other than a Reply, all answer the caller with ``Reply(ok=False, error=...)``.

        Tools that are not this project's Python code ask with the selector parameter
        ``?format=json`` (``sw/arm0/skills/list?format=json``): the answer is the same envelope
        as plain JSON (encoding ``application/json``, arrays as ``{"dtype", "shape", "data"}``
        with ``data`` nested lists, ``null`` for NaN; see :func:`reply_json`), and the request
        payload may be empty (the request's defaults) or JSON (:func:`decode_json_request`).
        ``format=msgpack`` is the default; any other value gets a Zenoh error reply
        (``text/plain``) that names the formats.
        """
        pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"q:{key}")
        self._executors.append(pool)

        def serve(query: zenoh.Query) -> None:
            try:
                try:
                    fmt = reply_format(query)
                except ValueError as exc:  # an unknown ?format=: no body we could pick is readable
                    self._report_invalid(key, "validation", str(exc))
                    query.reply_err(str(exc), encoding=zenoh.Encoding.TEXT_PLAIN)
                    return
                reply = self._handle_query(key, query, request_type, handler, fmt)
                data = self._encode_reply(key, reply, fmt)
                encoding = (
                    zenoh.Encoding.APPLICATION_JSON if fmt == "json" else zenoh.Encoding(codec.ENCODING)
                )
                query.reply(key, data, encoding=encoding)
                self.counters.add("published")
            except BaseException:  # noqa: BLE001 - e.g. the session closed meanwhile; keep serving
                log.exception("could not answer query on %s", key)
            finally:
                try:
                    query.drop()
                except Exception:  # noqa: BLE001, S110 - already dropped
                    pass

        def on_query(query: zenoh.Query) -> None:
            try:
                pool.submit(serve, query)
            except Exception:  # noqa: BLE001 - pool shut down (closing): never raise into Zenoh
                query.drop()

        q = self.session.declare_queryable(key, on_query)
        self._queryables.append(q)
        return q

    def _encode_reply(self, key: str, reply: Reply, fmt: str) -> bytes:
        """``reply`` as the caller asked (msgpack, or JSON for ``?format=json``). A reply that
        cannot be sent (over its type's ``MAX_BYTES``, or not writable as JSON) becomes an error
        reply in the same format, so the caller learns why instead of timing out."""
        try:
            data = codec.encode(reply, source=self.service)  # the size limit holds for both formats
            return reply_json(data) if fmt == "json" else data
        except Exception as exc:  # noqa: BLE001 - too large, or not encodable: say so
            log.error("reply on %s cannot be sent: %s", key, exc)
            self.counters.add("handler_errors")
            self._report_invalid(key, "handler", f"reply not sent: {type(exc).__name__}: {exc}")
            what = "the reply could not be sent" + (" as JSON" if fmt == "json" else "")
            error = Reply(ok=False, error=_clip(f"{what}: {type(exc).__name__}: {exc}"))
            data = codec.encode(error, source=self.service)
            return reply_json(data) if fmt == "json" else data

    def _handle_query(
        self,
        key: str,
        query: zenoh.Query,
        request_type: type[M] | None,
        handler: Callable[[M], Reply],
        fmt: str = "msgpack",
    ) -> Reply:
        self.counters.add("received")
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            if not raw:
                request: Any = (
                    Empty() if request_type is None else request_type()
                )  # clear if fields are required
            elif _json_request(query, fmt):
                request = decode_json_request(raw, request_type)
            else:
                request = codec.decode(raw, request_type)
        except codec.DecodeError as exc:
            self._report_invalid(key, exc.kind, str(exc))
            return Reply(ok=False, error=_clip(f"invalid request: {exc}"))
        except Exception as exc:  # noqa: BLE001 - e.g. pydantic on empty payload
            self._report_invalid(key, "validation", str(exc))
            return Reply(ok=False, error=_clip(f"invalid request: {type(exc).__name__}: {exc}"))
        try:
            result = handler(request)
        except BaseException as exc:  # noqa: BLE001 - the caller gets the error, the server keeps going
            log.exception("handler for %s raised", key)
            self.counters.add("handler_errors")
            self._report_invalid(key, "handler", f"{type(exc).__name__}: {exc}")
            return Reply(ok=False, error=_clip(f"{type(exc).__name__}: {exc}"))
        if not isinstance(result, Reply):
            return Reply(ok=False, error=f"handler returned {type(result).__name__}, not a Reply")
        return result

    def get(
        self,
        key: str,
        request: Message | None = None,
        reply_type: type[R] = Reply,  # type: ignore[assignment]
        timeout: float | None = None,
        *,
        raise_on_error: bool = True,
    ) -> R:
        """Ask the queryable on ``key`` and return its (first) reply as ``reply_type``.

        ``timeout`` in seconds (default: ``keys.TIMEOUTS`` for the verb, else 5 s).
        Raises :class:`NoResponder`, :class:`BusTimeout`, :class:`RemoteError` (the handler
        raised, or answered ``ok=False`` and ``raise_on_error``), :class:`BusError` (bad reply).
        """
        if timeout is None:
            parts = key.split("/")
            timeout = verb_timeout(".".join(parts[-2:])) if len(parts) >= 2 else verb_timeout("default")
        if request is not None and "reply_timeout" in type(request).model_fields:
            if getattr(request, "reply_timeout", None) is None:
                # the answering side must know when this caller stops waiting (a motion the
                # caller was told timed out must never start later)
                request = request.model_copy(update={"reply_timeout": float(timeout)})
        payload = codec.encode(request, source=self.service) if request is not None else None
        t0 = time.monotonic()
        kwargs: dict[str, Any] = {"timeout": float(timeout), "target": zenoh.QueryTarget.BEST_MATCHING}
        if payload is not None:
            kwargs["payload"] = payload
            kwargs["encoding"] = zenoh.Encoding(codec.ENCODING)
        first: zenoh.Reply | None = None
        while True:
            for r in self.session.get(key, **kwargs):
                first = r
                break
            elapsed = time.monotonic() - t0
            young = time.monotonic() - self._opened < self.YOUNG_SECONDS
            if first is not None or not young or elapsed + 0.05 >= timeout:
                break
            time.sleep(0.05)  # nobody yet, but this session is new: the mesh may still be forming
            kwargs["timeout"] = max(0.01, float(timeout) - (time.monotonic() - t0))
        if first is None:
            if elapsed < timeout * 0.9:
                raise NoResponder(f"nobody answers {key} (no queryable replied after {elapsed:.2f} s)")
            raise BusTimeout(f"no reply from {key} within {timeout:.1f} s")
        if first.ok is None:
            err = first.err
            text = err.payload.to_bytes().decode("utf-8", "replace") if err is not None else "unknown error"
            if "timeout" in text.lower() or "timed out" in text.lower():
                raise BusTimeout(f"no reply from {key} within {timeout:.1f} s ({text})")
            raise RemoteError(f"{key}: {text}", key=key)
        self.counters.add("received")
        try:
            message: Message = codec.decode(first.ok.payload.to_bytes())
        except codec.DecodeError as exc:
            self._report_invalid(key, exc.kind, str(exc))
            raise BusError(f"invalid reply from {key}: {exc}") from None
        if not isinstance(message, Reply):
            raise BusError(f"reply from {key} is a {message.TYPE}, not a Reply")
        if not message.ok and raise_on_error:
            raise RemoteError(f"{key}: {message.error or 'failed'}", reply=message, key=key)
        if not isinstance(message, reply_type):
            if not message.ok:
                return message  # type: ignore[return-value]  # an error reply of the base type
            raise BusError(f"reply from {key} is a {message.TYPE}, expected {reply_type.TYPE}")
        return message

    # -- liveliness ---------------------------------------------------------------------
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
            dead_workers=[_clip(d, 200) for d in dead[:256]],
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
