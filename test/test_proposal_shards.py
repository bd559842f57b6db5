"""The proposal-label generator's storage: a crash loses no complete shard, a rerun continues
with the missing ones, the detour kinds may change between runs (each shard records its own),
and a parameter added later reads as its default in an older manifest. The requests themselves are stubbed (one costs seconds of planning); everything else is
the real generator."""

import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from pls_planner.config import PlsConfig, share_dir
from pls_planner.errors import ConfigError
from pls_planner.lab.data import proposal_dataset as pd
from pls_planner.lab.data.scene_families import ALL_DETOUR_KINDS, DETOUR_KINDS


def _request(index, pc, cfg, robot, model, line_model):
    rid = f"p{pc.seed}-r{index:07d}"
    q = [0.1 * index] * 6
    row = {"request_id": rid, "index": index, "scene_seed": index, "family": "detour/window", "split": "train",
           "scene_json": "{}", "start": q, "goal": q, "waypoints": [q], "ref_path_length_rad": 1.0,
           "ref_time_s": 0.2, "attempts": 1, "references": [[q, q]]}
    lab = {"request_id": rid, "split": "train", "kind": "start", "from_index": -1, "to_index": 0, "from_q": q,
           "to_q": q, "times_s": [0.01], "checks": [10], "success": [True], "source": "line", "line_free": False,
           "weight": 1.0}
    return row, [lab]


@pytest.fixture
def stubbed(monkeypatch):
    monkeypatch.setattr(pd, "make_request", _request)


def test_crash_keeps_complete_shards_and_rerun_continues(stubbed, tmp_path, monkeypatch):
    out = tmp_path / "prop"
    cfg = PlsConfig()
    model = share_dir() / pd.LABELLED_CVAE
    pc = pd.ProposalDatasetConfig(shard_size=2, kinds=DETOUR_KINDS)
    real_write = pq.write_table
    calls = {"n": 0}

    def crash_on_third_file(table, where, **kw):
        calls["n"] += 1
        real_write(table, where, **kw)
        if calls["n"] == 3:  # shard 1's request file is on disk under its temporary name
            raise KeyboardInterrupt

    monkeypatch.setattr(pq, "write_table", crash_on_third_file)
    with pytest.raises(KeyboardInterrupt):
        pd.generate(out, 6, pc, cfg, model)
    manifest = json.loads((out / "manifest.json").read_text())
    assert list(manifest["shards"]) == ["0"]
    assert list(out.glob("*.tmp"))  # the interrupted shard left only a temporary file
    monkeypatch.setattr(pq, "write_table", real_write)
    # a manifest written before a parameter existed reads it as its default
    del manifest["config"]["min_rrt_checks"]
    (out / "manifest.json").write_text(json.dumps(manifest))
    # a rerun with other kinds continues; each shard records its own
    pd.generate(out, 6, pd.ProposalDatasetConfig(shard_size=2), cfg, model)
    manifest = json.loads((out / "manifest.json").read_text())
    assert sorted(manifest["shards"]) == ["0", "1", "2"]
    assert manifest["shards"]["0"]["kinds"] == list(DETOUR_KINDS)
    assert manifest["shards"]["2"]["kinds"] == list(ALL_DETOUR_KINDS)
    assert manifest["shards"]["2"]["collision_backend"] == cfg.collision.backend
    assert not list(out.glob("*.tmp"))
    req, lab = pd.read_proposals(out)
    assert sorted(req.column("index").to_pylist()) == list(range(6))
    assert lab.num_rows == 6
    # another change of config is refused
    with pytest.raises(ConfigError, match="another config"):
        pd.generate(out, 8, pd.ProposalDatasetConfig(shard_size=2, runs=3), cfg, model)


def test_unknown_kind_is_refused():
    with pytest.raises(ConfigError, match="kinds"):
        pd.ProposalDatasetConfig(kinds=("nope",))


def test_every_kind_builds_a_scene():
    from pls_planner.lab.data.scene_families import detour_scene
    from pls_planner.robot import Robot

    robot = Robot()
    rng = np.random.default_rng(0)
    for kind in ALL_DETOUR_KINDS:
        scene, slots_a, slots_b, k = detour_scene(rng, robot, kind)
        assert k == kind and scene.obstacles and slots_a and slots_b
