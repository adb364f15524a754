"""JSON for tools that are not this project's code: ``?format=json`` requests and replies."""

from __future__ import annotations

import json
from typing import Any, TypeVar

import zenoh
from pydantic import ValidationError

from shared import codec, wire_schema
from shared.messages import Empty, Envelope, Message

M = TypeVar("M", bound=Message)


#: Values of the ``format`` selector parameter every queryable understands.
REPLY_FORMATS = ("msgpack", "json")
_ENVELOPE_KEYS = frozenset(("type", "version", "id", "created", "source", "payload"))


def reply_format(query: zenoh.Query) -> str:
    """The format a query asks for: ``msgpack`` (default) or ``json`` (``?format=json``).

    ``ValueError`` naming the known formats for any other value."""
    value = query.parameters.get("format")
    if value is None or value.strip() == "":
        return "msgpack"
    fmt = value.strip().lower()
    if fmt not in REPLY_FORMATS:
        shown = value if len(value) <= 40 else value[:37] + "..."
        raise ValueError(
            f"unknown format {shown!r} in the selector of {query.key_expr}: "
            f"use ?format=json (plain JSON) or ?format=msgpack (the default)"
        )
    return fmt


def is_json_request(query: zenoh.Query, fmt: str) -> bool:
    """A request payload is JSON when its encoding says so, or when the query asks for JSON
    and its payload is not marked msgpack (a tool's ``z_get -p '{...}'`` sends ``zenoh/bytes``)."""
    encoding = str(query.encoding)
    if encoding.startswith("application/json"):
        return True
    return fmt == "json" and not encoding.startswith("application/msgpack")


def _too_deep(obj: Any, limit: int = codec.MAX_DEPTH) -> bool:
    """Whether maps/lists nest deeper than ``limit`` (iterative, as the codec checks msgpack)."""
    stack: list[tuple[Any, int]] = [(obj, 1)]
    while stack:
        node, depth = stack.pop()
        for child in node.values() if isinstance(node, dict) else node:
            if isinstance(child, (dict, list)):
                if depth >= limit:
                    return True
                stack.append((child, depth + 1))
    return False


def decode_json_request(raw: bytes, expected: type[M] | None = None) -> M:
    """A JSON request as its model, checked as strictly as a msgpack one (raises only
    :class:`codec.DecodeError`).

    ``raw`` is either the request's payload object (``{"include_image": true}``; fields with a
    default may be left out) or its whole envelope (``{"type": "CaptureRequest", "version": 1,
    "payload": {...}}``, strict like a msgpack envelope). Arrays may be nested lists or
    ``{"dtype", "shape", "data"}`` objects (lists or base64). Then the same checks as for
    msgpack: nesting depth, envelope types, message type and version, field validation, and the
    type's ``MAX_BYTES`` (of the request as it would travel in msgpack)."""
    if len(raw) > codec.MAX_MESSAGE_BYTES:
        raise codec.DecodeError(
            f"JSON request of {len(raw)} bytes exceeds the limit {codec.MAX_MESSAGE_BYTES}", kind="oversized"
        )
    try:
        obj = json.loads(raw)
    except RecursionError:
        raise codec.DecodeError("JSON request nested too deeply") from None
    except ValueError as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
        raise codec.DecodeError(f"not a JSON request: {exc}"[:2000]) from None
    if not isinstance(obj, dict):
        raise codec.DecodeError(f"a JSON request must be an object, got {type(obj).__name__}")
    cls: type[Message] = expected if expected is not None and expected.TYPE else Empty
    if "type" in obj and "payload" in obj and obj.keys() <= _ENVELOPE_KEYS:
        env: dict[str, Any] = obj
    else:
        env = {"type": cls.TYPE, "version": cls.VERSION, "payload": obj}
    if _too_deep(env):
        raise codec.DecodeError(f"message nested deeper than {codec.MAX_DEPTH} levels")
    try:
        if isinstance(env.get("payload"), dict):
            env = {**env, "payload": wire_schema.from_json_value(env["payload"])}
        envelope = Envelope.model_validate(env)
    except ValidationError as exc:
        raise codec.DecodeError(
            f"malformed envelope: {exc.errors()[0].get('msg')}"[:2000], "validation"
        ) from None
    except Exception as exc:  # noqa: BLE001 - a malformed array object, or whatever numpy raises
        raise codec.DecodeError(
            f"invalid JSON request: {type(exc).__name__}: {exc}"[:2000], "validation"
        ) from None
    message: M = codec.message_from_envelope(envelope, expected)
    try:
        codec.encode(message)
    except codec.MessageTooLarge as exc:
        raise codec.DecodeError(str(exc), kind="oversized") from None
    except Exception as exc:  # noqa: BLE001 - a validated message that cannot travel is still invalid
        raise codec.DecodeError(
            f"invalid request: {type(exc).__name__}: {exc}"[:2000], "validation"
        ) from None
    return message


def reply_json(data: bytes) -> bytes:
    """The msgpack envelope ``data`` (as :func:`codec.encode` made it) as plain JSON: the same
    ``type, version, id, created, source, payload``, every array ``{"dtype", "shape", "data"}``
    with ``data`` as nested lists (``null`` for NaN/inf: ``arrays="lists"`` of
    :mod:`shared.wire_schema`), so ``json.loads`` alone reads it. The schema of each type is
    ``spec/wire/v1/messages/<TYPE>.json``."""
    envelope = codec.decode_envelope(data)
    text = wire_schema.envelope_to_json(envelope.model_dump(), arrays="lists")
    if len(text) > codec.MAX_MESSAGE_BYTES:
        raise codec.MessageTooLarge(
            f"{envelope.type} is {len(text)} bytes as JSON, over {codec.MAX_MESSAGE_BYTES}"
        )
    return text
