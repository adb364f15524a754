"""Simulation-only verbs and facts of the robot node that the demo and the evaluation rely on.

- ``robot/sim_layout`` (:class:`~shared.messages.SimLayoutRequest` → :class:`SimSceneReply`):
  lay out a new random scene (:func:`services.demo.scenes.lay_out`) in the control thread, arm
  at home, and answer with the true poses;
- :class:`~shared.messages.GroundTruthScene` events after each layout and after each execution
  (the simulator's true object poses, for judging outcomes from the recordings);
- a fresh object snapshot and joint state before a demonstration's scene is captured;
- predicted trajectories slowed to the robot's limits and brought to rest before the checks
  (:mod:`services.demo.timing`).

:func:`install` adds them to a :class:`services.robot.service.RobotService`.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import numpy as np

log = logging.getLogger("skillweave.robot")

#: s of simulated time the objects get to come to rest after an execution before they are judged
SETTLE_BEFORE_TRUTH = 0.8


def truth_event(service: Any, reason: str, execution_id: str | None = None) -> Any:
    from services.robot.service import scene_from_poses
    from shared.messages import GroundTruthScene

    poses = service.world.object_poses()
    return GroundTruthScene(
        reason=reason,
        execution_id=execution_id,
        t_sim=float(service.driver.time),
        objects=scene_from_poses(poses, "ground_truth").objects,
    )


def install(service: Any) -> None:
    """Add the sim-only verb, the ground-truth events, the capture refresh and the timing to ``service``."""
    from services.demo.scenes import LayoutError, lay_out
    from services.robot.service import scene_from_poses
    from shared.messages import Reply, SimLayoutRequest, SimSceneReply

    def h_layout(req: SimLayoutRequest) -> Reply:
        if service.teach_running or service.robot.recorder is not None:
            return Reply(ok=False, error="a demonstration is running; lay out the scene after it")
        if service.robot.mode in ("executing", "streaming"):
            return Reply(ok=False, error="the arm is moving; stop it first")

        def do() -> dict[str, np.ndarray]:
            poses = lay_out(service.world, service.robot, req.layout, np.random.default_rng(req.seed))
            service.robot.impedance.posture = service.world.q().copy()
            with service._lock:
                service._snapshot = service.world.object_poses()
            service.bus.emit(truth_event(service, "layout"))
            return poses

        try:
            poses = service._call(do, timeout=20.0)
        except (LayoutError, RuntimeError) as exc:
            return Reply(ok=False, error=str(exc))
        return SimSceneReply(objects=scene_from_poses(poses, "ground_truth").objects)

    service.bus.queryable(service.bus.keys.robot_sim_layout, SimLayoutRequest, h_layout)

    # predicted trajectories are slowed to the limits and brought to rest (services.demo.timing)
    # before the safety checks, instead of being refused for the demonstrations' pace
    from services.demo.timing import prepare_execution

    original_execute = service.robot.execute

    def execute(
        t: Any,
        poses: Any,
        gripper: Any = None,
        commander: str | None = None,
        execution_id: str | None = None,
        **kwargs: Any,
    ) -> str:
        t_a, p_a = np.asarray(t, float), np.asarray(poses, float)
        g_a = np.ones(len(t_a)) if gripper is None else np.asarray(gripper, float)
        if (
            t_a.ndim == 1
            and len(t_a) >= 3
            and p_a.shape == (len(t_a), 7)
            and np.all(np.isfinite(p_a))
            and np.all(np.diff(t_a) > 0)
        ):
            before = float(t_a[-1] - t_a[0])
            t_a, p_a, g_a = prepare_execution(t_a, p_a, g_a)
            log.info("execution timed for the limits: %.1f s -> %.1f s", before, float(t_a[-1]))
        return str(original_execute(t_a, p_a, g_a, commander=commander, execution_id=execution_id, **kwargs))

    service.robot.execute = execute

    # ground truth after each execution, once the objects had time to come to rest
    original_publish = service._publish_event

    def publish_event(ev: Any) -> None:
        original_publish(ev)
        if ev.kind == "execution_finished":
            ex_id = ev.data["execution_id"]
            reason = "execution finished" if ev.data["ok"] else "execution aborted"
            t_due = service.driver.time + SETTLE_BEFORE_TRUTH
            service._truth_due.append((t_due, reason, ex_id))

    service._truth_due = []
    service._publish_event = publish_event
    original_cycle = service._on_cycle

    def on_cycle(robot: Any) -> None:
        original_cycle(robot)
        due = service._truth_due
        while due and service.driver.time >= due[0][0]:
            _, reason, ex_id = due.pop(0)
            try:
                service.bus.emit(truth_event(service, reason, ex_id))
            except Exception:  # noqa: BLE001 - never stop the arm for a report
                log.exception("could not publish the ground truth")

    service._on_cycle = on_cycle
    service.robot.on_cycle = on_cycle

    # a demonstration's scene is captured right after the teacher laid it out, before the control
    # loop stepped again: refresh what perception syncs its copy of the world from (the object
    # snapshot answered on robot/sim_scene and the published joint state) before asking it
    original_capture = service.capture_scene

    def capture_scene() -> Any:
        service.robot.state = service.driver.state()
        with service._lock:
            service._snapshot = service.world.object_poses()
        service._publish_state()
        time.sleep(0.05)  # the state reaches perception's subscriber
        return original_capture()

    service.capture_scene = capture_scene


def main(argv: list[str] | None = None) -> int:
    """Run the robot node with the sim-only verbs (``python -m services.demo.simverbs``)."""
    import argparse
    import signal

    from services.robot.service import RobotService
    from shared.bus import Bus

    p = argparse.ArgumentParser(prog="skillweave-demo-robot")
    p.add_argument("--robot-id", default="arm0")
    p.add_argument("--speed", type=float, default=0.0)
    p.add_argument("--scene-seed", type=int, default=0)
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname).1s %(name)s: %(message)s")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    with Bus("robot", args.robot_id) as bus:
        service = RobotService(bus, speed=args.speed, scene_seed=args.scene_seed)
        install(service)
        service.start()
        print(f"robot: simulated iiwa with sim-only verbs on sw/{args.robot_id}/robot/*", flush=True)
        try:
            while not stop.wait(0.5):
                time.sleep(0)
        except KeyboardInterrupt:
            pass
        finally:
            service.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
