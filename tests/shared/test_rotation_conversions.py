"""shared.geometry's rotation conversions are scipy's ``Rotation`` now: the same numbers as the
hand-written conversions they replaced (copied below as references, from commit 7071c2f), to
1e-12 on 1,000 random inputs each, and the same canonical sign ``qw >= 0`` of ``matrix_to_quat``
(the rotations callers build: quarter turns, half turns, the top-down gripper)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from shared import geometry as g

N = 1000
TOL = 1e-12


def _ref_quat_to_matrix(q: np.ndarray) -> np.ndarray:
    q = g.normalize_quat(q)
    x, y, z, w = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def _ref_matrix_to_quat(R: np.ndarray) -> np.ndarray:
    batch = R.shape[:-2]
    out = np.empty((int(np.prod(batch, dtype=int)), 4))
    for i, m in enumerate(R.reshape(-1, 3, 3)):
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
    return g.normalize_quat(out).reshape(batch + (4,))


def _ref_quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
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


def _ref_rotation_about(axis: np.ndarray, angle: float) -> np.ndarray:
    k = axis / np.linalg.norm(axis)
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * (K @ K)


def _random_quats(seed: int, n: int = N) -> np.ndarray:
    """Unnormalised quaternions of both signs (the conversions normalise)."""
    return np.random.default_rng(seed).normal(size=(n, 4)) * np.random.default_rng(seed + 1).uniform(
        0.2, 3.0, size=(n, 1)
    )


def _special_rotations() -> np.ndarray:
    """Rotations with a zero or tied quaternion component: where the sign rule could differ."""
    mats = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            P = np.zeros((3, 3))
            P[range(3), perm] = signs
            if np.linalg.det(P) > 0:
                mats.append(P)  # the 24 rotations of a cube (quarter and half turns)
    for yaw in np.linspace(-np.pi, np.pi, 37):  # the top-down gripper (z down) at every yaw
        mats.append(g.yaw_matrix(float(yaw)) @ np.diag([1.0, -1.0, -1.0]))
    for axis in ([1, 1, 0], [1, -1, 0], [0, 1, -1], [1, 1, 1], [-1, 1, 1]):
        mats.append(_ref_rotation_about(np.asarray(axis, float), np.pi))  # half turns about diagonals
    return np.stack(mats)


def test_quat_to_matrix_equals_the_hand_written_one() -> None:
    q = _random_quats(1)
    np.testing.assert_allclose(g.quat_to_matrix(q), _ref_quat_to_matrix(q), rtol=0, atol=TOL)
    # batched over any leading axes, and one quaternion alone
    np.testing.assert_allclose(
        g.quat_to_matrix(q.reshape(10, 25, 4, 4)), _ref_quat_to_matrix(q).reshape(10, 25, 4, 3, 3), atol=TOL
    )
    assert g.quat_to_matrix(q[0]).shape == (3, 3)


def test_matrix_to_quat_equals_the_hand_written_one_sign_included() -> None:
    R = _ref_quat_to_matrix(_random_quats(2))
    new, old = g.matrix_to_quat(R), _ref_matrix_to_quat(R)
    np.testing.assert_allclose(new, old, rtol=0, atol=TOL)
    assert np.all(new[:, 3] >= 0.0)
    # matrices 1e-9 off orthonormal (products of many rotations) are used as given, like before:
    # the two pick the stable branch by slightly different rules (scipy: the largest of trace and
    # diagonal; the old code: the trace first when positive), so they agree to the noise, not 1e-12
    noisy = R + np.random.default_rng(3).normal(scale=1e-9, size=R.shape)
    np.testing.assert_allclose(g.matrix_to_quat(noisy), _ref_matrix_to_quat(noisy), rtol=0, atol=1e-8)
    special = _special_rotations()
    np.testing.assert_allclose(g.matrix_to_quat(special), _ref_matrix_to_quat(special), rtol=0, atol=TOL)
    assert g.matrix_to_quat(R[0]).shape == (4,)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        g.matrix_to_quat(np.eye(4))


def test_quat_multiply_equals_the_hamilton_product() -> None:
    a = g.normalize_quat(_random_quats(4)) * np.where(np.random.default_rng(5).random((N, 1)) < 0.5, -1, 1)
    b = g.normalize_quat(_random_quats(6))
    np.testing.assert_allclose(g.quat_multiply(a, b), _ref_quat_multiply(a, b), rtol=0, atol=TOL)
    # broadcasting one quaternion against many, both ways round
    np.testing.assert_allclose(g.quat_multiply(a[0], b), _ref_quat_multiply(a[0], b), atol=TOL)
    np.testing.assert_allclose(g.quat_multiply(a, b[0]), _ref_quat_multiply(a, b[0]), atol=TOL)


def test_rotation_about_equals_rodrigues() -> None:
    rng = np.random.default_rng(7)
    for axis, angle in zip(rng.normal(size=(N, 3)), rng.uniform(-2 * np.pi, 2 * np.pi, N), strict=True):
        np.testing.assert_allclose(g.rotation_about(axis, angle), _ref_rotation_about(axis, angle), atol=TOL)
    with pytest.raises(ValueError, match="non-zero 3-vector"):
        g.rotation_about([0.0, 0.0, 0.0], 1.0)


def test_pose_round_trips_keep_their_numbers() -> None:
    """The composed helpers (pose <-> matrix) give what they gave with the old conversions."""
    rng = np.random.default_rng(8)
    poses = np.concatenate([rng.normal(size=(N, 3)), g.normalize_quat(_random_quats(9))], axis=1)
    T = g.pose_to_matrix(poses)
    np.testing.assert_allclose(T[:, :3, :3], _ref_quat_to_matrix(poses[:, 3:]), atol=TOL)
    np.testing.assert_allclose(g.matrix_to_pose(T), poses, atol=TOL)  # poses' qw >= 0 already


def test_wxyz_order_round_trips() -> None:
    q = _random_quats(10)
    np.testing.assert_array_equal(g.quat_to_wxyz(q)[:, 0], q[:, 3])
    np.testing.assert_array_equal(g.quat_to_wxyz(q)[:, 1:], q[:, :3])
    np.testing.assert_array_equal(g.quat_from_wxyz(g.quat_to_wxyz(q)), q)
    assert g.quat_to_wxyz([0.1, 0.2, 0.3, 0.9]).tolist() == [0.9, 0.1, 0.2, 0.3]
