"""Planning while moving, without ROS: the trajectory that takes over from a state ahead on the
running segment continues it, and the line proposer runs as a mode of the cycle."""

from __future__ import annotations

import numpy as np
import pytest

from pls_planner.config import load_config
from pls_planner.replan.cycle import PlannerCore
from pls_planner.replan.cycle_steps import path_after
from pls_planner.replan.segment_plan import LeadIn, splice
from pls_planner.replan.segments import ActiveSegment, SegmentKind
from pls_planner.replan.settings import NodeSettings
from pls_planner.sim import scenario as sc
from pls_planner.sim.closed_loop import SimClock, run_closed_loop_simulated
from pls_planner.trajectory import time_parameterize


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_path_after_gives_the_vertices_past_the_edge_of_a_point():
    path = np.array([[0.0] * 6, [1.0] + [0.0] * 5, [1.0, 1.0] + [0.0] * 4])
    q = np.array([0.5] + [0.0] * 5)
    assert np.allclose(path_after(path, q), path[1:])
    q2 = np.array([1.0, 0.25] + [0.0] * 4)
    assert np.allclose(path_after(path, q2), path[2:])


def test_splice_continues_the_running_segment(robot, cfg):
    path = np.array([sc.G_START, sc.G_GOAL])
    old = time_parameterize(path, robot.velocity_limits, cfg.trajectory)
    seg = ActiveSegment(old, 0.0, sc.G_GOAL, SegmentKind.SUBGOAL, path)
    tau_h = 0.5 * old.duration_s
    q_h, v_h, a_h = old.state(tau_h)
    tail = time_parameterize(np.array([q_h, sc.G_GOAL, sc.G_START]), robot.velocity_limits, cfg.trajectory,
                             start_velocity=v_h, start_acceleration=a_h)
    out = splice(LeadIn(seg, tau_h, q_h[None]), 0.2, tail)
    assert np.all(np.diff(out.times_s) > 0) and out.times_s[0] == 0.0
    assert np.allclose(out.positions[0], old.state(0.2)[0])
    assert np.allclose(out.sample(tau_h - 0.2)[0], q_h, atol=1e-6)  # the takeover, on time
    assert np.isclose(out.duration_s, tau_h - 0.2 + tail.duration_s)
    dv = np.abs(np.diff(out.velocities, axis=0)).max()
    assert dv < 0.2, dv  # no jump in velocity at the takeover (8 ms samples)


def test_line_proposer_is_a_mode_of_the_cycle(robot, cfg):
    core = PlannerCore(robot, cfg, NodeSettings(proposer="line", other_arm_enabled=False, seed=2), (sc.TABLE,),
                       model=None, clock=SimClock(0.0))
    assert core.state.mode == "line" and core.pls is not None
    log = run_closed_loop_simulated(core, sc.G_START, sc.G_GOAL, None, duration_s=20.0)
    out = core.cycle()
    assert core.goal_reached and out.values["mode"] == "line"
    assert log.segments


def test_a_cycle_waiting_at_rest_doubles_its_budget_up_to_the_cap(robot, cfg, monkeypatch):
    """Every plan fails: each cycle's RRTConnect budget doubles from node.plan_budget_s up to
    node.wait_budget_max_s; a new goal starts again from plan_budget_s."""
    from pls_msgs_py import as_factory, deliver_joint_state, joint_state
    from pls_planner.planning import PlanResult, PlanStatus
    from pls_planner.replan import segment_plan

    monkeypatch.setattr(segment_plan, "plan", lambda *a, time_limit_s=None, **k: PlanResult(
        PlanStatus.TIMEOUT, reason="test", time_s=time_limit_s))
    s = NodeSettings(fallback_rrtconnect=True, other_arm_enabled=False, plan_budget_s=0.01, wait_budget_max_s=0.035,
                     max_plan_attempts=1, threat_horizon_s=0.0)
    clock = SimClock(0.0)
    core = PlannerCore(robot, cfg, s, (sc.TABLE,), model=None, clock=clock)
    budgets = []
    for k in range(5):
        deliver_joint_state(core, "own", joint_state(as_factory(None), robot.joint_names, sc.G_START, np.zeros(6),
                                                     stamp_s=clock()), clock())
        if k == 0 or k == 4:
            core.set_goal_q(sc.G_GOAL if k == 0 else sc.G_GOAL * 0.99 + 0.01 * sc.G_START)
        budgets.append(core.cycle().values["plan_budget_s"])
        clock.advance_to(clock() + 0.1)
    assert budgets == pytest.approx([0.01, 0.02, 0.035, 0.035, 0.01])
