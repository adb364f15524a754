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

Parts: :mod:`.format` (encodings, metadata names, the MCAP check, envelope schemas),
:mod:`.writer`, :mod:`.reader`, :mod:`.summary`, :mod:`.repair`, and the Foxglove views the
writer adds (:mod:`.foxglove` schemas and encoding, :mod:`.views`, :mod:`.mesh`); they stay
in ``shared`` because the writer itself writes them (``robot teach`` records without a
recorder). Import from ``shared.eventlog``: the parts are an implementation detail.
"""

from __future__ import annotations

from .format import (
    BASE_FRAME,
    CAMERA_FRAME,
    EE_FRAME,
    ENVELOPE_ENCODINGS,
    EPISODE_END_METADATA,
    EPISODE_METADATA,
    MCAP_MAGIC,
    MESSAGE_ENCODING,
    MSGPACK_ENCODING,
    PROFILE,
    NotMcapError,
    RecordingError,
    check_mcap,
    envelope_schema,
    is_envelope_channel,
)
from .foxglove import FOXGLOVE_ENCODING, FOXGLOVE_SCHEMAS, decode_view, encode_view, foxglove_schema
from .mesh import MESH_TRIANGLES, decimate, view_mesh
from .reader import (
    FileContents,
    LoggedMessage,
    load_demonstrations,
    read_envelopes,
    read_merged,
    read_messages,
    read_records,
    recording_files,
)
from .repair import RepairReport, repair
from .summary import summarize
from .views import foxglove_views
from .writer import EpisodeWriter

__all__ = [
    "BASE_FRAME",
    "CAMERA_FRAME",
    "EE_FRAME",
    "ENVELOPE_ENCODINGS",
    "EPISODE_END_METADATA",
    "EPISODE_METADATA",
    "FOXGLOVE_ENCODING",
    "FOXGLOVE_SCHEMAS",
    "MCAP_MAGIC",
    "MESH_TRIANGLES",
    "MESSAGE_ENCODING",
    "MSGPACK_ENCODING",
    "PROFILE",
    "EpisodeWriter",
    "FileContents",
    "LoggedMessage",
    "NotMcapError",
    "RecordingError",
    "RepairReport",
    "check_mcap",
    "decimate",
    "decode_view",
    "encode_view",
    "envelope_schema",
    "foxglove_schema",
    "foxglove_views",
    "is_envelope_channel",
    "load_demonstrations",
    "read_envelopes",
    "read_merged",
    "read_messages",
    "read_records",
    "recording_files",
    "repair",
    "summarize",
    "view_mesh",
]
