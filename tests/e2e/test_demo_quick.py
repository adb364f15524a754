"""``skillweave demo --quick`` end to end: every step checked from the recordings and the physics.

The demo's own table is not trusted: demonstrations, trainings, schemas, the conversation, the
motion and its outcome are read back from the MCAP files the recorder wrote, and the outcome
is judged here from the simulator's true object poses (``GroundTruthScene`` events the robot
node publishes after each execution).
"""

from __future__ import annotations

import numpy as np
import pytest

from services.skills.recordings import event_frames
from shared import objects as catalogue
from shared.geometry import quat_to_matrix

pytestmark = pytest.mark.slow

PROMPTS = ["place the cracker box on the coffee can", "put the crackers on the can", "water the plants"]


def _by_type(quick_demo, name: str) -> list:  # type: ignore[no-untyped-def]
    return [m.message for m in quick_demo.messages([name])]


def test_demo_runs_and_stops_every_process(quick_demo) -> None:  # type: ignore[no-untyped-def]
    assert quick_demo.returncode == 0, quick_demo.stdout[-3000:]
    assert quick_demo.summary["ok"] is True
    # every child process exited cleanly on its own after SIGINT
    assert quick_demo.summary["exit_codes"], quick_demo.summary
    assert all(code == 0 for code in quick_demo.summary["exit_codes"].values()), quick_demo.summary
    assert "recordings:" in quick_demo.stdout and "demo.rrd" in quick_demo.stdout


def test_four_successful_demonstrations_recorded_in_task_frames(quick_demo) -> None:  # type: ignore[no-untyped-def]
    demos = [d for d in _by_type(quick_demo, "DemonstrationRecorded") if d.task == "grasp_and_place"]
    stopped = {e.episode_id: e for e in _by_type(quick_demo, "EpisodeStopped")}
    good = [d for d in demos if stopped[d.episode_id].outcome == "completed"]
    assert len(good) >= 4
    for d in good:
        assert d.scene_source == "perception"  # the RGB-D pipeline posed the scene
        assert len(d.t) > 500 and np.all(np.diff(d.t) > 0)  # 100 Hz for several seconds
        # the robot records the perceived scene; the skill engine derives the frames it trains in
        names, frames = event_frames(d)
        assert d.frames == [] and names == ["cracker_box", "master_chef_can"]
        perceived = {o.object_class: np.asarray(o.pose) for o in d.scene.objects}
        for name, pose in zip(names, frames, strict=True):
            # the frame is the task frame of the perceived object: its top centre
            np.testing.assert_allclose(pose, catalogue.task_frame(name, perceived[name]), atol=1e-9)
            assert abs(pose[2] - perceived[name][2] - catalogue.get(name).size[2]) < 0.005
        # the gripper closed and opened again during the demonstration
        assert d.gripper.min() < 0.5 < d.gripper[-1]


def test_skill_trained_with_its_generated_schema(quick_demo) -> None:  # type: ignore[no-untyped-def]
    trained = [e for e in _by_type(quick_demo, "SkillTrained") if e.name == "SkillGraspAndPlace"]
    assert len(trained) == 1 and trained[0].n_demos == 4
    demo_ids = {d.episode_id for d in _by_type(quick_demo, "DemonstrationRecorded")}
    assert set(trained[0].episodes) <= demo_ids
    schemas = [e for e in _by_type(quick_demo, "SchemaGenerated") if e.skill == "SkillGraspAndPlace"]
    assert schemas and "object_to_grasp" in schemas[-1].schema_yaml
    assert (quick_demo.workdir / "skills" / "SkillGraspAndPlace" / "model.npz").is_file()


def test_conversation_tool_calls_from_the_recordings(quick_demo) -> None:  # type: ignore[no-untyped-def]
    said = [e.text for e in _by_type(quick_demo, "CommandReceived")]
    assert said == PROMPTS
    calls = [e for e in _by_type(quick_demo, "ToolCallMade") if e.valid]
    names = [c.call.name for c in calls]
    # place -> the skill with the right objects; ambiguous -> a question; unknown -> no tool
    first = next(c for c in calls if c.call.name == "SkillGraspAndPlace")
    assert first.call.arguments == {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can"}
    assert "TellUserAMessage" in names and "NoToolsAvailable" in names
    asked = next(c for c in calls if c.call.name == "TellUserAMessage").call.arguments["message"]
    assert "master_chef_can" in asked and "potted_meat_can" in asked


def test_the_placement_happened_in_the_physics(quick_demo) -> None:  # type: ignore[no-untyped-def]
    started = _by_type(quick_demo, "ExecutionStarted")
    assert [s.skill for s in started] == ["SkillGraspAndPlace"]  # only the first turn moved the arm
    ex_id = started[0].execution_id
    finished = [e for e in _by_type(quick_demo, "ExecutionFinished") if e.execution_id == ex_id]
    assert finished and finished[0].max_error_mm < 50.0
    truth = [e for e in _by_type(quick_demo, "GroundTruthScene") if e.execution_id == ex_id]
    assert truth, "the robot published no ground truth after the execution"
    poses = {o.name: np.asarray(o.pose) for o in truth[0].objects}
    box, can = poses["cracker_box"], poses["master_chef_can"]
    dz = box[2] - (can[2] + catalogue.get("master_chef_can").size[2])
    dxy = float(np.hypot(*(box[:2] - can[:2])))
    tilt = float(np.degrees(np.arccos(quat_to_matrix(box[3:])[2, 2])))
    assert abs(dz) < 0.01 and dxy < 0.03 and tilt < 10.0, (dz, dxy, tilt)
    # and the scene was new: laid out by the robot right before the turn, not a demonstration's
    layouts = [e for e in _by_type(quick_demo, "GroundTruthScene") if e.reason == "layout"]
    assert len(layouts) == len(PROMPTS)
    start = {o.name: np.asarray(o.pose) for o in layouts[0].objects}
    for d in _by_type(quick_demo, "DemonstrationRecorded"):
        seen = {o.object_class: np.asarray(o.pose) for o in d.scene.objects}
        assert np.linalg.norm(seen["cracker_box"][:2] - start["cracker_box"][:2]) > 0.01


def test_the_rrd_holds_the_live_view(quick_demo) -> None:  # type: ignore[no-untyped-def]
    from services.viewer.rrd import summarize_rrd

    rrd = quick_demo.workdir / "demo.rrd"
    assert rrd.is_file() and rrd.stat().st_size > 10_000
    entities = summarize_rrd(rrd)
    assert any(e.startswith("/world/objects/") for e in entities), sorted(entities)[:20]
    assert any(e.startswith("/world/robot") for e in entities), sorted(entities)[:20]
    assert any(e.startswith("/world/plan") for e in entities), sorted(entities)[:20]
