"""``skillweave up``: start the service processes that exist, as children of one
:class:`services.stack.supervisor.Supervisor`, and keep them running until Ctrl-C / SIGTERM.

Why a supervisor of our own: there is no Docker engine here and no ``zenohd``; a developer
wants one command that brings the stack up, shows every process's log prefixed with its
name, says who is ready (liveliness tokens), restarts a service that crashed (with back-off,
as compose's ``restart: unless-stopped`` does for the containers) and stops everything
cleanly on Ctrl-C. The restart rules and the states are described in
:mod:`services.stack.supervisor`.

Which command starts each service lives in :data:`SERVICE_COMMANDS` — the one place to
change when a service renames its command. A candidate is used when the ``skillweave``
parser accepts it (so services not written yet are simply skipped). ``up``'s settings are
:class:`shared.config.UpConfig`; :func:`run_up` takes that config, not the parsed flags.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import signal
import threading
import time
from collections.abc import Sequence

from services.stack.supervisor import RestartPolicy, Supervisor
from shared.config import RESTART_MODES, UpConfig

#: service name -> candidate argument lists (first that parses wins); start order is this order.
SERVICE_COMMANDS: dict[str, list[list[str]]] = {
    "recorder": [["recorder"]],
    "robot": [["robot", "serve"], ["robot", "run"], ["robot"]],
    "perception": [["perception", "serve"], ["perception", "run"], ["perception"]],
    "skills": [["skills", "serve"], ["skills", "run"]],
    "agent": [["agent", "serve"], ["agent", "run"], ["agent"]],
    # the page: its address and port from $SKILLWEAVE_WEB_HOST / $SKILLWEAVE_WEB_HTTP_PORT (compose
    # sets the host to 0.0.0.0 inside its container), so `up` and compose run the same command
    "web": [["web"]],
}


def web_url() -> str:
    """Where ``skillweave web`` started by ``up`` serves the page (its settings from the environment,
    as the child reads them); bound off loopback it also needs the token, which it prints itself."""
    from services.web.service import page_address
    from shared.config import WebConfig

    return page_address(WebConfig.from_env())


def command_available(argv: Sequence[str]) -> bool:
    """Whether ``skillweave <argv>`` parses to a command with a handler (quietly)."""
    from shared.cli import build_parser

    parser = build_parser()
    with contextlib.redirect_stderr(io.StringIO()), contextlib.redirect_stdout(io.StringIO()):
        try:
            ns = parser.parse_args(list(argv))
        except SystemExit:
            return False
    return getattr(ns, "func", None) is not None


def resolve_services(names: Sequence[str] | None = None) -> dict[str, list[str]]:
    """The command for each wanted service that exists now (in start order)."""
    wanted = list(SERVICE_COMMANDS) if not names else list(names)
    unknown = [n for n in wanted if n not in SERVICE_COMMANDS]
    if unknown:
        raise ValueError(f"unknown service(s) {', '.join(unknown)}; known: {', '.join(SERVICE_COMMANDS)}")
    out: dict[str, list[str]] = {}
    for name in SERVICE_COMMANDS:
        if name not in wanted:
            continue
        for candidate in SERVICE_COMMANDS[name]:
            if command_available(candidate):
                out[name] = candidate
                break
    return out


def describe_policy(policy: RestartPolicy) -> str:
    if policy.mode == "no":
        return "no (a service that exits stays stopped)"
    limit = "no limit" if policy.limit is None else f"at most {policy.limit} in a row"
    return (
        f"{policy.mode} ({limit}; back-off {policy.backoff_s:g} s doubling to {policy.backoff_max_s:g} s, "
        f"reset after {policy.reset_after_s:g} s up)"
    )


def policy_from_config(conf: UpConfig) -> RestartPolicy:
    """The :class:`RestartPolicy` of ``up``'s settings (ValueError with the reason when they are bad)."""
    return RestartPolicy(
        mode=conf.restart,
        max_restarts=conf.max_restarts,
        backoff_s=conf.backoff,
        backoff_max_s=conf.backoff_max,
        reset_after_s=conf.reset_after,
    )


def add_arguments(u: argparse.ArgumentParser) -> None:
    """``skillweave up``'s flags (registered by :mod:`services.stack.cli`)."""
    u.add_argument(
        "--services",
        help="comma-separated subset (default: all that exist) of recorder,robot,perception,skills,agent,web",
    )
    u.add_argument("--router", action="store_true", help="also start a router first")
    u.add_argument("--dry-run", action="store_true", help="print what would start and exit")
    u.add_argument(
        "--restart",
        choices=RESTART_MODES,
        default="unless-stopped",
        help="restart a service that crashed (non-zero exit or signal; exit 0 is a deliberate end): "
        "unless-stopped (default: always, with back-off), on-failure (up to --max-restarts, default 5, "
        "failures in a row), no",
    )
    u.add_argument(
        "--max-restarts",
        type=int,
        default=None,
        metavar="N",
        help="give a service up after N restarts in a row that did not stay up --reset-after seconds",
    )
    u.add_argument(
        "--backoff", type=float, default=0.5, metavar="S", help="first restart delay (default 0.5 s)"
    )
    u.add_argument(
        "--backoff-max", type=float, default=30.0, metavar="S", help="longest restart delay (default 30 s)"
    )
    u.add_argument(
        "--reset-after",
        type=float,
        default=30.0,
        metavar="S",
        help="a run this long resets the back-off and the failure count (default 30 s)",
    )


def run_up(conf: UpConfig) -> int:
    """``skillweave up``: start, supervise until Ctrl-C / SIGTERM (or nothing is left), stop in order."""
    from shared.bus import Bus

    names = conf.service_names()
    try:
        services = resolve_services(names)
        policy = policy_from_config(conf)
    except ValueError as exc:
        print(f"up: {exc}")
        return 2
    missing = [n for n in (names or SERVICE_COMMANDS) if n not in services]
    global_args = ["--robot-id", conf.robot_id] + (
        ["--zenoh-config", conf.zenoh_config] if conf.zenoh_config else []
    )
    if conf.dry_run:
        for name, argv in services.items():
            print(f"{name}: skillweave {' '.join(global_args + argv)}")
        for name in missing:
            print(f"{name}: (no command registered yet: skipped)")
        return 0
    if not services:
        print("up: no service command is registered yet")
        return 1
    sup = Supervisor(global_args=global_args, policy=policy)
    for name in missing:
        sup.log("up", f"{name}: no command registered yet, skipped")
    sup.log("up", f"restart policy: {describe_policy(policy)}")
    if "web" in services:
        sup.log("up", f"the page: {web_url()} (once web is ready; it prints the token when one is needed)")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        if conf.router:
            sup.start("router", ["router"], token=False)
            stop.wait(1.0)
        with Bus.from_config("up", conf, status_period=None) as bus:
            bus.watch_alive(None, sup.on_alive)
            for name, argv in services.items():
                sup.start(name, argv)
            sup.tick()
            checked = time.monotonic()
            while not stop.wait(0.2):
                if time.monotonic() - checked >= 2.0:
                    sup.reconcile(bus.alive_services(timeout=0.3))
                    checked = time.monotonic()
                sup.tick()
                if sup.settled():
                    sup.log("up", "every service has stopped")
                    break
    except KeyboardInterrupt:
        pass
    finally:
        sup.log("up", "stopping...")
        sup.stop()
    failed = sup.failed()
    sup.log("up", "stopped" + (f"; ended badly: {', '.join(failed)}" if failed else ""))
    return 1 if failed else 0
