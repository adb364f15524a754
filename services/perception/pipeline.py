"""RGB-D image → named objects with 6D poses in the robot base frame.

Steps: back-project with the calibrated intrinsics and camera pose, crop to the workspace, find
the table plane, cluster what stands on it, identify each cluster against the model library
(height and colour select candidates, the registration fit decides), pose it with the
upright-prior ICP, and score a confidence. A cluster that no model explains with confidence
≥ 0.7 (the thesis' detection threshold) is reported as ``unknown``, never under a wrong name.

Why clusters are explained greedily: objects closer than the clustering distance (~15 mm) merge
into one cluster; the best model is fitted first, the points it explains are taken away, and
what remains is clustered and identified again. A mug's handle can split off as its own small
cluster: small clusters lying on an already posed model are absorbed by it.

Objects resting on a declared support fixture (the bearing ring lying on the ring holder's
post) are handled in one place, :meth:`ScenePerceiver.predict`: each cluster whose lowest
points lie on a support's top is moved down by the support's height, identified and posed
exactly as an object on the table (height above the support, upright prior with its bottom on
the support's top), and its pose is raised back by that height.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from services.perception.camera import CameraIntrinsics
from services.perception.library import ModelLibrary, ObjectModel
from services.perception.occlusion import HiddenTable, hidden_table
from services.perception.pose import (
    DepthView,
    PoseFit,
    UprightPoseEstimator,
    footprint_rectangle,
    upright_transform,
)
from services.perception.segmentation import (
    Cluster,
    Support,
    TableScene,
    TableSegmenter,
    Workspace,
    resting_support,
)
from shared.geometry import invert_transform, matrix_to_pose

FloatArray = NDArray[np.float64]

#: Below this confidence a detection is not reported under a model's name (thesis 4.1.1).
CONFIDENCE_THRESHOLD = 0.7


@dataclass
class Detection:
    """One thing on the table as perception sees it (base frame)."""

    name: str
    object_class: str  # catalogue name, or "unknown"
    pose: FloatArray  # [x, y, z, qx, qy, qz, qw], object frame in the base frame
    size: FloatArray  # (3,) extents in the object frame
    confidence: float
    symmetry: str
    yaw_known: bool = True
    n_points: int = 0
    candidate: str | None = None  # best model of an unknown detection (for diagnostics)
    details: dict[str, float] = field(default_factory=dict)


def chromaticity(rgb: FloatArray) -> FloatArray:
    """Brightness-free colour ``(r, g, b) / (r + g + b)``: shading changes brightness, not this."""
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb / np.maximum(rgb.sum(axis=-1, keepdims=True), 1e-6)


class ScenePerceiver:
    """The detection and pose pipeline (scikit-learn style: parameters here, arrays in ``predict``)."""

    def __init__(
        self,
        library: ModelLibrary | None = None,
        workspace: Workspace | None = None,
        segmenter: TableSegmenter | None = None,
        estimator: UprightPoseEstimator | None = None,
        confidence_threshold: float = CONFIDENCE_THRESHOLD,
        height_below: float = 0.022,
        height_above: float = 0.012,
        color_tolerance: float = 0.12,
        max_split_depth: int = 3,
        small_piece_points: int = 150,
        yaw_support: float = 0.45,
        support_below: float = 0.005,
        support_above: float = 0.012,
        support_margin: float = 0.015,
    ) -> None:
        self.library = library or ModelLibrary()
        self.segmenter = segmenter or TableSegmenter(workspace)
        self.estimator = estimator or UprightPoseEstimator()
        self.confidence_threshold = confidence_threshold
        self.height_below = height_below
        self.height_above = height_above
        self.color_tolerance = color_tolerance
        self.max_split_depth = max_split_depth
        self.small_piece_points = small_piece_points
        self.yaw_support = yaw_support
        self.support_below = support_below
        self.support_above = support_above
        self.support_margin = support_margin
        self.timings: dict[str, float] = {}
        self.table: TableScene | None = None
        #: the table the camera could not see in the last image (:mod:`.occlusion`)
        self.hidden: HiddenTable | None = None

    # -- identification -------------------------------------------------------------------
    def candidates(self, cluster: Cluster) -> list[ObjectModel]:
        """Models whose height and colour are compatible with the cluster."""
        h = cluster.height
        # colour of the top: it belongs to the tallest thing, whose height is being matched
        # (a cluster of two touching objects has a mixed colour overall)
        top = cluster.points[:, 2] > h - 0.015
        chroma = chromaticity(np.median(cluster.colors[top] if top.sum() >= 5 else cluster.colors, axis=0))
        out = []
        for m in self.library:
            if not (m.height - self.height_below <= h <= m.height + self.height_above):
                continue
            if np.linalg.norm(chroma - chromaticity(m.color)) > self.color_tolerance:
                continue
            out.append(m)
        return out

    def confidence(self, fit: PoseFit, cluster: Cluster) -> float:
        """How sure we are that ``fit`` is this object at this pose (0..1).

        Product of: the share of observed points the posed model explains (8 mm), a penalty for
        model surface the camera sees through (relative to the surface the depth confirms), a
        penalty when little of the model's camera-facing
        surface is confirmed by the depth (a half-covered object is posed from less evidence: its
        confidence drops, from 1 at 60 % support to 0.6 at none), and colour.
        """
        conf = float(fit.explained.mean()) if len(fit.explained) else 0.0
        vis = fit.visibility
        if vis is not None:
            # seen-through model surface, relative to the confirmed surface: a pose that sticks
            # out into empty space is wrong, the more so the less of the object is seen
            conf *= max(0.0, 1.0 - 3.0 * vis.violation / max(vis.support, 0.3))
            conf *= 0.6 + 0.4 * min(1.0, vis.support / 0.6)
            if fit.model.yaw_symmetry != "cylindrical" and fit.yaw_known and vis.support < self.yaw_support:
                # a box seen by less than half its facing surface: position holds, yaw may not
                # (measured: 6-11 deg off at 35-40 % support), so it must not look confident
                conf *= (vis.support / self.yaw_support) ** 2
        own = cluster.colors[fit.explained] if fit.explained.sum() >= 5 else cluster.colors
        chroma = chromaticity(np.median(own, axis=0))
        dc = float(np.linalg.norm(chroma - chromaticity(fit.model.color)))
        conf *= max(0.0, 1.0 - (dc / self.color_tolerance) ** 2 * 0.3)
        if not fit.upright:
            conf *= 0.9
        return float(np.clip(conf, 0.0, 1.0))

    # -- the pipeline -----------------------------------------------------------------------
    def predict(
        self,
        rgb: NDArray[np.uint8],
        depth: NDArray[np.float32],
        intrinsics: CameraIntrinsics,
        camera_in_base: FloatArray,
    ) -> list[Detection]:
        """Objects on the table in this RGB-D image, posed in the robot base frame."""
        rgb = np.asarray(rgb)
        depth = np.asarray(depth)
        if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
            raise ValueError(f"RGB image must be (H, W, 3) uint8, got {rgb.shape} {rgb.dtype}")
        if depth.shape != (intrinsics.height, intrinsics.width):
            raise ValueError(
                f"depth image {depth.shape} does not match the intrinsics "
                f"{intrinsics.height}x{intrinsics.width}"
            )
        camera_in_base = np.asarray(camera_in_base, dtype=np.float64)
        if camera_in_base.shape != (4, 4) or not np.all(np.isfinite(camera_in_base)):
            raise ValueError("camera pose must be a finite 4x4 transform")
        t0 = time.perf_counter()
        pts, cols = self.segmenter.points_in_base(rgb, depth, intrinsics, camera_in_base)
        t1 = time.perf_counter()
        table = self.segmenter.segment(pts, cols)
        self.table = table
        t2 = time.perf_counter()
        view = DepthView.build(depth, intrinsics, invert_transform(table.table_in_base) @ camera_in_base)
        fits: list[tuple[PoseFit, Cluster, float, FloatArray]] = []
        unknown: list[tuple[Cluster, FloatArray]] = []
        for height, clusters in self._by_support(table):
            # everything below happens in the frame of what these clusters rest on
            frame = table.table_in_base @ upright_transform(0.0, 0.0, 0.0, height)
            f, u = self._explain_all(clusters, view.raised(height))
            fits.extend((fit, cl, conf, frame) for fit, cl, conf in f)
            unknown.extend((cl, frame) for cl in u)
        t3 = time.perf_counter()
        dets = self._detections(fits, unknown)
        t4 = time.perf_counter()
        self.hidden = hidden_table(
            depth,
            intrinsics,
            camera_in_base,
            table.table_in_base,
            self.segmenter.workspace,
            occupied=self._occupied_xy(table),
        )
        self.timings = {
            "backproject_ms": (t1 - t0) * 1e3,
            "segment_ms": (t2 - t1) * 1e3,
            "identify_pose_ms": (t3 - t2) * 1e3,
            "hidden_ms": (time.perf_counter() - t4) * 1e3,
            "total_ms": (time.perf_counter() - t0) * 1e3,
        }
        return dets

    @staticmethod
    def _occupied_xy(table: TableScene) -> FloatArray:
        """Base-frame x, y of every clustered point: where something is seen standing."""
        if not table.clusters:
            return np.zeros((0, 2))
        pts = np.vstack([cl.points for cl in table.clusters])
        T = table.table_in_base
        return pts @ T[:2, :3].T + T[:2, 3]

    def _by_support(self, table: TableScene) -> list[tuple[float, list[Cluster]]]:
        """Clusters grouped by what they rest on, each moved down to it: ``(height, clusters)``.

        The table comes first (height 0, clusters as segmented); a cluster on a support's top
        is lowered by the support's height so that it stands at z = 0 like an object on the
        table, and cluster height, candidates and the upright prior all apply unchanged.
        """
        on_table: list[Cluster] = []
        raised: dict[Support, list[Cluster]] = {}
        for cl in table.clusters:
            s = resting_support(
                cl, table.supports, self.support_below, self.support_above, self.support_margin
            )
            if s is None:
                on_table.append(cl)
            else:
                lowered = cl.points - np.array([0.0, 0.0, s.top])
                raised.setdefault(s, []).append(Cluster(lowered, cl.colors))
        return [(0.0, on_table)] + [(s.top, cls) for s, cls in raised.items()]

    def _explain_all(
        self, clusters: list[Cluster], view: DepthView
    ) -> tuple[list[tuple[PoseFit, Cluster, float]], list[Cluster]]:
        """Identify and pose the clusters standing on one surface (its frame: z = 0 on it)."""
        fits: list[tuple[PoseFit, Cluster, float]] = []
        unknown: list[Cluster] = []
        for cl in clusters:
            start = len(fits)
            self._explain(cl, view, fits, unknown, 0)
            if len(fits) - start > 1:
                fits[start:] = self._share_points(cl, fits[start:], view)
        fits = self._merge_duplicates(fits, view)
        return fits, self._absorb(unknown, fits, view)

    def _best_fit(self, cl: Cluster, view: DepthView) -> tuple[PoseFit, float] | None:
        best: tuple[PoseFit, float] | None = None
        top = cl.top()
        for m in self.candidates(cl):
            fit = self.estimator.fit(m, cl.points, view, seed_points=top)
            conf = self.confidence(fit, cl)
            if best is None or conf > best[1]:
                best = (fit, conf)
        return best

    def _explain(
        self,
        cl: Cluster,
        view: DepthView,
        fits: list[tuple[PoseFit, Cluster, float]],
        unknown: list[Cluster],
        depth: int,
    ) -> None:
        best = self._best_fit(cl, view)
        if best is None:
            unknown.append(cl)
            return
        fit, conf = best
        n_left = int((~fit.explained).sum())
        min_pts = self.segmenter.min_cluster_points
        if depth < self.max_split_depth and n_left >= max(min_pts, 0.12 * len(cl.points)):
            # more than one thing in this cluster? keep what the model explains, explain the rest
            rest_pts, rest_cols = cl.points[~fit.explained], cl.colors[~fit.explained]
            sub_fits: list[tuple[PoseFit, Cluster, float]] = []
            sub_unknown: list[Cluster] = []
            for sub in self._recluster(rest_pts, rest_cols):
                self._explain(sub, view, sub_fits, sub_unknown, depth + 1)
            if not any(c >= self.confidence_threshold for _, _, c in sub_fits):
                # the rest is no known object: rather than a model squeezed into part of an
                # unknown thing, the whole cluster is reported as unknown (never a wrong name)
                unknown.append(cl)
                return
            mine = Cluster(cl.points[fit.explained], cl.colors[fit.explained])
            if len(mine.points) >= min_pts:
                refit = self.estimator.fit(fit.model, mine.points, view, init=fit.transform)
                fits.append((refit, mine, self.confidence(refit, mine)))
            fits.extend(sub_fits)
            unknown.extend(sub_unknown)
            return
        fits.append((fit, cl, conf))

    def _share_points(
        self, cl: Cluster, fits: list[tuple[PoseFit, Cluster, float]], view: DepthView
    ) -> list[tuple[PoseFit, Cluster, float]]:
        """One cluster held several objects: give each point to the nearest posed model, refit each.

        The greedy split fits the first object to the merged cloud; refitting it to the points
        the others do not explain better keeps a wrong first guess from confirming itself.
        """
        dists = np.stack([self.estimator._residuals(f.model, cl.points, f.transform) for f, _, _ in fits])
        owner = np.argmin(dists, axis=0)
        out = []
        for k, (fit, old, conf) in enumerate(fits):
            mine = (owner == k) & (dists[k] < self.estimator.explain_distance)
            if mine.sum() < self.segmenter.min_cluster_points:
                out.append((fit, old, conf))
                continue
            sub = Cluster(cl.points[mine], cl.colors[mine])
            refit = self.estimator.fit(fit.model, sub.points, view, init=fit.transform)
            out.append((refit, sub, self.confidence(refit, sub)))
        return out

    def _recluster(self, pts: FloatArray, cols: FloatArray) -> list[Cluster]:
        import open3d as o3d

        if len(pts) < self.segmenter.min_cluster_points:
            return []
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(pts))
        labels = np.asarray(pcd.cluster_dbscan(self.segmenter.cluster_eps, 5))
        out = []
        for lab in range(int(labels.max()) + 1 if len(labels) else 0):
            m = labels == lab
            if m.sum() >= self.segmenter.min_cluster_points:
                out.append(Cluster(pts[m], cols[m]))
        return out

    def _merge_duplicates(
        self, fits: list[tuple[PoseFit, Cluster, float]], view: DepthView
    ) -> list[tuple[PoseFit, Cluster, float]]:
        """Two fits of the same model at nearly the same place are one object split in two."""
        merged = True
        while merged:
            merged = False
            for i in range(len(fits)):
                for j in range(i + 1, len(fits)):
                    a, b = fits[i], fits[j]
                    if a[0].model.name != b[0].model.name:
                        continue
                    gap = np.linalg.norm(a[0].transform[:2, 3] - b[0].transform[:2, 3])
                    near = gap <= 0.4 * min(a[0].model.size[0], a[0].model.size[1])
                    # two weak pieces of one object seen on both sides of something in front of it
                    weak = max(a[2], b[2]) < self.confidence_threshold and _cloud_gap(a[1], b[1]) < float(
                        np.hypot(*a[0].model.size[:2])
                    )
                    if not (near or weak):
                        continue
                    cl = Cluster(np.vstack([a[1].points, b[1].points]), np.vstack([a[1].colors, b[1].colors]))
                    fit = self.estimator.fit(a[0].model, cl.points, view, seed_points=cl.top())
                    conf = self.confidence(fit, cl)
                    if weak and not near and conf < max(a[2], b[2]):
                        continue  # not one object after all
                    fits = [f for k, f in enumerate(fits) if k not in (i, j)] + [(fit, cl, conf)]
                    merged = True
                    break
                if merged:
                    break
        return fits

    def _absorb(
        self, unknown: list[Cluster], fits: list[tuple[PoseFit, Cluster, float]], view: DepthView
    ) -> list[Cluster]:
        """Give small unknown pieces to the object they belong to (a split-off handle, an edge).

        A piece lying on a posed model is dropped. A small piece next to a posed object's points
        is joined to them if the object, refitted to both, still explains it all as confidently
        (the mug's handle, seen apart from the body, then also fixes the mug's yaw).
        """
        keep = []
        for cl in unknown:
            if not fits:
                keep.append(cl)
                continue
            posed = np.vstack(
                [f.model.points @ f.transform[:3, :3].T + f.transform[:3, 3] for f, _, _ in fits]
            )
            d, _ = cKDTree(posed).query(cl.points)
            if np.mean(d < 0.012) > 0.6:
                continue
            joined = False
            if len(cl.points) <= self.small_piece_points:
                gaps = [_cloud_gap(c, cl) for _, c, _ in fits]
                k = int(np.argmin(gaps))
                fit, own, conf = fits[k]
                if gaps[k] < 0.02:
                    union = Cluster(np.vstack([own.points, cl.points]), np.vstack([own.colors, cl.colors]))
                    refit = self.estimator.fit(fit.model, union.points, view, init=fit.transform)
                    new_conf = self.confidence(refit, union)
                    if refit.explained[len(own.points) :].mean() > 0.6 and new_conf >= conf - 0.02:
                        fits[k] = (refit, union, new_conf)
                        joined = True
            if not joined:
                keep.append(cl)
        return keep

    def _detections(
        self,
        fits: list[tuple[PoseFit, Cluster, float, FloatArray]],
        unknown: list[tuple[Cluster, FloatArray]],
    ) -> list[Detection]:
        """Fits and unknown clusters, each in the frame of what it rests on, as base-frame detections."""
        dets: list[Detection] = []
        counts: dict[str, int] = {}

        def unique(name: str) -> str:
            counts[name] = counts.get(name, 0) + 1
            return name if counts[name] == 1 else f"{name}_{counts[name]}"

        fits = sorted(fits, key=lambda f: (f[0].model.name, f[0].transform[0, 3], f[0].transform[1, 3]))
        for fit, cl, conf, frame in fits:
            T = frame @ fit.transform
            details = {"fitness": fit.fitness, "rmse_mm": fit.rmse * 1e3}
            if fit.visibility is not None:
                details.update(
                    violation=fit.visibility.violation,
                    occlusion=fit.visibility.occlusion,
                    support=fit.visibility.support,
                )
            if conf >= self.confidence_threshold:
                dets.append(
                    Detection(
                        unique(fit.model.name),
                        fit.model.name,
                        matrix_to_pose(T),
                        fit.model.size.copy(),
                        conf,
                        fit.model.report_symmetry,
                        fit.yaw_known or fit.model.yaw_symmetry == "cylindrical",
                        len(cl.points),
                        None,
                        details,
                    )
                )
            else:
                dets.append(self._unknown(cl, frame, unique, conf, fit.model.name, details))
        for cl, frame in unknown:
            dets.append(self._unknown(cl, frame, unique, 0.0, None, {}))
        return dets

    def _unknown(
        self,
        cl: Cluster,
        frame: FloatArray,
        unique: object,
        conf: float,
        candidate: str | None,
        details: dict[str, float],
    ) -> Detection:
        """A cluster no model explains: its footprint box on what it rests on (``frame``)."""
        cx, cy, w, l, ang = footprint_rectangle(cl.points)
        T = frame @ upright_transform(cx, cy, ang)
        name = unique("unknown")  # type: ignore[operator]
        return Detection(
            name,
            "unknown",
            matrix_to_pose(T),
            np.array([w, l, cl.height]),
            float(conf),
            "none",
            False,
            len(cl.points),
            candidate,
            details,
        )


def _cloud_gap(a: Cluster, b: Cluster) -> float:
    """Smallest distance between two clusters' points."""
    return float(cKDTree(a.points).query(b.points)[0].min())


def angle_wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi
