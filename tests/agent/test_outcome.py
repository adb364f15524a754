"""What ``BusPort.execute`` (under ``agent/say`` and ``skillweave say``) reports of a motion.

The robot answers ``robot/execute`` once it *accepted* a motion; the port must wait for how
the motion ended and say so: finished (ok), aborted, rejected, the robot gone mid-motion,
or no outcome within a deadline derived from the motion's duration (then it stops the
robot). Real Zenoh sessions in this process: the port's (``agent``), the stand-in
services', and a ``robot`` session that only holds the robot's liveliness token.
"""

from __future__ import annotations

import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from services.agent.executor import PortError
from services.agent.service import BusPort
from shared.bus import ENV_PORT, Bus, free_port

from .standin_bus import StandInServices


@dataclass
class Rig:
    port: BusPort
    services: StandInServices
    robot: Bus


@pytest.fixture()
def rig(monkeypatch: pytest.MonkeyPatch) -> Iterator[Rig]:
    monkeypatch.setenv(ENV_PORT, str(free_port()))
    robot_id = "t" + uuid.uuid4().hex[:8]
    with (
        Bus("standin", robot_id, status_period=None) as standin,
        Bus("robot", robot_id, status_period=None) as robot,
        Bus("agent", robot_id, status_period=None) as agent,
    ):
        services = StandInServices(standin, robot_bus=robot)
        assert agent.wait_alive("robot", timeout=10)
        yield Rig(BusPort(agent, wait_margin_s=1.5), services, robot)
        services._stop.set()


def run(rig: Rig, wait: bool = True) -> tuple[dict[str, object], float]:
    t0 = time.monotonic()
    out = rig.port.execute("SkillGraspAndPlace", {"trajectory": rig.services.trajectory()}, wait=wait)
    return out, time.monotonic() - t0


def failure(rig: Rig) -> tuple[PortError, float]:
    t0 = time.monotonic()
    with pytest.raises(PortError) as info:
        rig.port.execute("SkillGraspAndPlace", {"trajectory": rig.services.trajectory()})
    return info.value, time.monotonic() - t0


def test_finished_is_reported_only_after_the_robot_says_so(rig: Rig) -> None:
    rig.services.duration, rig.services.finish_after = 0.5, 1.0
    out, took = run(rig)
    assert out["status"] == "executed" and out["rms_error_mm"] == 1.5 and out["max_error_mm"] == 4.0
    assert took >= 0.9  # waited for ExecutionFinished (sent 1 s after acceptance)
    early, took = run(rig, wait=False)  # asked not to wait: accepted, still running
    assert early["status"] == "accepted, still running" and early["execution_id"] and took < 0.9


def test_aborted_and_rejected_fail_with_the_robots_reason(rig: Rig) -> None:
    rig.services.duration, rig.services.outcome = 0.5, "abort"
    err, _ = failure(rig)
    assert "stopped SkillGraspAndPlace before the end: tracking error 41 mm > 30 mm" in str(err)
    assert err.details["outcome"] == "aborted" and err.details["execution_id"]
    rig.services.outcome = "reject"
    err, took = failure(rig)
    assert (
        str(err)
        == "the robot refused SkillGraspAndPlace: workspace: pose 3 is 0.21 m outside the workspace box"
    )
    assert err.details["outcome"] == "rejected" and took < 5.0


def test_robot_dying_mid_motion_is_reported_within_seconds(rig: Rig) -> None:
    """The motion takes 20 s; the robot's token goes 0.5 s in: told well before 20 s + margin."""
    rig.services.duration, rig.services.outcome = 20.0, "die"
    err, took = failure(rig)
    assert "the robot went offline while doing SkillGraspAndPlace" in str(err)
    assert err.details["outcome"] == "robot gone"
    assert took < 8.0, took  # measured ~1 s (0.5 s in + 0.5 s grace)


def test_no_outcome_times_out_after_the_robots_duration_plus_margin_and_stops(rig: Rig) -> None:
    """Planned 1 s, retimed by the robot to 3 s (``ExecutionStarted``), margin 1.5 s."""
    rig.services.duration, rig.services.robot_duration, rig.services.outcome = 1.0, 3.0, "silent"
    err, took = failure(rig)
    assert "did not report the end of SkillGraspAndPlace within" in str(err) and "I asked it to stop" in str(
        err
    )
    assert "takes 3.0 s" in str(err) and err.details["outcome"] == "timeout"
    assert 4.4 <= took < 12.0, took  # 3 s + 1.5 s, never before
    assert "stop" in rig.services.verbs()


def test_a_slow_robot_whose_progress_advances_is_not_cut_off(rig: Rig) -> None:
    """Planned 0.5 s, but the robot runs slower than wall time: 4 s of advancing progress."""
    rig.services.duration, rig.services.slow_progress, rig.services.finish_after = 0.5, 4.0, 0.2
    out, took = run(rig)
    assert out["status"] == "executed" and took >= 4.0  # past 0.5 s + 1.5 s margin, still waited
    assert "stop" not in rig.services.verbs()
