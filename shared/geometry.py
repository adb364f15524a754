"""Rigid-body geometry: the one place for poses, rotations and frame transforms.

Conventions, used everywhere in skillweave:

- A pose is 7 numbers ``[x, y, z, qx, qy, qz, qw]`` (scipy's scalar-last quaternion order).
- Rotation matrices act on column vectors; ``T`` is a 4x4 homogeneous transform.
- The 6D rotation representation is ``r = [R[:, 0], R[:, 1]]`` (two columns, 6 numbers).
  It is continuous and linear under rotation (``R' @ R`` maps to ``blockdiag(R', R') r``),
  so a frame change of a trajectory is an exact linear map. ``sixd_to_matrix`` turns any
  6-vector back into a rotation by Gram-Schmidt.

All functions are batched over leading axes: ``quat_to_matrix`` takes ``(..., 4)`` and
returns ``(..., 3, 3)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

FloatArray = NDArray[np.float64]

_EPS = 1e-12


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
    q = normalize_quat(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (yy + zz)
    R[..., 0, 1] = 2 * (xy - wz)
    R[..., 0, 2] = 2 * (xz + wy)
    R[..., 1, 0] = 2 * (xy + wz)
    R[..., 1, 1] = 1 - 2 * (xx + zz)
    R[..., 1, 2] = 2 * (yz - wx)
    R[..., 2, 0] = 2 * (xz - wy)
    R[..., 2, 1] = 2 * (yz + wx)
    R[..., 2, 2] = 1 - 2 * (xx + yy)
    return R


def matrix_to_quat(R: ArrayLike) -> FloatArray:
    """Quaternion(s) ``[qx, qy, qz, qw]`` (``qw >= 0``) from rotation matrices.

    Uses the numerically stable branch selection (largest diagonal term) per matrix.
    """
    R = np.asarray(R, dtype=np.float64)
    batch = R.shape[:-2]
    Rf = R.reshape(-1, 3, 3)
    out = np.empty((Rf.shape[0], 4))
    for i, m in enumerate(Rf):
        tr = m[0, 0] + m[1, 1] + m[2, 2]
        if tr > 0:
            s = np.sqrt(tr + 1.0) * 2
            out[i] = [(m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s, 0.25 * s]
        elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
            s = np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
            out[i] = [0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s, (m[2, 1] - m[1, 2]) / s]
        elif m[1, 1] > m[2, 2]:
            s = np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
            out[i] = [(m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s, (m[0, 2] - m[2, 0]) / s]
        else:
            s = np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
            out[i] = [(m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s, (m[1, 0] - m[0, 1]) / s]
    return normalize_quat(out).reshape(batch + (4,))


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
    """Hamilton product ``a * b`` (rotation ``b`` first, then ``a``), scalar-last."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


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
    k = k / np.linalg.norm(k)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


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
