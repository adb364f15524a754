"""msgpack codec for bus payloads.

Wire format: a msgpack map ``{"type", "version", "id", "created", "source", "payload"}``
(:class:`shared.messages.Envelope`). numpy arrays inside the payload travel as msgpack
extension type 1 holding a small header (dtype, shape) and the raw bytes — never as
lists of floats.

Decoding never crashes on bad input: everything wrong raises :class:`DecodeError` with a
message that says what was wrong (garbage bytes, an unknown type, a version from the
future, a payload too large, wrong field types, NaN where it is not allowed).
"""

from __future__ import annotations

from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import ValidationError

from shared.messages import MAX_ARRAY_ELEMENTS, MESSAGE_TYPES, Envelope, Message

#: Zenoh encoding string set on every publication.
ENCODING = "application/msgpack;skillweave"

#: Largest encoded message accepted (64 MiB: a full-resolution RGB-D frame is ~2.5 MiB).
MAX_MESSAGE_BYTES = 64 * 1024 * 1024

_EXT_NDARRAY = 1
_ALLOWED_DTYPES = frozenset(
    [
        "bool",
        "uint8",
        "int8",
        "uint16",
        "int16",
        "uint32",
        "int32",
        "uint64",
        "int64",
        "float16",
        "float32",
        "float64",
    ]
)

M = TypeVar("M", bound=Message)


class DecodeError(ValueError):
    """A payload could not be decoded into a valid message. ``kind`` says which stage failed."""

    def __init__(self, message: str, kind: str = "decode") -> None:
        super().__init__(message)
        self.kind = kind


def _default(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        arr = np.ascontiguousarray(obj)
        if arr.dtype.name not in _ALLOWED_DTYPES:
            raise TypeError(f"cannot encode array of dtype {arr.dtype}")
        header = msgpack.packb([arr.dtype.name, list(arr.shape)])
        return msgpack.ExtType(_EXT_NDARRAY, header + arr.tobytes())
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, tuple):
        return list(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


def _ext_hook(code: int, data: bytes) -> Any:
    if code != _EXT_NDARRAY:
        raise DecodeError(f"unknown msgpack extension type {code}")
    unpacker = msgpack.Unpacker(raw=False, max_buffer_size=len(data))
    unpacker.feed(data)
    try:
        dtype_name, shape = next(unpacker)
    except Exception as exc:  # noqa: BLE001 - any malformed header is a decode error
        raise DecodeError(f"malformed array header: {exc}") from None
    if dtype_name not in _ALLOWED_DTYPES:
        raise DecodeError(f"array dtype {dtype_name!r} not allowed")
    if not isinstance(shape, list) or not all(isinstance(s, int) and s >= 0 for s in shape):
        raise DecodeError(f"malformed array shape {shape!r}")
    count = int(np.prod(shape)) if shape else 1
    if count > MAX_ARRAY_ELEMENTS:
        raise DecodeError(
            f"array of {count} elements exceeds the limit {MAX_ARRAY_ELEMENTS}", kind="oversized"
        )
    offset = unpacker.tell()
    body = data[offset:]
    dtype = np.dtype(dtype_name)
    if len(body) != count * dtype.itemsize:
        raise DecodeError(
            f"array body is {len(body)} bytes, shape {shape} of {dtype_name} needs {count * dtype.itemsize}"
        )
    return np.frombuffer(body, dtype=dtype).reshape(shape).copy()


def encode(message: Message, source: str = "", envelope_id: str | None = None) -> bytes:
    """Encode a message in its envelope."""
    if not message.TYPE:
        raise TypeError(f"{type(message).__name__} has no TYPE and cannot be sent")
    env: dict[str, Any] = {
        "type": message.TYPE,
        "version": message.VERSION,
        "source": source,
        "payload": message.model_dump(mode="python", by_alias=True),
    }
    envelope = Envelope.model_validate(env if envelope_id is None else {**env, "id": envelope_id})
    data = envelope.model_dump(mode="python")
    return msgpack.packb(data, default=_default, use_bin_type=True)


def decode_envelope(data: bytes | bytearray | memoryview) -> Envelope:
    """Decode the envelope only; the payload stays a dict (arrays already numpy)."""
    raw = bytes(data)
    if len(raw) > MAX_MESSAGE_BYTES:
        raise DecodeError(
            f"message of {len(raw)} bytes exceeds the limit {MAX_MESSAGE_BYTES}", kind="oversized"
        )
    try:
        obj = msgpack.unpackb(
            raw, raw=False, ext_hook=_ext_hook, strict_map_key=True, max_bin_len=MAX_MESSAGE_BYTES
        )
    except DecodeError:
        raise
    except Exception as exc:  # noqa: BLE001 - msgpack raises many types for garbage
        raise DecodeError(f"not a msgpack message: {type(exc).__name__}: {exc}") from None
    if not isinstance(obj, dict):
        raise DecodeError(f"envelope must be a map, got {type(obj).__name__}")
    try:
        return Envelope.model_validate(obj)
    except ValidationError as exc:
        raise DecodeError(f"malformed envelope: {_brief(exc)}", kind="validation") from None


def decode(data: bytes | bytearray | memoryview, expected: type[M] | None = None) -> M:
    """Decode bytes into the registered message model, validating everything.

    With ``expected`` given, a message of another type is an error.
    """
    envelope = decode_envelope(data)
    return message_from_envelope(envelope, expected)


def message_from_envelope(envelope: Envelope, expected: type[M] | None = None) -> M:
    cls = MESSAGE_TYPES.get(envelope.type)
    if cls is None:
        raise DecodeError(f"unknown message type {envelope.type!r}", kind="type")
    if expected is not None and not issubclass(cls, expected):
        raise DecodeError(f"expected {expected.TYPE or expected.__name__}, got {envelope.type}", kind="type")
    if envelope.version != cls.VERSION and envelope.version not in cls.ACCEPTS:
        raise DecodeError(
            f"{envelope.type} version {envelope.version} is not supported (this build speaks {cls.VERSION})",
            kind="version",
        )
    try:
        return cls.model_validate(envelope.payload)  # type: ignore[return-value]
    except ValidationError as exc:
        raise DecodeError(f"invalid {envelope.type}: {_brief(exc)}", kind="validation") from None


def _brief(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:5]:
        loc = ".".join(str(p) for p in err.get("loc", ())) or "<root>"
        parts.append(f"{loc}: {err.get('msg')}")
    more = exc.error_count() - len(parts)
    return "; ".join(parts) + (f" (+{more} more)" if more > 0 else "")
