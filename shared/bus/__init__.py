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

Parts (import from ``shared.bus``; the parts are an implementation detail): :mod:`.config`
(Zenoh configuration and ports), :mod:`.errors`, :mod:`.subscription` (queues, workers,
counters), :mod:`.queryable` (verbs and ``get``), :mod:`.json_api` (``?format=json``),
:mod:`.health` (liveliness, readiness, status), :mod:`.core` (the :class:`Bus` itself).
"""

from __future__ import annotations

from .config import DEFAULT_PORT, ENV_CONFIG, ENV_PORT, bus_port, free_port, make_zenoh_config
from .core import ERROR_EVENTS_PER_SECOND, Bus
from .errors import MAX_ERROR_CHARS, BusError, BusTimeout, NoResponder, RemoteError
from .json_api import REPLY_FORMATS, decode_json_request, reply_format, reply_json
from .subscription import Counters, Received, Subscription

__all__ = [
    "DEFAULT_PORT",
    "ENV_CONFIG",
    "ENV_PORT",
    "ERROR_EVENTS_PER_SECOND",
    "MAX_ERROR_CHARS",
    "REPLY_FORMATS",
    "Bus",
    "BusError",
    "BusTimeout",
    "Counters",
    "NoResponder",
    "Received",
    "RemoteError",
    "Subscription",
    "bus_port",
    "decode_json_request",
    "free_port",
    "make_zenoh_config",
    "reply_format",
    "reply_json",
]
