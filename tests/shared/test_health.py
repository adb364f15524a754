"""Readiness and health: ``Bus(ready=False)``, the per-service health verb, ``skillweave health``.

Why: compose and ``skillweave up`` took a liveliness token for "ready", and every Bus declared its
token the moment it opened — perception's appeared 2.2 s before a capture worked, and a service
whose worker thread had died still looked healthy. Ready must mean the service answers its verbs.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from shared.bus import Bus
from shared.messages import Empty, HealthReply
from tests.shared.procs import REPO


def health(robot_id: str, service: str, timeout: float = 2.0) -> subprocess.CompletedProcess[str]:
    """``skillweave health SERVICE`` as compose runs it (a separate process)."""
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            robot_id,
            "health",
            service,
            "--timeout",
            str(timeout),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_a_service_is_ready_only_once_it_says_so(robot_id: str) -> None:
    seen: list[bool] = []
    with Bus("cli", robot_id, status_period=None) as watcher, Bus("skills", robot_id, ready=False) as svc:
        watcher.watch_alive("skills", lambda _s, alive: seen.append(alive))
        reply = watcher.get(watcher.keys.health("skills"), Empty(), HealthReply, timeout=5.0)
        assert reply.status is not None and not reply.status.ready and reply.status.healthy
        r = health(robot_id, "skills", timeout=1.0)
        assert r.returncode == 1 and "alive but not ready yet" in r.stderr, r
        assert "skills" not in watcher.alive_services() and seen == []

        svc.mark_ready()
        assert watcher.wait_alive("skills", timeout=5.0)
        r = health(robot_id, "skills")
        assert r.returncode == 0 and "skills: alive and ready" in r.stdout, r
        reply = watcher.get(watcher.keys.health("skills"), Empty(), HealthReply, timeout=5.0)
        assert reply.status is not None and reply.status.ready and reply.status.service == "skills"


def test_a_dead_worker_fails_health_at_once(robot_id: str) -> None:
    with Bus("robot", robot_id) as svc:
        loop = threading.Thread(target=lambda: None, name="control")
        loop.start()
        loop.join()
        svc.register_worker("control", loop)
        t0 = time.monotonic()
        r = health(robot_id, "robot", timeout=20.0)
        assert r.returncode == 1 and "unhealthy: dead worker threads: control" in r.stderr, r
        assert time.monotonic() - t0 < 15.0  # it did not wait for the 20 s timeout


def test_without_a_health_answer_the_token_decides(robot_id: str) -> None:
    """E.g. an ACL that refuses the health query: a token is held only by a ready Bus."""
    with Bus("agent", robot_id, health=False):
        r = health(robot_id, "agent")
        assert r.returncode == 0 and "agent: alive" in r.stdout, r
    r = health(robot_id, "agent", timeout=1.0)
    assert r.returncode == 1 and "no liveliness token" in r.stderr, r
