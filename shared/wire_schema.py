"""JSON form of bus messages and the JSON Schemas that describe it exactly.

Why: on the bus a message is msgpack with numpy arrays as extension type 1 (see
:mod:`shared.codec`), which no tool but this project's Python code can read. Recordings (and
JSON answers to queries) carry the same envelope as plain JSON instead, described by a JSON
Schema (draft 2020-12) generated from the pydantic models, so that a generic tool (the
``mcap`` reader + ``jsonschema``, Foxglove, ``jq``) can decode and validate every message.

The JSON form (profile :data:`PROFILE`):

- the envelope ``{"type", "version", "id", "created", "source", "payload"}``; the payload
  is the model as :func:`shared.codec.encode` sends it (``model_dump``, by alias), every
  field present;
- a numpy array is an object ``{"dtype": "float64", "shape": [7], "data": ...}``: with
  ``arrays="compact"`` (recordings) ``float64`` arrays hold ``data`` as nested lists of
  numbers (row-major, as ``ndarray.tolist()``; exact: JSON numbers are read back as the same
  doubles), other dtypes (images: ``uint8`` RGB, ``float32`` depth with NaN for no return)
  as ``data``: a base64 string of the little-endian, C-order raw bytes (no text blow-up of
  megabyte images); with ``arrays="lists"`` every array is nested lists (non-finite values
  as ``null``), for answers meant to be read with nothing but ``json``.

API (reused by the ``?format=json`` queryables and the versioned wire spec):

- :func:`message_json_schema(cls, arrays=...) <message_json_schema>` — the payload schema of a
  model, ``$defs`` at its root (``$ref: "#/$defs/..."`` resolves);
- :func:`envelope_json_schema(type_name, arrays=...) <envelope_json_schema>` — the whole
  envelope (what one MCAP record or one JSON answer holds);
- :func:`to_json_value` / :func:`from_json_value` — arrays to and from their JSON objects;
- :func:`envelope_to_json` / :func:`envelope_from_json` — bytes of one record.
"""

from __future__ import annotations

import base64
import copy
import json
import math
from typing import Any, Literal

import numpy as np
from pydantic.json_schema import GenerateJsonSchema, JsonSchemaValue
from pydantic_core import CoreSchema

from shared.messages import MESSAGE_TYPES, ArraySpec, Message

__all__ = [
    "ARRAY_KEYS",
    "PROFILE",
    "SCHEMA_DIALECT",
    "ArrayMode",
    "envelope_from_json",
    "envelope_json_schema",
    "envelope_to_json",
    "from_json_value",
    "message_json_schema",
    "to_json_value",
]

#: Name and version of this JSON form; recordings carry it in their channel metadata.
PROFILE = "skillweave-json/1"
SCHEMA_DIALECT = "https://json-schema.org/draft/2020-12/schema"
#: The keys of an array's JSON object, exactly.
ARRAY_KEYS = frozenset(("dtype", "shape", "data"))

ArrayMode = Literal["compact", "lists"]

_INT_DTYPES = {
    "uint8": (0, 2**8 - 1),
    "int8": (-(2**7), 2**7 - 1),
    "uint16": (0, 2**16 - 1),
    "int16": (-(2**15), 2**15 - 1),
    "uint32": (0, 2**32 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint64": (0, 2**64 - 1),
    "int64": (-(2**63), 2**63 - 1),
}
_DTYPES = frozenset([*_INT_DTYPES, "bool", "float16", "float32", "float64"])


def as_base64(dtype: str, arrays: ArrayMode) -> bool:
    """Whether an array of ``dtype`` is written as base64 bytes (else nested lists)."""
    return arrays == "compact" and dtype != "float64"


# ---------------------------------------------------------------------------------------
# Schemas
# ---------------------------------------------------------------------------------------


def _leaf_schema(dtype: str, finite: bool, arrays: ArrayMode) -> dict[str, Any]:
    if dtype == "bool":
        return {"type": "boolean"}
    if dtype in _INT_DTYPES:
        lo, hi = _INT_DTYPES[dtype]
        return {"type": "integer", "minimum": lo, "maximum": hi}
    return {"type": "number"} if finite else {"type": ["number", "null"]}


def array_schema(spec: ArraySpec, arrays: ArrayMode = "compact") -> dict[str, Any]:
    """Schema of the JSON object one array field is written as (see the module docstring)."""
    if arrays == "compact" and spec.dtype == "float64" and not spec.finite:
        # nested lists cannot hold NaN in JSON; no model has such a field yet
        raise ValueError("a float64 array that may hold NaN has no compact JSON form")
    dims = list(spec.shape) if spec.shape is not None else None
    if dims is None:
        shape: dict[str, Any] = {"type": "array", "items": {"type": "integer", "minimum": 0}}
    else:
        shape = {
            "type": "array",
            "prefixItems": [
                {"const": d} if d is not None else {"type": "integer", "minimum": 0} for d in dims
            ],
            "minItems": len(dims),
            "maxItems": len(dims),
            "items": False,
        }
    if as_base64(spec.dtype, arrays):
        data: dict[str, Any] = {
            "type": "string",
            "contentEncoding": "base64",
            "contentMediaType": "application/octet-stream",
            "description": f"raw {spec.dtype} values, little-endian, C order (row-major), base64",
        }
        how = "base64 of the little-endian C-order bytes"
    else:
        leaf = _leaf_schema(spec.dtype, spec.finite or arrays == "compact", arrays)
        if dims is None:
            data = {"$comment": "nested lists of numbers, as ndarray.tolist()"}
        else:
            data = leaf
            for d in reversed(dims):
                data = {"type": "array", "items": data}
                if d is not None:
                    data |= {"minItems": d, "maxItems": d}
        how = "nested lists (row-major)" + ("" if spec.finite else ", null for NaN/inf")
    return {
        "type": "object",
        "description": f"numpy array dtype={spec.dtype} shape={_shape_text(spec.shape)}: data as {how}",
        "properties": {"dtype": {"const": spec.dtype}, "shape": shape, "data": data},
        "required": ["dtype", "shape", "data"],
        "additionalProperties": False,
    }


def _shape_text(shape: tuple[int | None, ...] | None) -> str:
    if shape is None:
        return "any"
    return "(" + ", ".join("N" if d is None else str(d) for d in shape) + (",)" if len(shape) == 1 else ")")


def _array_spec_of(schema: CoreSchema) -> ArraySpec | None:
    """The :class:`ArraySpec` behind a core schema, if it is an array field.

    pydantic keeps the ``__get_pydantic_json_schema__`` hooks of a field's annotations in the
    core schema's metadata; an ArraySpec's is a method bound to the spec itself."""
    metadata = schema.get("metadata") or {}
    if not isinstance(metadata, dict):
        return None
    for hooks in metadata.values():
        if isinstance(hooks, (list, tuple)):
            for hook in hooks:
                spec = getattr(hook, "__self__", None)
                if isinstance(spec, ArraySpec):
                    return spec
    return None


def _generator(arrays: ArrayMode) -> type[GenerateJsonSchema]:
    class _Generator(GenerateJsonSchema):
        def generate_inner(self, schema: Any) -> JsonSchemaValue:
            spec = _array_spec_of(schema)
            if spec is not None:
                return array_schema(spec, arrays)
            return super().generate_inner(schema)

    return _Generator


def _require_all(node: Any) -> None:
    """Every property of every object is required: what is written is a full ``model_dump``."""
    if isinstance(node, dict):
        props = node.get("properties")
        if node.get("type") == "object" and isinstance(props, dict) and "dtype" not in props:
            node["required"] = list(props)
        for v in node.values():
            _require_all(v)
    elif isinstance(node, list):
        for v in node:
            _require_all(v)


_payload_cache: dict[tuple[type[Message], str, bool], dict[str, Any]] = {}


def message_json_schema(
    cls: type[Message], *, arrays: ArrayMode = "compact", all_required: bool = True
) -> dict[str, Any]:
    """JSON Schema of the payload of ``cls`` as written in JSON (a fresh copy each call).

    ``$defs`` sit at the root of the returned schema. ``all_required``: every field is required
    (true of what :func:`to_json_value` writes from a model; pass False for what a sender may
    omit, e.g. a request schema). Raises ``ValueError`` for a field that has no JSON form."""
    key = (cls, arrays, all_required)
    cached = _payload_cache.get(key)
    if cached is None:
        cached = cls.model_json_schema(by_alias=True, schema_generator=_generator(arrays), mode="validation")
        if all_required:
            _require_all(cached)
        _payload_cache[key] = cached
    return copy.deepcopy(cached)


def envelope_json_schema(
    type_name: str | type[Message], *, arrays: ArrayMode = "compact", all_required: bool = True
) -> dict[str, Any]:
    """JSON Schema of a whole envelope whose payload is ``type_name``, self-contained:
    the payload's ``$defs`` are hoisted to the root so every ``$ref`` resolves. An unknown type
    gets an object payload."""
    cls = MESSAGE_TYPES.get(type_name) if isinstance(type_name, str) else type_name
    name = type_name if isinstance(type_name, str) else type_name.TYPE
    payload: dict[str, Any] = {"type": "object"}
    defs: dict[str, Any] = {}
    versions: list[int] | None = None
    if cls is not None:
        payload = message_json_schema(cls, arrays=arrays, all_required=all_required)
        defs = payload.pop("$defs", {})
        versions = [cls.VERSION, *cls.ACCEPTS]
    schema: dict[str, Any] = {
        "$schema": SCHEMA_DIALECT,
        "title": name,
        "description": (
            f"skillweave envelope ({PROFILE}): JSON; a numpy array is "
            '{"dtype", "shape", "data"}: '
            + (
                "float64 data as nested lists, other dtypes as base64 of little-endian C-order bytes"
                if arrays == "compact"
                else "data as nested lists"
            )
        ),
        "type": "object",
        "properties": {
            "type": {"type": "string", "const": name},
            "version": {"type": "integer", **({"enum": versions} if versions else {})},
            "id": {"type": "string"},
            "created": {"type": "number", "description": "unix seconds at the sender"},
            "source": {"type": "string"},
            "payload": payload,
        },
        "required": ["type", "version", "id", "created", "source", "payload"],
        "additionalProperties": False,
    }
    if defs:
        schema["$defs"] = defs
    return schema


# ---------------------------------------------------------------------------------------
# Values
# ---------------------------------------------------------------------------------------


_DTYPE_NAMES = {np.dtype(name): name for name in _DTYPES}


def _array_to_json(arr: np.ndarray, arrays: ArrayMode) -> dict[str, Any]:
    dtype = _DTYPE_NAMES.get(arr.dtype)  # a dict look-up: ``dtype.name`` is slow at 1 kHz
    if dtype is None:
        raise TypeError(f"cannot write an array of dtype {arr.dtype} as JSON")
    data: Any
    if as_base64(dtype, arrays):
        little = np.ascontiguousarray(arr, dtype=arr.dtype.newbyteorder("<"))
        data = base64.b64encode(little.tobytes()).decode("ascii")
    elif arrays == "lists" and arr.dtype.kind == "f" and not np.isfinite(arr).all():
        cells = arr.astype(object)
        cells[~np.isfinite(arr)] = None  # null for NaN/inf
        data = cells.tolist()
    else:  # compact float64: a NaN makes json.dumps(allow_nan=False) raise ValueError
        data = arr.tolist()
    return {"dtype": dtype, "shape": list(arr.shape), "data": data}


def to_json_value(obj: Any, *, arrays: ArrayMode = "compact") -> Any:
    """``obj`` (a ``model_dump``, an envelope dict) with every ndarray as its JSON object,
    numpy scalars as Python numbers and tuples as lists; JSON-ready."""
    if isinstance(obj, np.ndarray):
        return _array_to_json(obj, arrays)
    if isinstance(obj, dict):
        return {k: to_json_value(v, arrays=arrays) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_json_value(v, arrays=arrays) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _is_array_object(obj: dict[str, Any]) -> bool:
    return (
        obj.keys() == ARRAY_KEYS
        and obj["dtype"] in _DTYPES
        and isinstance(obj["shape"], list)
        and all(type(d) is int and d >= 0 for d in obj["shape"])
    )


def _array_from_json(obj: dict[str, Any]) -> np.ndarray:
    dtype = np.dtype(obj["dtype"])
    shape = tuple(obj["shape"])
    data = obj["data"]
    if isinstance(data, str):
        raw = base64.b64decode(data, validate=True)
        count = math.prod(shape)
        if len(raw) != count * dtype.itemsize:
            need = count * dtype.itemsize
            raise ValueError(f"array data is {len(raw)} bytes, shape {list(shape)} of {dtype} needs {need}")
        return np.frombuffer(raw, dtype=dtype.newbyteorder("<")).astype(dtype).reshape(shape)
    if dtype.kind == "f":
        arr = np.array(data, dtype=object)
        arr = np.where(arr == None, np.nan, arr).astype(dtype)  # noqa: E711 - elementwise null test
    else:
        arr = np.array(data, dtype=dtype)
    if arr.shape != shape:
        raise ValueError(f"array data of shape {list(arr.shape)} where the header says {list(shape)}")
    return arr


def from_json_value(obj: Any) -> Any:
    """The inverse of :func:`to_json_value`: array objects back to ndarrays (``ValueError`` if
    one is malformed)."""
    if isinstance(obj, dict):
        if _is_array_object(obj):
            return _array_from_json(obj)
        return {k: from_json_value(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [from_json_value(v) for v in obj]
    return obj


def envelope_to_json(envelope: dict[str, Any], *, arrays: ArrayMode = "compact") -> bytes:
    """One envelope (``type, version, id, created, source, payload``) as compact JSON bytes.

    ``ValueError``/``TypeError`` for what JSON cannot hold (NaN outside an image, bytes)."""

    def default(obj: Any) -> Any:  # called by the C encoder for what JSON has no type for
        if isinstance(obj, np.ndarray):
            return _array_to_json(obj, arrays)
        if isinstance(obj, np.generic):
            return obj.item()
        raise TypeError(f"cannot write {type(obj).__name__} as JSON")

    return json.dumps(
        envelope, default=default, separators=(",", ":"), allow_nan=False, ensure_ascii=False
    ).encode()


def envelope_from_json(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Bytes written by :func:`envelope_to_json` back to an envelope dict with ndarrays."""
    obj = json.loads(bytes(data))
    if not isinstance(obj, dict):
        raise ValueError(f"a JSON envelope must be an object, got {type(obj).__name__}")
    result = from_json_value(obj)
    assert isinstance(result, dict)
    return result
