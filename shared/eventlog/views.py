"""Foxglove views of skillweave messages: poses, transforms, object scenes, paths, camera
frames and log lines, written next to the envelopes they show.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from shared.geometry import quat_to_matrix
from shared.keys import Keys
from shared.messages import (
    AgentMessage,
    CameraImage,
    DemonstrationRecorded,
    EpisodeStarted,
    ErrorEvent,
    Message,
    PlanComputed,
    RobotState,
    Scene,
    SceneObject,
)

from .format import BASE_FRAME, CAMERA_FRAME, EE_FRAME
from .foxglove import PROTO
from .mesh import view_mesh


def _ts(t: float) -> dict[str, int]:
    sec = int(math.floor(t))
    return {"sec": sec, "nsec": int(round((t - sec) * 1e9)) % 1_000_000_000}


def _pose(p: np.ndarray) -> dict[str, Any]:
    return {
        "position": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
        "orientation": {"x": float(p[3]), "y": float(p[4]), "z": float(p[5]), "w": float(p[6])},
    }


def _transform(t: float, child: str, p: np.ndarray, parent: str = BASE_FRAME) -> dict[str, Any]:
    return {
        "timestamp": _ts(t),
        "parent_frame_id": parent,
        "child_frame_id": child,
        "translation": {"x": float(p[0]), "y": float(p[1]), "z": float(p[2])},
        "rotation": {"x": float(p[3]), "y": float(p[4]), "z": float(p[5]), "w": float(p[6])},
    }


def _object_entity(o: SceneObject, t: float) -> dict[str, Any]:
    """A SceneUpdate entity of one object: its mesh where the catalogue has one (a
    ``TriangleListPrimitive`` in the object frame: origin at the bottom centre), else its box."""
    pose = np.array(o.pose, dtype=float)
    colour = {"r": 0.2, "g": 0.6, "b": 1.0, "a": 0.6}
    mesh = view_mesh(o.object_class)
    triangles: list[dict[str, Any]] = []
    cubes: list[dict[str, Any]] = []
    if mesh is not None:
        verts, indices = mesh
        triangles.append(
            {
                "pose": _pose(pose),
                "points": [{"x": float(x), "y": float(y), "z": float(z)} for x, y, z in verts],
                "color": colour,
                "colors": [],
                "indices": [int(i) for i in indices],
            }
        )
    else:  # the box of the object's size, its centre half its height above the frame origin
        centre = pose.copy()
        centre[:3] = pose[:3] + quat_to_matrix(pose[3:7]) @ [0.0, 0.0, float(o.size[2]) / 2]
        cubes.append(
            {
                "pose": _pose(centre),
                "size": {"x": float(o.size[0]), "y": float(o.size[1]), "z": float(o.size[2])},
                "color": colour,
            }
        )
    label = pose.copy()
    label[:3] = pose[:3] + quat_to_matrix(pose[3:7]) @ [0.0, 0.0, float(o.size[2]) + 0.03]
    return {
        "timestamp": _ts(t),
        "frame_id": BASE_FRAME,
        "id": o.name,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": "class", "value": o.object_class}],
        "arrows": [],
        "spheres": [],
        "cylinders": [],
        "lines": [],
        "triangles": triangles,
        "models": [],
        "cubes": cubes,
        "texts": [
            {
                "pose": _pose(label),
                "billboard": True,
                "font_size": 14.0,
                "scale_invariant": True,
                "color": {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0},
                "text": o.name,
            }
        ],
    }


def _scene_views(keys: Keys, t: float, objects: list[SceneObject]) -> list[tuple[str, str, dict[str, Any]]]:
    if not objects:
        return []
    tf = {"transforms": [_transform(t, o.name, o.pose) for o in objects]}
    entities = [_object_entity(o, t) for o in objects]
    return [
        (keys.foxglove("tf"), "foxglove.FrameTransforms", tf),
        (keys.foxglove("objects"), "foxglove.SceneUpdate", {"deletions": [], "entities": entities}),
    ]


def _path(t: float, poses: np.ndarray, max_poses: int = 500) -> dict[str, Any]:
    step = max(1, int(math.ceil(len(poses) / max_poses)))
    picked = poses[::step]
    if len(poses) and step > 1 and not np.array_equal(picked[-1], poses[-1]):
        picked = np.vstack([picked, poses[-1:]])
    return {"timestamp": _ts(t), "frame_id": BASE_FRAME, "poses": [_pose(p) for p in picked]}


def _image_views(keys: Keys, t: float, image: CameraImage) -> list[tuple[str, str, Any]]:
    """Camera frames as foxglove.RawImage (protobuf only: no base64 megabytes in JSON) plus base→camera."""
    views: list[tuple[str, str, Any]] = [
        (
            keys.foxglove("tf"),
            "foxglove.FrameTransforms",
            {"transforms": [_transform(t, CAMERA_FRAME, image.camera_pose)]},
        )
    ]
    if not PROTO:
        return views
    planes = [("rgb", image.rgb, "rgb8")]
    if image.depth is not None:
        planes.append(("depth", image.depth, "32FC1"))
    for name, arr, encoding in planes:
        arr = np.ascontiguousarray(arr)
        msg = PROTO["foxglove.RawImage"]()
        msg.timestamp.FromNanoseconds(int(t * 1e9))
        msg.frame_id = CAMERA_FRAME
        msg.height, msg.width = int(arr.shape[0]), int(arr.shape[1])
        msg.encoding = encoding
        msg.step = int(arr.strides[0])
        msg.data = arr.tobytes()
        views.append((keys.foxglove(f"camera/{name}"), "foxglove.RawImage", msg))
    views.append((keys.foxglove("camera/calibration"), "foxglove.CameraCalibration", _calibration(t, image)))
    return views


def _calibration(t: float, image: CameraImage) -> Any:
    """foxglove.CameraCalibration of a frame (pinhole, no distortion: the images are rectified),
    so Foxglove's 3D panel draws the frustum and projects the image."""
    k = np.asarray(image.intrinsics, float)
    msg = PROTO["foxglove.CameraCalibration"]()
    msg.timestamp.FromNanoseconds(int(t * 1e9))
    msg.frame_id = CAMERA_FRAME
    msg.height, msg.width = int(image.rgb.shape[0]), int(image.rgb.shape[1])
    msg.distortion_model = "plumb_bob"
    msg.D.extend([0.0] * 5)
    msg.K.extend(float(v) for v in k.reshape(-1))
    msg.R.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    msg.P.extend([k[0, 0], k[0, 1], k[0, 2], 0.0, k[1, 0], k[1, 1], k[1, 2], 0.0, 0.0, 0.0, 1.0, 0.0])
    return msg


def _log_view(keys: Keys, t: float, level: str, name: str, text: str) -> tuple[str, str, dict[str, Any]]:
    """A foxglove.Log line (errors and the conversation show in Foxglove's log panel)."""
    doc = {"timestamp": _ts(t), "level": level, "name": name, "message": text, "file": "", "line": 0}
    return (keys.foxglove("log"), "foxglove.Log", doc)


def foxglove_views(key: str, message: Message, t: float) -> list[tuple[str, str, Any]]:
    """(topic, well-known schema name, JSON-layout document or protobuf message) views for Foxglove/rerun."""
    parts = key.split("/")
    keys = Keys(parts[1] if len(parts) > 1 else "arm0")
    if isinstance(message, RobotState):
        return [
            (
                keys.foxglove("ee_pose"),
                "foxglove.PoseInFrame",
                {"timestamp": _ts(t), "frame_id": BASE_FRAME, "pose": _pose(message.ee_pose)},
            ),
            (
                keys.foxglove("tf"),
                "foxglove.FrameTransforms",
                {"transforms": [_transform(t, EE_FRAME, message.ee_pose)]},
            ),
        ]
    if isinstance(message, Scene):
        return _scene_views(keys, t, message.objects)
    if isinstance(message, EpisodeStarted):
        return _scene_views(keys, t, message.scene.objects) if message.scene else []
    if isinstance(message, DemonstrationRecorded):
        views = [(keys.foxglove("demonstration"), "foxglove.PosesInFrame", _path(t, message.pose))]
        if message.scene is not None:
            views += _scene_views(keys, t, message.scene.objects)
        return views
    if isinstance(message, CameraImage):
        return _image_views(keys, t, message)
    if isinstance(message, ErrorEvent):
        text = f"{message.kind} on {message.key}: {message.error}"
        return [_log_view(keys, t, "ERROR", message.source, text)]
    if isinstance(message, AgentMessage):
        return [_log_view(keys, t, "INFO", f"agent.{message.role}", message.text)]
    if isinstance(message, PlanComputed):
        tf = {"transforms": [_transform(t, f.name, f.pose) for f in message.frames]}
        return [
            (keys.foxglove("trajectory"), "foxglove.PosesInFrame", _path(t, message.trajectory.pose)),
            (keys.foxglove("tf"), "foxglove.FrameTransforms", tf),
        ]
    return []


# ---------------------------------------------------------------------------------------
