"""``skillweave up`` starts the page with the other services and says where it is.

Measured: ``up --dry-run`` lists ``web`` with the command compose runs; ``up --services web``
(no other service: the page starts without them and says so in its health) prints the page's
address, its child answers HTTP there within the start-up budget, and Ctrl-C stops it cleanly.
"""

from __future__ import annotations

import json
import time
import urllib.request
import uuid
from pathlib import Path

from shared.bus import ENV_PORT, free_port
from tests.shared.procs import spawn_cli, stop, wait_line


def test_up_lists_the_web_service_as_compose_runs_it(tmp_path: Path) -> None:
    dry = spawn_cli("--robot-id", "x1", "up", "--dry-run", cwd=tmp_path)
    assert dry.wait(timeout=60) == 0
    out = dry.stdout.read() if dry.stdout else ""
    assert "web: skillweave --robot-id x1 web\n" in out, out


def test_up_starts_the_page_and_prints_its_address(tmp_path: Path) -> None:
    port = free_port()
    env = {ENV_PORT: str(free_port()), "SKILLWEAVE_WEB_HTTP_PORT": str(port)}
    rid = "u" + uuid.uuid4().hex[:8]
    up = spawn_cli("--robot-id", rid, "up", "--services", "web", "--restart", "no", cwd=tmp_path, env=env)
    url = f"http://127.0.0.1:{port}/"
    try:
        assert f"the page: {url}" in wait_line(up, "the page:", timeout=60)
        # the child's own line: the address to open, once it listens
        assert f"skillweave web: open {url} (this machine only)" in wait_line(up, "skillweave web: open", 90)
        deadline, answer = time.monotonic() + 30, None
        while answer is None and time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(url + "api/config", timeout=3) as r:
                    answer = json.loads(r.read())
            except OSError:
                time.sleep(0.3)
        assert answer is not None and answer["robot_id"] == rid and answer["token"] is False
    finally:
        code = stop(up, timeout=30)
    assert code == 0
