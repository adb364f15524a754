"""``skillweave recorder``, ``skillweave recordings list|show|repair``, ``skillweave replay``."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

DEFAULT_DIR = "recordings"


def register(sub: Any) -> None:
    p = sub.add_parser("recorder", help="record everything on the bus into MCAP episodes under recordings/")
    p.add_argument("--dir", default=DEFAULT_DIR, help="directory for the MCAP files (default recordings/)")
    p.add_argument("--no-foxglove", action="store_true", help="skip the Foxglove well-known-schema channels")
    p.set_defaults(func=run_recorder)

    r = sub.add_parser("recordings", help="list, summarise or repair MCAP recordings")
    rs = r.add_subparsers(dest="recordings_command", metavar="ACTION", required=True)
    ls = rs.add_parser("list", help="one line per recording: id, kind, task, start, duration, messages")
    ls.add_argument("--dir", default=DEFAULT_DIR)
    ls.add_argument("--json", action="store_true", help="one JSON object per line")
    ls.set_defaults(func=cmd_list)
    sh = rs.add_parser("show", help="channels, counts and duration of one file")
    sh.add_argument("file")
    sh.add_argument("--json", action="store_true")
    sh.set_defaults(func=cmd_show)
    rp = rs.add_parser("repair", help="recover a file whose writer was killed into a valid MCAP")
    rp.add_argument("file")
    rp.add_argument("-o", "--output", help="output file (default FILE with .repaired.mcap)")
    rp.add_argument("--force", action="store_true", help="overwrite the output file if it exists")
    rp.set_defaults(func=cmd_repair)

    pl = sub.add_parser("replay", help="republish a recording on the bus with its original timing")
    pl.add_argument("file")
    pl.add_argument("--speed", type=float, default=1.0, help="time factor (2 = twice as fast)")
    pl.add_argument(
        "--keep-robot-id",
        action="store_true",
        help="publish under the recording's robot id instead of --robot-id",
    )
    pl.add_argument(
        "--wait",
        type=float,
        default=1.0,
        help="seconds to wait for a subscriber of the first message's key before starting (default 1)",
    )
    pl.set_defaults(func=cmd_replay)


def run_recorder(args: argparse.Namespace) -> int:
    from services.recorder.service import run_service
    from shared.cliconfig import config_from_args
    from shared.config import RecorderConfig

    return run_service(config_from_args(RecorderConfig, args))


def _fail(message: str) -> int:
    """One line on stderr and exit status 1: what a user gets instead of a traceback."""
    print(message, file=sys.stderr)
    return 1


def _fmt_time(t: float | None) -> str:
    import time

    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t)) if t else "-"


def cmd_list(args: argparse.Namespace) -> int:
    from services.recorder.recorder import info_from_summary
    from shared.eventlog import summarize

    directory = Path(args.dir)
    if not directory.is_dir():
        return _fail(f"recordings list: no recordings directory {directory}/")
    files = sorted(directory.glob("*.mcap"))
    if not args.json:
        print(f"{'episode':40} {'kind':13} {'task':16} {'start':19} {'secs':>7} {'msgs':>7}  file")
    unreadable = 0
    for path in files:
        try:
            s = summarize(path)
        except (OSError, ValueError) as exc:  # not MCAP, a folder, no permission: listed, never fatal
            unreadable += 1
            if args.json:
                print(json.dumps({"path": str(path), "unreadable": True, "error": str(exc)}))
            else:
                print(f"{'-':40} {'unreadable':13} {'-':16} {'-':19} {'-':>7} {'-':>7}  {path.name}: {exc}")
            continue
        info = info_from_summary(path, s)
        if args.json:
            print(json.dumps({**info.model_dump(), "duration": s["duration"]}))
        else:
            flag = "" if info.complete else "  (not closed: run `skillweave recordings repair`)"
            task = (info.task or "-")[:16]
            print(
                f"{info.episode_id[:40]:40} {info.kind:13} {task:16} {_fmt_time(info.start):19} "
                f"{s['duration']:7.1f} {info.messages:7d}  {path.name}{flag}"
            )
    if not files:
        print(f"(no .mcap files in {directory}/)")
    elif unreadable and not args.json:
        print(f"({unreadable} of {len(files)} files are not readable recordings)")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from shared.eventlog import summarize

    path = Path(args.file)
    if not path.is_file():
        return _fail(f"recordings show: no such file: {path}")
    try:
        s = summarize(path)
    except (OSError, ValueError) as exc:  # NotMcapError says what the file is not
        return _fail(f"recordings show: {exc}")
    if args.json:
        print(json.dumps(s))
        return 0
    print(f"file      {s['path']} ({s['bytes']} bytes)")
    print(f"closed    {'yes' if s['complete'] else 'NO - ' + str(s['error']) + ' (repair it)'}")
    for k, v in (s["episode"] or {}).items():
        print(f"{k:9} {v}")
    for k, v in (s["end"] or {}).items():
        print(f"{k:9} {v}")
    print(f"span      {_fmt_time(s['start'])} .. {_fmt_time(s['end_time'])} ({s['duration']:.2f} s)")
    print(f"messages  {s['messages']} envelopes, {s['records']} records with the Foxglove views")
    print(f"{'messages':>9}  {'schema':26} topic")
    for ch in s["channels"]:
        print(f"{ch['messages']:9d}  {ch['schema']:26} {ch['topic']}")
    return 0


def cmd_repair(args: argparse.Namespace) -> int:
    from shared.eventlog import repair

    src = Path(args.file)
    out = Path(args.output) if args.output else src.with_name(src.stem + ".repaired.mcap")
    try:
        report = repair(src, out, force=args.force)
    except (OSError, ValueError) as exc:  # FileExistsError: -o names a file and --force is not given
        return _fail(f"recordings repair: cannot repair {src}: {exc}")
    state = "was closed cleanly" if report.was_complete else f"was torn ({report.stopped_because})"
    print(
        f"{src} {state}: wrote {report.output} with {report.envelopes} messages "
        f"({report.messages} records, {report.channels} channels)"
    )
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    import threading

    from services.recorder.replay import remap_key, replay
    from shared.bus import Bus
    from shared.cliconfig import bus_config
    from shared.eventlog import RecordingError, check_mcap, read_envelopes

    path = Path(args.file)
    if not path.is_file():
        return _fail(f"replay: no such file: {path}")
    try:  # before the bus opens: a file that is no recording needs no session
        check_mcap(path)
        first = next(iter(read_envelopes(path)), None)
    except (OSError, RecordingError) as exc:
        return _fail(f"replay: {exc}")
    if first is None:
        return _fail(f"replay: {path} holds no messages")
    stop = threading.Event()
    conf = bus_config(args)
    with Bus.from_config("replay", conf) as bus:
        robot_id = None if args.keep_robot_id else bus.keys.robot_id
        if conf.zenoh_config and not str(robot_id or "").startswith("replay"):
            # the shipped access control lets a replay publish only under robot ids replay*
            # (anything else would forge a live robot's keys); the router drops it silently
            print(
                f"replay: under the shipped access control a replay onto robot id {robot_id!r} is "
                "refused by the router; use --robot-id replay0 (and view --robot-id replay0)",
                file=sys.stderr,
                flush=True,
            )
        if args.wait > 0 and not bus.wait_matching(remap_key(first.key, robot_id), timeout=args.wait):
            print(
                f"replay: nobody subscribes to {remap_key(first.key, robot_id)} yet; replaying anyway",
                flush=True,
            )
        try:
            stats = replay(
                path,
                lambda key, raw: bus.publish_raw(key, raw),
                speed=args.speed,
                robot_id=robot_id,
                stop=stop,
            )
        except KeyboardInterrupt:
            stop.set()
            print("replay: stopped")
            return 130
        except (OSError, RecordingError) as exc:  # damaged further in than the first message
            return _fail(f"replay: {exc}")
    print(
        f"replay: published {stats.published} messages ({stats.skipped} skipped) over {stats.duration:.2f} s "
        f"for {stats.recording_span:.2f} s of recording; worst lateness {stats.max_lateness * 1000:.1f} ms"
    )
    return 0
