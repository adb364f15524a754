"""The command-line habits every ``skillweave`` command shares (issue 17), as a user meets them.

``--version``; ``-v``/``-q`` after the verb as before it; httpx request lines and library
notices only with ``-v``; a missing library folder is an error (exit 1, one line on stderr);
errors on stderr; progress bars on stderr only when it is a terminal (a pty here) with stdout
unchanged; ``eval`` and the demo keep the camera calibration in the user's data folder, not in
a ``calibration/`` of the current folder. Real processes where the process boundary is the
point (exit codes, streams, ttys), :func:`shared.cli.main` in-process elsewhere.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import pty
import re
import subprocess
import sys
import threading
import tomllib
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from shared import cli, config
from shared.cli import build_parser, main
from tests.agent.standin_server import StandInServer, content_answer, tool_calls_answer

REPO = Path(__file__).resolve().parents[2]
AGENT_SKILLS = REPO / "tests" / "agent" / "skills"
ANSI = re.compile(r"\x1b\[[0-9;?]*[A-Za-z]")

SCENE = {
    "objects": [
        {
            "name": "cracker_box",
            "object_class": "cracker_box",
            "pose": [0.5, 0.1, 0.0, 0, 0, 0, 1],
            "size": [0.07, 0.16, 0.21],
            "confidence": 0.95,
        },
        {
            "name": "master_chef_can",
            "object_class": "master_chef_can",
            "pose": [0.6, -0.1, 0.0, 0, 0, 0, 1],
            "size": [0.1, 0.1, 0.14],
            "confidence": 0.93,
        },
    ]
}
PLACE = {"object_to_grasp": "cracker_box", "object_to_place": "master_chef_can"}


def skillweave(*args: str, cwd: Path = REPO, **env: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "shared.cli", *args],
        cwd=cwd,
        env={**os.environ, "HF_HUB_OFFLINE": "1", **env},
        capture_output=True,
        text=True,
        timeout=300,
    )


def on_a_terminal(*args: str, cwd: Path = REPO, timeout: float = 300) -> tuple[int, str, str]:
    """Run ``skillweave ARGS`` with stderr on a pseudo-terminal (a person's screen) and stdout on
    a pipe (a script reading it); returns (exit code, stdout, what the terminal showed)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(
        [sys.executable, "-m", "shared.cli", *args],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=slave,
        # PYTHONPATH: this checkout's code, also when run from another folder
        env={**os.environ, "HF_HUB_OFFLINE": "1", "TERM": "xterm", "COLUMNS": "120", "PYTHONPATH": str(REPO)},
    )
    os.close(slave)
    screen = bytearray()

    def drain() -> None:  # a full pty would block the writer
        while True:
            try:
                chunk = os.read(master, 65536)
            except OSError:  # EIO: the child closed its end
                break
            if not chunk:
                break
            screen.extend(chunk)

    reader = threading.Thread(target=drain, daemon=True)
    reader.start()
    assert proc.stdout is not None
    out = proc.stdout.read()
    code = proc.wait(timeout=timeout)
    reader.join(10)
    os.close(master)
    return code, out.decode(), screen.decode(errors="replace")


@pytest.fixture
def fresh_logging() -> Iterator[None]:
    """main() configures the process's logging; put it back for the tests after this one."""
    root = logging.getLogger()
    noisy = getattr(cli, "NOISY_LOGGERS", ("httpx", "OpenGL"))
    saved = (root.level, list(root.handlers), {n: logging.getLogger(n).level for n in noisy})
    yield
    root.setLevel(saved[0])
    root.handlers[:] = saved[1]
    for name, level in saved[2].items():
        logging.getLogger(name).setLevel(level)
    cli._quiet = False  # type: ignore[attr-defined]


@pytest.fixture(scope="module")
def demos_json(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from services.skills.demos import demos_to_data
    from services.skills.synthetic import make_skill_demos

    d = tmp_path_factory.mktemp("demos")
    demos, _ = make_skill_demos("grasp_and_place", 4, seed=1)
    (d / "demos.json").write_text(json.dumps(demos_to_data(demos)))
    return d / "demos.json"


# -- --version, -v/-q ----------------------------------------------------------------------------


def test_version_is_the_package_metadata(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0
    declared = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["version"]
    assert capsys.readouterr().out == f"skillweave {declared}\n"


@pytest.mark.parametrize(
    "argv",
    [
        ["skills", "list"],
        ["skills", "train", "--demos", "d.json", "--name", "SkillX"],
        ["robot", "teach", "insert_ring"],
        ["robot"],
        ["bus", "echo", "robot/state"],
        ["eval", "--skill", "insert_ring"],
        ["demo", "--quick"],
        ["say", "hello"],
        ["recordings", "list"],
    ],
)
def test_v_and_q_after_the_verb_mean_what_they_mean_before_it(argv: list[str]) -> None:
    parser = build_parser()
    for flag, attr in (("-v", "verbose"), ("-q", "quiet"), ("--verbose", "verbose"), ("--quiet", "quiet")):
        before = parser.parse_args([flag, *argv])
        after = parser.parse_args([*argv, flag])
        assert getattr(before, attr) is True and getattr(after, attr) is True, (flag, argv)
        other = "quiet" if attr == "verbose" else "verbose"
        assert getattr(before, other) is False and getattr(after, other) is False
        assert vars(before) == vars(after)  # nothing else differs either
    plain = parser.parse_args(argv)
    assert plain.verbose is False and plain.quiet is False


def test_v_before_and_q_after_the_verb_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["-v", "skills", "list", "-q"])
    assert stop.value.code == 2 and "exclude each other" in capsys.readouterr().err


def test_log_levels_follow_v_and_q_wherever_they_stand(tmp_path: Path, fresh_logging: None) -> None:
    lib = tmp_path / "lib"
    lib.mkdir()
    root, httpx, opengl = logging.getLogger(), logging.getLogger("httpx"), logging.getLogger("OpenGL")
    assert main(["skills", "list", "--library", str(lib)]) == 0
    assert root.level == logging.INFO and not httpx.isEnabledFor(logging.INFO)
    assert not logging.getLogger("OpenGL.acceleratesupport").isEnabledFor(logging.INFO)
    assert main(["skills", "list", "--library", str(lib), "-v"]) == 0
    assert (
        root.level == logging.DEBUG and httpx.isEnabledFor(logging.INFO) and opengl.isEnabledFor(logging.INFO)
    )
    assert not httpx.isEnabledFor(logging.DEBUG)  # their request lines, not their debug floods
    assert main(["skills", "list", "--library", str(lib), "-q"]) == 0
    assert root.level == logging.WARNING and not cli.progress_enabled()
    # one handler of ours, however often main() ran
    ours = [h for h in root.handlers if getattr(h, "_skillweave_handler", False)]
    assert len(ours) == 1


def test_httpx_request_lines_only_with_v(
    tmp_path: Path, fresh_logging: None, capsys: pytest.CaptureFixture[str]
) -> None:
    """`say` through an OpenAI-compatible server: httpx logs every request at INFO."""
    scene = tmp_path / "scene.json"
    scene.write_text(json.dumps(SCENE))
    server = StandInServer().start()
    try:
        argv = ["say", "put the cracker box on the can", "--scene", str(scene), "--skills", str(AGENT_SKILLS)]
        argv += ["--dry-run", "--backend", "openai", "--base-url", server.base_url, "--model", "standin"]
        server.script = [tool_calls_answer(("SkillGraspAndPlace", PLACE)), content_answer("done")]
        quiet = skillweave(*argv)
        assert quiet.returncode == 0, quiet.stderr
        assert "SkillGraspAndPlace" in quiet.stdout and len(server.requests) >= 1
        assert "HTTP Request" not in quiet.stderr and "httpx" not in quiet.stderr, quiet.stderr
        server.script = [tool_calls_answer(("SkillGraspAndPlace", PLACE)), content_answer("done")]
        n = len(server.requests)
        assert main([*argv, "-v"]) == 0
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if "httpx" in ln and "HTTP Request: POST" in ln]
        assert len(lines) == len(server.requests) - n >= 1, err
    finally:
        server.stop()


# -- a missing folder is an error ----------------------------------------------------------------


def test_skills_list_on_a_missing_library_exits_1_with_one_line(tmp_path: Path) -> None:
    missing = tmp_path / "nonexistent"
    r = skillweave("skills", "list", "--library", str(missing))
    assert r.returncode == 1, (r.stdout, r.stderr)
    assert r.stdout == ""
    assert r.stderr.splitlines() == [f"error: skill library {missing} does not exist"]


@pytest.mark.parametrize(
    "argv",
    [
        ["skills", "list"],
        ["skills", "list", "--json"],
        ["skills", "show", "SkillGraspAndPlace"],
        ["skills", "predict", "SkillGraspAndPlace", "--frames", "frames.json"],
        ["skills", "delete", "SkillGraspAndPlace"],
        ["skills", "combine", "--from", "SkillA:self.a", "--from", "SkillB:self.b"],
        ["skills", "check-compat", "SkillA:self.a", "SkillB:self.b"],
        ["skills", "serve"],
    ],
)
def test_every_command_reading_a_library_refuses_a_missing_one(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str], fresh_logging: None
) -> None:
    for bad, why in ((tmp_path / "nope", "does not exist"), (tmp_path / "file.txt", "is not a folder")):
        if why == "is not a folder":
            bad.write_text("not a library")
        assert main([*argv, "--library", str(bad)]) == 1
        out = capsys.readouterr()
        assert out.out == "" and len(out.err.splitlines()) == 1, out
        assert out.err.startswith("error: ") and f"skill library {bad} {why}" in out.err
        assert "Traceback" not in out.err
    assert not (tmp_path / "nope").exists()  # and nothing made it on the way


def test_an_empty_library_is_not_an_error(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["skills", "list", "--library", str(tmp_path)]) == 0
    assert capsys.readouterr().out == f"no skills in {tmp_path}\n"


# -- errors on stderr ----------------------------------------------------------------------------


class FakeRobotBus:
    """Stands in for the bus of `robot execute`: accepts the request, then reports its abort."""

    service = "cli-test"
    keys = SimpleNamespace(event=lambda name: name, robot_execute="robot/execute")

    def __init__(self) -> None:
        self.callbacks: dict[str, Any] = {}

    def __enter__(self) -> FakeRobotBus:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def subscribe(self, key: str, _type: Any, callback: Any) -> None:
        self.callbacks[key] = callback

    def get(self, _key: str, request: Any, _reply_type: Any) -> Any:
        from shared.messages import ExecuteReply, ExecutionAborted

        abort = ExecutionAborted(execution_id=request.execution_id, reason="e-stop pressed")
        threading.Timer(0.05, self.callbacks["ExecutionAborted"], args=(abort,)).start()
        return ExecuteReply(execution_id=request.execution_id)


def test_an_aborted_execution_is_an_error_on_stderr(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import numpy as np

    from services.robot import cli as robot_cli

    monkeypatch.setattr(robot_cli, "_connected", lambda _args: FakeRobotBus())
    traj = tmp_path / "t.json"
    traj.write_text(
        json.dumps({"t": [0.0, 1.0], "pose": np.tile([0.5, 0, 0.4, 0, 1, 0, 0], (2, 1)).tolist()})
    )
    assert main(["robot", "execute", str(traj)]) == 1
    out = capsys.readouterr()
    assert out.out.startswith("executing (execution ") and "aborted" not in out.out
    assert out.err.strip().splitlines()[-1] == "error: aborted: e-stop pressed"


def test_a_stopped_demo_says_so_on_stderr_and_keeps_calibration_out_of_the_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The demo's perception process inherits where the calibration is: the data folder."""
    from services.demo import main_job

    seen: dict[str, str | None] = {}

    def fail(self: Any, turns: Any, tasks: Any) -> None:
        seen["calibration"] = self.stack.env.get(config.ENV_CALIBRATION)
        raise main_job.DemoError("the robot did not come up")

    monkeypatch.setattr(main_job.DemoRun, "run", fail)
    monkeypatch.setenv(config.ENV_DATA, str(tmp_path / "data"))
    monkeypatch.setenv(config.ENV_CALIBRATION, "placeholder")  # so monkeypatch restores its absence
    monkeypatch.delenv(config.ENV_CALIBRATION)
    monkeypatch.chdir(tmp_path)
    assert main(["demo", "--quick", "--workdir", str(tmp_path / "run")]) == 1
    out = capsys.readouterr()
    assert "error: demo stopped: DemoError: the robot did not come up" in out.err.splitlines()
    assert "demo stopped" in out.out  # the progress line stays where it was
    assert seen["calibration"] == str(tmp_path / "data" / "calibration" / "scene_camera.yaml")
    assert not (tmp_path / "calibration").exists()


# -- the calibration folder ----------------------------------------------------------------------


def test_the_data_folder_and_calibration_resolve_in_one_place(monkeypatch: pytest.MonkeyPatch) -> None:
    for var in (config.ENV_DATA, config.ENV_CALIBRATION, "XDG_DATA_HOME"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", "/home/someone")
    assert config.data_dir() == Path("/home/someone/.local/share/skillweave")
    monkeypatch.setenv("XDG_DATA_HOME", "/xdg")
    assert config.calibration_file() == Path("/xdg/skillweave/calibration/scene_camera.yaml")
    monkeypatch.setenv(config.ENV_DATA, "/data")
    assert config.calibration_file() == Path("/data/calibration/scene_camera.yaml")
    monkeypatch.setenv(config.ENV_CALIBRATION, "/cal.yaml")
    assert config.calibration_file() == Path("/cal.yaml")
    assert config.calibration_file("given.yaml") == Path("given.yaml")


@pytest.mark.parametrize("skill", ["grasp_and_place", "grasp_and_insert"])
def test_eval_reads_and_makes_its_calibration_in_the_data_folder(
    skill: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """Before: ``SimBench(calibration=None)``, i.e. ``./calibration/scene_camera.yaml`` of
    wherever eval ran, made there on first use. The bench is stopped where it would start."""
    from services.demo import inproc

    given: list[Path | None] = []

    class Bench:
        def __init__(self, objects: Any, perception: bool = True, calibration: Path | None = None) -> None:
            given.append(calibration)
            raise inproc.EvalError("stopped before the simulation")

    monkeypatch.setattr(inproc, "SimBench", Bench)
    monkeypatch.setenv(config.ENV_DATA, str(tmp_path / "data"))
    monkeypatch.delenv(config.ENV_CALIBRATION, raising=False)
    monkeypatch.chdir(tmp_path)
    assert main(["eval", "--skill", skill, "--episodes", "1"]) == 2
    want = tmp_path / "data" / "calibration" / "scene_camera.yaml"
    assert given == [want]
    err = capsys.readouterr().err
    assert f"camera calibration: {want} (not there yet" in err  # says where
    assert "error: stopped before the simulation" in err
    assert main(["eval", "--skill", skill, "--episodes", "1", "--calibration", "mine.yaml"]) == 2
    assert given[-1] == Path("mine.yaml")
    assert not (tmp_path / "calibration").exists()


# -- progress bars -------------------------------------------------------------------------------


def test_training_draws_a_bar_on_a_terminal_and_none_in_a_pipe(demos_json: Path, tmp_path: Path) -> None:
    code, out, screen = on_a_terminal(
        "skills", "train", "--demos", str(demos_json), "--name", "SkillTty", "--library", str(tmp_path / "a")
    )
    assert code == 0, screen
    assert re.fullmatch(r"trained SkillTty from 4 demonstration\(s\), .* -> \S+/SkillTty\n", out), out
    text = ANSI.sub("", screen)
    assert "SkillTty: fitting 4 demonstration(s)" in text and "2/2" in text, text
    assert "\x1b[" in screen  # drawn, with the terminal's controls
    piped = skillweave(
        "skills", "train", "--demos", str(demos_json), "--name", "SkillTty", "--library", str(tmp_path / "b")
    )
    assert piped.returncode == 0
    assert piped.stdout.replace("/b/", "/a/").split(" in ")[0] == out.split(" in ")[0]
    assert piped.stderr == "" and "\r" not in piped.stdout  # no bar, no carriage returns


@pytest.mark.slow  # one short eval: a demonstration and an episode in the simulator (~15 s)
def test_eval_counts_its_demonstrations_and_episodes_on_a_terminal(tmp_path: Path) -> None:
    argv = ["eval", "--skill", "grasp_and_place", "--episodes", "2", "--demos", "1", "--no-perception"]
    code, out, screen = on_a_terminal(*argv, "--seed", "5", cwd=tmp_path)
    assert code == 0, screen[-3000:]
    assert out.startswith("SkillGraspAndPlace (grasp_and_place): ") and "\x1b" not in out, out
    text = ANSI.sub("", screen)
    assert "eval grasp_and_place" in text and "3/3" in text, text[-3000:]  # 1 demonstration + 2 episodes
    assert "episode 2/2:" in text  # the plain lines are still there, above the bar
    assert not (tmp_path / "calibration").exists()


def test_the_bar_counts_the_lines_that_finish_a_step(capsys: pytest.CaptureFixture[str]) -> None:
    """eval's episode lines come from the real formatter; the demo's lines are a run's own."""
    from services.demo import cli as demo_cli
    from services.demo.evaluate import EvalReport, _run_episodes
    from services.demo.inproc import EpisodeResult

    bar = cli.Progress(5, "test", to="stdout")
    say = demo_cli.stepper(bar, demo_cli.EVAL_STEP)
    say("  demonstration 1/2 of grasp_and_place: ok (lifted 205 mm)")
    say("  demonstration 2/2 of grasp_and_place: FAILED (dropped)")  # taught again: no step
    say("  demonstration scene 3: perception did not find ['can']; new scene")
    results = [
        EpisodeResult(i, ok, "success" if ok else "dropped", "box on the can", seconds=1.0)
        for i, ok in enumerate((True, False))
    ]
    report = EvalReport("SkillGraspAndPlace", "grasp_and_place", 2, 1, 0, False)
    _run_episodes(report, 2, lambda i: results[i], say)
    assert bar.done == 3 and not bar.drawn
    assert capsys.readouterr().out.count("\n") == 5  # every line printed as before
    demo = cli.Progress(demo_cli.demo_steps(True), "demo")
    step = demo_cli.stepper(demo, demo_cli.DEMO_STEP)
    for line in (
        "[08:13:55] starting the stack (robot id demo31134a, bus port 52143, workdir /tmp/qdemo)",
        "[08:14:00]   recorder is up (5 s)",
        "[08:14:26] teaching grasp_and_place: 4 simulated kinesthetic demonstrations with perception",
        "[08:14:36]   demonstration 1 of grasp_and_place: ok (lifted 204 mm, on the can)",
        "[08:14:36]   demonstration - of grasp_and_place: FAILED (dropped)",
        "[08:15:06]   trained SkillGraspAndPlace from 4 demonstrations",
        "[08:15:06] turn 1/3: 'place the cracker box on the coffee can'",
    ):
        step(line)
    assert demo.done == 3 and demo.total == 6 + 4 + 3  # services, demonstrations, turns


def test_progress_is_plain_lines_without_a_terminal(capsys: pytest.CaptureFixture[str]) -> None:
    with cli.Progress(2, "x", to="stderr") as bar:
        bar.line("one")
        bar.advance()
        bar.line("two")
        bar.advance()
        assert not bar.drawn
    out = capsys.readouterr()
    assert out.err == "one\ntwo\n" and out.out == ""


def test_parse_only_is_unchanged_by_the_habits() -> None:
    """The shared options keep their meaning (robot id, zenoh config) next to -v/-q."""
    args = build_parser().parse_args(["--robot-id", "r9", "skills", "list", "-v", "--library", "x"])
    assert isinstance(args, argparse.Namespace)
    assert (args.robot_id, args.verbose, args.library) == ("r9", True, "x")
