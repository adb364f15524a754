"""From a depth image to what stands on the table: back-projection, table plane, clusters.

Measured parameters (docs/perception.md): 5 mm voxels, RANSAC plane with an 8 mm threshold, DBSCAN with
eps 15 mm. The table is found in a crop of the workspace so the floor (a larger plane further
away) never wins; regions the pipeline is told to ignore (the robot's base, declared objects)
are cut out before clustering, so they are neither detected nor reported as unknown.

Declared *support* fixtures (the ring holder) are where objects rest instead of on the table:
their top, in the table frame, is handed to the pipeline with the clusters
(:attr:`TableScene.supports`), and :func:`resting_support` says which cluster lies on one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from services.perception.camera import CameraIntrinsics, backproject
from shared.geometry import invert_transform

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Support:
    """The top of a fixture other objects rest on: its footprint box (x, y) and top height z.

    In a :class:`Workspace` the frame is the robot base, in a :class:`TableScene` the table
    frame (``top`` is then the height above the table plane).
    """

    lo: tuple[float, float]
    hi: tuple[float, float]
    top: float

    def covers(self, xy: FloatArray, margin: float = 0.0) -> NDArray[np.bool_]:
        """Per point (N, 2): inside the footprint grown by ``margin``."""
        xy = np.asarray(xy, dtype=np.float64)
        lo, hi = np.asarray(self.lo) - margin, np.asarray(self.hi) + margin
        return np.all((xy >= lo) & (xy <= hi), axis=1)


@dataclass(frozen=True)
class Workspace:
    """Where the table and its objects can be, in the robot base frame (metres)."""

    x: tuple[float, float] = (0.15, 1.0)
    y: tuple[float, float] = (-0.6, 0.6)
    z: tuple[float, float] = (-0.15, 0.45)
    #: Highest object point above the table still considered an object (the arm is above).
    max_height: float = 0.30
    #: Axis-aligned boxes (lo, hi corners, base frame) whose points are ignored.
    exclude: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = field(default=())
    #: Tops of declared fixtures objects rest on (base frame): objects there are posed on them.
    supports: tuple[Support, ...] = field(default=())


@dataclass(frozen=True)
class Cluster:
    """The points of one thing standing on the table (table frame: z = height above the plane)."""

    points: FloatArray  # (N, 3)
    colors: FloatArray  # (N, 3) RGB 0..1

    @property
    def height(self) -> float:
        return float(np.percentile(self.points[:, 2], 99)) if len(self.points) else 0.0

    def top(self, depth: float = 0.015) -> FloatArray:
        """Points within ``depth`` of the cluster's top: they outline the footprint from above."""
        return self.points[self.points[:, 2] > self.height - depth]


@dataclass(frozen=True)
class TableScene:
    """The table plane and the clusters above it."""

    table_in_base: FloatArray  # 4x4 table frame (z = plane normal, origin on the plane) in the base frame
    plane_inliers: int
    clusters: list[Cluster]
    n_points: int  # voxelised points in the workspace
    #: Tops of support fixtures standing on this table, in the table frame.
    supports: tuple[Support, ...] = ()


def supports_in_table(
    supports: tuple[Support, ...], table_in_base: FloatArray, min_height: float, max_height: float
) -> tuple[Support, ...]:
    """Base-frame support tops in the table frame; those not standing on this table are dropped.

    A fixture parked off the table (top below the plane), one flush with the table (nothing it
    carries is told apart from the table's objects), one above the objects' height range, or
    one with non-finite numbers supports nothing: it is ignored rather than failing the scene.
    """
    inv = invert_transform(table_in_base)
    out = []
    for s in supports:
        corners = np.array(
            [[x, y, s.top] for x in (s.lo[0], s.hi[0]) for y in (s.lo[1], s.hi[1])], dtype=np.float64
        )
        if not np.all(np.isfinite(corners)) or s.lo[0] > s.hi[0] or s.lo[1] > s.hi[1]:
            continue
        local = corners @ inv[:3, :3].T + inv[:3, 3]
        top = float(local[:, 2].mean())
        if not min_height < top < max_height:
            continue
        lo, hi = local[:, :2].min(axis=0), local[:, :2].max(axis=0)
        out.append(Support((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])), top))
    return tuple(out)


def resting_support(
    cluster: Cluster,
    supports: tuple[Support, ...],
    below: float = 0.005,
    above: float = 0.012,
    margin: float = 0.015,
    low_band: float = 0.005,
) -> Support | None:
    """The support (table frame) ``cluster`` rests on, or ``None`` when it stands on the table.

    Its lowest points (the 5th percentile of height, and those within ``low_band`` above it)
    must lie at the support's top (from ``below`` under it to ``above`` over it: the fixture's
    own points up to a few mm over its top were cut away, and the camera may not see the
    object's very bottom) and mostly over its footprint grown by ``margin`` (an object may
    overhang its support). An object standing on the table next to a fixture has its lowest
    points near the table, far below the top. Of several matches the nearest top wins.
    """
    if not supports or len(cluster.points) == 0:
        return None
    z = cluster.points[:, 2]
    z_low = float(np.percentile(z, 5))
    low = cluster.points[z <= z_low + low_band, :2]
    best: Support | None = None
    for s in supports:
        if not s.top - below <= z_low <= s.top + above:
            continue
        if float(np.mean(s.covers(low, margin))) < 0.5:
            continue
        if best is None or abs(z_low - s.top) < abs(z_low - best.top):
            best = s
    return best


_OPEN3D_THREADS_SET = False


def single_thread_open3d() -> None:
    """Run open3d's parallel loops on one thread (once per process).

    Measured on the 2 shared cores this runs on (load 10-15): with open3d's default threads a
    scene took 1.2-1.7 s of wall time for 0.23-0.26 s of CPU, because its worker threads wait
    for each other (and spin) while other processes hold the cores; on one thread the same
    scenes took 0.2-0.6 s. The clouds are small: a second thread saves little even when idle.
    """
    global _OPEN3D_THREADS_SET
    if _OPEN3D_THREADS_SET:
        return
    import open3d as o3d

    set_threads = getattr(o3d.utility, "set_max_threads", None)
    if set_threads is not None:
        set_threads(1)
    _OPEN3D_THREADS_SET = True


def table_frame(normal: FloatArray, d: float) -> FloatArray:
    """Table frame for plane ``n·p + d = 0``: z = n (up), origin = base origin projected, x ≈ base x."""
    n = normal / np.linalg.norm(normal)
    if n[2] < 0:
        n, d = -n, -d
    origin = -d * n
    x = np.array([1.0, 0.0, 0.0]) - n[0] * n
    x /= np.linalg.norm(x)
    y = np.cross(n, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, n, origin
    return T


class TableSegmenter:
    """Remove the table plane and cluster what is left (open3d voxels, RANSAC and DBSCAN).

    ``stride`` 2 back-projects every second row and column: at the table's distance pixels are
    ~2 mm apart, so the 5 mm voxels are still filled while a quarter of the points are handled.
    """

    def __init__(
        self,
        workspace: Workspace | None = None,
        voxel: float = 0.005,
        plane_threshold: float = 0.008,
        cluster_eps: float = 0.015,
        min_cluster_points: int = 25,
        min_height: float = 0.008,
        max_plane_tilt_deg: float = 15.0,
        ransac_iterations: int = 300,
        stride: int = 2,
        seed: int = 0,
    ) -> None:
        self.workspace = workspace or Workspace()
        self.voxel = voxel
        self.plane_threshold = plane_threshold
        self.cluster_eps = cluster_eps
        self.min_cluster_points = min_cluster_points
        self.min_height = min_height
        self.max_plane_tilt_deg = max_plane_tilt_deg
        self.ransac_iterations = ransac_iterations
        self.stride = stride
        self.seed = seed

    def points_in_base(
        self,
        rgb: NDArray[np.uint8],
        depth: NDArray[np.float32],
        intrinsics: CameraIntrinsics,
        camera_in_base: FloatArray,
    ) -> tuple[FloatArray, FloatArray]:
        """Coloured points (base frame) of every depth return inside the workspace box."""
        if rgb.shape[:2] != depth.shape:
            raise ValueError(f"RGB {rgb.shape[:2]} and depth {depth.shape} images differ in size")
        pts, flat = backproject(depth, intrinsics, self.stride)
        pts = pts @ camera_in_base[:3, :3].T + camera_in_base[:3, 3]
        cols = rgb.reshape(-1, 3)[flat].astype(np.float64) / 255.0
        ws = self.workspace
        keep = (
            (pts[:, 0] >= ws.x[0])
            & (pts[:, 0] <= ws.x[1])
            & (pts[:, 1] >= ws.y[0])
            & (pts[:, 1] <= ws.y[1])
            & (pts[:, 2] >= ws.z[0])
            & (pts[:, 2] <= ws.z[1])
        )
        for lo, hi in ws.exclude:
            inside = np.all((pts >= np.asarray(lo)) & (pts <= np.asarray(hi)), axis=1)
            keep &= ~inside
        return pts[keep], cols[keep]

    def segment(self, points: FloatArray, colors: FloatArray) -> TableScene:
        """Table plane and clusters of coloured base-frame points."""
        import open3d as o3d

        single_thread_open3d()

        if len(points) < 100:
            raise ValueError(
                f"only {len(points)} depth points inside the workspace: is the camera pointed at "
                "the table and the calibration right?"
            )
        pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
        pcd.colors = o3d.utility.Vector3dVector(np.clip(colors, 0.0, 1.0))
        pcd = pcd.voxel_down_sample(self.voxel)
        vp = np.asarray(pcd.points)
        vc = np.asarray(pcd.colors)
        o3d.utility.random.seed(self.seed)
        plane, inliers = pcd.segment_plane(self.plane_threshold, 3, self.ransac_iterations)
        n = np.asarray(plane[:3], dtype=np.float64)
        tilt = math.degrees(math.acos(min(1.0, abs(n[2]) / np.linalg.norm(n))))
        if tilt > self.max_plane_tilt_deg or len(inliers) < 0.1 * len(vp):
            raise ValueError(
                f"no table plane found (best plane tilted {tilt:.0f} deg with {len(inliers)} of "
                f"{len(vp)} points)"
            )
        # least-squares refinement on the inliers
        P = vp[np.asarray(inliers)]
        c = P.mean(axis=0)
        _, _, vt = np.linalg.svd(P - c, full_matrices=False)
        n = vt[2] if vt[2][2] > 0 else -vt[2]
        T = table_frame(n, -float(n @ c))
        inv = invert_transform(T)
        local = vp @ inv[:3, :3].T + inv[:3, 3]
        above = (local[:, 2] > self.min_height) & (local[:, 2] < self.workspace.max_height)
        clusters: list[Cluster] = []
        if above.sum() >= self.min_cluster_points:
            sub = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(local[above]))
            labels = np.asarray(sub.cluster_dbscan(self.cluster_eps, 5))
            lp, lc = local[above], vc[above]
            for lab in range(int(labels.max()) + 1 if len(labels) else 0):
                m = labels == lab
                if m.sum() >= self.min_cluster_points:
                    clusters.append(Cluster(lp[m], lc[m]))
        clusters.sort(key=lambda cl: -len(cl.points))
        supports = supports_in_table(self.workspace.supports, T, self.min_height, self.workspace.max_height)
        return TableScene(T, len(inliers), clusters, len(vp), supports)
