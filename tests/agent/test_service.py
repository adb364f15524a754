"""The agent service and ``skillweave say`` over a real Zenoh bus between real processes.

The test process plays perception, the skill engine and the robot with in-test STAND-IN
queryables (recording what they were asked); the agent runs as ``skillweave agent`` in a child
process on a private bus port, and ``skillweave say`` (without ``--scene``: a thin client of that
service) in others.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest

from shared.bus import ENV_PORT, Bus, free_port
from shared.messages import (
    PredictRequest,
    SayReply,
    SayRequest,
)

from .agent_proc import agent_service
from .conftest import SKILLS_DIR
from .standin_bus import StandInServices

ROOT = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.slow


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


@pytest.fixture()
def say_env(bus_env):  # type: ignore[no-untyped-def]
    """The stand-ins and a running agent service: what ``skillweave say`` talks to."""
    bus, services, env, robot_id = bus_env
    with agent_service(bus, env, robot_id):
        yield bus_env


def say(env: dict[str, str], robot_id: str, *args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "shared.cli", "--robot-id", robot_id, "say", *args]
    return subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)


def test_agent_service_answers_say_and_drives_the_other_services(bus_env):
    bus, services, env, robot_id = bus_env
    with agent_service(bus, env, robot_id) as agent:  # up and its ``say`` routed
        reply = bus.get(
            bus.keys.agent_say,
            SayRequest(text="pour the crackers into the coffee can"),
            SayReply,
            timeout=90,
        )
        assert [(c.name, c.arguments) for c in reply.tool_calls] == [
            ("SkillGraspAndPour", {"object_to_grasp": "cracker_box", "target_container": "master_chef_can"})
        ]
        # the service answers once the robot reported the motion finished, not when it accepted it
        done = reply.executed[0]
        assert reply.ok and done["status"] == "executed" and done["rms_error_mm"] == 1.5, reply
        assert reply.messages[-1].startswith("Done: SkillGraspAndPour")
        assert services.log == [
            ("capture", False),
            ("predict", ("SkillGraspAndPour", ["cracker_box", "master_chef_can"])),
            ("execute", ("SkillGraspAndPour", 50, "agent")),
        ]
        services.log.clear()
        # asked not to wait: "accepted, still running", never "Done"; the id lets the caller follow it
        services.finish_after = 3.0
        t0 = time.monotonic()
        early = bus.get(bus.keys.agent_say, SayRequest(text="put the box on the spam", wait=False), SayReply)
        assert time.monotonic() - t0 < 3.0  # answered before the motion's end
        assert early.ok and early.executed[0]["status"] == "accepted, still running"
        assert early.executed[0]["execution_id"] and "still moving" in early.messages[-1]
        assert not any(m.startswith("Done") for m in early.messages)
        time.sleep(3.0)  # let that motion end
        # aborted: ok=false, the reason in words, no "Done"
        services.outcome, services.finish_after = "abort", 0.3
        aborted = bus.get(
            bus.keys.agent_say, SayRequest(text="put the box on the spam"), SayReply, raise_on_error=False
        )
        assert not aborted.ok and aborted.executed[0]["status"] == "failed"
        assert "stopped SkillGraspAndPlace before the end: tracking error 41 mm" in (aborted.error or "")
        assert aborted.executed[0]["outcome"] == "aborted" and aborted.executed[0]["execution_id"]
        assert not any(m.startswith("Done") for m in aborted.messages)
        # refused by the robot: ok=false with its reason
        services.outcome = "reject"
        rejected = bus.get(
            bus.keys.agent_say, SayRequest(text="put the box on the spam"), SayReply, raise_on_error=False
        )
        assert not rejected.ok and "refused SkillGraspAndPlace: workspace" in (rejected.error or "")
        assert services.retimed[-1] is False  # a workspace refusal is not tried again slowed down
        # refused only for being too fast: the same path once more, slowed down by the robot
        services.outcome = "too_fast"
        n = len(services.retimed)
        fast = bus.get(bus.keys.agent_say, SayRequest(text="put the box on the spam"), SayReply)
        assert fast.ok and fast.executed[0]["status"] == "executed", fast
        assert services.retimed[n:] == [False, True]
        assert "acceleration" in fast.executed[0]["slowed_down"]
        # while a say waits for a long motion, a "stop" of the same session is answered at once
        services.outcome, services.finish_after = "finish", 8.0
        services.log.clear()
        long_reply: list[SayReply] = []
        waiter = threading.Thread(
            target=lambda: long_reply.append(
                bus.get(bus.keys.agent_say, SayRequest(text="put the box on the spam"), SayReply)
            )
        )
        waiter.start()
        deadline = time.time() + 30
        while "execute" not in services.verbs() and time.time() < deadline:
            time.sleep(0.05)
        t0 = time.monotonic()
        stopped = bus.get(bus.keys.agent_say, SayRequest(text="stop"), SayReply, timeout=30)
        stop_s = time.monotonic() - t0
        assert stopped.ok and [c.name for c in stopped.tool_calls] == ["StopRobot"]
        assert "stop" in services.verbs() and stop_s < 6.0 and not long_reply, stop_s
        waiter.join(timeout=40)
        assert long_reply and long_reply[0].ok and long_reply[0].executed[0]["status"] == "executed"
        services.finish_after = 0.3
        services.log.clear()
        dry = bus.get(
            bus.keys.agent_say, SayRequest(text="put the box on the spam", dry_run=True), SayReply, timeout=30
        )
        assert dry.ok and "dry run" in dry.executed[0]["status"]
        assert services.verbs() == ["capture", "predict"]  # never executed
        services.log.clear()
        talk = bus.get(bus.keys.agent_say, SayRequest(text="hello!"), SayReply, timeout=30)
        assert [c.name for c in talk.tool_calls] == ["TellUserAMessage"] and services.verbs() == ["capture"]
        # a request that breaks the message rules gets an error reply; the service keeps serving
        from shared.bus import RemoteError

        with pytest.raises(RemoteError):
            bus.get(bus.keys.agent_say, PredictRequest(skill="x", objects=[]), SayReply, timeout=10)
        again = bus.get(bus.keys.agent_say, SayRequest(text="thanks"), SayReply, timeout=30)
        assert again.ok
        deadline = time.time() + 5
        while len(services.events) < 2 and time.time() < deadline:
            time.sleep(0.1)
        assert any(e.call.name == "SkillGraspAndPour" and e.valid for e in services.events)
    assert agent.returncode == 0, agent.output[-2000:]  # SIGTERM stops it cleanly


def test_say_without_scene_asks_perception_and_dry_run_stops_before_motion(say_env):
    bus, services, env, robot_id = say_env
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
    monkeypatch.setenv(ENV_PORT, port)
    robot_id = "t" + uuid.uuid4().hex[:8]
    env = {**os.environ, ENV_PORT: port, "PYTHONPATH": str(ROOT), "HF_HUB_OFFLINE": "1"}
    with Bus("standin", robot_id) as bus, agent_service(bus, env, robot_id):  # no perception
        r = say(env, robot_id, "put the box on the can", "--skills", str(SKILLS_DIR), "--json")
    assert r.returncode == 1
    assert "cannot see the table" in r.stdout and "perception/capture" in r.stdout


def test_say_waits_for_the_execution_and_reports_an_abort(say_env):
    bus, services, env, robot_id = say_env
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
    services.outcome = "abort"
    bad = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1
    out = json.loads(bad.stdout.strip().splitlines()[-1])
    assert out["executed"][0]["status"] == "failed" and "tracking error 41 mm" in out["messages"][-1]


def test_start_never_releases_an_emergency_stop(say_env):
    bus, services, env, robot_id = say_env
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


def test_say_is_one_conversation_with_the_running_agent_service(say_env):
    """Two ``skillweave say`` processes talk in the agent service's one conversation: the second
    answers the first one's question; the agent service (not the command line) predicts and
    sends the trajectory to the robot, once."""
    bus, services, env, robot_id = say_env
    first = say(env, robot_id, "put the box on the can", "--json")
    assert first.returncode == 0, first.stderr[-2000:]
    asked = json.loads(first.stdout.strip().splitlines()[-1])
    assert asked["outcome"] == "clarification" and [c["name"] for c in asked["tool_calls"]] == [
        "TellUserAMessage"
    ]
    assert "potted_meat_can" in asked["messages"][0] and "predict" not in services.verbs()
    # another conversation knows nothing of that question
    other = say(env, robot_id, "the spam one", "--session", "elsewhere", "--json")
    assert not any(
        c["name"] == "SkillGraspAndPlace"
        for c in json.loads(other.stdout.strip().splitlines()[-1])["tool_calls"]
    ), other.stdout
    services.log.clear()
    answer = say(env, robot_id, "the spam one", "--json")
    assert answer.returncode == 0, answer.stderr[-2000:]
    out = json.loads(answer.stdout.strip().splitlines()[-1])
    assert out["tool_calls"] == [
        {
            "name": "SkillGraspAndPlace",
            "arguments": {"object_to_grasp": "cracker_box", "object_to_place": "potted_meat_can"},
        }
    ]
    assert out["outcome"] == "motion" and out["executed"][0]["status"] == "executed"
    # the prediction was asked with the objects by role; the agent service was the commander
    assert services.log == [
        ("capture", False),
        ("predict", ("SkillGraspAndPlace", ["cracker_box", "potted_meat_can"])),
        ("execute", ("SkillGraspAndPlace", 50, "agent")),
    ]
    assert [(o.role, o.object_class) for o in services.predicted[-1].objects] == [
        ("object_to_grasp", "cracker_box"),
        ("object_to_place", "potted_meat_can"),
    ]


def test_say_without_a_running_agent_service_is_a_clear_error(bus_env):
    bus, services, env, robot_id = bus_env
    r = say(env, robot_id, "put the box on the can")
    assert r.returncode == 1 and services.log == []
    assert "no agent service answers" in r.stderr and "skillweave up" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr
