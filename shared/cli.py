"""The ``skillweave`` command line: one entry point that reaches every service.

Each service package owns its commands in ``services/<name>/cli.py``, a module with a
``register(subparsers)`` function that adds its sub-commands and sets
``func=handler`` on each parser. Handlers take the parsed ``argparse.Namespace`` and
return an exit code. ``register`` must stay cheap: heavy imports (mujoco, torch, open3d)
belong inside the handlers, so ``skillweave --help`` and ``skillweave estop`` start fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence

# Modules whose ``register`` adds commands, in the order they appear in ``--help``.
COMMAND_MODULES: tuple[str, ...] = (
    "services.demo.cli",  # demo, eval, retrain
    "services.stack.cli",  # up, router, bus
    "services.robot.cli",  # robot, estop
    "services.perception.cli",  # perception, calibrate, scene
    "services.skills.cli",  # skills
    "services.agent.cli",  # agent, chat, say
    "services.recorder.cli",  # recorder, recordings, replay
    "services.viewer.cli",  # view
)


def wait_until_stopped(stop: threading.Event | None = None, poll: float = 0.5) -> None:
    """Block a long-running command until SIGTERM or Ctrl-C; its ``finally`` then cleans up.

    Pass ``stop`` when the SIGTERM handler must be in place before start-up (so a SIGTERM that
    arrives while the service is still opening its bus is not lost); otherwise one is installed.
    """
    if stop is None:
        stop = threading.Event()
        signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        while not stop.wait(poll):
            pass
    except KeyboardInterrupt:
        pass


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skillweave",
        description="Teach a robot arm skills from a few demonstrations and command it in plain language.",
    )
    parser.add_argument("--robot-id", default=os.environ.get("SKILLWEAVE_ROBOT_ID", "arm0"),
                        help="robot id in every key expression sw/<robot_id>/... (env SKILLWEAVE_ROBOT_ID)")
    parser.add_argument("--zenoh-config", default=os.environ.get("ZENOH_CONFIG"),
                        help="Zenoh JSON5 config file (env ZENOH_CONFIG); default: peer on loopback")
    parser.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:
                continue
            raise
        register = getattr(module, "register", None)
        if register is not None:
            register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(levelname).1s %(name)s: %(message)s",
        stream=sys.stderr,
    )
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
