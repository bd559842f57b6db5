"""``pls bench latency``: how fast the node reacts, started as its own process the way an
integrator starts it.

Three processes on an isolated ROS domain: the ``pls_planner`` node (its console script, with the
shipped parameter file), the simulated UR10e driver (``pls_sim``) and this bench. The bench plays
the other arm (it publishes ``/other_arm/joint_states`` at 125 Hz) and measures, each over
``events`` events:

- **goal -> first trajectory**: a small wrist goal is sent on ``~/goal_joints``; the time until the
  first JointTrajectory of more than one point arrives;
- **cut-in -> hold**: while the arm runs a segment across the table, the other arm jumps into the
  rest of that segment; the time until the node's one-point hold arrives;
- **stale -> STALE**: the driver process is frozen (SIGSTOP); the time from when its joint states
  became stale (last state + ``node.joint_state_timeout_s``) until the node's cycle report says STALE;
- the node's cycle time p50/p95/max, from its own reports over the whole run.

Each figure is measured for every requested way of starting the node (``unpinned``: as its console
script starts it; ``pinned``: under ``taskset -c CPU``), one after the other in one run.
"""

from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.qos import qos_profile_sensor_data

from pls_planner.config import default_config_path, load_config
from pls_planner.robot import UR_JOINTS
from pls_planner.sim import scenario as sc

log = logging.getLogger("pls_planner.bench.latency")

TRAJ_TOPIC = "/scaled_joint_trajectory_controller/joint_trajectory"
DIAG_TOPIC = "/pls_planner/cycle"  # the node's report of every cycle (/diagnostics comes at ~1 Hz)
STALE_LEVEL = 3
WRIST_STEP_RAD = 0.25
OTHER_RATE_HZ = 125.0
OTHER_REST = sc.P_RIGHT
CUT_IN_PANS = np.linspace(1.0, -1.2, 45)
CUT_IN_AHEAD_S = 0.15  # the other arm blocks the segment from this far ahead of the arm [s] ...
CUT_IN_MIN_LEFT_S = 0.5  # ... of a segment with at least this much left to run [s]
# ways of starting the node: as configured, pinned under taskset, or with another executor
MODE_EXECUTORS = {"multi-thread": "multi"}
MODES = ("unpinned", "pinned", *MODE_EXECUTORS)


@dataclass
class LatencyFigures:
    """What one way of starting the node gave; every time in milliseconds."""

    mode: str
    goal_to_trajectory_ms: list[float] = field(default_factory=list)
    cut_in_to_hold_ms: list[float] = field(default_factory=list)
    stale_to_report_ms: list[float] = field(default_factory=list)
    cycle_ms: list[float] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)

    def skip(self, why: str) -> None:
        self.skipped[why] = self.skipped.get(why, 0) + 1

    def summary(self) -> dict[str, Any]:
        def stats(v: list[float]) -> dict[str, Any]:
            if not v:
                return {"n": 0}
            a = np.asarray(v, dtype=float)
            return {"n": int(a.size), "p50": round(float(np.percentile(a, 50)), 1),
                    "p95": round(float(np.percentile(a, 95)), 1), "max": round(float(a.max()), 1)}

        return {"mode": self.mode, "goal_to_trajectory_ms": stats(self.goal_to_trajectory_ms),
                "cut_in_to_hold_ms": stats(self.cut_in_to_hold_ms),
                "stale_to_report_ms": stats(self.stale_to_report_ms), "cycle_ms": stats(self.cycle_ms),
                "skipped": dict(self.skipped),
                "each_ms": {k: [round(v, 1) for v in getattr(self, k)]
                            for k in ("goal_to_trajectory_ms", "cut_in_to_hold_ms", "stale_to_report_ms")}}


class _Observer:
    """The bench's own node: the other arm's publisher and the collectors."""

    def __init__(self, ros: Any):
        import pls_msgs_py as pm
        from diagnostic_msgs.msg import DiagnosticArray
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory

        from .testing import Collector

        self.pm = pm
        self.f = pm.as_factory(None)
        self.node = ros.node("pls_latency_bench")
        self.trajs = Collector(self.node, JointTrajectory, TRAJ_TOPIC, depth=500)
        self.diags = Collector(self.node, DiagnosticArray, DIAG_TOPIC, depth=500)
        self._lock = threading.Lock()
        self._own: tuple[float, np.ndarray, np.ndarray] | None = None
        self.node.create_subscription(JointState, "/joint_states", self._on_own, qos_profile_sensor_data)
        self.goal_pub = self.node.create_publisher(JointState, "/pls_planner/goal_joints", 10)
        self.other_pub = self.node.create_publisher(JointState, sc.OTHER_TOPIC, 20)
        self.other_names = tuple(sc.OTHER_PREFIX + n for n in UR_JOINTS)
        self.other_q = np.asarray(OTHER_REST, dtype=float)
        self.node.create_timer(1.0 / OTHER_RATE_HZ, self._publish_other)

    def now(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def _on_own(self, msg: Any) -> None:
        t = self.now()
        try:
            q = self.pm.joint_state_to_q(msg, UR_JOINTS)
        except Exception:  # noqa: BLE001 - not the arm's joints
            return
        v = np.asarray(msg.velocity, dtype=float) if len(msg.velocity) == len(q) else np.zeros(6)
        with self._lock:
            self._own = (t, q, v)

    def own(self) -> tuple[float, np.ndarray, np.ndarray] | None:
        with self._lock:
            return self._own

    def _publish_other(self) -> None:
        with self._lock:
            q = self.other_q.copy()
        self.other_pub.publish(self.pm.joint_state(self.f, self.other_names, q, np.zeros(6), stamp_s=self.now()))

    def set_other(self, q: np.ndarray) -> float:
        with self._lock:
            self.other_q = np.asarray(q, dtype=float)
        self._publish_other()
        return self.now()

    def send_goal(self, q: np.ndarray) -> float:
        t = self.now()
        self.goal_pub.publish(self.pm.joint_state(self.f, UR_JOINTS, q))
        return t

    def first_trajectory_after(self, t0: float, hold: bool) -> tuple[float, Any] | None:
        for t, m in self.trajs.since(t0):
            if (len(m.points) == 1) == hold:
                return t, m
        return None

    def diag_after(self, t0: float, pred) -> tuple[float, Any] | None:
        for t, m in self.diags.since(t0):
            if len(m.status) and pred(m.status[0]):
                return t, m.status[0]
        return None

    def at_rest_near(self, q: np.ndarray, tol: float = 0.011) -> bool:
        own = self.own()
        return own is not None and float(np.max(np.abs(own[1] - q))) <= tol and float(np.max(np.abs(own[2]))) < 0.02

    def cycle_ms(self, t0: float) -> list[float]:
        out = []
        for _t, m in self.diags.since(t0):
            if len(m.status):
                v = self.pm.diagnostic_values(m.status[0]).get("cycle_ms")
                try:
                    out.append(float(v))
                except (TypeError, ValueError):
                    pass
        return [v for v in out if np.isfinite(v)]


def _cut_in_pose(world: Any, traj_msg: Any, t_start: float, now: float) -> np.ndarray | None:
    """An other-arm configuration on its sweep that blocks the running segment (received at
    ``t_start``, run from then on) between ``CUT_IN_AHEAD_S`` from ``now`` and its end, but not
    the arm where it is ``now`` (None: the segment ends too soon, or no pan angle does that)."""
    times = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in traj_msg.points])
    pts = np.array([p.positions for p in traj_msg.points], dtype=float)
    if len(pts) < 2 or t_start + times[-1] - now < CUT_IN_MIN_LEFT_S:
        return None
    ts = np.arange(now - t_start + CUT_IN_AHEAD_S, times[-1], 0.02)
    ahead = np.stack([np.interp(ts, times, pts[:, j]) for j in range(pts.shape[1])], axis=1)
    q_now = np.array([np.interp(now - t_start, times, pts[:, j]) for j in range(pts.shape[1])])
    for pan in CUT_IN_PANS:
        q_other = np.asarray(OTHER_REST, dtype=float).copy()
        q_other[0] = pan
        world.set_other_arm_q(0, q_other)
        if world.collides(q_now):
            continue
        if any(world.collides(q) for q in ahead):
            return q_other
    return None


def _measure(mode: str, *, events: int, cpu: int | None, config: Path, logs: Path,
             ready_timeout_s: float = 90.0) -> LatencyFigures:
    from pls_planner.collision import CollisionWorld
    from pls_planner.robots import load_robot
    from .testing import NodeProcess, RosHarness, console_script, isolated_ros_env

    cfg = load_config(config)
    timeout_s = float(_node_param(config, "joint_state_timeout_s", 0.2))
    robot = load_robot()
    world = CollisionWorld(robot, sc.scene(OTHER_REST), cfg.collision)
    figs = LatencyFigures(mode)
    ros_env = isolated_ros_env()
    env = {**os.environ, **ros_env, "RCUTILS_COLORIZED_OUTPUT": "0"}
    env.pop("ROS_LOCALHOST_ONLY", None)
    start = "[" + ", ".join(f"{v:.6f}" for v in sc.G_START) + "]"
    node_argv = console_script("pls_planner", ["pls_planner.ros.node"]) + ["--ros-args", "--params-file", str(config)]
    if mode in MODE_EXECUTORS:
        node_argv += ["-p", f"node.executor:={MODE_EXECUTORS[mode]}"]
    if cpu is not None:
        node_argv = ["taskset", "-c", str(cpu)] + node_argv
    driver_argv = console_script("pls_sim", ["pls_planner.ros.sim", "driver"]) + [
        "--ros-args", "-p", f"initial_positions:={start}"]
    procs: list[NodeProcess] = []
    with RosHarness(domain_id=int(ros_env["ROS_DOMAIN_ID"]), threads=2) as ros:
        obs = _Observer(ros)
        try:
            procs.append(NodeProcess(node_argv, env, logs / f"{mode}-pls_planner.log"))
            driver = NodeProcess(driver_argv, env, logs / f"{mode}-ur_sim.log")
            procs.append(driver)
            t_up = obs.now()
            ready = ros.wait_for(lambda: obs.diag_after(t_up, lambda s: "idle" in s.message) and obs.own(),
                                 ready_timeout_s)
            if not ready:
                raise RuntimeError(f"{mode}: the node and the driver did not come up in {ready_timeout_s:.0f} s; "
                                   f"see {logs}")
            t_run = obs.now()
            _goal_events(obs, ros, figs, events)
            _cut_in_events(obs, ros, world, figs, events)
            _stale_events(obs, ros, driver, figs, events, timeout_s)
            figs.cycle_ms = obs.cycle_ms(t_run)
        finally:
            for p in procs:
                p.stop()
    return figs


def _node_param(config: Path, name: str, default: float) -> float:
    from pls_planner.config import read_parameters

    flat = read_parameters(config)
    node = flat.get("node", {}) if isinstance(flat, dict) else {}
    return float(node.get(name, default)) if isinstance(node, dict) else default


def _reach(obs: _Observer, ros: Any, q: np.ndarray, timeout_s: float = 20.0) -> bool:
    return bool(ros.wait_for(lambda: obs.at_rest_near(q), timeout_s))


def _goal_events(obs: _Observer, ros: Any, figs: LatencyFigures, events: int) -> None:
    q_a = sc.G_START.copy()
    q_b = sc.G_START.copy()
    q_b[5] += WRIST_STEP_RAD
    for i in range(events):
        goal = q_b if i % 2 == 0 else q_a
        t0 = obs.send_goal(goal)
        got = ros.wait_for(lambda: obs.first_trajectory_after(t0, hold=False), 5.0, period_s=0.002)
        if got is None:
            figs.skip("goal: no trajectory")
        else:
            figs.goal_to_trajectory_ms.append((got[0] - t0) * 1e3)
        _reach(obs, ros, goal)
        time.sleep(0.1)


def _cut_in_events(obs: _Observer, ros: Any, world: Any, figs: LatencyFigures, events: int) -> None:
    """Goals alternate between the scenario's ends; the other arm, at rest out of the way, jumps
    into the rest of the first running segment that has long enough left to run."""
    ends = (sc.G_GOAL, sc.G_START)
    obs.set_other(OTHER_REST)
    _reach(obs, ros, sc.G_START.copy(), 30.0)
    for i in range(events):
        goal = ends[i % 2]
        t0 = obs.send_goal(goal)
        q_cut = None
        t_end = time.monotonic() + 10.0
        while q_cut is None and time.monotonic() < t_end and not obs.at_rest_near(goal):
            segs = [(t, m) for t, m in obs.trajs.since(t0) if len(m.points) > 1]
            if segs:
                t_seg, seg = segs[-1]
                q_cut = _cut_in_pose(world, seg, t_seg, obs.now())
            if q_cut is None:
                time.sleep(0.01)
        if q_cut is None:
            figs.skip("cut_in: no running segment long enough to block")
            _reach(obs, ros, goal, 30.0)
            continue
        t_cut = obs.set_other(q_cut)
        hold = ros.wait_for(lambda: obs.first_trajectory_after(t_cut, hold=True), 3.0, period_s=0.002)
        if hold is None:
            figs.skip("cut_in: no hold")
        else:
            figs.cut_in_to_hold_ms.append((hold[0] - t_cut) * 1e3)
        time.sleep(0.3)
        obs.set_other(OTHER_REST)
        _reach(obs, ros, goal, 30.0)


def _stale_events(obs: _Observer, ros: Any, driver: Any, figs: LatencyFigures, events: int, timeout_s: float) -> None:
    for _ in range(events):
        own = obs.own()
        if own is None:
            break
        driver.signal(signal.SIGSTOP)
        time.sleep(0.02)
        t_last = obs.own()[0]
        got = ros.wait_for(lambda: obs.diag_after(t_last, lambda s: s.level == bytes([STALE_LEVEL])
                                                  or s.level == STALE_LEVEL), 5.0, period_s=0.002)
        driver.signal(signal.SIGCONT)
        if got is None:
            figs.skip("stale: not reported")
        else:
            figs.stale_to_report_ms.append(max(0.0, (got[0] - (t_last + timeout_s)) * 1e3))
        t_back = obs.now()
        ros.wait_for(lambda: obs.diag_after(t_back + 0.05, lambda s: s.level not in (bytes([STALE_LEVEL]), STALE_LEVEL)),
                     5.0)
        time.sleep(0.2)


def run_latency_bench(out: Path | None = None, *, events: int = 20, modes: tuple[str, ...] = ("unpinned", "pinned"),
        cpu: int = 1, config: str | None = None) -> dict[str, Any]:
    """Measure each mode in turn; returns ``{"modes": [summary, ...], ...}`` and writes
    ``out/latency.json`` (and the processes' logs under ``out/logs``) when ``out`` is given."""
    out = Path(out or "out/bench_latency")
    logs = out / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    cfg_path = Path(config) if config else default_config_path()
    results = []
    for mode in modes:
        use_cpu = cpu if mode == "pinned" else None
        log.info("measuring the node %s (%d events each)", mode if use_cpu is None else f"pinned to CPU {use_cpu}",
                 events)
        results.append(_measure(mode, events=events, cpu=use_cpu, config=cfg_path, logs=logs).summary())
    report = {"events": events, "config": str(cfg_path), "cpus": os.cpu_count(),
              "loadavg_1min": round(os.getloadavg()[0], 2), "modes": results}
    (out / "latency.json").write_text(json.dumps(report, indent=2) + "\n")
    return report


def format_table(report: dict[str, Any]) -> str:
    """The figures side by side, one group of columns per mode."""
    modes = report["modes"]
    rows = [("goal -> first trajectory", "goal_to_trajectory_ms"), ("cut-in -> hold", "cut_in_to_hold_ms"),
            ("stale -> STALE reported", "stale_to_report_ms"), ("cycle time", "cycle_ms")]
    w = 30
    lines = [f"{'[ms]':26s}" + "".join(f"{m['mode']:>{w}s}" for m in modes),
             f"{'':26s}" + "".join(f"{'n':>6s}{'p50':>8s}{'p95':>8s}{'max':>8s}" for _ in modes)]
    for label, key in rows:
        cells = []
        for m in modes:
            st = m[key]
            cells.append(f"{st['n']:>6d}{st['p50']:>8.1f}{st['p95']:>8.1f}{st['max']:>8.1f}" if st["n"]
                         else f"{'-':>{w}s}")
        lines.append(f"{label:26s}" + "".join(cells))
    skipped = {m["mode"]: m["skipped"] for m in modes if m["skipped"]}
    if skipped:
        lines.append(f"skipped events: {skipped}")
    lines.append(f"machine: {report['cpus']} CPUs, load average (1 min) {report['loadavg_1min']} at the end")
    return "\n".join(lines)
