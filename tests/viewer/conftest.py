"""Fixtures for the viewer tests: a private bus port and rerun in strict mode."""

from __future__ import annotations

import os
import uuid

import pytest

from shared.bus import ENV_PORT, free_port

os.environ[ENV_PORT] = str(free_port())


@pytest.fixture(autouse=True)
def rerun_strict() -> object:
    """Make rerun raise on bad input instead of only warning, so a wrong call fails the test."""
    import rerun as rr

    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)


@pytest.fixture
def robot_id() -> str:
    return "v" + uuid.uuid4().hex[:8]
