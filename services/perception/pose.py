"""6D pose of an upright object from its partial point cloud: the upright-prior registration.

Why an upright prior (measured in this project: docs/perception.md): objects stand on the table, so the table
plane fixes roll, pitch and height and leaves (x, y, yaw). Seeding yaw from the footprint's
minimum-area rectangle (4 hypotheses for boxes, 1 for round objects, 12 for the mug) and running
coarse-to-fine point-to-plane ICP in those three degrees of freedom is reliable; global feature
registration (FPFH + RANSAC) flipped boxes and turned cans upside down, and ICP with no prior
failed on half the objects. A last unconstrained open3d point-to-plane ICP step checks the
upright assumption: if the object is really tilted (tipped over), its 6-DoF result is kept.

Hypotheses are ranked by how much of the observed cloud the posed model explains minus how much
of the model the camera sees *through* (free-space violation): a wrong yaw that fits the visible
side but would stick out into space the camera sees empty is rejected.

Frames: the *table frame* has z along the plane normal and its origin on the plane; all points
here are in it. Poses are 4x4 object-to-table transforms.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from services.perception.camera import CameraIntrinsics
from services.perception.library import ObjectModel
from shared.geometry import invert_transform

FloatArray = NDArray[np.float64]

_DAMP3 = 1e-6 * np.eye(3)
_DAMP2 = 1e-6 * np.eye(2)


class NearestGrid:
    """Approximate nearest model point by lookup: a voxel grid over the model's box (plus
    ``reach``) holding the index of the model point nearest each voxel centre.

    Why: the KD-tree query was most of the pose step's time (a few hundred points, about ten
    times per ICP run, a dozen runs per object). A lookup is a handful of array operations.
    The neighbour it gives is within half a voxel diagonal of the true one, so it serves the
    hypothesis search; the final refinement and every score use the exact KD-tree. Points
    outside the grid are farther than ``reach`` from the model: no neighbour.
    """

    def __init__(
        self, points: FloatArray, tree: cKDTree, voxel: float = 0.0025, reach: float = 0.021
    ) -> None:
        self.voxel = voxel
        self.lo = points.min(axis=0) - reach
        shape = np.ceil((points.max(axis=0) + reach - self.lo) / voxel).astype(np.int64) + 1
        self.shape = shape
        axes = [self.lo[k] + (np.arange(shape[k]) + 0.5) * voxel for k in range(3)]
        centres = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
        _, idx = tree.query(centres, distance_upper_bound=reach + voxel)
        idx = np.where(idx < len(points), idx, -1)  # beyond reach: no model point
        self.index = idx.astype(np.int32)
        self.strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)

    def query(self, q: FloatArray) -> NDArray[np.int64]:
        """Index of (about) the nearest model point per row of ``q``; -1 where none is near."""
        cell = np.floor((q - self.lo) * (1.0 / self.voxel)).astype(np.int64)
        inside = np.all((cell >= 0) & (cell < self.shape), axis=1)
        flat = np.where(inside, cell @ self.strides, 0)
        return np.where(inside, self.index[flat], -1).astype(np.int64)


#: Grids by model identity (name and sample count): built once per process, on first use.
_GRIDS: dict[tuple[str, int], NearestGrid] = {}


@dataclass(frozen=True)
class DepthView:
    """What the camera saw, for free-space and occlusion checks of a posed model."""

    depth: NDArray[np.float32]  # planar metric depth, 0 = no return
    intrinsics: CameraIntrinsics
    camera_in_table: FloatArray  # 4x4 camera (OpenCV axes) pose in the table frame
    #: Nearest depth in each pixel's 3x3 neighbourhood (no return = far). A model point only
    #: violates free space if the camera sees past it here too, so a pose a pixel off at the
    #: object's outline is not punished as if it stuck out into empty space.
    depth_near: NDArray[np.float32] | None = None

    @classmethod
    def build(
        cls, depth: NDArray[np.float32], intrinsics: CameraIntrinsics, camera_in_table: FloatArray
    ) -> DepthView:
        far = np.where(depth > 0, depth, np.float32(1e6)).astype(np.float32)
        near = np.asarray(cv2.erode(far, np.ones((3, 3), np.uint8)), dtype=np.float32)
        return cls(depth, intrinsics, camera_in_table, near)

    def raised(self, height: float) -> DepthView:
        """The same view in a frame ``height`` above the table frame (a support's top).

        Objects resting on a support fixture are posed in a frame whose z = 0 is the support's
        top; their free-space checks must project from there.
        """
        if height == 0.0:
            return self
        lower = np.eye(4)
        lower[2, 3] = -height
        return DepthView(self.depth, self.intrinsics, lower @ self.camera_in_table, self.depth_near)


@dataclass(frozen=True)
class Visibility:
    """How the camera's depth agrees with a posed model's camera-facing surface points."""

    in_view: int  # camera-facing model points inside the image with a depth return
    supported: int  # measured depth agrees with the model (within the margin)
    violated: int  # the camera sees past where the model says a surface is
    occluded: int  # something nearer hides the model point

    @property
    def violation(self) -> float:
        return self.violated / self.in_view if self.in_view else 1.0

    @property
    def support(self) -> float:
        return self.supported / self.in_view if self.in_view else 0.0

    @property
    def occlusion(self) -> float:
        return self.occluded / self.in_view if self.in_view else 1.0


@dataclass(frozen=True)
class PoseFit:
    """A posed model and how well it explains the observation."""

    model: ObjectModel
    transform: FloatArray  # 4x4 object -> table
    fitness: float  # fraction of observed points within the inlier distance of the model
    rmse: float  # RMS point-to-model distance of those inliers (m)
    visibility: Visibility | None
    score: float  # fitness - violation penalty (what ranks hypotheses)
    upright: bool  # False when the final 6-DoF check found the object tilted
    yaw_known: bool  # False when the yaw-fixing feature (mug handle) was not seen
    explained: NDArray[np.bool_]  # per observed point: within the explain distance of the model

    @property
    def yaw(self) -> float:
        return math.atan2(self.transform[1, 0], self.transform[0, 0])


def upright_transform(x: float, y: float, yaw: float, z: float = 0.0) -> FloatArray:
    """Object -> table transform of an upright pose (built directly: this runs per ICP call)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0, x], [s, c, 0.0, y], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])


def footprint_rectangle(points: FloatArray) -> tuple[float, float, float, float, float]:
    """Minimum-area rectangle of the points' xy: ``(cx, cy, width, length, angle_rad)``."""
    (cx, cy), (w, h), ang = cv2.minAreaRect(points[:, :2].astype(np.float32))
    return float(cx), float(cy), float(w), float(h), math.radians(float(ang))


class UprightPoseEstimator:
    """Fit one :class:`ObjectModel` to an observed cluster (table frame) by upright-prior ICP.

    Parameters are the measured defaults: coarse-to-fine correspondence distances 20 → 10 → 5 mm,
    at most ``max_points`` observed points during the hypothesis search.
    """

    def __init__(
        self,
        distances: tuple[float, ...] = (0.02, 0.01, 0.005),
        iterations: int = 12,
        coarse_iterations: int = 12,
        final_points: int = 5000,
        converged_m: float = 2e-5,
        converged_rad: float = 2e-4,
        coarse_converged_m: float = 2e-4,
        coarse_converged_rad: float = 2e-3,
        inlier_distance: float = 0.005,
        explain_distance: float = 0.008,
        violation_margin: float = 0.012,
        violation_weight: float = 1.0,
        max_points: int = 300,
        keep_best: int = 3,
        tilt_check: bool = True,
        tilt_tolerance_deg: float = 8.0,
        rival_margin: float = 0.03,
        min_feature_points: int = 25,
        seed: int = 0,
        exact_search: bool = False,
    ) -> None:
        if not distances or any(d <= 0 for d in distances):
            raise ValueError("ICP distances must be positive")
        self.distances = distances
        self.iterations = iterations
        self.coarse_iterations = coarse_iterations
        self.final_points = final_points
        self.converged_m = converged_m
        self.converged_rad = converged_rad
        # the coarse stage only ranks the yaw hypotheses: a tenth of a millimetre is converged
        self.coarse_converged_m = coarse_converged_m
        self.coarse_converged_rad = coarse_converged_rad
        self.inlier_distance = inlier_distance
        self.explain_distance = explain_distance
        self.violation_margin = violation_margin
        self.violation_weight = violation_weight
        self.max_points = max_points
        self.keep_best = keep_best
        self.tilt_check = tilt_check
        self.tilt_tolerance_deg = tilt_tolerance_deg
        self.rival_margin = rival_margin
        self.min_feature_points = min_feature_points
        self.seed = seed
        #: exact KD-tree neighbours in the hypothesis search too (slower; the final step always is)
        self.exact_search = exact_search
        self._trees: dict[str, cKDTree] = {}

    # -- the 3-DoF (x, y, yaw) point-to-plane ICP ---------------------------------------------
    def _tree(self, model: ObjectModel) -> cKDTree:
        tree = self._trees.get(model.name)
        if tree is None:
            tree = cKDTree(model.points)
            self._trees[model.name] = tree
        return tree

    def _grid(self, model: ObjectModel) -> NearestGrid:
        key = (model.name, len(model.points))
        grid = _GRIDS.get(key)
        if grid is None:
            grid = NearestGrid(model.points, self._tree(model), reach=max(self.distances) + 0.001)
            _GRIDS[key] = grid
        return grid

    def _icp(
        self,
        model: ObjectModel,
        obs: FloatArray,
        T: FloatArray,
        max_dist: float,
        iterations: int,
        converged_m: float | None = None,
        converged_rad: float | None = None,
        exact: bool = True,
    ) -> FloatArray:
        """Point-to-plane ICP in (x, y, yaw) from ``T``; stops once a step is below the limits.

        Written for few numpy calls per iteration (the clouds are a few hundred points, so the
        per-call overhead, not the arithmetic, is what costs): the residual ``n·(q - m)`` is
        evaluated in the object frame, where it equals the table-frame one, and only the
        Jacobian's columns are rotated into the table frame.
        """
        tree = self._tree(model)
        grid = None if exact else self._grid(model)
        conv_m = self.converged_m if converged_m is None else converged_m
        conv_rad = self.converged_rad if converged_rad is None else converged_rad
        x, y = float(T[0, 3]), float(T[1, 3])
        yaw = math.atan2(T[1, 0], T[0, 0])
        # A round body's yaw is not observable (its yaw column is a mix of the x and y ones): a
        # free yaw then takes big arbitrary steps about the table origin that drag x, y away
        # (the bearing ring seen by ~80 points walked 0.6 m off). Round bodies are fitted in x, y.
        free_yaw = model.yaw_symmetry != "cylindrical" or len(model.yaw_feature) > 0
        ox, oy = np.ascontiguousarray(obs[:, 0]), np.ascontiguousarray(obs[:, 1])
        q = np.empty((len(obs), 3))
        q[:, 2] = obs[:, 2]
        points, normals = model.points, model.normals
        huber = 0.3 * max_dist
        for _ in range(iterations):
            c, s = math.cos(yaw), math.sin(yaw)
            # observed points in the object frame
            dx, dy = ox - x, oy - y
            q[:, 0] = c * dx + s * dy
            q[:, 1] = c * dy - s * dx
            if grid is None:
                dist, idx = tree.query(q, distance_upper_bound=max_dist)
                ok = np.isfinite(dist)
                if np.count_nonzero(ok) < 6:
                    break
                idx = idx[ok]
                qk = q[ok]
                m = points[idx]
            else:
                idx = grid.query(q)
                diff = q - points[idx]
                ok = (idx >= 0) & (np.einsum("ij,ij->i", diff, diff) < max_dist * max_dist)
                if np.count_nonzero(ok) < 6:
                    break
                idx = idx[ok]
                qk = q[ok]
                m = points[idx]
            n = normals[idx]
            r = np.einsum("ij,ij->i", n, qk - m)  # == n_t·(p - m_t) in the table frame
            # table-frame normal and model point under the current pose (x, y only needed)
            ntx, nty = c * n[:, 0] - s * n[:, 1], s * n[:, 0] + c * n[:, 1]
            mtx, mty = c * m[:, 0] - s * m[:, 1] + x, s * m[:, 0] + c * m[:, 1] + y
            # increment applied on the left: m -> Rz(dθ) m + dt
            w = 1.0 / np.maximum(1.0, np.abs(r) * (1.0 / huber))  # Huber-like weights
            if free_yaw:
                J = np.stack([ntx, nty, nty * mtx - ntx * mty])
                Jw = J * w
                d = np.linalg.solve(Jw @ J.T + _DAMP3, Jw @ r)
                dth = min(0.3, max(-0.3, float(d[2])))
            else:
                J = np.stack([ntx, nty])
                Jw = J * w
                d = np.linalg.solve(Jw @ J.T + _DAMP2, Jw @ r)
                dth = 0.0
            d0, d1 = float(d[0]), float(d[1])
            cd, sd = math.cos(dth), math.sin(dth)
            x, y = cd * x - sd * y + d0, sd * x + cd * y + d1
            yaw += dth
            if abs(d0) + abs(d1) < conv_m and abs(dth) < conv_rad:
                break
        return upright_transform(x, y, yaw)

    # -- scoring ------------------------------------------------------------------------------
    def _residuals(self, model: ObjectModel, obs: FloatArray, T: FloatArray) -> FloatArray:
        inv = invert_transform(T)
        q = obs @ inv[:3, :3].T + inv[:3, 3]
        dist, _ = self._tree(model).query(q)
        return np.asarray(dist)

    def visibility(self, model: ObjectModel, T: FloatArray, view: DepthView) -> Visibility:
        """Compare the posed model's camera-facing points with the measured depth."""
        cam_T = invert_transform(view.camera_in_table) @ T  # object -> camera
        pts = model.points @ cam_T[:3, :3].T + cam_T[:3, 3]
        nrm = model.normals @ cam_T[:3, :3].T
        facing = np.sum(nrm * pts, axis=1) < 0.0
        facing &= pts[:, 2] > 0.05
        pts = pts[facing]
        u, v = view.intrinsics.project(pts)
        ui, vi = np.round(u).astype(np.int64), np.round(v).astype(np.int64)
        inside = (ui >= 0) & (ui < view.intrinsics.width) & (vi >= 0) & (vi < view.intrinsics.height)
        ui, vi, z = ui[inside], vi[inside], pts[inside, 2]
        d = view.depth[vi, ui].astype(np.float64)
        near = view.depth_near[vi, ui].astype(np.float64) if view.depth_near is not None else d
        ret = d > 0
        d, z, near = d[ret], z[ret], near[ret]
        margin = self.violation_margin
        supported = int(np.sum(np.abs(d - z) <= margin))
        violated = int(np.sum((d > z + margin) & (near > z + margin)))
        occluded = int(np.sum(d < z - margin))
        return Visibility(int(len(z)), supported, violated, occluded)

    def _score(
        self,
        model: ObjectModel,
        obs: FloatArray,
        T: FloatArray,
        view: DepthView | None,
        res: FloatArray | None = None,
    ) -> tuple[float, float, float, Visibility | None]:
        """Rank of a pose; ``res`` are the residuals of ``obs`` at ``T`` when already known."""
        if res is None:
            res = self._residuals(model, obs, T)
        inl = res < self.inlier_distance
        fitness = float(inl.mean()) if len(res) else 0.0
        rmse = float(np.sqrt(np.mean(res[inl] ** 2))) if inl.any() else math.inf
        vis = self.visibility(model, T, view) if view is not None else None
        score = fitness - (self.violation_weight * vis.violation if vis is not None else 0.0)
        return score, fitness, rmse, vis

    # -- the search ---------------------------------------------------------------------------
    @staticmethod
    def _hypotheses(model: ObjectModel) -> list[tuple[float, float, float]]:
        """Starts of the coarse search: (dx, dy, dyaw) from the footprint's centre and angle.

        A body whose yaw the search turns gets the model's yaw hypotheses. A round one has no yaw
        to try, but its centre is not where its few visible points suggest: a thin wall seen from
        one side fits about as well a wall's width off (the bearing ring, 73 points of an 8 mm
        wall: 7.8 mm off from the footprint's centre, score 0.93; the true pose, from a start
        8 mm aside, 1.00). So a round body is also started an eighth of its diameter off in each
        of four directions, and the best score wins.
        """
        if model.yaw_symmetry == "cylindrical" and len(model.yaw_feature) == 0:
            d = 0.125 * float(min(model.size[0], model.size[1]))
            return [(0.0, 0.0, 0.0), (d, 0.0, 0.0), (-d, 0.0, 0.0), (0.0, d, 0.0), (0.0, -d, 0.0)]
        return [(0.0, 0.0, dyaw) for dyaw in model.yaw_hypotheses]

    def fit(
        self,
        model: ObjectModel,
        cluster: FloatArray,
        view: DepthView | None = None,
        seed_points: FloatArray | None = None,
        init: FloatArray | None = None,
    ) -> PoseFit:
        """Best pose of ``model`` for the observed ``cluster`` (N, 3) in the table frame.

        ``seed_points`` (default: the cluster) give the footprint rectangle that seeds x, y and yaw;
        the pipeline passes the points near the cluster's top, which outline the whole footprint
        even when the camera sees only one side. ``init`` (4x4) seeds from a pose instead.
        """
        obs = np.asarray(cluster, dtype=np.float64)
        if obs.ndim != 2 or obs.shape[1] != 3 or len(obs) < 6:
            raise ValueError(f"need an (N >= 6, 3) cluster, got shape {obs.shape}")
        if not np.all(np.isfinite(obs)):
            raise ValueError("cluster contains NaN or infinite coordinates")
        if init is not None:  # start from a known pose (the yaw hypotheses still go all around)
            cx, cy, ang = float(init[0, 3]), float(init[1, 3]), math.atan2(init[1, 0], init[0, 0])
        else:
            seed = obs if seed_points is None or len(seed_points) < 6 else seed_points
            cx, cy, _, _, ang = footprint_rectangle(seed)
        sub = obs
        if len(obs) > self.max_points:  # seeded by the data: the same cloud gives the same answer
            rng = np.random.default_rng([self.seed, len(obs)])
            sub = obs[rng.choice(len(obs), self.max_points, replace=False)]
        # hypotheses: coarse ICP from each, keep the best few, refine those
        # the lookup grid in the search; exact neighbours for a body whose yaw hangs on a small
        # feature (the mug: with the handle hidden, approximate neighbours moved its axis by mm)
        # and for a round body (few starts, so the grid saves little there; on the bearing
        # ring's 8 mm wall a voxel's neighbour can lie on the opposite face, normal reversed, and
        # the fit settled 8.5 mm off: the ring layout of seed 1005, the demo's combined turn)
        exact = self.exact_search or len(model.yaw_feature) > 0 or model.yaw_symmetry == "cylindrical"
        cands: list[tuple[float, FloatArray]] = []
        for dx, dy, dyaw in self._hypotheses(model):
            T = upright_transform(cx + dx, cy + dy, ang + dyaw)
            T = self._icp(
                model,
                sub,
                T,
                self.distances[0],
                self.coarse_iterations,
                self.coarse_converged_m,
                self.coarse_converged_rad,
                exact=exact,
            )
            s, _, _, vis = self._score(model, sub, T, view)
            cands.append((s, T))
        cands.sort(key=lambda c: -c[0])
        best: tuple[float, FloatArray] | None = None
        refined: list[tuple[float, FloatArray]] = []
        for _, T in cands[: self.keep_best]:
            for dist in self.distances[1:]:
                T = self._icp(model, sub, T, dist, self.iterations, exact=exact)
            s, _, _, _ = self._score(model, sub, T, view)
            refined.append((s, T))
            if best is None or s > best[0]:
                best = (s, T)
        assert best is not None
        # a rival yaw far from the best that explains the view about as well: the yaw is not known
        yaw_rival = False
        if len(model.yaw_feature):
            by = math.atan2(best[1][1, 0], best[1][0, 0])
            for s, T in refined:
                dy = abs((math.atan2(T[1, 0], T[0, 0]) - by + math.pi) % (2 * math.pi) - math.pi)
                if dy > math.radians(45) and s >= best[0] - self.rival_margin:
                    yaw_rival = True
        final = obs  # the last refinement on up to `final_points` of the observed points
        if len(obs) > self.final_points:
            final = obs[
                np.random.default_rng([self.seed, len(obs), 1]).choice(
                    len(obs), self.final_points, replace=False
                )
            ]
        T = self._icp(model, final, best[1], self.distances[-1], self.iterations)
        feature_seen = 0
        if len(model.yaw_feature):
            T, feature_seen = self._refine_feature_yaw(model, obs, T)
            # a handle glimpsed by a few points does not fix the yaw to degrees
            yaw_rival = yaw_rival or feature_seen < self.min_feature_points
        upright = True
        res = self._residuals(model, obs, T)  # once: the tilt check, the score and `explained`
        if self.tilt_check and float(np.mean(res < self.explain_distance)) < 0.9:
            # the upright fit leaves much unexplained: is the object tipped over?
            T, upright = self._tilt_check(model, obs, T)
            if not upright:
                res = self._residuals(model, obs, T)
        score, fitness, rmse, vis = self._score(model, obs, T, view, res)
        explained = res < self.explain_distance
        yaw_known = self._yaw_known(model, T, view) and not yaw_rival
        return PoseFit(model, T, fitness, rmse, vis, score, upright, yaw_known, explained)

    def _refine_feature_yaw(
        self, model: ObjectModel, obs: FloatArray, T: FloatArray, span_deg: float = 8.0, steps: int = 33
    ) -> tuple[FloatArray, int]:
        """Fine yaw of a round body from its feature alone (the mug's handle).

        The body's surface says nothing about yaw, and in point-to-plane ICP the few handle
        points are outvoted by it; so the yaw is searched about the body's axis, scoring only
        the observed points that lie on the handle. Returns the pose and how many observed
        points were on the feature.
        """
        inv = invert_transform(T)
        q = obs @ inv[:3, :3].T + inv[:3, 3]
        dist, idx = self._tree(model).query(q, distance_upper_bound=0.01)
        feature = np.zeros(len(model.points), dtype=bool)
        feature[model.yaw_feature] = True
        on = np.isfinite(dist)
        on[on] = feature[idx[on]]
        n_seen = int(on.sum())
        if n_seen < 15:
            return T, n_seen
        handle = q[on]
        fpts = model.points[model.yaw_feature]
        body = np.delete(model.points, model.yaw_feature, axis=0)
        lo, hi = body[:, :2].min(axis=0), body[:, :2].max(axis=0)
        axis = np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, 0.0])
        tree = cKDTree(fpts)
        best_a, best_cost = 0.0, math.inf
        for a in np.radians(np.linspace(-span_deg, span_deg, steps)):
            c, s = math.cos(a), math.sin(a)
            R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            # turning the model by a about its axis = turning the observation by -a
            moved = (handle - axis) @ R + axis
            cost = float(np.mean(np.minimum(tree.query(moved)[0], 0.008)))
            if cost < best_cost:
                best_a, best_cost = float(a), cost
        turn = np.eye(4)
        c, s = math.cos(best_a), math.sin(best_a)
        turn[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        turn[:3, 3] = axis - turn[:3, :3] @ axis
        return T @ turn, n_seen

    def _tilt_check(self, model: ObjectModel, obs: FloatArray, T: FloatArray) -> tuple[FloatArray, bool]:
        """Unconstrained point-to-plane ICP (open3d); keep it only if it finds a real tilt."""
        import open3d as o3d

        src = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(obs))
        tgt = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(model.points))
        tgt.normals = o3d.utility.Vector3dVector(model.normals)
        est = o3d.pipelines.registration.TransformationEstimationPointToPlane()
        crit = o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=20)
        res = o3d.pipelines.registration.registration_icp(
            src, tgt, self.distances[-1], invert_transform(T), est, crit
        )
        T6 = invert_transform(np.asarray(res.transformation))
        tilt = math.degrees(math.acos(float(np.clip(T6[2, 2], -1.0, 1.0))))
        if tilt <= self.tilt_tolerance_deg:
            return T, True
        return T6, False

    def _yaw_known(self, model: ObjectModel, T: FloatArray, view: DepthView | None) -> bool:
        """Whether the camera saw the part that fixes the yaw (the mug's handle)."""
        if len(model.yaw_feature) == 0:
            return True
        if view is None:
            return False
        feature_model = ObjectModel(
            model.name,
            model.object_class,
            model.points[model.yaw_feature],
            model.normals[model.yaw_feature],
            model.size,
            model.color,
            model.yaw_symmetry,
            model.yaw_hypotheses,
            np.zeros(0, dtype=np.int64),
        )
        vis = self.visibility(feature_model, T, view)
        return vis.supported >= 8 and vis.support >= 0.3
