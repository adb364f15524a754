"""The orchestrator's side of teaching: capture the scene, then ask the robot to demonstrate.

Why here and not in the robot service: the scene a demonstration starts from is whoever runs the
teaching's to capture — perception when it answers, else the simulator's ground truth — and the
robot is handed it with the request (``TeachRequest.scene``). The robot then never asks
perception for anything, and nothing waits on a loop between the two. This module runs in the
caller's process (``skillweave robot teach``, ``skillweave robot demo start``, the demo's main
job), as a plain client of the bus.

With the simulated teacher a demonstration is three requests, one at a time:

1. ``robot/sim_layout`` naming the task, seed and index: the robot lays out that task's teaching
   scene (the task file's sampler) and answers with its true object poses;
2. ``perception/capture``: the scene as the camera sees it now (or, when perception does not
   answer, the layout's true poses, recorded as ``ground_truth``);
3. ``robot/teach run`` with that scene (``demos`` 1, the same seed and index): the teacher
   demonstrates once in it; the caller waits for the episode's ``EpisodeStopped`` before the next.

The layout's and the demonstration's random draws are one generator (the robot keeps it from 1.
to 3.), so a series draws exactly what it drew when the robot laid out and demonstrated in one job.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from shared.bus import Bus, BusError
from shared.keys import timeout
from shared.messages import (
    CaptureRequest,
    Reply,
    Scene,
    SceneReply,
    SimLayoutRequest,
    SimSceneReply,
    TeachRequest,
)

log = logging.getLogger("skillweave.robot.teach")


def capture_scene(
    bus: Bus, fallback: Scene | None = None, use_perception: bool = True
) -> tuple[Scene | None, str]:
    """The scene now and its source: perception's when it answers (within its verb timeout) with
    objects, else ``fallback`` (the simulator's true poses, or ``None``) as ``ground_truth``."""
    if use_perception:
        try:
            reply = bus.get(
                bus.keys.perception_capture,
                CaptureRequest(),
                SceneReply,
                timeout=timeout("perception.capture"),
            )
        except BusError as exc:
            log.info("no scene from perception (%s); using the simulator's ground truth", exc)
        else:
            if reply.scene is not None and reply.scene.objects:
                return reply.scene, "perception"
    return fallback, "ground_truth"


def lay_out_teaching_scene(bus: Bus, task: str, seed: int, index: int) -> Scene:
    """Step 1: the robot lays out ``task``'s teaching scene; its true object poses."""
    reply = bus.get(
        bus.keys.robot_sim_layout, SimLayoutRequest(task=task, seed=seed, index=index), SimSceneReply
    )
    return Scene(stamp=time.time(), objects=list(reply.objects))


def request_demonstration(
    bus: Bus, task: str, seed: int, index: int, use_perception: bool = True
) -> tuple[Scene | None, str]:
    """Steps 1–3 for the ``index``-th demonstration of a series of ``task`` (``seed``): returns
    the scene handed to the robot and its source once the robot accepted the run (the
    demonstration then runs; its ``EpisodeStopped`` tells when it ended).

    Raises :class:`shared.bus.BusError` when the robot refuses or does not answer."""
    truth = lay_out_teaching_scene(bus, task, seed, index)
    scene, source = capture_scene(bus, truth, use_perception)
    src: Any = source
    bus.get(
        bus.keys.robot_teach,
        TeachRequest(verb="run", task=task, demos=1, seed=seed, index=index, scene=scene, scene_source=src),
        Reply,
    )
    return scene, source
