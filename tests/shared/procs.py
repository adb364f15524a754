"""Helpers to run real processes in tests: spawn, read a line with a timeout, stop."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
PEER = Path(__file__).with_name("bus_peer.py")


def spawn_peer(*args: str, env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    """``tests/shared/bus_peer.py ARGS`` as a separate process (stdin/stdout pipes)."""
    return subprocess.Popen(
        [sys.executable, str(PEER), *args],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        cwd=REPO,
        env={**os.environ, **(env or {})},
    )


def spawn_cli(
    *args: str, cwd: str | os.PathLike[str] | None = None, env: dict[str, str] | None = None
) -> subprocess.Popen[str]:
    """``skillweave ARGS`` (as ``python -m shared.cli``) with stdout+stderr merged."""
    full_env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": str(REPO), **(env or {})}
    return subprocess.Popen(
        [sys.executable, "-m", "shared.cli", *args],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        cwd=cwd or REPO,
        env=full_env,
    )


class LineReader:
    """Collects a process's stdout lines in a thread so tests can wait for one with a timeout."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    def wait_for(self, text: str, timeout: float = 30.0) -> str:
        """The first line containing ``text``; AssertionError (with the output) after ``timeout``."""
        with self._cond:
            ok = self._cond.wait_for(
                lambda: any(text in ln for ln in self.lines) or not self._thread.is_alive(), timeout
            )
            found = [ln for ln in self.lines if text in ln]
        assert ok and found, f"no line with {text!r} within {timeout} s; output:\n" + "\n".join(
            self.lines[-40:]
        )
        return found[0]

    def text(self) -> str:
        with self._cond:
            return "\n".join(self.lines)


def wait_line(proc: subprocess.Popen[str], text: str, timeout: float = 30.0) -> str:
    reader = getattr(proc, "_line_reader", None)
    if reader is None:
        reader = LineReader(proc)
        proc._line_reader = reader  # type: ignore[attr-defined]
    return reader.wait_for(text, timeout)


def stop(proc: subprocess.Popen[str], sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return int(proc.returncode)
