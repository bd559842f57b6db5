"""Does the learned layer know more than a line and a distance? Held-out figures on hard problems
(``pls models evaluate --problems FILE``).

Per held-out problem (its scene, start and goal):

- a reference path (best of ``reference_runs`` BIT* runs, ``reference_time_limit_s`` each, full
  range), densified to ``waypoint_step_rad``; its inner points are the "true waypoints";
- ``cvae_nearest_waypoint_rad``: the mean over waypoints of the distance to the nearest of ``n``
  CVAE samples from the start (the model's CVAE; for the geometry model, its base model's);
  ``proposal_nearest_waypoint_rad``: the same for the model's deployed proposals (for the geometry
  model, its mixture); ``line_nearest_waypoint_rad``: the same for ``n`` evenly spaced points on
  the straight start-goal segment;
- ``env_swap_shift_rad``: the mean distance between CVAE samples with the same latent draws,
  conditioned on this scene's and on the next problem's environment encoding;
- ``active_latent_dims``: latent dimensions whose mean KL(q(z | x, c) || N(0, I)) over the
  waypoints exceeds 0.1;
- deployed candidates: ``measured`` collision-free candidates of the model's proposals, each
  planned ``runs`` times from the start with the deployed range shaping and ``time_limit_s``;
  ``spearman_within_request``: Spearman's rho between the predicted t95 and the mean measured
  time (a failed run counts as ``time_limit_s``), per problem, averaged;
  ``spearman_median_within_request``: the same for the predicted median;
  ``spearman_distance_within_request``: the same for the joint-space distance;
  ``t95_coverage_deployed``: the fraction of those runs that finish within the predicted t95 (a
  failed run is not covered);
- how well the measurement itself ranks (``runs`` >= 2): ``spearman_retest_within_request`` is
  Spearman's rho between the mean time of the even-numbered runs and of the odd-numbered runs of
  the same candidates, per problem, averaged; ``spearman_ceiling_within_request`` is
  sqrt(2r / (1 + r)) of it (Spearman-Brown for the mean of all runs): about the best rho any
  predictor can reach against a measured mean this noisy.
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import numpy as np

from ...collision import CollisionWorld
from ...config import PlsConfig
from ...planning import densify, plan


def _cvae_of(model):
    """The SubgoalModel whose CVAE the model's samples come from (None: no CVAE)."""
    from ...learning.inference import SubgoalModel

    if isinstance(model, SubgoalModel):
        return model
    return getattr(model, "base", None)


def _plsnet(sm):
    """The torch PLSNet behind a SubgoalModel (its latent encoder is not in the ONNX export):
    the loaded one when it runs in torch, else loaded from the model's weights.pt."""
    n = sm.net
    for cand in (n, getattr(n, "net", None)):
        if cand is not None and hasattr(cand, "cvae"):
            return cand
    from ...learning.inference import SubgoalModel

    return SubgoalModel.load(sm.path, sm.robot, backend="torch").net.net


def _spearman(a: np.ndarray, b: np.ndarray) -> float:
    from scipy.stats import spearmanr

    if len(a) < 3 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return math.nan
    return float(spearmanr(a, b).statistic)


def _cvae_samples(sm, net, emb, start, goal, z) -> np.ndarray:
    import torch

    with torch.inference_mode():
        x = net.sample(torch.from_numpy(np.asarray(emb, np.float32))[None],
                          torch.from_numpy(np.asarray(start, np.float32))[None],
                          torch.from_numpy(np.asarray(goal, np.float32))[None], torch.from_numpy(z))
    return np.clip(x.numpy().astype(float), sm.lower, sm.upper)


def _kl_per_dim(net, emb, start, goal, xs) -> np.ndarray:
    import torch

    n = len(xs)
    with torch.inference_mode():
        e = torch.from_numpy(np.asarray(emb, np.float32))[None].expand(n, -1)
        s = torch.from_numpy(np.asarray(start, np.float32))[None].expand(n, -1)
        g = torch.from_numpy(np.asarray(goal, np.float32))[None].expand(n, -1)
        mu, logvar = net.cvae.encode(torch.from_numpy(np.asarray(xs, np.float32)), net.condition(e, s, g))
        kl = -0.5 * (1 + logvar - mu * mu - logvar.exp())
    return kl.numpy().astype(float)  # (n, latent)


def evaluate_model(model: Any, problems: Sequence, cfg: PlsConfig, robot: Any, *, n: int = 64, measured: int = 8,
                   runs: int = 3, time_limit_s: float = 0.25, reference_time_limit_s: float = 2.0,
                   reference_runs: int = 1, waypoint_step_rad: float = 0.6, seed: int = 0,
                   progress: bool = True) -> dict[str, Any]:
    p = cfg.pls
    rng = np.random.default_rng(seed)
    sm = _cvae_of(model)
    net = _plsnet(sm) if sm is not None else None
    shaping = cfg.range_shaping if cfg.range_shaping.enabled else None
    pcfg = cfg.planning
    embs = [model.encode(pr.scene) for pr in problems]
    base_embs = [sm.encode(pr.scene) for pr in problems] if sm is not None and sm is not model else embs
    near_cvae, near_prop, near_line, swap, kls = [], [], [], [], []
    rho, rho_50, rho_d, covered, retest = [], [], [], [], []
    it = range(len(problems))
    if progress:
        from tqdm import tqdm

        it = tqdm(it, desc="models", unit="problem")
    for i in it:
        pr = problems[i]
        world = CollisionWorld(robot, pr.scene, cfg.collision)
        s, g = np.asarray(pr.start, float), np.asarray(pr.goal, float)
        best = None
        for _ in range(reference_runs):
            r = plan(world, s, g, pcfg, planner=pcfg.reference_planner, time_limit_s=reference_time_limit_s)
            if r.solved and (best is None or r.path_length_rad < best.path_length_rad):
                best = r
        if best is not None:
            wps = densify(best.path, waypoint_step_rad)[1:-1]
            if len(wps):
                line = s + np.linspace(0.0, 1.0, n)[:, None] * (g - s)
                nearest = lambda q: float(np.mean(np.min(np.linalg.norm(wps[:, None] - q[None], axis=2), axis=1)))  # noqa: E731
                near_line.append(nearest(line))
                near_prop.append(nearest(model.sample(embs[i], s, g, n, rng)))
                if sm is not None:
                    z = rng.standard_normal((n, sm.latent_dim)).astype(np.float32)
                    near_cvae.append(nearest(_cvae_samples(sm, net, base_embs[i], s, g, z)))
                    kls.append(_kl_per_dim(net, base_embs[i], s, g, wps).mean(axis=0))
        if sm is not None and len(problems) > 1:
            z = rng.standard_normal((n, sm.latent_dim)).astype(np.float32)
            a = _cvae_samples(sm, net, base_embs[i], s, g, z)
            b = _cvae_samples(sm, net, base_embs[(i + 1) % len(problems)], s, g, z)
            swap.append(float(np.mean(np.linalg.norm(a - b, axis=1))))
        # deployed candidates: predicted t95 vs measured time
        cands = model.sample(embs[i], s, g, n, rng)
        ok = np.flatnonzero(world.valid_batch(cands))
        pick = rng.permutation(ok)[:measured]
        if len(pick) >= 3:
            c = cands[pick]
            t95 = model.t95(embs[i], np.repeat(s[None], len(c), 0), c, p.distribution, p.confidence, p.conformal)
            t50 = model.t95(embs[i], np.repeat(s[None], len(c), 0), c, p.distribution, 0.5, p.conformal)
            times = np.zeros((len(c), runs))
            for k, q in enumerate(c):
                for j in range(runs):
                    r = plan(world, s, q, pcfg, shaping=shaping, time_limit_s=time_limit_s)
                    times[k, j] = r.time_s if r.solved else time_limit_s
                    covered.append(bool(r.solved and r.time_s <= t95[k]))
            mean_t = times.mean(axis=1)
            rho.append(_spearman(t95, mean_t))
            rho_50.append(_spearman(t50, mean_t))
            rho_d.append(_spearman(np.linalg.norm(c - s, axis=1), mean_t))
            if runs >= 2:
                retest.append(_spearman(times[:, 0::2].mean(axis=1), times[:, 1::2].mean(axis=1)))

    def m(x):
        x = [v for v in x if v is not None and np.isfinite(v)]
        return float(np.mean(x)) if x else math.nan

    kl = np.mean(kls, axis=0) if kls else np.zeros(0)
    r_half = m(retest)
    ceiling = math.sqrt(2 * r_half / (1 + r_half)) if np.isfinite(r_half) and r_half > 0 else math.nan
    return {"problems": len(problems), "samples": n, "measured_per_problem": measured, "runs": runs,
            "time_limit_s": time_limit_s, "confidence": p.confidence, "range_shaping": bool(shaping),
            "cvae_nearest_waypoint_rad": m(near_cvae) if sm is not None else None,
            "proposal_nearest_waypoint_rad": m(near_prop),
            "line_nearest_waypoint_rad": m(near_line),
            "env_swap_shift_rad": m(swap) if sm is not None else None,
            "active_latent_dims": int(np.sum(kl > 0.1)) if sm is not None else None,
            "kl_per_latent_dim": [round(float(v), 4) for v in kl],
            "spearman_within_request": m(rho), "spearman_median_within_request": m(rho_50),
            "spearman_distance_within_request": m(rho_d),
            "spearman_retest_within_request": r_half, "spearman_ceiling_within_request": ceiling,
            "t95_coverage_deployed": float(np.mean(covered)) if covered else math.nan,
            "deployed_runs": len(covered)}


def format_model_metrics(r: dict[str, Any]) -> str:
    keys = ("cvae_nearest_waypoint_rad", "proposal_nearest_waypoint_rad", "line_nearest_waypoint_rad",
            "env_swap_shift_rad", "active_latent_dims", "spearman_within_request",
            "spearman_median_within_request", "spearman_distance_within_request", "spearman_retest_within_request",
            "spearman_ceiling_within_request", "t95_coverage_deployed")
    lines = [f"{r['problems']} held-out problems, {r['samples']} samples, {r['measured_per_problem']} measured "
             f"candidates x {r['runs']} runs ({r['time_limit_s']:g} s limit)"]
    for k in keys:
        v = r.get(k)
        lines.append(f"{k:34s} {'-' if v is None else (f'{v:.3f}' if isinstance(v, float) else v)}")
    return "\n".join(lines)
