"""Writing: :class:`EpisodeWriter` appends bus envelopes (and their Foxglove views) to one
MCAP file and flushes at least every ``flush_period``.
"""

from __future__ import annotations

import atexit
import logging
import math
import os
import threading
import time
import weakref
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from shared import codec, wire_schema
from shared.messages import (
    MESSAGE_TYPES,
    Envelope,
    Message,
)

from .format import (
    EPISODE_END_METADATA,
    EPISODE_METADATA,
    MESSAGE_ENCODING,
    MSGPACK_ENCODING,
    PROFILE,
    envelope_schema,
)
from .foxglove import FOXGLOVE_ENCODING, encode_view, foxglove_schema
from .views import foxglove_views

log = logging.getLogger(__name__)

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
