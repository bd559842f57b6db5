"""``pls bench closed-loop`` with a model directory per mode: two models side by side in one
interleaved run, each planning with its own model in the node's cycle."""

from pls_planner.config import load_config, share_dir
from pls_planner.lab.bench.closed_loop import bench_closed_loop, run_problem
from pls_planner.lab.bench.two_arm import node_settings
from pls_planner.scene import load_problems


def test_two_model_directories_in_one_run():
    cfg = load_config()
    problems, errors = load_problems(share_dir() / "data" / "problems" / "example.jsonl")
    assert not errors
    modes = ("line", "pls@models/pls_geo2", "pls@models/pls_geo")
    s = bench_closed_loop(problems, cfg, node_settings(None), modes, runs=1, progress=False)
    assert list(s["modes"]) == list(modes)
    assert all(s["modes"][m]["reached_pct"] == 100.0 and s["modes"][m]["collisions"] == 0 for m in modes)
    assert "pls@models/pls_geo2_vs_pls@models/pls_geo" in s["paired"]


def test_an_unknown_mode_is_refused():
    import pytest

    cfg = load_config()
    problems, _ = load_problems(share_dir() / "data" / "problems" / "example.jsonl")
    with pytest.raises(ValueError, match="pls@MODEL_DIR"):
        run_problem(problems[0], None, cfg, node_settings(None), {}, "bogus@models/pls_geo2", 0)
