"""Demonstrations on the bus: the scene at a demonstration's start and the hand-guided verbs.

A mixin of :class:`services.robot.service.RobotService` (split from it along this seam). The scene
at a demonstration's start comes from perception (``perception/capture``) when it answers within
its timeout, else from the driver backend's true object poses (simulation only), flagged
``ground_truth``. A camera that needs the robot's state to render (the simulated one) asks for
it itself (``robot/state``, ``robot/sim_scene``): before a capture the service only makes sure
the state it answers with is the current one (a teaching scene is laid out with no control cycle
in between to publish it), so nothing waits here for a message to travel.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable
from concurrent.futures import Future
from typing import TYPE_CHECKING, Any

import numpy as np

from services.robot.arm import RobotError
from services.robot.execution import verb_wait
from shared import objects as catalogue
from shared.bus import BusError
from shared.keys import timeout
from shared.messages import (
    CaptureRequest,
    EpisodeStarted,
    Reply,
    Scene,
    SceneObject,
    SceneReply,
    TeachRequest,
)

if TYPE_CHECKING:
    from services.robot.arm import Robot
    from services.robot.backend import RobotBackend
    from services.robot.driver import RobotDriver
    from shared.bus import Bus


class TeachAborted(Exception):
    """An e-stop during a teaching run: the run stops at once."""


def scene_from_poses(poses: dict[str, np.ndarray], source: str = "ground_truth") -> Scene:
    """A :class:`Scene` of catalogue objects at ``poses`` (fixtures flagged ``declared``)."""
    objs = []
    for name, pose in poses.items():
        o = catalogue.get(name)
        src: Any = "declared" if not o.detectable else source
        objs.append(
            SceneObject(
                name=name,
                object_class=name,
                pose=np.asarray(pose, float),
                size=np.asarray(o.size),
                confidence=1.0,
                symmetry=o.symmetry,
                source=src,
            )
        )
    return Scene(stamp=time.time(), objects=objs)


class TeachingMixin:
    """Scenes and episodes of demonstrations, and the ``robot/teach`` verb."""

    # provided by RobotService (the attributes this mixin works with)
    bus: Bus
    robot: Robot
    driver: RobotDriver
    backend: RobotBackend
    log: logging.Logger
    use_perception: bool
    teach_running: bool
    teach_jobs: queue.Queue[TeachRequest]
    _episode: dict[str, Any] | None
    _thread: threading.Thread
    call: Callable[..., Any]
    finish_episode: Callable[..., None]
    _publish_state: Callable[[], None]

    def refresh_state(self) -> dict[str, np.ndarray]:
        """Control thread: read and publish the state now (and the backend's snapshot), returning
        the true object poses (empty where the backend knows none)."""
        self.robot.state = self.driver.state()
        self._publish_state()
        return self.backend.object_poses() or {}

    def _perception_scene(
        self, truth: dict[str, np.ndarray], wait: float
    ) -> tuple[dict[str, np.ndarray], Scene] | None:
        """Perception's scene (declared objects from the backend's ``truth``), or None; any
        thread but the control thread (it waits up to ``wait`` s)."""
        try:
            reply = self.bus.get(
                self.bus.keys.perception_capture,
                CaptureRequest(),
                SceneReply,
                timeout=max(0.1, min(timeout("perception.capture"), wait)),
            )
        except BusError as exc:
            self.log.info("no scene from perception (%s); using the simulator's ground truth", exc)
            return None
        if reply.scene is None or not reply.scene.objects:
            return None
        poses: dict[str, np.ndarray] = {o.object_class: np.asarray(o.pose) for o in reply.scene.objects}
        # declared objects: the simulator knows where it put them
        for name, pose in truth.items():
            if not catalogue.get(name).detectable:
                poses[name] = pose
        return poses, reply.scene

    def capture_scene(self, wait: float | None = None) -> tuple[dict[str, np.ndarray], Scene, str]:
        """Object poses at a demonstration's start: perception if it answers, else ground truth.

        In the control thread the robot keeps stepping (holding, e-stop applied) while another
        thread waits for perception; from any other thread the refresh is handed to the control
        thread and the wait happens here."""
        wait = timeout("perception.capture") if wait is None else wait
        if threading.current_thread() is self._thread:
            truth = self.refresh_state()
        else:
            truth = self.call(self.refresh_state)
        if self.use_perception:
            if threading.current_thread() is self._thread:
                fut: Future[Any] = Future()

                def ask() -> None:
                    try:
                        fut.set_result(self._perception_scene(truth, wait))
                    except Exception as exc:  # noqa: BLE001
                        fut.set_exception(exc)

                threading.Thread(target=ask, name="robot-capture", daemon=True).start()
                while not fut.done():
                    self.robot.step()  # holds the arm; commands, state, e-stop go on
                got = fut.result()
            else:
                got = self._perception_scene(truth, wait)
            if got is not None:
                return got[0], got[1], "perception"
        return truth, scene_from_poses(truth), "ground_truth"

    def begin_episode(
        self, task: str, wait: float | None = None
    ) -> tuple[str, dict[str, np.ndarray], Scene, str]:
        """Capture the scene and open a demonstration episode (``EpisodeStarted``)."""
        poses, scene, source_name = self.capture_scene(wait)
        source: Any = source_name
        ep = f"demo_{task}_{uuid.uuid4().hex[:8]}"
        self.bus.emit(
            EpisodeStarted(episode_id=ep, kind="demonstration", task=task, scene=scene, scene_source=source)
        )
        self._episode = {
            "id": ep,
            "task": task,
            "poses": poses,
            "scene": scene,
            "source": source,
            "object_poses": {n: np.asarray(p, float).copy() for n, p in poses.items()},
        }
        return ep, poses, scene, source

    def _h_teach(self, req: TeachRequest) -> Reply:
        if req.verb == "run":
            refusal = self.backend.teach_refusal(req)
            if refusal is not None:
                return Reply(ok=False, error=refusal)
            if self.teach_running or self.robot.recorder is not None:
                return Reply(ok=False, error="a demonstration is already running")
            if self.robot.mode == "estop" or self.robot.estop_pending:
                return Reply(ok=False, error="e-stop is active; reset it first (skillweave robot mode hold)")
            self.teach_jobs.put(req)
            return Reply()
        wait = verb_wait("robot.teach")
        if req.verb == "start":
            # the scene is captured here, not in the control thread (perception may take 10 s)
            r = self.robot
            if req.task is None:
                raise RobotError("teach start needs a task name")
            if r.recorder is not None:
                raise RobotError(f"demonstration {r.recorder.demo_id} is already recording")
            if r.mode == "estop" or r.estop_pending or self.teach_running or r._execution is not None:
                raise RobotError(f"cannot start a demonstration now (mode {r.mode})")
            if self._episode is not None:
                raise RobotError("a demonstration is being started")
            t_end = time.monotonic() + wait
            task = req.task
            _, poses, _, source = self.begin_episode(task, wait=max(0.1, wait - 1.0))

            def start() -> None:
                if r.recorder is not None or self.teach_running or r._execution is not None:
                    raise RobotError(f"cannot start a demonstration now (mode {r.mode})")
                r.start_demonstration(task, poses, source == "ground_truth")

            try:
                self.call(start, max(0.1, t_end - time.monotonic()))
            except (RobotError, TimeoutError) as exc:
                self.finish_episode(None, "failed", str(exc))
                raise
            return Reply()

        def do() -> None:
            r = self.robot
            if req.verb in ("pause", "resume"):
                r.pause_demonstration(req.verb == "pause")
            elif req.verb in ("stop", "cancel"):
                demo = r.stop_demonstration(cancel=req.verb == "cancel")
                self.finish_episode(demo, "completed" if demo is not None else "cancelled")
            elif req.verb == "gripper_open":
                r.set_gripper(1.0)
            elif req.verb == "gripper_close":
                r.set_gripper(0.0)

        self.call(do, wait)
        return Reply()
