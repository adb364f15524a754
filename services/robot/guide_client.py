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
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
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


class DemonstrationControls:
    """The demonstration buttons every guiding device has, over one :class:`GuideClient`: gripper,
    begin, pause/resume, end (save) or cancel, and what to do on quitting.

    The robot's verbs run off the device's loop, one at a time (a begin captures the scene: a
    second or more), so pushes keep streaming meanwhile; a button pressed while one runs is
    ignored and said. ``line`` prints one line for the person (the device's own output).
    """

    def __init__(self, client: GuideClient, task: str | None, line: Callable[[str], None]) -> None:
        self.client = client
        self.task = task
        self.line = line
        self.recording = False
        self.paused = False
        self.gripper_open = True
        self._verbs = ThreadPoolExecutor(max_workers=1, thread_name_prefix="guide-verb")
        self._busy: Future[Any] | None = None

    def sync(self, state: RobotState) -> None:
        """Take the gripper and whether a demonstration records from the robot's state."""
        self.gripper_open = state.gripper > 0.5
        self.recording = state.mode == "teach"

    def open(self) -> RobotState | None:
        """A device's first step: the robot's state taken over, and the arm floating (teaching
        mode) unless a demonstration already records; ``None`` after saying why it cannot."""
        try:
            state = self.client.state()
        except GuideError as exc:
            self.line(f"error: {exc}")
            return None
        self.sync(state)
        if not self.recording:
            try:
                self.client.mode("zero_gravity")
            except GuideError as exc:
                self.line(f"error: cannot enter teaching mode: {exc}")
                return None
        return state

    def verb(self, what: str, fn: Callable[[], Any], then: Callable[[], None] | None = None) -> None:
        """Run ``fn`` (a robot verb) off the caller's thread, then ``then``; a refusal is said."""
        if self._busy is not None and not self._busy.done():
            self.line(f"busy: a command is running; {what} ignored")
            return

        def run() -> None:
            try:
                fn()
            except GuideError as exc:
                self.line(f"{what}: refused: {exc}")
                return
            if then is not None:
                then()

        self._busy = self._verbs.submit(run)

    def gripper(self) -> None:
        closing = self.gripper_open

        def done() -> None:
            self.gripper_open = not closing
            self.line("gripper " + ("closed" if closing else "opened"))

        self.verb("gripper", lambda: self.client.teach("gripper_close" if closing else "gripper_open"), done)

    def begin(self, how_to_name_a_task: str) -> None:
        """Start a demonstration of the task in the scene as it is now (:meth:`GuideClient.start`)."""
        if self.recording:
            return
        if self.task is None:
            self.line(f"begin: give the demonstration's task: {how_to_name_a_task}")
            return
        task = self.task
        handed: list[tuple[int, str]] = []

        def started() -> None:
            self.recording, self.paused = True, False
            n, source = handed[0] if handed else (0, "ground_truth")
            where = (
                f"{n} object(s) from perception"
                if source == "perception"
                else "no perception answered: the simulator's true poses"
            )
            self.line(f"recording a demonstration of {task} (scene: {where})")

        self.line(f"starting a demonstration of {task} (the scene is captured first)")
        self.verb("begin", lambda: handed.append(self.client.start(task)), started)

    def pause(self) -> None:
        if not self.recording:
            return
        pause = not self.paused

        def done() -> None:
            self.paused = pause
            self.line("paused" if pause else "resumed")

        self.verb("pause", lambda: self.client.teach("pause" if pause else "resume"), done)

    def end(self, save: bool) -> None:
        """Stop and save (``save``) or cancel the demonstration; the arm floats again after it."""
        if not self.recording:
            return
        verb = "stop" if save else "cancel"

        def done() -> None:
            self.recording = self.paused = False
            self.line("demonstration saved" if save else "demonstration discarded")
            self.client.mode("zero_gravity")  # the robot holds after a demonstration: float again

        self.verb(verb, lambda: self.client.teach(verb), done)

    def finish(self, when: str = "on quitting") -> None:
        """On quitting: let a running verb end, save a recording demonstration, leave the arm
        holding (an e-stop stays on: "hold" would release it)."""
        if self._busy is not None:
            try:
                self._busy.result(timeout=15.0)
            except Exception:  # noqa: BLE001 - reported by the verb itself
                pass
        self._verbs.shutdown(wait=False)
        c = self.client
        try:
            if self.recording:
                c.teach("stop")
                self.line("demonstration saved")
            last = c.latest
            if last is not None and last.mode == "estop":
                self.line("the e-stop is on (release it with: skillweave robot mode hold); bye")
            else:
                c.mode("hold")
                self.line("the arm holds where it is; bye")
        except GuideError as exc:
            self.line(f"{when}: {exc}")
