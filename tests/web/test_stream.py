"""The event stream without a bus: what reaches the page, how often, and the physics verdict."""

from __future__ import annotations

import json
from types import SimpleNamespace
from typing import Any

import numpy as np

from services.web.stream import EventStream
from shared.keys import Keys
from shared.messages import (
    ExecutionStarted,
    GroundTruthScene,
    RobotState,
    SceneObject,
)


class StandInBus:
    """Hands each subscription's callback to the test (what Bus.subscribe_received would call)."""

    def __init__(self) -> None:
        self.keys = Keys("arm0")
        self.callbacks: dict[str, Any] = {}

    def subscribe_received(self, key: str, callback: Any, queue_size: int = 0) -> Any:
        self.callbacks[key] = callback
        return SimpleNamespace(close=lambda: None)


def received(key: str, message: Any) -> Any:
    return SimpleNamespace(key=key, message=message, envelope=SimpleNamespace(type=message.TYPE, created=1.0))


def state(mode: str) -> RobotState:
    z = np.zeros(7)
    pose = np.array([0.5, 0, 0.3, 0, 0, 0, 1.0])
    return RobotState(t_sim=0.0, q=z, dq=z, tau=z, ee_pose=pose, gripper=1.0, mode=mode)  # type: ignore[arg-type]


def obj(name: str, xyz: list[float]) -> SceneObject:
    return SceneObject(
        name=name,
        object_class=name,
        pose=np.array([*xyz, 0, 0, 0, 1.0]),
        size=np.ones(3) * 0.1,
        confidence=1.0,
    )


def test_states_are_thinned_but_a_change_of_mode_goes_out_at_once() -> None:
    bus = StandInBus()
    stream = EventStream(bus, period_s=10.0)
    frames: list[dict[str, Any]] = []
    stream.add(lambda f: frames.append(json.loads(f)))
    on_state = bus.callbacks[bus.keys.robot_state]
    for _ in range(50):
        on_state(received(bus.keys.robot_state, state("hold")))
    assert [f["payload"]["mode"] for f in frames] == ["hold"]  # one in the period
    on_state(received(bus.keys.robot_state, state("estop")))
    on_state(received(bus.keys.robot_state, state("estop")))
    assert [f["payload"]["mode"] for f in frames] == ["hold", "estop"] and stream.mode == "estop"


def test_the_ground_truth_after_an_execution_carries_the_tasks_verdict() -> None:
    bus = StandInBus()
    stream = EventStream(bus)
    frames: list[dict[str, Any]] = []
    stream.add(lambda f: frames.append(json.loads(f)))
    on_event = bus.callbacks[bus.keys.events_all]
    on_event(
        received("e", ExecutionStarted(execution_id="x1", skill="SkillGraspAndPlace", duration=5, n_points=9))
    )
    can, box_h = obj("master_chef_can", [0.5, 0.0, 0.0]), 0.14  # the can's height (shared/objects.yaml)
    on_box = [can, obj("cracker_box", [0.5, 0.002, box_h])]
    on_event(received("e", GroundTruthScene(reason="execution finished", execution_id="x1", objects=on_box)))
    verdict = frames[-1]["verdict"]
    assert verdict["task"] == "grasp_and_place" and verdict["ok"] is True, verdict
    on_event(
        received("e", ExecutionStarted(execution_id="x2", skill="SkillGraspAndPlace", duration=5, n_points=9))
    )
    beside = [can, obj("cracker_box", [0.3, 0.2, 0.0])]
    on_event(received("e", GroundTruthScene(reason="execution finished", execution_id="x2", objects=beside)))
    assert frames[-1]["verdict"]["ok"] is False and "can" in frames[-1]["verdict"]["detail"]
    # a layout, or an execution of a skill no task names, has no verdict
    on_event(received("e", GroundTruthScene(reason="layout", objects=beside)))
    on_event(received("e", ExecutionStarted(execution_id="x3", skill="SkillOther", duration=5, n_points=9)))
    on_event(received("e", GroundTruthScene(reason="execution finished", execution_id="x3", objects=beside)))
    assert "verdict" not in frames[-1] and "verdict" not in frames[-2]


def test_one_failing_sink_does_not_stop_the_others() -> None:
    bus = StandInBus()
    stream = EventStream(bus)
    got: list[str] = []

    def broken(_frame: str) -> None:
        raise RuntimeError("socket closed")

    stream.add(broken)
    stream.add(got.append)
    bus.callbacks[bus.keys.events_all](
        received("e", ExecutionStarted(execution_id="x", skill=None, duration=1, n_points=2))
    )
    assert len(got) == 1 and json.loads(got[0])["type"] == "ExecutionStarted"
