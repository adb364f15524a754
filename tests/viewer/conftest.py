"""Fixtures for the viewer tests: rerun in strict mode (bus isolation and robot_id: tests/conftest.py)."""

from __future__ import annotations

import pytest


@pytest.fixture(autouse=True)
def rerun_strict() -> object:
    """Make rerun raise on bad input instead of only warning, so a wrong call fails the test."""
    import rerun as rr

    before = rr.strict_mode()
    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(before)
