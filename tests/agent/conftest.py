"""Shared fixtures: the thesis' three skills (test schemas), scenes, one planner per session."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from services.agent.library import load_library
from services.agent.planner import OfflinePlanner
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
