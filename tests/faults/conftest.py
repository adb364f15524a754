"""One ``skillweave up`` stack per module, and the figures the fault matrix measured.

The stack is started once (about 25 s until perception answers on an idle 2-core machine,
30 s more the first time, when perception calibrates its simulated camera: see
``harness.calibration_cache``) and every kill scenario runs against it in turn; a scenario
whose service nobody restarted leaves the next one a fresh stack
(``FaultStack.restart_stack``), so one missing restart does not fail the whole matrix.

The figures (time to ready per service, drift, state and events lost) are printed in the
terminal summary and, when ``SKILLWEAVE_FAULTS_JSON`` names a file, written there as JSON.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from shared.bus import ENV_PORT, free_port
from tests.faults.harness import FaultStack

#: (activity, service) -> figures of that scenario, filled in by the tests
FIGURES: dict[str, dict[str, Any]] = {}
#: seconds from ``up`` to every service answering its verb, per stack start
STARTUPS: list[dict[str, float | None]] = []


def train_fixture_skill(library: Path) -> None:
    """A real trained skill in the library, so "the library verifies" has something to verify."""
    from services.skills.library import train_skill
    from services.skills.synthetic import make_skill_demos

    demos, _ = make_skill_demos("grasp_and_place", 3, seed=0)
    train_skill(library, "SkillGraspAndPlace", demos, overwrite=True)


@pytest.fixture(scope="module")
def stack(tmp_path_factory: pytest.TempPathFactory) -> Iterator[FaultStack]:
    workdir = tmp_path_factory.mktemp("faults")
    train_fixture_skill(workdir / "skills")
    saved_port = os.environ.get(ENV_PORT)
    s = FaultStack(workdir=workdir, robot_id="f" + uuid.uuid4().hex[:8], port=free_port())
    try:
        s.start()
        startup = s.wait_all_ready(timeout=180)
        STARTUPS.append(startup)
        missing = [name for name, t in startup.items() if t is None]
        if missing:
            pytest.fail(f"not ready in 180 s: {missing}\n{s.log_text(tail=80)}")
        s.keep_calibration()
        yield s
    finally:
        s.close()
        if saved_port is None:
            os.environ.pop(ENV_PORT, None)
        else:
            os.environ[ENV_PORT] = saved_port


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3g}"
    return str(v)


def pytest_terminal_summary(terminalreporter: Any) -> None:
    if not FIGURES:
        return
    tr = terminalreporter
    tr.section("fault matrix figures")
    for startup in STARTUPS:
        tr.write_line("stack start, s to ready: " + ", ".join(f"{k} {_fmt(v)}" for k, v in startup.items()))
    cols = [
        "ready_s",
        "restarted",
        "others_ok",
        "state_gap_s",
        "drift_mm",
        "abort_after_s",
        "states_lost_s",
        "outage_s",
        "events_lost",
        "health_early",
        "episode",
    ]
    tr.write_line(f"{'scenario':24} " + " ".join(f"{c:>13}" for c in cols))
    for name, fig in FIGURES.items():
        tr.write_line(f"{name:24} " + " ".join(f"{_fmt(fig.get(c, '-')):>13}" for c in cols))
    out = os.environ.get("SKILLWEAVE_FAULTS_JSON")
    if out:
        Path(out).write_text(json.dumps({"startups": STARTUPS, "scenarios": FIGURES}, indent=1, default=str))
