"""The node as its own process over DDS, started as a runtime-only install runs it (no torch,
pyarrow, ray, matplotlib: test/runtime_only.py), with the shipped model: a remapped node name
(``-r __node:=...``) keeps the values of the ``/**:`` parameter file; a file keyed by the old
node name would drop them (the control)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parent.parent
RUNTIME_ONLY = str(ROOT / "test" / "runtime_only.py")


@pytest.fixture(scope="module")
def ros():
    from pls_planner.lab.bench.ros.testing import RosHarness

    with RosHarness(threads=2) as h:
        yield h


def _params_file(tmp_path: Path, key: str) -> Path:
    data = yaml.safe_load((ROOT / "config" / "pls_planner.yaml").read_text())
    assert list(data) == ["/**"]
    params = data["/**"]["ros__parameters"]
    params["node"]["cycle_period_s"] = 0.25
    params["pls"]["t_d_s"] = 0.04
    path = tmp_path / f"params_{key.strip('/*') or 'all'}.yaml"
    path.write_text(yaml.safe_dump({key: {"ros__parameters": params}}))
    return path


def _get(ros, node_name: str, names: list[str]) -> list:
    from rcl_interfaces.srv import GetParameters

    probe = ros.node("param_probe")
    try:
        cli = probe.create_client(GetParameters, f"/{node_name}/get_parameters")
        assert cli.wait_for_service(timeout_sec=60.0), f"/{node_name}/get_parameters never appeared"
        fut = cli.call_async(GetParameters.Request(names=names))
        assert ros.wait_for(fut.done, 20.0), "no answer from get_parameters"
        return [v.double_value for v in fut.result().values]
    finally:
        ros.remove(probe)


@pytest.mark.parametrize("key,expected", [("/**", [0.25, 0.04]), ("pls_planner", [0.1, 0.05])],
                         ids=["keyed-all-nodes", "keyed-by-old-name-control"])
def test_a_remapped_node_keeps_the_parameters_of_the_file(ros, tmp_path, key, expected):
    params = _params_file(tmp_path, key)
    env = {**os.environ, **ros.env, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen([sys.executable, RUNTIME_ONLY, "-m", "pls_planner.ros.node", "--ros-args",
                             "-r", "__node:=arm_planner", "--params-file", str(params)],
                            cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert _get(ros, "arm_planner", ["node.cycle_period_s", "pls.t_d_s"]) == expected
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err[-3000:]
    assert "[arm_planner]: pls_planner ready: mode PLS" in err, err[-3000:]
    assert "RUNTIME_ONLY_LEAKS []" in out and "Traceback" not in err
