"""The skill engine turns the scene a demonstration started in into its task frames.

The robot records the objects' poses at the start (``DemonstrationRecorded.scene``), not frames;
training (recordings, rebuild, the train verb) derives the frames with the function prediction
uses (``task_frame_of``), so a skill is trained in exactly the frames it is predicted in. Old
recordings that carry their frames still train as they did.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from services.skills.errors import DemonstrationError
from services.skills.library import SkillLibrary, train_skill
from services.skills.rebuild import rebuild_library
from services.skills.recordings import demo_from_event, event_problem, load_demos_mcap
from services.skills.roles import frames_by_role
from services.skills.service import SkillsService
from services.skills.synthetic import make_skill_demos
from shared import objects as catalogue
from shared.eventlog import EpisodeWriter
from shared.keys import Keys
from shared.messages import (
    DataReply,
    DemonstrationData,
    DemonstrationRecorded,
    NamedFrame,
    RoleObject,
    Scene,
    SceneObject,
    TrainRequest,
)

FIELDS = ("object_to_grasp", "object_to_place")


def _yaw_pose(x: float, y: float, yaw: float, z: float = 0.0) -> np.ndarray:
    return np.array([x, y, z, 0.0, 0.0, np.sin(yaw / 2), np.cos(yaw / 2)])


def _scene(rng: np.random.Generator) -> Scene:
    """A perceived start scene: the box, a coffee can named with a suffix, and clutter."""

    def obj(name: str, cls: str, pose: np.ndarray) -> SceneObject:
        return SceneObject(
            name=name,
            object_class=cls,
            pose=pose,
            size=np.asarray(catalogue.get(cls).size),
            confidence=0.9,
        )

    return Scene(
        stamp=0.0,
        objects=[
            obj("potted_meat_can", "potted_meat_can", _yaw_pose(0.45, 0.3, rng.uniform(-3, 3))),
            obj("master_chef_can_2", "master_chef_can", _yaw_pose(0.55, 0.15, rng.uniform(-3, 3))),
            obj("cracker_box", "cracker_box", _yaw_pose(0.6, -0.2, rng.uniform(-3, 3))),
        ],
    )


def _events(n: int, old_style: bool) -> list[DemonstrationRecorded]:
    """``n`` grasp-and-place recordings: scene only (today's robot) or frames only (older ones)."""
    demos, _ = make_skill_demos("grasp_and_place", n, seed=1)
    rng = np.random.default_rng(7)
    out = []
    for i, d in enumerate(demos):
        scene = _scene(rng)
        pose = {o.object_class: o.pose for o in scene.objects}
        frames = (
            [
                NamedFrame(name=c, pose=catalogue.task_frame(c, pose[c]))
                for c in ("cracker_box", "master_chef_can")
            ]
            if old_style
            else []
        )
        out.append(
            DemonstrationRecorded(
                episode_id=f"gp-{i}",
                task="grasp_and_place",
                t=d.t,
                pose=d.pose,
                gripper=d.gripper,
                frames=frames,
                scene=None if old_style else scene,
            )
        )
    return out


def _objects(ev: DemonstrationRecorded) -> list[SceneObject]:
    assert ev.scene is not None
    return list(ev.scene.objects)


def _write(folder: Path, events: list[DemonstrationRecorded]) -> None:
    keys = Keys("arm0")
    for k, ev in enumerate(events):
        with EpisodeWriter(folder / f"{ev.episode_id}.mcap", episode={"episode_id": ev.episode_id}) as w:
            w.write_message(keys.event(ev.TYPE), ev, log_time=1000.0 + k, source="robot")


def test_scene_recordings_train_in_the_task_frames_prediction_uses() -> None:
    new, old = _events(4, old_style=False), _events(4, old_style=True)
    for ev_new, ev_old in zip(new, old, strict=True):
        d_new, d_old = demo_from_event(ev_new), demo_from_event(ev_old)
        # the frames a frame-recording robot sent, derived by the engine from the scene instead
        assert d_new.frame_names == d_old.frame_names == ("cracker_box", "master_chef_can")
        np.testing.assert_allclose(d_new.frames, d_old.frames, atol=1e-12)
        # and they are the frames prediction takes for the same objects given by role
        by_class = {o.object_class: o for o in _objects(ev_new)}
        objects = [
            RoleObject(role=r, name=by_class[c].name, object_class=c, pose=by_class[c].pose)
            for r, c in zip(FIELDS, ("cracker_box", "master_chef_can"), strict=True)
        ]
        predicted_in = frames_by_role("SkillGraspAndPlace", FIELDS, objects).poses
        np.testing.assert_allclose(d_new.frames, predicted_in, atol=1e-15)
        # a box's task frame is its top centre (0.213 m up), not its bottom
        assert abs(d_new.frames[0][2] - catalogue.get("cracker_box").size[2]) < 1e-9


def test_old_and_new_recordings_rebuild_the_same_skill(tmp_path: Path) -> None:
    _write(tmp_path / "new", _events(4, old_style=False))
    _write(tmp_path / "old", _events(4, old_style=True))
    loaded = load_demos_mcap(tmp_path / "new")
    assert [d.episode_id for d in loaded] == [f"gp-{i}" for i in range(4)]
    reports = [rebuild_library(tmp_path / w, tmp_path / f"lib_{w}") for w in ("new", "old")]
    assert all(r.trained == ["SkillGraspAndPlace"] and not r.failed for r in reports), reports
    frames = np.stack([catalogue.task_frame("cracker_box", _yaw_pose(0.62, -0.15, 0.4))] * 2)
    frames[1] = catalogue.task_frame("master_chef_can", _yaw_pose(0.5, 0.2, 1.0))
    preds = [
        SkillLibrary(tmp_path / f"lib_{w}").load("SkillGraspAndPlace").predict(frames) for w in ("new", "old")
    ]
    assert np.max(np.abs(preds[0].poses - preds[1].poses)) < 1e-9


def test_a_scene_without_a_task_object_is_refused_naming_it(tmp_path: Path) -> None:
    ev = _events(1, old_style=False)[0]
    lacking = ev.model_copy(
        update={
            "scene": Scene(
                stamp=0.0, objects=[o for o in _objects(ev) if o.object_class != "master_chef_can"]
            )
        }
    )
    with pytest.raises(DemonstrationError, match=r"episode gp-0.*has no master_chef_can.*cracker_box"):
        demo_from_event(lacking)
    assert "master_chef_can" in str(event_problem(lacking, "robot"))
    unknown = ev.model_copy(update={"task": "juggle"})
    with pytest.raises(DemonstrationError, match="juggle"):
        demo_from_event(unknown)
    bare = ev.model_copy(update={"scene": None})
    with pytest.raises(DemonstrationError, match="no object frames and no scene"):
        demo_from_event(bare)
    # a rebuild leaves the refused one out, names why, and trains on the others
    _write(
        tmp_path / "rec",
        [*_events(3, old_style=False)[1:], lacking.model_copy(update={"episode_id": "gp-x"})],
    )
    report = rebuild_library(tmp_path / "rec", tmp_path / "lib")
    assert report.trained == ["SkillGraspAndPlace"] and report.details["SkillGraspAndPlace"]["n_demos"] == 2
    assert any("gp-x" in what and "master_chef_can" in why for what, why in report.skipped), report.skipped


class _EmitOnly:
    """The bus as the train verb uses it: events only."""

    def __init__(self) -> None:
        self.emitted: list[Any] = []

    def emit(self, event: Any) -> None:
        self.emitted.append(event)


def test_the_train_verb_derives_frames_from_each_demonstrations_scene(tmp_path: Path) -> None:
    service = SkillsService.__new__(SkillsService)
    service.bus = _EmitOnly()  # type: ignore[assignment]
    service.library = SkillLibrary(tmp_path / "lib")
    service.recordings = tmp_path
    service._write_lock = threading.Lock()
    new = _events(4, old_style=False)
    data = [
        DemonstrationData(
            t=e.t, pose=e.pose, gripper=e.gripper, episode_id=e.episode_id, task=e.task, scene=e.scene
        )
        for e in new
    ]
    reply = service._train(TrainRequest(name="SkillGraspAndPlace", demos=data))
    assert isinstance(reply, DataReply) and reply.ok, reply.error
    assert reply.data["n_frames"] == 2 and reply.data["n_demos"] == 4
    reference = train_skill(
        SkillLibrary(tmp_path / "ref"),
        "SkillGraspAndPlace",
        [demo_from_event(e) for e in _events(4, old_style=True)],
    )
    frames = np.stack([catalogue.task_frame("cracker_box", _yaw_pose(0.6, -0.1, 0.2))] * 2)
    frames[1] = catalogue.task_frame("master_chef_can", _yaw_pose(0.48, 0.22, 2.0))
    got = service.library.load("SkillGraspAndPlace").predict(frames)
    assert np.max(np.abs(got.poses - reference.predict(frames).poses)) < 1e-9
    # a demonstration whose scene lacks a task object: refused, naming the demonstration
    bad = data[0].model_copy(update={"scene": Scene(stamp=0.0, objects=_objects(new[0])[:1])})
    refused = service._train(TrainRequest(name="SkillOther", demos=[bad, *data[1:]]))
    error = str(refused.error)
    assert not refused.ok and "demonstration 0" in error and "cracker_box" in error
