"""The simulated world: objects where they are put, stable random scenes, camera and hand hooks."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from services.sim import mjcf
from services.sim import world as W
from shared import objects
from shared.geometry import quat_angle, quat_to_matrix


@pytest.fixture(scope="module")
def full_world() -> W.World:
    return W.World(objects.names())


def test_home_pose_is_top_down_in_front_of_the_robot(full_world: W.World) -> None:
    full_world.reset_arm()
    ee = full_world.ee_pose()
    assert np.allclose(ee[:3], [0.5, 0.0, 0.45], atol=1e-3)
    assert np.degrees(quat_angle(ee[3:], W.home_pose()[3:])) < 0.1
    assert np.allclose(ee, W.home_pose(), atol=1e-3)


def test_random_scenes_are_upright_separate_and_stay_put(full_world: W.World) -> None:
    rng = np.random.default_rng(3)
    names = ["cracker_box", "master_chef_can", "potted_meat_can", "bowl", "mug"]
    for _ in range(10):
        full_world.reset_arm()
        poses = full_world.random_scene(rng, names)
        assert set(poses) == set(names)
        for n, p in poses.items():
            tilt = np.degrees(np.arccos(np.clip(quat_to_matrix(p[3:])[2, 2], -1, 1)))
            assert tilt < 2.0, f"{n} tilted {tilt:.1f} deg"
            assert abs(p[2] - W.TABLE_Z) < 0.003, f"{n} not resting on the table: z={p[2]:.4f}"
            assert W.PLACEMENT_X[0] - 0.01 <= p[0] <= W.PLACEMENT_X[1] + 0.01
        for a in names:
            for b in names:
                if a < b:
                    gap = np.hypot(*(poses[a][:2] - poses[b][:2]))
                    assert gap >= full_world.footprint_radius(a) + full_world.footprint_radius(b) + 0.03
        before = {n: p.copy() for n, p in poses.items()}
        full_world.settle(0.5)
        for n in names:  # stable: nothing moves more than a millimetre in half a second
            assert np.linalg.norm(full_world.object_pose(n)[:3] - before[n][:3]) < 1e-3


def test_place_reads_back_exactly_and_measurement_unit_is_fixed(full_world: W.World) -> None:
    pose = np.array([0.55, 0.2, 0.0, 0.0, 0.0, np.sin(0.3), np.cos(0.3)])
    full_world.place({"ring_measurement_unit": pose})
    full_world.settle(0.2)
    got = full_world.object_pose("ring_measurement_unit")
    assert np.allclose(got[:3], pose[:3], atol=1e-9)
    assert quat_angle(got[3:], pose[3:]) < 1e-6


def test_bad_input_fails_clearly(full_world: W.World) -> None:
    with pytest.raises(objects.UnknownObjectError, match="known objects"):
        W.World(["banana"])
    with pytest.raises(ValueError, match="7 finite"):
        full_world.place({"mug": [0.5, 0.0, np.nan, 0, 0, 0, 1]})
    small = W.World(["mug"])
    with pytest.raises(objects.UnknownObjectError, match="not in this world"):
        small.object_pose("bowl")


def test_camera_sees_the_table_and_checkerboard_hook_attaches() -> None:
    board = W.CheckerboardSpec(pose=(0.0, 0.0, 0.03, 0.0, 0.0, 0.0, 1.0))
    calls: list[str] = []
    w = W.World(
        ["cracker_box"],
        checkerboard=board,
        hand_hooks=[lambda spec, body: calls.append(body.name)],
        poses={"cracker_box": [0.55, 0.0, 0.0, 0, 0, 0, 1]},
    )
    assert calls == [W.EE_BODY]
    assert w.model.site("checkerboard").id >= 0
    K = W.camera_intrinsics(w.model, 640, 480)
    cam = W.camera_pose(w.model, w.data)
    # the box centre projects inside the image
    R = quat_to_matrix(cam[3:])
    p_cam = R.T @ (np.array([0.55, 0.0, 0.1]) - cam[:3])
    assert p_cam[2] > 0.5
    uv = K @ (p_cam / p_cam[2])
    assert 0 < uv[0] < 640 and 0 < uv[1] < 480
    # and the depth renderer agrees with the geometry along the optical axis ray
    ray_dir = R[:, 2]
    geomid = np.array([-1], dtype=np.int32)
    dist = mujoco.mj_ray(w.model, w.data, cam[:3], ray_dir, None, 1, -1, geomid)
    assert 0.5 < dist < 3.0


def _ring_touching(world: W.World, unit: np.ndarray, contact: int, dy: float) -> None:
    """Put the ring at rest against one contact pin, ``dy`` sideways of the seat, on the pin."""
    L = mjcf._R + mjcf._CONTACT_R
    ang = W.CONTACT_ANGLES[contact]
    # centre offset (y, z) from the seat on the circle of radius L about that contact pin
    dz = L * np.sin(ang) - np.sqrt(L**2 - (dy - L * np.cos(ang)) ** 2) - 2e-5
    centre = unit[:3] + W.RING_SEAT + np.array([0.0, dy, dz])
    axis = np.array([1.0, 0.0, 0.0])  # unit at yaw 0: its x is the world x
    R = np.stack([[0.0, 0.0, 1.0], np.cross(axis, [0.0, 0.0, 1.0]), axis], axis=1)
    from scipy.spatial.transform import Rotation

    origin = centre - axis * objects.RING_WIDTH / 2
    world.place({"bearing_ring": np.r_[origin, Rotation.from_matrix(R).as_quat()]})
    pin = world.model.joint("ring_measurement_unit/pin_slide")
    world.data.qpos[pin.qposadr[0]] = dz - 2e-5  # the pin's anvil just under the ring
    world.data.qvel[:] = 0.0
    mujoco.mj_forward(world.model, world.data)


@pytest.mark.parametrize("contact,dy", [(0, 0.003), (0, 0.0015), (1, -0.0015), (1, -0.003)])
def test_a_released_ring_is_pulled_home_onto_both_contacts(contact: int, dy: float) -> None:
    """Thesis 5.2.3: released roughly in place, the spring pulls the ring into its final position.

    The ring starts at rest against one contact, 1.5–3 mm sideways and over 0.3 mm from the other
    (the old model, friction 0.6 and soft contacts, left such a ring 0.4–1.1 mm off); after 1.5 s
    it touches both and the pin.
    """
    from services.sim.scenes import ring_contact_gaps

    world = W.World(("bearing_ring", "ring_measurement_unit"))
    unit = np.array([0.55, 0.15, W.TABLE_Z, 0.0, 0.0, 0.0, 1.0])
    world.place({"ring_measurement_unit": unit})
    _ring_touching(world, unit, contact, dy)
    before = ring_contact_gaps(world, unit)
    other = "ab"[1 - contact]
    assert before[other] > 0.0003, before
    world.settle(1.5)
    after = ring_contact_gaps(world, unit)
    assert max(abs(after["a"]), abs(after["b"])) < 0.0001, after  # both within 0.1 mm
    assert after["depth"] > 0.018, after  # still fully over the contacts
    assert world.contacts_between("bearing_ring", "ring_measurement_unit/pin_tip") > 0
