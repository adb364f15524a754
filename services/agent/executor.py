"""Acting on accepted tool calls, through a port to the other services.

The agent never talks to the bus directly here: :class:`RobotPort` is what it needs from
perception (a scene), the skill engine (a prediction, a combination, a compatibility check)
and the robot (execute, stop, start). ``service.py`` implements the port over Zenoh; tests
implement it in memory. ``--dry-run`` predicts but never executes.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Protocol

from shared.messages import RoleObject, SceneObject


class PortError(RuntimeError):
    """A service the agent depends on failed or refused; the message says which and why.

    ``details`` carries facts a caller may want beside the words (e.g. the execution id and
    how it ended: ``{"execution_id": ..., "outcome": "aborted"}``).
    """

    def __init__(self, message: str, details: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.details: dict[str, Any] = dict(details or {})


class RobotPort(Protocol):
    def capture_scene(self, include_image: bool = False) -> tuple[list[SceneObject], bytes | None]: ...

    def predict(self, skill: str, objects: list[RoleObject]) -> dict[str, Any]:
        """The skill engine's prediction for these objects (by role): ``n_points``, ``trajectory``."""
        ...

    def execute(self, skill: str, prediction: dict[str, Any], wait: bool = True) -> dict[str, Any]:
        """Run the motion; with ``wait`` return only once it finished (status ``executed``) and
        raise :class:`PortError` when it was refused, aborted or never reported an end;
        without, return once the robot accepted it (status ``accepted, still running``)."""
        ...

    def stop(self) -> dict[str, Any]: ...

    def start(self) -> dict[str, Any]: ...

    def combine(self, sources: list[tuple[str, str]], name: str, schema_yaml: str) -> dict[str, Any]: ...

    def check_compat(self, sources: list[tuple[str, str]]) -> dict[str, Any]: ...


def objects_by_role(objects: Mapping[str, SceneObject]) -> list[RoleObject]:
    """The skill's objects as the skill engine takes them: each named by its role, with its class
    and its pose as perceived. Which frame each role is, and the task-frame rule, are the skill
    engine's (``skills/predict``); nothing here depends on the order of the skill's frames."""
    return [
        RoleObject(role=role, name=o.name, object_class=o.object_class, pose=o.pose)
        for role, o in objects.items()
    ]


#: ``status`` of a motion the robot finished (what "Done" may be said of).
EXECUTED = "executed"
#: ``status`` of a motion the robot accepted when the caller asked not to wait for its end.
ACCEPTED = "accepted, still running"


#: The most points of a dry run's ``preview`` (the mean path a person confirms; not the motion).
PREVIEW_POINTS = 64


def preview_path(trajectory: Any, points: int = PREVIEW_POINTS) -> dict[str, Any] | None:
    """The predicted mean path, thinned to at most ``points`` samples, as plain numbers
    (``{"t", "position": [[x, y, z], ...], "gripper"}``): what a dry run shows before a person
    says "run" (``skillweave web``'s preview). None when the prediction has no trajectory."""
    if trajectory is None or getattr(trajectory, "t", None) is None or len(trajectory.t) == 0:
        return None
    import numpy as np

    idx = np.unique(np.linspace(0, len(trajectory.t) - 1, min(points, len(trajectory.t))).round().astype(int))
    return {
        "t": [float(v) for v in np.asarray(trajectory.t)[idx]],
        "position": [[float(c) for c in row[:3]] for row in np.asarray(trajectory.pose)[idx]],
        "gripper": [float(v) for v in np.asarray(trajectory.gripper)[idx]],
    }


def run_skill(
    port: RobotPort, skill: str, objects: Mapping[str, SceneObject], dry_run: bool, wait: bool = True
) -> dict[str, Any]:
    """The one predict-and-execute pipeline (the agent, the demo's direct turn and ``say`` all go
    through it): predict the motion from the objects given by role (``{"object_to_grasp":
    cracker_box, ...}``) on the skill engine and, unless ``dry_run``, execute it on the robot
    (waiting for its outcome unless ``wait`` is false). The trajectory travels from the skill
    engine to this process and from here to the robot once."""
    prediction = port.predict(skill, objects_by_role(objects))
    record: dict[str, Any] = {
        "skill": skill,
        "frames": [o.name for o in objects.values()],
        "predicted_points": prediction.get("n_points"),
    }
    if dry_run:
        record["status"] = "predicted (dry run, not executed)"
        record["preview"] = preview_path(prediction.get("trajectory"))
        return record
    result = port.execute(skill, prediction, wait=wait)
    record.update(result)
    record.setdefault("status", EXECUTED if wait else ACCEPTED)
    return record
