"""A real cell's robot description: a URDF with mesh and primitive collision geometry and a
two-finger gripper after tool0 (test/data/ur10e_gripper, made by scripts/make_mesh_urdf.py),
loaded from a file or as text; attached objects; the fitted capsules cover the real shapes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pls_planner.capsule_check import configuration_cover, vertex_cover
from pls_planner.collision import CollisionWorld
from pls_planner.errors import ConfigError, ModelFileError
from pls_planner.replan.settings import DEFAULT_TABLE
from pls_planner.robot import Robot, parse_attached
from pls_planner.scene import Scene, parse_obstacle

DATA = Path(__file__).parent / "data" / "ur10e_gripper"
MESH_URDF = DATA / "ur10e_gripper.urdf"
PAYLOAD = {"name": "part", "link": "gripper_tcp", "type": "box", "size": [0.06, 0.04, 0.05],
           "pose": [0.0, 0.0, 0.02, 0.0, 0.0, 0.0, 1.0]}
OBSTACLES = [json.loads(DEFAULT_TABLE),
             {"type": "box", "size": [0.3, 0.3, 0.4], "pose": [0.6, 0.3, 0.2, 0, 0, 0, 1]},
             {"type": "sphere", "radius": 0.15, "pose": [0.3, -0.6, 0.5, 0, 0, 0, 1]},
             {"type": "cylinder", "radius": 0.05, "length": 1.0, "pose": [-0.5, 0.2, 0.5, 0, 0, 0, 1]}]


@pytest.fixture(scope="module")
def mesh_robot() -> Robot:
    return Robot(MESH_URDF, attached=[parse_attached("payload", PAYLOAD)])


def test_the_generated_mesh_urdf_is_current():
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_mesh_urdf", Path(__file__).parents[1] / "scripts" / "make_mesh_urdf.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    text, meshes = mod.build(f"package://{mod.PACKAGE}/meshes/")
    assert MESH_URDF.read_text() == text
    assert sorted(p.name for p in (DATA / "meshes").iterdir()) == sorted(meshes)


def test_mesh_urdf_with_gripper_loads(mesh_robot, robot):
    r = mesh_robot
    assert r.joint_names == robot.joint_names  # the finger joints are locked
    kinds = {s.link: s.kind for s in r.segments}
    assert kinds["upper_arm_link"] == "mesh" and kinds["gripper_base_link"] == "mesh"
    assert kinds["gripper_left_finger"] == "box" and kinds["gripper_tcp"] == "box"
    # the links after tool0 hang from wrist_3's joint and take part in the checks
    wrist3 = r.model.getJointId("wrist_3_joint")
    assert {s.joint_id for s in r.segments if s.link.startswith("gripper")} == {wrist3}
    assert [s.source for s in r.segments].count("attached") == 1
    rng = np.random.default_rng(0)
    for q in rng.uniform(-3, 3, (20, 6)):
        np.testing.assert_allclose(r.fk(q, "tool0"), robot.fk(q, "tool0"), atol=1e-12)
        tcp = r.fk(q, "gripper_tcp")
        np.testing.assert_allclose(tcp[:3, 3], (robot.fk(q, "tool0") @ [0, 0, 0.15, 1])[:3], atol=1e-9)


def test_mesh_capsules_are_tight_and_inside_the_shipped_ones(mesh_robot, robot):
    shipped = {s.name: s for s in robot.segments}
    for s in mesh_robot.arm_segments:
        if s.link.startswith("gripper"):
            continue
        ref = shipped[s.name]  # each mesh was built inside the shipped cylinder of that name
        assert 0.9 * ref.radius < s.radius <= ref.radius + 1e-9, s.name
        assert abs(s.length - ref.length) < 0.02, s.name


def test_every_vertex_lies_inside_its_capsule(mesh_robot):
    assert vertex_cover(mesh_robot) < 0


def test_loads_as_text_with_package_dirs_and_relative_paths(robot):
    text = MESH_URDF.read_text()
    r = Robot(urdf_xml=text, package_dirs=[str(DATA.parent)])
    assert len(r.arm_segments) == 13 and r.urdf_path is None
    assert r.urdf_sha256 == Robot(MESH_URDF).urdf_sha256
    rel = Robot(DATA / "ur10e_gripper_relative.urdf")
    assert [s.radius for s in rel.segments] == [s.radius for s in r.segments]
    with pytest.raises(ModelFileError):
        Robot(urdf_xml=text.replace("package://ur10e_gripper/", "package://no_such_package/"))


def test_attached_objects_check_and_move_with_the_tool(robot):
    box = parse_attached("a", {"name": "tool", "link": "tool0", "type": "cylinder", "radius": 0.04, "length": 0.3,
                               "pose": [0, 0, 0.15, 0, 0, 0, 1]})
    r = Robot(attached=[box])
    assert len(r.segments) == len(robot.segments) + 1 and r.arm_segments == robot.segments
    seg = r.segments[-1]
    np.testing.assert_allclose(seg.p1 - seg.p0, [0, 0, 0.3], atol=1e-12)
    # a wall 0.2 m beyond the flange: free without the tool, hit with it
    q = np.array([0.0, -1.57, 1.57, -1.57, -1.57, 0.0])
    tip = robot.fk(q, "tool0")
    wall = {"type": "box", "size": [0.5, 0.5, 0.02], "pose": [*(tip @ [0, 0, 0.2, 1])[:3], 0, 0, 0, 1]}
    ax = tip[:3, 2]
    assert abs(abs(ax[2]) - 1) < 1e-3  # the tool points straight down or up here: the wall is flat
    scene = Scene((parse_obstacle("t", "w", wall),))
    assert CollisionWorld(robot, scene).is_valid(q)
    assert not CollisionWorld(r, scene).is_valid(q)
    r.set_attached([])
    assert CollisionWorld(r, scene).is_valid(q)
    with pytest.raises(ConfigError, match="unknown link"):
        r.set_attached([parse_attached("a", {**PAYLOAD, "link": "no_link"})])
    with pytest.raises(ConfigError):
        parse_attached("a", {**PAYLOAD, "type": "plane"})


def test_no_state_is_free_under_the_capsules_and_colliding_under_the_meshes(mesh_robot):
    """>= 100k states: 40k uniform and 60k near contact (bisected to within 2^-10 of a contact
    on the capsules' free side), self and scene pairs; ``pls capsules --states N`` runs more."""
    scene = Scene(tuple(parse_obstacle("t", f"o{i}", o) for i, o in enumerate(OBSTACLES)))
    res = configuration_cover(mesh_robot, scene, random_states=40_000, near_contact_states=60_000, seed=1)
    assert res.states >= 100_000 and res.near_contact_states == 60_000
    assert res.capsule_free > 20_000  # the check is not vacuous
    assert res.exact_collisions == 0, res.first_violation


def test_the_cover_check_can_fail(mesh_robot):
    """A capsule shrunk below its mesh: the same check finds states that the capsules call free
    and the meshes do not."""
    import dataclasses

    r = mesh_robot.copy()
    k = next(i for i, s in enumerate(r.segments) if s.link == "forearm_link" and s.length > 0.3)
    small = dataclasses.replace(r.segments[k], radius=0.6 * r.segments[k].radius)
    r.arm_segments = r.arm_segments[:k] + (small,) + r.arm_segments[k + 1:]
    r.segments = r.arm_segments + r.segments[len(r.arm_segments):]
    scene = Scene(tuple(parse_obstacle("t", f"o{i}", o) for i, o in enumerate(OBSTACLES)))
    assert vertex_cover(r) > 0.01
    res = configuration_cover(r, scene, random_states=4000, near_contact_states=4000, seed=2)
    assert res.exact_collisions > 0


def test_a_tool_attached_mid_segment_is_checked_at_once():
    """Without ROS, on a fake clock: a segment runs past a small box; a rod attached sideways to
    tool0 now would hit the box halfway along it. The next cycle re-checks the running segment against the
    static scene with the rod and holds."""
    import pls_msgs_py as pm
    from pls_planner.config import load_config
    from pls_planner.replan.cycle import PlannerCore
    from pls_planner.replan.inputs import Arm
    from pls_planner.replan.settings import NodeSettings
    from pls_planner.robot import UR_JOINTS
    from pls_planner.scene import Obstacle
    from pls_planner.sim import scenario as sc

    cfg = load_config()
    f = pm.as_factory(None)
    clock = [100.0]
    robot = Robot()
    s45 = float(np.sqrt(0.5))
    rod = parse_attached("t", {"name": "rod", "link": "tool0", "type": "cylinder", "radius": 0.02, "length": 0.4,
                               "pose": [0.2, 0, 0.05, 0, s45, 0, s45]})  # sideways, along tool0's x
    # a box 0.3 m sideways of tool0 where the straight segment is halfway
    q_mid = 0.5 * (np.asarray(sc.G_START) + np.asarray(sc.G_GOAL))
    centre = (robot.fk(q_mid, "tool0") @ [0.3, 0, 0.05, 1])[:3]
    box = Obstacle("box", (*centre, 0, 0, 0, 1), size=(0.08, 0.08, 0.08))
    with_rod = CollisionWorld(Robot(attached=[rod]), Scene((sc.TABLE, box)), cfg.collision)
    assert not with_rod.is_valid(q_mid) and with_rod.is_valid(np.asarray(sc.G_START))

    def feed(q, n=5):
        for _ in range(n):
            clock[0] += 0.01
            pm.deliver_joint_state(core, Arm.OWN, pm.joint_state(f, UR_JOINTS, q, stamp_s=clock[0]))
            pm.deliver_joint_state(core, Arm.OTHER, pm.joint_state(f, sc.OTHER_JOINTS, sc.P_RIGHT, stamp_s=clock[0]))

    core = PlannerCore(robot, cfg, NodeSettings(fallback_rrtconnect=True, seed=1), (sc.TABLE, box),
                       clock=lambda: clock[0])
    sent = []
    feed(sc.G_START)
    core.set_goal_q(sc.G_GOAL)
    core.cycle(sent.append)
    assert [c.kind for c in sent] == ["trajectory"], core.stats
    positions = np.asarray(sent[0].trajectory.positions)
    assert with_rod.collisions_batch(positions).any()  # the rod would hit the box on this segment
    feed(positions[0], n=2)
    out = core.cycle(sent.append)  # without the rod: the segment goes on
    assert [c.kind for c in sent] == ["trajectory"], out.message
    core.set_attached_objects([rod])
    feed(positions[0], n=2)
    out = core.cycle(sent.append)
    assert [c.kind for c in sent][:2] == ["trajectory", "hold"], out.message
    assert "hold and replan" in out.message or "collision" in out.message, out.message


def test_a_prefixed_description_is_taken_as_it_is(robot):
    from pls_planner.robot import prefixed_urdf

    text = prefixed_urdf(MESH_URDF.read_text(), "ur_")  # as robot_state_publisher publishes it with tf_prefix ur_
    r = Robot(urdf_xml=text, tf_prefix="ur_", package_dirs=[str(DATA.parent)])
    assert r.joint_names == tuple("ur_" + j for j in robot.joint_names) and r.base_frame == "ur_base_link"
    assert r.frame_id("gripper_tcp") == r.frame_id("ur_gripper_tcp")
    plain = Robot(MESH_URDF, tf_prefix="ur_")  # an unprefixed file gets the prefix
    assert plain.joint_names == r.joint_names


def test_attached_markers_apply_add_delete_and_refuse_bad_ones():
    from types import SimpleNamespace as NS

    from pls_msgs_py.attached import AttachedMarkers

    def marker(mid, mtype=1, action=0, scale=(0.1, 0.1, 0.1), frame="tool0", z=0.0, w=1.0):
        return NS(ns="t", id=mid, type=mtype, action=action, header=NS(frame_id=frame),
                  pose=NS(position=NS(x=0.0, y=0.0, z=z), orientation=NS(x=0.0, y=0.0, z=0.0, w=w)),
                  scale=NS(x=scale[0], y=scale[1], z=scale[2]))

    m = AttachedMarkers()
    refused = m.apply(NS(markers=[marker(1), marker(2, mtype=2, scale=(0.2, 0.2, 0.2)),
                                  marker(3, mtype=3, scale=(0.04, 0.04, 0.3)), marker(4, mtype=9),
                                  marker(5, z=float("nan")), marker(6, scale=(0.1, 0.0, 0.1)), marker(7, frame=""),
                                  marker(8, w=0.0)]))
    assert sorted(m.objects) == [("t", 1), ("t", 2), ("t", 3)]
    assert m.objects[("t", 2)].shape.radius == pytest.approx(0.1)
    assert m.objects[("t", 3)].shape.length == pytest.approx(0.3)
    assert len(refused) == 5 and "not CUBE" in refused[0] and "finite" in refused[1] and "positive" in refused[2]
    m.apply(NS(markers=[marker(1, action=2)]))
    assert sorted(m.objects) == [("t", 2), ("t", 3)]
    m.apply(NS(markers=[marker(0, action=3)]))
    assert not m.objects
    # each is a valid attached object of the robot
    m.apply(NS(markers=[marker(1), marker(3, mtype=3, scale=(0.04, 0.04, 0.3))]))
    r = Robot(attached=list(m.objects.values()))
    assert [s.source for s in r.segments].count("attached") == 2
