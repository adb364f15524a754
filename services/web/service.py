"""``skillweave web``: the Bus of service ``web``, the event stream, and uvicorn serving the app.

Thin on purpose: what the page can do is :mod:`.gateway`, what it sees live is :mod:`.stream`,
who may connect is :mod:`.auth`, the routes are :mod:`.app`. The Bus says ready (its liveliness
token, ``web/health``) once the HTTP server listens.
"""

from __future__ import annotations

import logging
import threading
import time

from shared.config import WebConfig

from .auth import Access, is_loopback

log = logging.getLogger(__name__)


def page_address(conf: WebConfig) -> str:
    """The page's address without a token (an unspecified bind address is opened on loopback)."""
    host = conf.host if conf.host not in ("0.0.0.0", "::", "") else "127.0.0.1"
    if ":" in host and not host.startswith("["):
        host = f"[{host}]"
    return f"http://{host}:{conf.port}/"


def page_url(conf: WebConfig, access: Access) -> str:
    """The address to open (with the token when one is required)."""
    return page_address(conf) + (f"?token={access.token}" if access.token else "")


def run_service(conf: WebConfig) -> int:
    """Serve the page until SIGINT/SIGTERM (uvicorn's own handlers end :meth:`Server.run`)."""
    import uvicorn

    from shared.bus import Bus

    from .app import build_app
    from .gateway import Gateway
    from .stream import EventStream

    access = Access.for_bind(conf.host, conf.port, conf.token)
    with Bus.from_config("web", conf, ready=False) as bus:
        stream = EventStream(bus)
        app = build_app(Gateway(bus), stream, access)
        server = uvicorn.Server(
            uvicorn.Config(
                app, host=conf.host, port=conf.port, log_level="warning", access_log=False, ws="websockets"
            )
        )

        def announce() -> None:
            while not server.started and not server.should_exit:
                time.sleep(0.05)
            if server.started:
                bus.mark_ready()
                where = "this machine only" if is_loopback(conf.host) else "every request needs the token"
                print(f"skillweave web: open {page_url(conf, access)} ({where})", flush=True)
                if access.generated:
                    print(
                        "skillweave web: the token was made for this run; "
                        "set SKILLWEAVE_WEB_TOKEN to keep one",
                        flush=True,
                    )

        threading.Thread(target=announce, name="web-ready", daemon=True).start()
        try:
            server.run()
        finally:
            stream.close()
    return 0 if server.started else 1
