"""Re-prediction while a skill runs: the rest of the motion from the current phase, with new frames.

Why: a skill is predicted once from the scene at the request (thesis 6.1.3 names the static scene
as the limit). When an object the skill uses moves while the robot executes, the TP-KMP is
simply predicted again with the moved frame — its prediction is a product of the frames' stored
Gaussians, O(N·P), a millisecond — and the part of the motion still ahead (phase ``s ≥ s_now``)
is what changes for the robot (:mod:`services.robot.replan` blends to it).

Frames of objects the robot holds are excluded: their frame moves because the robot moves them,
so following it would chase the hand. An excluded frame keeps the pose it was planned with
(:func:`frames_for_replan`); an object once grasped stays excluded for the rest of the execution
(after the release it sits where the skill put it, not where it was taught from).
"""

from __future__ import annotations

from collections.abc import Collection
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.geometry import quat_angle

from .errors import SkillError
from .frames import check_frame_poses
from .tpkmp import TPKMP, TrajectoryPrediction

FloatArray = NDArray[np.float64]

#: m a frame must move before the skill is predicted again (perception's own noise is ~2 mm)
REPLAN_TRANSLATION = 0.005
#: rad a frame must turn before the skill is predicted again
REPLAN_ROTATION = float(np.deg2rad(3.0))


@dataclass(frozen=True)
class FrameChange:
    """How far frame ``index`` is from the pose the current plan used."""

    index: int
    translation: float  # m
    rotation: float  # rad


def frame_changes(planned: ArrayLike, observed: ArrayLike) -> list[FrameChange]:
    """Each frame's translation and rotation between ``planned`` and ``observed`` (both (P, 7))."""
    a = check_frame_poses(planned, what="planned frames")
    b = check_frame_poses(observed, len(a), what="observed frames")
    return [
        FrameChange(i, float(np.linalg.norm(b[i, :3] - a[i, :3])), float(quat_angle(a[i, 3:], b[i, 3:])))
        for i in range(len(a))
    ]


def frames_for_replan(planned: ArrayLike, observed: ArrayLike, held: Collection[int] = ()) -> FloatArray:
    """The frames to predict with: ``observed``, except the ``held`` frames, which keep ``planned``."""
    a = check_frame_poses(planned, what="planned frames")
    b = check_frame_poses(observed, len(a), what="observed frames").copy()
    for i in held:
        if not 0 <= int(i) < len(a):
            raise SkillError(f"held frame index {i} out of range; the skill has {len(a)} frame(s)")
        b[int(i)] = a[int(i)]
    return b


def needs_replan(
    planned: ArrayLike,
    observed: ArrayLike,
    held: Collection[int] = (),
    translation: float = REPLAN_TRANSLATION,
    rotation: float = REPLAN_ROTATION,
) -> list[FrameChange]:
    """The frames (not held) that moved beyond the thresholds; empty when the plan stands."""
    skip = {int(i) for i in held}
    return [
        c
        for c in frame_changes(planned, observed)
        if c.index not in skip and (c.translation > translation or c.rotation > rotation)
    ]


@dataclass
class Replan:
    """A re-prediction: the whole new prediction (same phase grid as the plan's) and where the
    motion stands in it. ``tail_*`` is the part still ahead, starting exactly at ``s_now``."""

    prediction: TrajectoryPrediction
    frames: FloatArray
    s_now: float

    @property
    def tail(self) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Phase (n,), poses (n, 7) and gripper (n,) from ``s_now`` to the end."""
        p = self.prediction
        s = p.s
        k = int(np.searchsorted(s, self.s_now, side="right"))
        if k >= len(s):
            return s[-1:], p.poses[-1:], p.gripper[-1:]
        pos0 = np.array([np.interp(self.s_now, s, p.poses[:, j]) for j in range(3)])
        # orientation at s_now: the neighbour sample's (within one grid step; the robot blends)
        q0 = p.poses[max(k - 1, 0), 3:]
        return (
            np.r_[self.s_now, s[k:]],
            np.vstack([np.r_[pos0, q0], p.poses[k:]]),
            np.r_[p.gripper[max(k - 1, 0)], p.gripper[k:]],
        )


def predict_from_phase(
    skill: TPKMP,
    s_now: float,
    planned: ArrayLike,
    observed: ArrayLike,
    held: Collection[int] = (),
) -> Replan:
    """The skill predicted again with the ``observed`` frames (``held`` ones kept as ``planned``),
    for the motion from phase ``s_now`` (0 start .. 1 end) on; same phase grid as the plan."""
    if not (np.isfinite(s_now) and 0.0 <= float(s_now) <= 1.0):
        raise SkillError(f"the phase must lie in [0, 1], got {s_now}")
    frames = frames_for_replan(planned, observed, held)
    return Replan(skill.predict(frames), frames, float(s_now))
