"""Training of the geometry estimator (:mod:`.geometry`) on measured planning times.

Data: labelled pairs of one or more directories, either the dataset of :mod:`pls_planner.lab.data.dataset`
(path waypoints; weight ``dataset_weight``) or the proposal labels of
:mod:`pls_planner.lab.data.proposal_dataset` (the deployed proposals; each label's own ``weight``, which
down-weights pairs that solve as a straight line). Features are computed once per request scene
(the distance field is discarded after). Loss: the weighted mean over labels of the right-censored
log-normal negative log likelihood of their runs (a run that hit the label time limit counts as
P(T > limit)). Early stopping on the validation loss; then a split-conformal shift of the
standardized residuals on the validation runs (censored runs: +inf).
"""

from __future__ import annotations

import json
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import torch

from ..data.dataset import read_manifest
from ..data.proposal_dataset import FORMAT as PROPOSAL_FORMAT
from .data import data_dirs, shard_limits
from ...scene import parse_scene
from ...learning.geometry import (FINE_GRID, FORMAT, FORMAT_VERSION, WEIGHTS_NPZ, DistanceGrid, GeometryEstimator,
                        censored_lognormal_nll, numpy_arrays)

log = logging.getLogger(__name__)

LEVELS = [round(x, 3) for x in np.linspace(0.05, 0.99, 95)]


@dataclass
class PairData:
    feat: np.ndarray  # (N, F) float32
    log_t: np.ndarray  # (N, R) float32 (padded)
    solved: np.ndarray  # (N, R) bool
    mask: np.ndarray  # (N, R) bool
    log_limit: np.ndarray  # (N,) float32
    weight: np.ndarray  # (N,) float32
    request: np.ndarray  # (N,) int: request index (for within-request figures)
    proposal: np.ndarray  # (N,) bool: from a proposal-label directory (the deployed candidates)


def _read(d: Path, split: str, max_shards: int | None = None):
    m = read_manifest(d)
    if m.get("format") == PROPOSAL_FORMAT:
        from ..data.proposal_dataset import read_proposals

        req, lab = read_proposals(d, split, max_shards)
        return req, lab, float(m["config"]["label_time_limit_s"]), True
    from ..data.dataset import read_dataset

    req, lab = read_dataset(d, split, max_shards=max_shards)
    return req, lab, float(m["dataset_config"]["label_time_limit_s"]), False


def build_pairs(net: GeometryEstimator, dirs: Sequence[str | Path], split: str, robot, *,
                max_requests: Sequence[int | None] | None = None, dataset_weight: float = 0.5,
                seed: int = 0, exclude_families: Sequence[str] = ()) -> PairData:
    """The labelled pairs of ``split`` of every directory (``DIR`` or ``DIR:N``, its first N shards),
    without the requests of ``exclude_families`` (e.g. ``detour/pillar``: a family-level held-out split)."""
    grid = DistanceGrid(FINE_GRID, robot.copy())
    feats, lts, sol, msk, lim, wts, rq, prop = [], [], [], [], [], [], [], []
    rng = np.random.default_rng(seed)
    r_base = 0
    for di, (d, n_shards) in enumerate(zip(data_dirs(dirs), shard_limits(dirs))):
        req, lab, limit, proposals = _read(d, split, n_shards)
        if req.num_rows == 0:
            continue
        if exclude_families:
            req = req.filter(pc.invert(pc.is_in(req.column("family"), value_set=pa.array(list(exclude_families)))))
        ids = req.column("request_id").to_pylist()
        caps = list(max_requests or [])
        cap = caps[di] if di < len(caps) else None
        keep = set(ids) if cap is None or cap >= len(ids) else set(rng.choice(ids, size=cap, replace=False).tolist())
        scenes = {i: s for i, s in zip(ids, req.column("scene_json").to_pylist()) if i in keep}
        lab_ids = lab.column("request_id").to_pylist()
        order: dict[str, list[int]] = {}
        for k, i in enumerate(lab_ids):
            if i in scenes:
                order.setdefault(i, []).append(k)
        f_all = np.asarray(lab.column("from_q").to_pylist(), dtype=np.float32)
        t_all = np.asarray(lab.column("to_q").to_pylist(), dtype=np.float32)
        times = lab.column("times_s").to_pylist()
        succ = lab.column("success").to_pylist()
        w_all = np.asarray(lab.column("weight").to_pylist(), dtype=np.float32) if proposals else None
        for ri, (rid, rows) in enumerate(order.items()):
            field = torch.from_numpy(grid.field(parse_scene(rid, json.loads(scenes[rid]))))
            rows = np.asarray(rows)
            with torch.no_grad():
                feats.append(net.features(field, torch.from_numpy(f_all[rows]), torch.from_numpy(t_all[rows])).numpy())
            for k in rows:
                lt = np.full(8, 0.0, np.float32)
                s = np.zeros(8, bool)
                m = np.zeros(8, bool)
                n = min(8, len(times[k]))
                lt[:n] = np.log(np.maximum(np.asarray(times[k][:n], dtype=np.float32), 1e-5))
                s[:n] = succ[k][:n]
                m[:n] = True
                lts.append(lt)
                sol.append(s)
                msk.append(m)
            lim.append(np.full(len(rows), math.log(limit), np.float32))
            wts.append(w_all[rows] if w_all is not None else np.full(len(rows), dataset_weight, np.float32))
            rq.append(np.full(len(rows), r_base + ri))
            prop.append(np.full(len(rows), proposals))
        r_base += len(order)
    return PairData(np.concatenate(feats).astype(np.float32), np.stack(lts), np.stack(sol), np.stack(msk),
                    np.concatenate(lim), np.concatenate(wts).astype(np.float32), np.concatenate(rq),
                    np.concatenate(prop))


def _loss(net, feat, lt, sol, msk, lim, w):
    mu, sigma = net.head(feat)
    nll = censored_lognormal_nll(mu[:, None], sigma[:, None], lt, sol, lim[:, None])
    per = (nll * msk).sum(1) / msk.sum(1).clamp_min(1)
    return (per * w).sum() / w.sum().clamp_min(1e-9)


def train_geometry(train: PairData, val: PairData, net: GeometryEstimator, *, epochs: int = 60, batch: int = 1024,
                   lr: float = 1e-3, patience: int = 8, seed: int = 0) -> dict:
    torch.manual_seed(seed)
    ft = torch.from_numpy(train.feat)
    net.feat_loc.copy_(ft.mean(0))
    net.feat_scale.copy_(ft.std(0).clamp_min(1e-3))
    ok = train.solved & train.mask
    net.loc.fill_(float(train.log_t[ok].mean()))
    net.scale.fill_(float(train.log_t[ok].std()))
    tt = [torch.from_numpy(x) for x in (train.feat, train.log_t, train.solved, train.mask, train.log_limit, train.weight)]
    vt = [torch.from_numpy(x) for x in (val.feat, val.log_t, val.solved, val.mask, val.log_limit, val.weight)]
    opt = torch.optim.Adam(net.mlp.parameters(), lr=lr, weight_decay=1e-5)
    best, best_state, bad, history = math.inf, None, 0, []
    n = len(train.feat)
    t0 = time.perf_counter()
    for ep in range(epochs):
        net.train()
        perm = torch.randperm(n)
        tot = 0.0
        for i in range(0, n, batch):
            idx = perm[i:i + batch]
            loss = _loss(net, *(x[idx] for x in tt))
            opt.zero_grad()
            loss.backward()
            opt.step()
            tot += float(loss.detach()) * len(idx)
        net.eval()
        with torch.no_grad():
            vl = float(_loss(net, *vt))
        history.append({"epoch": ep, "train": tot / n, "val": vl})
        if vl < best - 1e-4:
            best, bad = vl, 0
            best_state = {k: v.clone() for k, v in net.state_dict().items()}
        else:
            bad += 1
            if bad >= patience:
                break
    net.load_state_dict(best_state)
    net.eval()
    return {"epochs": len(history), "best_val_nll": best, "seconds": round(time.perf_counter() - t0, 1),
            "history": history}


CALIBRATE_ON = ("all", "proposals")


def calibrate(net: GeometryEstimator, val: PairData, on: str = "all") -> dict:
    """Split-conformal quantiles of the standardized residuals of the validation runs (``on``:
    "all" of them, or only the proposal labels', the candidates deployed PLS produces)."""
    if on not in CALIBRATE_ON:
        raise ValueError(f"calibrate on: one of {CALIBRATE_ON}, got {on!r}")
    rows = val.proposal if on == "proposals" else np.ones(len(val.feat), bool)
    if not rows.any():
        raise ValueError("calibrate on proposals: no proposal-label validation pairs")
    with torch.no_grad():
        mu, sigma = net.head(torch.from_numpy(val.feat[rows]))
    s = (val.log_t[rows] - mu.numpy()[:, None]) / sigma.numpy()[:, None]
    s = np.where(val.solved[rows], s, np.inf)[val.mask[rows]]
    srt = np.sort(s)
    n = srt.size
    z = []
    for q in LEVELS:
        k = math.ceil((n + 1) * q)
        z.append(float(srt[k - 1]) if k <= n else math.inf)
    return {"levels": LEVELS, "z": [x if math.isfinite(x) else None for x in z], "runs": int(n), "on": on}


def save(out: str | Path, net: GeometryEstimator, architecture: dict, calibration: dict, training: dict,
         extra: dict) -> Path:
    o = Path(out)
    o.mkdir(parents=True, exist_ok=True)
    torch.save(net.state_dict(), o / "weights.pt")  # for retraining and the ONNX export
    np.savez(o / WEIGHTS_NPZ, **numpy_arrays(net))  # what the runtime loads
    meta = {"format": FORMAT, "format_version": FORMAT_VERSION, "architecture": architecture,
            "grid": {"lower_m": list(FINE_GRID.lower_m), "upper_m": list(FINE_GRID.upper_m), "shape": list(FINE_GRID.shape)},
            "calibration": calibration, "training": {k: v for k, v in training.items() if k != "history"}, **extra}
    (o / "model.json").write_text(json.dumps(meta, indent=1))
    (o / "history.json").write_text(json.dumps(training.get("history", []), indent=0))
    return o


def train_and_save(dirs: Sequence[str], out: str | Path, robot, *, max_requests: Sequence[int | None] | None = None,
        cvae_from: str | None = None, mixture: dict | None = None, epochs: int = 60, seed: int = 0,
        hidden: Sequence[int] = (256, 256), dataset_weight: float = 0.5, calibrate_on: str = "all",
        exclude_families: Sequence[str] = ()) -> dict:
    """Build the pairs of every directory (train and val splits), train, calibrate, save."""
    torch.manual_seed(seed)
    architecture = {"hidden": list(hidden), "sigma_min": 0.05}
    net = GeometryEstimator(robot, **architecture)
    t0 = time.perf_counter()
    tr = build_pairs(net, dirs, "train", robot, max_requests=max_requests, seed=seed, dataset_weight=dataset_weight,
                     exclude_families=exclude_families)
    va = build_pairs(net, dirs, "val", robot, max_requests=max_requests, seed=seed + 1,
                     dataset_weight=dataset_weight, exclude_families=exclude_families)
    t_feat = time.perf_counter() - t0
    log.info("pairs: %d train, %d val (features %.0f s)", len(tr.feat), len(va.feat), t_feat)
    res = train_geometry(tr, va, net, epochs=epochs, seed=seed)
    cal = calibrate(net, va, calibrate_on)
    extra = {"cvae_from": cvae_from, "mixture": mixture or ({"line": 0.34, "box": 0.33, "cvae": 0.33} if cvae_from
                                                            else {"line": 0.5, "box": 0.5}),
             "data": {"dirs": list(map(str, dirs)), "max_requests": list(max_requests or []),
                      "dataset_weight": dataset_weight, "exclude_families": list(exclude_families),
                      "proposal_requests": _proposal_requests(dirs),
                      "train_pairs": int(len(tr.feat)), "val_pairs": int(len(va.feat)),
                      "feature_seconds": round(t_feat, 1)}}
    save(out, net, architecture, cal, res, extra)
    return {**{k: v for k, v in res.items() if k != "history"}, "train_pairs": len(tr.feat), "val_pairs": len(va.feat),
            "z95": cal["z"][LEVELS.index(0.95)] if 0.95 in LEVELS else None}


def _proposal_requests(dirs: Sequence[str | Path]) -> dict:
    """Shards and requests read from each proposal-label directory (``DIR:N``: its first N)."""
    out = {}
    for d, n in zip(data_dirs(dirs), shard_limits(dirs)):
        m = read_manifest(d)
        if m.get("format") == PROPOSAL_FORMAT:
            keys = sorted(m["shards"], key=int)[:n]
            out[str(d)] = {"shards": len(keys), "requests": sum(m["shards"][k]["requests"] for k in keys)}
    return out
