"""Demonstrations on the bus: the scene at a demonstration's start and the hand-guided verbs.

A mixin of :class:`services.robot.service.RobotService` (split from it along this seam). The scene
at a demonstration's start is the caller's: whoever orchestrates teaching (``skillweave robot
teach``, ``skillweave robot demo start``, the demo) captures it — perception, or the simulator's
ground truth when no perception runs — and hands it with the request (``TeachRequest.scene``).
The robot never asks perception for anything. Without a scene it records the driver backend's
true object poses (simulation only), flagged ``ground_truth``. The robot records the scene as
it was told, not frames: which objects a skill is learned relative to, and their task frames,
are the skill engine's business when it trains (:mod:`services.skills.scene_frames`).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
import uuid
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np

from services.robot.arm import RobotError
from services.robot.execution import verb_wait
from shared import objects as catalogue
from shared.messages import (
    EpisodeStarted,
    Reply,
    Scene,
    SceneObject,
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

    def episode_scene(
        self, scene: Scene | None, source: str = "perception"
    ) -> tuple[dict[str, np.ndarray], Scene | None, str]:
        """The object poses (by class), scene and its source a demonstration starts from: the
        ``scene`` a caller handed, else the backend's true poses (read now: call in the control
        thread). A scene without objects counts as none."""
        if scene is not None and scene.objects:
            poses = {o.object_class: np.asarray(o.pose, float) for o in scene.objects}
            return poses, scene, source
        truth = self.refresh_state()
        return truth, (scene_from_poses(truth) if truth else None), "ground_truth"

    def begin_episode(
        self, task: str, scene: Scene | None = None, source: str = "perception"
    ) -> tuple[str, dict[str, np.ndarray], Scene | None, str]:
        """Open a demonstration episode (``EpisodeStarted``) in ``scene`` (see
        :meth:`episode_scene`); control thread."""
        poses, scene, source_name = self.episode_scene(scene, source)
        src: Any = source_name
        ep = f"demo_{task}_{uuid.uuid4().hex[:8]}"
        self.bus.emit(
            EpisodeStarted(
                episode_id=ep,
                kind="demonstration",
                task=task,
                scene=scene,
                scene_source=src if scene is not None else "none",
            )
        )
        self._episode = {
            "id": ep,
            "task": task,
            "poses": poses,
            "scene": scene,
            "source": src,
        }
        return ep, poses, scene, source_name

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
            r = self.robot
            if req.task is None:
                raise RobotError("teach start needs a task name")
            if r.recorder is not None:
                raise RobotError(f"demonstration {r.recorder.demo_id} is already recording")
            if r.mode == "estop" or r.estop_pending or self.teach_running or r._execution is not None:
                raise RobotError(f"cannot start a demonstration now (mode {r.mode})")
            if self._episode is not None:
                raise RobotError("a demonstration is being started")
            task = req.task

            def start() -> None:
                if r.recorder is not None or self.teach_running or r._execution is not None:
                    raise RobotError(f"cannot start a demonstration now (mode {r.mode})")
                if self._episode is not None:
                    raise RobotError("a demonstration is being started")
                _, poses, _, source = self.begin_episode(task, req.scene, req.scene_source)
                try:
                    r.start_demonstration(task, poses, source == "ground_truth")
                except RobotError as exc:
                    self.finish_episode(None, "failed", str(exc))
                    raise

            self.call(start, wait)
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
