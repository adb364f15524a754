"""What the arm's behaviour produces and refuses with: results, events, prepared executions,
recorded demonstrations and the robot's errors (split from :mod:`services.robot.arm`, which
uses them; plain records, no behaviour beyond recording samples)."""

from __future__ import annotations

import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from services.robot.driver import ArmState
from services.robot.safety import Rejection
from services.robot.trajectory import Trajectory, TrajectorySampler

FloatArray = NDArray[np.float64]


class RobotError(RuntimeError):
    """A command the robot cannot take in its current state (the message says why)."""


@dataclass
class ExecutionResult:
    execution_id: str
    ok: bool
    reason: (
        str  # "completed" | "stopped" | "estop" | "commander lost" | "stale targets" | "tracking error" ...
    )
    duration: float  # s of simulated time
    rms_error: float  # m over the execution
    max_error: float  # m
    final_error: float  # m at the end


@dataclass
class RobotEvent:
    kind: str  # "execution_started" | "progress" | "execution_finished" | "mode" | "estop" | "demo_*"
    data: dict[str, Any] = field(default_factory=dict)


@dataclass
class _Execution:
    id: str
    sampler: TrajectorySampler
    t0: float
    commander: str | None
    errors: list[float] = field(default_factory=list)
    last_progress: float = -1.0


@dataclass
class PreparedExecution:
    """A trajectory checked and tabulated for the control loop, valid from ``q_start``."""

    id: str
    trajectory: Trajectory  # as it runs: with the approach from the start state
    sampler: TrajectorySampler
    commander: str | None
    q_start: FloatArray
    ee_start: FloatArray


@dataclass
class RecordedDemonstration:
    """One recorded kinesthetic demonstration (100 Hz)."""

    demo_id: str
    task: str
    t: FloatArray  # (N,) s from the start
    poses: FloatArray  # (N, 7)
    gripper: FloatArray  # (N,) commanded opening 0..1
    gripper_width: FloatArray  # (N,) m
    q: FloatArray  # (N, 7)
    dq: FloatArray  # (N, 7)
    scene: dict[str, FloatArray]  # object poses at the start
    scene_ground_truth: bool  # True: from the simulator, not perception
    metadata: dict[str, Any] = field(default_factory=dict)


class DemonstrationRecorder:
    """Samples the arm at a fixed rate (100 Hz) while recording; pause/resume keep one time base."""

    def __init__(
        self,
        task: str,
        scene: dict[str, FloatArray],
        ground_truth: bool,
        rate: float = 100.0,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        self.demo_id = uuid.uuid4().hex[:12]
        self.task = task
        self.scene = {k: np.asarray(v, float).copy() for k, v in scene.items()}
        self.ground_truth = ground_truth
        self.period = 1.0 / rate
        self.metadata = dict(metadata or {})
        self.paused = False
        self._next_t: float | None = None
        self._rows: list[tuple[float, FloatArray, float, float, FloatArray, FloatArray]] = []

    def sample(self, s: ArmState) -> None:
        """Take a sample when one is due; time counts recorded samples, so a pause leaves no gap."""
        if self.paused:
            self._next_t = None  # after resuming, sample at once and continue the time base
            return
        if self._next_t is None or s.t + 1e-9 >= self._next_t:
            self._rows.append(
                (
                    len(self._rows) * self.period,
                    s.ee_pose.copy(),
                    s.gripper_command,
                    s.gripper_width,
                    s.q.copy(),
                    s.dq.copy(),
                )
            )
            self._next_t = (s.t if self._next_t is None else self._next_t) + self.period
            while self._next_t <= s.t:
                self._next_t += self.period

    def __len__(self) -> int:
        return len(self._rows)

    def finish(self) -> RecordedDemonstration:
        if len(self._rows) < 2:
            raise RobotError("the demonstration recorded fewer than 2 samples")
        t, poses, g, gw, q, dq = zip(*self._rows, strict=True)
        return RecordedDemonstration(
            demo_id=self.demo_id,
            task=self.task,
            t=np.asarray(t),
            poses=np.asarray(poses),
            gripper=np.asarray(g),
            gripper_width=np.asarray(gw),
            q=np.asarray(q),
            dq=np.asarray(dq),
            scene=self.scene,
            scene_ground_truth=self.ground_truth,
            metadata=self.metadata,
        )


class ExecutionRejected(RobotError):
    """A trajectory refused before any motion; ``rejection`` carries the code and reason."""

    def __init__(self, rejection: Rejection) -> None:
        super().__init__(str(rejection))
        self.rejection = rejection
