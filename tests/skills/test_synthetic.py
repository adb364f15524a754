"""Synthetic demonstrations are named for their motion's shape; which task one stands in for is
the task file's (``synthetic:``), so ``skills synth`` offers the registry's tasks, not a list in
the code."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from services.skills.synthetic import SKILL_KEYS, generator_for, make_skill_demos, synthetic_tasks
from shared.tasks import REPO_TASKS, SYNTHETIC_GENERATORS, registry


def test_the_generators_are_the_ones_the_task_files_may_name() -> None:
    assert tuple(SKILL_KEYS) == SYNTHETIC_GENERATORS
    assert synthetic_tasks() == registry().names()  # the repository's three each name one
    assert [generator_for(n) for n in registry().names()] == ["place", "pour", "insert"]


def test_a_task_name_gives_the_demonstrations_of_its_generator() -> None:
    for task in registry().names():
        by_task, scenes_t = make_skill_demos(task, 2, seed=4)
        by_shape, scenes_s = make_skill_demos(generator_for(task), 2, seed=4)
        for a, b in zip(by_task, by_shape, strict=True):
            np.testing.assert_array_equal(a.pose, b.pose)
            np.testing.assert_array_equal(a.gripper, b.gripper)
        assert len(scenes_t[0]) == len(registry().get(task).frames)


def test_an_unknown_name_lists_generators_and_tasks(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(
        ValueError,
        match=r"unknown synthetic skill 'juggle'; generators: place, pour, insert; "
        r"tasks with one: grasp_and_place, grasp_and_pour, insert_ring",
    ):
        generator_for("juggle")
    # a task folder whose one task names no generator: nothing to offer but the generators
    shutil.copy(REPO_TASKS / "insert_ring.yaml", tmp_path / "insert_ring.yaml")
    text = (tmp_path / "insert_ring.yaml").read_text().replace("synthetic: insert\n", "")
    (tmp_path / "insert_ring.yaml").write_text(text)
    monkeypatch.setenv("SKILLWEAVE_TASKS", str(tmp_path))
    assert synthetic_tasks() == ()
    with pytest.raises(
        ValueError, match=r"unknown synthetic skill 'insert_ring'; generators: place, pour, insert$"
    ):
        generator_for("insert_ring")
    assert generator_for("insert") == "insert"


def test_skills_synth_takes_a_task_name_and_refuses_an_unknown_one(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from shared.cli import main

    out = tmp_path / "ring.json"
    assert main(["skills", "synth", "insert_ring", "--demos", "2", "--seed", "3", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    ref, _ = make_skill_demos("insert", 2, seed=3)
    assert len(data["demos"]) == 2
    np.testing.assert_allclose(data["demos"][0]["pose"], ref[0].pose, atol=1e-9)
    assert main(["skills", "synth", "juggle", "--out", str(tmp_path / "x.json")]) == 2
    assert "unknown synthetic skill 'juggle'" in capsys.readouterr().err
    assert not (tmp_path / "x.json").exists()
