"""``train(cfg, data_dir, out_dir)``: the one path from a dataset to a shipped model directory.

Two stages (paper III-B, III-C, Fig. 2):

1. the CVAE and the environment encoder, on the waypoints whose start -> waypoint runs pass the
   time filter (``train.subgoal_time_quantile`` of the runs <= ``train.subgoal_max_time_s``,
   failed runs = +inf; default: the 95th percentile <= 0.05 s), conditioned on (scene, start,
   goal); early stopping on the validation CVAE loss (z = posterior mean);
2. the four estimator heads (time and checks, normal and log-normal), freshly initialized, on
   every labelled pair (kinds start, goal, sub) with the best stage-1 encoder frozen: the heads
   read the embedding detached, so their gradients never reach the encoding blocks, as in
   Fig. 2; training them after the encoder has stopped moving only removes the drift of their
   input. With ``train.swap_augment`` half the pairs of a batch have from and to swapped
   (RRTConnect grows trees from both ends). Each head keeps the weights of its own best
   validation epoch (the heads share no parameters); the stage ends when all four have gone
   ``train.head_patience`` epochs without improving.

Each epoch of either stage writes a row of ``metrics.csv``, ``loss_curves.png`` and
``checkpoint.pt`` (weights, optimizers, RNG states, history); a rerun with the same out_dir and
config resumes from it. Then: the split-conformal correction on the validation split, held-out
metrics on test, and ``weights.pt`` + ``model.json`` (:mod:`.model_file`).

Voxel grids are computed once per request (:mod:`.data`); in stage 1 the encoder runs once per
distinct request of a batch, in stage 2 once per request.
"""

from __future__ import annotations

import csv
import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch

from ..data.dataset import read_manifest
from ...errors import ConfigError
from ...learning.calibration import ConformalCorrection
from ...learning.config import LearningConfig
from .data import SplitData, data_dirs, label_time_limit, load_splits, shard_limits
from ...learning.encoding import VoxelEncoder
from .evaluate import cvae_metrics, embeddings, head_metrics, predict, scores, targets
from ...learning.model_file import save_model
from ...learning.models import PLSNet

log = logging.getLogger(__name__)

CHECKPOINT = "checkpoint.pt"
METRICS = "metrics.csv"
CURVES = "loss_curves.png"
CHECKPOINT_VERSION = 1
# config fields a resumed run may change freely
_RESUMABLE_CHANGES = {"epochs", "patience", "head_epochs", "head_patience", "time_budget_s", "threads", "progress"}
# fields that only shape stage 2: a change restarts stage 2 on the checkpoint's stage-1 result
_HEAD_FIELDS = {"model": {"head_hidden", "head_dropout", "head_pe_levels", "head_delta_features"},
                "loss": {"param_weight", "sigma_min_time_s", "sigma_min_log_time", "sigma_min_checks",
                         "sigma_min_log_checks"},
                "train": {"head_lr", "head_weight_decay", "swap_augment"}}


def _resume_keys(cfg: LearningConfig) -> tuple[dict[str, Any], dict[str, Any]]:
    """(stage-1 key, stage-2 key): the config fields each stage's checkpoint depends on
    (calibration affects neither: it is fitted after training)."""
    d = cfg.to_dict()
    d.pop("calibration", None)
    d["train"] = {k: v for k, v in d["train"].items() if k not in _RESUMABLE_CHANGES}
    heads = {sec: {k: d[sec].pop(k) for k in sorted(keys)} for sec, keys in _HEAD_FIELDS.items()}
    return d, heads


@dataclass(frozen=True)
class TrainResult:
    model_dir: Path
    cvae_epochs: int
    cvae_best_epoch: int
    head_epochs: int
    head_best_epoch: dict[str, int]  # per estimator head
    stopped: str  # how each stage ended: early_stopping | max_epochs | time_budget
    metrics: dict[str, Any]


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


def _val_losses(net: PLSNet, data: SplitData, tg, cvae: bool = True, heads: bool = True,
                emb: torch.Tensor | None = None) -> dict[str, float]:
    """Deterministic validation losses (z = posterior mean)."""
    was_training = net.training
    net.eval()
    out: dict[str, float] = {}
    with torch.no_grad():
        emb = embeddings(net, data) if emb is None else emb
        if not cvae:
            pass
        elif data.n_targets:
            r = data.sg_req
            c = net.cvae_loss(emb[r], data.starts[r], data.goals[r], data.sg_x, sample=False)
            out.update(cvae=float(c["loss"]), recon=float(c["recon"]), kl=float(c["kl"]))
        else:
            out.update(cvae=0.0, recon=0.0, kl=0.0)
        if not heads:
            pass
        elif data.n_pairs:
            h = net.head_losses(emb[data.lab_req], data.lab_from, data.lab_to, tg)
            out["heads"] = float(h["loss"])
            out.update({k: float(v) for k, v in h.items() if k.endswith(("_nll", "_loss"))})
        else:
            out["heads"] = 0.0
    net.train(was_training)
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
    """loss_curves.png: stage 1 (CVAE J, its recon and KL terms) and stage 2 (estimator loss)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 3.8))
    c = [h for h in history if h.get("stage") == "cvae"]
    e = [h for h in history if h.get("stage") == "heads"]
    panels = ((axes[0], c, ("cvae",), "stage 1: CVAE J = recon + beta KL"),
              (axes[1], c, ("recon", "kl"), "stage 1: recon and KL terms"),
              (axes[2], e, ("heads",), "stage 2: estimators (sum of 4 heads' J_i; each head keeps its best epoch)"))
    for ax, rows, keys, title in panels:
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("epoch")
        if not rows:
            continue
        ep = [h["epoch"] for h in rows]
        for key in keys:
            ax.plot(ep, [h[f"train_{key}"] for h in rows], label=f"train {key}")
            ax.plot(ep, [h[f"val_{key}"] for h in rows], label=f"validation {key}")
        best = min(rows, key=lambda h: h[f"val_{keys[0]}"])
        ax.axvline(best["epoch"], color="0.6", ls="--", lw=1)
        ax.legend(fontsize=7)
    fig.suptitle("PLS training (dashed: best validation epoch, whose weights are kept)")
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


def _init_heads(net: PLSNet, cfg: LearningConfig, tg: dict[str, dict[str, torch.Tensor]]) -> None:
    """Fresh, seeded estimator heads normalized to the training labels."""
    torch.manual_seed(cfg.train.seed + 1)
    for head in net.heads.values():
        for mod in head.net:
            if isinstance(mod, torch.nn.Linear):
                mod.reset_parameters()
    _set_normalization(net, tg)


class _Stage:
    """One early-stopped training stage and its share of the checkpoint. ``parts``: names
    early-stopped independently (stage 2: each head has its own parameters and its own best
    epoch); the stage ends when every part has gone ``patience`` epochs without improving."""

    def __init__(self, name: str, params, lr: float, weight_decay: float, epochs: int, patience: int,
                 parts: tuple[str, ...], state: dict[str, Any] | None):
        self.name, self.epochs, self.patience, self.parts = name, epochs, patience, parts
        self.params = list(params)
        self.opt = torch.optim.AdamW(self.params, lr=lr, weight_decay=weight_decay)
        self.sched = torch.optim.lr_scheduler.ReduceLROnPlateau(self.opt, factor=0.5, patience=max(1, patience // 2))
        self.epoch, self.finished = 0, ""
        self.best_val = {p: math.inf for p in parts}
        self.best_epoch = {p: 0 for p in parts}
        self.bad = {p: 0 for p in parts}
        self.best_state: dict[str, dict[str, torch.Tensor]] = {}
        self.last_state: dict[str, torch.Tensor] | None = None  # weights at the stage's end
        self.resumed_unfinished = False
        if state:
            self.opt.load_state_dict(state["opt"])
            self.sched.load_state_dict(state["sched"])
            self.epoch, self.best_val, self.best_epoch = state["epoch"], state["best_val"], state["best_epoch"]
            self.bad, self.finished, self.best_state = state["bad"], state["finished"], state["best_state"]
            self.last_state = state.get("last_state")
            if self.finished in ("max_epochs", "time_budget") and self.epoch < epochs:
                self.finished = ""  # more epochs allowed now: go on
                self.resumed_unfinished = True

    def state(self) -> dict[str, Any]:
        return {"opt": self.opt.state_dict(), "sched": self.sched.state_dict(), "epoch": self.epoch,
                "best_val": self.best_val, "best_epoch": self.best_epoch, "bad": self.bad,
                "finished": self.finished, "best_state": self.best_state, "last_state": self.last_state}

    def end_epoch(self, vals: dict[str, float], snapshot, elapsed: float, budget: float) -> None:
        """``vals[part]``: validation loss; ``snapshot(part)``: the part's weights to keep."""
        self.epoch += 1
        self.sched.step(sum(vals.values()))
        for p in self.parts:
            if vals[p] < self.best_val[p] - 1e-6:
                self.best_val[p], self.best_epoch[p], self.bad[p] = vals[p], self.epoch, 0
                self.best_state[p] = snapshot(p)
            else:
                self.bad[p] += 1
        if self.patience and all(self.bad[p] >= self.patience for p in self.parts):
            self.finished = "early_stopping"
        elif self.epoch >= self.epochs:
            self.finished = "max_epochs"
        elif budget and elapsed >= budget:
            self.finished = "time_budget"

    def best(self) -> str:
        if self.parts == ("all",):
            return str(self.best_epoch["all"])
        return ", ".join(f"{p} {e}" for p, e in self.best_epoch.items())


def train(cfg: LearningConfig, data_dir: str | Path | Sequence[str | Path], out_dir: str | Path, *, robot=None,
          fresh: bool = False) -> TrainResult:
    """Train on the dataset in ``data_dir`` (one directory or several, concatenated split by
    split) and write the model directory ``out_dir``.

    ``fresh``: ignore (and overwrite) a checkpoint in ``out_dir``. Raises ConfigError when the
    checkpoint was made with another architecture or loss/training settings.
    """
    tc = cfg.train
    torch.set_num_threads(tc.threads)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if robot is None:
        from ...robots import load_robot

        robot = load_robot()
    t_start = time.perf_counter()
    encoder = VoxelEncoder(cfg.grid, robot.copy())
    splits = load_splits(data_dir, cfg, encoder)
    tr = splits["train"]
    if tr.n_targets == 0 or tr.n_pairs == 0:
        raise ConfigError(f"{[str(d) for d in data_dirs(data_dir)]}: the train split has {tr.n_targets} CVAE targets and {tr.n_pairs} labelled "
                          "pairs; need at least one of each")
    val, test, used = _heldout(splits)
    tg_tr, tg_val = targets(tr), targets(val)
    log.info("data (requests, CVAE targets, labelled pairs): %s; read and voxelized in %.1f s",
             {k: (v.n_requests, v.n_targets, v.n_pairs) for k, v in splits.items()}, time.perf_counter() - t_start)

    torch.manual_seed(tc.seed)
    net = PLSNet(cfg, robot)
    _set_normalization(net, tg_tr)
    rng = np.random.default_rng(tc.seed)
    history: list[dict[str, Any]] = []
    stage_states: dict[str, Any] = {}
    elapsed_before = 0.0

    ck_path = out / CHECKPOINT
    if ck_path.is_file() and not fresh:
        try:
            ck = torch.load(ck_path, map_location="cpu", weights_only=False)
        except Exception as exc:  # noqa: BLE001 - a broken checkpoint: say so, do not guess
            raise ConfigError(f"{ck_path}: cannot read the checkpoint ({exc}); rerun with --fresh") from exc
        key1, key2 = _resume_keys(cfg)
        if not isinstance(ck, dict) or ck.get("version") != CHECKPOINT_VERSION or ck.get("resume_key") != key1:
            raise ConfigError(f"{ck_path} was made with another learning config (architecture, CVAE loss or training "
                              f"settings; {sorted(_RESUMABLE_CHANGES)} and the estimator settings may change); "
                              "use another --out or --fresh")
        if ck.get("data_fingerprint") != tr.fingerprint():
            log.warning("resuming with other training data than the checkpoint saw (the dataset grew?)")
        history, stage_states, elapsed_before = ck["history"], ck["stages"], ck.get("elapsed_s", 0.0)
        if ck.get("heads_key") == key2:
            net.load_state_dict(ck["net"])
        else:  # estimator settings changed: keep stage 1, redo stage 2
            net.load_state_dict({k: v for k, v in ck["net"].items() if not k.startswith("heads.")}, strict=False)
            stage_states.pop("heads", None)
            history = [h for h in history if h.get("stage") != "heads"]
            log.info("estimator settings changed: stage 2 starts again on the checkpoint's stage-1 result")
        torch.set_rng_state(ck["torch_rng"])
        rng.bit_generator.state = ck["np_rng"]
        log.info("resumed from %s: %s", ck_path, {k: (v["epoch"], v["finished"]) for k, v in stage_states.items()})

    t_loop = time.perf_counter()
    elapsed = lambda: elapsed_before + time.perf_counter() - t_loop  # noqa: E731
    bs = tc.batch_size
    from tqdm import tqdm

    def checkpoint(stages: dict[str, _Stage]) -> None:
        stage_states.update({k: st.state() for k, st in stages.items()})
        _write_metrics(out, history)
        _plot(out, history)
        key1, key2 = _resume_keys(cfg)
        _save_checkpoint(out, {"version": CHECKPOINT_VERSION, "resume_key": key1, "heads_key": key2, "net": net.state_dict(),
                               "torch_rng": torch.get_rng_state(), "np_rng": rng.bit_generator.state,
                               "history": history, "stages": stage_states, "elapsed_s": elapsed(),
                               "data_fingerprint": tr.fingerprint()})

    # -- stage 1: CVAE + environment encoder (III-B) ---------------------------------------
    cvae_params = list(net.env.parameters()) + list(net.cvae.parameters())
    s1 = _Stage("cvae", cvae_params, tc.lr, tc.weight_decay, tc.epochs, tc.patience, ("all",),
                stage_states.get("cvae"))
    if s1.resumed_unfinished and s1.last_state is not None:
        # stage 1 goes on from where it ended; stage 2 has to start again on the new encoder
        net.load_state_dict(s1.last_state, strict=False)
        stage_states.pop("heads", None)
        history = [h for h in history if h.get("stage") != "heads"]
        log.info("stage 1 continues (more epochs allowed): stage 2 will start again")
    budget1 = 0.8 * tc.time_budget_s  # leave a fifth of the budget to stage 2

    def stage1_weights() -> dict[str, torch.Tensor]:  # encoder + CVAE (loaded with strict=False)
        return {k: t.clone() for k, t in net.state_dict().items() if not k.startswith("heads.")}

    c_req, c_x, c_rev = tr.sg_req, tr.sg_x, torch.zeros(tr.n_targets, dtype=torch.bool)
    if tc.reverse_augment and len(tr.rev_req):
        c_req, c_x = torch.cat((c_req, tr.rev_req)), torch.cat((c_x, tr.rev_x))
        c_rev = torch.cat((c_rev, torch.ones(len(tr.rev_req), dtype=torch.bool)))
    c_start = torch.where(c_rev[:, None], tr.goals[c_req], tr.starts[c_req])
    c_goal = torch.where(c_rev[:, None], tr.starts[c_req], tr.goals[c_req])
    n_cvae = len(c_req)
    steps = max(1, math.ceil(n_cvae / bs))
    bar = tqdm(total=tc.epochs, initial=min(s1.epoch, tc.epochs), desc="CVAE", unit="epoch",
               disable=not tc.progress or bool(s1.finished))
    net.train()
    warm = cfg.loss.kl_warmup_epochs
    while not s1.finished:
        t_ep = time.perf_counter()
        net.kl_scale = min(1.0, (s1.epoch + 1) / warm) if warm > 0 else 1.0
        perm = rng.permutation(n_cvae)
        sums = {"cvae": 0.0, "recon": 0.0, "kl": 0.0}
        for k in range(steps):
            ic = torch.as_tensor(perm[k * bs:(k + 1) * bs])
            c = net.cvae_loss(_embed(net, tr, c_req[ic]), c_start[ic], c_goal[ic], c_x[ic])
            s1.opt.zero_grad(set_to_none=True)
            c["loss"].backward()
            if tc.grad_clip > 0:
                torch.nn.utils.clip_grad_norm_(cvae_params, tc.grad_clip)
            s1.opt.step()
            for key, name in (("cvae", "loss"), ("recon", "recon"), ("kl", "kl")):
                sums[key] += float(c[name].detach()) * len(ic) / n_cvae
        net.kl_scale = 1.0  # validation at the full KL weight, so early stopping compares like with like
        v = _val_losses(net, val, tg_val, heads=False)
        s1.end_epoch({"all": v["cvae"]}, lambda _p: stage1_weights(), elapsed(), budget1)
        if s1.finished:
            s1.last_state = stage1_weights()
        row = {"stage": "cvae", "epoch": s1.epoch, "seconds": time.perf_counter() - t_ep, "lr": s1.opt.param_groups[0]["lr"]}
        row.update({f"train_{k}": x for k, x in sums.items()})
        row.update({f"val_{k}": x for k, x in v.items()})
        history.append(row)
        checkpoint({"cvae": s1})
        bar.update(1)
        bar.set_postfix(val=f"{v['cvae']:.4g}", recon=f"{v['recon']:.3g}", kl=f"{v['kl']:.3g}", best=s1.best())
    bar.close()
    net.kl_scale = 1.0

    # -- stage 2: estimator heads on the frozen embedding (III-C) ---------------------------
    first_heads = "heads" not in stage_states
    if first_heads:
        if "all" in s1.best_state:
            net.load_state_dict(s1.best_state["all"], strict=False)
        _init_heads(net, cfg, tg_tr)
    head_params = list(net.heads.parameters())
    s2 = _Stage("heads", head_params, tc.head_lr, tc.head_weight_decay, tc.head_epochs, tc.head_patience,
                tuple(net.heads), stage_states.get("heads"))
    net.eval()
    emb_tr, emb_val = embeddings(net, tr), embeddings(net, val)
    n_lab = tr.n_pairs
    steps = max(1, math.ceil(n_lab / bs))
    bar = tqdm(total=tc.head_epochs, initial=min(s2.epoch, tc.head_epochs), desc="estimators", unit="epoch",
               disable=not tc.progress or bool(s2.finished))
    snapshot = lambda name: {k: t.clone() for k, t in net.heads[name].state_dict().items()}  # noqa: E731
    while not s2.finished:
        t_ep = time.perf_counter()
        net.heads.train()
        perm = rng.permutation(n_lab)
        total = 0.0
        for k in range(steps):
            il = torch.as_tensor(perm[k * bs:(k + 1) * bs])
            fq, tq = tr.lab_from[il], tr.lab_to[il]
            if tc.swap_augment:
                swap = torch.as_tensor(rng.random(len(il)) < 0.5)[:, None]
                fq, tq = torch.where(swap, tq, fq), torch.where(swap, fq, tq)
            h = net.head_losses(emb_tr[tr.lab_req[il]], fq, tq, _batch_targets(tg_tr, il))
            s2.opt.zero_grad(set_to_none=True)
            h["loss"].backward()
            if tc.grad_clip > 0:
                for head in net.heads.values():
                    torch.nn.utils.clip_grad_norm_(head.parameters(), tc.grad_clip)
            s2.opt.step()
            total += float(h["loss"].detach()) * len(il) / n_lab
        net.heads.eval()
        v = _val_losses(net, val, tg_val, cvae=False, emb=emb_val)
        s2.end_epoch({name: v[f"{name}_loss"] for name in net.heads}, snapshot, elapsed(), tc.time_budget_s)
        row = {"stage": "heads", "epoch": s2.epoch, "seconds": time.perf_counter() - t_ep, "lr": s2.opt.param_groups[0]["lr"],
               "train_heads": total}
        row.update({f"val_{k}": x for k, x in v.items()})
        history.append(row)
        checkpoint({"cvae": s1, "heads": s2})
        bar.update(1)
        bar.set_postfix(val=f"{v['heads']:.4g}", best=s2.best())
    bar.close()
    if first_heads and s2.epoch == 0:
        checkpoint({"cvae": s1, "heads": s2})
    stopped = f"cvae: {s1.finished} at epoch {s1.epoch} (best {s1.best()}); " \
              f"estimators: {s2.finished} at epoch {s2.epoch} (best {s2.best()})"

    # -- the shipped model: best epochs, conformal fit on validation, held-out metrics -------
    for name, state in s2.best_state.items():
        net.heads[name].load_state_dict(state)
    net.eval()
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
    dirs = data_dirs(data_dir)
    shards = [n if n is not None else len(read_manifest(d).get("shards", {})) for d, n in zip(dirs, shard_limits(data_dir))]
    training = {"data_dir": str(dirs[0]) if len(dirs) == 1 else [str(d) for d in dirs],
                "data": [f"{d}:{n}" for d, n in zip(dirs, shards)],  # pls train --data ... reproduces the snapshot
                "label_time_limit_s": max(label_time_limit(d) for d in dirs),
                "splits": {k: {"requests": s.n_requests, "cvae_targets": s.n_targets, "waypoints": s.n_waypoints,
                               "pairs": s.n_pairs, "fingerprint": s.fingerprint()} for k, s in splits.items()},
                "cvae_epochs": s1.epoch, "cvae_best_epoch": s1.best_epoch["all"], "cvae_best_val": s1.best_val["all"],
                "head_epochs": s2.epoch, "head_best_epoch": s2.best_epoch, "head_best_val": s2.best_val,
                "stopped": stopped, "train_seconds": round(elapsed(), 1), "torch": torch.__version__,
                "threads": tc.threads}
    save_model(out, net, cfg, robot, conformal, training, metrics)
    log.info("model written to %s (%s)", out, stopped)
    return TrainResult(out, s1.epoch, s1.best_epoch["all"], s2.epoch, dict(s2.best_epoch), stopped, metrics)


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
