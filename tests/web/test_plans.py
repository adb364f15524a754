"""Previewed plans (services/agent/plans.py), without a bus: Run executes the very trajectory the
preview showed, once, and a stale plan — too old, an object moved or turned or gone, another
conversation's — is refused with its reason before anything is sent to the robot."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

from services.agent.agent import TurnResult
from services.agent.executor import PortError
from services.agent.plans import (
    MOVE_TOLERANCE_MM,
    TURN_TOLERANCE_DEG,
    PlanStep,
    PlanStore,
    StalePlan,
    keep_dry_run,
    run_plan,
    scene_change,
)


@dataclass
class Obj:
    name: str
    pose: np.ndarray


def pose(x: float, y: float, z: float, yaw_deg: float = 0.0) -> np.ndarray:
    h = np.radians(yaw_deg) / 2
    return np.array([x, y, z, np.cos(h), 0.0, 0.0, np.sin(h)])


class Clock:
    def __init__(self) -> None:
        self.t = 1000.0

    def __call__(self) -> float:
        return self.t


class Port:
    """The robot and perception as a plan run sees them: a scene, and execute recording what it got."""

    def __init__(self, scene: list[Obj]) -> None:
        self.scene = scene
        self.sent: list[tuple[str, Any]] = []
        self.fail: str | None = None

    def capture_scene(self, include_image: bool = False) -> tuple[list[Obj], None]:
        return list(self.scene), None

    def execute(self, skill: str, prediction: dict[str, Any], wait: bool = True) -> dict[str, Any]:
        if self.fail:
            raise PortError(self.fail, {"execution_id": "e1", "outcome": "rejected"})
        self.sent.append((skill, prediction["trajectory"]))
        return {"status": "executed", "execution_id": f"e{len(self.sent)}"}


BOX, CAN = Obj("cracker_box", pose(0.5, 0.1, 0.05)), Obj("master_chef_can", pose(0.5, -0.1, 0.05))


def prediction(seed: int) -> dict[str, Any]:
    rng = np.random.default_rng(seed)
    return {"n_points": 200, "trajectory": rng.normal(size=(200, 3))}


def store_with_plan(clock: Clock) -> tuple[PlanStore, str, dict[str, Any]]:
    store = PlanStore(ttl_s=60.0, clock=clock)
    pred = prediction(0)
    result = TurnResult(executed=[{"skill": "SkillGraspAndPlace", "preview": {"t": [0.0]}}])
    plan = keep_dry_run(store, "s1", result, [("SkillGraspAndPlace", [BOX, CAN], pred)])
    assert plan is not None
    assert result.executed[0]["plan_id"] == plan.plan_id and result.executed[0]["plan_ttl_s"] == 60.0
    return store, plan.plan_id, pred


def test_run_sends_the_previewed_prediction_itself_once() -> None:
    clock = Clock()
    store, plan_id, pred = store_with_plan(clock)
    port = Port([BOX, CAN])
    clock.t += 59.0
    result = run_plan(store, port, plan_id, "s1")
    assert not result.failed, result.messages
    ((skill, sent),) = port.sent
    assert skill == "SkillGraspAndPlace" and sent is pred["trajectory"]  # the same samples, not a copy
    assert result.executed[0]["plan_id"] == plan_id and result.executed[0]["status"] == "executed"
    again = run_plan(store, port, plan_id, "s1")  # a plan runs once
    assert again.failed and "no longer known" in again.messages[0] and len(port.sent) == 1


def test_an_old_plan_is_refused_with_its_age() -> None:
    clock = Clock()
    store, plan_id, _ = store_with_plan(clock)
    port = Port([BOX, CAN])
    clock.t += 61.0
    result = run_plan(store, port, plan_id, "s1")
    assert result.failed and port.sent == []
    assert "61 s old" in result.messages[0] and "preview again" in result.messages[0]


@pytest.mark.parametrize(
    ("moved", "why"),
    [
        (
            Obj("cracker_box", pose(0.5 + (MOVE_TOLERANCE_MM + 5) / 1000, 0.1, 0.05)),
            "cracker_box moved 15 mm",
        ),
        (Obj("cracker_box", pose(0.5, 0.1, 0.05, TURN_TOLERANCE_DEG + 10)), "cracker_box turned 20°"),
        (None, "cracker_box is no longer in the scene"),
    ],
)
def test_a_plan_whose_scene_changed_is_refused_and_nothing_moves(moved: Obj | None, why: str) -> None:
    store, plan_id, _ = store_with_plan(Clock())
    port = Port([CAN] + ([moved] if moved else []))
    result = run_plan(store, port, plan_id, "s1")
    assert result.failed and port.sent == []
    assert why in result.messages[0] and "nothing moved" in result.messages[0], result.messages
    prefix = "Not running the preview: "
    assert result.messages[0].startswith(prefix)
    assert result.executed == [
        {"plan_id": plan_id, "status": "refused", "error": result.messages[0][len(prefix) :]}
    ]


def test_perception_noise_is_not_a_change_and_another_session_may_not_run_it() -> None:
    noisy = [Obj("cracker_box", pose(0.5 + 0.004, 0.1 - 0.003, 0.05, 3.0)), CAN]
    assert scene_change([BOX, CAN], noisy) == []
    store, plan_id, _ = store_with_plan(Clock())
    other = run_plan(store, Port(noisy), plan_id, "s2")
    assert other.failed and "another conversation" in other.messages[0]


def test_a_robot_refusal_is_reported_and_records_and_predictions_must_pair() -> None:
    store, plan_id, _ = store_with_plan(Clock())
    port = Port([BOX, CAN])
    port.fail = "the robot refused SkillGraspAndPlace: out of reach"
    result = run_plan(store, port, plan_id, "s1")
    assert result.failed and "out of reach" in result.messages[0]
    assert result.executed[0]["execution_id"] == "e1" and result.executed[0]["status"] == "failed"
    # a turn whose records do not match its predictions gets no plan (Run would plan anew)
    turn = TurnResult(executed=[{"skill": "SkillPour", "preview": {}}])
    assert keep_dry_run(store, "s1", turn, [("SkillGraspAndPlace", [BOX], prediction(1))]) is None
    assert "plan_id" not in turn.executed[0]
    with pytest.raises(ValueError, match="lifetime"):
        PlanStore(ttl_s=0)
    with pytest.raises(StalePlan):
        store.take("nope", "s1")
    assert PlanStep("a", {}, ()).skill == "a"
