"""The randomized two-arm closed loop without ROS (``pls bench two-arm``): the scenarios, the
simulated clock, the per-cycle plan budget, the vectorized segment-check helpers, and a quick
run of the benchmark command."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from pls_planner.cli import main
from pls_planner.collision import CollisionWorld
from pls_planner.config import CollisionConfig, load_config
from pls_planner.robot import pose_to_se3
from pls_planner.trajectory import time_parameterize
from pls_planner.replan import segment_plan as core_mod
from pls_planner.replan.inputs import Arm
from pls_planner.sim import scenario as sc
from pls_planner.sim.closed_loop import SimClock
from pls_planner.replan.cycle import PlannerCore
from pls_planner.replan.motion_check import CapsuleKinematics, positions_at
from pls_planner.replan.prediction import Prediction
from pls_planner.replan.settings import NodeSettings


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_random_scenarios_are_seeded_free_and_blocked(robot, cfg):
    a, b = sc.random_scenario(5, robot, trajectory_cfg=cfg.trajectory), sc.random_scenario(5, robot, trajectory_cfg=cfg.trajectory)
    assert a.describe() == b.describe()
    assert sc.random_scenario(6, robot, trajectory_cfg=cfg.trajectory).describe() != a.describe()
    world = CollisionWorld(robot, sc.scene(), CollisionConfig(padding_m=0.0))
    for seed in (5, 6):
        s = sc.random_scenario(seed, robot, trajectory_cfg=cfg.trajectory)
        p_s, p_g = robot.fk(s.start)[:3, 3], robot.fk(s.goal)[:3, 3]
        assert np.sign(p_s[1]) != np.sign(p_g[1]) and np.linalg.norm(p_s - p_g) >= 0.6
        for t in np.linspace(s.script.t0_s, s.script.end_s, 30):  # start and goal free along the whole sweep
            world.set_other_arm_q(0, s.script.at(t)[0])
            assert not world.collides(s.start) and not world.collides(s.goal)
        direct = time_parameterize(np.stack([s.start, s.goal]), robot.velocity_limits, cfg.trajectory)
        hit = False
        for t in np.arange(0.0, direct.duration_s, 0.01):  # the direct motion would hit the other arm
            world.set_other_arm_q(0, s.script.at(s.goal_at_s + 0.1 + t)[0])
            hit |= world.collides(direct.sample(t)[0])
        assert hit


def test_sim_clock_runs_only_while_computing():
    c = SimClock(1.0)
    assert c() == 1.0
    c.advance_to(2.5)
    assert c() == 2.5
    c.advance_to(2.0)  # never backwards
    assert c() == 2.5
    with c.running():
        t_in = c()
        sum(range(20000))
        assert c() > t_in >= 2.5
    assert c() > 2.5 and c() == c()  # stands still again
    with pytest.raises(RuntimeError):
        with c.running():
            c.advance_to(10.0)


def test_numpy_capsule_kinematics_and_sampling_match_pinocchio(robot, cfg):
    rng = np.random.default_rng(3)
    qs = rng.uniform(robot.lower, robot.upper, (50, 6))
    for base in (None, pose_to_se3(sc.OTHER_BASE_POSE)):
        k = CapsuleKinematics(robot, base)
        assert np.allclose(k.points(qs), k.points_pinocchio(qs), atol=1e-12)
    tr = time_parameterize(np.stack([sc.G_START, sc.G_GOAL, sc.G_START]), robot.velocity_limits, cfg.trajectory)
    ts = np.concatenate([[-1.0, 0.0, tr.duration_s, tr.duration_s + 1], rng.uniform(0, tr.duration_s, 100), tr.times_s])
    assert np.array_equal(positions_at(tr, ts), np.array([tr.sample(t)[0] for t in ts]))


@pytest.mark.parametrize("fallback", [True, False])
def test_plan_attempts_share_the_cycle_budget(robot, cfg, monkeypatch, fallback):
    """Every RRTConnect run of a cycle gets what is left of node.plan_budget_s (results as data:
    a plan that does not fit leaves the arm at rest; the next cycle tries again)."""
    from pls_planner.planning import PlanResult, PlanStatus

    limits = []

    def slow_plan(world, start, goal, pcfg, shaping=None, time_limit_s=None):
        limits.append(time_limit_s)
        return PlanResult(PlanStatus.TIMEOUT, reason="budget", time_s=0.6 * time_limit_s)

    class Model:  # goal t95 fits: PLS plans straight to the goal, through PlsPlanner.plan_to
        def encode(self, scene):
            return np.zeros(4)

        def sample(self, embedding, start, goal, n, rng):
            return np.repeat(start[None], n, 0)

        def t95(self, embedding, from_q, to_q, dist="lognormal", confidence=0.95, conformal=True):
            return np.full(len(np.atleast_2d(to_q)), 0.001)

    monkeypatch.setattr(core_mod, "plan", slow_plan)
    monkeypatch.setattr("pls_planner.pls.plan", slow_plan)
    settings = NodeSettings(other_arm_enabled=False, fallback_rrtconnect=fallback, plan_budget_s=0.03,
                            max_plan_attempts=5, threat_horizon_s=0.0)
    clock = SimClock()
    core = PlannerCore(robot, cfg, settings, (sc.TABLE,), model=None if fallback else Model(), clock=clock)
    from pls_msgs_py import as_factory, deliver_joint_state, joint_state

    deliver_joint_state(core, Arm.OWN, joint_state(as_factory(None), robot.joint_names, sc.G_START, np.zeros(6), stamp_s=0.0), 0.0)
    core.set_goal_q(sc.G_GOAL)
    out = core.cycle()
    first = 0.03 if fallback else min(cfg.pls.direct_attempt_s, 0.03)  # PLS: the direct attempt comes first
    assert limits and limits[0] == pytest.approx(first) and sum(0.6 * x for x in limits) <= 0.03 + 1e-12
    spent = 0.0
    for x in limits:  # each run gets at most what the runs before it left
        assert x <= 0.03 - spent + 1e-12
        spent += 0.6 * x
    assert "no collision-free segment" in out.message and "budget" in out.message
    assert out.values["plan_budget_s"] == pytest.approx(0.03) and out.values["plan_time_s"] <= 0.03 + 1e-12
    assert not [c for c in out.commands if c.kind == "trajectory"]
    n = len(limits)
    core.cycle()  # tried again next cycle
    assert len(limits) > n


def test_bench_two_arm_quick(tmp_path, capsys):
    out = tmp_path / "two_arm"
    assert main(["bench", "two-arm", "--quick", "--seed", "7", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "pls " in text and "rrtconnect " in text and "cycle p95" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"] == 3 and set(summary["modes"]) == {"pls", "rrtconnect"}
    for m, f in summary["modes"].items():
        assert f["runs"] == 3 and f["runs_with_collision"] == 0, (m, f)
        assert f["cycles"] > 0 and math.isfinite(f["cycle_ms_p95"])
    rows = list(csv.DictReader(open(out / "runs.csv")))
    assert len(rows) == 6 and {r["mode"] for r in rows} == {"pls", "rrtconnect"}
    assert (out / "two_arm.png").stat().st_size > 10_000 and (out / "cycles.csv").exists()
