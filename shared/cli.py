"""The ``skillweave`` command line: one entry point that reaches every service.

Each service package owns its commands in ``services/<name>/cli.py``, a module with a
``register(subparsers)`` function that adds its sub-commands and sets
``func=handler`` on each parser. Handlers take the parsed ``argparse.Namespace`` and
return an exit code. ``register`` must stay cheap: heavy imports (mujoco, torch, open3d)
belong inside the handlers, so ``skillweave --help`` and ``skillweave estop`` start fast.

The habits every command shares live here, so they are the same everywhere:

- ``--version``; ``-v``/``-q`` before or after the verb (``skillweave skills list -v``);
- one logging setup (:func:`setup_logging`): stderr, and third-party chatter (httpx request
  lines, PyOpenGL's accelerate notice, absl, ...) only with ``-v``;
- errors on stderr, one line, no traceback (:class:`CommandError`, :func:`require_folder`);
- progress bars on stderr only when it is a terminal (:class:`Progress`): stdout stays the
  plain lines that scripts and CI read;
- one place for settings: every variable and default folder is in :mod:`shared.config` (the
  user's data folder, the calibration, the library...), so no command writes state into whatever
  folder it happens to be run from; each command's flags are checked against its config
  (:mod:`shared.cliconfig`).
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
from pathlib import Path
from types import TracebackType
from typing import Any

from shared.config import ENV_ROBOT_ID, ENV_ZENOH_CONFIG, env, env_str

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
    "services.web.cli",  # web
)

#: Loggers of libraries that talk at INFO about things a user did not ask about (httpx logs
#: every request line, PyOpenGL that its C accelerator is missing, ...): WARNING unless ``-v``.
NOISY_LOGGERS: tuple[str, ...] = (
    "httpx",
    "httpcore",
    "OpenGL",
    "absl",
    "urllib3",
    "filelock",
    "huggingface_hub",
    "sentence_transformers",
    "PIL",
    "matplotlib",
    "trimesh",
    "open3d",
)

_quiet = False  # set by main(): -q turns progress bars off too


class CommandError(Exception):
    """A user-facing failure: :func:`main` prints ``error: <message>`` on stderr and exits with
    ``code`` (no traceback; the message says what to do)."""

    def __init__(self, message: str, code: int = 1) -> None:
        super().__init__(message)
        self.code = code


def package_version() -> str:
    """The installed distribution's version (``pyproject.toml`` is its one source)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("skillweave")
    except PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def require_folder(path: str | os.PathLike[str], what: str) -> Path:
    """``path`` as a Path when it is an existing folder; :class:`CommandError` otherwise.

    Commands that read a folder (a skill library, recordings) refuse a missing one instead of
    reporting it as empty: a typo must not look like "no skills"."""
    p = Path(path)
    if not p.exists():
        raise CommandError(f"{what} {p} does not exist")
    if not p.is_dir():
        raise CommandError(f"{what} {p} is not a folder")
    return p


def progress_enabled() -> bool:
    """Bars only for a person: stderr is a terminal (not a pipe, file or CI log), not ``-q``,
    not ``TERM=dumb``."""
    if _quiet or os.environ.get("TERM") == "dumb":
        return False
    return _isatty(sys.stderr)


class Progress:
    """A progress bar on stderr when it is a terminal, plus the command's usual plain lines.

    ``line(msg)`` prints one of those lines on stdout (``to="stderr"``: stderr) exactly as the
    command always did, so a pipe or a CI log reads the same whether or not a bar is drawn;
    ``advance()`` moves the bar, ``grow(n)`` adds steps (a retried demonstration). The bar
    (rich, redrawn ten times a second, so its clock runs during a long step) keeps to the last
    line of the terminal: lines and log records go above it. Without a terminal on stderr, or
    with ``-q``, there is no bar at all. Use as a context manager, so the bar goes away.
    """

    def __init__(self, total: int | None, desc: str, to: str = "stdout") -> None:
        if to not in ("stdout", "stderr"):
            raise ValueError(f"to must be 'stdout' or 'stderr', not {to!r}")
        self.to = to
        self.total = total
        self.done = 0
        self._bar: Any = None
        self._task: Any = None
        if progress_enabled():
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                SpinnerColumn,
                TextColumn,
                TimeElapsedColumn,
            )
            from rich.progress import Progress as RichProgress

            # stdout goes above the bar only when it is that same terminal; a pipe keeps it
            self._bar = RichProgress(
                SpinnerColumn(),
                TextColumn("{task.description}"),
                BarColumn(),
                MofNCompleteColumn(),
                TimeElapsedColumn(),
                console=Console(file=sys.stderr),
                transient=True,
                redirect_stdout=_isatty(sys.stdout),
                redirect_stderr=True,
            )
            self._bar.start()
            self._task = self._bar.add_task(desc, total=total)

    @property
    def drawn(self) -> bool:
        """Whether a bar is shown (stderr is a terminal)."""
        return self._bar is not None

    def line(self, msg: str) -> None:
        print(msg, file=sys.stdout if self.to == "stdout" else sys.stderr, flush=True)

    def advance(self, n: int = 1) -> None:
        self.done += n
        if self._bar is not None:
            self._bar.update(self._task, advance=n)

    def describe(self, desc: str) -> None:
        """What the bar says it is doing now (the bar only)."""
        if self._bar is not None:
            self._bar.update(self._task, description=desc)

    def grow(self, n: int) -> None:
        if self.total is not None:
            self.total += n
            if self._bar is not None:
                self._bar.update(self._task, total=self.total)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def _isatty(stream: Any) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # closed or replaced stream
        return False


class _StderrHandler(logging.StreamHandler):  # type: ignore[type-arg]
    """Writes to whatever ``sys.stderr`` is at the time of the record, so that while a progress
    bar holds the terminal, log records are printed above it instead of through it."""

    def __init__(self) -> None:
        super().__init__(sys.stderr)

    @property  # type: ignore[override]
    def stream(self) -> Any:
        return sys.stderr

    @stream.setter
    def stream(self, _value: Any) -> None:
        pass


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


def _add_verbosity(parser: argparse.ArgumentParser, after_verb: bool) -> None:
    """``-v``/``-q`` on ``parser``. After the verb the defaults are ``SUPPRESS``: a
    sub-command's parser copies every attribute it sets over the top parser's, so an absent
    flag there must set nothing (else ``skillweave -v skills list`` would lose its ``-v``)."""
    kw: dict[str, Any] = {"default": argparse.SUPPRESS} if after_verb else {}
    same = " (same as before the verb)" if after_verb else ""
    group = parser.add_argument_group("output") if after_verb else parser
    m = group.add_mutually_exclusive_group()
    m.add_argument(
        "-v", "--verbose", action="store_true", help=f"debug logging, libraries' notices{same}", **kw
    )
    m.add_argument(
        "-q", "--quiet", action="store_true", help=f"warnings and errors only, no progress bars{same}", **kw
    )


def _add_verbosity_everywhere(parser: argparse.ArgumentParser, seen: set[int]) -> None:
    """Every sub-command, at every depth (``skills list``, ``robot teach``, ``bus echo``)."""
    for action in parser._actions:
        if not isinstance(action, argparse._SubParsersAction):
            continue
        for sub in action.choices.values():
            if id(sub) in seen:  # aliases share a parser
                continue
            seen.add(id(sub))
            taken = {s for a in sub._actions for s in a.option_strings}
            if not taken & {"-v", "--verbose", "-q", "--quiet"}:
                _add_verbosity(sub, after_verb=True)
            _add_verbosity_everywhere(sub, seen)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="skillweave",
        description="Teach a robot arm skills from a few demonstrations and command it in plain language.",
    )
    _add_verbosity(parser, after_verb=False)
    parser.add_argument("--version", action="version", version=f"skillweave {package_version()}")
    parser.add_argument(
        "--robot-id",
        default=env_str(ENV_ROBOT_ID),
        help="robot id in every key expression sw/<robot_id>/... (env SKILLWEAVE_ROBOT_ID)",
    )
    parser.add_argument(
        "--zenoh-config",
        default=env(ENV_ZENOH_CONFIG),
        help="Zenoh JSON5 config file (env ZENOH_CONFIG); default: peer on loopback",
    )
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
    _add_verbosity_everywhere(parser, set())
    return parser


_HANDLER_MARK = "_skillweave_handler"


def setup_logging(verbose: bool = False, quiet: bool = False) -> None:
    """The one logging setup of the command line: one handler on stderr; INFO (``-v``: DEBUG,
    ``-q``: WARNING); the libraries of :data:`NOISY_LOGGERS` at WARNING unless ``-v`` (then
    INFO: their request lines and notices, without their DEBUG floods). Calling it again (tests
    call :func:`main` repeatedly) replaces its own handler only."""
    global _quiet
    _quiet = quiet
    root = logging.getLogger()
    for h in list(root.handlers):
        if getattr(h, _HANDLER_MARK, False):
            root.removeHandler(h)
    handler = _StderrHandler()
    handler.setFormatter(logging.Formatter("%(asctime)s %(levelname).1s %(name)s: %(message)s"))
    setattr(handler, _HANDLER_MARK, True)
    root.addHandler(handler)
    root.setLevel(logging.DEBUG if verbose else logging.WARNING if quiet else logging.INFO)
    for name in NOISY_LOGGERS:
        logging.getLogger(name).setLevel(logging.INFO if verbose else logging.WARNING)


def _stop_on_ctrl_c() -> None:
    """Make SIGINT stop this process even when it was started with SIGINT ignored.

    Why: a shell starts background jobs (``skillweave up &`` in a script, a CI runner) with
    SIGINT ignored, and children inherit that; ``up`` stops its services in order with SIGINT,
    so they would ignore it and be killed after the grace period instead of closing their files.
    """
    try:
        if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
            signal.signal(signal.SIGINT, signal.default_int_handler)
    except ValueError:  # not the main thread (a test calling main() from a thread)
        pass


def main(argv: Sequence[str] | None = None) -> int:
    _stop_on_ctrl_c()
    parser = build_parser()
    args = parser.parse_args(argv)
    verbose, quiet = bool(getattr(args, "verbose", False)), bool(getattr(args, "quiet", False))
    if verbose and quiet:  # one before the verb, the other after it
        parser.error("-v/--verbose and -q/--quiet exclude each other")
    args.verbose, args.quiet = verbose, quiet
    setup_logging(verbose, quiet)
    func = getattr(args, "func", None)
    if func is None:
        parser.print_help()
        return 2
    try:
        return int(func(args) or 0)
    except CommandError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.code
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    # `python -m shared.cli` runs this file as __main__, a second copy of the module: go through
    # the importable one, whose CommandError and -q state the commands' modules share
    from shared.cli import main as _main

    raise SystemExit(_main())
