"""Perception as one object: camera source + calibration + pipeline + declared objects → Scene.

The service (:mod:`services.perception.service`) is a thin Zenoh node over this; the CLI's
``skillweave scene --offline`` and the tests use it without a bus.
"""

from __future__ import annotations

import logging
import math
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from services.perception.calibration import (
    CalibrationError,
    CameraCalibration,
    load_calibration,
    save_calibration,
)
from services.perception.camera import CameraIntrinsics
from services.perception.declared import DeclaredObject
from services.perception.occlusion import HiddenTable as HiddenArea
from services.perception.pipeline import Detection, ScenePerceiver
from services.perception.segmentation import TableSegmenter, Workspace
from services.perception.source import (
    DEFAULT_CAMERA,
    CameraSource,
    Frame,
    declared_workspace,
    load_camera_module,
)
from shared import objects as catalogue
from shared.geometry import matrix_to_pose, quat_to_matrix, rotation_angle, yaw_matrix
from shared.messages import CameraImage, HiddenRegion, HiddenTable, Scene, SceneObject

log = logging.getLogger(__name__)

FloatArray = NDArray[np.float64]

ENV_CALIBRATION = "SKILLWEAVE_CALIBRATION"
DEFAULT_CALIBRATION = Path("calibration") / "scene_camera.yaml"


def default_calibration_path() -> Path:
    from shared.config import service_calibration_file  # env and default in one place

    return service_calibration_file()


def scaled_intrinsics(intr: CameraIntrinsics, width: int, height: int) -> CameraIntrinsics:
    """Intrinsics of the same camera at another resolution (pixel centres stay aligned)."""
    if (intr.width, intr.height) == (width, height):
        return intr
    sx, sy = width / intr.width, height / intr.height
    return CameraIntrinsics(
        width, height, intr.fx * sx, intr.fy * sy, (intr.cx + 0.5) * sx - 0.5, (intr.cy + 0.5) * sy - 0.5
    )


def obtain_calibration(
    path: Path | None = None, auto: bool = True, views: int = 15, camera: str = DEFAULT_CAMERA
) -> CameraCalibration:
    """The calibration at ``path``; when missing and ``auto``, calibrate the ``camera`` backend
    (its module's ``calibrate(views)``: the simulated camera calibrates in simulation) and save it."""
    p = path or default_calibration_path()
    if p.is_file() or not auto:
        return load_calibration(p)
    calibrate = getattr(load_camera_module(camera), "calibrate", None)
    if calibrate is None:
        raise CalibrationError(f"no calibration at {p}, and camera {camera!r} cannot calibrate itself")
    log.info("no calibration at %s: calibrating camera %s with %d views", p, camera, views)
    calibration: CameraCalibration = calibrate(views=views)
    save_calibration(calibration, p)
    err = calibration.truth_error or {}
    log.info(
        "calibration saved to %s (error vs simulator %.2f mm, %.3f deg)",
        p,
        err.get("translation_mm", float("nan")),
        err.get("rotation_deg", float("nan")),
    )
    return calibration


def detection_to_message(d: Detection) -> SceneObject:
    return SceneObject(
        name=d.name,
        object_class=d.object_class,
        pose=d.pose,
        size=d.size,
        confidence=float(np.clip(d.confidence, 0.0, 1.0)),
        symmetry=d.symmetry,
        source="detected",
        yaw_known=bool(d.yaw_known),
    )


def hidden_to_message(h: HiddenArea | None) -> HiddenTable | None:
    """The pipeline's hidden table area as the Scene carries it."""
    if h is None:
        return None
    return HiddenTable(
        fraction=float(np.clip(h.fraction, 0.0, 1.0)),
        regions=[
            HiddenRegion(lo=r.lo, hi=r.hi, centre=r.centre, area=r.area, by=list(r.by))  # type: ignore[arg-type]
            for r in h.regions
        ],
    )


def declared_to_message(d: DeclaredObject) -> SceneObject:
    obj = catalogue.get(d.object_class)
    return SceneObject(
        name=d.name,
        object_class=d.object_class,
        pose=d.pose,
        size=np.asarray(obj.size),
        confidence=1.0,
        symmetry=obj.symmetry,
        source="declared",
        yaw_known=True,
    )


def scene_changed(
    a: Scene | None,
    b: Scene,
    translation: float = 0.005,
    rotation_deg: float = 3.0,
    unknown_yaw_translation: float = 0.02,
) -> bool:
    """Whether ``b`` differs from ``a`` in what it holds or where (beyond perception noise).

    Symmetry-aware: a can turned about its axis, or a box by a half turn, has not moved. An
    object whose yaw is not known is compared by position only, with a tolerance that covers
    the frame origin moving with the unknown yaw (the mug's bounding-box centre).
    """
    if a is None:
        return True
    ka = {o.name: o for o in a.objects}
    kb = {o.name: o for o in b.objects}
    if set(ka) != set(kb):
        return True
    for name, ob in kb.items():
        oa = ka[name]
        if oa.object_class != ob.object_class:
            return True
        pa: FloatArray = np.asarray(oa.pose, dtype=np.float64)
        pb: FloatArray = np.asarray(ob.pose, dtype=np.float64)
        moved = float(np.linalg.norm(pa[:3] - pb[:3]))
        if not (oa.yaw_known and ob.yaw_known):
            if moved > unknown_yaw_translation:
                return True
            continue
        if moved > translation:
            return True
        Ra, Rb = quat_to_matrix(pa[3:]), quat_to_matrix(pb[3:])
        if ob.symmetry == "cylindrical":
            angle = math.acos(float(np.clip(Ra[:, 2] @ Rb[:, 2], -1.0, 1.0)))
        else:
            turns = (0.0, math.pi) if ob.symmetry == "box" else (0.0,)
            angle = min(float(rotation_angle(Ra @ yaw_matrix(t), Rb)) for t in turns)
        if math.degrees(angle) > rotation_deg:
            return True
    return False


@dataclass
class Capture:
    scene: Scene
    image: CameraImage
    detections: list[Detection]
    timings: dict[str, float] = field(default_factory=dict)


class PerceptionSystem:
    """Capture → detect → Scene, with the calibrated camera and the declared objects."""

    def __init__(
        self,
        camera: CameraSource,
        calibration: CameraCalibration,
        declared: list[DeclaredObject] | None = None,
        perceiver: ScenePerceiver | None = None,
        workspace: Workspace | None = None,
    ) -> None:
        self.camera = camera
        self.calibration = calibration
        intr = camera.intrinsics
        self.intrinsics = scaled_intrinsics(calibration.intrinsics, intr.width, intr.height)
        self._workspace = workspace or Workspace()
        self.perceiver = perceiver or ScenePerceiver(segmenter=TableSegmenter(self._workspace))
        self.set_declared(list(declared or []))

    def set_declared(self, declared: list[DeclaredObject]) -> None:
        """Declare fixed objects: reported as declared, and the camera's points inside them ignored.

        Declared support fixtures (the ring holder) also tell the pipeline where objects may
        rest above the table, so the ring lying on the holder is posed on the holder's top.
        """
        self.declared = list(declared)
        self.perceiver.segmenter.workspace = declared_workspace(self._workspace, self.declared)

    def process(self, frame: Frame) -> Capture:
        """Run the pipeline on one frame (what ``capture`` does after rendering)."""
        t0 = time.perf_counter()
        dets = self.perceiver.predict(
            frame.rgb, frame.depth, self.intrinsics, self.calibration.camera_in_base
        )
        t1 = time.perf_counter()
        cam_pose = matrix_to_pose(self.calibration.camera_in_base)
        image = CameraImage(
            image_id=uuid.uuid4().hex,
            stamp=frame.stamp,
            rgb=frame.rgb,
            depth=frame.depth,
            intrinsics=self.intrinsics.matrix,
            camera_pose=cam_pose,
        )
        objects = [detection_to_message(d) for d in dets] + [declared_to_message(d) for d in self.declared]
        scene = Scene(
            stamp=frame.stamp,
            objects=objects,
            camera_pose=cam_pose,
            image_id=image.image_id,
            hidden=hidden_to_message(self.perceiver.hidden),
        )
        timings = {
            "render_ms": frame.render_ms,
            **self.perceiver.timings,
            "pipeline_ms": (t1 - t0) * 1e3,
            "message_ms": (time.perf_counter() - t1) * 1e3,
        }
        return Capture(scene, image, dets, timings)

    def capture(self) -> Capture:
        frame = self.camera.read()
        return self.process(frame)


__all__ = [
    "CalibrationError",
    "Capture",
    "PerceptionSystem",
    "obtain_calibration",
    "scene_changed",
]
