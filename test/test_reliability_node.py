"""Bad, stale and random input into the real node over DDS: for each input kind, what the
node publishes and what ``/diagnostics`` says; the other arm moving into the running segment."""

from __future__ import annotations

import time

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_planner.robot import UR_JOINTS
from pls_planner.sim import scenario as sc
from reliability_support import BAD_KINDS, Checker, GOAL_KINDS, GOOD_KINDS, arm_state, cfg, goal_message, ros
from test_node import stack  # noqa: F401 - the node + driver + other arm stack fixture, on this module's `ros`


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
