"""Soak benchmark of the node: ``pls bench soak --duration-s 600``.

On an isolated ROS domain: the ``pls_planner`` node (the shipped configuration and model, or
``--fallback``), the simulated UR10e driver and the second arm sweeping back and forth across the
table without end. Each runs as its own process, started by its console script and not pinned, as
an integrator starts them (``--in-process``: all three in this process, on the pinned test
harness). Goals alternate between the scenario's start and goal each
time one is reached (or after ``goal_timeout_s``), so the node replans at its 10 Hz cycle beside
a moving arm for the whole run.

Every second it samples the node process's resident memory (RSS, /proc/PID/status) and, every cycle,
the cycle time from the node's cycle topic; every 0.1 s it checks the two arms' latest measured states
for contact (no padding). Per minute: RSS at its end, cycle p50/p95/max, segments, holds, goals
reached, diagnostic levels. At the end: RSS at the start (after the first minute, the warm-up,
and before it), at the end, the growth in percent against the 10 % target, and the totals.
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.parameter import Parameter

log = logging.getLogger(__name__)

__all__ = ["rss_mb", "run_soak", "format_soak"]


def rss_mb() -> float:
    """Resident set size of this process [MiB]."""
    with open("/proc/self/status", encoding="ascii") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return math.nan


def run_soak(duration_s: float = 600.0, *, fallback: bool = False, config: str | None = None,
             goal_timeout_s: float = 20.0, other_duration_s: float = 6.0, minute_s: float = 60.0,
             in_process: bool = False, logs: str | Path | None = None) -> dict[str, Any]:
    """Run the soak for ``duration_s``; returns the figures (see the module docstring).
    ``logs``: where the processes write their output (default: a temporary directory)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    import pls_msgs_py as pm

    from pls_planner.collision import CollisionWorld
    from pls_planner.config import CollisionConfig, default_config_path, read_parameters
    from pls_planner.robot import UR_JOINTS
    from pls_planner.robots import load_robot
    from pls_planner.sim import scenario as sc
    from pls_planner.ros.node import PlsPlannerNode
    from pls_planner.replan.settings import flatten
    from pls_planner.ros.sim import OtherArmSim, SimDriver
    from .testing import NodeProcess, RosHarness, console_script

    f = pm.as_factory(None)
    rss0 = rss_mb()
    if logs is None:
        import tempfile

        logs = tempfile.mkdtemp(prefix="pls_soak_")
    logs = Path(logs)
    logs.mkdir(parents=True, exist_ok=True)
    overrides = [Parameter(k, value=v) for k, v in flatten(read_parameters(config)).items()
                 if not k.startswith("robot.")] if config else []
    if fallback:
        overrides.append(Parameter("node.fallback_rrtconnect", value=True))
    lock = threading.Lock()
    cycle_ms: list[float] = []
    levels = {0: 0, 1: 0, 2: 0, 3: 0}
    counts = {"segments": 0, "holds": 0, "reached": 0, "goals": 0, "contacts": 0, "checks": 0}
    reached_flag = threading.Event()
    latest: dict[str, Any] = {}
    contact_events: list[dict[str, Any]] = []
    procs: list[NodeProcess] = []
    with RosHarness(threads=4) as ros:
        if in_process:
            node = ros.add(PlsPlannerNode(parameter_overrides=overrides, context=ros.context))
            ros.add(SimDriver(context=ros.context))
            ros.add(OtherArmSim(parameter_overrides=[Parameter("back_and_forth", value=True),
                                                     Parameter("start_delay_s", value=0.0),
                                                     Parameter("duration_s", value=float(other_duration_s))],
                                context=ros.context))
            node_rss, node_cycle_errors = rss_mb, lambda: node.cycle_errors
        else:
            env = {**os.environ, **ros.env, "RCUTILS_COLORIZED_OUTPUT": "0"}
            env.pop("ROS_LOCALHOST_ONLY", None)
            node_argv = console_script("pls_planner", ["pls_planner.ros.node"]) + [
                "--ros-args", "--params-file", str(config or default_config_path())]
            if fallback:
                node_argv += ["-p", "node.fallback_rrtconnect:=true"]
            procs.append(NodeProcess(node_argv, env, logs / "pls_planner.log"))
            procs.append(NodeProcess(console_script("pls_sim", ["pls_planner.ros.sim", "driver"]), env,
                                     logs / "ur_sim.log"))
            procs.append(NodeProcess(console_script("pls_other_arm", ["pls_planner.ros.sim", "other_arm"]) + [
                "--ros-args", "-p", "back_and_forth:=true", "-p", "start_delay_s:=0.0", "-p",
                f"duration_s:={float(other_duration_s)}"], env, logs / "other_arm.log"))
            node_rss = procs[0].rss_mb
            node_cycle_errors = lambda: procs[0].output().count("planning cycle crashed")  # noqa: E731
        probe = ros.node("pls_soak")

        def on_diag(msg: Any) -> None:
            st = msg.status[0]
            vals = {kv.key: kv.value for kv in st.values}
            with lock:
                try:
                    cycle_ms.append(float(vals.get("cycle_ms", "nan")))
                except ValueError:
                    pass
                levels[pm.byte_value(st.level)] = levels.get(pm.byte_value(st.level), 0) + 1
            latest["diag"] = (pm.byte_value(st.level), st.message, time.monotonic())

        def on_goal_status(msg: Any) -> None:  # one message per change: the latest goal SUCCEEDED
            goals_now = pm.goal_statuses(msg)
            if goals_now and goals_now[-1][1] == SUCCEEDED:
                reached_flag.set()

        def on_traj(msg: Any) -> None:
            with lock:
                counts["holds" if len(msg.points) == 1 else "segments"] += 1
                latest["command"] = ("hold" if len(msg.points) == 1 else "segment", time.monotonic())

        def on_own(msg: Any) -> None:
            latest["own"] = pm.joint_state_to_q(msg, UR_JOINTS)

        def on_other(msg: Any) -> None:
            latest["other"] = pm.joint_state_to_q(msg, UR_JOINTS, sc.OTHER_PREFIX)

        from rclpy.qos import qos_profile_sensor_data

        from action_msgs.msg import GoalStatusArray

        from pls_planner.replan.goal_status import SUCCEEDED
        from pls_planner.ros.node import CYCLE_TOPIC, GOAL_STATUS_TOPIC, RELIABLE

        probe.create_subscription(DiagnosticArray, CYCLE_TOPIC, on_diag, RELIABLE)
        probe.create_subscription(GoalStatusArray, GOAL_STATUS_TOPIC, on_goal_status, RELIABLE)
        probe.create_subscription(JointTrajectory, "/scaled_joint_trajectory_controller/joint_trajectory", on_traj,
                                  RELIABLE)
        probe.create_subscription(JointState, "/joint_states", on_own, qos_profile_sensor_data)
        probe.create_subscription(JointState, sc.OTHER_TOPIC, on_other, qos_profile_sensor_data)
        goal_pub = probe.create_publisher(JointState, "/pls_planner/goal_joints", RELIABLE)
        robot = load_robot()
        world = CollisionWorld(robot, sc.scene(), CollisionConfig(padding_m=0.0, backend="coal"))

        def contact_check() -> None:
            if "own" in latest and "other" in latest:
                world.set_other_arm_q(0, latest["other"])
                hit = world.collides(latest["own"])
                with lock:
                    counts["checks"] += 1
                    counts["contacts"] += int(hit)
                    if hit and len(contact_events) < 20:
                        now = time.monotonic()
                        cmd, diag = latest.get("command"), latest.get("diag")
                        ev = {"t_s": round(now - t_start[0], 2), "own_q": np.round(latest["own"], 3).tolist(),
                              "other_q": np.round(latest["other"], 3).tolist(),
                              "last_command": None if cmd is None else [cmd[0], round(now - cmd[1], 2)],
                              "last_diagnostic": None if diag is None else [diag[0], diag[1][:160], round(now - diag[2], 2)]}
                        contact_events.append(ev)
                        log.warning("soak: contact %s", ev)

        t_start = [time.monotonic()]
        probe.create_timer(0.1, contact_check)
        if not ros.wait_for(lambda: goal_pub.get_subscription_count() > 0 and cycle_ms, 90.0):
            for p in procs:
                p.stop()
            raise RuntimeError(f"the node did not come up within 90 s (logs: {logs})")
        minutes: list[dict[str, Any]] = []
        rss_start = node_rss()
        t0 = t_start[0] = time.monotonic()
        goals = [sc.G_GOAL, sc.G_START]
        k_goal, t_goal = 0, -math.inf
        t_minute, n_cycles = t0, 0
        seg0 = holds0 = reached0 = 0
        log.info("soak: %.0f s, RSS %.1f MiB at start (%.1f before the nodes)", duration_s, rss_start, rss0)
        while True:
            now = time.monotonic()
            if reached_flag.is_set() or now - t_goal > goal_timeout_s:
                if reached_flag.is_set():
                    with lock:
                        counts["reached"] += 1
                reached_flag.clear()
                goal_pub.publish(pm.joint_state(f, UR_JOINTS, goals[k_goal % 2]))
                counts["goals"] += 1
                k_goal += 1
                t_goal = now
            if now - t_minute >= minute_s or now - t0 >= duration_s:
                with lock:
                    window = np.array(cycle_ms[n_cycles:], dtype=float)
                    n_cycles = len(cycle_ms)
                    seg, holds, reached = counts["segments"], counts["holds"], counts["reached"]
                    lv = dict(levels)
                window = window[np.isfinite(window)]
                row = {"minute": len(minutes) + 1, "t_s": round(now - t0, 1), "rss_mb": round(node_rss(), 1),
                       "cycles": int(len(window)),
                       "cycle_ms_p50": round(float(np.percentile(window, 50)), 2) if len(window) else math.nan,
                       "cycle_ms_p95": round(float(np.percentile(window, 95)), 2) if len(window) else math.nan,
                       "cycle_ms_max": round(float(window.max()), 2) if len(window) else math.nan,
                       "segments": seg - seg0, "holds": holds - holds0, "goals_reached": reached - reached0,
                       "levels": lv}
                seg0, holds0, reached0 = seg, holds, reached
                minutes.append(row)
                log.info("soak minute %d: RSS %.1f MiB, cycle p50 %.1f ms p95 %.1f ms, %d segments, %d holds, "
                         "%d goals reached", row["minute"], row["rss_mb"], row["cycle_ms_p50"], row["cycle_ms_p95"],
                         row["segments"], row["holds"], row["goals_reached"])
                t_minute = now
                if now - t0 >= duration_s:
                    break
            time.sleep(0.05)
        rss_end = node_rss()
        cycle_errors = node_cycle_errors()
        harness_errors = len(ros.errors)
        exit_codes = [p.stop() for p in procs]
    rss_warm = minutes[0]["rss_mb"] if minutes else rss_start
    return {
        "duration_s": duration_s, "mode": "rrtconnect" if fallback else "pls",
        "node": "in the soak's process (pinned harness)" if in_process else "its own process, unpinned",
        "exit_codes": exit_codes, "logs": str(logs),
        "rss_mb_before_nodes": round(rss0, 1), "rss_mb_start": round(rss_start, 1),
        "rss_mb_after_first_minute": rss_warm, "rss_mb_end": round(rss_end, 1),
        "rss_growth_pct": round(100.0 * (rss_end - rss_start) / rss_start, 2),
        "rss_growth_after_first_minute_pct": round(100.0 * (rss_end - rss_warm) / rss_warm, 2),
        "minutes": minutes, "cycle_errors": cycle_errors, "callback_errors": harness_errors, **counts,
        "levels": dict(levels), "contact_events": contact_events,
    }


def format_soak(r: dict[str, Any]) -> str:
    lines = [f"soak: {r['duration_s']:.0f} s, mode {r['mode']}, node {r.get('node', '?')}",
             "minute  t_s     RSS_MiB  cycles  p50_ms  p95_ms  max_ms  segments  holds  reached"]
    for m in r["minutes"]:
        lines.append(f"{m['minute']:>6}  {m['t_s']:>6.0f}  {m['rss_mb']:>7.1f}  {m['cycles']:>6}  {m['cycle_ms_p50']:>6.1f}  "
                     f"{m['cycle_ms_p95']:>6.1f}  {m['cycle_ms_max']:>6.1f}  {m['segments']:>8}  {m['holds']:>5}  "
                     f"{m['goals_reached']:>7}")
    lines.append(f"RSS: {r['rss_mb_start']:.1f} MiB at start, {r['rss_mb_after_first_minute']:.1f} after the first "
                 f"minute, {r['rss_mb_end']:.1f} at the end: growth {r['rss_growth_pct']:+.2f} % from the start, "
                 f"{r['rss_growth_after_first_minute_pct']:+.2f} % after the first minute (target < 10 %)")
    lines.append(f"segments {r['segments']}, holds {r['holds']}, goals sent {r['goals']}, reached {r['reached']}, "
                 f"contacts {r['contacts']} of {r['checks']} checks, cycle errors {r['cycle_errors']}, "
                 f"callback errors {r['callback_errors']}, diagnostic levels {r['levels']}")
    return "\n".join(lines)
