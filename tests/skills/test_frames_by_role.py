"""``skills/predict`` takes the objects by role and is the one place that takes task frames.

The handler is called directly (no bus: the message's own validation is covered by
tests/shared/test_wire_spec.py); a skill with a schema (roles ``object_to_grasp``,
``object_to_place``) is trained once from synthetic demonstrations.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from services.skills.library import SkillLibrary, train_skill
from services.skills.service import SkillsService
from services.skills.synthetic import make_skill_demos
from shared import objects as catalogue
from shared.keys import Keys
from shared.messages import PlanComputed, PredictReply, PredictRequest, RoleObject
from shared.skill_schema import validate_schema

SCHEMA = validate_schema(
    {
        "action_name": "SkillGraspAndPlace",
        "explanation": "Grasp an object from the top and place it on another object.",
        "possible_fields": {
            "object_to_grasp": {"type": "str", "description": "the object to pick up"},
            "object_to_place": {"type": "str", "description": "the object to put it on"},
        },
        "object_order": ["self.object_to_grasp", "self.object_to_place"],
    }
)
BOX = np.array([0.55, 0.2, 0.0, 0.0, 0.0, np.sin(0.2), np.cos(0.2)])
CAN = np.array([0.6, -0.1, 0.0, 0.0, 0.0, 0.0, 1.0])


class _RecordingBus:
    """Just what SkillsService needs to be called directly; keeps what it emits."""

    keys = Keys("arm0")

    def __init__(self) -> None:
        self.emitted: list[Any] = []

    def queryable(self, *_a: Any, **_k: Any) -> None:
        return None

    def emit(self, event: Any) -> None:
        self.emitted.append(event)


@pytest.fixture(scope="module")
def library(tmp_path_factory: pytest.TempPathFactory) -> Path:
    lib = tmp_path_factory.mktemp("roles")
    train_skill(lib, "SkillGraspAndPlace", make_skill_demos("grasp_and_place", 4, seed=1)[0], schema=SCHEMA)
    return lib


@pytest.fixture()
def service(library: Path) -> tuple[SkillsService, _RecordingBus]:
    bus = _RecordingBus()
    return SkillsService(bus, SkillLibrary(library)), bus  # type: ignore[arg-type]


def _obj(role: str, name: str, pose: np.ndarray, object_class: str | None = None) -> RoleObject:
    return RoleObject(
        role=role, name=name, object_class=name if object_class is None else object_class, pose=pose
    )


def _predict(service: SkillsService, *objects: RoleObject) -> PredictReply:
    reply = service._predict(PredictRequest(skill="SkillGraspAndPlace", objects=list(objects), n_points=200))
    assert isinstance(reply, PredictReply)
    return reply


def test_objects_in_any_order_give_the_same_trajectory(service: tuple[SkillsService, _RecordingBus]) -> None:
    svc, _ = service
    grasp = _obj("object_to_grasp", "cracker_box", BOX)
    place = _obj("self.object_to_place", "master_chef_can", CAN)  # the schema's spelling works too
    in_order = _predict(svc, grasp, place)
    reversed_ = _predict(svc, place, grasp)
    assert in_order.ok and reversed_.ok, (in_order.error, reversed_.error)
    assert in_order.trajectory is not None and reversed_.trajectory is not None
    assert np.array_equal(in_order.trajectory.pose, reversed_.trajectory.pose)
    assert np.array_equal(in_order.trajectory.gripper, reversed_.trajectory.gripper)
    # the roles matter: the same two objects in swapped roles are another motion (it starts at
    # the other object), so a match by position would have been caught above
    swapped = _predict(
        svc,
        _obj("object_to_grasp", "master_chef_can", CAN),
        _obj("object_to_place", "cracker_box", BOX),
    )
    assert swapped.ok and swapped.trajectory is not None
    gap = np.linalg.norm(swapped.trajectory.pose[:, :3] - in_order.trajectory.pose[:, :3], axis=1).max()
    assert gap > 0.1, gap


def test_the_skill_engine_takes_the_task_frames_of_catalogue_objects(
    service: tuple[SkillsService, _RecordingBus],
) -> None:
    svc, bus = service
    by_class = _predict(
        svc, _obj("object_to_grasp", "cracker_box", BOX), _obj("object_to_place", "master_chef_can", CAN)
    )
    # the same frames given as frames ("" = not a catalogue object: the pose is the frame)
    box_frame, can_frame = (
        catalogue.task_frame("cracker_box", BOX),
        catalogue.task_frame("master_chef_can", CAN),
    )
    as_frames = _predict(
        svc, _obj("object_to_grasp", "box", box_frame, ""), _obj("object_to_place", "can", can_frame, "")
    )
    raw = _predict(svc, _obj("object_to_grasp", "box", BOX, ""), _obj("object_to_place", "can", CAN, ""))
    assert by_class.trajectory is not None and as_frames.trajectory is not None and raw.trajectory is not None
    assert np.allclose(by_class.trajectory.pose, as_frames.trajectory.pose, atol=1e-12)
    # the task frame is the box's top (0.21 m above its base): the object pose itself plans lower
    assert box_frame[2] - BOX[2] == pytest.approx(catalogue.get("cracker_box").size[2], abs=1e-9)
    assert by_class.trajectory.pose[:, 2].min() - raw.trajectory.pose[:, 2].min() > 0.05
    # the plan reports the task frames under the objects' names
    plans = [e for e in bus.emitted if isinstance(e, PlanComputed)]
    assert [f.name for f in plans[0].frames] == ["cracker_box", "master_chef_can"]
    assert np.allclose(plans[0].frames[0].pose, box_frame) and np.allclose(plans[0].frames[1].pose, can_frame)


@pytest.mark.parametrize(
    ("objects", "needle"),
    [
        ([("object_to_grasp", "cracker_box", BOX)], "no object was given for self.object_to_place"),
        (
            [("object_to_grasp", "cracker_box", BOX), ("object_to_drop", "master_chef_can", CAN)],
            "no role 'object_to_drop'; its 2 frame(s) are self.object_to_grasp, self.object_to_place",
        ),
        (
            [("object_to_grasp", "cracker_box", BOX), ("self.object_to_grasp", "master_chef_can", CAN)],
            "role self.object_to_grasp given twice",
        ),
        ([], "no object was given for self.object_to_grasp, self.object_to_place"),
        (
            [("object_to_grasp", "cracker_box", np.r_[BOX[:3], 0, 0, 0, 0.5]), ("object_to_place", "c", CAN)],
            "self.object_to_grasp (cracker_box): frame 0 has a quaternion of norm 0.5",
        ),
    ],
    ids=["missing", "unknown", "twice", "none", "bad pose of a catalogue object"],
)
def test_a_missing_unknown_or_repeated_role_is_refused_by_name(
    service: tuple[SkillsService, _RecordingBus], objects: list[tuple[str, str, np.ndarray]], needle: str
) -> None:
    svc, bus = service
    reply = _predict(svc, *(_obj(r, n, p) for r, n, p in objects))
    assert reply.ok is False and reply.trajectory is None
    assert needle in (reply.error or ""), reply.error
    assert bus.emitted == []  # no plan for a refused request
