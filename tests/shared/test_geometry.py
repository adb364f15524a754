"""Property tests (hypothesis) for the geometry round trips and frame algebra."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from shared import geometry as g

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
quats = arrays(np.float64, 4, elements=finite).filter(lambda q: np.linalg.norm(q) > 0.1)
positions = arrays(np.float64, 3, elements=st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False))
poses = st.builds(lambda p, q: np.concatenate([p, g.normalize_quat(q)]), positions, quats)
sixds = arrays(np.float64, 6, elements=finite).filter(
    lambda r: (
        np.linalg.norm(r[:3]) > 0.1
        and np.linalg.norm(r[3:] - np.dot(r[:3], r[3:]) / np.dot(r[:3], r[:3]) * r[:3]) > 0.1
    )
)

TOL = 1e-9


def assert_same_pose(a: np.ndarray, b: np.ndarray) -> None:
    """Same position and rotation (q and -q are one rotation)."""
    np.testing.assert_allclose(a[:3], b[:3], atol=1e-9)
    assert g.quat_angle(a[3:], b[3:]) < 1e-6


def is_rotation(R: np.ndarray) -> bool:
    return np.allclose(R @ R.T, np.eye(3), atol=1e-9) and abs(np.linalg.det(R) - 1.0) < 1e-9


@settings(max_examples=200, deadline=None)
@given(quats)
def test_quat_matrix_quat_round_trip(q: np.ndarray) -> None:
    R = g.quat_to_matrix(q)
    assert is_rotation(R)
    q2 = g.matrix_to_quat(R)
    qn = g.normalize_quat(q)
    # q and -q are one rotation; the canonical sign (qw >= 0) is ambiguous only when qw ~ 0
    assert np.allclose(q2, qn, atol=1e-9) or (abs(qn[3]) < 1e-9 and np.allclose(q2, -qn, atol=1e-9))
    assert q2[3] >= 0.0
    assert g.quat_angle(q2, qn) < 1e-6


@settings(max_examples=200, deadline=None)
@given(quats)
def test_matrix_sixd_matrix_round_trip(q: np.ndarray) -> None:
    R = g.quat_to_matrix(q)
    r = g.matrix_to_sixd(R)
    assert r.shape == (6,)
    np.testing.assert_allclose(g.sixd_to_matrix(r), R, atol=TOL)
    assert g.quat_angle(g.sixd_to_quat(g.quat_to_sixd(q)), q) < 1e-6


@settings(max_examples=200, deadline=None)
@given(sixds)
def test_gram_schmidt_of_any_sixd_is_a_rotation_keeping_the_first_column_direction(r: np.ndarray) -> None:
    R = g.sixd_to_matrix(r)
    assert is_rotation(R)
    np.testing.assert_allclose(R[:, 0], r[:3] / np.linalg.norm(r[:3]), atol=TOL)
    np.testing.assert_allclose(g.sixd_to_matrix(g.matrix_to_sixd(R)), R, atol=TOL)  # idempotent


@settings(max_examples=100, deadline=None)
@given(quats, quats)
def test_sixd_is_linear_under_rotation(qa: np.ndarray, qb: np.ndarray) -> None:
    Ra, Rb = g.quat_to_matrix(qa), g.quat_to_matrix(qb)
    block = np.kron(np.eye(2), Ra)  # blockdiag(Ra, Ra)
    np.testing.assert_allclose(g.matrix_to_sixd(Ra @ Rb), block @ g.matrix_to_sixd(Rb), atol=TOL)


@settings(max_examples=100, deadline=None)
@given(quats, quats)
def test_quat_multiply_matches_matrix_product(qa: np.ndarray, qb: np.ndarray) -> None:
    qa, qb = g.normalize_quat(qa), g.normalize_quat(qb)
    np.testing.assert_allclose(
        g.quat_to_matrix(g.quat_multiply(qa, qb)), g.quat_to_matrix(qa) @ g.quat_to_matrix(qb), atol=TOL
    )


@settings(max_examples=200, deadline=None)
@given(poses, poses)
def test_compose_relative_invert(a: np.ndarray, b: np.ndarray) -> None:
    rel = g.relative_pose(a, b)
    assert_same_pose(g.compose_poses(a, rel), b)
    np.testing.assert_allclose(g.pose_to_matrix(g.compose_poses(a, rel)), g.pose_to_matrix(b), atol=1e-9)
    T = g.pose_to_matrix(a)
    np.testing.assert_allclose(g.invert_transform(T) @ T, np.eye(4), atol=TOL)
    np.testing.assert_allclose(g.invert_transform(T), np.linalg.inv(T), atol=1e-9)
    assert_same_pose(g.relative_pose(a, a), np.array([0, 0, 0, 0, 0, 0, 1.0]))
    pa = g.Pose.from_array(a)
    assert_same_pose(pa.compose(pa.inverse()).as_array(), np.array([0, 0, 0, 0, 0, 0, 1.0]))


@settings(max_examples=100, deadline=None)
@given(poses, arrays(np.float64, (5, 3), elements=st.floats(-1, 1, allow_nan=False)))
def test_transform_points_round_trip(a: np.ndarray, pts: np.ndarray) -> None:
    T = g.pose_to_matrix(a)
    back = g.transform_points(g.invert_transform(T), g.transform_points(T, pts))
    np.testing.assert_allclose(back, pts, atol=1e-9)
    # distances are preserved by a rigid transform
    moved = g.transform_points(T, pts)
    np.testing.assert_allclose(
        np.linalg.norm(moved[1:] - moved[:1], axis=1), np.linalg.norm(pts[1:] - pts[:1], axis=1), atol=1e-9
    )


def test_batched_shapes() -> None:
    q = np.tile([0.0, 0.0, np.sin(0.3), np.cos(0.3)], (4, 5, 1))
    assert g.quat_to_matrix(q).shape == (4, 5, 3, 3)
    assert g.matrix_to_quat(g.quat_to_matrix(q)).shape == (4, 5, 4)
    assert g.quat_to_sixd(q).shape == (4, 5, 6)
    np.testing.assert_allclose(np.degrees(g.quat_angle(q[0, 0], [0, 0, 0, 1])), np.degrees(0.6), atol=1e-9)


def test_degenerate_inputs_raise_clear_errors() -> None:
    with pytest.raises(ValueError, match="zero length"):
        g.normalize_quat([0, 0, 0, 0])
    with pytest.raises(ValueError, match="parallel"):
        g.sixd_to_matrix([1, 0, 0, 2, 0, 0])
    with pytest.raises(ValueError, match="zero first column"):
        g.sixd_to_matrix([0, 0, 0, 0, 1, 0])
    with pytest.raises(ValueError, match="non-finite"):
        g.Pose.from_array([np.nan, 0, 0, 0, 0, 0, 1])
