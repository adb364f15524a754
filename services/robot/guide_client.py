"""The client side of ``robot/guide``: what every guiding device needs from the bus.

A device (the keyboard of ``skillweave robot guide``, a scripted path, a viewer's mouse) pushes
the arm with :class:`~shared.messages.GuideRequest` s streamed at ≥ 20 Hz (the robot's hand lets
go 0.1 s after the last, :mod:`services.robot.guiding`), watches the arm on ``robot/state`` and
drives the demonstration with the robot's own verbs (``robot/teach`` start, pause, resume, stop,
cancel, gripper_open, gripper_close; ``robot/mode`` for teaching mode outside a recording).
No simulator here: a device that plans from the simulator lives in ``services.sim``.
"""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from shared.bus import Bus, BusError, NoResponder
from shared.messages import GuideReply, GuideRequest, ModeRequest, Reply, RobotState, Scene, TeachRequest


class GuideError(Exception):
    """The robot refused or did not answer (the message says why, for the person)."""


class GuideClient:
    """Pushes, state and demonstration verbs over one :class:`Bus` (the caller's)."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self._state: RobotState | None = None
        self._cond = threading.Condition()
        self.pushes = 0
        self._sub = bus.subscribe(bus.keys.robot_state, RobotState, self._on_state, queue_size=10)

    def _on_state(self, s: RobotState) -> None:
        with self._cond:
            self._state = s
            self._cond.notify_all()

    @property
    def latest(self) -> RobotState | None:
        """The last state received (None before the first), without waiting."""
        return self._state

    def state(self, timeout: float = 3.0, newer_than: float | None = None) -> RobotState:
        """The latest robot state (one newer than ``newer_than`` s of robot time, if given)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while self._state is None or (newer_than is not None and self._state.t_sim <= newer_than):
                left = deadline - time.monotonic()
                if left <= 0:
                    raise GuideError(
                        f"no robot state within {timeout:.0f} s (is `skillweave robot` running?)"
                    )
                self._cond.wait(left)
            return self._state

    def push(
        self, *, twist: ArrayLike | None = None, wrench: ArrayLike | None = None, frame: str = "base"
    ) -> GuideReply:
        """One push (a twist or a wrench, 6 numbers); :class:`GuideError` with the robot's reason."""
        req = GuideRequest(
            twist=None if twist is None else np.asarray(twist, float),
            wrench=None if wrench is None else np.asarray(wrench, float),
            frame=frame,  # type: ignore[arg-type]
        )
        reply = self._ask(self.bus.keys.robot_guide, req, GuideReply)
        self.pushes += 1
        assert isinstance(reply, GuideReply)
        return reply

    def teach(self, verb: str, task: str | None = None) -> None:
        """A demonstration verb of ``robot/teach`` (start needs ``task``; :meth:`start` hands the
        scene over as well)."""
        self._ask(self.bus.keys.robot_teach, TeachRequest(verb=verb, task=task))  # type: ignore[arg-type]

    def start(self, task: str, scene: Scene | None = None, source: str = "perception") -> tuple[int, str]:
        """Start a demonstration of ``task`` in the scene as it is now: perception's capture when a
        perception service answers, handed to the robot with the request (the robot never asks
        perception itself); else none is handed and a simulated robot records its true poses.

        Why here: every guiding device (keyboard, viewer, scripted path) starts demonstrations, and
        the skill engine derives the task frames from the scene recorded at the start, so a
        demonstration started without one would only train in simulation.
        A device that captured the scene itself (to plan from it) hands that ``scene`` and its
        ``source``. Returns the number of objects handed over and the scene's source
        (``perception`` or ``ground_truth``)."""
        from services.robot.teach_client import capture_scene

        if scene is None:
            scene, source = capture_scene(self.bus, None)
        req = TeachRequest(verb="start", task=task, scene=scene, scene_source=source)  # type: ignore[arg-type]
        self._ask(self.bus.keys.robot_teach, req)
        return (len(scene.objects) if scene is not None else 0), source

    def mode(self, mode: str) -> None:
        self._ask(self.bus.keys.robot_mode, ModeRequest(mode=mode))  # type: ignore[arg-type]

    def _ask(self, key: str, request: Any, reply_type: type[Reply] = Reply) -> Reply:
        try:
            return self.bus.get(key, request, reply_type)
        except NoResponder as exc:
            raise GuideError(f"{exc} (is `skillweave robot` running?)") from None
        except BusError as exc:
            text = str(exc)
            raise GuideError(text.split(": ", 1)[1] if text.startswith("sw/") else text) from None

    def close(self) -> None:
        self._sub.close()
