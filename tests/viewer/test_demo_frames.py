"""The view draws a demonstration's frames as training derives them from its start scene.

The robot records the scene at a demonstration's start, not frames (the task-frame rule is the
skill engine's); the view must still show the frames the skill is learned in.
"""

from __future__ import annotations

import numpy as np

from services.viewer.rerun_log.logger import demonstration_frames
from shared import objects as catalogue
from shared.messages import Scene, SceneObject
from tests.viewer.viewer_messages import make_demo, yaw_pose


def _obj(name: str, pose: np.ndarray) -> SceneObject:
    size = np.asarray(catalogue.get(name).size, float)
    return SceneObject(name=name, object_class=name, pose=pose, size=size, confidence=1.0)


def test_frames_come_from_the_start_scene_when_the_recording_carries_none() -> None:
    box, can = yaw_pose(0.52, -0.12, 0.0, 0.4), yaw_pose(0.58, 0.2, 0.0, 1.0)
    demo = make_demo("grasp_and_place").model_copy(
        update={
            "frames": [],
            "scene": Scene(stamp=0.0, objects=[_obj("master_chef_can", can), _obj("cracker_box", box)]),
        }
    )
    frames = demonstration_frames(demo)
    # the task's order (cracker_box, master_chef_can), whatever the scene's order
    assert [f.name for f in frames] == ["cracker_box", "master_chef_can"]
    np.testing.assert_allclose(frames[0].pose, catalogue.task_frame("cracker_box", box), atol=1e-12)
    np.testing.assert_allclose(frames[1].pose, catalogue.task_frame("master_chef_can", can), atol=1e-12)


def test_recorded_frames_are_drawn_as_they_are_and_no_scene_draws_none() -> None:
    old = make_demo("grasp_and_place")  # an older recording: frames, no scene
    assert [f.name for f in demonstration_frames(old)] == ["cracker_box"]
    bare = old.model_copy(update={"frames": []})
    assert demonstration_frames(bare) == []
    unknown = bare.model_copy(update={"task": "no_such_task"})
    assert demonstration_frames(unknown) == []
