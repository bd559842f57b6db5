"""The node's start-up per collision backend: wall time from starting the ``pls_planner`` process
(as an integrator starts it, with the shipped parameters file but for ``collision.backend``) to
its "pls_planner ready" log line, and its resident set size then. Runs alternate between the
backends, so both see the same load."""

from __future__ import annotations

import os
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from ....config import default_config_path

READY = "pls_planner ready"


def _params_file(backend: str, where: Path) -> Path:
    text = default_config_path().read_text()
    text, n = re.subn(r'(\n\s*backend:\s*)"[a-z]+"', rf'\1"{backend}"', text, count=1)
    if n != 1:
        raise ValueError(f"{default_config_path()}: no collision.backend entry")
    path = where / f"pls_planner_{backend}.yaml"
    path.write_text(text)
    return path


def bench_startup(backends: list[str], runs: int = 3, timeout_s: float = 120.0, domain_id: int = 77) -> dict:
    """Figures per backend: start-up wall time [s] and RSS at ready [MiB], median and all runs."""
    from .testing import NodeProcess, console_script, isolated_ros_env

    env = {**os.environ, **isolated_ros_env(domain_id), "RCUTILS_COLORIZED_OUTPUT": "0"}
    env.pop("ROS_LOCALHOST_ONLY", None)
    out: dict = {b: {"ready_s": [], "rss_mb": []} for b in backends}
    with tempfile.TemporaryDirectory() as tmp:
        tmpd = Path(tmp)
        files = {b: _params_file(b, tmpd) for b in backends}
        for k in range(runs):
            for b in backends:
                t0 = time.perf_counter()
                proc = NodeProcess(console_script("pls_planner", ["pls_planner.ros.node"])
                                   + ["--ros-args", "--params-file", str(files[b])], env, tmpd / f"{b}_{k}.log")
                ready = None
                while time.perf_counter() - t0 < timeout_s and proc.running():
                    if READY in proc.output():
                        ready = time.perf_counter() - t0
                        break
                    time.sleep(0.02)
                rss = proc.rss_mb()
                log = proc.output()
                proc.stop()
                if ready is None:
                    raise RuntimeError(f"backend {b}: the node was not ready in {timeout_s:.0f} s:\n{log[-2000:]}")
                out[b]["ready_s"].append(ready)
                out[b]["rss_mb"].append(rss)
    for b in backends:
        out[b]["ready_median_s"] = float(np.median(out[b]["ready_s"]))
        out[b]["rss_median_mb"] = float(np.median(out[b]["rss_mb"]))
    return out


def format_startup(r: dict) -> str:
    lines = [f"{'backend':10s} {'ready_s (median)':>17s} {'rss_MiB (median)':>17s}  runs"]
    for b, v in r.items():
        lines.append(f"{b:10s} {v['ready_median_s']:17.2f} {v['rss_median_mb']:17.0f}  "
                     + " ".join(f"{t:.2f}s/{m:.0f}M" for t, m in zip(v["ready_s"], v["rss_mb"])))
    return "\n".join(lines)
