"""What the reliability tests share: good and bad messages (duck-typed like the converters
read them), goal messages of every kind, the contract every published command must keep
(:class:`Checker`), and the configuration and ROS harness fixtures."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_planner.collision import CollisionWorld
from pls_planner.config import load_config
from pls_planner.robot import UR_JOINTS
from pls_planner.scene import OtherArm, Scene
from pls_planner.sim import scenario as sc

ROOT = Path(__file__).resolve().parent.parent
F = pm.as_factory(None)
GOAL_B = np.array([0.0, -1.4, 1.6, -1.8, -1.571, -1.5])
OUT_OF_LIMITS = np.array([0.0, -1.57, 7.0, -1.57, -1.57, 0.0])
IN_TABLE = np.array([0.0, 0.4, 0.0, -1.57, 0.0, 0.0])
SWEEP = [sc.OtherArmScript(t0_s=0.0, duration_s=8.0).at(t)[0] for t in np.linspace(0.0, 8.0, 9)]


@pytest.fixture(scope="module")
def cfg():
    c = load_config()
    return replace(c, ik=replace(c.ik, restarts=4))  # unreachable poses fail fast


# -- messages, good and bad (duck-typed like the converters read them) -------------------------------
def _js(names, pos, vel=None, stamp_s=0.0):
    sec = int(stamp_s)
    return SimpleNamespace(name=list(names), position=list(pos), velocity=list(vel if vel is not None else []),
                           effort=[], header=SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=int((stamp_s - sec) * 1e9)),
                                                             frame_id=""))


BAD_KINDS = ("nan", "inf", "-inf", "missing", "misnamed", "duplicate", "short", "empty")
GOOD_KINDS = ("good", "extra_joints", "shuffled")


def arm_state(kind, names, q, v=None, stamp_s=0.0, j=0):
    """A joint state of ``kind`` for the arm ``names`` at ``q`` (bad kinds are refused by the
    node; good ones carry the same state in other forms)."""
    names, q = list(names), [float(x) for x in q]
    v = None if v is None else [float(x) for x in v]
    j %= 6
    if kind == "good":
        return _js(names, q, v, stamp_s)
    if kind == "extra_joints":  # another arm's and a gripper's joints in the same message: legitimate
        return _js(names + ["third_" + n for n in UR_JOINTS] + ["finger_joint"], q + [0.3] * 6 + [0.01], None, stamp_s)
    if kind == "shuffled":
        order = list(reversed(range(6)))
        return _js([names[i] for i in order], [q[i] for i in order], None, stamp_s)
    if kind in ("nan", "inf", "-inf"):
        q[j] = {"nan": math.nan, "inf": math.inf, "-inf": -math.inf}[kind]
        return _js(names, q, v, stamp_s)
    if kind == "missing":
        return _js(names[:j] + names[j + 1:], q[:j] + q[j + 1:], None, stamp_s)
    if kind == "misnamed":
        bad = list(names)
        bad[j] = bad[j].replace("_joint", "_jiont")
        return _js(bad + [names[j]], q + [q[j]], None, stamp_s)  # the real one is there too: still refused
    if kind == "duplicate":
        return _js(names + [names[j]], q + [q[j]], None, stamp_s)
    if kind == "short":
        return _js(names, q[:-1], None, stamp_s)
    if kind == "empty":
        return _js([], [], None, stamp_s)
    raise ValueError(kind)


def goal_message(kind, robot):
    """(topic kind 'joints'|'pose', message, expected accepted)."""
    import pinocchio as pin

    def pose(frame, xyz, quat):
        return SimpleNamespace(header=SimpleNamespace(frame_id=frame, stamp=SimpleNamespace(sec=0, nanosec=0)),
                               pose=SimpleNamespace(position=SimpleNamespace(x=xyz[0], y=xyz[1], z=xyz[2]),
                                                    orientation=SimpleNamespace(x=quat[0], y=quat[1], z=quat[2], w=quat[3])))

    T = robot.fk(sc.G_GOAL)
    qt = pin.Quaternion(T[:3, :3])
    quat = [qt.x, qt.y, qt.z, qt.w]
    table = {
        "goal": ("joints", _js(UR_JOINTS, sc.G_GOAL), True),
        "start": ("joints", _js(UR_JOINTS, sc.G_START), True),
        "b": ("joints", _js(UR_JOINTS, GOAL_B), True),
        "limits": ("joints", _js(UR_JOINTS, OUT_OF_LIMITS), False),
        "table": ("joints", _js(UR_JOINTS, IN_TABLE), False),
        "nan": ("joints", _js(UR_JOINTS, [0.0, math.nan, 0, 0, 0, 0]), False),
        "missing": ("joints", _js(UR_JOINTS[:5], sc.G_GOAL[:5]), False),
        "pose": ("pose", pose("base_link", T[:3, 3], quat), True),
        "pose_frame": ("pose", pose("world", T[:3, 3], quat), False),
        "pose_nan": ("pose", pose("base_link", [math.nan, 0.0, 0.3], quat), False),
        "pose_far": ("pose", pose("base_link", [3.0, 0.0, 0.5], [0, 0, 0, 1]), False),
        "pose_zero_quat": ("pose", pose("base_link", T[:3, 3], [0, 0, 0, 0]), False),
    }
    return table[kind]


GOAL_KINDS = ("goal", "start", "b", "limits", "table", "nan", "missing", "pose", "pose_frame", "pose_nan",
              "pose_far", "pose_zero_quat")


# -- the published commands' contract ---------------------------------------------------------------
class Checker:
    """Checks each command a planner publishes: finite, within the joint and velocity limits, at
    rest at its end, starting at the current state, and (segments) collision-free against the
    static scene and the other arm at its latest good state when published."""

    def __init__(self, robot, cfg, tol_rad=0.05, hold_tol_rad=0.05):
        self.robot = robot
        self.cfg = cfg
        self.tol = tol_rad
        self.hold_tol = hold_tol_rad
        self.world = CollisionWorld(robot, Scene((sc.TABLE,), (OtherArm(sc.OTHER_BASE_POSE, tuple(sc.P_RIGHT)),)),
                                    cfg.collision.__class__(padding_m=0.0))
        self.segments = 0
        self.holds = 0

    def check(self, msg, q_now, other_q, q_known=None):
        times, pos, vel = pm.trajectory_points(msg, self.robot.joint_names)
        assert np.all(np.isfinite(times)) and np.all(np.isfinite(pos)) and vel is not None and np.all(np.isfinite(vel))
        assert np.all(pos >= self.robot.lower - 1e-9) and np.all(pos <= self.robot.upper + 1e-9)
        assert np.all(np.abs(vel) <= self.robot.velocity_limits * (1 + 1e-6))
        assert np.allclose(vel[-1], 0.0)
        if len(times) == 1:  # a hold: at the state the planner knows (the latest good one)
            self.holds += 1
            ref = q_known if q_known is not None else q_now
            assert np.max(np.abs(pos[0] - ref)) <= self.hold_tol, (pos[0], ref)
            return
        self.segments += 1
        assert times[0] == 0.0 and np.all(np.diff(times) > 0)
        # from rest, or (planned ahead) moving on from the running segment's state: at the current state either way
        assert np.max(np.abs(pos[0] - q_now)) <= self.tol, (pos[0], q_now)  # starts at the current state
        if other_q is not None:
            self.world.set_other_arm_q(0, other_q)
        ts = np.arange(0.0, times[-1] + 1e-9, 0.01)
        qs = np.stack([np.interp(ts, times, pos[:, j]) for j in range(6)], axis=1)
        assert self.world.valid_batch(qs).all(), "segment collides with the scene at its publication"


@pytest.fixture(scope="module")
def ros():
    from pls_planner.lab.bench.ros.testing import RosHarness

    with RosHarness(threads=4) as h:
        yield h
