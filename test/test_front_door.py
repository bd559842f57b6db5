"""The front door, pls_planner.Planner: the README's example runs as written, and the statuses
and the caching hold on the real URDF and the shipped model."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import pls_planner
from pls_planner.errors import ShapeError

ROOT = Path(__file__).resolve().parent.parent
START = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
GOAL = np.array([1.2, -1.2, 1.2, -1.5, -1.57, 0.3])


def _readme_example() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    m = re.search(r"<!-- the example below runs in test/test_front_door.py -->\n```python\n(.*?)```", text, re.S)
    assert m, "README: the Python API example is missing"
    return m.group(1)


def test_the_readme_example_runs(monkeypatch, capsys):
    monkeypatch.chdir(ROOT)
    exec(compile(_readme_example(), "README.md", "exec"), {"__name__": "__readme__"})
    out = capsys.readouterr().out
    assert pls_planner.PlannerStatus.SUCCEEDED.sentence in out


@pytest.fixture(scope="module")
def planner():
    return pls_planner.Planner.from_config()


def test_from_config_builds_once_and_plans_with_the_model(planner):
    assert planner.model is not None and planner.robot.joint_names
    r = planner.plan(START, GOAL)
    assert r.succeeded and r.path.shape[1] == 6
    assert np.allclose(r.path[0], START) and np.allclose(r.path[-1], GOAL)
    assert r.trajectory is not None and r.trajectory.duration_s > 0
    w = planner.world()
    assert planner.plan(START, GOAL).succeeded and planner.world() is w  # the same scene: the same world


def test_a_pose_goal_is_planned_to_its_ik_solution(planner):
    pose = [0.6, 0.3, 0.5, 1.0, 0.0, 0.0, 0.0]
    r = planner.plan(START, pose, seed=1)
    assert r.succeeded, r.status.sentence
    tool = np.asarray(planner.robot.fk(r.goal, planner.cfg.robot.tool_frame))
    position = tool[:3, 3] if tool.shape == (4, 4) else tool[:3]
    assert np.linalg.norm(position - pose[:3]) < 1e-3


def test_unreachable_goals_are_results_and_bad_inputs_raise(planner):
    assert planner.plan(START, [3.0] * 6).status is pls_planner.PlannerStatus.INVALID_GOAL
    far = planner.plan(START, [5.0, 0.0, 0.5, 0.0, 0.0, 0.0, 1.0])
    assert far.status is pls_planner.PlannerStatus.UNREACHABLE_POSE and not far.succeeded
    assert planner.plan([9.0] * 6, GOAL).status is pls_planner.PlannerStatus.INVALID_START
    with pytest.raises(ShapeError):
        planner.plan(START[:5], GOAL)
    with pytest.raises(ShapeError):
        planner.plan(START, [1.0, 2.0])


def test_a_mapping_without_a_model_is_range_shaped_rrtconnect():
    p = pls_planner.Planner.from_config({"planning": {"time_limit_s": 0.5}}, model=False)
    assert p.model is None and p.cfg.planning.time_limit_s == 0.5
    r = p.plan(START, GOAL)
    assert r.succeeded and r.inference_s == 0.0
    wrapped = {"/**": {"ros__parameters": {"planning": {"time_limit_s": 0.25}}}}  # as a parameter file reads
    assert pls_planner.Planner.from_config(wrapped, model=False).cfg.planning.time_limit_s == 0.25
