"""Bus messages to the page's JSON: arrays as numbers, NaN and infinity refused with their place."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.web.encoding import EncodingError, dumps, event_frame, to_jsonable
from shared.messages import GroundTruthScene, RobotState, SceneObject


def state(**kw: object) -> RobotState:
    base = dict(
        t_sim=1.5,
        q=np.arange(7, dtype=float),
        dq=np.zeros(7),
        tau=np.zeros(7),
        ee_pose=np.array([0.5, 0.0, 0.3, 0, 0, 0, 1.0]),
        gripper=1.0,
        mode="estop",
    )
    base.update(kw)
    return RobotState(**base)  # type: ignore[arg-type]


def test_a_robot_state_becomes_plain_numbers() -> None:
    frame = json.loads(event_frame("sw/arm0/robot/state", "RobotState", state(), 12.5))
    assert frame["type"] == "RobotState" and frame["created"] == 12.5
    p = frame["payload"]
    assert p["q"] == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert p["ee_pose"] == [0.5, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0] and p["mode"] == "estop"


def test_nested_models_arrays_and_numpy_scalars() -> None:
    obj = SceneObject(
        name="cracker_box",
        object_class="cracker_box",
        pose=np.array([0.5, 0.1, 0, 0, 0, 0, 1.0]),
        size=np.array([0.16, 0.21, 0.07]),
        confidence=0.9,
    )
    ev = GroundTruthScene(reason="execution finished", execution_id="e1", objects=[obj])
    out = json.loads(dumps({"payload": ev, "n": np.int64(3), "f": np.float32(0.5), "m": np.eye(2)}))
    assert out["payload"]["objects"][0]["size"] == pytest.approx([0.16, 0.21, 0.07])
    assert out["n"] == 3 and out["f"] == 0.5 and out["m"] == [[1.0, 0.0], [0.0, 1.0]]
    assert to_jsonable(b"\x00\xff") == "AP8="


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_nan_and_infinity_are_refused_naming_the_field(bad: float) -> None:
    with pytest.raises(EncodingError, match=r"\$\.payload\.ee_pose\[2\]"):
        dumps({"payload": {"ee_pose": np.array([0.5, 0.0, bad])}})
    with pytest.raises(EncodingError, match=r"\$\.a\[1\]\.x is"):
        dumps({"a": [1, {"x": bad}]})
    with pytest.raises(EncodingError, match=r"\[1\]\[0\]"):
        to_jsonable(np.array([[1.0, 2.0], [bad, 3.0]]))


def test_what_has_no_json_form_is_refused() -> None:
    with pytest.raises(EncodingError, match="set"):
        to_jsonable({"s": {1, 2}})
    with pytest.raises(EncodingError, match="array of"):
        to_jsonable(np.array(["a"], dtype=object))
