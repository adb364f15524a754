"""``skillweave web``: the browser frontend (imports stay cheap; uvicorn inside the handler)."""

from __future__ import annotations

import argparse
from typing import Any

from shared.config import WebConfig


def register(subparsers: Any) -> None:
    web = subparsers.add_parser(
        "web",
        help="the stack in a browser: chat, scene, preview and confirm, e-stop, skills",
        description=(
            "Serve a page that talks to the running stack through the same bus verbs as the command line "
            "(agent/say, robot/estop and mode, perception/capture, the skill library, recordings, health) "
            "and shows the live events. Binds 127.0.0.1 by default; on any other address every request "
            "needs a token: $SKILLWEAVE_WEB_TOKEN, else one made at start and printed with the address."
        ),
    )
    web.add_argument(
        "--host",
        default=None,
        help=f"address to listen on (default $SKILLWEAVE_WEB_HOST, else {WebConfig.host}; "
        "another one requires the token)",
    )
    web.add_argument(
        "--port",
        type=int,
        default=None,
        help=f"HTTP port (default $SKILLWEAVE_WEB_HTTP_PORT, else {WebConfig.port})",
    )
    web.set_defaults(func=cmd_web)


def cmd_web(args: argparse.Namespace) -> int:
    from shared.cli import CommandError
    from shared.cliconfig import config_from_args

    from .auth import AuthConfigError
    from .service import run_service

    conf = config_from_args(WebConfig, args)
    if not 0 < conf.port < 65536:
        raise CommandError(f"--port {conf.port} is not a TCP port (1-65535)", code=2)
    try:
        return run_service(conf)
    except AuthConfigError as exc:
        raise CommandError(str(exc), code=2) from None
