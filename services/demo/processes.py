"""The processes of one demo: which ``skillweave`` commands start its services, and the
supervisor that runs them (the same :class:`~services.stack.supervisor.Supervisor` as
``skillweave up``, configured for a private, throw-away stack)."""

from __future__ import annotations

from pathlib import Path

from services.stack.supervisor import Supervisor

#: The services of one demo, in start order (then the viewer bridge).
SERVICES = ("recorder", "robot", "perception", "skills", "agent")


def service_command(name: str, workdir: Path, speed: float) -> list[str]:
    """``skillweave`` arguments that start service ``name`` of a demo in ``workdir`` (as
    ``skillweave up`` and compose start it; the robot node serves the sim-only layout verb and
    ground-truth events itself: its driver is the simulation)."""
    table: dict[str, list[str]] = {
        "recorder": ["recorder", "--dir", str(workdir / "recordings")],
        "robot": ["robot", "serve", "--speed", str(speed)],
        "perception": ["perception"],
        "skills": ["skills", "serve", "--library", str(workdir / "skills")],
        "agent": ["agent", "--library", str(workdir / "skills")],
        "viewer": ["view", "--save", str(workdir / "demo.rrd")],
    }
    return table[name]


def demo_supervisor(workdir: Path, robot_id: str, port: int, calibration: Path) -> Supervisor:
    """The supervisor of one demo's processes: a private bus port and robot id (so a demo never
    talks to another stack on the same machine), a log file per service under ``workdir/logs``,
    no restarts (a service that dies ends the demo), and the calibration the perception process
    reads (the user's data folder, not a ``calibration/`` in the current folder)."""
    from services.stack.supervisor import RestartPolicy
    from shared.config import ENV_BUS_PORT, ENV_CALIBRATION, ENV_RECORDINGS, ENV_ROBOT_ID, ENV_SKILLS

    env: dict[str, str | None] = {
        ENV_BUS_PORT: str(port),
        ENV_ROBOT_ID: robot_id,
        ENV_SKILLS: str(workdir / "skills"),
        ENV_RECORDINGS: str(workdir / "recordings"),
        ENV_CALIBRATION: str(calibration),
        "ZENOH_CONFIG": None,
    }
    (workdir / "logs").mkdir(parents=True, exist_ok=True)
    return Supervisor(
        global_args=["--robot-id", robot_id],
        out=open(workdir / "logs" / "supervisor.log", "a", encoding="utf-8"),  # noqa: SIM115 - closed in close()
        policy=RestartPolicy(mode="no"),
        env=env,
        cwd=str(Path.cwd()),
        log_dir=workdir / "logs",
    )
