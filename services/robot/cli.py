"""``skillweave robot ...`` and ``skillweave estop``: the arm's service and its verbs.

Module-level imports stay cheap (argparse only); the simulator and the bus load inside handlers.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any


def register(sub: Any) -> None:
    robot = sub.add_parser(
        "robot", help="the simulated arm: run its service, teach, guide, home, mode, gripper, stop"
    )
    _service_args(robot)
    robot.set_defaults(func=cmd_serve)
    rs = robot.add_subparsers(dest="robot_command", metavar="ACTION")

    serve = rs.add_parser("serve", help="run the robot service (the default action)")
    _service_args(serve)
    serve.set_defaults(func=cmd_serve)

    teach = rs.add_parser(
        "teach", help="record N demonstrations of a task with the simulated teacher, one MCAP episode each"
    )
    teach.add_argument("task", help="a task of the task folder (tasks/: grasp_and_place, ...)")
    teach.add_argument(
        "--tasks",
        metavar="DIR",
        default=None,
        help="the task folder of an in-process robot (default: $SKILLWEAVE_TASKS, else tasks/)",
    )
    teach.add_argument("--demos", type=int, default=3, help="number of demonstrations (1..20, default 3)")
    teach.add_argument("--seed", type=int, default=0, help="seed of the scenes and the teacher's variation")
    teach.add_argument(
        "--dir", default="recordings", help="where an in-process recorder writes (default recordings/)"
    )
    teach.add_argument(
        "--speed",
        type=float,
        default=0.0,
        help="simulation speed of an in-process robot (0 = as fast as possible)",
    )
    teach.add_argument("--timeout", type=float, default=600.0, help="seconds to wait for all demonstrations")
    teach.set_defaults(func=cmd_teach)

    demo = rs.add_parser(
        "demo", help="hand-guided demonstration controls: start TASK, pause, resume, stop, cancel"
    )
    demo.add_argument("action", choices=("start", "pause", "resume", "stop", "cancel"))
    demo.add_argument("task", nargs="?", help="task name (for start)")
    demo.set_defaults(func=cmd_demo)

    guide = rs.add_parser(
        "guide",
        help="guide the floating arm with the keyboard (a terminal), the mouse in MuJoCo's viewer "
        "(--viewer), or along a scripted path (--path), recording demonstrations",
        description="Keyboard: hold a key to push the arm in zero gravity (the legend is on screen). "
        "--viewer: drag the arm with the mouse in MuJoCo's viewer (Ctrl+double-click grabs, "
        "Ctrl+right-drag pulls; needs a display). "
        "--path PATH.yaml: follow a path in the task files' format (path: waypoints: ...), planned "
        "from the objects' poses, and record it as one demonstration.",
    )
    guide.add_argument(
        "--task", default=None, help="the demonstration's task (a --path task file names its own)"
    )
    guide.add_argument(
        "--path", default=None, metavar="PATH.yaml", help="a scripted path instead of the keyboard"
    )
    guide.add_argument(
        "--viewer",
        action="store_true",
        help="drag the arm with the mouse in MuJoCo's viewer instead of the keyboard (needs a display)",
    )
    guide.add_argument("--seed", type=int, default=0, help="seed of a --path's human-like variation")
    guide.add_argument(
        "--speed-scale",
        type=float,
        default=0.25,
        help="keyboard: the starting fraction of a person's top speeds 0.4 m/s, 1.2 rad/s (+/- change it)",
    )
    guide.add_argument(
        "--no-perception",
        action="store_true",
        help="--path: plan from the simulator's ground truth (robot/sim_scene), not perception's scene",
    )
    guide.add_argument("--rate", type=float, default=50.0, help="guide messages per second (20..200)")
    guide.set_defaults(func=cmd_guide)

    home = rs.add_parser(
        "home",
        help="move the arm to its home pose (through the safety checks), supervised by this "
        "process until it arrives (Ctrl-C: the robot holds)",
    )
    home.set_defaults(func=cmd_home)
    mode = rs.add_parser("mode", help="hold (also releases an e-stop) or zero_gravity")
    mode.add_argument("mode", choices=("hold", "zero_gravity"))
    mode.set_defaults(func=cmd_mode)
    grip = rs.add_parser("gripper", help="open or close the gripper")
    grip.add_argument("action", choices=("open", "close"))
    grip.set_defaults(func=cmd_gripper)
    stop = rs.add_parser("stop", help="stop the arm and hold")
    stop.set_defaults(func=cmd_stop)
    state = rs.add_parser("state", help="print the latest robot state as JSON")
    state.set_defaults(func=cmd_state)
    ex = rs.add_parser(
        "execute", help="execute a trajectory file (.npz or .json with t, pose (N,7), gripper)"
    )
    ex.add_argument("file")
    ex.add_argument(
        "--wait",
        action="store_true",
        help="wait for the result (always: this process is the commander the robot watches)",
    )
    ex.add_argument(
        "--retime", action="store_true", help="slow down where too fast instead of being rejected"
    )
    ex.set_defaults(func=cmd_execute)

    estop = sub.add_parser(
        "estop", help="emergency stop: brakes on, commands refused until 'robot mode hold'"
    )
    estop.add_argument("--reason", default="")
    estop.set_defaults(func=cmd_estop)


def _service_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--speed", type=float, default=1.0, help="simulated seconds per wall second (0 = max)")
    p.add_argument("--timestep", type=float, default=0.002, help="physics and control period (s)")
    p.add_argument("--scene-seed", type=int, default=0, help="seed of the initial random scene")
    p.add_argument(
        "--no-perception",
        action="store_true",
        help="accepted for old command lines: the robot never asks perception (teaching clients "
        "hand it the scene)",
    )
    p.add_argument(
        "--driver",
        default="sim",
        help="what drives the arm: a backend name (sim: the simulation, the default) or module:function",
    )


def cmd_serve(args: argparse.Namespace) -> int:
    from services.robot.serve import run_service
    from shared.cliconfig import config_from_args
    from shared.config import RobotConfig

    return run_service(config_from_args(RobotConfig, args))


def cmd_teach(args: argparse.Namespace) -> int:
    import threading
    import time

    from services.robot.service import RobotService
    from shared.bus import Bus
    from shared.cliconfig import bus_config
    from shared.messages import DemonstrationRecorded, EpisodeStopped

    if not 1 <= args.demos <= 20:
        print("error: --demos must be within 1..20", file=sys.stderr)
        return 2
    from shared.tasks import TaskError, registry, use_tasks_folder

    try:
        use_tasks_folder(args.tasks)
        registry().get(args.task)
    except TaskError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    from shared.cli import Progress

    owned: list[Any] = []
    with Progress(args.demos, f"teach {args.task}") as bar, Bus.from_config("cli", bus_config(args)) as bus:
        alive = bus.alive_services(timeout=1.0)
        try:
            if "recorder" not in alive:
                from services.recorder.service import RecorderService

                rbus = Bus.from_config("recorder", bus_config(args))
                owned.append(rbus)
                owned.append(RecorderService(rbus, args.dir))
                print(
                    f"teach: no recorder on the bus; recording into {args.dir}/ in this process", flush=True
                )
            if "robot" not in alive:
                robus = Bus.from_config("robot", bus_config(args))
                owned.append(robus)
                owned.append(RobotService(robus, speed=args.speed, scene_seed=None).start())
                print("teach: no robot service on the bus; simulating the arm in this process", flush=True)
                bus.wait_alive("robot", timeout=10.0)
            done: list[EpisodeStopped] = []
            recorded: dict[str, DemonstrationRecorded] = {}
            ended = threading.Condition()

            def on_demo(ev: DemonstrationRecorded) -> None:
                recorded[ev.episode_id] = ev

            def on_stop(ev: EpisodeStopped) -> None:
                if not ev.episode_id.startswith(f"demo_{args.task}_"):
                    return
                deadline = time.monotonic() + 2.0  # the demonstration travels on another key
                while (
                    ev.episode_id not in recorded
                    and ev.outcome == "completed"
                    and time.monotonic() < deadline
                ):
                    time.sleep(0.01)
                demo = recorded.get(ev.episode_id)
                n = len(demo.t) if demo is not None else 0
                dur = float(demo.t[-1]) if demo is not None and n else 0.0
                with ended:
                    done.append(ev)
                    ended.notify_all()
                bar.line(
                    f"  demo {len(done)}/{args.demos}: {ev.episode_id} {ev.outcome} — {n} samples, "
                    f"{dur:.1f} s — {ev.reason}"
                )
                bar.advance()

            bus.subscribe(bus.keys.event("DemonstrationRecorded"), DemonstrationRecorded, on_demo)
            bus.subscribe(bus.keys.event("EpisodeStopped"), EpisodeStopped, on_stop)
            time.sleep(0.3)  # let the subscriptions reach the robot before it starts
            t0 = time.monotonic()
            bus.wait_alive("robot", timeout=3.0)
            # one demonstration at a time: this process lays out the scene, captures it
            # (perception, else the layout's ground truth) and hands it to the robot
            for k in range(args.demos):
                if not _demonstrate(bus, args.task, args.seed, k):
                    return 1
                if k == 0:
                    print(
                        f"teach: {args.demos} demonstration(s) of {args.task} (seed {args.seed}) running",
                        flush=True,
                    )
                left = max(0.0, args.timeout - (time.monotonic() - t0))

                def finished(n: int = k) -> bool:
                    return len(done) > n

                with ended:
                    if not ended.wait_for(finished, left):
                        bar.close()
                        print(
                            f"error: only {len(done)} of {args.demos} demonstrations finished "
                            f"in {args.timeout:.0f} s",
                            file=sys.stderr,
                        )
                        return 1
            time.sleep(0.5)  # let the recorder receive the last messages
            ok = sum(ev.outcome == "completed" for ev in done)
            print(
                f"teach: {ok}/{len(done)} demonstrations succeeded in {time.monotonic() - t0:.1f} s",
                flush=True,
            )
            return 0 if ok == len(done) else 3
        finally:
            for thing in reversed(owned):
                thing.close()
            if any(type(o).__name__ == "RecorderService" for o in owned):
                for p in sorted(Path(args.dir).glob("*_demonstration_*.mcap"))[-args.demos :]:
                    print(f"  wrote {p}")


def _demonstrate(bus: Any, task: str, seed: int, index: int, patience: float = 3.0) -> bool:
    """Lay out, capture and have the robot demonstrate once (:mod:`services.robot.teach_client`);
    prints the error and returns False when the robot refuses or nobody answers."""
    import time

    from services.robot.teach_client import request_demonstration
    from shared.bus import BusError, NoResponder

    deadline = time.monotonic() + patience
    while True:
        try:
            request_demonstration(bus, task, seed, index)
            return True
        except NoResponder as exc:  # routes to the queryable may still be forming
            if time.monotonic() > deadline:
                print(
                    f"error: {exc} (is `skillweave robot` running, with the simulated arm?)", file=sys.stderr
                )
                return False
            time.sleep(0.1)
        except BusError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return False


def _verb(args: argparse.Namespace, key_attr: str, request: Any, reply_type: Any = None) -> Any:
    """Ask the robot service; a fresh session first waits (≤ 3 s) until it sees the robot."""
    with _connected(args) as bus:
        return _ask(bus, getattr(bus.keys, key_attr), request, reply_type)


def _connected(args: argparse.Namespace) -> Any:
    from shared.bus import Bus
    from shared.cliconfig import bus_config

    bus = Bus.from_config("cli", bus_config(args))
    bus.wait_alive("robot", timeout=3.0)
    return bus


def _ask(bus: Any, key: str, request: Any, reply_type: Any = None, patience: float = 3.0) -> Any:
    import time

    from shared.bus import BusError, NoResponder
    from shared.messages import Reply

    deadline = time.monotonic() + patience
    while True:
        try:
            return bus.get(key, request, reply_type or Reply)
        except NoResponder as exc:  # routes to the queryable may still be forming
            if time.monotonic() > deadline:
                print(f"error: {exc} (is `skillweave robot` running?)", file=sys.stderr)
                return None
            time.sleep(0.1)
        except BusError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return None


def cmd_demo(args: argparse.Namespace) -> int:
    from shared.messages import TeachRequest

    if args.action == "start" and not args.task:
        print(
            "error: demo start needs a task name, e.g. skillweave robot demo start grasp_and_place",
            file=sys.stderr,
        )
        return 2
    with _connected(args) as bus:
        req = TeachRequest(verb=args.action, task=args.task)
        if args.action == "start":
            # the scene at the start is this process's to capture (perception, else the robot
            # records its ground truth); the robot never asks perception
            from services.robot.teach_client import capture_scene

            scene, source = capture_scene(bus)
            if scene is not None:
                req = TeachRequest(verb="start", task=args.task, scene=scene, scene_source=source)  # type: ignore[arg-type]
        if _ask(bus, bus.keys.robot_teach, req) is None:
            return 1
    print(f"demonstration {args.action}" + (f" ({args.task})" if args.task else ""))
    return 0


#: the module of ``robot guide --path``'s scripted hand (``load_path``, ``run_path``, ``PathFileError``)
SCRIPTED_HAND = "services.sim.guide_path"
#: the module of ``robot guide --viewer``'s mouse (``display_refusal``, ``run_viewer``): it draws the
#: simulator's arm, so it plugs in by name as the scripted hand does
VIEWER_HAND = "services.sim.guide_viewer"


def cmd_guide(args: argparse.Namespace) -> int:
    """The keyboard (:mod:`services.robot.guide_keys`), the viewer's mouse
    (:mod:`services.sim.guide_viewer`: it draws the simulator's arm) or a scripted path
    (:mod:`services.sim.guide_path`: it plans with the simulator's task paths) on ``robot/guide``."""
    from services.robot.guide_client import GuideClient, GuideError
    from shared.cli import CommandError
    from shared.cliconfig import config_from_args
    from shared.command_configs import GuideConfig

    conf = config_from_args(GuideConfig, args)
    if not 20.0 <= conf.rate <= 200.0:
        raise CommandError(
            "--rate must be within 20..200 guide messages per second (the lease is 0.1 s)", code=2
        )
    if not 0.0 < conf.speed_scale <= 1.0:
        raise CommandError("--speed-scale must be within (0, 1]", code=2)
    if conf.viewer and conf.path is not None:
        raise CommandError("--viewer and --path are two devices: give one", code=2)
    if conf.viewer:
        import importlib

        viewer = importlib.import_module(VIEWER_HAND)
        why = viewer.display_refusal()  # before connecting: a headless box is told at once
        if why is not None:
            raise CommandError(why, code=2)
        with _connected(args) as bus:
            client = GuideClient(bus)
            try:
                code: int = viewer.ViewerGuide(client, conf.task, conf.rate).run()
                return code
            finally:
                client.close()
    if conf.path is not None:
        import importlib

        # the scripted hand plans with the simulator's task paths, so it plugs in by name as the
        # simulator's backend does (services/robot/backend.py load_backend): the robot package
        # itself stays simulator-free
        scripted = importlib.import_module(SCRIPTED_HAND)
        PathFileError, load_path, run_path = scripted.PathFileError, scripted.load_path, scripted.run_path
        try:
            path = load_path(conf.path, conf.task)  # a bad file is refused before connecting
        except PathFileError as exc:
            raise CommandError(str(exc), code=2) from None
        with _connected(args) as bus:
            try:
                return run_path(bus, path, conf.seed, use_perception=not conf.no_perception, rate=conf.rate)
            except GuideError as exc:
                raise CommandError(str(exc)) from None
    import os

    from services.robot.guide_keys import run_keyboard

    if not os.isatty(sys.stdin.fileno()):
        raise CommandError("keyboard guiding needs a terminal; for scripts use --path PATH.yaml", code=2)
    with _connected(args) as bus:
        client = GuideClient(bus)
        try:
            return run_keyboard(client, conf.task, conf.rate, conf.speed_scale)
        finally:
            client.close()


def cmd_home(args: argparse.Namespace) -> int:
    """Home as an execution this process commands: the robot watches it, and holds if it goes.
    (The ``robot/home`` verb moves without a commander only when already near home.)"""
    import numpy as np

    from services.robot.workcell import home_pose
    from shared.messages import Trajectory

    home = home_pose()
    tr = Trajectory(t=np.array([0.0, 0.5]), pose=np.stack([home, home]), gripper=np.ones(2))
    return _run_execution(args, tr, retime=False, label="homing")


def cmd_mode(args: argparse.Namespace) -> int:
    from shared.messages import ModeRequest

    return 0 if _verb(args, "robot_mode", ModeRequest(mode=args.mode)) is not None else 1


def cmd_gripper(args: argparse.Namespace) -> int:
    from shared.messages import GripperRequest

    return 0 if _verb(args, "robot_gripper", GripperRequest(action=args.action)) is not None else 1


def cmd_stop(args: argparse.Namespace) -> int:
    from shared.messages import StopRequest

    return 0 if _verb(args, "robot_stop", StopRequest(source="cli")) is not None else 1


def cmd_estop(args: argparse.Namespace) -> int:
    from shared.messages import StopRequest

    reply = _verb(args, "robot_estop", StopRequest(source="cli", reason=args.reason))
    if reply is None:
        return 1
    print("e-stop engaged; release with: skillweave robot mode hold")
    return 0


def cmd_state(args: argparse.Namespace) -> int:
    import threading

    from shared.bus import Bus
    from shared.cliconfig import bus_config
    from shared.messages import RobotState

    got: list[RobotState] = []
    ev = threading.Event()
    with Bus.from_config("cli", bus_config(args)) as bus:

        def on_state(s: RobotState) -> None:
            got.append(s)
            ev.set()

        bus.subscribe(bus.keys.robot_state, RobotState, on_state, queue_size=10)
        if not ev.wait(3.0):
            print("error: no robot state within 3 s (is `skillweave robot` running?)", file=sys.stderr)
            return 1
    print(json.dumps(got[0].model_dump(mode="json")))
    return 0


def load_trajectory_file(path: str) -> dict[str, Any]:
    """``t``, ``pose`` (N, 7) and ``gripper`` from a .npz or .json file; clear errors otherwise."""
    import numpy as np

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"no such file: {path}")
    if p.suffix == ".npz":
        with np.load(p, allow_pickle=False) as z:
            data = {k: z[k] for k in z.files}
    elif p.suffix == ".json":
        data = json.loads(p.read_text())
    else:
        raise ValueError("trajectory files are .npz or .json")
    missing = [k for k in ("t", "pose") if k not in data]
    if missing:
        raise ValueError(f"trajectory file lacks {missing}")
    t = np.asarray(data["t"], dtype=float)
    return {
        "t": t,
        "pose": np.asarray(data["pose"], dtype=float),
        "gripper": np.asarray(data.get("gripper", np.ones(len(t))), dtype=float),
    }


def cmd_execute(args: argparse.Namespace) -> int:
    from shared.messages import Trajectory

    try:
        tr = Trajectory(**load_trajectory_file(args.file))
    except (ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return _run_execution(args, tr, retime=args.retime, label="executing")


def _run_execution(args: argparse.Namespace, tr: Any, retime: bool, label: str) -> int:
    """Send ``tr`` with this process as its commander and wait for the result: the robot aborts
    an execution whose commander leaves the bus, so the process stays until it ends."""
    import threading

    from shared.messages import ExecuteReply, ExecuteRequest, ExecutionAborted, ExecutionFinished

    done = threading.Event()
    result: list[str] = []
    with _connected(args) as bus:
        req = ExecuteRequest(trajectory=tr, commander=bus.service, retime=retime)

        def fin(ev: ExecutionFinished) -> None:
            if ev.execution_id == req.execution_id:
                result.append(f"finished: RMS {ev.rms_error_mm:.2f} mm, max {ev.max_error_mm:.2f} mm")
                done.set()

        def abort(ev: ExecutionAborted) -> None:
            if ev.execution_id == req.execution_id:
                result.append(f"aborted: {ev.reason}")
                done.set()

        bus.subscribe(bus.keys.event("ExecutionFinished"), ExecutionFinished, fin)
        bus.subscribe(bus.keys.event("ExecutionAborted"), ExecutionAborted, abort)
        reply = _ask(bus, bus.keys.robot_execute, req, ExecuteReply)
        if reply is None:
            return 1
        print(f"{label} (execution {reply.execution_id})", flush=True)
        # the approach to the first pose (0.1 m/s) and retiming can make it longer than sent
        done.wait(float(tr.t[-1] - tr.t[0]) * 3.0 + 60.0)
        if result and result[0].startswith("finished"):
            print(result[0])
            return 0
        print(f"error: {result[0] if result else 'no result from the robot'}", file=sys.stderr)
        return 1
