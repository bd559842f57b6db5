"""``colcon build`` of the package in a fresh workspace installs what the node and the launch
files need: package.xml, LICENSE, config, urdf, the models with their ONNX export, every launch
file, the executables, the ament index entry; and the installed package finds its share
directory through the ament index. colcon comes from its own venv: ``PLS_COLCON`` names its
executable (``make test`` sets it), else ``colcon`` on PATH."""

from __future__ import annotations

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
        for f in ("model.json", "weights.pt", "onnx/manifest.json", "onnx/env.onnx", "onnx/sample.onnx"):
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
