"""``skillweave up``: start the service processes that exist, as children, with one log stream,
and keep them running.

Why a supervisor of our own: there is no Docker engine here and no ``zenohd``; a developer
wants one command that brings the stack up, shows every process's log prefixed with its
name, says who is ready (liveliness tokens), restarts a service that crashed (with back-off,
as compose's ``restart: unless-stopped`` does for the containers) and stops everything
cleanly on Ctrl-C.

Restarts (:class:`RestartPolicy`): a child that exits without being asked to — a non-zero
exit code or a signal (kill -9, a segfault) — is started again after 0.5 s, then 1, 2, 4 …
up to 30 s while it keeps failing; the delay starts again at 0.5 s once a run stayed up for
30 s. A child that exits 0 finished on purpose and is not restarted, nor is anything once
``up`` is stopping. ``on-failure`` gives up after ``max_restarts`` failures in a row (5 unless
given), ``unless-stopped`` (default) only when ``max_restarts`` is given, ``no`` never restarts.

State of each service (the status table, printed at start and on every change):
``starting`` (process started, liveliness token not seen yet), ``ready`` (its token is
visible: the service answers on the bus), ``running`` (the process lives but has no token:
the router, which has none, or a service whose token went away), ``restarting`` (exited,
waiting out its back-off), ``stopped`` (exited and left so: finished, given up, or stopped).

Which command starts each service lives in :data:`SERVICE_COMMANDS` — the one place to
change when a service renames its command. A candidate is used when the ``skillweave``
parser accepts it (so services not written yet are simply skipped).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

#: service name -> candidate argument lists (first that parses wins); start order is this order.
SERVICE_COMMANDS: dict[str, list[list[str]]] = {
    "recorder": [["recorder"]],
    "robot": [["robot", "serve"], ["robot", "run"], ["robot"]],
    "perception": [["perception", "serve"], ["perception", "run"], ["perception"]],
    "skills": [["skills", "serve"], ["skills", "run"]],
    "agent": [["agent", "serve"], ["agent", "run"], ["agent"]],
}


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


#: Values of ``--restart`` (compose's names).
RESTART_MODES = ("no", "on-failure", "unless-stopped")

#: Exit codes (and ``-signal``) of a child that stopped because it was asked to (SIGINT / Ctrl-C).
CLEAN_STOP = (0, 130, -signal.SIGINT)

STATES = ("starting", "ready", "running", "restarting", "stopped")


@dataclass(frozen=True)
class RestartPolicy:
    """When and how soon a child that exited on its own is started again (module docstring)."""

    mode: str = "unless-stopped"
    max_restarts: int | None = None  # failures in a row before giving up; None: see limit()
    backoff_s: float = 0.5
    backoff_max_s: float = 30.0
    reset_after_s: float = 30.0  # a run this long resets the back-off and the failure count

    def __post_init__(self) -> None:
        if self.mode not in RESTART_MODES:
            raise ValueError(f"restart policy {self.mode!r}: expected one of {', '.join(RESTART_MODES)}")
        if self.max_restarts is not None and self.max_restarts < 0:
            raise ValueError(f"max restarts must be >= 0, got {self.max_restarts}")
        if not (0 < self.backoff_s <= self.backoff_max_s):
            raise ValueError(
                f"back-off must satisfy 0 < initial ({self.backoff_s}) <= maximum ({self.backoff_max_s})"
            )
        if self.reset_after_s <= 0:
            raise ValueError(f"reset-after must be > 0 s, got {self.reset_after_s}")

    @property
    def limit(self) -> int | None:
        """Failures in a row after which a service is left stopped (None: never give up)."""
        if self.mode == "no":
            return 0
        if self.max_restarts is not None:
            return self.max_restarts
        return 5 if self.mode == "on-failure" else None

    def restarts(self, code: int, streak: int) -> bool:
        """Whether a child that exited with ``code`` by itself, after ``streak`` restarts in a row
        that did not last, is started again."""
        if code == 0:  # finished on purpose
            return False
        limit = self.limit
        return limit is None or streak < limit

    def delay(self, streak: int) -> float:
        """Seconds before restart number ``streak + 1`` of a row: 0.5, 1, 2, 4 … capped."""
        return float(min(self.backoff_max_s, self.backoff_s * 2.0 ** min(streak, 60)))


def describe_exit(code: int) -> str:
    """``code 1`` or ``SIGKILL`` (Popen gives -N for a child killed by signal N)."""
    if code < 0:
        try:
            return signal.Signals(-code).name
        except ValueError:
            return f"signal {-code}"
    return f"code {code}"


@dataclass
class Child:
    """One supervised service across its restarts (``proc`` is the current process)."""

    name: str
    argv: list[str]
    cmd: list[str]
    proc: subprocess.Popen[bytes]
    reader: threading.Thread
    token: bool = True  # whether it declares a liveliness token (the router does not)
    state: str = "starting"
    exit_code: int | None = None  # of the last process, once it exited
    last_exit: str = "-"
    restarts: int = 0  # all restarts
    streak: int = 0  # restarts in a row without a run of reset_after_s
    started_at: float = 0.0  # monotonic, current process
    ready_at: float | None = None
    restart_at: float | None = None  # monotonic time of the pending restart
    ready_after_s: list[float] = field(default_factory=list)  # start -> ready, each run
    restart_delays: list[float] = field(default_factory=list)
    gave_up: bool = False

    @property
    def pid(self) -> int:
        return self.proc.pid


@dataclass
class Supervisor:
    """Runs children ``python -m shared.cli <global flags> <command>``, merges their output and
    restarts them by :class:`RestartPolicy`; :meth:`tick` does the work, the caller loops."""

    global_args: list[str] = field(default_factory=list)
    out: IO[str] = field(default_factory=lambda: sys.stdout)
    policy: RestartPolicy = field(default_factory=RestartPolicy)
    children: dict[str, Child] = field(default_factory=dict)
    env: dict[str, str] | None = None
    cwd: str | None = None
    _lock: threading.Lock = field(default_factory=threading.Lock)  # the output
    _state: threading.RLock = field(default_factory=threading.RLock)
    _alive: set[str] = field(default_factory=set)
    _dirty: bool = False
    _last_table: list[str] = field(default_factory=list)
    stopping: bool = False

    def log(self, name: str, line: str) -> None:
        with self._lock:
            self.out.write(f"[{name:>10}] {line}\n")
            self.out.flush()

    # -- processes --------------------------------------------------------------------------
    def start(self, name: str, argv: list[str], cmd: list[str] | None = None, token: bool = True) -> Child:
        """Start a service; ``cmd`` replaces ``python -m shared.cli <global flags> <argv>``."""
        full = cmd or [sys.executable, "-u", "-m", "shared.cli", *self.global_args, *argv]
        proc, reader = self._spawn(name, full)
        child = Child(name, list(argv), full, proc, reader, token=token, started_at=time.monotonic())
        child.state = "starting" if token else "running"
        with self._state:
            self.children[name] = child
            if token and name in self._alive:  # a token seen before we knew the child
                self._set_ready(child)
            self._dirty = True
        self.log("up", f"started {name}: {self._shown(child)} (pid {proc.pid})")
        return child

    def _shown(self, child: Child) -> str:
        head = [sys.executable, "-u", "-m", "shared.cli", *self.global_args]
        return "skillweave " + " ".join(child.argv) if child.cmd[: len(head)] == head else " ".join(child.cmd)

    def _spawn(self, name: str, cmd: list[str]) -> tuple[subprocess.Popen[bytes], threading.Thread]:
        env = {**os.environ, **(self.env or {}), "PYTHONUNBUFFERED": "1"}
        env.setdefault("MUJOCO_GL", "egl")  # no display here: MuJoCo renders offscreen
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            cwd=self.cwd,
            start_new_session=True,  # Ctrl-C reaches only us; we stop the children in order
        )
        reader = threading.Thread(target=self._pump, args=(name, proc), daemon=True, name=f"log:{name}")
        reader.start()
        return proc, reader

    def _pump(self, name: str, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            self.log(name, raw.decode("utf-8", "replace").rstrip("\n"))

    # -- readiness (liveliness tokens) ------------------------------------------------------
    def on_alive(self, service: str, alive: bool) -> None:
        """``Bus.watch_alive`` callback: a service's token appeared or went."""
        with self._state:
            if alive:
                self._alive.add(service)
            else:
                self._alive.discard(service)
            child = self.children.get(service)
            if child is None or not child.token or child.proc.poll() is not None:
                return
            if alive and child.state in ("starting", "running"):
                self._set_ready(child)
            elif not alive and child.state == "ready":
                child.state = "running"
                self._dirty = True
                if not self.stopping:
                    self.log("up", f"{service}'s liveliness token is GONE (pid {child.pid} still runs)")

    def reconcile(self, alive: Iterable[str]) -> None:
        """Bring the states in line with the tokens present now (events can arrive out of order
        around a restart: the old process's token going after the new one's appeared)."""
        present = set(alive)
        with self._state:
            for child in self.children.values():
                if not child.token:
                    continue
                if (child.name in present) != (child.name in self._alive):
                    self.on_alive(child.name, child.name in present)

    def _set_ready(self, child: Child) -> None:
        now = time.monotonic()
        child.state, child.ready_at = "ready", now
        child.ready_after_s.append(now - child.started_at)
        self._dirty = True
        run = f"restart {child.restarts}" if child.restarts else "start"
        self.log(
            "up",
            f"{child.name} is up: ready (pid {child.pid}, {now - child.started_at:.1f} s after its {run})",
        )

    # -- the loop ---------------------------------------------------------------------------
    def tick(self, now: float | None = None) -> None:
        """Notice exits, schedule and perform restarts, print the table if anything changed."""
        now = time.monotonic() if now is None else now
        with self._state:
            for child in self.children.values():
                if child.state in ("starting", "ready", "running"):
                    code = child.proc.poll()
                    if code is not None:
                        self._exited(child, code, now)
                elif child.state == "restarting" and child.restart_at is not None and now >= child.restart_at:
                    self._restart(child)
            dirty, self._dirty = self._dirty, False
        if dirty:
            self.print_table()

    def _exited(self, child: Child, code: int, now: float) -> None:
        child.reader.join(timeout=1.0)
        child.exit_code = code
        child.last_exit = describe_exit(code)
        uptime = now - child.started_at
        self._dirty = True
        if uptime >= self.policy.reset_after_s:
            child.streak = 0  # it ran long enough: a new crash starts the back-off again
        if self.stopping:
            child.state = "stopped"
            return
        if self.policy.restarts(code, child.streak):
            delay = self.policy.delay(child.streak)
            child.state, child.restart_at = "restarting", now + delay
            child.restart_delays.append(delay)
            self.log(
                "up",
                f"{child.name} (pid {child.pid}) exited with {child.last_exit} after {uptime:.1f} s; "
                f"restart {child.restarts + 1} in {delay:.1f} s",
            )
            return
        child.state = "stopped"
        if code == 0:
            self.log("up", f"{child.name} (pid {child.pid}) exited with code 0: finished, not restarted")
        elif self.policy.mode == "no":
            self.log("up", f"{child.name} (pid {child.pid}) exited with {child.last_exit} (restart: no)")
        else:
            child.gave_up = True
            self.log(
                "up",
                f"{child.name} (pid {child.pid}) exited with {child.last_exit}; giving up after "
                f"{child.streak} restart(s) in a row (max {self.policy.limit})",
            )

    def _restart(self, child: Child) -> None:
        child.restarts += 1
        child.streak += 1
        child.restart_at = None
        child.proc, child.reader = self._spawn(child.name, child.cmd)
        child.started_at, child.ready_at, child.exit_code = time.monotonic(), None, None
        child.state = "starting" if child.token else "running"
        self._dirty = True
        self.log("up", f"restarted {child.name} (restart {child.restarts}, pid {child.pid})")

    def rows(self) -> list[dict[str, Any]]:
        """The status table's content (what :meth:`print_table` shows)."""
        with self._state:
            return [
                {
                    "service": c.name,
                    "pid": c.pid if c.state in ("starting", "ready", "running") else None,
                    "state": c.state,
                    "restarts": c.restarts,
                    "last_exit": c.last_exit,
                }
                for c in self.children.values()
            ]

    def print_table(self, force: bool = False) -> None:
        """The status table, unless it is the one printed last (``force``: print anyway)."""
        lines = [f"{'service':<11} {'pid':>7}  {'state':<10} {'restarts':>8}  last exit"]
        for r in self.rows():
            pid = str(r["pid"]) if r["pid"] is not None else "-"
            lines.append(
                f"{r['service']:<11} {pid:>7}  {r['state']:<10} {r['restarts']:>8}  {r['last_exit']}"
            )
        if lines == self._last_table and not force:
            return
        self._last_table = lines
        with self._lock:
            for line in lines:
                self.out.write(f"[{'status':>10}] {line}\n")
            self.out.flush()

    def running(self) -> list[str]:
        return [c.name for c in self.children.values() if c.proc.poll() is None]

    def settled(self) -> bool:
        """Whether every child is stopped for good (nothing runs, no restart is pending)."""
        with self._state:
            return all(c.state == "stopped" for c in self.children.values())

    def poll(self) -> None:
        """Record the exits of children that ended (as ``stopped``: called when stopping)."""
        with self._state:
            for child in self.children.values():
                code = child.proc.poll()
                if code is not None and child.state != "stopped":
                    child.exit_code, child.last_exit, child.state = code, describe_exit(code), "stopped"
                    self._dirty = True
                elif code is not None and child.exit_code is None:
                    child.exit_code, child.last_exit = code, describe_exit(code)

    def stop(self, grace: float = 10.0) -> None:
        """SIGINT each child (reverse start order, so the recorder sees the others stop), then escalate.

        Nothing is restarted from here on; a restart that was pending is cancelled."""
        with self._state:
            self.stopping = True
            for child in self.children.values():
                if child.state == "restarting":
                    child.state, child.restart_at = "stopped", None
        order = [c for c in reversed(list(self.children.values())) if c.proc.poll() is None]
        if order:
            self.log("up", "stopping " + ", ".join(c.name for c in order) + " (SIGINT, reverse start order)")
        for child in order:
            with contextlib.suppress(ProcessLookupError):
                child.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace
        for child in order:
            remaining = deadline - time.monotonic()
            try:
                child.proc.wait(timeout=max(0.1, remaining))
            except subprocess.TimeoutExpired:
                self.log("up", f"{child.name} ignored SIGINT for {grace:.0f} s: SIGTERM")
                child.proc.terminate()
                try:
                    child.proc.wait(timeout=3.0)
                except subprocess.TimeoutExpired:
                    self.log("up", f"{child.name} ignored SIGTERM: SIGKILL")
                    child.proc.kill()
                    child.proc.wait()
            self.log("up", f"{child.name} stopped ({describe_exit(child.proc.returncode)})")
        self.poll()
        self.print_table()

    def failed(self) -> list[str]:
        """Services that ended badly: given up on, or (restart: no) crashed, or not stopping cleanly."""
        return [
            c.name
            for c in self.children.values()
            if c.gave_up or (c.exit_code is not None and c.exit_code not in CLEAN_STOP)
        ]


def describe_policy(policy: RestartPolicy) -> str:
    if policy.mode == "no":
        return "no (a service that exits stays stopped)"
    limit = "no limit" if policy.limit is None else f"at most {policy.limit} in a row"
    return (
        f"{policy.mode} ({limit}; back-off {policy.backoff_s:g} s doubling to {policy.backoff_max_s:g} s, "
        f"reset after {policy.reset_after_s:g} s up)"
    )


def policy_from_args(args: argparse.Namespace) -> RestartPolicy:
    """The :class:`RestartPolicy` of ``up``'s flags (ValueError with the reason when they are bad)."""
    return RestartPolicy(
        mode=args.restart,
        max_restarts=args.max_restarts,
        backoff_s=args.backoff,
        backoff_max_s=args.backoff_max,
        reset_after_s=args.reset_after,
    )


def add_arguments(u: argparse.ArgumentParser) -> None:
    """``skillweave up``'s flags (registered by :mod:`services.stack.cli`)."""
    u.add_argument(
        "--services",
        help="comma-separated subset (default: all that exist) of recorder,robot,perception,skills,agent",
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


def run_up(args: argparse.Namespace) -> int:
    """``skillweave up``: start, supervise until Ctrl-C / SIGTERM (or nothing is left), stop in order."""
    from shared.bus import Bus

    names = [n.strip() for n in args.services.split(",")] if args.services else None
    try:
        services = resolve_services(names)
        policy = policy_from_args(args)
    except ValueError as exc:
        print(f"up: {exc}")
        return 2
    missing = [n for n in (names or SERVICE_COMMANDS) if n not in services]
    global_args = ["--robot-id", args.robot_id] + (
        ["--zenoh-config", args.zenoh_config] if args.zenoh_config else []
    )
    if args.dry_run:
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
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        if args.router:
            sup.start("router", ["router"], token=False)
            stop.wait(1.0)
        with Bus.from_args("up", args, status_period=None) as bus:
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
