"""When is a scene 'changed' (and so published again)? Symmetry-aware, beyond perception noise."""

from __future__ import annotations

import math

import numpy as np

from services.perception.system import scene_changed
from services.sim.tabletop import yaw_pose
from shared.messages import Scene, SceneObject


def obj(name: str, pose: np.ndarray, symmetry: str = "none", yaw_known: bool = True) -> SceneObject:
    return SceneObject(
        name=name,
        object_class=name,
        pose=pose,
        size=np.ones(3) * 0.1,
        confidence=0.9,
        symmetry=symmetry,
        yaw_known=yaw_known,
    )


def scene(*objects: SceneObject) -> Scene:
    return Scene(stamp=0.0, objects=list(objects))


def test_scene_change_is_symmetry_aware() -> None:
    can = obj("master_chef_can", yaw_pose(0.5, 0.0, 0.0, 0.0), "cylindrical")
    box = obj("cracker_box", yaw_pose(0.6, 0.1, 0.0, 0.2), "box")
    mug = obj("mug", yaw_pose(0.4, -0.2, 0.0, 0.0), yaw_known=False)
    base = scene(can, box, mug)
    assert scene_changed(None, base)
    same = scene(
        obj("master_chef_can", yaw_pose(0.501, 0.0, 0.0, 1.3), "cylindrical"),  # turned about its axis
        obj("cracker_box", yaw_pose(0.6, 0.1, 0.0, 0.2 + math.pi), "box"),  # half turn
        obj("mug", yaw_pose(0.408, -0.2, 0.0, 2.0), yaw_known=False),
    )  # unknown yaw, origin moves
    assert not scene_changed(base, same)
    moved = scene(obj("master_chef_can", yaw_pose(0.508, 0.0, 0.0, 0.0), "cylindrical"), box, mug)
    assert scene_changed(base, moved)
    turned = scene(can, obj("cracker_box", yaw_pose(0.6, 0.1, 0.0, 0.3), "box"), mug)
    assert scene_changed(base, turned)
    assert scene_changed(base, scene(can, box))  # something left
