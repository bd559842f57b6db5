"""Message load benchmark of the node: ``pls bench load``.

The ``pls_planner`` node runs as its own process (the console script, with the shipped
parameter file), as an integrator starts it. This process, on an isolated ROS domain, runs the
simulated UR10e driver, the second arm sweeping back and forth across the table, and goals that
alternate between the scenario's start and goal each time one is reached (as ``pls bench
soak``). The run is split into phases of ``phase_s`` seconds; in each, one load is added:

- ``none``: no load (the baseline; before the first load and after each, so that each load
  is compared with the baselines next to it);
- ``joint_states_1khz``: ``/joint_states`` at 1 kHz more (the driver's present state);
- ``extra_names_5000``: ``/joint_states`` carrying 5,000 other joints beside the arm's six
  (``--extra-hz``, 100 Hz);
- ``goals_100hz``: the current goal re-sent at 100 Hz;
- ``other_arm_1khz``: the other arm's states at 1 kHz more.

Per phase: the messages sent and their rate, the node process's CPU time (``/proc/PID/stat``)
and from it the cost per message (CPU above the baseline's rate, divided by the messages sent),
and the cycle p50/p95/max and the worst gap between cycles, from the node's own per-cycle
figures on its cycle topic (``~/cycle``: ``cycle_ms``; gaps between the stamps of consecutive cycles by
their number ``cycle``, on the node's clock; diagnostics lost on the way are counted apart). Beside
that, the decoding cost per message in this process (the name lookup the node does per
message, cached against uncached). Targets: worst gap <= 0.2 s and cycle p95 <= 1.5x the
baseline's in each load phase.
"""

from __future__ import annotations

import json
import logging
import math
import os
import shutil
import struct
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any, Callable

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message

log = logging.getLogger(__name__)

__all__ = ["LOADS", "run_load_bench", "format_load", "decode_costs"]

LOADS = ("none", "joint_states_1khz", "extra_names_5000", "goals_100hz", "other_arm_1khz")
EXTRA_NAMES = 5000
GAP_TARGET_S = 0.2
P95_RATIO_TARGET = 1.5


def _cpu_s(pid: int) -> float:
    """User + system CPU time [s] of process ``pid``."""
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        fields = fh.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Template:
    """A serialized JointState whose stamp and arm values are patched in place per message
    (the publisher's own cost stays small next to the node's, even with 5,000 names)."""

    def __init__(self, names: list[str], n_arm: int = 6):
        from sensor_msgs.msg import JointState

        sentinel_q = [1000.0 + 0.125 * i for i in range(n_arm)]
        sentinel_v = [2000.0 + 0.125 * i for i in range(n_arm)]
        pos = sentinel_q + [0.0] * (len(names) - n_arm)
        vel = sentinel_v + [0.0] * (len(names) - n_arm)
        self.raw = bytearray(serialize_message(JointState(name=names, position=pos, velocity=vel)))
        self.q_off = [bytes(self.raw).find(struct.pack("<d", v)) for v in sentinel_q]
        self.v_off = [bytes(self.raw).find(struct.pack("<d", v)) for v in sentinel_v]
        if min(self.q_off + self.v_off) < 0 or self.raw[1] != 1:
            raise RuntimeError("cannot place the arm's values in the serialized JointState")

    def bytes(self, t_s: float, q: np.ndarray, v: np.ndarray) -> bytes:
        buf = self.raw
        sec = int(t_s)
        struct.pack_into("<iI", buf, 4, sec, int((t_s - sec) * 1e9))
        for off, x in zip(self.q_off, q):
            struct.pack_into("<d", buf, off, float(x))
        for off, x in zip(self.v_off, v):
            struct.pack_into("<d", buf, off, float(x))
        return bytes(buf)


class _LoadThread:
    """Calls ``send()`` at ``rate_hz`` (deadline scheduled) until stopped; counts the calls."""

    def __init__(self, send: Callable[[], None], rate_hz: float):
        self.send, self.period = send, 1.0 / rate_hz
        self.sent = 0
        self._stop = threading.Event()
        self._th = threading.Thread(target=self._run, daemon=True, name="load")
        self.t0 = self.t1 = 0.0

    def _run(self) -> None:
        self.t0 = nxt = time.monotonic()
        while not self._stop.is_set():
            self.send()
            self.sent += 1
            nxt += self.period
            left = nxt - time.monotonic()
            if left > 0:
                time.sleep(left)
            elif left < -0.1:
                nxt = time.monotonic()  # fell behind: do not burst to catch up
        self.t1 = time.monotonic()

    def start(self) -> None:
        self._th.start()

    def stop(self) -> None:
        self._stop.set()
        self._th.join(2.0)


def decode_costs(repeats: int = 50) -> dict[str, dict[str, float]]:
    """Per-message cost [us] of reading the arm's joints from a JointState with 6 names and with
    5,000 more: deserialized and looked up name by name (``joint_state_sample``), and from the
    serialized bytes with the cached lookup (:class:`pls_msgs_py.JointStateDecoder`, what the node
    does)."""
    from sensor_msgs.msg import JointState

    import pls_msgs_py as pm

    from pls_planner.robot import UR_JOINTS

    out = {}
    for label, extra in (("6 names", 0), (f"{EXTRA_NAMES + 6} names", EXTRA_NAMES)):
        names = list(UR_JOINTS) + [f"device_{i}_joint" for i in range(extra)]
        tpl = _Template(names)
        raws = [tpl.bytes(100.0 + k * 0.002, np.full(6, 0.001 * k), np.zeros(6)) for k in range(repeats)]
        dec = pm.JointStateDecoder(UR_JOINTS)
        dec.decode_cdr(raws[0])

        def best_us(fn: Callable[[bytes], Any]) -> float:
            """The best of 5 batches' mean (the machine is shared: the least disturbed batch)."""
            best = math.inf
            for _ in range(5):
                t = time.perf_counter()
                for raw in raws:
                    fn(raw)
                best = min(best, (time.perf_counter() - t) / len(raws) * 1e6)
            return best

        out[label] = {"deserialize_and_lookup_us": best_us(lambda raw: pm.joint_state_sample(
                          deserialize_message(raw, JointState), UR_JOINTS, strict=True)),
                      "cached_decode_us": best_us(dec.decode_cdr)}
    return out


def _node_command(config: str | None, fallback: bool) -> list[str]:
    from pls_planner.config import share_dir

    exe = shutil.which("pls_planner") or str(Path(sys.executable).with_name("pls_planner"))
    cmd = [exe, "--ros-args", "--params-file", config or str(share_dir() / "config" / "pls_planner.yaml")]
    if fallback:
        cmd += ["-p", "node.fallback_rrtconnect:=true"]
    return cmd


def run_load_bench(phase_s: float = 15.0, *, extra_hz: float = 100.0, fallback: bool = False,
                   config: str | None = None, loads: tuple[str, ...] = LOADS[1:],
                   other_duration_s: float = 6.0, goal_timeout_s: float = 20.0) -> dict[str, Any]:
    """Run the phases (baseline, each of ``loads``, baseline again); returns the figures."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import JointState

    import pls_msgs_py as pm

    from pls_planner.robot import UR_JOINTS
    from pls_planner.sim import scenario as sc
    from pls_planner.ros.node import CYCLE_TOPIC, RELIABLE
    from pls_planner.ros.sim import OtherArmSim, SimDriver
    from .testing import NodeProcess, RosHarness

    f = pm.as_factory(None)
    lock = threading.Lock()
    cycles: list[tuple[float, float, float, float]] = []  # (receipt monotonic, stamp [s], cycle_ms, cycle number)
    reached = threading.Event()
    costs = decode_costs()
    with RosHarness(threads=4) as ros, tempfile.TemporaryDirectory(prefix="pls_load_") as tmp:
        driver = ros.add(SimDriver(context=ros.context))
        other = ros.add(OtherArmSim(parameter_overrides=[Parameter("back_and_forth", value=True),
                                                         Parameter("start_delay_s", value=0.0),
                                                         Parameter("duration_s", value=float(other_duration_s))],
                                    context=ros.context))
        probe = ros.node("pls_load")

        def on_diag(msg: Any) -> None:
            st = msg.status[0]
            vals = {kv.key: kv.value for kv in st.values}
            try:
                ms, n = float(vals.get("cycle_ms", "nan")), float(vals.get("cycle", "nan"))
            except ValueError:
                ms, n = math.nan, math.nan
            with lock:
                cycles.append((time.monotonic(), pm.stamp_to_s(msg.header.stamp), ms, n))
            if "goal reached" in st.message:
                reached.set()

        probe.create_subscription(DiagnosticArray, CYCLE_TOPIC, on_diag, RELIABLE)
        goal_pub = probe.create_publisher(JointState, "/pls_planner/goal_joints", RELIABLE)
        own_pub = probe.create_publisher(JointState, "/joint_states", qos_profile_sensor_data)
        other_pub = probe.create_publisher(JointState, sc.OTHER_TOPIC, qos_profile_sensor_data)
        own_small = _Template(list(UR_JOINTS))
        own_big = _Template(list(UR_JOINTS) + [f"device_{i}_joint" for i in range(EXTRA_NAMES)])
        other_t = _Template(list(sc.OTHER_JOINTS))
        goal = {"q": sc.G_GOAL, "k": 0, "t": -math.inf, "sent": 0, "reached": 0}

        def now_s() -> float:
            return driver.get_clock().now().nanoseconds * 1e-9

        def send_own(tpl: _Template) -> Callable[[], None]:
            def send() -> None:
                t = now_s()
                q, v = driver.follower.state(t)
                own_pub.publish(tpl.bytes(t, q, v))
            return send

        def send_other() -> None:
            t = now_s()
            q, v = other.script.at(t)
            other_pub.publish(other_t.bytes(t, q, v))

        def send_goal() -> None:
            goal_pub.publish(pm.joint_state(f, UR_JOINTS, goal["q"]))

        senders = {"joint_states_1khz": (send_own(own_small), 1000.0),
                   "extra_names_5000": (send_own(own_big), float(extra_hz)),
                   "goals_100hz": (send_goal, 100.0),
                   "other_arm_1khz": (send_other, 1000.0)}
        cmd = _node_command(config, fallback)
        log.info("load bench: starting the node: %s", " ".join(cmd))
        proc = NodeProcess(cmd, dict(os.environ), Path(tmp) / "node.log")  # unpinned, its own session
        phases: list[dict[str, Any]] = []
        try:
            if not ros.wait_for(lambda: (goal_pub.get_subscription_count() > 0 and len(cycles) > 20)
                                or not proc.running(), 120.0) or not proc.running():
                raise RuntimeError(f"the node did not come up: {proc.output()[-2000:]}")

            def goals_tick() -> None:
                now = time.monotonic()
                if reached.is_set() or now - goal["t"] > goal_timeout_s:
                    goal["reached"] += int(reached.is_set())
                    reached.clear()
                    goal["q"] = (sc.G_GOAL, sc.G_START)[goal["k"] % 2]
                    goal["k"] += 1
                    goal["t"] = now
                    goal["sent"] += 1
                    send_goal()

            order = ["none"]
            for name in loads:  # each load between two baselines: drift of the machine's load cancels
                order += [name, "none"]
            for name in order:
                if not proc.running():
                    raise RuntimeError(f"the node exited: {proc.output()[-2000:]}")
                sender = None
                if name != "none":
                    sender = _LoadThread(*senders[name])
                with lock:
                    k0 = len(cycles)
                cpu0, t0 = _cpu_s(proc.pid), time.monotonic()
                reached0 = goal["reached"]
                if sender is not None:
                    sender.start()
                while time.monotonic() - t0 < phase_s:
                    goals_tick()
                    time.sleep(0.02)
                if sender is not None:
                    sender.stop()
                cpu1, t1 = _cpu_s(proc.pid), time.monotonic()
                with lock:
                    window = cycles[k0:]
                phases.append(_phase_figures(name, window, cpu1 - cpu0, t1 - t0,
                                             0 if sender is None else sender.sent, goal["reached"] - reached0))
                log.info("load bench: %s", phases[-1])
        finally:
            proc.stop()
    return _summarize(phases, costs, dict(phase_s=phase_s, extra_hz=extra_hz, fallback=fallback, node_command=cmd))


def _phase_figures(name: str, window: list[tuple[float, float, float, float]], cpu_s: float, dur_s: float,
                   sent: int, reached: int) -> dict[str, Any]:
    ms = np.array([c[2] for c in window], dtype=float)
    ms = ms[np.isfinite(ms)]
    rows = sorted((c[3], c[1]) for c in window)
    number = np.array([r[0] for r in rows], dtype=float)
    stamps = np.array([r[1] for r in rows], dtype=float)
    # gaps between consecutive cycles (by their numbers: a diagnostic lost on the way, e.g. while
    # this process was not scheduled, is not a gap of the node's)
    step = np.diff(number) if len(rows) > 1 else np.array([])
    consecutive = (step == 1) | ~np.isfinite(step)
    gaps = np.diff(stamps)[consecutive] if consecutive.any() else np.array([math.nan])
    lost = int(np.nansum(np.maximum(step - 1, 0))) if len(step) else 0
    return {"load": name, "duration_s": dur_s, "messages": sent, "rate_hz": sent / dur_s if dur_s > 0 else 0.0,
            "node_cpu_s": cpu_s, "node_cpu_pct": 100.0 * cpu_s / dur_s, "cycles": int(len(ms)),
            "cycle_ms_p50": float(np.percentile(ms, 50)) if len(ms) else math.nan,
            "cycle_ms_p95": float(np.percentile(ms, 95)) if len(ms) else math.nan,
            "cycle_ms_max": float(ms.max()) if len(ms) else math.nan,
            "max_gap_s": float(np.max(gaps)), "diagnostics_lost": lost, "goals_reached": reached}


def _summarize(phases: list[dict[str, Any]], costs: dict, meta: dict) -> dict[str, Any]:
    """Each load phase against the baseline phases next to it (before and after)."""
    base = [p for p in phases if p["load"] == "none"]
    base_p95 = float(np.mean([p["cycle_ms_p95"] for p in base]))
    for i, p in enumerate(phases):
        if p["load"] == "none":
            p["per_message_us"] = math.nan
            p["p95_ratio"] = p["cycle_ms_p95"] / base_p95
            continue
        near = [q for q in phases[max(0, i - 1):i + 2] if q["load"] == "none"] or base
        ms_rate = sum(q["node_cpu_s"] for q in near) / sum(q["duration_s"] for q in near)
        p["baseline_cycle_ms_p95"] = float(np.mean([q["cycle_ms_p95"] for q in near]))
        extra_cpu = p["node_cpu_s"] - ms_rate * p["duration_s"]
        p["per_message_us"] = 1e6 * extra_cpu / p["messages"] if p["messages"] else math.nan
        p["p95_ratio"] = p["cycle_ms_p95"] / p["baseline_cycle_ms_p95"]
        p["gap_ok"] = p["max_gap_s"] <= GAP_TARGET_S
        p["p95_ok"] = p["p95_ratio"] <= P95_RATIO_TARGET
    loaded = [p for p in phases if p["load"] != "none"]
    return {**meta, "phases": phases, "baseline_cycle_ms_p95": base_p95, "baseline_node_cpu_pct": 100.0 * ms_rate,
            "decode_costs_us": costs, "targets_met": all(p["gap_ok"] and p["p95_ok"] for p in loaded)}


def format_load(r: dict[str, Any]) -> str:
    lines = [f"load bench: phases of {r['phase_s']:.0f} s, node as its own process "
             f"({'RRTConnect fallback' if r['fallback'] else 'shipped config'}); each load between two phases without load",
             "load                 msgs    rate_Hz  node_CPU%  us/msg  cycles  p50_ms  p95_ms  max_ms  p95/base  "
             "max_gap_s  lost  reached"]
    for p in r["phases"]:
        lines.append(f"{p['load']:<19} {p['messages']:>6}  {p['rate_hz']:>8.0f}  {p['node_cpu_pct']:>8.1f}  "
                     f"{p['per_message_us']:>6.0f}  {p['cycles']:>6}  {p['cycle_ms_p50']:>6.1f}  {p['cycle_ms_p95']:>6.1f}  "
                     f"{p['cycle_ms_max']:>6.1f}  {p['p95_ratio']:>8.2f}  {p['max_gap_s']:>9.3f}  {p.get('diagnostics_lost', 0):>4}  "
                     f"{p['goals_reached']:>7}")
    lines.append(f"p95/base: against the no-load phases before and after (all of them: p95 "
                 f"{r['baseline_cycle_ms_p95']:.1f} ms); targets (each load: max gap <= {GAP_TARGET_S} s, "
                 f"p95/base <= {P95_RATIO_TARGET}): {'met' if r['targets_met'] else 'NOT met'}")
    for label, c in r["decode_costs_us"].items():
        lines.append(f"reading the arm's joints from a JointState with {label}: {c['deserialize_and_lookup_us']:.0f} us "
                     f"deserialized and looked up by name, {c['cached_decode_us']:.0f} us from the bytes with the "
                     f"cached lookup (this process)")
    return "\n".join(lines)
