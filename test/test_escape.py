"""The escape (no DDS): when staying put is predicted to be hit by the other arm (which never
yields) and no retreat to an earlier rest state works, PlannerCore moves out of its way.

The scenario: our arm rests at Q_REST, reaching to the middle of the table; the other arm's
scripted sweep (shoulder pan +1.2 -> -1.2 rad in 4 s, wrist low over the table) runs straight
through it (contact from about 2.0 s to 2.36 s). At T = 1.5 s the core gets a goal next to Q_REST
(only the last wrist joint turned): every segment to it ends where the other arm is about to be,
staying is predicted to be hit within the threat horizon and the fresh core has no earlier rest
state to retreat to. The ground truth is the other arm's actual scripted motion, checked densely
(no padding) with the closed-loop evaluation helpers.
"""

from __future__ import annotations

import numpy as np
import pytest

from pls_msgs_py import as_factory, deliver_joint_state, joint_state
from pls_planner.config import load_config
from pls_planner.sim import scenario as sc
from pls_planner.sim.closed_loop import SimClock, check_segments_against, collisions_over_time
from pls_planner.replan.cycle import WARN, PlannerCore
from pls_planner.replan.inputs import Arm
from pls_planner.replan.settings import NODE_PARAMS, NodeSettings

SCRIPT = sc.OtherArmScript(t0_s=0.0, duration_s=4.0)
Q_REST = sc.G_START.copy()
Q_REST[0] = -0.2  # tool at [0.78, 0.02, 0.25]: in the other arm's sweep
T = 1.5  # the cycle's time: the other arm reaches Q_REST about 0.5 s later


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _core(robot, cfg, **kw) -> PlannerCore:
    """A core at simulated time T: our arm at rest at Q_REST, the other arm on SCRIPT (states at
    125 Hz over the last 0.2 s), a goal next to Q_REST."""
    core = PlannerCore(robot, cfg, NodeSettings(fallback_rrtconnect=True, seed=3, **kw), (sc.TABLE,), model=None,
                       clock=SimClock(T))
    f = as_factory(None)
    for t in np.arange(T - 0.2, T + 1e-9, 0.008):
        deliver_joint_state(core, Arm.OWN, joint_state(f, robot.joint_names, Q_REST, np.zeros(6), stamp_s=t), t)
        qo, vo = SCRIPT.at(t)
        deliver_joint_state(core, Arm.OTHER, joint_state(f, sc.OTHER_JOINTS, qo, vo, stamp_s=t), t)
    goal = Q_REST.copy()
    goal[5] += 0.1
    assert core.set_goal_q(goal).accepted
    return core


def _future():
    ts = np.arange(T, SCRIPT.end_s + 0.5, 0.005)
    return ts, np.array([SCRIPT.at(t)[0] for t in ts])


def _cycle(core):
    with core.clock.running():
        return core.cycle()


def test_staying_put_is_hit_in_this_scenario(robot):
    ts, other = _future()
    stay = collisions_over_time(robot, (sc.TABLE,), ts, np.repeat(Q_REST[None], len(ts), 0), other)
    assert stay["collisions"] > 0 and stay["collision_times_s"][0] - T < 1.0  # within the threat horizon


# The escape searches within its wall-clock budget (node.escape_budget_s, 30 ms): on a loaded
# machine that budget can run out before a clear candidate is found; rerun as the DDS tests are.
@pytest.mark.flaky(reruns=2, reruns_delay=1)
def test_escape_leaves_the_other_arms_path_and_holding_does_not(robot, cfg):
    ts, other = _future()
    # with the escape (the shipped default)
    core = _core(robot, cfg)
    assert core.settings.escape_budget_s > 0
    out = _cycle(core)
    trajs = [c for c in out.commands if c.kind == "trajectory"]
    assert len(trajs) == 1, (out.message, out.events)
    assert core.segment.kind == "escape" and out.values["threatened"]
    assert any(e.startswith("escape: predicted collision") for e in out.events), out.events
    assert "new escape segment" in out.message and out.level == WARN
    assert out.values["escape_clearance_m"] > 0 and core.stats["escapes"] == 1
    tr = trajs[0].trajectory
    assert np.allclose(tr.positions[0], Q_REST) and not np.allclose(tr.positions[-1], Q_REST)
    assert not core.rest_states  # an escape start is no place to retreat to
    # the escape and then resting at its end while the other arm finishes its sweep and stops:
    # densely checked against its actual motion, no contact
    times = np.append(tr.times_s, ts[-1] - core.segment.start_s)
    pos = np.vstack([tr.positions, tr.positions[-1]])
    rec = check_segments_against(robot, cfg, (sc.TABLE,), [(core.segment.start_s, times, pos)], ts, other,
                                 dt_s=0.005, padding_m=0.0)
    assert rec[0]["collision_free"] and rec[0]["end_s"] >= SCRIPT.end_s, rec
    own = np.array([tr.sample(max(0.0, t - core.segment.start_s))[0] for t in ts])
    assert collisions_over_time(robot, (sc.TABLE,), ts, own, other)["collisions"] == 0
    # the escape stays within its budget: the clearest candidate first, a few ms on this machine
    assert out.values["escape_time_s"] < 0.5

    # without it (parameter off): the old behaviour, no segment, the arm stays and is hit
    core = _core(robot, cfg, escape_budget_s=0.0)
    out = _cycle(core)
    assert not [c for c in out.commands if c.kind == "trajectory"], out.message
    assert out.values["threatened"] and not any("escape" in e for e in out.events)
    assert core.segment is None or core.segment.kind != "escape"
    stay = collisions_over_time(robot, (sc.TABLE,), ts, np.repeat(Q_REST[None], len(ts), 0), other)
    assert stay["collisions"] > 0


def test_escape_failure_is_reported(robot, cfg):
    """No candidate can be clear (every escape target is checked against a threat horizon the
    other arm's sweep cannot leave): results as data, a WARN naming the failed escape, no segment."""
    core = _core(robot, cfg, escape_candidates=1, escape_tries=1, threat_horizon_s=10.0, check_time_margin_s=2.0)
    out = _cycle(core)
    assert not [c for c in out.commands if c.kind == "trajectory"]
    assert any(e.startswith("escape failed") for e in out.events), out.events
    assert "escape failed" in out.message and out.level == WARN and core.stats["escapes"] == 0


def test_escape_parameters_are_declared():
    specs = {p.name: p for p in NODE_PARAMS}
    for name in ("node.escape_budget_s", "node.escape_candidates", "node.escape_tries"):
        assert name in specs and specs[name].description
    assert specs["node.escape_budget_s"].default == pytest.approx(NodeSettings().escape_budget_s)


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_closed_loop_escapes_from_the_goal_and_returns(robot, cfg, seed):
    """Simulated-clock closed loop: the arm reaches its goal (next to Q_REST) and rests there; the
    other arm's sweep then runs through it. Resting at the goal is checked like a hold: the core
    escapes, lets it pass, and returns to the goal without contact. With the escape off, the arm
    stays at its goal and is hit."""
    from pls_planner.sim.closed_loop import run_closed_loop_simulated

    script = sc.OtherArmScript(t0_s=0.5 + 0.1 * seed, duration_s=4.0)
    goal = Q_REST.copy()
    goal[5] += 0.1
    runs = {}
    for esc in (0.03, 0.0) if seed == 1 else (0.03,):
        core = PlannerCore(robot, cfg, NodeSettings(fallback_rrtconnect=True, seed=seed, escape_budget_s=esc),
                           (sc.TABLE,), model=None, clock=SimClock(0.0))
        log = run_closed_loop_simulated(core, Q_REST, goal, script, duration_s=7.0, stop_when_reached=False)
        res = collisions_over_time(robot, (sc.TABLE,), np.array(log.times), np.array(log.own_q),
                                   np.array(log.other_q), clearance_every=10)
        runs[esc] = (core, log, res)
    core, log, res = runs[0.03]
    assert res["collisions"] == 0 and res["min_clearance_other_m"] > 0, (res, log.messages)
    assert core.stats["escapes"] >= 1 and core.goal_reached and np.allclose(log.own_q[-1], goal, atol=0.02)
    if 0.0 in runs:
        core, log, res = runs[0.0]
        assert core.stats["escapes"] == 0 and res["collisions"] > 0
