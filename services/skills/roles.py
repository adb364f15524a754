"""Objects by role to a skill's frames: the one place the task-frame rule is applied.

Why here: a skill is taught and predicted in the objects' *task frames*
(:func:`shared.objects.task_frame`: the top centre of the object as it stands, canonical yaw), and
which frame is which is the skill's own business (its schema's ``object_order``). Callers (the
agent, the demo) therefore send the objects as they see them, each named by the role it plays
(``object_to_grasp``), in any order; this module matches them to the skill's frames by name,
refuses a missing, unknown or repeated role naming it, and turns each object's pose into its task
frame. The pose is checked (finite, within reach, unit quaternion) before the rule is applied, so
a bad pose is refused with the same words as a bad frame instead of being normalised away.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from shared import objects as catalogue

from .errors import FrameError
from .plausibility import check_frames

FloatArray = NDArray[np.float64]


class RoleObjectLike(Protocol):
    """What :func:`frames_by_role` reads of each object (``shared.messages.RoleObject``)."""

    role: str
    name: str
    object_class: str
    pose: Any


@dataclass(frozen=True)
class RoleFrames:
    """A skill's frames in its object order, with the role and object name of each."""

    roles: list[str]
    names: list[str]  # the objects' scene names ("" where the caller gave none)
    poses: FloatArray  # (P, 7) task frames


def _role(value: str) -> str:
    return value[5:] if value.startswith("self.") else value


def task_frame_of(object_class: str, pose: Any, what: str) -> FloatArray:
    """The frame a skill uses for an object of ``object_class`` at ``pose``: its task frame for a
    catalogue object (``master_chef_can_2`` counts as ``master_chef_can``), else the pose as is."""
    checked = check_frames(pose, what=what)[0]
    try:
        return catalogue.task_frame(object_class, checked)
    except catalogue.UnknownObjectError:
        return checked


def frames_by_role(skill_name: str, fields: Sequence[str], objects: Sequence[RoleObjectLike]) -> RoleFrames:
    """Match ``objects`` to the skill's ``fields`` (its roles in frame order) by role name.

    Raises :class:`~.errors.FrameError` naming the role that is missing, unknown or given twice.
    """
    roles = list(fields)
    order = ", ".join("self." + f for f in roles)
    by_role: dict[str, RoleObjectLike] = {}
    for obj in objects:
        role = _role(str(obj.role))
        if role not in roles:
            raise FrameError(f"{skill_name} has no role {obj.role!r}; its {len(roles)} frame(s) are {order}")
        if role in by_role:
            raise FrameError(f"{skill_name}: role self.{role} given twice")
        by_role[role] = obj
    missing = [r for r in roles if r not in by_role]
    if missing:
        raise FrameError(
            f"{skill_name} has {len(roles)} frame(s) ({order}) but no object was given for "
            + ", ".join("self." + m for m in missing)
        )
    chosen = [by_role[r] for r in roles]
    poses = np.stack(
        [
            task_frame_of(
                str(o.object_class), o.pose, what=f"{skill_name} self.{r} ({o.name or o.object_class})"
            )
            for r, o in zip(roles, chosen, strict=True)
        ]
    )
    return RoleFrames(roles=roles, names=[str(o.name) for o in chosen], poses=poses)
