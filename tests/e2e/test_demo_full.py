"""``skillweave demo`` (the full main job) end to end, judged from the recordings and the physics.

The combination turn is the point: grasp-and-place and insert-ring were taught separately, the
agent combines the grasp frame of one with the other (no new demonstration), and the combined
skill picks the bearing ring off its holder and seats it in the measurement unit. Every outcome
here is computed from the simulator's true poses the robot node recorded (``GroundTruthScene``
after each execution), not from the demo's own table.
"""

from __future__ import annotations

import numpy as np
import pytest

from services.sim.world import RING_SEAT
from shared import objects as catalogue
from shared.geometry import quat_to_matrix

pytestmark = pytest.mark.slow


def _by_type(demo, name: str) -> list:  # type: ignore[no-untyped-def]
    return [m.message for m in demo.messages([name])]


def _after(demo, skill: str) -> dict[str, np.ndarray]:  # type: ignore[no-untyped-def]
    """True object poses recorded after the (single) execution of ``skill``."""
    started = [s for s in _by_type(demo, "ExecutionStarted") if s.skill == skill]
    assert len(started) == 1, [s.skill for s in _by_type(demo, "ExecutionStarted")]
    ex_id = started[0].execution_id
    assert [e for e in _by_type(demo, "ExecutionFinished") if e.execution_id == ex_id], "not finished"
    truth = [e for e in _by_type(demo, "GroundTruthScene") if e.execution_id == ex_id]
    assert truth, f"no ground truth recorded after {skill}"
    return {o.name: np.asarray(o.pose) for o in truth[0].objects}


def test_full_demo_runs_to_the_end(full_demo) -> None:  # type: ignore[no-untyped-def]
    assert full_demo.returncode == 0, full_demo.stdout[-3000:]
    trained = {e.name for e in _by_type(full_demo, "SkillTrained")}
    assert trained >= {"SkillGraspAndPlace", "SkillGraspAndPour", "SkillInsertRing"}
    demos = [e for e in _by_type(full_demo, "DemonstrationRecorded")]
    assert sum(d.task == "insert_ring" for d in demos) >= 6


def test_place_turn_put_the_box_on_the_can(full_demo) -> None:  # type: ignore[no-untyped-def]
    poses = _after(full_demo, "SkillGraspAndPlace")
    box, can = poses["cracker_box"], poses["master_chef_can"]
    dz = box[2] - (can[2] + catalogue.get("master_chef_can").size[2])
    assert abs(dz) < 0.01 and np.hypot(*(box[:2] - can[:2])) < 0.03


def test_combined_skill_seated_the_ring_it_picked_from_the_holder(full_demo) -> None:  # type: ignore[no-untyped-def]
    combined = _by_type(full_demo, "SkillCombined")
    assert combined and combined[-1].name == "SkillGraspAndInsertRing"
    # the ring lay on its holder when the turn's scene was laid out
    layout = [e for e in _by_type(full_demo, "GroundTruthScene") if e.reason == "layout"][-1]
    start = {o.name: np.asarray(o.pose) for o in layout.objects}
    assert abs(start["bearing_ring"][2] - (start["ring_holder"][2] + catalogue.HOLDER_HEIGHT)) < 0.002
    poses = _after(full_demo, "SkillGraspAndInsertRing")
    ring, unit = poses["bearing_ring"], poses["ring_measurement_unit"]
    R_u, R_r = quat_to_matrix(unit[3:]), quat_to_matrix(ring[3:])
    centre = ring[:3] + R_r[:, 2] * catalogue.RING_WIDTH / 2
    off = float(np.linalg.norm(centre - (unit[:3] + R_u @ RING_SEAT)))
    axis = float(np.degrees(np.arccos(np.clip(abs(R_r[:, 2] @ R_u[:, 0]), -1.0, 1.0))))
    assert off < 0.006 and axis < 10.0, (off, axis)
