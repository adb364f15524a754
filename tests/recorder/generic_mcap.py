"""A generic MCAP validator that knows nothing of skillweave: what any tool sees in a recording.

Deliberately no project imports: only the ``mcap`` reader, ``jsonschema`` and ``protobuf``.
Every message of every channel is decoded with what the file itself holds (the channel's
message encoding and its embedded schema) and validated against that schema:

- ``json`` + ``jsonschema``: ``json.loads`` and validation with the validator the schema's
  ``$schema`` names (every ``$ref`` must resolve; ``contentEncoding: base64`` strings must
  decode as base64);
- ``protobuf`` + ``protobuf``: the message type built from the embedded FileDescriptorSet,
  parsed, with no unknown fields;
- anything else (e.g. msgpack without a schema) counts as not validated.
"""

from __future__ import annotations

import base64
import binascii
import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory, unknown_fields
from mcap.reader import make_reader


@dataclass
class Validation:
    """What a generic read of one file found."""

    messages: int = 0
    valid: int = 0
    by_channel: Counter[str] = field(default_factory=Counter)  # "topic (schema)": valid messages
    errors: list[str] = field(default_factory=list)  # the first few reasons

    def fail(self, why: str) -> None:
        if len(self.errors) < 20:
            self.errors.append(why)


def _check_base64(schema: Any, instance: Any, path: str, errors: list[str]) -> None:
    """``contentEncoding: base64`` is an annotation for jsonschema; check it is true."""
    if isinstance(schema, dict):
        if schema.get("contentEncoding") == "base64" and isinstance(instance, str):
            try:
                base64.b64decode(instance, validate=True)
            except (binascii.Error, ValueError) as exc:
                errors.append(f"{path}: not base64: {exc}")
        props = schema.get("properties")
        if isinstance(props, dict) and isinstance(instance, dict):
            for k, sub in props.items():
                if k in instance:
                    _check_base64(sub, instance[k], f"{path}.{k}", errors)
        for key in ("anyOf", "oneOf", "allOf"):
            for sub in schema.get(key, []):
                _check_base64(sub, instance, path, errors)
        if isinstance(schema.get("items"), dict) and isinstance(instance, list):
            for i, v in enumerate(instance):
                _check_base64(schema["items"], v, f"{path}[{i}]", errors)


def _resolve(schema: Any, root: dict[str, Any]) -> Any:
    """Inline ``#/$defs/...`` references (for the base64 walk only; validation resolves itself)."""
    if isinstance(schema, dict):
        ref = schema.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/"):
            node: Any = root
            for part in ref[2:].split("/"):
                node = node[part]
            return _resolve(node, root)
        return {k: _resolve(v, root) for k, v in schema.items()}
    if isinstance(schema, list):
        return [_resolve(v, root) for v in schema]
    return schema


def validate_file(path: str | Path, shard: tuple[int, int] = (0, 1)) -> Validation:
    """Decode and validate every message of ``path`` against its embedded schema.

    ``shard=(i, n)``: only the messages whose index in file order is ``i`` modulo ``n`` (so
    that ``n`` processes share a big file; together they validate all of it)."""
    result = Validation()
    index = -1
    validators: dict[int, Any] = {}
    resolved: dict[int, Any] = {}
    proto_classes: dict[int, Any] = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            index += 1
            if index % shard[1] != shard[0]:
                continue
            result.messages += 1
            label = f"{channel.topic} ({schema.name if schema else 'no schema'})"
            enc = channel.message_encoding
            try:
                if schema is None or not schema.data:
                    raise ValueError(f"{enc} message without a schema")
                if enc == "json" and schema.encoding == "jsonschema":
                    if schema.id not in validators:
                        doc = json.loads(schema.data)
                        cls = jsonschema.validators.validator_for(doc)
                        cls.check_schema(doc)
                        validators[schema.id] = cls(doc)
                        resolved[schema.id] = _resolve(doc, doc) if b'"base64"' in schema.data else None
                    instance = json.loads(message.data)
                    errors = [e.message[:300] for e in validators[schema.id].iter_errors(instance)]
                    if resolved[schema.id] is not None:
                        _check_base64(resolved[schema.id], instance, "$", errors)
                    if errors:
                        raise ValueError("; ".join(errors[:3]))
                elif enc == "protobuf" and schema.encoding == "protobuf":
                    if schema.id not in proto_classes:
                        fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
                        pool = descriptor_pool.DescriptorPool()
                        for fd in fds.file:
                            pool.Add(fd)
                        proto_classes[schema.id] = message_factory.GetMessageClass(
                            pool.FindMessageTypeByName(schema.name)
                        )
                    msg = proto_classes[schema.id]()
                    msg.ParseFromString(message.data)
                    if len(unknown_fields.UnknownFieldSet(msg)):
                        raise ValueError("protobuf message has fields its schema does not describe")
                else:
                    raise ValueError(f"no generic decoder for {enc} with a {schema.encoding!r} schema")
            except Exception as exc:  # noqa: BLE001 - every failure is a finding
                result.fail(f"{label} @ {message.log_time}: {type(exc).__name__}: {exc}"[:600])
                continue
            result.valid += 1
            result.by_channel[label] += 1
    return result


def _validate_shard(job: tuple[str, int, int]) -> Validation:
    return validate_file(job[0], (job[1], job[2]))


def validate_files(paths: list[Path], processes: int = 2) -> dict[str, Validation]:
    """:func:`validate_file` of every file, each split over ``processes`` worker processes."""
    import multiprocessing

    jobs = [(str(p), i, processes) for p in paths for i in range(processes)]
    with multiprocessing.get_context("spawn").Pool(processes) as pool:
        parts = pool.map(_validate_shard, jobs)
    out: dict[str, Validation] = {}
    for (path, _i, _n), part in zip(jobs, parts, strict=True):
        total = out.setdefault(path, Validation())
        total.messages += part.messages
        total.valid += part.valid
        total.by_channel.update(part.by_channel)
        total.errors.extend(part.errors[: 20 - len(total.errors)])
    return out


def monotonic_violations(path: str | Path) -> Counter[str]:
    """Per channel topic, how many messages have a log or publish time before the previous one
    of that channel in file order (what rerun's ``mcap check`` flags)."""
    bad: Counter[str] = Counter()
    last: dict[int, tuple[int, int]] = {}
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            prev = last.get(channel.id)
            if prev is not None and (message.log_time < prev[0] or message.publish_time < prev[1]):
                bad[channel.topic] += 1
            last[channel.id] = (message.log_time, message.publish_time)
    return bad
