"""The viewer bridge as a real process on a real Zenoh bus, the web viewer over HTTP, recordings, health."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import msgpack
import numpy as np
import pytest

from services.viewer.robot_model import LINK_ENTITIES
from services.viewer.rrd import summarize_rrd
from shared import codec
from shared.bus import Bus, free_port
from shared.cli import main
from shared.eventlog import EpisodeWriter
from shared.keys import Keys
from shared.messages import ExecutionFinished, ExecutionProgress, PlanComputed, Trajectory
from tests.viewer.viewer_messages import make_demo, make_image, make_plan, make_scene, make_states

REPO = Path(__file__).resolve().parents[2]


def start_view(robot_id: str, *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "shared.cli", "--robot-id", robot_id, "view", *args],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=os.environ.copy(),
    )


def stop(proc: subprocess.Popen[str], timeout: float = 20.0) -> str:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
        pytest.fail(f"viewer did not stop on SIGTERM:\n{out}")
    return out


def test_bridge_draws_the_bus_and_survives_malformed_messages(tmp_path: Path, robot_id: str) -> None:
    out = tmp_path / "live.rrd"
    proc = start_view(robot_id, "--save", str(out), "--duration", "60")
    try:
        with Bus("cli", robot_id) as bus:
            assert bus.wait_alive("viewer", timeout=30.0), "viewer bridge did not come up"
            keys = bus.keys
            assert bus.wait_matching(keys.robot_state, timeout=10.0)
            assert bus.wait_matching(keys.perception_scene, timeout=10.0)
            # 1. garbage bytes, 2. a valid envelope whose Scene payload is wrong, 3. a version from the
            # future, 4. a valid PlanComputed that cannot be drawn (no points), 5. NaN smuggled into a pose
            bus.publish_raw(keys.robot_state, b"\x00\xffnot msgpack")
            bad_scene = {
                "type": "Scene",
                "version": 1,
                "id": "x",
                "created": time.time(),
                "source": "t",
                "payload": {"stamp": "yesterday", "objects": 3},
            }
            bus.publish_raw(keys.perception_scene, msgpack.packb(bad_scene))
            future = dict(bad_scene, version=99, payload={"stamp": 1.0})
            bus.publish_raw(keys.perception_scene, msgpack.packb(future))
            empty = PlanComputed(
                skill="x",
                frames=[],
                trajectory=Trajectory(t=np.zeros(0), pose=np.zeros((0, 7)), gripper=np.zeros(0)),
            )
            bus.emit(empty)
            nan_state = codec.encode(make_states(1)[0])
            bus.publish_raw(
                keys.robot_state, nan_state.replace(np.float64(0.3).tobytes(), np.float64(np.nan).tobytes())
            )
            # then the real thing
            bus.publish(keys.perception_image, make_image())
            bus.publish(keys.perception_scene, make_scene())
            bus.emit(make_plan(200))
            for state in make_states(300):
                bus.publish(keys.robot_state, state)
            # the robot's progress, on its own key, as the robot publishes it (dropped if congested)
            for i in range(5):
                bus.publish(
                    keys.robot_progress,
                    ExecutionProgress(
                        execution_id="exec1", fraction=i / 4, tracking_error_mm=0.5 + i, t_sim=i * 0.75
                    ),
                    drop_if_congested=True,
                )
            bus.emit(
                ExecutionFinished(execution_id="exec1", rms_error_mm=1.5, max_error_mm=3.0, duration=3.0)
            )
            time.sleep(1.5)  # let the bridge drain its queue
            assert proc.poll() is None, "the bridge died"
    finally:
        text = stop(proc)
    assert proc.returncode == 0, text
    # received = every valid message (including the drawable-but-empty plan), failed = that plan only
    counts = text.strip().splitlines()[-1]
    assert "failed 1" in counts and "invalid 4" in counts, text
    s = summarize_rrd(out)
    assert {"Transform3D", "TransformAxes3D", "Points3D"} <= s["/world/objects/cracker_box"].archetypes
    assert "Mesh3D" in s["/world/objects/cracker_box/mesh"].archetypes
    for entity in LINK_ENTITIES:  # the arm, posed from the states' joint angles
        assert {"Mesh3D", "Transform3D"} <= s[f"/world/robot/{entity}"].archetypes, entity
    # the tracking error from robot/progress, in the plotted entity
    tracking = [v[0] for v in s["/plots/tracking_error_mm"].values["Scalars:scalars"] if v is not None]
    np.testing.assert_allclose(tracking, [0.5, 1.5, 2.5, 3.5, 4.5])
    assert s["/world/plan/covariance"].instances["Ellipsoids3D:centers"] == [30]
    assert s["/world/camera/image"].rows == 1
    path = s["/world/robot/path"].values["LineStrips3D:strips"][-1][0]
    assert len(path) == 151  # 300 states 1.003 mm apart: every 2nd state (>= 2 mm), and the last one
    texts = [t for row in s["/log/events"].values["TextLog:text"] for t in row]
    errors = [t for t in texts if "error on" in t]  # the ErrorEvents the bus emitted for the invalid ones
    assert len(errors) >= 4, texts
    assert any("finished: rms 1.5 mm" in t for t in texts)


def test_serve_publishes_the_web_viewer_over_http(robot_id: str) -> None:
    web, grpc = free_port(), free_port()
    proc = start_view(
        robot_id, "--serve", "--web-port", str(web), "--grpc-port", str(grpc), "--duration", "60"
    )
    try:
        body = ""
        deadline = time.monotonic() + 40
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                r = httpx.get(f"http://127.0.0.1:{web}/", timeout=2.0)
                if r.status_code == 200:
                    body = r.text
                    break
            except httpx.TransportError:
                time.sleep(0.3)
        assert "rerun" in body.lower(), "no web viewer page"
        with Bus("cli", robot_id) as bus:  # the bridge behind it is on the bus
            assert bus.wait_alive("viewer", timeout=20.0)
    finally:
        text = stop(proc)
    assert f"web viewer: http://127.0.0.1:{web}/?url=rerun+http://127.0.0.1:{grpc}/proxy" in text, text


def test_spawn_without_a_display_is_a_clear_error(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], robot_id: str
) -> None:
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["--robot-id", robot_id, "view", "--spawn", "--duration", "1"]) == 1
    assert "--spawn needs a display" in capsys.readouterr().err


def test_view_a_recording_saves_an_rrd_beside_it(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    keys = Keys("arm0")
    mcap = tmp_path / "episode.mcap"
    t0 = 1_700_000_000.0
    with EpisodeWriter(mcap, episode={"episode_id": "e1", "kind": "execution"}) as w:
        w.write_message(keys.perception_scene, make_scene(), log_time=t0)
        w.write_message(keys.event("PlanComputed"), make_plan(120), log_time=t0 + 0.1)
        for i, state in enumerate(make_states(200)):
            w.write_message(keys.robot_state, state, log_time=t0 + 0.2 + i * 0.01)
    assert main(["view", str(mcap)]) == 0
    printed = capsys.readouterr().out
    assert "202 messages, " in printed and " 0 failed" in printed, printed
    rrd = mcap.with_suffix(".rrd")
    s = summarize_rrd(rrd)
    assert [len(x) for x in s["/world/plan/path"].values["LineStrips3D:strips"][0]] == [120]
    assert s["/world/plan/covariance"].instances["Ellipsoids3D:centers"] == [30]
    assert "/world/objects/master_chef_can" in s
    # no ExecutionFinished in this episode: the end of the file draws the path's final shape, 0.3 m in
    # 200 states 1.5 mm apart -> every 2nd state, and the last one
    final = np.asarray(s["/world/robot/path"].values["LineStrips3D:strips"][-1][0])
    assert len(final) == 101 and final[-1][0] == pytest.approx(0.6, abs=1e-6)
    assert main(["view", "--summary", str(rrd)]) == 0
    assert "/world/plan/covariance" in capsys.readouterr().out


def test_view_a_folder_of_demonstrations(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    keys = Keys("arm0")
    for i in range(3):
        with EpisodeWriter(tmp_path / f"demo{i}.mcap") as w:
            w.write_message(keys.event("DemonstrationRecorded"), make_demo("insert_ring", 50 + i, f"d{i}"))
    out = tmp_path / "all.rrd"
    assert main(["view", str(tmp_path), "--save", str(out)]) == 0
    assert capsys.readouterr().out.count("1 messages, 1 drawn, 0 failed") == 3
    s = summarize_rrd(out)
    assert [
        len(s[f"/world/demos/insert_ring/d{i}"].values["LineStrips3D:strips"][0][0]) for i in range(3)
    ] == [50, 51, 52]
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["view", str(empty)]) == 1
    assert "no .mcap files" in capsys.readouterr().err


def test_view_rejects_a_file_that_is_not_a_recording(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("hello")
    assert main(["view", str(bogus)]) == 1
    assert "not an MCAP file" in capsys.readouterr().err
    assert main(["view", str(tmp_path / "missing.mcap")]) == 1
    assert "no such recording" in capsys.readouterr().err


def test_health_reports_liveliness(robot_id: str, capsys: pytest.CaptureFixture[str]) -> None:
    with Bus("robot", robot_id):
        assert main(["--robot-id", robot_id, "health", "robot", "--timeout", "5"]) == 0
        t0 = time.monotonic()
        assert main(["--robot-id", robot_id, "health", "skills", "--timeout", "1.5"]) == 1
        assert time.monotonic() - t0 < 6.0
    err = capsys.readouterr().err
    assert f"no liveliness token sw/{robot_id}/alive/skills" in err
