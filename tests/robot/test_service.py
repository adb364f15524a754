"""The robot service between real processes over Zenoh: state rate, verbs, e-stop, lost commander, teach."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from services.skills.recordings import event_frames
from shared.bus import ENV_PORT, Bus, RemoteError, free_port
from shared.eventlog import read_messages
from shared.messages import (
    DemonstrationRecorded,
    EStopTriggered,
    ExecuteReply,
    ExecuteRequest,
    ExecutionAborted,
    ExecutionStarted,
    GripperRequest,
    ModeRequest,
    RobotState,
    StopRequest,
    Trajectory,
)
from shared.objects import task_frame

ROOT = Path(__file__).resolve().parents[2]

COMMANDER = """
import sys, time, numpy as np
from shared.bus import Bus
from shared.messages import ExecuteRequest, ExecuteReply, Trajectory
from services.robot.trajectory import straight_line
from services.sim.world import top_down_quat
robot_id, exec_id = sys.argv[1], sys.argv[2]
tr = straight_line(np.r_[0.5, 0.0, 0.45, top_down_quat()], np.r_[0.5, 0.3, 0.45, top_down_quat()], 0.05)
with Bus("commander_x", robot_id) as bus:
    bus.wait_alive("robot", 20)
    req = ExecuteRequest(trajectory=Trajectory(t=tr.t, pose=tr.poses, gripper=tr.gripper),
                         execution_id=exec_id, commander="commander_x")
    bus.get(bus.keys.robot_execute, req, ExecuteReply, timeout=10)
    print("executing", flush=True)
    time.sleep(60)
"""


def _env(port: int) -> dict[str, str]:
    env = dict(os.environ)
    env[ENV_PORT] = str(port)
    env["PYTHONPATH"] = str(ROOT)
    return env


def _cli(robot_id: str, port: int, *args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "shared.cli", "--robot-id", robot_id, *args],
        cwd=ROOT,
        env=_env(port),
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def robot_process() -> Iterator[tuple[str, int]]:
    port = free_port()
    robot_id = f"rt{uuid.uuid4().hex[:6]}"
    previous_port = os.environ.get(ENV_PORT)
    os.environ[ENV_PORT] = str(port)  # this module's sessions find the robot on its own port
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            robot_id,
            "robot",
            "--speed",
            "1",
            "--no-perception",
        ],
        cwd=ROOT,
        env=_env(port),
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        with Bus("probe", robot_id) as bus:
            assert bus.wait_alive("robot", timeout=60), "robot service did not come up"
            _collect_states(bus, 1.5, at_least=50)  # past the start-up transient
        yield robot_id, port
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=15)
        except subprocess.TimeoutExpired:
            proc.kill()
        if previous_port is None:
            os.environ.pop(ENV_PORT, None)
        else:
            os.environ[ENV_PORT] = previous_port


def _collect_states(bus: Bus, seconds: float, at_least: int = 5) -> list[RobotState]:
    """States received over ``seconds`` (waiting up to 10 s more for ``at_least`` of them)."""
    got: list[RobotState] = []
    sub = bus.subscribe(bus.keys.robot_state, RobotState, got.append)
    time.sleep(seconds)
    deadline = time.monotonic() + 10.0
    while len(got) < at_least and time.monotonic() < deadline:
        time.sleep(0.05)
    sub.close()
    return got


def test_state_is_published_at_100hz_or_more(robot_process: tuple[str, int]) -> None:
    robot_id, _ = robot_process
    with Bus("test_rate", robot_id) as bus:
        _collect_states(bus, 0.5)  # warm up the subscription
        t_wall = time.monotonic()
        states = _collect_states(bus, 3.0)
        t_wall = time.monotonic() - t_wall
    t = np.array([s.t_sim for s in states])
    sim_span = t[-1] - t[0]
    # one state every 10 ms of simulated time, none lost (100 Hz in robot time)
    assert np.allclose(np.diff(t), 0.01, atol=0.0021)
    assert len(states) >= sim_span / 0.01
    # and in wall time as fast as the simulation runs (real time when the machine keeps up)
    rate = len(states) / t_wall
    print(f"state rate {rate:.0f} Hz wall, simulation at {sim_span / t_wall:.2f}x real time")
    assert rate >= 100 * 0.95 * min(1.0, sim_span / t_wall)
    assert sim_span / t_wall > 0.5, "the simulation fell far behind real time"
    assert states[-1].mode == "hold" and states[-1].q.shape == (7,)


def test_unsafe_and_malformed_requests_are_refused_with_reasons(robot_process: tuple[str, int]) -> None:
    robot_id, _ = robot_process
    with Bus("test_reject", robot_id) as bus:
        t = np.linspace(0, 2, 50)
        poses = np.tile([0.5, 0.0, 0.45, 0.7071068, 0.7071068, 0.0, 0.0], (50, 1))
        poses[:, 0] = np.linspace(0.5, 1.3, 50)  # out of the workspace
        before = _collect_states(bus, 0.3)[-1]
        with pytest.raises(RemoteError, match="workspace") as info:
            bus.get(
                bus.keys.robot_execute,
                ExecuteRequest(
                    trajectory=Trajectory(t=t, pose=poses, gripper=np.ones(50)), commander=bus.service
                ),
                ExecuteReply,
            )
        assert info.value.reply is not None and "workspace" in info.value.reply.reasons[0]
        after = _collect_states(bus, 0.5)[-1]
        assert np.linalg.norm(after.ee_pose[:3] - before.ee_pose[:3]) < 0.001  # nothing moved
        # raw garbage to a verb: an error reply, and the robot keeps publishing
        replies = list(bus.session.get(bus.keys.robot_execute, payload=b"\x93garbage", timeout=5.0))
        assert replies and replies[0].ok is not None
        assert b"invalid request" in replies[0].ok.payload.to_bytes()
        assert len(_collect_states(bus, 0.3)) > 10


def test_lost_commander_makes_the_robot_hold(robot_process: tuple[str, int]) -> None:
    robot_id, port = robot_process
    exec_id = uuid.uuid4().hex[:10]
    aborted: list[ExecutionAborted] = []
    started = threading.Event()
    with Bus("test_watch", robot_id) as bus:
        bus.subscribe(bus.keys.event("ExecutionAborted"), ExecutionAborted, aborted.append)
        bus.subscribe(
            bus.keys.event("ExecutionStarted"),
            ExecutionStarted,
            lambda e: started.set() if e.execution_id == exec_id else None,
        )
        time.sleep(0.3)
        cmd = subprocess.Popen(
            [sys.executable, "-c", COMMANDER, robot_id, exec_id],
            cwd=ROOT,
            env=_env(port),
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        try:
            assert started.wait(40), "execution did not start"
            moving = _collect_states(bus, 1.0)
            assert moving[-1].mode == "execute" and moving[-1].execution_id == exec_id
            cmd.kill()  # the commanding process dies without saying goodbye
            cmd.wait(5)
            t_kill = time.monotonic()
            while not any(a.execution_id == exec_id for a in aborted) and time.monotonic() - t_kill < 15:
                time.sleep(0.05)
        finally:
            if cmd.poll() is None:
                cmd.kill()
        hit = [a for a in aborted if a.execution_id == exec_id]
        assert hit and hit[0].reason == "commander lost", aborted
        time.sleep(0.5)
        held = _collect_states(bus, 1.0)
        assert held[-1].mode == "hold"
        travel = np.linalg.norm(held[-1].ee_pose[:3] - held[0].ee_pose[:3])
        assert travel < 0.001, f"still moving {travel * 1000:.1f} mm/s after the commander died"


def test_estop_from_the_command_line_halts_and_blocks_until_released(robot_process: tuple[str, int]) -> None:
    robot_id, port = robot_process
    estops: list[EStopTriggered] = []
    with Bus("test_estop", robot_id) as bus:
        bus.subscribe(bus.keys.event("EStopTriggered"), EStopTriggered, estops.append)
        time.sleep(0.3)
        out = _cli(robot_id, port, "estop", "--reason", "test")
        assert out.returncode == 0, out.stderr
        states = _collect_states(bus, 0.5)
        assert states[-1].mode == "estop" and estops and estops[0].source == "cli"
        t = np.linspace(0, 3, 30)
        poses = np.tile(states[-1].ee_pose, (30, 1))
        with pytest.raises(RemoteError, match="estop"):
            bus.get(
                bus.keys.robot_execute,
                ExecuteRequest(
                    trajectory=Trajectory(t=t, pose=poses, gripper=np.ones(30)), commander=bus.service
                ),
                ExecuteReply,
            )
        bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"))
        assert _collect_states(bus, 0.3)[-1].mode == "hold"
        bus.get(bus.keys.robot_stop, StopRequest(source="test"))  # stop while holding: harmless


@pytest.mark.slow
def test_teach_cli_writes_one_mcap_episode_per_demonstration(tmp_path: Path) -> None:
    port = free_port()
    robot_id = f"tc{uuid.uuid4().hex[:6]}"
    out = _cli(
        robot_id,
        port,
        "robot",
        "teach",
        "grasp_and_place",
        "--demos",
        "2",
        "--seed",
        "5",
        "--dir",
        str(tmp_path),
        timeout=240,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    files = sorted(tmp_path.glob("*_demonstration_*.mcap"))
    assert len(files) == 2, out.stdout
    for f in files:
        demos = [m.message for m in read_messages(f) if m.type == "DemonstrationRecorded"]
        states = [m for m in read_messages(f) if m.type == "RobotState"]
        assert len(demos) == 1
        d = demos[0]
        assert isinstance(d, DemonstrationRecorded) and d.scene is not None
        # the robot records the scene at the start, not frames: the skill engine derives them
        names, frames = event_frames(d)
        assert d.frames == [] and d.task == "grasp_and_place"
        assert names == ["cracker_box", "master_chef_can"]
        assert d.scene_source == "ground_truth" and d.pose.shape == (len(d.t), 7) and len(d.t) > 500
        # the frames it trains in are task frames: the box's sits on its top, where the hand grasped
        box_frame = frames[0]
        box_obj = next(o for o in d.scene.objects if o.name == "cracker_box").pose
        assert np.allclose(box_frame, task_frame("cracker_box", box_obj))
        assert abs(box_frame[2] - 0.2134) < 0.003
        closed = int(np.argmax(d.gripper < 0.5))
        assert np.linalg.norm(d.pose[closed, :2] - box_frame[:2]) < 0.01
        assert np.allclose(np.diff(d.t), 0.01, atol=1e-6)
        assert len(states) >= 0.9 * len(d.t)  # the 100 Hz state stream is in the episode too


def test_hand_guided_demonstration_verbs_record_an_episode(robot_process: tuple[str, int]) -> None:
    robot_id, port = robot_process
    from shared.messages import EpisodeStarted, EpisodeStopped, TeachRequest

    started: list[EpisodeStarted] = []
    recorded: list[DemonstrationRecorded] = []
    stopped: list[EpisodeStopped] = []
    with Bus("test_demo", robot_id) as bus:
        bus.subscribe(bus.keys.event("EpisodeStarted"), EpisodeStarted, started.append)
        bus.subscribe(bus.keys.event("DemonstrationRecorded"), DemonstrationRecorded, recorded.append)
        bus.subscribe(bus.keys.event("EpisodeStopped"), EpisodeStopped, stopped.append)
        time.sleep(0.3)
        out = _cli(robot_id, port, "robot", "demo", "start", "grasp_and_place")
        assert out.returncode == 0, out.stderr
        assert _collect_states(bus, 0.3)[-1].mode == "teach"
        bus.get(bus.keys.robot_teach, TeachRequest(verb="pause"))
        time.sleep(0.5)
        bus.get(bus.keys.robot_teach, TeachRequest(verb="resume"))
        bus.get(bus.keys.robot_teach, TeachRequest(verb="gripper_close"))
        time.sleep(0.5)
        with pytest.raises(RemoteError, match="already recording"):
            bus.get(bus.keys.robot_teach, TeachRequest(verb="start", task="grasp_and_place"))
        out = _cli(robot_id, port, "robot", "demo", "stop")
        assert out.returncode == 0, out.stderr
        deadline = time.monotonic() + 5
        while not stopped and time.monotonic() < deadline:
            time.sleep(0.05)
        assert _collect_states(bus, 0.3)[-1].mode == "hold"
        bus.get(bus.keys.robot_gripper, GripperRequest(action="open"))
    assert started and started[0].kind == "demonstration" and started[0].scene_source == "ground_truth"
    assert recorded and recorded[0].episode_id == started[0].episode_id
    d = recorded[0]
    # ≥ 1 s recorded at 100 Hz, the pause leaving no gap; the arm floated, it did not fall
    assert len(d.t) >= 50 and np.allclose(np.diff(d.t), 0.01, atol=1e-6)
    assert np.linalg.norm(d.pose[-1, :3] - d.pose[0, :3]) < 0.005
    assert d.gripper[0] == 1.0 and d.gripper[-1] == 0.0
    assert stopped[0].outcome == "completed"
    with pytest.raises(RemoteError, match="no demonstration"):
        with Bus("test_demo2", robot_id) as bus:
            bus.wait_alive("robot", 5)
            bus.get(bus.keys.robot_teach, TeachRequest(verb="stop"))


def test_streamed_targets_are_tracked_and_the_robot_holds_when_they_stop(
    robot_process: tuple[str, int],
) -> None:
    robot_id, _ = robot_process
    from shared.messages import TargetPose

    with Bus("test_stream", robot_id) as bus:
        start = _collect_states(bus, 0.3)[-1]
        got: list[RobotState] = []
        bus.subscribe(bus.keys.robot_state, RobotState, got.append)
        for k in range(60):  # 50 Hz for 1.2 s, 5 cm/s along y
            target = start.ee_pose.copy()
            target[1] += 0.001 * k
            bus.publish(bus.keys.robot_target, TargetPose(pose=target, commander="test_stream"))
            time.sleep(0.02)
        streaming = [s for s in got if s.mode == "execute"]
        time.sleep(1.0)  # the stream stops: after 0.2 s the robot holds where it is
        after = _collect_states(bus, 0.5)
    assert len(streaming) > 50, "the robot did not follow the stream"
    moved = streaming[-1].ee_pose[1] - start.ee_pose[1]
    assert 0.03 < moved < 0.07, f"followed {moved * 1000:.0f} mm of the 59 mm streamed"
    assert after[-1].mode == "hold"
    assert np.linalg.norm(after[-1].ee_pose[:3] - after[0].ee_pose[:3]) < 0.001


def test_execute_a_trajectory_file_from_the_command_line(
    robot_process: tuple[str, int], tmp_path: Path
) -> None:
    robot_id, port = robot_process
    with Bus("test_file", robot_id) as bus:
        start = _collect_states(bus, 0.3)[-1].ee_pose
    t = np.linspace(0.0, 2.0, 41)
    pose = np.tile(start, (41, 1))
    pose[:, 2] -= 0.05 * (1 - np.cos(np.pi * t / 2.0)) / 2  # 5 cm down, smoothly
    good = tmp_path / "down.npz"
    np.savez(good, t=t, pose=pose, gripper=np.ones(41))
    out = _cli(robot_id, port, "robot", "execute", str(good), "--wait", timeout=90)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "finished: RMS" in out.stdout
    bad = tmp_path / "bad.json"
    bad.write_text('{"pose": [[0, 0, 0, 0, 0, 0, 1]]}')
    out = _cli(robot_id, port, "robot", "execute", str(bad))
    assert out.returncode == 2 and "lacks ['t']" in out.stderr
    fast = tmp_path / "fast.npz"
    pose_fast = pose.copy()
    pose_fast[:, 1] += np.linspace(0.0, 0.4, 41)  # 0.4 m in 2 s with a jump start: too fast
    np.savez(fast, t=t * 0.5, pose=pose_fast, gripper=np.ones(41))
    out = _cli(robot_id, port, "robot", "execute", str(fast))
    assert out.returncode == 1 and "speed" in out.stderr


def test_predicted_trajectories_are_timed_for_the_limits_and_judged_by_ground_truth(
    robot_process: tuple[str, int],
) -> None:
    """A trajectory too fast for the limits (0.79 m/s, limit 0.5) is refused as a bare trajectory
    but executed when it is a skill's prediction (slowed down to 0.3 m/s); 0.8 s of simulated time after it
    ends, the simulator's true object poses are published for that execution."""
    from shared.messages import ExecutionFinished, GroundTruthScene

    robot_id, _ = robot_process
    truths: list[GroundTruthScene] = []
    started: list[ExecutionStarted] = []
    finished: list[ExecutionFinished] = []
    with Bus("test_timing", robot_id) as bus:
        bus.subscribe(bus.keys.event("GroundTruthScene"), GroundTruthScene, truths.append)
        bus.subscribe(bus.keys.event("ExecutionStarted"), ExecutionStarted, started.append)
        bus.subscribe(bus.keys.event("ExecutionFinished"), ExecutionFinished, finished.append)
        time.sleep(0.3)
        start = _collect_states(bus, 0.3)[-1]
        t = np.linspace(0.0, 0.6, 41)
        pose = np.tile(start.ee_pose, (41, 1))
        pose[:, 1] += 0.3 * (1 - np.cos(np.pi * t / 0.6)) / 2  # 0.3 m in 0.6 s: 0.79 m/s peak
        traj = Trajectory(t=t, pose=pose, gripper=np.ones(41))
        with pytest.raises(RemoteError, match="speed"):
            bus.get(
                bus.keys.robot_execute, ExecuteRequest(trajectory=traj, commander=bus.service), ExecuteReply
            )
        reply = bus.get(
            bus.keys.robot_execute,
            ExecuteRequest(trajectory=traj, commander=bus.service, skill="SkillSlide", episode=False),
            ExecuteReply,
        )
        ex_id = reply.execution_id
        deadline = time.monotonic() + 40
        while not any(tr.execution_id == ex_id for tr in truths) and time.monotonic() < deadline:
            time.sleep(0.05)
        end = _collect_states(bus, 0.3)[-1]
    run = [s for s in started if s.execution_id == ex_id]
    done = [f for f in finished if f.execution_id == ex_id]
    truth = [tr for tr in truths if tr.execution_id == ex_id]
    assert run and run[0].duration > 1.2, "the prediction was not slowed down (0.6 s sent)"
    assert done and done[0].max_error_mm < 20.0
    assert np.linalg.norm(end.ee_pose[:2] - pose[-1, :2]) < 0.01  # arrived where it was sent
    assert truth and truth[0].reason == "execution finished" and truth[0].objects
    assert truth[0].t_sim >= end.t_sim - 5.0 and truth[0].t_sim > start.t_sim + run[0].duration


def test_sim_layout_lays_out_a_scene_and_publishes_its_ground_truth(robot_process: tuple[str, int]) -> None:
    from services.sim.layouts import PLACE_REACH_R
    from shared.messages import Empty, GroundTruthScene, SimLayoutRequest, SimSceneReply

    robot_id, _ = robot_process
    truths: list[GroundTruthScene] = []
    with Bus("test_layout", robot_id) as bus:
        bus.subscribe(bus.keys.event("GroundTruthScene"), GroundTruthScene, truths.append)
        _collect_states(bus, 0.3)  # the session sees the robot's traffic (as the other tests do)
        reply = bus.get(
            bus.keys.robot_sim_layout, SimLayoutRequest(layout="box_can", seed=11), SimSceneReply, timeout=30
        )
        laid = {o.name: np.asarray(o.pose) for o in reply.objects}
        deadline = time.monotonic() + 5
        while not any(tr.reason == "layout" for tr in truths) and time.monotonic() < deadline:
            time.sleep(0.05)
        snapshot = bus.get(bus.keys.robot_scene, Empty(), SimSceneReply)
        again = bus.get(
            bus.keys.robot_sim_layout, SimLayoutRequest(layout="box_can", seed=12), SimSceneReply, timeout=30
        )
    for name in ("cracker_box", "master_chef_can"):
        r = float(np.hypot(*laid[name][:2]))  # inside the measured reachable area (settled: ±5 mm)
        assert PLACE_REACH_R[0] - 0.005 <= r <= PLACE_REACH_R[1] + 0.005, (name, laid[name])
    truth = [tr for tr in truths if tr.reason == "layout"]
    assert truth, "no GroundTruthScene after the layout"
    published = {o.name: np.asarray(o.pose) for o in truth[0].objects}
    seen = {o.name: np.asarray(o.pose) for o in snapshot.objects}
    for name in ("cracker_box", "master_chef_can"):
        assert np.linalg.norm(published[name][:3] - laid[name][:3]) < 1e-6
        assert np.linalg.norm(seen[name][:3] - laid[name][:3]) < 0.005  # at rest where it was put
    moved = {o.name: np.asarray(o.pose) for o in again.objects}
    assert np.linalg.norm(moved["cracker_box"][:2] - laid["cracker_box"][:2]) > 0.01  # a new scene
