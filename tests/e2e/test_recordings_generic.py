"""The quick demo's recordings read by tools this project did not write (issue 17).

- every message of every file decodes and validates against the schema embedded in the file,
  with a reader that imports nothing of skillweave (``tests/recorder/generic_mcap.py``);
- no channel's log or publish time goes back (what rerun's ``mcap check`` flags);
- an execution's file alone holds its plan: the ``ToolCallMade``, ``PlanComputed``,
  ``ExecutionStarted`` and the plan's Foxglove trajectory, and ``skillweave view FILE.mcap``
  draws the plan from that file alone.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.recorder.generic_mcap import monotonic_violations, validate_files

pytestmark = pytest.mark.slow


def test_every_message_of_the_demo_validates_against_its_embedded_schema(quick_demo) -> None:  # type: ignore[no-untyped-def]
    files = sorted((quick_demo.workdir / "recordings").rglob("*.mcap"))
    assert len(files) >= 3, files
    results = validate_files(files, processes=2)  # jsonschema in Python: ~1 ms a message
    for path in files:
        result = results[str(path)]
        assert result.messages > 0 and result.valid == result.messages, (path.name, result.errors)
        assert monotonic_violations(path) == {}, path.name
    total = sum(r.messages for r in results.values())
    with_summary = 0
    for path in files:
        from mcap.reader import make_reader

        with open(path, "rb") as f:
            stats = make_reader(f).get_summary()
            with_summary += stats.statistics.message_count if stats and stats.statistics else 0
    assert total > 1000 and total == with_summary  # every message of every file was validated


def test_an_execution_file_alone_replays_with_its_plan_in_the_view(quick_demo, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    from mcap.reader import make_reader

    from services.viewer.rrd import summarize_rrd
    from shared.eventlog import read_envelopes, summarize

    executions = [
        f
        for f in sorted((quick_demo.workdir / "recordings").rglob("*.mcap"))
        if summarize(f)["episode"].get("kind") == "execution"
    ]
    assert executions, "no execution episode recorded"
    for path in executions:
        types = [m.type for m in read_envelopes(path)]
        for needed in ("ToolCallMade", "PlanComputed", "ExecutionStarted", "EpisodeStarted", "RobotState"):
            assert needed in types, (path.name, needed, types[:8])
        assert types.index("PlanComputed") < types.index("EpisodeStarted")
        with open(path, "rb") as f:
            topics = {
                ch.topic
                for ch in (make_reader(f).get_summary() or pytest.fail("no summary")).channels.values()
            }
        assert any(t.endswith("/foxglove/trajectory") for t in topics), sorted(topics)
    out = tmp_path / "one.rrd"
    done = subprocess.run(
        [sys.executable, "-m", "shared.cli", "view", str(executions[0]), "--save", str(out)],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert done.returncode == 0, done.stdout + done.stderr
    entities = summarize_rrd(out)
    assert any(e.startswith("/world/plan") for e in entities), sorted(entities)
    assert any(e.startswith("/world/robot") for e in entities), sorted(entities)
