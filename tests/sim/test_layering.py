"""The simulator stays in services/sim: the robot and perception services import no mujoco and
nothing of services.sim (they get the simulation through RobotBackend and CameraSource)."""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
#: moved to services/sim/teacher.py by the parallel task-registry change (merged by the lead)
PENDING_MOVE = {REPO / "services" / "robot" / "teacher.py"}


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports, at any depth (function-local imports included)."""
    out: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
    return out


@pytest.mark.parametrize("package", ["robot", "perception"])
def test_no_module_of_the_package_imports_the_simulator(package: str) -> None:
    files = sorted((REPO / "services" / package).rglob("*.py"))
    assert len(files) >= 8
    offending = {
        str(f.relative_to(REPO)): sorted(
            m
            for m in imported_modules(f)
            if m.split(".")[0] == "mujoco" or m == "services.sim" or m.startswith("services.sim.")
        )
        for f in files
        if f not in PENDING_MOVE
    }
    assert {f: ms for f, ms in offending.items() if ms} == {}


@pytest.mark.parametrize("module", ["services.robot.service", "services.perception.service"])
def test_importing_the_service_loads_no_mujoco(module: str) -> None:
    code = (
        f"import json, sys; import {module}; "
        "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] == 'mujoco' "
        "or m.startswith('services.sim'))))"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    loaded = json.loads(out.stdout.strip().splitlines()[-1])
    assert loaded == []
