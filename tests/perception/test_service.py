"""The perception service as a real process on a real Zenoh bus.

The test process plays the robot: it serves ``robot_scene`` (ground-truth poses from its own
physics-settled world) and publishes ``RobotState``; ``skillweave perception`` runs in a
subprocess, renders its copy of the world from those, and must find the objects from its
RGB-D images alone.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest

from services.perception.metrics import pose_error
from services.perception.pipeline import ScenePerceiver
from shared.bus import Bus, BusError, NoResponder, RemoteError, free_port
from shared.geometry import pose_to_matrix
from shared.messages import (
    CameraImage,
    CaptureRequest,
    Empty,
    HealthReply,
    ModeRequest,
    Reply,
    RobotState,
    Scene,
    SceneObject,
    SceneReply,
    SimSceneReply,
    StateReply,
)

REPO = Path(__file__).resolve().parents[2]


class RobotStandIn:
    """What the robot service offers perception's simulated camera: joint state (streamed and
    answered on ``robot_state``, which the camera asks at each frame) and the simulator's object
    poses."""

    def __init__(self, bus: Bus, poses: dict[str, np.ndarray]) -> None:
        self.bus = bus
        self.poses = dict(poses)
        self.queries = 0
        self._stop = threading.Event()
        bus.queryable(bus.keys.robot_scene, Empty, self._scene)
        bus.queryable(bus.keys.robot_state, Empty, self._state)
        self._thread = threading.Thread(target=self._publish_state, daemon=True)
        self._thread.start()

    def _scene(self, _req: Empty) -> Reply:
        self.queries += 1
        objs = [
            SceneObject(
                name=n, object_class=n, pose=p, size=np.ones(3) * 0.1, confidence=1.0, source="ground_truth"
            )
            for n, p in self.poses.items()
        ]
        return SimSceneReply(objects=objs)

    @staticmethod
    def _robot_state() -> RobotState:
        from services.robot.workcell import HOME_Q, home_pose

        return RobotState(
            t_sim=time.time(),
            q=HOME_Q,
            dq=np.zeros(7),
            tau=np.zeros(7),
            ee_pose=home_pose(),
            gripper=1.0,
            mode="hold",
        )

    def _state(self, _req: Empty) -> Reply:
        return StateReply(state=self._robot_state())

    def _publish_state(self) -> None:
        while not self._stop.wait(0.05):
            self.bus.publish(self.bus.keys.robot_state, self._robot_state())

    def stop(self) -> None:
        self._stop.set()


@pytest.fixture(scope="module")
def truth() -> dict[str, np.ndarray]:
    from services.sim.world import World

    world = World(objects=("cracker_box", "master_chef_can", "mug"))
    return world.random_scene(np.random.default_rng(5), names=["cracker_box", "master_chef_can", "mug"])


@pytest.fixture(scope="module")
def service(calibration_file: Path):  # type: ignore[no-untyped-def]
    port = free_port()
    robot_id = f"perc{uuid.uuid4().hex[:6]}"
    env = {
        **os.environ,
        "SKILLWEAVE_BUS_PORT": str(port),
        "PYTHONUNBUFFERED": "1",
        "PYTHONPATH": str(REPO),
        "MUJOCO_GL": "egl",
    }
    os.environ["SKILLWEAVE_BUS_PORT"] = str(port)
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            robot_id,
            "perception",
            "--calibration",
            str(calibration_file),
            "--no-auto-calibrate",
            "--period",
            "0.5",
            "--depth-noise",
        ],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    bus = Bus("robot", robot_id)
    try:
        # up = it answers its health verb; ready (its liveliness token) needs the robot, which
        # the tests provide later
        assert answers_health(bus, timeout=60.0), "the perception service did not come up"
        yield proc, bus
    finally:
        bus.close()
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)  # what compose and `skillweave up` send
            try:
                rc = proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                raise AssertionError("the perception service did not stop on SIGTERM") from None
            assert rc == 0, proc.stdout.read() if proc.stdout else rc


def answers_health(bus: Bus, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            bus.get(bus.keys.health("perception"), Empty(), HealthReply, timeout=5.0)
            return True
        except BusError:
            time.sleep(0.5)
    return False


def skillweave_health(robot_id: str, timeout: float) -> subprocess.CompletedProcess[str]:
    """What compose's healthcheck runs."""
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "--robot-id",
            robot_id,
            "health",
            "perception",
            "--timeout",
            str(timeout),
        ],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )


def capture(bus: Bus, include_image: bool = False, timeout: float = 30.0) -> SceneReply:
    deadline = time.time() + 60.0
    while True:  # the service may still be compiling its world
        try:
            return bus.get(
                bus.keys.perception_capture,
                CaptureRequest(include_image=include_image),
                SceneReply,
                timeout=timeout,
            )
        except BusError as exc:
            if "nobody answers" not in str(exc) or time.time() > deadline:
                raise
            time.sleep(0.5)


@pytest.mark.slow
def test_health_fails_until_a_capture_works_then_passes(service, truth) -> None:  # type: ignore[no-untyped-def]
    """Ready means perception answers its verbs: its token appeared 2.2 s before a capture worked."""
    proc, bus = service
    robot_id = bus.keys.robot_id
    # (not capture(): it retries for 60 s on this error, which names the sim_scene nobody answers)
    deadline = time.monotonic() + 30.0
    while True:
        try:
            bus.get(bus.keys.perception_capture, CaptureRequest(), SceneReply, timeout=30.0)
        except NoResponder:  # the capture verb is declared just after the health verb
            assert time.monotonic() < deadline, "perception/capture is not served"
            time.sleep(0.2)
            continue
        except RemoteError as exc:
            assert "robot simulation not reachable" in str(exc)
            break
        raise AssertionError("a capture worked without the robot")
    r = skillweave_health(robot_id, timeout=2.0)
    assert r.returncode == 1 and "not ready" in r.stderr, (r.stdout, r.stderr)
    assert "perception" not in bus.alive_services()
    with Bus("robot", robot_id) as robot_bus:  # its own session: the stand-in goes when it closes
        robot = RobotStandIn(robot_bus, truth)
        try:
            t0 = time.monotonic()
            assert bus.wait_alive("perception", timeout=60.0), "perception never became ready"
            ready_s = time.monotonic() - t0
            reply = capture(bus)  # ready: a capture answers with a scene
            assert reply.ok and reply.scene is not None and reply.scene.objects
            r = skillweave_health(robot_id, timeout=10.0)
            assert r.returncode == 0 and "perception: alive and ready" in r.stdout, (r.stdout, r.stderr)
            print(f"perception ready {ready_s:.2f} s after the robot appeared")
        finally:
            robot.stop()
    assert proc.poll() is None


@pytest.mark.slow
def test_service_answers_without_robot_with_a_clear_error_then_serves_scenes(service, truth) -> None:  # type: ignore[no-untyped-def]
    proc, bus = service
    # no robot on the bus yet: a clear error, not a hang or a crash
    with pytest.raises(RemoteError, match="robot simulation not reachable"):
        capture(bus)
    scenes: list[Scene] = []
    images: list[CameraImage] = []
    bus.subscribe(bus.keys.perception_scene, Scene, scenes.append)
    bus.subscribe(bus.keys.perception_image, CameraImage, images.append)
    robot = RobotStandIn(bus, truth)
    try:
        time.sleep(0.3)  # let the robot's first state arrive
        reply = capture(bus, include_image=True)
        assert reply.ok and reply.scene is not None and reply.image is not None
        scene = reply.scene
        assert reply.image.rgb.shape == (480, 640, 3) and reply.image.depth is not None
        assert scene.image_id == reply.image.image_id and scene.camera_pose is not None
        lib = ScenePerceiver().library
        detected = {o.object_class: o for o in scene.objects if o.source == "detected"}
        for name, pose in truth.items():
            assert name in detected, [(o.name, o.confidence) for o in scene.objects]
            o = detected[name]
            e = pose_error(lib[name], pose_to_matrix(o.pose), pose_to_matrix(pose), o.yaw_known)
            assert e.translation < 0.005 and e.rotation < math.radians(5), (name, e)
            assert o.confidence >= 0.7
        declared = [o for o in scene.objects if o.source == "declared"]
        assert [o.object_class for o in declared] == ["ring_measurement_unit", "ring_holder"]
        fixtures = {"ring_measurement_unit", "ring_holder"}
        assert {o.object_class for o in scene.objects} <= {*truth, *fixtures}  # no extras
        # the requested scene was also published, with its image
        deadline = time.time() + 5
        while time.time() < deadline and not (scenes and images):
            time.sleep(0.05)
        assert scenes and images and scenes[-1].image_id == images[-1].image_id

        # nothing moves: the periodic captures publish nothing new
        n = len(scenes)
        time.sleep(2.0)
        assert len(scenes) == n
        # the can is moved by 8 cm: the next periodic scene shows it there
        moved = dict(truth)
        moved["master_chef_can"] = truth["master_chef_can"] + np.array([0.0, 0.08, 0, 0, 0, 0, 0])
        robot.poses = moved
        deadline = time.time() + 10
        while time.time() < deadline and len(scenes) == n:
            time.sleep(0.1)
        assert len(scenes) > n, "a changed scene was not published"
        can = [o for o in scenes[-1].objects if o.object_class == "master_chef_can"][0]
        assert np.linalg.norm(can.pose[:2] - moved["master_chef_can"][:2]) < 0.005
    finally:
        robot.stop()


@pytest.mark.slow
def test_service_rejects_a_malformed_request_and_keeps_serving(service, truth) -> None:  # type: ignore[no-untyped-def]
    proc, bus = service
    with pytest.raises(RemoteError, match="invalid request"):
        bus.get(bus.keys.perception_capture, ModeRequest(mode="hold"), SceneReply, timeout=10)
    raw = bus.session.get(bus.keys.perception_capture, payload=b"\x93not msgpack at all", timeout=10)
    replies = list(raw)
    assert replies and replies[0].ok is not None
    from shared import codec

    err = codec.decode(replies[0].ok.payload.to_bytes(), Reply)
    assert isinstance(err, Reply) and not err.ok and "invalid request" in (err.error or "")
    assert proc.poll() is None  # still running
