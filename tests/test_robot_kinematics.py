"""Arc Mate 100iB kinematics against hand-computed geometry and an FK/IK round trip."""

import numpy as np
import pytest

from assys.robot.kinematics import ARC_MATE_100IB_LIMITS, ArmKinematics, UnreachableError, link_segments
from assys.transforms import matrix_from_pose


@pytest.fixture(scope="module")
def arm():
    return ArmKinematics()


def test_zero_pose_matches_published_geometry(arm):
    # ROS-Industrial M-6iB: x = 0.150 + 0.615 + 0.100 m, z = 0.450 + 0.600 + 0.100 m.
    flange = arm.world_from_flange(np.zeros(6))
    np.testing.assert_allclose(flange[:3, 3], [865.0, 0.0, 1150.0], atol=1e-9)
    np.testing.assert_allclose(flange[:3, 2], [1.0, 0.0, 0.0], atol=1e-12)  # tool z out of the flange
    np.testing.assert_allclose(arm.world_from_tool(np.zeros(6))[:3, 3], [965.0, 0.0, 1150.0], atol=1e-9)


def test_hand_computed_poses(arm):
    np.testing.assert_allclose(arm.world_from_tool([90, 0, 0, 0, 0, 0])[:3, 3], [0.0, 965.0, 1150.0], atol=1e-9)
    # J2 = 90: upper arm forward to x = 750, z = 450; J3 offset 100 forward, forearm 615 down,
    # flange 100 and tool 100 further down.
    np.testing.assert_allclose(arm.world_from_tool([0, 90, 0, 0, 0, 0])[:3, 3], [850.0, 0.0, -365.0], atol=1e-9)
    # J5 = -90 turns the tool straight down: W, P, R = 180, 0, 0.
    down = arm.world_from_tool([0, 0, 0, 0, -90, 0])
    np.testing.assert_allclose(down[:3, :3], matrix_from_pose([0, 0, 0, 180, 0, 0])[:3, :3], atol=1e-12)
    np.testing.assert_allclose(down[:3, 3], [765.0, 0.0, 950.0], atol=1e-9)


def test_round_trip_random_reachable_poses(arm):
    rng = np.random.default_rng(5)
    worst_mm, worst_rot = 0.0, 0.0
    for _ in range(400):
        joints = rng.uniform(ARC_MATE_100IB_LIMITS.lower_deg, ARC_MATE_100IB_LIMITS.upper_deg)
        target = arm.world_from_tool(joints)
        solution = arm.inverse(arm.forward(joints), seed_deg=rng.uniform(-30, 30, 6))
        assert ARC_MATE_100IB_LIMITS.contains(solution)
        reached = arm.world_from_tool(solution)
        worst_mm = max(worst_mm, np.linalg.norm(reached[:3, 3] - target[:3, 3]))
        worst_rot = max(worst_rot, np.abs(reached[:3, :3] - target[:3, :3]).max())
    assert worst_mm <= 0.01
    assert worst_rot <= 1e-6


def test_seeded_inverse_returns_the_seed_configuration(arm):
    joints = np.array([20.0, 30.0, -40.0, 50.0, -60.0, 70.0])
    np.testing.assert_allclose(arm.inverse(arm.forward(joints), seed_deg=joints), joints, atol=1e-6)


def test_every_solution_reaches_the_pose(arm):
    pose = arm.forward([10.0, 20.0, -30.0, 40.0, 50.0, 60.0])
    solutions = arm.all_solutions(pose)
    assert len(solutions) >= 4  # front/back x elbow x wrist flip, minus limit violations
    for joints in solutions:
        np.testing.assert_allclose(arm.world_from_tool(joints), matrix_from_pose(pose), atol=1e-6)


@pytest.mark.parametrize(
    "pose",
    [
        [2500.0, 0.0, 500.0, 180.0, 0.0, 0.0],  # beyond the ~1.4 m reach
        [0.0, 0.0, 3000.0, 0.0, 0.0, 0.0],
    ],
)
def test_unreachable_poses_raise(arm, pose):
    assert not arm.is_reachable(pose)
    with pytest.raises(UnreachableError, match="outside the reach"):
        arm.inverse(pose)


def test_joint_limits_exclude_solutions():
    # J1 limited to +-10 deg: a target at 90 deg azimuth needs J1 = 90 (or -90 from behind).
    narrow = ArmKinematics(
        limits=ARC_MATE_100IB_LIMITS.__class__(
            [-10, -90, -170, -190, -140, -360], [10, 160, 170, 190, 140, 360], ARC_MATE_100IB_LIMITS.max_speed_deg_s
        )
    )
    pose = ArmKinematics().forward([90, 0, 0, 0, -90, 0])
    with pytest.raises(UnreachableError):
        narrow.inverse(pose)


def test_configurable_tool():
    long_tool = ArmKinematics(flange_from_tool_pose=[0, 0, 250, 0, 0, 0])
    np.testing.assert_allclose(long_tool.forward(np.zeros(6))[:3], [1115.0, 0.0, 1150.0], atol=1e-9)


def test_bad_joint_input_is_named(arm):
    with pytest.raises(ValueError, match="6 values"):
        arm.forward([0, 0, 0])
    with pytest.raises(ValueError, match="non-finite"):
        arm.forward([0, 0, np.nan, 0, 0, 0])


def test_link_segments_at_zero():
    segments = link_segments(np.zeros(6))
    expected = [
        ([0, 0, 0], [0, 0, 450]),
        ([0, 0, 450], [150, 0, 450]),
        ([150, 0, 450], [150, 0, 1050]),
        ([150, 0, 1050], [150, 0, 1150]),
        ([150, 0, 1150], [765, 0, 1150]),
        ([765, 0, 1150], [865, 0, 1150]),
        ([865, 0, 1150], [965, 0, 1150]),
    ]
    assert len(segments) == len(expected)
    for (p0, p1, radius), (e0, e1) in zip(segments, expected):
        np.testing.assert_allclose(p0, e0, atol=1e-9)
        np.testing.assert_allclose(p1, e1, atol=1e-9)
        assert radius > 0
