"""Rebuilding the library from the event log (real MCAP files) reproduces the skills exactly."""

from __future__ import annotations

import numpy as np
import pytest

from services.skills.library import SkillLibrary, combine_skills, predict_skill, train_skill
from services.skills.rebuild import RebuildError, rebuild_library
from services.skills.synthetic import make_skill_demos, random_object_pose
from shared.eventlog import EpisodeWriter
from shared.geometry import matrix_to_pose
from shared.keys import Keys
from shared.messages import (
    DemonstrationRecorded,
    NamedFrame,
    SchemaGenerated,
    SkillCombined,
    SkillDeleted,
    SkillTrained,
)
from shared.skill_schema import validate_schema

GP = validate_schema(
    {
        "action_name": "SkillGraspAndPlace",
        "explanation": "Grasp an object from the top and place it on another object.",
        "possible_fields": {
            "object_to_grasp": {"type": "str", "description": "the object to pick up"},
            "object_to_place": {"type": "str", "description": "the object to put it on"},
        },
        "object_order": ["self.object_to_grasp", "self.object_to_place"],
    }
)


def test_rebuild_from_events_reproduces_the_library(tmp_path):
    keys = Keys("arm0")
    original = SkillLibrary(tmp_path / "original")
    rec = tmp_path / "recordings"
    t = [1000.0]

    def at() -> float:
        t[0] += 1.0
        return t[0]

    session = EpisodeWriter(rec / "session.mcap", episode={"episode_id": "session", "kind": "session"})
    # demonstrations, each in its own episode file
    episodes: dict[str, list[str]] = {}
    for task, n, seed in (("grasp_and_place", 4, 1), ("insert", 3, 3)):
        demos, _ = make_skill_demos(task, n, seed=seed)
        for i, d in enumerate(demos):
            eid = f"{task}-{i}"
            episodes.setdefault(task, []).append(eid)
            names = ("box", "can") if task == "grasp_and_place" else ("unit",)
            ev = DemonstrationRecorded(
                episode_id=eid,
                task=task,
                t=d.t,
                pose=d.pose,
                gripper=d.gripper,
                frames=[NamedFrame(name=nm, pose=p) for nm, p in zip(names, d.frames, strict=True)],
            )
            with EpisodeWriter(
                rec / f"{eid}.mcap", episode={"episode_id": eid, "kind": "demonstration"}
            ) as w:
                w.write_message(keys.event(ev.TYPE), ev, log_time=at(), source="robot")

    # what the skills service did (and emitted), done here directly on the original library
    gp = train_skill(
        original, "SkillGraspAndPlace", make_skill_demos("grasp_and_place", 4, seed=1)[0], schema=GP
    )
    ins = train_skill(original, "SkillInsertRing", make_skill_demos("insert", 3, seed=3)[0], lam=0.05)
    for skill, task in ((gp, "grasp_and_place"), (ins, "insert")):
        hp = {k: v for k, v in skill.model.hyperparameters().items() if isinstance(v, (int, float, str))}
        session.write_message(
            keys.event(SkillTrained.TYPE),
            SkillTrained(
                name=skill.name,
                n_demos=len(episodes[task]),
                episodes=episodes[task],
                hyper=hp,
                schema_yaml=skill.schema.to_yaml(),
            ),
            log_time=at(),
        )
    sources = [("SkillGraspAndPlace", "self.object_to_grasp"), ("SkillInsertRing", "self.object_1")]
    comb, _ = combine_skills(original, sources, name="SkillGraspAndCheck", manipulate="on")
    session.write_message(
        keys.event(SkillCombined.TYPE),
        SkillCombined(name=comb.name, sources=sources, manipulated=True, schema_yaml=comb.schema.to_yaml()),
        log_time=at(),
    )
    newer = GP.to_dict() | {"explanation": "Pick an object up from above and put it on another one."}
    session.write_message(
        keys.event(SchemaGenerated.TYPE),
        SchemaGenerated(
            skill="SkillGraspAndPlace",
            schema_yaml=validate_schema(newer).to_yaml(),
            attempts=1,
            backend="test",
        ),
        log_time=at(),
    )
    session.write_message(
        keys.event(SkillTrained.TYPE),
        SkillTrained(name="SkillTemp", n_demos=1, episodes=["insert-0"], hyper={}),
        log_time=at(),
    )
    session.write_message(keys.event(SkillDeleted.TYPE), SkillDeleted(name="SkillTemp"), log_time=at())
    session.write_message(
        keys.event(SkillTrained.TYPE),
        SkillTrained(name="SkillLost", n_demos=1, episodes=["never-recorded"], hyper={}),
        log_time=at(),
    )
    session.close()

    rebuilt = SkillLibrary(tmp_path / "rebuilt")
    report = rebuild_library(rec, rebuilt)
    assert report.trained == ["SkillGraspAndPlace", "SkillInsertRing", "SkillTemp"]
    assert report.details["SkillGraspAndPlace"] == {"n_demos": 4, "schema": True}
    assert report.details["SkillGraspAndCheck"]["manipulated"] is True
    assert report.combined == ["SkillGraspAndCheck"] and report.deleted == ["SkillTemp"]
    assert report.schemas_updated == ["SkillGraspAndPlace"]
    assert [f[0] for f in report.failed] == ["SkillLost"] and "never-recorded" in report.failed[0][1]
    assert rebuilt.names() == ["SkillGraspAndCheck", "SkillGraspAndPlace", "SkillInsertRing"]
    assert rebuilt.load("SkillGraspAndPlace").schema.explanation.startswith("Pick an object up")

    rng = np.random.default_rng(4)
    frames = np.stack(
        [matrix_to_pose(random_object_pose(rng, c)) for c in ((0.55, 0.25, 0.05), (0.6, 0.0, 0.05))]
    )
    for name in ("SkillGraspAndPlace", "SkillGraspAndCheck"):
        a = predict_skill(original, name, frames)
        b = predict_skill(rebuilt, name, frames)
        assert np.array_equal(a.mean, b.mean) and np.array_equal(a.cov, b.cov)
    assert np.array_equal(
        predict_skill(original, "SkillInsertRing", frames[1:]).mean,
        predict_skill(rebuilt, "SkillInsertRing", frames[1:]).mean,
    )


def test_rebuild_without_training_events_trains_one_skill_per_task_and_refuses_to_overwrite(tmp_path):
    """Recordings made without the skills service hold only demonstrations: one skill per task
    (engine defaults, the demo's names); a second run into the same library is refused."""
    keys = Keys("arm0")
    rec = tmp_path / "recordings"
    demos, _ = make_skill_demos("grasp_and_place", 3, seed=2)
    t = 1000.0
    for i, d in enumerate(demos):
        ev = DemonstrationRecorded(
            episode_id=f"gp-{i}",
            task="grasp_and_place",
            t=d.t,
            pose=d.pose,
            gripper=d.gripper,
            frames=[NamedFrame(name=n, pose=p) for n, p in zip(("box", "can"), d.frames, strict=True)],
        )
        with EpisodeWriter(rec / f"gp-{i}.mcap", episode={"episode_id": f"gp-{i}"}) as w:
            t += 1.0
            w.write_message(keys.event(ev.TYPE), ev, log_time=t, source="robot")
    lib = SkillLibrary(tmp_path / "lib")
    report = rebuild_library(rec, lib)
    assert report.trained == ["SkillGraspAndPlace"] and not report.failed
    assert report.details["SkillGraspAndPlace"] == {"n_demos": 3, "schema": False}
    train_skill(tmp_path / "direct", "SkillGraspAndPlace", demos)
    rng = np.random.default_rng(5)
    frames = np.stack(
        [matrix_to_pose(random_object_pose(rng, c)) for c in ((0.55, 0.2, 0.05), (0.6, -0.1, 0.05))]
    )
    assert np.array_equal(
        predict_skill(lib, "SkillGraspAndPlace", frames).mean,
        predict_skill(tmp_path / "direct", "SkillGraspAndPlace", frames).mean,
    )
    with pytest.raises(RebuildError, match="SkillGraspAndPlace already exists"):
        rebuild_library(rec, lib)
    assert rebuild_library(rec, lib, overwrite=True).trained == ["SkillGraspAndPlace"]
