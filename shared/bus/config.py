"""Zenoh session configuration: the well-known port, a config file, or loopback peers
(see :mod:`shared.bus` for how processes find each other)."""

from __future__ import annotations

import socket

import zenoh

DEFAULT_PORT = 7447
ENV_PORT = "SKILLWEAVE_BUS_PORT"
ENV_CONFIG = "ZENOH_CONFIG"


def free_port() -> int:
    """A currently free TCP port on 127.0.0.1 (for tests: ``SKILLWEAVE_BUS_PORT``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bus_port() -> int:
    from shared.config import env_int  # every variable is read there

    return env_int(ENV_PORT)


def make_zenoh_config(
    config_file: str | None = None,
    *,
    mode: str | None = None,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    port: int | None = None,
) -> zenoh.Config:
    """Build the Zenoh config.

    With a file (argument, else env ``ZENOH_CONFIG``) the file is used as is, with ``mode``/
    ``listen``/``connect`` applied on top when given. Without one: peer on loopback, multicast
    scouting off, gossip on, listen on the well-known port (if free) and an ephemeral one,
    connect to the well-known port.
    """
    from shared.config import env

    config_file = config_file or env(ENV_CONFIG)
    if config_file:
        conf = zenoh.Config.from_file(config_file)
        if mode:
            conf.insert_json5("mode", f'"{mode}"')
        if listen is not None:
            conf.insert_json5("listen/endpoints", _json_list(listen))
        if connect is not None:
            conf.insert_json5("connect/endpoints", _json_list(connect))
        return conf
    port = port or bus_port()
    well_known = f"tcp/127.0.0.1:{port}"
    mode = mode or "peer"
    if listen is None:
        listen = [well_known] if mode == "router" else [well_known, "tcp/127.0.0.1:0"]
    if connect is None:
        connect = [] if mode == "router" else [well_known]
    conf = zenoh.Config()
    conf.insert_json5("mode", f'"{mode}"')
    conf.insert_json5("listen/endpoints", _json_list(listen))
    conf.insert_json5("connect/endpoints", _json_list(connect))
    if mode != "router":
        conf.insert_json5("listen/exit_on_failure", "false")
    conf.insert_json5("connect/exit_on_failure", "false")
    conf.insert_json5("connect/timeout_ms", "0")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "true")
    # open() waits this long for scouting when it has no connection; the first process has
    # nobody to find (joiners connect to the well-known port inside open() either way)
    conf.insert_json5("scouting/delay", "0")
    return conf


def _json_list(items: list[str]) -> str:
    return "[" + ",".join(f'"{i}"' for i in items) + "]"
