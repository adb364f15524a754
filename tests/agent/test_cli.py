"""``skillweave say / schema generate`` as a person runs them (real processes, real files)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import SKILLS_DIR

ROOT = Path(__file__).resolve().parents[2]

SCENE = {
    "objects": [
        {
            "name": "cracker_box",
            "object_class": "cracker_box",
            "pose": [0.5, 0.1, 0.0, 0, 0, 0, 1],
            "size": [0.07, 0.16, 0.21],
            "confidence": 0.95,
        },
        {
            "name": "master_chef_can",
            "object_class": "master_chef_can",
            "pose": [0.6, -0.1, 0.0, 0, 0, 0, 1],
            "size": [0.1, 0.1, 0.14],
            "confidence": 0.93,
        },
        {
            "name": "potted_meat_can",
            "object_class": "potted_meat_can",
            "pose": [0.4, -0.2, 0.0, 0, 0, 0, 1],
            "size": [0.1, 0.06, 0.08],
            "confidence": 0.9,
        },
    ]
}


def skillweave(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    return subprocess.run(
        [sys.executable, "-m", "shared.cli", *args],
        cwd=ROOT,
        env=env,
        input=stdin,
        capture_output=True,
        text=True,
        timeout=120,
    )


@pytest.fixture()
def scene_file(tmp_path: Path) -> Path:
    p = tmp_path / "scene.json"
    p.write_text(json.dumps(SCENE))
    return p


def test_say_with_scene_and_skills_prints_the_tool_calls_as_json(scene_file):
    r = skillweave(
        "say",
        "uh pour the crackers into the coffee can",
        "--scene",
        str(scene_file),
        "--skills",
        str(SKILLS_DIR),
        "--json",
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["tool_calls"] == [
        {
            "name": "SkillGraspAndPour",
            "arguments": {"object_to_grasp": "cracker_box", "target_container": "master_chef_can"},
        }
    ]
    assert isinstance(out["messages"], list) and out["outcome"] == "motion"


def test_say_in_a_bare_object_list_and_a_clarification(tmp_path):
    p = tmp_path / "objects.json"
    p.write_text(json.dumps(SCENE["objects"]))
    r = skillweave("say", "put the box on the can", "--scene", str(p), "--skills", str(SKILLS_DIR), "--json")
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert [c["name"] for c in out["tool_calls"]] == ["TellUserAMessage"]
    assert out["outcome"] == "clarification" and "potted_meat_can" in out["messages"][0]


@pytest.mark.parametrize(
    ("content", "needle"),
    [
        ("{not json", "not valid JSON"),
        ('{"objects": [{"name": "x"}]}', "objects.0.object_class: Field required"),
        (
            '{"objects": [{"name": "a", "object_class": "bowl", "pose": [0, 0, NaN, 0, 0, 0, 1], '
            '"size": [1, 1, 1], "confidence": 1}]}',
            "NaN",
        ),
        (
            '{"objects": ['
            + ",".join(
                [
                    '{"name": "a", "object_class": "bowl", "pose": [0,0,0,0,0,0,1], '
                    '"size": [1,1,1], "confidence": 1}'
                ]
                * 2
            )
            + "]}",
            "repeated: a",
        ),
        ('"just a string"', "must hold a list"),
    ],
)
def test_a_bad_scene_file_is_a_clear_error(tmp_path, content, needle):
    p = tmp_path / "scene.json"
    p.write_text(content)
    r = skillweave("say", "hi", "--scene", str(p), "--skills", str(SKILLS_DIR))
    assert r.returncode == 2 and needle in r.stderr, r.stderr


def test_a_missing_skill_library_is_a_clear_error(scene_file, tmp_path):
    r = skillweave("say", "hi", "--scene", str(scene_file), "--skills", str(tmp_path / "nope"))
    assert r.returncode == 2 and "is not a directory" in r.stderr


def test_schema_generate_offline_writes_a_valid_schema(tmp_path):
    out = tmp_path / "SkillInsertPeg" / "schema.yaml"
    r = skillweave(
        "schema",
        "generate",
        "--name",
        "insert peg",
        "--description",
        "The robot pushes a peg into a hole.",
        "--field",
        "peg:the peg to insert",
        "--field",
        "hole_plate:the plate with the hole",
        "--out",
        str(out),
    )
    assert r.returncode == 0, r.stderr
    from shared.skill_schema import load_schema

    s = load_schema(out)
    assert s.action_name == "SkillInsertPeg" and s.object_order == ["self.peg", "self.hole_plate"]


def test_schema_generate_combination_and_errors():
    r = skillweave(
        "schema",
        "generate",
        "--skills",
        str(SKILLS_DIR),
        "--combine",
        "SkillGraspAndPlace:self.object_to_grasp",
        "SkillInsertRing:self.measurement_unit",
    )
    assert r.returncode == 0, r.stderr
    assert "action_name: SkillGraspAndInsertRing" in r.stdout
    bad = skillweave(
        "schema",
        "generate",
        "--skills",
        str(SKILLS_DIR),
        "--combine",
        "SkillGraspAndPlace:self.nope",
        "SkillInsertRing:self.measurement_unit",
    )
    assert bad.returncode == 2 and "no field 'self.nope'" in bad.stderr
    nofield = skillweave("schema", "generate", "--name", "x", "--description", "y")
    assert nofield.returncode == 2 and "at least one object field" in nofield.stderr
    images = skillweave("schema", "generate", "--images", __file__)
    assert images.returncode == 2 and "vision-language model" in images.stderr


def test_chat_repl_keeps_history_and_answers_a_clarification(scene_file):
    r = skillweave(
        "chat",
        "--scene",
        str(scene_file),
        "--skills",
        str(SKILLS_DIR),
        stdin="hello\nput the box on the can\nthe spam\n/history\n",
    )
    assert r.returncode == 0, r.stderr
    assert "SkillGraspAndPlace(object_to_grasp='cracker_box', object_to_place='potted_meat_can')" in r.stdout
    assert r.stdout.count("  you: ") == 3  # /history lists the three turns
