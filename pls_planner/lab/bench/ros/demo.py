"""The two-arm demo (paper IV-B, Fig. 3) over real topics.

``python -m pls_planner.lab.bench.ros.demo --out out/demo`` starts three processes on an isolated ROS domain
-- the ``pls_planner`` node, the simulated UR10e driver and the second arm -- records every topic
into ``out/demo/bag`` (MCAP), starts the second arm's right-to-left move, sends the goal, waits
until the goal is reached (or ``--timeout-s``), stops everything and writes

- ``out/demo/summary.json``: reached_goal, time_to_goal_s, collisions (contact events of the two
  arms, no padding, from the recorded joint states), collision_samples, min_clearance_m (our arm
  to the other arm), min_clearance_static_m, cycle_ms_p50/p95 (the node's cycle time from its
  diagnostics), segments (trajectories commanded, holds not counted), holds, mode;
- ``out/demo/snapshots.png``: six snapshots like Fig. 3 (gray: our arm, pink: the other arm,
  yellow: the subgoal of the segment being executed, green: the goal);
- ``out/demo/logs/``: each process's output.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from pls_planner.config import PACKAGE_ROOT, default_config_path
from pls_planner.robot import UR_JOINTS, Robot, pose_to_se3
from pls_planner.robots import load_robot
from pls_planner.sim import scenario as sc
from .testing import Collector, RosHarness, isolated_ros_env

log = logging.getLogger("pls_planner.demo")
TRAJ_TOPIC = "/scaled_joint_trajectory_controller/joint_trajectory"


def _launch(name: str, args: list[str], env: dict[str, str], logs: Path) -> Any:
    """``args``: a console script's name and its arguments, or ``-m module ...``; its own,
    unpinned process (as an integrator starts it), output in ``logs/NAME.log``."""
    from .testing import NodeProcess, console_script

    argv = [sys.executable, "-u", *args] if args[0] == "-m" else console_script(args[0], _MODULES[args[0]]) + args[1:]
    return NodeProcess(argv, env, logs / f"{name}.log", cwd=str(PACKAGE_ROOT))


_MODULES = {"pls_planner": ["pls_planner.ros.node"], "pls_sim": ["pls_planner.ros.sim", "driver"],
            "pls_other_arm": ["pls_planner.ros.sim", "other_arm"]}


def _stop(procs: list[Any]) -> None:
    for p in procs:
        p.stop()


def run_demo(out: Path, *, timeout_s: float = 40.0, goal_after_s: float = 2.0, other_duration_s: float = 8.0,
        fallback: bool = False, config: str | None = None, ready_timeout_s: float = 90.0) -> dict[str, Any]:
    """Run the demo into ``out``; returns the summary."""
    import pls_msgs_py as pm
    from action_msgs.msg import GoalStatusArray
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Empty

    from pls_planner.replan.goal_status import SUCCEEDED, TERMINAL
    from pls_planner.ros.node import CYCLE_TOPIC, GOAL_STATUS_TOPIC

    out.mkdir(parents=True, exist_ok=True)
    bag = out / "bag"
    if bag.exists():
        shutil.rmtree(bag)
    logs = out / "logs"
    logs.mkdir(exist_ok=True)
    ros_env = isolated_ros_env()
    env = {**os.environ, **ros_env, "PYTHONPATH": os.pathsep.join([str(PACKAGE_ROOT), os.environ.get("PYTHONPATH", "")]),
           "RCUTILS_COLORIZED_OUTPUT": "0"}
    env.pop("ROS_LOCALHOST_ONLY", None)
    cfg_path = str(config or default_config_path())
    node_args = ["pls_planner", "--ros-args", "--params-file", cfg_path]
    if fallback:
        node_args += ["-p", "node.fallback_rrtconnect:=true"]
    start = "[" + ", ".join(f"{v:.6f}" for v in sc.G_START) + "]"
    procs: list[Any] = []
    recorder = None
    with RosHarness(domain_id=int(ros_env["ROS_DOMAIN_ID"]), threads=2) as ros:
        node = ros.node("pls_demo")
        diag = Collector(node, DiagnosticArray, CYCLE_TOPIC)
        goal_status = Collector(node, GoalStatusArray, GOAL_STATUS_TOPIC)
        start_pub = node.create_publisher(Empty, "/other_arm_sim/start", 10)
        goal_pub = node.create_publisher(JointState, "/pls_planner/goal_joints", 10)
        try:
            # the recorder first, in its own process: every topic, discovered as it appears
            recorder = _launch("recorder", ["-m", "pls_planner.ros.bags", "record", "--out", str(bag.resolve())], env, logs)
            procs.append(_launch("pls_planner", node_args, env, logs))
            procs.append(_launch("ur_sim", ["pls_sim", "--ros-args", "-p", f"initial_positions:={start}"], env, logs))
            procs.append(_launch("other_arm", ["pls_other_arm", "--ros-args", "-p",
                                               "autostart:=false", "-p", "start_delay_s:=0.0", "-p",
                                               f"duration_s:={float(other_duration_s)}"], env, logs))
            log.info("domain %s: started the recorder, the node, the simulated driver and the other arm", ros.domain_id)
            # subscribers expected per topic: the recorder, and the node, a simulator or this probe
            recorded = {"/joint_states": 2, sc.OTHER_TOPIC: 2, TRAJ_TOPIC: 2, "/diagnostics": 1, CYCLE_TOPIC: 2,
                        GOAL_STATUS_TOPIC: 2,
                        "/other_arm_sim/start": 2, "/pls_planner/goal_joints": 2}
            ready = ros.wait_for(lambda: any("idle" in d.status[0].message for d in diag.messages()) and all(
                node.count_subscribers(t) >= n for t, n in recorded.items()), ready_timeout_s)
            if not ready:
                raise RuntimeError(f"the processes did not come up within {ready_timeout_s:.0f} s; see {logs}")
            time.sleep(0.5)
            start_pub.publish(Empty())
            t_start = time.monotonic()
            ros.wait_for(lambda: time.monotonic() - t_start >= goal_after_s, goal_after_s + 1.0)
            goal_pub.publish(pm.joint_state(pm.as_factory(None), UR_JOINTS, sc.G_GOAL))
            log.info("goal sent %.1f s into the other arm's move", time.monotonic() - t_start)
            # the goal's outcome from ~/goal_status: the goal that appeared after sending, ended
            known = {u for m in goal_status.messages() for u, _st in pm.goal_statuses(m)}

            def outcome() -> int | None:
                last = goal_status.last()
                ended = [st for u, st in (pm.goal_statuses(last) if last is not None else []) if u not in known]
                return ended[-1] if ended and ended[-1] in TERMINAL else None

            ended = ros.wait_for(outcome, timeout_s)
            log.info("goal %s", "succeeded" if ended == SUCCEEDED else f"ended with status {ended}")
            # keep recording until the other arm has finished its move
            ros.wait_for(lambda: time.monotonic() - t_start > other_duration_s + 0.5, other_duration_s + 1.0)
        finally:
            _stop(procs)
            if recorder is not None:
                _stop([recorder])  # after the others: it writes what is still queued, then closes the bag
    summary = analyze(bag, out / "snapshots.png")
    summary["mode"] = _mode_from_log(logs / "pls_planner.log")
    summary["bag"] = str(bag)
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def _mode_from_log(path: Path) -> str:
    try:
        text = path.read_text()
    except OSError:
        return "unknown"
    return "rrtconnect_fallback" if "RRTConnect fallback" in text else ("pls" if "mode PLS" in text else "unknown")


def _stamp(msg: Any) -> float:
    return float(msg.header.stamp.sec) + 1e-9 * float(msg.header.stamp.nanosec)


def analyze(bag: Path, png: Path | None = None) -> dict[str, Any]:
    """Summary of a recorded demo bag (see the module docstring); draws ``png`` when given."""
    import pls_msgs_py as pm

    from pls_planner.config import load_config
    from pls_planner.ros.bags import read_bag
    from pls_planner.sim.closed_loop import collisions_over_time

    cfg = load_config()
    robot = load_robot()
    data = read_bag(bag)
    own = data.get("/joint_states", [])
    other = data.get(sc.OTHER_TOPIC, [])
    if not own or not other:
        raise RuntimeError(f"{bag}: no joint states recorded")
    t_own = np.array([_stamp(m) for _t, m in own])
    q_own = np.array([pm.joint_state_to_q(m, UR_JOINTS) for _t, m in own])
    t_oth = np.array([_stamp(m) for _t, m in other])
    q_oth = np.array([pm.joint_state_to_q(m, UR_JOINTS, sc.OTHER_PREFIX) for _t, m in other])
    goals = data.get("/pls_planner/goal_joints", [])
    t_goal = goals[0][0] * 1e-9 if goals else t_own[0]
    trajs = [(t * 1e-9, m) for t, m in data.get(TRAJ_TOPIC, [])]
    from pls_planner.ros.node import CYCLE_TOPIC

    cycles = data.get(CYCLE_TOPIC) or data.get("/diagnostics", [])  # (bags recorded before the cycle topic)
    diags = [(t * 1e-9, m.status[0]) for t, m in cycles if len(m.status)]
    cycle_ms = np.array([float(pm.diagnostic_values(s).get("cycle_ms", "nan")) for _t, s in diags])
    cycle_ms = cycle_ms[np.isfinite(cycle_ms)]
    # our arm's states while the other arm's states are known (interpolated at our stamps)
    sel = (t_own >= t_oth[0]) & (t_own <= t_oth[-1])
    q_oth_at = np.stack([np.interp(t_own[sel], t_oth, q_oth[:, j]) for j in range(6)], axis=1)
    res = collisions_over_time(robot, (), t_own[sel], q_own[sel], q_oth_at, clearance_every=2)
    static = collisions_over_time(robot, (sc.TABLE,), t_own[sel][::10], q_own[sel][::10], None, clearance_every=1)
    hits = np.zeros(int(sel.sum()), dtype=bool)
    if res["collisions"]:
        from pls_planner.collision import CollisionWorld
        from pls_planner.config import CollisionConfig
        from pls_planner.scene import OtherArm, Scene

        w = CollisionWorld(robot, Scene((), (OtherArm(sc.OTHER_BASE_POSE, tuple(q_oth_at[0])),)),
                           CollisionConfig(padding_m=0.0, backend="coal"))  # contacts: the reference checker
        for k, (qa, qb) in enumerate(zip(q_own[sel], q_oth_at)):
            w.set_other_arm_q(0, qb)
            hits[k] = w.collides(qa)
    events = int(np.sum(hits[1:] & ~hits[:-1]) + (hits[0] if len(hits) else 0))
    tol = 0.011
    near = np.flatnonzero((np.max(np.abs(q_own - sc.G_GOAL), axis=1) <= tol) & (t_own >= t_goal))
    reached = bool(len(near)) and bool(np.max(np.abs(q_own[-1] - sc.G_GOAL)) <= tol)
    segments = [(t, m) for t, m in trajs if len(m.points) > 1]
    summary = {
        "reached_goal": reached,
        "time_to_goal_s": round(float(t_own[near[0]] - t_goal), 3) if reached else None,
        "collisions": events,
        "collision_samples": int(res["collisions"]),
        "min_clearance_m": round(float(res["min_clearance_other_m"]), 4),
        "min_clearance_static_m": round(float(static["min_clearance_m"]), 4),
        "cycle_ms_p50": round(float(np.percentile(cycle_ms, 50)), 2) if len(cycle_ms) else None,
        "cycle_ms_p95": round(float(np.percentile(cycle_ms, 95)), 2) if len(cycle_ms) else None,
        "cycle_ms_by_kind": _cycles_by_kind(diags),
        "segments": len(segments),
        "holds": len(trajs) - len(segments),
        "cycles": len(diags),
        "messages": {k: len(v) for k, v in sorted(data.items())},
    }
    if png is not None:
        t_end = t_own[near[0]] if reached else min(t_own[-1], t_goal + 10.0)
        snapshots(png, robot, t_own, q_own, t_oth, q_oth, segments, t_goal - 0.3, t_end + 0.2)
        summary["snapshots"] = str(png)
    return summary


def _cycles_by_kind(diags: list) -> dict[str, dict[str, float]]:
    """p50/p95/max cycle time [ms] of the cycles that planned, that checked a running segment,
    and the idle ones."""
    import pls_msgs_py as pm

    kinds: dict[str, list[float]] = {"planning": [], "executing": [], "idle": []}
    for _t, st in diags:
        ms = float(pm.diagnostic_values(st).get("cycle_ms", "nan"))
        msg = st.message
        kind = "planning" if ("segment:" in msg or "no collision-free" in msg) else (
            "executing" if msg.startswith("executing") else "idle")
        if math.isfinite(ms):
            kinds[kind].append(ms)
    return {k: {"n": len(v), "p50": round(float(np.percentile(v, 50)), 2), "p95": round(float(np.percentile(v, 95)), 2),
                "max": round(float(np.max(v)), 2)} for k, v in kinds.items() if v}


def _draw_arm(ax, robot: Robot, q: np.ndarray, base, color: str, alpha: float = 1.0, lw: float = 5.0) -> None:
    pts = robot.segment_points(q, base)
    for (a, b), seg in zip(pts, robot.segments):
        ax.plot([a[0], b[0]], [a[1], b[1]], [a[2], b[2]], color=color, alpha=alpha, lw=lw * seg.radius / 0.06,
                solid_capstyle="round")


def snapshots(png: Path, robot: Robot, t_own, q_own, t_oth, q_oth, segments, t0: float, t1: float, n: int = 6) -> None:
    """A strip of ``n`` 3D snapshots between ``t0`` and ``t1`` (Fig. 3 style), and beside them our
    arm's joint speed over that time, with the times segments were published: the arm passes its
    subgoals and corners where the speed stays above zero."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    other_base = pose_to_se3(sc.OTHER_BASE_POSE)
    fig = plt.figure(figsize=(4.0 * (n + 1), 4.4))
    for i, t in enumerate(np.linspace(t0, t1, n)):
        ax = fig.add_subplot(1, n + 1, i + 1, projection="3d")
        q = np.array([np.interp(t, t_own, q_own[:, j]) for j in range(6)])
        qo = np.array([np.interp(t, t_oth, q_oth[:, j]) for j in range(6)])
        x0, y0, z0 = sc.TABLE.pose[:3]
        sx, sy, _sz = sc.TABLE.size
        xx, yy = np.meshgrid([x0 - sx / 2, x0 + sx / 2], [y0 - sy / 2, y0 + sy / 2])
        ax.plot_surface(xx, yy, np.zeros_like(xx), color="#c8b89a", alpha=0.35)
        _draw_arm(ax, robot, sc.G_GOAL, None, "#2ca02c", alpha=0.35)
        active = [m for ts, m in segments if ts <= t]
        if active:
            target = np.asarray(active[-1].points[-1].positions, dtype=float)
            _draw_arm(ax, robot, target, None, "#f2c200", alpha=0.6)
        _draw_arm(ax, robot, qo, other_base, "#ff69b4")
        _draw_arm(ax, robot, q, None, "#555555")
        ax.set_xlim(-0.4, 1.6)
        ax.set_ylim(-1.0, 1.0)
        ax.set_zlim(0.0, 1.4)
        ax.set_box_aspect((2.0, 2.0, 1.4))
        ax.view_init(elev=24, azim=-125)
        ax.set_title(f"{i + 1}   t = {t - t0:.1f} s", fontsize=10)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
    ax = fig.add_subplot(1, n + 1, n + 1)
    t_own, q_own = np.asarray(t_own, dtype=float), np.asarray(q_own, dtype=float)
    keep = (t_own >= t0) & (t_own <= t1)
    if keep.sum() > 2:
        tk, qk = t_own[keep], q_own[keep]
        speed = np.linalg.norm(np.diff(qk, axis=0), axis=1) / np.maximum(np.diff(tk), 1e-9)
        ax.plot(tk[1:] - t0, speed, color="#555555")
    for ts, m in segments:
        if t0 <= ts <= t1 and len(m.points) > 1:
            ax.axvline(ts - t0, color="#f2c200", lw=1)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("joint speed [rad/s] (L2)")
    ax.set_title("our arm's joint speed; yellow: a segment published", fontsize=10)
    fig.suptitle("gray: our UR10e   pink: other arm (fixed trajectory, right to left)   yellow: subgoal of "
                 "the running segment   green: goal", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=90)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m pls_planner.lab.bench.ros.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="out/demo")
    ap.add_argument("--timeout-s", type=float, default=40.0, help="give up reaching the goal after this")
    ap.add_argument("--goal-after-s", type=float, default=2.0, help="goal sent this long into the other arm's move")
    ap.add_argument("--other-duration-s", type=float, default=8.0, help="duration of the other arm's move")
    ap.add_argument("--fallback", action="store_true", help="RRTConnect straight to the goal instead of PLS")
    ap.add_argument("--config", default=None, help="parameter file (default config/pls_planner.yaml)")
    ap.add_argument("--analyze-only", action="store_true", help="re-analyze OUT/bag without running")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    out = Path(args.out)
    if args.analyze_only:
        summary = analyze(out / "bag", out / "snapshots.png")
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    else:
        summary = run_demo(out, timeout_s=args.timeout_s, goal_after_s=args.goal_after_s,
                      other_duration_s=args.other_duration_s, fallback=args.fallback, config=args.config)
    log.info(json.dumps({k: v for k, v in summary.items() if k != "messages"}, indent=2))
    log.info("summary: %s", out / "summary.json")
    log.info("snapshots: %s", out / "snapshots.png")
    log.info("bag: %s (ros2 bag info %s)", out / "bag", out / "bag")
    return 0 if summary.get("reached_goal") and summary.get("collisions") == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
