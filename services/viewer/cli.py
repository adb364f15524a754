"""``skillweave view`` (the rerun live view / recording viewer) and ``skillweave health``.

Imports here stay cheap; rerun and zenoh are imported inside the handlers.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from shared.config import ViewerConfig

DEFAULT_WEB_PORT = ViewerConfig.web_port
DEFAULT_GRPC_PORT = ViewerConfig.grpc_port


def register(subparsers: Any) -> None:
    view = subparsers.add_parser(
        "view",
        help="rerun view of the live bus or of a recording",
        description=(
            "Draw the camera image, detected object frames, demonstrations, predicted trajectories with "
            "their covariance ellipsoids and the executed path in rerun. Without RECORDING: live from the "
            "bus until Ctrl-C (or --duration). With RECORDING.mcap: that episode, at its recorded times."
        ),
    )
    view.add_argument(
        "recording", nargs="?", help="an MCAP recording (or a folder of them) to draw instead of the live bus"
    )
    sink = view.add_mutually_exclusive_group()
    sink.add_argument(
        "--serve",
        action="store_true",
        help="serve the web viewer (default for the live view): http://HOST:--web-port",
    )
    sink.add_argument("--spawn", action="store_true", help="spawn the native rerun viewer (needs a display)")
    sink.add_argument(
        "--save", metavar="FILE.rrd", help="write an .rrd file (default for a recording: next to it)"
    )
    sink.add_argument("--summary", metavar="FILE.rrd", help="print what a saved .rrd holds and exit")
    view.add_argument(
        "--web-port",
        type=int,
        default=None,
        help=f"web viewer HTTP port (default {DEFAULT_WEB_PORT}, env SKILLWEAVE_WEB_PORT)",
    )
    view.add_argument(
        "--grpc-port",
        type=int,
        default=None,
        help=f"rerun gRPC port the web viewer reads from (default {DEFAULT_GRPC_PORT}, "
        "env SKILLWEAVE_GRPC_PORT)",
    )
    view.add_argument(
        "--public-host",
        default=None,
        help="host name a browser uses to reach this machine (for the printed URL; default 127.0.0.1, "
        "env SKILLWEAVE_PUBLIC_HOST)",
    )
    view.add_argument(
        "--duration",
        type=float,
        default=None,
        help="stop after this many seconds (live) or keep serving a recording this long",
    )
    view.add_argument(
        "--sigma", type=float, default=2.0, help="covariance ellipsoid size in standard deviations"
    )
    view.add_argument(
        "--max-ellipsoids", type=int, default=30, help="ellipsoids drawn along a predicted path"
    )
    view.add_argument("--no-depth", action="store_true", help="do not draw depth images")
    view.set_defaults(func=run_view)

    health = subparsers.add_parser(
        "health",
        help="exit 0 if a service is ready and all its worker threads live, else 1",
        description=(
            "Asks sw/<robot_id>/SERVICE/health (ready: the service answers its verbs; healthy: no "
            "worker thread died); where nothing answers that, checks that sw/<robot_id>/alive/SERVICE "
            "exists (held only once the service is ready). Container healthchecks use this."
        ),
    )
    health.add_argument("service", help="robot, perception, skills, agent, recorder, viewer, ...")
    health.add_argument(
        "--timeout", type=float, default=3.0, help="seconds to wait for the service to be ready"
    )
    health.set_defaults(func=run_health)


# ---------------------------------------------------------------------------------------


def _has_display() -> bool:
    if sys.platform != "linux":
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class _Stop:
    """Set by SIGINT/SIGTERM (compose stops containers with SIGTERM) or by --duration."""

    def __init__(self, duration: float | None) -> None:
        self.event = threading.Event()
        self.deadline = None if duration is None else time.monotonic() + duration
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                signal.signal(sig, lambda *_: self.event.set())
            except ValueError:  # not the main thread (tests calling main() from a thread)
                pass

    def wait(self) -> None:
        while not self.event.is_set():
            if self.deadline is not None and time.monotonic() >= self.deadline:
                return
            self.event.wait(0.2)


class _SaveTarget:
    """Where ``--save`` writes: a hidden partial file beside the target, renamed onto it at the end.

    Why: a view that fails (a file that is not MCAP, a folder with one bad recording, Ctrl-C)
    must leave no ``.rrd`` behind — neither a new half-written one nor a clobbered old one. The
    partial name keeps the ``.rrd`` suffix and sits in the same folder, so the rename is atomic.
    """

    def __init__(self, final: Path) -> None:
        self.final = final
        self.partial = final.with_name(f".{final.stem}.partial-{os.getpid()}.rrd")

    def commit(self, rec: Any) -> None:
        """Close the file sink (flushing everything) and move the file onto its name."""
        rec.flush()
        rec.disconnect()
        os.replace(self.partial, self.final)

    def discard(self, rec: Any) -> None:
        """Close the file sink and delete what it wrote."""
        try:
            rec.disconnect()
        finally:
            self.partial.unlink(missing_ok=True)


def _open_sink(conf: ViewerConfig, rec: Any, default_save: Path | None) -> tuple[str, _SaveTarget | None]:
    """Attach the chosen sink to ``rec``; returns a line telling the user where to look, and for a
    file sink the :class:`_SaveTarget` to commit on success or discard on failure."""
    import rerun as rr

    from services.viewer.rerun_log import blueprint

    bp = blueprint()
    if conf.spawn:
        if not _has_display():
            raise RuntimeError(
                "--spawn needs a display (DISPLAY/WAYLAND_DISPLAY unset): use --serve and open the "
                "web viewer in a browser, or --save FILE.rrd"
            )
        rec.spawn(port=conf.grpc_port, default_blueprint=bp)
        return f"native viewer spawned (gRPC port {conf.grpc_port})", None
    save = Path(conf.save) if conf.save else default_save
    if save is not None:
        if save.suffix != ".rrd":
            raise ValueError(f"--save wants a .rrd file name, got {save}")
        if save.is_dir():
            raise ValueError(f"--save {save} is a folder, not a .rrd file name")
        save.parent.mkdir(parents=True, exist_ok=True)
        target = _SaveTarget(save)
        rec.save(target.partial, default_blueprint=bp)
        return f"saving to {save}", target
    uri = rec.serve_grpc(grpc_port=conf.grpc_port, default_blueprint=bp)
    rr.serve_web_viewer(web_port=conf.web_port, open_browser=False, connect_to=uri)
    public_uri = uri.replace("127.0.0.1", conf.public_host).replace("0.0.0.0", conf.public_host)
    return f"web viewer: http://{conf.public_host}:{conf.web_port}/?url={public_uri}", None


def run_view(args: argparse.Namespace) -> int:
    from shared.cliconfig import config_from_args
    from shared.config import ViewerConfig

    # the ports and host: the flag, else the variable, else the default (shared.config)
    return view(config_from_args(ViewerConfig, args))


def view(conf: ViewerConfig) -> int:
    """``skillweave view`` from its config: a recording's summary, a recording drawn, or the
    live bus bridged into rerun."""
    if conf.summary:
        from services.viewer.rrd import blueprint_views, format_summary, summarize_rrd

        try:
            print(format_summary(summarize_rrd(conf.summary)))
            for kind, name, origin in blueprint_views(conf.summary):
                print(f"blueprint view: {kind:10} {origin:16} {name}")
        except (FileNotFoundError, ValueError) as exc:
            print(f"skillweave view: {exc}", file=sys.stderr)
            return 1
        return 0
    if conf.sigma <= 0 or conf.max_ellipsoids < 0:
        print("skillweave view: --sigma must be > 0 and --max-ellipsoids >= 0", file=sys.stderr)
        return 2
    if conf.recording:
        return _view_recording(conf)
    return _view_live(conf)


def _make_logger(conf: ViewerConfig) -> tuple[Any, Any]:
    from services.viewer.rerun_log import RerunLogger, new_recording

    rec = new_recording()
    logger = RerunLogger(
        rec, sigma=conf.sigma, max_ellipsoids=conf.max_ellipsoids, log_depth=not conf.no_depth
    )
    return rec, logger


def _view_recording(conf: ViewerConfig) -> int:
    from services.viewer.service import draw_recording
    from shared.eventlog import recording_files

    path = Path(str(conf.recording))
    try:
        files = recording_files(path)
    except FileNotFoundError:
        print(f"skillweave view: no such recording: {path}", file=sys.stderr)
        return 1
    if not files:
        print(f"skillweave view: no .mcap files under {path}", file=sys.stderr)
        return 1
    default = path / "recordings.rrd" if path.is_dir() else path.with_suffix(".rrd")
    default_save = None if (conf.serve or conf.spawn or conf.save) else default
    rec, logger = _make_logger(conf)
    target: _SaveTarget | None = None
    done = False
    try:
        where, target = _open_sink(conf, rec, default_save)
        for f in files:
            drawn = draw_recording(f, logger)
            print(f"{f}: {drawn.messages} messages, {drawn.drawn} drawn, {drawn.failed} failed")
        if target is not None:
            target.commit(rec)
        done = True
    except (RuntimeError, ValueError, OSError) as exc:
        print(f"skillweave view: {exc}", file=sys.stderr)
        return 1
    finally:
        if target is not None and not done:  # failed, or interrupted: no file left behind
            target.discard(rec)
    if target is not None:
        print(where)
        return 0
    rec.flush()
    print(where)
    if conf.serve or conf.spawn:
        print("serving; Ctrl-C to stop", flush=True)
        _Stop(conf.duration).wait()
    rec.disconnect()
    return 0


def _view_live(conf: ViewerConfig) -> int:
    from services.viewer.service import ViewerBridge
    from shared.bus import Bus

    if not (conf.spawn or conf.save):
        conf = conf.replace(serve=True)
    rec, logger = _make_logger(conf)
    try:
        where, target = _open_sink(conf, rec, None)
    except (RuntimeError, ValueError, OSError) as exc:
        print(f"skillweave view: {exc}", file=sys.stderr)
        return 1
    stop = _Stop(conf.duration)
    done = False
    try:
        with Bus.from_config("viewer", conf) as bus:
            bridge = ViewerBridge(bus, logger)
            print(f"viewer bridge on {bus.keys.all}; {where}", flush=True)
            try:
                stop.wait()
            finally:
                bridge.close()
                c = bridge.counters
                print(
                    f"received {c.received}, drawn {c.drawn}, failed {c.failed}, "
                    f"invalid {bus.counters.invalid}",
                    flush=True,
                )
        if target is not None:
            target.commit(rec)  # what the view drew until it was stopped
        done = True
    except Exception as exc:  # noqa: BLE001 - no bus (bad config, no router): say so, keep no file
        print(f"skillweave view: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    finally:
        if target is not None and not done:
            target.discard(rec)
    if target is None:
        rec.flush()
        rec.disconnect()
    return 0


def run_health(args: argparse.Namespace) -> int:
    """Exit 0 when SERVICE is ready and all its worker threads live, else 1 (compose healthchecks).

    Asks the service's ``sw/<robot_id>/<service>/health`` queryable (which every service's Bus
    answers with ready, healthy and its dead workers). Where nothing answers it (an ACL that
    refuses the query, a build from before it) the liveliness token decides; a Bus holds that
    only once its service said it is ready. A dead worker never comes back: that exits 1 at once.
    """
    from shared.bus import Bus, BusError, BusTimeout
    from shared.cliconfig import bus_config
    from shared.messages import Empty, HealthReply

    deadline = time.monotonic() + max(0.1, args.timeout)
    try:
        bus = Bus.from_config(
            "health", bus_config(args), liveliness=False, status_period=None, error_events=False
        )
    except Exception as exc:  # noqa: BLE001 - no router, bad config: unhealthy, with the reason
        print(f"unhealthy: cannot open the bus: {exc}", file=sys.stderr)
        return 1
    with bus:
        health_key = bus.keys.health(args.service)
        alive_key = bus.keys.alive(args.service)
        why = f"no liveliness token {alive_key}"
        while True:
            wait = max(0.1, min(1.0, deadline - time.monotonic()))
            reply: HealthReply | None = None
            try:
                reply = bus.get(health_key, Empty(), HealthReply, timeout=wait, raise_on_error=False)
            except BusTimeout:
                pass  # nobody answers the health verb: the token decides below
            except BusError as exc:
                why = f"bad health reply: {exc}"
            status = reply.status if isinstance(reply, HealthReply) else None
            if status is not None:
                if not status.healthy:
                    print(
                        f"{args.service}: unhealthy: dead worker threads: {', '.join(status.dead_workers)}",
                        file=sys.stderr,
                    )
                    return 1
                if status.ready:
                    print(f"{args.service}: alive and ready ({health_key})")
                    return 0
                why = "alive but not ready yet"
            else:
                replies = list(bus.session.liveliness().get(alive_key, timeout=wait))
                if any(r.ok is not None for r in replies):
                    print(f"{args.service}: alive ({alive_key}; {health_key} did not answer)")
                    return 0
            if time.monotonic() >= deadline:
                print(f"{args.service}: {why} within {args.timeout:.1f} s", file=sys.stderr)
                return 1
            time.sleep(0.1)
