"""Moved to :mod:`services.robot.timing` (the robot service retimes predicted trajectories
itself); kept as a re-export for the in-process evaluation (``services.demo.inproc``)."""

from services.robot.timing import (
    RETIME_ACCELERATION,
    RETIME_ANGULAR,
    RETIME_SPEED,
    come_to_rest,
    prepare_execution,
    resample,
    retime,
)

__all__ = [
    "RETIME_ACCELERATION",
    "RETIME_ANGULAR",
    "RETIME_SPEED",
    "come_to_rest",
    "prepare_execution",
    "resample",
    "retime",
]
