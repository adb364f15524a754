"""The commands as a user runs them: ``skillweave calibrate`` and ``skillweave scene --offline``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def run(
    *args: str, env: dict[str, str] | None = None, timeout: float = 240
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "shared.cli", *args],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "MUJOCO_GL": "egl", "PYTHONPATH": str(REPO), **(env or {})},
    )


@pytest.mark.slow
def test_calibrate_writes_a_file_the_scene_command_uses(tmp_path: Path) -> None:
    out = tmp_path / "cam.yaml"
    res = run("calibrate", "--views", "10", "--seed", "4", "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr
    doc = json.loads(res.stdout.strip().splitlines()[-1])
    assert doc["within_target"] and doc["translation_mm"] < 2.0 and doc["rotation_deg"] < 0.2
    assert doc["views_used"] == 10 and out.is_file()

    res = run("scene", "--sim-seed", "11", "--objects", "3", "--calibration", str(out), "--json")
    assert res.returncode == 0, res.stderr
    scene = json.loads(res.stdout.strip().splitlines()[-1])
    detected = [o for o in scene["objects"] if o["source"] == "detected"]
    truth = scene["offline"]["truth"]
    assert len(truth) == 3 and not scene["offline"]["missed"]
    assert {o["object_class"] for o in detected} == set(truth)
    for name, e in scene["offline"]["errors"].items():
        assert e["translation_mm"] < 5.0 and e["rotation_deg"] < 5.0, (name, e)
    assert [o["object_class"] for o in scene["objects"] if o["source"] == "declared"] == [
        "ring_measurement_unit",
        "ring_holder",
    ]

    res = run("scene", "--sim-seed", "11", "--objects", "3", "--calibration", str(out))
    assert (
        res.returncode == 0 and "ring_measurement_unit" in res.stdout and "error vs simulator" in res.stdout
    )


def test_scene_without_a_service_fails_clearly() -> None:
    from shared.bus import free_port

    res = run(
        "--robot-id",
        "nobody_here",
        "scene",
        "--timeout",
        "2",
        env={"SKILLWEAVE_BUS_PORT": str(free_port())},
        timeout=60,
    )
    assert res.returncode == 1
    assert "skillweave perception" in res.stderr


def test_bad_arguments_fail_clearly(tmp_path: Path) -> None:
    res = run("calibrate", "--views", "2", "--out", str(tmp_path / "x.yaml"), timeout=60)
    assert res.returncode == 2 and "at least 4" in res.stderr
    bad = tmp_path / "broken.yaml"
    bad.write_text("kind: nope\n")
    res = run("scene", "--offline", "--calibration", str(bad), timeout=60)
    assert res.returncode == 2 and "not a camera calibration" in res.stderr
