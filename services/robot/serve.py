"""``skillweave robot serve``: the robot service as a process, started from its config.

Why apart from :mod:`services.robot.service`: that module is the service (verbs, control loop);
this is the process around it (the bus, the backend the config names, SIGTERM, the ready
signal). It takes a :class:`shared.config.RobotConfig`, never the parsed flags, so a test, a
supervisor or a deployment script starts the robot with a config built in code.
"""

from __future__ import annotations

import signal
import sys
import threading

from shared.cli import wait_until_stopped
from shared.config import RobotConfig


def run_service(conf: RobotConfig) -> int:
    """Serve the arm ``conf.driver`` names until SIGTERM / Ctrl-C; 2 (one line on stderr) when
    that driver does not exist."""
    from services.robot.backend import load_backend
    from services.robot.service import RobotService
    from shared.bus import Bus

    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    # ready (liveliness token, health) only once the simulated world is loaded and the verbs answer
    with Bus.from_config("robot", conf, ready=False) as bus:
        try:
            backend = load_backend(conf.driver, timestep=conf.timestep, scene_seed=conf.scene_seed)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        service = RobotService(bus, backend, speed=conf.speed).start()
        bus.register_worker("robot-control", service._thread)
        bus.mark_ready()
        print(
            f"robot: {conf.driver} arm serving on sw/{bus.keys.robot_id}/robot/* "
            f"(speed {conf.speed or 'max'}, Ctrl-C stops)",
            flush=True,
        )
        try:
            wait_until_stopped(stop)
        finally:
            service.close()
    return 0
