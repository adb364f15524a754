"""What the parts of a :class:`shared.bus.Bus` (its verbs, its health) rely on the Bus for;
declared once, for type checking only."""

from __future__ import annotations

import threading
from typing import TYPE_CHECKING

import zenoh

from shared.keys import Keys
from shared.messages import Message

from .subscription import Counters


class BusParts:
    """Base of the Bus's parts: the session, counters and reporting the Bus itself provides."""

    if TYPE_CHECKING:  # provided by :class:`shared.bus.core.Bus`
        service: str
        keys: Keys
        counters: Counters
        session: zenoh.Session
        _lock: threading.Lock
        _closed: bool

        def _report_invalid(self, key: str, kind: str, error: str) -> None: ...

        def publish(self, key: str, message: Message, *, drop_if_congested: bool = False) -> None: ...
