"""Held-out metrics of a :class:`~.models.PLSNet` on a :class:`~.data.SplitData`.

CVAE (III-B): the loss terms with z = posterior mean; joint RMSE [rad] and mean FK-point error
[m] of that reconstruction; and, drawing ``n_samples`` prior samples per request, the mean
distance [rad] from each target waypoint to its nearest sample, next to the same figure for the
straight start-goal segment (a baseline the CVAE has to beat to be useful).

Estimators (III-C): mean NLL per run (natural units, censored runs by their log survival), the
coverage P(t <= t_q) before and after the conformal correction (:mod:`.calibration`), the
median predicted t_q, and the RMS error of log(predicted median) vs log(empirical median).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ...learning import distributions as dist
from ...learning.calibration import ConformalCorrection, coverage
from .data import SplitData
from ...learning.models import PLSNet


@torch.no_grad()
def embeddings(net: PLSNet, data: SplitData, chunk: int = 256) -> torch.Tensor:
    """(R, E) embedding of every request of ``data``."""
    out = [net.env(data.voxels[i:i + chunk].float()) for i in range(0, data.n_requests, chunk)]
    return torch.cat(out) if out else torch.zeros(0, net.env.fc.out_features)


def targets(data: SplitData) -> dict[str, dict[str, torch.Tensor]]:
    """Per quantity: values, censored, mask (P, N) and theta_<family> (P, 2) (III-C)."""
    out = {}
    for quantity, values in (("time", data.times), ("checks", data.checks)):
        v = values.numpy()
        m = data.mask.numpy()
        d = {"values": values, "censored": data.censored, "mask": data.mask}
        for family in dist.FAMILIES:
            d[f"theta_{family}"] = torch.as_tensor(dist.empirical_params(v, m, family), dtype=torch.float32)
        out[quantity] = d
    return out


@torch.no_grad()
def predict(net: PLSNet, data: SplitData, emb: torch.Tensor | None = None, chunk: int = 4096) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """(mu, sigma) (P,) of every head for every labelled pair."""
    emb = embeddings(net, data) if emb is None else emb
    res: dict[str, list] = {name: ([], []) for name in net.heads}
    for i in range(0, data.n_pairs, chunk):
        sl = slice(i, i + chunk)
        feat = net.head_features(emb[data.lab_req[sl]], data.lab_from[sl], data.lab_to[sl])
        for name, head in net.heads.items():
            mu, sigma = head(feat)
            res[name][0].append(mu.numpy())
            res[name][1].append(sigma.numpy())
    return {k: (np.concatenate(a) if a else np.zeros(0), np.concatenate(b) if b else np.zeros(0))
            for k, (a, b) in res.items()}


def scores(data: SplitData, pred: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, np.ndarray]:
    """Standardized residuals (P, N) of every run under every head (for the conformal fit)."""
    out = {}
    for name, (mu, sigma) in pred.items():
        quantity, family = name.split("_")
        values = (data.times if quantity == "time" else data.checks).numpy()
        out[name] = dist.standardized_scores(values, data.censored.numpy(), data.mask.numpy(), mu, sigma, family)
    return out


@torch.no_grad()
def head_metrics(net: PLSNet, data: SplitData, conformal: ConformalCorrection | None, level: float,
                 emb: torch.Tensor | None = None) -> dict[str, dict[str, float]]:
    pred = predict(net, data, emb)
    mask, cens = data.mask.numpy(), data.censored.numpy()
    out: dict[str, dict[str, float]] = {}
    for name, (mu, sigma) in pred.items():
        quantity, family = name.split("_")
        v_t = data.times if quantity == "time" else data.checks
        values = v_t.numpy()
        per_run = dist.nll(v_t, data.censored, torch.as_tensor(mu), torch.as_tensor(sigma), family).numpy()
        t_raw = dist.quantile(mu, sigma, level, family)
        m: dict[str, float] = {"nll_per_run": float(per_run[mask].mean()) if mask.any() else math.nan,
                               "coverage_raw": coverage(values, cens, mask, t_raw),
                               "median_tq_raw": float(np.median(t_raw)) if t_raw.size else math.nan}
        if conformal is not None:
            t_c = dist.quantile_from_z(mu, sigma, conformal.z_for(quantity, family, level), family)
            m["coverage_conformal"] = coverage(values, cens, mask, t_c)
            m["median_tq_conformal"] = float(np.median(t_c)) if t_c.size else math.nan
        pred_median = np.exp(mu) if family == "lognormal" else np.maximum(mu, 1e-9)
        emp_median = np.array([np.median(r[k]) for r, k in zip(values, mask)]) if values.size else np.zeros(0)
        ok = emp_median > 0
        m["log_rmse_median"] = float(np.sqrt(np.mean((np.log(pred_median[ok]) - np.log(emp_median[ok])) ** 2))) \
            if ok.any() else math.nan
        out[name] = m
    return out


@torch.no_grad()
def cvae_metrics(net: PLSNet, data: SplitData, n_samples: int = 32, seed: int = 0,
                 emb: torch.Tensor | None = None) -> dict[str, float]:
    if data.n_targets == 0:
        return {"targets": 0}
    emb = embeddings(net, data) if emb is None else emb
    r = data.sg_req
    loss = net.cvae_loss(emb[r], data.starts[r], data.goals[r], data.sg_x, sample=False)
    x_hat = loss["x_hat"]
    pts = net.fk(data.sg_x), net.fk(x_hat)
    out = {"targets": int(data.n_targets), "loss": float(loss["loss"]), "recon": float(loss["recon"]),
           "kl": float(loss["kl"]), "recon_fk_m2": float(loss["fk"]), "recon_joint": float(loss["joint"]),
           "recon_joint_rmse_rad": float(torch.sqrt(((data.sg_x - x_hat) ** 2).mean())),
           "recon_fk_point_err_m": float((pts[0] - pts[1]).norm(dim=2).mean())}
    gen = torch.Generator().manual_seed(seed)
    nearest, line = [], []
    for i in torch.unique(r).tolist():
        xs = data.sg_x[r == i]
        z = torch.randn(n_samples, net.cvae.latent_dim, generator=gen)
        cand = net.sample(emb[i:i + 1], data.starts[i:i + 1], data.goals[i:i + 1], z)
        nearest.append(torch.cdist(xs, cand).min(dim=1).values)
        a, b = data.starts[i], data.goals[i]
        t = (((xs - a) @ (b - a)) / ((b - a) @ (b - a)).clamp_min(1e-9)).clamp(0, 1)
        line.append((xs - (a + t[:, None] * (b - a))).norm(dim=1))
    out[f"nearest_of_{n_samples}_samples_rad"] = float(torch.cat(nearest).mean())
    out["straight_line_nearest_rad"] = float(torch.cat(line).mean())
    return out
