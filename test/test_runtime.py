"""The node's runtime without the training stack: the shipped models' ONNX export equals torch,
stale or broken exports are refused, and the node builds in every mode, and refuses every bad
configuration with one FATAL line and exit 2, in a process that cannot import torch, pyarrow,
ray, matplotlib (test/runtime_only.py)."""

from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from pls_planner.errors import ModelFileError
from pls_planner.learning import distributions as dist
from pls_planner.learning.inference import SubgoalModel
from pls_planner.learning.runtime import MANIFEST, ONNX_DIR
from pls_planner.scene import Obstacle, OtherArm, Scene

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = sorted(p.parent for p in (ROOT / "models").glob("*/model.json")
                 if json.loads(p.read_text()).get("format") == "pls-subgoal-model")  # the CVAE + estimator models
RUNTIME_ONLY = str(ROOT / "test" / "runtime_only.py")


def _scene() -> Scene:
    box = Obstacle("box", (0.6, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0), size=(0.2, 0.4, 0.3))
    return Scene((box,), (OtherArm((1.5, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0), (0.3, -1.2, 1.0, -1.4, -1.57, 0.0)),))


@pytest.mark.parametrize("model_dir", SHIPPED, ids=lambda p: p.name)
def test_onnx_export_of_each_shipped_model_equals_torch(model_dir, robot):
    assert (model_dir / ONNX_DIR / MANIFEST).is_file(), "export it: pls models export --model " + str(model_dir)
    onnx = SubgoalModel.load(model_dir, robot, backend="onnx")
    torch_ = SubgoalModel.load(model_dir, robot, backend="torch")
    auto = SubgoalModel.load(model_dir, robot)
    assert (onnx.backend, torch_.backend, auto.backend) == ("onnxruntime", "torch", "onnxruntime")
    rng = np.random.default_rng(0)
    emb_o, emb_t = onnx.encode(_scene()), torch_.encode(_scene())
    np.testing.assert_allclose(emb_o, emb_t, rtol=1e-5, atol=1e-5)
    start, goal = rng.uniform(robot.lower, robot.upper, (2, 6)) * 0.5
    for n in (1, 64):
        np.testing.assert_allclose(onnx.sample(emb_t, start, goal, n, rng=n), torch_.sample(emb_t, start, goal, n, rng=n),
                                   rtol=1e-5, atol=1e-5)
    f, t = rng.uniform(robot.lower, robot.upper, (2, 50, 6))
    for quantity in dist.QUANTITIES:
        for family in dist.FAMILIES:
            for a, b in zip(onnx.distribution(emb_t, f, t, quantity, family), torch_.distribution(emb_t, f, t, quantity, family)):
                np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-5, err_msg=f"{quantity}_{family}")
    p_o, p_t = onnx.propose(emb_t, start, goal, 16, rng=3), torch_.propose(emb_t, start, goal, 16, rng=3)
    np.testing.assert_allclose(p_o.t_from_start, p_t.t_from_start, rtol=1e-5)
    np.testing.assert_allclose(p_o.t_to_goal, p_t.t_to_goal, rtol=1e-5)


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst, ignore=shutil.ignore_patterns("checkpoint.pt", "*.png"))
    return dst


def test_a_stale_or_broken_export_is_refused(tmp_path, robot):
    src = SHIPPED[0]
    d = _copy(src, tmp_path / "stale")
    m = json.loads((d / ONNX_DIR / MANIFEST).read_text())
    m["weights_sha256"] = "0" * 64
    (d / ONNX_DIR / MANIFEST).write_text(json.dumps(m))
    with pytest.raises(ModelFileError, match="stale"):
        SubgoalModel.load(d, robot, backend="onnx")
    d = _copy(src, tmp_path / "truncated")
    f = d / ONNX_DIR / "sample.onnx"
    f.write_bytes(f.read_bytes()[:1000])
    with pytest.raises(ModelFileError, match="sample.onnx sha256 differs"):
        SubgoalModel.load(d, robot)
    d = _copy(src, tmp_path / "bad_weights")
    w = d / "weights.pt"
    w.write_bytes(w.read_bytes()[:1000])
    with pytest.raises(ModelFileError, match="weights.pt sha256 differs"):
        SubgoalModel.load(d, robot, backend="onnx")
    (d / "weights.pt").unlink()  # a runtime install may ship the export alone
    assert SubgoalModel.load(d, robot, backend="onnx").backend == "onnxruntime"
    d = _copy(src, tmp_path / "none")
    shutil.rmtree(d / ONNX_DIR)
    with pytest.raises(ModelFileError, match="manifest.json is missing"):
        SubgoalModel.load(d, robot, backend="onnx")
    assert SubgoalModel.load(d, robot).backend == "torch"  # auto: no export, torch is installed here


def _run(code_or_module: list[str], tmp_path: Path, timeout: float = 180) -> subprocess.CompletedProcess:
    env = {**os.environ, "ROS_DOMAIN_ID": str(random.SystemRandom().randint(101, 200)),
           "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "PYTHONPATH": str(ROOT)}
    return subprocess.run([sys.executable, RUNTIME_ONLY, *code_or_module], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=timeout)


def test_the_runtime_only_process_really_blocks_torch(tmp_path):
    out = _run(["-c", "import torch"], tmp_path, timeout=60)
    assert out.returncode == 1 and "blocked: runtime-only install" in out.stderr


BUILD_NODES = """
import json, sys
import rclpy
from pls_planner.ros.node import PlsPlannerNode
from rclpy.parameter import Parameter

def mode(**params):
    node = PlsPlannerNode(parameter_overrides=[Parameter(k, value=v) for k, v in params.items()])
    try:
        return [node.core.pls is not None, getattr(node.core.model, "backend", None)]
    finally:
        node.destroy_node()

rclpy.init()
modes = {"default": mode(), "cvae": mode(**{"pls.model_dir": sys.argv[3]}),
         "fallback": mode(**{"node.fallback_rrtconnect": True}),
         "missing": mode(**{"pls.model_dir": sys.argv[1]}), "no_export": mode(**{"pls.model_dir": sys.argv[2]})}
rclpy.shutdown()
print("MODES", json.dumps(modes))
"""


def test_every_node_mode_builds_without_the_training_stack(tmp_path):
    no_export = _copy(SHIPPED[0], tmp_path / "no_export")
    shutil.rmtree(no_export / ONNX_DIR)
    out = _run(["-c", BUILD_NODES, str(tmp_path / "missing"), str(no_export), str(SHIPPED[0])], tmp_path)
    assert out.returncode == 0, out.stderr[-3000:]
    modes = json.loads(out.stdout.split("MODES", 1)[1].splitlines()[0])
    assert modes == {"default": [True, "numpy"], "cvae": [True, "onnxruntime"], "fallback": [False, None],
                     "missing": [False, None], "no_export": [False, None]}
    assert "torch is not installed and it has no ONNX export" in out.stderr  # the WARN of the fallback
    assert "RUNTIME_ONLY_LEAKS []" in out.stdout
    assert "Traceback" not in out.stderr


BAD = [
    (["-p", "node.cycle_period_s:=abc"], "expecting type 'DOUBLE'"),
    (["-p", "node.cycle_period_s:=-1.0"], "out of range"),
    (["-p", "pls.model_dir:=/nonexistent", "-p", "node.model_fallback:=false"], "node.model_fallback is false"),
    (["-p", "robot.urdf_path:=/nonexistent.urdf"], "URDF not found"),
    (["-p", "pls.t_d_s:=-0.5"], "t_d_s"),
    (["--params-file", "/nonexistent.yaml"], "params file"),
]


@pytest.mark.parametrize("ros_args,reason", BAD, ids=[" ".join(a) for a, _ in BAD])
def test_a_bad_configuration_is_one_fatal_line_and_exit_2(tmp_path, ros_args, reason):
    out = _run(["-m", "pls_planner.ros.node", "--ros-args", *ros_args], tmp_path, timeout=120)
    fatal = [line for line in out.stderr.splitlines() if "[FATAL]" in line]
    assert out.returncode == 2, out.stderr[-3000:]
    assert len(fatal) == 1 and reason in fatal[0], out.stderr[-3000:]
    assert "Traceback" not in out.stderr


def test_a_training_command_without_the_training_set_is_one_line_and_exit_2(tmp_path):
    out = _run(["-m", "pls_planner.cli", "train", "--data", str(tmp_path), "--out", str(tmp_path / "m")], tmp_path,
               timeout=60)
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert out.returncode == 2 and len(lines) == 1 and "needs torch" in lines[0], out.stderr[-2000:]


def test_pls_bag_version_and_plan_work_in_the_runtime_install(tmp_path):
    """``pls bag replay`` plays a shipped bag and records what it plays into a new bag, which
    reads back, in a process that cannot import the training set; ``pls --version`` and
    ``pls plan --variant T-L-S-D`` too."""
    out = tmp_path / "replayed"
    r = _run(["-m", "pls_planner.cli", "bag", "replay", str(ROOT / "test" / "bags" / "two_arm"), "--rate", "4",
              "--record-out", str(out)], tmp_path, timeout=120)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "RUNTIME_ONLY_LEAKS []" in r.stdout and "Traceback" not in r.stderr
    from pls_planner.bagfile import read_bag

    topics = set(read_bag(out)) if out.exists() else set()
    assert "/joint_states" in topics, (topics, r.stderr[-2000:])
    v = _run(["-m", "pls_planner.cli", "--version"], tmp_path, timeout=60)
    assert v.returncode == 0 and v.stdout.startswith("pls_planner "), v.stderr[-1000:]
    p = _run(["-m", "pls_planner.cli", "plan", str(ROOT / "data" / "problems" / "example.jsonl"), "--variant",
              "T-L-S-D"], tmp_path, timeout=120)
    assert p.returncode == 0 and '"planner": "PLS T-L-S-D"' in p.stdout, p.stderr[-2000:]
    assert "RUNTIME_ONLY_LEAKS []" in p.stdout
