"""Shared fixtures: synthetic skills trained once per test session (training is ~0.3 s each)."""

from __future__ import annotations

import numpy as np
import pytest

from services.skills.synthetic import make_skill_demos
from services.skills.tpkmp import TPKMP


@pytest.fixture(scope="session")
def grasp_place_demos():
    return make_skill_demos("grasp_and_place", 4, seed=1)


@pytest.fixture(scope="session")
def grasp_place(grasp_place_demos) -> TPKMP:
    return TPKMP().fit(grasp_place_demos[0])


@pytest.fixture(scope="session")
def grasp_pour() -> TPKMP:
    return TPKMP().fit(make_skill_demos("grasp_and_pour", 4, seed=2)[0])


@pytest.fixture(scope="session")
def insert() -> TPKMP:
    return TPKMP().fit(make_skill_demos("insert", 4, seed=3)[0])


@pytest.fixture()
def rng() -> np.random.Generator:
    return np.random.default_rng(12345)
