"""Shared fixtures: the thesis' three skills (test schemas), scenes, one planner per session, and a
skill library the real skill engine wrote (what each role was taught with)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from services.agent.library import load_library
from services.agent.planner import OfflinePlanner
from services.agent.tools import ToolRegistry
from shared.messages import SceneObject
from shared.skill_schema import SkillSchema

from .standin_server import StandInServer

SKILLS_DIR = Path(__file__).parent / "skills"


def scene_object(name: str, object_class: str | None = None, x: float = 0.5, y: float = 0.0) -> SceneObject:
    return SceneObject(
        name=name,
        object_class=object_class or name,
        pose=np.array([x, y, 0.0, 0, 0, 0, 1.0]),
        size=np.array([0.1, 0.1, 0.1]),
        confidence=0.9,
    )


def make_scene(*names: str) -> list[SceneObject]:
    """Objects by scene name; ``master_chef_can_2`` is a second instance of ``master_chef_can``."""
    out = []
    for i, n in enumerate(names):
        cls = n[:-2] if n[-2:-1] == "_" and n[-1].isdigit() else n
        out.append(scene_object(n, cls, x=0.4 + 0.05 * i, y=-0.2 + 0.1 * i))
    return out


@pytest.fixture(scope="session")
def skills() -> dict[str, SkillSchema]:
    return load_library(SKILLS_DIR, strict=True)


@pytest.fixture(scope="session")
def planner() -> OfflinePlanner:
    """One planner (one MiniLM load, ~7 s) for the whole session."""
    p = OfflinePlanner()
    p.embedder.encode(["warm up"])
    return p


@pytest.fixture()
def standin() -> Iterator[StandInServer]:
    server = StandInServer().start()
    yield server
    server.stop()


#: skill -> (synthetic task, the object names its demonstrations' frames carry)
TAUGHT_WITH = {
    "SkillGraspAndPlace": ("grasp_and_place", ("cracker_box", "master_chef_can")),
    "SkillInsertRing": ("insert", ("ring_measurement_unit",)),
}


@pytest.fixture(scope="session")
def library(tmp_path_factory, skills) -> Path:  # type: ignore[no-untyped-def]
    """A skill library as the skill engine writes it: two skills taught on the thesis' objects."""
    import dataclasses

    from services.skills.library import train_skill
    from services.skills.synthetic import make_skill_demos

    root = tmp_path_factory.mktemp("library")
    for name, (task, names) in TAUGHT_WITH.items():
        demos, _ = make_skill_demos(task, 2, seed=1)
        demos = [dataclasses.replace(d, frame_names=names) for d in demos]
        train_skill(root, name, demos, schema=skills[name])
    return root


@pytest.fixture()
def registry(library, skills) -> ToolRegistry:  # type: ignore[no-untyped-def]
    """The skills as tools, with the classes each role was taught with (role fit)."""
    from services.agent.rolefit import load_taught

    return ToolRegistry(skills.values(), taught=load_taught(library, skills))
