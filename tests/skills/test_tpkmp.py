"""TP-KMP: frames, fusion, invariance, generalisation, degenerate data, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from services.skills.errors import DemonstrationError, FrameError
from services.skills.frames import product_of_gaussians
from services.skills.synthetic import (
    GRASP_TOP,
    PLACE_TOP,
    make_skill_demos,
    random_object_pose,
)
from services.skills.tpkmp import (
    TPKMP,
    Demonstration,
    frame_maps,
    to_local,
)
from shared.geometry import (
    matrix_to_pose,
    pose_to_matrix,
    quat_angle,
    quat_to_sixd,
    rotation_about,
    rotation_angle,
    sixd_to_quat,
)


def _moved(demo: Demonstration, T: np.ndarray) -> Demonstration:
    """The same demonstration with the whole scene moved by the rigid transform T."""
    poses = np.stack([matrix_to_pose(T @ pose_to_matrix(p)) for p in demo.pose])
    frames = np.stack([matrix_to_pose(T @ pose_to_matrix(f)) for f in demo.frames])
    return Demonstration.create(demo.t, poses, frames, demo.gripper, demo.frame_names)


def _scene(rng: np.random.Generator) -> list[np.ndarray]:
    return [random_object_pose(rng, (0.55, 0.25, 0.05)), random_object_pose(rng, (0.55, -0.25, 0.05))]


def test_quaternion_sixd_round_trip(rng):
    q = rng.normal(size=(500, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    back = sixd_to_quat(quat_to_sixd(q))
    assert np.max(quat_angle(q, back)) < 1e-7
    # a frame change is an exact linear map on the 6D vector
    R = rotation_about([0.3, -0.5, 0.8], 1.1)
    M, b = frame_maps(
        np.array(
            [
                [
                    0.1,
                    0.2,
                    0.3,
                    *matrix_to_pose(np.block([[R, np.zeros((3, 1))], [np.zeros((1, 3)), np.ones((1, 1))]]))[
                        3:
                    ],
                ]
            ]
        )
    )
    zeta = np.concatenate([rng.normal(size=(20, 3)), quat_to_sixd(q[:20]), rng.uniform(size=(20, 1))], axis=1)
    local = to_local(zeta, M[0], b[0])
    assert np.allclose(local @ M[0].T + b[0], zeta, atol=1e-12)
    assert np.allclose(local[:, 9], zeta[:, 9])  # gripper is not transformed


def test_frame_invariance_including_orientation(grasp_place_demos, rng):
    demos, _ = grasp_place_demos
    T = np.eye(4)
    T[:3, :3] = rotation_about([0.2, 0.9, -0.4], 2.3)
    T[:3, 3] = [1.5, -0.7, 0.4]
    a = TPKMP().fit(demos)
    b = TPKMP().fit([_moved(d, T) for d in demos])
    frames = np.stack([matrix_to_pose(F) for F in _scene(rng)])
    moved_frames = np.stack([matrix_to_pose(T @ pose_to_matrix(f)) for f in frames])
    pa = a.predict(frames)
    pb = b.predict(moved_frames)
    want_pos = pa.position @ T[:3, :3].T + T[:3, 3]
    want_R = T[:3, :3] @ pa.rotation
    assert np.max(np.abs(pb.position - want_pos)) < 1e-9
    assert np.max(np.abs(pb.rotation - want_R)) < 1e-9
    assert np.max(np.abs(pb.gripper - pa.gripper)) < 1e-9
    # covariance moves with the rotation too
    G = np.kron(np.eye(3), T[:3, :3])
    assert np.max(np.abs(pb.cov[:, :9, :9] - G @ pa.cov[:, :9, :9] @ G.T)) < 1e-9 * np.max(np.abs(pa.cov))


def test_generalises_to_novel_frames_within_millimetres(grasp_place):
    """4 demonstrations with varied positions and ~25° tilts; 10 novel scenes."""
    rng = np.random.default_rng(2024)
    worst_mm = {"grasp": 0.0, "place": 0.0}
    worst_deg = {"grasp": 0.0, "place": 0.0}
    for _ in range(10):
        F = _scene(rng)
        pred = grasp_place.predict(np.stack([matrix_to_pose(f) for f in F]))
        for key, fi, local in (("grasp", 0, GRASP_TOP), ("place", 1, PLACE_TOP)):
            target = F[fi] @ local
            d = np.linalg.norm(pred.position - target[:3, 3], axis=1)
            i = int(np.argmin(d))
            worst_mm[key] = max(worst_mm[key], 1e3 * d[i])
            worst_deg[key] = max(
                worst_deg[key], float(np.rad2deg(rotation_angle(pred.rotation[i], target[:3, :3])))
            )
    assert worst_mm["grasp"] < 3.0 and worst_mm["place"] < 6.0, (worst_mm, worst_deg)
    assert worst_deg["grasp"] < 6.0 and worst_deg["place"] < 8.0, worst_deg


def test_gripper_closes_at_the_grasp_and_opens_at_the_place(grasp_place, rng):
    pred = grasp_place.predict(np.stack([matrix_to_pose(f) for f in _scene(rng)]))
    g = np.interp([0.2, 0.4, 0.6, 0.95], pred.s, pred.gripper)
    assert g[0] > 0.9 and g[1] < 0.1 and g[2] < 0.1 and g[3] > 0.9


def test_one_demonstration_and_near_identical_demonstrations_train(rng):
    demos, scenes = make_skill_demos("grasp_and_place", 3, seed=5)
    single = TPKMP().fit(demos[:1])
    p = single.predict(demos[0].frames)
    # with the demonstrated scene, a single demonstration is reproduced
    target = scenes[0][0] @ GRASP_TOP
    assert np.min(np.linalg.norm(p.position - target[:3, 3], axis=1)) < 0.005
    same = [
        Demonstration.create(demos[0].t, demos[0].pose + 1e-9 * k, demos[0].frames, demos[0].gripper)
        for k in range(4)
    ]
    near = TPKMP().fit(same)
    q = near.predict(demos[0].frames)
    assert np.all(np.isfinite(q.mean)) and np.all(np.isfinite(q.cov))
    assert np.min(np.linalg.norm(q.position - target[:3, 3], axis=1)) < 0.005


def test_other_number_of_points_and_duration(grasp_place, rng):
    frames = np.stack([matrix_to_pose(f) for f in _scene(rng)])
    ref = grasp_place.predict(frames)
    fine = grasp_place.predict(frames, n_points=299, duration=20.0)
    assert fine.t[-1] == pytest.approx(20.0) and len(fine.t) == 299
    # every other point of the 299-point grid is a reference input: same prediction there
    assert np.max(np.abs(fine.mean[::2] - ref.mean)) < 1e-6


def test_fast_fusion_equals_plain_product_of_gaussians(grasp_place, rng):
    frames = np.stack([matrix_to_pose(f) for f in _scene(rng)])
    pred = grasp_place.predict(frames, return_frames=True)
    mean, cov = product_of_gaussians(pred.frame_means, pred.frame_covs)
    assert np.max(np.abs(mean - pred.mean)) < 1e-9
    assert np.max(np.abs(cov - pred.cov)) < 1e-9 * np.max(np.abs(cov))
    # fusion is never less certain than the most certain frame
    tr_fused = np.trace(pred.cov, axis1=1, axis2=2)
    tr_frames = np.trace(pred.frame_covs, axis1=2, axis2=3)
    assert np.all(tr_fused <= tr_frames.min(axis=0) + 1e-12)


def test_via_point_attached_to_a_frame_moves_with_it(grasp_place, rng):
    F = _scene(rng)
    # a via-point 5 cm beside the grasp object at s = 0.6, given in that object's frame
    local = np.array([0.0, 0.05, 0.30, 0.0, 0.0, 0.0, 1.0])
    local[3:] = matrix_to_pose(GRASP_TOP)[3:]
    via = grasp_place.with_via_point(0, 0.6, local)
    for _ in range(2):
        pred = via.predict(np.stack([matrix_to_pose(f) for f in F]))
        want = F[0] @ pose_to_matrix(local)
        i = int(np.argmin(np.abs(pred.s - 0.6)))
        assert np.linalg.norm(pred.position[i] - want[:3, 3]) < 0.002
        F = _scene(rng)


def test_demonstration_errors_name_the_problem(grasp_place_demos):
    d = grasp_place_demos[0][0]
    bad = d.pose.copy()
    bad[17, 2] = np.nan
    with pytest.raises(DemonstrationError, match=r"'pose' contains NaN .*sample 17"):
        Demonstration.create(d.t, bad, d.frames, d.gripper)
    with pytest.raises(DemonstrationError, match=r"'t' goes back at sample 1 .*must not decrease"):
        Demonstration.create(d.t[::-1], d.pose, d.frames, d.gripper)
    with pytest.raises(DemonstrationError, match="shape"):
        Demonstration.create(d.t, d.pose[:, :6], d.frames, d.gripper)
    with pytest.raises(DemonstrationError, match="gripper"):
        Demonstration.create(d.t, d.pose, d.frames, d.gripper[:-3])
    with pytest.raises(DemonstrationError, match="zero quaternion"):
        Demonstration.create(d.t, d.pose, np.zeros((2, 7)), d.gripper)
    one_frame = Demonstration.create(d.t, d.pose, d.frames[:1], d.gripper)
    with pytest.raises(DemonstrationError, match="demonstration 1 has 1 frame"):
        TPKMP().fit([d, one_frame])


def test_frame_errors_name_the_problem(grasp_place):
    good = np.tile([0.5, 0.0, 0.0, 0, 0, 0, 1.0], (2, 1))
    with pytest.raises(FrameError, match="has 2 frame.*1 frame pose"):
        grasp_place.predict(good[:1])
    with pytest.raises(FrameError, match="has 2 frame.*3 frame pose"):
        grasp_place.predict(np.vstack([good, good[:1]]))
    nan = good.copy()
    nan[1, 0] = np.nan
    with pytest.raises(FrameError, match="frame pose 1 contains NaN"):
        grasp_place.predict(nan)
    with pytest.raises(FrameError, match="7 numbers"):
        grasp_place.predict(good[:, :6])


def test_parallel_frame_fitting_is_deterministic(grasp_place_demos):
    demos, _ = grasp_place_demos
    a = TPKMP(n_jobs=1).fit(demos)
    b = TPKMP(n_jobs=2).fit(demos)
    for fa, fb in zip(a.frames_, b.frames_, strict=True):
        assert np.array_equal(fa.kmp.ref_mean_, fb.kmp.ref_mean_)
        assert np.array_equal(fa.kmp.ref_cov_, fb.kmp.ref_cov_)
