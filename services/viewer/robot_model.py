"""The arm as the view draws it: the iiwa 7 + Panda gripper meshes, posed from joint angles.

Why here and not in ``services/robot``: the viewer runs where the robot does not (another
container, a laptop replaying a recording), and a :class:`~shared.messages.RobotState` carries
only the joint angles ``q`` and the gripper opening. So the viewer loads the same MJCF the
simulator is built from (the ``robosuite`` package's ``robots/iiwa/robot.xml`` with
``grippers/panda_gripper.xml`` attached at ``right_hand``, as ``services/sim/world.py``
assembles it), keeps only the visual geoms, and lets MuJoCo's own forward kinematics
(``mj_kinematics``) give every body's pose from ``q`` — no kinematics written twice.

- :func:`arm_model` — the (cached) :class:`ArmModel`, or a :class:`FileNotFoundError` saying
  which package is missing.
- :class:`ArmModel` — ``links`` (one :class:`LinkMesh` per body with visual geometry: its
  entity name, vertices in the body frame, faces, normals, colour),
  ``poses(q, gripper)`` → entity → ``(position, quaternion xyzw)`` in the robot base frame, and
  ``grip_pose(q, gripper)``, the end-effector pose the robot reports.
- :func:`simplify` — vertex clustering on a grid: the visual meshes hold ~200 000 triangles,
  which would make every saved view ~5 MB larger and slow a software-rendered web viewer;
  clustered at 3 mm they keep their shape with about 58 000.
"""

from __future__ import annotations

import functools
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from shared.geometry import quat_from_wxyz, quat_to_matrix

#: metres per finger at "fully open" (services/sim/world.py FINGER_OPEN; gripper = width / 0.08)
FINGER_OPEN = 0.04
#: body name in the compiled model → entity name under ``world/robot``
_ENTITY = {
    "fixed_base_link": "arm/link_0",
    **{f"link_{i}": f"arm/link_{i}" for i in range(1, 8)},
    "gripper/right_gripper": "gripper/hand",
    "gripper/leftfinger": "gripper/finger_left",
    "gripper/rightfinger": "gripper/finger_right",
}
#: every entity under ``world/robot`` that carries a link mesh
LINK_ENTITIES: tuple[str, ...] = tuple(_ENTITY.values())
ARM_JOINTS = tuple(f"joint_{i}" for i in range(1, 8))
FINGER_JOINTS = ("gripper/finger_joint1", "gripper/finger_joint2")
GRIP_SITE = "gripper/grip_site"
#: grid cell of :func:`simplify` for the arm's meshes (m)
MESH_CELL_M = 0.003


@dataclass(frozen=True)
class LinkMesh:
    """One rigid body's visual mesh, in the body frame (metres), ready for ``rr.Mesh3D``."""

    entity: str
    vertices: NDArray[np.float32]
    faces: NDArray[np.uint32]
    normals: NDArray[np.float32]
    color: tuple[int, int, int]


def simplify(
    vertices: ArrayLike, faces: ArrayLike, cell: float
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertex clustering: vertices in one ``cell``-sized grid cube merge into their mean.

    Faces whose corners fall into fewer than three cells vanish, duplicates are dropped. Cheap
    (numpy, milliseconds) and shape-preserving to about ``cell``; ``cell <= 0`` returns the input.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    if cell <= 0 or len(v) == 0:
        return v, f
    cells = np.floor(v / cell).astype(np.int64)
    cells -= cells.min(axis=0)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]  # one int per cell: fast unique
    _, cluster, counts = np.unique(keys, return_inverse=True, return_counts=True)
    cluster = cluster.ravel()
    sums = np.stack([np.bincount(cluster, weights=v[:, k], minlength=len(counts)) for k in range(3)], axis=1)
    merged: NDArray[np.float64] = sums / counts[:, None]
    nf = cluster[f]
    keep = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[keep]
    if len(nf):
        # the same triangle twice (either winding): keep the first one seen
        canon = np.sort(nf, axis=1)
        n = np.int64(len(merged))
        _, first = np.unique((canon[:, 0] * n + canon[:, 1]) * n + canon[:, 2], return_index=True)
        nf = nf[np.sort(first)]
    used = np.unique(nf)
    remap = np.full(len(merged), -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return merged[used], remap[nf]


def vertex_normals(vertices: NDArray[np.float64], faces: NDArray[np.int64]) -> NDArray[np.float64]:
    """Area-weighted vertex normals (unit length; zero where a vertex has no face)."""
    tri = vertices[faces]
    fn = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    idx = faces.ravel()
    n = np.stack(
        [np.bincount(idx, weights=np.repeat(fn[:, k], 3), minlength=len(vertices)) for k in range(3)], axis=1
    )
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def _rotation(q_wxyz: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotation matrix of a MuJoCo (w-first) quaternion."""
    return quat_to_matrix(quat_from_wxyz(q_wxyz))


class ArmModel:
    """The arm's visual meshes and MuJoCo forward kinematics (thread-safe)."""

    def __init__(self, cell: float = MESH_CELL_M) -> None:
        import mujoco

        from services.sim.mjcf import attach_gripper, robot_specs

        arm, gripper = robot_specs(visual_only=True)  # the collision meshes cost compile time
        attach_gripper(arm, gripper)
        self._mj: Any = mujoco
        self.model: Any = arm.compile()
        self.data: Any = mujoco.MjData(self.model)
        m = self.model
        self._lock = threading.Lock()
        self._arm_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in ARM_JOINTS])
        self._finger_qpos = np.array([m.jnt_qposadr[m.joint(j).id] for j in FINGER_JOINTS])
        self._grip_site = m.site(GRIP_SITE).id
        self.links: list[LinkMesh] = []
        self._bodies: list[tuple[str, int]] = []
        for body in range(m.nbody):
            entity = _ENTITY.get(m.body(body).name)
            geoms = [g for g in range(m.ngeom) if m.geom_bodyid[g] == body]
            if entity is None or not geoms:
                continue
            parts_v, parts_f, offset = [], [], 0
            for g in geoms:
                mid = m.geom_dataid[g]
                va, vn = m.mesh_vertadr[mid], m.mesh_vertnum[mid]
                fa, fn = m.mesh_faceadr[mid], m.mesh_facenum[mid]
                v = m.mesh_vert[va : va + vn].astype(np.float64) @ _rotation(m.geom_quat[g]).T + m.geom_pos[g]
                parts_v.append(v)
                parts_f.append(m.mesh_face[fa : fa + fn].astype(np.int64) + offset)
                offset += vn
            verts, faces = simplify(np.vstack(parts_v), np.vstack(parts_f), cell)
            r, g_, b = (int(round(255 * c)) for c in m.geom_rgba[geoms[0]][:3])
            self.links.append(
                LinkMesh(
                    entity=entity,
                    vertices=verts.astype(np.float32),
                    faces=faces.astype(np.uint32),
                    normals=vertex_normals(verts, faces).astype(np.float32),
                    color=(r, g_, b),
                )
            )
            self._bodies.append((entity, body))

    def _forward(self, q: ArrayLike, gripper: float) -> None:
        q = np.asarray(q, dtype=np.float64)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ValueError(f"joint angles must be 7 finite numbers, got {q!r}")
        f = float(np.clip(gripper, 0.0, 1.0)) * FINGER_OPEN
        self.data.qpos[self._arm_qpos] = q
        self.data.qpos[self._finger_qpos] = [f, -f]
        self._mj.mj_kinematics(self.model, self.data)

    def poses(
        self, q: ArrayLike, gripper: float = 1.0
    ) -> dict[str, tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """Entity → ``(position (3,), quaternion xyzw (4,))`` of every link for joint angles ``q``."""
        with self._lock:
            self._forward(q, gripper)
            out = {}
            for entity, body in self._bodies:
                out[entity] = (self.data.xpos[body].copy(), quat_from_wxyz(self.data.xquat[body]))
            return out

    def grip_pose(self, q: ArrayLike, gripper: float = 1.0) -> NDArray[np.float64]:
        """``[x, y, z, qx, qy, qz, qw]`` of the grip site (between the pads) for ``q``.

        The end effector the robot reports as ``RobotState.ee_pose``: the tests check the two agree.
        """
        from shared.geometry import matrix_to_quat

        with self._lock:
            self._forward(q, gripper)
            position = self.data.site_xpos[self._grip_site].copy()
            rotation = self.data.site_xmat[self._grip_site].reshape(3, 3).copy()
        return np.concatenate([position, matrix_to_quat(rotation)])


_model_lock = threading.Lock()


@functools.cache
def _cached_model() -> ArmModel:
    return ArmModel()


def arm_model() -> ArmModel:
    """The arm model, built once per process (about a second: MuJoCo reads the STL meshes)."""
    with _model_lock:
        return _cached_model()
