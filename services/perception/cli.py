"""Commands: ``skillweave perception``, ``skillweave calibrate``, ``skillweave scene``.

Module-level imports stay cheap; open3d, cv2 and the camera backend load inside the handlers.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Any

log = logging.getLogger(__name__)

#: Calibration targets of the issue: camera pose error against the simulator.
TARGET_MM = 2.0
TARGET_DEG = 0.2


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "perception",
        help="run the perception service (camera, detection, 6D poses)",
        description="Serve scenes: detected objects with 6D poses in the robot base frame.",
    )
    p.add_argument(
        "--calibration",
        default=None,
        help="calibration file (default: env SKILLWEAVE_CALIBRATION or calibration/scene_camera.yaml)",
    )
    p.add_argument(
        "--no-auto-calibrate",
        action="store_true",
        help="fail if the calibration file is missing instead of calibrating in simulation",
    )
    p.add_argument(
        "--declared", default=None, help="declared-objects YAML (default: the shipped declared.yaml)"
    )
    p.add_argument(
        "--period",
        type=float,
        default=1.0,
        help="seconds between periodic captures (scene published when it changes); 0 = on request only",
    )
    p.add_argument(
        "--camera",
        default="sim",
        help="camera backend: sim (the simulated camera, the default) or a module path",
    )
    p.add_argument("--width", type=int, default=640)
    p.add_argument("--height", type=int, default=480)
    p.add_argument(
        "--depth-noise", action="store_true", help="add RGB-D sensor noise (2 mm at 1 m, 1 %% dropout)"
    )
    p.set_defaults(func=_perception)

    c = subparsers.add_parser(
        "calibrate",
        help="hand-eye calibrate the fixed camera in simulation",
        description="Move the arm with a hand-mounted chessboard through N poses, "
        "calibrate intrinsics and the camera pose in the base frame, save it.",
    )
    c.add_argument("--views", type=int, default=15, help="board poses to use (>= 10 recommended)")
    c.add_argument(
        "--out", default=None, help="calibration file to write (default: the service's default path)"
    )
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--pixel-noise", type=float, default=0.0, help="image noise sigma in grey levels")
    c.add_argument("--method", default="park", choices=["tsai", "park", "horaud", "andreff", "daniilidis"])
    c.add_argument(
        "--fit-distortion", action="store_true", help="also fit lens distortion (not needed in sim)"
    )
    c.add_argument("--json", action="store_true", help="print the result as JSON")
    c.add_argument(
        "--camera",
        default="sim",
        help="camera backend: sim (the simulated camera, the default) or a module path",
    )
    c.set_defaults(func=_calibrate)

    s = subparsers.add_parser(
        "scene",
        help="show the current scene (objects and poses)",
        description="Ask the perception service for a scene, or (--offline) build a "
        "random simulated scene and run the pipeline without the bus.",
    )
    s.add_argument("--json", action="store_true", help="print the scene as JSON")
    s.add_argument("--offline", action="store_true", help="no bus: random simulated scene, local pipeline")
    s.add_argument("--sim-seed", type=int, default=None, help="seed of the offline scene (implies --offline)")
    s.add_argument("--objects", type=int, default=None, help="objects in the offline scene (1-5)")
    s.add_argument(
        "--calibration",
        default=None,
        help="calibration file for --offline, made there on first use (default: "
        "$SKILLWEAVE_CALIBRATION, else calibration/scene_camera.yaml in the data folder "
        "$SKILLWEAVE_DATA or ~/.local/share/skillweave)",
    )
    s.add_argument(
        "--camera",
        default="sim",
        help="camera backend: sim (the simulated camera, the default) or a module path",
    )
    s.add_argument("--save-image", default=None, help="write the camera image to this PNG file")
    s.add_argument("--timeout", type=float, default=None, help="seconds to wait for the service")
    s.set_defaults(func=_scene)


def _perception(args: argparse.Namespace) -> int:
    from services.perception.calibration import CalibrationError
    from services.perception.declared import DeclaredObjectError
    from services.perception.service import run_service
    from shared.cliconfig import config_from_args
    from shared.config import PerceptionConfig

    try:
        return run_service(config_from_args(PerceptionConfig, args))
    except (CalibrationError, DeclaredObjectError, ValueError) as exc:
        print(f"perception: {exc}", file=sys.stderr)
        return 2


def _calibrate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from services.perception.calibration import CalibrationError, save_calibration
    from services.perception.source import load_camera_module
    from services.perception.system import default_calibration_path

    if args.views < 4:
        print("calibrate: --views must be at least 4 (10 or more recommended)", file=sys.stderr)
        return 2
    try:
        calibration_run = getattr(load_camera_module(args.camera), "calibration_run", None)
        if calibration_run is None:
            print(f"calibrate: camera {args.camera!r} has no calibration procedure", file=sys.stderr)
            return 2
        run = calibration_run(
            views=args.views,
            seed=args.seed,
            pixel_noise=args.pixel_noise,
            method=args.method,
            fit_distortion=args.fit_distortion,
        )
    except (CalibrationError, ValueError) as exc:
        print(f"calibrate: {exc}", file=sys.stderr)
        return 1
    out = Path(args.out) if args.out else default_calibration_path()
    save_calibration(run.calibration, out)
    cal, err = run.calibration, run.error
    ok = err["translation_mm"] < TARGET_MM and err["rotation_deg"] < TARGET_DEG
    if args.json:
        print(
            json.dumps(
                {
                    "file": str(out),
                    "views_used": run.views_used,
                    "views_tried": run.views_tried,
                    "reprojection_rms_px": cal.reprojection_rms_px,
                    **err,
                    "within_target": ok,
                }
            )
        )
    else:
        K = cal.intrinsics
        print(f"calibration from {run.views_used} views ({run.views_tried} poses tried), {cal.method}")
        print(f"  intrinsics  fx={K.fx:.2f} fy={K.fy:.2f} cx={K.cx:.2f} cy={K.cy:.2f} ({K.width}x{K.height})")
        print(f"  reprojection RMS {cal.reprojection_rms_px:.3f} px")
        print(
            f"  camera pose error vs simulator: {err['translation_mm']:.2f} mm, "
            f"{err['rotation_deg']:.3f} deg "
            f"({'within' if ok else 'OUTSIDE'} target {TARGET_MM} mm / {TARGET_DEG} deg)"
        )
        print(f"  saved to {out}")
    return 0


def _format_scene(scene: Any) -> str:
    import numpy as np

    from shared.geometry import quat_to_matrix

    lines = [
        f"{'name':<24}{'class':<22}{'source':<10}{'conf':>5}  {'x':>7}{'y':>7}{'z':>7}  {'yaw':>6}  note"
    ]
    for o in scene.objects:
        R = quat_to_matrix(o.pose[3:])
        yaw = float(np.degrees(np.arctan2(R[1, 0], R[0, 0])))
        note = []
        if o.symmetry != "none":
            note.append(f"symmetry {o.symmetry}")
        if not o.yaw_known:
            note.append("yaw unknown")
        lines.append(
            f"{o.name:<24}{o.object_class:<22}{o.source:<10}{o.confidence:>5.2f}  "
            f"{o.pose[0]:>7.3f}{o.pose[1]:>7.3f}{o.pose[2]:>7.3f}  {yaw:>6.1f}  {', '.join(note)}"
        )
    return "\n".join(lines)


def _save_png(path: str, rgb: Any) -> None:
    import cv2

    cv2.imwrite(path, rgb[..., ::-1])


def _scene(args: argparse.Namespace) -> int:
    if args.offline or args.sim_seed is not None:
        return _scene_offline(args)
    from shared.bus import Bus, BusError
    from shared.cliconfig import bus_config
    from shared.keys import timeout as verb_timeout
    from shared.messages import CaptureRequest, SceneReply

    try:
        with Bus.from_config("cli", bus_config(args), status_period=None) as bus:
            reply = bus.get(
                bus.keys.perception_capture,
                CaptureRequest(include_image=bool(args.save_image)),
                SceneReply,
                timeout=args.timeout or verb_timeout("perception.capture"),
            )
    except BusError as exc:
        print(f"scene: {exc} (is `skillweave perception` running? or use --offline)", file=sys.stderr)
        return 1
    if reply.scene is None:
        print("scene: the service answered without a scene", file=sys.stderr)
        return 1
    if args.save_image and reply.image is not None:
        _save_png(args.save_image, reply.image.rgb)
    if args.json:
        print(reply.scene.model_dump_json())
    else:
        print(_format_scene(reply.scene))
    return 0


def _scene_offline(args: argparse.Namespace) -> int:
    from pathlib import Path

    import numpy as np

    from services.perception.calibration import CalibrationError, load_calibration
    from services.perception.declared import load_declared
    from services.perception.metrics import pose_error
    from services.perception.source import load_camera_module
    from services.perception.system import obtain_calibration
    from shared.config import calibration_file
    from shared.geometry import pose_to_matrix

    seed = args.sim_seed if args.sim_seed is not None else 0
    try:
        # an offline scene is a tool run from anywhere: its calibration lives in the user's data
        # folder (shared.config.calibration_file), not in a calibration/ of the current folder
        cal = (
            load_calibration(Path(args.calibration))
            if args.calibration
            else obtain_calibration(calibration_file(), camera=args.camera)
        )
        offline_scene = getattr(load_camera_module(args.camera), "offline_scene", None)
        if offline_scene is None:
            raise ValueError(f"camera {args.camera!r} cannot make an offline scene (a simulated one can)")
        cap, truth, system = offline_scene(seed, args.objects, cal, declared=load_declared())
    except (CalibrationError, ValueError) as exc:
        print(f"scene: {exc}", file=sys.stderr)
        return 2
    finally:
        pass
    errors: dict[str, dict[str, float]] = {}
    for o in cap.scene.objects:
        if o.source == "detected" and o.object_class in truth:
            e = pose_error(
                system.perceiver.library[o.object_class],
                pose_to_matrix(o.pose),
                pose_to_matrix(truth[o.object_class]),
                o.yaw_known,
            )
            errors[o.name] = {
                "translation_mm": e.translation * 1e3,
                "rotation_deg": float(np.degrees(e.rotation)),
            }
    missed = sorted(n for n in truth if not any(o.object_class == n for o in cap.scene.objects))
    if args.save_image:
        _save_png(args.save_image, cap.image.rgb)
    if args.json:
        doc = json.loads(cap.scene.model_dump_json())
        doc["offline"] = {
            "seed": seed,
            "truth": {k: v.tolist() for k, v in truth.items()},
            "errors": errors,
            "missed": missed,
            "timings_ms": cap.timings,
        }
        print(json.dumps(doc))
    else:
        print(f"offline scene, seed {seed}: {len(truth)} objects placed by the simulator")
        print(_format_scene(cap.scene))
        for name, err in errors.items():
            t_mm, r_deg = err["translation_mm"], err["rotation_deg"]
            print(f"  {name}: error vs simulator {t_mm:.2f} mm, {r_deg:.2f} deg")
        if missed:
            print(f"  not detected: {', '.join(missed)}")
        t = cap.timings
        print(f"  render {t.get('render_ms', 0):.0f} ms, pipeline {t.get('pipeline_ms', 0):.0f} ms")
    system.camera.disconnect()
    return 0
