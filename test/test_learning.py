"""pls_planner.learning: encodings, torch FK, the CVAE and estimators, distributions, conformal
calibration, training on a tiny real dataset, the model file and the deployed SubgoalModel.

The training tests generate a tiny dataset for real (OMPL, Parquet) and train for a couple of
epochs with tiny networks, so the file stays well under a minute of training on 2 cores.
"""

from __future__ import annotations

import json
import logging
import math
import shutil
import time
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest
import torch

from pls_planner.lab.data import dataset as ds
from pls_planner.config import load_config
from pls_planner.errors import ConfigError, ModelFileError, ShapeError
from pls_planner.learning import distributions as dist
from pls_planner.learning.calibration import ConformalCorrection, conformal_quantile, coverage
from pls_planner.learning.config import (FK_POINTS_DEFAULT, GridConfig, LearningConfig, learning_config_from_mapping,
                                         load_learning_config)
from pls_planner.learning.encoding import VoxelEncoder, pe_dim, positional_encoding
from pls_planner.learning.fk_torch import TorchFK
from pls_planner.learning.models import PLSNet
from pls_planner.robot import Robot, pose_to_se3
from pls_planner.scene import Obstacle, OtherArm, Scene

ROOT = Path(__file__).resolve().parent.parent
log = logging.getLogger(__name__)
torch.set_num_threads(1)

TINY_DATASET = {"seed": 3, "families": {"tabletop": 0.5, "two_arm": 0.5}, "shard_size": 3, "runs": 3,
                "max_waypoints": 4, "subpath_pairs": 1, "label_time_limit_s": 0.1, "reference_time_limit_s": 0.05,
                "split_val": 0.3, "split_test": 0.3}
N_TINY = 6
TINY_MODEL = {"model": {"latent_dim": 3, "pe_levels": 2, "env_channels": [2, 2, 2], "env_dim": 8,
                        "cvae_hidden": [16], "head_hidden": [16]},
              "train": {"epochs": 2, "patience": 0, "head_epochs": 2, "head_patience": 0, "batch_size": 64,
                        "progress": False}}


def tiny_config(**sections) -> LearningConfig:
    data = json.loads(json.dumps(TINY_MODEL))
    for k, v in sections.items():
        data.setdefault(k, {}).update(v)
    return learning_config_from_mapping(data)


# -- fixtures ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tiny_ds(tmp_path_factory) -> Path:
    """6 requests (tabletop and two-arm scenes), 3 runs per label, generated for real."""
    out = tmp_path_factory.mktemp("learn_ds") / "ds"
    dcfg = ds.DatasetConfig(**TINY_DATASET)
    ds.generate(out, N_TINY, dcfg, load_config(None), workers=1, progress=False)
    return out


@pytest.fixture(scope="module")
def trained(tiny_ds, tmp_path_factory):
    """A model trained on the tiny dataset: (TrainResult, seconds)."""
    from pls_planner.lab.training.train import train

    out = tmp_path_factory.mktemp("learn_model") / "m"
    t0 = time.perf_counter()
    r = train(tiny_config(), tiny_ds, out)
    return r, time.perf_counter() - t0


@pytest.fixture(scope="module")
def model(trained):
    from pls_planner.learning.inference import SubgoalModel

    return SubgoalModel.load(trained[0].model_dir)


def _copy_model(src: Path, dst: Path) -> Path:
    dst.mkdir(parents=True)
    for name in ("weights.pt", "model.json"):
        shutil.copy(src / name, dst / name)
    return dst


# -- config --------------------------------------------------------------------------------
def test_shipped_learning_yaml_loads_and_rejects_unknown_keys(tmp_path):
    cfg = load_learning_config()
    assert cfg.grid.shape == (24, 24, 16) and cfg.train.subgoal_max_time_s == 0.05
    assert load_learning_config(None, {"train": {"epochs": 3}}).train.epochs == 3
    bad = tmp_path / "l.yaml"
    bad.write_text("learning:\n  train:\n    epochz: 3\n")
    with pytest.raises(ConfigError, match="epochz"):
        load_learning_config(bad)
    with pytest.raises(ConfigError, match="alpha"):
        learning_config_from_mapping({"loss": {"alpha": 1.5}})
    with pytest.raises(ConfigError):
        learning_config_from_mapping({"grid": {"shape": [24, 24]}})


# -- torch FK ------------------------------------------------------------------------------
@pytest.mark.parametrize("prefix", ["", "left_"])
def test_torch_fk_matches_pinocchio(prefix):
    robot = Robot(tf_prefix=prefix)
    fk = TorchFK(robot, FK_POINTS_DEFAULT)
    qs = np.random.default_rng(1).uniform(robot.lower, robot.upper, (300, 6))
    ref = np.empty((len(qs), len(FK_POINTS_DEFAULT), 3))
    for i, q in enumerate(qs):
        pin.framesForwardKinematics(robot.model, robot.data, q)
        for k, (frame, *off) in enumerate(FK_POINTS_DEFAULT):
            ref[i, k] = robot.data.oMf[robot.frame_id(frame)].act(np.array(off))
    out64 = fk(torch.tensor(qs, dtype=torch.float64)).numpy()
    out32 = fk(torch.tensor(qs, dtype=torch.float32)).numpy()
    np.testing.assert_allclose(out64, ref, atol=1e-9)
    np.testing.assert_allclose(out32, ref, atol=1e-5)
    # tool0 agrees with Robot.fk too
    np.testing.assert_allclose(out64[:5, 3], np.array([robot.fk(q)[:3, 3] for q in qs[:5]]), atol=1e-9)


def test_torch_fk_is_differentiable_and_checks_shapes(robot):
    fk = TorchFK(robot, FK_POINTS_DEFAULT[:2])
    q = torch.tensor(np.random.default_rng(2).uniform(-3, 3, (3, 6)), dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x: fk(x), (q,), eps=1e-6, atol=1e-6)
    with pytest.raises(ShapeError):
        fk(torch.zeros(3, 5))


# -- positional encoding ----------------------------------------------------------------------
def test_positional_encoding_values_layout_and_backends():
    x = np.array([[0.0, math.pi / 2]])
    e = positional_encoding(x, 1)
    assert e.shape == (1, pe_dim(2, 1)) == (1, 10)
    # blocks: x, cos x, sin x, cos 2x, sin 2x
    np.testing.assert_allclose(e[0], [0, math.pi / 2, 1, 0, 0, 1, 1, -1, 0, 0], atol=1e-12)
    xs = np.random.default_rng(0).uniform(-7, 7, (4, 3, 6))
    for levels in (0, 3, 5):
        a = positional_encoding(xs, levels)
        b = positional_encoding(torch.tensor(xs), levels).numpy()
        assert a.shape == (4, 3, 6 * (2 * levels + 3))
        np.testing.assert_allclose(a, b, atol=1e-12)
        np.testing.assert_allclose(a[..., 6 * (2 * levels + 1):6 * (2 * levels + 2)], np.cos(2 ** levels * xs), atol=1e-12)
    # the raw term tells 2pi-apart configurations apart although every cos/sin term agrees
    e0, e1 = positional_encoding(np.array([0.5]), 3), positional_encoding(np.array([0.5 + 2 * math.pi]), 3)
    assert abs(e0[0] - e1[0]) > 6 and np.allclose(e0[1:], e1[1:])


# -- voxel encoding ------------------------------------------------------------------------------
def _coal_reference(enc: VoxelEncoder, geom, pose) -> np.ndarray:
    """Signed distance from every cell centre to a coal primitive (independent of encoding.py)."""
    import coal

    m = pose_to_se3(pose)
    tf = coal.Transform3s(m.rotation, m.translation)
    point = coal.Sphere(1e-9)
    req, res = coal.DistanceRequest(), coal.DistanceResult()
    centres = enc.cell_centres().reshape(-1, 3)
    d = np.empty(len(centres))
    for i, c in enumerate(centres):
        res.clear()
        d[i] = coal.distance(geom, tf, point, coal.Transform3s(np.eye(3), c), req, res)
    return d.reshape(enc.shape)


def test_voxels_mark_a_box_and_not_far_cells():
    enc = VoxelEncoder(GridConfig())
    box = Obstacle("box", (0.6, -0.3, 0.4, 0.0, 0.0, 0.0, 1.0), size=(0.3, 0.2, 0.5))
    occ = enc.occupancy(Scene((box,)))
    assert occ.dtype == bool and occ.shape == (24, 24, 16)
    assert occ[enc.index_of([0.6, -0.3, 0.4])]  # the centre cell
    for corner in ([0.74, -0.39, 0.64], [0.46, -0.21, 0.16]):
        assert occ[enc.index_of(corner)]
    for far in ([-0.6, 0.5, 0.4], [0.6, -0.3, 1.3], [1.4, 1.4, 0.0]):
        assert not occ[enc.index_of(far)]
    # every marked cell lies within the threshold of the box, and every cell that close is marked
    centres = enc.cell_centres()
    local = np.abs(centres - np.array([0.6, -0.3, 0.4])) - np.array([0.15, 0.1, 0.25])
    dist_ = np.linalg.norm(np.maximum(local, 0), axis=-1)
    assert np.array_equal(occ, dist_ <= enc.threshold_m)
    assert 10 < occ.sum() < 200
    assert not enc.occupancy(Scene()).any()


@pytest.mark.parametrize("kind", ["box", "sphere", "cylinder", "capsule"])
def test_voxels_agree_with_coal_distances_for_rotated_primitives(kind):
    import coal

    enc = VoxelEncoder(GridConfig(shape=(16, 16, 12)))
    q = np.array([0.3, -0.5, 0.2, 0.8])
    pose = (0.4, 0.5, 0.6, *(q / np.linalg.norm(q)))
    ob = {"box": Obstacle("box", pose, size=(0.5, 0.2, 0.3)), "sphere": Obstacle("sphere", pose, radius=0.25),
          "cylinder": Obstacle("cylinder", pose, radius=0.15, length=0.7),
          "capsule": Obstacle("capsule", pose, radius=0.12, length=0.6)}[kind]
    geom = {"box": lambda: coal.Box(*ob.size), "sphere": lambda: coal.Sphere(ob.radius),
            "cylinder": lambda: coal.Cylinder(ob.radius, ob.length), "capsule": lambda: coal.Capsule(ob.radius, ob.length)}[kind]()
    d = _coal_reference(enc, geom, pose)
    occ = enc.occupancy(Scene((ob,)))
    thr = enc.threshold_m
    assert occ[d < thr - 1e-6].all(), "a cell within the threshold is not marked"
    assert not occ[d > thr + 1e-6].any(), "a cell beyond the threshold is marked"
    assert occ.sum() > 5


def test_voxels_include_the_other_arm(robot):
    enc = VoxelEncoder(GridConfig(), robot)
    base = (1.2, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
    q = (0.0, -1.2, 1.0, -1.4, -1.57, 0.0)
    with_arm = enc.occupancy(Scene((), (OtherArm(base, q),)))
    assert with_arm.sum() > 10
    # the other arm's elbow and tool0, in our base frame, are marked
    poses = robot.link_poses(np.array(q))
    for jid in (3, 6):
        p = (pose_to_se3(base) * poses[jid]).translation
        if np.all((p > enc.lower) & (p < enc.upper)):
            assert with_arm[enc.index_of(p)]
    # its base column is marked; our own base region is not
    assert with_arm[enc.index_of([1.2, 0.0, 0.05])] and not with_arm[enc.index_of([-1.0, -1.0, 1.0])]


def test_voxel_encoding_time_is_measured_not_asserted(robot):
    from pls_planner.lab.data.scene_families import bench_scene

    enc = VoxelEncoder(GridConfig(), robot)
    scene = bench_scene()
    enc.occupancy(scene)
    t0 = time.perf_counter()
    for _ in range(50):
        enc.occupancy(scene)
    log.info("voxel encoding of the benchmark scene: %.3f ms", (time.perf_counter() - t0) / 50 * 1e3)


# -- distributions and calibration -----------------------------------------------------------------
def test_nll_and_quantiles_match_scipy():
    from scipy import stats

    t = torch.tensor([[0.01, 0.02, 0.25]], dtype=torch.float64)
    cens = torch.tensor([[False, False, True]])
    mu, sd = torch.tensor([0.02], dtype=torch.float64), torch.tensor([0.01], dtype=torch.float64)
    got = dist.nll(t, cens, mu, sd, "normal").numpy()[0]
    want = [-stats.norm.logpdf(0.01, 0.02, 0.01), -stats.norm.logpdf(0.02, 0.02, 0.01), -stats.norm.logsf(0.25, 0.02, 0.01)]
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
    lmu, lsd = torch.tensor([-4.0], dtype=torch.float64), torch.tensor([0.5], dtype=torch.float64)
    got = dist.nll(t, cens, lmu, lsd, "lognormal").numpy()[0]
    ln = stats.lognorm(0.5, scale=math.exp(-4.0))
    np.testing.assert_allclose(got, [-ln.logpdf(0.01), -ln.logpdf(0.02), -ln.logsf(0.25)], rtol=1e-9)
    for c in (0.5, 0.95, 0.99):
        assert dist.quantile(np.array([0.02]), np.array([0.01]), c, "normal")[0] == pytest.approx(stats.norm.ppf(c, 0.02, 0.01))
        assert dist.quantile(np.array([-4.0]), np.array([0.5]), c, "lognormal")[0] == pytest.approx(ln.ppf(c))
    assert dist.quantile(np.array([-1.0]), np.array([0.1]), 0.95, "normal")[0] == 0.0  # clipped at 0
    with pytest.raises(ConfigError):
        dist.z_of(1.0)


def test_instance_loss_is_nll_plus_parameter_mse():
    v = torch.tensor([[1.0, 2.0, 3.0]])
    mask = torch.tensor([[True, True, False]])
    cens = torch.zeros_like(mask)
    mu, sd = torch.tensor([1.5]), torch.tensor([1.0])
    theta = torch.as_tensor(dist.empirical_params(v.numpy(), mask.numpy(), "normal"), dtype=torch.float32)
    np.testing.assert_allclose(theta.numpy(), [[1.5, 0.5]])
    loss, nll = dist.instance_loss(v, cens, mask, mu, sd, theta, 1.0, "normal", 2.0)
    expected_nll = np.mean([0.5 * 0.25 + 0.5 * math.log(2 * math.pi)] * 2)
    assert float(nll) == pytest.approx(expected_nll, rel=1e-6)
    assert float(loss) == pytest.approx(expected_nll + 2.0 * 0.25, rel=1e-6)


def test_conformal_correction_fixes_an_overconfident_estimate():
    rng = np.random.default_rng(0)
    # truth: N(0, 2^2); the "model" says N(0, 1): raw coverage of its 95 % quantile is Phi(0.82) ~ 0.79
    val = rng.normal(0, 2, (2000, 5))
    test = rng.normal(0, 2, (2000, 5))
    mask = np.ones_like(val, dtype=bool)
    cens = np.zeros_like(mask)
    mu, sd = np.zeros(2000), np.ones(2000)
    levels = (0.5, 0.9, 0.95, 0.99)
    corr = ConformalCorrection.fit({"time_normal": dist.standardized_scores(val, cens, mask, mu, sd, "normal")}, levels)
    raw = coverage(test, cens, mask, mu + dist.z_of(0.95) * sd)
    fixed = coverage(test, cens, mask, mu + corr.z_for("time", "normal", 0.95) * sd)
    assert abs(raw - 0.79) < 0.02 and abs(fixed - 0.95) < 0.01
    assert corr.z_for("time", "normal", 0.925) == pytest.approx(0.5 * (corr.z["time_normal"][1] + corr.z["time_normal"][2]))
    back = ConformalCorrection.from_json(json.loads(json.dumps(corr.to_json())))
    assert back.z_for("time", "normal", 0.95) == pytest.approx(corr.z_for("time", "normal", 0.95), abs=1e-5)
    with pytest.raises(ConfigError):
        corr.z_for("time", "normal", 0.999)
    # censored runs count as misses and as +inf scores
    assert conformal_quantile(np.array([0.0, 1.0, np.inf]), 0.9) == math.inf
    assert coverage(np.array([[0.1, 0.1]]), np.array([[False, True]]), np.ones((1, 2), bool), np.array([1.0])) == 0.5


# -- the networks ------------------------------------------------------------------------------------
def _tiny_batch(cfg: LearningConfig, b: int = 5):
    g = torch.Generator().manual_seed(0)
    vox = (torch.rand(b, *cfg.grid.shape, generator=g) < 0.1).float()
    q = lambda: (torch.rand(b, 6, generator=g) - 0.5) * 8  # noqa: E731
    runs = torch.rand(b, 4, generator=g) * 0.05 + 1e-3
    cens = torch.zeros(b, 4, dtype=torch.bool)
    cens[0, 0] = True
    mask = torch.ones(b, 4, dtype=torch.bool)
    tg = {}
    for quantity, values in (("time", runs), ("checks", runs * 1e4)):
        tg[quantity] = {"values": values, "censored": cens, "mask": mask}
        for family in dist.FAMILIES:
            tg[quantity][f"theta_{family}"] = torch.as_tensor(dist.empirical_params(values.numpy(), mask.numpy(), family),
                                                              dtype=torch.float32)
    return vox, q(), q(), q(), tg


def test_estimator_gradient_does_not_reach_the_encoder(robot):
    cfg = tiny_config()
    net = PLSNet(cfg, robot)
    vox, a, b, x, tg = _tiny_batch(cfg)
    emb = net.env(vox)
    net.zero_grad()
    net.head_losses(emb, a, b, tg)["loss"].backward()
    env_grads = [p.grad for p in net.env.parameters()]
    assert all(g is None or float(g.abs().max()) == 0.0 for g in env_grads)
    assert all(p.grad is not None and float(p.grad.abs().sum()) > 0 for p in net.heads.parameters() if p.dim() > 1)
    # control: the CVAE loss does train the encoder (so the assertion above can fail)
    net.zero_grad()
    net.cvae_loss(net.env(vox), a, b, x)["loss"].backward()
    assert any(p.grad is not None and float(p.grad.abs().max()) > 0 for p in net.env.parameters())
    assert all(p.grad is None for p in net.heads.parameters())


def test_cvae_loss_terms(robot):
    cfg = tiny_config(loss={"alpha": 0.3, "beta": 0.7})
    net = PLSNet(cfg, robot)
    vox, a, b, x, _ = _tiny_batch(cfg)
    with torch.no_grad():
        out = net.cvae_loss(net.env(vox), a, b, x, sample=False)
    assert float(out["loss"]) == pytest.approx(float(out["recon"] + 0.7 * out["kl"]), rel=1e-5)
    assert float(out["recon"]) == pytest.approx(float(0.3 * out["fk"] + 0.7 * out["joint"]), rel=1e-5)
    assert out["x_hat"].shape == (5, 6) and float(out["kl"]) >= 0
    err = net.recon_error(x, x)
    assert float(err["recon"].abs().max()) == 0.0


# -- training, model file, inference ---------------------------------------------------------------
def test_train_writes_metrics_curves_and_a_loadable_model(trained, tiny_ds):
    r, seconds = trained
    assert seconds < 60, f"tiny training took {seconds:.1f} s"
    d = r.model_dir
    for name in ("metrics.csv", "loss_curves.png", "weights.pt", "model.json", "checkpoint.pt"):
        assert (d / name).is_file(), name
    assert (d / "loss_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = (d / "metrics.csv").read_text().strip().splitlines()
    assert rows[0].startswith("stage,epoch") and len(rows) == 1 + 2 + 2
    meta = json.loads((d / "model.json").read_text())
    assert meta["robot"]["name"] == "ur10e" and len(meta["robot"]["urdf_sha256"]) == 64
    assert meta["grid"]["shape"] == [24, 24, 16] and meta["pe_levels"] == 2
    assert meta["config"]["train"]["epochs"] == 2
    est = meta["metrics"]["test"]["estimators"]
    assert set(est) == {"time_normal", "time_lognormal", "checks_normal", "checks_lognormal"}
    for e in est.values():
        assert 0 <= e["coverage_raw"] <= 1 and 0 <= e["coverage_conformal"] <= 1
    assert meta["training"]["splits"]["train"]["requests"] >= 1


def test_training_data_concatenates_several_datasets(tiny_ds, tmp_path, robot):
    """Two dataset directories (different runs per label and time limits) read as one: request
    indices offset, runs padded with mask False, each censored run at its own dataset's limit."""
    from pls_planner.lab.training.data import load_splits

    other = tmp_path / "other"
    ds.generate(other, 3, ds.DatasetConfig(**{**TINY_DATASET, "seed": 4, "runs": 2, "label_time_limit_s": 0.2}),
                load_config(None), workers=1, progress=False)
    cfg = tiny_config()
    enc = VoxelEncoder(cfg.grid, robot.copy())
    a, b = load_splits(tiny_ds, cfg, enc), load_splits(other, cfg, enc)
    both = load_splits([tiny_ds, other], cfg, enc)
    for split in ("train", "val", "test"):
        x, y, xy = a[split], b[split], both[split]
        assert xy.n_requests == x.n_requests + y.n_requests
        assert xy.n_pairs == x.n_pairs + y.n_pairs and xy.n_targets == x.n_targets + y.n_targets
        assert xy.times.shape[1] == 3
        if y.n_pairs:
            tail = slice(x.n_pairs, None)
            assert bool((xy.lab_req[tail] >= x.n_requests).all())
            assert not bool(xy.mask[tail, 2].any())  # the 2-run dataset padded
            assert torch.equal(xy.times[tail, :2], y.times)
        if y.n_targets:
            assert bool((xy.sg_req[x.n_targets:] >= x.n_requests).all())
    with pytest.raises(ConfigError, match="twice"):
        load_splits([tiny_ds, tiny_ds], cfg, enc)
    first = load_splits(f"{tiny_ds}:1", cfg, enc)  # DIR:N reads the first N shards (3 requests)
    assert sum(s.n_requests for s in first.values()) == 3
    with pytest.raises(ConfigError, match="shards asked for"):
        load_splits(f"{tiny_ds}:99", cfg, enc)


def _as_proposal_dir(src: Path, out: Path) -> Path:
    """The tiny dataset rewritten as a proposal-label directory: each request gets two reference
    paths (its waypoints, and the same shifted by 0.1 rad), each label the proposal columns."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from pls_planner.lab.data import proposal_dataset as pd

    req, lab = ds.read_dataset(src)
    rows = req.to_pylist()
    for r in rows:
        path = [r["start"], *r["waypoints"], r["goal"]]
        r["references"] = [path, [path[0], *[[v + 0.1 for v in w] for w in path[1:-1]], path[-1]]]
    labels = [{**r, "source": "line", "line_free": False, "weight": 1.0} for r in lab.to_pylist()]
    out.mkdir()
    paths = [out / f"shard-00000.{t}.parquet" for t in ("requests", "labels")]
    pq.write_table(pa.Table.from_pylist(rows, schema=pd.PROPOSAL_REQUEST_SCHEMA), paths[0])
    pq.write_table(pa.Table.from_pylist(labels, schema=pd.PROPOSAL_LABEL_SCHEMA), paths[1])
    manifest = {"schema_version": pd.SCHEMA_VERSION, "format": "pls-proposal-labels",
                "config": {"label_time_limit_s": 0.3},
                "shards": {"0": {"requests": len(rows), "labels": len(labels),
                                 "files": {p.name: ds.file_sha256(p) for p in paths}}}}
    (out / "manifest.json").write_text(json.dumps(manifest))
    return out


def test_training_data_reads_a_proposal_label_directory(tiny_ds, tmp_path, robot):
    """A proposal-label directory: its CVAE targets are every inner waypoint of every reference
    path (no time filter), in both directions; its labels are censored at its own limit."""
    import pyarrow.compute as pc

    from pls_planner.lab.training.data import label_time_limit, load_splits

    prop = _as_proposal_dir(tiny_ds, tmp_path / "prop")
    assert label_time_limit(prop) == 0.3
    cfg = tiny_config(train={"subgoal_max_time_s": 1e-9})  # the dataset's waypoints would all fail this filter
    enc = VoxelEncoder(cfg.grid, robot.copy())
    plain, props = load_splits(tiny_ds, cfg, enc), load_splits(prop, cfg, enc)
    req, _ = ds.read_dataset(tiny_ds)
    n_wp = {s: 0 for s in props}
    for r in req.to_pylist():
        n_wp[r["split"]] += 2 * len(r["waypoints"])
    for s, d in props.items():
        assert plain[s].n_targets == 0 and d.n_pairs == plain[s].n_pairs
        assert d.n_targets == n_wp[s] and torch.equal(d.rev_x, d.sg_x)
        assert not bool((d.censored & (d.times != 0.3)).any())
    tr = props["train"]
    if tr.n_targets:
        first = req.filter(pc.equal(req["split"], "train")).to_pylist()[0]
        k = len(first["waypoints"])
        assert np.allclose(tr.sg_x[:k].numpy(), first["waypoints"], atol=1e-6)
        assert np.allclose(tr.sg_x[k:2 * k].numpy(), np.asarray(first["waypoints"]) + 0.1, atol=1e-6)


def test_model_samples_and_t95(model, tiny_ds):
    req, _ = ds.read_dataset(tiny_ds)
    row = req.to_pylist()[0]
    scene = ds.scene_of(row)
    emb = model.encode(scene)
    assert emb.shape == (8,) and emb.dtype == np.float32
    start, goal = np.array(row["start"]), np.array(row["goal"])
    cand = model.sample(emb, start, goal, 32, rng=0)
    assert cand.shape == (32, 6) and np.all(cand >= model.lower) and np.all(cand <= model.upper)
    np.testing.assert_array_equal(cand, model.sample(emb, start, goal, 32, rng=0))  # seeded
    assert not np.array_equal(cand, model.sample(emb, start, goal, 32, rng=1))
    for family in ("normal", "lognormal"):
        for conformal in (True, False):
            t = model.t95(emb, start, cand, dist=family, conformal=conformal)
            assert t.shape == (32,) and np.all(np.isfinite(t)) and np.all(t >= 0)
            if family == "lognormal":
                assert np.all(t > 0)
        c = model.checks95(emb, np.repeat(start[None], 32, 0), cand, dist=family)
        assert c.shape == (32,) and np.all(np.isfinite(c))
    assert np.all(model.t95(emb, start, cand, confidence=0.99, conformal=False)
                  > model.t95(emb, start, cand, confidence=0.5, conformal=False))
    p = model.propose(emb, start, goal, 16, rng=3)
    assert p.candidates.shape == (16, 6) and p.t_from_start.shape == p.t_to_goal.shape == (16,)
    np.testing.assert_allclose(p.t_from_start, model.t95(emb, start, p.candidates), rtol=1e-5)
    np.testing.assert_allclose(p.t_to_goal, model.t95(emb, goal, p.candidates), rtol=1e-5)
    with pytest.raises(ShapeError):
        model.t95(emb, start, np.zeros((3, 5)))
    with pytest.raises(ShapeError):
        model.sample(emb[:4], start, goal, 3)


def test_train_resumes_from_its_checkpoint(trained, tiny_ds, tmp_path):
    from pls_planner.lab.training.train import train

    src = trained[0].model_dir
    out = tmp_path / "resume"
    shutil.copytree(src, out)
    r = train(tiny_config(train={"epochs": 3, "head_epochs": 3}), tiny_ds, out)
    assert (r.cvae_epochs, r.head_epochs) == (3, 3)
    stages = [line.split(",")[0] for line in (out / "metrics.csv").read_text().strip().splitlines()[1:]]
    assert stages.count("cvae") == 3 and stages.count("heads") == 3  # stage 2 restarted on the new encoder
    # other estimator settings: stage 1 is kept, stage 2 alone is redone
    r2 = train(tiny_config(train={"epochs": 3, "head_epochs": 2}, model={"head_hidden": [12]}), tiny_ds, out)
    assert (r2.cvae_epochs, r2.head_epochs) == (3, 2)
    stages = [line.split(",")[0] for line in (out / "metrics.csv").read_text().strip().splitlines()[1:]]
    assert stages.count("cvae") == 3 and stages.count("heads") == 2
    assert json.loads((out / "model.json").read_text())["config"]["model"]["head_hidden"] == [12]
    with pytest.raises(ConfigError, match="another learning config"):
        train(tiny_config(model={"latent_dim": 4}), tiny_ds, out)


def test_loader_errors(trained, tmp_path, robot):
    from pls_planner.learning.inference import SubgoalModel

    src = trained[0].model_dir
    with pytest.raises(ModelFileError, match="no such model directory"):
        SubgoalModel.load(tmp_path / "nope")
    d = _copy_model(src, tmp_path / "no_weights")
    (d / "weights.pt").unlink()
    with pytest.raises(ModelFileError, match="weights.pt is missing"):
        SubgoalModel.load(d)
    d = _copy_model(src, tmp_path / "no_json")
    (d / "model.json").unlink()
    with pytest.raises(ModelFileError, match="model.json is missing"):
        SubgoalModel.load(d)
    d = _copy_model(src, tmp_path / "truncated")
    w = (d / "weights.pt").read_bytes()
    (d / "weights.pt").write_bytes(w[: len(w) // 2])
    with pytest.raises(ModelFileError, match="corrupt or truncated"):
        SubgoalModel.load(d)
    # truncated weights without a recorded checksum: torch.load itself fails, still a ModelFileError
    meta = json.loads((d / "model.json").read_text())
    meta["weights"]["sha256"] = ""
    (d / "model.json").write_text(json.dumps(meta))
    with pytest.raises(ModelFileError, match="cannot read weights.pt"):
        SubgoalModel.load(d)
    d = _copy_model(src, tmp_path / "bad_json")
    (d / "model.json").write_text((src / "model.json").read_text()[:100])
    with pytest.raises(ModelFileError, match="not valid JSON"):
        SubgoalModel.load(d)

    def edited(name: str, fn) -> Path:
        d = _copy_model(src, tmp_path / name)
        meta = json.loads((d / "model.json").read_text())
        fn(meta)
        (d / "model.json").write_text(json.dumps(meta))
        return d

    with pytest.raises(ModelFileError, match="format version"):
        SubgoalModel.load(edited("version", lambda m: m.update(format_version=99)))
    with pytest.raises(ModelFileError, match="trained for robot 'ur5e'"):
        SubgoalModel.load(edited("robot", lambda m: m["robot"].update(name="ur5e")))
    with pytest.raises(ModelFileError, match="shapes"):
        SubgoalModel.load(edited("shapes", lambda m: m["weights"]["shapes"].update({"cvae.decoder.0.weight": [3, 3]})))
    with pytest.raises(ModelFileError, match="shapes"):  # another architecture than the weights hold
        SubgoalModel.load(edited("arch", lambda m: m["config"]["model"].update(latent_dim=5)))
    # another robot: the same name, other kinematics
    urdf = (ROOT / "urdf" / "ur10e.urdf").read_text()
    other = tmp_path / "other.urdf"
    other.write_text(urdf.replace('xyz="-0.6127 0 0"', 'xyz="-0.5 0 0"', 1))
    assert other.read_text() != urdf
    with pytest.raises(ModelFileError, match="kinematic chain"):
        SubgoalModel.load(src, robot=Robot(other))
    # the same robot under a tf_prefix loads
    assert SubgoalModel.load(src, robot=Robot(tf_prefix="right_")).embedding_dim == 8


def test_cli_train_and_bench_models(tiny_ds, tmp_path, capsys):
    from pls_planner.cli import main

    out = tmp_path / "cli_model"
    sets = ["model.latent_dim=2", "model.env_channels=[2,2,2]", "model.env_dim=4", "model.cvae_hidden=[8]",
            "model.head_hidden=[8]", "model.pe_levels=1", "train.epochs=1", "train.head_epochs=1",
            "train.progress=false"]
    argv = ["train", "--data", str(tiny_ds), "--out", str(out)]
    for s in sets:
        argv += ["--set", s]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "coverage@0.95" in text and (out / "model.json").is_file()
    assert "ONNX export" in text and (out / "onnx" / "manifest.json").is_file()  # what the node runs
    from pls_planner.learning.inference import SubgoalModel

    assert SubgoalModel.load(out).backend == "onnxruntime"
    assert main(["bench", "models", "--model", str(out), "--repeats", "3", "--candidates", "8"]) == 0
    text = capsys.readouterr().out
    assert "scene encoding" in text and "8 candidates" in text
    assert main(["train", "--data", str(tiny_ds), "--out", str(out), "--set", "train.bogus=1"]) == 2


def test_candidate_evaluation_measures_collision_free_and_planning_time(model, tiny_ds, robot):
    """``pls models evaluate``'s figures on the tiny model: fractions in [0, 1], the measured runs
    counted, and a sampler that only proposes a colliding configuration reads 0 collision-free."""
    from pls_planner.lab.training.candidates import evaluate_candidates

    cfg = load_config(None)
    r = evaluate_candidates(model, [tiny_ds], cfg, robot, split="train", requests=2, candidates=8, measured=1,
                            runs=2, progress=False)
    assert 1 <= r["requests"] <= 2 and set(r["samplers"]) == {"cvae", "straight", "box"}
    for m in r["samplers"].values():
        assert 0.0 <= m["collision_free"] <= 1.0
        assert m["selected_runs"] <= 2 * 2 and m["random_runs"] <= 2 * 2
    assert r["samplers"]["straight"]["collision_free"] > 0.0  # start and goal of a request are free

    from test_pls import _FoldedModel  # every candidate self-collides

    bad = evaluate_candidates(_FoldedModel(model), [tiny_ds], cfg, robot, split="train", requests=2, candidates=4,
                              measured=1, runs=1, samplers=("cvae",), progress=False)
    assert bad["samplers"]["cvae"]["collision_free"] == 0.0
    assert bad["samplers"]["cvae"]["selected_runs"] == 0
