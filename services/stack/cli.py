"""Stack-level commands: ``skillweave router``, ``skillweave bus echo KEY``, ``skillweave up``.

``demo``, ``eval``, ``view`` and ``retrain`` are added here by their owners (each with its
own ``_register_<name>`` function called from :func:`register`).
"""

from __future__ import annotations

import argparse
from typing import Any

from shared.cli import wait_until_stopped


def register(sub: Any) -> None:
    p = sub.add_parser("router", help="run a Zenoh router in this Python process (stands in for zenohd)")
    p.add_argument(
        "--listen",
        action="append",
        default=None,
        help="endpoint to listen on (repeatable; default tcp/127.0.0.1:$SKILLWEAVE_BUS_PORT or 7447)",
    )
    p.set_defaults(func=cmd_router)

    b = sub.add_parser("bus", help="look at the bus")
    bs = b.add_subparsers(dest="bus_command", metavar="ACTION", required=True)
    e = bs.add_parser("echo", help="print decoded messages on a key expression, one line each")
    e.add_argument(
        "key",
        help="key expression: full (sw/arm0/robot/state) or relative to sw/<robot_id>/ "
        "(robot/state, events/*, **)",
    )
    e.add_argument("--json", action="store_true", help="print each message as one JSON object")
    e.add_argument(
        "--full",
        action="store_true",
        help="print arrays in full (default: arrays over 32 elements as <dtype shape>)",
    )
    e.add_argument("--count", type=int, default=0, help="exit after this many messages (0: run until Ctrl-C)")
    e.add_argument("--timeout", type=float, default=0.0, help="exit after this many seconds (0: never)")
    e.set_defaults(func=cmd_echo)
    a = bs.add_parser("alive", help="list the services whose liveliness token is present")
    a.set_defaults(func=cmd_alive)
    w = bs.add_parser(
        "spec",
        help="write the wire spec (JSON Schema of every message, the key registry) from the models",
        description="Generate spec/wire/v1/: index.json (envelope, encodings, message types with "
        "versions, keys with what they carry) and messages/<TYPE>.json (JSON Schema of each envelope "
        "as ?format=json answers carry it). The committed copy must match (a test checks).",
    )
    w.add_argument("--out", default=None, help="folder to write (default: the repository's spec/wire/v1)")
    w.add_argument("--check", action="store_true", help="write nothing; exit 1 if the folder is out of date")
    w.set_defaults(func=cmd_spec)

    from services.stack.up import add_arguments as add_up_arguments

    u = sub.add_parser(
        "up", help="start every service process that exists, keep them running, one log stream"
    )
    add_up_arguments(u)
    u.set_defaults(func=cmd_up)


def cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    import zenoh

    from shared.bus import make_zenoh_config

    conf = make_zenoh_config(args.zenoh_config, mode="router", listen=args.listen)
    session = zenoh.open(conf)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    print(
        f"router {session.zid()} listening on {conf.get_json('listen/endpoints')} (Ctrl-C stops)", flush=True
    )
    try:
        wait_until_stopped(stop)
    finally:
        session.close()
    return 0


def resolve_key(key: str, robot_id: str) -> str:
    from shared.keys import ROOT

    if key.startswith(ROOT + "/") or key == ROOT:
        return key
    return f"{ROOT}/{robot_id}/{key.lstrip('/')}"


def _brief_arrays(value: Any, limit: int = 32) -> Any:
    """Arrays as lists, or as ``<float32 (480, 640)>`` when over ``limit`` elements (images, point sets)."""
    import numpy as np

    if isinstance(value, np.ndarray):
        if value.size > limit:
            return f"<{value.dtype} {tuple(value.shape)}>"
        return value.tolist()
    if isinstance(value, dict):
        return {k: _brief_arrays(v, limit) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_brief_arrays(v, limit) for v in value]
    return value


def format_message(key: str, raw: bytes, as_json: bool, full: bool = False) -> str:
    """One line for a payload: decoded message, or why it is invalid (never raises: ``bus echo``
    is what one runs to look at a misbehaving sender, so it must outlive whatever that sends)."""
    import json

    try:
        return _format_message(key, raw, as_json, full)
    except Exception as exc:  # noqa: BLE001 - a payload that breaks formatting is shown as invalid
        if as_json:
            return json.dumps(
                {"key": key, "invalid": "format", "error": f"{type(exc).__name__}: {exc}"[:2000]}
            )
        return f"INVALID {key} (format): {type(exc).__name__}: {exc}"[:2000]


def _format_message(key: str, raw: bytes, as_json: bool, full: bool) -> str:
    import json
    import time

    from shared import codec
    from shared.messages import Message

    try:
        env = codec.decode_envelope(raw)
        msg: Message = codec.message_from_envelope(env)
    except codec.DecodeError as exc:
        if as_json:
            return json.dumps({"key": key, "invalid": exc.kind, "error": str(exc)})
        return f"INVALID {key} ({exc.kind}): {exc}"
    body = (
        msg.model_dump(mode="json", by_alias=True) if full else _brief_arrays(msg.model_dump(by_alias=True))
    )
    if as_json:
        return json.dumps(
            {
                "key": key,
                "type": env.type,
                "version": env.version,
                "id": env.id,
                "created": env.created,
                "source": env.source,
                "payload": body,
            },
            default=repr,  # bytes inside a free-form dict (DataReply.data) are not JSON
        )
    text = json.dumps(body, separators=(",", ":"), default=repr)
    if len(text) > 300:
        text = text[:297] + "..."
    stamp = time.strftime("%H:%M:%S", time.localtime(env.created)) + f"{env.created % 1:.3f}"[1:]
    return f"{stamp} {key} {env.type} {text}"


def cmd_echo(args: argparse.Namespace) -> int:
    import queue
    import signal
    import time

    import zenoh

    from shared.bus import Bus
    from shared.cliconfig import bus_config

    key = resolve_key(args.key, args.robot_id)
    items: queue.Queue[tuple[str, bytes]] = queue.Queue()
    signal.signal(signal.SIGTERM, lambda *_: items.put(("", b"")))
    with Bus.from_config(
        "cli", bus_config(args), liveliness=False, status_period=None, error_events=False
    ) as bus:

        def on_sample(sample: zenoh.Sample) -> None:
            try:
                items.put((str(sample.key_expr), sample.payload.to_bytes()))
            except Exception:  # noqa: BLE001, S110 - never raise into Zenoh's thread
                pass

        sub = bus.session.declare_subscriber(key, on_sample)
        if not args.json:
            print(f"echo {key} (Ctrl-C stops)", flush=True)
        n = 0
        deadline = time.monotonic() + args.timeout if args.timeout > 0 else None
        try:
            while args.count <= 0 or n < args.count:
                wait = 0.2 if deadline is None else min(0.2, deadline - time.monotonic())
                if deadline is not None and wait <= 0:
                    break
                try:
                    k, raw = items.get(timeout=max(0.01, wait))
                except queue.Empty:
                    continue
                if not k:
                    break
                print(format_message(k, raw, args.json, args.full), flush=True)
                n += 1
        except KeyboardInterrupt:
            pass
        finally:
            sub.undeclare()
    return 0


def cmd_alive(args: argparse.Namespace) -> int:
    from shared.bus import Bus
    from shared.cliconfig import bus_config

    with Bus.from_config("cli", bus_config(args), liveliness=False, status_period=None) as bus:
        names = sorted(bus.alive_services(timeout=2.0))
    print("\n".join(names) if names else "(no service is alive)")
    return 0


def cmd_spec(args: argparse.Namespace) -> int:
    import sys
    from pathlib import Path

    from shared.wire_spec import REGENERATE, SPEC_DIR, compare_spec, write_spec

    folder = Path(args.out) if args.out else SPEC_DIR
    if args.check:
        diffs = compare_spec(folder)
        for line in diffs:
            print(line, file=sys.stderr)
        if diffs:
            print(
                f"{folder} is out of date ({len(diffs)} file(s)); regenerate: {REGENERATE}", file=sys.stderr
            )
            return 1
        print(f"{folder} is in step with the models")
        return 0
    changed = write_spec(folder)
    print(
        f"{folder}: {len(changed)} file(s) written or removed"
        + (": " + ", ".join(changed) if changed else "")
    )
    return 0


def cmd_up(args: argparse.Namespace) -> int:
    from services.stack.up import run_up
    from shared.cliconfig import config_from_args
    from shared.config import UpConfig

    return run_up(config_from_args(UpConfig, args))
