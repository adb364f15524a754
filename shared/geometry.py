"""Rigid-body geometry: the one place for poses, rotations and frame transforms.

Conventions, used everywhere in skillweave:

- A pose is 7 numbers ``[x, y, z, qx, qy, qz, qw]`` (scipy's scalar-last quaternion order).
  The conversions are scipy's ``Rotation`` (this module is the one place that converts);
  ``matrix_to_quat`` and ``normalize_quat`` return the canonical sign ``qw >= 0``.
  MuJoCo is scalar-first: convert with ``quat_to_wxyz`` / ``quat_from_wxyz``.
- Rotation matrices act on column vectors; ``T`` is a 4x4 homogeneous transform.
- The 6D rotation representation is ``r = [R[:, 0], R[:, 1]]`` (two columns, 6 numbers).
  It is continuous and linear under rotation (``R' @ R`` maps to ``blockdiag(R', R') r``),
  so a frame change of a trajectory is an exact linear map. ``sixd_to_matrix`` turns any
  6-vector back into a rotation by Gram-Schmidt.

All functions are batched over leading axes: ``quat_to_matrix`` takes ``(..., 4)`` and
returns ``(..., 3, 3)``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    from scipy.spatial.transform import Rotation

FloatArray = NDArray[np.float64]

_EPS = 1e-12


@functools.cache
def _rotation() -> type[Rotation]:
    """scipy's ``Rotation``, imported on first use.

    Why not at import time: ``scipy.spatial.transform`` takes ~0.6 s to import, and light
    importers of this module (``shared.eventlog`` in the recorder and the ``log`` commands)
    rarely convert a rotation.
    """
    from scipy.spatial.transform import Rotation

    return Rotation


def quat_to_wxyz(q: ArrayLike) -> FloatArray:
    """Scalar-first ``[qw, qx, qy, qz]`` (MuJoCo's order) of scalar-last quaternion(s)."""
    qa = np.asarray(q, dtype=np.float64)
    return np.concatenate([qa[..., 3:4], qa[..., 0:3]], axis=-1)


def quat_from_wxyz(q_wxyz: ArrayLike) -> FloatArray:
    """Scalar-last ``[qx, qy, qz, qw]`` (this module's order) of scalar-first quaternion(s)."""
    qa = np.asarray(q_wxyz, dtype=np.float64)
    return np.concatenate([qa[..., 1:4], qa[..., 0:1]], axis=-1)


def normalize_quat(q: ArrayLike) -> FloatArray:
    """Unit quaternion(s) with ``qw >= 0`` (canonical sign, so equal rotations compare equal)."""
    qa = np.asarray(q, dtype=np.float64)
    n = np.linalg.norm(qa, axis=-1, keepdims=True)
    if np.any(n < _EPS):
        raise ValueError("quaternion of zero length")
    unit = qa / n
    sign = np.where(unit[..., 3:4] < 0.0, -1.0, 1.0)
    return np.asarray(unit * sign, dtype=np.float64)


def quat_to_matrix(q: ArrayLike) -> FloatArray:
    """Rotation matrix from quaternion(s) ``[qx, qy, qz, qw]``; normalises first."""
    qa = normalize_quat(q)
    flat = qa.reshape(-1, 4)
    R = _rotation().from_quat(flat).as_matrix()
    return np.asarray(R, dtype=np.float64).reshape(qa.shape[:-1] + (3, 3))


def matrix_to_quat(R: ArrayLike) -> FloatArray:
    """Quaternion(s) ``[qx, qy, qz, qw]`` (``qw >= 0``) from rotation matrices.

    The sign is canonical: ``qw > 0``, or for a half turn (``qw == 0``) the component of the
    axis with the largest diagonal entry positive.

    scipy's branch selection (the largest of the diagonal terms and the trace) is the numerically
    stable one. ``assume_valid``: the matrix is used as given, as the hand-written conversion this
    replaces did (no re-orthogonalisation of a matrix a few ulp off), which also keeps a single
    conversion cheap (the 500 Hz control loop reads the end-effector's quaternion).
    """
    Ra = np.asarray(R, dtype=np.float64)
    if Ra.shape[-2:] != (3, 3):
        raise ValueError(f"rotation matrices must have shape (..., 3, 3), got {Ra.shape}")
    flat = Ra.reshape(-1, 3, 3)
    q = normalize_quat(np.asarray(_rotation().from_matrix(flat, assume_valid=True).as_quat()))
    half_turn = q[:, 3] == 0.0
    if np.any(half_turn):
        # q and -q both have qw = 0: the component of the largest diagonal entry is positive
        # (ties to the later axis), the sign skillweave's quaternions have always had there
        d = np.diagonal(flat[half_turn], axis1=1, axis2=2)
        axis = np.where((d[:, 0] > d[:, 1]) & (d[:, 0] > d[:, 2]), 0, np.where(d[:, 1] > d[:, 2], 1, 2))
        rows = q[half_turn]
        rows[rows[np.arange(len(axis)), axis] < 0.0] *= -1.0
        q[half_turn] = rows
    return q.reshape(Ra.shape[:-2] + (4,))


def matrix_to_sixd(R: ArrayLike) -> FloatArray:
    """6D representation ``[R[:, 0], R[:, 1]]`` of rotation matrices, shape ``(..., 6)``."""
    R = np.asarray(R, dtype=np.float64)
    return np.concatenate([R[..., :, 0], R[..., :, 1]], axis=-1)


def sixd_to_matrix(r: ArrayLike) -> FloatArray:
    """Rotation matrices from 6D vectors by Gram-Schmidt; third column by cross product."""
    r = np.asarray(r, dtype=np.float64)
    a, b = r[..., 0:3], r[..., 3:6]
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(na < _EPS):
        raise ValueError("6D rotation with a zero first column")
    e1 = a / na
    b = b - np.sum(e1 * b, axis=-1, keepdims=True) * e1
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    if np.any(nb < _EPS):
        raise ValueError("6D rotation with parallel columns")
    e2 = b / nb
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def quat_to_sixd(q: ArrayLike) -> FloatArray:
    return matrix_to_sixd(quat_to_matrix(q))


def sixd_to_quat(r: ArrayLike) -> FloatArray:
    return matrix_to_quat(sixd_to_matrix(r))


def quat_multiply(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Hamilton product ``a * b`` (rotation ``b`` first, then ``a``), scalar-last; broadcasts.

    Unit inputs give the exact product (no sign canonicalisation, as before); scipy composes
    normalised rotations, so the result is a unit quaternion even for inputs that drifted.
    """
    qa, qb = np.broadcast_arrays(np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64))
    rot = _rotation()
    out = (rot.from_quat(qa.reshape(-1, 4)) * rot.from_quat(qb.reshape(-1, 4))).as_quat()
    return np.asarray(out, dtype=np.float64).reshape(qa.shape)


def rotation_angle(Ra: ArrayLike, Rb: ArrayLike) -> FloatArray:
    """Angle in radians of the relative rotation ``Ra^T Rb`` (geodesic distance)."""
    Ra = np.asarray(Ra, dtype=np.float64)
    Rb = np.asarray(Rb, dtype=np.float64)
    rel = np.swapaxes(Ra, -1, -2) @ Rb
    c = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.arccos(np.clip(c, -1.0, 1.0))


def quat_angle(qa: ArrayLike, qb: ArrayLike) -> FloatArray:
    """Angle in radians between rotations given as quaternions (sign-invariant)."""
    qa = normalize_quat(qa)
    qb = normalize_quat(qb)
    d = np.abs(np.sum(qa * qb, axis=-1))
    return 2.0 * np.arccos(np.clip(d, -1.0, 1.0))


def rotation_about(axis: ArrayLike, angle: float) -> FloatArray:
    """Rotation matrix of ``angle`` radians about ``axis`` (Rodrigues)."""
    k = np.asarray(axis, dtype=np.float64)
    n = float(np.linalg.norm(k))
    if k.shape != (3,) or n < _EPS:
        raise ValueError(f"rotation axis must be a non-zero 3-vector, got {axis!r}")
    return np.asarray(_rotation().from_rotvec(k / n * angle).as_matrix(), dtype=np.float64)


def yaw_matrix(yaw: float) -> FloatArray:
    return rotation_about([0.0, 0.0, 1.0], yaw)


def pose_to_matrix(pose: ArrayLike) -> FloatArray:
    """4x4 transform(s) from pose(s) ``[x, y, z, qx, qy, qz, qw]``."""
    pose = np.asarray(pose, dtype=np.float64)
    T = np.zeros(pose.shape[:-1] + (4, 4))
    T[..., :3, :3] = quat_to_matrix(pose[..., 3:7])
    T[..., :3, 3] = pose[..., :3]
    T[..., 3, 3] = 1.0
    return T


def matrix_to_pose(T: ArrayLike) -> FloatArray:
    """Pose(s) ``[x, y, z, qx, qy, qz, qw]`` from 4x4 transform(s)."""
    T = np.asarray(T, dtype=np.float64)
    return np.concatenate([T[..., :3, 3], matrix_to_quat(T[..., :3, :3])], axis=-1)


def make_transform(R: ArrayLike, t: ArrayLike) -> FloatArray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=np.float64)
    T[:3, 3] = np.asarray(t, dtype=np.float64)
    return T


def invert_transform(T: ArrayLike) -> FloatArray:
    """Inverse of rigid transform(s) without a general matrix inverse."""
    T = np.asarray(T, dtype=np.float64)
    R = T[..., :3, :3]
    t = T[..., :3, 3]
    Rt = np.swapaxes(R, -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", Rt, t)
    out[..., 3, 3] = 1.0
    return out


def transform_points(T: ArrayLike, points: ArrayLike) -> FloatArray:
    """Apply a 4x4 transform to points of shape ``(N, 3)`` (or ``(3,)``)."""
    T = np.asarray(T, dtype=np.float64)
    p = np.asarray(points, dtype=np.float64)
    return p @ T[:3, :3].T + T[:3, 3]


def compose_poses(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Pose of ``b`` (given in frame ``a``) expressed in ``a``'s parent: ``a ∘ b``."""
    return matrix_to_pose(pose_to_matrix(a) @ pose_to_matrix(b))


def relative_pose(a: ArrayLike, b: ArrayLike) -> FloatArray:
    """Pose of ``b`` expressed in frame ``a``: ``a⁻¹ ∘ b``."""
    return matrix_to_pose(invert_transform(pose_to_matrix(a)) @ pose_to_matrix(b))


@dataclass(frozen=True)
class Pose:
    """A rigid pose: position (m) and unit quaternion ``[qx, qy, qz, qw]``."""

    position: tuple[float, float, float]
    quaternion: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 1.0)

    @classmethod
    def from_array(cls, a: ArrayLike) -> Pose:
        a = np.asarray(a, dtype=np.float64).reshape(7)
        if not np.all(np.isfinite(a)):
            raise ValueError("pose contains non-finite numbers")
        q = normalize_quat(a[3:7])
        return cls(
            (float(a[0]), float(a[1]), float(a[2])), (float(q[0]), float(q[1]), float(q[2]), float(q[3]))
        )

    @classmethod
    def from_matrix(cls, T: ArrayLike) -> Pose:
        return cls.from_array(matrix_to_pose(T))

    def as_array(self) -> FloatArray:
        return np.array([*self.position, *self.quaternion], dtype=np.float64)

    def as_matrix(self) -> FloatArray:
        return pose_to_matrix(self.as_array())

    @property
    def rotation(self) -> FloatArray:
        return quat_to_matrix(np.array(self.quaternion))

    def compose(self, other: Pose) -> Pose:
        return Pose.from_matrix(self.as_matrix() @ other.as_matrix())

    def inverse(self) -> Pose:
        return Pose.from_matrix(invert_transform(self.as_matrix()))
