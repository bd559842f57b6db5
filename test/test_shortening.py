"""Path shortening: vertex skipping and partial shortcuts keep a valid path, never longer,
deterministic given the random generator."""

from __future__ import annotations

import numpy as np
import pytest

from pls_planner.collision import CollisionWorld
from pls_planner.config import PlanningConfig
from pls_planner.errors import ConfigError, ShapeError
from pls_planner.planning import path_length, plan, skip_vertices
from pls_planner.scene import Obstacle, Scene
from pls_planner.shortening import shorten, shorten_report

A = np.array([1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
B = np.array([-1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
RES = 0.05


@pytest.fixture(scope="module")
def blocked(robot):
    mid = 0.5 * (A + B)
    tool = robot.fk(mid)[:3, 3]
    wall = Obstacle("box", (tool[0], tool[1], tool[2] - 0.1, 0, 0, 0, 1), size=(0.15, 0.5, 0.5))
    return CollisionWorld(robot, Scene((wall,)))


@pytest.fixture(scope="module")
def detour(blocked):
    """A valid zig-zag path around the wall: RRTConnect's path densified with a wiggle."""
    res = plan(blocked, A, B, PlanningConfig(time_limit_s=2.0, straight_line_first=False))
    assert res.solved
    rng = np.random.default_rng(0)
    out = [res.path[0]]
    for a, b in zip(res.path[:-1], res.path[1:]):
        for w in (0.25, 0.5, 0.75):
            q = a + w * (b - a) + rng.normal(0, 0.05, 6)
            if blocked.motion_valid(out[-1], q, RES) and blocked.motion_valid(q, b, RES):
                out.append(q)
        out.append(b)
    path = np.array(out)
    assert blocked.path_valid(path, RES)
    return path


def refined_valid(world: CollisionWorld, path: np.ndarray) -> bool:
    """Every edge valid at twice the resolution's density (the states between the checked ones too)."""
    return all(world.valid_batch(np.linspace(a, b, 2 * int(np.ceil(np.linalg.norm(b - a) / RES)) + 1)).all()
               for a, b in zip(path[:-1], path[1:]))


def test_shortens_and_keeps_a_valid_path(blocked, detour):
    r = shorten_report(blocked, detour, RES, 1.0, np.random.default_rng(1), max_shortcuts=200)
    np.testing.assert_array_equal(r.path[0], A)
    np.testing.assert_array_equal(r.path[-1], B)
    assert blocked.path_valid(r.path, RES)
    assert refined_valid(blocked, r.path)
    assert r.length_rad <= path_length(skip_vertices(blocked, detour, RES)) + 1e-9
    assert r.length_rad < r.length_before_rad
    assert r.taken > 0 and r.tried == 200
    assert len(r.path) >= 3  # the wall is still in the way


def test_deterministic_given_the_generator(blocked, detour):
    a = shorten(blocked, detour, RES, 10.0, np.random.default_rng(7), max_shortcuts=50)
    b = shorten(blocked, detour, RES, 10.0, np.random.default_rng(7), max_shortcuts=50)
    np.testing.assert_array_equal(a, b)


def test_zero_budget_is_vertex_skipping(blocked, detour):
    np.testing.assert_array_equal(shorten(blocked, detour, RES, 0.0, np.random.default_rng(0), refine=1),
                                  skip_vertices(blocked, detour, RES))
    fine = shorten(blocked, detour, RES, 0.0, np.random.default_rng(0))
    assert blocked.path_valid(fine, RES) and refined_valid(blocked, fine)


def test_short_paths_and_bad_input(blocked):
    np.testing.assert_array_equal(shorten(blocked, A[None], RES, 0.1, np.random.default_rng(0)), A[None])
    two = np.stack([A, A + 0.1])
    np.testing.assert_array_equal(shorten(blocked, two, RES, 0.1, np.random.default_rng(0)), two)
    with pytest.raises(ShapeError):
        shorten(blocked, np.zeros((3, 5)), RES, 0.1, np.random.default_rng(0))
    with pytest.raises(ConfigError):
        shorten(blocked, two, 0.0, 0.1, np.random.default_rng(0))
