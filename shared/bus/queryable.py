"""Verbs: serving a key with a handler (:meth:`QueryMixin.queryable`) and asking one
(:meth:`QueryMixin.get`); failures come back to the caller as errors."""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Any, TypeVar

import zenoh

from shared import codec
from shared.keys import timeout as verb_timeout
from shared.messages import Empty, Message, Reply

from .errors import BusError, BusTimeout, NoResponder, RemoteError, clip
from .json_api import decode_json_request, is_json_request, reply_format, reply_json
from .state import BusParts

log = logging.getLogger(__name__)


M = TypeVar("M", bound=Message)
R = TypeVar("R", bound=Reply)


class QueryMixin(BusParts):
    """Queryables and ``get`` of a :class:`shared.bus.Bus`."""

    #: A session younger than this retries a get that found nobody (the mesh may still be forming).
    YOUNG_SECONDS = 0.5

    if TYPE_CHECKING:  # provided by :class:`shared.bus.core.Bus`
        _executors: list[ThreadPoolExecutor]
        _queryables: list[Any]
        _opened: float

    def queryable(
        self,
        key: str,
        request_type: type[M] | None,
        handler: Callable[[M], Reply],
        *,
        workers: int = 1,
    ) -> Any:
        """Serve ``key``: ``handler(request) -> Reply`` runs in a worker thread.

        A request that fails validation, a handler that raises, or one that returns something
        other than a Reply, all answer the caller with ``Reply(ok=False, error=...)``.

        Tools that are not this project's Python code ask with the selector parameter
        ``?format=json`` (``sw/arm0/skills/list?format=json``): the answer is the same envelope
        as plain JSON (encoding ``application/json``, arrays as ``{"dtype", "shape", "data"}``
        with ``data`` nested lists, ``null`` for NaN; see :func:`reply_json`), and the request
        payload may be empty (the request's defaults) or JSON (:func:`decode_json_request`).
        ``format=msgpack`` is the default; any other value gets a Zenoh error reply
        (``text/plain``) that names the formats.
        """
        pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix=f"q:{key}")
        self._executors.append(pool)

        def serve(query: zenoh.Query) -> None:
            try:
                try:
                    fmt = reply_format(query)
                except ValueError as exc:  # an unknown ?format=: no body we could pick is readable
                    self._report_invalid(key, "validation", str(exc))
                    query.reply_err(str(exc), encoding=zenoh.Encoding.TEXT_PLAIN)
                    return
                reply = self._handle_query(key, query, request_type, handler, fmt)
                data = self._encode_reply(key, reply, fmt)
                encoding = (
                    zenoh.Encoding.APPLICATION_JSON if fmt == "json" else zenoh.Encoding(codec.ENCODING)
                )
                query.reply(key, data, encoding=encoding)
                self.counters.add("published")
            except BaseException:  # noqa: BLE001 - e.g. the session closed meanwhile; keep serving
                log.exception("could not answer query on %s", key)
            finally:
                try:
                    query.drop()
                except Exception:  # noqa: BLE001, S110 - already dropped
                    pass

        def on_query(query: zenoh.Query) -> None:
            try:
                pool.submit(serve, query)
            except Exception:  # noqa: BLE001 - pool shut down (closing): never raise into Zenoh
                query.drop()

        q = self.session.declare_queryable(key, on_query)
        self._queryables.append(q)
        return q

    def _encode_reply(self, key: str, reply: Reply, fmt: str) -> bytes:
        """``reply`` as the caller asked (msgpack, or JSON for ``?format=json``). A reply that
        cannot be sent (over its type's ``MAX_BYTES``, or not writable as JSON) becomes an error
        reply in the same format, so the caller learns why instead of timing out."""
        try:
            data = codec.encode(reply, source=self.service)  # the size limit holds for both formats
            return reply_json(data) if fmt == "json" else data
        except Exception as exc:  # noqa: BLE001 - too large, or not encodable: say so
            log.error("reply on %s cannot be sent: %s", key, exc)
            self.counters.add("handler_errors")
            self._report_invalid(key, "handler", f"reply not sent: {type(exc).__name__}: {exc}")
            what = "the reply could not be sent" + (" as JSON" if fmt == "json" else "")
            error = Reply(ok=False, error=clip(f"{what}: {type(exc).__name__}: {exc}"))
            data = codec.encode(error, source=self.service)
            return reply_json(data) if fmt == "json" else data

    def _handle_query(
        self,
        key: str,
        query: zenoh.Query,
        request_type: type[M] | None,
        handler: Callable[[M], Reply],
        fmt: str = "msgpack",
    ) -> Reply:
        self.counters.add("received")
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            if not raw:
                request: Any = (
                    Empty() if request_type is None else request_type()
                )  # clear if fields are required
            elif is_json_request(query, fmt):
                request = decode_json_request(raw, request_type)
            else:
                request = codec.decode(raw, request_type)
        except codec.DecodeError as exc:
            self._report_invalid(key, exc.kind, str(exc))
            return Reply(ok=False, error=clip(f"invalid request: {exc}"))
        except Exception as exc:  # noqa: BLE001 - e.g. pydantic on empty payload
            self._report_invalid(key, "validation", str(exc))
            return Reply(ok=False, error=clip(f"invalid request: {type(exc).__name__}: {exc}"))
        try:
            result = handler(request)
        except BaseException as exc:  # noqa: BLE001 - the caller gets the error, the server keeps going
            log.exception("handler for %s raised", key)
            self.counters.add("handler_errors")
            self._report_invalid(key, "handler", f"{type(exc).__name__}: {exc}")
            return Reply(ok=False, error=clip(f"{type(exc).__name__}: {exc}"))
        if not isinstance(result, Reply):
            return Reply(ok=False, error=f"handler returned {type(result).__name__}, not a Reply")
        return result

    def get(
        self,
        key: str,
        request: Message | None = None,
        reply_type: type[R] = Reply,  # type: ignore[assignment]
        timeout: float | None = None,
        *,
        raise_on_error: bool = True,
    ) -> R:
        """Ask the queryable on ``key`` and return its (first) reply as ``reply_type``.

        ``timeout`` in seconds (default: ``keys.TIMEOUTS`` for the verb, else 5 s).
        Raises :class:`NoResponder`, :class:`BusTimeout`, :class:`RemoteError` (the handler
        raised, or answered ``ok=False`` and ``raise_on_error``), :class:`BusError` (bad reply).
        """
        if timeout is None:
            parts = key.split("/")
            timeout = verb_timeout(".".join(parts[-2:])) if len(parts) >= 2 else verb_timeout("default")
        if request is not None and "reply_timeout" in type(request).model_fields:
            if getattr(request, "reply_timeout", None) is None:
                # the answering side must know when this caller stops waiting (a motion the
                # caller was told timed out must never start later)
                request = request.model_copy(update={"reply_timeout": float(timeout)})
        payload = codec.encode(request, source=self.service) if request is not None else None
        t0 = time.monotonic()
        kwargs: dict[str, Any] = {"timeout": float(timeout), "target": zenoh.QueryTarget.BEST_MATCHING}
        if payload is not None:
            kwargs["payload"] = payload
            kwargs["encoding"] = zenoh.Encoding(codec.ENCODING)
        first: zenoh.Reply | None = None
        while True:
            for r in self.session.get(key, **kwargs):
                first = r
                break
            elapsed = time.monotonic() - t0
            young = time.monotonic() - self._opened < self.YOUNG_SECONDS
            if first is not None or not young or elapsed + 0.05 >= timeout:
                break
            time.sleep(0.05)  # nobody yet, but this session is new: the mesh may still be forming
            kwargs["timeout"] = max(0.01, float(timeout) - (time.monotonic() - t0))
        if first is None:
            if elapsed < timeout * 0.9:
                raise NoResponder(f"nobody answers {key} (no queryable replied after {elapsed:.2f} s)")
            raise BusTimeout(f"no reply from {key} within {timeout:.1f} s")
        if first.ok is None:
            err = first.err
            text = err.payload.to_bytes().decode("utf-8", "replace") if err is not None else "unknown error"
            if "timeout" in text.lower() or "timed out" in text.lower():
                raise BusTimeout(f"no reply from {key} within {timeout:.1f} s ({text})")
            raise RemoteError(f"{key}: {text}", key=key)
        self.counters.add("received")
        try:
            message: Message = codec.decode(first.ok.payload.to_bytes())
        except codec.DecodeError as exc:
            self._report_invalid(key, exc.kind, str(exc))
            raise BusError(f"invalid reply from {key}: {exc}") from None
        if not isinstance(message, Reply):
            raise BusError(f"reply from {key} is a {message.TYPE}, not a Reply")
        if not message.ok and raise_on_error:
            raise RemoteError(f"{key}: {message.error or 'failed'}", reply=message, key=key)
        if not isinstance(message, reply_type):
            if not message.ok:
                return message  # type: ignore[return-value]  # an error reply of the base type
            raise BusError(f"reply from {key} is a {message.TYPE}, expected {reply_type.TYPE}")
        return message
