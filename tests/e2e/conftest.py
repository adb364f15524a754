"""One run each of ``skillweave demo --quick`` and ``skillweave demo`` shared by the end-to-end tests
(they are the slow part).

The demo runs as a real process that starts the real stack as processes; the tests then read
what it left behind — MCAP recordings, the skill library, the ``.rrd`` — and judge from those,
not from the demo's own table.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from shared.bus import ENV_PORT, free_port

os.environ[ENV_PORT] = str(free_port())
os.environ.setdefault("MUJOCO_GL", "egl")

REPO = Path(__file__).resolve().parents[2]


@dataclass
class DemoResult:
    workdir: Path
    returncode: int
    stdout: str
    summary: dict[str, Any]

    def messages(self, types: list[str] | None = None) -> list[Any]:
        """Every valid bus message the recorder wrote, in log-time order (all files, each
        envelope once: an execution's file holds copies of its plan events)."""
        from shared.eventlog import read_merged

        return read_merged(self.workdir / "recordings", types=types)


def _run_demo(workdir: Path, *flags: str) -> DemoResult:
    env = dict(os.environ)
    env["SKILLWEAVE_BUS_PORT"] = str(free_port())
    proc = subprocess.run(
        [sys.executable, "-m", "shared.cli", "demo", *flags, "--workdir", str(workdir)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=1500,
    )
    summary_path = workdir / "demo.json"
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    return DemoResult(workdir, proc.returncode, proc.stdout + proc.stderr, summary)


@pytest.fixture(scope="session")
def quick_demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoResult]:
    yield _run_demo(tmp_path_factory.mktemp("demo"), "--quick", "--seed", "3")


@pytest.fixture(scope="session")
def full_demo(tmp_path_factory: pytest.TempPathFactory) -> Iterator[DemoResult]:
    """The whole main job (three skills taught, five turns), as the README's first command runs it."""
    yield _run_demo(tmp_path_factory.mktemp("demo_full"), "--seed", "1")
