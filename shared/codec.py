"""msgpack codec for bus payloads.

Wire format: a msgpack map ``{"type", "version", "id", "created", "source", "payload"}``
(:class:`shared.messages.Envelope`). numpy arrays inside the payload travel as msgpack
extension type 1 holding a small header (dtype, shape) and the raw bytes — never as
lists of floats.

Decoding never crashes on bad input: everything wrong raises :class:`DecodeError` with a
message that says what was wrong (garbage bytes, an unknown type, a version from the
future, a payload too large for its type, nesting too deep, wrong field types, a value out
of range, NaN where it is not allowed). Nothing else escapes :func:`decode`,
:func:`decode_envelope` or :func:`message_from_envelope`: a receiver's thread that decodes
what anyone may send must not be killable by a payload (an ``OverflowError`` from a uint8
list holding -1 once stopped all recording). The test suite fuzzes this with hypothesis.

Encoding refuses (:class:`MessageTooLarge`) a message over its type's ``MAX_BYTES``.
"""

from __future__ import annotations

import math
from typing import Any, TypeVar

import msgpack
import numpy as np
from pydantic import ValidationError

from shared.messages import MAX_ARRAY_ELEMENTS, MAX_MESSAGE_BYTES, MESSAGE_TYPES, Envelope, Message

__all__ = [
    "ENCODING",
    "MAX_DEPTH",
    "MAX_MESSAGE_BYTES",
    "DecodeError",
    "MessageTooLarge",
    "decode",
    "decode_envelope",
    "encode",
    "message_from_envelope",
]

#: Zenoh encoding string set on every publication.
ENCODING = "application/msgpack;skillweave"

#: Maps and lists nested deeper than this (the envelope is level 1) are refused before any
#: model sees them: the deepest real message is ~8 levels; recursion in pydantic, numpy,
#: ``json.dumps`` or a viewer would otherwise meet a 1000-deep list first.
MAX_DEPTH = 32

#: An array header's shape has at most this many dimensions.
MAX_NDIM = 8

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
    """A payload could not be decoded into a valid message. ``kind`` says which stage failed:
    ``decode`` (not msgpack, malformed array), ``validation`` (fields), ``type``, ``version``,
    ``oversized`` (bigger than the type allows)."""

    def __init__(self, message: str, kind: str = "decode") -> None:
        super().__init__(message)
        self.kind = kind


class MessageTooLarge(ValueError):
    """:func:`encode` refused a message bigger than its type's ``MAX_BYTES``."""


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
        raise DecodeError(f"array dtype {dtype_name!r} not allowed"[:300])
    if (
        not isinstance(shape, list)
        or len(shape) > MAX_NDIM
        or not all(type(s) is int and s >= 0 for s in shape)
    ):
        raise DecodeError(f"malformed array shape {shape!r}"[:300])
    count = math.prod(shape)  # Python ints: numpy's product would wrap around for huge shapes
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
    data = msgpack.packb(envelope.model_dump(mode="python"), default=_default, use_bin_type=True)
    if len(data) > message.MAX_BYTES:
        raise MessageTooLarge(
            f"{message.TYPE} of {len(data)} bytes exceeds its limit of {message.MAX_BYTES} bytes"
        )
    return data


def decode_envelope(data: bytes | bytearray | memoryview) -> Envelope:
    """Decode the envelope only; the payload stays a dict (arrays already numpy).

    Checks the size against the type's ``MAX_BYTES`` when the type is known (an unknown type
    is :func:`message_from_envelope`'s to refuse, so that tools can still show it).
    """
    try:
        return _decode_envelope(data)
    except DecodeError:
        raise
    except RecursionError:
        raise DecodeError("message nested too deeply") from None
    except Exception as exc:  # noqa: BLE001 - whatever a payload provokes is that payload's fault
        raise DecodeError(f"undecodable message: {type(exc).__name__}: {exc}"[:2000]) from None


def _decode_envelope(data: bytes | bytearray | memoryview) -> Envelope:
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
        raise DecodeError(f"not a msgpack message: {type(exc).__name__}: {exc}"[:2000]) from None
    if not isinstance(obj, dict):
        raise DecodeError(f"envelope must be a map, got {type(obj).__name__}")
    _check_depth(obj)
    try:
        envelope = Envelope.model_validate(obj)
    except ValidationError as exc:
        raise DecodeError(f"malformed envelope: {_brief(exc)}", kind="validation") from None
    cls = MESSAGE_TYPES.get(envelope.type)
    if cls is not None and len(raw) > cls.MAX_BYTES:
        raise DecodeError(
            f"{envelope.type} of {len(raw)} bytes exceeds its limit of {cls.MAX_BYTES} bytes",
            kind="oversized",
        )
    return envelope


def _check_depth(obj: Any, limit: int = MAX_DEPTH) -> None:
    """Refuse maps and lists nested deeper than ``limit`` (iteratively: no recursion to exhaust)."""
    stack: list[tuple[Any, int]] = [(obj, 1)]
    while stack:
        node, depth = stack.pop()
        children = node.values() if isinstance(node, dict) else node
        for child in children:
            if isinstance(child, (dict, list)):
                if depth >= limit:
                    raise DecodeError(f"message nested deeper than {limit} levels")
                stack.append((child, depth + 1))


def decode(data: bytes | bytearray | memoryview, expected: type[M] | None = None) -> M:
    """Decode bytes into the registered message model, validating everything.

    With ``expected`` given, a message of another type is an error. Raises only
    :class:`DecodeError`.
    """
    envelope = decode_envelope(data)
    return message_from_envelope(envelope, expected)


def message_from_envelope(envelope: Envelope, expected: type[M] | None = None) -> M:
    """The payload of a decoded envelope as its registered model. Raises only :class:`DecodeError`."""
    cls = MESSAGE_TYPES.get(envelope.type)
    if cls is None:
        raise DecodeError(f"unknown message type {envelope.type!r}"[:300], kind="type")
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
    except RecursionError:
        raise DecodeError(f"invalid {envelope.type}: nested too deeply", kind="validation") from None
    except Exception as exc:  # noqa: BLE001 - a validator that raised something else is still invalid input
        raise DecodeError(
            f"invalid {envelope.type}: {type(exc).__name__}: {exc}"[:2000], kind="validation"
        ) from None


def _brief(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:5]:
        loc = ".".join(str(p) for p in err.get("loc", ())) or "<root>"
        parts.append(f"{loc}: {err.get('msg')}"[:300])
    more = exc.error_count() - len(parts)
    return "; ".join(parts) + (f" (+{more} more)" if more > 0 else "")
