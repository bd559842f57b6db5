"""The evaluation of paper IV-A: Table I (planning to one selected subgoal) and Table II
(rolling out to the final goal), every variant and the RRTConnect baseline in the same process
and run, collision checks next to every time.

Every run of every variant on a problem is interleaved with the others' (run k of each variant,
then run k + 1), so a change of the machine's load hits all variants alike. Path and subgoal
times include inference (scene encoding, sampling, estimation): the time a planner would spend
before its path is ready. ``summary.json`` also holds, for each variant against ``Line-S`` and
``RRTConnect-S`` (when evaluated), the paired difference of path time over the problems both
solved at least once, with a 90% bootstrap confidence interval:
``variants.<name>.table2.paired_vs.<baseline> = {"mean_s", "ci90_s": [lo, hi], "problems"}``.

Outputs in DIR: ``summary.json`` (shape fixed, for other tools), ``details.json`` (checks,
inference times, per-problem figures, invalid problems), ``tables.md`` (both tables laid out as
in the paper), ``cdf.png`` (planning-time CDFs per variant) and ``histogram.png`` (like Fig. 5).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Sequence

import numpy as np
from tqdm import tqdm

from ...collision import CollisionWorld, validate_problem
from ...config import PlsConfig
from ...errors import ConfigError
from ...planning import plan, reference_path
from ..data.problem_sets import stored_reference_length
from ...pls import PlsPlanner, SubgoalModelLike, Variant
from ...robot import Robot
from ...robots import load_robot
from ...scene import Problem

log = logging.getLogger(__name__)

DEFAULT_VARIANTS = ("RRTConnect", "Random", "B-L", "B-N", "B-L-S", "B-N-S", "G-L-S", "G-N-S")
THRESHOLDS_S = (0.05, 0.1, 0.2)
PAIRED_BASELINES = ("Line-S", "RRTConnect-S")
BOOTSTRAP_RESAMPLES = 4000


def paired_difference(a: Sequence[float], b: Sequence[float], seed: int = 0,
                      resamples: int = BOOTSTRAP_RESAMPLES) -> dict:
    """Mean of a_i - b_i over the pairs where both are finite and its 90% percentile-bootstrap
    confidence interval (problems resampled with replacement)."""
    x, y = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    d = x[ok] - y[ok]
    if d.size == 0:
        return {"mean_s": math.nan, "ci90_s": [math.nan, math.nan], "problems": 0}
    rng = np.random.default_rng(seed)
    boots = d[rng.integers(0, d.size, size=(resamples, d.size))].mean(axis=1)
    lo, hi = np.quantile(boots, [0.05, 0.95])
    return {"mean_s": float(d.mean()), "ci90_s": [float(lo), float(hi)], "problems": int(d.size)}


def _fractions(times: Sequence[float], solved: Sequence[bool] | None = None) -> dict:
    """Fractions of plans <= each threshold; a failed plan (``solved`` False) is a miss whatever
    its time, so a short time limit cannot raise them."""
    a = np.asarray(times, dtype=float)
    if solved is not None:
        a = np.where(np.asarray(solved, dtype=bool), a, np.inf)
    return {f"le_{t:g}": (float(np.mean(a <= t)) if a.size else math.nan) for t in THRESHOLDS_S}


def _mean(x: Sequence[float]) -> float:
    return float(np.mean(x)) if len(x) else math.nan


@dataclass
class _Acc:
    t1_times: list = field(default_factory=list)
    t1_checks: list = field(default_factory=list)
    t1_solved: list = field(default_factory=list)
    t2_subgoal_solved: list = field(default_factory=list)
    t2_success: list = field(default_factory=list)
    t2_subgoal_times: list = field(default_factory=list)
    t2_subgoal_checks: list = field(default_factory=list)
    t2_path_times: list = field(default_factory=list)
    t2_path_checks: list = field(default_factory=list)
    t2_lengths: list = field(default_factory=list)
    t2_length_ratios: list = field(default_factory=list)  # per rollout: length / its problem's reference
    t2_inference_s: list = field(default_factory=list)
    t2_steps: list = field(default_factory=list)
    t2_raw_lengths: list = field(default_factory=list)
    t2_fallback: list = field(default_factory=list)
    t2_breakdown_s: dict = field(default_factory=dict)  # planning time by kind of plan, summed over reached rollouts
    t2_shortcut_s: list = field(default_factory=list)
    t2_encode_s: list = field(default_factory=list)


def evaluate(problems: Sequence[Problem], model: SubgoalModelLike | None, cfg: PlsConfig, out_dir: str | Path,
             variants: Sequence[str] = DEFAULT_VARIANTS, runs: int = 10, select_hard: bool = False,
             hard_threshold_s: float = 0.05, seed: int = 0, progress: bool = True,
             reference_time_limit_s: float | None = None, baseline_time_limit_s: float | None = None,
             line_model: SubgoalModelLike | None = None, robot: Robot | None = None) -> dict:
    """Run both tables; write the outputs to ``out_dir``; return the summary. The RRTConnect
    baselines get ``baseline_time_limit_s`` per plan (default: ``planning.time_limit_s``); the
    paper's baseline ran to success (its RRTConnect success is 100%), so a short limit censors
    the slowest runs out of the baseline's path time. ``model``: the learned model (None when
    only baselines are evaluated); ``line_model``: the ``Line-S`` proposer (default: the shipped
    distance model, :func:`pls_planner.learning.line_proposer.default_distance_model_path`);
    ``robot``: the arm (default: the configuration's, :func:`pls_planner.robots.load_robot`)."""
    if baseline_time_limit_s is not None and not (baseline_time_limit_s > 0 and math.isfinite(baseline_time_limit_s)):
        raise ConfigError(f"baseline_time_limit_s must be a positive number of seconds, got {baseline_time_limit_s!r}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    parsed = [Variant.parse(v) for v in variants]
    robot = robot or load_robot(cfg.robot)
    planners: dict[str, PlsPlanner] = {}
    if any(v.proposer == "line" for v in parsed):
        if line_model is None:
            from ...learning.line_proposer import DistanceTimeModel, LineProposer, default_distance_model_path

            line_model = LineProposer(DistanceTimeModel.load(default_distance_model_path()), robot.lower, robot.upper)
        planners["line"] = PlsPlanner(robot, line_model, cfg)
    if any(v.proposer == "model" and v.selection is not None for v in parsed):
        if model is None:
            raise ConfigError("the learned variants need a model")
        planners["model"] = PlsPlanner(robot, model, cfg)
    rng = np.random.default_rng(seed)
    acc = {v.name: _Acc() for v in parsed}
    base_cfg = replace(cfg.planning, planner="rrtconnect",
                       time_limit_s=baseline_time_limit_s or cfg.planning.time_limit_s)
    invalid, dropped_easy, per_problem, ref_lengths = [], [], [], []
    n_stored = 0  # problems whose reference length is stored in the problem file
    bar = tqdm(problems, desc="eval", unit="problem", disable=not progress)
    for prob in bar:
        world = CollisionWorld(robot, prob.scene, cfg.collision)
        v = validate_problem(world, prob)
        if not v.ok:
            invalid.append({"id": prob.id, "reason": v.reason})
            continue
        # the RRTConnect baseline, full range, N runs: decides "hard" before anything else runs
        base: list = [plan(world, prob.start, prob.goal, base_cfg) for _ in range(runs)] if select_hard else []
        if select_hard and not all(r.solved and r.time_s >= hard_threshold_s for r in base):
            dropped_easy.append(prob.id)
            continue
        ref_len: float | None = None
        if "reference" in prob.meta:  # the problem file's own (pls problems --add-reference); null: not solved
            ref_len = stored_reference_length(prob)
            n_stored += 1
        else:
            ref = reference_path(world, prob.start, prob.goal, replace(
                cfg.planning, reference_time_limit_s=reference_time_limit_s or cfg.planning.reference_time_limit_s))
            ref_len = ref.path_length_rad if ref.solved else None
        if ref_len is not None:
            ref_lengths.append(ref_len)
        ctxs = {k: pl.context(prob.scene, world) for k, pl in planners.items()}
        row = {"id": prob.id, "variants": {}}
        # Table I: one selected subgoal from the start per learned variant, planned N times below
        t1_steps = {}
        for var in parsed:
            if var.selection is not None:
                pl, ctx = planners[var.proposer], ctxs[var.proposer]
                t1_steps[var.name] = pl.step(ctx, prob.start, prob.goal, rng, var, allow_direct=False)
        succ: dict[str, list] = {v.name: [] for v in parsed}
        path_times: dict[str, list] = {v.name: [] for v in parsed}
        for k in range(runs):  # interleaved: run k of every variant, then run k + 1
            for var in parsed:
                a = acc[var.name]
                if var.selection is None:
                    if var.shaping:
                        r = plan(world, prob.start, prob.goal, base_cfg, shaping=cfg.range_shaping)
                    elif select_hard:
                        r = base[k]
                    else:
                        r = plan(world, prob.start, prob.goal, base_cfg)
                        base.append(r)
                    a.t1_times.append(r.time_s)
                    a.t1_checks.append(r.checks)
                    a.t1_solved.append(r.solved)
                    a.t2_subgoal_solved.append(r.solved)
                    a.t2_success.append(r.solved)
                    succ[var.name].append(r.solved)
                    a.t2_subgoal_times.append(r.time_s)
                    a.t2_subgoal_checks.append(r.checks)
                    if r.solved:
                        a.t2_path_times.append(r.time_s)
                        path_times[var.name].append(r.time_s)
                        a.t2_path_checks.append(r.checks)
                        a.t2_lengths.append(r.path_length_rad)
                        if ref_len:
                            a.t2_length_ratios.append(r.path_length_rad / ref_len)
                    continue
                pl, ctx = planners[var.proposer], ctxs[var.proposer]
                st = t1_steps[var.name]
                if st.n_valid:
                    r = pl.plan_to(ctx, np.asarray(prob.start), st.target, var.shaping, cfg.pls.subgoal_time_limit_s)
                    a.t1_times.append(r.time_s + st.inference_s + ctx.encode_s)
                    a.t1_checks.append(r.checks)
                    a.t1_solved.append(r.solved)
                # Table II: one rollout to the final goal
                res = pl.solve(prob, rng, var, ctx)
                a.t2_success.append(res.reached_goal)
                succ[var.name].append(res.reached_goal)
                a.t2_subgoal_times += [s.plan.time_s + s.inference_s for s in res.steps if s.n_valid]
                a.t2_subgoal_solved += [s.plan.solved for s in res.steps if s.n_valid]
                a.t2_subgoal_checks += [s.plan.checks for s in res.steps if s.n_valid]
                a.t2_inference_s += [s.inference_s for s in res.steps]
                a.t2_encode_s.append(res.encode_s)
                a.t2_fallback.append(any(s.is_fallback for s in res.steps))
                if res.reached_goal:
                    a.t2_path_times.append(res.path_time_s)
                    path_times[var.name].append(res.path_time_s)
                    for kind, t in _breakdown(res).items():
                        a.t2_breakdown_s[kind] = a.t2_breakdown_s.get(kind, 0.0) + t
                    a.t2_path_checks.append(res.checks)
                    a.t2_lengths.append(res.path_length_rad)
                    if ref_len:
                        a.t2_length_ratios.append(res.path_length_rad / ref_len)
                    a.t2_steps.append(len(res.steps))
                    a.t2_raw_lengths.append(res.raw_path_length_rad)
                    a.t2_shortcut_s.append(res.shortcut_time_s)
        row["rrt_mean_s"] = _mean([r.time_s for r in base])
        for var in parsed:
            row["variants"][var.name] = {"success": _mean(succ[var.name]), "path_time_s": _mean(path_times[var.name])}
        per_problem.append(row)
    n = len(per_problem)
    summary = {"problems": n, "runs": runs, "variants": {}, "reference_path_length_rad": _mean(ref_lengths)}
    details = {"invalid": invalid, "dropped_not_hard": dropped_easy, "per_problem": per_problem, "variants": {},
               "baseline_time_limit_s": base_cfg.time_limit_s,
               "reference": {"stored": n_stored, "computed": n - n_stored, "solved": len(ref_lengths),
                             "computed_time_limit_s": reference_time_limit_s or cfg.planning.reference_time_limit_s},
               "shortcut_path": cfg.pls.shortcut_path,
               "config": {k: dataclasses.asdict(getattr(cfg, k)) for k in ("pls", "planning", "range_shaping")}}
    for var in parsed:
        a = acc[var.name]
        summary["variants"][var.name] = {
            "table1": {**_fractions(a.t1_times, a.t1_solved), "mean_s": _mean(a.t1_times),
                       "std_s": float(np.std(a.t1_times)) if a.t1_times else math.nan,
                       "mean_checks": _mean(a.t1_checks)},
            "table2": {"success": _mean(a.t2_success), **_fractions(a.t2_subgoal_times, a.t2_subgoal_solved),
                       "path_time_s": _mean(a.t2_path_times), "subgoal_time_s": _mean(a.t2_subgoal_times),
                       "path_length_rad": _mean(a.t2_lengths)}}
        paired = {}
        for b in PAIRED_BASELINES:
            if b in acc and b != var.name:
                col = lambda name: [r["variants"][name]["path_time_s"] for r in per_problem]  # noqa: E731
                paired[b] = paired_difference(col(var.name), col(b), seed=seed)
        if paired:
            summary["variants"][var.name]["table2"]["paired_vs"] = paired
        details["variants"][var.name] = {
            "path_checks": _mean(a.t2_path_checks), "subgoal_checks": _mean(a.t2_subgoal_checks),
            "inference_ms_per_step": 1e3 * _mean(a.t2_inference_s), "encode_ms": 1e3 * _mean(a.t2_encode_s),
            "steps_per_success": _mean(a.t2_steps),
            "path_time_breakdown_s": {k: v / len(a.t2_path_times) for k, v in sorted(a.t2_breakdown_s.items())},
            "length_ratio_to_reference": _mean(a.t2_length_ratios), "fallback_rollouts": _mean(a.t2_fallback),
            "raw_path_length_rad": _mean(a.t2_raw_lengths), "shortcut_ms": 1e3 * _mean(a.t2_shortcut_s),
            "t1_times_s": a.t1_times, "t2_subgoal_times_s": a.t2_subgoal_times,
            "t1_solved": a.t1_solved, "t2_subgoal_solved": a.t2_subgoal_solved}
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    (out / "details.json").write_text(json.dumps(details, indent=1))
    (out / "tables.md").write_text(tables_markdown(summary, details))
    plot_cdfs(details, out / "cdf.png")
    plot_histogram(details, out / "histogram.png")
    return summary


def _breakdown(res) -> dict:
    """A rollout's planning time [s] by kind: subgoal or goal plans, solved or failed, the
    final fallback, the path's shortcut, and inference (encoding, sampling, estimation)."""
    out = {"shortcut": res.shortcut_time_s, "inference": res.inference_s}
    for s in res.steps:
        kind = "fallback" if s.is_fallback else f"{s.kind}_{'solved' if s.plan.solved else 'failed'}"
        out[kind] = out.get(kind, 0.0) + s.plan.time_s
    return out


def _pct(x: float) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{100 * x:.1f}"


def _num(x: float, fmt: str = "{:.3f}") -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else fmt.format(x)


def tables_markdown(summary: dict, details: dict) -> str:
    lines = [f"Problems: {summary['problems']}, runs per problem: {summary['runs']}. "
             f"Invalid problems left out: {len(details['invalid'])}"
             + (f" ({', '.join(i['id'] + ': ' + i['reason'] for i in details['invalid'])})" if details["invalid"] else "")
             + (f". Not hard (dropped by --select-hard): {len(details['dropped_not_hard'])}" if details["dropped_not_hard"] else "")
             + "." + (f" RRTConnect baselines: {details['baseline_time_limit_s']:g} s per plan."
                      if "baseline_time_limit_s" in details else ""), "",
             "**Table I: planning to one selected subgoal** (RRTConnect: start to goal)", "",
             "| | <=0.05 s [%] | <=0.1 s [%] | <=0.2 s [%] | mean [s] | std [s] | checks |",
             "|---|---|---|---|---|---|---|"]
    for name, v in summary["variants"].items():
        t = v["table1"]
        lines.append(f"| {name} | {_pct(t['le_0.05'])} | {_pct(t['le_0.1'])} | {_pct(t['le_0.2'])} | "
                     f"{_num(t['mean_s'])} | {_num(t['std_s'])} | {_num(t['mean_checks'], '{:.0f}')} |")
    sc = bool(details.get("shortcut_path"))
    lines += ["", "**Table II: planning to final goals** (distribution over the subgoal plans, a failed plan counting as a miss; path time = sum of "
              "subgoal planning times" + (" + the PLS path's shortcut (RRTConnect's path is not shortened)" if sc else "")
              + " + inference (scene encoding, sampling, estimation), which also counts in each subgoal plan's time; "
              "length in joint space)", "",
              "| | succ. [%] | <=0.05 s [%] | <=0.1 s [%] | <=0.2 s [%] | path [s] | subgoal [s] | length [rad] | length / reference | "
              + ("before shortcut [rad] | shortcut [ms] | " if sc else "") + "path checks | inference/step [ms] | final fallback [%] |",
              "|---|---|---|---|---|---|---|---|---|" + ("---|---|" if sc else "") + "---|---|---|"]
    for name, v in summary["variants"].items():
        t, d = v["table2"], details["variants"][name]
        pls = Variant.parse(name).selection is not None  # the RRTConnect baselines have no shortcut and no fallback
        shortcut = (f"{_num(d.get('raw_path_length_rad'), '{:.2f}')} | {_num(d.get('shortcut_ms'), '{:.1f}')} | "
                    if pls else "- | - | ") if sc else ""
        lines.append(f"| {name} | {_pct(t['success'])} | {_pct(t['le_0.05'])} | {_pct(t['le_0.1'])} | {_pct(t['le_0.2'])} | "
                     f"{_num(t['path_time_s'])} | {_num(t['subgoal_time_s'])} | {_num(t['path_length_rad'], '{:.2f}')} | "
                     f"{_num(d.get('length_ratio_to_reference'), '{:.2f}')} | {shortcut}"
                     f"{_num(d['path_checks'], '{:.0f}')} | {_num(d['inference_ms_per_step'], '{:.1f}')} | "
                     f"{_pct(d.get('fallback_rollouts')) if pls else '-'} |")
    paired_rows = [(name, b, d) for name, v in summary["variants"].items()
                   for b, d in v["table2"].get("paired_vs", {}).items()]
    if paired_rows:
        lines += ["", "**Paired path time against the baselines** (per problem: mean over its reached rollouts; "
                  "difference over the problems both reached; 90% bootstrap CI over problems)", "",
                  "| | vs | mean difference [s] | 90% CI [s] | problems |", "|---|---|---|---|---|"]
        for name, b, d in paired_rows:
            lo, hi = d["ci90_s"]
            lines.append(f"| {name} | {b} | {_num(d['mean_s'], '{:+.4f}')} | [{_num(lo, '{:+.4f}')}, {_num(hi, '{:+.4f}')}] "
                         f"| {d['problems']} |")
    ref = details.get("reference") or {}
    how = (f"stored in the problem file for {ref['stored']} problems (best of several long runs, shortcut as PLS paths)"
           + (f", computed here ({ref['computed_time_limit_s']:g} s) for {ref['computed']}" if ref.get("computed") else "")
           if ref.get("stored") else "computed here, one run per problem")
    lines += ["", f"Reference optimal planner (BIT*) path length: {_num(summary['reference_path_length_rad'], '{:.2f}')} rad "
              f"over the {ref.get('solved', '?')} problems it solved, {how}. Length / reference: the mean over rollouts of "
              "those problems of the path's length over its own problem's reference.", ""]
    return "\n".join(lines)


def plot_cdfs(details: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, key, title in ((axes[0], "t1_times_s", "Table I: to one selected subgoal"),
                           (axes[1], "t2_subgoal_times_s", "Table II: every subgoal plan of the rollouts")):
        for name, d in details["variants"].items():
            t = np.asarray(d[key], dtype=float)
            ok = d.get(key.replace("times_s", "solved"))
            if ok is not None and len(ok) == t.size:
                t = np.where(np.asarray(ok, dtype=bool), t, np.inf)  # failed plans never reach the curve
            t = np.sort(t)
            if t.size:
                ax.step(t, np.arange(1, t.size + 1) / t.size, where="post", label=name)
        for thr in THRESHOLDS_S:
            ax.axvline(thr, color="0.7", ls=":", lw=1)
        ax.set_xscale("log")
        ax.set_xlabel("planning time [s]")
        ax.set_ylabel("fraction of plans")
        ax.set_title(title)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)


def plot_histogram(details: dict, png: Path) -> None:
    """Like the paper's Fig. 5: planning times of the RRTConnect baseline and of one PLS variant,
    with normal and log-normal fits and their t95."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats as st

    names = [n for n in details["variants"] if details["variants"][n]["t1_times_s"]]
    pick = [n for n in names if n == "RRTConnect"] + [n for n in names if n != "RRTConnect"][-1:]
    fig, axes = plt.subplots(1, max(1, len(pick)), figsize=(6 * max(1, len(pick)), 3.8), squeeze=False)
    for ax, name in zip(axes[0], pick):
        t = np.asarray(details["variants"][name]["t1_times_s"], dtype=float)
        t = t[t > 0]
        ax.hist(t, bins=40, density=True, color="0.75", edgecolor="0.4")
        xs = np.linspace(max(1e-5, t.min() * 0.5), np.quantile(t, 0.995) * 1.2, 300)
        mu, sd = t.mean(), t.std(ddof=1) if t.size > 1 else 0.0
        lm, ls = np.log(t).mean(), np.log(t).std(ddof=1) if t.size > 1 else 0.0
        if sd > 0:
            ax.plot(xs, st.norm.pdf(xs, mu, sd), "r-", label="normal")
            ax.axvline(st.norm.ppf(0.95, mu, sd), color="r", ls="--", lw=1)
        if ls > 0:
            ax.plot(xs, st.lognorm.pdf(xs, ls, scale=np.exp(lm)), "g-", label="log-normal")
            ax.axvline(np.exp(lm + 1.6449 * ls), color="g", ls="--", lw=1)
        ax.set_title(f"{name}: Table I planning times")
        ax.set_xlabel("planning time [s]")
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=110)
    plt.close(fig)

