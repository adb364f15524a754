"""The event log on disk: bus envelopes in MCAP files, and the readers that get them back.

Why MCAP: one self-describing, chunked, indexed file per episode that Foxglove and rerun
open directly, that survives a crash chunk by chunk, and that training can be rebuilt from.

Layout of a file written here:

- one channel per (key expression, message type), topic = the key, message encoding
  ``json``, schema = the JSON Schema (draft 2020-12, ``jsonschema``) of exactly what each
  record holds: the envelope as it travelled (type, version, id, created, source) with the
  validated payload, arrays as ``{"dtype", "shape", "data"}`` (``float64`` as nested lists,
  images as base64 of the little-endian bytes; :mod:`shared.wire_schema`), so a generic
  tool decodes and validates every record from the file alone; readers turn a record back
  into the bus bytes (replay republishes them); a message that does not validate against
  its model (an unknown type, a future version) is kept byte for byte on a ``msgpack``
  channel without schema (channel metadata ``valid: false``);
- files written before (``msgpack`` envelope channels) are read the same way;
- Foxglove well-known schema channels (protobuf, so Foxglove *and* rerun decode them):
  ``.../foxglove/ee_pose`` (``foxglove.PoseInFrame``),
  ``.../foxglove/tf`` (``foxglove.FrameTransforms``: base→ee, base→objects),
  ``.../foxglove/objects`` (``foxglove.SceneUpdate``: object boxes with labels),
  ``.../foxglove/trajectory`` and ``.../foxglove/demonstration`` (``foxglove.PosesInFrame``),
  ``.../foxglove/camera/rgb|depth`` (``foxglove.RawImage``), ``.../foxglove/camera/calibration``
  (``foxglove.CameraCalibration``), ``.../foxglove/log`` (``foxglove.Log``); a view channel's
  log and publish times never go back (per channel);
- metadata record ``skillweave.episode`` (episode id, kind, task, start) when given.

Chunks are closed and flushed to the OS at least every ``flush_period`` (0.5 s), so a writer
killed with SIGKILL loses at most that much; :func:`repair` turns such a file into a valid one.

Usage without a bus (e.g. ``robot teach`` when no recorder runs)::

    from shared.eventlog import EpisodeWriter, read_messages
    with EpisodeWriter("recordings/demo.mcap", episode={"episode_id": eid, "kind": "demonstration"}) as w:
        w.write_message(keys.event("EpisodeStarted"), started)
        w.write_message(keys.robot_state, state)          # log time defaults to now
    for logged in read_messages("recordings/demo.mcap"):
        print(logged.key, logged.type, logged.log_time, logged.message)
"""

from __future__ import annotations

import atexit
import functools
import json
import logging
import math
import os
import threading
import time
import weakref
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Message as McapMessage
from mcap.records import Metadata as McapMetadata
from mcap.records import Schema as McapSchema
from mcap.records import Statistics as McapStatistics
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from shared import codec, wire_schema
from shared.geometry import quat_to_matrix
from shared.keys import Keys
from shared.messages import (
    MESSAGE_TYPES,
    AgentMessage,
    CameraImage,
    DemonstrationRecorded,
    Envelope,
    EpisodeStarted,
    ErrorEvent,
    Message,
    PlanComputed,
    RobotState,
    Scene,
    SceneObject,
)

log = logging.getLogger(__name__)

#: Message encoding of the envelope channels written now (JSON, described by a jsonschema).
MESSAGE_ENCODING = "json"
#: Envelope channels of older files, and messages kept as received because they do not validate.
MSGPACK_ENCODING = "msgpack"
ENVELOPE_ENCODINGS = (MESSAGE_ENCODING, MSGPACK_ENCODING)
EPISODE_METADATA = "skillweave.episode"
EPISODE_END_METADATA = "skillweave.episode_end"
BASE_FRAME = "base"
EE_FRAME = "ee"
CAMERA_FRAME = "camera"  # OpenCV convention (x right, y down, z forward), as CameraImage.camera_pose
PROFILE = "skillweave"
MCAP_MAGIC = b"\x89MCAP0\r\n"
_HEADER_OPCODE = 0x01  # the record every MCAP file starts with, right after the magic


class RecordingError(ValueError):
    """A file that cannot be read as a recording (the message names the file and says why)."""


class NotMcapError(RecordingError):
    """A file that is not MCAP at all (empty, too short, or another format): nothing to repair."""


def check_mcap(path: str | os.PathLike[str]) -> None:
    """Raise :class:`NotMcapError` unless ``path`` is MCAP: the magic, then a Header record
    (or nothing yet: a writer killed as it started).

    Why a check of its own: the mcap readers answer a foreign or tiny file with a
    ``struct.error`` traceback, or read it as an empty torn recording (and tools then
    suggested ``repair``); a file that is not MCAP has to be told apart from an MCAP file
    whose end is torn. ``FileNotFoundError``/``OSError`` for a file that cannot be opened.
    """
    with open(path, "rb") as f:
        head = f.read(len(MCAP_MAGIC) + 1)
    if not head:
        raise NotMcapError(f"{path} is empty (0 bytes): not an MCAP file")
    size = os.path.getsize(path)
    if head[: len(MCAP_MAGIC)] != MCAP_MAGIC:
        raise NotMcapError(f"{path} is not an MCAP file ({size} bytes, does not start with the MCAP magic)")
    if len(head) > len(MCAP_MAGIC) and head[-1] != _HEADER_OPCODE:
        raise NotMcapError(f"{path} is not an MCAP file ({size} bytes: the MCAP magic, then no MCAP header)")


# ---------------------------------------------------------------------------------------
# Schemas
# ---------------------------------------------------------------------------------------

_schema_cache: dict[str, bytes] = {}


def envelope_schema(type_name: str) -> bytes:
    """JSON Schema (bytes, cached) of a JSON envelope record whose payload is ``type_name``:
    :func:`shared.wire_schema.envelope_json_schema`, ``$defs`` at the root."""
    cached = _schema_cache.get(type_name)
    if cached is not None:
        return cached
    try:
        schema = wire_schema.envelope_json_schema(type_name)
    except Exception as exc:  # noqa: BLE001 - a schema we cannot express must not stop recording
        log.warning("no JSON schema for %s: %s", type_name, exc)
        schema = wire_schema.envelope_json_schema("")  # an object payload: still true of the record
        schema["properties"]["type"] = {"type": "string", "const": type_name}
        schema["title"] = type_name
    data = json.dumps(schema).encode()
    _schema_cache[type_name] = data
    return data


def is_envelope_channel(ch: McapChannel) -> bool:
    """Whether a channel holds bus envelopes (JSON, or msgpack of older files), not a Foxglove view."""
    return (
        ch.message_encoding in ENVELOPE_ENCODINGS
        and "type" in ch.metadata
        and ch.metadata.get("view") != "foxglove"
    )


_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}
_COLOR = {"type": "object", "properties": {k: {"type": "number"} for k in "rgba"}}
_FRAME_TRANSFORM = {
    "title": "foxglove.FrameTransform",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "parent_frame_id": {"type": "string"},
        "child_frame_id": {"type": "string"},
        "translation": _VEC3,
        "rotation": _QUAT,
    },
}
FOXGLOVE_SCHEMAS: dict[str, dict[str, Any]] = {
    "foxglove.PoseInFrame": {
        "title": "foxglove.PoseInFrame",
        "type": "object",
        "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE},
    },
    "foxglove.PosesInFrame": {
        "title": "foxglove.PosesInFrame",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "poses": {"type": "array", "items": _POSE},
        },
    },
    "foxglove.FrameTransform": _FRAME_TRANSFORM,
    "foxglove.Log": {
        "title": "foxglove.Log",
        "type": "object",
        "properties": {
            "timestamp": _TIME,
            "level": {"type": "string"},
            "message": {"type": "string"},
            "name": {"type": "string"},
            "file": {"type": "string"},
            "line": {"type": "integer"},
        },
    },
    "foxglove.FrameTransforms": {
        "title": "foxglove.FrameTransforms",
        "type": "object",
        "properties": {"transforms": {"type": "array", "items": _FRAME_TRANSFORM}},
    },
    "foxglove.SceneUpdate": {
        "title": "foxglove.SceneUpdate",
        "type": "object",
        "properties": {
            "deletions": {"type": "array"},
            "entities": {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {
                        "timestamp": _TIME,
                        "frame_id": {"type": "string"},
                        "id": {"type": "string"},
                        "lifetime": _TIME,
                        "frame_locked": {"type": "boolean"},
                        "cubes": {
                            "type": "array",
                            "items": {
                                "type": "object",
                                "properties": {"pose": _POSE, "size": _VEC3, "color": _COLOR},
                            },
                        },
                        "texts": {"type": "array"},
                    },
                },
            },
        },
    },
}

# Foxglove views are protobuf (the official foxglove-schemas-protobuf), which both Foxglove
# and rerun (`rerun mcap convert`, `rerun file.mcap`) decode into poses and transforms; rerun
# only shows JSON-encoded Foxglove channels as raw bytes. Without the package, JSON is the
# fallback (Foxglove still decodes it).
try:
    from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration as _PbCameraCalibration
    from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms as _PbFrameTransforms
    from foxglove_schemas_protobuf.Log_pb2 import Log as _PbLog
    from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame as _PbPoseInFrame
    from foxglove_schemas_protobuf.PosesInFrame_pb2 import PosesInFrame as _PbPosesInFrame
    from foxglove_schemas_protobuf.RawImage_pb2 import RawImage as _PbRawImage
    from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate as _PbSceneUpdate
    from google.protobuf import descriptor_pb2, json_format
    from google.protobuf.timestamp_pb2 import Timestamp as _PbTimestamp

    _PROTO: dict[str, Any] = {
        "foxglove.PoseInFrame": _PbPoseInFrame,
        "foxglove.PosesInFrame": _PbPosesInFrame,
        "foxglove.FrameTransforms": _PbFrameTransforms,
        "foxglove.SceneUpdate": _PbSceneUpdate,
        "foxglove.RawImage": _PbRawImage,
        "foxglove.CameraCalibration": _PbCameraCalibration,
        "foxglove.Log": _PbLog,
    }
except ImportError:  # pragma: no cover - the package is a declared dependency
    _PROTO = {}

FOXGLOVE_ENCODING = "protobuf" if _PROTO else "json"


def foxglove_schema(name: str) -> tuple[str, bytes]:
    """(schema encoding, schema data) of a Foxglove view channel."""
    if _PROTO:
        fds = descriptor_pb2.FileDescriptorSet()
        seen: set[str] = set()

        def add(fd: Any) -> None:
            for dep in fd.dependencies:
                if dep.name not in seen:
                    seen.add(dep.name)
                    add(dep)
            fd.CopyToProto(fds.file.add())

        add(_PROTO[name].DESCRIPTOR.file)
        return "protobuf", fds.SerializeToString()
    return "jsonschema", json.dumps(FOXGLOVE_SCHEMAS[name]).encode()


def _proto_json(value: Any, key: str = "") -> Any:
    if isinstance(value, dict):
        if key == "timestamp" and set(value) == {"sec", "nsec"}:
            return _PbTimestamp(seconds=value["sec"], nanos=value["nsec"]).ToJsonString()
        if key == "lifetime" and set(value) == {"sec", "nsec"}:
            return f"{value['sec']}.{value['nsec']:09d}s"
        return {k: _proto_json(v, k) for k, v in value.items()}
    if isinstance(value, list):
        return [_proto_json(v, key) for v in value]
    return value


def encode_view(name: str, doc: Any) -> bytes:
    """Serialise a Foxglove view document (JSON layout, or a ready protobuf message) for its channel."""
    if hasattr(doc, "SerializeToString"):
        return bytes(doc.SerializeToString())
    if _PROTO:
        msg = _PROTO[name]()
        json_format.ParseDict(_proto_json(doc), msg)
        return bytes(msg.SerializeToString())
    return json.dumps(doc).encode()


def decode_view(name: str, data: bytes) -> dict[str, Any]:
    """A view record back as a dict (protobuf field names; timestamps as RFC 3339 strings)."""
    if _PROTO:
        msg = _PROTO[name]()
        msg.ParseFromString(data)
        return dict(json_format.MessageToDict(msg, preserving_proto_field_name=True))
    return dict(json.loads(data))


# ---------------------------------------------------------------------------------------
# Foxglove views of skillweave messages
# ---------------------------------------------------------------------------------------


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


#: Object meshes in the Foxglove view are decimated to about this many triangles (a YCB scan
#: has 16,000: 1 MB of doubles per object per scene update).
MESH_TRIANGLES = 1500


@functools.cache
def view_mesh(object_class: str) -> tuple[np.ndarray, np.ndarray] | None:
    """A light mesh ``(vertices (V, 3), indices (3F,))`` of a catalogue object for the view, or
    None when the class has no mesh. Cached: loading and decimating a scan takes ~0.3 s, once."""
    from shared import objects

    try:
        verts, faces = objects.load_mesh(object_class)
    except (KeyError, FileNotFoundError, OSError, ValueError):
        return None
    verts, faces = decimate(np.asarray(verts, float), np.asarray(faces, np.int64), MESH_TRIANGLES)
    return verts, faces.reshape(-1).astype(np.uint32)


def decimate(verts: np.ndarray, faces: np.ndarray, target: int) -> tuple[np.ndarray, np.ndarray]:
    """Vertex clustering: merge the vertices of each cell of a grid, drop faces that collapse;
    the grid is refined until just under ``target`` faces remain (no mesh library needed)."""
    if len(faces) <= target:
        return verts, faces
    lo, hi = verts.min(axis=0), verts.max(axis=0)
    extent = float(np.max(hi - lo)) or 1.0
    best: tuple[np.ndarray, np.ndarray] | None = None
    for cells in (8, 12, 16, 20, 24, 32, 40, 48, 64):
        cell = np.minimum(np.floor((verts - lo) / (extent / cells)).astype(np.int64), cells)
        _, cluster = np.unique(
            (cell[:, 0] * (cells + 1) + cell[:, 1]) * (cells + 1) + cell[:, 2], return_inverse=True
        )
        cluster = cluster.reshape(-1)
        n = int(cluster.max()) + 1
        centres = np.zeros((n, 3))
        np.add.at(centres, cluster, verts)
        centres /= np.bincount(cluster, minlength=n)[:, None]
        f = cluster[faces]
        keep = (f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])
        f = f[keep]
        _, first = np.unique(np.sort(f, axis=1) @ np.array([n * n, n, 1], np.int64), return_index=True)
        f = f[np.sort(first)]  # each triangle once (its winding kept)
        if len(f) > target:
            break
        best = (centres, f)
    if best is None:
        return verts, faces[:target]
    used = np.unique(best[1])
    remap = np.full(len(best[0]), -1, np.int64)
    remap[used] = np.arange(len(used))
    return best[0][used], remap[best[1]]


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
    if not _PROTO:
        return views
    planes = [("rgb", image.rgb, "rgb8")]
    if image.depth is not None:
        planes.append(("depth", image.depth, "32FC1"))
    for name, arr, encoding in planes:
        arr = np.ascontiguousarray(arr)
        msg = _PROTO["foxglove.RawImage"]()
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
    msg = _PROTO["foxglove.CameraCalibration"]()
    msg.timestamp.FromNanoseconds(int(t * 1e9))
    msg.frame_id = CAMERA_FRAME
    msg.height, msg.width = int(image.rgb.shape[0]), int(image.rgb.shape[1])
    msg.distortion_model = "plumb_bob"
    msg.D.extend([0.0] * 5)
    msg.K.extend(float(v) for v in k.reshape(-1))
    msg.R.extend([1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0])
    msg.P.extend([k[0, 0], k[0, 1], k[0, 2], 0.0, k[1, 0], k[1, 1], k[1, 2], 0.0, 0.0, 0.0, 1.0, 0.0])
    return msg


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
        return [
            (
                keys.foxglove("log"),
                "foxglove.Log",
                {
                    "timestamp": _ts(t),
                    "level": "ERROR",
                    "name": message.source,
                    "message": f"{message.kind} on {message.key}: {message.error}",
                    "file": "",
                    "line": 0,
                },
            )
        ]
    if isinstance(message, AgentMessage):
        return [
            (
                keys.foxglove("log"),
                "foxglove.Log",
                {
                    "timestamp": _ts(t),
                    "level": "INFO",
                    "name": f"agent.{message.role}",
                    "message": message.text,
                    "file": "",
                    "line": 0,
                },
            )
        ]
    if isinstance(message, PlanComputed):
        tf = {"transforms": [_transform(t, f.name, f.pose) for f in message.frames]}
        return [
            (keys.foxglove("trajectory"), "foxglove.PosesInFrame", _path(t, message.trajectory.pose)),
            (keys.foxglove("tf"), "foxglove.FrameTransforms", tf),
        ]
    return []


# ---------------------------------------------------------------------------------------
# Writing
# ---------------------------------------------------------------------------------------


#: Writers still open; closed at interpreter exit so a normal exit never leaves a torn file.
_OPEN_WRITERS: weakref.WeakSet[EpisodeWriter] = weakref.WeakSet()


@atexit.register
def _close_open_writers() -> None:
    for w in list(_OPEN_WRITERS):
        try:
            w.close(end={"outcome": "interrupted", "reason": "process exited"} if w.episode else None)
        except Exception:  # noqa: BLE001 - best effort at exit
            pass


class EpisodeWriter:
    """Append bus envelopes to one MCAP file; thread-safe; flushes at least every ``flush_period``.

    ``episode`` (strings) goes into a ``skillweave.episode`` metadata record at the start.
    Call :meth:`close` (or use ``with``) to write the index and summary; a file whose writer
    died without closing can be fixed with :func:`repair`.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        episode: dict[str, Any] | None = None,
        flush_period: float = 0.5,
        foxglove: bool = True,
        chunk_size: int = 1024 * 1024,
        compression: str = "zstd",
        foxglove_rate: float = 100.0,
    ) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        comp = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}[
            compression
        ]
        self._writer = Writer(self._file, chunk_size=chunk_size, compression=comp)
        self._writer.start(profile=PROFILE, library="skillweave")
        self._lock = threading.Lock()
        self._schemas: dict[tuple[str, str], int] = {}
        self._channels: dict[tuple[str, str, str], int] = {}
        self._sequence: dict[int, int] = {}
        self._view_time: dict[int, int] = {}  # last log time (ns) written on each view channel
        self._foxglove = foxglove
        #: Foxglove views of a high-rate stream are thinned to this rate (the envelopes never are).
        self._view_period = 1.0 / foxglove_rate if foxglove_rate > 0 else 0.0
        self._view_last: dict[str, float] = {}
        self.flush_period = flush_period
        self.count = 0  # envelopes written (Foxglove views not counted)
        self.first_log_time: float | None = None
        self.last_log_time: float | None = None
        self._dirty = False
        self._last_flush = time.monotonic()
        self.closed = False
        self.episode = {k: str(v) for k, v in (episode or {}).items() if v is not None}
        if self.episode:
            self._writer.add_metadata(EPISODE_METADATA, self.episode)
        self._file.flush()
        self._stop = threading.Event()
        self._flusher = threading.Thread(
            target=self._flush_loop, name=f"mcap-flush:{self.path.name}", daemon=True
        )
        self._flusher.start()
        _OPEN_WRITERS.add(self)

    # -- channels ---------------------------------------------------------------------------
    def _schema_id(self, name: str, encoding: str, data: bytes) -> int:
        sid = self._schemas.get((name, encoding))
        if sid is None:
            sid = self._writer.register_schema(name=name, encoding=encoding, data=data)
            self._schemas[(name, encoding)] = sid
        return sid

    def _channel_id(self, topic: str, type_name: str, encoding: str) -> int:
        cid = self._channels.get((topic, type_name, encoding))
        if cid is None:
            cls = MESSAGE_TYPES.get(type_name)
            if encoding == MESSAGE_ENCODING:
                sid = self._schema_id(type_name, "jsonschema", envelope_schema(type_name))
                meta = {
                    "type": type_name,
                    "version": str(cls.VERSION if cls else ""),
                    "profile": wire_schema.PROFILE,
                }
            elif encoding == MSGPACK_ENCODING:  # kept as received: no schema describes it
                sid = 0
                meta = {"type": type_name, "version": str(cls.VERSION if cls else ""), "valid": "false"}
            else:
                schema_encoding, schema_data = foxglove_schema(type_name)
                sid = self._schema_id(type_name, schema_encoding, schema_data)
                meta = {"view": "foxglove"}
            cid = self._writer.register_channel(
                topic=topic, message_encoding=encoding, schema_id=sid, metadata=meta
            )
            self._channels[(topic, type_name, encoding)] = cid
        return cid

    # -- writing ----------------------------------------------------------------------------
    def write_raw(
        self,
        key: str,
        raw: bytes,
        *,
        log_time: float | None = None,
        envelope: Envelope | None = None,
        message: Message | None = None,
    ) -> None:
        """Write an encoded envelope. Invalid bytes raise :class:`codec.DecodeError` (nothing written).

        A message that validates is written as JSON (its model's dump, :mod:`shared.wire_schema`);
        one that does not (unknown type, future version) byte for byte as msgpack."""
        if envelope is None:
            envelope = codec.decode_envelope(raw)
        if message is None:
            try:
                message = codec.message_from_envelope(envelope)
            except codec.DecodeError:
                message = None
        encoding, data = MSGPACK_ENCODING, raw
        if message is not None:
            try:
                data = wire_schema.envelope_to_json(
                    {
                        "type": envelope.type,
                        "version": envelope.version,
                        "id": envelope.id,
                        "created": envelope.created,
                        "source": envelope.source,
                        "payload": message.model_dump(mode="python", by_alias=True),
                    }
                )
                encoding = MESSAGE_ENCODING
            except (ValueError, TypeError) as exc:  # NaN or bytes in a free-form field: keep it as sent
                log.debug("%s on %s kept as msgpack: %s", envelope.type, key, exc)
        t = time.time() if log_time is None else log_time
        log_ns = int(t * 1e9)
        pub_ns = int(envelope.created * 1e9)
        views: list[tuple[str, str, Any]] = []
        throttle = f"{key}|{envelope.type}"  # views are thinned per source stream
        if self._foxglove and message is not None:
            if t - self._view_last.get(throttle, -math.inf) >= self._view_period:
                views = foxglove_views(key, message, t)
        with self._lock:
            if self.closed:
                raise ValueError(f"{self.path} is closed")
            cid = self._channel_id(key, envelope.type, encoding)
            seq = self._sequence.get(cid, 0)
            self._sequence[cid] = seq + 1
            self._writer.add_message(
                channel_id=cid, log_time=log_ns, data=data, publish_time=pub_ns, sequence=seq
            )
            if views:
                self._view_last[throttle] = t
            for topic, schema_name, doc in views:
                vid = self._channel_id(topic, schema_name, FOXGLOVE_ENCODING)
                # A view is made here, now: its publish time is its log time, and neither goes
                # back on its channel (tf gathers views of several senders' messages, whose
                # creation times interleave; `mcap check` flags a channel whose times go back).
                view_ns = max(log_ns, self._view_time.get(vid, log_ns))
                self._view_time[vid] = view_ns
                vseq = self._sequence.get(vid, 0)
                self._sequence[vid] = vseq + 1
                self._writer.add_message(
                    channel_id=vid,
                    log_time=view_ns,
                    data=encode_view(schema_name, doc),
                    publish_time=view_ns,
                    sequence=vseq,
                )
            self.count += 1
            if self.first_log_time is None:
                self.first_log_time = t
            self.last_log_time = t
            self._dirty = True
            if time.monotonic() - self._last_flush >= self.flush_period:
                self._flush_locked()

    def write_message(
        self, key: str, message: Message, *, log_time: float | None = None, source: str = ""
    ) -> None:
        """Encode a message in an envelope and write it."""
        raw = codec.encode(message, source=source)
        self.write_raw(key, raw, log_time=log_time, message=message)

    def _flush_locked(self) -> None:
        self._writer.flush()  # closes the open chunk and flushes the stream to the OS
        self._dirty = False
        self._last_flush = time.monotonic()

    def flush(self) -> None:
        with self._lock:
            if not self.closed:
                self._flush_locked()

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_period / 2):
            with self._lock:
                if self.closed:
                    return
                if self._dirty and time.monotonic() - self._last_flush >= self.flush_period:
                    self._flush_locked()

    def close(self, end: dict[str, Any] | None = None) -> None:
        """Finish the file (index, summary); ``end`` goes into a ``skillweave.episode_end`` record."""
        with self._lock:
            if self.closed:
                return
            if end:
                self._writer.add_metadata(
                    EPISODE_END_METADATA, {k: str(v) for k, v in end.items() if v is not None}
                )
            self._writer.finish()
            self._file.close()
            self.closed = True
        self._stop.set()

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------


@dataclass
class LoggedMessage:
    """One envelope read back from a file."""

    key: str
    type: str
    log_time: float  # unix seconds at the recorder
    publish_time: float  # envelope creation time at the sender
    data: bytes = field(repr=False)  # the record as stored
    encoding: str = MSGPACK_ENCODING  # of ``data``: json (written now) or msgpack (older files)
    _message: Message | None = field(default=None, repr=False)
    _raw: bytes | None = field(default=None, repr=False)

    @property
    def raw(self) -> bytes:
        """The envelope as bus bytes (msgpack; what replay republishes). A JSON record is
        encoded back (:class:`codec.DecodeError` if it is malformed)."""
        if self._raw is None:
            self._raw = self.data if self.encoding == MSGPACK_ENCODING else _json_to_msgpack(self.data)
        return self._raw

    @property
    def envelope(self) -> Envelope:
        """The envelope, payload arrays as numpy (:class:`codec.DecodeError` if malformed)."""
        if self.encoding == MSGPACK_ENCODING:
            return codec.decode_envelope(self.data)
        try:  # straight from the JSON: no detour through msgpack bytes
            return Envelope.model_validate(wire_schema.envelope_from_json(self.data))
        except Exception as exc:  # noqa: BLE001 - a damaged record is a decode error like any other
            why = f"malformed JSON envelope record: {type(exc).__name__}: {exc}"
            raise codec.DecodeError(why[:2000], kind="decode") from None

    @property
    def message(self) -> Message:
        """Decoded and validated (raises :class:`codec.DecodeError` for an invalid record)."""
        if self._message is None:
            self._message = codec.message_from_envelope(self.envelope)
        return self._message


@dataclass
class FileContents:
    """Everything a tolerant read of one file found."""

    schemas: dict[int, McapSchema]
    channels: dict[int, McapChannel]
    messages: list[McapMessage]
    metadata: list[McapMetadata]
    complete: bool  # footer reached: the writer closed the file
    error: str | None  # why reading stopped early, if it did
    statistics: McapStatistics | None = None


def read_records(path: str | os.PathLike[str]) -> FileContents:
    """Read every complete record in file order, stopping quietly at a truncated/corrupt tail.

    Works on files whose writer was killed: complete chunks are recovered, the partial one
    (and anything after a CRC mismatch) is dropped.
    """
    schemas: dict[int, McapSchema] = {}
    channels: dict[int, McapChannel] = {}
    messages: list[McapMessage] = []
    metadata: list[McapMetadata] = []
    complete = False
    error: str | None = None
    stats: McapStatistics | None = None
    with open(path, "rb") as f:
        reader = StreamReader(f, validate_crcs=True, record_size_limit=1 << 31)
        try:
            for rec in reader.records:
                if isinstance(rec, McapMessage):
                    messages.append(rec)
                elif isinstance(rec, McapChannel):
                    channels[rec.id] = rec
                elif isinstance(rec, McapSchema):
                    schemas[rec.id] = rec
                elif isinstance(rec, McapMetadata):
                    metadata.append(rec)
                elif isinstance(rec, McapStatistics):
                    stats = rec
            complete = True
        except (McapError, ValueError, EOFError, OSError, KeyError) as exc:
            error = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        except Exception as exc:  # noqa: BLE001 - zstd/struct errors of a torn tail
            error = f"{type(exc).__name__}: {exc}"
    return FileContents(schemas, channels, messages, metadata, complete, error, stats)


def read_envelopes(
    path: str | os.PathLike[str], *, types: Iterable[str] | None = None, keys: Iterable[str] | None = None
) -> Iterator[LoggedMessage]:
    """Yield the file's bus envelopes in log-time order (Foxglove view channels skipped).

    Reads complete files through their index and crashed ones tolerantly (see :func:`read_records`).
    """
    check_mcap(path)
    want_types = set(types) if types else None
    want_keys = set(keys) if keys else None

    def keep(ch: McapChannel) -> bool:
        if not is_envelope_channel(ch):
            return False
        t = ch.metadata.get("type", "")
        return (want_types is None or t in want_types) and (want_keys is None or ch.topic in want_keys)

    indexed = False
    yielded = 0
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is not None and summary.chunk_indexes:
                indexed = True
                topics = [ch.topic for ch in summary.channels.values() if keep(ch)]
                if not topics:
                    return
                for _schema, ch, msg in reader.iter_messages(topics=topics, log_time_order=True):
                    if keep(ch):
                        yield _logged(ch, msg)
                        yielded += 1
                return
    except Exception as exc:  # noqa: BLE001 - zstd/struct/CRC errors of a damaged file
        if indexed:  # closed cleanly, then damaged: say so instead of a zstd traceback
            raise RecordingError(
                f"{path} is damaged (after {yielded} messages: {type(exc).__name__}: {exc}); "
                "`skillweave recordings repair` recovers its readable part"
            ) from None
    contents = read_records(path)
    rows: list[tuple[McapMessage, McapChannel]] = []
    for m in contents.messages:
        channel = contents.channels.get(m.channel_id)
        if channel is not None and keep(channel):
            rows.append((m, channel))
    rows.sort(key=lambda r: r[0].log_time)  # stable: equal times keep file order
    for msg, ch in rows:
        yield _logged(ch, msg)


def _logged(ch: McapChannel, msg: McapMessage) -> LoggedMessage:
    return LoggedMessage(
        key=ch.topic,
        type=ch.metadata.get("type", ""),
        log_time=msg.log_time / 1e9,
        publish_time=msg.publish_time / 1e9,
        data=bytes(msg.data),
        encoding=ch.message_encoding,
    )


def _json_to_msgpack(data: bytes) -> bytes:
    """A JSON envelope record as the msgpack bytes the bus carries (arrays as extension type 1)."""
    try:
        envelope = wire_schema.envelope_from_json(data)
        return bytes(msgpack.packb(envelope, default=codec._default, use_bin_type=True))
    except Exception as exc:  # noqa: BLE001 - a damaged record is a decode error like any other
        raise codec.DecodeError(
            f"malformed JSON envelope record: {type(exc).__name__}: {exc}"[:2000]
        ) from None


def read_messages(
    path: str | os.PathLike[str], *, types: Iterable[str] | None = None, skip_invalid: bool = True
) -> Iterator[LoggedMessage]:
    """Like :func:`read_envelopes`, with ``.message`` decoded; invalid records skipped (logged)."""
    for logged in read_envelopes(path, types=types):
        try:
            _ = logged.message
        except codec.DecodeError as exc:
            if not skip_invalid:
                raise
            log.warning("%s: skipping invalid %s on %s: %s", path, logged.type, logged.key, exc)
            continue
        yield logged


def read_merged(
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]], *, types: Iterable[str] | None = None
) -> list[LoggedMessage]:
    """Every valid message in the recordings (files and/or directories), each envelope once,
    in log-time order.

    Why the dedupe: the recorder copies an execution's plan events (written to the session
    file as they arrive) into the execution's own file, and ``repair`` writes a file's copy;
    a reader merging a directory would otherwise see those envelopes twice."""
    seen: set[str] = set()
    out: list[LoggedMessage] = []
    for path in recording_files(paths):
        for logged in read_messages(path, types=types):
            ident = logged.envelope.id
            if ident in seen:
                continue
            seen.add(ident)
            out.append(logged)
    out.sort(key=lambda m: m.log_time)  # stable: equal times keep file order
    return out


def recording_files(paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]]) -> list[Path]:
    """MCAP files from files and/or directories (searched recursively), sorted by name."""
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    out: list[Path] = []
    for p in paths:
        p = Path(p)
        if p.is_dir():
            out.extend(sorted(p.rglob("*.mcap")))
        elif p.exists():
            out.append(p)
        else:
            raise FileNotFoundError(f"no such recording file or directory: {p}")
    return out


def load_demonstrations(
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    *,
    task: str | None = None,
    on_error: Callable[[Path, RecordingError], None] | None = None,
) -> list[DemonstrationRecorded]:
    """Every valid ``DemonstrationRecorded`` event in the recordings (files or directories).

    Sorted by log time; duplicates of one episode id (e.g. a file and its repaired copy)
    are kept once. ``task`` filters by task name. Crashed files are read tolerantly; a file
    that is not MCAP or is damaged is skipped (one bad file must not hide the others) and
    reported to ``on_error(path, error)`` (default: a logged warning) so callers can say which.
    """
    found: list[tuple[float, DemonstrationRecorded]] = []
    seen: set[str] = set()
    for path in recording_files(paths):
        try:
            demos = [
                (logged.log_time, logged.envelope.id, logged.message)
                for logged in read_messages(path, types=[DemonstrationRecorded.TYPE])
            ]
        except RecordingError as exc:
            if on_error is not None:
                on_error(path, exc)
            else:
                log.warning("skipping %s", exc)
            continue
        for log_time, envelope_id, demo in demos:
            assert isinstance(demo, DemonstrationRecorded)
            if task is not None and demo.task != task:
                continue
            ident = f"{demo.episode_id}:{envelope_id}"
            if ident in seen:
                continue
            seen.add(ident)
            found.append((log_time, demo))
    found.sort(key=lambda x: x[0])
    return [d for _, d in found]


# ---------------------------------------------------------------------------------------
# Summaries and repair
# ---------------------------------------------------------------------------------------


def summarize(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Channels with counts, time span, episode metadata, whether the file was closed cleanly.

    A closed file is summarised from its summary section (fast, whatever its size); a torn
    one by reading every complete record. Raises :class:`NotMcapError` for a file that is
    not MCAP (a torn MCAP file is summarised, ``complete`` False: that one ``repair`` fixes).
    """
    check_mcap(path)
    fast = _summary_section(path)
    if fast is not None:
        schemas, channels_by_id, counts, t_min, t_max, metadata = fast
        complete, error = True, None
    else:
        contents = read_records(path)
        schemas, channels_by_id, metadata = contents.schemas, contents.channels, contents.metadata
        complete, error = contents.complete, contents.error
        counts = {}
        t_min = t_max = None
        for m in contents.messages:
            counts[m.channel_id] = counts.get(m.channel_id, 0) + 1
            t_min = m.log_time if t_min is None else min(t_min, m.log_time)
            t_max = m.log_time if t_max is None else max(t_max, m.log_time)
    episode: dict[str, str] = {}
    end: dict[str, str] = {}
    for md in metadata:
        if md.name == EPISODE_METADATA:
            episode = dict(md.metadata)
        elif md.name == EPISODE_END_METADATA:
            end = dict(md.metadata)
    channels: list[dict[str, Any]] = []
    for cid, ch in sorted(channels_by_id.items()):
        schema = schemas.get(ch.schema_id)
        channels.append(
            {
                "topic": ch.topic,
                "schema": schema.name if schema else "",
                "encoding": ch.message_encoding,
                "messages": counts.get(cid, 0),
                "envelopes": is_envelope_channel(ch),
            }
        )
    envelopes = sum(int(c["messages"]) for c in channels if c["envelopes"])
    return {
        "path": str(path),
        "bytes": os.path.getsize(path),
        "complete": complete,
        "error": error,
        "episode": episode,
        "end": end,
        "messages": envelopes,
        "records": sum(counts.values()),
        "start": t_min / 1e9 if t_min is not None else None,
        "end_time": t_max / 1e9 if t_max is not None else None,
        "duration": (t_max - t_min) / 1e9 if t_min is not None and t_max is not None else 0.0,
        "channels": channels,
    }


def _summary_section(
    path: str | os.PathLike[str],
) -> (
    tuple[
        dict[int, McapSchema],
        dict[int, McapChannel],
        dict[int, int],
        int | None,
        int | None,
        list[McapMetadata],
    ]
    | None
):
    """What the summary section of a cleanly closed file says, or None (torn or unindexed file)."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            stats = summary.statistics
            metadata = list(reader.iter_metadata())
    except Exception:  # noqa: BLE001 - struct/zstd errors of a torn tail: read it tolerantly instead
        return None
    empty = stats.message_count == 0
    return (
        dict(summary.schemas),
        dict(summary.channels),
        dict(stats.channel_message_counts),
        None if empty else stats.message_start_time,
        None if empty else stats.message_end_time,
        metadata,
    )


@dataclass
class RepairReport:
    source: str
    output: str
    messages: int  # all records recovered, Foxglove views included
    envelopes: int
    channels: int
    was_complete: bool
    stopped_because: str | None
    last_log_time: float | None


def repair(
    source: str | os.PathLike[str], output: str | os.PathLike[str], *, force: bool = False
) -> RepairReport:
    """Write a valid, indexed MCAP with every complete record of ``source`` (which may be torn).

    Raises :class:`NotMcapError` (a ``ValueError``) for a file that is not MCAP at all,
    ``FileNotFoundError``, and ``FileExistsError`` when ``output`` exists and ``force`` is
    not set (a repair must never silently replace a recording).
    """
    source, output = Path(source), Path(output)
    if not source.exists():
        raise FileNotFoundError(f"no such file: {source}")
    if source.resolve() == output.resolve():
        raise ValueError("repair writes a new file: give an output path other than the source")
    try:
        check_mcap(source)
    except NotMcapError as exc:
        raise NotMcapError(f"{exc}; repair only recovers MCAP files whose end is torn") from None
    if output.exists() and not force:
        raise FileExistsError(f"{output} exists; pass --force to overwrite it")
    contents = read_records(source)
    output.parent.mkdir(parents=True, exist_ok=True)
    tmp = output.with_name(output.name + ".tmp")
    envelopes = 0
    with open(tmp, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD)
        w.start(profile=PROFILE, library="skillweave repair")
        schema_map: dict[int, int] = {}
        for sid, s in contents.schemas.items():
            schema_map[sid] = w.register_schema(name=s.name, encoding=s.encoding, data=s.data)
        channel_map: dict[int, int] = {}
        for cid, ch in contents.channels.items():
            channel_map[cid] = w.register_channel(
                topic=ch.topic,
                message_encoding=ch.message_encoding,
                schema_id=schema_map.get(ch.schema_id, 0),
                metadata=ch.metadata,
            )
        envelope_channels = {cid for cid, ch in contents.channels.items() if is_envelope_channel(ch)}
        for md in contents.metadata:
            w.add_metadata(md.name, dict(md.metadata))
        last = None
        for m in contents.messages:
            if m.channel_id not in channel_map:
                continue
            w.add_message(
                channel_id=channel_map[m.channel_id],
                log_time=m.log_time,
                data=m.data,
                publish_time=m.publish_time,
                sequence=m.sequence,
            )
            envelopes += m.channel_id in envelope_channels
            last = m.log_time if last is None else max(last, m.log_time)
        if not contents.complete:
            w.add_metadata(
                "skillweave.repair", {"source": str(source), "stopped_because": contents.error or ""}
            )
        w.finish()
    os.replace(tmp, output)
    return RepairReport(
        str(source),
        str(output),
        len(contents.messages),
        envelopes,
        len(contents.channels),
        contents.complete,
        contents.error,
        last / 1e9 if last is not None else None,
    )
