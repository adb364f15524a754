"""The closed loop in one process: the skill's frames followed while the robot executes.

Why: a skill is predicted from the scene at the request; an object pushed while the robot is on
its way would be missed by a motion planned for where it was. Here, every ``period`` seconds of
the robot's time, the frames of the skill's objects are read from a ``track`` function (in the
physics test: the simulator's true poses, *ground-truth tracking*; over the bus it is
perception's tracking), and when one that the robot does not hold moved beyond the threshold
the skill is predicted again from the current phase
(:func:`services.skills.replan.predict_from_phase`), the reference is blended into the new one
within the limits (:func:`services.robot.replan.blend_reference`), checked by the robot's safety
checks from the switch on and swapped in (:meth:`services.robot.arm.Robot.prepare_reference`,
:meth:`~services.robot.arm.Robot.swap_reference`).

Held objects: when the gripper closes, the skill's object nearest the hand (within
:data:`GRASP_RADIUS`) is held; its frame is excluded from then on, for the rest of the execution.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

#: m: an object of the skill whose frame origin is this near the hand when the gripper closes is held
GRASP_RADIUS = 0.12


@dataclass
class LoopStats:
    """What the loop did: re-plans taken, their latency (frame read → reference swapped), refusals."""

    observations: int = 0
    replans: int = 0
    latencies_ms: list[float] = field(default_factory=list)
    blend_s: list[float] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    held: list[str] = field(default_factory=list)


class ClosedLoop:
    """Follows ``objects``' frames during the robot's running execution (see the module docstring).

    ``pred`` is the prediction the execution was made from, ``frames`` the frames it used,
    ``exec_points`` the number of samples of the executable trajectory sent (the robot may have
    put an approach in front of it), ``track`` returns the objects' current poses by name (a
    missing object is a lost track: the plan stands)."""

    def __init__(
        self,
        robot: Any,
        skill: Any,
        objects: Sequence[str],
        frames: FloatArray,
        pred: Any,
        exec_points: int,
        track: Callable[[], Mapping[str, FloatArray]],
        period: float = 0.1,
    ) -> None:
        from services.robot.replan import phase_along

        self.robot = robot
        self.skill = skill
        self.objects = tuple(objects)
        self.planned = np.asarray(frames, float).copy()
        self.old_poses = np.asarray(pred.poses, float).copy()
        self.s = np.asarray(pred.s, float)
        ref = robot.reference
        if ref is None:
            raise RuntimeError("the closed loop follows a running execution; none runs")
        self.current = ref.traj
        self.phase = phase_along(self.current.poses, self.s, self.old_poses, len(self.current.t) - exec_points)
        self.track = track
        self.period = float(period)
        self.held: set[int] = set()
        self._next = 0.0
        self.stats = LoopStats()

    def _update_held(self, tt: float) -> None:
        ref = self.robot.reference
        if ref is None or ref.gripper(tt) >= 0.5:
            return
        ee = self.robot.state.ee_pose[:3]
        d = np.linalg.norm(self.planned[:, :3] - ee, axis=1)
        for i in np.flatnonzero(d < GRASP_RADIUS):
            if int(i) not in self.held:
                self.held.add(int(i))
                self.stats.held.append(self.objects[int(i)])

    def tick(self) -> None:
        """Called every control cycle; acts every ``period`` s of the execution's time."""
        tt = self.robot.execution_time
        if tt is None or tt < self._next:
            return
        self._next = tt + self.period
        self._update_held(tt)
        t0 = time.perf_counter()
        poses = self.track()
        self.stats.observations += 1
        if any(o not in poses for o in self.objects):
            return  # a lost track: the plan stands
        from services.skills.scene_frames import frames_from_poses

        observed = frames_from_poses(self.objects, poses, what="the tracked scene")
        self.replan_if_moved(observed, tt, t0)

    def replan_if_moved(self, observed: FloatArray, tt: float, t0: float | None = None) -> bool:
        """Re-predict, blend, check and swap when a frame not held moved; True when swapped."""
        from services.robot.records import ExecutionRejected
        from services.robot.replan import BlendError, blend_reference
        from services.skills.replan import needs_replan, predict_from_phase

        start = time.perf_counter() if t0 is None else t0
        if not needs_replan(self.planned, observed, self.held):
            return False
        k = min(int(np.searchsorted(self.current.t, tt)), len(self.phase) - 1)
        replan = predict_from_phase(self.skill, float(self.phase[k]), self.planned, observed, self.held)
        try:
            blend = blend_reference(
                self.current, self.phase, tt, self.s, self.old_poses, replan.prediction.poses, self.robot.limits
            )
            sampler = self.robot.prepare_reference(blend.trajectory, tt)
            self.robot.swap_reference(sampler, tt)
        except (BlendError, ExecutionRejected) as exc:
            self.stats.refused.append(str(getattr(exc, "rejection", exc)))
            self.planned = replan.frames  # not again for the same move
            return False
        self.stats.latencies_ms.append((time.perf_counter() - start) * 1000)
        self.stats.blend_s.append(blend.duration)
        self.stats.replans += 1
        self.planned = replan.frames
        self.old_poses = replan.prediction.poses.copy()
        self.current = blend.trajectory
        return True
