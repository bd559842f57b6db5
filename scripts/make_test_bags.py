#!/usr/bin/env python3
"""Write the small committed test bags of the two-arm scenario into test/bags/.

``two_arm``: 12 s, MCAP, rosbag2 version 9 (Jazzy's ``ros2 bag info`` reads it):

- ``/joint_states``: our UR10e at rest at its start (``scenario.G_START``), 10 Hz;
- ``/other_arm/joint_states``: the other arm (joints ``other_*``) on its fixed right-to-left
  trajectory (``scenario.OtherArmScript``: at rest 1 s, an 8 s move, then at rest), 50 Hz;
- ``/pls_planner/goal_joints``: the goal (``scenario.G_GOAL``) at 3.0 s, while the other arm
  heads for the middle of the table.

Messages are built with the same ``pls_msgs_py`` builders the node uses, here through the
rosbags typestore, and stamped with their bag time. Deterministic: rerunning rewrites the same
content. Run: ``PYTHONPATH=. .venv/bin/python scripts/make_test_bags.py [--out test/bags]``.
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pls_msgs_py import as_factory, joint_state  # noqa: E402
from pls_planner.robot import UR_JOINTS  # noqa: E402
from pls_planner.sim import scenario as sc  # noqa: E402
from pls_planner.ros.bags import open_writer, typestore  # noqa: E402

T0_NS = 1_700_000_000 * 1_000_000_000  # bag clock origin (any fixed time)
RATE_HZ = 50
OWN_EVERY = 5  # our arm at rest: 10 Hz is enough
DURATION_S = 12.0
GOAL_AT_S = 3.0
SCRIPT = sc.OtherArmScript(t0_s=1.0, duration_s=8.0)


def write_two_arm(path: Path) -> dict[str, int]:
    ts = typestore()
    f = as_factory(ts)
    if path.exists():
        shutil.rmtree(path)
    w = open_writer(path)
    topics = {"/joint_states": "sensor_msgs/msg/JointState", sc.OTHER_TOPIC: "sensor_msgs/msg/JointState",
              "/pls_planner/goal_joints": "sensor_msgs/msg/JointState"}
    conns = {t: w.add_connection(t, m, typestore=ts) for t, m in topics.items()}
    counts = dict.fromkeys(topics, 0)
    n = int(DURATION_S * RATE_HZ)
    goal_written = False
    for k in range(n + 1):
        t = k / RATE_HZ
        t_ns = T0_NS + round(t * 1e9)
        stamp = t_ns * 1e-9
        own = joint_state(f, UR_JOINTS, sc.G_START, [0.0] * 6, stamp_s=stamp)
        qo, vo = SCRIPT.at(t)
        other = joint_state(f, sc.OTHER_JOINTS, qo, vo, stamp_s=stamp)
        for topic, msg in (("/joint_states", own), (sc.OTHER_TOPIC, other)):
            if topic == "/joint_states" and k % OWN_EVERY:
                continue
            w.write(conns[topic], t_ns, bytes(ts.serialize_cdr(msg, msg.__msgtype__)))
            counts[topic] += 1
        if not goal_written and t >= GOAL_AT_S:
            goal = joint_state(f, UR_JOINTS, sc.G_GOAL, stamp_s=stamp)
            w.write(conns["/pls_planner/goal_joints"], t_ns + 1000, bytes(ts.serialize_cdr(goal, goal.__msgtype__)))
            counts["/pls_planner/goal_joints"] += 1
            goal_written = True
    w.close()
    return counts


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "test" / "bags"))
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    counts = write_two_arm(out / "two_arm")
    sys.stdout.write(f"wrote {out / 'two_arm'}: {counts}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
