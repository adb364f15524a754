"""``skillweave teach``'s pieces that need no stack: the schema's fields from the description,
frames from the first scene and the check of later ones, the task file it writes (loaded by the
registry, re-read at once by a running process), and its flags' errors."""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from services.demo.teach import (
    TeachTaskError,
    check_scene,
    fields_from_description,
    frames_of_first_scene,
    judge_predicates,
    skill_name,
)
from shared import objects as catalogue
from shared.messages import Scene, SceneObject
from shared.tasks import TaskError, load_task, registry, write_task

ROOT = Path(__file__).resolve().parents[2]


def _scene(*names: str) -> Scene:
    objs = []
    for k, n in enumerate(names):
        cls = n.rstrip("_0123456789") if n[-1].isdigit() else n
        objs.append(
            SceneObject(
                name=n,
                object_class=cls,
                pose=np.array([0.5, 0.1 * k, 0.0, 0, 0, 0, 1.0]),
                size=np.asarray(catalogue.get(cls).size, float),
                confidence=0.9,
            )
        )
    return Scene(stamp=time.time(), objects=objs)


@pytest.mark.parametrize(
    ("describe", "objects", "want"),
    [
        (
            "put the meat can into the bowl",
            ["potted_meat_can", "bowl"],
            [("object_to_put", "potted_meat_can"), ("target_object", "bowl")],
        ),
        # "can" of "coffee can" is the coffee can, not the meat can mentioned first
        (
            "stack the meat can on the coffee can",
            ["potted_meat_can", "master_chef_can"],
            [("object_to_stack", "potted_meat_can"), ("target_object", "master_chef_can")],
        ),
        # frame order is kept; the field follows the mention, not the order; "place" reads as a
        # target word to the agent, so the moved field is object_to_move
        (
            "place the spam beside the cracker box",
            ["cracker_box", "potted_meat_can"],
            [("target_object", "cracker_box"), ("object_to_move", "potted_meat_can")],
        ),
        # an object the description does not name is context
        (
            "put the meat can into the bowl",
            ["potted_meat_can", "bowl", "cracker_box"],
            [
                ("object_to_put", "potted_meat_can"),
                ("target_object", "bowl"),
                ("cracker_box_object", "cracker_box"),
            ],
        ),
    ],
)
def test_fields_from_the_description(describe: str, objects: list[str], want: list[tuple[str, str]]) -> None:
    got = fields_from_description(describe, objects)
    assert [(f, o) for f, _, o in got] == want
    # the agent's role rules read them as the moved object and the target
    from services.agent.grounding import Grounder
    from services.agent.planner.roles import field_roles
    from services.agent.schema_gen import schema_from_description

    schema = schema_from_description("SkillX", describe, [(f, d) for f, d, _ in got])
    roles = {r.name: r.role for r in field_roles(schema, Grounder([]))}
    for f, _, _ in got:
        if f.startswith("object_to_"):
            assert roles[f] == "moved"
        if f.startswith("target_object"):
            assert roles[f] == "target"


def test_skill_name_and_judges() -> None:
    assert skill_name("put_in_bowl") == "SkillPutInBowl"
    assert judge_predicates("inside", "potted_meat_can", "bowl") == [
        {"inside": {"object": "potted_meat_can", "container": "bowl"}}
    ]
    assert [next(iter(p)) for p in judge_predicates("on", "a", "b")] == ["resting_on", "upright"]
    with pytest.raises(TeachTaskError, match="known: inside, on"):
        judge_predicates("levitating", "a", "b")


def test_frames_every_detected_object_or_those_named_and_a_scene_that_lacks_one() -> None:
    first = _scene("potted_meat_can", "bowl", "cracker_box")
    assert frames_of_first_scene(first, None) == ("potted_meat_can", "bowl", "cracker_box")
    assert frames_of_first_scene(first, ["bowl"]) == ("bowl",)
    check_scene(
        2, _scene("bowl", "potted_meat_can", "cracker_box"), ["potted_meat_can", "bowl", "cracker_box"]
    )
    # matched by class: a second can named master_chef_can_2 stands for master_chef_can
    check_scene(2, _scene("master_chef_can_2"), ["master_chef_can"])
    with pytest.raises(
        TeachTaskError, match=r"demonstration 3: its scene has no cracker_box \(it holds bowl, potted"
    ):
        check_scene(3, _scene("potted_meat_can", "bowl"), ["potted_meat_can", "bowl", "cracker_box"])


def _taught(name: str = "put_in_bowl") -> dict[str, object]:
    fields = fields_from_description("put the meat can into the bowl", ["potted_meat_can", "bowl"])
    return {
        "name": name,
        "skill": skill_name(name),
        "description": "put the meat can into the bowl",
        "fields": {f: d for f, d, _ in fields},
        "demonstrations": 5,
        "objects": {"frames": ["potted_meat_can", "bowl"]},
    }


def test_a_taught_task_file_loads_without_path_or_judge_and_is_read_at_once(tmp_path: Path) -> None:
    spec = write_task(tmp_path, _taught(), header="made by a test")
    assert spec.path is None and spec.success == {}
    text = (tmp_path / "put_in_bowl.yaml").read_text()
    assert text.startswith("# made by a test\n") and list(yaml.safe_load(text))[:3] == [
        "name",
        "skill",
        "description",
    ]
    assert load_task(tmp_path / "put_in_bowl.yaml") == spec
    assert registry(tmp_path).get("put_in_bowl").frames == ("potted_meat_can", "bowl")
    # no judge: eval and the teacher are refused with the reason
    with pytest.raises(TaskError, match="has no success predicates"):
        spec.judge_set("eval")
    # a second task written while this process holds the registry is known at once
    data = _taught("put_in_bowl_again")
    data["success"] = {"demonstration": judge_predicates("inside", "potted_meat_can", "bowl")}
    write_task(tmp_path, data)
    again = registry(tmp_path).get("put_in_bowl_again")
    assert [p.kind for p in again.judge_set("eval")] == ["inside"]
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind
    # a bad task never lands in the folder
    bad = _taught("broken")
    bad["objects"] = {"frames": ["potted_meat_can", "unobtanium"]}
    with pytest.raises(TaskError, match=r"broken.yaml: objects: .*unknown object\(s\) \['unobtanium'\]"):
        write_task(tmp_path, bad)
    assert not (tmp_path / "broken.yaml").exists()


def test_the_simulated_teacher_refuses_a_task_a_person_taught(tmp_path: Path) -> None:
    from services.sim.task_paths import Variation
    from services.sim.teacher import plan_task

    spec = write_task(tmp_path, _taught())
    poses = {n: np.array([0.5, 0.0, 0.0, 0, 0, 0, 1.0]) for n in spec.frames}
    with pytest.raises(ValueError, match="has no scripted path"):
        plan_task(spec, poses, np.zeros(7), Variation.draw(np.random.default_rng(0)))


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    return subprocess.run(
        [sys.executable, "-m", "shared.cli", "teach", *args],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=60,
    )


def test_bad_input_is_one_line_without_a_traceback(tmp_path: Path) -> None:
    cases = [
        (["Put-In", "--describe", "x"], "task name 'Put-In'"),
        (["put_in_bowl"], "--describe"),
        (
            ["put_in_bowl", "--describe", "x", "--objects", "potted_meat_can,unobtanium"],
            "unknown object(s) ['unobtanium']",
        ),
        (["put_in_bowl", "--describe", "x", "--judge", "inside"], "--judge needs --objects"),
        (["put_in_bowl", "--describe", "x", "--path", str(tmp_path / "none.yaml")], "no such file"),
        (["put_in_bowl", "--describe", "x", "--demos", "0"], "--demos must be within 1..50"),
    ]
    (tmp_path / "in_the_folder.yaml").write_text("task: x\npath: {waypoints: []}\n")
    cases.append(
        (
            ["put_in_bowl", "--describe", "x", "--path", str(tmp_path / "in_the_folder.yaml")],
            "outside the task folder",
        )
    )
    for args, want in cases:
        proc = _cli(*args, "--tasks", str(tmp_path))
        assert proc.returncode != 0, args
        assert want in proc.stderr, (args, proc.stderr)
        assert "Traceback" not in proc.stderr
