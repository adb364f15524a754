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

from services.perception.camera import DepthNoise
from services.perception.metrics import pose_error
from services.perception.pipeline import Detection, ScenePerceiver
from services.sim.camera import MujocoRGBDCamera
from services.sim.tabletop import TableTop, build_tabletop, random_placements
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
        score_scene(ev, seed, placements, dets, vis, perceiver.library)
    return ev


def score_scene(
    ev: Evaluation,
    seed: int,
    placements: list[tuple[str, FloatArray]],
    dets: list[Detection],
    vis: list[float],
    library: Any,
) -> None:
    """Match one scene's detections to its true placements and add the per-object results
    (name, confidence, pose error for the correctly named) and the spurious count to ``ev``."""
    matched = match(dets, placements)
    for (name, pose), det, v in zip(placements, matched, vis, strict=True):
        r = ObjectResult(seed, name, pose, v)
        if det is not None:
            r.detected_as = det.object_class
            r.confidence = det.confidence
            r.yaw_known = det.yaw_known
            r.details = dict(det.details)
            if det.object_class == name:
                e = pose_error(library[name], pose_to_matrix(det.pose), pose_to_matrix(pose), det.yaw_known)
                r.translation, r.rotation, r.add_s = e.translation, e.rotation, e.add_s
        ev.results.append(r)
    ids = {id(d) for d in matched if d is not None}
    ev.spurious += sum(1 for d in dets if id(d) not in ids and d.object_class != "unknown")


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
    :class:`~services.sim.camera.SimulatedCamera`; it runs with its *calibrated* camera,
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
        score_scene(ev, seed, placements, dets, vis, system.perceiver.library)
    return ev


@dataclass
class RestingResult:
    """One layout with an object resting on a declared support fixture, as perceived."""

    seed: int
    true_pose: FloatArray
    visible: float  # fraction of the object's pixels not hidden by other objects
    detected: bool  # reported under its own name (confidence >= the threshold)
    error: FloatArray  # (3,) reported minus true position (m); NaN when not detected
    tilt: float  # rad between the reported and the true z axis; NaN when not detected
    support_declared: bool  # the fixture is in the scene, as a declared object
    unknown: int  # unknown detections other than the object's own (remnants of the fixture, say)
    others: dict[str, float] = field(default_factory=dict)  # other objects' translation errors (m)


def evaluate_on_support(
    system: Any,
    seeds: list[int],
    layout: str = "ring",
    name: str = "bearing_ring",
    support: str = "ring_holder",
    extra: tuple[str, ...] = (),
    measure_visibility: bool = True,
    on_table: bool = False,
) -> list[RestingResult]:
    """Lay out ``layout`` per seed in the system camera's world, perceive, score ``name``.

    The non-detectable objects on the table are declared at the simulator's poses, as the
    in-process evaluation and the perception service do (``PerceptionSystem.set_declared``).
    ``extra`` catalogue objects are then placed at random on the free table (the world's own
    non-overlap rule) and scored by translation in ``others``. ``on_table`` is the baseline:
    the support is taken away and the object lies on the table where the support stood.
    """
    import mujoco

    from services.perception.declared import DeclaredObject
    from services.sim.layouts import lay_out
    from shared import objects as catalogue
    from shared.geometry import quat_to_matrix

    cam = system.camera
    world = cam.world
    m = world.model
    body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, name)
    geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body]
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        truth = lay_out(world, None, layout, rng)
        if extra:
            world.random_scene(rng, names=list(extra), fixed=truth)
            truth = world.object_poses()
        if on_table:
            lowered = np.array(truth[name], dtype=np.float64)
            lowered[2] = truth[support][2] + 0.0005
            world.park([support])
            world.place({name: lowered})
            world.settle(0.2)
            truth = world.object_poses()
        fixtures = [n for n in truth if not catalogue.get(n).detectable]
        declared = [DeclaredObject(n, n, np.asarray(truth[n], float)) for n in fixtures]
        system.set_declared(declared)
        cap = system.capture()
        vis = 1.0
        if measure_visibility:
            in_scene = int(np.isin(cam.camera.render_segmentation(world.data), geoms).sum())
            world.park([o for o in truth if o != name])
            alone = int(np.isin(cam.camera.render_segmentation(world.data), geoms).sum())
            world.place(truth)
            vis = in_scene / alone if alone else 0.0
        true = np.asarray(truth[name], dtype=np.float64)
        (det,) = match(cap.detections, [(name, true)])
        r = RestingResult(
            seed,
            true,
            vis,
            det is not None and det.object_class == name,
            np.full(3, math.nan),
            math.nan,
            any(o.object_class == support and o.source == "declared" for o in cap.scene.objects),
            sum(d.object_class == "unknown" and d is not det for d in cap.detections),
        )
        if det is not None and r.detected:
            r.error = np.asarray(det.pose[:3] - true[:3], dtype=np.float64)
            z_det, z_true = quat_to_matrix(det.pose[3:])[:, 2], quat_to_matrix(true[3:])[:, 2]
            r.tilt = math.acos(float(np.clip(z_det @ z_true, -1.0, 1.0)))
        for o in extra:
            (d,) = match(cap.detections, [(o, truth[o])])
            r.others[o] = math.nan
            if d is not None and d.object_class == o:
                r.others[o] = float(np.linalg.norm(d.pose[:3] - truth[o][:3]))
        out.append(r)
    return out


def resting_summary(rows: list[RestingResult], min_visible: float = 0.5) -> dict[str, float]:
    """Detection rate (of objects at least ``min_visible`` visible) and position errors (mm)."""
    sel = [r for r in rows if r.visible >= min_visible]
    hit = [r for r in sel if r.detected]
    out: dict[str, float] = {
        "layouts": len(rows),
        "visible": len(sel),
        "detected": len(hit),
        "rate": len(hit) / max(1, len(sel)),
    }
    if hit:
        e = np.abs(np.array([r.error for r in hit])) * 1e3
        n = np.linalg.norm(e, axis=1)
        out.update(
            median_mm=float(np.median(n)),
            p95_mm=float(np.percentile(n, 95)),
            max_mm=float(n.max()),
            max_xy_mm=float(np.hypot(e[:, 0], e[:, 1]).max()),
            max_z_mm=float(e[:, 2].max()),
            max_tilt_deg=float(np.degrees(max(r.tilt for r in hit))),
        )
    return out
