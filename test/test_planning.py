"""Planning: RRTConnect and BIT* through the one OMPL module, range shaping, straight line
first, results as data, paths valid against the world."""

from __future__ import annotations

import numpy as np
import pytest

from pls_planner.collision import CollisionWorld
from pls_planner.config import PlanningConfig, RangeShapingConfig, load_config
from pls_planner.planning import PlanStatus, densify, path_length, plan, reference_path, shaped_bounds
from pls_planner.scene import Obstacle, Scene, load_problems
from pls_planner.config import share_dir

A = np.array([1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
B = np.array([-1.2, -1.2, 1.2, -1.57, -1.57, 0.0])


@pytest.fixture(scope="module")
def blocked(robot):
    mid = 0.5 * (A + B)
    tool = robot.fk(mid)[:3, 3]
    wall = Obstacle("box", (tool[0], tool[1], tool[2] - 0.1, 0, 0, 0, 1), size=(0.15, 0.5, 0.5))
    return CollisionWorld(robot, Scene((wall,)))


def test_straight_line_first(robot):
    world = CollisionWorld(robot, Scene())
    res = plan(world, A, B, PlanningConfig())
    assert res.solved and res.planner == "straight" and len(res.path) == 2
    assert res.path_length_rad == pytest.approx(np.linalg.norm(A - B))
    res2 = plan(world, A, B, PlanningConfig(straight_line_first=False))
    assert res2.solved and res2.planner == "rrtconnect"


@pytest.mark.parametrize("planner", ["rrtconnect", "bitstar"])
def test_plans_around_an_obstacle(blocked, planner):
    assert not blocked.motion_valid(A, B, 0.05)
    res = plan(blocked, A, B, PlanningConfig(time_limit_s=2.0), planner=planner, time_limit_s=0.5 if planner == "bitstar" else None)
    assert res.status is PlanStatus.SOLVED, res.reason
    assert res.planner == planner and res.checks > 0 and res.motions > 0
    np.testing.assert_allclose(res.path[0], A)
    np.testing.assert_allclose(res.path[-1], B)
    assert blocked.path_valid(res.path, 0.05)
    assert res.path_length_rad > np.linalg.norm(A - B)


def test_vertex_skipping_keeps_a_valid_shorter_path(blocked):
    from pls_planner.planning import skip_vertices

    res = plan(blocked, A, B, PlanningConfig(time_limit_s=2.0))
    assert res.solved
    # a detour with extra vertices on the free straight edges: skipping removes them
    detour = np.vstack([res.path[:1], res.path[:1] + 0.01, res.path[1:]])
    short = skip_vertices(blocked, detour, 0.05)
    np.testing.assert_allclose(short[0], A)
    np.testing.assert_allclose(short[-1], B)
    assert len(short) < len(detour) and blocked.path_valid(short, 0.05)
    assert path_length(short) <= path_length(detour) + 1e-9
    assert len(short) >= 3  # the wall blocks the straight edge A -> B
    res2 = plan(blocked, A, B, PlanningConfig(time_limit_s=2.0, skip_vertices=True))
    assert res2.solved and blocked.path_valid(res2.path, 0.05)


def test_range_shaping_bounds_the_path(blocked):
    pad = (0.9, 0.9, 0.7, 0.5, 0.5, 0.5)
    lo, hi = shaped_bounds(A, B, pad, blocked.robot.lower, blocked.robot.upper)
    np.testing.assert_allclose(lo, np.minimum(A, B) - pad)
    res = plan(blocked, A, B, PlanningConfig(), shaping=RangeShapingConfig(True, pad))
    assert res.solved
    assert np.all(res.path >= lo - 1e-9) and np.all(res.path <= hi + 1e-9)


def test_timeout_and_invalid_are_results(robot, blocked):
    # goal enclosed in a box: start fine, goal in collision -> invalid, not an exception
    tool = robot.fk(B)[:3, 3]
    cage = CollisionWorld(robot, Scene((Obstacle("box", (*tool, 0, 0, 0, 1), size=(0.3, 0.3, 0.3)),)))
    res = plan(cage, A, B, PlanningConfig())
    assert res.status is PlanStatus.INVALID and "goal" in res.reason
    # bounds too tight to go around the wall -> timeout within the budget
    lo, hi = np.minimum(A, B) - 0.01, np.maximum(A, B) + 0.01
    res = plan(blocked, A, B, PlanningConfig(time_limit_s=0.1), bounds=(lo, hi))
    assert res.status is PlanStatus.TIMEOUT and res.time_s < 0.5 and len(res.path) == 0


def test_reference_is_no_longer_than_rrtconnect_on_average(blocked):
    cfg = PlanningConfig(reference_time_limit_s=0.5, straight_line_first=False)
    ref = reference_path(blocked, A, B, cfg)
    rrt = [plan(blocked, A, B, cfg) for _ in range(5)]
    assert ref.solved and ref.planner == "bitstar"
    assert ref.path_length_rad <= np.mean([r.path_length_rad for r in rrt]) + 1e-6


def test_densify_and_length():
    p = np.array([[0.0] * 6, [1.0, 0, 0, 0, 0, 0], [1.0, 1.0, 0, 0, 0, 0]])
    d = densify(p, 0.3)
    assert np.linalg.norm(np.diff(d, axis=0), axis=1).max() <= 0.3 + 1e-12
    assert path_length(d) == pytest.approx(2.0)
    assert path_length(p[:1]) == 0.0


def test_shipped_problem_set_is_valid_and_solvable(robot):
    from pls_planner.collision import validate_problem

    problems, errors = load_problems(share_dir() / "data" / "problems" / "cluttered50.jsonl")
    assert len(problems) == 50 and errors == []
    cfg = load_config()
    for prob in problems[:5]:
        world = CollisionWorld(robot, prob.scene, cfg.collision)
        assert validate_problem(world, prob).ok
        assert not world.motion_valid(np.array(prob.start), np.array(prob.goal), cfg.planning.resolution_rad)
        assert plan(world, prob.start, prob.goal, cfg.planning).solved
