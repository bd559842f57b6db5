"""Helpers for running nodes over real DDS in tests and the demo: an isolated rclpy context
(its own ROS_DOMAIN_ID, discovery limited to localhost) spun by a MultiThreadedExecutor on a
background thread, and message collectors."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, Callable

import rclpy
from rclpy.context import Context
from rclpy.executors import MultiThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["RosHarness", "Collector", "isolated_ros_env", "pin_to_one_cpu", "NodeProcess", "console_script"]

_ENV_KEYS = ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY")


def isolated_ros_env(domain_id: int | None = None) -> dict[str, str]:
    """Environment variables for an isolated ROS graph on this machine."""
    d = domain_id if domain_id is not None else random.SystemRandom().randint(1, 100)
    return {"ROS_DOMAIN_ID": str(d), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}


class Collector:
    """Subscribes ``topic`` on ``node`` and keeps ``(receipt time [s], message)`` pairs."""

    def __init__(self, node: Node, msg_type: Any, topic: str, reliable: bool = True, depth: int = 200):
        qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                         durability=DurabilityPolicy.VOLATILE, history=HistoryPolicy.KEEP_LAST, depth=depth)
        self.node = node
        self.items: list[tuple[float, Any]] = []
        self._lock = threading.Lock()
        self.sub = node.create_subscription(msg_type, topic, self._cb, qos)

    def _cb(self, msg: Any) -> None:
        t = self.node.get_clock().now().nanoseconds * 1e-9
        with self._lock:
            self.items.append((t, msg))

    def messages(self) -> list[Any]:
        with self._lock:
            return [m for _t, m in self.items]

    def since(self, t0: float) -> list[tuple[float, Any]]:
        with self._lock:
            return [(t, m) for t, m in self.items if t >= t0]

    def __len__(self) -> int:
        with self._lock:
            return len(self.items)

    def last(self) -> Any:
        with self._lock:
            return self.items[-1][1] if self.items else None


_UNPINNED: set[int] | None = None  # this process's CPUs before pin_to_one_cpu first pinned it


def pin_to_one_cpu() -> set[int] | None:
    """Pin this process to one CPU; returns the affinity before (None: not pinned).

    Several nodes in one Python process hand the GIL between their executor threads thousands of
    times a second. On the 2-vCPU virtual machine this project is built on, a handoff to the
    other, idle vCPU costs milliseconds: the soak's cycle p50 rose from 10 ms to 40-290 ms, and
    DDS tests failed, whenever the machine was otherwise idle, and recovered once another process
    kept that vCPU busy. On one CPU the threads never wait for it. ``PLS_ROS_PIN_CPU=off``
    leaves the affinity alone; a number picks the CPU."""
    want = os.environ.get("PLS_ROS_PIN_CPU", "").strip().lower()
    if want in ("off", "no", "false") or not hasattr(os, "sched_setaffinity"):
        return None
    global _UNPINNED
    before = os.sched_getaffinity(0)
    if len(before) <= 1:
        return None
    if _UNPINNED is None:
        _UNPINNED = set(before)
    cpu = int(want) if want.isdigit() and int(want) in before else min(before)
    os.sched_setaffinity(0, {cpu})
    return before


def console_script(name: str, module_fallback: list[str]) -> list[str]:
    """The installed console script ``name`` (next to this interpreter, else on PATH), else
    ``python -m`` with ``module_fallback`` (a source checkout without an install)."""
    exe = Path(sys.executable).parent / name
    if exe.exists():
        return [str(exe)]
    found = shutil.which(name)
    return [found] if found else [sys.executable, "-m", *module_fallback]


class NodeProcess:
    """A node started as its own process, as an integrator starts it: its own session (signals go
    to its whole group), its output in ``log_path``, and this process's CPUs from before
    :func:`pin_to_one_cpu` (a child inherits the harness's pinning otherwise)."""

    def __init__(self, argv: list[str], env: dict[str, str], log_path: Path, cwd: str | None = None):
        self.argv = list(argv)
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "w", encoding="utf-8")  # noqa: SIM115 - closed in stop()
        cpus = set(_UNPINNED) if _UNPINNED else None

        def _unpin() -> None:
            if cpus:
                os.sched_setaffinity(0, cpus)

        self.popen = subprocess.Popen(self.argv, env=env, cwd=cwd, stdout=self._log, stderr=subprocess.STDOUT,
                                      start_new_session=True, preexec_fn=_unpin)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def running(self) -> bool:
        return self.popen.poll() is None

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the process group (SIGSTOP/SIGCONT freeze and thaw it)."""
        if self.running():
            os.killpg(self.popen.pid, sig)

    def rss_mb(self) -> float:
        """Its resident set size [MiB] (nan once it has ended)."""
        try:
            with open(f"/proc/{self.popen.pid}/status", encoding="ascii") as fh:
                for line in fh:
                    if line.startswith("VmRSS:"):
                        return int(line.split()[1]) / 1024.0
        except OSError:
            pass
        return float("nan")

    def stop(self, timeout_s: float = 15.0) -> int | None:
        """SIGINT (after SIGCONT), then SIGKILL after ``timeout_s``; returns the exit code."""
        if self.running():
            self.signal(signal.SIGCONT)
            self.signal(signal.SIGINT)
            try:
                self.popen.wait(timeout_s)
            except subprocess.TimeoutExpired:
                self.popen.kill()
                self.popen.wait(5.0)
        if not self._log.closed:
            self._log.close()
        return self.popen.returncode

    def output(self) -> str:
        self._log.flush()
        try:
            return self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""


class RosHarness:
    """``with RosHarness() as h:`` -- an rclpy context on its own domain, with an executor spinning
    every node added with :meth:`add` on a background thread; the process is pinned to one CPU
    while it runs (:func:`pin_to_one_cpu`)."""

    def __init__(self, domain_id: int | None = None, threads: int = 4):
        self.env = isolated_ros_env(domain_id)
        self._affinity: set[int] | None = None
        self.domain_id = int(self.env["ROS_DOMAIN_ID"])
        self.threads = threads
        self.context: Context | None = None
        self.executor: MultiThreadedExecutor | None = None
        self._nodes: list[Node] = []
        self._saved: dict[str, str | None] = {}
        self._thread: threading.Thread | None = None
        self._stopping = False
        self.errors: list[str] = []

    def __enter__(self) -> "RosHarness":
        self._affinity = pin_to_one_cpu()
        self._saved = {k: os.environ.get(k) for k in _ENV_KEYS}
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        os.environ.update(self.env)
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.executor = MultiThreadedExecutor(num_threads=self.threads, context=self.context)
        self._thread = threading.Thread(target=self._spin, daemon=True, name="ros-harness")
        self._thread.start()
        return self

    def _spin(self) -> None:
        """Spin until shutdown; an exception raised by a callback is recorded in :attr:`errors`
        (tests assert there is none) instead of ending the spin for every node."""
        while self.context is not None and self.context.ok() and not self._stopping:
            try:
                self.executor.spin_once(timeout_sec=0.1)
            except Exception as exc:  # noqa: BLE001
                if self._stopping or not self.context.ok():
                    break
                if type(exc).__name__ == "InvalidHandle":
                    continue  # a node destroyed while the executor waited on it: teardown race
                self.errors.append(traceback.format_exc())

    def node(self, name: str) -> Node:
        n = rclpy.create_node(name, context=self.context)
        return self.add(n)

    def add(self, node: Node) -> Node:
        self._nodes.append(node)
        self.executor.add_node(node)
        return node

    def remove(self, node: Node) -> None:
        if node in self._nodes:
            self._nodes.remove(node)
            self.executor.remove_node(node)
            time.sleep(0.15)  # let the spin thread leave its wait on the node's entities
            node.destroy_node()

    @staticmethod
    def wait_for(pred: Callable[[], Any], timeout_s: float, period_s: float = 0.02) -> Any:
        """Poll ``pred`` until it returns something truthy (returned) or ``timeout_s`` passes (None)."""
        t_end = time.monotonic() + timeout_s
        while True:
            v = pred()
            if v:
                return v
            if time.monotonic() > t_end:
                return None
            time.sleep(period_s)

    def __exit__(self, *exc: Any) -> None:
        self._stopping = True
        try:
            if self._thread is not None:
                self._thread.join(5.0)
            if self.executor is not None:
                self.executor.shutdown(timeout_sec=5.0)
            for n in list(self._nodes):
                try:
                    n.destroy_node()
                except Exception:  # noqa: BLE001
                    pass
            self._nodes.clear()
            rclpy.try_shutdown(context=self.context)
        finally:
            for k, v in self._saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
            if self._affinity is not None:
                os.sched_setaffinity(0, self._affinity)
                self._affinity = None
