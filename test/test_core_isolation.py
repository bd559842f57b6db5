"""The core never imports rclpy: load every core module in a fresh interpreter and look."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CORE = sorted(".".join(p.relative_to(ROOT / "pls_planner").with_suffix("").parts)
              for p in (ROOT / "pls_planner").rglob("*.py")
              if p.stem not in {"__init__", "__main__"} and "ros" not in p.relative_to(ROOT / "pls_planner").parts)


def test_core_modules_do_not_import_rclpy():
    assert {"robot", "scene", "collision", "planning", "cli"} <= set(CORE)
    code = ("import sys, importlib\n"
            f"for m in {CORE!r}: importlib.import_module('pls_planner.' + m)\n"
            "importlib.import_module('pls_msgs_py')\n"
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
