"""``pls``: the command line. ``main(argv) -> int``; every subcommand reads the same config file
as the node (``--config``, default ``config/pls_planner.yaml``)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from .config import default_config_path, load_config, share_dir
from .errors import PlsError

log = logging.getLogger("pls")


class _Parser(argparse.ArgumentParser):
    """A bad argument is one line, ``pls SUBCOMMAND: error: ...`` (naming the valid values),
    and exit status 2; ``--help`` shows the usage."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def _int_at_least(low: int):
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {text!r}") from None
        if v < low:
            raise argparse.ArgumentTypeError(f"expected an integer >= {low}, got {v}")
        return v

    parse.__name__ = f"integer >= {low}"
    return parse


def _positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}") from None
    if not v > 0 or v == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def _variants(text: str) -> list[str]:
    """``--variants``: comma-separated variant names, each checked by :meth:`Variant.parse`."""
    from .pls import Variant

    names = [v.strip() for v in text.split(",") if v.strip()]
    for n in names:
        try:
            Variant.parse(n)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None
    return names


def _family(text: str) -> str:
    from .scene_families import FAMILIES

    known = (*FAMILIES, "hard", "detour")
    if text not in known:
        raise argparse.ArgumentTypeError(f"unknown family {text!r}; choose from {', '.join(known)}")
    return text


COUNT = _int_at_least(1)
COUNT0 = _int_at_least(0)


def _add_config(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", default=None, help=f"parameter file (default {default_config_path()})")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")


def _cmd_check(args) -> int:
    from .collision import CollisionWorld, validate_problem
    from .robot import Robot
    from .scene import RecordError, iter_problems

    cfg = load_config(args.config)
    robot = Robot(cfg.robot.urdf_path or None, cfg.robot.tf_prefix)
    bad = 0
    for item in iter_problems(args.problems):
        if isinstance(item, RecordError):
            print(f"{item.problem_id}\tinvalid\t{item}")
            bad += 1
            continue
        v = validate_problem(CollisionWorld(robot, item.scene, cfg.collision), item)
        print(f"{item.id}\t{'valid' if v.ok else 'invalid'}" + ("" if v.ok else f"\t{v.reason}"))
        bad += int(not v.ok)
    return 1 if bad else 0


def _cmd_plan(args) -> int:
    from .collision import CollisionWorld, validate_problem
    from .planning import plan
    from .robot import Robot
    from .scene import RecordError, iter_problems

    cfg = load_config(args.config)
    pcfg = replace(cfg.planning, planner=args.planner or cfg.planning.planner,
                   time_limit_s=args.time_limit_s or cfg.planning.time_limit_s,
                   seed=args.seed if args.seed is not None else cfg.planning.seed)
    shaping = None if args.no_range_shaping else cfg.range_shaping
    robot = Robot(cfg.robot.urdf_path or None, cfg.robot.tf_prefix)
    out = open(args.out, "w", encoding="utf-8") if args.out else sys.stdout
    records = solved = 0
    try:
        for item in iter_problems(args.problems):
            if isinstance(item, RecordError):
                log.error("%s", item)
                rec = {"id": item.problem_id, "run": 0, "status": "invalid", "reason": str(item)}
                out.write(json.dumps(rec) + "\n")
                continue
            world = CollisionWorld(robot, item.scene, cfg.collision)
            v = validate_problem(world, item)
            records += 1
            for run in range(args.runs):
                if not v.ok:
                    rec = {"id": item.id, "run": run, "status": "invalid", "reason": v.reason, "time_s": 0.0,
                           "checks": 0, "path_length_rad": 0.0, "path": []}
                else:
                    res = plan(world, item.start, item.goal, pcfg, shaping=shaping)
                    solved += int(res.solved)
                    rec = {"id": item.id, "run": run, "status": res.status.value, "time_s": round(res.time_s, 6),
                           "checks": res.checks, "path_length_rad": round(res.path_length_rad, 6),
                           "planner": res.planner, "path": [[round(float(x), 6) for x in q] for q in res.path]}
                out.write(json.dumps(rec) + "\n")
                out.flush()
    finally:
        if out is not sys.stdout:
            out.close()
    if not solved:
        log.error("no record could be planned (%d readable, none solved)", records)
        return 1
    return 0


def _write_json(path: str | None, r: dict) -> None:
    if path:
        Path(path).write_text(json.dumps(r, indent=2))


def _cmd_bench_collision(args) -> int:
    """``pls bench collision``: state checks per second (pls_planner/bench.py)."""
    from . import bench

    r = bench.bench_collision(load_config(args.config), n_states=args.states)
    print(bench.format_collision(r))
    _write_json(args.json, r)
    return 0


def _cmd_bench_plan(args) -> int:
    """``pls bench plan``: RRTConnect with and without range shaping on a problem file."""
    from . import bench
    from .scene import load_problems

    cfg = load_config(args.config)
    problems, errors = load_problems(args.problems)
    for e in errors:
        log.error("%s", e)
    if args.limit:
        problems = problems[: args.limit]
    r = bench.bench_plan(problems, cfg, runs=args.runs)
    print(bench.format_plan(r))
    _write_json(args.json, r)
    return 0 if r["problems"] else 1


def _cmd_bench_soak(args) -> int:
    """``pls bench soak``: the node over DDS for a long run (pls_planner/ros/soak.py)."""
    from .ros.soak import format_soak, main_json, run_soak  # rclpy only here

    r = run_soak(args.duration_s, fallback=args.fallback, config=args.config, in_process=args.in_process, logs=args.out)
    print(format_soak(r))
    main_json(r, args.json)
    return 0 if r["cycle_errors"] == 0 and r["callback_errors"] == 0 and r["contacts"] == 0 else 1


def _cmd_bench_load(args) -> int:
    """``pls bench load``: the node as its own process under message load (pls_planner/ros/load_bench.py)."""
    from .ros.load_bench import format_load, run_load_bench, write_json  # rclpy only here

    r = run_load_bench(args.duration_s, extra_hz=args.extra_hz, fallback=args.fallback, config=args.config)
    print(format_load(r))
    write_json(r, args.json)
    return 0


def _cmd_bag(args) -> int:
    """``pls bag record|replay``: :func:`pls_planner.ros.bags.main` (rclpy only here)."""
    from .ros import bags

    return bags.run(args)


def _cmd_problems(args) -> int:
    from .problem_sets import generate_problems
    from .scene import write_problems

    cfg = load_config(args.config)
    if args.add_reference:
        from .problem_sets import add_references
        from .scene import load_problems

        problems, errors = load_problems(args.add_reference)
        if errors:
            for e in errors:
                log.error("%s", e)
            return 1
        problems = add_references(problems, cfg, time_limit_s=args.reference_time_limit_s, runs=args.reference_runs)
        write_problems(args.out, problems)
        solved = sum(p.meta["reference"]["path_length_rad"] is not None for p in problems)
        print(f"wrote {len(problems)} problems with references ({solved} solved) to {args.out}")
        return 0
    if args.family == "detour":
        from .problem_sets import generate_detour_problems

        problems = generate_detour_problems(args.count, args.seed, cfg, prefix=args.prefix, runs=args.runs)
    elif args.family == "hard":
        from .problem_sets import generate_hard_problems

        problems = generate_hard_problems(args.count, args.seed, cfg, prefix=args.prefix, runs=args.runs,
                                          min_time_s=args.min_time_s)
    else:
        problems = generate_problems(args.family, args.count, args.seed, cfg, prefix=args.prefix,
                                     solve_time_limit_s=args.solve_time_limit_s)
    write_problems(args.out, problems)
    print(f"wrote {len(problems)} problems to {args.out}")
    return 0


def _cmd_dataset(args) -> int:
    from . import dataset

    if args.action == "proposals":
        from . import proposal_dataset as pd

        cfg = load_config(args.config)
        pc = pd.ProposalDatasetConfig(shard_size=args.shard_size, **({"seed": args.seed} if args.seed is not None else {}))
        pd.generate(args.out, args.requests, pc, cfg, _resolve_model_dir(args.model or cfg.pls.model_dir),
                    max_shards=args.max_shards)
        print(json.dumps(pd.summary(args.out), indent=1))
        return 0
    if args.action == "generate":
        cfg = load_config(args.config)
        dcfg = dataset.load_dataset_config(args.dataset_config)
        if args.seed is not None:
            dcfg = replace(dcfg, seed=args.seed)
        m = dataset.generate(args.out, args.requests, dcfg, cfg, workers=args.workers,
                             ray_address=args.ray_address, max_shards=args.max_shards)
        n = sum(s["requests"] for s in m["shards"].values())
        pairs = sum(s["labels"] for s in m["shards"].values())
        print(f"{args.out}: {len(m['shards'])} shards, {n} requests, {pairs} labelled pairs")
        return 0
    r = dataset.stats(args.out, png=args.png or str(Path(args.out) / "planning_times.png"))
    print(json.dumps(r, indent=2))
    return 0


def _resolve_model_dir(path: str) -> Path:
    p = Path(path)
    return p if p.is_absolute() or p.exists() else share_dir() / p


def _set_overrides(items: list[str] | None) -> dict:
    """``--set SECTION.KEY=VALUE`` options as a nested mapping (values parsed as YAML)."""
    import yaml

    from .errors import ConfigError

    overrides: dict = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ConfigError(f"--set expects SECTION.KEY=VALUE, got {item!r}")
        node = overrides
        *parents, leaf = key.split(".")
        for k in parents:
            node = node.setdefault(k, {})
        node[leaf] = yaml.safe_load(value)
    return overrides


def _cmd_eval(args) -> int:
    from .config import config_from_mapping, default_config_path, read_parameters
    from .evaluation import DEFAULT_VARIANTS, evaluate
    from .learning.config import merge
    from .learning.geometry_runtime import load_any
    from .scene import load_problems

    # the parameter file with --set values on top, validated like the file itself
    cfg = config_from_mapping(merge(read_parameters(args.config), _set_overrides(args.set)),
                              where=str(args.config or default_config_path()) + (" with --set" if args.set else ""))
    problems, errors = load_problems(args.problems)
    for e in errors:
        log.error("%s", e)
    runs = args.runs
    if args.quick:
        problems, runs = problems[: args.quick_problems], min(runs, 2)
    model = load_any(_resolve_model_dir(args.model or cfg.pls.model_dir))
    variants = args.variants or list(DEFAULT_VARIANTS)
    summary = evaluate(problems, model, cfg, args.out, variants=variants, runs=runs, select_hard=args.select_hard,
                       seed=args.seed, baseline_time_limit_s=args.baseline_time_limit_s)
    Path(args.out, "command.txt").write_text("pls " + " ".join(sys.argv[1:] if args.argv is None else args.argv) + "\n")
    print(Path(args.out, "tables.md").read_text())
    for e in errors:
        print(f"unreadable record left out: {e}")
    return 0 if summary["problems"] else 1


def _cmd_demo(args) -> int:
    """Plan the bundled example problem and print the result (until the node demo exists)."""
    from .collision import CollisionWorld
    from .planning import plan
    from .robot import Robot
    from .scene import load_problems
    from .trajectory import time_parameterize

    cfg = load_config(args.config)
    path = share_dir() / "data" / "problems" / "example.jsonl"
    problems, _ = load_problems(path)
    robot = Robot(cfg.robot.urdf_path or None, cfg.robot.tf_prefix)
    for prob in problems:
        world = CollisionWorld(robot, prob.scene, cfg.collision)
        for label, shaping in (("full range", None), ("range shaped", cfg.range_shaping)):
            res = plan(world, prob.start, prob.goal, cfg.planning, shaping=shaping)
            print(f"{prob.id} [{label}]: {res.status.value} by {res.planner} in {res.time_s * 1e3:.1f} ms, "
                  f"{res.checks} collision checks, path {res.path_length_rad:.2f} rad over {len(res.path)} waypoints")
            if res.solved:
                traj = time_parameterize(res.path, robot.velocity_limits, cfg.trajectory)
                print(f"    trajectory: {len(traj.times_s)} points, {traj.duration_s:.2f} s, "
                      f"final velocity {abs(traj.velocities[-1]).max():.1e} rad/s")
    return 0


def _cmd_train(args) -> int:
    """Train the PLS CVAE and estimators (pls_planner.learning.train) into a model directory."""
    from .learning.config import load_learning_config
    from .learning.train import format_metrics, train
    from .robot import Robot

    lcfg = load_learning_config(args.learning_config, _set_overrides(args.set))
    cfg = load_config(args.config)
    robot = Robot(cfg.robot.urdf_path or None, cfg.robot.tf_prefix)
    r = train(lcfg, args.data, args.out, robot=robot, fresh=args.fresh)
    print(f"{r.model_dir}: {r.stopped}")
    print(format_metrics(r.metrics))
    from .learning.export import export_onnx

    print(f"ONNX export for the node's runtime: {export_onnx(r.model_dir).parent}")
    return 0


def _cmd_bench_two_arm(args) -> int:
    """``pls bench two-arm``: the node's cycle in closed loop on randomized two-arm scenarios, PLS
    and the RRTConnect fallback (baseline) on the same scenarios (pls_planner/ros/two_arm_bench.py)."""
    from .ros.two_arm_bench import CORE_LOG, MODES, bench_two_arm, format_two_arm, node_settings

    cfg = load_config(args.config)
    settings = node_settings(args.config)
    runs = args.runs or (3 if args.quick else 100)
    modes = MODES if args.mode == "both" else (args.mode,)
    if not args.verbose:
        CORE_LOG.setLevel(logging.ERROR)  # the cores' holds and replans: hundreds of lines per run
    model = None
    if "pls" in modes and args.model:
        from .ros.two_arm_bench import load_model

        model = load_model(replace(cfg, pls=replace(cfg.pls, model_dir=str(_resolve_model_dir(args.model)))))
    summary = bench_two_arm(runs, args.seed, cfg, settings, modes, out=args.out, model=model,
                            duration_s=args.duration_s)
    print(format_two_arm(summary))
    if args.out:
        print(f"wrote {args.out}/summary.json, runs.csv, cycles.csv, two_arm.png")
    _write_json(args.json, summary)
    return 0


def _cmd_bench_latency(args) -> int:
    """``pls bench latency``: the node's reaction times as its own process, unpinned and pinned."""
    from .errors import ConfigError
    from .ros.latency_bench import format_table, run  # rclpy only here

    from .ros.latency_bench import MODES

    if args.events < 1:
        raise ConfigError(f"--events must be >= 1, got {args.events}")
    bad = [m for m in args.modes.split(",") if m not in MODES]
    if bad:
        raise ConfigError(f"--modes: {bad} not among {list(MODES)}")
    report = run(Path(args.out or "out/bench_latency"), events=args.events, config=args.config,
                 modes=tuple(args.modes.split(",")), cpu=args.cpu)
    print(format_table(report))
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=2) + "\n")
    return 0


def _cmd_bench_models(args) -> int:
    """``pls bench models``: scene-encoding and 64-candidate timings of a model directory."""
    from .learning.bench import bench_models, format_bench

    model = args.model or str(share_dir() / "models" / "pls_v0")
    r = bench_models(model, n=args.candidates, repeats=args.repeats, backend=args.backend)
    print(format_bench(r))
    _write_json(args.json, r)
    return 0


def _cmd_models(args) -> int:
    """``pls models evaluate``: held-out quality of the generated candidates (model card);
    ``pls models export``: (re)write the ONNX export that the node runs (learning/export.py)."""
    if args.what == "export":
        from .learning.export import export_onnx

        print(f"wrote {export_onnx(_resolve_model_dir(args.model or 'models/pls_v0')).parent}")
        return 0
    from .learning.candidates import evaluate_candidates, format_candidates
    from .learning.inference import SubgoalModel
    from .robot import Robot

    if args.what == "train-geometry":
        from .learning.train_geometry import run
        from .robot import Robot

        cfg = load_config(args.config)
        r = run(args.data, args.out, Robot(cfg.robot.urdf_path or None, cfg.robot.tf_prefix),
                max_requests=args.max_requests, cvae_from=args.cvae_from, epochs=args.epochs, seed=args.seed,
                dataset_weight=args.dataset_weight)
        print(json.dumps(r, indent=1))
        return 0
    if args.what == "fit-distance":
        from .line_baseline import default_distance_model_path, fit_distance_model

        m = fit_distance_model(args.data or [str(share_dir() / "data" / "dataset" / "shaped")])
        out = Path(args.out) if args.out else default_distance_model_path()
        m.save(out)
        print(f"{out}: log t = {m.a:.3f} + {m.b:.3f} log d, t95 residual {m.residual(0.95):.3f} ({m.fitted_on['runs']} runs)")
        return 0
    cfg = load_config(args.config)
    robot = Robot(cfg.robot.urdf_path or None, cfg.robot.tf_prefix)
    if args.problems:  # held-out hard problems: the learned layer against a line and a distance
        from .learning.geometry_runtime import load_any
        from .learning.model_metrics import evaluate_model, format_model_metrics
        from .scene import load_problems

        if args.model == "line":
            from .line_baseline import DistanceTimeModel, LineProposer, default_distance_model_path

            model = LineProposer(DistanceTimeModel.load(default_distance_model_path()), robot.lower, robot.upper)
        else:
            model = load_any(_resolve_model_dir(args.model or cfg.pls.model_dir), robot)
        problems, _ = load_problems(args.problems)
        r = evaluate_model(model, problems, cfg, robot, n=args.candidates, measured=args.measured, runs=args.runs,
                           seed=args.seed)
        r["model"], r["problems_file"] = str(args.model or cfg.pls.model_dir), str(args.problems)
        print(format_model_metrics(r))
        if args.json:
            Path(args.json).write_text(json.dumps(r, indent=2))
            print(f"written: {args.json}")
        return 0
    model_dir = Path(args.model or share_dir() / "models" / "pls_v0")
    model = SubgoalModel.load(model_dir, robot)
    data = args.data or [str(share_dir() / "data" / "dataset" / "v1"), str(share_dir() / "data" / "dataset" / "reach")]
    r = evaluate_candidates(model, data, cfg, robot, split=args.split, requests=args.requests,
                            candidates=args.candidates, measured=args.measured, runs=args.runs, seed=args.seed)
    r["model"] = str(model_dir)
    print(format_candidates(r))
    out = Path(args.json) if args.json else model_dir / "candidates.json"
    out.write_text(json.dumps(r, indent=2))
    print(f"written: {out}")
    return 0


def _add_bench(sub) -> None:
    """``pls bench NAME``: one subcommand per benchmark, each with its own options. A new one is
    a ``_cmd_bench_NAME(args)`` and a ``bench(...)`` call here."""
    b = sub.add_parser("bench", help="benchmarks, one subcommand each (pls bench NAME --help)",
                       description="Benchmarks: each prints figures and ratios against a baseline measured in the same run.")
    bs = b.add_subparsers(dest="benchmark", required=True, metavar="NAME")

    def bench(name: str, fn, text: str) -> argparse.ArgumentParser:
        p = bs.add_parser(name, help=text, description=text)
        p.add_argument("--json", help="also write the figures as JSON here")
        _add_config(p)
        p.set_defaults(fn=fn)
        return p

    p = bench("collision", _cmd_bench_collision, "collision checks per second: broad phase vs every pair, single vs batch")
    p.add_argument("--states", type=COUNT, default=20000, help="random states checked (20000)")

    p = bench("plan", _cmd_bench_plan, "RRTConnect on a problem file, with and without range shaping")
    p.add_argument("--problems", default=str(share_dir() / "data" / "problems" / "cluttered50.jsonl"))
    p.add_argument("--runs", type=COUNT, default=3, help="runs per problem (3)")
    p.add_argument("--limit", type=COUNT0, default=0, help="first N problems only (0: all)")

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
    p.add_argument("--model", help="model directory (default pls.model_dir of the config)")
    p.add_argument("--duration-s", type=_positive_float, default=30.0, help="give up a run after this, simulated (30)")
    p.add_argument("--out", help="write summary.json, runs.csv, cycles.csv and two_arm.png here")
    p.add_argument("--quick", action="store_true", help="3 runs unless --runs")

    p = bench("soak", _cmd_bench_soak, "the node over DDS beside the simulated driver and other arm, for a long run")
    p.add_argument("--duration-s", type=_positive_float, default=600.0, help="how long [s] (600)")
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
    p.add_argument("--duration-s", type=_positive_float, default=15.0, help="each phase [s] (15)")
    p.add_argument("--extra-hz", type=_positive_float, default=100.0,
                   help="rate of the joint states with 5,000 extra names [Hz] (100)")
    p.add_argument("--fallback", action="store_true", help="RRTConnect fallback instead of PLS")


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="pls", description="PLS planner tools for the UR10e")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("check", help="validate a problem file: one line per problem")
    p.add_argument("problems")
    _add_config(p)
    p.set_defaults(fn=_cmd_check)

    p = sub.add_parser("plan", help="plan every problem of a file; JSON Lines, one per run")
    p.add_argument("problems")
    p.add_argument("--planner", choices=["rrtconnect", "bitstar"])
    p.add_argument("--time-limit-s", type=_positive_float)
    p.add_argument("--runs", type=COUNT, default=1)
    p.add_argument("--seed", type=int, help="OMPL's process-wide seed (0: OMPL picks)")
    p.add_argument("--no-range-shaping", action="store_true", help="plan over the full joint range")
    p.add_argument("--out", help="output file (default stdout)")
    _add_config(p)
    p.set_defaults(fn=_cmd_plan)

    _add_bench(sub)

    p = sub.add_parser("bag", help="record topics into an MCAP bag, or replay one (optionally with /clock)")
    from .ros.bag_args import add_bag_arguments  # rclpy-free

    add_bag_arguments(p)
    p.set_defaults(fn=_cmd_bag)

    p = sub.add_parser("problems", help="generate a seeded problem set")
    p.add_argument("--family", type=_family, default="mixed", help="a scene family, or 'hard': shelf-to-shelf reaching "
                   "problems whose RRTConnect runs all take >= --min-time-s, or 'detour': reaching into enclosed "
                   "places where the straight line collides, full-range RRTConnect median 0.3-3 s over --runs runs")
    p.add_argument("--runs", type=COUNT, default=5, help="hard, detour: RRTConnect runs per problem")
    p.add_argument("--min-time-s", type=_positive_float, default=0.05, help="hard: the slowness threshold")
    p.add_argument("--count", type=COUNT, default=50)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--prefix", default="p")
    p.add_argument("--solve-time-limit-s", type=_positive_float, default=2.0)
    p.add_argument("--add-reference", metavar="FILE", help="instead: store a reference path length in every "
                   "problem of FILE (best of --reference-runs BIT* runs), written to --out (may be FILE)")
    p.add_argument("--reference-time-limit-s", type=_positive_float, default=10.0)
    p.add_argument("--reference-runs", type=COUNT, default=3)
    p.add_argument("--out", required=True)
    _add_config(p)
    p.set_defaults(fn=_cmd_problems)

    p = sub.add_parser("dataset", help="generate a dataset or print its statistics")
    p.add_argument("action", choices=["generate", "stats", "proposals"],
                   help="proposals: label the deployed proposals on hard (detour) scenes into --out, resumable "
                   "(pls_planner/proposal_dataset.py); one process")
    p.add_argument("--model", help="proposals: the model whose CVAE samples are labelled (default pls.model_dir)")
    p.add_argument("--shard-size", type=int, default=4, help="proposals: requests per shard")
    p.add_argument("out", nargs="?", help="dataset directory (stats)")
    p.add_argument("--out", dest="out_opt", help="dataset directory (generate)")
    p.add_argument("--requests", type=COUNT, default=100)
    p.add_argument("--dataset-config", default=None, help="default config/dataset.yaml")
    p.add_argument("--seed", type=int, help="override the dataset seed")
    p.add_argument("--workers", type=COUNT, default=None, help="local processes (default: all cores)")
    p.add_argument("--ray-address", default=None, help="run on a Ray cluster ('local': start one here)")
    p.add_argument("--max-shards", type=COUNT, default=None, help="stop after this many new shards")
    p.add_argument("--png", help="histogram path (stats; default DIR/planning_times.png)")
    _add_config(p)
    p.set_defaults(fn=_cmd_dataset)

    p = sub.add_parser("train", help="train the subgoal CVAE and time estimators into a model directory")
    p.add_argument("--data", required=True, action="append",
                   help="dataset directory (pls dataset generate --out), or DIR:N for its first N shards; "
                        "repeat to train on several")
    p.add_argument("--out", required=True, help="model directory, e.g. models/pls_v0 (resumes its checkpoint)")
    p.add_argument("--learning-config", default=None, help="default config/learning.yaml")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a learning.yaml value, e.g. --set train.epochs=5 (repeatable)")
    p.add_argument("--fresh", action="store_true", help="ignore a checkpoint in --out and start over")
    _add_config(p)
    p.set_defaults(fn=_cmd_train)

    p = sub.add_parser("models", help="model quality: held-out candidates (collision-free, measured planning time); "
                       "export: the ONNX graphs the node runs; fit-distance, train-geometry")
    p.add_argument("what", choices=["evaluate", "export", "fit-distance", "train-geometry"],
                   help="evaluate: held-out quality; fit-distance: fit the Line-S distance-only time model on --data "
                   "(train split) and write it to --out (default models/line_distance.json); train-geometry: train "
                   "the geometry estimator (learning/geometry.py) on --data into --out")
    p.add_argument("--max-requests", type=int, action="append", help="train-geometry: requests per --data directory "
                   "(repeatable, in order; omitted: all)")
    p.add_argument("--cvae-from", help="train-geometry: a model directory whose CVAE joins the proposal mixture")
    p.add_argument("--epochs", type=COUNT, default=60)
    p.add_argument("--dataset-weight", type=float, default=0.5, help="train-geometry: weight of path-waypoint "
                   "labels (proposal labels carry their own)")
    p.add_argument("--out", help="fit-distance, train-geometry: output")
    p.add_argument("--model", help="model directory (default models/pls_v0)")
    p.add_argument("--data", action="append", help="dataset directory (repeatable; default data/dataset/v1 and reach)")
    p.add_argument("--split", default="test")
    p.add_argument("--problems", help="evaluate: held-out problem file (e.g. data/problems/detour_heldout30.jsonl): "
                   "nearest-waypoint, latent, environment-swap, ranking and coverage figures (learning/model_metrics.py); "
                   "--model line: the Line-S baseline")
    p.add_argument("--requests", type=COUNT, default=40, help="held-out requests per dataset")
    p.add_argument("--candidates", type=COUNT, default=64)
    p.add_argument("--measured", type=COUNT0, default=4, help="random collision-free candidates planned to, per request")
    p.add_argument("--runs", type=COUNT, default=3, help="RRTConnect runs per measured candidate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="output JSON (default MODEL/candidates.json)")
    _add_config(p)
    p.set_defaults(fn=_cmd_models)

    p = sub.add_parser("eval", help="Tables I and II of the paper: PLS variants vs RRTConnect")
    p.add_argument("problems")
    p.add_argument("--variants", type=_variants, default=None, help="comma-separated, e.g. RRTConnect,Random,B-L,B-N,B-L-S,B-N-S,G-L-S,G-N-S")
    p.add_argument("--runs", type=COUNT, default=10)
    p.add_argument("--out", required=True)
    p.add_argument("--model", help="model directory (default: pls.model_dir of the config)")
    p.add_argument("--select-hard", action="store_true", help="keep problems whose RRTConnect runs all take >= 0.05 s")
    p.add_argument("--quick", action="store_true", help="few problems, 2 runs: finishes in a few minutes")
    p.add_argument("--quick-problems", type=COUNT, default=3)
    p.add_argument("--baseline-time-limit-s", type=_positive_float, default=None,
                   help="RRTConnect baselines' limit per plan (default planning.time_limit_s; the paper's ran to success)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a parameter of --config, e.g. --set pls.t_d_s=0.02 (repeatable)")
    p.add_argument("--seed", type=int, default=0)
    _add_config(p)
    p.set_defaults(fn=_cmd_eval, argv=None)

    p = sub.add_parser("demo", help="plan the bundled example problem and print the result")
    _add_config(p)
    p.set_defaults(fn=_cmd_demo)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    try:
        args = build_parser().parse_args(argv)
    except SystemExit as exc:  # --help (0), or a bad argument (2) after its one error line
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    if getattr(args, "command", "") == "eval":
        args.argv = list(argv) if argv is not None else None
    if getattr(args, "command", "") == "dataset":
        args.out = args.out_opt or args.out
        if not args.out:
            log.error("dataset: give the directory (stats DIR, or generate --out DIR)")
            return 2
    logging.basicConfig(level=logging.DEBUG if getattr(args, "verbose", False) else logging.INFO,
                        format="%(levelname)s %(name)s: %(message)s")
    try:
        return int(args.fn(args) or 0)
    except PlsError as exc:
        log.error("%s", exc)
        return 2
    except (FileNotFoundError, IsADirectoryError, PermissionError) as exc:
        log.error("%s", exc)
        return 2
    except ModuleNotFoundError as exc:  # a runtime-only install (docs/install.md) lacks the training set
        log.error("pls %s needs %s: install requirements/training.txt", args.command, exc.name or exc)
        return 2


if __name__ == "__main__":
    sys.exit(main())
