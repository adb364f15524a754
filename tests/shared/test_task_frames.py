"""Catalogue geometry the combined skills rely on (``shared/objects.py``): an upright cylinder's
task frame has one yaw whatever its own (perception cannot see it), and the ring holder's mesh
is the closed post of the catalogue's size (perception fits it and rests the ring on its top)."""

from __future__ import annotations

import numpy as np
import pytest

from shared import objects as catalogue


def _pose(x: float, y: float, z: float, yaw: float, tilt: float = 0.0) -> np.ndarray:
    """Yaw about z, then a tilt about the turned x axis (quaternion xyzw)."""
    from scipy.spatial.transform import Rotation

    q = (Rotation.from_euler("z", yaw) * Rotation.from_euler("x", tilt)).as_quat()
    return np.r_[x, y, z, q]


def _yaw(frame: np.ndarray) -> float:
    return float(2 * np.arctan2(frame[5], frame[6]))


@pytest.mark.parametrize("name", ["master_chef_can", "bearing_ring", "ring_holder"])
@pytest.mark.parametrize("yaw", [0.0, 0.4, 1.1, np.pi / 2, 2.9, -0.7, -3.1])
def test_upright_cylinders_task_frame_yaw_is_fixed_whatever_their_yaw(name: str, yaw: float) -> None:
    assert catalogue.get(name).symmetry == "cylindrical"
    f = catalogue.task_frame(name, _pose(0.5, -0.1, 0.0, yaw))
    assert _yaw(f) == pytest.approx(catalogue.UPRIGHT_CYLINDER_YAW, abs=1e-12)
    assert catalogue.UPRIGHT_CYLINDER_YAW == pytest.approx(np.pi / 2)
    np.testing.assert_allclose(f[3:5], 0.0, atol=1e-12)  # z up
    np.testing.assert_allclose(f[:3], [0.5, -0.1, catalogue.get(name).size[2]], atol=1e-9)
    # slightly tilted (30°, still upright): the same yaw
    g = catalogue.task_frame(name, _pose(0.5, -0.1, 0.0, yaw, tilt=np.deg2rad(30.0)))
    assert _yaw(g) == pytest.approx(np.pi / 2, abs=1e-12)


def test_box_and_lying_ring_keep_their_own_yaw() -> None:
    # not upright-cylinder: the box's yaw stays (π-periodic), a ring on its edge is across its axis
    box = catalogue.task_frame("cracker_box", _pose(0.5, 0.0, 0.0, 0.4))
    assert _yaw(box) == pytest.approx(0.4, abs=1e-12)
    ring = catalogue.task_frame("bearing_ring", _pose(0.5, 0.0, 0.03, 0.4, tilt=np.pi / 2))
    assert np.mod(_yaw(ring), np.pi) == pytest.approx(0.4, abs=1e-9)


def test_ring_holder_mesh_is_a_closed_post_of_the_catalogue_size() -> None:
    v, f = catalogue.load_mesh("ring_holder")
    R, H = catalogue.HOLDER_RADIUS, catalogue.HOLDER_HEIGHT
    assert catalogue.get("ring_holder").size == pytest.approx((2 * R, 2 * R, H))
    assert catalogue.get("ring_holder").support
    np.testing.assert_allclose(v.min(axis=0), [-R, -R, 0.0], atol=1e-6)
    np.testing.assert_allclose(v.max(axis=0), [R, R, H], atol=1e-6)
    # a solid post: every vertex on the rim circle of radius R or on the axis, at the bottom or top
    # (to the µm the vertex merge rounds to)
    r = np.hypot(v[:, 0], v[:, 1])
    assert np.all((np.abs(r - R) < 1e-6) | (r < 1e-6))
    assert np.all((np.abs(v[:, 2]) < 1e-6) | (np.abs(v[:, 2] - H) < 1e-6))
    assert np.sum(r < 1e-6) == 2  # one centre on each cap: no bore
    # closed and consistently oriented: each edge in exactly two faces, once in each direction
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    assert len(np.unique(directed, axis=0)) == len(directed)
    undirected, counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    assert np.all(counts == 2)
    assert len(v) - len(undirected) + len(f) == 2  # Euler characteristic of a sphere
    # outward normals and the volume of the 48-gon prism
    a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
    volume = float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6)
    n = np.sum(np.abs(r - R) < 1e-6) // 2
    prism = 0.5 * n * R * R * np.sin(2 * np.pi / n) * H
    assert volume == pytest.approx(prism, rel=1e-4) and volume == pytest.approx(np.pi * R * R * H, rel=0.005)
