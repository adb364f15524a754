"""A minimal table-top MuJoCo world for perception alone: table, objects, the fixed side camera.

Why it exists next to the robot's world (``services/sim/world.py``): perception's accuracy
tests need hundreds of scenes, and compiling the arm for each costs time without changing what
the camera sees of the objects. This world uses the same catalogue meshes, colours and object
frame convention (origin at the bottom-face centre, z up), the same table height and the same
camera placement as the robot's world, so the numbers carry over; the integration tests render
the full robot world.

The world frame is the robot base frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared import objects as catalogue
from shared.geometry import matrix_to_quat, quat_to_wxyz

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class TableTop:
    """Table and camera placement (base frame, metres)."""

    table_z: float = 0.0  # height of the table top in the base frame
    table_center: tuple[float, float] = (0.55, 0.0)
    table_half: tuple[float, float] = (0.45, 0.6)
    camera_pos: tuple[float, float, float] = (0.55, -1.05, 0.70)
    camera_target: tuple[float, float, float] = (0.55, -0.05, 0.0)
    fovy: float = 45.0
    #: Reachable area on the table where objects are placed in randomised scenes (x, y ranges).
    reach_x: tuple[float, float] = (0.35, 0.80)
    reach_y: tuple[float, float] = (-0.40, 0.40)
    extra: dict[str, float] = field(default_factory=dict)


def look_at_quat(pos: tuple[float, float, float], target: tuple[float, float, float]) -> FloatArray:
    """MuJoCo camera quaternion (w, x, y, z) looking from ``pos`` at ``target`` with world z up."""
    p, t = np.asarray(pos, float), np.asarray(target, float)
    fwd = t - p
    fwd /= np.linalg.norm(fwd)
    right = np.cross(fwd, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, fwd)
    R = np.stack([right, up, -fwd], axis=1)  # MuJoCo camera: x right, y up, looks along -z
    return quat_to_wxyz(matrix_to_quat(R))


def yaw_pose(x: float, y: float, z: float, yaw: float) -> FloatArray:
    """Pose ``[x, y, z, qx, qy, qz, qw]`` of an upright object with yaw ``yaw`` (rad)."""
    return np.array([x, y, z, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)])


def add_object_geoms(
    spec: Any, body: Any, name: str, rgba: tuple[float, float, float, float] | None = None, prefix: str = ""
) -> None:
    """Add the visual mesh of catalogue object ``name`` to ``body`` (no collision)."""
    import mujoco

    obj = catalogue.get(name)
    verts, faces = catalogue.load_mesh(name)
    mesh_name = f"{prefix}{name}_mesh"
    if spec.mesh(mesh_name) is None:
        mesh = spec.add_mesh()
        mesh.name = mesh_name
        mesh.uservert = verts.astype(np.float32).ravel().tolist()
        mesh.userface = faces.astype(np.int32).ravel().tolist()
    g = body.add_geom()
    g.type = mujoco.mjtGeom.mjGEOM_MESH
    g.meshname = mesh_name
    g.rgba = list(rgba if rgba is not None else obj.color)
    g.contype = 0
    g.conaffinity = 0


def build_tabletop(
    placements: list[tuple[str, FloatArray]],
    layout: TableTop | None = None,
    extra_boxes: list[tuple[str, FloatArray, tuple[float, float, float], tuple[float, float, float, float]]]
    | None = None,
    width: int = 640,
    height: int = 480,
) -> tuple[Any, Any]:
    """Compile a world with the given ``(catalogue name, pose)`` objects; returns ``(model, data)``.

    ``extra_boxes`` adds ``(name, pose of bottom centre, full size, rgba)`` boxes that are not
    in the catalogue (unknown objects for the tests). The camera is named ``side_camera``.
    """
    import mujoco

    lay = layout or TableTop()
    spec = mujoco.MjSpec()
    spec.visual.global_.offwidth = max(width, 640)
    spec.visual.global_.offheight = max(height, 480)
    spec.stat.extent = 2.0
    spec.stat.center = [lay.table_center[0], lay.table_center[1], lay.table_z]
    world = spec.worldbody
    light = world.add_light()
    light.pos = [0.4, -0.6, 2.0]
    light.dir = [0.0, 0.3, -1.0]
    light.diffuse = [0.7, 0.7, 0.7]
    light2 = world.add_light()
    light2.pos = [0.6, 0.5, 2.5]
    light2.dir = [0.0, -0.2, -1.0]
    light2.diffuse = [0.4, 0.4, 0.4]
    floor = world.add_geom()
    floor.type = mujoco.mjtGeom.mjGEOM_PLANE
    floor.size = [3.0, 3.0, 0.1]
    floor.pos = [0.0, 0.0, lay.table_z - 0.75]
    floor.rgba = [0.35, 0.35, 0.38, 1.0]
    table = world.add_geom()
    table.name = "table"
    table.type = mujoco.mjtGeom.mjGEOM_BOX
    table.size = [lay.table_half[0], lay.table_half[1], 0.02]
    table.pos = [lay.table_center[0], lay.table_center[1], lay.table_z - 0.02]
    table.rgba = [0.62, 0.52, 0.40, 1.0]
    cam = world.add_camera()
    cam.name = "side_camera"
    cam.pos = list(lay.camera_pos)
    cam.quat = look_at_quat(lay.camera_pos, lay.camera_target).tolist()
    cam.fovy = lay.fovy
    for i, (name, pose) in enumerate(placements):
        p = np.asarray(pose, float)
        body = world.add_body()
        body.name = f"obj{i}_{name}"
        body.pos = p[:3].tolist()
        body.quat = [p[6], p[3], p[4], p[5]]
        add_object_geoms(spec, body, name)
    for name, pose, size, rgba in extra_boxes or []:
        p = np.asarray(pose, float)
        body = world.add_body()
        body.name = name
        body.pos = p[:3].tolist()
        body.quat = [p[6], p[3], p[4], p[5]]
        g = body.add_geom()
        g.type = mujoco.mjtGeom.mjGEOM_BOX
        g.size = [size[0] / 2, size[1] / 2, size[2] / 2]
        g.pos = [0.0, 0.0, size[2] / 2]
        g.rgba = list(rgba)
        g.contype = 0
        g.conaffinity = 0
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def footprint_radius(name: str) -> float:
    """Radius of the circle around an object's footprint (for non-overlapping placement)."""
    s = catalogue.get(name).size
    return 0.5 * math.hypot(s[0], s[1])


def random_placements(
    rng: np.random.Generator,
    n: int,
    layout: TableTop | None = None,
    names: list[str] | None = None,
    min_gap: float = 0.005,
    max_tries: int = 2000,
) -> list[tuple[str, FloatArray]]:
    """``n`` upright objects at random positions in the reachable area, yaw anywhere, not overlapping.

    Objects are drawn without replacement from ``names`` (default: the detectable YCB objects).
    Overlap is checked on the exact footprints (polygons of the meshes' convex hulls), so two
    objects may stand as close as ``min_gap``.
    """
    lay = layout or TableTop()
    pool = list(names or [n for n in catalogue.names(detectable_only=True) if catalogue.get(n).ycb_id])
    if n > len(pool):
        raise ValueError(f"asked for {n} objects, only {len(pool)} kinds available")
    chosen = list(rng.choice(pool, size=n, replace=False))
    placed: list[tuple[str, FloatArray]] = []
    hulls: list[FloatArray] = []
    for name in chosen:
        base = footprint_hull(name)
        for _ in range(max_tries):
            x = rng.uniform(*lay.reach_x)
            y = rng.uniform(*lay.reach_y)
            yaw = rng.uniform(-math.pi, math.pi)
            c, s = math.cos(yaw), math.sin(yaw)
            poly = base @ np.array([[c, s], [-s, c]]) + [x, y]
            if all(polygon_distance(poly, h) >= min_gap for h in hulls):
                placed.append((name, yaw_pose(x, y, lay.table_z, yaw)))
                hulls.append(poly)
                break
        else:
            raise RuntimeError(f"could not place {name} without overlap")
    return placed


def footprint_hull(name: str) -> FloatArray:
    """Convex hull (counter-clockwise, (K, 2)) of an object's footprint in its own frame."""
    import cv2

    v, _ = catalogue.load_mesh(name)
    hull = cv2.convexHull(v[:, :2].astype(np.float32)).reshape(-1, 2).astype(np.float64)
    return hull


def polygon_distance(a: FloatArray, b: FloatArray) -> float:
    """Smallest distance between two convex polygons (0 when they overlap)."""
    import cv2

    pa, pb = a.astype(np.float32), b.astype(np.float32)
    inter, _ = cv2.intersectConvexConvex(pa, pb)
    if inter > 0:
        return 0.0

    def seg_dist(p: FloatArray, q0: FloatArray, q1: FloatArray) -> FloatArray:
        d = q1 - q0
        t = np.clip(((p - q0) @ d) / max(float(d @ d), 1e-12), 0.0, 1.0)
        return np.asarray(np.linalg.norm(p - (q0 + t[:, None] * d), axis=1))

    best = math.inf
    for poly, other in ((a, b), (b, a)):
        for i in range(len(other)):
            best = min(best, float(seg_dist(poly, other[i], other[(i + 1) % len(other)]).min()))
    return best
