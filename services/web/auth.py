"""Who may use the page: the bind rule and the token check (no framework, so a test needs none).

The rule: on a loopback address (the default) anyone on this machine may connect, as with every
other ``skillweave`` command; bound anywhere else every HTTP request and WebSocket must carry the
token (``Authorization: Bearer T`` or ``?token=T``), compared in constant time. A configured
token must be long enough to resist guessing; without one a random token is made and printed.

Two more checks close the browser-side holes of a local server: the ``Host`` header must name
the address the server was asked to bind (a DNS-rebinding page would send its own name), and a
WebSocket's ``Origin``, when a browser sends one, must be that same host (another site's page
must not read the robot's events).
"""

from __future__ import annotations

import hmac
import ipaddress
import secrets
from collections.abc import Mapping
from dataclasses import dataclass

#: The shortest token accepted from the configuration (characters).
MIN_TOKEN_CHARS = 16

LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1", "[::1]"})


class AuthConfigError(ValueError):
    """The bind address and the token do not go together (the message says what to change)."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` only accepts connections from this machine."""
    if host.lower() in LOOPBACK_NAMES:
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class Access:
    """What a request must show: ``token`` (None: nothing) and the host names it may address."""

    token: str | None
    hosts: frozenset[str]
    generated: bool = False

    @classmethod
    def for_bind(cls, host: str, port: int, token: str | None) -> Access:
        """The access rule of a server bound to ``host:port`` with the configured ``token``.

        A configured token shorter than :data:`MIN_TOKEN_CHARS` is refused wherever the server
        binds; off loopback without one, a random token is made (``generated``)."""
        if token is not None and len(token) < MIN_TOKEN_CHARS:
            raise AuthConfigError(
                f"the web token is {len(token)} characters; use at least {MIN_TOKEN_CHARS} "
                "(e.g. `python -c 'import secrets; print(secrets.token_urlsafe(24))'`)"
            )
        generated = False
        if token is None and not is_loopback(host):
            token, generated = secrets.token_urlsafe(24), True
        if is_loopback(host):
            names = set(LOOPBACK_NAMES)
        elif host in ("0.0.0.0", "::", ""):
            names = set()  # every interface: any name the machine is reached by (the token guards it)
        else:
            names = {host.lower()}
        hosts = frozenset({*names, *(f"{n}:{port}" for n in names)})
        return cls(token, hosts, generated)

    def host_allowed(self, host_header: str | None) -> bool:
        """Whether the request's ``Host`` addresses this server (empty set: any host)."""
        if not self.hosts:
            return True
        return host_header is not None and host_header.lower() in self.hosts

    def origin_allowed(self, origin: str | None, host_header: str | None) -> bool:
        """A browser's WebSocket ``Origin`` must be this page (no Origin: not a browser)."""
        if origin is None:
            return True
        if host_header is None:
            return False
        return origin.lower() in (f"http://{host_header.lower()}", f"https://{host_header.lower()}")

    def token_ok(self, headers: Mapping[str, str], query: Mapping[str, str]) -> bool:
        """Whether the request carries the token (always true when none is required)."""
        if self.token is None:
            return True
        given = query.get("token")
        auth = headers.get("authorization", "")
        if auth.lower().startswith("bearer "):
            given = auth[7:].strip()
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())
