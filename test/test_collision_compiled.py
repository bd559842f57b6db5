"""The compiled collision backend against coal, its reference: FK, states, edges, moving arms,
padding, vertex skipping, and the oracle over every scene family (no state free under the
compiled checker that coal calls colliding)."""

from dataclasses import replace

import numpy as np
import pytest

from pls_planner.collision import CollisionWorld
from pls_planner.collision_compiled import chain_arrays
from pls_planner.config import CollisionConfig, PlanningConfig
from pls_planner.errors import ConfigError
from pls_planner.lab.data.scene_families import bench_scene
from pls_planner.lab.data.scene_families import sample_start_goal
from pls_planner.lab.bench.collision_oracle import ORACLE_FAMILIES, compare_states, near_contact_states, oracle_families
from pls_planner.planning import plan, skip_vertices
from pls_planner.robot import Robot
from pls_planner.scene import Obstacle, OtherArm, Scene

COMPILED = CollisionConfig(backend="compiled")
COAL = CollisionConfig(backend="coal")


@pytest.fixture(scope="module")
def robot():
    return Robot()


@pytest.fixture(scope="module")
def worlds(robot):
    scene = bench_scene(0)
    return CollisionWorld(robot, scene, COAL), CollisionWorld(robot, scene, COMPILED)


def test_fk_matches_pinocchio(robot, worlds):
    rng = np.random.default_rng(0)
    for q in rng.uniform(robot.lower, robot.upper, (50, 6)):
        np.testing.assert_allclose(worlds[1]._fast.segment_points(q), robot.segment_points(q), atol=1e-12)


def test_backend_is_reported(worlds):
    assert worlds[0].backend == "coal" and worlds[1].backend == "compiled"


@pytest.mark.parametrize("family", ORACLE_FAMILIES)
def test_no_state_free_that_coal_calls_colliding(robot, family):
    # 2 scenes x 10000 states: half uniform, half near coal's or the compiled boundary
    tally = oracle_families(robot, CollisionConfig(), 20000, families=[family], scenes_per_family=2,
                            clearance_samples=0, seed=11)[family]
    assert tally.states >= 19000
    assert 0.2 < tally.coal_colliding / tally.states < 0.95  # both sides of the boundary are sampled
    assert tally.misses == 0, tally.miss_states
    # stricter only by rounding and the cylinders' enclosing test: a fraction of coal's free states,
    # most of them within 0.1 mm of contact (half the states are sampled there)
    assert tally.stricter <= 0.15 * (tally.states - tally.coal_colliding)


def test_padding_and_self_padding_are_honoured(robot):
    cfg = CollisionConfig(padding_m=0.05, self_padding_m=0.004, backend="coal")
    scene = bench_scene(3)
    ref, fast = CollisionWorld(robot, scene, cfg), CollisionWorld(robot, scene, replace(cfg, backend="compiled"))
    rng = np.random.default_rng(5)
    qs = np.concatenate([rng.uniform(robot.lower, robot.upper, (4000, 6)),
                         near_contact_states(ref.collisions_batch, rng, 4000, robot.lower, robot.upper)])
    t = compare_states(ref, fast, qs, clearance_samples=0)
    assert t.misses == 0
    assert 0.2 < t.coal_colliding / t.states < 0.95
    # the padding matters: without it the compiled checker calls many of these states free
    t0 = compare_states(ref, CollisionWorld(robot, scene, COMPILED), qs, clearance_samples=0)
    assert t0.misses > 100


def test_other_arm_moves_in_both(robot):
    scene = Scene((Obstacle("box", (0.2, 0.0, -0.03, 0, 0, 0, 1), size=(2.4, 1.6, 0.06)),),
                  (OtherArm((1.3, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0), (0.0, -1.57, 0.0, -1.57, 0.0, 0.0)),))
    ref, fast = CollisionWorld(robot, scene, COAL), CollisionWorld(robot, scene, COMPILED)
    rng = np.random.default_rng(2)
    for _ in range(3):
        q_other = rng.uniform(-np.pi, np.pi, 6)
        q_other[1] = rng.uniform(-2.5, -0.6)
        ref.set_other_arm_q(0, q_other)
        fast.set_other_arm_q(0, q_other)
        qs = near_contact_states(ref.collisions_batch, rng, 3000, robot.lower, robot.upper)
        t = compare_states(ref, fast, qs, clearance_samples=0)
        assert t.misses == 0
        assert t.coal_colliding > 0


def test_edges_agree_and_count_checks(robot, worlds):
    ref, fast = worlds
    rng = np.random.default_rng(4)
    res = PlanningConfig().resolution_rad
    both = lax = 0
    for _ in range(400):
        a = rng.uniform(robot.lower, robot.upper)
        b = np.clip(a + rng.normal(0, 0.6, 6), robot.lower, robot.upper)
        r0 = ref.counter.states
        ok_ref = ref.motion_valid(a, b, res)
        f0 = fast.counter.states
        ok_fast = fast.motion_valid(a, b, res)
        lax += ok_fast and not ok_ref
        both += ok_fast == ok_ref
        if ok_fast and ok_ref:  # a free edge: every state checked by both
            assert fast.counter.states - f0 == ref.counter.states - r0
    assert lax == 0
    assert both >= 390


def test_edge_end_outside_limits_is_invalid(robot, worlds):
    fast = worlds[1]
    q0 = np.zeros(6)
    q1 = robot.upper + 0.1
    assert not fast.motion_valid(q0, q1, 0.05)


def test_skip_vertices_compiled_keeps_free_edges(robot, worlds):
    ref, fast = worlds
    cfg = replace(PlanningConfig(), straight_line_first=False, seed=3)
    rng = np.random.default_rng(7)
    for _ in range(5):
        sg = sample_start_goal(rng, ref)
        if sg is None or not fast.is_valid(sg.start) or not fast.is_valid(sg.goal):
            continue
        r = plan(fast, sg.start, sg.goal, cfg)
        if not r.solved:
            continue
        short = skip_vertices(fast, r.path, cfg.resolution_rad)
        np.testing.assert_array_equal(short[0], r.path[0])
        np.testing.assert_array_equal(short[-1], r.path[-1])
        assert len(short) <= len(r.path)
        assert ref.path_valid(short, cfg.resolution_rad)


def test_planning_with_the_compiled_backend_gives_coal_valid_paths(robot, worlds):
    ref, fast = worlds
    cfg = replace(PlanningConfig(), straight_line_first=False, time_limit_s=2.0)
    rng = np.random.default_rng(9)
    solved = 0
    for _ in range(12):
        sg = sample_start_goal(rng, ref)
        if sg is None or not fast.is_valid(sg.start) or not fast.is_valid(sg.goal):
            continue
        r = plan(fast, sg.start, sg.goal, cfg)
        if r.solved:
            solved += 1
            assert ref.path_valid(r.path, cfg.resolution_rad)
            assert r.checks > 0
    assert solved >= 4


def test_non_revolute_joint_is_refused():
    import pinocchio as pin

    model = pin.Model()
    model.addJoint(0, pin.JointModelPX(), pin.SE3.Identity(), "slide")
    with pytest.raises(ConfigError, match="revolute"):
        chain_arrays(model)


def test_every_obstacle_type_at_tilted_poses(robot):
    """Spheres, capsules, boxes and cylinders at random (tilted) poses near the arm."""
    rng = np.random.default_rng(21)
    obstacles = []
    for k in range(12):
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        pose = (*rng.uniform([-0.9, -0.9, 0.1], [0.9, 0.9, 1.1]), *quat)
        kind = ("sphere", "capsule", "box", "cylinder")[k % 4]
        if kind == "box":
            obstacles.append(Obstacle("box", pose, size=tuple(rng.uniform(0.05, 0.4, 3))))
        elif kind == "sphere":
            obstacles.append(Obstacle("sphere", pose, radius=float(rng.uniform(0.03, 0.15))))
        else:
            obstacles.append(Obstacle(kind, pose, radius=float(rng.uniform(0.02, 0.1)), length=float(rng.uniform(0.1, 0.6))))
    scene = Scene(tuple(obstacles))
    ref, fast = CollisionWorld(robot, scene, COAL), CollisionWorld(robot, scene, COMPILED)
    qs = np.concatenate([rng.uniform(robot.lower, robot.upper, (5000, 6)),
                         near_contact_states(ref.collisions_batch, rng, 5000, robot.lower, robot.upper),
                         near_contact_states(fast.collisions_batch, rng, 5000, robot.lower, robot.upper)])
    t = compare_states(ref, fast, qs, clearance_samples=0)
    assert t.misses == 0, t.miss_states
    assert 0.2 < t.coal_colliding / t.states < 0.95


def test_a_mesh_urdf_with_gripper_payload_and_other_arm(robot):
    """The chain, capsules and pairs are read from the robot: the gripper description with a
    payload on its tool centre point, beside another arm, against coal."""
    from pathlib import Path

    from pls_planner.robot import parse_attached

    urdf = Path(__file__).parent / "data" / "ur10e_gripper" / "ur10e_gripper.urdf"
    payload = {"name": "part", "link": "gripper_tcp", "type": "box", "size": [0.06, 0.04, 0.05],
               "pose": [0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 1.0]}
    mesh_robot = Robot(urdf, attached=[parse_attached("payload", payload)])
    scene = Scene((Obstacle("box", (0.2, 0.0, -0.03, 0, 0, 0, 1), size=(2.4, 1.6, 0.06)),
                   Obstacle("sphere", (0.3, -0.6, 0.5, 0, 0, 0, 1), radius=0.15)),
                  (OtherArm((1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0), (0.3, -1.2, 1.0, -1.4, -1.57, 0.0)),))
    ref, fast = CollisionWorld(mesh_robot, scene, COAL), CollisionWorld(mesh_robot, scene, COMPILED)
    rng = np.random.default_rng(8)
    for q in rng.uniform(mesh_robot.lower, mesh_robot.upper, (20, 6)):
        np.testing.assert_allclose(fast._fast.segment_points(q), mesh_robot.segment_points(q), atol=1e-12)
    qs = np.concatenate([rng.uniform(mesh_robot.lower, mesh_robot.upper, (4000, 6)),
                         near_contact_states(ref.collisions_batch, rng, 4000, mesh_robot.lower, mesh_robot.upper),
                         near_contact_states(fast.collisions_batch, rng, 4000, mesh_robot.lower, mesh_robot.upper)])
    t = compare_states(ref, fast, qs, clearance_samples=0)
    assert t.misses == 0, t.miss_states
    assert t.stricter <= 0.15 * (t.states - t.coal_colliding)
