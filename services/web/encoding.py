"""Bus messages as the JSON the page reads: arrays as nested lists, NaN and infinity refused.

Why not ``shared.wire_schema``'s JSON: that form keeps each array as ``{dtype, shape, data}``
with ``null`` for a NaN, which suits tools that rebuild arrays; the page wants plain numbers to
draw, and a NaN that became ``null`` would be drawn at zero. So a non-finite number is an
:class:`EncodingError` naming the field, and the caller decides (the event stream skips the
message and says so).
"""

from __future__ import annotations

import base64
import json
import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from pydantic import BaseModel


class EncodingError(ValueError):
    """A value that has no JSON form for the page (says where it is and what it was)."""


def to_jsonable(value: Any, path: str = "$") -> Any:
    """``value`` as JSON-ready Python (dicts, lists, str, int, float, bool, None).

    Models by their aliases, arrays and numpy scalars as numbers, bytes as base64 text. A NaN or
    infinity anywhere raises :class:`EncodingError` with its path (``$.pose[3]``)."""
    if isinstance(value, BaseModel):
        return to_jsonable(value.model_dump(mode="python", by_alias=True), path)
    if isinstance(value, np.ndarray):
        if value.dtype.kind in "fc" and value.size and not np.all(np.isfinite(value)):
            bad = np.argwhere(~np.isfinite(value))[0]
            where = "".join(f"[{int(i)}]" for i in bad)
            raise EncodingError(f"{path}{where} is {value[tuple(bad)]!r}: NaN and infinity have no JSON form")
        if value.dtype.kind not in "biuf":
            raise EncodingError(f"{path}: an array of {value.dtype} has no JSON form")
        return value.tolist()
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        if not math.isfinite(f):
            raise EncodingError(f"{path} is {f!r}: NaN and infinity have no JSON form")
        return f
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, (bytes, bytearray)):
        return base64.b64encode(bytes(value)).decode("ascii")
    if isinstance(value, Mapping):
        return {str(k): to_jsonable(v, f"{path}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_jsonable(v, f"{path}[{i}]") for i, v in enumerate(value)]
    raise EncodingError(f"{path}: a {type(value).__name__} has no JSON form")


def dumps(value: Any) -> str:
    """JSON text of ``value`` (see :func:`to_jsonable`); compact, never NaN."""
    return json.dumps(to_jsonable(value), separators=(",", ":"), allow_nan=False)


def event_frame(
    key: str, type_name: str, message: Any, created: float, extra: Mapping[str, Any] | None = None
) -> str:
    """One WebSocket frame: ``{"key", "type", "created", "payload", ...extra}`` as JSON text."""
    frame = {"key": key, "type": type_name, "created": created, "payload": message}
    if extra:
        frame.update(extra)
    return dumps(frame)
