"""Reading: envelopes back from complete and torn files, merged directories, and the
demonstrations training is rebuilt from.
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import msgpack
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Message as McapMessage
from mcap.records import Metadata as McapMetadata
from mcap.records import Schema as McapSchema
from mcap.records import Statistics as McapStatistics
from mcap.stream_reader import StreamReader

from shared import codec, wire_schema
from shared.messages import (
    DemonstrationRecorded,
    Envelope,
    Message,
)

from .format import MSGPACK_ENCODING, RecordingError, check_mcap, is_envelope_channel

log = logging.getLogger(__name__)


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
    paths: str | os.PathLike[str] | Iterable[str | os.PathLike[str]],
    *,
    types: Iterable[str] | None = None,
    skipped: list[tuple[str, str]] | None = None,
) -> list[LoggedMessage]:
    """Every valid message in the recordings (files and/or directories), each envelope once,
    in log-time order.

    Why the dedupe: the recorder copies an execution's plan events (written to the session
    file as they arrive) into the execution's own file, and ``repair`` writes a file's copy;
    a reader merging a directory would otherwise see those envelopes twice.

    With ``skipped`` a file that cannot be read (truncated, corrupt) is left out whole and
    listed there as ``(path, why)``, and the others are still read; without it the error is
    raised."""
    seen: set[str] = set()
    out: list[LoggedMessage] = []
    for path in recording_files(paths):
        try:
            logged_all = list(read_messages(path, types=types))
        except Exception as exc:  # noqa: BLE001 - mcap/zstd/lz4 raise their own types for a corrupt file
            if skipped is None:
                raise
            why = f"cannot be read ({type(exc).__name__}: {exc})"
            log.warning("skipping %s: %s", path, why)
            skipped.append((str(path), why))
            continue
        for logged in logged_all:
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
