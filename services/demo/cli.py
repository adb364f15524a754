"""Commands ``skillweave demo``, ``skillweave eval`` and ``skillweave retrain``.

Imports stay cheap here: MuJoCo, the perception pipeline and the skill engine load inside the
handlers.
"""

from __future__ import annotations

import argparse
import sys


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    demo = subparsers.add_parser(
        "demo",
        help="the main job: start the stack, teach three skills, then talk to the robot on new scenes",
        description="Starts the services as processes over Zenoh, teaches grasp-and-place x4, "
        "grasp-and-pour x4 and insert-ring x6 by simulated kinesthetic demonstration, trains them, "
        "generates their schemas and holds a conversation on new randomised scenes; prints a table "
        "prompt -> tool call -> executed -> success judged by physics.",
    )
    demo.add_argument("--quick", action="store_true", help="a short variant (fewer demonstrations and turns)")
    demo.add_argument("--seed", type=int, default=0, help="seed of every randomised scene")
    demo.add_argument(
        "--workdir",
        default=None,
        help="folder for skills/, recordings/, logs and the .rrd (default: ./demo-run)",
    )
    demo.add_argument(
        "--json", action="store_true", help="print the result table as one JSON line at the end"
    )
    demo.set_defaults(func=cmd_demo)

    ev = subparsers.add_parser(
        "eval",
        help="teach a skill and measure its success rate on novel randomised scenes (in one process)",
    )
    ev.add_argument(
        "--skill", required=True, help="grasp_and_place | grasp_and_pour | insert_ring (or their skill names)"
    )
    ev.add_argument("--episodes", type=int, default=20, help="novel scenes to run (default 20)")
    ev.add_argument("--seed", type=int, default=0)
    ev.add_argument(
        "--demos", type=int, default=None, help="demonstrations to teach (default: 4, 4, 6 as in the thesis)"
    )
    ev.add_argument(
        "--no-perception",
        action="store_true",
        help="use the simulator's true poses instead of the RGB-D pipeline (diagnostics)",
    )
    ev.add_argument("--library", default=None, help="keep the trained skill in this folder")
    ev.add_argument("--json", action="store_true", help="print the report as one JSON line")
    ev.set_defaults(func=cmd_eval)

    from services.skills.cli import REBUILD_DESCRIPTION, add_rebuild_arguments, cmd_rebuild

    rt = subparsers.add_parser(
        "retrain",
        help="rebuild the skill library from MCAP recordings alone (demonstrations, combinations, schemas)",
        description=REBUILD_DESCRIPTION,
    )
    add_rebuild_arguments(rt)
    rt.set_defaults(func=cmd_rebuild)


def _progress(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def cmd_eval(args: argparse.Namespace) -> int:
    from pathlib import Path

    from services.demo.evaluate import evaluate, format_report, report_json
    from services.demo.inproc import EvalError

    try:
        rep = evaluate(
            args.skill,
            args.episodes,
            seed=args.seed,
            demos=args.demos,
            perception=not args.no_perception,
            library=Path(args.library) if args.library else None,
            progress=_progress,
        )
    except EvalError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_report(rep))
    if args.json:
        print(report_json(rep))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from services.demo.main_job import DemoError, run_demo

    try:
        return run_demo(args)
    except DemoError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
