"""The PLS dataset (paper III-A): planning requests with reference waypoints and multi-run
RRTConnect planning-time labels.

One *request*: a seeded scene, a collision-free start and goal (full [-2pi, 2pi] range) that the
reference optimal planner (BIT*) solves, the reference path densified into waypoints at most
``waypoint_step_rad`` apart, and *labels*: RRTConnect from the start to each waypoint and from the
goal to each waypoint, ``runs`` times each (wall time, collision checks, success), plus a few
measured sub-path pairs (waypoint i -> waypoint j).

Storage: Parquet shards (pyarrow), ``shard-NNNNN.requests.parquet`` and
``shard-NNNNN.labels.parquet``, and ``manifest.json`` listing the complete shards. A shard holds
the requests with indices [k * shard_size, (k + 1) * shard_size), is deterministic by seed
(scenes, starts, goals; the times are measurements), and is written to temporary names and
renamed before the manifest names it: a shard is complete or absent, and a rerun continues with
the shards the manifest lacks. Splits (train / val / test) are by scene seed.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import platform
import time
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from ...collision import CollisionWorld
from ...config import PlsConfig, RangeShapingConfig, read_yaml_mapping, share_dir
from ...errors import ConfigError
from ...params import build, param
from ...planning import densify, plan, reference_path
from ...robot import Robot
from ...robots import load_robot
from ...scene import Scene, parse_scene
from .scene_families import FAMILIES, REACH_FAMILY, make_scene, reach_scene, sample_reach_start_goal, sample_start_goal

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
MANIFEST = "manifest.json"
FEASIBILITY_TIME_LIMIT_S = 3.0  # RRTConnect budget that decides whether a start/goal pair is kept

REQUEST_SCHEMA = pa.schema([
    ("request_id", pa.string()),
    ("index", pa.int64()),
    ("scene_seed", pa.int64()),
    ("family", pa.string()),
    ("split", pa.string()),
    ("scene_json", pa.string()),
    ("start", pa.list_(pa.float64(), 6)),
    ("goal", pa.list_(pa.float64(), 6)),
    ("waypoints", pa.list_(pa.list_(pa.float64(), 6))),
    ("ref_path_length_rad", pa.float64()),
    ("ref_time_s", pa.float64()),
    ("attempts", pa.int64()),
], metadata={"pls_schema_version": str(SCHEMA_VERSION), "table": "requests"})

LABEL_SCHEMA = pa.schema([
    ("request_id", pa.string()),
    ("split", pa.string()),
    ("kind", pa.string()),  # "start": start -> waypoint; "goal": goal -> waypoint; "sub": waypoint i -> j
    ("from_index", pa.int32()),  # waypoint index of the from-state (-1: start, -2: goal)
    ("to_index", pa.int32()),
    ("from_q", pa.list_(pa.float64(), 6)),
    ("to_q", pa.list_(pa.float64(), 6)),
    ("times_s", pa.list_(pa.float64())),
    ("checks", pa.list_(pa.int64())),
    ("success", pa.list_(pa.bool_())),
], metadata={"pls_schema_version": str(SCHEMA_VERSION), "table": "labels"})


@dataclass(frozen=True)
class DatasetConfig:
    """Dataset generation (``config/dataset.yaml``; :func:`~pls_planner.params.param` fields)."""

    seed: int = param(1, "Seed of the requests: request i of a seed is the same on every machine.", low=0)
    families: dict = param({"tabletop": 0.3, "shelf": 0.25, "two_arm": 0.25, "cage": 0.2},
                           "Scene families and their weights (tabletop, shelf, two_arm, cage, shelf_reach).")
    shard_size: int = param(10, "Requests per Parquet shard (a shard is complete or absent).", low=1)
    runs: int = param(10, "RRTConnect runs per label (the paper used 30 for Table I).", low=1)
    label_time_limit_s: float = param(0.25, "Budget of one labelled run; a slower run is recorded as a failure.",
                                      unit="s", low=1e-9)
    reference_time_limit_s: float = param(0.3, "BIT* budget of the reference path.", unit="s", low=1e-9)
    waypoint_step_rad: float = param(0.6, "The reference path is densified to this largest joint-space step.",
                                     unit="rad", low=1e-9)
    max_waypoints: int = param(16, "At most this many waypoints per request, evenly spread.", low=1)
    subpath_pairs: int = param(3, "Measured waypoint i -> j pairs per request.", low=0)
    min_distance_rad: float = param(1.5, "Least joint-space distance between start and goal.", unit="rad", low=0.0)
    max_attempts: int = param(50, "Scene, start and goal draws per request before it is given up.", low=1)
    split_val: float = param(0.1, "Share of the scenes in the validation split.", low=0.0, high=1.0)
    split_test: float = param(0.1, "Share of the scenes in the test split.", low=0.0, high=1.0)
    label_shaping_padding_rad: tuple | None = param(None, "Labels planned with range shaping (paper III-E) at these "
                                                          "six per-joint paddings, as the S variants and the node "
                                                          "plan; unset (null): over the full joint range.", unit="rad")

    def __post_init__(self) -> None:
        for f in fields(self):  # types first: a float shard_size or runs fails only mid-run
            v, want = getattr(self, f.name), {"int": (int,), "float": (int, float), "dict": (dict,)}.get(f.type)
            if want and (isinstance(v, bool) or not isinstance(v, want)):
                raise ConfigError(f"dataset.{f.name} must be of type {f.type}, got {v!r}")
        pad = self.label_shaping_padding_rad
        if pad is not None:
            if (not isinstance(pad, (list, tuple)) or len(pad) != 6
                    or not all(isinstance(x, (int, float)) and not isinstance(x, bool) and x > 0 for x in pad)):
                raise ConfigError(f"dataset.label_shaping_padding_rad must be 6 positive numbers, got {pad!r}")
            object.__setattr__(self, "label_shaping_padding_rad", tuple(float(x) for x in pad))
        for name in ("shard_size", "runs", "max_waypoints", "max_attempts"):
            if getattr(self, name) < 1:
                raise ConfigError(f"dataset.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("label_time_limit_s", "reference_time_limit_s", "waypoint_step_rad"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"dataset.{name} must be > 0, got {getattr(self, name)}")
        if self.subpath_pairs < 0 or self.min_distance_rad < 0:
            raise ConfigError("dataset.subpath_pairs and dataset.min_distance_rad must be >= 0")
        if not self.families:
            raise ConfigError("dataset.families must name at least one scene family")
        for fam, w in self.families.items():
            known = [*FAMILIES[:-1], REACH_FAMILY]
            if fam not in known:
                raise ConfigError(f"dataset.families: unknown family {fam!r}; known: {known}")
            if not (isinstance(w, (int, float)) and w >= 0):
                raise ConfigError(f"dataset.families.{fam}: weight must be >= 0, got {w!r}")
        if sum(self.families.values()) <= 0:
            raise ConfigError("dataset.families: weights sum to zero")
        if not (0 <= self.split_val < 1 and 0 <= self.split_test < 1 and self.split_val + self.split_test < 1):
            raise ConfigError("dataset.split_val + split_test must be in [0, 1)")


def config_record(dcfg: DatasetConfig) -> dict:
    """The dataset config as the manifest records it. Keys added after a directory was started
    are left out while at their defaults, so that directory's record still matches and it resumes."""
    d = asdict(dcfg)
    if d.get("label_shaping_padding_rad") is None:
        d.pop("label_shaping_padding_rad", None)
    return d


def load_dataset_config(path: str | Path | None = None) -> DatasetConfig:
    p = Path(path) if path else share_dir() / "config" / "dataset.yaml"
    data = read_yaml_mapping(p, "dataset config")
    return build(DatasetConfig, data.get("dataset", data), f"{p}: dataset")


def split_of(scene_seed: int, cfg: Any) -> str:
    """The split of a scene: a hash of its seed against ``cfg.split_test`` and ``cfg.split_val``
    (a :class:`DatasetConfig` or a ``ProposalDatasetConfig``)."""
    h = int.from_bytes(hashlib.sha256(str(scene_seed).encode()).digest()[:8], "little") / 2 ** 64
    if h < cfg.split_test:
        return "test"
    if h < cfg.split_test + cfg.split_val:
        return "val"
    return "train"


# -- one request ----------------------------------------------------------------------------
def _label_runs(world: CollisionWorld, a: np.ndarray, b: np.ndarray, pcfg, runs: int,
                shaping: RangeShapingConfig | None = None):
    times, checks, success = [], [], []
    for _ in range(runs):
        res = plan(world, a, b, pcfg, shaping=shaping)
        times.append(float(res.time_s))
        checks.append(int(res.checks))
        success.append(bool(res.solved))
    return times, checks, success


def make_request(index: int, dcfg: DatasetConfig, cfg: PlsConfig, robot: Robot) -> tuple[dict, list[dict]] | None:
    """Request ``index`` of the dataset: (request row, label rows), or None when no feasible
    request was found in ``max_attempts`` draws."""
    fams = sorted(dcfg.families)
    weights = np.array([dcfg.families[f] for f in fams], dtype=float)
    weights /= weights.sum()
    label_cfg = replace(cfg.planning, planner="rrtconnect", time_limit_s=dcfg.label_time_limit_s)
    ref_cfg = replace(cfg.planning, reference_time_limit_s=dcfg.reference_time_limit_s)
    shaping = (RangeShapingConfig(enabled=True, padding_rad=dcfg.label_shaping_padding_rad)
               if dcfg.label_shaping_padding_rad is not None else None)
    for attempt in range(dcfg.max_attempts):
        scene_seed = dcfg.seed * 10_000_000 + index * 100 + attempt
        rng = np.random.default_rng(scene_seed)
        family = str(rng.choice(fams, p=weights))
        if family == REACH_FAMILY:
            scene, slots_a, slots_b = reach_scene(rng, robot)
            world = CollisionWorld(robot, scene, cfg.collision)
            sg = sample_reach_start_goal(rng, world, slots_a, slots_b, cfg.ik)
        else:
            scene = make_scene(family, rng, robot)
            world = CollisionWorld(robot, scene, cfg.collision)
            sg = sample_start_goal(rng, world, min_distance_rad=dcfg.min_distance_rad)
        if sg is None:
            continue
        # Feasibility decides which attempt a request uses, so it must not hinge on a short
        # time limit: RRTConnect with a generous budget (infeasible pairs fail at any budget,
        # feasible ones mostly solve in milliseconds). Then BIT* for the reference path, the
        # feasibility path (shortcut) where BIT* finds none within its budget.
        feas = plan(world, sg.start, sg.goal, replace(label_cfg, time_limit_s=FEASIBILITY_TIME_LIMIT_S, shortcut=True))
        if not feas.solved:
            continue
        ref = reference_path(world, sg.start, sg.goal, ref_cfg)
        if not ref.solved:
            ref = feas
        wps = densify(ref.path, dcfg.waypoint_step_rad)[1:]  # the start itself is no subgoal
        if len(wps) > dcfg.max_waypoints:
            keep = np.unique(np.round(np.linspace(0, len(wps) - 1, dcfg.max_waypoints)).astype(int))
            wps = wps[keep]
        split = split_of(scene_seed, dcfg)
        rid = f"s{dcfg.seed}-r{index:07d}"
        labels = []
        for kind, origin, code in (("start", sg.start, -1), ("goal", sg.goal, -2)):
            for i, w in enumerate(wps):
                t, c, s = _label_runs(world, origin, w, label_cfg, dcfg.runs, shaping)
                labels.append({"request_id": rid, "split": split, "kind": kind, "from_index": code, "to_index": i,
                               "from_q": origin.tolist(), "to_q": w.tolist(), "times_s": t, "checks": c, "success": s})
        if len(wps) >= 3 and dcfg.subpath_pairs:
            for _ in range(dcfg.subpath_pairs):
                i, j = sorted(rng.choice(len(wps), size=2, replace=False))
                t, c, s = _label_runs(world, wps[i], wps[j], label_cfg, dcfg.runs, shaping)
                labels.append({"request_id": rid, "split": split, "kind": "sub", "from_index": int(i), "to_index": int(j),
                               "from_q": wps[i].tolist(), "to_q": wps[j].tolist(), "times_s": t, "checks": c, "success": s})
        row = {"request_id": rid, "index": index, "scene_seed": scene_seed, "family": family, "split": split,
               "scene_json": json.dumps(scene.to_json(), separators=(",", ":")),
               "start": sg.start.tolist(), "goal": sg.goal.tolist(), "waypoints": wps.tolist(),
               "ref_path_length_rad": ref.path_length_rad, "ref_time_s": ref.time_s, "attempts": attempt + 1}
        return row, labels
    log.warning("request %d: no feasible request in %d attempts", index, dcfg.max_attempts)
    return None


def make_shard(shard: int, dcfg: DatasetConfig, cfg: PlsConfig) -> tuple[pa.Table, pa.Table, float]:
    """All requests of ``shard`` as (requests table, labels table, seconds spent)."""
    t0 = time.perf_counter()
    robot = load_robot(cfg.robot)
    rows, labels = [], []
    for index in range(shard * dcfg.shard_size, (shard + 1) * dcfg.shard_size):
        out = make_request(index, dcfg, cfg, robot)
        if out is not None:
            rows.append(out[0])
            labels.extend(out[1])
    return (pa.Table.from_pylist(rows, schema=REQUEST_SCHEMA), pa.Table.from_pylist(labels, schema=LABEL_SCHEMA),
            time.perf_counter() - t0)


# -- the directory -----------------------------------------------------------------------
def shard_paths(out: Path, shard: int) -> tuple[Path, Path]:
    return out / f"shard-{shard:05d}.requests.parquet", out / f"shard-{shard:05d}.labels.parquet"


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def read_manifest(out: Path) -> dict:
    p = Path(out) / MANIFEST
    if not p.is_file():
        return {}
    return json.loads(p.read_text())


def _write_json_atomic(path: Path, data: dict) -> None:
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1, sort_keys=True))
    os.replace(tmp, path)


def measure_us_per_check(cfg: PlsConfig, n: int = 4000) -> float:
    """This machine's µs per collision check on the benchmark scene (for rescaling labels)."""
    from .scene_families import bench_scene

    robot = load_robot(cfg.robot)
    world = CollisionWorld(robot, bench_scene(), cfg.collision)
    qs = np.random.default_rng(0).uniform(robot.lower, robot.upper, (n, 6))
    t0 = time.perf_counter()
    for q in qs:
        world.is_valid(q)
    return (time.perf_counter() - t0) / n * 1e6


def _check_out_dir(out: Path) -> None:
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-test"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise ConfigError(f"output directory {out} is not writable: {exc}") from exc


def _commit_shard(out: Path, manifest: dict, shard: int, req: pa.Table, lab: pa.Table, seconds: float) -> None:
    paths = shard_paths(out, shard)
    for table, path in zip((req, lab), paths):
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(table, tmp, compression="zstd")
        os.replace(tmp, path)
    manifest["shards"][str(shard)] = {
        "requests": req.num_rows, "labels": lab.num_rows,
        "pairs": int(sum(len(t) for t in lab.column("times_s").to_pylist())) if lab.num_rows else 0,
        "seconds": round(seconds, 2), "files": {p.name: file_sha256(p) for p in paths}}
    _write_json_atomic(out / MANIFEST, manifest)


def generate(out: str | Path, n_requests: int, dcfg: DatasetConfig, cfg: PlsConfig, *,
             workers: int | None = None, ray_address: str | None = None, progress: bool = True,
             max_shards: int | None = None) -> dict:
    """Generate (or continue) the dataset in ``out`` up to ``n_requests`` requests.

    Local: a process pool of ``workers`` (default: all cores). ``ray_address``: the same shards
    as Ray tasks on that cluster ('local' starts a local Ray). Returns the manifest.
    ``max_shards``: stop after this many new shards (for chunked runs).
    """
    if n_requests < 0:
        raise ConfigError(f"--requests must be >= 0, got {n_requests}")
    if max_shards is not None and max_shards < 0:
        raise ConfigError(f"--max-shards must be >= 0, got {max_shards}")
    out = Path(out)
    _check_out_dir(out)
    manifest = read_manifest(out)
    cfg_dict = config_record(dcfg)
    if manifest:
        if manifest.get("schema_version") != SCHEMA_VERSION:
            raise ConfigError(f"{out}: schema version {manifest.get('schema_version')} != {SCHEMA_VERSION}")
        if manifest.get("dataset_config") != json.loads(json.dumps(cfg_dict)):
            raise ConfigError(f"{out}: was generated with another dataset config; use a new directory")
    else:
        manifest = {"schema_version": SCHEMA_VERSION, "dataset_config": cfg_dict, "shards": {},
                    "machine": {"cores": os.cpu_count(), "platform": platform.platform(),
                                "python": platform.python_version(),
                                "us_per_check": round(measure_us_per_check(cfg), 2)}}
        _write_json_atomic(out / MANIFEST, manifest)
    n_shards = math.ceil(n_requests / dcfg.shard_size)
    todo = [k for k in range(n_shards) if str(k) not in manifest["shards"] or not all(
        p.is_file() for p in shard_paths(out, k))]
    if max_shards is not None:
        todo = todo[:max_shards]
    for stale in out.glob("*.tmp"):
        stale.unlink()
    done_requests = sum(s["requests"] for s in manifest["shards"].values())
    if not todo:
        return manifest
    from tqdm import tqdm

    bar = tqdm(total=len(todo) * dcfg.shard_size, desc="requests", unit="req", disable=not progress,
               initial=0, smoothing=0.1)
    t0 = time.perf_counter()
    made = 0
    for shard, req, lab, seconds in _run_shards(todo, dcfg, cfg, workers, ray_address):
        _commit_shard(out, manifest, shard, req, lab, seconds)
        made += req.num_rows
        bar.update(dcfg.shard_size)
        rate = made / max(1e-9, time.perf_counter() - t0) * 60
        bar.set_postfix_str(f"{rate:.1f} req/min, {done_requests + made} total")
    bar.close()
    return manifest


def _shard_task(args):
    shard, dcfg, cfg = args
    logging.getLogger("pls_planner").setLevel(logging.WARNING)
    req, lab, seconds = make_shard(shard, dcfg, cfg)
    return shard, req, lab, seconds


def _run_shards(todo: Sequence[int], dcfg: DatasetConfig, cfg: PlsConfig, workers: int | None,
                ray_address: str | None) -> Iterator[tuple[int, pa.Table, pa.Table, float]]:
    if ray_address:
        import ray

        if not ray.is_initialized():
            if ray_address == "local":
                ray.init(num_cpus=workers or os.cpu_count(), include_dashboard=False, log_to_driver=False)
            else:
                ray.init(address=ray_address, log_to_driver=False)
        task = ray.remote(num_cpus=1)(_shard_task)
        pending = [task.remote((k, dcfg, cfg)) for k in todo]
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            yield ray.get(ready[0])
        return
    n = workers or os.cpu_count() or 1
    if n <= 1:
        for k in todo:
            yield _shard_task((k, dcfg, cfg))
        return
    import multiprocessing as mp

    with mp.get_context("spawn").Pool(n) as pool:
        yield from pool.imap_unordered(_shard_task, [(k, dcfg, cfg) for k in todo])


# -- reading -------------------------------------------------------------------------------
def _check_schema(table: pa.Table, expected: pa.Schema, path: Path) -> None:
    version = (table.schema.metadata or {}).get(b"pls_schema_version", b"").decode()
    if version != str(SCHEMA_VERSION):
        raise ConfigError(f"{path}: schema version {version or '?'} != {SCHEMA_VERSION}")
    if not table.schema.remove_metadata().equals(expected.remove_metadata()):
        raise ConfigError(f"{path}: columns differ from schema v{SCHEMA_VERSION}")


def shard_keys(manifest: dict[str, Any], where: str | Path, max_shards: int | None = None) -> list[str]:
    """The manifest's shard keys in order, or its first ``max_shards`` (a fixed snapshot of a
    directory that is still growing; fewer than that is a :class:`ConfigError`)."""
    keys = sorted(manifest.get("shards", {}), key=int)
    if max_shards is None:
        return keys
    if len(keys) < max_shards:
        raise ConfigError(f"{where}: {max_shards} shards asked for, the manifest has {len(keys)}")
    return keys[:max_shards]


def read_dataset(out: str | Path, split: str | None = None, verify: bool = True, max_shards: int | None = None
                 ) -> tuple[pa.Table, pa.Table]:
    """(requests, labels) of every complete shard (or of the first ``max_shards``), schema
    checked; ``split`` filters."""
    out = Path(out)
    manifest = read_manifest(out)
    if not manifest:
        raise ConfigError(f"{out}: no {MANIFEST}; not a dataset directory")
    reqs, labs = [], []
    for key in shard_keys(manifest, out, max_shards):
        info = manifest["shards"][key]
        for path, schema, dest in zip(shard_paths(out, int(key)), (REQUEST_SCHEMA, LABEL_SCHEMA), (reqs, labs)):
            if verify and file_sha256(path) != info["files"][path.name]:
                raise ConfigError(f"{path}: checksum differs from the manifest (corrupt shard)")
            table = pq.read_table(path)
            _check_schema(table, schema, path)
            dest.append(table)
    req = pa.concat_tables(reqs) if reqs else REQUEST_SCHEMA.empty_table()
    lab = pa.concat_tables(labs) if labs else LABEL_SCHEMA.empty_table()
    if split:
        import pyarrow.compute as pc

        req = req.filter(pc.equal(req["split"], split))
        lab = lab.filter(pc.equal(lab["split"], split))
    return req, lab


def scene_of(row: dict[str, Any]) -> Scene:
    return parse_scene(row["request_id"], json.loads(row["scene_json"]))


# -- stats ---------------------------------------------------------------------------------
def stats(out: str | Path, png: str | Path | None = None) -> dict:
    """Counts, planning-time quantiles and a histogram PNG of planning times with normal and
    log-normal fits (like the paper's Fig. 5)."""
    req, lab = read_dataset(out)
    manifest = read_manifest(Path(out))
    times = np.array([t for ts in lab.column("times_s").to_pylist() for t in ts], dtype=float)
    succ = np.array([s for ss in lab.column("success").to_pylist() for s in ss], dtype=bool)
    kinds = lab.column("kind").to_pylist()
    splits = req.column("split").to_pylist()
    seconds = sum(s["seconds"] for s in manifest["shards"].values())
    r = {"requests": req.num_rows, "labelled_pairs": lab.num_rows,
         "start_pairs": kinds.count("start"), "goal_pairs": kinds.count("goal"), "sub_pairs": kinds.count("sub"),
         "runs": int(times.size), "success_rate": float(succ.mean()) if succ.size else math.nan,
         "splits": {s: splits.count(s) for s in ("train", "val", "test")},
         "families": {f: req.column("family").to_pylist().count(f) for f in sorted(set(req.column("family").to_pylist()))},
         "time_quantiles_s": {str(q): float(np.quantile(times, q)) for q in (0.1, 0.5, 0.9, 0.95, 0.99)} if times.size else {},
         "fraction_le_0.05s": float(np.mean(times[succ] <= 0.05)) if succ.any() else math.nan,
         "worker_seconds": seconds,
         "requests_per_hour_per_core": req.num_rows / seconds * 3600 if seconds else math.nan,
         "machine": manifest.get("machine", {})}
    if png:
        _histogram(lab, Path(png))
        r["histogram_png"] = str(png)
    return r


def _histogram(lab: pa.Table, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from scipy import stats as st

    rows = [(np.array(t), np.array(s)) for t, s in zip(lab.column("times_s").to_pylist(), lab.column("success").to_pylist())]
    rows = [t for t, s in rows if s.all() and np.ptp(t) > 0 and t.min() > 0.003]
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.6))
    rng = np.random.default_rng(0)
    picks = rng.choice(len(rows), size=min(3, len(rows)), replace=False) if rows else []
    for ax, k in zip(axes[:3], picks):
        t = rows[k]
        ax.hist(t, bins=12, density=True, color="0.75", edgecolor="0.4")
        xs = np.linspace(max(1e-4, t.min() * 0.5), t.max() * 1.3, 200)
        mu, sd = t.mean(), t.std(ddof=1)
        ax.plot(xs, st.norm.pdf(xs, mu, sd), "r-", label="normal")
        lm, ls = np.log(t).mean(), np.log(t).std(ddof=1)
        ax.plot(xs, st.lognorm.pdf(xs, ls, scale=np.exp(lm)), "g-", label="log-normal")
        ax.axvline(st.norm.ppf(0.95, mu, sd), color="r", ls="--", lw=1)
        ax.axvline(np.exp(lm + 1.6449 * ls), color="g", ls="--", lw=1)
        ax.set_xlabel("planning time [s]")
        ax.set_title(f"one pair, {len(t)} runs")
        ax.legend(fontsize=7)
    all_t = np.array([t for ts in lab.column("times_s").to_pylist() for t in ts])
    if all_t.size:
        axes[3].hist(np.log10(np.clip(all_t, 1e-4, None)), bins=50, color="steelblue")
    axes[3].set_xlabel("log10 planning time [s], all runs")
    axes[3].set_title("all labels")
    fig.suptitle("RRTConnect planning times: samples with normal and log-normal fits (dashed: t95)")
    fig.tight_layout()
    png.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(png, dpi=110)
    plt.close(fig)

