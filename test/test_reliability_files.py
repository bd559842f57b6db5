"""Problem files and bags that are damaged: every bad record is named (file, line or record,
problem id), the readable ones are read, and the player publishes them in order."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

import pls_msgs_py as pm
from pls_planner.robot import UR_JOINTS
from pls_planner.sim import scenario as sc
from reliability_support import ROOT, ros


def test_problem_file_with_damaged_records(tmp_path):
    from pls_planner.scene import load_problems

    good = (ROOT / "data" / "problems" / "example.jsonl").read_text().splitlines()[0]
    path = tmp_path / "damaged.jsonl"
    rec = json.loads(good)
    lines = [good.encode(), good.encode()[: len(good) // 2], b"[" * 5000, b"\xff\xfe\x00garbage",
             json.dumps(dict(rec, id="p_inf", start=[1e400] + rec["start"][1:])).encode(), b"[1, 2]",
             json.dumps(dict(rec, id="p_last")).encode()]
    path.write_bytes(b"\n".join(lines) + b"\n")
    problems, errors = load_problems(path)
    assert [p.id for p in problems] == [rec["id"], "p_last"]
    assert [e.line for e in errors] == [2, 3, 4, 5, 6]
    assert all(str(path) in str(e) and f":{e.line}:" in str(e) for e in errors)
    assert "not valid JSON" in errors[0].reason and "RecursionError" in errors[1].reason
    assert "p_inf" in str(errors[3]) and "finite" in str(errors[3])


def _damaged_bags(tmp_path):
    src = ROOT / "test" / "bags" / "two_arm"
    mcap = next(src.glob("*.mcap"))
    data = mcap.read_bytes()
    out = {}
    for name in ("truncated", "corrupt", "no_metadata"):
        d = tmp_path / name
        d.mkdir()
        if name != "no_metadata":
            shutil.copy(src / "metadata.yaml", d)
        b = bytearray(data)
        if name == "truncated":
            b = b[: len(b) // 2]
        if name == "corrupt":
            b[len(b) // 3: len(b) // 3 + 200] = b"\xab" * 200
        (d / mcap.name).write_bytes(bytes(b))
        out[name] = d
    return out


def test_damaged_bags_name_the_file_and_record(tmp_path):
    from pls_planner.ros.bags import BagFileError, raw_messages, read_bag, read_bag_checked

    full = read_bag(ROOT / "test" / "bags" / "two_arm")
    n_full = {k: len(v) for k, v in full.items()}
    bags = _damaged_bags(tmp_path)
    data, errors = read_bag_checked(bags["truncated"])
    assert errors and all(str(bags["truncated"]) in str(e) for e in errors)
    assert any("truncated" in e.reason for e in errors) and "byte" in errors[0].record
    assert 100 < len(data[sc.OTHER_TOPIC]) < n_full[sc.OTHER_TOPIC]  # what came before the cut is read
    times = [t for t, _m in data[sc.OTHER_TOPIC]]
    assert times == sorted(times)
    data, errors = read_bag_checked(bags["corrupt"])
    assert len(errors) >= 1 and errors[0].topic and "message" in errors[0].record
    assert sum(len(v) for v in data.values()) == sum(n_full.values()) - len(errors)  # every other record read
    data, errors = read_bag_checked(bags["no_metadata"])
    assert not errors and {k: len(v) for k, v in data.items()} == n_full
    for name in ("truncated", "corrupt"):
        with pytest.raises(BagFileError, match=str(bags[name])):
            read_bag(bags[name])
    errs = []
    assert raw_messages(tmp_path / "nope", errors=errs) == [] and "cannot open" in errs[0].reason


def test_player_leaves_out_the_damaged_records_and_plays_the_rest(ros, tmp_path):
    """A truncated and a corrupt bag replayed: each bad record named (file and record), the
    readable ones published, in order, with their timing (4x faster here)."""
    from sensor_msgs.msg import JointState

    from pls_planner.ros.bags import BagPlayer, read_bag_checked
    from pls_planner.lab.bench.ros.testing import Collector

    bags = _damaged_bags(tmp_path)
    node = ros.node("damaged_player")
    sink = ros.node("damaged_sink")
    got = Collector(sink, JointState, "/replayed/other", depth=1000)
    try:
        for name in ("truncated", "corrupt"):
            readable, errors = read_bag_checked(bags[name], [sc.OTHER_TOPIC])
            player = BagPlayer(node, bags[name], [sc.OTHER_TOPIC], remap={sc.OTHER_TOPIC: "/replayed/other"}, rate=4.0)
            assert player.errors and all(str(bags[name]) in str(e) for e in player.errors)
            assert len(player.messages) == len(readable[sc.OTHER_TOPIC])
            assert player.wait_for_subscribers(5.0)
            n0 = len(got)
            player.play()
            assert ros.wait_for(lambda: len(got) - n0 == len(player.messages), 5.0), (len(got) - n0, len(player.messages))
            pans = [pm.joint_state_to_q(m, UR_JOINTS, "other_")[0] for m in got.messages()[n0:]]
            assert np.all(np.diff(pans) <= 1e-12)  # the bag's order (the sweep only goes one way)
    finally:
        ros.remove(node)
        ros.remove(sink)
