"""The node at the driver's rates: ``pls bench load --own-hz 500 --other-hz 500``.

ur_robot_driver publishes ``/joint_states`` at its controller manager's rate (500 Hz on a
UR10e), and a second UR arm does the same. The ``pls_planner`` node runs as its own process (its
console script, with the shipped parameter file). This process, on an isolated ROS domain, runs
the simulated driver's controller (it follows the node's trajectories) and publishes both arms'
joint states from two plain threads at ``own_hz`` and ``other_hz`` (serialized once, the stamp and
values patched in place: the publishers' cost stays small). Then:

- **idle** (``phase_s``): no goal; the node process's CPU use (``/proc/PID/stat``, user + system,
  in % of one core);
- **goals**: ``events`` small wrist goals, each the time from the goal to the first trajectory of
  more than one point; then ``events`` cut-ins: the other arm jumps into the rest of a running
  segment, the time until the node's one-point hold (as ``pls bench latency``); the CPU use over
  this phase too;
- over both: the largest gap between the node's cycles (the stamps of consecutive ``~/cycle``
  reports, by their number), and the rates that arrived at the node (its own count of the states
  it took, ``own_states_received`` / ``other_states_received`` in ``~/cycle``) against the rates
  sent.

Targets: idle CPU <= 20 % of a core, goal -> first trajectory median <= 50 ms, no cycle gap
> 0.2 s.
"""

from __future__ import annotations

import logging
import math
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.qos import qos_profile_sensor_data

log = logging.getLogger(__name__)

__all__ = ["run_rates_bench", "format_rates", "IDLE_CPU_TARGET_PCT", "LATENCY_TARGET_MS", "GAP_TARGET_S"]

IDLE_CPU_TARGET_PCT = 20.0
LATENCY_TARGET_MS = 50.0
GAP_TARGET_S = 0.2


class _Other:
    """The other arm's state, settable from the bench (a cut-in)."""

    def __init__(self, q: np.ndarray):
        self._q = np.asarray(q, dtype=float).copy()
        self._lock = threading.Lock()

    def set(self, q: np.ndarray) -> None:
        with self._lock:
            self._q = np.asarray(q, dtype=float).copy()

    def get(self) -> np.ndarray:
        with self._lock:
            return self._q.copy()


def _stats(v: list[float]) -> dict[str, Any]:
    if not v:
        return {"n": 0}
    a = np.asarray(v, dtype=float)
    return {"n": int(a.size), "p50": float(np.percentile(a, 50)), "p95": float(np.percentile(a, 95)),
            "max": float(a.max())}


MODES = {"polled": [], "callback": ["-p", "node.joint_states_polled:=false"]}


def run_rates_bench(own_hz: float = 500.0, other_hz: float = 500.0, *, phase_s: float = 15.0, events: int = 10,
                    config: str | None = None, fallback: bool = False, modes: tuple[str, ...] = ("polled",),
                    ready_timeout_s: float = 120.0) -> dict[str, Any]:
    """Run the idle and the goals phase for each of ``modes`` (``polled``: the shipped config;
    ``callback``: ``node.joint_states_polled`` false), one after the other; returns the figures."""
    runs = {m: _run_mode(m, own_hz, other_hz, phase_s, events, config, fallback, ready_timeout_s) for m in modes}
    return {"own_hz": own_hz, "other_hz": other_hz, "phase_s": phase_s, "events": events,
            "loadavg": os.getloadavg(), "modes": runs, "targets": runs[modes[0]]["targets"]}


def _run_mode(mode: str, own_hz: float, other_hz: float, phase_s: float, events: int, config: str | None,
              fallback: bool, ready_timeout_s: float) -> dict[str, Any]:
    from action_msgs.msg import GoalStatusArray
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    import pls_msgs_py as pm

    from pls_planner.collision import CollisionWorld
    from pls_planner.config import load_config
    from pls_planner.robot import UR_JOINTS
    from pls_planner.robots import load_robot
    from pls_planner.ros.node import CYCLE_TOPIC, GOAL_STATUS_TOPIC, RELIABLE
    from pls_planner.ros.sim import SimDriver
    from pls_planner.sim import scenario as sc

    from .latency import OTHER_REST, WRIST_STEP_RAD, _cut_in_pose
    from .load import _LoadThread, _Template, _cpu_s, _node_command
    from .testing import Collector, NodeProcess, RosHarness

    f = pm.as_factory(None)
    cfg = load_config(config)
    world = CollisionWorld(load_robot(), sc.scene(OTHER_REST), cfg.collision)
    with RosHarness(threads=2) as ros, tempfile.TemporaryDirectory(prefix="pls_rates_") as tmp:
        # the driver's controller only: its own joint states go elsewhere, the bench publishes them
        driver = ros.add(SimDriver(parameter_overrides=[
            Parameter("initial_positions", value=[float(v) for v in sc.G_START]),
            Parameter("joint_states_topic", value="/pls_rates_bench/unused_joint_states"),
            Parameter("rate_hz", value=125.0)], context=ros.context))
        probe = ros.node("pls_rates_bench")
        cycles = Collector(probe, DiagnosticArray, CYCLE_TOPIC, depth=1000)
        trajs = Collector(probe, JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory", depth=500)
        Collector(probe, GoalStatusArray, GOAL_STATUS_TOPIC, depth=50)
        goal_pub = probe.create_publisher(JointState, "/pls_planner/goal_joints", RELIABLE)
        own_pub = probe.create_publisher(JointState, "/joint_states", qos_profile_sensor_data)
        other_pub = probe.create_publisher(JointState, sc.OTHER_TOPIC, qos_profile_sensor_data)
        own_t, other_t = _Template(list(UR_JOINTS)), _Template(list(sc.OTHER_JOINTS))
        other = _Other(OTHER_REST)
        state = {"q": sc.G_START.copy(), "v": np.zeros(6)}

        def now_s() -> float:
            return driver.get_clock().now().nanoseconds * 1e-9

        def send_own() -> None:
            t = now_s()
            q, v = driver.follower.state(t)
            state["q"], state["v"] = q, v
            own_pub.publish(own_t.bytes(t, q, v))

        def send_other() -> None:
            other_pub.publish(other_t.bytes(now_s(), other.get(), np.zeros(6)))

        senders = [_LoadThread(send_own, float(own_hz)), _LoadThread(send_other, float(other_hz))]
        for s in senders:
            s.start()
        cmd = _node_command(config, fallback) + MODES[mode]
        proc = NodeProcess(cmd, dict(os.environ), Path(tmp) / "node.log")

        def reports(t0: float) -> list[tuple[float, dict[str, str], str]]:
            out = []
            for t, m in cycles.since(t0):
                if len(m.status):
                    v = dict(pm.diagnostic_values(m.status[0]))
                    v["stamp_s"] = str(pm.stamp_to_s(m.header.stamp))
                    out.append((t, v, m.status[0].message))
            return out

        def at_rest_near(q: np.ndarray) -> bool:
            return float(np.max(np.abs(state["q"] - q))) <= 0.011 and float(np.max(np.abs(state["v"]))) < 0.02

        try:
            t_up = time.monotonic()
            up = ros.wait_for(lambda: any("idle" in m for _t, _v, m in reports(0.0)) or not proc.running(),
                              ready_timeout_s)
            if not up or not proc.running():
                raise RuntimeError(f"the node did not come up: {proc.output()[-2000:]}")
            log.info("rates bench: node up in %.1f s", time.monotonic() - t_up)
            time.sleep(1.0)
            phases = {}
            # idle
            t0, cpu0, wall0 = now_s(), _cpu_s(proc.pid), time.monotonic()
            sent0 = [s.sent for s in senders]
            time.sleep(phase_s)
            cpu1, wall1 = _cpu_s(proc.pid), time.monotonic()
            phases["idle"] = _phase(reports(t0), cpu1 - cpu0, wall1 - wall0,
                                    [s.sent - a for s, a in zip(senders, sent0)])
            # goals and cut-ins
            t0, cpu0, wall0 = now_s(), _cpu_s(proc.pid), time.monotonic()
            sent0 = [s.sent for s in senders]
            latency, holds, skipped = [], [], {}
            q_a, q_b = sc.G_START.copy(), sc.G_START.copy()
            q_b[5] += WRIST_STEP_RAD

            def first_after(t: float, hold: bool) -> float | None:
                for tr, m in trajs.since(t):
                    if (len(m.points) == 1) == hold:
                        return tr
                return None

            for i in range(events):
                goal = q_b if i % 2 == 0 else q_a
                tg = now_s()
                goal_pub.publish(pm.joint_state(f, UR_JOINTS, goal))
                got = ros.wait_for(lambda: first_after(tg, hold=False), 5.0, period_s=0.002)
                if got is None:
                    skipped["goal: no trajectory"] = skipped.get("goal: no trajectory", 0) + 1
                else:
                    latency.append((got - tg) * 1e3)
                ros.wait_for(lambda: at_rest_near(goal), 20.0)
                time.sleep(0.1)
            ends = (sc.G_GOAL, sc.G_START)
            for i in range(events):
                goal = ends[i % 2]
                tg = now_s()
                goal_pub.publish(pm.joint_state(f, UR_JOINTS, goal))
                q_cut, t_end = None, time.monotonic() + 10.0
                while q_cut is None and time.monotonic() < t_end and not at_rest_near(goal):
                    segs = [(t, m) for t, m in trajs.since(tg) if len(m.points) > 1]
                    if segs:
                        q_cut = _cut_in_pose(world, segs[-1][1], segs[-1][0], now_s())
                    if q_cut is None:
                        time.sleep(0.01)
                if q_cut is None:
                    skipped["cut_in: no segment to block"] = skipped.get("cut_in: no segment to block", 0) + 1
                else:
                    tc = now_s()
                    other.set(q_cut)
                    got = ros.wait_for(lambda: first_after(tc, hold=True), 3.0, period_s=0.002)
                    if got is None:
                        skipped["cut_in: no hold"] = skipped.get("cut_in: no hold", 0) + 1
                    else:
                        holds.append((got - tc) * 1e3)
                    time.sleep(0.3)
                    other.set(OTHER_REST)
                ros.wait_for(lambda: at_rest_near(goal), 30.0)
            cpu1, wall1 = _cpu_s(proc.pid), time.monotonic()
            phases["goals"] = _phase(reports(t0), cpu1 - cpu0, wall1 - wall0,
                                     [s.sent - a for s, a in zip(senders, sent0)])
            phases["goals"].update(goal_to_trajectory_ms=_stats(latency), cut_in_to_hold_ms=_stats(holds),
                                   skipped=skipped)
        finally:
            for s in senders:
                s.stop()
            proc.stop()
    idle, goals = phases["idle"], phases["goals"]
    lat = goals["goal_to_trajectory_ms"]
    gap = max(idle["max_gap_s"], goals["max_gap_s"])
    return {"node_command": cmd, "loadavg": os.getloadavg(), "phases": phases,
            "targets": {"idle_cpu": idle["node_cpu_pct"] <= IDLE_CPU_TARGET_PCT,
                        "latency": bool(lat["n"]) and lat["p50"] <= LATENCY_TARGET_MS, "gap": gap <= GAP_TARGET_S}}


def _phase(rows: list[tuple[float, dict[str, str], str]], cpu_s: float, dur_s: float, sent: list[int]) -> dict[str, Any]:
    def num(v: dict[str, str], k: str) -> float:
        try:
            return float(v.get(k, "nan"))
        except ValueError:
            return math.nan

    recs = sorted((num(v, "cycle"), t, num(v, "own_states_received"), num(v, "other_states_received"),
                   num(v, "stamp_s"), num(v, "cycle_ms")) for t, v, _m in rows)
    arr = np.array(recs, dtype=float) if recs else np.zeros((0, 6))
    gaps = [math.nan]
    if len(arr) > 1:
        consecutive = np.diff(arr[:, 0]) == 1
        stamps = arr[:, 4] if np.all(np.isfinite(arr[:, 4])) else arr[:, 1]
        gaps = list(np.diff(stamps)[consecutive]) or [math.nan]
    span = arr[-1, 1] - arr[0, 1] if len(arr) > 1 else math.nan
    arrived = [(arr[-1, k] - arr[0, k]) / span if len(arr) > 1 and span > 0 else math.nan for k in (2, 3)]
    return {"duration_s": dur_s, "node_cpu_pct": 100.0 * cpu_s / dur_s, "cycles": len(arr),
            "cycle_ms": _stats([x for x in arr[:, 5] if np.isfinite(x)]),
            "max_gap_s": float(np.nanmax(gaps)) if np.isfinite(gaps).any() else math.nan,
            "sent_hz": [n / dur_s for n in sent], "arrived_hz": arrived}


def format_rates(r: dict[str, Any]) -> str:
    lines = [f"the node at the driver's rates: own joint states {r['own_hz']:.0f} Hz, the other arm's "
             f"{r['other_hz']:.0f} Hz (node as its own process, shipped config; polled: as shipped, callback: "
             "node.joint_states_polled false)",
             "mode      phase  node_CPU%  own sent/arrived Hz  other sent/arrived Hz  cycles  cycle_p95_ms  max_gap_s"]
    for mode, m in r["modes"].items():
        for name, p in m["phases"].items():
            lines.append(f"{mode:<9} {name:<6} {p['node_cpu_pct']:>8.1f}  {p['sent_hz'][0]:>8.0f} / "
                         f"{p['arrived_hz'][0]:<8.0f}  {p['sent_hz'][1]:>10.0f} / {p['arrived_hz'][1]:<8.0f}  "
                         f"{p['cycles']:>6}  {p['cycle_ms'].get('p95', math.nan):>12.1f}  {p['max_gap_s']:>9.3f}")
    for mode, m in r["modes"].items():
        g = m["phases"]["goals"]
        for label, key in (("goal -> first trajectory", "goal_to_trajectory_ms"), ("cut-in -> hold", "cut_in_to_hold_ms")):
            st = g[key]
            lines.append(f"{mode:<9} {label}: " + (f"n {st['n']}, p50 {st['p50']:.1f} ms, p95 {st['p95']:.1f} ms, "
                                                   f"max {st['max']:.1f} ms" if st["n"] else "none measured"))
        if g["skipped"]:
            lines.append(f"{mode:<9} skipped: {g['skipped']}")
    first = next(iter(r["modes"]))
    t = r["targets"]
    lines.append(f"targets ({first}): idle CPU <= {IDLE_CPU_TARGET_PCT:.0f} % {'met' if t['idle_cpu'] else 'NOT met'}; "
                 f"goal latency p50 <= {LATENCY_TARGET_MS:.0f} ms {'met' if t['latency'] else 'NOT met'}; "
                 f"cycle gaps <= {GAP_TARGET_S} s {'met' if t['gap'] else 'NOT met'}; load average at the end "
                 + " ".join(f"{x:.2f}" for x in r["loadavg"]))
    return "\n".join(lines)
