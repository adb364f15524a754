"""The agent service and ``skillweave say`` over a real Zenoh bus between real processes.

The test process plays perception, the skill engine and the robot with in-test STAND-IN
queryables (recording what they were asked); the agent runs as ``skillweave agent`` /
``skillweave say`` in child processes on a private bus port.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared.bus import ENV_PORT, Bus, NoResponder, free_port
from shared.messages import (
    CaptureRequest,
    ExecuteReply,
    ExecuteRequest,
    ExecutionAborted,
    ExecutionFinished,
    ModeRequest,
    PredictReply,
    PredictRequest,
    Reply,
    RobotState,
    SayReply,
    SayRequest,
    Scene,
    SceneReply,
    ToolCallMade,
    Trajectory,
)

from .conftest import SKILLS_DIR, make_scene

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


class StandInServices:
    def __init__(self, bus: Bus) -> None:
        self.log: list[tuple[str, Any]] = []
        self.events: list[ToolCallMade] = []
        self.bus = bus
        self.abort_next = False
        k = bus.keys
        bus.queryable(k.perception_capture, CaptureRequest, self.capture)
        bus.queryable(k.skills_predict, PredictRequest, self.predict)
        bus.queryable(k.robot_execute, ExecuteRequest, self.execute)
        bus.queryable(k.robot_mode, ModeRequest, self.set_mode)
        self.mode = "hold"
        self._stop = threading.Event()
        threading.Thread(target=self._publish_state, daemon=True).start()
        bus.subscribe(k.event("ToolCallMade"), ToolCallMade, self.events.append)

    def capture(self, req: CaptureRequest) -> SceneReply:
        self.log.append(("capture", req.include_image))
        return SceneReply(
            scene=Scene(
                stamp=time.time(), objects=make_scene("cracker_box", "master_chef_can", "potted_meat_can")
            )
        )

    def predict(self, req: PredictRequest) -> PredictReply:
        self.log.append(("predict", (req.skill, [f.name for f in req.frames])))
        n = 50
        t = np.linspace(0, 5, n)
        pose = np.tile([0.5, 0.0, 0.3, 0, 0, 0, 1.0], (n, 1))
        return PredictReply(trajectory=Trajectory(t=t, pose=pose, gripper=np.ones(n)))

    def execute(self, req: ExecuteRequest) -> ExecuteReply:
        self.log.append(("execute", (req.skill, len(req.trajectory.t), req.commander)))
        # like the robot: accept now, report the outcome as an event when the motion is done
        finished: ExecutionFinished | ExecutionAborted = ExecutionFinished(
            execution_id=req.execution_id, rms_error_mm=1.5, max_error_mm=4.0, duration=5.0
        )
        if self.abort_next:
            finished = ExecutionAborted(execution_id=req.execution_id, reason="tracking error 41 mm > 30 mm")
        threading.Timer(0.3, self.bus.emit, args=(finished,)).start()
        return ExecuteReply(execution_id=req.execution_id)

    def set_mode(self, req: ModeRequest) -> Reply:
        self.log.append(("mode", req.mode))
        return Reply()

    def _publish_state(self) -> None:
        while not self._stop.wait(0.05):  # the robot's state stream, 20 Hz here
            try:
                self.bus.publish(
                    self.bus.keys.robot_state,
                    RobotState(
                        t_sim=time.time(),
                        q=np.zeros(7),
                        dq=np.zeros(7),
                        tau=np.zeros(7),
                        ee_pose=np.array([0.5, 0, 0.4, 0, 0, 0, 1.0]),
                        gripper=1.0,
                        mode=self.mode,
                    ),
                )
            except Exception:  # noqa: BLE001 - the bus closes at teardown
                return

    def verbs(self) -> list[str]:
        return [v for v, _ in self.log]


@pytest.fixture()
def bus_env(monkeypatch: pytest.MonkeyPatch) -> Iterator[tuple[Bus, StandInServices, dict[str, str], str]]:
    port = str(free_port())
    robot_id = "t" + uuid.uuid4().hex[:8]
    monkeypatch.setenv(ENV_PORT, port)
    env = {**os.environ, ENV_PORT: port, "PYTHONPATH": str(ROOT), "HF_HUB_OFFLINE": "1"}
    with Bus("standin", robot_id) as bus:
        services = StandInServices(bus)
        yield bus, services, env, robot_id
        services._stop.set()


def test_agent_service_answers_say_and_drives_the_other_services(bus_env):
    bus, services, env, robot_id = bus_env
    proc = subprocess.Popen(
        [sys.executable, "-m", "shared.cli", "--robot-id", robot_id, "agent", "--skills", str(SKILLS_DIR)],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        assert bus.wait_alive("agent", timeout=60), "agent service did not come up"
        reply = None
        deadline = time.time() + 20
        while reply is None:  # the token is up a moment before the queryable is routed
            try:
                reply = bus.get(
                    bus.keys.agent_say,
                    SayRequest(text="pour the crackers into the coffee can"),
                    SayReply,
                    timeout=90,
                )
            except NoResponder:
                if time.time() > deadline:
                    raise
                time.sleep(0.2)
        assert [(c.name, c.arguments) for c in reply.tool_calls] == [
            ("SkillGraspAndPour", {"object_to_grasp": "cracker_box", "target_container": "master_chef_can"})
        ]
        # the service answers once the robot accepted; the execution id lets the caller follow it
        assert reply.executed[0]["status"] == "accepted by the robot" and reply.executed[0]["execution_id"]
        assert services.log == [
            ("capture", False),
            ("predict", ("SkillGraspAndPour", ["cracker_box", "master_chef_can"])),
            ("execute", ("SkillGraspAndPour", 50, "agent")),
        ]
        services.log.clear()
        dry = bus.get(
            bus.keys.agent_say, SayRequest(text="put the box on the spam", dry_run=True), SayReply, timeout=30
        )
        assert dry.ok and "dry run" in dry.executed[0]["status"]
        assert services.verbs() == ["capture", "predict"]  # never executed
        services.log.clear()
        services.log.clear()
        talk = bus.get(bus.keys.agent_say, SayRequest(text="hello!"), SayReply, timeout=30)
        assert [c.name for c in talk.tool_calls] == ["TellUserAMessage"] and services.verbs() == ["capture"]
        # a request that breaks the message rules gets an error reply; the service keeps serving
        from shared.bus import RemoteError

        with pytest.raises(RemoteError):
            bus.get(bus.keys.agent_say, PredictRequest(skill="x", frames=[]), SayReply, timeout=10)
        again = bus.get(bus.keys.agent_say, SayRequest(text="thanks"), SayReply, timeout=30)
        assert again.ok
        deadline = time.time() + 5
        while len(services.events) < 2 and time.time() < deadline:
            time.sleep(0.1)
        assert any(e.call.name == "SkillGraspAndPour" and e.valid for e in services.events)
    finally:
        proc.send_signal(signal.SIGTERM)
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    assert proc.returncode == 0, out[-2000:]


def test_say_without_scene_asks_perception_and_dry_run_stops_before_motion(bus_env):
    bus, services, env, robot_id = bus_env
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            robot_id,
            "say",
            "put the crackers on the small can",
            "--skills",
            str(SKILLS_DIR),
            "--dry-run",
            "--json",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    assert services.verbs() == ["capture", "predict"]
    assert services.log[1] == ("predict", ("SkillGraspAndPlace", ["cracker_box", "potted_meat_can"]))


def test_say_reports_a_missing_perception_service(monkeypatch):
    port = str(free_port())
    env = {**os.environ, ENV_PORT: port, "PYTHONPATH": str(ROOT), "HF_HUB_OFFLINE": "1"}
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            "t" + uuid.uuid4().hex[:8],
            "say",
            "put the box on the can",
            "--skills",
            str(SKILLS_DIR),
            "--json",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 1
    assert "cannot see the table" in r.stdout and "perception/capture" in r.stdout


def test_say_waits_for_the_execution_and_reports_an_abort(bus_env):
    bus, services, env, robot_id = bus_env
    cmd = [
        sys.executable,
        "-m",
        "shared.cli",
        "--robot-id",
        robot_id,
        "say",
        "put the crackers on the spam",
        "--skills",
        str(SKILLS_DIR),
        "--json",
    ]
    ok = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr[-2000:]
    done = json.loads(ok.stdout.strip().splitlines()[-1])["executed"][0]
    assert done["status"] == "executed" and done["rms_error_mm"] == 1.5  # it waited for ExecutionFinished
    services.abort_next = True
    bad = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1
    out = json.loads(bad.stdout.strip().splitlines()[-1])
    assert out["executed"][0]["status"] == "failed" and "tracking error 41 mm" in out["messages"][-1]


def test_start_never_releases_an_emergency_stop(bus_env):
    bus, services, env, robot_id = bus_env
    cmd = [
        sys.executable,
        "-m",
        "shared.cli",
        "--robot-id",
        robot_id,
        "say",
        "start the robot",
        "--skills",
        str(SKILLS_DIR),
        "--json",
    ]
    services.mode = "estop"
    refused = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert refused.returncode == 1
    out = json.loads(refused.stdout.strip().splitlines()[-1])
    assert [c["name"] for c in out["tool_calls"]] == ["StartRobot"]
    assert "emergency stop is engaged" in out["messages"][-1]
    assert "mode" not in services.verbs()  # the e-stop was not touched
    services.mode = "idle"
    started = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert started.returncode == 0, started.stdout[-1500:]
    assert ("mode", "hold") in services.log
