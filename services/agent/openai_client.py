"""A chat-completions client for OpenAI-compatible servers (vLLM, Ollama, llama.cpp server, LM Studio).

Plain ``httpx``: ``POST {base_url}/chat/completions`` with ``model``, ``messages``, ``tools``.
Servers differ in how they return tool calls, so both shapes are read: the ``tool_calls``
field of the message, and tool-call text in the content (hermes style
``<tool_call>{"name": ..., "arguments": {...}}</tool_call>``, or a bare JSON object).
Connection errors, timeouts and the transient 5xx answers (500, 502, 503, 504) are retried with
a short back-off; a 4xx, a 501 or another 5xx, or an answer that is not chat-completions JSON
raises :class:`BackendError` at once with the server's own message (its JSON ``error.message``,
or its text with the HTML stripped), never a page of raw HTML.
"""

from __future__ import annotations

import html
import json
import logging
import re
import time
from dataclasses import dataclass, field
from typing import Any

import httpx

from shared.config import env

log = logging.getLogger(__name__)

ENV_BASE_URL = "SKILLWEAVE_LLM_BASE_URL"
ENV_MODEL = "SKILLWEAVE_LLM_MODEL"
ENV_API_KEY = "SKILLWEAVE_LLM_API_KEY"

_HERMES = re.compile(r"<tool_call>\s*(.*?)\s*(?:</tool_call>|$)", re.DOTALL)


#: Answers worth another try: the server is overloaded, restarting or behind a proxy that timed
#: out. Every other error (a 4xx: bad request, no such model, wrong key; a 501: the server does
#: not implement chat completions or tools) would only fail again.
TRANSIENT_STATUS = frozenset({500, 502, 503, 504})
_SCRIPT_STYLE = re.compile(r"<(script|style)\b.*?</\1\s*>", re.DOTALL | re.IGNORECASE)
_TAG = re.compile(r"<[^>]+>")


def server_message(resp: httpx.Response, limit: int = 300) -> str:
    """What the server said, for a person: the ``error.message`` (or ``message`` / ``detail`` /
    a string ``error``) of a JSON body, else the text with HTML tags and entities stripped."""
    text = resp.text or ""
    try:
        data = json.loads(text)
    except ValueError:
        data = None
    if isinstance(data, dict):
        err = data.get("error")
        for candidate in (
            err.get("message") if isinstance(err, dict) else err,
            data.get("message"),
            data.get("detail"),
        ):
            if isinstance(candidate, str) and candidate.strip():
                return _shorten(candidate, limit)
    if "<" in text and ">" in text:
        text = html.unescape(_TAG.sub(" ", _SCRIPT_STYLE.sub(" ", text)))
    return _shorten(text, limit) or f"HTTP {resp.status_code} with an empty body"


def _shorten(text: str, limit: int) -> str:
    flat = " ".join(text.split())
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"


class BackendError(RuntimeError):
    """The model server could not be used; the message says why (and what the server said)."""


@dataclass
class RawToolCall:
    """A tool call as the server sent it; ``arguments`` may still be a JSON string (or broken)."""

    name: str
    arguments: Any
    id: str | None = None
    source: str = "tool_calls"  # "tool_calls" | "content"


@dataclass
class ChatResult:
    content: str
    tool_calls: list[RawToolCall] = field(default_factory=list)
    raw: dict[str, Any] = field(default_factory=dict)


@dataclass
class ClientConfig:
    base_url: str = "http://127.0.0.1:8000/v1"
    model: str = "default"
    api_key: str | None = None
    timeout_s: float = 60.0
    retries: int = 2  # extra tries after a 5xx, timeout or connection error
    backoff_s: float = 0.5
    temperature: float = 0.0

    @classmethod
    def from_env(
        cls, base_url: str | None = None, model: str | None = None, api_key: str | None = None, **kw: Any
    ) -> ClientConfig:
        return cls(
            base_url=base_url or env(ENV_BASE_URL) or cls.base_url,
            model=model or env(ENV_MODEL) or cls.model,
            api_key=api_key or env(ENV_API_KEY) or env("OPENAI_API_KEY"),
            **kw,
        )


def parse_content_tool_calls(content: str) -> list[RawToolCall]:
    """Tool calls written into the content: hermes ``<tool_call>`` blocks or one bare JSON object."""
    blocks = _HERMES.findall(content or "")
    if not blocks:
        stripped = (content or "").strip()
        stripped = re.sub(r"^```(?:json)?\s*|\s*```$", "", stripped)
        if stripped.startswith("{") and '"name"' in stripped:
            blocks = [stripped]
    out = []
    for block in blocks:
        try:
            obj = json.loads(block)
        except json.JSONDecodeError:
            # keep it: validation tells the model its JSON was broken
            m = re.search(r'"name"\s*:\s*"([^"]+)"', block)
            out.append(RawToolCall(name=m.group(1) if m else "", arguments=block, source="content"))
            continue
        if isinstance(obj, dict):
            args = obj.get("arguments", obj.get("parameters", {}))
            out.append(RawToolCall(name=str(obj.get("name", "")), arguments=args, source="content"))
    return out


def parse_chat_response(data: Any) -> ChatResult:
    """Content and tool calls of a chat-completions response body."""
    try:
        message = data["choices"][0]["message"]
    except (KeyError, IndexError, TypeError):
        raise BackendError(f"the server's answer is not a chat completion: {str(data)[:300]}") from None
    content = message.get("content") or ""
    if isinstance(content, list):  # some servers send content parts
        content = "".join(p.get("text", "") for p in content if isinstance(p, dict))
    calls = []
    for tc in message.get("tool_calls") or []:
        fn = tc.get("function") or {}
        calls.append(
            RawToolCall(name=str(fn.get("name", "")), arguments=fn.get("arguments"), id=tc.get("id"))
        )
    if not calls and content:
        calls = parse_content_tool_calls(content)
    return ChatResult(content=content, tool_calls=calls, raw=data)


class ChatClient:
    """One connection to a chat-completions server (the agent opens one per purpose)."""

    def __init__(self, config: ClientConfig, transport: httpx.BaseTransport | None = None) -> None:
        self.config = config
        headers = {"Content-Type": "application/json"}
        if config.api_key:
            headers["Authorization"] = f"Bearer {config.api_key}"
        self._http = httpx.Client(
            base_url=config.base_url.rstrip("/"),
            headers=headers,
            timeout=httpx.Timeout(config.timeout_s),
            transport=transport,
        )

    def close(self) -> None:
        self._http.close()

    def chat(
        self,
        messages: list[dict[str, Any]],
        tools: list[dict[str, Any]] | None = None,
        tool_choice: str | None = None,
    ) -> ChatResult:
        body: dict[str, Any] = {
            "model": self.config.model,
            "messages": messages,
            "temperature": self.config.temperature,
        }
        if tools:
            body["tools"] = tools
            body["tool_choice"] = tool_choice or "auto"
        last = ""
        for attempt in range(self.config.retries + 1):
            if attempt:
                time.sleep(self.config.backoff_s * (2 ** (attempt - 1)))
            try:
                resp = self._http.post("/chat/completions", json=body)
            except httpx.TimeoutException:
                last = f"no answer from {self.config.base_url} within {self.config.timeout_s:g} s"
                log.warning("%s (try %d)", last, attempt + 1)
                continue
            except httpx.TransportError as exc:
                last = f"cannot reach {self.config.base_url}: {exc}"
                log.warning("%s (try %d)", last, attempt + 1)
                continue
            if resp.status_code in TRANSIENT_STATUS:
                last = f"server error {resp.status_code} from {self.config.base_url}: {server_message(resp)}"
                log.warning("%s (try %d)", last, attempt + 1)
                continue
            if resp.status_code >= 400:
                what = "cannot do this" if resp.status_code >= 500 else "refused the request"
                raise BackendError(f"the server {what} ({resp.status_code}): {server_message(resp)}")
            try:
                data = resp.json()
            except ValueError:
                raise BackendError(f"the server's answer is not JSON: {server_message(resp)!r}") from None
            return parse_chat_response(data)
        raise BackendError(f"{last} (gave up after {self.config.retries + 1} tries)")
