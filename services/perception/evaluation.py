"""Scoring perception against the simulator's ground truth over randomised scenes.

Used by the tests and the benchmark, and by ``skillweave scene --offline`` to show errors. The
ground truth is used only to *score* what the pipeline reported from the rendered RGB-D images.

Visibility: an object hidden behind the cracker box cannot be detected by any camera, so each
object's visible fraction is measured (its pixels in the scene over its pixels with every other
object moved away, from segmentation renders) and recall is reported per visibility level.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from services.perception.camera import DepthNoise, MujocoRGBDCamera
from services.perception.metrics import pose_error
from services.perception.pipeline import Detection, ScenePerceiver
from services.perception.simworld import TableTop, build_tabletop, random_placements
from shared.geometry import pose_to_matrix

FloatArray = NDArray[np.float64]

#: Match radius (m) between a detection and a true object.
MATCH_RADIUS = 0.05


@dataclass
class ObjectResult:
    scene: int
    name: str
    true_pose: FloatArray
    visible: float  # fraction of the object's pixels not hidden by other objects
    detected_as: str | None = None  # class reported ("unknown" if so), None if nothing matched
    confidence: float = 0.0
    translation: float = math.nan  # m
    rotation: float = math.nan  # rad
    add_s: float = math.nan  # m
    yaw_known: bool = True
    details: dict[str, float] = field(default_factory=dict)

    @property
    def correct(self) -> bool:
        return self.detected_as == self.name

    @property
    def wrong_name(self) -> bool:
        return self.detected_as not in (None, "unknown", self.name)


@dataclass
class Evaluation:
    results: list[ObjectResult] = field(default_factory=list)
    spurious: int = 0  # named detections that match no object
    times_ms: list[float] = field(default_factory=list)

    def select(self, min_visible: float = 0.0) -> list[ObjectResult]:
        return [r for r in self.results if r.visible >= min_visible]

    def recall(self, min_visible: float = 0.5) -> float:
        sel = self.select(min_visible)
        return sum(r.correct for r in sel) / max(1, len(sel))

    def wrong_names(self) -> int:
        return sum(r.wrong_name for r in self.results) + self.spurious

    def summary(self, rows: list[ObjectResult] | None = None) -> dict[str, float]:
        rows = [r for r in (rows if rows is not None else self.results) if r.correct]
        if not rows:
            return {"n": 0}
        t = np.array([r.translation for r in rows]) * 1e3
        a = np.degrees([r.rotation for r in rows])
        s = np.array([r.add_s for r in rows]) * 1e3
        return {
            "n": len(rows),
            "t_median_mm": float(np.median(t)),
            "t_p95_mm": float(np.percentile(t, 95)),
            "r_median_deg": float(np.median(a)),
            "r_p95_deg": float(np.percentile(a, 95)),
            "adds_median_mm": float(np.median(s)),
            "t_max_mm": float(t.max()),
            "r_max_deg": float(a.max()),
        }


def visible_fractions(
    model: Any, data: Any, camera: MujocoRGBDCamera, body_ids: list[int], geom_ids: list[list[int]]
) -> list[float]:
    """Per object: pixels visible in the scene / pixels when it stands alone."""
    import mujoco

    seg = camera.render_segmentation(data)
    in_scene = [int(np.isin(seg, g).sum()) for g in geom_ids]
    saved = model.body_pos[body_ids].copy()
    out = []
    for k, (b, g) in enumerate(zip(body_ids, geom_ids, strict=True)):
        for j, other in enumerate(body_ids):
            model.body_pos[other] = saved[j] if other == b else saved[j] + [0.0, 0.0, -50.0]
        mujoco.mj_forward(model, data)
        alone = int(np.isin(camera.render_segmentation(data), g).sum())
        out.append(in_scene[k] / alone if alone else 0.0)
    model.body_pos[body_ids] = saved
    mujoco.mj_forward(model, data)
    return out


def match(detections: list[Detection], truth: list[tuple[str, FloatArray]]) -> list[Detection | None]:
    """Greedy nearest matching (xy) of detections to true objects within :data:`MATCH_RADIUS`."""
    pairs = sorted(
        (float(np.linalg.norm(d.pose[:2] - p[:2])), i, j)
        for i, (_, p) in enumerate(truth)
        for j, d in enumerate(detections)
    )
    used_t: set[int] = set()
    used_d: set[int] = set()
    out: list[Detection | None] = [None] * len(truth)
    for dist, i, j in pairs:
        if dist > MATCH_RADIUS or i in used_t or j in used_d:
            continue
        out[i] = detections[j]
        used_t.add(i)
        used_d.add(j)
    return out


def evaluate_scenes(
    perceiver: ScenePerceiver,
    seeds: list[int],
    n_objects: tuple[int, int] = (2, 4),
    noise: DepthNoise | None = None,
    layout: TableTop | None = None,
    min_gap: float = 0.005,
    measure_visibility: bool = True,
) -> Evaluation:
    """Render one random scene per seed, run the pipeline on its RGB-D, score against the truth.

    The pipeline gets the simulator's true camera pose (calibration is scored on its own).
    """
    import mujoco

    ev = Evaluation()
    lay = layout or TableTop()
    for seed in seeds:
        rng = np.random.default_rng(seed)
        placements = random_placements(
            rng, int(rng.integers(n_objects[0], n_objects[1] + 1)), lay, min_gap=min_gap
        )
        model, data = build_tabletop(placements, lay)
        cam = MujocoRGBDCamera(model, "side_camera", noise=noise, seed=seed)
        try:
            rgb, depth = cam.capture(data)
            dets = perceiver.predict(rgb, depth, cam.intrinsics, cam.true_pose(data))
            ev.times_ms.append(perceiver.timings.get("total_ms", math.nan))
            if measure_visibility:
                bodies = [
                    mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"obj{i}_{n}")
                    for i, (n, _) in enumerate(placements)
                ]
                geoms = [[g for g in range(model.ngeom) if model.geom_bodyid[g] == b] for b in bodies]
                vis = visible_fractions(model, data, cam, bodies, geoms)
            else:
                vis = [1.0] * len(placements)
        finally:
            cam.close()
        matched = match(dets, placements)
        for (name, pose), det, v in zip(placements, matched, vis, strict=True):
            r = ObjectResult(seed, name, pose, v)
            if det is not None:
                r.detected_as = det.object_class
                r.confidence = det.confidence
                r.yaw_known = det.yaw_known
                r.details = dict(det.details)
                if det.object_class == name:
                    e = pose_error(
                        perceiver.library[name], pose_to_matrix(det.pose), pose_to_matrix(pose), det.yaw_known
                    )
                    r.translation, r.rotation, r.add_s = e.translation, e.rotation, e.add_s
            ev.results.append(r)
        ids = {id(d) for d in matched if d is not None}
        ev.spurious += sum(1 for d in dets if id(d) not in ids and d.object_class != "unknown")
    return ev


def edge_rows(ev: Evaluation, layout: TableTop | None = None, margin: float = 0.06) -> list[ObjectResult]:
    """Objects within ``margin`` of the reachable area's border (where the thesis saw its errors)."""
    lay = layout or TableTop()
    out = []
    for r in ev.results:
        x, y = r.true_pose[0], r.true_pose[1]
        if (
            x < lay.reach_x[0] + margin
            or x > lay.reach_x[1] - margin
            or y < lay.reach_y[0] + margin
            or y > lay.reach_y[1] - margin
        ):
            out.append(r)
    return out


def evaluate_robot_world(
    system: Any,
    seeds: list[int],
    n_objects: tuple[int, int] = (2, 4),
    x_range: tuple[float, float] = (0.35, 0.78),
    y_range: tuple[float, float] = (-0.40, 0.40),
    measure_visibility: bool = True,
) -> Evaluation:
    """Like :func:`evaluate_scenes`, in the robot's own world (arm in view, physics-settled objects).

    ``system`` is a :class:`~services.perception.system.PerceptionSystem` over a
    :class:`~services.perception.source.SimulatedCamera`; it runs with its *calibrated* camera,
    so the errors include the calibration's.
    """
    import mujoco

    from shared import objects as catalogue

    ev = Evaluation()
    cam = system.camera
    world = cam.world
    pool = [
        n
        for n in catalogue.names(detectable_only=True)
        if catalogue.get(n).ycb_id and n in world.object_names
    ]
    m = world.model
    for seed in seeds:
        rng = np.random.default_rng(seed)
        names = list(rng.choice(pool, size=int(rng.integers(n_objects[0], n_objects[1] + 1)), replace=False))
        truth = world.random_scene(rng, names=names, x_range=x_range, y_range=y_range)
        world.reset_arm()
        placements = [(n, truth[n]) for n in names]
        cap = system.capture()
        ev.times_ms.append(cap.timings.get("pipeline_ms", math.nan))
        dets = cap.detections
        if measure_visibility:
            bodies = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in names]
            geoms = [[g for g in range(m.ngeom) if m.geom_bodyid[g] == b] for b in bodies]
            vis = []
            seg = cam.camera.render_segmentation(world.data)
            for k, n in enumerate(names):
                in_scene = int(np.isin(seg, geoms[k]).sum())
                world.park([o for o in names if o != n])
                alone = int(np.isin(cam.camera.render_segmentation(world.data), geoms[k]).sum())
                world.place(truth)
                vis.append(in_scene / alone if alone else 0.0)
        else:
            vis = [1.0] * len(names)
        matched = match(dets, placements)
        for (name, pose), det, v in zip(placements, matched, vis, strict=True):
            r = ObjectResult(seed, name, pose, v)
            if det is not None:
                r.detected_as = det.object_class
                r.confidence = det.confidence
                r.yaw_known = det.yaw_known
                r.details = dict(det.details)
                if det.object_class == name:
                    e = pose_error(
                        system.perceiver.library[name],
                        pose_to_matrix(det.pose),
                        pose_to_matrix(pose),
                        det.yaw_known,
                    )
                    r.translation, r.rotation, r.add_s = e.translation, e.rotation, e.add_s
            ev.results.append(r)
        ids = {id(d) for d in matched if d is not None}
        ev.spurious += sum(1 for d in dets if id(d) not in ids and d.object_class != "unknown")
    return ev
