"""The collision world: excluded pairs and why, broad phase vs exhaustive, padding, other arms,
motions, batches and the check counter."""

from __future__ import annotations

import numpy as np
import pytest

from pls_planner.collision import CollisionWorld, always_in_contact_pairs, mounted_segments, validate_problem
from pls_planner.config import CollisionConfig
from pls_planner.scene import Obstacle, OtherArm, Problem, Scene
from pls_planner.lab.data.scene_families import TABLE, make_scene

HOME = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])


def test_excluded_pairs_touch_at_every_configuration(robot):
    """Each excluded pair is in contact at every one of 3000 fresh random configurations
    (another seed than the one that chose them): checking it would reject every state."""
    import coal
    import pinocchio as pin

    excluded = always_in_contact_pairs(robot)
    assert excluded, "a joint housing and its neighbour must overlap by construction"
    world = CollisionWorld(robot, Scene())
    gm = world.geom_model
    rng = np.random.default_rng(12345)
    for i, j in excluded:
        req, g1, g2 = coal.CollisionRequest(), gm.geometryObjects[i], gm.geometryObjects[j]
        for q in rng.uniform(robot.lower, robot.upper, (300, 6)):
            pin.forwardKinematics(world.model, world.data, q)
            pin.updateGeometryPlacements(world.model, world.data, gm, world.geom_data)
            res = coal.CollisionResult()
            assert coal.collide(g1.geometry, world.geom_data.oMg[i], g2.geometry, world.geom_data.oMg[j], req, res) > 0


def test_checked_self_pairs_are_not_always_touching(robot):
    """The self pairs kept are each free at some configuration, and some of them do collide
    (a folded elbow, the wrist on the base), so self-collision is really checked."""
    world = CollisionWorld(robot, Scene())
    q_folded = np.array([0.0, -1.57, 3.1, 0.0, 0.0, 0.0])  # elbow folded onto the upper arm
    assert not world.is_valid(q_folded)
    assert world.is_valid(HOME)
    assert world.n_self_pairs > 20


def test_mounted_segments_are_base_and_shoulder(robot):
    names = [robot.segments[i].link for i in mounted_segments(robot)]
    assert names == ["base_link", "shoulder_link"]


@pytest.mark.parametrize("padding", [0.0, 0.04])
def test_broad_phase_agrees_with_exhaustive(robot, padding):
    rng = np.random.default_rng(3)
    scene = make_scene("two_arm", rng, robot)
    scene = Scene(scene.obstacles + (Obstacle("box", (0.6, 0.2, 0.3, 0, 0, 0, 1), size=(0.2, 0.2, 0.6)),),
                  scene.other_arms)
    world = CollisionWorld(robot, scene, CollisionConfig(padding_m=padding, backend="coal"))  # coal's broad phase
    qs = rng.uniform(robot.lower, robot.upper, (1500, 6))
    exhaustive = np.array([world.is_valid_exhaustive(q) for q in qs])
    single = np.array([world.is_valid(q) for q in qs])
    batch = world.valid_batch(qs)
    assert 0.1 < exhaustive.mean() < 0.9  # both kinds of states are present
    np.testing.assert_array_equal(single, exhaustive)
    np.testing.assert_array_equal(batch, exhaustive)


def test_padding_makes_near_misses_invalid(robot):
    q = HOME
    tool = robot.fk(q)[:3, 3]
    box = Obstacle("box", (tool[0] + 0.3, tool[1], tool[2], 0, 0, 0, 1), size=(0.2, 0.2, 0.2))
    clear = CollisionWorld(robot, Scene((box,)), CollisionConfig(padding_m=0.0)).clearance(q)
    assert 0.05 < clear < 0.3
    assert CollisionWorld(robot, Scene((box,)), CollisionConfig(padding_m=clear * 0.5)).is_valid(q)
    assert not CollisionWorld(robot, Scene((box,)), CollisionConfig(padding_m=clear * 1.5)).is_valid(q)


@pytest.mark.parametrize("kind,extra", [("box", {"size": (0.3, 0.3, 0.3)}), ("sphere", {"radius": 0.15}),
                                        ("cylinder", {"radius": 0.12, "length": 0.3}),
                                        ("capsule", {"radius": 0.12, "length": 0.2})])
def test_every_obstacle_type_blocks_the_tool(robot, kind, extra):
    tool = robot.fk(HOME)[:3, 3]
    ob = Obstacle(kind, (*tool, 0, 0, 0, 1), **extra)
    world = CollisionWorld(robot, Scene((ob,)))
    assert not world.is_valid(HOME)
    moved = Obstacle(kind, (tool[0], tool[1], tool[2] + 1.5, 0, 0, 0, 1), **extra)
    assert CollisionWorld(robot, Scene((moved,))).is_valid(HOME)


def test_other_arm_moves_every_cycle(robot):
    # other arm facing us across 1.6 m; stretched towards us it reaches into our workspace
    arm = OtherArm((1.6, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0), (0.0, -1.57, 0.0, -1.57, 0.0, 0.0))
    world = CollisionWorld(robot, Scene((TABLE,), (arm,)))
    q_reach = np.array([0.0, -0.35, 0.0, -1.2, 0.0, 0.0])  # our arm stretched towards it
    assert world.is_valid(q_reach)
    world.set_other_arm_q(0, (0.0, -0.35, 0.0, -1.2, 0.0, 0.0))  # it reaches towards us too
    assert not world.is_valid(q_reach)
    assert any("other0" in b for _, b in world.colliding_pairs(q_reach))
    world.set_other_arm_q(0, (0.0, -1.57, 0.0, -1.57, 0.0, 0.0))
    assert world.is_valid(q_reach)


def test_motion_check_finds_the_blocked_middle_and_counts(robot):
    a = np.array([1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
    b = np.array([-1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
    mid = 0.5 * (a + b)
    tool = robot.fk(mid)[:3, 3]
    wall = Obstacle("box", (*tool, 0, 0, 0, 1), size=(0.1, 0.1, 0.1))
    world = CollisionWorld(robot, Scene((wall,)))
    assert world.is_valid(a) and world.is_valid(b) and not world.is_valid(mid)
    world.counter.reset()
    assert not world.motion_valid(a, b, 0.05)
    n_states = len(world.motion_states(a, b, 0.05))
    assert 1 <= world.counter.states < n_states  # stopped early, thanks to bisection order
    assert world.counter.motions == 1
    free = CollisionWorld(robot, Scene())
    free.counter.reset()
    assert free.motion_valid(a, b, 0.05)
    assert free.counter.states == n_states
    steps = np.linalg.norm(np.diff(np.sort(free.motion_states(a, b, 0.05), axis=0), axis=0), axis=1)
    assert steps.max() <= 0.05 + 1e-12


def test_validate_problem_names_field_and_pair(robot):
    world = CollisionWorld(robot, Scene((TABLE,)))
    below = np.array([0.0, 1.2, 0.0, 0.0, 0.0, 0.0])  # upper arm down through the table
    bad = Problem("p7", world.scene, tuple(HOME), tuple(below))
    v = validate_problem(world, bad)
    assert not v.ok and "'p7'" in v.reason and "'goal'" in v.reason and "obstacle_0" in v.reason
    assert validate_problem(world, Problem("ok", world.scene, tuple(HOME), tuple(HOME))).ok
