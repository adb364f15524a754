"""Suite-wide isolation: a private Zenoh port, headless rendering, no hub access.

A stack already running on this machine uses the well-known port 7447; every Bus opened by
this test session (child processes inherit the environment) meets on a free port instead.
Folder conftests may pick their own port on top of this.
"""

from __future__ import annotations

import os
import uuid

import pytest

from shared.bus import ENV_PORT, free_port

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ[ENV_PORT] = str(free_port())


@pytest.fixture
def robot_id() -> str:
    """A robot id of its own per test, so key expressions never collide between tests."""
    return "t" + uuid.uuid4().hex[:8]
