"""Capture-to-scene latency of perception and its parts; target < 300 ms on this machine.

For each of ``--scenes`` random scenes (2-4 objects, physics-settled in the robot's world, the
arm in view) it times one capture as the service does it: sync of the camera's world copy,
RGB + depth + self-filter renders (software OpenGL: there is no GPU here, a real camera would
deliver these frames), back-projection, table plane and clustering, identification and pose
estimation, and building the Scene and CameraImage messages. It also times a capture over the
bus (``CaptureRequest`` → ``SceneReply``) against a perception service in this process, with a
stand-in for the robot's ``robot_scene`` queryable. Ends with one JSON line.

    .venv/bin/python benchmarks/perception.py [--scenes 20] [--noise]

Figures depend on what else the machine runs (the project is built on 2 shared cores).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from services.perception.calibration import load_calibration  # noqa: E402
from services.perception.camera import DepthNoise  # noqa: E402
from services.perception.system import PerceptionSystem, default_calibration_path  # noqa: E402
from services.sim.calibration import calibrate_in_simulation  # noqa: E402
from services.sim.camera import SimulatedCamera  # noqa: E402
from shared import objects as catalogue  # noqa: E402


def stats(xs: list[float]) -> dict[str, float]:
    a = np.asarray(xs, dtype=float)
    return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


def bus_round_trip(system: PerceptionSystem, truth: dict[str, np.ndarray], n: int) -> list[float]:
    from services.perception.service import PerceptionService
    from services.robot.workcell import HOME_Q, home_pose
    from services.sim.camera import BusSyncedCamera
    from shared.bus import ENV_PORT, Bus, free_port
    from shared.messages import (
        CaptureRequest,
        Empty,
        Reply,
        RobotState,
        SceneObject,
        SceneReply,
        SimSceneReply,
        StateReply,
    )

    os.environ.setdefault(ENV_PORT, str(free_port()))
    robot_id = f"bench{os.getpid()}"
    times = []
    with Bus("perception", robot_id) as pbus, Bus("robot", robot_id) as rbus:
        objs = [
            SceneObject(
                name=k, object_class=k, pose=v, size=np.ones(3) * 0.1, confidence=1.0, source="ground_truth"
            )
            for k, v in truth.items()
        ]

        def scene(_req: Empty) -> Reply:
            return SimSceneReply(objects=objs)

        def state(_req: Empty) -> Reply:
            z = np.zeros(7)
            return StateReply(
                state=RobotState(
                    t_sim=0.0, q=HOME_Q, dq=z, tau=z, ee_pose=home_pose(), gripper=1.0, mode="hold"
                )
            )

        rbus.queryable(rbus.keys.robot_scene, Empty, scene)
        rbus.queryable(rbus.keys.robot_state, Empty, state)
        # the running system's camera: synchronised with the robot over the bus at each frame
        system.camera = BusSyncedCamera(pbus, noise=getattr(system.camera.camera, "noise", None))
        service = PerceptionService(pbus, system, period=0.0).start()
        try:
            time.sleep(0.5)
            rbus.get(rbus.keys.perception_capture, CaptureRequest(), SceneReply, timeout=30)  # warm up
            for _ in range(n):
                t0 = time.perf_counter()
                rbus.get(rbus.keys.perception_capture, CaptureRequest(), SceneReply, timeout=30)
                times.append((time.perf_counter() - t0) * 1e3)
        finally:
            service.stop()
    return times


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", type=int, default=20)
    ap.add_argument("--noise", action="store_true", help="depth noise of a real sensor")
    ap.add_argument("--bus", type=int, default=5, help="captures over the bus (0 to skip)")
    args = ap.parse_args()
    path = default_calibration_path()
    cal = load_calibration(path) if path.is_file() else calibrate_in_simulation(views=15).calibration
    cam = SimulatedCamera(noise=DepthNoise() if args.noise else None)
    system = PerceptionSystem(cam, cal)
    pool = [n for n in catalogue.names(detectable_only=True) if catalogue.get(n).ycb_id]
    parts: dict[str, list[float]] = {}
    totals: list[float] = []
    counts: list[int] = []
    truth: dict[str, np.ndarray] = {}
    rng = np.random.default_rng(0)
    # one warm-up capture (renderer context, first open3d calls)
    truth = cam.world.random_scene(rng, names=list(rng.choice(pool, size=3, replace=False)))
    system.capture()
    for _ in range(args.scenes):
        names = list(rng.choice(pool, size=int(rng.integers(2, 5)), replace=False))
        truth = cam.world.random_scene(rng, names=names)
        t0 = time.perf_counter()
        cam.sync(q=cam.world.q(), gripper=1.0, objects=truth)
        t1 = time.perf_counter()
        cap = system.capture()
        total = (time.perf_counter() - t0) * 1e3
        row = {"sync_ms": (t1 - t0) * 1e3, **cap.timings}
        for k, v in row.items():
            parts.setdefault(k, []).append(v)
        totals.append(total)
        counts.append(sum(1 for o in cap.scene.objects if o.source == "detected"))
    cam.disconnect()  # the service renders on its own thread: it opens a fresh context there
    bus_ms = bus_round_trip(system, truth, args.bus) if args.bus > 0 else []
    print(
        f"{args.scenes} scenes, {np.mean(counts):.1f} objects detected per scene (load average "
        f"{os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)"
    )
    for name, values in parts.items():
        s = stats(values)
        print(f"  {name:<18} median {s['median']:7.1f} ms   p95 {s['p95']:7.1f} ms")
    st = stats(totals)
    no_render = [t - r for t, r in zip(totals, parts["render_ms"], strict=True)]
    print(f"  capture-to-scene   median {st['median']:7.1f} ms   p95 {st['p95']:7.1f} ms (target < 300 ms)")
    print(f"  without rendering  median {float(np.median(no_render)):7.1f} ms")
    if bus_ms:
        print(f"  over the bus       median {float(np.median(bus_ms)):7.1f} ms ({len(bus_ms)} requests)")
    out = {
        "benchmark": "perception",
        "scenes": args.scenes,
        "capture_to_scene_ms": st,
        "without_render_ms_median": float(np.median(no_render)),
        "parts_ms_median": {k: float(np.median(v)) for k, v in parts.items()},
        "bus_round_trip_ms_median": float(np.median(bus_ms)) if bus_ms else None,
        "target_ms": 300,
        "load_average": os.getloadavg()[0],
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
