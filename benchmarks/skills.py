"""Skill-engine timings: TP-KMP training and predict+fuse, and how they scale.

Data: synthetic grasp-and-place demonstrations (services/skills/synthetic.py) at 100 Hz,
4–6 demonstrations of 1000–2000 samples, with P = 1, 2, 3 frames (the third frame is an
extra object the motion ignores), C = 26 components, N = 150 reference points; then
N = 150, 500, 1000 for P = 2.

- train: ``TPKMP().fit(demos)`` (resampling, one GMM + GMR + KMP per frame). The KMP is
  solved by Kalman smoothing (services/skills/markov.py), O(N); before issue 16 it was a
  dense (10N)² Cholesky per frame (N = 1000: 38 s for two frames here).
- predict+fuse: ``model.predict(frames)`` at the reference inputs: rotate the cached local
  precisions into the base frame, fuse, Gram–Schmidt, quaternions out. ``fuse only`` is the
  product of Gaussians alone (no pose conversion).
- service path: what ``skills/predict`` costs beyond the prediction: ``SkillLibrary.load`` of
  a skill already in memory (three stat calls) + predict, against loading it from disk each
  time (a new library object: read, checksum, parse).

Each figure is the median of repeated runs (train: 3–5, predict: 200), wall clock, on
whatever else the machine is doing (``min`` is the fastest run, ``cpu`` this process's CPU
time over all its threads: both less sensitive to other load); the last line is one JSON
object.

    .venv/bin/python benchmarks/skills.py [--quick]   # --quick skips N = 1000
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from services.skills.frames import fuse_in_base_t, stack_last  # noqa: E402
from services.skills.synthetic import make_skill_demos, random_object_pose  # noqa: E402
from services.skills.tpkmp import TPKMP, Demonstration, frame_maps  # noqa: E402
from shared.geometry import matrix_to_pose  # noqa: E402


def timed(fn: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out


def cpu_timed(fn: Callable[[], Any], repeat: int) -> tuple[float, float, float, Any]:
    """Median wall, minimum wall and median CPU seconds of this process (all threads)."""
    wall, cpu, out = [], [], None
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return statistics.median(wall), min(wall), statistics.median(cpu), out


def demos_with_frames(n_demos: int, duration: float, n_frames: int, seed: int) -> list[Demonstration]:
    demos, _ = make_skill_demos("grasp_and_place", n_demos, seed=seed, duration=duration)
    rng = np.random.default_rng(seed + 100)
    out = []
    for d in demos:
        frames = d.frames[:n_frames]
        if n_frames > d.n_frames:
            extra = [
                matrix_to_pose(random_object_pose(rng, (0.4, 0.0, 0.05)))
                for _ in range(n_frames - d.n_frames)
            ]
            frames = np.vstack([frames, extra])
        out.append(Demonstration.create(d.t, d.pose, frames, d.gripper))
    return out


def test_frames(n_frames: int, seed: int = 99) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centres = [(0.55, 0.25, 0.05), (0.55, -0.25, 0.05), (0.4, 0.0, 0.05)]
    return np.stack([matrix_to_pose(random_object_pose(rng, centres[p])) for p in range(n_frames)])


def bench(
    n_demos: int, duration: float, n_frames: int, n_points: int, train_repeat: int, predict_repeat: int
) -> dict[str, Any]:
    demos = demos_with_frames(n_demos, duration, n_frames, seed=n_demos * 10 + n_frames)
    t_train, t_min, c_train, model = cpu_timed(lambda: TPKMP(n_points=n_points).fit(demos), train_repeat)
    frames = test_frames(n_frames)
    model.predict(frames)  # first call caches the local precisions
    t_pred, t_pred_min, c_pred, _ = cpu_timed(lambda: model.predict(frames), predict_repeat)
    M, b = frame_maps(frames)
    cached = [f.reference_precision() for f in model.frames_]
    precs = np.stack([c[0] for c in cached])
    infos = np.stack([c[1] for c in cached])
    precs_t, infos_t = stack_last(precs, infos)  # the layout the model caches
    t_fuse, _ = timed(lambda: fuse_in_base_t(M, b, precs_t, infos_t), predict_repeat)
    return {
        "demos": n_demos,
        "samples_per_demo": len(demos[0].t),
        "P": n_frames,
        "N": n_points,
        "C": 26,
        "train_s": round(t_train, 4),
        "train_min_s": round(t_min, 4),
        "train_cpu_s": round(c_train, 4),
        "predict_fuse_ms": round(1e3 * t_pred, 3),
        "predict_fuse_min_ms": round(1e3 * t_pred_min, 3),
        "predict_fuse_cpu_ms": round(1e3 * c_pred, 3),
        "fuse_only_ms": round(1e3 * t_fuse, 3),
    }


def service_path(repeat: int = 200) -> tuple[float, float]:
    """Median ms of load + predict with the skill in memory, and with a fresh load from disk."""
    import tempfile

    from services.skills.library import SkillLibrary, train_skill

    demos = demos_with_frames(4, 10.0, 2, seed=42)
    frames = test_frames(2)
    with tempfile.TemporaryDirectory() as tmp:
        train_skill(tmp, "SkillBenchmark", demos)
        lib = SkillLibrary(tmp)
        lib.load("SkillBenchmark").predict(frames)
        cached, _ = timed(lambda: lib.load("SkillBenchmark").predict(frames), repeat)
        disk, _ = timed(
            lambda: SkillLibrary(tmp).load("SkillBenchmark").predict(frames), max(repeat // 10, 5)
        )
    return 1e3 * cached, 1e3 * disk


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip N = 1000")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    print(
        f"# skill engine benchmark  ({platform.processor() or platform.machine()}, {os.cpu_count()} cores; "
        f"load {os.getloadavg()[0]:.2f})"
    )
    print(
        f"{'demos':>5} {'samples':>7} {'P':>2} {'N':>5} {'train s':>9} {'min s':>7} {'cpu s':>7} "
        f"{'predict+fuse ms':>16} {'min ms':>7} {'cpu ms':>7} {'fuse ms':>8}"
    )

    def show(r: dict[str, Any]) -> None:
        rows.append(r)
        print(
            f"{r['demos']:>5} {r['samples_per_demo']:>7} {r['P']:>2} {r['N']:>5} {r['train_s']:>9.3f} "
            f"{r['train_min_s']:>7.3f} {r['train_cpu_s']:>7.3f} {r['predict_fuse_ms']:>16.3f} "
            f"{r['predict_fuse_min_ms']:>7.3f} {r['predict_fuse_cpu_ms']:>7.3f} {r['fuse_only_ms']:>8.3f}",
            flush=True,
        )

    for n_demos, duration in ((4, 10.0), (6, 20.0)):
        for P in (1, 2, 3):
            show(bench(n_demos, duration, P, 150, train_repeat=5, predict_repeat=200))
    for N in (500,) + (() if args.quick else (1000,)):
        show(bench(4, 15.0, 2, N, train_repeat=1, predict_repeat=20))

    cached_ms, disk_ms = service_path()
    print(
        f"service path (N = 150, P = 2): load from memory + predict {cached_ms:.3f} ms, "
        f"from disk {disk_ms:.3f} ms"
    )

    base = next(r for r in rows if r["demos"] == 4 and r["P"] == 2 and r["N"] == 150)
    by_n = {r["N"]: r for r in rows if r["demos"] == 4 and r["P"] == 2 and r["N"] != 150}
    summary = {
        "benchmark": "skills",
        "train_2frame_s": base["train_s"],
        "train_2frame_min_s": base["train_min_s"],
        "train_2frame_cpu_s": base["train_cpu_s"],
        "predict_fuse_N150_P2_ms": base["predict_fuse_ms"],
        "predict_fuse_N150_P2_min_ms": base["predict_fuse_min_ms"],
        "predict_fuse_N150_P2_cpu_ms": base["predict_fuse_cpu_ms"],
        "fuse_only_N150_P2_ms": base["fuse_only_ms"],
        **{f"train_2frame_N{n}_s": r["train_s"] for n, r in by_n.items()},
        **{f"predict_fuse_N{n}_P2_ms": r["predict_fuse_ms"] for n, r in by_n.items()},
        "service_load_predict_cached_ms": round(cached_ms, 3),
        "service_load_predict_disk_ms": round(disk_ms, 3),
        "target_train_s": 0.1,
        "target_predict_ms": 0.5,
        "target_train_N1000_s": 2.0,
        "load_avg_1min": round(os.getloadavg()[0], 2),
        "rows": rows,
    }
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
