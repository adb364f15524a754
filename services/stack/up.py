"""``skillweave up``: start the service processes that exist, as children, with one log stream.

Why a supervisor of our own: there is no Docker engine here and no ``zenohd``; a developer
wants one command that brings the stack up, shows every process's log prefixed with its
name, says who is alive (liveliness tokens), and stops everything cleanly on Ctrl-C.

Which command starts each service lives in :data:`SERVICE_COMMANDS` — the one place to
change when a service renames its command. A candidate is used when the ``skillweave``
parser accepts it (so services not written yet are simply skipped).
"""

from __future__ import annotations

import contextlib
import io
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO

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


@dataclass
class Child:
    name: str
    argv: list[str]
    proc: subprocess.Popen[bytes]
    reader: threading.Thread
    exit_code: int | None = None


@dataclass
class Supervisor:
    """Runs children ``python -m shared.cli <global flags> <command>`` and merges their output."""

    global_args: list[str] = field(default_factory=list)
    out: IO[str] = field(default_factory=lambda: sys.stdout)
    children: dict[str, Child] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def log(self, name: str, line: str) -> None:
        with self._lock:
            self.out.write(f"[{name:>10}] {line}\n")
            self.out.flush()

    def start(self, name: str, argv: list[str]) -> Child:
        cmd = [sys.executable, "-u", "-m", "shared.cli", *self.global_args, *argv]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        env.setdefault("MUJOCO_GL", "egl")  # no display here: MuJoCo renders offscreen
        proc = subprocess.Popen(
            cmd,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=env,
            start_new_session=True,  # Ctrl-C reaches only us; we stop the children in order
        )
        reader = threading.Thread(target=self._pump, args=(name, proc), daemon=True, name=f"log:{name}")
        child = Child(name, argv, proc, reader)
        self.children[name] = child
        reader.start()
        self.log("up", f"started {name}: skillweave {' '.join(argv)} (pid {proc.pid})")
        return child

    def _pump(self, name: str, proc: subprocess.Popen[bytes]) -> None:
        assert proc.stdout is not None
        for raw in proc.stdout:
            self.log(name, raw.decode("utf-8", "replace").rstrip("\n"))

    def poll(self, on_exit: Callable[[Child], None] | None = None) -> None:
        for child in self.children.values():
            if child.exit_code is None:
                code = child.proc.poll()
                if code is not None:
                    child.exit_code = code
                    child.reader.join(timeout=1.0)
                    self.log("up", f"{child.name} exited with code {code}")
                    if on_exit:
                        on_exit(child)

    def running(self) -> list[str]:
        return [c.name for c in self.children.values() if c.proc.poll() is None]

    def stop(self, grace: float = 10.0) -> None:
        """SIGINT each child (reverse start order, so the recorder sees the others stop), then escalate."""
        for child in reversed(list(self.children.values())):
            if child.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    child.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + grace
        for child in self.children.values():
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
        self.poll()
