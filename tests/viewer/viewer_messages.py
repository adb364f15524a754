"""Builders of the messages the viewer draws (test data with known geometry)."""

from __future__ import annotations

import time
import uuid

import numpy as np

from shared.geometry import quat_to_matrix
from shared.messages import (
    CameraImage,
    DemonstrationRecorded,
    NamedFrame,
    PlanComputed,
    RobotState,
    Scene,
    SceneObject,
    Trajectory,
)


def yaw_pose(x: float, y: float, z: float, yaw: float) -> np.ndarray:
    return np.array([x, y, z, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def make_scene(names: tuple[str, ...] = ("cracker_box", "master_chef_can")) -> Scene:
    objects = [
        SceneObject(
            name=n,
            object_class=n,
            pose=yaw_pose(0.5 + 0.1 * i, -0.2 + 0.3 * i, 0.0, 0.3 * i),
            size=np.array([0.07, 0.16, 0.21]),
            confidence=0.9,
        )
        for i, n in enumerate(names)
    ]
    return Scene(stamp=time.time(), objects=objects, camera_pose=yaw_pose(1.2, 0.0, 0.8, np.pi))


def make_image(h: int = 48, w: int = 64) -> CameraImage:
    rng = np.random.default_rng(0)
    K = np.array([[50.0, 0, (w - 1) / 2], [0, 50.0, (h - 1) / 2], [0, 0, 1]])
    depth = np.full((h, w), 1.1, dtype=np.float32)
    depth[0, 0] = np.nan  # no return: must be drawn as 0, not break the image
    return CameraImage(
        stamp=time.time(),
        rgb=rng.integers(0, 255, (h, w, 3), dtype=np.uint8),
        depth=depth,
        intrinsics=K,
        camera_pose=yaw_pose(1.2, 0.0, 0.8, np.pi),
    )


def line(n: int, start: tuple[float, float, float], end: tuple[float, float, float]) -> np.ndarray:
    s = np.linspace(0.0, 1.0, n)[:, None]
    pos = (1 - s) * np.asarray(start) + s * np.asarray(end)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))  # gripper pointing down
    return np.hstack([pos, quat])


def make_demo(
    task: str = "grasp_and_place", n: int = 100, episode: str | None = None
) -> DemonstrationRecorded:
    pose = line(n, (0.4, -0.2, 0.3), (0.6, 0.2, 0.1))
    return DemonstrationRecorded(
        episode_id=episode or uuid.uuid4().hex,
        task=task,
        t=np.linspace(0, 5, n),
        pose=pose,
        gripper=np.where(
            (np.arange(n) >= n // 3) & (np.arange(n) < 2 * n // 3), 0.0, 1.0
        ),  # close, then open
        frames=[NamedFrame(name="cracker_box", pose=yaw_pose(0.5, -0.2, 0, 0))],
    )


def rotated_covariances(n: int) -> np.ndarray:
    """Anisotropic covariances (std 10, 5, 2 mm) rotated by a yaw that grows along the path."""
    out = np.empty((n, 3, 3))
    for i in range(n):
        R = quat_to_matrix(yaw_pose(0, 0, 0, 0.01 * i)[3:])
        out[i] = R @ np.diag([0.010**2, 0.005**2, 0.002**2]) @ R.T
    return out


def make_plan(n: int = 200, skill: str = "grasp_and_place", with_cov: bool = True) -> PlanComputed:
    traj = Trajectory(
        t=np.linspace(0, 8, n),
        pose=line(n, (0.3, 0.0, 0.4), (0.6, 0.3, 0.15)),
        gripper=np.ones(n),
        position_cov=rotated_covariances(n) if with_cov else None,
    )
    return PlanComputed(
        skill=skill,
        trajectory=traj,
        frames=[
            NamedFrame(name="cracker_box", pose=yaw_pose(0.5, -0.2, 0, 0)),
            NamedFrame(name="master_chef_can", pose=yaw_pose(0.6, 0.1, 0, 0)),
        ],
    )


def make_states(
    n: int, execution_id: str | None = "exec1", rate_hz: float = 100.0, length_m: float = 0.3
) -> list[RobotState]:
    poses = line(n, (0.3, 0.0, 0.4), (0.3 + length_m, 0.0, 0.4))
    return [
        RobotState(
            t_sim=i / rate_hz,
            q=np.zeros(7),
            dq=np.zeros(7),
            tau=np.zeros(7),
            ee_pose=poses[i],
            gripper=1.0,
            mode="execute",
            execution_id=execution_id,
        )
        for i in range(n)
    ]
