"""Issue 11, the robot's part: the control loop never stalls, e-stop acts within one cycle
whatever else the robot does, requests beyond the limits or past their deadline never run, and
every motion has a live commander. A real bus (Zenoh on its own port) and the robot service in
this process (its control loop at real time), so the test can see which job the worker runs."""

from __future__ import annotations

import os
import statistics
import threading
import time
import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from services.robot import safety
from services.robot.service import HOME_UNSUPERVISED_M, RobotService, start_within
from shared.bus import ENV_PORT, Bus, free_port
from shared.messages import (
    Empty,
    ExecuteReply,
    ExecuteRequest,
    ExecutionStarted,
    ModeRequest,
    RobotState,
    StopRequest,
    TargetPose,
    TeachRequest,
    Trajectory,
)

#: the issue's bound for an e-stop: its reply and the state showing ``estop`` (wall time)
ESTOP_WALL_S = 0.050


@pytest.fixture(scope="module")
def service() -> Iterator[tuple[RobotService, str]]:
    previous = os.environ.get(ENV_PORT)
    os.environ[ENV_PORT] = str(free_port())
    robot_id = f"rr{uuid.uuid4().hex[:6]}"
    try:
        with Bus("robot", robot_id) as bus:
            svc = RobotService(bus, objects=("cracker_box", "master_chef_can"), speed=1.0).start()
            try:
                deadline = time.monotonic() + 60
                while svc._preparer is not None and not svc._preparer.ready:  # its process is up
                    assert time.monotonic() < deadline, "the preparer process did not start"
                    time.sleep(0.05)
                yield svc, robot_id
            finally:
                svc.close()
    finally:
        if previous is None:
            os.environ.pop(ENV_PORT, None)
        else:
            os.environ[ENV_PORT] = previous


class States:
    """Every RobotState with its wall arrival time."""

    def __init__(self, bus: Bus) -> None:
        self.got: list[tuple[float, RobotState]] = []
        bus.subscribe(bus.keys.robot_state, RobotState, lambda m: self.got.append((time.monotonic(), m)))

    def since(self, t0: float) -> list[tuple[float, RobotState]]:
        return [(t, m) for t, m in self.got if t >= t0]

    def first_mode(self, mode: str, t0: float, wait: float = 2.0) -> float | None:
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            for t, m in self.since(t0):
                if m.mode == mode:
                    return t
            time.sleep(0.001)
        return None


def _release(bus: Bus, svc: RobotService) -> None:
    bus.get(bus.keys.robot_mode, ModeRequest(mode="hold"), timeout=5.0)
    deadline = time.monotonic() + 5
    while svc.robot.mode != "hold" and time.monotonic() < deadline:
        time.sleep(0.01)


def _worst_case(start_pose: np.ndarray) -> Trajectory:
    """The largest request the limits allow (points, duration), a skill's, so it is retimed too,
    and a path the checks walk all of: 120 s zig-zagging ±0.18 m at 0.45 m/s (IK every 2 cm)."""
    n = safety.MAX_POINTS
    t = np.linspace(0.0, safety.MAX_DURATION_S, n)
    pose = np.tile(start_pose, (n, 1))
    pose[:, 1] += 0.18 * (1 - np.cos(2 * np.pi * t / 2.5))
    return Trajectory(t=t, pose=pose, gripper=np.ones(n))


def test_estop_acts_within_a_cycle_while_a_worst_case_request_is_prepared(
    service: tuple[RobotService, str],
) -> None:
    svc, robot_id = service
    latencies: list[float] = []
    to_state: list[float] = []
    rates: list[float] = []
    baselines: list[float] = []  # the same stream just before, with nothing being prepared
    with Bus("test_worst", robot_id) as bus:
        states = States(bus)
        time.sleep(0.5)
        for _ in range(3):
            t_idle = time.monotonic()
            time.sleep(0.5)
            baselines.append(len(states.since(t_idle)) / (time.monotonic() - t_idle))
            start = svc.robot.state.ee_pose.copy()
            req = ExecuteRequest(trajectory=_worst_case(start), skill="SkillWorst", commander=bus.service)
            replies: list[Any] = []
            sender = threading.Thread(
                target=lambda r=req, out=replies: out.append(
                    bus.get(bus.keys.robot_execute, r, ExecuteReply, raise_on_error=False)
                )
            )
            sender.start()
            # the worker is busy with it (retiming 10,000 points, then IK along ~40 m)
            deadline = time.monotonic() + 5
            while not any(j.state == "preparing" for j in list(svc._job_list.values())):
                assert time.monotonic() < deadline, f"the request never reached the worker: {replies}"
                time.sleep(0.002)
            t_prep = time.monotonic()
            time.sleep(0.5)
            window = states.since(t_prep)
            rates.append(len(window) / (time.monotonic() - t_prep))
            assert any(j.state == "preparing" for j in list(svc._job_list.values())), "prepared too soon"
            t0 = time.monotonic()
            bus.get(bus.keys.robot_estop, StopRequest(source="test"), timeout=2.0)
            latencies.append(time.monotonic() - t0)
            seen = states.first_mode("estop", t0)
            assert seen is not None, "no estop state"
            to_state.append(seen - t0)
            sender.join(10)
            gone = time.monotonic()
            while svc.preparing is not None:  # the worker drops the cancelled request
                assert time.monotonic() - gone < 2.0, "the worker kept preparing a cancelled request"
                time.sleep(0.005)
            assert replies and not replies[0].ok
            assert "e-stop" in replies[0].error or "estop" in replies[0].error, replies[0].error
            assert svc.robot._execution is None
            _release(bus, svc)
    print(
        f"state rate while preparing {[round(r) for r in rates]} Hz (just before: "
        f"{[round(r) for r in baselines]} Hz); e-stop reply "
        f"{[round(x * 1000, 1) for x in latencies]} ms, state shows estop after "
        f"{[round(x * 1000, 1) for x in to_state]} ms"
    )
    # >= 80 Hz where the machine keeps the 100 Hz stream; a loaded box slows both alike (the old
    # service stopped the stream for the whole preparation: 0 Hz)
    for rate, baseline in zip(rates, baselines, strict=True):
        assert rate >= 0.8 * min(100.0, baseline), (rates, baselines)
    assert statistics.median(latencies) <= ESTOP_WALL_S and statistics.median(to_state) <= ESTOP_WALL_S
    assert max(latencies) <= 4 * ESTOP_WALL_S and max(to_state) <= 4 * ESTOP_WALL_S  # a loaded box
    # one control cycle of simulated time: the state after the e-stop's is already braking
    assert svc.robot.estop_applied == svc.robot.estop_requested


def test_requests_beyond_the_limits_are_refused_at_once_with_the_reason(
    service: tuple[RobotService, str],
) -> None:
    svc, robot_id = service
    start = svc.robot.state.ee_pose.copy()
    cases = {
        "points": (safety.MAX_POINTS + 1, 60.0, False, f"limit of {safety.MAX_POINTS} points"),
        "duration": (100, 3600.0, False, f"limit of {safety.MAX_DURATION_S:g} s"),
        "bytes": (8000, 60.0, True, f"limit of {safety.MAX_TRAJECTORY_BYTES} bytes"),
    }
    with Bus("test_limits", robot_id) as bus:
        time.sleep(0.3)
        for name, (n, duration, cov, reason) in cases.items():
            tr = Trajectory(
                t=np.linspace(0.0, duration, n),
                pose=np.tile(start, (n, 1)),
                gripper=np.ones(n),
                position_cov=np.tile(np.eye(3) * 1e-6, (n, 1, 1)) if cov else None,
            )
            t0 = time.monotonic()
            reply = bus.get(
                bus.keys.robot_execute,
                ExecuteRequest(trajectory=tr, commander=bus.service, skill="SkillBig"),
                ExecuteReply,
                raise_on_error=False,
            )
            took = time.monotonic() - t0
            assert not reply.ok and reply.reasons[0].startswith("too_large"), (name, reply)
            assert reason in reply.reasons[0], (name, reply.reasons)
            assert took < 1.0, f"{name}: refused after {took:.2f} s"
    assert svc.robot.mode == "hold"


@pytest.mark.parametrize("wait", [5.0, 2.0], ids=["caller-waits-5s", "caller-waits-2s"])
def test_a_request_not_started_by_its_deadline_never_runs(
    service: tuple[RobotService, str], monkeypatch: pytest.MonkeyPatch, wait: float
) -> None:
    """A machine too slow to prepare in time (simulated: preparing takes 1.2 × the deadline):
    the caller is told before its own wait ends that the request expired (the bus tells the
    robot how long the caller waits: ``reply_timeout``), and the robot never starts it
    afterwards (the old service started it with no ExecutionStarted)."""
    svc, robot_id = service
    real = svc._prepare_job

    def slow(*args: Any, **kwargs: Any) -> Any:
        time.sleep(start_within(wait) * 1.2)
        return real(*args, **kwargs)

    monkeypatch.setattr(svc, "_prepare_job", slow)
    started: list[ExecutionStarted] = []
    with Bus("test_deadline", robot_id) as bus:
        bus.subscribe(bus.keys.event("ExecutionStarted"), ExecutionStarted, started.append)
        states = States(bus)
        time.sleep(0.3)
        start = svc.robot.state.ee_pose.copy()
        pose = np.tile(start, (41, 1))
        pose[:, 1] += np.linspace(0.0, 0.05, 41)
        req = ExecuteRequest(
            trajectory=Trajectory(t=np.linspace(0.0, 2.0, 41), pose=pose, gripper=np.ones(41)),
            commander=bus.service,
        )
        t0 = time.monotonic()
        reply = bus.get(bus.keys.robot_execute, req, ExecuteReply, timeout=wait, raise_on_error=False)
        took = time.monotonic() - t0
        assert not reply.ok and reply.reasons[0].startswith("expired"), reply
        assert "will not run" in reply.reasons[0]
        assert took < wait and took >= start_within(wait) - 0.1
        time.sleep(start_within(wait) * 0.5 + 1.0)  # the slow preparation has long finished
        late = states.since(t0)
    assert not started, "an expired request started"
    assert all(m.mode == "hold" and m.execution_id is None for _, m in late)
    assert np.linalg.norm(late[-1][1].ee_pose[:3] - start[:3]) < 0.001


def test_a_motion_needs_a_live_commander(service: tuple[RobotService, str]) -> None:
    svc, robot_id = service
    with Bus("test_commander", robot_id) as bus:
        states = States(bus)
        time.sleep(0.3)
        start = svc.robot.state.ee_pose.copy()
        pose = np.tile(start, (21, 1))
        pose[:, 2] -= np.linspace(0.0, 0.02, 21)
        tr = Trajectory(t=np.linspace(0.0, 1.0, 21), pose=pose, gripper=np.ones(21))
        for who in ("ghost", ""):
            reply = bus.get(
                bus.keys.robot_execute,
                ExecuteRequest(trajectory=tr, commander=who),
                ExecuteReply,
                raise_on_error=False,
            )
            assert not reply.ok and reply.reasons[0].startswith("commander"), (who, reply)
        # streamed targets from a commander nobody holds are not followed
        t0 = time.monotonic()
        for k in range(30):
            target = start.copy()
            target[1] += 0.001 * k
            bus.publish(bus.keys.robot_target, TargetPose(pose=target, commander="ghost"))
            time.sleep(0.02)
        assert all(m.mode == "hold" for _, m in states.since(t0))
        # the caller's own service name: accepted
        reply = bus.get(
            bus.keys.robot_execute, ExecuteRequest(trajectory=tr, commander=bus.service), ExecuteReply
        )
        assert reply.ok
        deadline = time.monotonic() + 10
        while svc.robot.mode == "executing" and time.monotonic() < deadline:
            time.sleep(0.05)
        assert svc.robot.last_result is not None and svc.robot.last_result.ok
        # home without a commander: only as a short move (here: 2 cm from home)
        near = bus.get(bus.keys.robot_home, Empty(), ExecuteReply, raise_on_error=False)
        assert near.ok, near
        while svc.robot.mode == "executing" and time.monotonic() < deadline + 10:
            time.sleep(0.05)
        away = np.tile(start, (41, 1))
        away[:, 1] += (HOME_UNSUPERVISED_M + 0.05) * (1 - np.cos(np.pi * np.linspace(0, 1, 41))) / 2
        tr_away = Trajectory(t=np.linspace(0.0, 4.0, 41), pose=away, gripper=np.ones(41))
        assert bus.get(bus.keys.robot_execute, ExecuteRequest(trajectory=tr_away, commander=bus.service)).ok
        while svc.robot.mode == "executing" and time.monotonic() < deadline + 20:
            time.sleep(0.05)
        far = bus.get(bus.keys.robot_home, Empty(), ExecuteReply, raise_on_error=False)
        assert not far.ok and "from home" in far.error, far
        assert svc.robot.mode == "hold"


def test_estop_is_prompt_during_a_layout_and_a_teaching_run(service: tuple[RobotService, str]) -> None:
    """Long work on the control thread: a sim_layout (the arm is not under control while it
    runs: the e-stop answers at once and is applied before the next control cycle) and a
    teaching run (every cycle steps: applied at once; the run stops, its episode aborted)."""
    from shared.messages import EpisodeStopped, SimLayoutRequest, SimSceneReply

    svc, robot_id = service
    with Bus("test_busy", robot_id) as bus:
        stopped: list[EpisodeStopped] = []
        bus.subscribe(bus.keys.event("EpisodeStopped"), EpisodeStopped, stopped.append)
        states = States(bus)
        time.sleep(0.3)
        # -- a layout
        layout: list[Any] = []
        th = threading.Thread(
            target=lambda: layout.append(
                bus.get(
                    bus.keys.robot_sim_layout,
                    SimLayoutRequest(layout="box_can", seed=3),
                    SimSceneReply,
                    timeout=30,
                    raise_on_error=False,
                )
            )
        )
        th.start()
        deadline = time.monotonic() + 10
        while svc.long_job != "sim_layout":
            assert time.monotonic() < deadline, "the layout did not start"
            time.sleep(0.0005)
        t0 = time.monotonic()
        bus.get(bus.keys.robot_estop, StopRequest(source="test"), timeout=2.0)
        during_layout = time.monotonic() - t0
        th.join(30)
        seen = states.first_mode("estop", t0, wait=5.0)
        assert seen is not None and svc.robot.mode == "estop"
        q0 = svc.robot.state.q.copy()
        time.sleep(0.3)
        assert np.max(np.abs(svc.robot.state.q - q0)) < 1e-3, "the arm moved in e-stop"
        _release(bus, svc)
        # -- a teaching run, e-stopped while the teacher guides the arm
        bus.get(bus.keys.robot_teach, TeachRequest(verb="run", task="grasp_and_place", demos=1, seed=2))
        deadline = time.monotonic() + 30
        while svc.robot.recorder is None:
            assert time.monotonic() < deadline, "the teaching run did not start recording"
            time.sleep(0.002)
        time.sleep(0.3)
        t1 = time.monotonic()
        bus.get(bus.keys.robot_estop, StopRequest(source="test"), timeout=2.0)
        during_teach = time.monotonic() - t1
        seen_teach = states.first_mode("estop", t1)
        deadline = time.monotonic() + 10
        while svc.teach_running and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not svc.teach_running and svc.robot.recorder is None
        while not stopped and time.monotonic() < deadline:  # the event is on its way
            time.sleep(0.01)
        assert stopped and stopped[-1].outcome == "aborted" and "e-stop" in stopped[-1].reason
        _release(bus, svc)
    print(
        f"e-stop reply during a layout {during_layout * 1000:.1f} ms; during a teaching run "
        f"{during_teach * 1000:.1f} ms, state estop after {(seen_teach or 0) - t1:.3f} s"
    )
    assert layout and layout[0] is not None
    assert during_layout <= 4 * ESTOP_WALL_S and during_teach <= 4 * ESTOP_WALL_S
    assert seen_teach is not None and seen_teach - t1 <= 4 * ESTOP_WALL_S
