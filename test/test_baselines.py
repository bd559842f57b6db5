"""The no-network baseline (Line-S), the total-time selection, the honest clock (inference in
every path time) and the paired comparison in `pls eval`."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pls_planner.cli import main
from pls_planner.config import load_config, share_dir
from pls_planner.lab.evaluation.variants import paired_difference
from pls_planner.lab.training.line_fit import fit_distance_arrays
from pls_planner.learning.line_proposer import DistanceTimeModel, LineProposer, default_distance_model_path
from pls_planner.pls import PlsPlanner, Variant
from pls_planner.scene import load_problems
from pls_planner.selection import Selection, select

HARD = share_dir() / "data" / "problems" / "hard40.jsonl"


def test_distance_model_recovers_a_power_law_and_counts_failures():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.2, 4.0, 4000)
    t = np.exp(-5.0 + 1.5 * np.log(d) + rng.normal(0, 0.3, d.size))
    ok = np.ones(d.size, bool)
    m = fit_distance_arrays(d, t, ok)
    assert m.a == pytest.approx(-5.0, abs=0.05) and m.b == pytest.approx(1.5, abs=0.05)
    assert m.residual(0.95) == pytest.approx(1.645 * 0.3, abs=0.05)
    cover = np.mean(t <= m.quantile(np.zeros((d.size, 6)), np.c_[d, np.zeros((d.size, 5))], 0.95))
    assert cover == pytest.approx(0.95, abs=0.015)
    ok[:400] = False  # 10% failures: the 0.95 quantile moves up, the 0.92 one stays finite
    m2 = fit_distance_arrays(d, t, ok)
    assert m2.residual(0.95) > m.residual(0.95) and np.isinf(m2.residual(0.99))
    back = DistanceTimeModel.from_json(json.loads(json.dumps(m2.to_json())))
    assert back.residual(0.9) == pytest.approx(m2.residual(0.9)) and np.isinf(back.residual(0.99))


def test_line_proposer_samples_on_and_near_the_line(robot):
    m = LineProposer(DistanceTimeModel.load(default_distance_model_path()), robot.lower, robot.upper, spread_rad=0.3)
    s, g = np.zeros(6), np.array([1.0, -1.0, 0.5, 0.0, 0.2, 2.0])
    q = m.sample(None, s, g, 64, np.random.default_rng(0))
    assert q.shape == (64, 6)
    u = (q - s) @ (g - s) / ((g - s) @ (g - s))
    off = np.linalg.norm(q - (s + u[:, None] * (g - s)), axis=1)
    assert np.all(off[:16] < 1e-9) and np.all((u[:16] > 0.04) & (u[:16] < 0.96))
    assert 0.3 < np.median(off[16:]) < 1.2
    t = m.t95(None, np.repeat(s[None], 3, 0), np.array([0.1, 1.0, 3.0])[:, None] * g[None])
    assert np.all(np.diff(t) > 0)


def test_total_time_selection_and_variant_names():
    rng = np.random.default_rng(0)
    valid = np.array([True, True, False, True])
    t95 = np.array([0.01, 0.04, 0.001, 0.2])
    total = np.array([0.5, 0.3, 0.0, 0.1])
    assert select(Selection.TOTAL_TIME, valid, t95, total, 0.05, rng).index == 1
    assert Variant.parse("T-L-S").selection is Selection.TOTAL_TIME
    v = Variant.parse("Line-S")
    assert v.proposer == "line" and v.shaping and v.selection is Selection.GOAL_ORIENTED
    assert Variant.parse("G-L-S").proposer == "model"


def test_paired_difference_and_its_interval():
    a = np.array([1.0, 2.0, 3.0, np.nan, 5.0])
    b = np.array([0.5, 1.5, 2.5, 1.0, np.inf])
    r = paired_difference(a, b)
    assert r["problems"] == 3 and r["mean_s"] == pytest.approx(0.5) and r["ci90_s"] == pytest.approx([0.5, 0.5])
    rng = np.random.default_rng(1)
    r = paired_difference(rng.normal(1.0, 1.0, 200), np.zeros(200))
    lo, hi = r["ci90_s"]
    assert lo < r["mean_s"] < hi and 0.7 < lo and hi < 1.3


def test_rollout_path_time_counts_inference(robot):
    cfg = load_config()
    problems, _ = load_problems(HARD)
    line = LineProposer(DistanceTimeModel.load(default_distance_model_path()), robot.lower, robot.upper)
    planner = PlsPlanner(robot, line, cfg)
    res = planner.solve(problems[0], np.random.default_rng(0), Variant.parse("Line-S"))
    assert res.inference_s == pytest.approx(res.encode_s + sum(s.inference_s for s in res.steps))
    assert res.inference_s > 0 and res.path_time_s == pytest.approx(res.planning_time_s + res.inference_s)


def test_eval_reports_paired_differences_against_line_s_and_rrtconnect_s(tmp_path):
    out = tmp_path / "eval"
    assert main(["eval", str(HARD), "--quick", "--quick-problems", "2", "--runs", "2", "--out", str(out),
                 "--variants", "RRTConnect-S,Line-S,G-L-S", "--baseline-time-limit-s", "10",
                 "--set", "pls.final_fallback_s=10"]) == 0
    s = json.loads((out / "summary.json").read_text())
    g = s["variants"]["G-L-S"]["table2"]["paired_vs"]
    assert set(g) == {"Line-S", "RRTConnect-S"}
    for d in g.values():
        assert set(d) == {"mean_s", "ci90_s", "problems"} and len(d["ci90_s"]) == 2
        assert d["problems"] == 2  # every variant reaches both goals with 10 s budgets
        assert d["ci90_s"][0] <= d["mean_s"] <= d["ci90_s"][1]
    assert set(s["variants"]["Line-S"]["table2"]["paired_vs"]) == {"RRTConnect-S"}
    det = json.loads((out / "details.json").read_text())
    assert det["variants"]["G-L-S"]["encode_ms"] > 0
    assert "Paired path time" in (out / "tables.md").read_text()


def test_models_evaluate_on_held_out_problems_writes_the_figures(tmp_path):
    src = share_dir() / "data" / "problems" / "detour_heldout30.jsonl"
    one = tmp_path / "one.jsonl"
    one.write_text("".join(src.read_text().splitlines(keepends=True)[:2]))
    out = tmp_path / "m.json"
    assert main(["models", "evaluate", "--problems", str(one), "--model", "models/pls_v0", "--measured", "4",
                 "--runs", "2", "--candidates", "16", "--json", str(out)]) == 0
    r = json.loads(out.read_text())
    for k in ("cvae_nearest_waypoint_rad", "line_nearest_waypoint_rad", "env_swap_shift_rad", "active_latent_dims",
              "spearman_within_request", "spearman_distance_within_request", "t95_coverage_deployed"):
        assert k in r
    assert r["problems"] == 2 and 0 <= r["active_latent_dims"] <= 8 and r["env_swap_shift_rad"] >= 0
    assert 0.0 <= r["t95_coverage_deployed"] <= 1.0 and r["deployed_runs"] >= 6
    assert "spearman_retest_within_request" in r and "spearman_ceiling_within_request" in r
