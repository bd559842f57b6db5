"""``train(cfg, data_dir, out_dir)``: the one path from a dataset to a shipped model directory.

What is trained on what (paper III-B, III-C, Fig. 2):

- the CVAE and the environment encoder on the waypoints whose start -> waypoint runs pass the
  time filter (``train.subgoal_time_quantile`` of the runs <= ``train.subgoal_max_time_s``,
  failures = +inf; default: the 95th percentile <= 0.05 s), conditioned on (scene, start, goal);
- the four estimator heads (time and checks, normal and log-normal) on every labelled pair of
  kinds start, goal and sub, on the *detached* embedding; with probability 1/2 a pair's from and
  to are swapped (RRTConnect grows trees from both ends, so a pair's time does not depend on its
  direction). Both losses are summed; the heads share no weights with the CVAE, so Adam
  treats them independently.

Each epoch (one pass over the larger of the two training sets, the other cycled): validation
loss (deterministic: z = posterior mean), a row in ``metrics.csv``, ``loss_curves.png``, and
``checkpoint.pt`` (weights, optimizer, RNG states, history). A rerun with the same out_dir and
architecture resumes from it. Early stopping on the validation loss (CVAE + heads) keeps the best
epoch's weights. Then: the split-conformal correction on the validation split, held-out metrics
on test, and ``weights.pt`` + ``model.json`` (:mod:`.model_file`).

Voxel grids are computed once per request (:mod:`.data`); embeddings are computed once per
distinct request of a batch.
"""

from __future__ import annotations

import csv
import dataclasses
import json
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..errors import ConfigError
from .calibration import ConformalCorrection
from .config import LearningConfig
from .data import SplitData, load_splits
from .encoding import VoxelEncoder
from .evaluate import cvae_metrics, embeddings, head_metrics, predict, scores, targets
from .model_file import save_model
from .models import PLSNet

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
CURVES = "loss_curves.png"
CHECKPOINT_VERSION = 1
# config fields a resumed run may change
_RESUMABLE_CHANGES = {"epochs", "patience", "time_budget_s", "threads", "progress"}


@dataclass(frozen=True)
class TrainResult:
    model_dir: Path
    epochs_run: int
    best_epoch: int
    stopped: str  # "early_stopping" | "max_epochs" | "time_budget" | "already_finished"
    metrics: dict[str, Any]


def _resume_key(cfg: LearningConfig) -> dict[str, Any]:
    d = cfg.to_dict()
    d["train"] = {k: v for k, v in d["train"].items() if k not in _RESUMABLE_CHANGES}
    return d


def _set_normalization(net: PLSNet, tg: dict[str, dict[str, torch.Tensor]]) -> None:
    for name, head in net.heads.items():
        quantity, family = name.split("_")
        theta = tg[quantity][f"theta_{family}"][:, 0].double()
        loc = float(theta.mean()) if theta.numel() else 0.0
        scale = float(theta.std()) if theta.numel() > 1 else 1.0
        head.set_normalization(loc, scale if math.isfinite(scale) and scale > 0 else 1.0)


def _batch_targets(tg: dict[str, dict[str, torch.Tensor]], idx: torch.Tensor) -> dict[str, dict[str, torch.Tensor]]:
    return {q: {k: v[idx] for k, v in d.items()} for q, d in tg.items()}


def _embed(net: PLSNet, data: SplitData, req: torch.Tensor) -> torch.Tensor:
    """Embedding per row of ``req``, the encoder run once per distinct request."""
    uniq, inv = torch.unique(req, return_inverse=True)
    return net.env(data.voxels[uniq].float())[inv]


def _val_losses(net: PLSNet, data: SplitData, tg) -> dict[str, float]:
    net.eval()
    with torch.no_grad():
        emb = embeddings(net, data)
        out: dict[str, float] = {}
        if data.n_targets:
            r = data.sg_req
            c = net.cvae_loss(emb[r], data.starts[r], data.goals[r], data.sg_x, sample=False)
            out.update(cvae=float(c["loss"]), recon=float(c["recon"]), kl=float(c["kl"]))
        else:
            out.update(cvae=0.0, recon=0.0, kl=0.0)
        if data.n_pairs:
            h = net.head_losses(emb[data.lab_req], data.lab_from, data.lab_to, tg)
            out["heads"] = float(h["loss"])
            out.update({k: float(v) for k, v in h.items() if k.endswith("_nll")})
        else:
            out["heads"] = 0.0
    out["loss"] = out["cvae"] + out["heads"]
    net.train()
    return out


def _write_metrics(out: Path, history: list[dict[str, Any]]) -> None:
    if not history:
        return
    keys = list(history[0])
    for row in history[1:]:
        keys += [k for k in row if k not in keys]
    tmp = out / (METRICS + ".tmp")
    with open(tmp, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=keys)
        w.writeheader()
        for row in history:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    os.replace(tmp, out / METRICS)


def _plot(out: Path, history: list[dict[str, Any]]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = [h["epoch"] for h in history]
    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    for ax, key, title in zip(axes, ("loss", "cvae", "heads"), ("total", "CVAE J (recon + beta KL)", "estimators (sum of 4 heads)")):
        ax.plot(ep, [h[f"train_{key}"] for h in history], label="train")
        ax.plot(ep, [h[f"val_{key}"] for h in history], label="validation")
        best = min(range(len(history)), key=lambda i: history[i]["val_loss"])
        ax.axvline(history[best]["epoch"], color="0.6", ls="--", lw=1)
        ax.set_xlabel("epoch")
        ax.set_title(title)
        ax.legend(fontsize=8)
    fig.suptitle("PLS training (dashed: best validation epoch)")
    fig.tight_layout()
    tmp = out / ("tmp-" + CURVES)
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, out / CURVES)


def _save_checkpoint(out: Path, state: dict[str, Any]) -> None:
    tmp = out / (CHECKPOINT + ".tmp")
    torch.save(state, tmp)
    os.replace(tmp, out / CHECKPOINT)


def _heldout(splits: dict[str, SplitData]) -> tuple[SplitData, SplitData, dict[str, str]]:
    """(validation, test) splits, falling back when a split is empty (tiny datasets)."""
    used = {"validation": "val", "test": "test"}
    val, test = splits["val"], splits["test"]
    if val.n_requests == 0:
        log.warning("the validation split is empty: early stopping and the conformal fit use %s",
                    "test" if test.n_requests else "train")
        val = test if test.n_requests else splits["train"]
        used["validation"] = val.name
    if test.n_requests == 0:
        log.warning("the test split is empty: held-out metrics are computed on %s", val.name)
        test = val
        used["test"] = val.name
    return val, test, used


def train(cfg: LearningConfig, data_dir: str | Path, out_dir: str | Path, *, robot=None, fresh: bool = False) -> TrainResult:
    """Train on the dataset in ``data_dir`` and write the model directory ``out_dir``.

    ``fresh``: ignore (and overwrite) a checkpoint in ``out_dir``. Raises ConfigError when the
    checkpoint was made with another architecture or loss/training settings.
    """
    tc = cfg.train
    torch.set_num_threads(tc.threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if robot is None:
        from ..robot import Robot

        robot = Robot()
    t_start = time.perf_counter()
    encoder = VoxelEncoder(cfg.grid, robot.copy())
    splits = load_splits(data_dir, cfg, encoder)
    tr = splits["train"]
    if tr.n_targets == 0 or tr.n_pairs == 0:
        raise ConfigError(f"{data_dir}: the train split has {tr.n_targets} CVAE targets and {tr.n_pairs} labelled "
                          "pairs; need at least one of each")
    val, test, used = _heldout(splits)
    tg_tr, tg_val = targets(tr), targets(val)
    log.info("data: %s; encoding %.1f s", {k: (v.n_requests, v.n_targets, v.n_pairs) for k, v in splits.items()},
             time.perf_counter() - t_start)

    torch.manual_seed(tc.seed)
    net = PLSNet(cfg, robot)
    _set_normalization(net, tg_tr)
    opt = torch.optim.AdamW(net.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    sched = torch.optim.lr_scheduler.ReduceLROnPlateau(opt, factor=0.5, patience=max(1, tc.patience // 2))
    rng = np.random.default_rng(tc.seed)
    history: list[dict[str, Any]] = []
    epoch, best_val, best_epoch, bad, finished = 0, math.inf, 0, 0, ""
    best_state = {k: v.clone() for k, v in net.state_dict().items()}
    elapsed_before = 0.0

    ck_path = out / CHECKPOINT
    if ck_path.is_file() and not fresh:
        try:
            ck = torch.load(ck_path, map_location="cpu", weights_only=False)
        except Exception as exc:  # noqa: BLE001 - a broken checkpoint: say so, do not guess
            raise ConfigError(f"{ck_path}: cannot read the checkpoint ({exc}); rerun with --fresh") from exc
        if ck.get("version") != CHECKPOINT_VERSION or ck.get("resume_key") != _resume_key(cfg):
            raise ConfigError(f"{ck_path} was made with another learning config (architecture, loss or training "
                              f"settings; only {sorted(_RESUMABLE_CHANGES)} may change); use another --out or --fresh")
        if ck.get("data_fingerprint") != tr.fingerprint():
            log.warning("resuming with other training data than the checkpoint saw (the dataset grew?)")
        net.load_state_dict(ck["net"])
        opt.load_state_dict(ck["opt"])
        sched.load_state_dict(ck["sched"])
        torch.set_rng_state(ck["torch_rng"])
        rng.bit_generator.state = ck["np_rng"]
        history, epoch, best_val, best_epoch, bad = ck["history"], ck["epoch"], ck["best_val"], ck["best_epoch"], ck["bad"]
        best_state, finished, elapsed_before = ck["best_state"], ck.get("finished", ""), ck.get("elapsed_s", 0.0)
        if finished in ("max_epochs", "time_budget") and epoch < tc.epochs:
            finished = ""
        log.info("resumed from %s at epoch %d (best %d, val %.4g)", ck_path, epoch, best_epoch, best_val)

    bs = tc.batch_size
    n_cvae, n_lab = tr.n_targets, tr.n_pairs
    steps = max(1, math.ceil(max(n_cvae, n_lab) / bs))
    from tqdm import tqdm

    bar = tqdm(total=tc.epochs, initial=min(epoch, tc.epochs), desc="train", unit="epoch",
               disable=not tc.progress or bool(finished))
    t_loop = time.perf_counter()
    net.train()
    while not finished and epoch < tc.epochs:
        t_ep = time.perf_counter()
        perm_c = np.concatenate([rng.permutation(n_cvae) for _ in range(math.ceil(steps * bs / n_cvae))])
        perm_l = np.concatenate([rng.permutation(n_lab) for _ in range(math.ceil(steps * bs / n_lab))])
        sums: dict[str, float] = {"loss": 0.0, "cvae": 0.0, "recon": 0.0, "kl": 0.0, "heads": 0.0}
        for s in range(steps):
            ic = torch.as_tensor(perm_c[s * bs:(s + 1) * bs])
            il = torch.as_tensor(perm_l[s * bs:(s + 1) * bs])
            rc, rl = tr.sg_req[ic], tr.lab_req[il]
            emb = _embed(net, tr, torch.cat((rc, rl)))
            c = net.cvae_loss(emb[: len(ic)], tr.starts[rc], tr.goals[rc], tr.sg_x[ic])
            fq, tq = tr.lab_from[il], tr.lab_to[il]
            swap = torch.as_tensor(rng.random(len(il)) < 0.5)[:, None]
            fq, tq = torch.where(swap, tq, fq), torch.where(swap, fq, tq)
            h = net.head_losses(emb[len(ic):], fq, tq, _batch_targets(tg_tr, il))
            loss = c["loss"] + h["loss"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if tc.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(list(net.env.parameters()) + list(net.cvae.parameters()), tc.grad_clip)
                for head in net.heads.values():
                    torch.nn.utils.clip_grad_norm_(head.parameters(), tc.grad_clip)
            opt.step()
            for k, v in (("loss", loss), ("cvae", c["loss"]), ("recon", c["recon"]), ("kl", c["kl"]), ("heads", h["loss"])):
                sums[k] += float(v.detach()) / steps
        epoch += 1
        v = _val_losses(net, val, tg_val)
        sched.step(v["loss"])
        row = {"epoch": epoch, "seconds": time.perf_counter() - t_ep, "lr": opt.param_groups[0]["lr"]}
        row.update({f"train_{k}": x for k, x in sums.items()})
        row.update({f"val_{k}": x for k, x in v.items()})
        history.append(row)
        if v["loss"] < best_val - 1e-6:
            best_val, best_epoch, bad = v["loss"], epoch, 0
            best_state = {k: t.clone() for k, t in net.state_dict().items()}
        else:
            bad += 1
        elapsed = elapsed_before + time.perf_counter() - t_loop
        if tc.patience and bad >= tc.patience:
            finished = "early_stopping"
        elif epoch >= tc.epochs:
            finished = "max_epochs"
        elif tc.time_budget_s and elapsed >= tc.time_budget_s:
            finished = "time_budget"
        _write_metrics(out, history)
        _plot(out, history)
        _save_checkpoint(out, {"version": CHECKPOINT_VERSION, "resume_key": _resume_key(cfg), "net": net.state_dict(),
                               "opt": opt.state_dict(), "sched": sched.state_dict(), "torch_rng": torch.get_rng_state(),
                               "np_rng": rng.bit_generator.state, "history": history, "epoch": epoch,
                               "best_val": best_val, "best_epoch": best_epoch, "bad": bad, "best_state": best_state,
                               "finished": finished, "elapsed_s": elapsed, "data_fingerprint": tr.fingerprint()})
        bar.update(1)
        bar.set_postfix(val=f"{v['loss']:.4g}", cvae=f"{v['cvae']:.3g}", heads=f"{v['heads']:.3g}", best=best_epoch)
        log.debug("epoch %d: %s", epoch, row)
    bar.close()
    stopped = finished or "already_finished"

    # -- the shipped model: best epoch, conformal fit on validation, held-out metrics ---------
    net.load_state_dict(best_state)
    net.eval()
    emb_val = embeddings(net, val)
    conformal = ConformalCorrection.fit(scores(val, predict(net, val, emb_val)), cfg.calibration.levels)
    level = cfg.calibration.target
    emb_test = embeddings(net, test)
    metrics = {
        "splits_used": used,
        "confidence": level,
        "test": {"requests": test.n_requests, "pairs": test.n_pairs,
                 "cvae": cvae_metrics(net, test, emb=emb_test),
                 "estimators": head_metrics(net, test, conformal, level, emb=emb_test)},
        "validation": {"requests": val.n_requests, "pairs": val.n_pairs,
                       "cvae": cvae_metrics(net, val, emb=emb_val),
                       "estimators": head_metrics(net, val, conformal, level, emb=emb_val)},
    }
    from .data import label_time_limit

    training = {"data_dir": str(data_dir), "label_time_limit_s": label_time_limit(data_dir),
                "splits": {k: {"requests": s.n_requests, "cvae_targets": s.n_targets, "waypoints": s.n_waypoints,
                               "pairs": s.n_pairs, "fingerprint": s.fingerprint()} for k, s in splits.items()},
                "epochs_run": epoch, "best_epoch": best_epoch, "best_val_loss": best_val, "stopped": stopped,
                "train_seconds": round(elapsed_before + time.perf_counter() - t_loop, 1),
                "torch": torch.__version__, "threads": tc.threads}
    save_model(out, net, cfg, robot, conformal, training, metrics)
    log.info("model written to %s (best epoch %d of %d, %s)", out, best_epoch, epoch, stopped)
    return TrainResult(out, epoch, best_epoch, stopped, metrics)


def format_metrics(metrics: dict[str, Any]) -> str:
    """Human-readable summary of :func:`train`'s held-out metrics."""
    lines = []
    for split in ("test", "validation"):
        m = metrics[split]
        c = m["cvae"]
        lines.append(f"[{split}: {m['requests']} requests, {m['pairs']} pairs, split {metrics['splits_used'][split]}]")
        if c.get("targets"):
            nk = next(k for k in c if k.startswith("nearest_of_"))
            lines.append(f"  CVAE: recon {c['recon']:.4g} (joint-space RMSE {c['recon_joint_rmse_rad']:.3f} rad, "
                         f"FK points {c['recon_fk_point_err_m'] * 100:.1f} cm), KL {c['kl']:.3g}; "
                         f"nearest prior sample {c[nk]:.3f} rad vs straight line {c['straight_line_nearest_rad']:.3f} rad")
        for name, e in m["estimators"].items():
            lines.append(f"  {name:17s} NLL/run {e['nll_per_run']:8.3f}  coverage@{metrics['confidence']:.2f} "
                         f"raw {e['coverage_raw']:.3f} -> conformal {e.get('coverage_conformal', math.nan):.3f}  "
                         f"median t_q {e['median_tq_raw']:.4g} -> {e.get('median_tq_conformal', math.nan):.4g}  "
                         f"log-RMSE(median) {e['log_rmse_median']:.3f}")
    return "\n".join(lines)
