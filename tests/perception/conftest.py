"""Shared fixtures: one calibration (computed in simulation once per session) and the model library."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture(scope="session")
def calibration_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A calibration from 12 simulated views, saved where the service and CLI can load it."""
    from services.perception.calibration import save_calibration
    from services.sim.calibration import calibrate_in_simulation

    run = calibrate_in_simulation(views=12, seed=1)
    path = tmp_path_factory.mktemp("calibration") / "scene_camera.yaml"
    save_calibration(run.calibration, path)
    return path


@pytest.fixture(scope="session")
def perceiver():  # type: ignore[no-untyped-def]
    from services.perception.pipeline import ScenePerceiver

    return ScenePerceiver()
