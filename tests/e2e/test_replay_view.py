"""Replay shown in the live view: ``skillweave view --save`` + ``skillweave replay EPISODE.mcap``.

The two-command recipe of docs/e2e.md, run as processes on a private robot id: the viewer
bridge draws what the replay republishes, and the saved .rrd holds the plan and the path.
"""

from __future__ import annotations

import subprocess
import sys
import time
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def test_replayed_execution_appears_in_the_live_view(quick_demo, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from services.viewer.rrd import summarize_rrd
    from shared.eventlog import read_envelopes, recording_files

    executions = [
        f
        for f in recording_files(quick_demo.workdir / "recordings")
        if any(m.type == "PlanComputed" or m.type == "ExecutionStarted" for m in read_envelopes(f))
        and any(m.type == "RobotState" for m in read_envelopes(f))
    ]
    assert executions, "no recorded execution episode"
    episode = executions[0]
    rid = "rv" + uuid.uuid4().hex[:6]
    out = tmp_path / "replay.rrd"
    view = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            rid,
            "view",
            "--save",
            str(out),
            "--duration",
            "60",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        time.sleep(3.0)
        rp = subprocess.run(
            [
                sys.executable,
                "-m",
                "shared.cli",
                "--robot-id",
                rid,
                "replay",
                str(episode),
                "--speed",
                "20",
                "--wait",
                "5",
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert rp.returncode == 0, rp.stdout + rp.stderr
        time.sleep(2.0)
    finally:
        view.send_signal(2)
        try:
            view.wait(timeout=30)
        except subprocess.TimeoutExpired:
            view.kill()
    entities = summarize_rrd(out)
    assert any(e.startswith("/world/robot") for e in entities), sorted(entities)
