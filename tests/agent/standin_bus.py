"""Stand-in perception, skill engine and robot on a real bus, in the test process.

The agent's tests drive ``skillweave agent`` / ``skillweave say`` / :class:`BusPort` against
these queryables and check what they were asked; the robot can be told how the next motion
ends (finish, abort, reject, silence, death).
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from shared.bus import Bus
from shared.messages import (
    CaptureRequest,
    ExecuteReply,
    ExecuteRequest,
    ExecutionAborted,
    ExecutionFinished,
    ExecutionProgress,
    ExecutionRejected,
    ExecutionStarted,
    ModeRequest,
    PredictReply,
    PredictRequest,
    Reply,
    RobotState,
    Scene,
    SceneReply,
    StopRequest,
    ToolCallMade,
    Trajectory,
)

from .conftest import make_scene


class StandInServices:
    """Perception, the skill engine and the robot, in the test process.

    ``outcome`` says how the stand-in robot ends the next motion it accepts, as the real one
    would: ``finish`` (``ExecutionFinished`` after ``finish_after`` s), ``abort``
    (``ExecutionAborted``), ``reject`` (refused at once: ``ok=False`` with reasons and an
    ``ExecutionRejected`` event), ``too_fast`` (refused for its acceleration unless the request
    asks the robot to retime it), ``silent`` (accepted, then never a word) or ``die`` (its
    liveliness token, held by ``robot_bus``, disappears mid-motion). ``slow_progress``: publish
    advancing ``robot/progress`` for that many seconds before finishing (a robot slower than
    wall time). ``duration``: the predicted trajectory's; ``robot_duration``: what the robot
    announces in ``ExecutionStarted`` (its retiming).
    """

    def __init__(self, bus: Bus, robot_bus: Bus | None = None) -> None:
        self.log: list[tuple[str, Any]] = []
        self.predicted: list[PredictRequest] = []  # the skill engine's requests, as they came
        self.events: list[ToolCallMade] = []
        self.bus = bus
        self.robot_bus = robot_bus
        self.outcome = "finish"
        self.finish_after = 0.3
        self.slow_progress = 0.0
        self.duration = 5.0
        self.robot_duration: float | None = None
        self.retimed: list[bool] = []  # ExecuteRequest.retime of each motion asked for
        k = bus.keys
        bus.queryable(k.perception_capture, CaptureRequest, self.capture)
        bus.queryable(k.skills_predict, PredictRequest, self.predict)
        bus.queryable(k.robot_execute, ExecuteRequest, self.execute)
        bus.queryable(k.robot_mode, ModeRequest, self.set_mode)
        bus.queryable(k.robot_stop, StopRequest, self.stop_robot)
        self.mode: Any = "hold"  # the RobotState mode the stand-in reports (tests set "estop")
        self._stop = threading.Event()
        threading.Thread(target=self._publish_state, daemon=True).start()
        bus.subscribe(k.event("ToolCallMade"), ToolCallMade, self.events.append)

    def capture(self, req: CaptureRequest) -> SceneReply:
        self.log.append(("capture", req.include_image))
        return SceneReply(
            scene=Scene(
                stamp=time.time(), objects=make_scene("cracker_box", "master_chef_can", "potted_meat_can")
            )
        )

    def trajectory(self) -> Trajectory:
        n = 50
        t = np.linspace(0, self.duration, n)
        pose = np.tile([0.5, 0.0, 0.3, 0, 0, 0, 1.0], (n, 1))
        return Trajectory(t=t, pose=pose, gripper=np.ones(n))

    def predict(self, req: PredictRequest) -> PredictReply:
        self.log.append(("predict", (req.skill, [f.name for f in req.objects])))
        self.predicted.append(req)
        return PredictReply(trajectory=self.trajectory())

    def execute(self, req: ExecuteRequest) -> ExecuteReply:
        self.log.append(("execute", (req.skill, len(req.trajectory.t), req.commander)))
        self.retimed.append(req.retime)
        ex = req.execution_id
        if self.outcome == "reject" or (self.outcome == "too_fast" and not req.retime):
            why = (
                "acceleration: peak acceleration 3.26 m/s² exceeds the limit 3.0 m/s² (at t = 10.81 s)"
                if self.outcome == "too_fast"
                else "workspace: pose 3 is 0.21 m outside the workspace box"
            )
            self.bus.emit(ExecutionRejected(execution_id=ex, reasons=[why]))
            return ExecuteReply(ok=False, error=why, execution_id=ex, reasons=[why])
        duration = self.robot_duration if self.robot_duration is not None else self.duration
        self.bus.emit(ExecutionStarted(execution_id=ex, skill=req.skill, duration=duration, n_points=50))
        # like the robot: accept now, report the outcome as an event when the motion is done
        threading.Thread(target=self._run_motion, args=(ex,), daemon=True).start()
        return ExecuteReply(execution_id=ex)

    def _run_motion(self, ex: str) -> None:
        try:
            self._motion(ex)
        except Exception:  # noqa: BLE001 - the bus closes at teardown while a motion "runs"
            return

    def _motion(self, ex: str) -> None:
        if self.outcome == "silent":
            return
        if self.outcome == "die":
            time.sleep(0.5)
            assert self.robot_bus is not None
            self.robot_bus.close()  # its token goes with it: what kill -9 of the robot looks like
            return
        t0 = time.monotonic()
        while time.monotonic() - t0 < self.slow_progress:
            frac = min(1.0, (time.monotonic() - t0) / self.slow_progress)
            self.bus.publish(
                self.bus.keys.robot_progress,
                ExecutionProgress(execution_id=ex, fraction=frac, tracking_error_mm=1.0, t_sim=0.0),
            )
            time.sleep(0.1)
        time.sleep(self.finish_after)
        if self.outcome == "abort":
            self.bus.emit(ExecutionAborted(execution_id=ex, reason="tracking error 41 mm > 30 mm"))
        else:
            self.bus.emit(
                ExecutionFinished(execution_id=ex, rms_error_mm=1.5, max_error_mm=4.0, duration=5.0)
            )

    def stop_robot(self, req: StopRequest) -> Reply:
        self.log.append(("stop", req.reason))
        return Reply()

    def set_mode(self, req: ModeRequest) -> Reply:
        self.log.append(("mode", req.mode))
        return Reply()

    def _publish_state(self) -> None:
        while not self._stop.wait(0.05):  # the robot's state stream, 20 Hz here
            try:
                self.bus.publish(
                    self.bus.keys.robot_state,
                    RobotState(
                        t_sim=time.time(),
                        q=np.zeros(7),
                        dq=np.zeros(7),
                        tau=np.zeros(7),
                        ee_pose=np.array([0.5, 0, 0.4, 0, 0, 0, 1.0]),
                        gripper=1.0,
                        mode=self.mode,
                    ),
                )
            except Exception:  # noqa: BLE001 - the bus closes at teardown
                return

    def verbs(self) -> list[str]:
        return [v for v, _ in self.log]
