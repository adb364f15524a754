"""The arm's behaviour, one control cycle at a time: modes, execution, teaching, stop, e-stop.

:class:`Robot` sits on a :class:`~services.robot.driver.RobotDriver` and is driven by calling
:meth:`Robot.step` once per control cycle (the service does it in its loop; tests do it
directly). It owns no thread and no bus, so every behaviour is testable in simulated time.

Modes (``robot.mode``):

- ``hold`` — Cartesian impedance to the pose captured on entering hold (the default).
- ``zero_gravity`` — the arm floats (teaching); a demonstration may be recording.
- ``executing`` — tracking an accepted trajectory; ends in ``hold`` with a result.
- ``streaming`` — tracking targets sent one by one (:meth:`Robot.stream_target`); when no new
  target arrives for ``stale_after`` seconds the robot holds (``stale targets``).
- ``estop`` — brakes engaged, motors off, every command refused until :meth:`Robot.reset_estop`.

Stop (:meth:`Robot.stop`) engages the brakes until the arm is at rest, then holds there (an
execution is aborted with reason ``stopped``). Both halt the arm within a few control cycles
(tests bound it at 10 ms of simulated time). From another thread, :meth:`Robot.request_estop`
and :meth:`Robot.request_stop` set a thread-safe flag that the very next :meth:`Robot.step`
applies before it computes a torque (whatever loop steps the robot: the service's, a teaching
run's); :meth:`Robot.wait_applied` says when it has been.

An execution is checked in two parts so that the expensive one can run off the control thread:
:meth:`Robot.prepare` (pure: limits, retiming, the approach from a given start state, the
safety checks with IK along the path, the tabulated reference) and :meth:`Robot.start_prepared`
(control thread, instant: refuses when the arm is no longer where the check started from, in
e-stop, or busy). :meth:`Robot.execute` does both at once (tests, the in-process evaluation).
:meth:`Robot.commander_lost` — called when the commanding process's liveliness token
disappears — aborts an execution or stream and holds.

Events the service publishes are appended to ``robot.events`` (drain it each cycle).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.robot.control import (
    CartesianImpedanceController,
    CartesianTarget,
    ImpedanceGains,
    ZeroGravityController,
)
from services.robot.driver import ArmState, RobotDriver
from services.robot.preparation import PreparationMixin
from services.robot.records import (
    DemonstrationRecorder,
    ExecutionRejected,
    ExecutionResult,
    PreparedExecution,
    RecordedDemonstration,
    RobotError,
    RobotEvent,
    _Execution,
)
from services.robot.replan import Window, tabulate_switch, window_of
from services.robot.safety import (
    Rejection,
    SafetyLimits,
    check_trajectory,
)
from services.robot.trajectory import (
    QUATERNION_NORM_TOLERANCE,
    Trajectory,
    TrajectorySampler,
)
from shared.geometry import quat_to_matrix

FloatArray = NDArray[np.float64]

MODES = ("hold", "zero_gravity", "executing", "streaming", "estop")
SETTLE_AFTER_S = 0.3  # s the executor keeps tracking the final pose before it reports
ABORT_TRACKING_ERROR = 0.05  # m: larger deviation during execution means a collision → abort
REST_SPEED = 0.002  # m/s: below this the arm counts as halted
#: how far the arm may have moved between the start of a trajectory's check and its start
#: (the approach was planned from there) before the check is void
START_TOLERANCE = 0.002  # m of the end-effector
START_TOLERANCE_Q = 0.01  # rad of any joint


class Robot(PreparationMixin):
    """Modes, safety and control on one driver; see the module docstring."""

    def __init__(
        self,
        driver: RobotDriver,
        gains: ImpedanceGains | None = None,
        limits: SafetyLimits | None = None,
        posture: ArrayLike | None = None,
        stale_after: float = 0.2,
    ) -> None:
        self.driver = driver
        self.limits = limits or SafetyLimits()
        s = driver.state()
        self.impedance = CartesianImpedanceController(gains, posture=s.q if posture is None else posture)
        self.zero_g = ZeroGravityController()
        self.stale_after = stale_after
        self.events: list[RobotEvent] = []
        self.mode = "hold"
        self._hold = self._target_from_pose(s.ee_pose)
        self._execution: _Execution | None = None
        self._stream: tuple[CartesianTarget, float] | None = None
        self._stream_commander: str | None = None
        self._stopping = False
        self._stop_started = 0.0
        self.recorder: DemonstrationRecorder | None = None
        self.last_result: ExecutionResult | None = None
        self.estop_count = 0
        self.state: ArmState = s
        self.on_cycle: Callable[[Robot], None] | None = None
        # requests from other threads, applied at the start of the next step
        self._requests = threading.Condition()
        self.estop_requested = 0  # count of e-stop requests (a sequence number)
        self.estop_applied = 0
        self._estop_source = "unknown"
        self.stop_requested = 0
        self.stop_applied = 0

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def _target_from_pose(pose: ArrayLike) -> CartesianTarget:
        p = np.asarray(pose, dtype=np.float64)
        return CartesianTarget(position=p[:3].copy(), rotation=quat_to_matrix(p[3:]))

    def _set_mode(self, mode: str, reason: str = "") -> None:
        if mode != self.mode:
            self.events.append(RobotEvent("mode", {"mode": mode, "previous": self.mode, "reason": reason}))
        self.mode = mode

    @property
    def estop_pending(self) -> bool:
        """An e-stop was requested and the next step has not applied it yet."""
        return self.estop_requested > self.estop_applied

    def _refuse_in_estop(self) -> None:
        if self.mode == "estop" or self.estop_pending:
            raise RobotError("e-stop is active; reset it first")

    def _enter_hold(self, reason: str = "") -> None:
        self._hold = self._target_from_pose(self.driver.state().ee_pose)
        self._set_mode("hold", reason)

    def _finish_execution(self, ok: bool, reason: str) -> None:
        ex = self._execution
        if ex is None:
            return
        err = np.asarray(ex.errors) if ex.errors else np.zeros(1)
        res = ExecutionResult(
            ex.id,
            ok,
            reason,
            self.state.t - ex.t0,
            float(np.sqrt(np.mean(err**2))),
            float(err.max()),
            float(err[-1]),
        )
        self.last_result = res
        self._execution = None
        self.events.append(RobotEvent("execution_finished", res.__dict__.copy()))

    # -- commands ----------------------------------------------------------------------------
    def set_mode(self, mode: str) -> None:
        """Switch to ``hold`` or ``zero_gravity`` (other modes are entered by their commands)."""
        if mode not in ("hold", "zero_gravity"):
            raise RobotError(f"mode {mode!r} cannot be set directly; use hold or zero_gravity")
        self._refuse_in_estop()
        if self._execution is not None:
            self._finish_execution(False, f"mode changed to {mode}")
        self._stream = None
        if mode == "hold":
            self._enter_hold("requested")
        else:
            self._set_mode("zero_gravity", "requested")

    def set_gripper(self, opening: float) -> None:
        self._refuse_in_estop()
        if not np.isfinite(opening) or not 0.0 <= opening <= 1.0:
            raise RobotError(f"gripper opening must be within 0..1, got {opening}")
        self.driver.command_gripper(float(opening))

    def _refuse_busy(self) -> None:
        if self.mode == "estop" or self.estop_pending:
            raise ExecutionRejected(Rejection("estop", "e-stop is active; reset it first"))
        if self._execution is not None:
            raise ExecutionRejected(Rejection("busy", f"execution {self._execution.id} is still running"))
        if self.recorder is not None:
            raise ExecutionRejected(Rejection("busy", f"demonstration {self.recorder.demo_id} is recording"))

    def start_prepared(self, prep: PreparedExecution) -> str:
        """Start a prepared execution (control thread, instant); refused (``moved``) when the arm
        is no longer where the check started from, since the approach was planned from there."""
        self._refuse_busy()
        s = self.driver.state()
        dq = float(np.max(np.abs(s.q - prep.q_start)))
        dx = float(np.linalg.norm(s.ee_pose[:3] - prep.ee_start[:3]))
        if dq > START_TOLERANCE_Q or dx > START_TOLERANCE:
            raise ExecutionRejected(
                Rejection(
                    "moved",
                    f"the arm moved {dx * 1000:.1f} mm ({np.degrees(dq):.2f}° at a joint) since the "
                    "trajectory was checked",
                )
            )
        self._stream = None
        self._execution = _Execution(prep.id, prep.sampler, s.t, prep.commander)
        self._set_mode("executing", f"execution {prep.id}")
        self.events.append(
            RobotEvent(
                "execution_started",
                {"execution_id": prep.id, "duration": prep.trajectory.duration, "commander": prep.commander},
            )
        )
        return prep.id

    def execute(
        self,
        t: ArrayLike,
        poses: ArrayLike,
        gripper: ArrayLike | None = None,
        commander: str | None = None,
        execution_id: str | None = None,
        retime: bool = False,
    ) -> str:
        """Check and start a trajectory; returns its id or raises :class:`ExecutionRejected`.

        ``retime`` slows the trajectory down locally where it exceeds the speed or acceleration
        limits (:func:`services.robot.trajectory.retime`) before it is checked; without it a too
        fast trajectory is rejected. Runs :meth:`prepare` in the calling thread (the bus
        service prepares in a worker thread instead and only calls :meth:`start_prepared`).
        """
        self._refuse_busy()
        return self.start_prepared(self.prepare(t, poses, gripper, commander, execution_id, retime))

    # -- a new reference while executing (services.robot.replan) ----------------------------
    @property
    def execution_time(self) -> float | None:
        """s into the running execution's reference (``None`` when none runs)."""
        ex = self._execution
        return None if ex is None else float(self.driver.state().t - ex.t0)

    @property
    def reference(self) -> TrajectorySampler | None:
        """The reference the running execution follows (``None`` when none runs)."""
        return None if self._execution is None else self._execution.sampler

    def prepare_reference(
        self,
        traj: Trajectory,
        t_switch: float,
        start: ArmState | None = None,
        kinematics: Any = None,
        tolerance: float = 0.002,
        window: Window | None = None,
    ) -> TrajectorySampler:
        """Check a new reference for the running execution from ``t_switch`` on (pure: may run
        off the control thread) and tabulate it; raises :class:`ExecutionRejected`.

        The new reference must agree with the one followed up to ``t_switch`` (within
        ``tolerance`` m at the switch: a blend, :func:`services.robot.replan.blend_reference`)
        and pass the safety checks from there, IK warm-started from the arm's configuration.
        ``window``: its splines from shortly before the switch (the blend's), else built here."""
        ex = self._execution
        if ex is None:
            raise ExecutionRejected(Rejection("cancelled", "no execution is running to take a new reference"))
        win = window if window is not None else window_of(traj, t_switch)
        new_sampler = tabulate_switch(ex.sampler, win, t_switch, self.driver.dt)
        old, new = ex.sampler.target(t_switch), new_sampler.target(t_switch)
        jump = float(np.linalg.norm(new.position - old.position))
        if jump > tolerance:
            raise ExecutionRejected(
                Rejection(
                    "moved",
                    f"the new reference is {jump * 1000:.1f} mm from the current one at the switch "
                    f"(t = {t_switch:.2f} s); it must start where the arm is headed",
                )
            )
        s = self.driver.state() if start is None else start
        kin = self.driver if kinematics is None else kinematics
        rejection = check_trajectory(
            win.sampler.traj, kin, s.q, self.limits, from_time=t_switch - win.start, sampler=win.sampler
        )
        if rejection is not None:
            if rejection.time is not None:
                rejection = Rejection(rejection.code, rejection.reason, rejection.time + win.start)
            raise ExecutionRejected(rejection)
        return new_sampler

    def swap_reference(
        self, sampler: TrajectorySampler, t_switch: float, execution_id: str | None = None
    ) -> None:
        """Control thread, instant: the running execution follows ``sampler`` from now on.

        Refused when no execution (or another one) runs, or when the arm is already past
        ``t_switch`` (the blend would start with a jump)."""
        ex = self._execution
        if ex is None or (execution_id is not None and ex.id != execution_id):
            raise ExecutionRejected(
                Rejection("cancelled", "the execution the new reference was made for ended")
            )
        now = float(self.driver.state().t - ex.t0)
        if now > t_switch + 0.5 * self.driver.dt:
            raise ExecutionRejected(
                Rejection(
                    "expired",
                    f"the arm is {now - t_switch:.3f} s past the switch at {t_switch:.2f} s; plan again",
                )
            )
        ex.sampler = sampler
        self.events.append(
            RobotEvent(
                "reference_replaced",
                {"execution_id": ex.id, "t_switch": float(t_switch), "duration": sampler.duration},
            )
        )

    def stream_target(
        self, pose: ArrayLike, gripper: float | None = None, commander: str | None = None
    ) -> None:
        """Track one streamed target pose (safety box checked); hold if none follows in ``stale_after`` s."""
        self._refuse_in_estop()
        if self._execution is not None:
            raise RobotError("an execution is running")
        p = np.asarray(pose, dtype=np.float64).reshape(7)
        if not np.all(np.isfinite(p)):
            raise RobotError("target pose contains NaN")
        qn = float(np.linalg.norm(p[3:]))
        if abs(qn - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise RobotError(f"target quaternion has norm {qn:.4g}, not a unit quaternion")
        p[3:] /= qn
        lo, hi = np.asarray(self.limits.workspace_min), np.asarray(self.limits.workspace_max)
        if np.any(p[:3] < lo) or np.any(p[:3] > hi):
            raise RobotError(f"target {np.round(p[:3], 3).tolist()} is outside the workspace")
        if np.linalg.norm(p[:3] - self.driver.state().ee_pose[:3]) > 0.05:
            raise RobotError(
                "streamed target more than 5 cm from the end-effector; send an execution instead"
            )
        self._stream = (self._target_from_pose(p), self.driver.state().t)
        self._stream_commander = commander
        if gripper is not None:
            self.set_gripper(gripper)
        self._set_mode("streaming", "target received")

    def stop(self) -> None:
        """Halt now (brakes until at rest), then hold; aborts an execution with reason ``stopped``."""
        if self.mode == "estop":
            return
        self._finish_execution(False, "stopped")
        self._stream = None
        self._stopping = True
        self._stop_started = self.driver.state().t
        self.driver.set_brakes(True)
        self._set_mode("hold", "stop")

    def request_estop(self, source: str = "unknown") -> int:
        """Thread-safe: the next :meth:`step` applies an e-stop first thing. Until then every
        command is refused as if the e-stop were active. Returns its sequence number."""
        with self._requests:
            self._estop_source = source
            self.estop_requested += 1
            return self.estop_requested

    def request_stop(self) -> int:
        """Thread-safe: the next :meth:`step` applies :meth:`stop` first thing."""
        with self._requests:
            self.stop_requested += 1
            return self.stop_requested

    def wait_applied(
        self, kind: str, seq: int, timeout: float, give_up: Callable[[], bool] | None = None
    ) -> bool:
        """Wait (another thread) until request ``seq`` of ``kind`` (``estop``/``stop``) has been
        applied by a step; ``give_up`` is polled every millisecond (e.g. the loop is busy)."""
        deadline = time.monotonic() + timeout
        with self._requests:
            while True:
                done = (self.estop_applied if kind == "estop" else self.stop_applied) >= seq
                left = deadline - time.monotonic()
                if done or left <= 0 or (give_up is not None and give_up()):
                    return done
                self._requests.wait(min(left, 0.001))

    def _apply_requests(self) -> None:
        """Apply e-stop / stop requested from other threads (the start of every step)."""
        if self.estop_requested == self.estop_applied and self.stop_requested == self.stop_applied:
            return
        with self._requests:
            estop, stop = self.estop_requested, self.stop_requested
            source = self._estop_source
        if estop > self.estop_applied:
            self.estop(source)
        elif stop > self.stop_applied:
            self.stop()
        with self._requests:
            self.estop_applied, self.stop_applied = estop, stop
            self._requests.notify_all()

    def estop(self, source: str = "unknown") -> None:
        """Emergency stop: brakes on, motors off, commands refused until :meth:`reset_estop`."""
        self.driver.set_brakes(True)
        self.driver.command_torque(np.zeros(7))
        self._finish_execution(False, "estop")
        self._stream = None
        self.estop_count += 1
        if self.mode != "estop":
            self.events.append(RobotEvent("estop", {"source": source, "t": self.driver.state().t}))
        self._set_mode("estop", f"e-stop from {source}")

    def reset_estop(self) -> None:
        if self.mode != "estop":
            return
        self.driver.set_brakes(False)
        self._enter_hold("e-stop reset")

    def commander_lost(self, commander: str) -> bool:
        """The process ``commander`` is gone: abort what it commanded and hold. True if anything stopped."""
        hit = False
        if self._execution is not None and self._execution.commander == commander:
            self._finish_execution(False, "commander lost")
            hit = True
        if self._stream is not None and self._stream_commander == commander:
            self._stream = None
            hit = True
        if hit:
            self._enter_hold("commander lost")
        return hit

    # -- teaching ----------------------------------------------------------------------------
    def start_demonstration(
        self,
        task: str,
        scene: dict[str, FloatArray],
        ground_truth: bool,
        metadata: dict[str, Any] | None = None,
    ) -> str:
        self._refuse_in_estop()
        if self.recorder is not None:
            raise RobotError(f"demonstration {self.recorder.demo_id} is already recording")
        if self._execution is not None:
            raise RobotError("an execution is running")
        self.set_mode("zero_gravity")
        self.recorder = DemonstrationRecorder(task, scene, ground_truth, metadata=metadata)
        self.events.append(RobotEvent("demo_started", {"demo_id": self.recorder.demo_id, "task": task}))
        return self.recorder.demo_id

    def pause_demonstration(self, paused: bool = True) -> None:
        if self.recorder is None:
            raise RobotError("no demonstration is recording")
        self.recorder.paused = paused
        self.events.append(
            RobotEvent("demo_paused" if paused else "demo_resumed", {"demo_id": self.recorder.demo_id})
        )

    def stop_demonstration(self, cancel: bool = False) -> RecordedDemonstration | None:
        """End the demonstration (hold); returns it, or ``None`` when cancelled."""
        if self.recorder is None:
            raise RobotError("no demonstration is recording")
        rec, self.recorder = self.recorder, None
        if self.mode == "zero_gravity":
            self._enter_hold("demonstration ended")
        if cancel:
            self.events.append(RobotEvent("demo_cancelled", {"demo_id": rec.demo_id}))
            return None
        demo = rec.finish()
        self.events.append(RobotEvent("demo_recorded", {"demo_id": demo.demo_id, "demonstration": demo}))
        return demo

    # -- the control cycle -------------------------------------------------------------------
    def step(self) -> None:
        """One control cycle: compute and send torques, advance the driver, record."""
        self._apply_requests()
        drv = self.driver
        s = drv.state()
        self.state = s
        if self.mode == "estop":
            drv.command_torque(np.zeros(7))
        elif self._stopping:
            drv.command_torque(np.zeros(7))
            if np.linalg.norm(s.ee_twist[:3]) < REST_SPEED and s.t - self._stop_started > 0.02:
                drv.set_brakes(False)
                self._stopping = False
                self._hold = self._target_from_pose(s.ee_pose)
        elif self.mode == "zero_gravity":
            drv.command_torque(self.zero_g.torque(s.dq))
        else:
            dyn = drv.dynamics()
            target = self._hold
            if self.mode == "executing" and self._execution is not None:
                ex = self._execution
                tt = s.t - ex.t0
                target = ex.sampler.target(tt)
                drv.command_gripper(ex.sampler.gripper(tt))
                err = float(np.linalg.norm(target.position - dyn.ee_pos))
                ex.errors.append(err)
                frac = min(tt / max(ex.sampler.duration, 1e-9), 1.0)
                if frac - ex.last_progress >= 0.05 or (frac >= 1.0 > ex.last_progress):
                    ex.last_progress = frac
                    self.events.append(
                        RobotEvent(
                            "progress", {"execution_id": ex.id, "fraction": frac, "tracking_error": err}
                        )
                    )
                if err > ABORT_TRACKING_ERROR:
                    self._finish_execution(False, f"tracking error {err * 1000:.0f} mm (collision?)")
                    self._enter_hold("tracking error")
                    target = self._hold
                elif tt >= ex.sampler.duration + SETTLE_AFTER_S:
                    final = ex.sampler.target(ex.sampler.duration)
                    self._hold = final
                    self._finish_execution(True, "completed")
                    self._set_mode("hold", "execution completed")
            elif self.mode == "streaming" and self._stream is not None:
                target, t_recv = self._stream
                if s.t - t_recv > self.stale_after:
                    self._stream = None
                    self._enter_hold("stale targets")
                    target = self._hold
            drv.command_torque(self.impedance.torque(dyn, s.q, s.dq, target))
        if self.on_cycle is not None:
            self.on_cycle(self)
        if self.recorder is not None:
            self.recorder.sample(s)
        drv.step()

    def run_for(self, seconds: float) -> None:
        for _ in range(int(round(seconds / self.driver.dt))):
            self.step()
