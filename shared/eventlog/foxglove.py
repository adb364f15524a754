"""Foxglove well-known schemas and their encoding (protobuf where the official package is
installed, so Foxglove *and* rerun decode the views; JSON Schema otherwise).
"""

from __future__ import annotations

import json
from typing import Any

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

    PROTO: dict[str, Any] = {
        "foxglove.PoseInFrame": _PbPoseInFrame,
        "foxglove.PosesInFrame": _PbPosesInFrame,
        "foxglove.FrameTransforms": _PbFrameTransforms,
        "foxglove.SceneUpdate": _PbSceneUpdate,
        "foxglove.RawImage": _PbRawImage,
        "foxglove.CameraCalibration": _PbCameraCalibration,
        "foxglove.Log": _PbLog,
    }
except ImportError:  # pragma: no cover - the package is a declared dependency
    PROTO = {}

FOXGLOVE_ENCODING = "protobuf" if PROTO else "json"


def foxglove_schema(name: str) -> tuple[str, bytes]:
    """(schema encoding, schema data) of a Foxglove view channel."""
    if PROTO:
        fds = descriptor_pb2.FileDescriptorSet()
        seen: set[str] = set()

        def add(fd: Any) -> None:
            for dep in fd.dependencies:
                if dep.name not in seen:
                    seen.add(dep.name)
                    add(dep)
            fd.CopyToProto(fds.file.add())

        add(PROTO[name].DESCRIPTOR.file)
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
    if PROTO:
        msg = PROTO[name]()
        json_format.ParseDict(_proto_json(doc), msg)
        return bytes(msg.SerializeToString())
    return json.dumps(doc).encode()


def decode_view(name: str, data: bytes) -> dict[str, Any]:
    """A view record back as a dict (protobuf field names; timestamps as RFC 3339 strings)."""
    if PROTO:
        msg = PROTO[name]()
        msg.ParseFromString(data)
        return dict(json_format.MessageToDict(msg, preserving_proto_field_name=True))
    return dict(json.loads(data))


# ---------------------------------------------------------------------------------------
# Foxglove views of skillweave messages
# ---------------------------------------------------------------------------------------
