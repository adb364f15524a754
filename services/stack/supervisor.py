"""The process supervisor of ``skillweave up`` and ``skillweave demo``: start services as
children, with one log stream (or a log file each), say who is ready, restart the ones that
crash, stop them in order.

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

Which command starts each service, and the ``up`` command itself, live in
:mod:`services.stack.up`. The demo (:mod:`services.demo.main_job`) runs its stack with this
class too: ``restart: no``, a log file per service (``log_dir``) and a one-by-one stop.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from shared.config import RESTART_MODES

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
    #: set on top of this process's environment; a value of None removes the variable
    env: dict[str, str | None] | None = None
    cwd: str | None = None
    #: a folder: each child's output goes to ``<log_dir>/<name>.log`` instead of ``out``
    log_dir: Path | None = None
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
        if self.log_dir is not None:  # a new log per start of the supervisor (restarts append)
            self.log_dir.mkdir(parents=True, exist_ok=True)
            self.log_file(name).write_bytes(b"")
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
        env = {**os.environ, **{k: v for k, v in (self.env or {}).items() if v is not None}}
        env["PYTHONUNBUFFERED"] = "1"
        for key, value in (self.env or {}).items():
            if value is None:
                env.pop(key, None)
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
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            with open(self.log_file(name), "ab") as f:
                for raw in proc.stdout:
                    f.write(raw)
                    f.flush()
            return
        for raw in proc.stdout:
            self.log(name, raw.decode("utf-8", "replace").rstrip("\n"))

    def log_file(self, name: str) -> Path:
        """Where child ``name``'s output goes (with ``log_dir``)."""
        if self.log_dir is None:
            raise ValueError("this supervisor merges its children's output (no log_dir)")
        return self.log_dir / f"{name}.log"

    def log_tail(self, name: str, lines: int = 15) -> str:
        """The last ``lines`` lines child ``name`` wrote (with ``log_dir``; "" before any)."""
        p = self.log_file(name)
        if not p.exists():
            return ""
        return "\n".join(p.read_text(errors="replace").splitlines()[-lines:])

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
        from shared.tables import render_table

        body = [
            [
                r["service"],
                str(r["pid"]) if r["pid"] is not None else "-",
                r["state"],
                str(r["restarts"]),
                r["last_exit"],
            ]
            for r in self.rows()
        ]
        lines = render_table(
            ["service", "pid", "state", "restarts", "last exit"], body, right=(1, 3), min_widths=(11, 7, 10)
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

    def exited(self) -> list[str]:
        """Children whose current process has ended (the demo's "a service died" check)."""
        return [c.name for c in self.children.values() if c.proc.poll() is not None]

    def exit_codes(self) -> dict[str, int | None]:
        """Each child's last exit code (None: still running), in start order."""
        return {c.name: c.proc.poll() for c in self.children.values()}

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

    def stop(self, grace: float = 10.0, one_by_one: bool = False) -> None:
        """SIGINT each child (reverse start order, so the recorder sees the others stop), then escalate.

        ``one_by_one``: each child gets SIGINT only once the one started after it has ended, and
        ``grace`` seconds of its own (the demo: the recorder writes what every other service
        said on its way out). Nothing is restarted from here on; a pending restart is cancelled."""
        with self._state:
            self.stopping = True
            for child in self.children.values():
                if child.state == "restarting":
                    child.state, child.restart_at = "stopped", None
        order = [c for c in reversed(list(self.children.values())) if c.proc.poll() is None]
        if order:
            self.log("up", "stopping " + ", ".join(c.name for c in order) + " (SIGINT, reverse start order)")
        if not one_by_one:
            for child in order:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace
        for child in order:
            if one_by_one:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.send_signal(signal.SIGINT)
                deadline = time.monotonic() + grace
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
            child.reader.join(timeout=2.0)  # its last lines are written
        self.poll()
        self.print_table()

    def failed(self) -> list[str]:
        """Services that ended badly: given up on, or (restart: no) crashed, or not stopping cleanly."""
        return [
            c.name
            for c in self.children.values()
            if c.gave_up or (c.exit_code is not None and c.exit_code not in CLEAN_STOP)
        ]
