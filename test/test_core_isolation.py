"""Where rclpy may be imported, and what the node loads.

- The source of every module outside ``pls_planner/ros/`` (and of ``pls_msgs_py``) is scanned for
  an rclpy import, at any depth (a lazy import inside a function counts); every module in
  ``pls_planner/ros/`` loads rclpy.
- The modules the node can load at run time (every import reachable from ``pls_planner.ros.node``,
  lazy ones included) hold no training, dataset or evaluation code.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("pls_planner", "pls_msgs_py")
OFFLINE = ("pls_planner.offline", "pls_planner.learning.training")


def _modules() -> dict[str, Path]:
    out = {}
    for pkg in PACKAGES:
        for p in (ROOT / pkg).rglob("*.py"):
            parts = list(p.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            out[".".join(parts)] = p
    return out


MODULES = _modules()


def _imports(name: str) -> set[str]:
    """Every module ``name`` imports anywhere in its source (absolute names, ours and others')."""
    path = MODULES[name]
    pkg = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = pkg[:len(pkg) - (node.level - 1)]
                base = ".".join(up + ([base] if base else []))
            found.add(base)
            found.update(f"{base}.{a.name}" for a in node.names if f"{base}.{a.name}" in MODULES)
    return found


def _is_rclpy(mod: str) -> bool:
    return mod == "rclpy" or mod.startswith("rclpy.")


def test_no_module_outside_ros_imports_rclpy():
    outside = [m for m in MODULES if not m.startswith("pls_planner.ros")]
    assert {"pls_planner.replan.cycle", "pls_planner.sim.closed_loop", "pls_planner.cli", "pls_msgs_py.build"} <= set(outside)
    bad = {m: sorted(i for i in _imports(m) if _is_rclpy(i)) for m in outside}
    assert not {m: i for m, i in bad.items() if i}, bad


def test_the_scan_sees_a_lazy_rclpy_import(tmp_path):
    """Control: the scan finds an rclpy import inside a function (ros/bags.py has one)."""
    assert any(_is_rclpy(i) for i in _imports("pls_planner.ros.bags"))
    assert any(_is_rclpy(i) for i in _imports("pls_planner.ros.node"))


def test_every_ros_module_loads_rclpy():
    ros = sorted(m for m, p in MODULES.items() if m.startswith("pls_planner.ros.") and p.name != "__init__.py")
    assert {"pls_planner.ros.node", "pls_planner.ros.demo", "pls_planner.ros.sim"} <= set(ros)
    loads = {}
    for m in ros:  # one fresh interpreter each: a module loaded before must not count for the next
        code = f"import sys, importlib\nimportlib.import_module({m!r})\nprint('rclpy' in sys.modules)\n"
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
        assert out.returncode == 0, (m, out.stderr[-2000:])
        loads[m] = out.stdout.strip()
    assert all(v == "True" for v in loads.values()), loads


def _reachable(start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        m = todo.pop()
        if m in seen or m not in MODULES:
            continue
        seen.add(m)
        parents = [".".join(m.split(".")[:k]) for k in range(1, len(m.split(".")))]
        todo.extend(p for p in parents if p in MODULES)
        todo.extend(i for i in _imports(m) if i in MODULES)
    return seen


def test_the_node_loads_no_training_dataset_or_evaluation_code():
    runtime = _reachable("pls_planner.ros.node")
    assert {"pls_planner.replan.cycle", "pls_planner.learning.inference", "pls_msgs_py.to_core"} <= runtime
    bad = sorted(m for m in runtime if m.startswith(OFFLINE))
    assert not bad, bad


def test_the_runtime_check_sees_offline_code():
    """Control: the same closure from the CLI reaches the dataset, evaluation and training code."""
    cli = _reachable("pls_planner.cli")
    assert {"pls_planner.offline.dataset", "pls_planner.offline.evaluation", "pls_planner.learning.training.train"} <= cli


def test_core_modules_do_not_import_rclpy_when_loaded():
    """The same in a fresh interpreter: loading every module outside ros/ loads no rclpy."""
    core = sorted(m for m in MODULES if not m.startswith("pls_planner.ros") and not m.endswith("__main__"))
    code = ("import sys, importlib\n"
            f"for m in {core!r}: importlib.import_module(m)\n"
            "bad = sorted(k for k in sys.modules if k == 'rclpy' or k.startswith('rclpy.'))\n"
            "print('RCLPY', bad)\n")
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "RCLPY []" in out.stdout, out.stdout


def test_the_check_itself_detects_rclpy():
    """Control: the same probe does see rclpy when something imports it."""
    code = "import sys, rclpy\nprint('RCLPY', sorted(k for k in sys.modules if k == 'rclpy'))\n"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert "RCLPY ['rclpy']" in out.stdout, out.stderr[-2000:]
