"""PLS end to end on the shipped model: selection rules, one cycle, a whole rollout, and
`pls eval --quick` writing the summary in its fixed shape."""

from __future__ import annotations

import json

import numpy as np
import pytest

from pls_planner.cli import main
from pls_planner.collision import CollisionWorld
from pls_planner.config import load_config, share_dir
from pls_planner.pls import PlsPlanner, Variant
from pls_planner.scene import load_problems
from pls_planner.selection import Selection, select

HARD = share_dir() / "data" / "problems" / "hard40.jsonl"


@pytest.fixture(scope="module")
def model():
    from pls_planner.learning.inference import SubgoalModel

    return SubgoalModel.load(share_dir() / "models" / "pls_v0")  # the CVAE and its estimators


def test_selection_rules():
    rng = np.random.default_rng(0)
    valid = np.array([True, True, False, True, True])
    t_start = np.array([0.01, 0.04, 0.001, 0.2, 0.03])
    t_goal = np.array([0.9, 0.5, 0.0, 0.1, 0.7])
    # goal-oriented: among fitting (0, 1, 4) the smallest goal t95 -> 1; the invalid 2 is never chosen
    assert select(Selection.GOAL_ORIENTED, valid, t_start, t_goal, 0.05, rng).index == 1
    picks = {select(Selection.BEST_EFFORT, valid, t_start, t_goal, 0.05, rng).index for _ in range(60)}
    assert picks == {0, 1, 4}
    # nothing fits: the smallest from-start t95 among the valid ones
    c = select(Selection.BEST_EFFORT, valid, t_start + 1.0, t_goal, 0.05, rng)
    assert c.index == 0 and not c.fits
    assert not select(Selection.RANDOM, np.zeros(5, bool), t_start, None, 0.05, rng).found
    picks = {select(Selection.RANDOM, valid, t_start, None, 0.05, rng).index for _ in range(80)}
    assert picks == {0, 1, 3, 4}


def test_variant_names():
    v = Variant.parse("G-N-S")
    assert v.selection is Selection.GOAL_ORIENTED and v.distribution == "normal" and v.shaping
    assert not Variant.parse("B-L").shaping and Variant.parse("RRTConnect").selection is None
    with pytest.raises(ValueError):
        Variant.parse("X-L-S")
    v = Variant.parse("G-L-S-V")
    assert v.line_check and v.shaping and v.name == "G-L-S-V" and not Variant.parse("G-L-S").line_check
    with pytest.raises(ValueError):
        Variant.parse("RRTConnect-V")


def test_line_check_step_takes_a_free_straight_segment_and_counts_its_time(robot, model):
    """With -V, a step whose goal is in plain sight is one straight segment, and the checks'
    time and count are the step's planning time and checks."""
    from pls_planner.scene import Scene

    cfg = load_config()
    planner = PlsPlanner(robot, model, cfg)
    ctx = planner.context(Scene())
    a = np.array([1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
    b = np.array([-1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
    from dataclasses import replace

    no_direct = replace(cfg.pls, direct_to_goal=False)  # so the t95 shortcut to the goal is not taken
    st = planner.step(ctx, a, b, np.random.default_rng(0), Variant.parse("G-L-S-V"), pcfg=no_direct)
    assert st.kind == "goal" and st.plan.planner == "line" and len(st.plan.path) == 2
    assert st.plan.checks >= 1 and st.plan.time_s > 0
    st2 = planner.step(ctx, a, b, np.random.default_rng(0), Variant.parse("G-L-S"), pcfg=no_direct)
    assert st2.kind == "subgoal" and "line" not in st2.plan.planner
    assert st.solved and ctx.world.path_valid(st.plan.path, cfg.planning.resolution_rad)
    np.testing.assert_allclose(st.plan.path[-1], st.target)


def test_rollout_reaches_goals_on_hard_problems(robot, model):
    cfg = load_config()
    problems, _ = load_problems(HARD)
    planner = PlsPlanner(robot, model, cfg)
    rng = np.random.default_rng(0)
    reached = 0
    for prob in problems[:4]:
        res = planner.solve(prob, rng, Variant.parse("G-L-S"))
        world = CollisionWorld(robot, prob.scene, cfg.collision)
        assert res.steps and res.trials <= cfg.pls.max_trials
        assert np.allclose(res.path[0], prob.start)
        assert world.path_valid(res.path, cfg.planning.resolution_rad)
        for st in res.steps:
            fallback = st.plan.planner.startswith("fallback:")
            assert st.kind in ("subgoal", "goal") and (np.isfinite(st.t95_start_s) or fallback) or st.n_valid == 0
        if res.reached_goal:
            reached += 1
            assert np.allclose(res.path[-1], prob.goal)
            assert res.planning_time_s == pytest.approx(sum(s.plan.time_s for s in res.steps) + res.shortcut_time_s)
    assert reached >= 2


def test_eval_quick_writes_summary_in_its_shape(tmp_path):
    out = tmp_path / "eval"
    assert main(["eval", str(HARD), "--quick", "--quick-problems", "2", "--runs", "2", "--out", str(out),
                 "--variants", "RRTConnect,Random,B-L-S,G-L-S,G-N-S"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert set(s) == {"problems", "runs", "variants", "reference_path_length_rad"}
    assert s["problems"] == 2 and s["runs"] == 2
    assert list(s["variants"]) == ["RRTConnect", "Random", "B-L-S", "G-L-S", "G-N-S"]
    for v in s["variants"].values():
        assert set(v["table1"]) == {"le_0.05", "le_0.1", "le_0.2", "mean_s", "std_s", "mean_checks"}
        assert set(v["table2"]) - {"paired_vs"} == {"success", "le_0.05", "le_0.1", "le_0.2", "path_time_s",
                                                    "subgoal_time_s", "path_length_rad"}
    assert s["variants"]["RRTConnect"]["table2"]["success"] >= 0.5  # 1 s budget: it times out on ~5% of hard runs
    assert 0.0 <= s["variants"]["RRTConnect"]["table1"]["le_0.05"] <= 1.0  # how slow is a measurement, not a test
    for f in ("tables.md", "cdf.png", "histogram.png", "details.json"):
        assert (out / f).stat().st_size > 0
    assert "Table II" in (out / "tables.md").read_text()


def test_eval_set_and_baseline_limit(tmp_path):
    """--set overrides a parameter of the config (validated like the file: a bad value is refused
    before any work), and --baseline-time-limit-s is recorded in the tables."""
    out = tmp_path / "eval"
    assert main(["eval", str(HARD), "--quick", "--quick-problems", "1", "--runs", "1", "--out", str(out),
                 "--variants", "RRTConnect,G-L-S", "--set", "pls.t_d_s=0.02", "--set", "pls.model_dir=models/pls_v2",
                 "--baseline-time-limit-s", "3"]) == 0
    assert "RRTConnect baselines: 3 s per plan" in (out / "tables.md").read_text()
    assert json.loads((out / "details.json").read_text())["baseline_time_limit_s"] == 3.0
    bad = tmp_path / "bad"
    assert main(["eval", str(HARD), "--quick", "--out", str(bad), "--set", "pls.t_d_s=-1"]) == 2
    assert not (bad / "summary.json").exists()


class _AlwaysFitsModel:
    """A model wrapper whose goal t95 always fits t_d: the rollout must still terminate when
    planning straight to the goal keeps failing."""

    def __init__(self, inner):
        self.inner = inner

    def encode(self, scene):
        return self.inner.encode(scene)

    def sample(self, emb, start, goal, n, rng):
        return self.inner.sample(emb, start, goal, n, rng)

    def t95(self, emb, from_q, to_q, dist="lognormal", confidence=0.95, conformal=True):
        return np.zeros(len(np.atleast_2d(to_q)))


@pytest.mark.timeout(300)
def test_rollout_terminates_when_the_direct_plan_keeps_failing(robot, model):
    from dataclasses import replace

    from pls_planner.scene import Obstacle, Problem, Scene

    cfg = load_config()
    cfg = replace(cfg, pls=replace(cfg.pls, max_trials=3, subgoal_time_limit_s=0.05))
    a = np.array([1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
    b = np.array([-1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
    tool = robot.fk(b)[:3, 3]
    # the goal is free but walled in: every plan to it times out
    walls = tuple(Obstacle("box", (tool[0] + dx, tool[1] + dy, tool[2], 0, 0, 0, 1), size=(0.05, 0.05, 1.5))
                  for dx, dy in ((0.35, 0), (-0.35, 0), (0, 0.35), (0, -0.35)))
    prob = Problem("walled", Scene(walls), tuple(a), tuple(b))
    res = PlsPlanner(robot, _AlwaysFitsModel(model), cfg).solve(prob, np.random.default_rng(0), Variant.parse("G-L-S"))
    assert res.trials <= 3 and len(res.steps) <= 2 * 3 + 1


class _FoldedModel:
    """Every candidate self-collides and nothing fits t_d: no subgoal is ever planned to."""

    def __init__(self, inner):
        self.inner = inner

    def encode(self, scene):
        return self.inner.encode(scene)

    def sample(self, emb, start, goal, n, rng):
        return np.tile([0.0, -1.57, 3.1, 0.0, 0.0, 0.0], (n, 1))

    def t95(self, emb, from_q, to_q, dist="lognormal", confidence=0.95, conformal=True):
        return np.full(len(np.atleast_2d(to_q)), 10.0)


def test_final_fallback_plans_to_the_goal_when_the_trials_are_spent(robot, model):
    from dataclasses import replace

    from pls_planner.scene import Problem, Scene

    base = load_config()
    a = (1.2, -1.2, 1.2, -1.57, -1.57, 0.0)
    b = (-1.2, -1.2, 1.2, -1.57, -1.57, 0.0)
    prob = Problem("free", Scene(), a, b)
    off = replace(base, pls=replace(base.pls, final_fallback_s=0.0, max_trials=2))
    res = PlsPlanner(robot, _FoldedModel(model), off).solve(prob, np.random.default_rng(0), Variant.parse("G-L-S"))
    assert not res.reached_goal and res.trials == 2
    on = replace(off, pls=replace(off.pls, final_fallback_s=1.0))
    res = PlsPlanner(robot, _FoldedModel(model), on).solve(prob, np.random.default_rng(0), Variant.parse("G-L-S"))
    assert res.reached_goal and res.steps[-1].plan.planner.startswith("fallback:")
    np.testing.assert_allclose(res.path[-1], b)
    assert res.planning_time_s == pytest.approx(sum(s.plan.time_s for s in res.steps) + res.shortcut_time_s)
    early = replace(on, pls=replace(on.pls, max_trials=8, fallback_after_failures=1))
    res = PlsPlanner(robot, _FoldedModel(model), early).solve(prob, np.random.default_rng(0), Variant.parse("G-L-S"))
    assert res.reached_goal and res.trials == 1  # the first failed step sends it to the fallback


def test_shortcut_path_is_shorter_free_and_counted_in_the_path_time(robot, model):
    """pls.shortcut_path: the reached path keeps its ends, is no longer than the raw one, every
    edge of it is collision-free, and the shortening's time is part of the path time."""
    from dataclasses import replace

    base = load_config()
    cfg = replace(base, pls=replace(base.pls, shortcut_path=True, t_d_s=0.01))
    problems, _ = load_problems(HARD)
    prob = problems[0]
    planner = PlsPlanner(robot, model, cfg)
    ctx = planner.context(prob.scene)
    res = planner.solve(prob, np.random.default_rng(0), Variant.parse("G-L-S"), ctx)
    assert res.reached_goal and res.raw_path is not None
    np.testing.assert_allclose(res.path[0], prob.start)
    np.testing.assert_allclose(res.path[-1], prob.goal)
    assert res.path_length_rad <= res.raw_path_length_rad + 1e-9
    assert all(ctx.world.motion_valid(a, b, cfg.planning.resolution_rad) for a, b in zip(res.path[:-1], res.path[1:]))
    assert res.shortcut_time_s > 0
    assert res.planning_time_s == pytest.approx(sum(s.plan.time_s for s in res.steps) + res.shortcut_time_s)
    off = PlsPlanner(robot, model, replace(cfg, pls=replace(cfg.pls, shortcut_path=False)))
    res = off.solve(prob, np.random.default_rng(0), Variant.parse("G-L-S"), ctx)
    assert res.raw_path is None and res.shortcut_time_s == 0.0


class _TwoCandidatesModel:
    """Proposes only two configurations, both fitting t_d; the first is nearer the goal."""

    def __init__(self, inner, first, second):
        self.inner, self.cands = inner, np.array([first, second], dtype=float)

    def encode(self, scene):
        return self.inner.encode(scene)

    def sample(self, emb, start, goal, n, rng):
        return self.cands[np.arange(n) % 2]

    def t95(self, emb, from_q, to_q, dist="lognormal", confidence=0.95, conformal=True):
        to_q = np.atleast_2d(to_q)
        return 0.001 + 0.001 * (np.linalg.norm(to_q - self.cands[1], axis=1) < 1e-9)


def test_avoid_failed_subgoals_and_t95_scaled_subgoal_limit(robot, model):
    """pls.avoid_failed_rad: a subgoal that failed from the current state is not chosen again;
    pls.subgoal_limit_t95_factor: a subgoal plan's budget follows its predicted t95 within the limits."""
    from dataclasses import replace

    from pls_planner.pls import subgoal_time_limit
    from pls_planner.scene import Scene

    base = load_config()
    cfg = replace(base, pls=replace(base.pls, avoid_failed_rad=0.1, direct_to_goal=False))
    first = np.array([0.5, -1.2, 1.2, -1.57, -1.57, 0.0])
    second = np.array([-0.5, -1.2, 1.2, -1.57, -1.57, 0.0])
    planner = PlsPlanner(robot, _TwoCandidatesModel(model, first, second), cfg)
    ctx = planner.context(Scene())
    cur, goal = np.array([0.0, -1.2, 1.2, -1.57, -1.57, 0.0]), np.array([1.0, -1.2, 1.2, -1.57, -1.57, 0.0])
    rng = np.random.default_rng(0)
    v = Variant.parse("G-L-S")
    # goal-oriented picks the one nearer the goal ...
    np.testing.assert_allclose(planner.step(ctx, cur, goal, rng, v).target, first)
    # ... unless it failed from here; with avoidance off, it is chosen again
    np.testing.assert_allclose(planner.step(ctx, cur, goal, rng, v, avoid=[first + 0.01]).target, second)
    off = PlsPlanner(robot, planner.model, replace(cfg, pls=replace(cfg.pls, avoid_failed_rad=0.0)))
    np.testing.assert_allclose(off.step(ctx, cur, goal, rng, v, avoid=[first]).target, first)
    p = replace(base.pls, subgoal_time_limit_s=0.1, subgoal_limit_t95_factor=4.0, subgoal_limit_min_s=0.02)
    assert subgoal_time_limit(p, 0.001) == pytest.approx(0.02)
    assert subgoal_time_limit(p, 0.01) == pytest.approx(0.04)
    assert subgoal_time_limit(p, 0.5) == pytest.approx(0.1)
    assert subgoal_time_limit(replace(p, subgoal_limit_t95_factor=0.0), 0.01) == pytest.approx(0.1)


def test_final_fallback_range_shaped_first(robot, model):
    """pls.final_fallback_shaped_s: the fallback first plans inside the range-shaped box."""
    from dataclasses import replace

    from pls_planner.planning import shaped_bounds

    base = load_config()
    problems, _ = load_problems(HARD)
    prob = problems[0]
    cfg = replace(base, pls=replace(base.pls, final_fallback_s=5.0, final_fallback_shaped_s=5.0, max_trials=1))
    res = PlsPlanner(robot, _FoldedModel(model), cfg).solve(prob, np.random.default_rng(0), Variant.parse("G-L-S"))
    assert res.reached_goal and res.steps[-1].plan.planner.startswith("fallback:")
    lo, hi = shaped_bounds(prob.start, prob.goal, base.range_shaping.padding_rad, robot.lower, robot.upper)
    assert np.all(res.path >= lo - 1e-9) and np.all(res.path <= hi + 1e-9)
    # after failed plans in a row the shaped boxes are what failed: the fallback goes full range
    planner = PlsPlanner(robot, _FoldedModel(model), replace(cfg, pls=replace(cfg.pls, max_trials=8, fallback_after_failures=2)))
    calls = []
    plan_to = planner.plan_to
    planner.plan_to = lambda ctx, cur, target, shaping, *a, **k: calls.append(shaping) or plan_to(ctx, cur, target, shaping, *a, **k)
    res = planner.solve(prob, np.random.default_rng(0), Variant.parse("G-L-S"))
    assert res.reached_goal and res.trials == 2 and calls == [False]


def test_stored_reference_is_used_by_eval(tmp_path):
    """pls problems --add-reference stores the best BIT* length (and its shortcut) in each
    problem; pls eval then reports that stored value instead of planning its own."""
    src = share_dir() / "data" / "problems" / "example.jsonl"
    ref_file = tmp_path / "ref.jsonl"
    assert main(["problems", "--add-reference", str(src), "--reference-time-limit-s", "0.3", "--reference-runs", "2",
                 "--out", str(ref_file)]) == 0
    problems, errors = load_problems(ref_file)
    assert not errors and problems
    assert main(["problems", "--add-reference", str(src), "--reference-runs", "0", "--out", str(tmp_path / "x.jsonl")]) == 2
    refs = [p.meta["reference"] for p in problems]
    solved = [r for r in refs if r["path_length_rad"] is not None]
    assert solved and all(r["shortcut_path_length_rad"] <= r["path_length_rad"] + 1e-6 for r in solved)
    one = tmp_path / "one.jsonl"
    first = next(line for line, r in zip(ref_file.read_text().splitlines(), refs) if r["path_length_rad"] is not None)
    one.write_text(first + "\n")
    out = tmp_path / "eval"
    assert main(["eval", str(one), "--quick", "--runs", "1", "--out", str(out), "--variants", "RRTConnect,G-L-S",
                 "--set", "pls.shortcut_path=true"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["reference_path_length_rad"] == pytest.approx(solved[0]["shortcut_path_length_rad"])
    details = json.loads((out / "details.json").read_text())
    assert details["reference"]["stored"] == 1 and details["shortcut_path"] is True
    g = details["variants"]["G-L-S"]
    assert g["length_ratio_to_reference"] == pytest.approx(
        summary["variants"]["G-L-S"]["table2"]["path_length_rad"] / summary["reference_path_length_rad"])
    assert g["raw_path_length_rad"] >= summary["variants"]["G-L-S"]["table2"]["path_length_rad"] - 1e-9
    assert sum(g["path_time_breakdown_s"].values()) == pytest.approx(summary["variants"]["G-L-S"]["table2"]["path_time_s"])
    assert "stored in the problem file" in (out / "tables.md").read_text()


def test_direct_attempt_skips_the_model_when_it_solves_and_counts_its_time_when_not(robot, model):
    """``pls.direct_attempt_s``: an easy goal is reached by the attempt alone, with no inference
    and no scene encoding; on a hard problem the failed attempt's time is part of the step that
    goes on to a subgoal, and the rollout still reaches the goal."""
    from dataclasses import replace

    from pls_planner.scene import Scene

    cfg = load_config()
    easy = replace(cfg, pls=replace(cfg.pls, direct_attempt_s=0.5))
    planner = PlsPlanner(robot, model, easy)
    ctx = planner.context(Scene())
    a = np.array([1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
    b = np.array([-1.2, -1.2, 1.2, -1.57, -1.57, 0.0])
    assert planner.config_variant().direct_attempt and Variant.parse("Line-S-D").proposer == "line"
    st = planner.step(ctx, a, b, np.random.default_rng(0), Variant.parse("T-L-S-D"))
    assert st.kind == "goal" and st.solved and st.inference_s == 0.0 and not ctx.encoded
    from pls_planner.scene import Problem

    res = planner.solve(Problem("easy", Scene(), tuple(a), tuple(b)), np.random.default_rng(0),
                        Variant.parse("T-L-S-D"), ctx)
    assert res.reached_goal and len(res.steps) == 1 and res.inference_s == 0.0 and not ctx.encoded
    assert res.raw_path is None and res.shortcut_time_s == 0.0  # one plan: RRTConnect's own path, not shortened
    prob = load_problems(HARD)[0][0]
    short = replace(cfg, pls=replace(cfg.pls, direct_attempt_s=1e-4))  # too short to solve a hard problem
    planner = PlsPlanner(robot, model, short)
    ctx = planner.context(prob.scene)
    st = planner.step(ctx, prob.start, prob.goal, np.random.default_rng(1), Variant.parse("G-L-S-D"))
    assert st.kind == "subgoal" and st.plan.planner.startswith("direct+") and st.inference_s > 0
    assert ctx.encoded and ctx.encode_s > 0
    res = planner.solve(prob, np.random.default_rng(2), Variant.parse("G-L-S-D"), ctx)
    assert res.reached_goal and res.encode_s == ctx.encode_s
    assert not Variant.parse("G-L-S").direct_attempt and Variant.parse("G-L-S-V-D").line_check
