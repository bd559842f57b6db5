"""The Parquet dataset (:mod:`pls_planner.lab.data.dataset`) as training tensors.

Per split: the requests' voxel grids (computed once per request and kept in memory as uint8),
starts and goals; the CVAE targets (waypoints that pass the subgoal time filter, paper III-B),
also for the reversed request (goal -> start, filtered by the goal -> waypoint label: the
reference path is as valid backwards);
and every labelled pair (kinds start, goal and sub) with its runs for the time estimators
(III-C). Runs are padded to the longest run list with a mask; a failed run is right-censored
at the dataset's ``label_time_limit_s`` (its time) and at its recorded count (its checks: a
lower bound when the planner was stopped).

A proposal-label directory (:mod:`pls_planner.lab.data.proposal_dataset`, several BIT* reference
paths per request) reads the same way, except for its CVAE targets: every inner waypoint of every
reference path, forwards and reversed. Its labels are the deployed proposals, not the waypoints,
so no waypoint has its own time label to filter on.
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import torch

from ..data import proposal_dataset as prop
from ..data.dataset import read_manifest, scene_of
from ...errors import ConfigError
from ...learning.config import LearningConfig
from ...learning.encoding import VoxelEncoder

log = logging.getLogger(__name__)

KIND_CODES = {"start": 0, "goal": 1, "sub": 2}


@dataclass
class SplitData:
    """One split. R requests, M CVAE targets, P labelled pairs of N (padded) runs."""

    name: str
    request_ids: list[str]
    voxels: torch.Tensor  # (R, nx, ny, nz) uint8
    starts: torch.Tensor  # (R, 6) float32 [rad]
    goals: torch.Tensor  # (R, 6)
    sg_req: torch.Tensor  # (M,) int64 request index of each CVAE target
    sg_x: torch.Tensor  # (M, 6) waypoints [rad]
    rev_req: torch.Tensor  # (M',) reversed requests (goal -> start): waypoints passing the goal-label filter
    rev_x: torch.Tensor  # (M', 6)
    n_waypoints: int  # waypoints before the time filter
    lab_req: torch.Tensor  # (P,) int64
    lab_kind: torch.Tensor  # (P,) int64, KIND_CODES
    lab_from: torch.Tensor  # (P, 6)
    lab_to: torch.Tensor  # (P, 6)
    times: torch.Tensor  # (P, N) float32 [s]; censored runs hold the limit
    checks: torch.Tensor  # (P, N) float32
    censored: torch.Tensor  # (P, N) bool
    mask: torch.Tensor  # (P, N) bool, True for recorded runs

    @property
    def n_requests(self) -> int:
        return len(self.request_ids)

    @property
    def n_pairs(self) -> int:
        return int(self.lab_req.shape[0])

    @property
    def n_targets(self) -> int:
        return int(self.sg_req.shape[0])

    def fingerprint(self) -> str:
        return hashlib.sha256("\n".join(self.request_ids).encode()).hexdigest()[:16]


def label_time_limit(data_dir: str | Path) -> float:
    m = read_manifest(Path(data_dir))
    try:
        return float(m["config" if m.get("format") == prop.FORMAT else "dataset_config"]["label_time_limit_s"])
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"{data_dir}: manifest.json has no label_time_limit_s") from exc


def _pad(rows: list[list], fill: float, dtype) -> np.ndarray:
    n = max((len(r) for r in rows), default=0)
    out = np.full((len(rows), n), fill, dtype=dtype)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out


def subgoal_mask(times: np.ndarray, success: np.ndarray, mask: np.ndarray, max_time_s: float,
                 quantile: float) -> np.ndarray:
    """(P,) True where the ``quantile`` of a pair's runs (failures = +inf) is <= ``max_time_s``."""
    t = np.where(success, times, np.inf)
    t = np.where(mask, t, np.nan)
    with np.errstate(invalid="ignore"):
        q = np.nanquantile(t, quantile, axis=1, method="linear")
    return np.nan_to_num(q, nan=np.inf) <= max_time_s


def read_verified(data_dir: str | Path, max_shards: int | None = None):
    """(requests, labels) tables of every shard of the manifest whose files match their sha256.

    Like :func:`pls_planner.lab.data.dataset.read_dataset` (or, for a proposal-label directory,
    :func:`pls_planner.lab.data.proposal_dataset.read_proposals`), except that a shard whose checksum differs
    (a shard rewritten after the manifest named it, e.g. by a second generator on the same
    directory) is skipped with a warning instead of failing the whole read. Schema versions are
    checked as there. ``max_shards``: only the first N shards of the manifest (a fixed snapshot
    of a dataset that is still growing).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ..data import dataset as ds

    d = Path(data_dir)
    manifest = read_manifest(d)
    if not manifest:
        raise ConfigError(f"{d}: no {ds.MANIFEST}; not a dataset directory")
    proposals = manifest.get("format") == prop.FORMAT
    version, schemas = ((prop.SCHEMA_VERSION, (prop.PROPOSAL_REQUEST_SCHEMA, prop.PROPOSAL_LABEL_SCHEMA)) if proposals
                        else (ds.SCHEMA_VERSION, (ds.REQUEST_SCHEMA, ds.LABEL_SCHEMA)))
    if manifest.get("schema_version") != version:
        raise ConfigError(f"{d}: schema version {manifest.get('schema_version')} != {version}")
    reqs, labs, bad = [], [], []
    for key in ds.shard_keys(manifest, d, max_shards):
        files = manifest["shards"][key]["files"]
        paths = [d / f"shard-{int(key):05d}.{t}.parquet" for t in ("requests", "labels")]
        if not all(p.is_file() and hashlib.sha256(p.read_bytes()).hexdigest() == files.get(p.name) for p in paths):
            bad.append(int(key))
            continue
        for path, schema, dest in zip(paths, schemas, (reqs, labs)):
            table = pq.read_table(path)
            if not table.schema.remove_metadata().equals(schema.remove_metadata()):
                raise ConfigError(f"{path}: columns differ from schema v{version}")
            dest.append(table)
    if bad:
        log.warning("%s: skipped %d shard(s) whose files differ from the manifest's sha256: %s", d, len(bad), bad[:20])
    req = pa.concat_tables(reqs) if reqs else schemas[0].empty_table()
    lab = pa.concat_tables(labs) if labs else schemas[1].empty_table()
    return req, lab


def load_splits(data_dir: str | Path | Sequence[str | Path], cfg: LearningConfig, encoder: VoxelEncoder,
                splits: tuple[str, ...] = ("train", "val", "test")) -> dict[str, SplitData]:
    """Read the dataset(s) in ``data_dir`` (one directory or several) once each
    (:func:`read_verified`) and build each split. Several directories are concatenated split by
    split; each keeps its own ``label_time_limit_s`` for its censored runs."""
    import pyarrow.compute as pc

    dirs = data_dirs(data_dir)
    parts: dict[str, list[SplitData]] = {s: [] for s in splits}
    for d, n in zip(dirs, shard_limits(data_dir)):
        req, lab = read_verified(d, n)
        limit = label_time_limit(d)
        for s in splits:
            parts[s].append(_split(s, req.filter(pc.equal(req["split"], s)), lab.filter(pc.equal(lab["split"], s)),
                                   limit, cfg, encoder))
    return {s: concat_splits(p) for s, p in parts.items()}


def _spec(d: str | Path) -> tuple[Path, int | None]:
    """``DIR`` or ``DIR:N`` (the first N shards of DIR)."""
    text = str(d)
    head, sep, tail = text.rpartition(":")
    if sep and tail.isdigit() and head:
        if int(tail) < 1:
            raise ConfigError(f"{text}: the shard count after ':' must be >= 1")
        return Path(head), int(tail)
    return Path(text), None


def _specs(data_dir: str | Path | Sequence[str | Path]) -> list[tuple[Path, int | None]]:
    items = [data_dir] if isinstance(data_dir, (str, Path)) else list(data_dir)
    return [_spec(d) for d in items]


def shard_limits(data_dir: str | Path | Sequence[str | Path]) -> list[int | None]:
    """Per directory of ``data_dir`` the shard count of a ``DIR:N`` spec (None: all shards)."""
    return [n for _, n in _specs(data_dir)]


def data_dirs(data_dir: str | Path | Sequence[str | Path]) -> list[Path]:
    """``data_dir`` (``DIR`` or ``DIR:N`` items, N = first N shards) as a non-empty list of
    distinct directories."""
    dirs = [d for d, _ in _specs(data_dir)]
    if not dirs:
        raise ConfigError("no dataset directory given")
    if len({d.resolve() for d in dirs}) != len(dirs):
        raise ConfigError(f"a dataset directory is given twice: {[str(d) for d in dirs]}")
    return dirs


def concat_splits(parts: Sequence[SplitData]) -> SplitData:
    """One split from the same split of several datasets (request indices offset, runs padded
    to the longest run list with ``mask`` False)."""
    if len(parts) == 1:
        return parts[0]
    n_runs = max(p.times.shape[1] for p in parts)

    def pad(t: torch.Tensor, fill) -> torch.Tensor:
        if t.shape[1] == n_runs:
            return t
        extra = torch.full((t.shape[0], n_runs - t.shape[1]), fill, dtype=t.dtype)
        return torch.cat([t, extra], dim=1)

    offsets = np.cumsum([0] + [p.n_requests for p in parts[:-1]])
    cat = lambda xs: torch.cat(list(xs))  # noqa: E731
    return SplitData(
        name=parts[0].name, request_ids=[r for p in parts for r in p.request_ids],
        voxels=cat(p.voxels for p in parts), starts=cat(p.starts for p in parts), goals=cat(p.goals for p in parts),
        sg_req=cat(p.sg_req + int(o) for p, o in zip(parts, offsets)), sg_x=cat(p.sg_x for p in parts),
        rev_req=cat(p.rev_req + int(o) for p, o in zip(parts, offsets)), rev_x=cat(p.rev_x for p in parts),
        n_waypoints=sum(p.n_waypoints for p in parts),
        lab_req=cat(p.lab_req + int(o) for p, o in zip(parts, offsets)), lab_kind=cat(p.lab_kind for p in parts),
        lab_from=cat(p.lab_from for p in parts), lab_to=cat(p.lab_to for p in parts),
        times=cat(pad(p.times, 0.0) for p in parts), checks=cat(pad(p.checks, 0.0) for p in parts),
        censored=cat(pad(p.censored, False) for p in parts), mask=cat(pad(p.mask, False) for p in parts))


def _split(split: str, req, lab, limit: float, cfg: LearningConfig, encoder: VoxelEncoder) -> SplitData:
    """One split from its request and label tables (``cfg.train.max_requests``: first N requests)."""
    rows = req.to_pylist()
    if cfg.train.max_requests:
        rows = rows[: cfg.train.max_requests]
    ids = [r["request_id"] for r in rows]
    index = {rid: i for i, rid in enumerate(ids)}
    vox = np.zeros((len(rows), *encoder.shape), dtype=np.uint8)
    for i, r in enumerate(rows):
        vox[i] = encoder.occupancy(scene_of(r))
    starts = np.array([r["start"] for r in rows], dtype=np.float32).reshape(-1, 6)
    goals = np.array([r["goal"] for r in rows], dtype=np.float32).reshape(-1, 6)

    labels = [r for r in lab.to_pylist() if r["request_id"] in index]
    times = _pad([r["times_s"] for r in labels], 0.0, np.float64)
    checks = _pad([r["checks"] for r in labels], 0.0, np.float64)
    success = _pad([r["success"] for r in labels], True, bool)
    mask = _pad([[True] * len(r["times_s"]) for r in labels], False, bool)
    censored = mask & ~success
    times = np.where(censored, limit, times)

    sg_req, sg_x, rev_req, rev_x, n_wp = [], [], [], [], 0
    if rows and "references" in rows[0]:
        # proposal labels: every inner waypoint of every reference path, both directions
        for i, r in enumerate(rows):
            for path in r["references"]:
                inner = path[1:-1]
                n_wp += len(inner)
                sg_req += [i] * len(inner)
                sg_x += inner
        rev_req, rev_x = list(sg_req), list(sg_x)
        log.info("split %s: %d requests, %d labelled pairs, %d reference-path waypoints", split, len(rows),
                 len(labels), len(sg_x))
    else:
        # CVAE targets: waypoints whose start -> waypoint label passes the time filter (III-B)
        keep = subgoal_mask(np.array(times), success, mask, cfg.train.subgoal_max_time_s,
                            cfg.train.subgoal_time_quantile)
        # and, for the reversed request (goal -> start), waypoints whose goal -> waypoint label passes
        ok = {(r["kind"], r["request_id"], r["to_index"]) for r, k in zip(labels, keep) if k}
        for i, r in enumerate(rows):
            for j, w in enumerate(r["waypoints"]):
                n_wp += 1
                if ("start", r["request_id"], j) in ok:
                    sg_req.append(i)
                    sg_x.append(w)
                if ("goal", r["request_id"], j) in ok:
                    rev_req.append(i)
                    rev_x.append(w)
        log.info("split %s: %d requests, %d labelled pairs, %d of %d waypoints pass the %.3g s filter (q=%.2f)",
                 split, len(rows), len(labels), len(sg_x), n_wp, cfg.train.subgoal_max_time_s,
                 cfg.train.subgoal_time_quantile)
    f32 = lambda a: torch.as_tensor(np.asarray(a, dtype=np.float32))  # noqa: E731
    return SplitData(
        name=split, request_ids=ids, voxels=torch.from_numpy(vox), starts=f32(starts), goals=f32(goals),
        sg_req=torch.as_tensor(np.asarray(sg_req, dtype=np.int64)), sg_x=f32(np.asarray(sg_x).reshape(-1, 6)),
        rev_req=torch.as_tensor(np.asarray(rev_req, dtype=np.int64)), rev_x=f32(np.asarray(rev_x).reshape(-1, 6)),
        n_waypoints=n_wp,
        lab_req=torch.as_tensor(np.array([index[r["request_id"]] for r in labels], dtype=np.int64)),
        lab_kind=torch.as_tensor(np.array([KIND_CODES.get(r["kind"], 2) for r in labels], dtype=np.int64)),
        lab_from=f32(np.array([r["from_q"] for r in labels]).reshape(-1, 6)),
        lab_to=f32(np.array([r["to_q"] for r in labels]).reshape(-1, 6)),
        times=f32(times), checks=f32(checks), censored=torch.from_numpy(censored), mask=torch.from_numpy(mask))
