"""A demonstration's frames from the scene at its start: the task-frame rule for training.

Why here: the robot records what it was told about the scene when a demonstration started (the
objects' poses, by name and class, as perception or the simulator reported them), not frames.
Which of those objects a skill is learned relative to, in which order, and the rule that turns an
object's pose into the frame a skill is taught in (:func:`~services.skills.roles.task_frame_of`,
the same function prediction applies to the objects it is given by role) are the skill engine's
business, so a demonstration is trained in exactly the frames its skill is predicted in.

Which objects: the task's frames as its file in the task registry lists them
(:mod:`shared.tasks`, ``objects.frames``), each found in the scene by its name, else as the first
object of that catalogue class (``master_chef_can_2`` stands for ``master_chef_can`` when no object
is named so). Recordings made before this rule moved here carry their frames already
(``DemonstrationRecorded.frames``); :func:`recorded_frames` reads those as they are.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .errors import DemonstrationError, FrameError
from .roles import task_frame_of

FloatArray = NDArray[np.float64]


class SceneObjectLike(Protocol):
    """What is read of each object of a scene (``shared.messages.SceneObject``)."""

    name: str
    object_class: str
    pose: Any


class NamedFrameLike(Protocol):
    name: str
    pose: Any


class SceneLike(Protocol):
    @property
    def objects(self) -> Sequence[SceneObjectLike]: ...


def frame_objects(task: str | None, what: str = "demonstration") -> tuple[str, ...]:
    """The objects ``task``'s skill is learned relative to, in order (its registry file's frames).

    Raises :class:`DemonstrationError` for a demonstration of no task or of a task the registry
    does not hold (its frames would be a guess)."""
    from shared.tasks import TaskError, registry

    if not task:
        raise DemonstrationError(f"{what} names no task, so which scene objects are its frames is unknown")
    try:
        return registry().get(task).frames
    except TaskError as exc:
        raise DemonstrationError(f"{what}: {exc}; its frames are unknown") from None


def frames_from_poses(
    objects: Sequence[str], poses: Mapping[str, ArrayLike], what: str = "scene"
) -> FloatArray:
    """Task frames (P, 7) of ``poses[o]`` for each of ``objects``, in that order.

    Raises :class:`FrameError` naming the objects ``poses`` lacks, or a bad pose."""
    missing = [o for o in objects if o not in poses]
    if missing:
        raise FrameError(
            f"{what} has no {', '.join(missing)} (it holds {', '.join(sorted(poses)) or 'nothing'})"
        )
    return np.stack([task_frame_of(o, poses[o], what=f"{what}: {o}") for o in objects])


def pick_objects(objects: Sequence[str], scene: Sequence[SceneObjectLike]) -> dict[str, SceneObjectLike]:
    """For each of ``objects``: the scene object of that name, else the first of that class."""
    by_name = {str(o.name): o for o in scene}
    picked: dict[str, SceneObjectLike] = {}
    for wanted in objects:
        hit = by_name.get(wanted) or next((o for o in scene if str(o.object_class) == wanted), None)
        if hit is not None:
            picked[wanted] = hit
    return picked


def frames_from_scene(
    objects: Sequence[str], scene: Sequence[SceneObjectLike], what: str = "the scene"
) -> FloatArray:
    """Task frames (P, 7) of ``objects`` as ``scene`` places them (see the module docstring).

    The frame of an object is that of its catalogue class (``task_frame_of``); raises
    :class:`FrameError` naming an object the scene lacks."""
    picked = pick_objects(objects, scene)
    missing = [o for o in objects if o not in picked]
    if missing:
        held = ", ".join(sorted(str(o.name) for o in scene)) or "no object"
        raise FrameError(f"{what} has no {', '.join(missing)} (it holds {held})")
    return np.stack(
        [
            task_frame_of(str(picked[o].object_class) or o, picked[o].pose, what=f"{what}: {o}")
            for o in objects
        ]
    )


def recorded_frames(
    task: str | None,
    frames: Sequence[NamedFrameLike],
    scene: SceneLike | None,
    what: str = "demonstration",
) -> tuple[list[str], list[FloatArray]]:
    """The names and poses (each 7 numbers) of a recorded demonstration's frames.

    ``frames`` given (a recording of an older robot, or frames a caller chose): those, as they
    are. Else the task frames of the task's objects in ``scene``, the scene at the start.
    Raises :class:`DemonstrationError` when neither can give them, naming why."""
    if frames:
        return [str(f.name) for f in frames], [np.asarray(f.pose, dtype=np.float64) for f in frames]
    if scene is None or not scene.objects:
        raise DemonstrationError(f"{what} has no object frames and no scene to take them from")
    names = list(frame_objects(task, what))
    try:
        poses = frames_from_scene(names, scene.objects, what=f"{what}: the scene at its start")
    except FrameError as exc:
        raise DemonstrationError(str(exc)) from None
    return names, list(poses)
