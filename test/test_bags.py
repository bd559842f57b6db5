"""Bags: recording live topics into MCAP rosbag2 bags, the committed test bags, and replaying
the two-arm bag into the real node (with the simulated driver) while recording what it
publishes; every published segment is then checked densely in time against the recorded
motion of the other arm."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

import pls_msgs_py as pm
from pls_planner.config import load_config
from pls_planner.robot import UR_JOINTS
from pls_planner.sim import scenario as sc

ROOT = Path(__file__).resolve().parent.parent
TWO_ARM = ROOT / "test" / "bags" / "two_arm"
TRAJ_TOPIC = "/scaled_joint_trajectory_controller/joint_trajectory"


@pytest.fixture(scope="module")
def ros():
    from pls_planner.lab.bench.ros.testing import RosHarness

    with RosHarness(threads=4) as h:
        yield h


def _stamp(msg) -> float:
    return pm.stamp_to_s(msg.header.stamp)


def test_committed_two_arm_bag():
    from pls_planner.ros.bags import read_bag

    meta = yaml.safe_load((TWO_ARM / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    data = read_bag(TWO_ARM)
    assert set(data) == {"/joint_states", sc.OTHER_TOPIC, "/pls_planner/goal_joints"}
    own = np.array([pm.joint_state_to_q(m, UR_JOINTS) for _t, m in data["/joint_states"]])
    assert np.allclose(own, sc.G_START)
    other = data[sc.OTHER_TOPIC]
    ns = np.array([tn for tn, _m in other])
    t = (ns - ns[0]) * 1e-9
    q = np.array([pm.joint_state_to_q(m, UR_JOINTS, "other_") for _t, m in other])
    assert t[-1] - t[0] == pytest.approx(12.0) and np.allclose(np.diff(t), 0.02)
    assert np.allclose([_stamp(m) - ns[0] * 1e-9 for _t, m in other], t, atol=1e-6)  # stamped with their bag time
    assert q[0, 0] == pytest.approx(1.2) and q[-1, 0] == pytest.approx(-1.2)  # right to left
    assert np.all(np.diff(q[:, 0]) <= 1e-12)
    (tg, goal), = data["/pls_planner/goal_joints"]
    assert np.allclose(pm.joint_goal_to_q(goal, UR_JOINTS), sc.G_GOAL) and (tg - ns[0]) * 1e-9 == pytest.approx(3.0, abs=1e-3)


def test_recorder_writes_live_topics_that_read_back(ros, tmp_path):
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory

    from pls_planner.ros.bags import BagRecorder, read_bag

    node = ros.node("bag_source")
    rec_node = ros.node("bag_recorder")
    f = pm.as_factory(None)
    pub_js = node.create_publisher(JointState, "/rec_test/joint_states", 10)
    pub_tr = node.create_publisher(JointTrajectory, "/rec_test/trajectory", 10)
    time.sleep(0.2)
    explicit = BagRecorder(rec_node, tmp_path / "explicit", {"/rec_test/joint_states": "sensor_msgs/msg/JointState"})
    discovered = BagRecorder(rec_node, tmp_path / "all")  # every topic on the graph
    assert ros.wait_for(lambda: "/rec_test/trajectory" in discovered.counts and
                        pub_js.get_subscription_count() >= 2, 5.0)
    time.sleep(0.3)
    sent = []
    for k in range(20):
        q = np.full(6, 0.01 * k)
        pub_js.publish(pm.joint_state(f, UR_JOINTS, q, stamp_s=100.0 + k))
        sent.append(q)
        time.sleep(0.01)
    pub_tr.publish(pm.hold_joint_trajectory(f, np.ones(6), UR_JOINTS, 0.1))
    assert ros.wait_for(lambda: explicit.counts["/rec_test/joint_states"] == 20
                        and discovered.counts.get("/rec_test/trajectory") == 1, 5.0), (explicit.counts, discovered.counts)
    explicit.close()
    discovered.close()
    a = read_bag(tmp_path / "explicit")
    assert list(a) == ["/rec_test/joint_states"]
    got = [pm.joint_state_to_q(m, UR_JOINTS) for _t, m in a["/rec_test/joint_states"]]
    assert np.allclose(got, sent)
    assert [_stamp(m) for _t, m in a["/rec_test/joint_states"]] == [100.0 + k for k in range(20)]
    times = [t for t, _m in a["/rec_test/joint_states"]]
    assert times == sorted(times) and (times[-1] - times[0]) * 1e-9 > 0.15  # receipt times
    b = read_bag(tmp_path / "all")
    assert len(b["/rec_test/joint_states"]) == 20 and len(b["/rec_test/trajectory"]) == 1
    assert np.allclose(np.asarray(b["/rec_test/trajectory"][0][1].points[0].positions, dtype=float), 1.0)
    meta = yaml.safe_load((tmp_path / "all" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    ros.remove(node)
    ros.remove(rec_node)


def test_replay_two_arm_bag_into_the_node(ros, robot, tmp_path):
    """The bag's other-arm states and goal, with their original timing, into the node; our arm
    is the simulated driver (started at the bag's own-arm state). Recorded: what the node
    commands, what both arms did."""
    from action_msgs.msg import GoalStatusArray
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.parameter import Parameter

    from pls_planner.ros.bags import read_bag, replay_into_node
    from pls_planner.replan.goal_status import SUCCEEDED
    from pls_planner.sim.closed_loop import check_segments_against, collisions_over_time
    from pls_planner.ros.node import PlsPlannerNode
    from pls_planner.ros.sim import SimDriver
    from pls_planner.lab.bench.ros.testing import Collector

    cfg = load_config()
    first_own = pm.joint_state_to_q(read_bag(TWO_ARM, ["/joint_states"])["/joint_states"][0][1], UR_JOINTS)
    n_err = len(ros.errors)
    planner = ros.add(PlsPlannerNode(parameter_overrides=[Parameter("node.fallback_rrtconnect", value=True)],
                                     context=ros.context))
    sim = ros.add(SimDriver(parameter_overrides=[Parameter("initial_positions", value=[float(v) for v in first_own])],
                            context=ros.context))
    io = ros.node("bag_io")
    diag = Collector(io, DiagnosticArray, "/diagnostics")
    recorded = {"/joint_states": "sensor_msgs/msg/JointState", sc.OTHER_TOPIC: "sensor_msgs/msg/JointState",
                TRAJ_TOPIC: "trajectory_msgs/msg/JointTrajectory", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray"}

    goal_status = Collector(io, GoalStatusArray, "/pls_planner/goal_status")

    def reached_goal():
        last = goal_status.last()
        return last is not None and any(st == SUCCEEDED for _u, st in pm.goal_statuses(last))

    player, recorder = replay_into_node(io, TWO_ARM, tmp_path / "replay", [sc.OTHER_TOPIC, "/pls_planner/goal_joints"],
                                        recorded, tail_s=20.0, until=reached_goal)  # 12 s, original timing
    assert player.counts == {sc.OTHER_TOPIC: 601, "/pls_planner/goal_joints": 1}
    assert recorder.counts[sc.OTHER_TOPIC] == 601  # nothing lost
    reached = reached_goal()
    assert reached, [d.status[0].message for d in diag.messages()][-8:]
    assert planner.cycle_errors == 0 and not ros.errors[n_err:], ros.errors[n_err:][:1]

    data = read_bag(tmp_path / "replay")
    # replay kept the timing: every other-arm state arrived once, none early (its restamped
    # header stamp is when the player was due to send it: bag time + offset, 20 ms apart), so
    # the bag's 12 s took at least 12 s. How late each arrived depends on the machine's load and
    # is not asserted (a late first one shortens the receipt span); nor is the receipt order (the
    # recorder's callbacks are reentrant).
    other = sorted(data[sc.OTHER_TOPIC], key=lambda r: _stamp(r[1]))
    t_other = np.array([t for t, _m in other]) * 1e-9  # receipt times
    stamps = np.array([_stamp(m) for _t, m in other])
    assert len(other) == 601, (len(other), _stamp(other[0][1]) - player.offset_ns * 1e-9)
    assert np.allclose(np.diff(stamps), 0.02, atol=1e-6), np.diff(stamps)[np.abs(np.diff(stamps) - 0.02) > 1e-6]
    early = stamps - t_other
    assert np.all(early <= 0.002), (early.max(), int(np.argmax(early)))
    assert t_other.max() - stamps.min() >= 12.0 - 0.002  # the last arrived at least 12 s after the first was due
    q_other = np.array([pm.joint_state_to_q(m, UR_JOINTS, "other_") for _t, m in other])
    s_other = np.array([_stamp(m) for _t, m in other])  # header stamps: when each state was true
    segs = []
    for t, m in data[TRAJ_TOPIC]:
        times, pos, vel = pm.trajectory_points(m, robot.joint_names)
        assert np.all(np.isfinite(pos)) and np.all(np.isfinite(vel))
        assert np.all(pos >= robot.lower) and np.all(pos <= robot.upper)  # limits
        assert np.all(np.abs(vel) <= robot.velocity_limits * (1 + 1e-6))
        assert np.allclose(vel[-1], 0.0)
        segs.append((t * 1e-9, times, pos))
    assert sum(len(p) > 1 for _t, _ti, p in segs) >= 1
    # every segment, until the next replaces it, against what the other arm really did (10 ms steps)
    checks = check_segments_against(robot, cfg, (sc.TABLE,), segs, s_other, q_other, dt_s=0.01, padding_m=0.0)
    assert all(c["collision_free"] for c in checks), checks
    # the simulated arm reached the goal without touching the other arm
    own = data["/joint_states"]
    t_own = np.array([_stamp(m) for _t, m in own])  # stamped by the simulated driver
    q_own = np.array([pm.joint_state_to_q(m, UR_JOINTS) for _t, m in own])
    assert np.allclose(q_own[-1], sc.G_GOAL, atol=cfg and 0.011)
    q_other_at_own = np.stack([np.interp(t_own, s_other, q_other[:, j]) for j in range(6)], axis=1)
    during = (t_own >= s_other[0]) & (t_own <= s_other[-1])
    res = collisions_over_time(robot, (sc.TABLE,), t_own[during][::4], q_own[during][::4], q_other_at_own[during][::4],
                               clearance_every=5)
    if res["collisions"]:
        import shutil

        shutil.copytree(tmp_path / "replay", "/tmp/replay_fail", dirs_exist_ok=True)
    assert res["collisions"] == 0, (res, t_other[0])
    assert res["min_clearance_other_m"] > 0.0
    assert not math.isnan(float(pm.diagnostic_values(data["/diagnostics"][-1][1].status[0])["cycle_ms"]))
    for n in (planner, sim, io):
        ros.remove(n)


def test_record_waits_for_a_named_topic_that_appears_later(ros, tmp_path):
    """``pls bag record --out DIR TOPIC`` started before anything publishes TOPIC: it waits for
    the topic (as ``ros2 bag record`` does) and records it from when it appears."""
    import os
    import signal
    import subprocess
    import sys

    from sensor_msgs.msg import JointState

    from pls_planner.ros.bags import read_bag

    out = tmp_path / "late"
    code = ("import sys; from pls_planner.cli import main; "
            f"sys.exit(main(['bag', 'record', '--out', {str(out)!r}, '/late/joint_states']))")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=dict(os.environ), stderr=subprocess.PIPE,
                            text=True)
    node = ros.node("late_source")
    try:
        assert ros.wait_for(lambda: "pls_bags" in node.get_node_names() or proc.poll() is not None, 60.0)
        assert proc.poll() is None, proc.stderr.read()[-2000:]
        time.sleep(1.5)  # longer than the recorder used to wait for discovery before refusing
        pub = node.create_publisher(JointState, "/late/joint_states", 10)  # only now does the topic exist
        assert ros.wait_for(lambda: pub.get_subscription_count() > 0 or proc.poll() is not None, 15.0)
        assert proc.poll() is None, proc.stderr.read()[-2000:]
        f = pm.as_factory(None)
        for k in range(20):
            pub.publish(pm.joint_state(f, UR_JOINTS, np.full(6, 0.01 * k), stamp_s=50.0 + k))
            time.sleep(0.01)
        time.sleep(0.5)
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            _out, err = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            _out, err = proc.communicate()
        ros.remove(node)
    assert proc.returncode == 0, err[-2000:]
    data = read_bag(out)
    got = [pm.joint_state_to_q(m, UR_JOINTS) for _t, m in data["/late/joint_states"]]
    assert np.allclose(got, [np.full(6, 0.01 * k) for k in range(20)]), err[-1000:]


def test_replaying_the_two_arm_bag_twice_with_sim_time(ros):
    """The committed bag played twice in a row with /clock from its time (``pls bag replay
    --clock --loop 2``) into the node with use_sim_time: on the second pass the bag's clock goes
    back 12 s. The node sees that jump once, plans and ends without a crash or a cycle error."""
    from rclpy.parameter import Parameter

    from pls_planner.ros.bags import BagPlayer
    from pls_planner.ros.node import PlsPlannerNode

    n_err = len(ros.errors)
    # the replayed arm follows the bag, not the node: without not_following_abort_s 0 its goal
    # would be aborted after 2 s of not following
    planner = ros.add(PlsPlannerNode(parameter_overrides=[Parameter("use_sim_time", value=True),
                                                          Parameter("node.fallback_rrtconnect", value=True),
                                                          Parameter("node.not_following_abort_s", value=0.0)],
                                     context=ros.context))
    io = ros.node("bag_clock")
    player = BagPlayer(io, TWO_ARM, clock_hz=100.0, loops=2)
    try:
        assert player.wait_for_subscribers(10.0)
        player.play()
        assert player.loops_played == 2 and player.counts[sc.OTHER_TOPIC] == 2 * 601
        assert planner.core.stats["cycles"] >= 150  # ~24 s of bag time at 10 Hz
        # the restart: one jump back (on a loaded machine /clock may also arrive late enough to
        # be a forward jump; that is handled the same way, and not counted here)
        back = [j for j in planner.core.timeline.jumps if j.delta_s < 0]
        assert len(back) == 1 and back[0].delta_s == pytest.approx(-12.0, abs=0.5), planner.core.timeline.jumps
        assert planner.core.stats["time_jumps"] == len(planner.core.timeline.jumps)
        assert planner.core.stats["segments"] >= 2 and planner.core.goal is not None
        assert planner.cycle_errors == 0 and not ros.errors[n_err:], ros.errors[n_err:][:1]
    finally:
        player.stop()
        for n in (planner, io):
            ros.remove(n)


def test_bag_replay_cli_publishes_the_bags_clock(ros):
    """``pls bag replay BAG --clock HZ --loop 2``: /clock carries the bag's time (not the
    present), goes back once when the second pass starts, and the command exits 0."""
    import os
    import subprocess
    import sys

    from rosgraph_msgs.msg import Clock

    from pls_planner.ros.bags import raw_messages
    from pls_planner.lab.bench.ros.testing import Collector

    msgs = raw_messages(TWO_ARM, [sc.OTHER_TOPIC])
    bag0, bag1 = msgs[0][0] * 1e-9, msgs[-1][0] * 1e-9
    probe = ros.node("clock_listener")
    clocks = Collector(probe, Clock, "/clock", reliable=False, depth=5000)
    code = ("import sys; from pls_planner.cli import main; "
            f"sys.exit(main(['bag', 'replay', {str(TWO_ARM)!r}, '--topics', {sc.OTHER_TOPIC!r}, '--clock', '50', "
            "'--rate', '4', '--loop', '2']))")
    try:
        out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=dict(os.environ), capture_output=True,
                             text=True, timeout=120)
        assert out.returncode == 0, out.stderr[-2000:]
        time.sleep(0.3)
        t = np.array([pm.stamp_to_s(m.clock) for m in clocks.messages()])
    finally:
        ros.remove(probe)
    assert len(t) > 20, out.stderr[-1000:]
    assert np.all(t >= bag0 - 1e-6) and np.all(t <= bag1 + 1e-6), (t.min() - bag0, t.max() - bag1)  # the bag's time
    assert int(np.sum(np.diff(t) < 0)) == 1  # back once: the second pass
