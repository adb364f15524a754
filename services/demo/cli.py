"""Commands ``skillweave demo``, ``skillweave eval`` and ``skillweave retrain``.

Imports stay cheap here: MuJoCo, the perception pipeline and the skill engine load inside the
handlers.

``demo`` and ``eval`` draw a progress bar on stderr when it is a terminal
(:class:`shared.cli.Progress`); their lines stay what they were (the demo's on stdout, eval's
on stderr), so logs and tests read the same. The bar counts the steps those lines report.
Both read the camera calibration from :func:`shared.config.calibration_file` (the user's data
folder unless ``--calibration``/``$SKILLWEAVE_CALIBRATION``), never from a ``calibration/``
of the current folder.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from shared.cli import Progress

#: lines of a run that complete one step of its bar (the words of services/demo/inproc.py,
#: evaluate.py and main_job.py): a demonstration that succeeded, an episode, a service up, a turn
EVAL_STEP = re.compile(r"^\s+(demonstration \d+/\d+ of \S+: ok\b|episode \d+/\d+: )")
DEMO_STEP = re.compile(r"^(\[[\d:]+\] )?(\s+\S+ is up \(|\s+demonstration \d+ of \S+: ok\b|turn \d+/\d+: )")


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
    _tasks_arg(demo)
    demo.set_defaults(func=cmd_demo)
    _register_teach(subparsers)

    ev = subparsers.add_parser(
        "eval",
        help="teach a skill and measure its success rate on novel randomised scenes (in one process)",
    )
    ev.add_argument(
        "--skill",
        required=True,
        help="a task of the task folder (tasks/*.yaml), its skill name, or grasp_and_insert (combined)",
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
    ev.add_argument(
        "--calibration",
        metavar="FILE",
        default=None,
        help="camera calibration to use, made there on first use (default: $SKILLWEAVE_CALIBRATION, "
        "else calibration/scene_camera.yaml in the data folder $SKILLWEAVE_DATA or "
        "~/.local/share/skillweave)",
    )
    ev.add_argument("--json", action="store_true", help="print the report as one JSON line")
    _tasks_arg(ev)
    ev.set_defaults(func=cmd_eval)

    from services.skills.rebuild_cli import REBUILD_DESCRIPTION, add_rebuild_arguments, cmd_rebuild

    rt = subparsers.add_parser(
        "retrain",
        help="rebuild the skill library from MCAP recordings alone (demonstrations, combinations, schemas)",
        description=REBUILD_DESCRIPTION,
    )
    add_rebuild_arguments(rt)
    rt.set_defaults(func=cmd_rebuild)


def _register_teach(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    teach = subparsers.add_parser(
        "teach",
        help="teach a new task without code: demonstrate it, and it is written, trained and commandable",
        description="Each demonstration starts from the scene as captured then (perception, or the "
        "simulator's ground truth), the arm is guided through robot/guide (the keyboard, or a scripted "
        "--path in the task files' waypoint format), then the task file is written to the task folder, "
        "the skill trained and its schema generated from --describe: `skillweave say` can use it at "
        "once (services/demo/teach.py; README, Teach your own skill).",
    )
    teach.add_argument("name", help="the new task's name (lower case and _), e.g. put_in_bowl")
    teach.add_argument(
        "--describe", default=None, help='what the task is, e.g. "put the meat can into the bowl"'
    )
    teach.add_argument(
        "--objects",
        default=None,
        metavar="A,B",
        help="the frame objects (catalogue names), in order; default: every object seen at the first start",
    )
    teach.add_argument("--demos", type=int, default=5, help="how many demonstrations (--path)")
    _tasks_arg(teach)
    teach.add_argument(
        "--path", default=None, metavar="PATH.yaml", help="a scripted hand along this path, not the keyboard"
    )
    teach.add_argument("--seed", type=int, default=0, help="seed of the path's variation and of --scatter")
    teach.add_argument(
        "--no-perception", action="store_true", help="the scene from the simulator's ground truth"
    )
    teach.add_argument(
        "--scatter",
        default=None,
        metavar="A,B",
        help="simulation: lay these objects out anew before each demonstration",
    )
    teach.add_argument(
        "--judge", default=None, choices=["inside", "on"], help="how success is judged (moved object, target)"
    )
    teach.add_argument("--overwrite", action="store_true", help="replace a task of that name")
    teach.add_argument("--rate", type=float, default=50.0, help="guide messages per second")
    teach.add_argument(
        "--speed-scale", type=float, default=0.25, help="keyboard: starting fraction of a person's top speeds"
    )
    teach.add_argument("--timeout", type=float, default=300.0, help="s to wait for the training")
    teach.set_defaults(func=cmd_teach)


def cmd_teach(args: argparse.Namespace) -> int:
    from services.demo.teach import TeachTaskError, teach_task
    from shared.bus import Bus
    from shared.cli import CommandError
    from shared.cliconfig import bus_config, config_from_args
    from shared.command_configs import TeachTaskConfig

    conf = config_from_args(TeachTaskConfig, args)
    if not 1 <= conf.demos <= 50:
        raise CommandError("--demos must be within 1..50", code=2)
    try:
        with Bus.from_config("cli", bus_config(args)) as bus:
            teach_task(bus, conf)
    except TeachTaskError as exc:
        raise CommandError(str(exc)) from None
    return 0


def _tasks_arg(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--tasks",
        metavar="DIR",
        default=None,
        help="the task folder, one YAML file per task (default: $SKILLWEAVE_TASKS, else tasks/ in the "
        "repository; docs/tasks.md)",
    )


def use_tasks(args: argparse.Namespace) -> str | None:
    """Apply ``--tasks`` to this process and its children; an error message if the folder is bad."""
    from shared.tasks import TaskError, use_tasks_folder

    try:
        use_tasks_folder(getattr(args, "tasks", None))
    except TaskError as exc:
        return str(exc)
    return None


def stepper(bar: Progress, pattern: re.Pattern[str]) -> Callable[[str], None]:
    """A progress callback: print the line as always, and advance ``bar`` when the line
    reports a finished step (``pattern``)."""

    def on_line(msg: str) -> None:
        bar.line(msg)
        if pattern.search(msg):
            bar.advance()

    return on_line


def eval_steps(task: str, demos: int | None, episodes: int) -> int:
    """Steps of an eval's bar: the demonstrations to teach, then the episodes."""

    from shared.tasks import get_task

    if task == "grasp_and_insert":
        from services.demo.inproc import combined_tasks

        return sum(get_task(t).demonstrations for t in combined_tasks()) + episodes
    return (demos if demos is not None else get_task(task).demonstrations) + episodes


def demo_steps(quick: bool) -> int:
    """Steps of the demo's bar: the services coming up, the demonstrations, the turns."""
    from services.demo import main_job
    from shared.tasks import get_task

    turns = main_job.QUICK_TURNS if quick else main_job.FULL_TURNS
    tasks = main_job.tasks_to_teach(turns)
    services = len(main_job.SERVICES) + 1  # and the viewer
    return services + sum(get_task(t).demonstrations for t in tasks) + len(turns)


def cmd_eval(args: argparse.Namespace) -> int:
    from services.demo.evaluate import evaluate, format_report, report_json, resolve_skill
    from services.demo.inproc import EvalError
    from shared.cli import Progress
    from shared.cliconfig import config_from_args
    from shared.config import EvalConfig
    from shared.tasks import TaskError

    bad = use_tasks(args)
    if bad:
        print(f"error: {bad}", file=sys.stderr)
        return 2
    conf = config_from_args(EvalConfig, args)
    try:
        task = resolve_skill(conf.skill)
        total = eval_steps(task, conf.demos, max(conf.episodes, 0))
    except (EvalError, TaskError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    calibration = conf.calibration
    with Progress(total, f"eval {task}", to="stderr") as bar:
        if not conf.no_perception:
            state = "" if calibration.is_file() else " (not there yet: calibrating once, ~30 s)"
            bar.line(f"camera calibration: {calibration}{state}")
        try:
            rep = evaluate(
                conf.skill,
                conf.episodes,
                seed=conf.seed,
                demos=conf.demos,
                perception=not conf.no_perception,
                library=conf.library,
                progress=stepper(bar, EVAL_STEP),
                calibration=calibration,
            )
        except (EvalError, TaskError) as exc:
            bar.close()
            print(f"error: {exc}", file=sys.stderr)
            return 2
    print(format_report(rep))
    if conf.json:
        print(report_json(rep))
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    from services.demo.main_job import DemoError, run_demo
    from shared.cli import Progress
    from shared.cliconfig import config_from_args
    from shared.config import DemoConfig

    bad = use_tasks(args)
    if bad:
        print(f"error: {bad}", file=sys.stderr)
        return 2
    # the perception process the demo starts reads its calibration from conf.calibration: the
    # user's data folder (shared.config.calibration_file), not a calibration/ in the current folder
    conf = config_from_args(DemoConfig, args)
    with Progress(demo_steps(conf.quick), "demo") as bar:
        try:
            return run_demo(conf, emit=stepper(bar, DEMO_STEP))
        except DemoError as exc:
            bar.close()
            print(f"error: {exc}", file=sys.stderr)
            return 1
