"""The live view's drawings, read back from a saved .rrd with rerun's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rerun.chunk import RrdReader

from services.viewer.rerun_log import (
    RerunLogger,
    blueprint,
    covariance_ellipsoids,
    new_recording,
    subsample_indices,
)
from services.viewer.rrd import blueprint_views, summarize_rrd
from shared.geometry import quat_to_matrix
from shared.messages import ExecutionFinished, ExecutionProgress, ServiceStatus
from tests.viewer.viewer_messages import (
    make_demo,
    make_image,
    make_plan,
    make_scene,
    make_states,
    rotated_covariances,
)


def save_and_log(path: Path, messages: list, **logger_kwargs: object) -> RerunLogger:
    rec = new_recording()
    rec.save(path, default_blueprint=blueprint())
    logger = RerunLogger(rec, **logger_kwargs)  # type: ignore[arg-type]
    for i, msg in enumerate(messages):
        logger.log(msg, 1_700_000_000.0 + 0.01 * i)
    rec.flush()
    rec.disconnect()
    return logger


def test_every_entity_is_in_the_saved_file(tmp_path: Path) -> None:
    states = make_states(500)
    msgs = [
        make_image(),
        make_scene(),
        make_demo("grasp_and_place", 100, "demo0001"),
        make_demo("insert_ring", 80, "demo0002"),
        make_plan(200),
        *states,
        *[
            ExecutionProgress(execution_id="exec1", fraction=i / 10, tracking_error_mm=1.0 + i, t_sim=i * 0.5)
            for i in range(10)
        ],
        ExecutionFinished(execution_id="exec1", rms_error_mm=2.0, max_error_mm=4.0, duration=5.0),
        ServiceStatus(service="robot", uptime=1.0),
    ]
    out = tmp_path / "view.rrd"
    logger = save_and_log(out, msgs)
    assert 125 <= logger.counts["RobotState"] < 500 and "ServiceStatus" not in logger.counts  # decimated

    reader = RrdReader(out)
    assert len(reader.recordings()) == 1
    assert len(reader.blueprints()) == 1, "the default blueprint travels with the file"
    assert blueprint_views(out) == [
        ("2D", "Camera", "/world/camera"),
        ("3D", "Workspace", "/world"),
        ("TextLog", "Events", "/log"),
        ("TimeSeries", "Gripper opening (1 = open)", "/plots/gripper"),
        ("TimeSeries", "Tracking error (mm)", "/plots/tracking_error_mm"),
    ]
    s = summarize_rrd(out)

    # camera: pose + intrinsics, image and depth
    assert {"Transform3D", "Pinhole"} <= s["/world/camera"].archetypes
    assert s["/world/camera/image"].rows == 1
    assert "DepthImage" in s["/world/camera/depth"].archetypes
    # detected objects: a frame with axes, one label, and the catalogue mesh each
    for name in ("cracker_box", "master_chef_can"):
        ent = s[f"/world/objects/{name}"]
        assert {"Transform3D", "TransformAxes3D", "Points3D"} <= ent.archetypes
        assert ent.values["Points3D:labels"] == [[name.replace("_", " ")]]
        assert "Mesh3D" in s[f"/world/objects/{name}/mesh"].archetypes
    obj = s["/world/objects/cracker_box"]
    np.testing.assert_allclose(obj.values["Transform3D:translation"][0][0], [0.5, -0.2, 0.0], atol=1e-6)
    # demonstrations: one strip each, all points
    demo = s["/world/demos/grasp_and_place/demo0001"]
    assert [len(strip) for strip in demo.values["LineStrips3D:strips"][0]] == [100]
    assert [len(x) for x in s["/world/demos/insert_ring/demo0002"].values["LineStrips3D:strips"][0]] == [80]
    # the demonstration's frames, and where the gripper closed (index 33) and opened (66)
    assert "TransformAxes3D" in s["/world/demos/grasp_and_place/demo0001/frames/cracker_box"].archetypes
    grip = s["/world/demos/grasp_and_place/demo0001/gripper"]
    assert "Points3D:labels" not in grip.values, "no text on demonstrations (it piles up)"
    expected = np.linspace(0, 1, 100)[[33, 66], None] * [0.2, 0.4, -0.2] + [0.4, -0.2, 0.3]
    np.testing.assert_allclose(grip.values["Points3D:positions"][0], expected, atol=1e-6)
    # the plan: the whole path, 30 ellipsoids (the default cap), the two conditioning frames with axes
    assert [len(x) for x in s["/world/plan/path"].values["LineStrips3D:strips"][0]] == [200]
    assert s["/world/plan/covariance"].instances["Ellipsoids3D:centers"] == [30]
    for frame in ("cracker_box", "master_chef_can"):
        assert "TransformAxes3D" in s[f"/world/plan/frames/{frame}"].archetypes
    # the end-effector frame every 50 ms of simulated time at 100 Hz: 100 of 500 states
    assert s["/world/robot/ee"].rows == 100
    # the executed path: a point every >= 2 mm; 500 states over 0.3 m are 0.6 mm apart -> every 4th
    # (125 points) and the final position itself
    last = s["/world/robot/path"].values["LineStrips3D:strips"][-1][0]
    assert len(last) == 126
    steps = np.linalg.norm(np.diff(np.asarray(last), axis=0), axis=1)
    assert steps[:-1].min() >= 0.002 - 1e-9 and steps[:-1].max() < 0.0025 and steps[-1] < 0.002
    np.testing.assert_allclose(last[0], [0.3, 0.0, 0.4], atol=1e-9)
    np.testing.assert_allclose(last[-1], [0.6, 0.0, 0.4], atol=1e-6)
    # time series and the event log (+1 row: the series' static style)
    assert s["/plots/tracking_error_mm"].rows == 11
    np.testing.assert_allclose(
        np.ravel(s["/plots/tracking_error_mm"].values["Scalars:scalars"]), 1.0 + np.arange(10)
    )
    texts = [t for row in s["/log/events"].values["TextLog:text"] for t in row]
    assert any("finished: rms 2.0 mm" in t for t in texts) and any("plan grasp_and_place" in t for t in texts)


def test_ellipsoids_reproduce_the_covariances(tmp_path: Path) -> None:
    """The drawn 2-sigma ellipsoids give back the 3x3 covariances they came from (to float32 precision)."""
    out = tmp_path / "cov.rrd"
    save_and_log(out, [make_plan(50)], max_ellipsoids=10, sigma=2.0)
    ell = summarize_rrd(out)["/world/plan/covariance"]
    centers = np.asarray(ell.values["Ellipsoids3D:centers"][0])
    half = np.asarray(ell.values["Ellipsoids3D:half_sizes"][0])
    quats = np.asarray(ell.values["Ellipsoids3D:quaternions"][0])
    assert len(centers) == len(half) == len(quats) == 10
    idx = subsample_indices(50, 10)
    expected = rotated_covariances(50)[idx]
    for k in range(10):
        R = quat_to_matrix(quats[k])
        rebuilt = R @ np.diag((half[k] / 2.0) ** 2) @ R.T
        np.testing.assert_allclose(rebuilt, expected[k], atol=1e-9)
    np.testing.assert_allclose(
        np.sort(half, axis=1)[0], [0.004, 0.010, 0.020], rtol=1e-5
    )  # 2 x (2, 5, 10) mm
    np.testing.assert_allclose(centers[-1], [0.6, 0.3, 0.15], atol=1e-6)


def test_scene_updates_clear_objects_that_left(tmp_path: Path) -> None:
    out = tmp_path / "scene.rrd"
    save_and_log(out, [make_scene(("cracker_box", "master_chef_can")), make_scene(("cracker_box",))])
    s = summarize_rrd(out)
    assert s["/world/objects/cracker_box"].instances["Transform3D:translation"] == [1, 1]
    assert "Clear" in s["/world/objects/master_chef_can"].archetypes


def test_new_execution_starts_a_new_path_and_plan_without_covariance(tmp_path: Path) -> None:
    out = tmp_path / "two.rrd"
    first = make_states(100, "execA", length_m=0.1)
    second = make_states(100, "execB", length_m=0.05)
    save_and_log(
        out,
        [
            *first,
            ExecutionFinished(execution_id="execA", rms_error_mm=1, max_error_mm=1, duration=1),
            *second,
            ExecutionFinished(execution_id="execB", rms_error_mm=1, max_error_mm=1, duration=1),
            make_plan(20, with_cov=False),
        ],
    )
    s = summarize_rrd(out)
    strips = s["/world/robot/path"].values["LineStrips3D:strips"]
    last = np.asarray(strips[-1][0])
    assert last[:, 0].max() - last[:, 0].min() == pytest.approx(0.05, abs=0.0025), "only execB's path"
    assert "Clear" in s["/world/plan/covariance"].archetypes, (
        "a plan without covariance leaves no stale ellipsoids"
    )


def test_covariance_ellipsoids_rejects_wrong_shapes_and_clips_round_off() -> None:
    with pytest.raises(ValueError, match=r"\(N, 3, 3\)"):
        covariance_ellipsoids(np.zeros((4, 2, 2)))
    cov = np.diag([1e-4, 1e-6, -1e-18])[None]  # a round-off negative eigenvalue
    half, quats = covariance_ellipsoids(cov, sigma=3.0)
    np.testing.assert_allclose(np.sort(half[0]), [0.0, 0.003, 0.03], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(quats, axis=1), 1.0)


def test_summary_of_a_file_that_is_not_an_rrd(tmp_path: Path) -> None:
    bad = tmp_path / "bad.rrd"
    bad.write_bytes(b"not an rrd at all")
    with pytest.raises(ValueError, match="not a readable rrd"):
        summarize_rrd(bad)
    with pytest.raises(FileNotFoundError):
        summarize_rrd(tmp_path / "missing.rrd")


def test_task_colours_come_from_the_registry_not_from_names_in_the_code(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The registry's tasks take the palette in its order (distinct colours); any other task name
    takes a free palette entry by a stable hash; no task is grey."""
    import shutil
    import zlib

    from services.viewer.rerun_log import TASK_PALETTE, task_color
    from services.viewer.rerun_log.style import DEFAULT_TASK_COLOR
    from shared.tasks import REPO_TASKS, registry

    names = registry().names()
    assert [task_color(n) for n in names] == list(TASK_PALETTE[: len(names)])
    assert len({task_color(n) for n in names}) == len(names)
    free = TASK_PALETTE[len(names) :]
    assert task_color("grasp_and_lift") == free[zlib.crc32(b"grasp_and_lift") % len(free)]
    assert task_color("grasp_and_lift") not in {task_color(n) for n in names}
    assert task_color(None) == task_color("") == DEFAULT_TASK_COLOR
    # a folder with one more task file: it gets its own colour, the others keep theirs (sorted order)
    for f in REPO_TASKS.glob("*.yaml"):
        shutil.copy(f, tmp_path / f.name)
    text = (REPO_TASKS / "grasp_and_place.yaml").read_text()
    (tmp_path / "zz_stack.yaml").write_text(
        text.replace("name: grasp_and_place", "name: zz_stack").replace("SkillGraspAndPlace", "SkillZzStack")
    )
    monkeypatch.setenv("SKILLWEAVE_TASKS", str(tmp_path))
    assert [task_color(n) for n in (*names, "zz_stack")] == list(TASK_PALETTE[: len(names) + 1])
