"""The layer contracts of ``.importlinter`` hold (also run by ``.ci/run`` before the suite).

Why a test as well: a developer running the README's test command sees a broken layer the same
day, not only in CI. The contracts: ``shared`` imports no ``services``; robot and perception
import neither mujoco nor ``services.sim``; the skill engine imports no bus outside its service;
the agent reaches the skill engine only through the bus and the schema contract.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_every_layer_contract_is_kept() -> None:
    exe = Path(sys.executable).with_name("lint-imports")
    proc = subprocess.run(
        [str(exe), "--no-cache"], cwd=REPO, capture_output=True, text=True, timeout=300, check=False
    )
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert "0 broken" in out, out[-2000:]
