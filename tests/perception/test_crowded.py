"""Crowded random scenes: objects a few millimetres apart still found, none under a wrong name.

The 50-scene accuracy test uses the robot world's placement, which keeps objects at least 4 cm
apart; here 30 scenes of 4 objects are packed into a smaller area with gaps down to 5 mm
(perception's table-top world, same camera and meshes, depth noise on).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from services.perception.camera import DepthNoise
from services.perception.pipeline import ScenePerceiver
from services.sim.perception_eval import evaluate_scenes
from services.sim.tabletop import TableTop, footprint_hull, polygon_distance


def gap(a: tuple[str, np.ndarray], b: tuple[str, np.ndarray]) -> float:
    def poly(name: str, pose: np.ndarray) -> np.ndarray:
        yaw = 2 * math.atan2(pose[5], pose[6])
        c, s = math.cos(yaw), math.sin(yaw)
        return footprint_hull(name) @ np.array([[c, s], [-s, c]]) + pose[:2]

    return polygon_distance(poly(*a), poly(*b))


@pytest.mark.slow
def test_crowded_scenes(perceiver: ScenePerceiver) -> None:
    layout = TableTop(reach_x=(0.45, 0.68), reach_y=(-0.18, 0.18))
    ev = evaluate_scenes(
        perceiver, list(range(200, 230)), n_objects=(4, 4), noise=DepthNoise(), layout=layout, min_gap=0.005
    )
    by_scene: dict[int, list] = {}
    for r in ev.results:
        by_scene.setdefault(r.scene, []).append(r)
    close = []  # objects with a neighbour closer than 15 mm
    for rows in by_scene.values():
        for a, b in itertools.combinations(rows, 2):
            if gap((a.name, a.true_pose), (b.name, b.true_pose)) < 0.015:
                close += [a, b]
    close_visible = [r for r in {id(r): r for r in close}.values() if r.visible >= 0.5]
    recall_close = sum(r.correct for r in close_visible) / max(1, len(close_visible))
    s = ev.summary()
    print(
        f"\n{len(ev.results)} objects, {len(close_visible)} at least half visible with a neighbour"
        " < 15 mm away; "
        f"recall {ev.recall(0.5):.3f} (close ones {recall_close:.3f}); {s}"
    )
    assert len(close_visible) >= 10  # the packing really produced close pairs
    assert ev.wrong_names() == 0
    assert ev.recall(0.5) >= 0.95 and recall_close >= 0.9
    assert s["t_p95_mm"] < 5.0 and s["r_p95_deg"] < 5.0
    confident_wrong = [
        (r.scene, r.name, r.translation, math.degrees(r.rotation))
        for r in ev.results
        if r.correct and (r.translation > 0.005 or r.rotation > math.radians(5))
    ]
    assert not confident_wrong
