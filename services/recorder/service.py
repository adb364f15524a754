"""The recorder node: everything on ``sw/<robot_id>/**`` into MCAP; list/read queryables.

Thin on purpose: routing and files are :class:`services.recorder.recorder.Recorder`.
"""

from __future__ import annotations

import logging
import os
from typing import Any

from services.recorder.recorder import Recorder
from shared.bus import Bus, Received
from shared.messages import Empty, EpisodeListReply, ReadEpisodeReply, ReadEpisodeRequest, Reply

log = logging.getLogger(__name__)


class RecorderService:
    """Subscribes to everything of one robot id and answers ``recorder/episodes`` and ``recorder/read``."""

    def __init__(self, bus: Bus, directory: str | os.PathLike[str], **recorder_kwargs: Any) -> None:
        self.bus = bus
        self.recorder = Recorder(directory, **recorder_kwargs)
        self.failures = 0
        self.subscription = bus.subscribe_received(bus.keys.all, self._on_message, queue_size=200_000)
        bus.queryable(bus.keys.recorder_episodes, Empty, self._episodes)
        bus.queryable(bus.keys.recorder_read, ReadEpisodeRequest, self._read)

    def _on_message(self, rec: Received) -> None:
        self.recorder.record(
            rec.key, rec.raw, envelope=rec.envelope, message=rec.message, log_time=rec.received_at
        )

    def _episodes(self, _req: Empty) -> Reply:
        return EpisodeListReply(episodes=self.recorder.episodes())

    def _read(self, req: ReadEpisodeRequest) -> Reply:
        try:
            return self.recorder.read(req)
        except KeyError as exc:
            return ReadEpisodeReply(ok=False, error=str(exc.args[0]))

    def close(self) -> None:
        """Drain what is queued, then finish the files."""
        self.subscription.close()
        self.recorder.close()
