"""The robot's state stream and events on the bus (split from :mod:`services.robot.service`).

A mixin of :class:`~services.robot.service.RobotService`: every control cycle's due
:class:`RobotState` (100 Hz of the driver's clock) and the :class:`~services.robot.arm.Robot`'s
events turned into bus messages (progress, execution outcomes, e-stop); the backend hears of
each state (the simulation refreshes its object snapshot) and of each execution's end.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING, Any

import numpy as np

from shared.messages import (
    EpisodeStopped,
    EStopTriggered,
    ExecutionAborted,
    ExecutionFinished,
    ExecutionProgress,
    RobotState,
)

if TYPE_CHECKING:
    from services.robot.arm import Robot, RobotEvent
    from services.robot.backend import RobotBackend
    from services.robot.driver import RobotDriver
    from shared.bus import Bus

log = logging.getLogger("skillweave.robot")

_MODE_NAMES = {
    "hold": "hold",
    "zero_gravity": "zero_gravity",
    "executing": "execute",
    "streaming": "execute",
    "estop": "estop",
}


class PublishingMixin:
    """``robot/state``, ``robot/progress`` and the robot's events."""

    # provided by RobotService (the attributes this mixin works with)
    bus: Bus
    robot: Robot
    driver: RobotDriver
    backend: RobotBackend
    states_published: int
    _latest_state: RobotState | None
    _episode: dict[str, Any] | None
    _exec_episode: dict[str, str]
    _announced: set[str]

    def _announced_episode(self, execution_id: str) -> str | None:
        """The running execution's episode, once its ``EpisodeStarted`` has been emitted."""
        ep = self._exec_episode.get(execution_id)
        return ep if ep in self._announced else None

    def _publish_state(self) -> None:
        s = self.robot.state
        mode = _MODE_NAMES.get(self.robot.mode, "hold")
        if self.robot.recorder is not None:
            mode = "teach"
        ex = self.robot._execution
        msg = RobotState(
            t_sim=s.t,
            q=s.q,
            dq=s.dq,
            tau=s.tau,
            ee_pose=s.ee_pose,
            gripper=float(np.clip(s.gripper_width / 0.08, 0.0, 1.0)),
            mode=mode,  # type: ignore[arg-type]
            execution_id=ex.id if ex is not None else None,
            episode_id=self._episode["id"] if self._episode else self._announced_episode(ex.id if ex else ""),
        )
        self.bus.publish(self.bus.keys.robot_state, msg, drop_if_congested=True)
        self._latest_state = msg
        self.states_published += 1
        self.backend.state_published()

    def _drain_events(self) -> None:
        events, self.robot.events = self.robot.events, []
        for ev in events:
            try:
                self._publish_event(ev)
            except Exception:  # noqa: BLE001 - a bad event must not stop the arm
                log.exception("could not publish %s", ev.kind)

    def _publish_event(self, ev: RobotEvent) -> None:
        d = ev.data
        if ev.kind == "progress":
            self.bus.publish(
                self.bus.keys.robot_progress,
                ExecutionProgress(
                    execution_id=d["execution_id"],
                    fraction=float(d["fraction"]),
                    tracking_error_mm=float(d["tracking_error"]) * 1000,
                    t_sim=self.driver.time,
                ),
                drop_if_congested=True,
            )
        elif ev.kind == "execution_started":
            pass  # published by the execute handler (it knows the skill and point count)
        elif ev.kind == "execution_finished":
            if d["ok"]:
                self.bus.emit(
                    ExecutionFinished(
                        execution_id=d["execution_id"],
                        rms_error_mm=d["rms_error"] * 1000,
                        max_error_mm=d["max_error"] * 1000,
                        duration=d["duration"],
                    )
                )
            else:
                self.bus.emit(ExecutionAborted(execution_id=d["execution_id"], reason=d["reason"]))
            self.backend.execution_ended(d["execution_id"], bool(d["ok"]))
            ep = self._exec_episode.pop(d["execution_id"], None)
            self._announced.discard(ep or "")
            if ep is not None:
                outcome: Any = "completed" if d["ok"] else "aborted"
                self.bus.emit(EpisodeStopped(episode_id=ep, outcome=outcome, reason=d["reason"]))
                if self._episode and self._episode["id"] == ep:
                    self._episode = None
        elif ev.kind == "estop":
            self.bus.emit(EStopTriggered(source=str(d.get("source", "unknown")), reason="e-stop"))
        elif ev.kind == "mode":
            log.info("mode %s -> %s (%s)", d["previous"], d["mode"], d["reason"])
