"""The ``skillweave skills`` commands, run as a user runs them (a real subprocess)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from services.skills.demos import demos_to_data
from services.skills.synthetic import make_skill_demos
from shared.geometry import matrix_to_pose

ROOT = Path(__file__).resolve().parents[2]


def sw(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "shared.cli", "skills", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"},
    )


@pytest.fixture(scope="module")
def workdir(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("cli")
    demos, scenes = make_skill_demos("grasp_and_place", 4, seed=1)
    (d / "demos.json").write_text(json.dumps(demos_to_data(demos)))
    ins, _ = make_skill_demos("insert", 4, seed=3)
    (d / "insert.json").write_text(json.dumps(demos_to_data(ins)))
    frames = [
        {"name": n, "pose": matrix_to_pose(F).tolist()}
        for n, F in zip(("box", "can"), scenes[0], strict=True)
    ]
    (d / "frames.json").write_text(json.dumps({"frames": frames}))
    (d / "one_frame.json").write_text(json.dumps({"frames": frames[:1]}))
    return d


@pytest.mark.slow  # ~12 subprocess starts: over 20 s on a busy 2-core machine
def test_train_predict_list_show_combine_delete(workdir):
    lib = str(workdir / "lib")
    r = sw(
        "train",
        "--demos",
        "demos.json",
        "--name",
        "SkillGraspAndPlace",
        "--library",
        lib,
        "--json",
        cwd=workdir,
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["ok"] and out["n_frames"] == 2 and out["n_demos"] == 4

    r = sw(
        "predict", "SkillGraspAndPlace", "--frames", "frames.json", "--library", lib, "--json", cwd=workdir
    )
    assert r.returncode == 0, r.stderr
    pred = json.loads(r.stdout)
    assert set(pred) == {"t", "position", "quaternion", "gripper", "mean", "cov"}
    assert np.shape(pred["position"]) == (150, 3) and np.shape(pred["cov"]) == (150, 10, 10)
    q = np.asarray(pred["quaternion"])
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0)
    assert pred["t"][-1] == pytest.approx(10.0)

    r = sw(
        "predict",
        "SkillGraspAndPlace",
        "--frames",
        "frames.json",
        "--library",
        lib,
        "--json",
        "--points",
        "40",
        "--no-cov",
        cwd=workdir,
    )
    assert r.returncode == 0 and "cov" not in json.loads(r.stdout) and len(json.loads(r.stdout)["t"]) == 40

    r = sw("train", "--demos", "insert.json", "--name", "SkillInsertRing", "--library", lib, cwd=workdir)
    assert r.returncode == 0, r.stderr
    r = sw("list", "--library", lib, "--json", cwd=workdir)
    assert [s["name"] for s in json.loads(r.stdout)["skills"]] == ["SkillGraspAndPlace", "SkillInsertRing"]
    r = sw("show", "SkillGraspAndPlace", "--library", lib, cwd=workdir)
    assert r.returncode == 0 and "object_order" in r.stdout and "model_sha256" in r.stdout

    r = sw(
        "check-compat",
        "SkillGraspAndPlace:self.object_1",
        "SkillInsertRing:self.object_1",
        "--library",
        lib,
        "--json",
        cwd=workdir,
    )
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["verdict"] == "compatible"
    r = sw(
        "combine",
        "--from",
        "SkillGraspAndPlace:self.object_1",
        "--from",
        "SkillInsertRing:self.object_1",
        "--name",
        "SkillGraspAndInsert",
        "--library",
        lib,
        "--json",
        cwd=workdir,
    )
    assert r.returncode == 0, r.stderr
    res = json.loads(r.stdout)
    assert res["ok"] and res["manipulated"] is False
    assert res["schema"]["object_order"] == ["self.object_1", "self.object_1_2"]
    r = sw(
        "combine",
        "--from",
        "SkillGraspAndPlace:self.object_1",
        "--from",
        "SkillInsertRing:self.object_1",
        "--name",
        "SkillGraspAndInsertForced",
        "--manipulate",
        "on",
        "--library",
        lib,
        "--json",
        cwd=workdir,
    )
    assert r.returncode == 0 and json.loads(r.stdout)["manipulated"] is True

    r = sw("delete", "SkillGraspAndInsert", "--library", lib, cwd=workdir)
    assert r.returncode == 0 and "deleted" in r.stdout
    r = sw("list", "--library", lib, cwd=workdir)
    assert "SkillGraspAndInsert " not in r.stdout and "SkillGraspAndInsertForced" in r.stdout


@pytest.mark.slow
def test_errors_are_clear_and_exit_nonzero(workdir):
    lib = str(workdir / "lib_err")
    r = sw("predict", "SkillNothing", "--frames", "frames.json", "--library", lib, cwd=workdir)
    assert r.returncode == 1 and "no skill named 'SkillNothing'" in r.stderr
    r = sw("train", "--demos", "demos.json", "--name", "grasp", "--library", lib, cwd=workdir)
    assert r.returncode == 1 and "CamelCase" in r.stderr
    bad = json.loads((workdir / "demos.json").read_text())
    bad["demos"][2]["pose"][5][1] = float("nan")
    (workdir / "nan.json").write_text(json.dumps(bad))
    r = sw("train", "--demos", "nan.json", "--name", "SkillNan", "--library", lib, cwd=workdir)
    assert (
        r.returncode == 1 and "demonstration 2" in r.stderr and "NaN" in r.stderr and "sample 5" in r.stderr
    )
    (workdir / "broken.json").write_text("{not json")
    r = sw("train", "--demos", "broken.json", "--name", "SkillX", "--library", lib, cwd=workdir)
    assert r.returncode == 1 and "not valid JSON" in r.stderr
    (workdir / "bad_schema.yaml").write_text(
        "action_name: SkillX\nexplanation: x\npossible_fields: {}\nobject_order: []\n"
    )
    r = sw(
        "train",
        "--demos",
        "demos.json",
        "--name",
        "SkillX",
        "--schema",
        "bad_schema.yaml",
        "--library",
        lib,
        cwd=workdir,
    )
    assert r.returncode == 1 and "possible_fields" in r.stderr
    r = sw("train", "--demos", "demos.json", "--name", "SkillGp", "--library", lib, cwd=workdir)
    assert r.returncode == 0
    r = sw("predict", "SkillGp", "--frames", "one_frame.json", "--library", lib, cwd=workdir)
    assert r.returncode == 1 and "2 frame(s)" in r.stderr and "1 frame pose(s)" in r.stderr
    r = sw(
        "combine",
        "--from",
        "SkillGp:object_1",
        "--from",
        "SkillGp:self.object_1",
        "--name",
        "SkillTwice",
        "--library",
        lib,
        cwd=workdir,
    )
    assert r.returncode == 1 and "cannot be combined" in r.stderr
