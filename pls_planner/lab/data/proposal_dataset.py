"""Labels from the planner's own proposals: the (state, candidate) and (goal, candidate) pairs
that deployed PLS actually produces on hard scenes.

One *request*: a ``detour`` scene (:func:`scene_families.detour_scene`) with a start and a goal
reaching into enclosed places, the straight start-goal segment blocked in its middle and one
full-range RRTConnect run slower than ``min_rrt_s``. For it:

- ``references`` reference paths (BIT*, ``reference_time_limit_s`` each, full range), densified
  into waypoints: several paths per request, so that subgoals have real alternatives;
- the *states*: the start and up to ``rollout_states`` states that real rollouts reach (the
  reached subgoals of a ``Line-S`` rollout and of a learned-model rollout);
- from each state, the deployed proposals: ``line`` (on and near the state->goal segment),
  ``box`` (uniform in the range-shaped box), ``cvae`` (the model's samples), plus ``waypoint``
  (one waypoint of each reference path); ``per_source`` collision-free ones of each are labelled;
- a label: ``runs`` range-shaped RRTConnect runs (the deployed subgoal plan) from the state to
  the candidate (``kind`` "start") and from the goal to the candidate (``kind`` "goal"), each with
  ``label_time_limit_s``. A run that hits the limit is kept (success false): right-censored.
- ``line_free``: the pair's straight segment is free (it solves as a straight line); such pairs
  get ``weight`` ``line_free_weight``, the rest 1.

Storage as :mod:`pls_planner.lab.data.dataset` (Parquet shards named in ``manifest.json``, a shard complete
or absent: each file is written to a temporary name and renamed, then the manifest; a rerun continues
with the missing shards, and each shard records the detour kinds it drew from and the collision
backend that timed its labels); the label table has the dataset's columns
plus ``source``, ``line_free`` and ``weight``, the request table the dataset's plus ``references``.
One process per core (``--workers``, one by default; the parent process alone writes): run it with ``nice`` in
the background and resume it with the same command.
"""

from __future__ import annotations

import json
import logging
import math
import os
import platform
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ...config import PlsConfig
from .dataset import LABEL_SCHEMA, REQUEST_SCHEMA, _write_json_atomic, file_sha256, read_manifest, shard_keys, split_of
from ...errors import ConfigError
from ...params import build, param
from ...planning import densify, plan, shaped_bounds
from ...robot import Robot
from ...robots import load_robot
from .scene_families import ALL_DETOUR_KINDS, sample_detour_pair

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
FORMAT = "pls-proposal-labels"  # the manifest's "format"
MANIFEST = "manifest.json"
SOURCES = ("line", "box", "cvae", "waypoint")
VARYING = ("kinds",)  # config keys a resumed run may change; the shards record them
LABELLED_CVAE = "models/pls_v0"  # the model whose CVAE samples are labelled, unless another is named

PROPOSAL_LABEL_SCHEMA = pa.schema(list(LABEL_SCHEMA) + [
    ("source", pa.string()), ("line_free", pa.bool_()), ("weight", pa.float64())],
    metadata={"pls_schema_version": str(SCHEMA_VERSION), "table": "proposal_labels"})
PROPOSAL_REQUEST_SCHEMA = pa.schema(list(REQUEST_SCHEMA) + [
    ("references", pa.list_(pa.list_(pa.list_(pa.float64(), 6))))],
    metadata={"pls_schema_version": str(SCHEMA_VERSION), "table": "proposal_requests"})


@dataclass(frozen=True)
class ProposalDatasetConfig:
    """The proposal labels (``pls dataset proposals``; :func:`~pls_planner.params.param` fields):
    hard requests on detour scenes and the labelled proposals of the deployed planner there."""

    seed: int = param(303, "Seed of the requests: request i of a seed is the same on every machine.", low=0)
    shard_size: int = param(4, "Requests per Parquet shard (a shard is complete or absent).", low=1)
    runs: int = param(4, "Range-shaped RRTConnect runs per label.", low=1)
    label_time_limit_s: float = param(0.25, "Budget of one labelled run; a run that hits it is kept as censored.",
                                      unit="s", low=1e-9)
    references: int = param(2, "BIT* reference paths per request, densified into waypoints.", low=1)
    reference_time_limit_s: float = param(2.0, "Budget of one reference path (full range).", unit="s", low=1e-9)
    waypoint_step_rad: float = param(0.6, "Reference paths are densified to this largest joint-space step.",
                                     unit="rad", low=1e-9)
    rollout_states: int = param(2, "States besides the start that real rollouts reach (Line-S and the model), "
                                   "labelled from.", low=0)
    candidates_per_source: int = param(16, "Proposals drawn per source (line, box, cvae) from each state.", low=1)
    per_source: int = param(2, "Collision-free proposals of each source labelled from each state.", low=1)
    line_free_weight: float = param(0.2, "Training weight of a pair whose straight segment is free.", low=0.0)
    min_line_blocked: float = param(0.2, "Least blocked share of the straight start-goal segment of a request.",
                                    low=0.0, high=1.0)
    min_rrt_s: float = param(0.1, "A request's full-range RRTConnect run must take longer than this (a hard "
                                  "request).", unit="s", low=0.0)
    min_rrt_checks: int = param(0, "A request's full-range RRTConnect run must make at least this many collision "
                                   "checks (a hardness filter independent of the backend and the machine's load; "
                                   "0: off).", low=0)
    feasibility_time_limit_s: float = param(3.0, "Budget of that run; a request it does not solve is drawn again.",
                                            unit="s", low=1e-9)
    ik_restarts: int = param(0, "IK restarts per slot pose when a start and a goal are drawn (0: ik.restarts).",
                             low=0)
    max_attempts: int = param(400, "Scene, start and goal draws per request before it is given up.", low=1)
    split_val: float = param(0.1, "Share of the scenes in the validation split.", low=0.0, high=1.0)
    split_test: float = param(0.1, "Share of the scenes in the test split.", low=0.0, high=1.0)
    kinds: tuple[str, ...] = param(ALL_DETOUR_KINDS, "Detour kinds the requests are drawn from; may change between "
                                                     "runs of one directory (each shard records its kinds).")

    def __post_init__(self) -> None:
        bad = [k for k in self.kinds if k not in ALL_DETOUR_KINDS]
        if bad or not self.kinds:
            raise ConfigError(f"proposals.kinds: unknown or no detour kinds {bad}; known: {list(ALL_DETOUR_KINDS)}")
        for name in ("shard_size", "runs", "references", "max_attempts", "candidates_per_source", "per_source"):
            if getattr(self, name) < 1:
                raise ConfigError(f"proposals.{name} must be >= 1, got {getattr(self, name)}")


def proposal_config(overrides: dict[str, Any] | None = None) -> ProposalDatasetConfig:
    """The proposal-label config: the defaults with ``overrides`` (e.g. the CLI's flags), built
    by :func:`~pls_planner.params.build`."""
    return build(ProposalDatasetConfig, overrides or {}, "proposals")


def _runs(world, a, b, pcfg, shaping, runs):
    times, checks, success = [], [], []
    for _ in range(runs):
        r = plan(world, a, b, pcfg, shaping=shaping)
        times.append(float(r.time_s))
        checks.append(int(r.checks))
        success.append(bool(r.solved))
    return times, checks, success


def _proposals(source: str, model, emb, state, goal, n, cfg: PlsConfig, robot, rng) -> np.ndarray:
    if source == "line":
        from ...learning.line_proposer import LineProposer

        return LineProposer(None, robot.lower, robot.upper).sample(None, state, goal, n, rng)
    if source == "box":
        lo, hi = shaped_bounds(state, goal, cfg.range_shaping.padding_rad, robot.lower, robot.upper)
        return rng.uniform(lo, hi, size=(n, 6))
    return model.sample(emb, state, goal, n, rng)


def _rollout_states(world, scene, start, goal, model, line_model, cfg: PlsConfig, robot, rng) -> list[np.ndarray]:
    from ...pls import PlsPlanner, Variant
    from ...scene import Problem

    prob = Problem("r", scene, tuple(map(float, start)), tuple(map(float, goal)))
    states = []
    for m, name in ((line_model, "Line-S"), (model, "G-L-S")):
        pl = PlsPlanner(robot, m, cfg)
        res = pl.solve(prob, rng, Variant.parse(name), pl.context(scene, world))
        states += [s.target for s in res.steps if s.kind == "subgoal" and s.solved]
    return states


def make_request(index: int, pc: ProposalDatasetConfig, cfg: PlsConfig, robot: Robot, model, line_model
                 ) -> tuple[dict, list[dict]] | None:
    label_cfg = replace(cfg.planning, planner="rrtconnect", time_limit_s=pc.label_time_limit_s)
    shaping = cfg.range_shaping
    ik_cfg = replace(cfg.ik, restarts=pc.ik_restarts) if pc.ik_restarts else cfg.ik
    for attempt in range(pc.max_attempts):
        scene_seed = pc.seed * 1_000_003 + index * 1000 + attempt
        rng = np.random.default_rng(scene_seed)
        drawn = sample_detour_pair(rng, robot, cfg.collision, ik_cfg, tuple(pc.kinds))
        if drawn is None:
            continue
        scene, world, start, goal, kind, blocked = drawn
        if blocked < pc.min_line_blocked:
            continue
        feas = plan(world, start, goal, replace(label_cfg, time_limit_s=pc.feasibility_time_limit_s))
        if not feas.solved or feas.time_s < pc.min_rrt_s or feas.checks < pc.min_rrt_checks:
            continue
        refs = []
        for _ in range(pc.references):
            r = plan(world, start, goal, cfg.planning, planner=cfg.planning.reference_planner,
                     time_limit_s=pc.reference_time_limit_s)
            if r.solved:
                refs.append(densify(r.path, pc.waypoint_step_rad))
        if not refs:
            refs.append(densify(feas.path, pc.waypoint_step_rad))
        refs.sort(key=lambda p: float(np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))))
        split = split_of(scene_seed, pc)
        rid = f"p{pc.seed}-r{index:07d}"
        emb = model.encode(scene)
        visited = _rollout_states(world, scene, start, goal, model, line_model, cfg, robot, rng)
        picked = [visited[int(k)] for k in rng.permutation(len(visited))[:pc.rollout_states]]
        states = [start] + picked
        labels = []
        for si, state in enumerate(states):
            cands: list[tuple[str, np.ndarray]] = []
            for src in SOURCES[:3]:
                q = np.clip(_proposals(src, model, emb, state, goal, pc.candidates_per_source, cfg, robot, rng),
                            robot.lower, robot.upper)
                ok = np.flatnonzero(world.valid_batch(q))
                cands += [(src, q[int(k)]) for k in rng.permutation(ok)[:pc.per_source]]
            for ref in refs:  # a waypoint of each reference path, between this state's progress and the goal
                d_goal = np.linalg.norm(ref - goal, axis=1)
                ahead = np.flatnonzero(d_goal < np.linalg.norm(state - goal))
                inner = ahead[(ahead > 0) & (ahead < len(ref) - 1)]
                if inner.size:
                    cands.append(("waypoint", ref[int(rng.choice(inner))]))
            for ci, (src, c) in enumerate(cands):
                for kind_, origin, code in (("start", state, -1 - si), ("goal", goal, -100)):
                    t, ch, s = _runs(world, origin, c, label_cfg, shaping, pc.runs)
                    free = bool(world.motion_valid(origin, c, cfg.planning.resolution_rad))
                    labels.append({"request_id": rid, "split": split, "kind": kind_, "from_index": code, "to_index": ci,
                                   "from_q": list(map(float, origin)), "to_q": list(map(float, c)), "times_s": t,
                                   "checks": ch, "success": s, "source": src, "line_free": free,
                                   "weight": pc.line_free_weight if free else 1.0})
        row = {"request_id": rid, "index": index, "scene_seed": scene_seed, "family": f"detour/{kind}", "split": split,
               "scene_json": json.dumps(scene.to_json(), separators=(",", ":")),
               "start": list(map(float, start)), "goal": list(map(float, goal)), "waypoints": refs[0][1:].tolist(),
               "ref_path_length_rad": float(np.sum(np.linalg.norm(np.diff(refs[0], axis=0), axis=1))),
               "ref_time_s": float(feas.time_s), "attempts": attempt + 1,
               "references": [r.tolist() for r in refs]}
        return row, labels
    log.warning("request %d: no hard request in %d attempts", index, pc.max_attempts)
    return None


def _paths(out: Path, shard: int) -> tuple[Path, Path]:
    return out / f"shard-{shard:05d}.requests.parquet", out / f"shard-{shard:05d}.labels.parquet"


_WORKER: dict[str, Any] = {}  # one process's robot, models and configs (see _worker_init)


def _worker_init(pc: ProposalDatasetConfig, cfg: PlsConfig, model_dir: str) -> None:
    from ...learning.inference import SubgoalModel
    from ...learning.line_proposer import DistanceTimeModel, LineProposer, default_distance_model_path

    robot = load_robot(cfg.robot)
    model = SubgoalModel.load(model_dir, robot)
    model.set_threads(1)
    line_model = LineProposer(DistanceTimeModel.load(default_distance_model_path()), robot.lower, robot.upper)
    _WORKER.update(pc=pc, cfg=cfg, robot=robot, model=model, line_model=line_model)


def _make_shard(shard: int) -> tuple[int, list[dict], list[dict], float]:
    """(shard, request rows, label rows, seconds) of one shard, in the process :func:`_worker_init` set up."""
    w = _WORKER
    pc = w["pc"]
    t0 = time.perf_counter()
    rows, labels = [], []
    for index in range(shard * pc.shard_size, (shard + 1) * pc.shard_size):
        r = make_request(index, pc, w["cfg"], w["robot"], w["model"], w["line_model"])
        if r is not None:
            rows.append(r[0])
            labels.extend(r[1])
    return shard, rows, labels, time.perf_counter() - t0


def _write_shards(out: Path, manifest: dict, done, pc: ProposalDatasetConfig, cfg: PlsConfig) -> None:
    for shard, rows, labels, seconds in done:
        req = pa.Table.from_pylist(rows, schema=PROPOSAL_REQUEST_SCHEMA)
        lab = pa.Table.from_pylist(labels, schema=PROPOSAL_LABEL_SCHEMA)
        paths = _paths(out, shard)
        for table, path in zip((req, lab), paths):  # complete under a temporary name, on disk, then renamed
            tmp = path.with_name(path.name + ".tmp")
            pq.write_table(table, tmp, compression="zstd")
            with open(tmp, "rb") as fh:
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        manifest["shards"][str(shard)] = {"requests": req.num_rows, "labels": lab.num_rows, "seconds": round(seconds, 2),
                                          "kinds": list(pc.kinds), "collision_backend": cfg.collision.backend,
                                          "files": {p.name: file_sha256(p) for p in paths}}
        _write_json_atomic(out / MANIFEST, manifest)
        log.info("shard %d: %d requests, %d labels in %.0f s", shard, req.num_rows, lab.num_rows, seconds)


def generate(out: str | Path, n_requests: int, pc: ProposalDatasetConfig, cfg: PlsConfig, model_dir: str | Path,
             max_shards: int | None = None, workers: int = 1) -> dict:
    """Generate (or continue) ``out`` up to ``n_requests`` requests, one shard at a time, in ``workers``
    processes (each shard made by one of them, written here as it completes; an interrupt stops them
    all, and the shards already written stay)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    manifest = read_manifest(out)
    rec = {**asdict(pc), "model": str(model_dir)}
    # the kinds and the collision backend may change between runs: each shard records its own
    fixed = {k: v for k, v in json.loads(json.dumps(rec)).items() if k not in VARYING}
    if manifest:
        # a key the manifest lacks reads as its default: a directory stays resumable as parameters are added
        defaults = json.loads(json.dumps(asdict(ProposalDatasetConfig())))
        recorded = {**defaults, **manifest.get("config", {})}
        if {k: v for k, v in recorded.items() if k not in VARYING} != fixed:
            raise ConfigError(f"{out}: was generated with another config; use a new directory")
    else:
        manifest = {"schema_version": SCHEMA_VERSION, "format": FORMAT, "config": rec, "shards": {},
                    "machine": {"cores": os.cpu_count(), "platform": platform.platform()}}
        _write_json_atomic(out / MANIFEST, manifest)
    n_shards = math.ceil(n_requests / pc.shard_size)
    todo = [k for k in range(n_shards) if str(k) not in manifest["shards"]]
    if max_shards is not None:
        todo = todo[:max_shards]
    for stale in out.glob("*.tmp"):
        stale.unlink()
    if workers <= 1 or len(todo) <= 1:
        _worker_init(pc, cfg, str(model_dir))
        done = map(_make_shard, todo)
        _write_shards(out, manifest, done, pc, cfg)
    else:  # shards in parallel processes; this process alone writes the shards and the manifest
        import multiprocessing as mp

        pool = mp.get_context("spawn").Pool(workers, initializer=_worker_init, initargs=(pc, cfg, str(model_dir)))
        try:
            _write_shards(out, manifest, pool.imap_unordered(_make_shard, todo), pc, cfg)
            pool.close()
        except BaseException:  # an interrupt or a failed shard: stop the workers; the shards written stay
            pool.terminate()
            raise
        finally:
            pool.join()
    return manifest


def read_proposals(out: str | Path, split: str | None = None, max_shards: int | None = None
                   ) -> tuple[pa.Table, pa.Table]:
    """(requests, labels) of every complete shard (checksums verified), or of the first
    ``max_shards`` (a fixed snapshot of a directory that is still growing); ``split`` filters."""
    out = Path(out)
    manifest = read_manifest(out)
    if not manifest:
        raise ConfigError(f"{out}: no {MANIFEST}; not a proposal-label directory")
    reqs, labs = [], []
    for key in shard_keys(manifest, out, max_shards):
        info = manifest["shards"][key]
        for path, dest in zip(_paths(out, int(key)), (reqs, labs)):
            if file_sha256(path) != info["files"][path.name]:
                raise ConfigError(f"{path}: checksum differs from the manifest (corrupt shard)")
            dest.append(pq.read_table(path))
    req = pa.concat_tables(reqs) if reqs else PROPOSAL_REQUEST_SCHEMA.empty_table()
    lab = pa.concat_tables(labs) if labs else PROPOSAL_LABEL_SCHEMA.empty_table()
    if split:
        import pyarrow.compute as pc

        req = req.filter(pc.equal(req["split"], split))
        lab = lab.filter(pc.equal(lab["split"], split))
    return req, lab


def summary(out: str | Path) -> dict[str, Any]:
    req, lab = read_proposals(out)
    src = lab.column("source").to_pylist() if lab.num_rows else []
    free = lab.column("line_free").to_pylist() if lab.num_rows else []
    succ = [np.mean(s) for s in lab.column("success").to_pylist()] if lab.num_rows else []
    return {"requests": req.num_rows, "labels": lab.num_rows, "by_source": {s: src.count(s) for s in SOURCES},
            "line_free_fraction": float(np.mean(free)) if free else math.nan,
            "run_success_fraction": float(np.mean(succ)) if succ else math.nan}
