"""What the demo and the combined eval teach comes from the task registry and the demo's scripted
conversation (its turns, the combination's sources), not from lists of task names in the code."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from services.demo import main_job
from services.demo.cli import demo_steps, eval_steps
from services.demo.inproc import COMBINED_SOURCES, EvalError, combined_tasks
from shared.tasks import REPO_TASKS, TaskError, registry


def test_the_demo_teaches_the_tasks_its_turns_judge_by_and_name_in_order() -> None:
    assert main_job.tasks_to_teach(main_job.FULL_TURNS) == [
        "grasp_and_place",
        "grasp_and_pour",
        "insert_ring",
    ]
    assert main_job.tasks_to_teach(main_job.QUICK_TURNS) == ["grasp_and_place"]
    # a combination teaches the tasks of the skills it names, in the order it names them
    turns = [
        main_job.Turn(
            "Merge SkillInsertRing and SkillGraspAndPour, then SkillInsertRing", "ring", "combination"
        )
    ]
    assert main_job.tasks_to_teach(turns) == ["insert_ring", "grasp_and_pour"]
    assert main_job.tasks_to_teach([main_job.Turn("water the plants", "box_cans", "no_skill")]) == []
    with pytest.raises(TaskError, match="unknown teaching task 'juggle'"):
        main_job.tasks_to_teach([main_job.Turn("juggle", "box_cans", "motion", "juggle")])
    reg = registry()
    n = {t: reg.get(t).demonstrations for t in reg.names()}
    services = len(main_job.SERVICES) + 1
    assert demo_steps(True) == services + n["grasp_and_place"] + len(main_job.QUICK_TURNS)
    assert demo_steps(False) == services + sum(n.values()) + len(main_job.FULL_TURNS)


def test_the_combined_eval_teaches_the_tasks_of_the_combinations_sources(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    assert [s for s, _ in COMBINED_SOURCES] == ["SkillGraspAndPlace", "SkillInsertRing"]
    assert combined_tasks() == ("grasp_and_place", "insert_ring")
    assert eval_steps("grasp_and_insert", None, 10) == 4 + 6 + 10
    # a task folder without the ring's task: a clear error naming the missing skill
    shutil.copy(REPO_TASKS / "grasp_and_place.yaml", tmp_path)
    monkeypatch.setenv("SKILLWEAVE_TASKS", str(tmp_path))
    with pytest.raises(EvalError, match="teaches SkillInsertRing"):
        combined_tasks()
