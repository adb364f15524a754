"""Acting on accepted tool calls, through a port to the other services.

The agent never talks to the bus directly here: :class:`RobotPort` is what it needs from
perception (a scene), the skill engine (a prediction, a combination, a compatibility check)
and the robot (execute, stop, start). ``service.py`` implements the port over Zenoh; tests
implement it in memory. ``--dry-run`` predicts but never executes.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

from shared.messages import NamedFrame, SceneObject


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

    def predict(self, skill: str, frames: list[NamedFrame]) -> dict[str, Any]: ...

    def execute(self, skill: str, prediction: dict[str, Any], wait: bool = True) -> dict[str, Any]:
        """Run the motion; with ``wait`` return only once it finished (status ``executed``) and
        raise :class:`PortError` when it was refused, aborted or never reported an end;
        without, return once the robot accepted it (status ``accepted, still running``)."""
        ...

    def stop(self) -> dict[str, Any]: ...

    def start(self) -> dict[str, Any]: ...

    def combine(self, sources: list[tuple[str, str]], name: str, schema_yaml: str) -> dict[str, Any]: ...

    def check_compat(self, sources: list[tuple[str, str]]) -> dict[str, Any]: ...


def frames_of(objects: Sequence[SceneObject]) -> list[NamedFrame]:
    """The skill's frames, in object order: each object's task frame (top centre, canonical yaw;
    :func:`shared.objects.task_frame`), the same frames the demonstrations were recorded in."""
    from shared.objects import CATALOGUE, task_frame

    out = []
    for o in objects:
        pose = task_frame(o.object_class, o.pose) if o.object_class in CATALOGUE else o.pose
        out.append(NamedFrame(name=o.name, pose=pose))
    return out


#: ``status`` of a motion the robot finished (what "Done" may be said of).
EXECUTED = "executed"
#: ``status`` of a motion the robot accepted when the caller asked not to wait for its end.
ACCEPTED = "accepted, still running"


def run_skill(
    port: RobotPort, skill: str, objects: Sequence[SceneObject], dry_run: bool, wait: bool = True
) -> dict[str, Any]:
    """Predict the motion from the objects' poses and, unless ``dry_run``, execute it
    (waiting for its outcome unless ``wait`` is false)."""
    frames = frames_of(objects)
    prediction = port.predict(skill, frames)
    record: dict[str, Any] = {
        "skill": skill,
        "frames": [f.name for f in frames],
        "predicted_points": prediction.get("n_points"),
    }
    if dry_run:
        record["status"] = "predicted (dry run, not executed)"
        return record
    result = port.execute(skill, prediction, wait=wait)
    record.update(result)
    record.setdefault("status", EXECUTED if wait else ACCEPTED)
    return record
