"""The pls_planner node: its ROS-free logic (extrapolation, segment checks over time, goals,
parameters, trajectory following, the scenario, the cycle in closed loop), then the real rclpy
node over DDS on an isolated domain (segments after a goal, a hold on a predicted collision,
rejected parameters, rejected goals, PLS mode with a stand-in model)."""

from __future__ import annotations

import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_planner.collision import CollisionWorld
from pls_planner.config import load_config
from pls_planner.robot import UR_JOINTS
from pls_planner.scene import Scene
from pls_planner.trajectory import time_parameterize
from pls_planner.sim import scenario as sc
from pls_planner.replan.cycle import PlannerCore
from pls_planner.replan.inputs import Arm
from pls_planner.sim.follower import TrajectoryFollower
from pls_planner.replan.goals import joint_goal, pose_goal
from pls_planner.replan.motion_check import check_segment
from pls_planner.replan.prediction import ArmStateEstimator, Prediction
from pls_planner.replan.settings import NODE_PARAMS, NodeSettings, all_specs, settings_from, validate

ROOT = Path(__file__).resolve().parent.parent
F = pm.as_factory(None)
IN_TABLE = np.array([0.0, 0.4, 0.0, -1.57, 0.0, 0.0])  # upper arm and forearm through the table
OUT_OF_LIMITS = np.array([0.0, -1.57, 7.0, -1.57, -1.57, 0.0])


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def world(robot, cfg):
    return CollisionWorld(robot, sc.scene(sc.P_RIGHT), cfg.collision)


@pytest.fixture(scope="module")
def line_traj(robot, cfg):
    """Straight joint-space segment start -> goal of the scenario (1.27 s)."""
    return time_parameterize(np.stack([sc.G_START, sc.G_GOAL]), robot.velocity_limits, cfg.trajectory)


def p_at(pan):
    q = sc.P_RIGHT.copy()
    q[0] = pan
    return q


# -- ROS-free logic ----------------------------------------------------------------------------------
def test_helper_modules_do_not_import_rclpy():
    mods = ["replan.motion_check", "replan.prediction", "replan.goals", "replan.settings", "replan.cycle",
            "sim.follower", "sim.scenario", "sim.closed_loop", "replan.following", "replan.state",
            "replan.goal_status", "replan.report"]
    code = ("import sys, importlib\n"
            f"for m in {mods!r}: importlib.import_module('pls_planner.' + m)\n"
            "print('RCLPY', sorted(k for k in sys.modules if k == 'rclpy' or k.startswith('rclpy.')))\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "RCLPY []" in out.stdout


def test_estimator_velocity_and_clock_fallback():
    est = ArmStateEstimator(window_s=0.1)
    v_true = np.array([0.5, -0.2, 0, 0, 0, 1.0])
    for k in range(20):  # stamped on the receiving clock
        t = 100.0 + k * 0.008
        est.update(t + 0.002, v_true * t, stamp_s=t)
    assert np.allclose(est.velocity(), v_true, atol=1e-6)
    pred = est.prediction()
    assert pred.t_ref == pytest.approx(100.0 + 19 * 0.008)
    assert np.allclose(pred.at(pred.t_ref + 0.5), v_true * (pred.t_ref + 0.5), atol=1e-6)
    # stamps on another clock (a bag from 2023): receipt times are used
    est2 = ArmStateEstimator(window_s=0.1)
    for k in range(10):
        est2.update(50.0 + 0.01 * k, np.full(6, 0.1 * k), stamp_s=1.7e9 + 0.01 * k)
    assert np.allclose(est2.velocity(), 10.0)
    assert est2.prediction().t_ref == pytest.approx(50.09)
    # horizon cap and joint limit clipping
    p = Prediction(0.0, np.zeros(6), np.ones(6), -np.ones(6), np.ones(6) * 0.5, horizon_s=0.2)
    assert np.allclose(p.at(10.0), 0.2) and np.allclose(Prediction(0.0, np.zeros(6), np.ones(6), -np.ones(6),
                                                                   np.ones(6) * 0.5).at(10.0), 0.5)
    assert np.allclose(est2.prediction(stationary=True).v, 0.0)


def test_constant_acceleration_prediction_brakes_and_caps():
    """With max_acceleration the other arm is extrapolated at constant acceleration (a parabola
    over the window): along the scenario's minimum-jerk sweep it predicts 1 s ahead several times
    better than constant velocity while the arm speeds up or slows down; a braking joint stops
    instead of turning back, one speeding up goes no faster than v_max."""
    script = sc.OtherArmScript(t0_s=0.0, duration_s=6.0)
    for t_now in (0.8, 1.5, 4.5):
        errs = {}
        for acc in (0.0, 2.0):
            est = ArmStateEstimator(window_s=0.1)
            for k in range(40):
                t = t_now - (39 - k) / 125
                est.update(t, script.at(t)[0], stamp_s=t)
            p = est.prediction(max_acceleration=acc, v_max=np.full(6, 2.0))
            assert (p.a is None) == (acc == 0.0)
            errs[acc] = float(np.max(np.abs(p.at(t_now + 1.0) - script.at(t_now + 1.0)[0])))
        assert errs[2.0] < errs[0.0] / 4, (t_now, errs)
    v, a = np.array([1.0, -1.0, 0, 0, 0, 0.5]), np.array([-2.0, 2.0, 0, 0, 0, 1.0])
    p = Prediction(0.0, np.zeros(6), v, a=a, v_max=np.full(6, 1.0))
    q = p.at_many(np.array([0.25, 0.5, 2.0]))
    assert np.allclose(q[:, 0], [0.1875, 0.25, 0.25]) and np.allclose(q[:, 1], [-0.1875, -0.25, -0.25])  # stopped
    assert np.allclose(q[:, 5], [0.15625, 0.375, 1.875])  # 0.5 -> 1.0 rad/s in 0.5 s, then at 1.0 rad/s
    assert np.allclose(p.at(0.25), q[0]) and p.moving and not Prediction(0.0, np.zeros(6), np.zeros(6)).moving


def test_segment_check_sees_the_extrapolated_motion(world, line_traj):
    # the other arm is clear of the whole segment where it is now ...
    static = check_segment(world, line_traj, 0.0, 0.0, Prediction(0.0, p_at(1.2), np.zeros(6)))
    assert static.ok
    # ... but heading for the middle at 1.2 rad/s it meets the segment: caught by extrapolation
    v = np.zeros(6)
    v[0] = -1.2
    chk = check_segment(world, line_traj, 0.0, 0.05, Prediction(0.05, p_at(1.2), v))
    assert not chk.ok and chk.cause == "extrapolated"
    assert np.allclose(world.scene.other_arms[0].q, p_at(1.2))  # the world is left at the latest state
    # and that is a true collision: the arms do meet if the segment runs on
    truth = None
    for t in np.arange(0.05, line_traj.duration_s, 0.005):
        world.set_other_arm_q(0, p_at(1.2 - 1.2 * (t - 0.05)))
        if world.collides(line_traj.sample(t)[0]):
            truth = t
            break
    assert truth is not None and abs(truth - chk.t_hit_s) < 0.05
    assert "extrapolated motion" in chk.describe(0.05)
    world.set_other_arm_q(0, p_at(1.2))
    # moving away is clear
    assert check_segment(world, line_traj, 0.0, 0.05, Prediction(0.05, p_at(1.2), -v)).ok
    # the latest state itself in the way: 'static'
    world.set_other_arm_q(0, p_at(0.0))
    blocked = check_segment(world, line_traj, 0.0, 0.0, Prediction(0.0, p_at(0.0), np.zeros(6)))
    assert not blocked.ok and blocked.cause == "static"
    world.set_other_arm_q(0, p_at(1.2))


def test_capsule_check_matches_the_collision_world(robot):
    """The numpy capsule distances used for the extrapolated check equal coal's distances."""
    from pls_planner.config import CollisionConfig
    from pls_planner.scene import OtherArm
    from pls_planner.replan.motion_check import arm_capsule_kinematics, capsule_distances

    near = (0.8, 0.1, 0.0, 0.0, 0.0, 1.0, 0.0)  # closer than the scenario's, so that some samples touch
    world = CollisionWorld(robot, Scene((), (OtherArm(near, tuple(sc.P_RIGHT)),)), CollisionConfig(padding_m=0.0))
    own, other = arm_capsule_kinematics(world, 0)
    rng = np.random.default_rng(0)
    qa = rng.uniform(-np.pi, np.pi, (120, 6))
    qb = rng.uniform(-np.pi, np.pi, (120, 6))
    qa[:, 1] = rng.uniform(-2.5, -0.6, 120)
    qb[:, 1] = rng.uniform(-2.5, -0.6, 120)
    d = capsule_distances(own.points(qa), own.radii, other.points(qb), other.radii)
    d_far = capsule_distances(own.points(qa), own.radii, other.points(qb), other.radii, cutoff=0.05)
    hits = 0
    for k in range(len(qa)):
        world.set_other_arm_q(0, qb[k])
        ref = world.clearance(qa[k])
        if ref > 1e-9:
            assert d[k] == pytest.approx(ref, abs=1e-9)
            assert d_far[k] > 0.05 if ref > 0.05 else d_far[k] == pytest.approx(ref, abs=1e-9)
        else:
            hits += 1
            assert d[k] <= 1e-9 and d_far[k] <= 1e-9
    assert 0 < hits < len(qa)


def test_follower_like_joint_trajectory_controller():
    f = TrajectoryFollower(UR_JOINTS, np.zeros(6))
    assert np.allclose(f.state(5.0)[0], 0.0)
    # joint order by name, starts on receipt, cubic between points, rests at the end
    names = list(reversed(UR_JOINTS))
    pos = np.array([[0.0] * 6, [1.0, 1, 1, 1, 1, 2.0]])
    assert f.set_trajectory(10.0, names, [0.0, 1.0], pos, np.zeros((2, 6))) is None
    q, v = f.state(10.5)
    assert np.allclose(q, [1.0, 0.5, 0.5, 0.5, 0.5, 0.5]) and v[0] > 0
    assert np.allclose(f.state(12.0)[0], [2.0, 1, 1, 1, 1, 1]) and np.allclose(f.state(12.0)[1], 0)
    # a new trajectory replaces the old one from the present state; first point in the future
    q_mid, v_mid = f.state(10.5)
    assert f.set_trajectory(10.5, UR_JOINTS, [0.5], np.full((1, 6), -1.0), np.zeros((1, 6))) is None
    assert np.allclose(f.state(10.5)[0], q_mid) and np.allclose(f.state(10.5)[1], v_mid)
    assert np.allclose(f.state(11.0)[0], -1.0)
    # rejected like the controller does
    assert "joint names" in f.set_trajectory(11.0, UR_JOINTS[:5], [0.1], np.zeros((1, 5)))
    assert "increasing" in f.set_trajectory(11.0, UR_JOINTS, [0.2, 0.1], np.zeros((2, 6)))
    assert "non-finite" in f.set_trajectory(11.0, UR_JOINTS, [0.1], np.full((1, 6), math.nan))
    assert f.rejected == 3 and np.allclose(f.state(20.0)[0], -1.0)


def test_scenario_crosses_between_the_arms(robot, cfg):
    world = CollisionWorld(robot, sc.scene(), cfg.collision)
    script = sc.OtherArmScript(t0_s=0.0, duration_s=8.0)
    base = __import__("pls_planner.robot", fromlist=["pose_to_se3"]).pose_to_se3(sc.OTHER_BASE_POSE)
    tools = []
    for t in np.linspace(0, 8, 41):
        q_other = script.at(t)[0]
        world.set_other_arm_q(0, q_other)
        assert world.is_valid(sc.G_START) and world.is_valid(sc.G_GOAL)  # never unreachable
        tools.append((base.homogeneous @ robot.fk(q_other))[:3, 3])
    tools = np.array(tools)
    assert tools[0, 1] < -0.6 and tools[-1, 1] > 0.6  # from our right (-y) to our left (+y)
    assert tools[:, 0].min() < 0.7  # reaches into the region between the bases (x in [0, 1.4])
    line = sc.G_START + np.linspace(0, 1, 50)[:, None] * (sc.G_GOAL - sc.G_START)
    blocked = []
    for t in np.linspace(0, 8, 17):
        world.set_other_arm_q(0, script.at(t)[0])
        blocked.append(not world.valid_batch(line).all())
    assert not blocked[0] and not blocked[-1] and any(blocked)  # the straight path is cut mid-sweep
    q, v = script.at(4.0)
    assert v[0] < 0 and np.allclose(script.at(-1.0)[0], sc.P_RIGHT) and np.allclose(script.at(9.0)[0], sc.P_LEFT)


def test_goal_validation(robot, cfg):
    static = CollisionWorld(robot, Scene((sc.TABLE,)), cfg.collision)
    ok = joint_goal(pm.goal_request("joints", pm.joint_state(F, UR_JOINTS, sc.G_GOAL), robot), robot, static)
    assert ok.accepted and np.allclose(ok.q, sc.G_GOAL)
    for q, why in ((OUT_OF_LIMITS, "outside"), (IN_TABLE, "in collision")):
        d = joint_goal(pm.goal_request("joints", pm.joint_state(F, UR_JOINTS, q), robot), robot, static)
        assert not d.accepted and why in d.reason
    d = joint_goal(pm.goal_request("joints", pm.joint_state(F, UR_JOINTS[:5], np.zeros(5)), robot), robot, static)
    assert not d.accepted and "missing" in d.reason
    nan = sc.G_GOAL.copy()
    nan[2] = math.nan
    from sensor_msgs.msg import JointState

    raw = JointState(name=list(UR_JOINTS), position=[float(v) for v in nan])  # the builder refuses NaN
    assert "finite" in joint_goal(pm.goal_request("joints", raw, robot), robot, static).reason
    # pose goals: IK in the base frame, nearest solution; other frames rejected
    T = robot.fk(sc.G_GOAL)
    import pinocchio as pin

    quat = pin.Quaternion(T[:3, :3])
    msg = pm.pose_stamped(F, "base_link", T[:3, 3], [quat.x, quat.y, quat.z, quat.w])
    d = pose_goal(pm.goal_request("pose", msg, robot), robot, static, sc.G_START, cfg.ik)
    assert d.accepted and np.allclose(robot.fk(d.q), T, atol=1e-3)
    wrong = pm.pose_stamped(F, "world", T[:3, 3], [quat.x, quat.y, quat.z, quat.w])
    assert "frame" in pose_goal(pm.goal_request("pose", wrong, robot), robot, static, sc.G_START, cfg.ik).reason
    far = pm.pose_stamped(F, "base_link", [3.0, 0, 0.5], [0, 0, 0, 1])
    assert "IK" in pose_goal(pm.goal_request("pose", far, robot), robot, static, sc.G_START, cfg.ik).reason


def test_parameter_validation():
    specs = {s.name: s for s in all_specs()}
    cur = {s.name: s.default for s in specs.values()}
    assert validate(specs, cur, {"node.goal_tolerance_rad": 0.02}) is None
    assert "minimum" in validate(specs, cur, {"node.cycle_period_s": -1.0})
    assert "expected a number" in validate(specs, cur, {"node.cycle_period_s": "fast"})
    assert "read-only" in validate(specs, cur, {"node.other_arm.base_pose": [0.0] * 7})
    # the model is loaded at start only: a change at runtime is refused, not silently ignored
    assert specs["pls.model_dir"].read_only and "read-only" in validate(specs, cur, {"pls.model_dir": "models/x"})
    assert validate(specs, cur, {"pls.model_dir": "models/x"}, started=False) is None
    assert "zero norm" in validate(specs, cur, {"node.other_arm.base_pose": [0.0] * 7}, started=False)
    assert "planner" in validate(specs, cur, {"planning.planner": "prm"})
    assert "velocity_scale" in validate(specs, cur, {"trajectory.velocity_scale": 2.0})
    assert "not JSON" in validate(specs, cur, {"node.obstacles": ["{box"]}, started=False)
    assert validate(specs, cur, {"use_sim_time": True}) is None  # not ours
    s = settings_from({"node.other_arm.tf_prefix": "left_", "node.cycle_period_s": 0.2})
    assert s.other_arm_tf_prefix == "left_" and s.cycle_period_s == 0.2
    assert {p.name for p in NODE_PARAMS} >= {"node.cycle_period_s", "node.fallback_rrtconnect", "node.joint_states_topic"}
    # static obstacles: the JSON list parameter, or the scene of a problem file
    from pls_planner.errors import ConfigError
    from pls_planner.replan.settings import obstacles_from
    from pls_planner.scene import load_problems

    assert obstacles_from(NodeSettings()) == (sc.TABLE,)
    example = ROOT / "data" / "problems" / "example.jsonl"
    assert obstacles_from(NodeSettings(scene_file=str(example))) == load_problems(example)[0][0].scene.obstacles
    with pytest.raises(ConfigError, match="no readable record"):
        obstacles_from(NodeSettings(scene_file=str(example), scene_id="nope"))


class FakeModel:
    """Stand-in for SubgoalModel: candidates around the midpoint, t95 grows with distance. The
    goal from the start does not fit t_d (0.05 s), the midpoint does, the goal from there does."""

    def encode(self, scene):
        return np.zeros(4)

    def sample(self, embedding, start, goal, n, rng):
        mid = start + 0.5 * (goal - start)
        return mid + rng.normal(0.0, 0.02, (n, 6))

    def t95(self, embedding, from_q, to_q, dist="lognormal", confidence=0.95, conformal=True):
        return 0.03 * np.linalg.norm(np.atleast_2d(to_q) - np.atleast_2d(from_q), axis=1)


def test_closed_loop_pls_mode_without_ros(robot, cfg):
    """The cycle with a model, against a simulated arm (no other arm): subgoal, then goal."""
    from pls_planner.sim.closed_loop import run_closed_loop

    from dataclasses import replace

    settings = NodeSettings(other_arm_enabled=False, seed=1)
    no_attempt = replace(cfg, pls=replace(cfg.pls, direct_attempt_s=0.0))  # the goal is easy: ask the model at once
    core = PlannerCore(robot, no_attempt, settings, (sc.TABLE,), model=FakeModel(), clock=time.monotonic)
    log = run_closed_loop(core, sc.G_START, sc.G_GOAL, None, 8.0)
    assert core.goal_reached, log.messages
    kinds = [m for m in log.messages if "new" in m]
    assert any("subgoal segment" in m for m in kinds) and any("goal segment" in m for m in kinds[1:])
    assert np.allclose(log.own_q[-1], sc.G_GOAL, atol=settings.goal_tolerance_rad)


def test_closed_loop_against_the_moving_arm_without_ros(robot, cfg):
    """Fallback RRTConnect with the other arm crossing: reached, no collision (recorded motion)."""
    from pls_planner.sim.closed_loop import check_segments_against, collisions_over_time, run_closed_loop

    core = PlannerCore(robot, cfg, NodeSettings(fallback_rrtconnect=True), (sc.TABLE,), clock=time.monotonic)
    script = sc.OtherArmScript(t0_s=0.5, duration_s=6.0)
    log = run_closed_loop(core, sc.G_START, sc.G_GOAL, script, 12.0, goal_at_s=2.0)
    assert core.goal_reached, log.messages
    res = collisions_over_time(robot, (sc.TABLE,), np.array(log.times), np.array(log.own_q), np.array(log.other_q),
                               clearance_every=10)
    assert res["collisions"] == 0, res
    ts = np.linspace(0, 12.0, 1201)
    other = np.array([script.at(t)[0] for t in ts])
    checks = check_segments_against(robot, cfg, (sc.TABLE,), [(t0, tr.times_s, tr.positions) for t0, tr in log.segments],
                                    ts, other, padding_m=0.0)
    assert checks and all(c["collision_free"] for c in checks), checks


def test_timeline_tells_jumps_from_steps():
    from pls_planner.replan.timeline import Timeline

    tl = Timeline(forward_jump_s=0.5)
    assert tl.observe(0.0) is None and tl.observe(100.0) is None  # sim time before the first /clock: no jump
    assert tl.observe(100.1) is None and tl.observe(100.05) is None  # a little out of order (threads): no jump
    j = tl.observe(90.0)
    assert j is not None and j.delta_s == pytest.approx(-10.1) and tl.epoch == 1 and "back by 10.10 s" in j.describe()
    assert tl.report(90.0, -10.1) is None  # the clock's own callback for the jump seen already
    assert tl.observe(90.4) is None
    j = tl.observe(95.5)
    assert j is not None and j.delta_s == pytest.approx(5.1) and tl.epoch == 2
    j = tl.report(200.0, 104.0)  # reported before any time on the new timeline was seen
    assert j is not None and j.before_s == pytest.approx(96.0) and tl.epoch == 3
    system = Timeline()  # no forward jumps: a stalled process is not a jump of the system clock
    assert system.observe(100.0) is None and system.observe(105.0) is None and system.epoch == 0


class _FakeClock:
    def __init__(self, t=100.0):
        self.t = t

    def __call__(self):
        return self.t


def _feed(core, clock, q_own, q_other, n=1, dt=0.01):
    for _ in range(n):
        clock.t += dt
        pm.deliver_joint_state(core, Arm.OWN, pm.joint_state(F, UR_JOINTS, q_own, stamp_s=clock.t))
        pm.deliver_joint_state(core, Arm.OTHER, pm.joint_state(F, sc.OTHER_JOINTS, q_other, stamp_s=clock.t))


def test_core_on_a_clock_jump_holds_resets_and_plans_on_fresh_states(robot, cfg, caplog):
    """Without ROS, on a fake clock: a segment runs; the clock jumps back 10 s. The next cycle
    holds at the arm's last state and reports the jump once (WARN); the state estimates are
    gone (nothing is extrapolated across the jump), so the node waits; with fresh states of both
    arms it plans again. A segment planned while the clock jumps is dropped, not published."""
    import logging

    clock = _FakeClock()
    core = PlannerCore(robot, cfg, NodeSettings(fallback_rrtconnect=True, seed=1), (sc.TABLE,), clock=clock)
    sent = []

    def cycle():  # the commands of a cycle leave through its send argument
        return core.cycle(sent.append)

    _feed(core, clock, sc.G_START, sc.P_RIGHT, n=5)
    core.set_goal_q(sc.G_GOAL)
    cycle()
    assert [c.kind for c in sent] == ["trajectory"], core.stats
    caplog.set_level(logging.WARNING, logger="pls_planner.replan.cycle")
    clock.t -= 10.0  # a looped bag restarting
    out = cycle()
    assert [c.kind for c in sent] == ["trajectory", "hold"] and np.allclose(sent[-1].q, sc.G_START)
    assert out.level == 1 and "clock jumped back by 10.0" in out.message
    assert not core.own.has_state and core.other.samples == 0 and core.other_prediction() is None
    for _ in range(3):  # no fresh states yet: nothing published, the jump not reported again
        clock.t += 0.1
        out = cycle()
        assert "waiting for fresh joint states" in out.message and len(sent) == 2
    jump_logs = [r for r in caplog.records if "clock jumped" in r.getMessage()]
    assert len(jump_logs) == 1 and jump_logs[0].levelno == logging.WARNING
    assert out.values["time_jumps"] == 1
    _feed(core, clock, sc.G_START, sc.P_RIGHT, n=4)
    cycle()
    assert [c.kind for c in sent][-1] == "trajectory" and core.segment.start_s == pytest.approx(clock.t)
    # a jump while a segment is being planned: that segment is never published
    from pls_planner.replan import segment_plan as attempt  # fallback mode: its RRTConnect

    real = attempt.plan

    def plan_then_jump(*a, **kw):
        res = real(*a, **kw)
        clock.t += 5.0
        core.on_time_jump(clock.t, 5.0)  # the clock's jump callback, from another thread
        return res

    core.segment = None  # plan again from rest
    attempt.plan = plan_then_jump
    n = len(sent)
    cycle()
    attempt.plan = real
    assert len(sent) == n and core.stats["dropped_across_jump"] == 1
    out = cycle()
    assert "clock jumped forward by 5.0" in out.message and out.values["time_jumps"] == 2


def test_core_goals_in_a_burst_cost_one_validation_and_a_resent_goal_does_not_preempt(robot, cfg):
    """Goals at 100 Hz: a cycle validates only the latest pending goal (the others are counted
    as superseded); the current goal sent again does not preempt the running segment."""
    clock = _FakeClock()
    core = PlannerCore(robot, cfg, NodeSettings(fallback_rrtconnect=True, seed=1), (sc.TABLE,), clock=clock)
    sent = []
    _feed(core, clock, sc.G_START, sc.P_RIGHT, n=5)
    goal_b = np.array([0.0, -1.4, 1.6, -1.8, -1.571, -1.5])
    for q in (goal_b, sc.G_START, goal_b, sc.G_GOAL):  # a burst within one cycle
        core.submit_goal(pm.goal_request("joints", pm.joint_state(F, UR_JOINTS, q), robot))
    out = core.cycle(sent.append)
    assert core.stats["superseded_goals"] == 3 and np.allclose(core.goal, sc.G_GOAL) and core.goal_seq == 4
    assert [c.kind for c in sent] == ["trajectory"], out.message
    seg = core.segment
    for _ in range(5):  # the same goal again, while its segment runs
        core.submit_goal(pm.goal_request("joints", pm.joint_state(F, UR_JOINTS, sc.G_GOAL), robot))
    clock.t += 0.05
    _feed(core, clock, sc.G_START, sc.P_RIGHT)
    out = core.cycle(sent.append)
    assert core.segment is seg and [c.kind for c in sent] == ["trajectory"], out.events
    assert "the current goal, kept" in core.goal_status[1] and core.stats["superseded_goals"] == 7


# -- the node over DDS -------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def ros():
    from pls_planner.lab.bench.ros.testing import RosHarness

    with RosHarness(threads=4) as h:
        yield h


class Stack:
    """Planner node + simulated driver + a probe publishing the other arm's states (a function
    of time set by the test; None: nothing sent) and goals, and collecting what the node
    publishes (``diag``: every cycle's report on ~/cycle; ``diagnostics``: /diagnostics;
    ``goal_status``: ~/goal_status)."""

    def __init__(self, ros, overrides=(), model=None, other=lambda t: sc.P_RIGHT, sim_params=()):
        from action_msgs.msg import GoalStatusArray
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.parameter import Parameter
        from sensor_msgs.msg import JointState
        from geometry_msgs.msg import PoseStamped
        from trajectory_msgs.msg import JointTrajectory

        from pls_planner.ros.node import CYCLE_TOPIC, GOAL_STATUS_TOPIC, PlsPlannerNode
        from pls_planner.ros.sim import SimDriver
        from pls_planner.lab.bench.ros.testing import Collector

        self.ros = ros
        self.n_errors = len(ros.errors)
        params = [Parameter("node.fallback_rrtconnect", value=model is None)]
        params += [Parameter(k, value=v) for k, v in overrides]
        self.node = ros.add(PlsPlannerNode(parameter_overrides=params, model=model, context=ros.context))
        self.sim = ros.add(SimDriver(parameter_overrides=[Parameter(k, value=v) for k, v in sim_params],
                                     context=ros.context))
        self.probe = ros.node("probe")
        self.traj = Collector(self.probe, JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory")
        self.diag = Collector(self.probe, DiagnosticArray, CYCLE_TOPIC)
        self.diagnostics = Collector(self.probe, DiagnosticArray, "/diagnostics")
        self.goal_status = Collector(self.probe, GoalStatusArray, GOAL_STATUS_TOPIC)
        self.states = Collector(self.probe, JointState, "/joint_states", reliable=False, depth=500)
        self.goal_joints = self.probe.create_publisher(JointState, "/pls_planner/goal_joints", 10)
        self.goal_pose = self.probe.create_publisher(PoseStamped, "/pls_planner/goal_pose", 10)
        self.other_pub = self.probe.create_publisher(JointState, sc.OTHER_TOPIC, 10)
        self.other = other
        self.other_log = []
        self.probe.create_timer(0.01, self._publish_other)

    def now(self):
        return self.probe.get_clock().now().nanoseconds * 1e-9

    def _publish_other(self):
        t = self.now()
        q = self.other(t)
        if q is None:  # silent: the other arm's states stop
            return
        q = np.asarray(q, dtype=float)
        self.other_log.append((t, q))
        self.other_pub.publish(pm.joint_state(F, sc.OTHER_JOINTS, q, stamp_s=t))

    def wait_ready(self):
        assert self.ros.wait_for(lambda: any("idle" in d.status[0].message for d in self.diag.messages()), 10.0), \
            [d.status[0].message for d in self.diag.messages()][-3:]

    def send_joint_goal(self, q):
        t = self.now()
        self.goal_joints.publish(pm.joint_state(F, UR_JOINTS, q))
        return t

    def succeeded_since(self, t0):
        """A goal turned SUCCEEDED on ~/goal_status at or after ``t0``."""
        from pls_planner.replan.goal_status import SUCCEEDED

        before = {u for t, m in self.goal_status.items if t < t0 for u, st in pm.goal_statuses(m) if st == SUCCEEDED}
        return any(st == SUCCEEDED and u not in before
                   for _t, m in self.goal_status.since(t0) for u, st in pm.goal_statuses(m))

    def diags_since(self, t0):
        return [(t, d.status[0]) for t, d in self.diag.since(t0)]

    def close(self):
        errors = self.ros.errors[self.n_errors:]
        assert self.node.cycle_errors == 0 and not errors, errors[:1]
        for n in (self.node, self.sim, self.probe):
            self.ros.remove(n)


@pytest.fixture
def stack(ros):
    made = []

    def make(**kw):
        s = Stack(ros, **kw)
        made.append(s)
        s.wait_ready()
        return s

    yield make
    for s in made:
        s.close()


def _sim_state_at(stack, t):
    """The simulated arm's joint state received nearest before ``t``."""
    best = None
    for tr, m in stack.states.items:
        if tr <= t:
            best = m
    return pm.joint_state_to_q(best, UR_JOINTS)


def test_node_publishes_a_valid_segment_after_a_goal(stack, robot):
    s = stack()
    t_goal = s.send_joint_goal(sc.G_GOAL)
    got = s.ros.wait_for(lambda: s.traj.since(t_goal), 10 * 0.1 + 2.0)  # within 10 cycles (+ DDS slack)
    assert got, [m.message for _t, m in s.diags_since(t_goal)]
    t_recv, msg = got[0]
    cycles = [d for t, d in s.diags_since(t_goal) if t <= t_recv]
    assert len(cycles) <= 10
    times, pos, vel = pm.trajectory_points(msg, UR_JOINTS)
    assert list(msg.joint_names) == list(robot.joint_names)
    assert msg.header.stamp.sec == 0 and msg.header.stamp.nanosec == 0
    assert len(times) > 2 and times[0] == 0.0 and np.all(np.diff(times) > 0)
    assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
    assert np.all(pos >= robot.lower) and np.all(pos <= robot.upper)
    assert np.all(np.abs(vel) <= robot.velocity_limits * (1 + 1e-6))
    assert np.allclose(pos[0], _sim_state_at(s, t_recv), atol=1e-6)  # starts at the current state
    assert np.allclose(vel[0], 0.0) and np.allclose(vel[-1], 0.0)  # from rest, ends at rest
    assert np.allclose(pos[-1], sc.G_GOAL, atol=1e-9)
    # the sim follows it to the goal; the node reports it
    assert s.ros.wait_for(lambda: s.succeeded_since(t_goal), 8.0)
    assert np.allclose(pm.joint_state_to_q(s.states.last(), UR_JOINTS), sc.G_GOAL, atol=0.01)
    st = [d for _t, d in s.diags_since(t_goal)][-1]
    vals = pm.diagnostic_values(st)
    assert {"cycle_ms", "predicted_t95_s", "planning_time_s"} <= set(vals) and float(vals["cycle_ms"]) > 0
    assert all(len(m.points) > 1 for m in s.traj.messages())  # no hold with a still other arm
    # the driver's >= 125 Hz is not asserted here: in this test it shares a process (and the GIL) with
    # the planner, whose PLS cycles slowed it to a 71 Hz median; in its own process (make demo) it runs free


def _first_segment_trigger(holder):
    """The receipt time of the first multi-point trajectory the probe got (None before): the
    other arm's scripted moves start from it, not from a wall-clock delay, so they always begin
    while our arm runs its first segment, however loaded the machine is."""
    def t0():
        if holder.get("t0") is None and "stack" in holder:
            got = [t for t, m in holder["stack"].traj.items if len(m.points) > 1]
            if got:
                holder["t0"] = got[0]
        return holder.get("t0")
    return t0


def _collision_time(robot, cfg, t_seg, msg, other, padding_m=0.0):
    """When segment ``msg`` (started at ``t_seg``) would first touch the other arm moving as
    ``other(t)``, had it run on; None when never."""
    times, pos, _vel = pm.trajectory_points(msg, UR_JOINTS)
    world = CollisionWorld(robot, sc.scene(sc.P_RIGHT), cfg.collision.__class__(padding_m=padding_m))
    for t in np.arange(t_seg, t_seg + times[-1], 0.005):
        world.set_other_arm_q(0, other(t))
        q = np.array([np.interp(t - t_seg, times, pos[:, j]) for j in range(6)])
        if world.collides(q):
            return t
    return None


def _segment_time_of(msg, q):
    """The time along segment ``msg`` whose configuration is nearest ``q``."""
    times, pos, _vel = pm.trajectory_points(msg, UR_JOINTS)
    ts = np.linspace(0.0, times[-1], 400)
    qs = np.stack([np.interp(ts, times, pos[:, j]) for j in range(6)], axis=1)
    return float(ts[int(np.argmin(np.max(np.abs(qs - q), axis=1)))])


def _assert_no_contact(s, robot, t_from):
    """Our (simulated) arm's measured states never touched the other arm's (no padding)."""
    from pls_planner.sim.closed_loop import collisions_over_time

    own = [(pm.stamp_to_s(m.header.stamp), pm.joint_state_to_q(m, UR_JOINTS)) for t, m in s.states.since(t_from)]
    ot = np.array([t for t, _q in s.other_log])
    oq = np.array([q for _t, q in s.other_log])
    t_own = np.array([t for t, _q in own])
    q_own = np.array([q for _t, q in own])
    q_other = np.stack([np.interp(t_own, ot, oq[:, j]) for j in range(6)], axis=1)
    res = collisions_over_time(robot, (sc.TABLE,), t_own[::3], q_own[::3], q_other[::3])
    assert res["collisions"] == 0, res


def _assert_segments_avoid_other(s, robot, cfg, t_from, skip=1):
    from pls_planner.sim.closed_loop import check_segments_against

    segs = [(t, *pm.trajectory_points(m, UR_JOINTS)[:2]) for t, m in s.traj.since(t_from)]
    ot = np.array([t for t, _q in s.other_log])
    oq = np.array([q for _t, q in s.other_log])
    checks = check_segments_against(robot, cfg, (sc.TABLE,), segs, ot, oq, padding_m=0.0)
    assert all(c["collision_free"] for c in checks[skip:]), checks


def test_node_holds_on_a_predicted_collision(stack, robot, cfg):
    """The other arm, clear of the segment where it is, starts heading into it at 1.2 rad/s the
    moment our first segment is published (triggered by it, not by a delay): the node sees it
    coming by extrapolation and holds before the arms would meet, then replans around it."""
    holder = {}
    t0 = _first_segment_trigger(holder)

    def other(t):
        start = t0()
        if start is None or t < start:
            return sc.P_RIGHT
        return p_at(max(0.3, 1.2 - 1.2 * (t - start)))

    s = stack(other=other)
    holder["stack"] = s
    t_goal = s.send_joint_goal(sc.G_GOAL)
    first = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t_goal) if len(m.points) > 2], 10.0)
    assert first, [d.message for _t, d in s.diags_since(t_goal)]
    t_seg, seg = first[0]
    assert s.ros.wait_for(t0, 2.0) == t_seg
    t_meet = _collision_time(robot, cfg, t_seg, seg, other)
    assert t_meet is not None  # the segment would really have hit the other arm
    hold = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t_seg + 1e-6) if len(m.points) == 1], 10.0)
    assert hold, [d.message for _t, d in s.diags_since(t_goal)]
    t_hold, msg = hold[0]
    p = msg.points[0]
    assert np.allclose(np.asarray(p.velocities, dtype=float), 0.0)
    q_hold = np.asarray(p.positions, dtype=float)
    # held at a state the arm measured, on the segment before the point where they would meet
    assert min(np.max(np.abs(pm.joint_state_to_q(m, UR_JOINTS) - q_hold)) for _t, m in s.states.since(t_seg)) < 0.02
    assert _segment_time_of(seg, q_hold) < t_meet - t_seg
    warn = s.ros.wait_for(lambda: [d for t, d in s.diags_since(t_seg) if "predicted collision" in d.message], 5.0)
    assert warn, [d.message for _t, d in s.diags_since(t_seg)][:6]
    assert pm.byte_value(warn[0].level) == pm.WARN and "extrapolated" in warn[0].message
    # then a new plan, and every later segment avoids the other arm (checked against what it did)
    assert s.ros.wait_for(lambda: [m for t, m in s.traj.since(t_hold + 1e-6) if len(m.points) > 1], 10.0)
    s.ros.wait_for(lambda: np.allclose(pm.joint_state_to_q(s.states.last(), UR_JOINTS), sc.G_GOAL, atol=0.01), 15.0)
    _assert_segments_avoid_other(s, robot, cfg, t_goal)
    _assert_no_contact(s, robot, t_goal)


def test_node_new_goal_preempts_the_running_segment(stack):
    s = stack()
    t_a = s.send_joint_goal(sc.G_GOAL)
    first = s.ros.wait_for(lambda: s.traj.since(t_a), 10.0)
    assert first
    # goal B once the arm is seen moving on its way to goal A (not after a fixed delay)
    moving = s.ros.wait_for(lambda: [m for _t, m in s.states.since(first[0][0])
                                     if np.max(np.abs(pm.joint_state_to_q(m, UR_JOINTS) - sc.G_START)) > 0.05], 10.0)
    assert moving
    goal_b = np.array([0.0, -1.4, 1.6, -1.8, -1.571, -1.5])
    t_b = s.send_joint_goal(goal_b)
    got = s.ros.wait_for(lambda: [m for _t, m in s.traj.since(t_b) if len(m.points) > 1], 10.0)
    assert got, [d.message for _t, d in s.diags_since(t_b)]
    msgs = [m for _t, m in s.traj.since(t_b)]
    assert len(msgs[0].points) == 1  # held first, then planned from the hold, at rest
    first_b = next(k for k, m in enumerate(msgs) if len(m.points) > 1)
    assert first_b == 1, [len(m.points) for m in msgs]  # one hold: no new target while it brakes
    _times, pos, _vel = pm.trajectory_points(got[0], UR_JOINTS)
    assert np.allclose(pos[-1], goal_b) and np.allclose(pos[0], np.asarray(msgs[0].points[0].positions, dtype=float))
    assert not np.allclose(pos[0], sc.G_START, atol=0.05)  # from where the arm was, not from the start
    assert s.ros.wait_for(lambda: np.allclose(pm.joint_state_to_q(s.states.last(), UR_JOINTS), goal_b, atol=0.01), 15.0)


def test_other_arm_sim_moves_right_to_left_on_start(ros):
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty

    from pls_planner.ros.sim import OtherArmSim
    from pls_planner.lab.bench.ros.testing import Collector

    other = ros.add(OtherArmSim(parameter_overrides=[Parameter("autostart", value=False), Parameter("duration_s", value=1.0),
                                                     Parameter("start_delay_s", value=0.0)], context=ros.context))
    probe = ros.node("other_probe")
    states = Collector(probe, JointState, sc.OTHER_TOPIC, reliable=False, depth=500)
    start = probe.create_publisher(Empty, "/other_arm_sim/start", 10)
    assert ros.wait_for(lambda: len(states) > 20 and start.get_subscription_count() > 0, 5.0)
    q0 = pm.joint_state_to_q(states.last(), UR_JOINTS, "other_")
    assert np.allclose(q0, sc.P_RIGHT)
    start.publish(Empty())
    assert ros.wait_for(lambda: np.allclose(pm.joint_state_to_q(states.last(), UR_JOINTS, "other_"), sc.P_LEFT), 5.0)
    pans = [pm.joint_state_to_q(m, UR_JOINTS, "other_")[0] for m in states.messages()]
    assert np.all(np.diff(pans) <= 1e-12) and min(pans) == pytest.approx(-1.2, abs=1e-3)
    stamps = np.array([pm.stamp_to_s(m.header.stamp) for m in states.messages()])
    assert np.median(np.diff(stamps)) <= 1 / 120.0  # 125 Hz
    ros.remove(other)
    ros.remove(probe)


def test_node_rejects_invalid_parameters(stack):
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    s = stack()
    client = AsyncParameterClient(s.probe, "pls_planner")
    assert client.wait_for_services(5.0)

    def set_(name, value):
        fut = client.set_parameters([Parameter(name, value=value)])
        assert s.ros.wait_for(fut.done, 5.0)
        return fut.result().results[0]

    for name, value, why in (("node.cycle_period_s", -1.0, ""), ("node.cycle_period_s", 50.0, ""),
                             ("planning.planner", "prm", "planner"), ("trajectory.velocity_scale", 1.5, "velocity_scale"),
                             ("node.other_arm.base_pose", [0.0] * 7, "read-only"), ("node.max_plan_attempts", 0, ""),
                             ("pls.model_dir", "models/pls_v0", "read-only")):
        r = set_(name, value)
        assert not r.successful, (name, value)
        assert r.reason and why in r.reason, r.reason
    r = set_("node.goal_tolerance_rad", 0.02)
    assert r.successful, r.reason
    fut = client.get_parameters(["node.goal_tolerance_rad", "node.cycle_period_s", "planning.planner"])
    assert s.ros.wait_for(fut.done, 5.0)
    vals = [v.double_value if v.type == 3 else v.string_value for v in fut.result().values]
    assert vals == [0.02, 0.1, "rrtconnect"]
    assert s.ros.wait_for(lambda: s.node.core.settings.goal_tolerance_rad == 0.02, 2.0)
    assert set_("node.cycle_period_s", 0.2).successful
    assert s.ros.wait_for(lambda: s.node.timer.timer_period_ns == 200_000_000, 2.0)


def test_node_rejects_bad_goals_with_a_diagnostic(stack, robot, cfg):
    s = stack()
    static = CollisionWorld(robot, Scene((sc.TABLE,)), cfg.collision)
    assert not static.is_valid(IN_TABLE)
    n_traj = len(s.traj)
    for seq, (q, why) in enumerate(((OUT_OF_LIMITS, "outside"), (IN_TABLE, "in collision")), start=1):
        t0 = s.send_joint_goal(q)
        d = s.ros.wait_for(lambda: [d for _t, d in s.diags_since(t0) if f"goal {seq} rejected" in d.message], 3.0)
        assert d, [d.message for _t, d in s.diags_since(t0)]
        assert pm.byte_value(d[0].level) == pm.ERROR and why in d[0].message
    t0 = s.now()
    s.goal_pose.publish(pm.pose_stamped(F, "world", [0.5, 0.2, 0.4], [1, 0, 0, 0]))
    d = s.ros.wait_for(lambda: [d for _t, d in s.diags_since(t0) if "goal 3 rejected" in d.message], 3.0)
    assert d and "frame" in d[0].message
    s.ros.wait_for(lambda: False, 0.3)
    assert len(s.traj) == n_traj  # nothing was commanded
    # a valid pose goal afterwards is accepted and planned
    T = robot.fk(sc.G_GOAL)
    import pinocchio as pin

    quat = pin.Quaternion(T[:3, :3])
    t0 = s.now()
    s.goal_pose.publish(pm.pose_stamped(F, "base_link", T[:3, 3], [quat.x, quat.y, quat.z, quat.w]))
    got = s.ros.wait_for(lambda: s.traj.since(t0), 4.0)
    assert got, [d.message for _t, d in s.diags_since(t0)][:5]
    _times, pos, _vel = pm.trajectory_points(got[0][1], UR_JOINTS)
    assert np.allclose(robot.fk(pos[-1]), T, atol=1e-3)


def test_node_without_a_model_falls_back_to_rrtconnect(ros, tmp_path):
    from rclpy.parameter import Parameter

    from pls_planner.ros.node import PlsPlannerNode

    for model_dir in (str(tmp_path / "missing"), str(tmp_path)):  # absent, and a directory that is no model
        node = PlsPlannerNode(parameter_overrides=[Parameter("pls.model_dir", value=model_dir)], context=ros.context)
        try:
            assert node.core.pls is None and node.core.model is None
        finally:
            node.destroy_node()


def test_node_loads_the_geometry_model_and_reaches_a_goal_with_it(ros, stack):
    """``pls.model_dir`` may name a geometry model (``load_any``); the node plans with it over DDS,
    direct attempt and total-time selection on."""
    from rclpy.parameter import Parameter

    from pls_planner.config import share_dir
    from pls_planner.learning.geometry_runtime import GeometryModel, load_any
    from pls_planner.ros.node import PlsPlannerNode

    geo = str(share_dir() / "models" / "pls_geo")
    node = PlsPlannerNode(parameter_overrides=[Parameter("pls.model_dir", value=geo),
                                               Parameter("node.model_fallback", value=False)], context=ros.context)
    try:
        assert isinstance(node.core.model, GeometryModel) and node.core.pls is not None
    finally:
        node.destroy_node()
    s = stack(model=load_any(geo), overrides=[("pls.selection", "total_time"), ("pls.direct_attempt_s", 0.02)])
    t0 = s.send_joint_goal(sc.G_GOAL)
    assert s.ros.wait_for(lambda: s.succeeded_since(t0), 15.0), [d.message for _t, d in s.diags_since(t0)][-5:]
    assert len(s.traj.since(t0)) >= 1


def test_node_pls_mode_plans_through_a_subgoal(stack):
    s = stack(model=FakeModel(), overrides=[("node.seed", 3), ("pls.direct_attempt_s", 0.0)])
    t0 = s.send_joint_goal(sc.G_GOAL)
    assert s.ros.wait_for(lambda: s.succeeded_since(t0), 10.0), \
        [d.message for _t, d in s.diags_since(t0)][-5:]
    kinds = [pm.diagnostic_values(d).get("target_kind") for _t, d in s.diags_since(t0)]
    assert "subgoal" in kinds and "goal" in kinds
    vals = [pm.diagnostic_values(d) for _t, d in s.diags_since(t0)]
    t95 = [float(v["predicted_t95_s"]) for v in vals if v.get("target_kind") == "subgoal"]
    assert t95 and all(0 < x <= 0.05 for x in t95)
    assert len(s.traj.since(t0)) >= 2


def test_node_on_a_jumping_sim_clock_holds_reports_once_and_reaches_its_goal(ros):
    """The node, the simulated driver and the (standing) other arm with use_sim_time on a
    /clock the test publishes. Mid-goal the clock jumps back 10 s (a looped bag restarting),
    later, on the next segment, forward 5 s (a paused replay resumed). After each jump the node
    reports it once at WARN, holds first (no segment planned on the old timeline reaches the
    driver: every segment starts at the arm's state when it arrives) and reaches its goal."""
    import threading

    from rcl_interfaces.msg import Log
    from rclpy.parameter import Parameter
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState

    from pls_planner.ros.node import PlsPlannerNode
    from pls_planner.ros.sim import OtherArmSim, SimDriver
    from pls_planner.lab.bench.ros.testing import Collector

    sim_time = [Parameter("use_sim_time", value=True)]
    probe = ros.node("clock_probe")
    clock_pub = probe.create_publisher(Clock, "/clock", 10)
    base = {"t": 1000.0, "m0": time.monotonic()}
    stop = threading.Event()

    def sim_now():
        return base["t"] + time.monotonic() - base["m0"]

    def publish_clock():
        while not stop.is_set():
            t = sim_now()
            msg = Clock()
            msg.clock.sec, msg.clock.nanosec = int(t), int((t - int(t)) * 1e9)
            clock_pub.publish(msg)
            time.sleep(0.004)

    th = threading.Thread(target=publish_clock, daemon=True)
    th.start()
    n_err = len(ros.errors)
    made = [probe]
    try:
        _jumping_clock_run(ros, probe, base, sim_now, n_err, made)
    finally:
        stop.set()
        th.join(1.0)
        for n in reversed(made):
            ros.remove(n)


def _jumping_clock_run(ros, probe, base, sim_now, n_err, made):
    from rcl_interfaces.msg import Log
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from pls_planner.ros.node import PlsPlannerNode
    from pls_planner.ros.sim import OtherArmSim, SimDriver
    from pls_planner.lab.bench.ros.testing import Collector

    sim_time = [Parameter("use_sim_time", value=True)]
    node = ros.add(PlsPlannerNode(parameter_overrides=sim_time + [Parameter("node.fallback_rrtconnect", value=True)],
                                  context=ros.context))
    sim = ros.add(SimDriver(parameter_overrides=sim_time, context=ros.context))
    other = ros.add(OtherArmSim(parameter_overrides=sim_time + [Parameter("autostart", value=False)], context=ros.context))
    made += [node, sim, other]
    logs = Collector(probe, Log, "/rosout", depth=1000)
    goal_pub = probe.create_publisher(JointState, "/pls_planner/goal_joints", 10)
    arrivals = []  # (sim time, the arm's state, first point, points) of each command at the driver
    set_trajectory = sim.follower.set_trajectory

    def recording(now_s, names, times, pos, vel=None, stamp_s=0.0):
        arrivals.append((now_s, sim.follower.state(now_s)[0], np.asarray(pos[0], dtype=float), len(times)))
        return set_trajectory(now_s, names, times, pos, vel, stamp_s)

    sim.follower.set_trajectory = recording

    def arm():
        return sim.follower.state(sim_now())[0]

    def jump_warnings(way):
        return [m for m in logs.messages() if m.name == "pls_planner" and f"clock jumped {way}" in m.msg]

    assert ros.wait_for(lambda: node.core.own.has_state and node.core.other.has_state
                        and goal_pub.get_subscription_count() > 0, 15.0)
    goal_pub.publish(pm.joint_state(F, UR_JOINTS, sc.G_GOAL))
    assert ros.wait_for(lambda: np.max(np.abs(arm() - sc.G_START)) > 0.1, 15.0), "the arm did not move"
    jumps = []
    for delta, way in ((-10.0, "back"), (5.0, "forward")):
        n_before = len(arrivals)
        base["t"] += delta
        jumps.append(n_before)
        assert ros.wait_for(lambda: jump_warnings(way), 5.0), [m.msg for m in logs.messages()][-5:]
        # the first command after the jump is a hold; then a segment from where the arm stopped
        seg = ros.wait_for(lambda: [a for a in arrivals[n_before:] if a[3] > 1], 10.0)
        assert seg, [a[3] for a in arrivals[n_before:]]
        assert arrivals[n_before][3] == 1, [a[3] for a in arrivals[n_before:]]
        q_seg = seg[0][1]
        if way == "back":  # the next jump once the arm is on its way on that segment
            assert ros.wait_for(lambda: np.max(np.abs(arm() - q_seg)) > 0.05
                                or np.allclose(arm(), sc.G_GOAL, atol=0.01), 10.0)
    assert ros.wait_for(lambda: node.core.goal_reached and np.allclose(arm(), sc.G_GOAL, atol=0.011), 20.0), \
        node.core.goal_status
    assert len(jump_warnings("back")) == 1 and len(jump_warnings("forward")) == 1  # reported once each
    assert all(m.level == 30 for m in jump_warnings("back") + jump_warnings("forward"))  # WARN
    assert node.core.stats["time_jumps"] == 2
    for now_s, q_arm, q_first, n in arrivals:
        if n > 1:  # every segment starts at the arm's state when it arrives: none is from an old timeline
            assert np.max(np.abs(q_first - q_arm)) <= 0.05, (now_s, q_first, q_arm)
    assert node.cycle_errors == 0 and not ros.errors[n_err:], ros.errors[n_err:][:1]


def test_load_bench_messages_and_table():
    """``pls bench load``'s pieces without DDS: the patched serialized joint states (5,000 extra
    names) read back as the node reads them; the table and targets from given phase figures."""
    from pls_planner.lab.bench.ros.load import EXTRA_NAMES, _summarize, _Template, format_load

    tpl = _Template(list(UR_JOINTS) + [f"device_{i}_joint" for i in range(EXTRA_NAMES)])
    dec = pm.JointStateDecoder(UR_JOINTS)
    for k in range(3):
        q, v = np.full(6, 0.1 * k), np.arange(6) * 0.01 * k
        s = dec.decode_cdr(tpl.bytes(123.25 + k, q, v))
        assert s.stamp_s == pytest.approx(123.25 + k) and np.allclose(s.q, q) and np.allclose(s.v, v)
    assert dec.layouts_built == 1

    def phase(load, cpu_s, msgs, p95, gap):
        return {"load": load, "duration_s": 10.0, "messages": msgs, "rate_hz": msgs / 10.0, "node_cpu_s": cpu_s,
                "node_cpu_pct": 10.0 * cpu_s, "cycles": 100, "cycle_ms_p50": 5.0, "cycle_ms_p95": p95,
                "cycle_ms_max": 2 * p95, "max_gap_s": gap, "diagnostics_lost": 0, "goals_reached": 3}

    r = _summarize([phase("none", 2.0, 0, 10.0, 0.12), phase("joint_states_1khz", 3.0, 10000, 12.0, 0.15),
                    phase("goals_100hz", 2.5, 1000, 16.0, 0.15), phase("none", 2.0, 0, 10.0, 0.11)],
                   {"6 names": {"deserialize_and_lookup_us": 80.0, "cached_decode_us": 30.0}},
                   dict(phase_s=10.0, extra_hz=100.0, fallback=True, node_command=["pls_planner"]))
    js, goals = r["phases"][1], r["phases"][2]
    assert js["per_message_us"] == pytest.approx(100.0) and js["p95_ok"] and js["gap_ok"]
    assert goals["per_message_us"] == pytest.approx(500.0) and not goals["p95_ok"] and not r["targets_met"]
    text = format_load(r)
    assert "joint_states_1khz" in text and "NOT met" in text and "p95/base" in text
    from pls_planner.lab.bench.ros.load import _phase_figures

    # cycles 1, 2, 3, 6, 7 received (4 and 5 lost): the gap 3 -> 6 is not a gap of the node's
    f = _phase_figures("none", [(0.0, 0.1 * k + (0.5 if k >= 6 else 0.0), 5.0, k) for k in (1, 2, 3, 6, 7)],
                       1.0, 10.0, 0, 0)
    assert f["max_gap_s"] == pytest.approx(0.1) and f["diagnostics_lost"] == 2


# -- goal outcomes, goal frames, speed scaling and following ----------------------------------------
def test_goal_frames_speed_scaling_and_following_without_ros(robot):
    """ROS-free parts: UR's `base` frame is base_link turned by pi about z, an extra fixed frame,
    other frames rejected naming the accepted ones; the controller's timeline under speed
    scaling; the following monitor; goal outcomes; the /diagnostics rate."""
    from pls_planner.replan.following import FollowingMonitor, SpeedScaling, scaled_trajectory
    from pls_planner.replan.goals import GoalFrames
    from pls_planner.replan.goal_status import ABORTED, ACCEPTED, CANCELED, EXECUTING, SUCCEEDED, GoalTracker
    from pls_planner.replan.report import DiagnosticsRate

    fr = GoalFrames("", "world", [1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 1.0])  # base_link at (1, 2, 0) in world
    p = np.eye(4)
    p[:3, 3] = [0.5, 0.2, 0.3]
    assert np.allclose(fr.pose_in_base_link("base", p)[:3, 3], [-0.5, -0.2, 0.3])
    assert np.allclose(fr.pose_in_base_link("/world", p)[:3, 3], [-0.5, -1.8, 0.3])
    with pytest.raises(pm.FrameError, match=r"\['base', 'base_link', 'world'\]"):
        fr.to_base_link("tool0")
    assert GoalFrames("ur_").accepted == ["ur_base", "ur_base_link"]
    # the timeline: 1.0 until 10 s, 0.3 until 12 s, paused after
    sc_ = SpeedScaling()
    assert sc_.progress(0.0, 2.0) == 2.0 and not sc_.scaled
    sc_.update(10.0, 0.3)
    sc_.update(12.0, 0.0)
    assert sc_.progress(9.0, 11.0) == pytest.approx(1.3) and sc_.progress(9.0, 20.0) == pytest.approx(1.6)
    assert sc_.factor(11.0) == 0.3 and sc_.factor() == 0.0 and sc_.scaled
    with pytest.raises(ValueError):
        sc_.update(13.0, math.nan)
    line = time_parameterize(np.stack([sc.G_START, sc.G_GOAL]), robot.velocity_limits, load_config().trajectory)
    slow, start = scaled_trajectory(line, 0.5, 0.3, 100.0)
    assert slow.duration_s == pytest.approx(line.duration_s / 0.3) and start == pytest.approx(100.0 - 0.5 / 0.3)
    assert np.allclose(slow.sample(100.0 - start)[0], line.sample(0.5)[0])
    # following: within the tolerance of the last lag_s of the timeline; stuck at the start: not
    mon = FollowingMonitor(tolerance_rad=0.1, timeout_s=0.3, lag_s=0.25)
    assert mon.check(line, 0.6, line.sample(0.45)[0], 0.0).following  # lagging 0.15 s
    assert mon.check(line, 0.6, sc.G_START, 0.0).following  # off, not yet for timeout_s
    v = mon.check(line, 0.9, sc.G_START, 0.35)
    assert not v.following and v.error_rad > 0.1 and v.off_for_s == pytest.approx(0.35)
    # goal outcomes
    seen = []
    tr = GoalTracker(keep=3, sink=lambda recs: seen.append([(r.seq, r.status) for r in recs]))
    a = tr.add(1, 0.0, True)
    tr.set_active(EXECUTING)
    tr.set_active(CANCELED, "preempted")
    tr.add(2, 1.0, True)
    tr.add(3, 2.0, False, "rejected: IK")
    assert tr.active().seq == 2 and len(a.uuid) == 16
    tr.set_active(SUCCEEDED)
    assert seen[:3] == [[(1, ACCEPTED)], [(1, EXECUTING)], [(1, CANCELED)]] and len(seen) == 6
    assert seen[-1] == [(1, CANCELED), (2, SUCCEEDED), (3, ABORTED)]
    assert tr.active() is None and len(tr.records()) == 3
    rate = DiagnosticsRate(1.0)
    assert [rate.due(t, lv) for t, lv in ((0.0, 0), (0.5, 0), (0.6, 1), (0.7, 1), (1.7, 1))] == [True, False, True,
                                                                                                 False, True]


def _goal_history(s):
    """{uuid hex: its statuses in the order ~/goal_status showed them}, goals in order of appearance."""
    hist = {}
    for m in s.goal_status.messages():
        for u, st in pm.goal_statuses(m):
            h = hist.setdefault(u, [])
            if not h or h[-1] != st:
                h.append(st)
    return hist


def _new_goal(s, known, timeout_s=5.0):
    """The uuid of the first goal on ~/goal_status not in ``known``."""
    got = s.ros.wait_for(lambda: [u for u in _goal_history(s) if u not in known], timeout_s)
    assert got, _goal_history(s)
    return got[0]


def _ended(s, uid, timeout_s):
    from pls_planner.replan.goal_status import TERMINAL

    return s.ros.wait_for(lambda: _goal_history(s).get(uid, [0])[-1] in TERMINAL and _goal_history(s)[uid], timeout_s)


def _pose_msg(frame, T):
    import pinocchio as pin

    quat = pin.Quaternion(T[:3, :3])
    return pm.pose_stamped(F, frame, T[:3, 3], [quat.x, quat.y, quat.z, quat.w])


def test_node_goal_outcomes_pose_in_base_frame_then_preempted(stack, robot):
    """A pose goal in UR's `base` frame: ACCEPTED -> EXECUTING -> SUCCEEDED on ~/goal_status (a
    transient-local topic: what a late subscriber sees too); a second goal preempts a third's
    predecessor: CANCELED, then the new one SUCCEEDED."""
    from pls_planner.replan.goal_status import ACCEPTED, CANCELED, EXECUTING, SUCCEEDED
    from pls_planner.replan.goals import BASE_TO_BASE_LINK

    s = stack()
    T = robot.fk(sc.G_GOAL)
    s.goal_pose.publish(_pose_msg("base", np.linalg.inv(BASE_TO_BASE_LINK) @ T))
    g1 = _new_goal(s, set())
    assert _ended(s, g1, 15.0) == [ACCEPTED, EXECUTING, SUCCEEDED], [d.message for _t, d in s.diag.items[-5:]]
    assert np.allclose(robot.fk(pm.joint_state_to_q(s.states.last(), UR_JOINTS)), T, atol=0.02)
    # preemption: goal 2 while its segment runs, then goal 3
    goal_b = np.array([0.0, -1.4, 1.6, -1.8, -1.571, -1.5])
    s.send_joint_goal(goal_b)
    g2 = _new_goal(s, {g1})
    assert s.ros.wait_for(lambda: _goal_history(s)[g2][-1] == EXECUTING, 10.0)
    q0 = pm.joint_state_to_q(s.states.last(), UR_JOINTS)
    assert s.ros.wait_for(lambda: np.max(np.abs(pm.joint_state_to_q(s.states.last(), UR_JOINTS) - q0)) > 0.05, 10.0)
    s.send_joint_goal(sc.G_START)
    g3 = _new_goal(s, {g1, g2})
    assert _ended(s, g3, 20.0) == [ACCEPTED, EXECUTING, SUCCEEDED]
    assert _goal_history(s)[g2] == [ACCEPTED, EXECUTING, CANCELED]
    assert np.allclose(pm.joint_state_to_q(s.states.last(), UR_JOINTS), sc.G_START, atol=0.011)
    # a late subscriber gets the latest array at once (transient-local), all three goals in it
    from action_msgs.msg import GoalStatusArray
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    late = []
    s.probe.create_subscription(GoalStatusArray, "/pls_planner/goal_status", late.append,
                                QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                           durability=DurabilityPolicy.TRANSIENT_LOCAL))
    assert s.ros.wait_for(lambda: late, 5.0)
    assert pm.goal_statuses(late[-1])[-3:] == [(g1, SUCCEEDED), (g2, CANCELED), (g3, SUCCEEDED)]


def test_node_cancel_holds_the_arm_and_cancels_the_goal(stack):
    from std_srvs.srv import Trigger

    from pls_planner.replan.goal_status import ACCEPTED, CANCELED, EXECUTING

    s = stack()
    client = s.probe.create_client(Trigger, "/pls_planner/cancel")
    assert client.wait_for_service(timeout_sec=5.0)
    s.send_joint_goal(sc.G_GOAL)
    g = _new_goal(s, set())
    assert s.ros.wait_for(lambda: _goal_history(s)[g][-1] == EXECUTING, 10.0)
    assert s.ros.wait_for(lambda: np.max(np.abs(pm.joint_state_to_q(s.states.last(), UR_JOINTS) - sc.G_START)) > 0.1,
                          10.0)
    t_cancel = s.now()
    fut = client.call_async(Trigger.Request())
    assert s.ros.wait_for(fut.done, 5.0)
    assert fut.result().success and g in fut.result().message, fut.result().message
    assert _ended(s, g, 2.0) == [ACCEPTED, EXECUTING, CANCELED]
    held = s.traj.since(t_cancel)
    assert held and len(held[0][1].points) == 1  # a hold, and nothing after it
    s.ros.wait_for(lambda: False, 1.0)
    assert all(len(m.points) == 1 for _t, m in s.traj.since(t_cancel))
    q = pm.joint_state_to_q(s.states.last(), UR_JOINTS)
    assert np.max(np.abs(np.asarray(s.states.last().velocity))) < 1e-3  # at rest ...
    assert np.max(np.abs(q - sc.G_GOAL)) > 0.1  # ... short of the goal
    assert np.allclose(q, np.asarray(held[0][1].points[0].positions), atol=0.05)
    # nothing to cancel now
    fut = client.call_async(Trigger.Request())
    assert s.ros.wait_for(fut.done, 5.0) and not fut.result().success


def test_node_unreachable_pose_ends_aborted_and_diagnostics_at_one_hertz(stack):
    """An unreachable pose: ABORTED, the reason on /diagnostics (ERROR at once: a level change)
    and in the cycle report; /diagnostics comes about once a second, ~/cycle every cycle."""
    from pls_planner.replan.goal_status import ABORTED

    s = stack()
    t0 = s.now()
    s.ros.wait_for(lambda: False, 2.0)
    n_diag, n_cycle = len(s.diagnostics.since(t0)), len(s.diag.since(t0))
    assert 1 <= n_diag <= 4 and n_cycle >= 12, (n_diag, n_cycle)
    t1 = s.now()
    s.goal_pose.publish(pm.pose_stamped(F, "base_link", [3.0, 0.0, 0.5], [0, 0, 0, 1]))
    g = _new_goal(s, set())
    assert _ended(s, g, 3.0) == [ABORTED]
    err = s.ros.wait_for(lambda: [(t, d.status[0]) for t, d in s.diagnostics.since(t1)
                                  if pm.byte_value(d.status[0].level) == pm.ERROR], 3.0)
    assert err and "rejected" in err[0][1].message and "IK" in err[0][1].message
    cyc = [t for t, d in s.diag.since(t1) if pm.byte_value(d.status[0].level) == pm.ERROR]
    assert err[0][0] - cyc[0] < 0.5  # not held back until the next second
    vals = pm.diagnostic_values(err[0][1])
    assert vals["goal_id"] == g and vals["goal_state"] == "ABORTED" and "IK" in vals["goal_reason"]
    # another frame: rejected, naming the accepted ones
    s.goal_pose.publish(pm.pose_stamped(F, "world", [0.5, 0.2, 0.4], [1, 0, 0, 0]))
    g2 = _new_goal(s, {g})
    assert _ended(s, g2, 3.0) == [ABORTED]
    assert s.ros.wait_for(lambda: [d for _t, d in s.diag.since(t1) if "accepted frames: ['base', 'base_link']"
                                   in d.status[0].message], 3.0)


def _on_timeline(msg, t_seg, factor):
    """Segment ``msg`` (received at ``t_seg``) as the controller runs it at speed scaling ``factor``."""
    times, pos, vel = pm.trajectory_points(msg, UR_JOINTS)
    slow = msg.__class__(joint_names=list(msg.joint_names), points=[])
    for t, p in zip(times / factor, pos):
        slow.points.append(pm.build._point(F, p, None, None, float(t)))
    return slow


def test_node_checks_the_running_segment_on_the_speed_scaled_timeline(stack, robot, cfg):
    """With the speed scaling at 0.3 the other arm starts, once the first segment is out (and
    after it would have ended at full speed), across the middle of that segment: there the arm
    is on the slowed timeline, not on the nominal one (it would be resting at the goal). The
    node holds before they would meet."""
    holder = {}
    t0 = _first_segment_trigger(holder)

    def other(t):
        start = t0()
        if start is None or t < start + 1.6:
            return sc.P_RIGHT
        return p_at(max(0.0, 1.2 - 1.2 * (t - start - 1.6)))

    s = stack(other=other, sim_params=[("speed_scaling", 0.3)])
    holder["stack"] = s
    assert s.ros.wait_for(lambda: s.node.core.scaling.factor() == pytest.approx(0.3), 5.0)
    t_goal = s.send_joint_goal(sc.G_GOAL)
    first = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t_goal) if len(m.points) > 2], 10.0)
    assert first, [d.message for _t, d in s.diags_since(t_goal)]
    t_seg, seg = first[0]
    assert s.ros.wait_for(t0, 2.0) == t_seg
    assert _collision_time(robot, cfg, t_seg, seg, other) is None  # nominal timeline: clear
    t_meet = _collision_time(robot, cfg, t_seg, _on_timeline(seg, t_seg, 0.3), other)
    assert t_meet is not None and t_meet > t_seg + 1.6  # slowed timeline: they would meet
    hold = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t_seg + 1e-6) if len(m.points) == 1], 10.0)
    assert hold, [d.message for _t, d in s.diags_since(t_seg)]
    t_hold, msg = hold[0]
    assert t_seg + 1.6 < t_hold < t_meet, [(round(t - t_seg, 3), d.message) for t, d in s.diags_since(t_seg)
                                           if "executing" not in d.message]
    # the cycle that held: for the predicted collision, with the running segment on the 0.3 timeline
    warn = s.ros.wait_for(lambda: [d for t, d in s.diags_since(t_seg)
                                   if "hold: predicted collision" in pm.diagnostic_values(d).get("events", "")], 5.0)
    assert warn and pm.byte_value(warn[0].level) == pm.WARN, [d.message for _t, d in s.diags_since(t_seg)][-5:]
    assert float(pm.diagnostic_values(warn[0])["speed_scaling"]) == pytest.approx(0.3)
    s.ros.wait_for(lambda: False, 1.0)
    _assert_no_contact(s, robot, t_goal)


def test_node_reports_an_arm_that_does_not_follow_and_holds(stack):
    """The controller refuses every trajectory (inactive): within 1 s of the first segment the
    node reports that the arm does not follow (ERROR, on /diagnostics at once) and holds; it
    plans again from the measured state later (node.not_following_abort_s 0: it never gives up), and
    once the controller is active the goal succeeds."""
    from rclpy.parameter import Parameter

    from pls_planner.replan.goal_status import SUCCEEDED

    s = stack(sim_params=[("controller_active", False)], overrides=[("node.not_following_abort_s", 0.0)])
    t_goal = s.send_joint_goal(sc.G_GOAL)
    g = _new_goal(s, set())
    first = s.ros.wait_for(lambda: [(t, m) for t, m in s.traj.since(t_goal) if len(m.points) > 2], 10.0)
    assert first
    t_seg = first[0][0]
    err = s.ros.wait_for(lambda: [(t, d) for t, d in s.diags_since(t_seg) if "does not follow" in d.message], 3.0)
    assert err, [d.message for _t, d in s.diags_since(t_seg)]
    t_err, d = err[0]
    assert t_err - t_seg <= 1.0 and pm.byte_value(d.level) == pm.ERROR
    held = [(t, m) for t, m in s.traj.since(t_seg + 1e-6) if len(m.points) == 1]
    assert held and held[0][0] - t_seg <= 1.0
    assert np.allclose(np.asarray(held[0][1].points[0].positions), sc.G_START, atol=1e-3)  # where it stands
    assert s.ros.wait_for(lambda: [x for t, x in s.diagnostics.since(t_seg) if "does not follow" in x.status[0].message],
                          2.0)
    assert s.sim.refused >= 2
    # planned again from the measured state after following.retry_s; with the controller active it follows
    s.sim.set_parameters([Parameter("controller_active", value=True)])
    assert _ended(s, g, 20.0)[-1] == SUCCEEDED
    again = [m for t, m in s.traj.since(t_err) if len(m.points) > 2]
    assert again and np.allclose(pm.trajectory_points(again[0], UR_JOINTS)[1][0], sc.G_START, atol=0.01)


def test_closed_loop_goal_given_up_after_its_timeout_without_ros(robot, cfg):
    """node.goal_timeout_s: a goal not reached in time ends ABORTED, the arm held short of it."""
    from pls_planner.sim.closed_loop import run_closed_loop
    from pls_planner.replan.goal_status import ABORTED, EXECUTING

    core = PlannerCore(robot, cfg, NodeSettings(other_arm_enabled=False, fallback_rrtconnect=True, goal_timeout_s=0.5),
                       (sc.TABLE,), clock=time.monotonic)
    seen = []
    core.goals.sink = lambda recs: seen.append(recs[-1].status)
    log = run_closed_loop(core, sc.G_START, sc.G_GOAL, None, 2.0)
    rec = core.goals.records()[-1]
    assert rec.status == ABORTED and "given up" in rec.reason and EXECUTING in seen, (rec, log.messages[-3:])
    assert not core.goal_reached and core.goal is None and core.segment.is_hold
    assert np.max(np.abs(log.own_q[-1] - sc.G_GOAL)) > 0.05


def test_node_waits_through_a_paused_program_and_goes_on(stack):
    """Speed scaling 0 (the program paused on the pendant) mid-segment: the arm stands, the
    node neither holds nor reports it as not following; resumed, the segment runs on to the goal."""
    from rclpy.parameter import Parameter

    from pls_planner.replan.goal_status import ACCEPTED, EXECUTING, SUCCEEDED

    s = stack()
    s.send_joint_goal(sc.G_GOAL)
    g = _new_goal(s, set())
    assert s.ros.wait_for(lambda: np.max(np.abs(pm.joint_state_to_q(s.states.last(), UR_JOINTS) - sc.G_START)) > 0.1,
                          10.0)
    s.sim.set_parameters([Parameter("paused", value=True)])
    assert s.ros.wait_for(lambda: s.node.core.scaling.factor() == 0.0, 2.0)
    t_pause = s.now()
    s.ros.wait_for(lambda: False, 1.5)
    q = [pm.joint_state_to_q(m, UR_JOINTS) for t, m in s.states.since(t_pause + 0.2)]
    assert np.max(np.abs(np.array(q) - q[0])) < 1e-6  # stood still
    # nothing sent while paused; unless the in-process driver's states went stale for a moment (a
    # loaded machine: the node then holds and replans, which is right, and the arm still stands)
    sent = s.traj.since(t_pause)
    stale = [t for t, d in s.diags_since(t_pause) if pm.byte_value(d.level) == pm.STALE]
    assert not sent or stale, [(round(t - t_pause, 3), d.message)
                               for t, d in s.diags_since(t_pause) if "paused" not in d.message]
    msgs = [d.message for _t, d in s.diags_since(t_pause)]
    assert not [m for m in msgs if "follow" in m] and any("paused (speed scaling 0)" in m for m in msgs), msgs
    s.sim.set_parameters([Parameter("paused", value=False)])
    assert _ended(s, g, 10.0) == [ACCEPTED, EXECUTING, SUCCEEDED]
    assert np.allclose(pm.joint_state_to_q(s.states.last(), UR_JOINTS), sc.G_GOAL, atol=0.011)
