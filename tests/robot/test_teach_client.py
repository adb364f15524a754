"""Teaching with the scene handed to the robot: the caller captures it, the robot never asks.

A real bus on its own port, the robot service in this process (as fast as it goes) and a
stand-in perception that answers ``perception/capture`` with the simulator's poses shifted by a
known offset, so the test can tell whose scene the robot recorded and count who asked for it.
"""

from __future__ import annotations

import os
import threading
import time
import uuid
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from services.robot.service import RobotService
from services.robot.teach_client import lay_out_teaching_scene, request_demonstration
from services.sim.teacher import random_task_scene
from services.sim.world import World
from services.skills.recordings import event_frames
from shared.bus import ENV_PORT, Bus, free_port
from shared.messages import (
    CaptureRequest,
    DemonstrationRecorded,
    Empty,
    EpisodeStarted,
    EpisodeStopped,
    Scene,
    SceneReply,
    SimSceneReply,
)
from shared.objects import task_frame

OBJECTS = ("cracker_box", "master_chef_can")
#: the demonstration recorded in a handed scene (for the comparison with the robot's own run)
_handed_runs: list[DemonstrationRecorded] = []
#: what the stand-in perception adds to every true position (m): its scene is recognisably its own
SHIFT = np.array([0.003, -0.002, 0.0])


class StandInPerception:
    """Answers captures with the simulator's poses shifted by :data:`SHIFT`; counts them."""

    def __init__(self, bus: Bus) -> None:
        self.bus = bus
        self.captures = 0
        self.scenes: list[Scene] = []
        bus.queryable(bus.keys.perception_capture, CaptureRequest, self._capture)

    def _capture(self, _req: CaptureRequest) -> SceneReply:
        self.captures += 1
        truth = self.bus.get(self.bus.keys.robot_scene, Empty(), SimSceneReply, timeout=5.0)
        objects = []
        for o in truth.objects:
            pose = np.asarray(o.pose, float).copy()
            pose[:3] += SHIFT
            objects.append(o.model_copy(update={"pose": pose, "source": "detected", "confidence": 0.9}))
        scene = Scene(stamp=time.time(), objects=objects)
        self.scenes.append(scene)
        return SceneReply(scene=scene)


@pytest.fixture(scope="module")
def stack() -> Iterator[tuple[RobotService, Bus, StandInPerception]]:
    previous = os.environ.get(ENV_PORT)
    os.environ[ENV_PORT] = str(free_port())
    robot_id = f"tt{uuid.uuid4().hex[:6]}"
    try:
        with Bus("robot", robot_id) as rbus, Bus("perception", robot_id) as pbus, Bus("cli", robot_id) as bus:
            svc = RobotService(rbus, objects=OBJECTS, speed=0.0, isolate_preparation=False).start()
            perception = StandInPerception(pbus)
            try:
                assert bus.wait_alive("robot", timeout=30) and bus.wait_alive("perception", timeout=30)
                yield svc, bus, perception
            finally:
                svc.close()
    finally:
        if previous is None:
            os.environ.pop(ENV_PORT, None)
        else:
            os.environ[ENV_PORT] = previous


def test_a_teaching_layout_is_the_scene_the_robot_laid_out_for_its_own_runs(
    stack: tuple[RobotService, Bus, StandInPerception],
) -> None:
    _svc, bus, perception = stack
    before = perception.captures
    first = lay_out_teaching_scene(bus, "grasp_and_place", seed=3, index=1)
    again = lay_out_teaching_scene(bus, "grasp_and_place", seed=3, index=1)
    other = lay_out_teaching_scene(bus, "grasp_and_place", seed=3, index=2)
    pose = {o.name: np.asarray(o.pose) for o in first.objects}
    assert set(OBJECTS) <= set(pose)
    for a, b in zip(first.objects, again.objects, strict=True):
        np.testing.assert_allclose(a.pose, b.pose, atol=1e-9)
    moved = {o.name: np.asarray(o.pose) for o in other.objects}
    assert np.linalg.norm(moved["cracker_box"][:2] - pose["cracker_box"][:2]) > 0.005
    # the same draws as a scene-less run's own layout of demonstration 1 (rng [seed, 1])
    world = World(OBJECTS)
    expected = random_task_scene(world, "grasp_and_place", np.random.default_rng([3, 1]), demo_index=1)
    for name in OBJECTS:
        np.testing.assert_allclose(pose[name][:3], expected[name][:3], atol=2e-3)
    assert perception.captures == before  # a layout asks perception nothing


def test_the_robot_records_the_scene_it_is_handed_and_asks_perception_nothing(
    stack: tuple[RobotService, Bus, StandInPerception],
) -> None:
    _svc, bus, perception = stack
    started: list[EpisodeStarted] = []
    recorded: list[DemonstrationRecorded] = []
    stopped: list[EpisodeStopped] = []
    done = threading.Event()

    def on_stop(ev: EpisodeStopped) -> None:
        stopped.append(ev)
        done.set()

    bus.subscribe(bus.keys.event("EpisodeStarted"), EpisodeStarted, started.append)
    bus.subscribe(bus.keys.event("DemonstrationRecorded"), DemonstrationRecorded, recorded.append)
    bus.subscribe(bus.keys.event("EpisodeStopped"), EpisodeStopped, on_stop)
    time.sleep(0.3)
    before = perception.captures
    t0 = time.monotonic()
    scene, source = request_demonstration(bus, "grasp_and_place", seed=5, index=0)
    assert done.wait(120), "the demonstration did not end"
    deadline = time.monotonic() + 5
    while not recorded and time.monotonic() < deadline:
        time.sleep(0.02)
    print(f"one demonstration through the teaching client in {time.monotonic() - t0:.1f} s")
    # one capture, the client's: the robot asked for none while it started or recorded
    assert perception.captures == before + 1 and source == "perception"
    assert scene is not None and scene.stamp == perception.scenes[-1].stamp
    assert stopped[-1].outcome == "completed", stopped[-1].reason
    (ev,) = recorded
    _handed_runs.append(ev)
    assert started[-1].episode_id == ev.episode_id and started[-1].scene_source == "perception"
    assert ev.scene_source == "perception" and ev.scene is not None
    handed = {o.name: np.asarray(o.pose) for o in scene.objects}
    for o in ev.scene.objects:
        np.testing.assert_allclose(o.pose, handed[o.name], atol=1e-12)
    # the skill engine's frames are the task frames of the handed (shifted) poses
    names, frames = event_frames(ev)
    assert names == list(OBJECTS)
    for name, frame in zip(names, frames, strict=True):
        np.testing.assert_allclose(frame, task_frame(name, handed[name]), atol=1e-9)
    # the teacher planned from that scene: the fingers closed over the box it was told of
    closed = int(np.argmax(ev.gripper < 0.5))
    assert np.linalg.norm(ev.pose[closed, :2] - frames[0][:2]) < 0.01


def test_a_run_with_a_scene_is_one_demonstration(stack: tuple[RobotService, Bus, StandInPerception]) -> None:
    from shared.bus import RemoteError
    from shared.messages import TeachRequest

    _svc, bus, perception = stack
    scene = perception.scenes[-1] if perception.scenes else Scene(stamp=0.0)
    with pytest.raises(RemoteError, match="demonstrates once"):
        bus.get(
            bus.keys.robot_teach,
            TeachRequest(verb="run", task="grasp_and_place", demos=2, scene=scene),
        )


def _one_run(bus: Bus, **request: Any) -> DemonstrationRecorded:
    """A scene-less teaching run of one demonstration (the robot lays out and records the truth)."""
    from shared.messages import TeachRequest

    got: list[DemonstrationRecorded] = []
    sub = bus.subscribe(bus.keys.event("DemonstrationRecorded"), DemonstrationRecorded, got.append)
    time.sleep(0.2)
    bus.get(bus.keys.robot_teach, TeachRequest(verb="run", task="grasp_and_place", demos=1, **request))
    deadline = time.monotonic() + 120
    while not got and time.monotonic() < deadline:
        time.sleep(0.05)
    sub.close()
    assert got, "no demonstration recorded"
    return got[0]


def test_a_handed_scene_demonstration_draws_what_the_robots_own_run_drew(
    stack: tuple[RobotService, Bus, StandInPerception],
) -> None:
    _svc, bus, _perception = stack
    handed = _handed_runs[-1] if _handed_runs else None
    assert handed is not None, "the handed-scene test did not run first"
    own = _one_run(bus, seed=5, index=0)
    other = _one_run(bus, seed=5, index=1)
    d_handed, d_own, d_other = (float(e.t[-1]) for e in (handed, own, other))
    print(f"durations: handed {d_handed:.2f} s, own run {d_own:.2f} s, next index {d_other:.2f} s")
    assert own.scene_source == "ground_truth"
    # the teacher's variation (its pace among it) continues the layout's generator, as in the
    # robot's own run; another index draws another (11.03 vs 10.40 s when measured)
    assert abs(d_handed - d_own) < 0.05
    assert abs(d_other - d_own) > 0.2
