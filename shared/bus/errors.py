"""Errors of bus operations, and how long an error text may be on the wire."""

from __future__ import annotations

from shared.messages import Reply

#: Error texts in replies and ErrorEvents are cut to this many characters.
MAX_ERROR_CHARS = 2000


def clip(text: str, limit: int = MAX_ERROR_CHARS) -> str:
    return text if len(text) <= limit else text[: limit - 3] + "..."


class BusError(RuntimeError):
    """A bus operation failed."""


class BusTimeout(BusError):
    """No reply arrived within the timeout."""


class NoResponder(BusTimeout):
    """Nobody serves this key (the query finished with no reply at all)."""


class RemoteError(BusError):
    """The remote handler failed or answered ``ok=False``; ``reply`` is what it sent (if decodable)."""

    def __init__(self, message: str, reply: Reply | None = None, key: str = "") -> None:
        super().__init__(message)
        self.reply = reply
        self.key = key
