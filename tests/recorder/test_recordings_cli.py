"""``recordings list|show|repair``, ``replay`` and ``recorder/read`` on files that are not
recordings (issue 11, files): one line on stderr, a non-zero exit, never a traceback, never
"repair it" for a file that is not MCAP; and repair never overwrites a file unasked.

Most cases call the CLI's ``main`` in-process (fast); one runs the real entry point in a
subprocess to show that no traceback reaches a user.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from mcap.reader import make_reader

from services.recorder.recorder import Recorder
from shared import codec
from shared.cli import main
from shared.eventlog import EpisodeWriter, RecordingError, load_demonstrations, summarize
from shared.keys import Keys
from shared.messages import EpisodeStarted, ReadEpisodeRequest
from tests.recorder.test_recorder_logic import demo, state
from tests.shared.procs import spawn_cli

K = Keys("arm0")

#: Files that are not MCAP: what a user may point the tools at.
JUNK = {
    "empty.mcap": b"",
    "tiny.mcap": b"ab",  # shorter than the magic: struct.error traceback before
    "text.mcap": b"hello, this is not a recording\n",
    "magic_then_junk.mcap": b"\x89MCAP0\r\n" + bytes(range(256)) * 4,
    "zip.mcap": b"PK\x03\x04" + b"\x00" * 200,
}


def good_file(path: Path, n: int = 5) -> Path:
    with EpisodeWriter(path, episode={"episode_id": path.stem, "kind": "demonstration"}) as w:
        for i in range(n):
            w.write_message(K.robot_state, state(i), log_time=100.0 + i)
    return path


def torn_file(path: Path) -> Path:
    good = good_file(path.with_name("whole.mcap"), n=20)
    data = good.read_bytes()
    path.write_bytes(data[: len(data) * 2 // 3])  # the writer killed: no summary, no footer
    good.unlink()
    return path


def write_junk(directory: Path) -> list[Path]:
    out = []
    for name, data in JUNK.items():
        p = directory / name
        p.write_bytes(data)
        out.append(p)
    return out


def run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.mark.parametrize("name", sorted(JUNK))
def test_show_on_a_file_that_is_not_mcap_fails_with_one_line_and_no_repair_hint(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    path = tmp_path / name
    path.write_bytes(JUNK[name])
    for extra in ([], ["--json"]):
        code, out, err = run(capsys, "recordings", "show", str(path), *extra)
        assert code == 1, (out, err)
        assert out == ""
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "not an MCAP file" in lines[0] and name in lines[0], err
        assert "repair" not in err and "Traceback" not in err


def test_show_on_a_torn_mcap_file_still_suggests_repair(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _err = run(capsys, "recordings", "show", str(torn_file(tmp_path / "torn.mcap")))
    assert code == 0 and "closed    NO" in out and "repair it" in out


def test_show_on_a_tiny_file_through_the_real_entry_point_prints_no_traceback(tmp_path: Path) -> None:
    path = tmp_path / "tiny.mcap"
    path.write_bytes(b"ab")
    proc = spawn_cli("recordings", "show", str(path))
    out = proc.stdout.read() if proc.stdout else ""
    assert proc.wait(timeout=60) == 1
    assert out.strip().splitlines() == [
        f"recordings show: {path} is not an MCAP file (2 bytes, does not start with the MCAP magic)"
    ]


def test_list_shows_junk_files_as_unreadable_and_the_others_as_usual(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good_file(tmp_path / "good.mcap")
    torn_file(tmp_path / "torn.mcap")
    junk = write_junk(tmp_path)
    code, out, err = run(capsys, "recordings", "list", "--dir", str(tmp_path))
    assert code == 0 and "Traceback" not in out + err
    lines = out.splitlines()[1:-1]  # under the header, above the count of unreadable files

    def row(name: str) -> str:
        (found,) = [ln for ln in lines if f"  {name}" in ln]
        return found

    assert len(lines) == len(junk) + 2
    for p in junk:
        assert "unreadable" in row(p.name) and "not an MCAP file" in row(p.name), row(p.name)
        assert "repair" not in row(p.name)
    assert "repair" not in row("good.mcap") and "repair" in row("torn.mcap")  # only the torn one
    assert out.splitlines()[-1] == f"({len(junk)} of {len(junk) + 2} files are not readable recordings)"

    code, out, _ = run(capsys, "recordings", "list", "--dir", str(tmp_path), "--json")
    assert code == 0
    docs = [json.loads(line) for line in out.splitlines()]  # every line is JSON, junk included
    bad = {Path(d["path"]).name for d in docs if d.get("unreadable")}
    assert bad == {p.name for p in junk}
    assert {d["episode_id"] for d in docs if not d.get("unreadable")} == {
        "good",
        "whole",
    }  # the torn file keeps its metadata


def test_repair_refuses_to_overwrite_an_existing_output_unless_forced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    torn = torn_file(tmp_path / "torn.mcap")
    precious = good_file(tmp_path / "precious.mcap", n=7)
    before = precious.read_bytes()
    code, out, err = run(capsys, "recordings", "repair", str(torn), "-o", str(precious))
    assert code == 1 and out == ""
    assert len(err.strip().splitlines()) == 1 and "exists" in err and "--force" in err, err
    assert precious.read_bytes() == before  # untouched
    assert not list(tmp_path.glob("*.tmp"))

    code, out, err = run(capsys, "recordings", "repair", str(torn), "-o", str(precious), "--force")
    assert code == 0 and "was torn" in out, (out, err)
    s = summarize(precious)
    assert s["complete"] and s["episode"]["episode_id"] == "whole" and 0 < s["messages"] <= 20


@pytest.mark.parametrize("name", ["text.mcap", "tiny.mcap", "empty.mcap", "magic_then_junk.mcap"])
def test_repair_of_a_file_that_is_not_mcap_fails_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    path = tmp_path / name
    path.write_bytes(JUNK[name])
    code, out, err = run(capsys, "recordings", "repair", str(path))
    assert code == 1 and out == ""
    assert len(err.strip().splitlines()) == 1 and "not an MCAP file" in err and "Traceback" not in err
    assert not list(tmp_path.glob("*.repaired.mcap*"))


@pytest.mark.parametrize("name", ["text.mcap", "tiny.mcap", "empty.mcap", "magic_then_junk.mcap"])
def test_replay_of_a_file_that_is_not_mcap_fails_with_one_line_before_opening_the_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    path = tmp_path / name
    path.write_bytes(JUNK[name])
    code, out, err = run(capsys, "replay", str(path), "--wait", "0")
    assert code == 1 and out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("replay: ") and "not an MCAP file" in err, err


def test_recorder_read_of_a_junk_file_says_it_is_not_a_recording(tmp_path: Path) -> None:
    rec = Recorder(tmp_path)
    started = EpisodeStarted(episode_id="fine", kind="execution")
    rec.record(K.event("EpisodeStarted"), codec.encode(started, source="robot"), log_time=1.0)
    rec.close()
    (tmp_path / "20250101T000000_000_execution_junk1.mcap").write_bytes(b"not mcap at all")
    assert {e.episode_id for e in rec.episodes()} == {"fine"}  # listing goes on without it
    with pytest.raises(RecordingError, match="not an MCAP file"):
        rec.read(ReadEpisodeRequest(episode_id="20250101T000000_000_execution_junk1"))
    with pytest.raises(KeyError):
        rec.read(ReadEpisodeRequest(episode_id="nope"))
    assert len(rec.read(ReadEpisodeRequest(episode_id="fine")).messages) == 1


def test_load_demonstrations_skips_an_unreadable_file_and_says_which(tmp_path: Path) -> None:
    with EpisodeWriter(tmp_path / "a.mcap") as w:
        w.write_message(K.event("DemonstrationRecorded"), demo("a"), log_time=1.0)
    damaged = tmp_path / "b.mcap"
    with EpisodeWriter(damaged, compression="zstd") as w:
        w.write_message(K.event("DemonstrationRecorded"), demo("b"), log_time=2.0)
    with open(damaged, "rb") as f:
        (chunk,) = make_reader(f).get_summary().chunk_indexes  # type: ignore[union-attr]
    data = bytearray(damaged.read_bytes())
    mid = chunk.chunk_start_offset + chunk.chunk_length // 2  # closed and indexed, its chunk corrupt
    data[mid : mid + 64] = bytes(64)
    damaged.write_bytes(bytes(data))
    (tmp_path / "c.mcap").write_bytes(b"junk")
    errors: list[tuple[str, str]] = []
    demos = load_demonstrations(tmp_path, on_error=lambda p, e: errors.append((p.name, str(e))))
    assert [d.episode_id for d in demos] == ["a"]
    assert {name for name, _ in errors} == {"b.mcap", "c.mcap"}
    assert "damaged" in dict(errors)["b.mcap"] and "not an MCAP file" in dict(errors)["c.mcap"]
