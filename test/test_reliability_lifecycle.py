"""The node's life cycle over DDS: a restart mid-motion, model files that are missing,
corrupt or for another robot, and invalid parameter values."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_planner.errors import ModelFileError
from pls_planner.robot import UR_JOINTS
from pls_planner.sim import scenario as sc
from reliability_support import Checker, F, ROOT, cfg, ros
from test_node import stack  # noqa: F401 - the node + driver + other arm stack fixture, on this module's `ros`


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
    from pls_planner.lab.bench.ros.testing import Collector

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

    from pls_planner.replan.settings import NODE_PARAMS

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
    assert not s.node.parameters_pending  # nothing was applied
