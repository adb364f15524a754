"""``view --save F.rrd`` writes a partial file and renames it at the end: a failure leaves no file."""

from __future__ import annotations

from pathlib import Path

import pytest

from services.viewer.rrd import summarize_rrd
from shared.cli import main
from shared.eventlog import EpisodeWriter
from shared.keys import Keys
from tests.viewer.viewer_messages import make_scene


def good_recording(path: Path) -> Path:
    with EpisodeWriter(path, episode={"episode_id": "e1", "kind": "execution"}) as w:
        w.write_message(Keys("arm0").perception_scene, make_scene(), log_time=1_700_000_000.0)
    return path


def test_a_failed_view_leaves_no_rrd_behind(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bogus = tmp_path / "notes.mcap"
    bogus.write_text("hello")
    out = tmp_path / "out.rrd"
    assert main(["view", str(bogus), "--save", str(out)]) == 1
    assert "not an MCAP file" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.mcap"], "no rrd, no partial file"
    # the default target beside the recording, too
    assert main(["view", str(bogus)]) == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == ["notes.mcap"]


def test_a_failure_midway_keeps_the_previous_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A folder whose second recording is broken: the old view stays as it was, nothing else appears."""
    folder = tmp_path / "recs"
    folder.mkdir()
    good_recording(folder / "a.mcap")
    (folder / "b.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\0" * 10)  # MCAP magic, then nothing readable
    out = tmp_path / "view.rrd"
    out.write_bytes(b"the previous view")
    assert main(["view", str(folder), "--save", str(out)]) == 1
    assert "skillweave view:" in capsys.readouterr().err
    assert out.read_bytes() == b"the previous view"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["recs", "view.rrd"]
    assert sorted(p.name for p in folder.iterdir()) == ["a.mcap", "b.mcap"]


def test_a_successful_view_renames_onto_the_target(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = good_recording(tmp_path / "ep.mcap")
    out = tmp_path / "out.rrd"
    out.write_bytes(b"old")
    assert main(["view", str(rec), "--save", str(out)]) == 0
    assert f"saving to {out}" in capsys.readouterr().out
    assert "/world/objects/cracker_box" in summarize_rrd(out)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["ep.mcap", "out.rrd"]
    folder = tmp_path / "dir.rrd"
    folder.mkdir()
    assert main(["view", str(rec), "--save", str(folder)]) == 1, "a folder is not a file name"
    assert "is a folder" in capsys.readouterr().err
