"""Where images come from: the fixed camera rendered from a copy of the robot's simulated world.

Why a copy: in the running system the robot service owns the MuJoCo simulation (physics at
500 Hz in its own process). Perception keeps its *own* ``MjModel`` of the same world
(:class:`services.sim.world.World`: arm, gripper, table, every catalogue object) and, before each
capture, sets it to what is physically there: the arm's joints and gripper from the robot's
state, the objects' poses from the robot's simulator (``keys.robot_scene``). The camera then
renders that state. This is the simulated stand-in for a real camera looking at the real
table, nothing more: detection and pose estimation run on the rendered RGB-D only and never
see the poses used to place the objects.

Robot self-filtering (what ROS' ``robot_self_filter`` does with the URDF and joint states):
pixels showing the robot itself are removed from the depth image using a segmentation render
of the robot's own model at its reported joint state, so the arm, or the gripper reaching
into the scene, is not mistaken for an object.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from services.perception.camera import CameraIntrinsics, DepthNoise, MujocoRGBDCamera
from services.perception.segmentation import Support, Workspace
from shared import objects as catalogue

FloatArray = NDArray[np.float64]


@dataclass
class Frame:
    """One RGB-D capture."""

    rgb: NDArray[np.uint8]
    depth: NDArray[np.float32]
    intrinsics: CameraIntrinsics  # of the ideal simulated camera (the pipeline uses the calibrated one)
    stamp: float
    render_ms: float


class SimulatedCamera:
    """The fixed side camera of the robot's world, rendered from a synchronised copy of it."""

    def __init__(
        self,
        width: int = 640,
        height: int = 480,
        noise: DepthNoise | None = None,
        self_filter: bool = True,
        seed: int = 0,
        objects: tuple[str, ...] | None = None,
        fast: bool = True,
    ) -> None:
        import mujoco

        from services.sim.world import CAMERA_NAME, FINGER_OPEN, World

        self.world = World(objects=objects if objects is not None else tuple(catalogue.CATALOGUE))
        self.finger_open = FINGER_OPEN
        self.camera = MujocoRGBDCamera(
            self.world.model, CAMERA_NAME, width, height, noise=noise, seed=seed, fast=fast
        )
        self.self_filter = self_filter
        m = self.world.model
        robot_bodies = {
            b
            for b in range(m.nbody)
            if mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)
            and str(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, b)).startswith("iiwa/")
        }
        self.robot_geoms = np.array(
            [g for g in range(m.ngeom) if int(m.geom_bodyid[g]) in robot_bodies], dtype=np.int32
        )
        self.world.park(self.world.object_names)

    @property
    def intrinsics(self) -> CameraIntrinsics:
        return self.camera.intrinsics

    def true_camera_pose(self) -> FloatArray:
        """Simulator's camera pose (base frame): ground truth, for scoring calibrations only."""
        return self.camera.true_pose(self.world.data)

    def sync(
        self,
        q: ArrayLike | None = None,
        gripper: float | None = None,
        objects: Mapping[str, ArrayLike] | None = None,
    ) -> None:
        """Set the copy to the robot's state: joints ``q``, gripper opening 0..1, object poses.

        Objects not in ``objects`` are taken off the table; unknown names raise.
        """
        import mujoco

        w = self.world
        if objects is not None:
            for name in objects:
                w._check(name)
            w.park([n for n in w.object_names if n not in objects])
            w.place({n: np.asarray(p, dtype=np.float64) for n, p in objects.items()})
        if q is not None:
            qa = np.asarray(q, dtype=np.float64).reshape(-1)
            if qa.shape != (7,) or not np.all(np.isfinite(qa)):
                raise ValueError(f"joint state must be 7 finite numbers, got {q!r}")
            w.data.qpos[w.arm_qpos] = qa
        if gripper is not None:
            if not np.isfinite(gripper):
                raise ValueError("gripper opening must be finite")
            o = float(np.clip(gripper, 0.0, 1.0)) * self.finger_open
            w.data.qpos[w.finger_qpos] = [o, -o]
        mujoco.mj_forward(w.model, w.data)

    def capture(self) -> Frame:
        t0 = time.perf_counter()
        rgb, depth = self.camera.capture(self.world.data)
        if self.self_filter and len(self.robot_geoms):
            seg = self.camera.render_segmentation(self.world.data)
            depth[np.isin(seg, self.robot_geoms)] = 0.0
        return Frame(rgb, depth, self.camera.intrinsics, time.time(), (time.perf_counter() - t0) * 1e3)

    def close(self) -> None:
        self.camera.close()


#: How far above a support fixture's top its exclusion box reaches: enough for the depth noise
#: of its top face, little enough to keep what rests on it (the ring's 20 mm wall).
SUPPORT_CLEARANCE = 0.003


def _declared_vertices(d: Any) -> FloatArray:
    """The declared object's mesh vertices in the base frame."""
    from shared.geometry import pose_to_matrix

    verts, _ = catalogue.load_mesh(d.object_class)
    T = pose_to_matrix(d.pose)
    return np.asarray(np.asarray(verts, dtype=np.float64) @ T[:3, :3].T + T[:3, 3])


def declared_exclusions(
    declared: list[Any], margin: float = 0.015, support_clearance: float = SUPPORT_CLEARANCE
) -> list[tuple[tuple[float, float, float], tuple[float, float, float]]]:
    """Axis-aligned base-frame boxes around declared objects: their points are not clustered.

    A support fixture's box stops ``support_clearance`` above its top instead of ``margin``: the
    object lying on it must be kept (a 15 mm margin over the holder's post would cut away most
    of the 20 mm ring on it). Sideways and below, every box has the same ``margin``.
    """
    boxes = []
    for d in declared:
        p = _declared_vertices(d)
        lo = p.min(axis=0) - margin
        hi = p.max(axis=0) + margin
        if catalogue.get(d.object_class).support:
            hi[2] = p[:, 2].max() + support_clearance
        boxes.append((tuple(float(x) for x in lo), tuple(float(x) for x in hi)))
    return boxes  # type: ignore[return-value]


def declared_supports(declared: list[Any]) -> list[Support]:
    """The tops of the declared support fixtures (base frame), from their meshes at their poses.

    Whether a fixture is a support is the catalogue's word (``SceneObject.support``), not the
    declaration's. Where it stands on the table is checked later against the found table plane.
    """
    out = []
    for d in declared:
        if not catalogue.get(d.object_class).support:
            continue
        p = _declared_vertices(d)
        lo, hi = p.min(axis=0), p.max(axis=0)
        out.append(Support((float(lo[0]), float(lo[1])), (float(hi[0]), float(hi[1])), float(hi[2])))
    return out


def declared_workspace(base: Workspace, declared: list[Any]) -> Workspace:
    """``base`` with the declared objects' exclusion boxes and support tops added.

    The one place both the perception service (``PerceptionSystem.set_declared``) and the
    in-process evaluation turn declarations into what the segmenter ignores and what objects
    rest on, so the two cannot drift apart.
    """
    return replace(
        base,
        exclude=tuple(base.exclude) + tuple(declared_exclusions(declared)),
        supports=tuple(base.supports) + tuple(declared_supports(declared)),
    )
