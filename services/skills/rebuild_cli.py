"""``skillweave retrain`` and its alias ``skillweave skills rebuild``: the skill library rebuilt
from MCAP recordings alone (the work is :mod:`services.skills.rebuild`; this is its command line,
apart from :mod:`services.skills.cli` so that module stays under 500 lines)."""

from __future__ import annotations

import argparse
import json
import sys

REBUILD_DESCRIPTION = (
    "Rebuild the skill library from MCAP recordings alone: replay SkillTrained (with its "
    "hyper-parameters), SkillCombined (manipulation as recorded), SchemaGenerated and "
    "SkillDeleted in log order; without any SkillTrained event, one skill per recorded task."
)


def add_rebuild_arguments(parser: argparse.ArgumentParser, library: bool = True) -> None:
    """The options of ``skillweave retrain`` and its alias ``skillweave skills rebuild``
    (``library=False`` where a parent parser already adds ``--library``)."""
    parser.add_argument(
        "--from",
        dest="recordings",
        metavar="DIR_OR_FILE",
        nargs="+",
        required=True,
        help="recordings folder(s) or .mcap files",
    )
    if library:
        parser.add_argument(
            "--library",
            metavar="DIR",
            default=None,
            help="skill library to write (default: $SKILLWEAVE_SKILLS or ./skills)",
        )
    parser.add_argument("--overwrite", action="store_true", help="replace skills that already exist")
    parser.add_argument("--json", action="store_true", help="print what was rebuilt as one JSON line")


def cmd_rebuild(args: argparse.Namespace) -> int:
    """Exit 0 when every skill was rebuilt, 1 when some could not be, 2 when nothing could be
    (no recordings, no demonstration in them, or a skill exists and --overwrite is off)."""
    from .rebuild import RebuildError, rebuild_library

    try:
        report = rebuild_library(
            args.recordings,
            args.library,
            overwrite=args.overwrite,
            progress=lambda m: print(m, file=sys.stderr, flush=True),
        )
    except RebuildError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for line in report.lines():
        print(line)
    if args.json:
        print(json.dumps(report.to_dict()))
    return 1 if report.failed else 0
