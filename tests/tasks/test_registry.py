"""The task registry: the repository's three task files, the loader's errors, and a fourth task
written as one file in a temporary folder — demonstrated by the simulated teacher in MuJoCo and
judged by eval with no code change."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from shared.tasks import ENV_TASKS, REPO_TASKS, TaskError, TaskRegistry, load_task, registry, tasks_folder

#: A fourth task: lift the potted meat can from above, hold it up, set it back down where it was.
LIFT_TASK = """\
name: grasp_and_lift
skill: SkillGraspAndLift
description: >-
  The robot takes hold of an object from above, lifts it, then sets it back down where it was,
  lets go and moves away.
fields:
  object_to_lift: The detected object the robot lifts from above.
demonstrations: 2
objects:
  frames: [potted_meat_can]
scene:
  sampler: uniform
  x: [0.48, 0.60]
  y: [-0.15, 0.15]
path:
  waypoints:
    # fingers across the can's 60 mm side (its y axis): the top grasp turned by 90°
    - {at: potted_meat_can, reference: top, offset: [0, 0, 0.0], orientation: top_down, yaw_deg: 90,
       duration: 2.0, vary: [approach_height, bulge, yaw]}
    - {at: potted_meat_can, reference: top, offset: [0, 0, -0.02], duration: 1.0, vary: [grasp_height],
       gripper: close, settle: true, dwell: 0.4}
    - {at: potted_meat_can, reference: top, offset: [0, 0, 0.12], duration: 1.2}
    - {at: potted_meat_can, reference: top, offset: [0, 0, -0.016], duration: 1.2, gripper: open,
       settle: true, dwell: 0.3}
    - {at: potted_meat_can, reference: top, offset: [0, 0, 0.06], duration: 0.6}
success:
  demonstration:
    - lifted: {object: potted_meat_can, min: 0.10}
    - upright: {object: potted_meat_can, max_deg: 10.0}
    - not_moved: {object: potted_meat_can, max: 0.02, label: can}
"""


def write_task(folder: Path, text: str = LIFT_TASK, stem: str = "grasp_and_lift", **changes: object) -> Path:
    """The task file ``text`` in ``folder``, with top-level keys replaced by ``changes``."""
    doc = yaml.safe_load(text)
    doc.update(changes)
    path = folder / f"{stem}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False) if changes else text)
    return path


def test_the_repository_tasks_declare_what_the_code_used_to_hard_wire() -> None:
    from services.sim.world import RING_SEAT

    reg = TaskRegistry.from_folder(REPO_TASKS)
    assert reg.names() == ("grasp_and_place", "grasp_and_pour", "insert_ring")
    place, pour, ring = (reg.get(n) for n in reg.names())
    assert [t.skill for t in (place, pour, ring)] == [
        "SkillGraspAndPlace",
        "SkillGraspAndPour",
        "SkillInsertRing",
    ]
    assert [t.demonstrations for t in (place, pour, ring)] == [4, 4, 6]
    assert place.frames == pour.frames == ("cracker_box", "master_chef_can")
    assert place.world_objects == ("cracker_box", "master_chef_can", "potted_meat_can")
    assert ring.frames == ("ring_measurement_unit",) and ring.task_objects == (
        "bearing_ring",
        "ring_measurement_unit",
    )
    assert [f for f, _ in ring.schema_fields()] == ["measurement_unit"]
    # each caller's strictness: eval's pour needs the tilt past 90° over the can, the teacher's 60° anywhere
    assert [p.kind for p in pour.judge_set("eval")][-1] == "tilted_over"
    assert [p.kind for p in pour.judge_set("demonstration")].count("tilted") == 1
    assert place.judge_set("eval") == place.judge_set("demonstration")
    # the seat the live judge uses is the simulated unit's
    (seated,) = ring.judge_set("live")
    np.testing.assert_allclose(seated.params["seat"], RING_SEAT)


def test_the_folder_resolver_takes_the_flag_then_the_environment_then_the_repository(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv(ENV_TASKS, raising=False)
    assert tasks_folder() == REPO_TASKS
    monkeypatch.setenv(ENV_TASKS, str(tmp_path))
    assert tasks_folder() == tmp_path and tasks_folder("/elsewhere") == Path("/elsewhere")
    write_task(tmp_path)
    assert registry().names() == ("grasp_and_lift",)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"objects": {"frames": ["unobtanium"]}}, r"objects: unknown object\(s\) \['unobtanium'\]"),
        (
            {"success": {"demonstration": [{"levitating": {"object": "potted_meat_can"}}]}},
            r"success: demonstration\[0\]: unknown predicate 'levitating'",
        ),
        (
            {"success": {"demonstration": [{"lifted": {"object": "cracker_box", "min": 0.1}}]}},
            r"success.demonstration\[0\] \(lifted\): \['cracker_box'\] not among the task's objects",
        ),
        ({"success": {"judged": []}}, "needs a 'demonstration' predicate list"),
        ({"path": {"planner": "teleport"}}, "path.planner: Extra inputs are not permitted"),
        ({"path": {}}, "path.waypoints: Field required"),
        ({"path": {"waypoints": []}}, "path.waypoints: Tuple should have at least 1 item"),
        ({"scene": {"sampler": "chaos"}}, "scene.sampler: unknown sampler 'chaos'"),
        ({"fields": {"a": "x", "b": "y"}}, "2 schema fields for 1 task frames"),
        ({"demonstrations": 0}, "demonstrations: Input should be greater than or equal to 1"),
        ({"skill": "GraspAndLift"}, "skill: String should match pattern"),
        ({"colour": "red"}, "colour: Extra inputs are not permitted"),
        ({"name": "grasp_and_hover"}, "differs from the file name 'grasp_and_lift'"),
    ],
)
def test_a_bad_task_file_is_refused_naming_the_file_and_the_field(
    tmp_path: Path, changes: dict, message: str
) -> None:
    path = write_task(tmp_path, **changes)
    with pytest.raises(TaskError, match=message) as err:
        load_task(path)
    assert str(err.value).startswith(str(path))


def test_unreadable_files_and_folders_are_clear_errors(tmp_path: Path) -> None:
    bad = tmp_path / "broken.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(TaskError, match="broken.yaml: not valid YAML"):
        load_task(bad)
    bad.write_text("- a list\n")
    with pytest.raises(TaskError, match="a task file is a mapping"):
        load_task(bad)
    with pytest.raises(TaskError, match="no such task folder"):
        TaskRegistry.from_folder(tmp_path / "missing")
    bad.unlink()
    with pytest.raises(TaskError, match="no task files"):
        TaskRegistry.from_folder(tmp_path)
    step = yaml.safe_load(LIFT_TASK)["path"]["waypoints"][0]
    write_task(tmp_path, path={"waypoints": [{**step, "vary": ["wobble"]}]})
    with pytest.raises(TaskError, match=r"path.waypoints.0.vary: .*unknown variation\(s\) \['wobble'\]"):
        TaskRegistry.from_folder(tmp_path)
    with pytest.raises(TaskError, match="unknown teaching task 'juggle'; known: grasp_and_place"):
        TaskRegistry.from_folder(REPO_TASKS).get("juggle")


def test_the_generic_path_is_relative_to_the_object_with_its_variations(tmp_path: Path) -> None:
    from services.sim.task_paths import Variation
    from services.sim.teacher import plan_task
    from services.sim.world import grasp_yaw, top_down_quat

    spec = load_task(write_task(tmp_path))
    yaw = 0.3
    can = np.r_[0.55, 0.1, 0.0, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)]
    start = np.r_[0.3, 0.0, 0.5, 1.0, 0.0, 0.0, 0.0]
    v = Variation(approach_height=0.07, grasp_height=0.004, yaw=0.02, bulge=0.03, bulge_dir=-1.0)
    wps = plan_task(spec, {"potted_meat_can": can}, start, v)
    top = 0.0835  # the can's height
    np.testing.assert_allclose(wps[0].pose[:3], [0.55, 0.1, top + 0.07], atol=1e-12)
    np.testing.assert_allclose(wps[0].pose[3:], top_down_quat(grasp_yaw(yaw + np.pi / 2 + 0.02)), atol=1e-12)
    np.testing.assert_allclose(wps[1].pose[:3], [0.55, 0.1, top - 0.02 + 0.004], atol=1e-12)
    np.testing.assert_allclose(wps[2].pose[3:], wps[0].pose[3:], atol=1e-12)  # keep
    assert [w.gripper for w in wps] == [None, 0.0, None, 1.0, None]
    assert [w.settle for w in wps] == [False, True, False, True, False]
    # the bulge: 30 mm sideways (horizontal, perpendicular to the segment) on the first segment only
    assert np.linalg.norm(wps[0].bulge) == pytest.approx(0.03) and abs(wps[0].bulge[2]) < 1e-12
    assert abs(wps[0].bulge @ (wps[0].pose[:3] - start[:3])) < 1e-12
    assert all(np.linalg.norm(w.bulge) == 0.0 for w in wps[1:])
    with pytest.raises(ValueError, match=r"needs \['potted_meat_can'\] in the scene"):
        plan_task(spec, {}, start, v)


@pytest.fixture(scope="module")
def lift_world():  # type: ignore[no-untyped-def]
    from services.sim.driver import MuJoCoDriver
    from services.sim.world import World

    world = World(("potted_meat_can",))
    return world, MuJoCoDriver(world)


def test_a_fourth_task_in_one_file_is_demonstrated_in_mujoco_and_a_path_that_misses_is_judged_failed(
    tmp_path: Path, lift_world
) -> None:  # type: ignore[no-untyped-def]
    from services.robot.arm import Robot
    from services.sim.teacher import run_simulated_demonstration

    world, driver = lift_world
    spec = load_task(write_task(tmp_path))
    run = run_simulated_demonstration(world, driver, Robot(driver), spec, np.random.default_rng(3))
    assert run.success, run.detail
    lifted = float(run.detail.split("lifted ", 1)[1].split(" mm", 1)[0])
    moved = float(run.detail.split("can moved ", 1)[1].split(" mm", 1)[0])
    assert 100.0 < lifted < 200.0 and moved < 20.0, run.detail
    d = run.demo
    assert d.task == "grasp_and_lift" and set(d.scene) == {"potted_meat_can"}
    assert d.gripper.min() == 0.0 and d.gripper[-1] == 1.0  # closed, then released
    assert 0.05 < d.gripper_width.min() < 0.062  # closed on the 60 mm can, not on air
    # the same task with the grasp 6 cm above the can's top: the fingers close on air
    steps = yaml.safe_load(LIFT_TASK)["path"]["waypoints"]
    steps[1]["offset"] = [0, 0, 0.06]
    missing = load_task(write_task(tmp_path, path={"waypoints": steps}))
    run = run_simulated_demonstration(world, driver, Robot(driver), missing, np.random.default_rng(3))
    assert not run.success
    lifted = float(run.detail.split("lifted ", 1)[1].split(" mm", 1)[0])
    assert lifted < 5.0, run.detail
    assert run.demo.gripper_width.min() < 0.01  # the fingers met each other


@pytest.mark.slow
def test_eval_teaches_trains_and_judges_the_fourth_task_from_its_file_alone(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from services.demo.evaluate import evaluate, resolve_skill

    write_task(tmp_path)
    monkeypatch.setenv(ENV_TASKS, str(tmp_path))
    assert resolve_skill("SkillGraspAndLift") == "grasp_and_lift"
    rep = evaluate("grasp_and_lift", episodes=1, seed=2, perception=False, library=tmp_path / "skills")
    assert rep.skill == "SkillGraspAndLift" and rep.demos == 2 and (tmp_path / "skills").is_dir()
    (r,) = rep.results
    assert r.success, r.detail
    lifted = float(r.detail.split("lifted ", 1)[1].split(" mm", 1)[0])
    assert lifted > 100.0 and r.detail.startswith("completed; "), r.detail


@pytest.mark.parametrize(
    ("step", "message"),
    [
        ({"at": "lift"}, r"waypoints\[1\].at: 'lift' is not among the task's objects, 'start' or an earlier"),
        ({"at": "start", "reference": "top"}, r"waypoints\[1\].reference: a point of an object"),
        ({"at": "potted_meat_can", "orientation": "same"}, r"waypoints\[1\].orientation: 'same' takes"),
        ({"at": "potted_meat_can", "z": {"grip": "nowhere"}}, r"waypoints\[1\].z.grip: 'nowhere' is not an"),
        ({"at": "potted_meat_can", "z": {"from": "moon"}}, r"waypoints\[1\].z.from: 'moon' is not 'table'"),
        ({"at": "potted_meat_can", "z": {"heights": {"bowl": 1}}}, r"z.heights: 'bowl' is not among"),
        ({"at": "potted_meat_can", "yaw_of": "bowl"}, r"waypoints\[1\].yaw_of: 'bowl' is not among"),
        ({"at": "potted_meat_can", "name": "above"}, r"waypoints\[1\].name: 'above' is taken"),
        (
            {"at": "potted_meat_can", "vary": {"yaw": [0, 1, 0]}},
            r"\['yaw'\]: only approach_height, grasp_height",
        ),
        (
            {"at": "potted_meat_can", "tilt": {"axis": [0, 2, 0]}},
            r"tilt axis \[0.0, 2.0, 0.0\] must be a unit",
        ),
        ({"at": "potted_meat_can", "reference": {"size": [0, 0, 1], "point": [0, 0, 0]}}, "either {size"),
    ],
)
def test_a_path_naming_what_it_cannot_refer_to_is_refused(tmp_path: Path, step: dict, message: str) -> None:
    """Names in a path (``at``, ``z.from``, ``z.grip``, ``yaw_of``) are the task's objects, ``start``
    or earlier waypoints' names; what a key cannot mean is refused with the waypoint named."""
    first = {"name": "above", "at": "potted_meat_can", "reference": "top", "duration": 1.0}
    path = write_task(tmp_path, path={"waypoints": [first, {"duration": 1.0, **step}]})
    with pytest.raises(TaskError, match=message):
        load_task(path)
