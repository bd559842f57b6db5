"""Thousands of good, bad and random messages through :class:`PlannerCore` without ROS
(property-based): the core raises only its typed errors, reports every recent bad input, holds
and recovers, and every command it issues keeps the contract."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import pls_msgs_py as pm
from pls_planner.robot import UR_JOINTS
from pls_planner.sim import scenario as sc
from pls_planner.replan.cycle import ERROR, OK, STALE, WARN, PlannerCore
from pls_planner.replan.inputs import Arm
from pls_planner.sim.follower import TrajectoryFollower
from pls_planner.replan.settings import NodeSettings
from reliability_support import BAD_KINDS, Checker, F, GOAL_B, GOAL_KINDS, GOOD_KINDS, SWEEP, _js, arm_state, cfg, goal_message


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


class NodeSide:
    """The core as the node drives it: goal messages are converted (:mod:`pls_msgs_py.to_core`)
    before the core gets them; everything else is the core's own."""

    def __init__(self, core, robot):
        self._core, self._robot = core, robot

    def submit_goal(self, kind, msg):
        self._core.submit_goal(pm.goal_request(kind, msg, self._robot))

    def __getattr__(self, name):
        return getattr(self._core, name)


class CoreRig:
    """PlannerCore on a fake clock, a simulated arm following what it publishes (through the
    real message builders), states fed as the driver would, and the contract checked."""

    def __init__(self, robot, cfg, **settings):
        self.clock = Clock()
        # the fake clock stands still while the core plans, so a generous wall-clock budget costs
        # no simulated time and keeps the plans (and this rig) independent of machine load
        kw = dict(fallback_rrtconnect=True, fallback_time_limit_s=0.2, plan_budget_s=0.2, max_plan_attempts=2, seed=1)
        kw.update(settings)
        self.core = NodeSide(PlannerCore(robot, cfg, NodeSettings(**kw), (sc.TABLE,), clock=self.clock), robot)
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
        from pls_planner.replan.cycle import Command  # noqa: F401 - the sink gets core Commands

        names = self.robot.joint_names
        if cmd.kind == "hold":
            msg = pm.hold_joint_trajectory(F, cmd.q, names, self.core.settings.hold_time_s)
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
            pm.deliver_joint_state(self.core, Arm.OWN, msg)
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
            pm.deliver_joint_state(self.core, Arm.OTHER, msg)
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
        out = self.core.cycle(self._on_command)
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
