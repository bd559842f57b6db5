"""``pls bench NAME``: one subcommand per benchmark, each printing figures and ratios against a
baseline measured in the same run."""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from .cli_args import COUNT, COUNT0, add_config, positive_float, write_json
from .config import load_config, resolve_model_dir, share_dir

__all__ = ["add_bench"]

log = logging.getLogger("pls")


def _cmd_bench_collision(args) -> int:
    """``pls bench collision``: state checks per second (pls_planner/lab/bench/collision_plan.py)."""
    from .lab.bench import collision_plan as bench

    cfg = load_config(args.config)
    backends = _backends(args.backend) if args.backend else [cfg.collision.backend]
    r = bench.bench_collision(cfg, n_states=args.states, backends=backends)
    print(bench.format_collision(r))
    if args.oracle_states:
        r["oracle"] = _oracle(cfg, args.oracle_states, args.oracle_sets)
    write_json(args.json, r)
    return 0 if not any(v["misses"] for v in r.get("oracle", {}).values()) else 1


def _backends(text: str) -> list[str]:
    names = [b.strip() for b in text.split(",") if b.strip()]
    bad = [b for b in names if b not in ("compiled", "coal")]
    if bad or not names:
        raise SystemExit(f"--backend(s): expected compiled and/or coal, got {text!r}")
    return names


def _oracle(cfg, states: int, sets: str) -> dict:
    """The compiled checker against coal on ``states`` states per scene family and per problem
    set (half uniform, half near a boundary); prints the table, returns the figures."""
    from .lab.bench import collision_oracle as co
    from .robots import load_robot
    from .scene import load_problems

    robot = load_robot(cfg.robot)
    rows = {}
    for fam, tally in co.oracle_families(robot, cfg.collision, states).items():
        rows[fam] = tally.to_json()
    for name in [s for s in sets.split(",") if s]:
        path = Path(name)
        if not path.is_file():
            path = share_dir() / "data" / "problems" / f"{name}.jsonl"
        problems, _ = load_problems(path)
        rows[path.stem] = co.oracle_problems(robot, cfg.collision, problems, states).to_json()
    print(co.format_oracle(rows))
    return rows


def _problems(args) -> list:
    """The problems of ``--problems`` (unreadable records logged and left out), the first
    ``--limit`` of them when it is given."""
    from .scene import load_problems

    problems, errors = load_problems(args.problems)
    for e in errors:
        log.error("%s", e)
    return problems[: args.limit] if args.limit else problems


def _cmd_bench_plan(args) -> int:
    """``pls bench plan``: RRTConnect with and without range shaping on a problem file."""
    from .lab.bench import collision_plan as bench

    cfg = load_config(args.config)
    problems = _problems(args)
    backends = _backends(args.backends) if args.backends else None
    modes = {"both": bench.PLAN_MODES, "shaped": ("range_shaped",), "full": ("full_range",)}[args.modes]
    if args.time_limit_s:
        cfg = replace(cfg, planning=replace(cfg.planning, time_limit_s=args.time_limit_s))
    r = bench.bench_plan(problems, cfg, runs=args.runs, backends=backends, modes=modes)
    print(bench.format_plan(r))
    write_json(args.json, r)
    return 0 if r["problems"] else 1


def _cmd_bench_trajectory(args) -> int:
    """``pls bench trajectory``: execution time of raw, vertex-skipped, shortened and blended paths."""
    from .lab.bench.trajectory import bench_trajectory, format_trajectory

    cfg = load_config(args.config)
    problems = _problems(args)
    r = bench_trajectory(problems, cfg, plan_time_s=args.plan_time_s, shorten_time_s=args.shorten_time_s,
                         max_shortcuts=args.max_shortcuts, seed=args.seed, ompl=not args.no_ompl,
                         ompl_time_s=args.ompl_time_s, topp=not args.no_topp)
    print(format_trajectory(r))
    write_json(args.json, r)
    return 0 if r["summary"]["solved"] and r["summary"]["blend_collisions"] == 0 else 1


def _cmd_bench_soak(args) -> int:
    """``pls bench soak``: the node over DDS for a long run (pls_planner/lab/bench/ros/soak.py)."""
    from .lab.bench.ros.soak import format_soak, run_soak  # rclpy only here

    r = run_soak(args.duration_s, fallback=args.fallback, config=args.config, in_process=args.in_process, logs=args.out)
    print(format_soak(r))
    write_json(args.json, r)
    return 0 if r["cycle_errors"] == 0 and r["callback_errors"] == 0 and r["contacts"] == 0 else 1


def _cmd_bench_load(args) -> int:
    """``pls bench load``: the node under message load, as its own process (pls_planner/lab/bench/ros/load.py)."""
    from .lab.bench.ros.load import format_load, run_load_bench  # rclpy only here

    if args.own_hz or args.other_hz:  # the driver's rates: idle CPU, goal latency, holds, gaps
        from .lab.bench.ros.rates import format_rates, run_rates_bench

        r = run_rates_bench(args.own_hz or 500.0, args.other_hz or 500.0, phase_s=args.duration_s, events=args.events,
                            config=args.config, fallback=args.fallback,
                            modes=("polled", "callback") if args.compare else ("polled",))
        print(format_rates(r))
        write_json(r, args.json)
        return 0 if all(r["targets"].values()) else 1
    r = run_load_bench(args.duration_s, extra_hz=args.extra_hz, fallback=args.fallback, config=args.config)
    print(format_load(r))
    write_json(args.json, r)
    return 0


def _cmd_bench_two_arm(args) -> int:
    """``pls bench two-arm``: the node's cycle in closed loop on randomized two-arm scenarios, PLS
    and the RRTConnect fallback (baseline) on the same scenarios (pls_planner/lab/bench/two_arm.py)."""
    from .lab.bench.two_arm import CORE_LOG, MODES, bench_two_arm, format_two_arm, node_settings

    cfg = load_config(args.config)
    settings = node_settings(args.config)
    runs = args.runs or (3 if args.quick else 100)
    modes = MODES if args.mode == "both" else (args.mode,)
    if args.modes:
        modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    if not args.verbose:
        CORE_LOG.setLevel(logging.ERROR)  # the cores' holds and replans: hundreds of lines per run
    model = None
    if any(m.startswith("pls") for m in modes) and args.model:
        model = resolve_model_dir(args.model)
    summary = bench_two_arm(runs, args.seed, cfg, settings, modes, out=args.out, model=model,
                            duration_s=args.duration_s)
    print(format_two_arm(summary))
    if args.out:
        print(f"wrote {args.out}/summary.json, runs.csv, cycles.csv, two_arm.png")
    write_json(args.json, summary)
    return 0


def _cmd_bench_closed_loop(args) -> int:
    """``pls bench closed-loop``: the node's cycle in closed loop on the simulated clock on a problem
    file, per mode (pls_planner/lab/bench/closed_loop.py)."""
    from .scene import load_problems
    from .lab.bench.closed_loop import CORE_LOG, bench_closed_loop, format_closed_loop
    from .lab.bench.two_arm import node_settings

    cfg = load_config(args.config)
    settings = node_settings(args.config)
    problems, errors = load_problems(args.problems)
    if errors:
        raise SystemExit(f"{args.problems}: {errors[0]}")
    if args.limit:
        problems = problems[:args.limit]
    if not args.verbose:
        CORE_LOG.setLevel(logging.ERROR)
    modes = tuple(m.strip() for m in args.modes.split(",") if m.strip())
    summary = bench_closed_loop(problems, cfg, settings, modes, runs=args.runs, seed=args.seed,
                                duration_s=args.duration_s, out=args.out)
    summary["problems_file"] = str(args.problems)
    print(format_closed_loop(summary))
    write_json(args.json, summary)
    return 0


def _cmd_bench_latency(args) -> int:
    """``pls bench latency``: the node's reaction times as its own process, unpinned and pinned."""
    from .errors import ConfigError
    from .lab.bench.ros.latency import format_table, run_latency_bench  # rclpy only here

    from .lab.bench.ros.latency import MODES

    if args.events < 1:
        raise ConfigError(f"--events must be >= 1, got {args.events}")
    bad = [m for m in args.modes.split(",") if m not in MODES]
    if bad:
        raise ConfigError(f"--modes: {bad} not among {list(MODES)}")
    report = run_latency_bench(Path(args.out or "out/bench_latency"), events=args.events, config=args.config,
                 modes=tuple(args.modes.split(",")), cpu=args.cpu)
    print(format_table(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


def _cmd_bench_models(args) -> int:
    """``pls bench models``: scene-encoding and 64-candidate timings of a model directory."""
    from .lab.bench.models import bench_models, format_bench

    model = args.model or str(share_dir() / "models" / "pls_v0")
    r = bench_models(model, n=args.candidates, repeats=args.repeats, backend=args.backend)
    print(format_bench(r))
    write_json(args.json, r)
    return 0


def _cmd_bench_startup(args) -> int:
    """``pls bench startup``: the node's start-up time and RSS per collision backend."""
    from .lab.bench.ros import startup as sb

    r = sb.bench_startup(_backends(args.backends), runs=args.runs)
    print(sb.format_startup(r))
    write_json(args.json, r)
    return 0


def add_bench(sub) -> None:
    """``pls bench NAME``: one subcommand per benchmark, each with its own options. A new one is
    a ``_cmd_bench_NAME(args)`` and a ``bench(...)`` call here."""
    b = sub.add_parser("bench", help="benchmarks, one subcommand each (pls bench NAME --help)",
                       description="Benchmarks: each prints figures and ratios against a baseline measured in the same run.")
    bs = b.add_subparsers(dest="benchmark", required=True, metavar="NAME")

    def bench(name: str, fn, text: str) -> argparse.ArgumentParser:
        p = bs.add_parser(name, help=text, description=text)
        p.add_argument("--json", help="also write the figures as JSON here")
        add_config(p)
        p.set_defaults(fn=fn)
        return p

    p = bench("collision", _cmd_bench_collision, "collision checks per second: broad phase vs every pair, single vs batch")
    p.add_argument("--states", type=COUNT, default=20000, help="random states checked (20000)")
    p.add_argument("--backend", help="collision backends side by side, comma-separated: compiled,coal "
                                     "(default: collision.backend of the config)")
    p.add_argument("--oracle-states", type=COUNT0, default=0,
                   help="also compare the compiled checker with coal on N states per scene family and per "
                        "problem set (0: no comparison); exit status 1 on any state free under it that coal "
                        "calls colliding")
    p.add_argument("--oracle-sets", default="hard40_shaped,detour_heldout30",
                   help="problem sets of the comparison: names in data/problems or files (comma-separated)")

    p = bench("plan", _cmd_bench_plan, "RRTConnect on a problem file, with and without range shaping")
    p.add_argument("--problems", default=str(share_dir() / "data" / "problems" / "cluttered50.jsonl"))
    p.add_argument("--runs", type=COUNT, default=3, help="runs per problem (3)")
    p.add_argument("--limit", type=COUNT0, default=0, help="first N problems only (0: all)")
    p.add_argument("--backends", help="collision backends in one interleaved run, comma-separated: "
                                      "compiled,coal (default: collision.backend of the config)")
    p.add_argument("--modes", choices=["both", "shaped", "full"], default="both",
                   help="range-shaped, full-range or both (both)")
    p.add_argument("--time-limit-s", type=positive_float, default=None, help="budget of each plan "
                                                                             "(default planning.time_limit_s)")

    p = bench("models", _cmd_bench_models, "a model's scene encoding and candidate batch timings")
    p.add_argument("--model", help="model directory (default models/pls_v0)")
    p.add_argument("--candidates", type=COUNT, default=64, help="candidates per batch (64)")
    p.add_argument("--repeats", type=COUNT, default=200, help="timed calls per figure (200)")
    p.add_argument("--backend", choices=["auto", "onnx", "torch"], default="auto",
                   help="onnxruntime on the ONNX export (the node's; auto when there is one) or torch on weights.pt")

    p = bench("two-arm", _cmd_bench_two_arm, "the node's cycle in closed loop on randomized two-arm scenarios, "
              "PLS against the RRTConnect fallback on the same scenarios")
    p.add_argument("--runs", type=COUNT, default=None, help="scenarios (100; 3 with --quick)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first scenario (run i: seed + i)")
    p.add_argument("--mode", choices=["both", "pls", "rrtconnect"], default="both",
                   help="PLS, the RRTConnect fallback, or both on the same scenarios (default)")
    p.add_argument("--modes", help="comma-separated modes instead of --mode: pls, rrtconnect, and each with -stop "
                   "(the cycle that stops at every corner and plans each step from rest), e.g. pls,pls-stop")
    p.add_argument("--model", help="model directory (default pls.model_dir of the config)")
    p.add_argument("--duration-s", type=positive_float, default=30.0, help="give up a run after this, simulated (30)")
    p.add_argument("--out", help="write summary.json, runs.csv, cycles.csv and two_arm.png here")
    p.add_argument("--quick", action="store_true", help="3 runs unless --runs")

    p = bench("closed-loop", _cmd_bench_closed_loop, "the node's cycle in closed loop on the simulated clock on a "
              "problem file (the scene static, its second arm standing), per mode")
    p.add_argument("--problems", required=True, help="problem file (JSONL)")
    p.add_argument("--modes", default="pls,line,rrtconnect", help="comma-separated: pls, line, rrtconnect, each "
                   "also with -stop (the cycle that stops at every corner), and pls@MODEL_DIR (PLS with that model); "
                   "default pls,line,rrtconnect")
    p.add_argument("--runs", type=COUNT, default=3, help="runs per problem and mode (3)")
    p.add_argument("--duration-s", type=positive_float, default=30.0, help="give up a run after this, simulated (30)")
    p.add_argument("--seed", type=int, default=0, help="seed of the first run (run k: seed + k)")
    p.add_argument("--limit", type=COUNT0, default=0, help="only the first N problems (0: all)")
    p.add_argument("--out", help="write summary.json and runs.csv here")

    p = bench("soak", _cmd_bench_soak, "the node over DDS beside the simulated driver and other arm, for a long run")
    p.add_argument("--duration-s", type=positive_float, default=600.0, help="how long [s] (600)")
    p.add_argument("--fallback", action="store_true", help="RRTConnect fallback instead of PLS")
    p.add_argument("--in-process", action="store_true", help="the node, driver and other arm in the soak's "
                   "own (pinned) process instead of each as its own unpinned process")
    p.add_argument("--out", help="the processes' logs")

    p = bench("latency", _cmd_bench_latency, "the node's reaction times as its own process, unpinned and pinned")
    p.add_argument("--events", type=COUNT, default=20, help="events of each kind per way of starting the node (20)")
    p.add_argument("--cpu", type=COUNT0, default=1, help="the CPU the pinned node runs on (1)")
    p.add_argument("--modes", default="unpinned,pinned", help="ways of starting the node, comma-separated: "
                   "unpinned (its console script), pinned (under taskset -c CPU), multi-thread (unpinned, "
                   "node.executor multi)")
    p.add_argument("--out", help="latency.json and the logs (default out/bench_latency)")

    p = bench("load", _cmd_bench_load, "the node as its own process under message load (1 kHz joint states, "
              "5,000 extra names, goals at 100 Hz, the other arm at 1 kHz), each beside phases without load")
    p.add_argument("--duration-s", type=positive_float, default=15.0, help="each phase [s] (15)")
    p.add_argument("--fallback", action="store_true", help="RRTConnect fallback instead of PLS")
    p.add_argument("--extra-hz", type=positive_float, default=100.0,
                   help="rate of the joint states with 5,000 extra names [Hz] (100)")
    p.add_argument("--own-hz", type=positive_float, default=0.0, help="instead of the load phases: the arm's "
                   "joint states at this rate [Hz] (the UR driver: 500), the node idle, then goals and cut-ins")
    p.add_argument("--other-hz", type=positive_float, default=0.0, help="with --own-hz: the other arm's joint "
                   "states at this rate [Hz] (500)")
    p.add_argument("--events", type=int, default=10, help="with --own-hz: goals and cut-ins measured (10 each)")
    p.add_argument("--compare", action="store_true", help="with --own-hz: then again with one executor callback "
                   "per joint state (node.joint_states_polled false), in the same run")

    p = bench("trajectory", _cmd_bench_trajectory, "execution time of a planned path raw, vertex-skipped, shortened "
              "and with its corners blended, against the velocity-only bound")
    p.add_argument("--problems", default=str(share_dir() / "data" / "problems" / "detour_heldout30.jsonl"))
    p.add_argument("--limit", type=COUNT0, default=0, help="first N problems only (0: all)")
    p.add_argument("--plan-time-s", type=positive_float, default=5.0, help="RRTConnect budget per problem [s] (5)")
    p.add_argument("--shorten-time-s", type=positive_float, default=10.0,
                   help="shortening budget per path [s]; generous, so that --max-shortcuts ends it (10)")
    p.add_argument("--ompl-time-s", type=positive_float, default=0.1, help="OMPL's simplifier's budget per path [s] (0.1)")
    p.add_argument("--max-shortcuts", type=COUNT0, default=20, help="shortcut attempts per path (20)")
    p.add_argument("--seed", type=int, default=1, help="OMPL's seed and the shortcuts' (1)")
    p.add_argument("--no-ompl", action="store_true", help="leave out OMPL's simplifier (slow: it overruns its budget)")
    p.add_argument("--no-topp", action="store_true", help="leave out TOPP-RA on the blended geometry (toppra)")
    p = bench("startup", _cmd_bench_startup, "the node's start-up time and RSS per collision backend")
    p.add_argument("--backends", default="compiled,coal", help="collision backends, comma-separated (compiled,coal)")
    p.add_argument("--runs", type=COUNT, default=3, help="starts per backend, alternating (3)")
