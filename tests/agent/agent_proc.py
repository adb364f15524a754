"""``skillweave agent`` as a child process for the tests that talk to it (``say`` is its client)."""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from shared.bus import Bus, NoResponder, RemoteError
from shared.messages import Empty, SayReply

from .conftest import SKILLS_DIR

ROOT = Path(__file__).resolve().parents[2]


@dataclasses.dataclass
class AgentProcess:
    """The running agent service; once the ``with`` block is left, how it ended: ``returncode``
    and its ``output`` (stdout and stderr), so a test can assert it stopped cleanly on SIGTERM."""

    proc: subprocess.Popen[str]
    output: str = ""

    @property
    def returncode(self) -> int | None:
        return self.proc.returncode


@contextlib.contextmanager
def agent_service(
    bus: Bus, env: dict[str, str], robot_id: str, skills: Path = SKILLS_DIR
) -> Iterator[AgentProcess]:
    """``skillweave agent`` in a child process, once its ``say`` verb is routed; SIGTERM after."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "shared.cli", "--robot-id", robot_id, "agent", "--skills", str(skills)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    agent = AgentProcess(proc)
    try:
        assert bus.wait_alive("agent", timeout=60), "agent service did not come up"
        deadline = time.time() + 20
        while True:  # routed: a request of the wrong type is refused (and starts no conversation)
            try:
                bus.get(bus.keys.agent_say, Empty(), SayReply, timeout=10)
            except RemoteError:
                break
            except NoResponder:
                if time.time() > deadline:
                    raise
                time.sleep(0.2)
        yield agent
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            agent.output, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            agent.output, _ = proc.communicate()
