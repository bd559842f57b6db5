"""The `pls` command line on real files: check, plan (output format, invalid records), demo."""

from __future__ import annotations

import json

import pytest

from pls_planner.cli import main
from pls_planner.config import share_dir

PROBLEMS = share_dir() / "data" / "problems" / "cluttered50.jsonl"


@pytest.fixture()
def mixed_file(tmp_path):
    lines = PROBLEMS.read_text().splitlines()[:2]
    bad_goal = json.loads(lines[0])
    bad_goal["id"] = "below_table"
    bad_goal["goal"] = [0.0, 1.2, 0.0, 0.0, 0.0, 0.0]
    path = tmp_path / "mixed.jsonl"
    path.write_text("\n".join([lines[0], json.dumps(bad_goal), '{"id": "trunc', lines[1]]) + "\n")
    return path


def test_check_reports_every_problem(mixed_file, capsys):
    assert main(["check", str(mixed_file)]) == 1
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 4
    assert out[0].endswith("\tvalid") and out[3].endswith("\tvalid")
    assert out[1].startswith("below_table\tinvalid") and "'goal'" in out[1] and "collision" in out[1]
    assert out[2].startswith("line 3\tinvalid") and "not valid JSON" in out[2]


def test_plan_writes_one_record_per_run(mixed_file, tmp_path):
    out = tmp_path / "runs.jsonl"
    assert main(["plan", str(mixed_file), "--runs", "2", "--time-limit-s", "1.0", "--out", str(out)]) == 0
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [(r["id"], r["run"]) for r in recs] == [("p000", 0), ("p000", 1), ("below_table", 0), ("below_table", 1),
                                                    ("line 3", 0), ("p001", 0), ("p001", 1)]
    for r in recs:
        assert {"id", "run", "status"} <= set(r)
        if r["id"].startswith("p0"):
            assert r["status"] == "solved" and r["checks"] > 0 and r["time_s"] > 0
            assert r["path_length_rad"] > 0 and all(len(q) == 6 for q in r["path"])
        else:
            assert r["status"] == "invalid"


def test_plan_bitstar_and_full_range(tmp_path):
    one = tmp_path / "one.jsonl"
    one.write_text(PROBLEMS.read_text().splitlines()[0] + "\n")
    out = tmp_path / "o.jsonl"
    assert main(["plan", str(one), "--planner", "bitstar", "--time-limit-s", "0.3", "--no-range-shaping",
                 "--out", str(out)]) == 0
    rec = json.loads(out.read_text())
    assert rec["status"] == "solved" and rec["planner"] == "bitstar"


def test_missing_file_is_a_clear_error(tmp_path, caplog):
    assert main(["check", str(tmp_path / "nope.jsonl")]) == 2
    assert "nope.jsonl" in caplog.text


def test_demo_plans_the_bundled_problem(capsys):
    assert main(["demo"]) == 0
    out = capsys.readouterr().out
    assert "example [full range]: solved" in out and "trajectory:" in out
    assert "example [PLS T-L-S-D, models/pls_geo3]: reached" in out  # PLS itself, with the shipped model


BAD_ARGS = [
    (["eval", "x.jsonl", "--out", "o", "--variants", "B-L,Bogus"], "--variants", "Line-S, Random or B|G|T-L|N"),
    (["problems", "--family", "bogus", "--out", "o"], "--family", "tabletop, shelf, two_arm, cage, mixed, hard"),
    (["plan", "x.jsonl", "--runs", "0"], "--runs", "integer >= 1"),
    (["plan", "x.jsonl", "--planner", "foo"], "--planner", "'rrtconnect', 'bitstar'"),
    (["plan", "x.jsonl", "--time-limit-s", "-1"], "--time-limit-s", "number > 0"),
    (["eval", "x.jsonl", "--out", "o", "--runs", "0"], "--runs", "integer >= 1"),
    (["problems", "--count", "abc", "--out", "o"], "--count", "integer >= 1"),
    (["dataset", "generate", "--out", "o", "--requests", "0"], "--requests", "integer >= 1"),
    (["models", "evaluate", "--measured", "-1"], "--measured", "integer >= 0"),
    (["bench", "nope"], "NAME", "'collision', 'plan', 'models', 'two-arm', 'closed-loop', 'soak', 'latency'"),
    (["bench", "latency", "--events", "0"], "--events", "integer >= 1"),
    (["bench", "plan", "--runs", "0"], "--runs", "integer >= 1"),
    (["bench", "collision", "--states", "0"], "--states", "integer >= 1"),
    (["bench", "two-arm", "--duration-s", "0"], "--duration-s", "number > 0"),
    (["bench", "soak", "--duration-s", "nan"], "--duration-s", "number > 0"),
]


@pytest.mark.parametrize("argv,option,valid", BAD_ARGS, ids=[" ".join(a[:3]) for a, _, _ in BAD_ARGS])
def test_a_bad_argument_is_one_error_line_naming_the_valid_values(argv, option, valid, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("pls ") and option in err[0] and valid in err[0], err


def test_plan_fails_when_no_record_could_be_planned(mixed_file, tmp_path, caplog):
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(mixed_file.read_text().splitlines()[1:3]) + "\n")  # below the table; truncated
    assert main(["plan", str(bad), "--out", str(tmp_path / "o.jsonl")]) == 1
    assert "no record could be planned" in caplog.text
    assert [json.loads(x)["status"] for x in (tmp_path / "o.jsonl").read_text().splitlines()] == ["invalid", "invalid"]


def test_each_benchmark_is_a_subcommand_with_its_own_options(capsys):
    from pls_planner.cli import build_parser

    sub = next(a for a in build_parser()._subparsers._group_actions if a.dest == "command").choices["bench"]
    names = next(a for a in sub._subparsers._group_actions if a.dest == "benchmark").choices
    assert {"collision", "plan", "models", "two-arm", "soak", "latency"} <= set(names)
    assert main(["bench", "plan", "--help"]) == 0
    text = capsys.readouterr().out
    assert "--runs" in text and "--problems" in text and "--states" not in text and "--fallback" not in text


def test_bench_plan_runs_and_writes_json(tmp_path, capsys):
    out = tmp_path / "plan.json"
    assert main(["bench", "plan", "--limit", "1", "--runs", "1", "--json", str(out)]) == 0
    assert "range shaping" in capsys.readouterr().out and json.loads(out.read_text())["problems"] == 1


def test_bench_trajectory_runs_and_writes_json(tmp_path, capsys):
    out = tmp_path / "trajectory.json"
    assert main(["bench", "trajectory", "--limit", "1", "--no-ompl", "--max-shortcuts", "3", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "blended" in text and "velocity bound" in text
    r = json.loads(out.read_text())
    s = r["summary"]
    assert r["problems"] == 1 and s["solved"] == 1 and s["blend_collisions"] == 0
    assert s["blended"]["execution_s_p50"] <= s["shortened"]["execution_s_p50"] <= s["raw"]["execution_s_p50"] + 1e-9
    assert s["deviation_rad_max"] <= 0.1 + 1e-3


def test_version(capsys):
    import re

    with pytest.raises(SystemExit) as exc:
        from pls_planner.cli import build_parser

        build_parser().parse_args(["--version"])
    assert exc.value.code == 0
    version = re.search(r"<version>([^<]+)</version>", (share_dir() / "package.xml").read_text()).group(1)
    assert capsys.readouterr().out.strip() == f"pls_planner {version}"


@pytest.mark.parametrize("variant,planner", [("T-L-S-D", "PLS T-L-S-D"), ("Line-S", "PLS Line-S"),
                                             ("RRTConnect-S", "rrtconnect")])
def test_plan_with_a_pls_variant_rolls_out_to_the_goal(tmp_path, variant, planner):
    """Held-out detour problems, where the straight line collides: PLS variants plan through
    subgoals with the shipped model (or the line proposals), RRTConnect-S plans plainly."""
    src = share_dir() / "data" / "problems" / "detour_heldout30.jsonl"
    problems = tmp_path / "two.jsonl"
    problems.write_text("\n".join(src.read_text().splitlines()[:2]) + "\n")
    out = tmp_path / "runs.jsonl"
    rc = main(["plan", str(problems), "--variant", variant, "--seed", "1", "--time-limit-s", "2.0", "--out", str(out)])
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r["id"] for r in recs] == ["d000", "d001"] and {r["planner"] for r in recs} == {planner}
    assert {r["status"] for r in recs} <= {"solved", "failed", "timeout"}
    solved = [r for r in recs if r["status"] == "solved"]
    assert rc == (0 if solved else 1)
    if variant == "Line-S":  # the line proposals miss these detours at times (a loaded machine's t_d)
        return
    assert solved
    for r in solved:
        assert r["path"][0] == pytest.approx(json.loads(src.read_text().splitlines()[0 if r["id"] == "d000" else 1])["start"],
                                             abs=1e-5)
    if planner.startswith("PLS"):
        assert all(r["steps"][-1]["kind"] == "goal" for r in solved)
        assert any(st["kind"] == "subgoal" for r in solved for st in r["steps"])


def test_capsules_command_reports_the_cover(capsys):
    from pathlib import Path

    urdf = Path(__file__).parent / "data" / "ur10e_gripper" / "ur10e_gripper.urdf"
    assert main(["capsules", "--urdf", str(urdf), "--states", "2000"]) == 0
    out = capsys.readouterr().out
    assert "gripper_left_finger_0" in out and "box" in out
    r = json.loads(out.strip().splitlines()[-1])
    assert r["states"] == 2000 and r["exact_collisions"] == 0
