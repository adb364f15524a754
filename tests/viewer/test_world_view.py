"""The view shows the world: the arm's meshes posed by its joints, object meshes, few labels, the plots.

Everything is read back from a saved ``.rrd`` with rerun's own reader (services/viewer/rrd.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from services.sim.world import ARM_JOINTS, HOME_Q, World
from services.viewer.rerun_log import RerunLogger, blueprint, new_recording
from services.viewer.robot_model import LINK_ENTITIES, arm_model, simplify
from services.viewer.rrd import EntitySummary, blueprint_views, summarize_rrd
from shared import objects as catalogue
from shared.cli import main
from shared.eventlog import EpisodeWriter
from shared.geometry import quat_to_matrix
from shared.keys import Keys
from shared.messages import ExecutionProgress, Message, Scene, SceneObject
from tests.viewer.viewer_messages import make_demo, make_scene, yaw_pose
from tests.viewer.world_scene import arm_states, workspace_messages


def draw(path: Path, messages: Sequence[Message], **kwargs: object) -> RerunLogger:
    rec = new_recording()
    rec.save(path, default_blueprint=blueprint())
    logger = RerunLogger(rec, **kwargs)  # type: ignore[arg-type]
    for i, msg in enumerate(messages):
        logger.log(msg, 1_700_000_000.0 + 0.01 * i)
    logger.finish()
    rec.flush()
    rec.disconnect()
    return logger


def test_viewer_kinematics_match_the_simulator() -> None:
    """The viewer's forward kinematics put every link and the grip site where the simulator has them."""
    world = World(objects=())
    model = arm_model()
    rng = np.random.default_rng(7)
    lo, hi = world.joint_range[:, 0], world.joint_range[:, 1]
    for _ in range(5):
        q = rng.uniform(0.8 * lo, 0.8 * hi)
        world.reset_arm(q)
        ee = world.ee_pose()
        mine = model.grip_pose(q)
        assert np.linalg.norm(mine[:3] - ee[:3]) < 1e-9
        np.testing.assert_allclose(quat_to_matrix(mine[3:]), quat_to_matrix(ee[3:]), atol=1e-9)
        poses = model.poses(q)
        for i in range(1, 8):
            body = world.model.body(f"iiwa/link_{i}").id
            np.testing.assert_allclose(poses[f"arm/link_{i}"][0], world.data.xpos[body], atol=1e-9)
    assert len(ARM_JOINTS) == 7


def test_simplify_keeps_the_shape_with_fewer_triangles() -> None:
    vertices, faces = catalogue.load_mesh("cracker_box")
    v2, f2 = simplify(vertices, faces, 0.003)
    assert len(f2) < len(faces) and f2.max() < len(v2)
    # the bounding box survives to within a cell
    np.testing.assert_allclose(v2.min(axis=0), np.min(vertices, axis=0), atol=0.003)
    np.testing.assert_allclose(v2.max(axis=0), np.max(vertices, axis=0), atol=0.003)
    assert simplify(vertices, faces, 0.0)[1].shape == np.shape(faces)


def test_robot_states_draw_the_arm_meshes_posed_by_q(tmp_path: Path) -> None:
    states = arm_states(300)  # 3 s at 100 Hz, the gripper closing to 0.4 at the end
    # then 1 s at rest (the robot keeps publishing its state at 100 Hz)
    rest = [states[-1].model_copy(update={"t_sim": 3.0 + i * 0.01}) for i in range(100)]
    out = tmp_path / "arm.rrd"
    logger = draw(out, [*states, *rest])
    assert logger.arm_error is None
    s = summarize_rrd(out)
    model = arm_model()
    assert len(LINK_ENTITIES) == 11
    for entity in LINK_ENTITIES:
        link = s[f"/world/robot/{entity}"]
        assert link.instances["Mesh3D:vertex_positions"][0] > 100, entity
        assert len(link.instances["Mesh3D:vertex_positions"]) == 1, "each link's mesh is logged once"
        # a pose at most every 1/30 s: every 4th of the 300 moving states (75), the final pose once,
        # and none during the second at rest (which would add 25)
        assert len(link.instances["Transform3D:translation"]) == 76, entity
    # the last logged pose is the forward kinematics of the last moving state
    expected = model.poses(states[-1].q, states[-1].gripper)
    hand = s["/world/robot/gripper/hand"].values["Transform3D:translation"][-1][0]
    np.testing.assert_allclose(hand, expected["gripper/hand"][0], atol=1e-6)
    # the fingers open as RobotState.gripper says: 0.4 of 80 mm between the finger bodies at the end,
    # 80 mm at the start
    left = s["/world/robot/gripper/finger_left"].values["Transform3D:translation"]
    right = s["/world/robot/gripper/finger_right"].values["Transform3D:translation"]
    gaps = [np.linalg.norm(np.subtract(a[0], b[0])) for a, b in zip(left, right, strict=True)]
    assert gaps[0] == pytest.approx(0.08, abs=1e-6) and gaps[-1] == pytest.approx(0.032, abs=1e-6)
    # the arm moved: the hand travelled, and it ends where the robot reports its end effector
    first_hand = s["/world/robot/gripper/hand"].values["Transform3D:translation"][0][0]
    assert np.linalg.norm(np.subtract(hand, first_hand)) > 0.1
    ee_last = s["/world/robot/ee"].values["Transform3D:translation"][-1][0]
    assert np.linalg.norm(np.subtract(ee_last, states[-1].ee_pose[:3])) < 1e-6
    # a recording that ends mid-motion ends with the arm at its last state, not up to 1/30 s before it
    cut = tmp_path / "cut.rrd"
    draw(cut, states[:151])
    last_hand = summarize_rrd(cut)["/world/robot/gripper/hand"].values["Transform3D:translation"][-1][0]
    np.testing.assert_allclose(
        last_hand, model.poses(states[150].q, states[150].gripper)["gripper/hand"][0], atol=1e-6
    )


def test_objects_are_drawn_as_their_catalogue_meshes(tmp_path: Path) -> None:
    unknown = SceneObject(
        name="thing",
        object_class="unknown",
        pose=yaw_pose(0.4, 0.3, 0, 0),
        size=np.array([0.1, 0.2, 0.3]),
        confidence=0.5,
    )
    first = make_scene(("cracker_box", "mug"))
    scenes = [
        first.model_copy(update={"objects": [*first.objects, unknown]}),
        make_scene(("cracker_box", "mug")),  # the same objects again: no mesh logged again
        make_scene(("cracker_box",)),  # the mug leaves
        make_scene(("cracker_box", "mug")),  # and comes back: its mesh again
    ]
    out = tmp_path / "objects.rrd"
    draw(out, scenes)
    s = summarize_rrd(out)
    for name in ("cracker_box", "mug"):
        vertices, faces = catalogue.load_mesh(name)
        mesh = s[f"/world/objects/{name}/mesh"]
        assert mesh.instances["Mesh3D:vertex_positions"][0] == len(vertices)
        assert mesh.instances["Mesh3D:triangle_indices"][0] == len(faces)
    assert len(s["/world/objects/cracker_box/mesh"].instances["Mesh3D:vertex_positions"]) == 1
    assert len(s["/world/objects/mug/mesh"].instances["Mesh3D:vertex_positions"]) == 2
    assert "Clear" in s["/world/objects/mug/mesh"].archetypes
    # an object the catalogue does not know: its bounding box instead
    box = s["/world/objects/thing/box"]
    np.testing.assert_allclose(box.values["Boxes3D:half_sizes"][0][0], [0.05, 0.1, 0.15], atol=1e-6)
    assert "Mesh3D" not in s.get("/world/objects/thing/mesh", EntitySummary("")).archetypes


def test_labels_one_per_object_and_the_plan_nothing_else(tmp_path: Path) -> None:
    """Ten demonstrations, their task frames, the plan's frames: only objects and the plan carry text."""
    msgs = [*workspace_messages(60), *[make_demo("grasp_and_place", 50, f"demo{i:02d}") for i in range(10)]]
    out = tmp_path / "labels.rrd"
    draw(out, msgs)
    s = summarize_rrd(out)
    labelled: dict[str, int] = {}
    for path, ent in s.items():
        for column, counts in ent.instances.items():
            if column.endswith(":labels") and any(counts):
                assert max(counts) == 1, f"{path} has {max(counts)} labels in one row"
                labelled[path] = max(counts)
        for flag in ent.values.get("TransformAxes3D:show_frame", []):
            assert flag in (None, [False]), f"{path} writes its frame name"
    assert sorted(labelled) == [
        "/world/objects/cracker_box",
        "/world/objects/master_chef_can",
        "/world/objects/potted_meat_can",
        "/world/plan/path",
    ]
    assert s["/world/objects/master_chef_can"].values["Points3D:labels"][0] == ["master chef can"]


def test_tracking_error_has_its_own_plot_with_values_and_markers(tmp_path: Path) -> None:
    """A recording's progress samples land in the plot the blueprint shows; even one sample shows."""
    keys = Keys("arm0")
    mcap = tmp_path / "exec.mcap"
    errors = [0.4, 0.7, 1.3, 0.9]
    with EpisodeWriter(mcap, episode={"episode_id": "e1", "kind": "execution"}) as w:
        for i, state in enumerate(arm_states(40)):
            w.write_message(keys.robot_state, state, log_time=1_700_000_000.0 + i * 0.01)
            if i % 10 == 0:
                progress = ExecutionProgress(
                    execution_id="exec1",
                    fraction=i / 40,
                    tracking_error_mm=errors[i // 10],
                    t_sim=state.t_sim,
                )
                w.write_message(keys.robot_progress, progress, log_time=1_700_000_000.0 + i * 0.01)
    out = tmp_path / "exec.rrd"
    assert main(["view", str(mcap), "--save", str(out)]) == 0
    s = summarize_rrd(out)
    series = s["/plots/tracking_error_mm"]
    values = [v[0] for v in series.values["Scalars:scalars"] if v is not None]
    np.testing.assert_allclose(values, errors)
    assert {"SeriesLines", "SeriesPoints"} <= series.archetypes
    assert ("TimeSeries", "Tracking error (mm)", "/plots/tracking_error_mm") in blueprint_views(out)
    assert len([v for v in s["/plots/gripper"].values["Scalars:scalars"] if v is not None]) >= 8


def test_without_robosuite_the_view_still_draws(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import services.viewer.robot_model as robot_model

    def missing() -> None:
        raise FileNotFoundError("the robosuite package (iiwa and Panda meshes) is not installed")

    monkeypatch.setattr(robot_model, "arm_model", missing)
    out = tmp_path / "no_arm.rrd"
    logger = draw(out, [*arm_states(20), Scene(stamp=0.0, objects=[])])
    assert logger.arm_error is not None and "robosuite" in logger.arm_error
    s = summarize_rrd(out)
    assert "/world/robot/ee" in s and not any(p.startswith("/world/robot/arm") for p in s)


def test_home_pose_is_the_simulators_home() -> None:
    np.testing.assert_allclose(arm_model().grip_pose(HOME_Q)[:3], [0.5, 0.0, 0.45], atol=0.005)
