"""Bus isolation for this test directory: a private Zenoh port and robot id.

Other test runs (and a running stack) on this machine use port 7447 and robot id arm0;
setting ``SKILLWEAVE_BUS_PORT`` here makes every Bus of this session — including those of
child processes, which inherit the environment — meet on a port of its own.
"""

from __future__ import annotations

import os
import sys
import uuid
from pathlib import Path

import pytest

from shared.bus import ENV_PORT, free_port

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
os.environ[ENV_PORT] = str(free_port())


@pytest.fixture
def robot_id() -> str:
    return "t" + uuid.uuid4().hex[:8]
