"""``colcon build`` of the package in a fresh workspace installs what the node and the launch
files need: package.xml, LICENSE, config, urdf, the models with their ONNX export, every launch
file, the executables, the ament index entry; and the installed package finds its share
directory through the ament index. colcon comes from its own venv: ``PLS_COLCON`` names its
executable (``make test`` sets it), else ``colcon`` on PATH."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "pls_planner"


def _colcon() -> str:
    exe = os.environ.get("PLS_COLCON") or shutil.which("colcon")
    if not exe:
        pytest.skip("no colcon: set PLS_COLCON to a colcon executable (make test does)")
    return exe


def _source_files() -> list[str]:
    out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    return [f for f in out.stdout.splitlines() if (ROOT / f).is_file()]


@pytest.fixture(scope="module")
def installed(tmp_path_factory) -> Path:
    colcon = _colcon()
    ws = tmp_path_factory.mktemp("ws")
    src = ws / "src" / PACKAGE
    for f in _source_files():
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / f, src / f)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH", "VIRTUAL_ENV")}
    env["PATH"] = str(Path(colcon).resolve().parent) + os.pathsep + env.get("PATH", "")
    out = subprocess.run([colcon, "build", "--packages-select", PACKAGE, "--event-handlers", "console_direct-"],
                         cwd=ws, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    return ws / "install" / PACKAGE


def test_colcon_installs_the_share_files_and_executables(installed):
    share = installed / "share" / PACKAGE
    for f in ("package.xml", "LICENSE", "config/pls_planner.yaml", "config/learning.yaml", "urdf/ur10e.urdf"):
        assert (share / f).is_file(), f
    models = sorted(p.parent.name for p in (ROOT / "models").glob("*/model.json"))
    assert models
    for m in models:
        geometry = json.loads((ROOT / "models" / m / "model.json").read_text()).get("format") == "pls-geometry-model"
        # the geometry estimator runs on numpy (weights.npz); the CVAE + estimators on their ONNX export
        need = ("model.json", "weights.npz") if geometry else (
            "model.json", "weights.pt", "onnx/manifest.json", "onnx/env.onnx", "onnx/sample.onnx")
        for f in need:
            assert (share / "models" / m / f).is_file(), f"models/{m}/{f}"
    launch = sorted(p.name for p in (ROOT / "launch").glob("*.launch.py")) if (ROOT / "launch").is_dir() else []
    for f in launch:
        assert (share / "launch" / f).is_file(), f"launch/{f}"
    for exe in ("pls_planner", "pls", "pls_sim", "pls_other_arm"):
        assert os.access(installed / "lib" / PACKAGE / exe, os.X_OK), exe
    assert (installed / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()


def test_the_installed_package_finds_its_share_directory(installed):
    site = next(installed.glob("lib/python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": str(site), "AMENT_PREFIX_PATH": str(installed)}
    code = "from pls_planner.config import share_dir, default_config_path; print(share_dir()); print(default_config_path())"
    out = subprocess.run([sys.executable, "-c", code], cwd=installed, env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr[-2000:]
    share, cfg = out.stdout.split()
    assert Path(share) == installed / "share" / PACKAGE and Path(cfg).is_file()


# each runtime requirement and the rosdep key(s) package.xml declares for it (none: pip only, no
# rosdep key exists; test/test_rosdep.py checks every key resolves)
ROSDEP_KEYS = {
    "ros-jazzy-rclpy": ["rclpy", "rcl_interfaces", "builtin_interfaces"],
    "ros-jazzy-common-interfaces": ["std_msgs", "sensor_msgs", "geometry_msgs", "trajectory_msgs",
                                    "visualization_msgs", "diagnostic_msgs"],
    "ompl": ["ompl"], "pin": ["pinocchio"], "coal": ["coal"], "ruckig": ["ruckig"],
    "numpy": ["python3-numpy"], "pyyaml": ["python3-yaml"], "onnxruntime": ["python3-onnxruntime-pip"],
    "threadpoolctl": [], "rosbags": ["python3-rosbags-pip"], "numba": [],
}


def test_package_xml_declares_every_runtime_requirement_and_the_license():
    import re
    import xml.etree.ElementTree as ET

    pkg = ET.parse(ROOT / "package.xml").getroot()
    exec_deps = {e.text for e in pkg.iter("exec_depend")}
    reqs = [re.split(r"[\[=<>]", line)[0].strip() for line in (ROOT / "requirements" / "runtime.txt").read_text().splitlines()
            if line.strip() and not line.startswith("#")]
    assert reqs and set(reqs) <= set(ROSDEP_KEYS), f"map {sorted(set(reqs) - set(ROSDEP_KEYS))} to rosdep keys"
    for r in reqs:
        assert set(ROSDEP_KEYS[r]) <= exec_deps, (r, ROSDEP_KEYS[r])
    assert "ament_index_python" in exec_deps  # share_dir() of an installed package
    lic = pkg.find("license")
    assert lic.text == "BSD-3-Clause" and lic.get("file") == "LICENSE" and (ROOT / "LICENSE").is_file()
    assert "BSD 3-Clause License" in (ROOT / "LICENSE").read_text()
    assert 'license="BSD-3-Clause"' in (ROOT / "setup.py").read_text()
