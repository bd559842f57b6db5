"""Where rclpy may be imported, what the node loads, and the floors of the house.

- The source of every module outside ``pls_planner/ros/`` and ``pls_planner/lab/bench/ros/`` (and
  of ``pls_msgs_py``) is scanned for an rclpy import, at any depth (a lazy import inside a function
  counts); every module in ``pls_planner/ros/`` loads rclpy.
- The modules the node can load at run time (every import reachable from ``pls_planner.ros.node``,
  lazy ones included) hold no training, dataset or evaluation code.
- The product never imports the lab (``pls_planner.lab``): only the command line stands above
  both. No import runs up the floors: the rooms (the folders, the lab's sub-folders and the
  top-level modules) import each other without a circle, and the big rooms stand in a fixed order.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("pls_planner", "pls_msgs_py")
LAB = "pls_planner.lab"
ROS_OK = ("pls_planner.ros", "pls_planner.lab.bench.ros")  # where rclpy may be imported
CLI = ("pls_planner.cli", "pls_planner.cli_bench", "pls_planner.cli_args")  # above the product and the lab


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
    outside = [m for m in MODULES if not m.startswith(ROS_OK)]
    assert {"pls_planner.replan.cycle", "pls_planner.sim.closed_loop", "pls_planner.cli", "pls_msgs_py.build"} <= set(outside)
    bad = {m: sorted(i for i in _imports(m) if _is_rclpy(i)) for m in outside}
    assert not {m: i for m, i in bad.items() if i}, bad


def test_the_scan_sees_a_lazy_rclpy_import(tmp_path):
    """Control: the scan finds an rclpy import inside a function (ros/bags.py has one)."""
    assert any(_is_rclpy(i) for i in _imports("pls_planner.ros.bags"))
    assert any(_is_rclpy(i) for i in _imports("pls_planner.ros.node"))


def test_every_ros_module_loads_rclpy():
    ros = sorted(m for m, p in MODULES.items() if m.startswith("pls_planner.ros.") and p.name != "__init__.py")
    assert {"pls_planner.ros.node", "pls_planner.ros.bags", "pls_planner.ros.sim"} <= set(ros)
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
    bad = sorted(m for m in runtime if m.startswith(LAB))
    assert not bad, bad


def test_the_runtime_check_sees_lab_code():
    """Control: the same closure from the CLI reaches the dataset, evaluation and training code."""
    cli = _reachable("pls_planner.cli")
    assert {"pls_planner.lab.data.dataset", "pls_planner.lab.evaluation.variants", "pls_planner.lab.training.train"} <= cli


def test_core_modules_do_not_import_rclpy_when_loaded():
    """The same in a fresh interpreter: loading every module outside ros/ loads no rclpy."""
    core = sorted(m for m in MODULES if not m.startswith(ROS_OK) and not m.endswith("__main__"))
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


def _product() -> list[str]:
    return sorted(m for m in MODULES if not m.startswith(LAB) and m not in CLI)


def test_the_product_never_imports_the_lab():
    product = _product()
    assert {"pls_planner.ros.node", "pls_planner.replan.cycle", "pls_planner.planning", "pls_msgs_py.build"} <= set(product)
    bad = {m: sorted(i for i in _imports(m) if i == LAB or i.startswith(LAB + ".")) for m in product}
    assert not {m: i for m, i in bad.items() if i}, bad


def test_the_lab_check_sees_an_import_of_the_lab():
    """Control: the same scan finds the CLI's imports of the lab."""
    assert any(i.startswith(LAB + ".") for i in _imports("pls_planner.cli"))


def test_no_benchmark_and_no_harness_outside_the_lab():
    outside = [m for m in _product() if m.rsplit(".", 1)[-1].endswith(("bench", "soak", "demo", "testing"))]
    assert not outside, outside


def _room(mod: str) -> str:
    """The room of a module: ``pls_planner.lab.X`` (and ``pls_planner.lab.bench.ros``), else its
    top-level folder or module."""
    parts = mod.split(".")
    if parts[:2] == ["pls_planner", "lab"]:
        if parts[2:4] == ["bench", "ros"]:
            return "pls_planner.lab.bench.ros"
        return ".".join(parts[:3]) if len(parts) > 2 else LAB
    return ".".join(parts[:2]) if parts[0] == "pls_planner" and len(parts) > 1 else parts[0]


def _room_arrows() -> dict[str, set[str]]:
    arrows: dict[str, set[str]] = {}
    for m in MODULES:
        for i in _imports(m):
            if i in MODULES and _room(i) != _room(m):
                arrows.setdefault(_room(m), set()).add(_room(i))
    return arrows


def _circle(arrows: dict[str, set[str]]) -> list[str] | None:
    """One circle of the room graph, or None."""
    state: dict[str, int] = {}
    path: list[str] = []

    def visit(r: str) -> list[str] | None:
        state[r] = 1
        path.append(r)
        for n in sorted(arrows.get(r, ())):
            if state.get(n) == 1:
                return path[path.index(n):] + [n]
            if n not in state and (found := visit(n)):
                return found
        state[r] = 2
        path.pop()
        return None

    for r in sorted(arrows):
        if r not in state and (found := visit(r)):
            return found
    return None


def test_no_import_runs_up_the_floors():
    arrows = _room_arrows()
    assert "pls_planner.learning" in arrows["pls_planner.lab.training"]  # the scan sees rooms
    assert _circle(arrows) is None, _circle(arrows)
    order = ["pls_planner.learning", "pls_planner.replan", "pls_msgs_py", "pls_planner.sim", "pls_planner.ros",
             "pls_planner.lab.data", "pls_planner.lab.training", "pls_planner.lab.evaluation", "pls_planner.lab.bench",
             "pls_planner.lab.bench.ros"]
    up = sorted((a, b) for a in order for b in arrows.get(a, ()) if b in order and order.index(b) > order.index(a))
    assert not up, up


def test_the_floor_check_sees_a_circle():
    """Control: a room graph with an arrow back up has a circle."""
    assert _circle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert _circle({"a": {"b"}, "b": {"c"}}) is None


def test_every_relative_import_names_a_module_that_exists():
    """After a move, a lazy import inside a function still names a module of the tree."""
    missing = {}
    for m, path in MODULES.items():
        pkg = m.split(".") if path.name == "__init__.py" else m.split(".")[:-1]
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom) and (node.level or (node.module or "").startswith(PACKAGES)):
                base = node.module or ""
                if node.level:
                    up = pkg[:len(pkg) - (node.level - 1)]
                    base = ".".join(up + ([base] if base else []))
                if base not in MODULES:
                    missing.setdefault(m, []).append(base)
    assert not missing, missing
