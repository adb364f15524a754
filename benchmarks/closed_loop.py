"""Closed-loop benchmark: the coffee can pushed 3–8 cm while the cracker box is carried.

    python benchmarks/closed_loop.py [--episodes 20] [--seed 0] [--demos 4]

Teaches grasp-and-place with simulated demonstrations (4 by default, as the task file says),
trains the skill, then runs each episode twice on the same scene and the same push: with the
closed loop (frames tracked every 0.1 s of robot time from the simulator's **true poses** —
ground-truth tracking, no perception in this benchmark — re-predicted from the current phase,
blended, checked and swapped in: :mod:`services.demo.closed_loop`) and without (the plan made
at the start runs unchanged). Success is the task's ``success.eval`` judge on the final physics.

Latency is the wall time from a frame read to the new reference swapped in at the robot
(re-prediction + blend within the limits + the safety checks with IK from the switch on + the
control-period table), in process: no bus, no perception. The last line of output is one JSON
object.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

from services.demo import inproc  # noqa: E402
from services.demo.closed_loop import run_pushed_episode  # noqa: E402
from services.skills.tpkmp import TPKMP  # noqa: E402
from shared.tasks import get_task  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--demos", type=int, default=None)
    args = ap.parse_args(argv)
    if args.episodes < 1:
        print("error: --episodes must be at least 1", file=sys.stderr)
        return 2
    spec = get_task("grasp_and_place")
    n_demos = spec.demonstrations if args.demos is None else args.demos
    if n_demos < 1:
        print("error: --demos must be at least 1", file=sys.stderr)
        return 2
    bench = inproc.SimBench(spec.world_objects, perception=False)
    t0 = time.perf_counter()
    runs = bench.teach("grasp_and_place", n_demos, args.seed)
    skill = TPKMP().fit(inproc.demonstrations_from_runs("grasp_and_place", runs))
    print(f"taught and trained in {time.perf_counter() - t0:.1f} s", flush=True)
    results: dict[bool, list[bool]] = {True: [], False: []}
    latencies: list[float] = []
    replans = 0
    for i in range(args.episodes):
        for closed in (True, False):
            ep = run_pushed_episode(bench, skill, i, args.seed, closed)
            results[closed].append(ep.success)
            latencies += ep.stats.latencies_ms
            replans += ep.stats.replans
            print(json.dumps(ep.to_json()), flush=True)
    lat = np.asarray(latencies) if latencies else np.full(1, np.nan)
    out = {
        "benchmark": "closed_loop",
        "task": "grasp_and_place",
        "episodes": args.episodes,
        "demos": n_demos,
        "seed": args.seed,
        "tracking": "ground_truth",
        "tracking_rate_hz": 10.0,
        "success_closed_loop": round(float(np.mean(results[True])), 3),
        "success_open_loop": round(float(np.mean(results[False])), 3),
        "replans": replans,
        "frame_to_reference_ms": {
            "median": round(float(np.median(lat)), 2),
            "p95": round(float(np.percentile(lat, 95)), 2),
            "over": "in process (no bus, no perception)",
        },
        "cpu_count": os.cpu_count(),
        "load_1min": round(os.getloadavg()[0], 2),
        "python": platform.python_version(),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
