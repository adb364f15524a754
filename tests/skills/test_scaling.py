"""Issue 16: the KMP solved by Kalman smoothing equals the dense solve, training scales with N,
repeated timestamps of real recordings are merged, and a loaded skill stays in memory."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from services.skills import plausibility
from services.skills.demos import demos_from_data, demos_to_data
from services.skills.errors import DemonstrationError, UnknownSkillError
from services.skills.kmp import KMP
from services.skills.library import SkillLibrary, predict_skill, store, train_skill
from services.skills.synthetic import make_skill_demos, random_object_pose
from services.skills.tpkmp import TPKMP, Demonstration, FrameModel
from shared.geometry import matrix_to_pose


def _random_database(N: int, seed: int, scale: float = 1e-3) -> tuple[np.ndarray, ...]:
    """N reference points of O = 10 outputs: a random walk with full, random covariances whose
    size varies over four decades (what GMR gives, near-identical demonstrations included)."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, N)
    mu = np.cumsum(rng.normal(size=(N, 10)), axis=0) * 0.05
    A = rng.normal(size=(N, 10, 10))
    sigma = scale * (A @ np.swapaxes(A, 1, 2) / 10 + np.eye(10) * 10 ** rng.uniform(-4, 0, size=(N, 1, 1)))
    return s, mu, sigma


def _assert_same(a: KMP, b: KMP, q: np.ndarray) -> None:
    assert np.max(np.abs(a.ref_mean_ - b.ref_mean_)) < 1e-6
    assert np.max(np.abs(a.ref_cov_ - b.ref_cov_)) < 1e-6 * np.max(np.abs(b.ref_cov_))
    assert np.max(np.abs(a.alpha_ - b.alpha_)) < 1e-6 * np.max(np.abs(b.alpha_))
    ma, ca = a.predict(q)
    mb, cb = b.predict(q)
    assert ca is not None and cb is not None
    assert np.max(np.abs(ma - mb)) < 1e-6
    assert np.max(np.abs(ca - cb)) < 1e-6 * np.max(np.abs(cb))


@pytest.mark.parametrize("seed, scale, lam_c", [(0, 1e-3, None), (1, 1e-6, None), (2, 1e-3, 0.5)])
def test_markov_solve_equals_the_dense_solve_on_random_databases(seed, scale, lam_c):
    s, mu, sigma = _random_database(60, seed, scale)
    q = np.random.default_rng(seed + 10).uniform(-0.1, 1.1, 37)  # off the grid, and outside [0, 1]
    fast = KMP(lam_c=lam_c).fit(s, mu, sigma)
    dense = KMP(lam_c=lam_c, solver="dense").fit(s, mu, sigma)
    assert fast.markov_ and not dense.markov_
    _assert_same(fast, dense, q)
    # unsorted inputs with a repeated one (a via-point joins the database) are the same problem
    order = np.random.default_rng(seed).permutation(60)
    s2, mu2, sig2 = (
        np.append(s[order], s[5]),
        np.vstack([mu[order], mu[5:6] + 0.01]),
        np.vstack([sigma[order], sigma[5:6]]),
    )
    _assert_same(KMP().fit(s2, mu2, sig2), KMP(solver="dense").fit(s2, mu2, sig2), q)


def test_markov_solve_equals_the_dense_solve_on_a_real_skill(grasp_place, rng):
    """Every frame of a trained skill refitted densely: the fused prediction is the same."""
    dense_frames = [
        FrameModel(kmp=KMP(solver="dense").fit(f.kmp.s_, f.kmp.mu_, f.kmp.sigma_), name=f.name)
        for f in grasp_place.frames_
    ]
    dense = TPKMP.from_frames(dense_frames, grasp_place.duration_)
    for a, b in zip(grasp_place.frames_, dense_frames, strict=True):
        _assert_same(a.kmp, b.kmp, np.linspace(0.0, 1.0, 77))
    frames = np.stack(
        [matrix_to_pose(random_object_pose(rng, c)) for c in ((0.55, 0.25, 0.05), (0.55, -0.25, 0.05))]
    )
    for n_points in (None, 90):
        pa, pb = grasp_place.predict(frames, n_points=n_points), dense.predict(frames, n_points=n_points)
        assert np.max(np.abs(pa.mean - pb.mean)) < 1e-6
        assert np.max(np.abs(pa.cov - pb.cov)) < 1e-6 * np.max(np.abs(pb.cov))


def test_training_at_n_1000_is_linear_not_cubic():
    """N = 1000, O = 10: the dense (10 000)² factorisation took 19 s here (38 s for a 2-frame
    skill), the smoother ~0.3 s; 15 s leaves room for a loaded machine and still fails dense."""
    s, mu, sigma = _random_database(1000, 3)
    t0 = time.process_time()
    kmp = KMP().fit(s, mu, sigma)
    cpu = time.process_time() - t0
    assert cpu < 15.0, f"KMP training at N = 1000 took {cpu:.1f} s of CPU"
    # and it is the solution: the residual of (K + λΣ) α = μ is at the rounding floor
    K = kmp.kernel_(s, s)
    resid = mu - K @ kmp.alpha_ - 0.1 * np.einsum("nij,nj->ni", sigma, kmp.alpha_)
    assert np.max(np.abs(resid)) < 1e-9


# -- repeated timestamps (issue 13, "real data as it comes") ------------------------------------


def _with_repeats(d: Demonstration) -> tuple[np.ndarray, list[int]]:
    """The demonstration's times with runs of repeated stamps, and the samples that repeat."""
    t = d.t.copy()
    repeats = [5, 40, 41, 42, 300]
    for i in repeats:
        t[i] = t[i - 1]
    return t, repeats


def test_repeated_timestamps_are_merged_keeping_the_first_sample(grasp_place_demos):
    d = grasp_place_demos[0][0]
    t, repeats = _with_repeats(d)
    merged = Demonstration.create(t, d.pose, d.frames, d.gripper)
    assert merged.repeated_samples == len(repeats)
    keep = np.setdiff1d(np.arange(len(t)), repeats)
    assert np.array_equal(merged.t, t[keep]) and np.all(np.diff(merged.t) > 0)
    assert np.array_equal(merged.pose, d.pose[keep]) and np.array_equal(merged.gripper, d.gripper[keep])
    assert plausibility.demonstration_problem(t, d.pose, d.frames, d.gripper) is None
    # a skill trained on recordings with repeats is the one trained without the repeated samples
    demos = grasp_place_demos[0]
    with_rep = [Demonstration.create(*(_with_repeats(x)[0], x.pose, x.frames, x.gripper)) for x in demos]
    without = [Demonstration.create(x.t[keep], x.pose[keep], x.frames, x.gripper[keep]) for x in demos]
    frames = demos[0].frames
    a = TPKMP(n_points=60).fit(with_rep).predict(frames)
    b = TPKMP(n_points=60).fit(without).predict(frames)
    assert np.max(np.abs(a.mean - b.mean)) < 1e-9


def test_time_that_goes_back_names_the_demonstration_and_the_sample(grasp_place_demos):
    demos = grasp_place_demos[0][:2]
    data = demos_to_data(demos)
    data["demos"][1]["t"][7] = data["demos"][1]["t"][5]  # 7 is before 6: time goes back at 7
    with pytest.raises(DemonstrationError, match=r"demonstration 1: 't' goes back at sample 7 "):
        demos_from_data(data, source="demos.json")
    d = demos[1]
    t = d.t.copy()
    t[7] = t[5]
    assert plausibility.demonstration_problem(t, d.pose, d.frames, d.gripper) == "time goes back at sample 7"
    with pytest.raises(DemonstrationError, match="every sample has the same time"):
        Demonstration.create(np.zeros(3), d.pose[:3], d.frames, d.gripper[:3])


def test_skills_train_accepts_repeated_timestamps_and_says_how_many(tmp_path, grasp_place_demos):
    import subprocess
    import sys

    root = Path(__file__).resolve().parents[2]
    data = demos_to_data(grasp_place_demos[0])
    for item in data["demos"][:2]:
        item["t"][10] = item["t"][9]
        item["t"][11] = item["t"][9]
    (tmp_path / "demos.json").write_text(json.dumps(data))
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "shared.cli",
            "skills",
            "train",
            "--name",
            "SkillGraspAndPlace",
            "--demos",
            "demos.json",
        ]
        + ["--library", "lib", "--json"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={"PYTHONPATH": str(root), "PATH": "/usr/bin:/bin"},
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["ok"] and out["repeated_samples_merged"] == 4
    assert "demonstration 0: 2 sample(s) repeated the previous timestamp" in r.stderr
    assert "demonstration 1: 2 sample(s)" in r.stderr and "demonstration 2" not in r.stderr


# -- a loaded skill stays in memory ----------------------------------------------------------------


@pytest.fixture()
def reads(monkeypatch) -> list[Path]:
    """Every model.npz the library reads, in order."""
    seen: list[Path] = []
    real = store.read_model_bytes

    def counting(path: Path) -> bytes:
        seen.append(path)
        return real(path)

    monkeypatch.setattr(store, "read_model_bytes", counting)
    return seen


def _scene(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack(
        [matrix_to_pose(random_object_pose(rng, c)) for c in ((0.55, 0.25, 0.05), (0.55, -0.25, 0.05))]
    )


def test_a_loaded_skill_is_kept_until_its_files_change(tmp_path, grasp_place_demos, reads):
    demos = grasp_place_demos[0]
    train_skill(tmp_path, "SkillGraspAndPlace", demos, n_points=60)
    lib = SkillLibrary(tmp_path)  # what the skills service holds
    frames = _scene(4)
    first = lib.load("SkillGraspAndPlace").predict(frames)
    second = lib.load("SkillGraspAndPlace").predict(frames)
    assert len(reads) == 1 and np.array_equal(first.mean, second.mean)
    # re-trained by another process (another library object on the same folder): the new one is used
    new = train_skill(
        SkillLibrary(tmp_path), "SkillGraspAndPlace", demos[:2], overwrite=True, n_points=60, length_scale=0.2
    )
    third = lib.load("SkillGraspAndPlace").predict(frames)
    assert len(reads) == 2
    assert np.max(np.abs(third.mean - first.mean)) > 1e-4  # a different skill ...
    assert np.array_equal(third.mean, new.predict(frames).mean)  # ... the one just trained
    lib.load("SkillGraspAndPlace")
    assert len(reads) == 2
    SkillLibrary(tmp_path).delete("SkillGraspAndPlace")
    with pytest.raises(UnknownSkillError):
        lib.load("SkillGraspAndPlace")
    with pytest.raises(UnknownSkillError):
        predict_skill(lib, "SkillGraspAndPlace", frames)


def test_the_service_predicts_from_memory_and_sees_a_retrained_skill(tmp_path, monkeypatch, reads):
    from services.skills.service import SkillsService
    from shared.bus import ENV_PORT, Bus, free_port
    from shared.messages import PredictReply, PredictRequest, RoleObject

    monkeypatch.setenv(ENV_PORT, str(free_port()))
    demos = make_skill_demos("grasp_and_place", 3, seed=5)[0]
    train_skill(tmp_path, "SkillGraspAndPlace", demos, n_points=60)
    poses = _scene(6)
    req = PredictRequest(
        skill="SkillGraspAndPlace",
        objects=[
            RoleObject(role="object_2", name="can", pose=poses[1]),
            RoleObject(role="object_1", name="box", pose=poses[0]),
        ],
    )
    with Bus("skills", "t-cache", liveliness=False, status_period=None) as bus:
        service = SkillsService(bus, SkillLibrary(tmp_path), recordings=tmp_path)
        a = service._predict(req)
        b = service._predict(req)
        assert isinstance(a, PredictReply) and isinstance(b, PredictReply) and a.ok and b.ok
        assert len(reads) == 1 and np.array_equal(a.mean, b.mean)
        train_skill(tmp_path, "SkillGraspAndPlace", demos[:2], overwrite=True, n_points=60, length_scale=0.2)
        c = service._predict(req)
        assert isinstance(c, PredictReply) and c.ok and len(reads) == 2
        assert np.max(np.abs(c.mean - a.mean)) > 1e-4
        want = (
            SkillLibrary(tmp_path)
            .load("SkillGraspAndPlace")
            .predict({"object_1": poses[0], "object_2": poses[1]})
        )
        assert np.max(np.abs(c.mean - want.mean)) < 1e-12
