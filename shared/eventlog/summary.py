"""Summaries of recordings: channels with counts, time span, episode metadata, and whether
the file was closed cleanly.
"""

from __future__ import annotations

import os
from typing import Any

from mcap.reader import make_reader
from mcap.records import Channel as McapChannel
from mcap.records import Metadata as McapMetadata
from mcap.records import Schema as McapSchema

from .format import EPISODE_END_METADATA, EPISODE_METADATA, check_mcap, is_envelope_channel
from .reader import read_records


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
