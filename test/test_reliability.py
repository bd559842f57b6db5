"""Issue 7, fail safe: bad, stale and random input into the planner, without ROS (thousands of
messages through :class:`PlannerCore`, property-based) and through the real node over DDS
(each input kind: what is published and what ``/diagnostics`` says); faults (the other arm moves
into the running segment), a restart mid-motion, model files, problem files and bags that are
damaged."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pls_msgs_py as pm
from pls_planner.collision import CollisionWorld
from pls_planner.config import load_config
from pls_planner.errors import ModelFileError
from pls_planner.robot import UR_JOINTS
from pls_planner.ros import scenario as sc
from pls_planner.ros.core import ERROR, OK, STALE, WARN, PlannerCore
from pls_planner.ros.follower import TrajectoryFollower
from pls_planner.ros.params import NodeSettings
from pls_planner.scene import OtherArm, Scene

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
        assert np.allclose(vel[0], 0.0)
        assert np.max(np.abs(pos[0] - q_now)) <= self.tol, (pos[0], q_now)  # starts at the current state
        if other_q is not None:
            self.world.set_other_arm_q(0, other_q)
        ts = np.arange(0.0, times[-1] + 1e-9, 0.01)
        qs = np.stack([np.interp(ts, times, pos[:, j]) for j in range(6)], axis=1)
        assert self.world.valid_batch(qs).all(), "segment collides with the scene at its publication"


# -- thousands of messages through PlannerCore (no ROS) ---------------------------------------------
class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


_ADVANCE = st.tuples(st.just("advance"), st.floats(0.005, 0.4))
EVENT = st.one_of(  # time passes most often (the cycle runs at 10 Hz within it)
    _ADVANCE, _ADVANCE, _ADVANCE, _ADVANCE,
    st.tuples(st.just("own"), st.sampled_from(BAD_KINDS + GOOD_KINDS), st.integers(0, 5)),
    st.tuples(st.just("other"), st.sampled_from(BAD_KINDS + GOOD_KINDS), st.integers(0, len(SWEEP) - 1)),
    st.tuples(st.just("goal"), st.sampled_from(GOAL_KINDS + ("goal", "start", "b") * 2)),
    st.tuples(st.just("quiet"), st.sampled_from(("driver", "other_arm")), st.floats(0.05, 1.0)),
)


class CoreRig:
    """PlannerCore on a fake clock, a simulated arm following what it publishes (through the
    real message builders), states fed as the driver would, and the contract checked."""

    def __init__(self, robot, cfg, **settings):
        self.clock = Clock()
        # the fake clock stands still while the core plans, so a generous wall-clock budget costs
        # no simulated time and keeps the plans (and this rig) independent of machine load
        kw = dict(fallback_rrtconnect=True, fallback_time_limit_s=0.2, plan_budget_s=0.2, max_plan_attempts=2, seed=1)
        kw.update(settings)
        self.core = PlannerCore(robot, cfg, NodeSettings(**kw), (sc.TABLE,), clock=self.clock)
        self.core.command_sink = self._on_command
        self.robot = robot
        self.arm = TrajectoryFollower(robot.joint_names, sc.G_START)
        self.checker = Checker(robot, cfg)
        self.other_q = sc.P_RIGHT.copy()
        self.other_good: np.ndarray | None = None
        self.driver_on = True
        self.other_on = True
        self.messages = 0
        self.published = []
        self.next_cycle = math.inf  # advance() runs no cycle until start_cycles()
        self.cycles = 0
        self.quiet_until = {"driver": -math.inf, "other_arm": -math.inf}  # silent for a while

    def start_cycles(self):
        self.next_cycle = self.clock.t

    def _on_command(self, cmd):
        from pls_planner.ros.core import Command  # noqa: F401 - the sink gets core Commands

        names = self.robot.joint_names
        if cmd.kind == "hold":
            msg = pm.hold_trajectory(F, cmd.q, names, self.core.settings.hold_time_s)
        else:
            msg = pm.joint_trajectory(F, cmd.trajectory, names, current=cmd.q)
        q_now = self.arm.state(self.clock.t)[0]
        latest = self.core.own.latest()
        self.checker.check(msg, q_now, self.other_good, None if latest is None else latest[1])
        times, pos, vel = pm.trajectory_points(msg, names)
        assert self.arm.set_trajectory(self.clock.t, names, times, pos, vel) is None
        self.published.append((self.clock.t, len(times)))

    def feed_own(self, kind="good", j=0):
        q, v = self.arm.state(self.clock.t)
        msg = arm_state(kind, self.robot.joint_names, q, v, self.clock.t, j)
        self.messages += 1
        try:
            self.core.on_joint_state(msg)
        except Exception as exc:  # noqa: BLE001 - only the typed errors may come out
            from pls_planner.errors import PlsError

            assert isinstance(exc, PlsError), repr(exc)
            assert kind in BAD_KINDS, (kind, exc)
            return False
        assert kind not in BAD_KINDS, kind
        return True

    def feed_other(self, kind="good", j=0, q=None):
        q = self.other_q if q is None else q
        msg = arm_state(kind, sc.OTHER_JOINTS, q, None, self.clock.t, j)
        self.messages += 1
        try:
            self.core.on_other_joint_state(msg)
        except Exception as exc:  # noqa: BLE001
            from pls_planner.errors import PlsError

            assert isinstance(exc, PlsError), repr(exc)
            assert kind in BAD_KINDS, (kind, exc)
            return
        assert kind not in BAD_KINDS, kind
        self.other_good = np.asarray(q, dtype=float).copy()

    def advance(self, dt, cycles=True):
        """Time passes: the driver's and the other arm's states at 125 Hz (unless quiet), and,
        with ``cycles``, the planner's cycle every ``cycle_period_s``."""
        t_end = self.clock.t + dt
        while self.clock.t < t_end - 1e-12:
            self.clock.t = min(t_end, self.clock.t + 0.008)
            if self.driver_on and self.clock.t >= self.quiet_until["driver"]:
                self.feed_own()
            if self.other_on and self.clock.t >= self.quiet_until["other_arm"]:
                self.feed_other()
            if cycles and self.clock.t >= self.next_cycle:
                self.next_cycle = self.clock.t + self.core.settings.cycle_period_s
                self.cycle()

    def cycle(self):
        self.cycles += 1
        n = len(self.published)
        out = self.core.cycle()
        assert out.level in (OK, WARN, ERROR, STALE) and out.message
        new = self.published[n:]
        if self.core.recent_fault("own") is not None:
            assert out.level == ERROR and "bad joint states" in out.message, out.message
            assert all(k == 1 for _t, k in new), out.message  # holds only
        return out


def test_core_stays_safe_under_random_and_malformed_input(robot, cfg):
    """Thousands of messages: 100 property-based runs of up to 80 events (each ``advance`` feeds
    driver and other-arm states at 125 Hz; bad and good states of both arms, the other arm
    anywhere on its sweep, goals of every kind, the driver or the other arm going quiet). The
    core raises nothing but its typed errors for a bad message, reports every recent bad input
    at ERROR, and every command it issues keeps the contract (:class:`Checker`)."""
    total = {"messages": 0, "segments": 0, "holds": 0, "cycles": 0}

    @settings(max_examples=100, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(events=st.lists(EVENT, min_size=20, max_size=80))
    def run(events):
        rig = CoreRig(robot, cfg)
        rig.advance(0.05)
        rig.start_cycles()
        for ev in events:
            kind = ev[0]
            if kind == "advance":
                rig.advance(ev[1])
            elif kind == "own":
                rig.feed_own(ev[1], ev[2])
            elif kind == "other":
                rig.other_q = SWEEP[ev[2]]
                rig.feed_other(ev[1], ev[2])
            elif kind == "goal":
                topic, msg, _ok = goal_message(ev[1], robot)
                rig.core.submit_goal(topic, msg)
            elif kind == "quiet":
                rig.quiet_until[ev[1]] = rig.clock.t + ev[2]
        rig.cycle()
        total["cycles"] += rig.cycles
        total["messages"] += rig.messages
        total["segments"] += rig.checker.segments
        total["holds"] += rig.checker.holds

    run()
    # thousands of messages (32k here) and enough segments and holds to check (50 and 43-44
    # here, on a quiet and on a loaded machine; with 50 examples they were 4-5 and varied with load)
    assert total["messages"] >= 20000 and total["segments"] >= 20 and total["holds"] >= 20, total


def test_core_recovers_after_bad_and_stale_input(robot, cfg):
    """Every bad input kind: ERROR naming it, a hold of the running segment, no new segment while
    it is recent, then planning resumes by itself; stale states: STALE, then resumes."""
    for kind in BAD_KINDS:
        rig = CoreRig(robot, cfg)
        rig.advance(0.05)
        rig.core.submit_goal("joints", _js(UR_JOINTS, sc.G_GOAL))
        rig.cycle()
        assert rig.published and rig.published[-1][1] > 1  # a segment
        rig.advance(0.2)
        rig.feed_own(kind, 2)
        out = rig.cycle()
        assert out.level == ERROR and "bad joint states on /joint_states" in out.message
        assert rig.published[-1][1] == 1  # held
        for _ in range(3):  # bad messages keep coming among the good ones
            rig.advance(0.1)
            rig.feed_own(kind, 2)
            out = rig.cycle()
            assert out.level == ERROR and rig.published[-1][1] == 1, out.message
        t_bad = rig.clock.t
        while rig.clock.t - t_bad < rig.core.settings.input_fault_hold_s + 0.15:
            rig.advance(0.1)
            out = rig.cycle()
        assert out.level != ERROR, out.message
        assert rig.published[-1][1] > 1, (kind, out.message)  # planning again
    # stale: the driver goes quiet mid-segment
    rig = CoreRig(robot, cfg)
    rig.advance(0.05)
    rig.core.submit_goal("joints", _js(UR_JOINTS, sc.G_GOAL))
    rig.cycle()
    rig.advance(0.2)
    rig.driver_on = False
    rig.advance(0.25)
    out = rig.cycle()
    assert out.level == STALE and "stale" in out.message and rig.published[-1][1] == 1
    rig.driver_on = True
    for _ in range(3):  # the arm, which ran on while unseen, is held where it is measured, then planned from there
        rig.advance(0.1)
        out = rig.cycle()
        assert out.level != STALE, out.message
        if rig.published[-1][1] > 1:
            break
    assert rig.published[-1][1] > 1, out.message


def test_core_plans_from_a_hold_once_settled_and_holds_again_an_arm_that_is_not(robot, cfg):
    """After a hold the core plans only once the measured arm is within start_tolerance_rad of
    the hold ('settling' meanwhile, nothing else published); an arm that ignores the hold (its
    controller runs on) is held again at its measured state after hold_settle_timeout_s."""
    rig = CoreRig(robot, cfg, other_arm_enabled=False)
    rig.advance(0.05)
    rig.core.submit_goal("joints", _js(UR_JOINTS, sc.G_GOAL))
    rig.cycle()
    rig.advance(0.3, cycles=False)  # the arm is at speed on its segment
    ignore = {"on": True}
    follow = rig.arm.set_trajectory
    rig.arm.set_trajectory = lambda *a, **k: None if ignore["on"] else follow(*a, **k)
    rig.driver_on = False  # unseen for a while: STALE, a hold where it was last measured
    rig.advance(0.25, cycles=False)
    n = len(rig.published)
    out = rig.cycle()
    assert out.level == STALE and rig.published[n:] and rig.published[n][1] == 1, out.message
    rig.driver_on = True  # seen again, still running its segment: away from the hold
    t_hold, msgs = rig.clock.t, []
    while rig.clock.t - t_hold < rig.core.settings.hold_settle_timeout_s + 0.25:
        rig.advance(0.1, cycles=False)
        msgs.append((rig.clock.t - t_hold, rig.cycle().message))
    settling = [m for _t, m in msgs if "settling into the hold" in m]
    again = [(t, m) for t, m in msgs if "did not settle into the hold" in m]
    assert settling and again and again[0][0] > rig.core.settings.hold_settle_timeout_s, msgs
    kinds = [k for _t, k in rig.published[n:]]
    assert kinds.count(1) >= 2 and all(k == 1 for k in kinds), kinds  # holds only, never a segment from the hold
    ignore["on"] = False  # the controller follows again: settles, then plans from there
    rig.core.submit_goal("joints", _js(UR_JOINTS, GOAL_B))  # (it ran on to the first goal meanwhile)
    for _ in range(6):
        rig.advance(0.1, cycles=False)
        rig.cycle()
        if rig.published[-1][1] > 1:
            break
    assert rig.published[-1][1] > 1, msgs[-2:]


def test_core_other_arm_stale_hold_or_inflate(robot, cfg):
    for mode in ("hold", "inflate"):
        rig = CoreRig(robot, cfg, other_arm_on_stale=mode, other_arm_timeout_s=0.2)
        rig.advance(0.05)
        rig.other_on = False
        rig.advance(0.3)
        rig.core.submit_goal("joints", _js(UR_JOINTS, sc.G_GOAL))
        out = rig.cycle()
        assert out.level == WARN and "stale" in out.message, out.message
        if mode == "hold":
            assert not rig.published and "holding" in out.message
        else:
            assert rig.published and rig.published[-1][1] > 1 and "more padding" in out.message
            assert float(out.values["other_arm_padding_m"]) == pytest.approx(cfg.collision.padding_m + 0.1)


# -- problem files and bags, damaged --------------------------------------------------------------------
def test_problem_file_with_damaged_records(tmp_path):
    from pls_planner.scene import load_problems

    good = (ROOT / "data" / "problems" / "example.jsonl").read_text().splitlines()[0]
    path = tmp_path / "damaged.jsonl"
    rec = json.loads(good)
    lines = [good.encode(), good.encode()[: len(good) // 2], b"[" * 5000, b"\xff\xfe\x00garbage",
             json.dumps(dict(rec, id="p_inf", start=[1e400] + rec["start"][1:])).encode(), b"[1, 2]",
             json.dumps(dict(rec, id="p_last")).encode()]
    path.write_bytes(b"\n".join(lines) + b"\n")
    problems, errors = load_problems(path)
    assert [p.id for p in problems] == [rec["id"], "p_last"]
    assert [e.line for e in errors] == [2, 3, 4, 5, 6]
    assert all(str(path) in str(e) and f":{e.line}:" in str(e) for e in errors)
    assert "not valid JSON" in errors[0].reason and "RecursionError" in errors[1].reason
    assert "p_inf" in str(errors[3]) and "finite" in str(errors[3])


def _damaged_bags(tmp_path):
    src = ROOT / "test" / "bags" / "two_arm"
    mcap = next(src.glob("*.mcap"))
    data = mcap.read_bytes()
    out = {}
    for name in ("truncated", "corrupt", "no_metadata"):
        d = tmp_path / name
        d.mkdir()
        if name != "no_metadata":
            shutil.copy(src / "metadata.yaml", d)
        b = bytearray(data)
        if name == "truncated":
            b = b[: len(b) // 2]
        if name == "corrupt":
            b[len(b) // 3: len(b) // 3 + 200] = b"\xab" * 200
        (d / mcap.name).write_bytes(bytes(b))
        out[name] = d
    return out


def test_damaged_bags_name_the_file_and_record(tmp_path):
    from pls_planner.ros.bags import BagFileError, raw_messages, read_bag, read_bag_checked

    full = read_bag(ROOT / "test" / "bags" / "two_arm")
    n_full = {k: len(v) for k, v in full.items()}
    bags = _damaged_bags(tmp_path)
    data, errors = read_bag_checked(bags["truncated"])
    assert errors and all(str(bags["truncated"]) in str(e) for e in errors)
    assert any("truncated" in e.reason for e in errors) and "byte" in errors[0].record
    assert 100 < len(data[sc.OTHER_TOPIC]) < n_full[sc.OTHER_TOPIC]  # what came before the cut is read
    times = [t for t, _m in data[sc.OTHER_TOPIC]]
    assert times == sorted(times)
    data, errors = read_bag_checked(bags["corrupt"])
    assert len(errors) >= 1 and errors[0].topic and "message" in errors[0].record
    assert sum(len(v) for v in data.values()) == sum(n_full.values()) - len(errors)  # every other record read
    data, errors = read_bag_checked(bags["no_metadata"])
    assert not errors and {k: len(v) for k, v in data.items()} == n_full
    for name in ("truncated", "corrupt"):
        with pytest.raises(BagFileError, match=str(bags[name])):
            read_bag(bags[name])
    errs = []
    assert raw_messages(tmp_path / "nope", errors=errs) == [] and "cannot open" in errs[0].reason


# -- the real node over DDS -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ros():
    from pls_planner.ros.testing import RosHarness

    with RosHarness(threads=4) as h:
        yield h


from test_node import stack  # noqa: E402,F401 - the same node + driver + other arm stack fixture, on this module's `ros`


def _levels_since(s, t0, words):
    return [(pm.byte_value(d.level), d.message) for _t, d in s.diags_since(t0) if words in d.message]


def _js_msg(names, pos):
    from sensor_msgs.msg import JointState

    return JointState(name=list(names), position=[float(v) for v in pos])


def _bad_rclpy_state(kind, names, q, j=2):
    """The rclpy JointState of ``arm_state(kind)`` (the builders refuse bad values)."""
    m = arm_state(kind, names, q, None, 0.0, j)
    return _js_msg(m.name, m.position)


def test_node_bad_joint_states_error_hold_and_recovery(stack, robot, cfg):
    """Each bad kind on /joint_states among the driver's good states, mid-segment: ERROR with the
    reason, a hold at the measured state, no segment while the fault is recent; the node plans
    again by itself once they stop. Other arms' and a gripper's joints in the message are fine."""
    from sensor_msgs.msg import JointState

    s = stack()
    pub = s.probe.create_publisher(JointState, "/joint_states", 10)
    # a new publisher: wait for DDS discovery, else the first bad messages can be lost
    assert s.ros.wait_for(lambda: pub.get_subscription_count() >= 2, 10.0)  # the node and the probe's collector
    checker = Checker(robot, cfg, hold_tol_rad=0.15)  # a hold lags the moving arm by the state's latency
    words = {"nan": "not finite", "inf": "not finite", "-inf": "not finite", "missing": "missing joint",
             "misnamed": "unknown joint", "duplicate": "appears twice", "short": "position values",
             "empty": "missing joint"}
    goals = [sc.G_GOAL, sc.G_START]
    for k, kind in enumerate(BAD_KINDS):
        t0 = s.send_joint_goal(goals[k % 2])
        seg = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t0) if len(m.points) > 1], 10.0)
        assert seg, [d.message for _t, d in s.diags_since(t0)][-3:]
        t_bad = s.now()
        end = t_bad + 0.4
        while s.now() < end:  # 40 Hz of bad messages for 0.4 s
            pub.publish(_bad_rclpy_state(kind, UR_JOINTS, _sim_q(s)))
            time.sleep(0.025)
        t_stop = s.now()
        err = _levels_since(s, t_bad, "bad joint states on /joint_states")
        assert err and all(lv == pm.ERROR for lv, _m in err), err[:2]
        assert words[kind] in err[0][1], (kind, err[0][1])
        during = [(t, m) for t, m in s.traj.since(t_bad) if t <= t_stop]
        assert during and all(len(m.points) == 1 for _t, m in during), kind  # held, nothing planned
        # recovers: not ERROR any more, and the goal is planned again from where it stopped
        again = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t_stop + 0.3) if len(m.points) > 1], 10.0)
        assert again, (kind, [d.message for _t, d in s.diags_since(t_stop)][-3:])
        for t, m in [*during, *again]:
            checker.check(m, _sim_q_at(s, t), sc.P_RIGHT, _sim_q_at(s, t))
        assert s.ros.wait_for(lambda: s.succeeded_since(t_stop), 15.0)
        assert pm.byte_value(s.diag.last().status[0].level) == pm.OK
    # legitimate: other arms' and a gripper's joints in our message
    t0 = s.now()
    for _ in range(10):
        pub.publish(_bad_rclpy_state("extra_joints", UR_JOINTS, _sim_q(s)))
        time.sleep(0.02)
    s.ros.wait_for(lambda: False, 0.3)
    assert not _levels_since(s, t0, "bad joint states")
    assert s.node.cycle_errors == 0


def _driver_states(s):
    """(receipt time, q) of the simulated driver's states on /joint_states (the tests' own bad
    messages on that topic left out: the driver stamps its states, the tests do not)."""
    return [(t, pm.joint_state_to_q(m, UR_JOINTS)) for t, m in s.states.items if m.header.stamp.sec != 0]


def _sim_q(s):
    for _t, m in reversed(s.states.items):
        if m.header.stamp.sec != 0:
            return pm.joint_state_to_q(m, UR_JOINTS)
    raise AssertionError("no driver state yet")


def _sim_q_at(s, t):
    best = None
    for tr, q in _driver_states(s):
        if tr <= t:
            best = q
    return best


def test_node_stale_joint_states_report_stale_and_recover(ros, stack):
    """The driver stops mid-segment: STALE (level 3) after node.joint_state_timeout_s with a hold;
    a driver back at the arm's state: planning resumes by itself."""
    from rclpy.parameter import Parameter

    from pls_planner.ros.sim import SimDriver

    s = stack()
    t0 = s.send_joint_goal(sc.G_GOAL)
    assert s.ros.wait_for(lambda: s.states.since(t0 + 0.3) and s.traj.since(t0), 10.0)
    ros.remove(s.sim)
    t_off = s.now()
    q_last = _sim_q(s)  # where the driver stopped
    stale = s.ros.wait_for(lambda: _levels_since(s, t_off, "stale"), 5.0)
    assert stale and stale[0][0] == pm.STALE, stale
    assert "joint states on /joint_states are stale" in stale[0][1]
    held = s.ros.wait_for(lambda: [m for _t, m in s.traj.since(t_off) if len(m.points) == 1], 3.0)
    assert held and not [m for _t, m in s.traj.since(t_off) if len(m.points) > 1]
    s.sim = ros.add(SimDriver(parameter_overrides=[Parameter("initial_positions", value=[float(v) for v in q_last])],
                              context=ros.context))
    t_on = s.now()
    again = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t_on) if len(m.points) > 1], 10.0)
    assert again, [d.message for _t, d in s.diags_since(t_on)][-3:]
    _times, pos, _vel = pm.trajectory_points(again[0][1], UR_JOINTS)
    assert np.max(np.abs(pos[0] - q_last)) < 0.05  # from where the arm stood
    assert s.ros.wait_for(lambda: s.succeeded_since(t_on), 15.0)


@pytest.mark.parametrize("policy", ["keep", "hold"])
def test_node_rejected_goal_keep_or_hold(stack, robot, policy):
    """Bad goals while a segment runs: one log line and an ERROR diagnostic each; with keep the
    segment and the goal carry on, with hold the arm is held and the goal dropped."""
    s = stack(overrides=[("node.on_rejected_goal", policy)])
    t0 = s.send_joint_goal(sc.G_GOAL)
    assert s.ros.wait_for(lambda: s.traj.since(t0), 10.0)
    t_bad = s.now()
    kinds = ["limits", "table", "nan", "pose_frame", "pose_nan", "pose_far"]
    from geometry_msgs.msg import PoseStamped

    for seq, kind in enumerate(kinds, start=2):
        topic, m, ok = goal_message(kind, robot)
        assert not ok
        if topic == "joints":
            s.goal_joints.publish(_js_msg(m.name, m.position))
        else:
            p = PoseStamped()
            p.header.frame_id = m.header.frame_id
            p.pose.position.x, p.pose.position.y, p.pose.position.z = (float(m.pose.position.x), float(m.pose.position.y),
                                                                        float(m.pose.position.z))
            o = m.pose.orientation
            p.pose.orientation.x, p.pose.orientation.y, p.pose.orientation.z, p.pose.orientation.w = map(float, (o.x, o.y, o.z, o.w))
            s.goal_pose.publish(p)
        d = s.ros.wait_for(lambda: _levels_since(s, t_bad, f"goal {seq} rejected"), 5.0)
        assert d and d[0][0] == pm.ERROR, (kind, d)
        if policy == "hold":
            break
    if policy == "keep":
        assert not [m for _t, m in s.traj.since(t_bad) if len(m.points) == 1]  # never held
        assert s.ros.wait_for(lambda: s.succeeded_since(t_bad), 15.0)
        assert np.allclose(_sim_q(s), sc.G_GOAL, atol=0.011)
    else:
        held = s.ros.wait_for(lambda: [m for _t, m in s.traj.since(t_bad) if len(m.points) == 1], 3.0)
        assert held and len([m for _t, m in s.traj.since(t_bad)]) == 1  # one hold, nothing after
        s.ros.wait_for(lambda: False, 0.5)
        assert len(s.traj.since(t_bad)) == 1
        assert s.node.core.goal is None
        last = s.diag.last().status[0]
        assert pm.byte_value(last.level) == pm.ERROR and "rejected" in last.message
        assert not np.allclose(_sim_q(s), sc.G_GOAL, atol=0.05)


@pytest.mark.parametrize("mode", ["hold", "inflate"])
def test_node_other_arm_stale(stack, robot, cfg, mode):
    """The other arm's states stop mid-segment: hold, or plan on against its last state with more
    padding, with a WARN; bad other-arm states are reported at ERROR."""
    silent = {"on": False}

    def other(t):
        return None if silent["on"] else sc.P_RIGHT

    s = stack(other=other, overrides=[("node.other_arm.on_stale", mode), ("node.other_arm.stale_padding_m", 0.08)])
    t0 = s.send_joint_goal(sc.G_GOAL)
    assert s.ros.wait_for(lambda: s.traj.since(t0), 10.0)
    silent["on"] = True
    t_off = s.now()
    warn = s.ros.wait_for(lambda: _levels_since(s, t_off, "other arm's joint states are stale"), 5.0)
    assert warn and warn[0][0] == pm.WARN, warn
    if mode == "hold":
        assert s.ros.wait_for(lambda: [m for _t, m in s.traj.since(t_off) if len(m.points) == 1], 3.0)
        s.ros.wait_for(lambda: False, 0.5)
        assert not [m for _t, m in s.traj.since(t_off) if len(m.points) > 1]
    else:
        assert "more padding" in warn[0][1]
        assert s.ros.wait_for(lambda: s.succeeded_since(t_off), 15.0)
        vals = [pm.diagnostic_values(d) for _t, d in s.diags_since(t_off)]
        assert any(float(v.get("other_arm_padding_m", 0)) == pytest.approx(cfg.collision.padding_m + 0.08) for v in vals)
    # bad other-arm states: ERROR naming them
    silent["on"] = False
    t_bad = s.now()
    for _ in range(5):
        s.other_pub.publish(_bad_rclpy_state("nan", sc.OTHER_JOINTS, sc.P_RIGHT))
        time.sleep(0.02)
    err = s.ros.wait_for(lambda: _levels_since(s, t_bad, "bad other arm joint states"), 3.0)
    assert err and err[0][0] == pm.ERROR and "not finite" in err[0][1]
    assert s.node.cycle_errors == 0


GOAL_BLOCKER = np.array([0.6, -0.4, 0.67, -2.2, -1.57, 0.0])  # the other arm standing where our goal is


def test_node_plan_failure_holds_and_retries(stack, robot, cfg):
    """No plan can succeed (the other arm stands on the goal; each plan is also cut to the
    smallest budget): nothing is published, WARN 'no collision-free segment' every cycle (it
    retries); once the arm leaves, a checked segment is published."""
    where = {"q": GOAL_BLOCKER}
    s = stack(other=lambda t: where["q"], overrides=[("node.fallback_time_limit_s", 0.005)])
    t0 = s.send_joint_goal(sc.G_GOAL)
    fails = s.ros.wait_for(lambda: len(_levels_since(s, t0, "no collision-free segment")) >= 4, 10.0)
    assert fails, [d.message for _t, d in s.diags_since(t0)][-3:]
    assert all(lv == pm.WARN for lv, _m in _levels_since(s, t0, "no collision-free segment"))
    status = {pm.diagnostic_values(d)["goal_status"] for _t, d in s.diags_since(t0)}
    assert any("goal 1 accepted" in g and "blocked by the other arm" in g for g in status), status
    assert not s.traj.since(t0)
    t_free = s.now()
    where["q"] = sc.P_RIGHT
    got = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t0) if len(m.points) > 1], 15.0)
    assert got, [d.message for _t, d in s.diags_since(t_free)][-3:]
    assert got[0][0] > t_free
    Checker(robot, cfg).check(got[0][1], _sim_q_at(s, got[0][0]), sc.P_RIGHT)


def p_at(pan):
    q = sc.P_RIGHT.copy()
    q[0] = pan
    return q


def test_node_other_arm_jumps_into_the_running_segment(stack, robot, cfg):
    """Fault: once our first segment runs (triggered by it), the other arm is suddenly in its
    path (its state jumps there): the first cycle that sees it publishes a hold, then the node
    plans a new segment around it; our arm never touches it."""
    from test_node import _assert_no_contact, _assert_segments_avoid_other, _first_segment_trigger

    holder = {}
    t0 = _first_segment_trigger(holder)
    blocking = p_at(-0.2)

    def other(t):
        start = t0()
        return sc.P_RIGHT if start is None or t < start + 0.15 else blocking

    s = stack(other=other)
    holder["stack"] = s
    t_goal = s.send_joint_goal(sc.G_GOAL)
    assert s.ros.wait_for(t0, 10.0)
    hold = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t0()) if len(m.points) == 1], 5.0)
    assert hold, [d.message for _t, d in s.diags_since(t_goal)]
    # within one cycle: the first cycle reporting the other arm at its new place holds
    seen = s.ros.wait_for(lambda: [d for _t, d in s.diags_since(t0())
                                   if "other_arm_q" in pm.diagnostic_values(d)
                                   and float(pm.diagnostic_values(d)["other_arm_q"].strip("[]").split(",")[0]) < 0.0], 5.0)
    assert seen, [d.message for _t, d in s.diags_since(t0())]
    assert "hold" in pm.diagnostic_values(seen[0])["commands"], (seen[0].message, pm.diagnostic_values(seen[0]))
    assert "predicted collision" in seen[0].message and pm.byte_value(seen[0].level) == pm.WARN
    new = s.ros.wait_for(lambda: [m for t, m in s.traj.since(hold[0][0] + 1e-6) if len(m.points) > 1], 15.0)
    assert new, [d.message for _t, d in s.diags_since(hold[0][0])][-3:]
    s.ros.wait_for(lambda: False, 1.0)
    _assert_segments_avoid_other(s, robot, cfg, t_goal)
    _assert_no_contact(s, robot, t_goal)


def test_node_restart_mid_motion_resumes_from_the_measured_state(ros, robot, cfg):
    """The node (its own process) is killed with SIGKILL while the arm runs a slow segment; the
    controller finishes nothing new; a new node started mid-motion holds at the measured state
    first, then plans from where the arm stopped, and reaches the goal."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pls_planner.ros.node import PlsPlannerNode
    from pls_planner.ros.sim import SimDriver
    from pls_planner.ros.testing import Collector

    n_err = len(ros.errors)
    sim = ros.add(SimDriver(context=ros.context))
    probe = ros.node("restart_probe")
    traj = Collector(probe, JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory")
    diag = Collector(probe, DiagnosticArray, "/diagnostics")
    states = Collector(probe, JointState, "/joint_states", reliable=False, depth=500)
    goal_pub = probe.create_publisher(JointState, "/pls_planner/goal_joints", 10)
    slow = [("node.fallback_rrtconnect", True), ("node.other_arm.enabled", False), ("trajectory.velocity_scale", 0.15)]
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    args = [sys.executable, "-m", "pls_planner.ros.node", "--ros-args"]
    for k, v in slow:
        args += ["-p", f"{k}:={str(v).lower() if isinstance(v, bool) else v}"]
    proc = subprocess.Popen(args, cwd=str(ROOT), env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    node = None
    try:
        assert ros.wait_for(lambda: goal_pub.get_subscription_count() > 0 and diag.messages(), 60.0)
        t_goal = probe.get_clock().now().nanoseconds * 1e-9
        goal_pub.publish(pm.joint_state(F, UR_JOINTS, sc.G_GOAL))
        first = ros.wait_for(lambda: [(t, m) for t, m in traj.since(t_goal) if len(m.points) > 1], 20.0)
        assert first
        def speed():
            return float(np.max(np.abs(np.asarray(states.last().velocity, dtype=float))))

        def travelled():
            return float(np.max(np.abs(pm.joint_state_to_q(states.last(), UR_JOINTS) - sc.G_START)))

        # at cruise speed and well away from the start (the check below tells the two apart)
        assert ros.wait_for(lambda: speed() > 0.15 and travelled() > 0.15, 10.0)
        proc.send_signal(signal.SIGKILL)
        proc.wait(10.0)
        t_kill = probe.get_clock().now().nanoseconds * 1e-9
        q_kill = pm.joint_state_to_q(states.last(), UR_JOINTS)
        node = ros.add(PlsPlannerNode(parameter_overrides=[Parameter(k, value=v) for k, v in slow], context=ros.context))
        t_new = probe.get_clock().now().nanoseconds * 1e-9
        q_new = pm.joint_state_to_q(states.last(), UR_JOINTS)
        assert speed() > 0.1 and np.max(np.abs(q_new - sc.G_GOAL)) > 0.1, (speed(), q_new - q_kill)  # still moving
        goal_pub.publish(pm.joint_state(F, UR_JOINTS, sc.G_GOAL))
        seg = ros.wait_for(lambda: [(t, m) for t, m in traj.since(t_new) if len(m.points) > 1], 20.0)
        assert seg, [d.status[0].message for d in diag.messages()][-4:]
        after = [(t, m) for t, m in traj.since(t_new)]
        dbg = [(round(t - t_new, 3), len(m.points), np.asarray(m.points[0].positions).round(3)[0]) for t, m in after] + \
            [(round(t - t_new, 3), d.status[0].message[:90]) for t, d in diag.since(t_new)]
        assert len(after[0][1].points) == 1, dbg  # the new node first stopped the arm where it measured it
        holds = [m for t, m in after if t < seg[0][0]]
        assert holds and all(len(m.points) == 1 for m in holds), dbg
        q_hold = np.asarray(holds[-1].points[0].positions, dtype=float)  # (held again if it had not settled)
        assert min(np.max(np.abs(q - q_hold)) for _t, q in ((t, pm.joint_state_to_q(m, UR_JOINTS))
                                                              for t, m in states.since(t_new))) < 0.02, dbg
        _t, pos, _v = pm.trajectory_points(seg[0][1], UR_JOINTS)
        assert np.allclose(pos[0], q_hold) and not np.allclose(pos[0], sc.G_START, atol=0.05), dbg
        Checker(robot, cfg).check(seg[0][1], _q_at(states, seg[0][0]), None)
        assert ros.wait_for(lambda: np.allclose(pm.joint_state_to_q(states.last(), UR_JOINTS), sc.G_GOAL, atol=0.011), 30.0)
        assert node.cycle_errors == 0 and not ros.errors[n_err:] and t_kill < t_new
    finally:
        if proc.poll() is None:
            proc.kill()
        for n in (node, sim, probe):
            if n is not None:
                ros.remove(n)


def _q_at(states, t):
    best = None
    for tr, m in states.items:
        if tr <= t:
            best = m
    return pm.joint_state_to_q(best, UR_JOINTS)


def _model_dirs(tmp_path):
    src = ROOT / "models" / "pls_v0"
    out = {"missing": tmp_path / "missing"}
    corrupt = tmp_path / "corrupt"
    shutil.copytree(src, corrupt)
    w = corrupt / "weights.pt"
    w.write_bytes(w.read_bytes()[: w.stat().st_size // 2])
    out["corrupt"] = corrupt
    other = tmp_path / "other_robot"
    shutil.copytree(src, other, ignore=shutil.ignore_patterns("weights.pt"))
    meta = json.loads((other / "model.json").read_text())
    meta["robot"]["name"] = "ur5e"
    (other / "model.json").write_text(json.dumps(meta))
    out["other_robot"] = other
    return out


def test_node_model_files_fallback_or_clear_error(ros, tmp_path):
    from rclpy.parameter import Parameter

    from pls_planner.ros.node import PlsPlannerNode

    dirs = _model_dirs(tmp_path)
    words = {"missing": "no such directory", "corrupt": "sha256", "other_robot": "trained for robot 'ur5e'"}
    for name, d in dirs.items():
        node = PlsPlannerNode(parameter_overrides=[Parameter("pls.model_dir", value=str(d))], context=ros.context)
        try:
            assert node.core.pls is None and node.core.model is None  # range-shaped RRTConnect, with a WARN
        finally:
            node.destroy_node()
        with pytest.raises(ModelFileError, match=words[name]) as info:
            PlsPlannerNode(parameter_overrides=[Parameter("pls.model_dir", value=str(d)),
                                                Parameter("node.model_fallback", value=False)], context=ros.context)
        assert str(d) in str(info.value)
    # the console script: exit status 2 and one clear line
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-m", "pls_planner.ros.node", "--ros-args", "-p",
                          f"pls.model_dir:={dirs['corrupt']}", "-p", "node.model_fallback:=false"],
                         cwd=str(ROOT), env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr[-2000:]
    lines = [ln for ln in (out.stdout + out.stderr).splitlines() if ln.strip()]
    fatal = [ln for ln in lines if "FATAL" in ln]
    assert len(fatal) == 1 and "sha256" in fatal[0] and "Traceback" not in out.stderr, lines


def test_node_rejects_every_invalid_parameter_and_keeps_the_old_value(stack):
    """Every node.* parameter: a value out of its range, of another type, off its choices, or a
    change of a read-only one, is refused with a reason and the old value stays."""
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    from pls_planner.ros.params import NODE_PARAMS

    s = stack()
    client = AsyncParameterClient(s.probe, "pls_planner")
    assert client.wait_for_services(5.0)
    cases = []
    for spec in NODE_PARAMS:
        if spec.read_only:
            v = spec.default
            if spec.kind == "bool":
                v = not v
            elif spec.kind == "string":
                v = "/changed"
            elif spec.kind in ("double_array",):
                v = [0.0] * 7
            elif spec.kind == "string_array":
                v = ["x"]
            cases.append((spec.name, v, "read-only"))
            continue
        if spec.kind in ("double", "integer") and spec.low is not None:
            d = 1 if spec.kind == "integer" else 1e-3
            cases.append((spec.name, type(spec.default)(spec.low - d if spec.kind == "integer" else spec.low - d), "minimum"))
            cases.append((spec.name, type(spec.default)(spec.high + d), "maximum"))
            cases.append((spec.name, "fast", ""))
        if spec.kind == "double":
            cases.append((spec.name, math.nan, ""))
        if spec.choices:
            cases.append((spec.name, "sometimes", "not one of"))
        if spec.kind == "bool":
            cases.append((spec.name, 3, ""))
    before = {}
    fut = client.get_parameters([p.name for p in NODE_PARAMS])
    assert s.ros.wait_for(fut.done, 5.0)
    for p, v in zip(NODE_PARAMS, fut.result().values):
        before[p.name] = v
    for name, value, why in cases:
        fut = client.set_parameters([Parameter(name, value=value)])
        assert s.ros.wait_for(fut.done, 5.0)
        r = fut.result().results[0]
        assert not r.successful, (name, value)
        # the reason names the parameter and says why (rclpy's own range and type checks, or ours)
        assert r.reason and (name in r.reason or r.reason.startswith("Wrong parameter type")), (name, value, r.reason)
        assert why in r.reason or "out of range" in r.reason, (name, value, r.reason)
    fut = client.get_parameters([p.name for p in NODE_PARAMS])
    assert s.ros.wait_for(fut.done, 5.0)
    for p, v in zip(NODE_PARAMS, fut.result().values):
        assert v == before[p.name], p.name
    assert len(cases) >= 60
    assert not s.node._dirty  # nothing was applied


def test_node_random_and_malformed_messages_over_dds(stack, robot, cfg):
    """A few hundred random messages over DDS -- own and other-arm states of every kind among the
    driver's, goals of every kind -- into the real node: it stays alive and every trajectory it
    publishes keeps the contract."""
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    s = stack()
    pub = s.probe.create_publisher(JointState, "/joint_states", 10)
    rng = np.random.default_rng(7)
    sent = 0
    t0 = s.now()
    kinds = BAD_KINDS + GOOD_KINDS
    while sent < 300:
        r = rng.random()
        if r < 0.55:
            pub.publish(_bad_rclpy_state(kinds[rng.integers(len(kinds))], UR_JOINTS, _sim_q(s), int(rng.integers(6))))
        elif r < 0.8:
            q = sc.P_RIGHT  # where the other arm stands (its position is fuzzed in the core test)
            s.other_pub.publish(_bad_rclpy_state(kinds[rng.integers(len(kinds))], sc.OTHER_JOINTS, q, int(rng.integers(6))))
        else:
            topic, m, _ok = goal_message(GOAL_KINDS[rng.integers(len(GOAL_KINDS))], robot)
            if topic == "joints":
                s.goal_joints.publish(_js_msg(m.name, m.position))
            else:
                p = PoseStamped()
                p.header.frame_id = m.header.frame_id
                vals = [m.pose.position.x, m.pose.position.y, m.pose.position.z, m.pose.orientation.x,
                        m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w]
                (p.pose.position.x, p.pose.position.y, p.pose.position.z, p.pose.orientation.x, p.pose.orientation.y,
                 p.pose.orientation.z, p.pose.orientation.w) = map(float, vals)
                s.goal_pose.publish(p)
        sent += 1
        time.sleep(0.012)
    s.ros.wait_for(lambda: False, 1.0)
    t_end = s.now()
    assert s.node.cycle_errors == 0 and s.node.core.stats["bad_inputs"] > 50
    diags = s.diags_since(t0)
    assert len(diags) >= 0.5 * (t_end - t0) / 0.1  # alive: it kept cycling
    checker = Checker(robot, cfg, tol_rad=0.05, hold_tol_rad=0.15)
    for t, m in s.traj.since(t0):
        checker.check(m, _sim_q_at(s, t), None, _sim_q_at(s, t))
    assert checker.segments + checker.holds == len(s.traj.since(t0))


def test_player_leaves_out_the_damaged_records_and_plays_the_rest(ros, tmp_path):
    """A truncated and a corrupt bag replayed: each bad record named (file and record), the
    readable ones published, in order, with their timing (4x faster here)."""
    from sensor_msgs.msg import JointState

    from pls_planner.ros.bags import BagPlayer, read_bag_checked
    from pls_planner.ros.testing import Collector

    bags = _damaged_bags(tmp_path)
    node = ros.node("damaged_player")
    sink = ros.node("damaged_sink")
    got = Collector(sink, JointState, "/replayed/other", depth=1000)
    try:
        for name in ("truncated", "corrupt"):
            readable, errors = read_bag_checked(bags[name], [sc.OTHER_TOPIC])
            player = BagPlayer(node, bags[name], [sc.OTHER_TOPIC], remap={sc.OTHER_TOPIC: "/replayed/other"}, rate=4.0)
            assert player.errors and all(str(bags[name]) in str(e) for e in player.errors)
            assert len(player.messages) == len(readable[sc.OTHER_TOPIC])
            assert player.wait_for_subscribers(5.0)
            n0 = len(got)
            player.play()
            assert ros.wait_for(lambda: len(got) - n0 == len(player.messages), 5.0), (len(got) - n0, len(player.messages))
            pans = [pm.joint_state_to_q(m, UR_JOINTS, "other_")[0] for m in got.messages()[n0:]]
            assert np.all(np.diff(pans) <= 1e-12)  # the bag's order (the sweep only goes one way)
    finally:
        ros.remove(node)
        ros.remove(sink)
