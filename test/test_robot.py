"""The UR10e model: FK against an independent DH computation, limits, tf_prefix, inputs."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pls_planner.errors import JointLimitError, ModelFileError, NonFiniteError, ShapeError, UnknownJointError
from pls_planner.robot import UR_JOINTS, Robot

# Nominal UR10e DH (d, a, alpha), standard convention T = Rz(theta) Tz(d) Tx(a) Rx(alpha).
DH = [(0.1807, 0.0, math.pi / 2), (0.0, -0.6127, 0.0), (0.0, -0.57155, 0.0),
      (0.17415, 0.0, math.pi / 2), (0.11985, 0.0, -math.pi / 2), (0.11655, 0.0, 0.0)]


def dh_fk(q: np.ndarray) -> np.ndarray:
    t = np.eye(4)
    for (d, a, alpha), theta in zip(DH, q):
        ct, st, ca, sa = math.cos(theta), math.sin(theta), math.cos(alpha), math.sin(alpha)
        t = t @ np.array([[ct, -st * ca, st * sa, a * ct],
                          [st, ct * ca, -ct * sa, a * st],
                          [0.0, sa, ca, d],
                          [0.0, 0.0, 0.0, 1.0]])
    return t


RZ_PI = np.diag([-1.0, -1.0, 1.0, 1.0])  # base_link is the DH base turned by pi about z


def test_fk_matches_dh_on_random_configurations(robot):
    rng = np.random.default_rng(0)
    for _ in range(200):
        q = rng.uniform(-2 * np.pi, 2 * np.pi, 6)
        np.testing.assert_allclose(robot.fk(q, "tool0"), RZ_PI @ dh_fk(q), atol=1e-9)


def test_fk_batch_equals_single(robot):
    rng = np.random.default_rng(1)
    qs = rng.uniform(-2 * np.pi, 2 * np.pi, (20, 6))
    batch = robot.fk_batch(qs, "wrist_2_link")
    for q, m in zip(qs, batch):
        np.testing.assert_allclose(m, robot.fk(q, "wrist_2_link"), atol=1e-12)


def test_limits_and_names(robot):
    assert robot.joint_names == UR_JOINTS
    np.testing.assert_allclose(robot.lower, -2 * np.pi, atol=1e-6)
    np.testing.assert_allclose(robot.upper, 2 * np.pi, atol=1e-6)
    np.testing.assert_allclose(robot.velocity_limits, [2.094, 2.094, 3.142, 3.142, 3.142, 3.142])


def test_collision_segments_cover_the_offsets(robot):
    # the upper-arm tube runs 0.176 m beside the DH frame plane (the shoulder offset)
    q = np.zeros(6)
    pts = robot.segment_points(q)
    names = [s.name for s in robot.segments]
    tube = pts[names.index("upper_arm_link_1")]
    shoulder = robot.fk(q, "upper_arm_link")[:3, 3]
    lift_axis = robot.fk(q, "upper_arm_link")[:3, 2]
    offsets = (tube - shoulder) @ lift_axis
    np.testing.assert_allclose(offsets, [0.176, 0.176], atol=1e-9)
    assert all(s.radius >= 0.045 for s in robot.segments)


def test_tf_prefix_renames_joints_and_frames():
    r = Robot(tf_prefix="left_")
    assert r.joint_names[0] == "left_shoulder_pan_joint"
    assert r.base_frame == "left_base_link"
    q = np.array([0.3, -1.0, 1.2, 0.1, 0.5, -0.2])
    np.testing.assert_allclose(r.fk(q, "left_tool0"), RZ_PI @ dh_fk(q), atol=1e-9)
    np.testing.assert_allclose(r.fk(q, "tool0"), r.fk(q, "left_tool0"))  # bare names resolve too


def test_check_q_rejects_bad_inputs(robot):
    with pytest.raises(ShapeError):
        robot.check_q([0.0] * 5)
    with pytest.raises(NonFiniteError):
        robot.check_q([0.0, float("nan"), 0, 0, 0, 0])
    with pytest.raises(JointLimitError, match="elbow_joint"):
        robot.check_q([0, 0, 7.0, 0, 0, 0])
    assert robot.check_q([0.1] * 6).shape == (6,)


def test_joint_indices_by_name(robot):
    names = ["other_joint", *reversed(UR_JOINTS)]
    idx = robot.joint_indices(names)
    assert [names[i] for i in idx] == list(UR_JOINTS)
    with pytest.raises(UnknownJointError, match="missing"):
        robot.joint_indices(list(UR_JOINTS[:5]))
    with pytest.raises(UnknownJointError, match="unknown"):
        robot.joint_indices(names, strict=True)


def test_missing_or_corrupt_urdf(tmp_path):
    with pytest.raises(ModelFileError, match="not found"):
        Robot(tmp_path / "nope.urdf")
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ModelFileError):
        Robot(bad)
