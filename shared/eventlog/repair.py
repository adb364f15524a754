"""Repair: a valid, indexed copy of every complete record of a torn recording."""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

from mcap.writer import CompressionType, Writer

from .format import PROFILE, NotMcapError, check_mcap, is_envelope_channel
from .reader import read_records


@dataclass
class RepairReport:
    """What a repair recovered, and why reading the source stopped (None: it was complete)."""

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
