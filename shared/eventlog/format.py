"""What every part of the event log agrees on: encodings, metadata names, frames, the MCAP
check, the JSON Schema of an envelope record, and which channels hold envelopes.
"""

from __future__ import annotations

import json
import logging
import os

from mcap.records import Channel as McapChannel

from shared import wire_schema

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
