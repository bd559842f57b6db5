"""``pls``: the command line. ``main(argv) -> int``; every subcommand reads the same config file
as the node (``--config``, default ``config/pls_planner.yaml``)."""

from __future__ import annotations

import argparse
import json
import logging
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Sequence

from .config import default_config_path, load_config, resolve_model_dir, share_dir
from .cli_args import COUNT, COUNT0, Parser, add_config, family, names, positive_float, variant_list, variant_name
from .cli_bench import add_bench
from .errors import PlsError

log = logging.getLogger("pls")


def _cmd_check(args) -> int:
    from .collision import validate_problem
    from .planner import Planner
    from .scene import RecordError, iter_problems

    planner = Planner.from_config(args.config, model=False)
    bad = 0
    for item in iter_problems(args.problems):
        if isinstance(item, RecordError):
            print(f"{item.problem_id}\tinvalid\t{item}")
            bad += 1
            continue
        v = validate_problem(planner.world(item.scene), item)
        print(f"{item.id}\t{'valid' if v.ok else 'invalid'}" + ("" if v.ok else f"\t{v.reason}"))
        bad += int(not v.ok)
    return 1 if bad else 0


def _cmd_plan(args) -> int:
    from .collision import validate_problem
    from .planner import Planner
    from .planning import plan
    from .scene import RecordError, iter_problems

    planner = Planner.from_config(args.config, model=False)
    cfg = planner.cfg
    pcfg = replace(cfg.planning, planner=args.planner or cfg.planning.planner,
                   time_limit_s=args.time_limit_s or cfg.planning.time_limit_s,
                   seed=args.seed if args.seed is not None else cfg.planning.seed)
    shaping = None if args.no_range_shaping else cfg.range_shaping
    robot = planner.robot
    pls_run = None
    if args.variant:
        from .pls import Variant

        v = Variant.parse(args.variant)
        if v.selection is None:  # RRTConnect, RRTConnect-S: one plain plan, full range or shaped
            shaping = cfg.range_shaping if v.shaping else None
        else:
            pls_run = _variant_planner(args, cfg, robot, v)
    out = open(args.out, "w", encoding="utf-8") if args.out else sys.stdout
    records = solved = 0
    try:
        for item in iter_problems(args.problems):
            if isinstance(item, RecordError):
                log.error("%s", item)
                rec = {"id": item.problem_id, "run": 0, "status": "invalid", "reason": str(item)}
                out.write(json.dumps(rec) + "\n")
                continue
            world = planner.world(item.scene)
            v = validate_problem(world, item)
            records += 1
            for run in range(args.runs):
                if not v.ok:
                    rec = {"id": item.id, "run": run, "status": "invalid", "reason": v.reason, "time_s": 0.0,
                           "checks": 0, "path_length_rad": 0.0, "path": []}
                elif pls_run is not None:
                    rec = pls_run(world, item, run)
                    solved += int(rec["status"] == "solved")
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


def _variant_planner(args, cfg, robot, v):
    """``pls plan --variant V``: a function (world, problem, run) -> record that rolls PLS out
    with variant V (a ``pls eval`` variant with a selection) to the goal. The model: ``--model``,
    else ``pls.model_dir``; Line-S: the shipped distance model's line proposals."""
    import numpy as np

    from .pls import PlsPlanner

    if v.proposer == "line":
        from .learning.line_proposer import DistanceTimeModel, LineProposer, default_distance_model_path

        model = LineProposer(DistanceTimeModel.load(default_distance_model_path()), robot.lower, robot.upper)
    else:
        from .learning.geometry_runtime import load_any

        model = load_any(resolve_model_dir(args.model or cfg.pls.model_dir), robot)
    pcfg = replace(cfg, planning=replace(cfg.planning, time_limit_s=args.time_limit_s or cfg.planning.time_limit_s))
    planner = PlsPlanner(robot, model, pcfg)
    rng = np.random.default_rng(args.seed or 0)

    def run(world, problem, k: int) -> dict:
        res = planner.solve(problem, rng, v, ctx=planner.context(problem.scene, world))
        return {"id": problem.id, "run": k, "status": "solved" if res.reached_goal else "failed",
                "time_s": round(res.path_time_s, 6), "inference_s": round(res.inference_s, 6), "checks": res.checks,
                "path_length_rad": round(res.path_length_rad, 6), "planner": f"PLS {v.name}",
                "steps": [{"kind": st.kind, "solved": st.solved, "time_s": round(st.plan.time_s, 6)} for st in res.steps],
                "path": [[round(float(x), 6) for x in q] for q in res.path]}

    return run


def _cmd_capsules(args) -> int:
    """``pls capsules``: the robot's fitted capsules, and how well they cover its geometry."""
    from .capsule_check import configuration_cover, vertex_cover
    from .robots import load_robot
    from .scene import Scene, load_problems

    cfg = load_config(args.config)
    robot = load_robot(replace(cfg.robot, urdf_path=args.urdf or cfg.robot.urdf_path))
    for s in robot.segments:
        print(f"{s.name:28s} {s.link:24s} {s.kind:9s} {s.source:9s} radius {s.radius:.4f} m, length {s.length:.4f} m")
    worst = vertex_cover(robot)
    if worst == -float("inf"):
        print("vertex cover: no mesh or box elements (cylinders and spheres are covered by construction)")
    else:
        print(f"vertex cover: every mesh and box vertex lies inside its capsule (by {-worst:.1e} m at least)"
              if worst < 0 else f"vertex cover: a vertex lies {worst:.1e} m OUTSIDE its capsule")
    if args.states:
        scene = Scene()
        if args.problems:
            problems, _ = load_problems(args.problems)
            scene = Scene(problems[0].scene.obstacles) if problems else scene
        t0 = time.perf_counter()
        r = configuration_cover(robot, scene, cfg.collision, random_states=args.states // 2,
                                near_contact_states=args.states - args.states // 2, seed=args.seed)
        print(json.dumps({**r.to_json(), "obstacles": len(scene.obstacles), "seconds": round(time.perf_counter() - t0, 1)}))
        return 1 if r.exact_collisions else 0
    return 0


def _cmd_bag(args) -> int:
    """``pls bag record|replay``: :func:`pls_planner.ros.bags.main` (rclpy only here)."""
    from .ros import bags

    return bags.run_bag_command(args)


def _cmd_params(args: argparse.Namespace) -> int:
    """A parameter reference page or a shipped parameter file, from the parameter declarations:
    ``--file node`` (docs/parameters.md, config/pls_planner.yaml), ``lab`` (docs/lab-parameters.md),
    ``learning`` or ``dataset`` (config/learning.yaml, config/dataset.yaml)."""
    which = args.file
    if args.format == "markdown" and which not in ("node", "lab"):
        log.error("pls params markdown --file: node or lab, got %s", which)
        return 2
    if args.format == "yaml" and which == "lab":
        log.error("pls params yaml --file: node, learning or dataset")
        return 2
    if which == "node":
        from .replan import parameter_docs

        sys.stdout.write(parameter_docs.markdown() + "\n" if args.format == "markdown" else parameter_docs.yaml_text())
        return 0
    from .lab import parameters

    sys.stdout.write(parameters.markdown() + "\n" if args.format == "markdown" else parameters.yaml_text(which))
    return 0


def _cmd_problems(args) -> int:
    from .lab.data.problem_sets import generate_problems
    from .scene import write_problems

    cfg = load_config(args.config)
    if args.add_reference:
        from .lab.data.problem_sets import add_references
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
        from .lab.data.problem_sets import generate_detour_problems

        problems = generate_detour_problems(args.count, args.seed, cfg, prefix=args.prefix, runs=args.runs,
                                            kinds=args.kinds, min_median_s=args.min_median_s,
                                            min_median_checks=args.min_median_checks,
                                            ik_cfg=replace(cfg.ik, restarts=args.ik_restarts) if args.ik_restarts
                                            else None)
    elif args.family == "hard":
        from .lab.data.problem_sets import generate_hard_problems

        problems = generate_hard_problems(args.count, args.seed, cfg, prefix=args.prefix, runs=args.runs,
                                          min_time_s=args.min_time_s)
    else:
        problems = generate_problems(args.family, args.count, args.seed, cfg, prefix=args.prefix,
                                     solve_time_limit_s=args.solve_time_limit_s)
    write_problems(args.out, problems)
    print(f"wrote {len(problems)} problems to {args.out}")
    return 0


def _cmd_dataset(args) -> int:
    from .lab.data import dataset
    from .lab.data import proposal_dataset as pd

    if args.action == "proposals":
        sets = _set_overrides(args.set)
        extra = {"shard_size": args.shard_size, **({"seed": args.seed} if args.seed is not None else {}),
                 **sets.pop("proposals", {})}
        cfg = _config_with(args.config, sets)
        if args.kinds:
            extra["kinds"] = args.kinds
        pc = pd.proposal_config(extra)
        pd.generate(args.out, args.requests, pc, cfg, resolve_model_dir(args.model or pd.LABELLED_CVAE),
                    max_shards=args.max_shards, workers=args.workers or 1)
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
    if dataset.read_manifest(Path(args.out)).get("format") == pd.FORMAT:
        print(json.dumps(pd.summary(args.out), indent=2))
        return 0
    r = dataset.stats(args.out, png=args.png or str(Path(args.out) / "planning_times.png"))
    print(json.dumps(r, indent=2))
    return 0


def _config_with(config: str | None, overrides: dict):
    """The parameter file ``config`` (None: the shipped one) with ``overrides`` (``--set`` values)
    on top, validated like the file itself."""
    from .config import config_from_mapping, read_parameters
    from .params import merge

    return config_from_mapping(merge(read_parameters(config), overrides),
                               where=str(config or default_config_path()) + (" with --set" if overrides else ""))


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
    from .lab.evaluation.variants import DEFAULT_VARIANTS, evaluate
    from .planner import Planner
    from .scene import load_problems

    cfg = _config_with(args.config, _set_overrides(args.set))
    problems, errors = load_problems(args.problems)
    for e in errors:
        log.error("%s", e)
    runs = args.runs
    if args.quick:
        problems, runs = problems[: args.quick_problems], min(runs, 2)
    front = Planner.from_config(cfg, model=args.model or True)
    variants = args.variants or list(DEFAULT_VARIANTS)
    summary = evaluate(problems, front.model, cfg, args.out, variants=variants, runs=runs, select_hard=args.select_hard,
                       seed=args.seed, baseline_time_limit_s=args.baseline_time_limit_s, robot=front.robot)
    Path(args.out, "command.txt").write_text("pls " + " ".join(sys.argv[1:] if args.argv is None else args.argv) + "\n")
    print(Path(args.out, "tables.md").read_text())
    for e in errors:
        print(f"unreadable record left out: {e}")
    return 0 if summary["problems"] else 1


def _cmd_demo(args) -> int:
    """Plan the bundled example problem over the full and the shaped range, and print the results."""
    from .planner import Planner
    from .planning import plan
    from .scene import load_problems
    from .trajectory import time_parameterize

    planner = Planner.from_config(args.config, model=False)
    cfg, robot = planner.cfg, planner.robot
    path = share_dir() / "data" / "problems" / "example.jsonl"
    problems, _ = load_problems(path)
    for prob in problems:
        world = planner.world(prob.scene)
        for label, shaping in (("full range", None), ("range shaped", cfg.range_shaping)):
            res = plan(world, prob.start, prob.goal, cfg.planning, shaping=shaping)
            print(f"{prob.id} [{label}]: {res.status.value} by {res.planner} in {res.time_s * 1e3:.1f} ms, "
                  f"{res.checks} collision checks, path {res.path_length_rad:.2f} rad over {len(res.path)} waypoints")
            if res.solved:
                traj = time_parameterize(res.path, robot.velocity_limits, cfg.trajectory)
                print(f"    trajectory: {len(traj.times_s)} points, {traj.duration_s:.2f} s, "
                      f"final velocity {abs(traj.velocities[-1]).max():.1e} rad/s")
        if args.variant:
            import numpy as np

            from .learning.geometry_runtime import load_any
            from .pls import PlsPlanner, Variant

            v = Variant.parse(args.variant)
            planner = PlsPlanner(robot, load_any(resolve_model_dir(cfg.pls.model_dir), robot), cfg)
            r = planner.solve(prob, np.random.default_rng(0), v,
                              ctx=planner.context(prob.scene, world))
            print(f"{prob.id} [PLS {v.name}, {cfg.pls.model_dir}]: {'reached' if r.reached_goal else 'not reached'} "
                  f"in {r.path_time_s * 1e3:.1f} ms ({r.inference_s * 1e3:.1f} ms inference), {len(r.steps)} step(s), "
                  f"path {r.path_length_rad:.2f} rad")
    return 0


def _cmd_train(args) -> int:
    """Train the PLS CVAE and estimators (pls_planner.lab.training.train) into a model directory."""
    from .learning.config import load_learning_config
    from .lab.training.train import format_metrics, train
    from .robots import load_robot

    lcfg = load_learning_config(args.learning_config, _set_overrides(args.set))
    cfg = load_config(args.config)
    robot = load_robot(cfg.robot)
    r = train(lcfg, args.data, args.out, robot=robot, fresh=args.fresh)
    print(f"{r.model_dir}: {r.stopped}")
    print(format_metrics(r.metrics))
    from .lab.training.export import export_onnx

    print(f"ONNX export for the node's runtime: {export_onnx(r.model_dir).parent}")
    return 0


def _cmd_models(args) -> int:
    """``pls models evaluate``: held-out quality of the generated candidates (model card);
    ``pls models export``: (re)write the ONNX export that the node runs (lab/training/export.py)."""
    if args.what == "export":
        from .lab.training.export import export_onnx

        print(f"wrote {export_onnx(resolve_model_dir(args.model or 'models/pls_v0')).parent}")
        return 0
    from .lab.training.candidates import evaluate_candidates, format_candidates
    from .learning.inference import SubgoalModel
    from .robots import load_robot

    if args.what == "train-geometry":
        from .lab.training.train_geometry import train_and_save

        cfg = load_config(args.config)
        r = train_and_save(args.data, args.out, load_robot(cfg.robot),
                max_requests=args.max_requests, cvae_from=args.cvae_from, epochs=args.epochs, seed=args.seed,
                dataset_weight=args.dataset_weight, calibrate_on=args.calibrate_on,
                exclude_families=args.exclude_families)
        print(json.dumps(r, indent=1))
        return 0
    if args.what == "fit-distance":
        from .lab.training.line_fit import fit_distance_model
        from .learning.line_proposer import default_distance_model_path

        m = fit_distance_model(args.data or [str(share_dir() / "data" / "dataset" / "shaped")])
        out = Path(args.out) if args.out else default_distance_model_path()
        m.save(out)
        print(f"{out}: log t = {m.a:.3f} + {m.b:.3f} log d, t95 residual {m.residual(0.95):.3f} ({m.fitted_on['runs']} runs)")
        return 0
    cfg = load_config(args.config)
    robot = load_robot(cfg.robot)
    if args.problems:  # held-out hard problems: the learned layer against a line and a distance
        from .learning.geometry_runtime import load_any
        from .lab.training.model_metrics import evaluate_model, format_model_metrics
        from .scene import load_problems

        if args.model == "line":
            from .learning.line_proposer import DistanceTimeModel, LineProposer, default_distance_model_path

            model = LineProposer(DistanceTimeModel.load(default_distance_model_path()), robot.lower, robot.upper)
        else:
            model = load_any(resolve_model_dir(args.model or cfg.pls.model_dir), robot)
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


def _version() -> str:
    """The installed distribution's version, else package.xml's (a source checkout)."""
    from importlib import metadata

    try:
        return metadata.version("pls_planner")
    except metadata.PackageNotFoundError:
        import re

        m = re.search(r"<version>([^<]+)</version>", (share_dir() / "package.xml").read_text())
        return m.group(1) if m else "unknown"


def build_parser() -> argparse.ArgumentParser:
    ap = Parser(prog="pls", description="PLS planner tools for the UR10e")
    ap.add_argument("--version", action="version", version=f"pls_planner {_version()}")
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("check", help="validate a problem file: one line per problem")
    p.add_argument("problems")
    add_config(p)
    p.set_defaults(fn=_cmd_check)

    p = sub.add_parser("plan", help="plan every problem of a file; JSON Lines, one per run")
    p.add_argument("problems")
    p.add_argument("--planner", choices=["rrtconnect", "bitstar"])
    p.add_argument("--time-limit-s", type=positive_float)
    p.add_argument("--runs", type=COUNT, default=1)
    p.add_argument("--seed", type=int, help="OMPL's process-wide seed (0: OMPL picks)")
    p.add_argument("--no-range-shaping", action="store_true", help="plan over the full joint range")
    p.add_argument("--out", help="output file (default stdout)")
    p.add_argument("--variant", type=variant_name,
                   help="roll PLS out to the goal with this pls eval variant (e.g. T-L-S-D, G-L-S, Line-S) "
                        "instead of one plain plan")
    p.add_argument("--model", help="--variant: the model directory (default pls.model_dir)")
    add_config(p)
    p.set_defaults(fn=_cmd_plan)

    p = sub.add_parser("capsules", help="the robot's fitted collision capsules, and their cover of its meshes "
                                        "(--states N: random and near-contact configurations, none may be free "
                                        "under the capsules and in collision under the meshes)")
    p.add_argument("--urdf", help="URDF (default robot.urdf_path of the config)")
    p.add_argument("--states", type=COUNT0, default=0, help="configurations to check (half near contact)")
    p.add_argument("--problems", help="a problem file whose first scene's obstacles join the check")
    p.add_argument("--seed", type=int, default=0)
    add_config(p)
    p.set_defaults(fn=_cmd_capsules)

    add_bench(sub)

    p = sub.add_parser("problems", help="generate a seeded problem set")
    p.add_argument("--family", type=family, default="mixed", help="a scene family, or 'hard': shelf-to-shelf reaching "
                   "problems whose RRTConnect runs all take >= --min-time-s, or 'detour': reaching into enclosed "
                   "places where the straight line collides, full-range RRTConnect median 0.3-3 s over --runs runs")
    p.add_argument("--runs", type=COUNT, default=5, help="hard, detour: RRTConnect runs per problem")
    p.add_argument("--min-time-s", type=positive_float, default=0.05, help="hard: the slowness threshold")
    p.add_argument("--kinds", type=names, help="detour: the kinds drawn, comma-separated (default deep_shelves, window, "
                                   "arm_between; all: scene_families.ALL_DETOUR_KINDS)")
    p.add_argument("--min-median-s", type=float, default=0.3, help="detour: least median RRTConnect time")
    p.add_argument("--min-median-checks", type=int, default=0, help="detour: least median of the runs' collision "
                                                                    "checks (backend- and load-independent)")
    p.add_argument("--ik-restarts", type=int, default=0, help="detour: IK restarts per drawn pose (0: ik.restarts)")
    p.add_argument("--count", type=COUNT, default=50)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--prefix", default="p")
    p.add_argument("--solve-time-limit-s", type=positive_float, default=2.0)
    p.add_argument("--add-reference", metavar="FILE", help="instead: store a reference path length in every "
                   "problem of FILE (best of --reference-runs BIT* runs), written to --out (may be FILE)")
    p.add_argument("--reference-time-limit-s", type=positive_float, default=10.0)
    p.add_argument("--reference-runs", type=COUNT, default=3)
    p.add_argument("--out", required=True)
    add_config(p)
    p.set_defaults(fn=_cmd_problems)

    p = sub.add_parser("dataset", help="generate a dataset or print its statistics")
    p.add_argument("action", choices=["generate", "stats", "proposals"],
                   help="proposals: label the deployed proposals on hard (detour) scenes into --out, resumable "
                   "(pls_planner/lab/data/proposal_dataset.py); --workers processes, one writer")
    p.add_argument("--model", help="proposals: the model whose CVAE samples are labelled (default models/pls_v0)")
    p.add_argument("--shard-size", type=int, default=4, help="proposals: requests per shard")
    p.add_argument("--kinds", type=names, help="proposals: detour kinds drawn, comma-separated (default: all of "
                                   "scene_families.ALL_DETOUR_KINDS)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="proposals: override a proposals.* field or a parameter of --config, e.g. "
                        "--set proposals.min_rrt_checks=10000 (repeatable)")
    p.add_argument("out", nargs="?", help="dataset directory (stats)")
    p.add_argument("--out", dest="out_opt", help="dataset directory (generate)")
    p.add_argument("--requests", type=COUNT, default=100)
    p.add_argument("--dataset-config", default=None, help="default config/dataset.yaml")
    p.add_argument("--seed", type=int, help="override the dataset seed")
    p.add_argument("--workers", type=COUNT, default=None, help="local processes (generate: default all cores; proposals: default 1)")
    p.add_argument("--ray-address", default=None, help="run on a Ray cluster ('local': start one here)")
    p.add_argument("--max-shards", type=COUNT, default=None, help="stop after this many new shards")
    p.add_argument("--png", help="histogram path (stats; default DIR/planning_times.png)")
    add_config(p)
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
    add_config(p)
    p.set_defaults(fn=_cmd_train)

    p = sub.add_parser("models", help="model quality: held-out candidates (collision-free, measured planning time); "
                       "export: the ONNX graphs the node runs")
    p.add_argument("what", choices=["evaluate", "export", "fit-distance", "train-geometry"],
                   help="evaluate: held-out quality; export: the ONNX graphs; fit-distance: fit the Line-S "
                   "distance-only time model on --data (train split) and write it to --out (default "
                   "models/line_distance.json); train-geometry: train the geometry estimator "
                   "(learning/geometry.py) on --data into --out")
    p.add_argument("--max-requests", type=int, action="append", help="train-geometry: requests per --data directory "
                   "(repeatable, in order; omitted: all)")
    p.add_argument("--cvae-from", help="train-geometry: a model directory whose CVAE joins the proposal mixture")
    p.add_argument("--exclude-families", type=names, default=(), help="train-geometry: request families left out of training, comma-separated "
                                              "(e.g. detour/pillar,detour/fence: a family-level held-out split)")
    p.add_argument("--epochs", type=COUNT, default=60)
    p.add_argument("--dataset-weight", type=float, default=0.5, help="train-geometry: weight of path-waypoint "
                   "labels (proposal labels carry their own)")
    p.add_argument("--calibrate-on", choices=["all", "proposals"], default="all",
                   help="train-geometry: the validation runs the conformal correction is fitted on (proposals: only "
                   "those of proposal-label directories, the candidates deployed PLS produces)")
    p.add_argument("--out", help="fit-distance, train-geometry: output")
    p.add_argument("--model", help="model directory (default models/pls_v0)")
    p.add_argument("--data", action="append", help="dataset directory (repeatable; default data/dataset/v1 and reach)")
    p.add_argument("--split", default="test")
    p.add_argument("--problems", help="evaluate: held-out problem file (e.g. data/problems/detour_heldout30.jsonl): "
                   "nearest-waypoint, latent, environment-swap, ranking and coverage figures "
                   "(lab/training/model_metrics.py); --model line: the Line-S baseline")
    p.add_argument("--requests", type=COUNT, default=40, help="held-out requests per dataset")
    p.add_argument("--candidates", type=COUNT, default=64)
    p.add_argument("--measured", type=COUNT0, default=4, help="random collision-free candidates planned to, per request")
    p.add_argument("--runs", type=COUNT, default=3, help="RRTConnect runs per measured candidate")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", help="output JSON (default MODEL/candidates.json)")
    add_config(p)
    p.set_defaults(fn=_cmd_models)

    p = sub.add_parser("eval", help="Tables I and II of the paper: PLS variants vs RRTConnect")
    p.add_argument("problems")
    p.add_argument("--variants", type=variant_list, default=None, help="comma-separated, e.g. RRTConnect,Random,B-L,B-N,B-L-S,B-N-S,G-L-S,G-N-S")
    p.add_argument("--runs", type=COUNT, default=10)
    p.add_argument("--out", required=True)
    p.add_argument("--model", help="model directory (default: pls.model_dir of the config)")
    p.add_argument("--select-hard", action="store_true", help="keep problems whose RRTConnect runs all take >= 0.05 s")
    p.add_argument("--quick", action="store_true", help="few problems, 2 runs: finishes in a few minutes")
    p.add_argument("--quick-problems", type=COUNT, default=3)
    p.add_argument("--baseline-time-limit-s", type=positive_float, default=None,
                   help="RRTConnect baselines' limit per plan (default planning.time_limit_s; the paper's ran to success)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="override a parameter of --config, e.g. --set pls.t_d_s=0.02 (repeatable)")
    p.add_argument("--seed", type=int, default=0)
    add_config(p)
    p.set_defaults(fn=_cmd_eval, argv=None)

    p = sub.add_parser("demo", help="plan the bundled example problem and print the result")
    p.add_argument("--variant", type=variant_name, default="T-L-S-D",
                   help="also roll PLS out with this variant and the model of pls.model_dir (default T-L-S-D)")
    add_config(p)
    p.set_defaults(fn=_cmd_demo)

    p = sub.add_parser("bag", help="record topics into an MCAP bag, or replay one (optionally with /clock)")
    from .bag_args import add_bag_arguments  # rclpy-free

    add_bag_arguments(p)
    p.set_defaults(fn=_cmd_bag)

    p = sub.add_parser("params", help="print the parameter reference (docs/parameters.md) or the default "
                                      "parameter file (config/pls_planner.yaml), generated from the source")
    p.add_argument("format", choices=["markdown", "yaml"])
    p.add_argument("--file", choices=["node", "lab", "learning", "dataset"], default="node",
                   help="node: the node's parameters (default); lab: the lab's reference page; learning, dataset: "
                        "config/learning.yaml, config/dataset.yaml")
    p.set_defaults(fn=_cmd_params)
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
