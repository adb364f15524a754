"""A whole workspace as the bus carries it: objects on the table, the arm moving, a plan, progress.

The arm's end-effector poses come from the viewer's own forward kinematics (the tests check
separately that it agrees with the simulator), so the executed path, the plan and the arm meshes
all line up as they do with the real robot.
"""

from __future__ import annotations

import time

import numpy as np

from services.sim.world import HOME_Q
from services.viewer.robot_model import arm_model
from shared.messages import (
    CameraImage,
    DemonstrationRecorded,
    ExecutionFinished,
    ExecutionProgress,
    ExecutionStarted,
    Message,
    NamedFrame,
    PlanComputed,
    RobotState,
    Scene,
    SceneObject,
    Trajectory,
)
from shared.objects import get as catalogue_object
from tests.viewer.viewer_messages import rotated_covariances, yaw_pose

#: joint offsets from home that bring the gripper down towards the cracker box
REACH = np.array([-0.55, 0.35, 0.0, 0.25, 0.0, -0.1, 0.4])
OBJECTS = {
    "cracker_box": yaw_pose(0.55, -0.22, 0.0, 0.4),
    "master_chef_can": yaw_pose(0.62, 0.12, 0.0, 0.0),
    "potted_meat_can": yaw_pose(0.42, 0.25, 0.0, 1.1),
}


def workspace_scene(names: tuple[str, ...] = tuple(OBJECTS)) -> Scene:
    objects = [
        SceneObject(
            name=n,
            object_class=n,
            pose=OBJECTS[n],
            size=np.asarray(catalogue_object(n).size),
            confidence=0.95,
        )
        for n in names
    ]
    return Scene(stamp=time.time(), objects=objects, camera_pose=CAMERA_POSE)


def arm_states(n: int = 300, rate_hz: float = 100.0, execution_id: str = "exec1") -> list[RobotState]:
    """``n`` states moving smoothly from home by :data:`REACH`, the gripper closing at the end."""
    model = arm_model()
    s = np.linspace(0.0, 1.0, n)
    blend = 10 * s**3 - 15 * s**4 + 6 * s**5  # min-jerk
    out = []
    for i in range(n):
        q = HOME_Q + blend[i] * REACH
        grip = 1.0 if s[i] < 0.8 else float(1.0 - (s[i] - 0.8) / 0.2 * 0.6)
        out.append(
            RobotState(
                t_sim=i / rate_hz,
                q=q,
                dq=np.zeros(7),
                tau=np.zeros(7),
                ee_pose=model.grip_pose(q, grip),
                gripper=grip,
                mode="execute",
                execution_id=execution_id,
            )
        )
    return out


def look_at(position: tuple[float, float, float], target: tuple[float, float, float]) -> np.ndarray:
    """A camera pose (OpenCV axes: x right, y down, z forward) at ``position`` looking at ``target``."""
    from shared.geometry import matrix_to_quat

    forward = np.subtract(target, position) / np.linalg.norm(np.subtract(target, position))
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.concatenate([position, matrix_to_quat(np.stack([right, down, forward], axis=1))])


#: where the simulator's scene camera is (services/sim/world.py): in front of the table, looking at it
CAMERA_POSE = look_at((0.55, -1.05, 0.70), (0.55, 0.0, 0.05))


def camera_image(h: int = 120, w: int = 160) -> CameraImage:
    """A smooth synthetic camera frame (a table-brown gradient: no noise that looks like data)."""
    yy, xx = np.mgrid[0:h, 0:w]
    rgb = np.stack([150 + 60 * yy / h, 120 + 40 * xx / w, 90 + 0 * xx], axis=-1).astype(np.uint8)
    K = np.array([[120.0, 0, (w - 1) / 2], [0, 120.0, (h - 1) / 2], [0, 0, 1]])
    return CameraImage(
        stamp=time.time(),
        rgb=rgb,
        depth=None,  # a constant depth would be drawn as a wall of points in 3D
        intrinsics=K,
        camera_pose=CAMERA_POSE,
    )


def workspace_messages(n_states: int = 300) -> list[Message]:
    """A camera image, the scene, a demonstration, the plan, the execution with its progress."""
    states = arm_states(n_states)
    poses = np.stack([st.ee_pose for st in states])
    t = np.array([st.t_sim for st in states])
    frames = [NamedFrame(name=n, pose=OBJECTS[n]) for n in ("cracker_box", "master_chef_can")]
    plan = PlanComputed(
        skill="grasp_and_place",
        trajectory=Trajectory(
            t=t,
            pose=poses,
            gripper=np.array([st.gripper for st in states]),
            position_cov=rotated_covariances(len(t)),
        ),
        frames=frames,
    )
    demo_pose = poses.copy()
    demo_pose[:, 1] += 0.04  # a person's demonstration: near the plan, not on it
    demo = DemonstrationRecorded(
        episode_id="demo0001",
        task="grasp_and_place",
        t=t,
        pose=demo_pose,
        gripper=np.where(np.arange(len(t)) < 0.8 * len(t), 1.0, 0.0),
        frames=frames,
    )
    image = camera_image()
    msgs: list[Message] = [
        image,
        workspace_scene(),
        demo,
        plan,
        ExecutionStarted(
            execution_id="exec1", skill="grasp_and_place", duration=float(t[-1]), n_points=len(t)
        ),
    ]
    every = max(1, len(states) // 20)
    for i, st in enumerate(states):
        msgs.append(st)
        if i % every == 0:  # the robot reports progress every 5 % of an execution
            msgs.append(
                ExecutionProgress(
                    execution_id="exec1",
                    fraction=i / (len(states) - 1),
                    tracking_error_mm=0.3 + 0.5 * np.sin(np.pi * i / len(states)),
                    t_sim=st.t_sim,
                )
            )
    msgs.append(
        ExecutionFinished(execution_id="exec1", rms_error_mm=0.5, max_error_mm=0.8, duration=float(t[-1]))
    )
    return msgs
