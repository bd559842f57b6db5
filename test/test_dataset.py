"""The PLS dataset (pls_planner.lab.data.dataset): generation, read-back, determinism, kill/resume,
corruption, the Ray path, config errors and stats. Everything runs for real (OMPL, Parquet,
Ray, the ``pls`` CLI in a subprocess) on a tiny config so the file stays fast on 2 cores."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from pls_planner.lab.data import dataset as ds
from pls_planner.cli import main
from pls_planner.collision import CollisionWorld
from pls_planner.config import load_config
from pls_planner.errors import ConfigError
from pls_planner.lab.data.scene_families import make_scene, sample_start_goal

ROOT = Path(__file__).resolve().parent.parent

TINY = {
    "seed": 1,
    "families": {"tabletop": 1.0},
    "shard_size": 2,
    "runs": 3,
    "max_waypoints": 4,
    "subpath_pairs": 1,
    "label_time_limit_s": 0.1,
    "reference_time_limit_s": 0.05,
}
N_SMALL = 4  # requests of the shared small dataset: 2 shards


def _write_yaml(path: Path, data: dict, wrap: bool = True) -> Path:
    import yaml

    path.write_text(yaml.safe_dump({"dataset": data} if wrap else data))
    return path


def _shard_files(out: Path) -> list[Path]:
    return sorted(out.glob("shard-*"))


# -- fixtures ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_yaml(tmp_path_factory) -> Path:
    return _write_yaml(tmp_path_factory.mktemp("cfg") / "dataset.yaml", TINY)


@pytest.fixture(scope="module")
def dcfg(tiny_yaml) -> ds.DatasetConfig:
    return ds.load_dataset_config(tiny_yaml)


@pytest.fixture(scope="module")
def cfg():
    return load_config(None)


@pytest.fixture(scope="module")
def small_ds(tmp_path_factory, dcfg, cfg) -> Path:
    """4 requests = 2 shards, generated locally with one worker (shared, read-only)."""
    out = tmp_path_factory.mktemp("small") / "ds"
    ds.generate(out, N_SMALL, dcfg, cfg, workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def ray_session():
    """One Ray session for the whole module: started by generate(ray_address='local') on first
    use, always shut down at the end."""
    ray = pytest.importorskip("ray")
    if ray.is_initialized():
        ray.shutdown()
    yield ray
    ray.shutdown()


# -- helpers -------------------------------------------------------------------------------
def _check_dir_integrity(out: Path) -> dict:
    """Every manifest shard has both files with the recorded sha256; no temporary files."""
    m = ds.read_manifest(out)
    assert m["schema_version"] == ds.SCHEMA_VERSION
    for key, info in m["shards"].items():
        req_p, lab_p = ds.shard_paths(out, int(key))
        assert set(info["files"]) == {req_p.name, lab_p.name}
        for p in (req_p, lab_p):
            assert p.is_file(), p
            assert ds.file_sha256(p) == info["files"][p.name], p
        assert pq.read_metadata(req_p).num_rows == info["requests"]
        assert pq.read_metadata(lab_p).num_rows == info["labels"]
    assert not list(out.glob("*.tmp")), list(out.glob("*.tmp"))
    return m


def _expected_scene_seed(dcfg: ds.DatasetConfig, row: dict) -> int:
    return dcfg.seed * 10_000_000 + row["index"] * 100 + row["attempts"] - 1


def _assert_reproducible_from_seed(req, dcfg, cfg, robot) -> None:
    """Scene, start and goal of each request are a pure function of its scene seed (the
    documented determinism): rebuild them from the seed and compare."""
    fams = sorted(dcfg.families)
    w = np.array([dcfg.families[f] for f in fams], dtype=float)
    for row in req.to_pylist():
        assert row["scene_seed"] == _expected_scene_seed(dcfg, row)
        rng = np.random.default_rng(row["scene_seed"])
        family = str(rng.choice(fams, p=w / w.sum()))
        assert family == row["family"]
        scene = make_scene(family, rng, robot)
        assert json.dumps(scene.to_json(), separators=(",", ":")) == row["scene_json"]
        sg = sample_start_goal(rng, CollisionWorld(robot, scene, cfg.collision),
                               min_distance_rad=dcfg.min_distance_rad)
        assert sg is not None
        assert sg.start.tolist() == row["start"]
        assert sg.goal.tolist() == row["goal"]
        assert row["split"] == ds.split_of(row["scene_seed"], dcfg)


def _assert_same_requests(a, b) -> None:
    """Two generations of one config: the same request ids; every request drawn at the same
    attempt has the identical scene, start and goal (which attempt the time-limited BIT*
    reference accepts is a measurement, see test_requests_fully_reproducible)."""
    ra = {r["index"]: r for r in a.to_pylist()}
    rb = {r["index"]: r for r in b.to_pylist()}
    assert sorted(ra) == sorted(rb)
    same = 0
    for i, x in ra.items():
        y = rb[i]
        assert x["request_id"] == y["request_id"]
        if x["attempts"] == y["attempts"]:
            for col in ("scene_seed", "family", "split", "scene_json", "start", "goal"):
                assert x[col] == y[col], (i, col)
            same += 1
    assert same >= 1, "no request drawn at the same attempt in both generations"


# -- 1. generate locally and read back -----------------------------------------------------
def test_generate_and_read_back(small_ds, dcfg, cfg, robot):
    m = _check_dir_integrity(small_ds)
    assert sorted(m["shards"], key=int) == ["0", "1"]
    assert m["dataset_config"] == json.loads(json.dumps(ds.config_record(dcfg)))
    assert m["machine"]["us_per_check"] > 0

    req, lab = ds.read_dataset(small_ds)
    assert req.num_rows == sum(s["requests"] for s in m["shards"].values()) == N_SMALL
    assert lab.num_rows == sum(s["labels"] for s in m["shards"].values())
    assert sum(s["pairs"] for s in m["shards"].values()) == lab.num_rows * dcfg.runs
    for table, name in ((req, "requests"), (lab, "labels")):
        md = table.schema.metadata
        assert md[b"pls_schema_version"] == str(ds.SCHEMA_VERSION).encode()
        assert md[b"table"] == name.encode()
    assert req.schema.remove_metadata().equals(ds.REQUEST_SCHEMA.remove_metadata())
    assert lab.schema.remove_metadata().equals(ds.LABEL_SCHEMA.remove_metadata())

    rows = req.to_pylist()
    ids = [r["request_id"] for r in rows]
    assert len(set(ids)) == len(ids)
    assert sorted(r["index"] for r in rows) == list(range(N_SMALL))
    assert ids == [f"s{dcfg.seed}-r{r['index']:07d}" for r in rows]
    by_id = {r["request_id"]: r for r in rows}
    for r in rows:
        assert r["family"] == "tabletop"
        assert r["split"] in ("train", "val", "test")
        assert len(r["start"]) == 6 and len(r["goal"]) == 6
        assert 1 <= len(r["waypoints"]) <= dcfg.max_waypoints
        assert all(len(w) == 6 for w in r["waypoints"])
        assert np.allclose(r["waypoints"][-1], r["goal"])  # the reference path ends at the goal
        assert np.linalg.norm(np.subtract(r["goal"], r["start"])) >= dcfg.min_distance_rad
        assert r["ref_path_length_rad"] > 0 and 1 <= r["attempts"] <= dcfg.max_attempts

    labels = lab.to_pylist()
    kinds = {l["kind"] for l in labels}
    assert {"start", "goal"} <= kinds <= {"start", "goal", "sub"}
    for l in labels:
        r = by_id[l["request_id"]]
        assert l["split"] == r["split"]
        assert len(l["times_s"]) == len(l["checks"]) == len(l["success"]) == dcfg.runs
        assert all(t >= 0 for t in l["times_s"]) and all(c >= 0 for c in l["checks"])
        wps = r["waypoints"]
        assert l["to_q"] == wps[l["to_index"]]
        if l["kind"] == "start":
            assert l["from_index"] == -1 and l["from_q"] == r["start"]
        elif l["kind"] == "goal":
            assert l["from_index"] == -2 and l["from_q"] == r["goal"]
        else:
            assert 0 <= l["from_index"] < l["to_index"] < len(wps)
            assert l["from_q"] == wps[l["from_index"]]
    for rid, r in by_id.items():
        mine = [l for l in labels if l["request_id"] == rid]
        n_wp = len(r["waypoints"])
        assert sorted(l["to_index"] for l in mine if l["kind"] == "start") == list(range(n_wp))
        assert sorted(l["to_index"] for l in mine if l["kind"] == "goal") == list(range(n_wp))
        assert sum(l["kind"] == "sub" for l in mine) == (dcfg.subpath_pairs if n_wp >= 3 else 0)
    # the start is never a trivially-failing label: some start -> waypoint run succeeds
    assert any(any(l["success"]) for l in labels)

    _assert_reproducible_from_seed(req, dcfg, cfg, robot)

    # split filter
    for split in ("train", "val", "test"):
        r_s, l_s = ds.read_dataset(small_ds, split=split)
        assert r_s.num_rows == sum(r["split"] == split for r in rows)
        assert set(l_s.column("split").to_pylist()) <= {split}


def test_rerun_complete_dataset_is_a_noop(small_ds, dcfg, cfg, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(small_ds, out)
    before = {p.name: ds.file_sha256(p) for p in _shard_files(out)}
    m = ds.generate(out, N_SMALL, dcfg, cfg, workers=1, progress=False)
    assert sorted(m["shards"], key=int) == ["0", "1"]
    assert {p.name: ds.file_sha256(p) for p in _shard_files(out)} == before


# -- 2. determinism -----------------------------------------------------------------------
def test_same_config_gives_same_requests(small_ds, dcfg, cfg, tmp_path):
    out = tmp_path / "again"
    ds.generate(out, N_SMALL, dcfg, cfg, workers=1, progress=False)
    a, _ = ds.read_dataset(small_ds)
    b, _ = ds.read_dataset(out)
    _assert_same_requests(a, b)


def test_requests_reproducible_by_seed(small_ds, dcfg, cfg, tmp_path):
    """Scene, start and goal of every request are the same in a second generation: the attempt
    a request uses is decided by a generous-budget feasibility check, not by BIT*'s time limit.
    The waypoints (an anytime BIT* path) and the times are measurements and may differ."""
    out = tmp_path / "again"
    ds.generate(out, N_SMALL, dcfg, cfg, workers=1, progress=False)
    a, _ = ds.read_dataset(small_ds)
    b, _ = ds.read_dataset(out)
    for col in ("request_id", "scene_seed", "scene_json", "start", "goal"):
        assert a.column(col).to_pylist() == b.column(col).to_pylist(), col


# -- 3. kill midway, resume ------------------------------------------------------------------
def test_kill_midway_and_resume(tiny_yaml, tmp_path):
    out = tmp_path / "killed"
    n_req = 12  # 6 shards
    argv = [sys.executable, "-m", "pls_planner.cli", "dataset", "generate", "--out", str(out),
            "--requests", str(n_req), "--workers", "1", "--dataset-config", str(tiny_yaml)]
    log1 = (tmp_path / "run1.log").open("w")
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=log1, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and proc.poll() is None:
            if ds.read_manifest(out).get("shards"):
                break
            time.sleep(0.005)
        assert proc.poll() is None, f"generate ended before it was killed (rc {proc.returncode})"
        assert ds.read_manifest(out).get("shards"), "no shard within 60 s"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
        log1.close()
    assert proc.returncode == -signal.SIGKILL

    m1 = ds.read_manifest(out)
    done1 = dict(m1["shards"])
    assert 1 <= len(done1) < n_req // 2, "the kill came too late to test a resume"
    _ = ds.read_dataset(out)  # the complete shards are readable even right after the kill
    stray = out / "shard-00009.requests.parquet.tmp"
    stray.write_bytes(b"garbage from an interrupted run")

    r = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stdout + r.stderr
    assert f"{n_req // 2} shards, {n_req} requests" in r.stdout

    assert not stray.exists()
    m2 = _check_dir_integrity(out)
    assert sorted(m2["shards"], key=int) == [str(k) for k in range(n_req // 2)]
    for key, info in done1.items():  # completed shards were kept, not regenerated
        assert m2["shards"][key] == info
    assert not (out / "shard-00009.requests.parquet").exists()
    req, lab = ds.read_dataset(out)
    ids = req.column("request_id").to_pylist()
    assert len(ids) == len(set(ids)) == n_req
    assert sorted(req.column("index").to_pylist()) == list(range(n_req))
    assert set(lab.column("request_id").to_pylist()) == set(ids)


# -- 4. corruption ----------------------------------------------------------------------------
@pytest.mark.parametrize("which", ["requests", "labels"])
def test_corrupt_shard_detected(small_ds, tmp_path, which):
    out = tmp_path / "corrupt"
    shutil.copytree(small_ds, out)
    victim = out / f"shard-00001.{which}.parquet"
    data = bytearray(victim.read_bytes())
    mid = len(data) // 2
    for k in range(mid, mid + 8):
        data[k] ^= 0xFF
    victim.write_bytes(bytes(data))
    with pytest.raises(ConfigError, match=victim.name):
        ds.read_dataset(out)
    with pytest.raises(ConfigError, match=victim.name):
        ds.stats(out)
    assert main(["dataset", "stats", str(out), "--png", str(tmp_path / "h.png")]) == 2
    assert not (tmp_path / "h.png").exists()


def test_foreign_schema_version_rejected(small_ds, tmp_path):
    out = tmp_path / "v2"
    shutil.copytree(small_ds, out)
    path = out / "shard-00000.labels.parquet"
    table = pq.read_table(path)
    table = table.replace_schema_metadata({**table.schema.metadata, b"pls_schema_version": b"2"})
    pq.write_table(table, path)
    m = ds.read_manifest(out)
    m["shards"]["0"]["files"][path.name] = ds.file_sha256(path)  # checksum fine, version not
    (out / ds.MANIFEST).write_text(json.dumps(m))
    with pytest.raises(ConfigError, match=r"shard-00000\.labels\.parquet: schema version 2"):
        ds.read_dataset(out)


def test_other_config_refuses_to_resume(small_ds, dcfg, cfg, tmp_path):
    out = tmp_path / "other"
    shutil.copytree(small_ds, out)
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(ConfigError, match="another dataset config"):
        ds.generate(out, 2 * N_SMALL, ds.replace(dcfg, runs=dcfg.runs + 1), cfg, workers=1, progress=False)
    assert sorted(p.name for p in out.iterdir()) == before


# -- 5. Ray -----------------------------------------------------------------------------------
def test_ray_matches_local(ray_session, small_ds, dcfg, cfg, tmp_path):
    ray = ray_session
    out = tmp_path / "ray"
    m = ds.generate(out, N_SMALL, dcfg, cfg, workers=2, ray_address="local", progress=False)
    assert ray.is_initialized()
    assert ray.cluster_resources().get("CPU") == 2
    assert sorted(m["shards"], key=int) == ["0", "1"]
    _check_dir_integrity(out)
    a, la = ds.read_dataset(small_ds)
    b, lb = ds.read_dataset(out)
    _assert_same_requests(a, b)
    assert lb.num_rows > 0 and set(lb.column("request_id").to_pylist()) == set(b.column("request_id").to_pylist())

    # continue the same directory on the same Ray session: only the missing shards are made
    m2 = ds.generate(out, 2 * N_SMALL, dcfg, cfg, workers=2, ray_address="local", progress=False)
    assert sorted(m2["shards"], key=int) == ["0", "1", "2", "3"]
    assert m2["shards"]["0"] == m["shards"]["0"] and m2["shards"]["1"] == m["shards"]["1"]
    req, _ = ds.read_dataset(out)
    assert sorted(req.column("index").to_pylist()) == list(range(2 * N_SMALL))


# -- 6. bad config: clear error before any work ----------------------------------------------------
@pytest.mark.parametrize("change, needle", [
    ({"families": {"kitchen": 1.0}}, "unknown family 'kitchen'"),
    ({"families": {"mixed": 1.0}}, "unknown family 'mixed'"),
    ({"families": {"tabletop": 0.0}}, "weights sum to zero"),
    ({"families": {"tabletop": -1.0}}, "weight must be >= 0"),
    ({"families": {}}, "at least one scene family"),
    ({"runs": -3}, "runs must be >= 1"),
    ({"shard_size": 0}, "shard_size must be >= 1"),
    ({"label_time_limit_s": 0}, "label_time_limit_s must be > 0"),
    ({"subpath_pairs": -1}, "subpath_pairs"),
    ({"split_val": 0.6, "split_test": 0.5}, "split_val"),
    ({"shard_size": 2.5}, "shard_size"),
    ({"runs": "3"}, "runs"),
    ({"families": ["tabletop"]}, "families"),
    ({"shards": 3}, "dataset: unknown key"),
    ({"label_shaping_padding_rad": [1.0] * 5}, "label_shaping_padding_rad"),
    ({"label_shaping_padding_rad": [1.0, 1.0, 1.0, 1.0, 1.0, -1.0]}, "label_shaping_padding_rad"),
])
def test_bad_dataset_config(tmp_path, change, needle):
    path = _write_yaml(tmp_path / "bad.yaml", {**TINY, **change})
    with pytest.raises(ConfigError, match=needle):
        ds.load_dataset_config(path)
    out = tmp_path / "out"
    rc = main(["dataset", "generate", "--out", str(out), "--requests", "4", "--workers", "1",
               "--dataset-config", str(path)])
    assert rc == 2
    assert not out.exists()


def test_missing_dataset_config(tmp_path):
    with pytest.raises(ConfigError, match="dataset config not found"):
        ds.load_dataset_config(tmp_path / "nope.yaml")
    assert main(["dataset", "generate", "--out", str(tmp_path / "o"), "--dataset-config",
                 str(tmp_path / "nope.yaml")]) == 2
    assert not (tmp_path / "o").exists()


def test_unwritable_output_dir(tiny_yaml, dcfg, cfg, tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    out = blocker / "ds"
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match="not writable"):
        ds.generate(out, 4, dcfg, cfg, workers=1, progress=False)
    assert time.perf_counter() - t0 < 1.0  # failed before measuring or planning anything
    assert main(["dataset", "generate", "--out", str(out), "--requests", "4", "--workers", "1",
                 "--dataset-config", str(tiny_yaml)]) == 2
    assert blocker.read_text() == "not a directory"


@pytest.mark.parametrize("extra, needle", [
    (["--requests", "-1"], "--requests"),
    (["--requests", "4", "--max-shards", "-1"], "max-shards"),
])
def test_bad_generate_arguments(tiny_yaml, dcfg, cfg, tmp_path, extra, needle):
    out = tmp_path / "out"
    rc = main(["dataset", "generate", "--out", str(out), "--workers", "1", "--dataset-config",
               str(tiny_yaml), *extra])
    assert rc == 2
    assert not out.exists()
    kw = {"max_shards": -1} if "--max-shards" in extra else {}
    with pytest.raises(ConfigError, match=needle):
        ds.generate(out, int(extra[1]), dcfg, cfg, workers=1, progress=False, **kw)
    assert not out.exists()


def test_max_shards_limits_new_shards(small_ds, dcfg, cfg, tmp_path):
    out = tmp_path / "chunked"
    shutil.copytree(small_ds, out)
    m = ds.generate(out, 4 * N_SMALL, dcfg, cfg, workers=1, progress=False, max_shards=1)
    assert sorted(m["shards"], key=int) == ["0", "1", "2"]
    m = ds.generate(out, 4 * N_SMALL, dcfg, cfg, workers=1, progress=False, max_shards=0)
    assert sorted(m["shards"], key=int) == ["0", "1", "2"]
    _check_dir_integrity(out)


def test_read_dataset_needs_a_manifest(tmp_path):
    with pytest.raises(ConfigError, match="no manifest.json"):
        ds.read_dataset(tmp_path)
    assert main(["dataset", "stats", str(tmp_path)]) == 2


# -- 7. stats -----------------------------------------------------------------------------------
def test_stats(small_ds, dcfg, tmp_path, capsys):
    req, lab = ds.read_dataset(small_ds)
    png = tmp_path / "plots" / "times.png"
    r = ds.stats(small_ds, png=png)
    kinds = lab.column("kind").to_pylist()
    assert r["requests"] == req.num_rows == N_SMALL
    assert r["labelled_pairs"] == lab.num_rows
    assert (r["start_pairs"], r["goal_pairs"], r["sub_pairs"]) == (
        kinds.count("start"), kinds.count("goal"), kinds.count("sub"))
    assert r["runs"] == lab.num_rows * dcfg.runs
    assert sum(r["splits"].values()) == N_SMALL
    assert r["families"] == {"tabletop": N_SMALL}
    succ = [s for ss in lab.column("success").to_pylist() for s in ss]
    assert r["success_rate"] == pytest.approx(sum(succ) / len(succ))
    q = r["time_quantiles_s"]
    assert 0 <= q["0.1"] <= q["0.5"] <= q["0.9"] <= q["0.99"]
    assert r["machine"]["us_per_check"] > 0
    assert r["histogram_png"] == str(png)
    assert png.is_file() and png.stat().st_size > 1000
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # the CLI: JSON on stdout, the PNG where asked
    png2 = tmp_path / "cli.png"
    assert main(["dataset", "stats", str(small_ds), "--png", str(png2)]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["requests"] == N_SMALL and printed["labelled_pairs"] == lab.num_rows
    assert png2.is_file() and png2.stat().st_size > 1000


def test_range_shaped_labels(tmp_path, small_ds, dcfg, cfg):
    """label_shaping_padding_rad: the labels are planned with range shaping (the manifest records
    it, so this directory resumes only with it); a directory started before the key existed
    still resumes with its old config (the key is left out of the record at its default)."""
    from dataclasses import replace

    shaped = replace(dcfg, label_shaping_padding_rad=(1.6, 1.6, 1.3, 1.0, 1.0, 1.0))
    out = tmp_path / "shaped"
    ds.generate(out, 2, shaped, cfg, workers=1, progress=False)
    m = _check_dir_integrity(out)
    assert m["dataset_config"]["label_shaping_padding_rad"] == [1.6, 1.6, 1.3, 1.0, 1.0, 1.0]
    with pytest.raises(ConfigError, match="another dataset config"):
        ds.generate(out, 4, dcfg, cfg, workers=1, progress=False)
    assert "label_shaping_padding_rad" not in ds.read_manifest(small_ds)["dataset_config"]
    assert ds.config_record(dcfg) == ds.read_manifest(small_ds)["dataset_config"]
    labels = pq.read_table(sorted(out.glob("shard-*.labels.parquet"))[0]).to_pylist()
    assert labels and all(all(r["success"]) for r in labels)
