"""What drives the robot service's arm, chosen by configuration: the seam to the simulator.

:class:`~services.robot.service.RobotService` moves messages and runs the control loop; it does
not know whether the arm is MuJoCo or an iiwa. A backend hands it the
:class:`~services.robot.driver.RobotDriver` and anything that exists only where the backend
does (the simulator's verbs ``robot/sim_scene`` and ``robot/sim_layout``, its ground truth, the
simulated teacher, the hand that ``robot/guide`` pushes the arm with). A backend named ``NAME``
is the module ``services.NAME.robot_backend`` with a
``make_backend(**options)`` function (``--driver sim``, the default, is the simulation), or any
``"module:function"``; the robot's own package never imports one, so it stays simulator-free.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np

from services.robot.driver import RobotDriver

if TYPE_CHECKING:
    from services.robot.service import RobotService
    from shared.messages import TeachRequest

DEFAULT_BACKEND = "sim"


class RobotBackend(Protocol):
    """The arm behind the robot service (see the module docstring)."""

    driver: RobotDriver
    #: ``"module:function"`` building a driver from a timestep in the preparer process
    kinematics_factory: str
    #: the objects the backend can report (``()`` for a real arm: it knows none)
    object_names: tuple[str, ...]

    def attach(self, service: RobotService) -> None:
        """Register the backend's own verbs on ``service.bus`` (called once, before start)."""

    def on_cycle(self) -> None:
        """Every control cycle, in the control thread (e.g. due ground-truth reports)."""

    def state_published(self) -> None:
        """After each state message, in the control thread (e.g. the object snapshot)."""

    def execution_ended(self, execution_id: str, ok: bool) -> None:
        """An execution finished or aborted (the simulation judges the outcome later)."""

    def object_poses(self) -> dict[str, np.ndarray] | None:
        """True object poses now, or None where nobody knows them (a real arm)."""

    def teach_refusal(self, req: TeachRequest) -> str | None:
        """Why ``robot/teach run`` cannot run here (None: it can)."""

    def run_teach_job(self, req: TeachRequest) -> None:
        """Run the demonstrations of ``req`` in the control thread."""

    def guide_refusal(self) -> str | None:
        """Why ``robot/guide`` cannot push the arm here (None: it can); a real arm is pushed by
        the person's own hand, so its backend refuses."""

    def apply_guide_wrench(self, force: np.ndarray, torque: np.ndarray) -> None:
        """The guiding hand's push on the end-effector for the next control cycle: ``force`` (N)
        at the end-effector, ``torque`` (Nm), base frame; zeros let go (control thread)."""

    def close(self) -> None:
        """Release what the backend holds."""


def load_backend(name: str = DEFAULT_BACKEND, **options: Any) -> RobotBackend:
    """The backend configured by ``name``: ``services.<name>.robot_backend.make_backend`` or a
    ``"module:function"``; a clear :class:`ValueError` for one that does not exist."""
    module, sep, attr = name.partition(":")
    if not sep:
        if not name.isidentifier():
            raise ValueError(
                f"unknown robot driver {name!r} (a backend name such as 'sim', or module:function)"
            )
        module, attr = f"services.{name}.robot_backend", "make_backend"
    try:
        factory = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise ValueError(f"unknown robot driver {name!r}: {exc}") from None
    backend: RobotBackend = factory(**options)
    return backend
