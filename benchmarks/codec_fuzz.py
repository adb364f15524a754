"""Codec fuzzing for ``benchmarks/faults.py``: mutated envelopes of every message type
(flipped bytes, truncation, dropped/renamed fields, wrong types, out-of-range ints, deep
nesting, arrays as lists with out-of-range values, broken array headers, foreign type names,
bad versions) through ``shared.codec.decode``; an *escape* is any exception other than
``DecodeError``. Seeds are valid envelopes sampled from each model, plus real ones a running
stack published (:func:`real_seeds`).
"""

from __future__ import annotations

import random
import time
from typing import Any

import msgpack
import numpy as np

from shared import codec
from shared.messages import (
    MESSAGE_TYPES,
    Message,
)


def sample_value(annotation: Any, field_info: Any = None, depth: int = 0) -> Any:
    """A plausible valid value for a pydantic field annotation (used to build one message per type)."""
    import types
    import typing

    from pydantic import BaseModel

    from shared.messages import ArraySpec

    def array(m: ArraySpec) -> np.ndarray:
        shape = tuple(3 if s is None else s for s in (m.shape or (3,)))
        if m.shape in ((None, 7), (7,)):  # poses: a unit quaternion
            return np.tile(np.array([0.5, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0]), (*shape[:-1], 1)).astype(m.dtype)
        if m.shape == (None,):  # times: increasing
            return np.linspace(0.0, 1.0, 3).astype(m.dtype)
        if m.shape == (None, 3, 3):  # covariances: positive definite
            return np.tile(np.eye(3) * 1e-4, (3, 1, 1)).astype(m.dtype)
        return np.zeros(shape, dtype=m.dtype)

    # pydantic strips the outer Annotated of a field into field_info.metadata
    for m in getattr(field_info, "metadata", None) or []:
        if isinstance(m, ArraySpec) and annotation is np.ndarray:
            return array(m)
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Annotated:
        base, *meta = args
        for m in meta:
            if isinstance(m, ArraySpec):
                return array(m)
        return sample_value(base, field_info, depth)
    if origin in (typing.Union, types.UnionType):
        non_none = [a for a in args if a is not type(None)]
        return sample_value(non_none[0], field_info, depth) if non_none else None
    if origin is typing.Literal:
        return args[0]
    if origin in (list, tuple, set):
        if origin is tuple and args and args[-1] is not Ellipsis:
            return [sample_value(a, None, depth + 1) for a in args]
        return []
    if origin is dict:
        return {}
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return sample_model(annotation, depth + 1)
    if annotation is bool:
        return True
    if annotation is int:
        lo = _bound(field_info, "ge", "gt")
        return int(max(1, lo + 1 if lo is not None else 1))
    if annotation is float:
        lo = _bound(field_info, "ge", "gt")
        hi = _bound(field_info, "le", "lt")
        if lo is not None and hi is not None:
            return (lo + hi) / 2
        return float(lo + 1.0) if lo is not None else 0.5
    if annotation is str:
        return "x"
    if annotation is bytes:
        return b"x"
    return None


def _bound(field_info: Any, *names: str) -> float | None:
    for m in getattr(field_info, "metadata", []) or []:
        for n in names:
            v = getattr(m, n, None)
            if v is not None:
                return float(v)
    return None


def sample_model(cls: Any, depth: int = 0) -> dict[str, Any]:
    data: dict[str, Any] = {}
    for name, info in cls.model_fields.items():
        if not info.is_required():
            continue
        data[info.alias or name] = sample_value(info.annotation, info, depth) if depth < 6 else None
    return data


def fuzz_seeds(extra: list[bytes]) -> tuple[list[bytes], list[str]]:
    """One encoded valid message per type (those that could be built), plus ``extra``."""
    seeds: list[bytes] = []
    unbuilt: list[str] = []
    for name, cls in sorted(MESSAGE_TYPES.items()):
        try:
            msg = cls.model_validate(sample_model(cls))
            seeds.append(codec.encode(msg, source="fuzz"))
        except Exception:  # noqa: BLE001 - reported: the fuzz covers what it could build
            unbuilt.append(name)
    return seeds + extra, unbuilt


WRONG_VALUES: list[Any] = [
    None,
    True,
    -1,
    2**64,
    -(2**63) - 1,
    2**63,
    1e308,
    float("nan"),
    float("inf"),
    "",
    "x" * 5000,
    b"\x00\xff",
    [],
    [-1, 300, 2**40],
    {},
    {"type": "RobotState"},
    [[[[[]]]]],
]


def _deep(n: int) -> Any:
    v: Any = 0
    for _ in range(n):
        v = [v]
    return v


def mutate(seed: bytes, rng: random.Random, type_names: list[str]) -> bytes:
    """One mutated envelope (byte level or structure level)."""
    op = rng.randrange(12)
    if op == 0:  # flip bytes
        b = bytearray(seed)
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(b))
            b[i] = rng.randrange(256)
        return bytes(b)
    if op == 1:  # truncate
        return seed[: rng.randrange(len(seed))]
    if op == 2:  # raw deep nesting (msgpack fixarray of one, many times)
        return b"\x91" * rng.choice([100, 1000, 100_000]) + b"\xc0"
    obj = msgpack.unpackb(seed, raw=False, strict_map_key=False)
    payload = obj.get("payload", {})
    keys = list(payload) if isinstance(payload, dict) else []
    if op == 3 and keys:  # drop a field
        del payload[rng.choice(keys)]
    elif op == 4 and keys:  # rename a field
        k = rng.choice(keys)
        payload[k + rng.choice(["_", "X", ""]) + "z"] = payload.pop(k)
    elif op == 5 and keys:  # wrong type / out of range
        payload[rng.choice(keys)] = rng.choice(WRONG_VALUES)
    elif op == 6 and keys:  # deep nesting in a field
        payload[rng.choice(keys)] = _deep(rng.choice([40, 200, 400]))
    elif op == 7 and keys:  # an array as a list holding out-of-range values
        k = rng.choice(keys)
        v = payload[k]
        if isinstance(v, msgpack.ExtType):
            payload[k] = rng.choice([[-1, 2, 3], [256.0] * 7, [1e308] * 7, [[1, 2], [3]], ["a"] * 7])
        else:
            payload[k] = [-1] * 7
    elif op == 8 and keys:  # broken array header / body
        for k in keys:
            v = payload[k]
            if isinstance(v, msgpack.ExtType):
                data = bytearray(v.data)
                mode = rng.randrange(4)
                if mode == 0 and data:
                    data = data[: rng.randrange(len(data))]
                elif mode == 1:
                    data = bytearray(msgpack.packb(["float64", [2**40, 2**40]])) + data[10:]
                elif mode == 2:
                    data = bytearray(msgpack.packb(["object", [3]])) + b"\x00" * 24
                else:
                    data = bytearray(msgpack.packb(["uint8", [-3]]))
                payload[k] = msgpack.ExtType(rng.choice([1, 1, 2, 127]), bytes(data))
                break
    elif op == 9:  # another type's name
        obj["type"] = rng.choice(type_names + ["", "NoSuchType", "Message", "__class__"])
    elif op == 10:  # bad version / envelope fields
        field = rng.choice(["version", "id", "created", "source", "type"])
        obj[field] = rng.choice(WRONG_VALUES + [0, 2, 99, "1"])
    else:  # the payload itself replaced
        obj["payload"] = rng.choice(WRONG_VALUES + [_deep(300)])
    try:
        return msgpack.packb(obj, use_bin_type=True)
    except (ValueError, TypeError, OverflowError):
        return seed[::-1]  # not encodable as msgpack: reversed bytes are garbage too


def fuzz(n: int, extra_seeds: list[bytes], seed: int = 0) -> dict[str, Any]:
    seeds, unbuilt = fuzz_seeds(extra_seeds)
    types_seen = sorted({msgpack.unpackb(s, raw=False, strict_map_key=False)["type"] for s in seeds})
    rng = random.Random(seed)
    tried = rejected = accepted = 0
    escapes: dict[str, int] = {}
    examples: dict[str, str] = {}
    t0 = time.perf_counter()
    for i in range(n):
        data = mutate(seeds[i % len(seeds)], rng, types_seen)
        tried += 1
        try:
            codec.decode(data)
            accepted += 1
        except codec.DecodeError:
            rejected += 1
        except Exception as exc:  # noqa: BLE001 - this is what the fuzz counts
            name = type(exc).__name__
            escapes[name] = escapes.get(name, 0) + 1
            examples.setdefault(name, f"{str(exc)[:120]} (input {data[:60]!r})")
    return {
        "tried": tried,
        "rejected": rejected,
        "accepted": accepted,
        "escapes": sum(escapes.values()),
        "escape_types": escapes,
        "escape_examples": examples,
        "types": len(types_seen),
        "types_registered": len(MESSAGE_TYPES),
        "types_unbuilt": unbuilt,
        "seconds": time.perf_counter() - t0,
    }


def real_seeds(obs: Any, per_type: int = 3) -> list[bytes]:
    """Real envelopes the stack published (re-encoded from what the observer decoded)."""
    by_type: dict[str, list[bytes]] = {}
    for s in obs.items:
        got = by_type.setdefault(s.type, [])
        if len(got) < per_type and isinstance(s.message, Message):
            try:
                got.append(codec.encode(s.message, source="real"))
            except Exception:  # noqa: BLE001 - a message that no longer encodes is skipped
                continue
    return [b for v in by_type.values() for b in v]
