"""Training from real MCAP episode files holding DemonstrationRecorded events."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.skills.errors import DemonstrationError
from services.skills.library import SkillLibrary
from services.skills.recordings import load_demos_mcap
from services.skills.synthetic import make_skill_demos
from shared.eventlog import EpisodeWriter
from shared.keys import Keys
from shared.messages import DemonstrationRecorded, NamedFrame

ROOT = Path(__file__).resolve().parents[2]


def _write_episodes(folder: Path, task: str, n: int, seed: int) -> list[Path]:
    demos, _ = make_skill_demos("grasp_and_place", n, seed=seed)
    keys = Keys("arm0")
    paths = []
    for i, d in enumerate(demos):
        eid = f"{task}-{i}"
        ev = DemonstrationRecorded(
            episode_id=eid,
            task=task,
            t=d.t,
            pose=d.pose,
            gripper=d.gripper,
            frames=[NamedFrame(name=nm, pose=p) for nm, p in zip(("box", "can"), d.frames, strict=True)],
        )
        path = folder / f"{eid}.mcap"
        with EpisodeWriter(path, episode={"episode_id": eid, "kind": "demonstration", "task": task}) as w:
            w.write_message(keys.event(DemonstrationRecorded.TYPE), ev, source="robot")
        paths.append(path)
    return paths


def test_train_from_mcap_recordings(tmp_path):
    rec = tmp_path / "recordings"
    paths = _write_episodes(rec, "stack", 4, seed=1)
    _write_episodes(rec, "other", 2, seed=8)
    demos = load_demos_mcap(rec, task="stack")
    assert [d.episode_id for d in demos] == [f"stack-{i}" for i in range(4)]
    assert demos[0].frame_names == ("box", "can")
    ref = make_skill_demos("grasp_and_place", 4, seed=1)[0]
    assert np.array_equal(demos[2].pose, ref[2].pose)

    lib = tmp_path / "lib"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "skills",
            "train",
            "--from",
            *map(str, paths),
            "--name",
            "SkillStack",
            "--library",
            str(lib),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["n_demos"] == 4
    skill = SkillLibrary(lib).load("SkillStack")
    assert [d["episode_id"] for d in skill.info["demonstrations"]] == [f"stack-{i}" for i in range(4)]
    assert skill.info["source"]["recordings"] == [str(p) for p in paths]


def test_recordings_without_demonstrations_are_an_error(tmp_path):
    path = tmp_path / "empty.mcap"
    with EpisodeWriter(path, episode={"episode_id": "x", "kind": "execution"}):
        pass
    with pytest.raises(DemonstrationError, match="no DemonstrationRecorded event"):
        load_demos_mcap(path)
    with pytest.raises(DemonstrationError, match="no such recording"):
        load_demos_mcap(tmp_path / "missing.mcap")
