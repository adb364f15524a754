"""Combination: manipulation profile, thesis Fig. 5.5 with and without manipulation, compatibility."""

from __future__ import annotations

import numpy as np
import pytest

from services.skills.combine import (
    combine_frames,
    cosine_profile,
    manipulated_regions,
    manipulation_factors,
    scale_mask,
)
from services.skills.compatibility import analyze_compatibility
from services.skills.errors import SkillError
from services.skills.synthetic import GRASP_SIDE, PLACE_TOP, random_object_pose
from services.skills.tpkmp import TPKMP
from shared.geometry import matrix_to_pose, rotation_angle


def test_cosine_profile_and_mask():
    g = cosine_profile(40)
    assert g[0] == pytest.approx(0.0) and g[20] == pytest.approx(1.0) and np.argmax(g) == 20
    assert np.all(np.diff(g[:21]) > 0) and np.all(np.diff(g[20:]) < 0)
    first = cosine_profile(40, hold_start=True)
    assert np.all(first[:21] == 1.0) and np.allclose(first[21:], g[21:])
    last = cosine_profile(40, hold_end=True)
    assert np.all(last[20:] == 1.0) and np.allclose(last[:20], g[:20])
    rho = scale_mask(40, rho_max=30.0)
    assert rho.shape == (40, 40) and np.allclose(rho, rho.T)
    assert rho[20, 20] == pytest.approx(30.0) and rho[0, 0] == pytest.approx(1.0)


def test_regions_buffers_and_factors():
    N, P = 150, 2
    regions = manipulated_regions(N, P)
    assert regions == [(0, 71), (79, 150)]  # 5 % of 75 ≈ 4 points cut at the inner ends only
    f = manipulation_factors(N, P, rho_max=30.0)
    assert f.shape == (2, 150)
    assert np.all(f[:, 71:79] == 1.0)  # the unmanipulated gap between regions (10 %)
    assert f[0, 0] == pytest.approx(1 / 30) and f[1, 0] == pytest.approx(30.0)  # held at the start
    assert f[0, -1] == pytest.approx(30.0) and f[1, -1] == pytest.approx(1 / 30)  # and at the end
    assert np.all(f[0, :71] <= 1.0) and np.all(f[1, :71] >= 1.0)
    assert np.allclose(f[0, :71] * f[1, :71], 1.0)
    f3 = manipulation_factors(150, 3)
    lo, hi = manipulated_regions(150, 3)[1]
    mid = (lo + hi) // 2
    assert f3[1, mid] == pytest.approx(1 / 30, rel=0.05) and f3[0, mid] == pytest.approx(30, rel=0.05)
    assert f3[1, lo] == pytest.approx(1.0) and f3[1, hi - 1] == pytest.approx(1.0, abs=0.3)
    with pytest.raises(SkillError, match="rho_max"):
        manipulation_factors(10, 2, rho_max=0.5)


def _fig55(grasp_pour: TPKMP, grasp_place: TPKMP, manipulate: bool, F1: np.ndarray, F2: np.ndarray):
    frames = combine_frames([grasp_pour.frames_[0], grasp_place.frames_[1]], manipulate)
    combined = TPKMP.from_frames(frames, 10.0)
    return combined.predict(np.stack([matrix_to_pose(F1), matrix_to_pose(F2)]), return_frames=True)


def test_fig_5_5_orientation_follows_each_frame_only_with_manipulation(grasp_pour, grasp_place):
    """Side grasp (grasp-and-pour frame 1) + top placement (grasp-and-place frame 2), as thesis Fig. 5.5."""
    rng = np.random.default_rng(55)
    worst = {True: [0.0, 0.0, 0.0], False: [0.0, 0.0, 0.0]}  # grasp angle, place angle, place position error
    for _ in range(3):
        F1 = random_object_pose(rng, (0.55, 0.25, 0.05), tilt_deg=0.0, yaw_deg=0.0)
        F2 = random_object_pose(rng, (0.55, -0.25, 0.05))
        for manip in (False, True):
            pred = _fig55(grasp_pour, grasp_place, manip, F1, F2)
            # grasp phase: follows frame 1's own prediction (the side grasp); placement phase: frame 2's
            r1 = (pred.s > 0.25) & (pred.s < 0.40)
            r2 = (pred.s > 0.74) & (pred.s < 0.86)  # pre-place → place → release
            from shared.geometry import sixd_to_matrix

            own1 = sixd_to_matrix(pred.frame_means[0][:, 3:9])
            own2 = sixd_to_matrix(pred.frame_means[1][:, 3:9])
            a1 = np.rad2deg(rotation_angle(pred.rotation[r1], own1[r1])).max()
            a2 = np.rad2deg(rotation_angle(pred.rotation[r2], own2[r2])).max()
            # position from the approach through the release
            r2p = (pred.s > 0.70) & (pred.s < 0.86)
            d2 = 1e3 * np.linalg.norm(pred.position[r2p] - pred.frame_means[1][r2p, :3], axis=1).max()
            worst[manip] = [max(worst[manip][0], a1), max(worst[manip][1], a2), max(worst[manip][2], d2)]
            if manip:
                place = F2 @ PLACE_TOP
                grasp = F1 @ GRASP_SIDE
                assert np.min(np.linalg.norm(pred.position - place[:3, 3], axis=1)) < 0.005
                assert np.min(np.linalg.norm(pred.position - grasp[:3, 3], axis=1)) < 0.005
    # with manipulation: each region follows its own frame within a few degrees / millimetres
    assert worst[True][0] < 3.0 and worst[True][1] < 3.0 and worst[True][2] < 8.0, worst
    # without: the grasp-and-pour frame's confident orientation blends into the placement
    assert worst[False][1] > 4 * worst[True][1] and worst[False][1] > 5.0, worst
    assert worst[False][2] > 50.0, worst


def test_compatibility_flags_the_fig_5_5_pair_and_clears_grasp_plus_insert(grasp_pour, grasp_place, insert):
    fig = analyze_compatibility(
        [grasp_pour.frames_[0], grasp_place.frames_[1]], ["pour.grasp", "place.place"]
    )
    assert fig.verdict == "needs_manipulation"
    assert fig.pairs[0].status == "needs_manipulation"
    assert fig.conflict_fraction > 0.2
    assert any(lo > 0.5 for lo, _ in fig.conflict_intervals)  # the conflict is in the placement half

    ok = analyze_compatibility([grasp_place.frames_[0], insert.frames_[0]], ["place.grasp", "insert.unit"])
    assert ok.verdict == "compatible", ok.reasons
    assert ok.pairs[0].status == "compatible"
    assert ok.frames[0].critical_s < 0.5 < ok.frames[1].critical_s
    assert ok.conflict_fraction <= 0.05

    own = analyze_compatibility(grasp_place.frames_, ["grasp", "place"])
    assert own.verdict == "compatible"


def test_compatibility_says_which_cannot_be_combined(grasp_pour, grasp_place):
    same = analyze_compatibility([grasp_place.frames_[0], grasp_pour.frames_[0]], ["a.grasp", "b.grasp"])
    assert same.verdict == "incompatible"
    assert any("both have their critical motion in region 1" in r for r in same.reasons)
    assert same.pairs[0].status == "incompatible"
    swapped = analyze_compatibility([grasp_place.frames_[1], grasp_place.frames_[0]], ["place", "grasp"])
    assert swapped.verdict == "incompatible"
    assert any("reorder" in r for r in swapped.reasons)


def test_combination_resamples_frames_on_a_common_grid(grasp_place):
    coarse = TPKMP(n_points=60).fit(_demos_small())
    frames = combine_frames([grasp_place.frames_[0], coarse.frames_[1]], manipulate=False)
    assert [f.kmp.n_points_ for f in frames] == [150, 150]


def _demos_small():
    from services.skills.synthetic import make_skill_demos

    return make_skill_demos("grasp_and_place", 3, seed=9)[0]


def test_gripper_follows_the_frame_that_owns_the_pose(grasp_place, insert):
    """Grasp (gripper open → closed) + insert (closed from the start, opens after inserting)."""
    rng = np.random.default_rng(5)
    F1 = random_object_pose(rng, (0.55, 0.25, 0.05))
    F2 = random_object_pose(rng, (0.60, 0.0, 0.05), tilt_deg=0.0)
    frames = np.stack([matrix_to_pose(F1), matrix_to_pose(F2)])

    def gripper(follow: bool) -> np.ndarray:
        combined = TPKMP.from_frames(
            combine_frames([grasp_place.frames_[0], insert.frames_[0]], False, gripper_follows_pose=follow),
            10.0,
        )
        pred = combined.predict(frames)
        return np.interp([0.28, 0.5, 0.7, 0.86, 0.95], pred.s, pred.gripper)

    g = gripper(True)
    assert g[0] > 0.8  # open when arriving at the object to grasp (the grasp frame owns the pose)
    assert np.all(g[1:4] < 0.1)  # closed while carrying, until the insertion is done
    assert g[4] > 0.9  # released after inserting (the insert frame owns the pose)
    plain = gripper(False)
    assert plain[0] < 0.1  # without: the insert skill's "closed from the start" wins at the grasp
