"""The geometry estimator: its distance field, features, censored likelihood, the deployed
model's interface, ONNX export, and the proposal labels it trains on."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pls_planner.config import load_config
from pls_planner.learning.geometry import FINE_GRID, DistanceGrid, GeometryEstimator, censored_lognormal_nll
from pls_planner.learning.geometry_runtime import GeometryModel, load_any
from pls_planner.lab.training.train_geometry import LEVELS, save
from pls_planner.scene import Obstacle, Scene


def _scene():
    return Scene((Obstacle("box", (0.8, 0.0, 0.3, 0.0, 0.0, 0.0, 1.0), size=(0.2, 0.6, 0.6)),))


def test_distance_field_is_zero_inside_and_grows_away(robot):
    g = DistanceGrid(FINE_GRID, robot.copy())
    f = torch.from_numpy(g.field(_scene()))
    net = GeometryEstimator(robot)
    pts = torch.tensor([[0.8, 0.0, 0.3], [0.8, 0.0, 1.3], [-1.0, 0.0, 0.5]])
    v = net.features.lookup(f, pts)
    assert v[0] == 0.0 and 0.55 < v[1] < 0.75 and v[2] > 0.5  # 0.7 m above the box, less inflation; far: beyond the clip


def test_segment_features_see_the_obstacle_between_the_ends(robot):
    g = DistanceGrid(FINE_GRID, robot.copy())
    net = GeometryEstimator(robot)
    empty = torch.from_numpy(g.field(Scene()))
    boxed = torch.from_numpy(g.field(_scene()))
    a = torch.tensor([[-1.2, -1.2, 1.2, -1.5, -1.57, 0.0]])
    b = torch.tensor([[1.2, -1.2, 1.2, -1.5, -1.57, 0.0]])  # the pan sweeps the tool through x > 0
    fe, fb = net.features(empty, a, b), net.features(boxed, a, b)
    assert fe.shape == (1, net.features.n_features)
    k, p = net.features.n_interp, net.features.n_points
    assert fb[0, k * p + p] < fe[0, k * p + p]  # the segment's minimum clearance drops


def test_censored_likelihood_matches_scipy():
    from scipy import stats

    mu, sigma = torch.tensor([-3.0, -3.0]), torch.tensor([0.5, 0.5])
    lt = torch.tensor([-2.5, 0.0])
    solved = torch.tensor([True, False])
    lim = torch.tensor([math.log(0.25), math.log(0.25)])
    nll = censored_lognormal_nll(mu, sigma, lt, solved, lim).numpy()
    assert nll[0] == pytest.approx(-stats.norm.logpdf(-2.5, -3.0, 0.5), rel=1e-5)
    assert nll[1] == pytest.approx(-stats.norm.logsf(math.log(0.25), -3.0, 0.5), rel=1e-4)


@pytest.fixture()
def model_dir(tmp_path, robot):
    torch.manual_seed(0)
    net = GeometryEstimator(robot, hidden=(32,))
    cal = {"levels": LEVELS, "z": [float(x) for x in np.linspace(-1.6, 2.3, len(LEVELS))]}
    return save(tmp_path / "geo", net, {"hidden": [32], "sigma_min": 0.05}, cal, {"epochs": 0},
                {"cvae_from": None, "mixture": {"line": 0.5, "box": 0.5}})


def test_geometry_model_has_the_subgoal_model_interface(model_dir, robot):
    m = load_any(model_dir, robot)
    assert isinstance(m, GeometryModel)
    emb = m.encode(_scene())
    s, g = np.zeros(6), np.array([1.0, -1.0, 0.5, 0.0, 0.3, 0.0])
    c = m.sample(emb, s, g, 64, np.random.default_rng(0))
    assert c.shape == (64, 6) and np.all(c >= robot.lower) and np.all(c <= robot.upper)
    t50 = m.t95(emb, np.repeat(s[None], 64, 0), c, confidence=0.5)
    t95 = m.t95(emb, np.repeat(s[None], 64, 0), c, confidence=0.95)
    assert np.all(np.isfinite(t95)) and np.all(t95 > t50)
    p = m.propose(emb, s, g, 16, 0)
    assert p.candidates.shape == (16, 6) and p.t_from_start.shape == (16,) and p.t_to_goal.shape == (16,)


def test_geometry_estimator_exports_to_onnx_and_runs_without_torch(tmp_path, robot):
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("onnx")
    torch.manual_seed(0)
    net = GeometryEstimator(robot, hidden=(32,)).eval()
    field = torch.from_numpy(DistanceGrid(FINE_GRID, robot.copy()).field(_scene()))
    f, t = torch.randn(5, 6), torch.randn(5, 6)
    path = tmp_path / "geo.onnx"
    torch.onnx.export(net, (field, f, t), str(path), input_names=["field", "from_q", "to_q"],
                      output_names=["mu", "sigma"], dynamic_axes={"from_q": {0: "b"}, "to_q": {0: "b"}},
                      dynamo=False)
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    f2, t2 = np.random.default_rng(1).normal(size=(2, 9, 6)).astype(np.float32)
    mu, sigma = sess.run(None, {"field": field.numpy(), "from_q": f2, "to_q": t2})
    with torch.no_grad():
        mu_t, sigma_t = net(field, torch.from_numpy(f2), torch.from_numpy(t2))
    assert np.allclose(mu, mu_t.numpy(), atol=1e-4) and np.allclose(sigma, sigma_t.numpy(), atol=1e-4)


def test_proposal_labels_in_two_processes(tmp_path):
    """Two requests, one shard each, made by two worker processes and written by this one; the
    hardness filter counts collision checks, so it holds with either backend and any load."""
    from pls_planner.lab.data import proposal_dataset as pd
    from pls_planner.lab.data.scene_families import DETOUR_KINDS

    cfg = load_config()
    pc = pd.ProposalDatasetConfig(shard_size=1, runs=1, references=1, reference_time_limit_s=0.3, per_source=1,
                                  candidates_per_source=8, rollout_states=1, kinds=DETOUR_KINDS, min_rrt_s=0.0,
                                  min_rrt_checks=2000, ik_restarts=8)
    out = tmp_path / "prop"
    m = pd.generate(out, 2, pc, cfg, "models/pls_v0", workers=2)
    assert {k: v["requests"] for k, v in m["shards"].items()} == {"0": 1, "1": 1}
    assert {v["collision_backend"] for v in m["shards"].values()} == {cfg.collision.backend}
    req, lab = pd.read_proposals(out)
    assert req.num_rows == 2 and lab.num_rows >= 8
    rows = lab.to_pylist()
    assert {r["kind"] for r in rows} == {"start", "goal"} and {"line", "box"} <= {r["source"] for r in rows}
    assert all(r["weight"] == (pc.line_free_weight if r["line_free"] else 1.0) for r in rows)
    assert all(len(r["times_s"]) == 1 for r in rows)
    assert pd.generate(out, 2, pc, cfg, "models/pls_v0", workers=2)["shards"].keys() == {"0", "1"}  # nothing to do
    from pls_planner.cli import main

    assert main(["dataset", "stats", str(out)]) == 0  # the proposal-label summary


def test_numpy_estimator_matches_the_torch_module(robot):
    from pls_planner.learning.geometry import numpy_arrays
    from pls_planner.learning.geometry_runtime import NumpyEstimator, fk_constants

    torch.manual_seed(0)
    net = GeometryEstimator(robot, hidden=(32, 16)).eval()
    net.loc.fill_(-3.0)
    net.scale.fill_(1.5)
    field = DistanceGrid(FINE_GRID, robot.copy()).field(_scene())
    rng = np.random.default_rng(2)
    f, t = rng.uniform(-3, 3, (2, 40, 6)).astype(np.float32)
    with torch.no_grad():
        mu_t, sig_t = net(torch.from_numpy(field), torch.from_numpy(f), torch.from_numpy(t))
    mu, sig = NumpyEstimator(numpy_arrays(net), fk_constants(robot))(field, f, t)
    assert np.allclose(mu, mu_t.numpy(), atol=1e-4) and np.allclose(sig, sig_t.numpy(), atol=1e-4)


def test_fused_estimates_equal_the_separate_calls(model_dir, robot):
    """PlsPlanner.step takes both ends' quantiles from one pass when the model offers it; the
    figures are those of the separate t95 calls."""
    from pls_planner.pls import PlsPlanner, Variant

    m = load_any(model_dir, robot)
    pl = PlsPlanner(robot, m, load_config())
    ctx = pl.context(_scene())
    cur, g = np.zeros(6), np.array([1.0, -1.0, 0.5, 0.0, 0.3, 0.0])
    cands = m.sample(ctx.embedding, cur, g, 32, np.random.default_rng(0))
    for name, levels in (("G-L-S", (0.95,)), ("T-L-S", (0.95, 0.5))):
        v = Variant.parse(name)
        ts, tg = pl._start_goal_estimates(ctx, v, pl.cfg.pls, cur, g, cands)
        qs = m.quantiles(ctx.embedding, np.r_[np.repeat(cur[None], 32, 0), np.repeat(g[None], 32, 0)],
                         np.r_[cands, cands], levels, True)
        assert np.allclose(ts, qs[0][:32], rtol=1e-5)
        assert np.allclose(tg, qs[0][32:] if len(levels) == 1 else qs[1][:32] + qs[1][32:], rtol=1e-5)


def test_distance_field_matches_scipy_within_the_clip(robot):
    from scipy.ndimage import distance_transform_cdt

    from pls_planner.learning.geometry_runtime import MAX_CELLS, chessboard_cells

    g = DistanceGrid(FINE_GRID, robot.copy())
    occ = g.occupancy(_scene())
    ref = distance_transform_cdt(~occ, metric="chessboard")
    assert np.array_equal(np.minimum(chessboard_cells(occ), MAX_CELLS), np.minimum(ref, MAX_CELLS))


def test_the_shipped_geometry_model_runs_without_torch_or_scipy(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    code = ("import numpy as np\n"
            "from pls_planner.learning.geometry_runtime import load_any\n"
            "from pls_planner.scene import Scene, Obstacle\n"
            "m = load_any('models/pls_geo')\n"
            "e = m.encode(Scene((Obstacle('box', (0.8, 0.0, 0.3, 0, 0, 0, 1), size=(0.2, 0.6, 0.6)),)))\n"
            "s, g = np.zeros(6), np.array([1.0, -1.0, 0.5, 0.0, 0.3, 0.0])\n"
            "p = m.propose(e, s, g, 16, 0)\n"
            "t = m.t95(e, s[None], g[None], confidence=0.9, conformal=False)\n"
            "print('OK', p.candidates.shape, bool(np.all(np.isfinite(p.t_from_start))), bool(np.isfinite(t[0])))\n")
    out = subprocess.run([sys.executable, str(root / "test" / "runtime_only.py"), "-c", code], cwd=root,
                         env={**os.environ, "PYTHONPATH": str(root)}, capture_output=True, text=True, timeout=120)
    assert "OK (16, 6) True True" in out.stdout, out.stderr[-2000:]
    assert "RUNTIME_ONLY_LEAKS []" in out.stdout


def test_conformal_correction_on_the_proposal_labels_only(robot):
    """``--calibrate-on proposals`` fits the conformal quantiles on the proposal labels' validation
    runs alone: slower runs there give a larger z than all runs together."""
    from pls_planner.lab.training.train_geometry import PairData, calibrate

    net = GeometryEstimator(robot, hidden=(8,), sigma_min=0.05)
    n, r = 400, 4
    rng = np.random.default_rng(0)
    feat = rng.normal(size=(n, net.feat_loc.numel())).astype(np.float32)
    proposal = np.arange(n) < n // 2
    with torch.no_grad():
        mu, sigma = net.head(torch.from_numpy(feat))
    log_t = (mu.numpy()[:, None] + sigma.numpy()[:, None] * rng.normal(size=(n, r))).astype(np.float32)
    log_t[proposal] += 1.0  # the deployed candidates are slower than predicted
    data = PairData(feat, log_t, np.ones((n, r), bool), np.ones((n, r), bool), np.zeros(n, np.float32),
                    np.ones(n, np.float32), np.arange(n), proposal)
    k = LEVELS.index(0.95)
    z_all, z_prop = calibrate(net, data)["z"][k], calibrate(net, data, "proposals")["z"][k]
    assert z_prop > z_all
    with pytest.raises(ValueError):
        calibrate(net, data, "nowhere")


def test_train_geometry_on_the_first_shards_of_a_proposal_directory(tmp_path):
    """``--data DIR:N`` trains on a fixed snapshot of a growing proposal-label directory, and
    ``--calibrate-on proposals`` is recorded in the model, which then loads and predicts."""
    import json

    from pls_planner.cli import main
    from pls_planner.config import share_dir

    out = tmp_path / "geo"
    data = f"{share_dir() / 'data' / 'dataset' / 'proposals'}:2"
    assert main(["models", "train-geometry", "--data", data, "--epochs", "1", "--out", str(out),
                 "--calibrate-on", "proposals"]) == 0
    meta = json.loads((out / "model.json").read_text())
    assert meta["calibration"]["on"] == "proposals" and meta["calibration"]["runs"] > 0
    assert list(meta["data"]["proposal_requests"].values()) == [{"shards": 2, "requests": 8}]
    m = load_any(out)
    q = np.zeros((1, 6))
    assert np.isfinite(m.t95(m.encode(_scene()), q, q + 0.3)).all()


def test_training_pairs_leave_out_whole_families(robot):
    """A family-level split: every request of an excluded family is left out of the pairs."""
    from pls_planner.config import share_dir
    from pls_planner.lab.data.proposal_dataset import read_proposals
    from pls_planner.lab.training.train_geometry import build_pairs

    d = share_dir() / "data" / "dataset" / "proposals"
    req, _ = read_proposals(d, "train", max_shards=3)
    fams = req.column("family").to_pylist()
    left_out = fams[0]
    net = GeometryEstimator(robot, hidden=(8,))
    every = build_pairs(net, [f"{d}:3"], "train", robot)
    kept = build_pairs(net, [f"{d}:3"], "train", robot, exclude_families=(left_out,))
    assert len(set(every.request)) == len(fams)
    assert len(set(kept.request)) == sum(f != left_out for f in fams) < len(fams)
    assert 0 < len(kept.feat) < len(every.feat)
