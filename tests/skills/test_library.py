"""The on-disk library and the API other services call."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from services.skills.errors import (
    CompatibilityError,
    FrameError,
    ModelFileError,
    SkillExistsError,
    UnknownSkillError,
)
from services.skills.library import (
    SkillLibrary,
    check_compatibility,
    combine_skills,
    predict_skill,
    train_skill,
)
from services.skills.synthetic import make_skill_demos, random_object_pose
from shared.geometry import matrix_to_pose
from shared.skill_schema import SchemaError

GP_SCHEMA = {
    "action_name": "SkillGraspAndPlace",
    "explanation": "Grasp an object from the top and place it on another object.",
    "possible_fields": {
        "object_to_grasp": {"type": "str", "description": "the object to pick up"},
        "object_to_place": {"type": "str", "description": "the object to put it on"},
    },
    "object_order": ["self.object_to_grasp", "self.object_to_place"],
}
POUR_SCHEMA = {
    "action_name": "SkillGraspAndPour",
    "explanation": "Grasp an object sideways and pour it over a container.",
    "possible_fields": {
        "object_to_grasp": {"type": "str", "description": "the object to grasp sideways"},
        "target_container": {"type": "str", "description": "the container to pour into"},
    },
    "object_order": ["self.object_to_grasp", "self.target_container"],
}
INSERT_SCHEMA = {
    "action_name": "SkillInsertRing",
    "explanation": "Insert the held ring into the measurement unit.",
    "possible_fields": {"measurement_unit": {"type": "str", "description": "the measurement unit"}},
    "object_order": ["self.measurement_unit"],
}


@pytest.fixture(scope="module")
def library(tmp_path_factory) -> SkillLibrary:
    lib = SkillLibrary(tmp_path_factory.mktemp("skills"))
    train_skill(
        lib, "SkillGraspAndPlace", make_skill_demos("grasp_and_place", 4, seed=1)[0], schema=GP_SCHEMA
    )
    train_skill(
        lib, "SkillGraspAndPour", make_skill_demos("grasp_and_pour", 4, seed=2)[0], schema=POUR_SCHEMA
    )
    train_skill(lib, "SkillInsertRing", make_skill_demos("insert", 4, seed=3)[0], schema=INSERT_SCHEMA)
    return lib


def _frames(rng, n=2):
    centres = [(0.55, 0.25, 0.05), (0.55, -0.25, 0.05)]
    return np.stack([matrix_to_pose(random_object_pose(rng, c)) for c in centres[:n]])


def test_layout_numbers_only_and_provenance(library):
    d = library.path / "SkillGraspAndPlace"
    assert sorted(p.name for p in d.iterdir()) == ["model.npz", "schema.yaml", "skill.yaml"]
    with np.load(d / "model.npz", allow_pickle=False) as z:  # loads without pickle: numbers only
        assert all(z[k].dtype.kind in "fi" for k in z.files)
    info = yaml.safe_load((d / "skill.yaml").read_text())
    assert info["kind"] == "trained" and len(info["demonstrations"]) == 4
    assert info["hyperparameters"]["n_components"] == 26 and info["hyperparameters"]["lam"] == 0.1
    assert [f["field"] for f in info["frames"]] == GP_SCHEMA["object_order"]
    assert len(info["model_sha256"]) == 64


def test_loaded_skill_predicts_exactly_like_the_trained_one(library, rng):
    demos = make_skill_demos("grasp_and_place", 4, seed=1)[0]
    from services.skills.tpkmp import TPKMP

    fresh = TPKMP().fit(demos)
    frames = _frames(rng)
    a = fresh.predict(frames)
    b = predict_skill(library, "SkillGraspAndPlace", frames)
    assert np.max(np.abs(a.mean - b.mean)) < 1e-12 and np.max(np.abs(a.cov - b.cov)) < 1e-12
    assert b.poses.shape == (150, 7) and b.gripper.shape == (150,) and b.cov.shape == (150, 10, 10)
    # frames keyed by field name, in any order, give the same answer
    keyed = predict_skill(
        library, "SkillGraspAndPlace", {"self.object_to_place": frames[1], "object_to_grasp": frames[0]}
    )
    assert np.array_equal(keyed.mean, b.mean)
    # another number of points works after loading (refactorises lazily)
    assert predict_skill(library, "SkillGraspAndPlace", frames, n_points=50).mean.shape == (50, 10)


def test_list_show_and_delete(library, tmp_path):
    names = [s["name"] for s in library.list()]
    assert names == ["SkillGraspAndPlace", "SkillGraspAndPour", "SkillInsertRing"]
    lib = SkillLibrary(tmp_path)
    train_skill(lib, "SkillTemp", make_skill_demos("insert", 1, seed=4)[0])
    assert lib.exists("SkillTemp")
    lib.delete("SkillTemp")
    assert not lib.exists("SkillTemp") and list(tmp_path.iterdir()) == []
    with pytest.raises(UnknownSkillError, match="no skill named 'SkillTemp'"):
        lib.delete("SkillTemp")


def test_unknown_skill_and_wrong_frames(library, rng):
    with pytest.raises(UnknownSkillError, match=r"no skill named 'SkillFly'.*have: SkillGraspAndPlace"):
        predict_skill(library, "SkillFly", _frames(rng))
    with pytest.raises(UnknownSkillError, match="not a skill name"):
        library.load("../etc")
    with pytest.raises(FrameError, match=r"has 2 frame\(s\) .*but 1 frame pose"):
        predict_skill(library, "SkillGraspAndPlace", _frames(rng, 1))
    with pytest.raises(FrameError, match="needs a pose for object_to_place"):
        predict_skill(library, "SkillGraspAndPlace", {"object_to_grasp": _frames(rng)[0]})
    with pytest.raises(FrameError, match="no field"):
        predict_skill(
            library, "SkillGraspAndPlace", {"object_to_grasp": _frames(rng)[0], "cup": _frames(rng)[1]}
        )


def test_schema_that_breaks_a_rule_is_rejected(tmp_path):
    demos = make_skill_demos("insert", 1, seed=4)[0]
    bad = dict(INSERT_SCHEMA, action_name="insertRing")
    with pytest.raises(SchemaError, match="CamelCase"):
        train_skill(tmp_path, "SkillInsertRing", demos, schema=bad)
    two = dict(GP_SCHEMA)
    with pytest.raises(SchemaError, match="2 object.*1 frame"):
        train_skill(tmp_path, "SkillGraspAndPlace", demos, schema=two)
    with pytest.raises(SchemaError, match="unknown key"):
        train_skill(tmp_path, "SkillInsertRing", demos, schema=dict(INSERT_SCHEMA, colour="red"))
    with pytest.raises(SchemaError, match="must be CamelCase"):
        train_skill(tmp_path, "Skill_bad/../x", demos)
    assert list(tmp_path.iterdir()) == []


def test_existing_skill_is_not_overwritten_by_accident(library):
    with pytest.raises(SkillExistsError, match="already exists"):
        train_skill(
            library, "SkillInsertRing", make_skill_demos("insert", 1, seed=4)[0], schema=INSERT_SCHEMA
        )


def test_corrupt_model_file_is_reported(tmp_path):
    lib = SkillLibrary(tmp_path)
    train_skill(lib, "SkillTemp", make_skill_demos("insert", 1, seed=4)[0])
    p = tmp_path / "SkillTemp" / "model.npz"
    raw = bytearray(p.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    p.write_bytes(bytes(raw))
    with pytest.raises(ModelFileError, match="checksum"):
        SkillLibrary(tmp_path).load("SkillTemp")


def test_combine_auto_manipulates_the_fig_5_5_pair_and_not_a_compatible_one(library, rng):
    skill, report = combine_skills(
        library,
        [("SkillGraspAndPour", "self.object_to_grasp"), ("SkillGraspAndPlace", "self.object_to_place")],
        name="SkillSideGraspAndPlace",
    )
    assert report.verdict == "needs_manipulation" and skill.info["manipulation"]["applied"] is True
    assert skill.schema.object_order == ["self.object_to_grasp", "self.object_to_place"]
    assert [c["skill"] for c in skill.info["combined_from"]] == ["SkillGraspAndPour", "SkillGraspAndPlace"]
    assert all(f["manipulated"] for f in skill.info["frames"])
    pred = predict_skill(library, "SkillSideGraspAndPlace", _frames(rng))
    assert np.all(np.isfinite(pred.mean))

    ok, rep2 = combine_skills(
        library,
        [("SkillGraspAndPlace", "self.object_to_grasp"), ("SkillInsertRing", "self.measurement_unit")],
    )
    assert ok.name == "SkillGraspAndPlaceThenInsertRing"
    assert rep2.verdict == "compatible" and ok.info["manipulation"]["applied"] is False
    assert ok.schema.field_names == ["object_to_grasp", "measurement_unit"]
    # frames taken as they are (only the gripper is re-arbitrated): the pose barely moves
    src = library.load("SkillGraspAndPlace").model.frames_[0].kmp
    got = library.load(ok.name).model.frames_[0].kmp
    assert np.max(np.abs(got.ref_mean_[:, :3] - src.ref_mean_[:, :3])) < 0.002
    assert not any(f["manipulated"] for f in ok.info["frames"])


def test_combine_refuses_an_incompatible_pair_in_auto(library):
    with pytest.raises(CompatibilityError, match="both have their critical motion") as err:
        combine_skills(
            library,
            [("SkillGraspAndPlace", "self.object_to_grasp"), ("SkillGraspAndPour", "self.object_to_grasp")],
            name="SkillTwoGrasps",
        )
    assert err.value.report["verdict"] == "incompatible"
    assert not library.exists("SkillTwoGrasps")
    with pytest.raises(UnknownSkillError):
        check_compatibility(library, [("SkillNope", "self.x")])
    with pytest.raises(FrameError, match="no field 'self.cup'"):
        check_compatibility(library, [("SkillGraspAndPlace", "self.cup")])


def test_combined_skill_lasts_as_long_as_its_longest_source(tmp_path, rng):
    lib = SkillLibrary(tmp_path)
    train_skill(
        lib,
        "SkillGraspAndPlace",
        make_skill_demos("grasp_and_place", 3, seed=1, duration=10.0)[0],
        schema=GP_SCHEMA,
    )
    train_skill(
        lib, "SkillInsertRing", make_skill_demos("insert", 3, seed=3, duration=16.0)[0], schema=INSERT_SCHEMA
    )
    assert lib.load("SkillGraspAndPlace").model.duration_ == pytest.approx(10.0)
    assert lib.load("SkillInsertRing").model.duration_ == pytest.approx(16.0)
    pair = [("SkillGraspAndPlace", "self.object_to_grasp"), ("SkillInsertRing", "self.measurement_unit")]
    skill, _ = combine_skills(lib, pair)
    assert skill.model.duration_ == pytest.approx(16.0)  # the longest, not the mean 13 s
    assert lib.load(skill.name).model.duration_ == pytest.approx(16.0)  # and so stored
    pred = predict_skill(lib, skill.name, _frames(rng))
    assert pred.t[-1] == pytest.approx(16.0)
    # whichever source comes first
    rev, _ = combine_skills(lib, pair[::-1], name="SkillInsertThenGrasp", manipulate="off")
    assert rev.model.duration_ == pytest.approx(16.0)
