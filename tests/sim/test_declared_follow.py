"""In simulation a declared fixture's declaration follows where the simulator put it: the
simulation updates the declarations (as a person who moves a fixture would) and perception
only reads them (``PerceptionService.update_declared``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from services.perception.declared import DeclaredObject
from services.perception.service import PerceptionService
from services.sim.camera import declarations_in_simulation

CONFIGURED = DeclaredObject(
    "ring_measurement_unit", "ring_measurement_unit", np.array([0.60, 0.30, 0.0, 0.0, 0.0, 0.0, 1.0])
)


class RecordingSystem:
    """Stands in for PerceptionSystem's declaration API only (no camera, no pipeline)."""

    def __init__(self) -> None:
        self.declared = [CONFIGURED]
        self.calls: list[list[DeclaredObject]] = []

    def set_declared(self, declared: list[DeclaredObject]) -> None:
        self.declared = list(declared)
        self.calls.append(list(declared))


def make_service() -> Any:
    service = PerceptionService.__new__(PerceptionService)
    service.system = RecordingSystem()  # type: ignore[assignment]
    service.declared_config = [CONFIGURED]
    return service


def follow(service: Any, sim_poses: dict[str, Any]) -> None:
    service.update_declared(declarations_in_simulation(service.declared_config, sim_poses))


def test_moved_fixture_is_declared_where_the_simulator_put_it() -> None:
    service = make_service()
    moved = np.array([0.52, -0.18, 0.0, 0.0, 0.0, 0.2588, 0.9659])
    follow(service, {"ring_measurement_unit": moved, "cracker_box": np.zeros(7)})
    (unit,) = service.system.declared
    np.testing.assert_allclose(unit.pose, moved)
    # the same pose again changes nothing (the segmenter's exclusions are not rebuilt)
    follow(service, {"ring_measurement_unit": moved})
    assert len(service.system.calls) == 1


def test_parked_fixture_is_not_declared_and_unreported_one_keeps_its_configuration() -> None:
    service = make_service()
    follow(service, {"ring_measurement_unit": np.array([1.6, 1.6, -0.75, 0, 0, 0, 1.0])})
    assert service.system.declared == []
    follow(service, {"cracker_box": np.zeros(7)})  # the simulator says nothing of the unit
    (unit,) = service.system.declared
    np.testing.assert_allclose(unit.pose, CONFIGURED.pose)
