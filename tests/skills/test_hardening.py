"""Issue 11 on the skills side: impossible predictions refused, skills/train confined to the
recordings folder, forged or impossible demonstrations left out of training and retrain, and
corrupt files (recordings, model.npz, schema.yaml, skill.yaml, DEMOS.json) reported clearly."""

from __future__ import annotations

import io
import os
import shutil
import uuid
from collections.abc import Iterator
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from services.skills import plausibility
from services.skills.errors import SkillError
from services.skills.library import SkillLibrary, train_skill
from services.skills.rebuild import rebuild_library
from services.skills.recordings import scan_recordings
from services.skills.service import SkillsService
from services.skills.synthetic import make_skill_demos
from services.skills.tpkmp import Demonstration
from shared.bus import ENV_PORT, Bus, RemoteError, free_port
from shared.cli import main
from shared.eventlog import EpisodeWriter, read_messages
from shared.keys import Keys
from shared.messages import (
    DataReply,
    DemonstrationRecorded,
    Empty,
    NamedFrame,
    PredictReply,
    PredictRequest,
    RoleObject,
    SkillListReply,
    TrainRequest,
)
from shared.skill_schema import SchemaError

KEYS = Keys("arm0")
GOOD_FRAMES = [[0.55, 0.2, 0.05, 0.0, 0.0, 0.0, 1.0], [0.6, -0.1, 0.05, 0.0, 0.0, 0.0, 1.0]]


@pytest.fixture(scope="module")
def demos() -> list[Demonstration]:
    return make_skill_demos("grasp_and_place", 4, seed=1)[0]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory, demos: list[Demonstration]) -> Path:
    """A library holding one skill, trained once; tests copy it before breaking it."""
    lib = tmp_path_factory.mktemp("trained")
    train_skill(lib, "SkillGraspAndPlace", demos)
    return lib


def copy_library(src: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "skills"
    shutil.copytree(src, dst)
    return dst


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with redirect_stdout(out), redirect_stderr(err):
        code = main(list(argv))
    return code, out.getvalue(), err.getvalue()


def event_of(d: Demonstration, eid: str, pose: np.ndarray | None = None) -> DemonstrationRecorded:
    return DemonstrationRecorded(
        episode_id=eid,
        task="grasp_and_place",
        t=d.t,
        pose=d.pose if pose is None else pose,
        gripper=d.gripper,
        frames=[NamedFrame(name=n, pose=p) for n, p in zip(("box", "can"), d.frames, strict=True)],
    )


def write_episode(folder: Path, event: DemonstrationRecorded, source: str = "robot", t: float = 0.0) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{event.episode_id}.mcap"
    with EpisodeWriter(path, episode={"episode_id": event.episode_id, "kind": "demonstration"}) as w:
        w.write_message(KEYS.event(event.TYPE), event, source=source, log_time=1000.0 + t)
    return path


# -- skills/predict refuses impossible input (issue 11, 3) ----------------------------------------


class _NoBus:
    """Just what SkillsService needs to be called directly (handlers are plain methods)."""

    keys = KEYS

    def queryable(self, *_a: Any, **_k: Any) -> None:
        return None

    def emit(self, _event: Any) -> None:
        return None


def _predict(frames: list[list[float]], duration: float | None = None) -> PredictRequest:
    # model_construct: the handler must hold even for what the wire's validation would let through
    return PredictRequest.model_construct(
        skill="SkillGraspAndPlace",
        objects=[
            RoleObject.model_construct(role=r, name=f"o{i}", object_class="", pose=np.array(p, dtype=float))
            for i, (r, p) in enumerate(zip(("object_1", "object_2"), frames, strict=True))
        ],
        n_points=None,
        duration=duration,
    )


def _scaled_quat(frames: list[list[float]], i: int, norm: float) -> list[list[float]]:
    out = [list(f) for f in frames]
    q = np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)]) * norm
    out[i][3:7] = q.tolist()
    return out


BAD_PREDICTIONS = [
    ("position 1e300", [[1e300, 0.2, 0.05, 0, 0, 0, 1], GOOD_FRAMES[1]], None, "from the robot base"),
    ("position -1e300 z", [GOOD_FRAMES[0], [0.6, -0.1, -1e300, 0, 0, 0, 1]], None, "from the robot base"),
    ("NaN", [[float("nan"), 0.2, 0.05, 0, 0, 0, 1], GOOD_FRAMES[1]], None, "NaN or inf"),
    ("inf", [GOOD_FRAMES[0], [0.6, float("inf"), 0.05, 0, 0, 0, 1]], None, "NaN or inf"),
    ("quaternion norm 1.01", _scaled_quat(GOOD_FRAMES, 0, 1.01), None, "norm 1.01"),
    ("quaternion norm 0.5", _scaled_quat(GOOD_FRAMES, 1, 0.5), None, "norm 0.5"),
    ("duration 1e9", GOOD_FRAMES, 1e9, "longer than the 300 s"),
    ("duration 0", GOOD_FRAMES, 0.0, "positive"),
    ("duration -3", GOOD_FRAMES, -3.0, "positive"),
    ("duration inf", GOOD_FRAMES, float("inf"), "finite"),
]


@pytest.mark.parametrize(
    ("case", "frames", "duration", "reason"), BAD_PREDICTIONS, ids=[c[0] for c in BAD_PREDICTIONS]
)
def test_predict_handler_refuses_impossible_frames_and_durations(
    trained: Path, case: str, frames: list[list[float]], duration: float | None, reason: str
) -> None:
    service = SkillsService(_NoBus(), SkillLibrary(trained))  # type: ignore[arg-type]
    reply = service._predict(_predict(frames, duration))
    assert isinstance(reply, PredictReply)
    assert reply.ok is False and reply.trajectory is None, case
    assert reason in (reply.error or ""), (case, reply.error)


def test_near_unit_quaternions_are_normalised_and_predict_as_unit_ones(trained: Path) -> None:
    service = SkillsService(_NoBus(), SkillLibrary(trained))  # type: ignore[arg-type]
    unit = service._predict(_predict(_scaled_quat(GOOD_FRAMES, 0, 1.0)))
    near = service._predict(_predict(_scaled_quat(GOOD_FRAMES, 0, 1.0 + 5e-4)))
    assert isinstance(unit, PredictReply) and isinstance(near, PredictReply)
    assert unit.ok and near.ok, (unit.error, near.error)
    assert unit.trajectory is not None and near.trajectory is not None
    assert np.max(np.abs(unit.trajectory.pose - near.trajectory.pose)) < 1e-12
    slow = service._predict(_predict(GOOD_FRAMES, 300.0))  # the limit itself is allowed
    assert isinstance(slow, PredictReply) and slow.ok and slow.trajectory is not None
    assert slow.trajectory.t[-1] == pytest.approx(300.0)


@pytest.fixture()
def live_service(
    trained: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> Iterator[tuple[Bus, Path]]:
    """The skills service in this process on a private Zenoh port, and a caller's bus."""
    monkeypatch.setenv(ENV_PORT, str(free_port()))
    rid = "h" + uuid.uuid4().hex[:8]
    recordings = tmp_path / "recordings"
    recordings.mkdir()
    with Bus("skills", rid) as sbus, Bus("cli", rid, liveliness=False, status_period=None) as caller:
        SkillsService(sbus, SkillLibrary(copy_library(trained, tmp_path)), recordings)
        assert caller.wait_alive("skills", timeout=20)
        yield caller, recordings


def test_predict_over_the_bus_refuses_with_reasons(live_service: tuple[Bus, Path]) -> None:
    bus, _ = live_service
    good = bus.get(bus.keys.skills_predict, _predict(GOOD_FRAMES), PredictReply, timeout=30)
    assert good.ok and good.trajectory is not None
    for case, frames, duration, reason in BAD_PREDICTIONS:
        with pytest.raises(RemoteError) as exc:
            bus.get(bus.keys.skills_predict, _predict(frames, duration), PredictReply, timeout=30)
        text = str(exc.value)
        # NaN/inf and durations <= 0 are refused by the message's own validation before the handler
        wire = {"NaN": "NaN or inf", "inf": "NaN or inf", "duration 0": "greater than 0"}
        wire |= {"duration -3": "greater than 0", "duration inf": "finite"}
        assert reason in text or wire.get(case, "\0") in text, (case, text)


# -- skills/train reads only inside the recordings folder (issue 11, 7) -------------------------


def test_train_reads_only_inside_the_recordings_folder(
    live_service: tuple[Bus, Path], demos: list[Demonstration], tmp_path: Path
) -> None:
    bus, recordings = live_service
    for i, d in enumerate(demos):
        write_episode(recordings / "demos", event_of(d, f"in-{i}"), t=i)
    outside = tmp_path / "outside"
    for i, d in enumerate(demos):
        write_episode(outside, event_of(d, f"out-{i}"), t=i)
    (recordings / "link.mcap").symlink_to(outside / "out-0.mcap")
    (recordings / "linkdir").symlink_to(outside, target_is_directory=True)
    refused = [
        ["/"],
        [str(outside / "out-0.mcap")],
        ["../outside/out-1.mcap"],
        ["demos/../../outside"],
        ["link.mcap"],
        ["linkdir"],
        ["linkdir/out-2.mcap"],
    ]
    for episodes in refused:
        req = TrainRequest(name="SkillEscape", episodes=episodes)
        with pytest.raises(RemoteError) as exc:
            bus.get(bus.keys.skills_train, req, DataReply, timeout=60)
        assert "outside the recordings folder" in str(exc.value), (episodes, str(exc.value))
    ok = bus.get(
        bus.keys.skills_train, TrainRequest(name="SkillInside", episodes=["demos"]), DataReply, timeout=120
    )
    assert ok.data["n_demos"] == 4
    by_id = bus.get(
        bus.keys.skills_train,
        TrainRequest(name="SkillById", episodes=["in-0", "in-1", "in-2"]),
        DataReply,
        timeout=120,
    )
    assert by_id.data["n_demos"] == 3
    with pytest.raises(RemoteError, match="out-0"):  # an id whose file is only reachable through a link
        bus.get(
            bus.keys.skills_train, TrainRequest(name="SkillOut", episodes=["out-0"]), DataReply, timeout=60
        )


# -- the loader of train/retrain distrusts what it reads (issue 11, 7 and 11) ----------------------


def test_forged_and_impossible_demonstrations_are_rejected_with_reasons(
    demos: list[Demonstration], tmp_path: Path
) -> None:
    rec = tmp_path / "recordings"
    for i, d in enumerate(demos[:3]):
        write_episode(rec, event_of(d, f"good-{i}"), t=i)
    d = demos[3]
    below = d.pose.copy()
    below[:, 2] -= 1.0  # the forged demonstration of the issue: 1 m below the table
    write_episode(rec, event_of(d, "below", pose=below), t=10)
    write_episode(rec, event_of(d, "forged"), source="perception", t=11)  # plausible, wrong sender
    fast = d.pose.copy()
    fast[len(fast) // 2 :, 0] += 0.5  # a 0.5 m jump between two samples
    write_episode(rec, event_of(d, "jump", pose=fast), t=12)
    far = d.pose.copy()
    far[:, 1] += 3.0
    write_episode(rec, event_of(d, "far", pose=far), t=13)
    scan = scan_recordings(rec)
    assert [e.episode_id for e in scan.events] == ["good-0", "good-1", "good-2"]
    assert set(scan.rejected) == {"below", "forged", "jump", "far"}
    assert "below the table" in scan.rejected["below"]
    assert "source is 'perception'" in scan.rejected["forged"]
    assert "m/s" in scan.rejected["jump"]
    assert "from the robot base" in scan.rejected["far"]
    # retrain (one skill per task without SkillTrained): trained from the three good ones only
    report = rebuild_library(rec, tmp_path / "lib")
    assert report.trained == ["SkillGraspAndPlace"] and not report.failed
    assert report.details["SkillGraspAndPlace"]["n_demos"] == 3
    assert {w for w, _ in report.skipped} == {
        "episode below",
        "episode forged",
        "episode jump",
        "episode far",
    }
    assert any("SKIPPED  episode below" in line for line in report.lines())
    # and the command line trains from the good ones, naming the others
    code, out, err = run_cli(
        "skills", "train", "--from", str(rec), "--name", "SkillG", "--library", str(tmp_path / "l2")
    )
    assert code == 0, err
    assert "from 3 demonstration(s)" in out
    assert "rejected the demonstration of episode below" in err and "not the robot" in err


def test_train_from_a_folder_with_corrupt_files_skips_them_and_says_why(
    demos: list[Demonstration], tmp_path: Path
) -> None:
    rec = tmp_path / "recordings"
    paths = [write_episode(rec, event_of(d, f"ep-{i}"), t=i) for i, d in enumerate(demos)]
    raw = bytearray(paths[1].read_bytes())
    for i in range(200, 264):  # inside the first (zstd) chunk's compressed data
        raw[i] ^= 0xFF
    paths[1].write_bytes(bytes(raw))
    with pytest.raises(Exception):  # noqa: B017, PT011 - precondition: the file really is unreadable
        list(read_messages(paths[1]))
    (rec / "garbage.mcap").write_bytes(os.urandom(3000))
    (rec / "empty.mcap").write_bytes(b"")
    code, out, err = run_cli(
        "skills", "train", "--from", str(rec), "--name", "SkillFromRest", "--library", str(tmp_path / "lib")
    )
    assert code == 0, err
    assert "Traceback" not in err
    assert "from 3 demonstration(s)" in out
    assert f"skipped {paths[1]}" in err and "cannot be read" in err
    lib_demos = SkillLibrary(tmp_path / "lib").load("SkillFromRest").info["demonstrations"]
    assert [x["episode_id"] for x in lib_demos] == ["ep-0", "ep-2", "ep-3"]
    report = rebuild_library(rec, tmp_path / "lib2")  # retrain goes on past it too
    assert report.details["SkillGraspAndPlace"]["n_demos"] == 3
    assert str(paths[1]) in [w for w, _ in report.skipped]
    # nothing usable at all: a clear error, not a traceback
    only_bad = tmp_path / "only-bad"
    only_bad.mkdir()
    shutil.copy(paths[1], only_bad / "bad.mcap")
    code, _, err = run_cli(
        "skills", "train", "--from", str(only_bad), "--name", "SkillNone", "--library", str(tmp_path / "l3")
    )
    assert code == 1 and "Traceback" not in err
    assert "no DemonstrationRecorded event to train on" in err and "cannot be read" in err


# -- corrupt skill files: listed as broken, loading gives a clear error (issue 11) ----------------


def _truncate_npz(d: Path) -> None:
    raw = (d / "model.npz").read_bytes()
    (d / "model.npz").write_bytes(raw[: len(raw) // 2])


def _truncate_npz_of_an_unchecksummed_skill(d: Path) -> None:
    """A skill.yaml without model_sha256 (written before checksums): only the zip can tell."""
    info = yaml.safe_load((d / "skill.yaml").read_text())
    info.pop("model_sha256")
    (d / "skill.yaml").write_text(yaml.safe_dump(info))
    _truncate_npz(d)


def _npz_lacking_arrays(d: Path) -> None:
    buf = io.BytesIO()
    np.savez(buf, format=np.array([1]), n_frames=np.array([2]), duration=np.array([5.0]))
    (d / "model.npz").write_bytes(buf.getvalue())
    info = yaml.safe_load((d / "skill.yaml").read_text())
    info.pop("model_sha256")
    (d / "skill.yaml").write_text(yaml.safe_dump(info))


def _write(name: str, data: bytes) -> Any:
    return lambda d: (d / name).write_bytes(data)


def _edit_info(key: str, value: Any) -> Any:
    def edit(d: Path) -> None:
        info = yaml.safe_load((d / "skill.yaml").read_text())
        info[key] = value
        (d / "skill.yaml").write_text(yaml.safe_dump(info))

    return edit


CORRUPTIONS = [
    ("truncated model.npz", _truncate_npz, "checksum"),
    ("truncated model.npz, no checksum", _truncate_npz_of_an_unchecksummed_skill, "corrupt or truncated"),
    ("model.npz lacking arrays", _npz_lacking_arrays, "lacks array"),
    ("model.npz missing", lambda d: (d / "model.npz").unlink(), "missing model.npz"),
    ("schema.yaml deeply nested", _write("schema.yaml", b"[" * 20000 + b"]" * 20000), "nested too deeply"),
    ("schema.yaml invalid YAML", _write("schema.yaml", b"action_name: [Skill\n  : :"), "YAML"),
    ("schema.yaml not UTF-8", _write("schema.yaml", b"\xff\xfe\x00action_name"), "UTF-8"),
    ("schema.yaml wrong fields", _write("schema.yaml", b"action_name: SkillGraspAndPlace\n"), "explanation"),
    (
        "skill.yaml deeply nested",
        _write("skill.yaml", b"a: " + b"[" * 20000 + b"]" * 20000),
        "nested too deeply",
    ),
    ("skill.yaml not a mapping", _write("skill.yaml", b"- 1\n- 2\n"), "must be a mapping"),
    ("skill.yaml frames not a list", _edit_info("frames", 5), "'frames' must be a list"),
    ("skill.yaml hyperparameters not a mapping", _edit_info("hyperparameters", [1]), "'hyperparameters'"),
    (
        "skill.yaml hyperparameter of the wrong type",
        _edit_info("hyperparameters", {"n_points": "many"}),
        "n_points",
    ),
]


@pytest.mark.parametrize(("case", "corrupt", "reason"), CORRUPTIONS, ids=[c[0] for c in CORRUPTIONS])
def test_a_corrupt_skill_is_listed_broken_and_loading_it_is_a_clear_error(
    trained: Path, tmp_path: Path, case: str, corrupt: Any, reason: str
) -> None:
    lib_path = copy_library(trained, tmp_path)
    corrupt(lib_path / "SkillGraspAndPlace")
    lib = SkillLibrary(lib_path)
    items = lib.list()
    assert [i["name"] for i in items] == ["SkillGraspAndPlace"], case
    assert reason in items[0].get("error", ""), (case, items)
    assert reason in (lib.verify()["SkillGraspAndPlace"] or ""), case
    with pytest.raises((SkillError, SchemaError)):
        lib.load("SkillGraspAndPlace")
    code, out, _ = run_cli("skills", "list", "--library", str(lib_path))
    assert code == 0 and "SkillGraspAndPlace: BROKEN" in out and reason in out, (case, out)
    frames = tmp_path / "frames.json"
    frames.write_text(
        '{"frames": [{"name": "a", "pose": [0.55, 0.2, 0.05, 0, 0, 0, 1]},'
        ' {"name": "b", "pose": [0.6, -0.1, 0.05, 0, 0, 0, 1]}]}'
    )
    for argv in (("predict", "SkillGraspAndPlace", "--frames", str(frames)), ("show", "SkillGraspAndPlace")):
        code, _, err = run_cli("skills", *argv, "--library", str(lib_path))
        assert code == 1 and err.startswith("error:") and "Traceback" not in err, (case, argv, err)
    # over the bus too: skills/list names the broken skill and why, and offers it as no skill
    listed = SkillsService(_NoBus(), SkillLibrary(lib_path))._list(Empty())  # type: ignore[arg-type]
    assert isinstance(listed, SkillListReply) and listed.skills == [], case
    assert [b.name for b in listed.broken] == ["SkillGraspAndPlace"], case
    assert reason in listed.broken[0].error, (case, listed.broken)


def test_an_intact_skill_verifies(trained: Path) -> None:
    lib = SkillLibrary(trained)
    assert lib.verify() == {"SkillGraspAndPlace": None}
    assert "error" not in lib.list()[0]


def test_deeply_nested_demos_and_frames_json_are_clear_errors(tmp_path: Path, trained: Path) -> None:
    deep = tmp_path / "deep.json"
    deep.write_text('{"demos": ' + "[" * 100000 + "]" * 100000 + "}")
    code, _, err = run_cli(
        "skills", "train", "--demos", str(deep), "--name", "SkillDeep", "--library", str(tmp_path)
    )
    assert code == 1 and "nested too deeply" in err and "Traceback" not in err, err
    code, _, err = run_cli(
        "skills", "predict", "SkillGraspAndPlace", "--frames", str(deep), "--library", str(trained)
    )
    assert code == 1 and "nested too deeply" in err, err
    ragged = tmp_path / "ragged.json"
    ragged.write_text('{"frames": [{"pose": ' + "[" * 500 + "1" + "]" * 500 + "}]}")
    code, _, err = run_cli(
        "skills", "predict", "SkillGraspAndPlace", "--frames", str(ragged), "--library", str(trained)
    )
    assert code == 1 and err.startswith("error:"), err


def test_the_table_height_is_the_robots() -> None:
    from services.sim.world import TABLE_Z

    assert plausibility.TABLE_Z == TABLE_Z


def test_demonstrations_the_robot_records_are_plausible(demos: list[Demonstration]) -> None:
    """The synthetic demonstrations (the engine's reference scenes) pass, so the checks are not too tight."""
    for d in demos:
        assert plausibility.demonstration_problem(d.t, d.pose, d.frames, d.gripper) is None
