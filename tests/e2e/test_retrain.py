"""``skillweave retrain --from recordings/`` rebuilds skills that predict what the originals did."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.skills.library import SkillLibrary
from services.skills.rebuild import RebuildError, rebuild_library
from shared import objects as catalogue

pytestmark = pytest.mark.slow


def _random_frames(rng: np.random.Generator) -> list[np.ndarray]:
    out = []
    for name in ("cracker_box", "master_chef_can"):
        yaw = rng.uniform(-np.pi, np.pi)
        pose = np.array(
            [rng.uniform(0.4, 0.7), rng.uniform(-0.3, 0.3), 0.0, 0, 0, np.sin(yaw / 2), np.cos(yaw / 2)]
        )
        out.append(catalogue.task_frame(name, pose))
    return out


def test_rebuilt_skill_predicts_the_same_trajectories(quick_demo, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    rep = rebuild_library(quick_demo.workdir / "recordings", tmp_path / "skills")
    assert rep.trained == ["SkillGraspAndPlace"] and not rep.failed
    assert rep.details["SkillGraspAndPlace"] == {"schema": True, "n_demos": 4}
    original = SkillLibrary(quick_demo.workdir / "skills").load("SkillGraspAndPlace")
    rebuilt = SkillLibrary(tmp_path / "skills").load("SkillGraspAndPlace")
    assert rebuilt.schema.to_dict() == original.schema.to_dict()
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(5):
        frames = _random_frames(rng)
        a, b = original.predict(frames), rebuilt.predict(frames)
        worst = max(
            worst, float(np.max(np.abs(a.poses - b.poses))), float(np.max(np.abs(a.gripper - b.gripper)))
        )
        np.testing.assert_allclose(a.t, b.t, atol=1e-9)
    assert worst <= 1e-6, worst


def test_retrain_command_line(quick_demo, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    lib = tmp_path / "lib"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "retrain",
            "--from",
            str(quick_demo.workdir / "recordings"),
            "--library",
            str(lib),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout.strip().splitlines()[-1])
    assert doc["trained"][0]["name"] == "SkillGraspAndPlace"
    assert (lib / "SkillGraspAndPlace" / "schema.yaml").is_file()
    # a second run refuses to replace the skills unless asked
    again = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "retrain",
            "--from",
            str(quick_demo.workdir / "recordings"),
            "--library",
            str(lib),
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert again.returncode == 2 and "already exists" in again.stderr


def test_retrain_errors_are_clear(tmp_path: Path) -> None:
    with pytest.raises(RebuildError, match="no such recording"):
        rebuild_library(tmp_path / "missing", tmp_path / "skills")
    (tmp_path / "empty").mkdir()
    with pytest.raises(RebuildError, match="no .mcap"):
        rebuild_library(tmp_path / "empty", tmp_path / "skills")
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "x.mcap").write_bytes(b"not an mcap file at all")
    with pytest.raises(RebuildError, match="no DemonstrationRecorded"):
        rebuild_library(tmp_path / "bad", tmp_path / "skills")
