"""The deployed model: subgoal candidates from the CVAE and t95 from the temporal estimators
(paper III-B, III-C, III-D). No training code.

Typical use per planning cycle::

    model = SubgoalModel.load("models/pls_v0")          # once
    emb = model.encode(scene)                            # once per scene change (voxels + conv net)
    cand = model.sample(emb, start, goal, n=64, rng=0)   # (64, 6) within the joint limits
    t_s = model.t95(emb, start, cand)                    # start-to-sample metric (III-D)
    t_g = model.t95(emb, goal, cand)                     # goal-to-sample metric (III-D)

The goal-to-sample metric queries the estimator with ``from_q = goal``, ``to_q = candidate``,
the orientation of the dataset's "goal" labels. :meth:`SubgoalModel.propose` does the three
calls at once (one decoder pass, one estimator pass over 2n pairs).

The networks run in onnxruntime from the model's ONNX export (``onnx/``, written by ``pls
train``), or in torch from ``weights.pt`` when there is no export (:mod:`.runtime`,
``backend``). Nothing here imports torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import NonFiniteError, ShapeError
from ..scene import Scene
from . import distributions as dist
from .calibration import ConformalCorrection
from .encoding import VoxelEncoder
from .model_file import check_robot, read_meta, read_model_config
from .runtime import open_backend

NDOF = 6


def _rng(rng) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    return np.random.default_rng(rng)


def _q(x, what: str, batch: bool) -> np.ndarray:
    a = np.asarray(x, dtype=np.float32)
    if batch and a.ndim == 1:
        a = a[None]
    if (batch and (a.ndim != 2 or a.shape[1] != NDOF)) or (not batch and a.shape != (NDOF,)):
        want = f"(B, {NDOF}) or ({NDOF},)" if batch else f"({NDOF},)"
        raise ShapeError(f"{what}: expected {want} joint positions, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise NonFiniteError(f"{what}: joint positions must be finite")
    return a


@dataclass(frozen=True)
class Proposal:
    """n candidates (n, 6) [rad] with their start -> candidate and goal -> candidate q-quantiles
    (n,) [s] (or checks)."""

    candidates: np.ndarray
    t_from_start: np.ndarray
    t_to_goal: np.ndarray


class SubgoalModel:
    """A loaded ``models/NAME/`` directory. Not thread-safe (one voxel encoder / robot)."""

    def __init__(self, path: Path, meta: dict[str, Any], cfg, conformal: ConformalCorrection, net, robot):
        self.path = path
        self.meta = meta
        self.cfg = cfg
        self.conformal = conformal
        self.net = net  # a runtime backend: OnnxNet or TorchNet
        self.backend: str = net.name
        self.robot = robot
        self.lower = np.asarray(robot.lower, dtype=float)
        self.upper = np.asarray(robot.upper, dtype=float)
        self.voxel_encoder = VoxelEncoder(self.cfg.grid, robot.copy())
        self.latent_dim = self.cfg.model.latent_dim
        self.embedding_dim = self.cfg.model.env_dim

    @classmethod
    def load(cls, path: str | Path, robot=None, backend: str = "auto") -> "SubgoalModel":
        """Load and check ``path`` (raises ModelFileError); ``robot``: default the shipped UR10e;
        ``backend``: ``auto`` (the ONNX export when it is there and onnxruntime is installed,
        else torch), ``onnx`` or ``torch``."""
        if robot is None:
            from ..robots import load_robot

            robot = load_robot()
        d = Path(path)
        meta = read_meta(d)
        check_robot(d, meta, robot)
        cfg = read_model_config(d, meta)
        net = open_backend(d, meta, robot, backend)
        return cls(d, meta, cfg, ConformalCorrection.from_json(meta.get("conformal") or {}), net, robot)

    def set_threads(self, n: int) -> None:
        """Intra-op threads of the backend. One thread: on a loaded machine more threads wait for
        each other, and one scene encoding took 85-110 ms with 2 on 2 busy cores against 0.7 ms
        with 1 (``pls.inference_threads``)."""
        self.net.set_threads(n)

    # -- environment -----------------------------------------------------------------------
    def voxelize(self, scene: Scene) -> np.ndarray:
        """(nx, ny, nz) bool occupancy of ``scene``."""
        return self.voxel_encoder.occupancy(scene)

    def encode_voxels(self, voxels: np.ndarray) -> np.ndarray:
        """(nx, ny, nz) occupancy -> (E,) float32 embedding."""
        v = np.ascontiguousarray(voxels, dtype=np.float32)[None]
        return np.array(self.net.embed(v)[0], dtype=np.float32)

    def encode(self, scene: Scene) -> np.ndarray:
        """Scene -> (E,) float32 environment embedding."""
        return self.encode_voxels(self.voxelize(scene))

    def _emb(self, embedding) -> np.ndarray:
        e = np.asarray(embedding, dtype=np.float32)
        if e.shape != (self.embedding_dim,):
            raise ShapeError(f"embedding: expected ({self.embedding_dim},) from encode(), got shape {e.shape}")
        return np.ascontiguousarray(e[None])

    # -- CVAE ------------------------------------------------------------------------------
    def _sample_t(self, emb: np.ndarray, start: np.ndarray, goal: np.ndarray, n: int, rng) -> np.ndarray:
        if int(n) < 1:
            raise ShapeError(f"n must be >= 1, got {n}")
        z = _rng(rng).standard_normal((int(n), self.latent_dim)).astype(np.float32)
        x = self.net.sample(emb, start[None], goal[None], z)
        return np.clip(x.astype(np.float64), self.lower, self.upper)

    def sample(self, embedding, start, goal, n: int, rng=None) -> np.ndarray:
        """n subgoal candidates f(z, c), z ~ N(0, I): (n, 6) [rad] clipped to the joint limits.
        ``rng``: a numpy Generator, a seed, or None (fresh entropy)."""
        s, g = _q(start, "start", False), _q(goal, "goal", False)
        return self._sample_t(self._emb(embedding), s, g, n, rng)

    # -- temporal estimates --------------------------------------------------------------
    def _z(self, quantity: str, family: str, confidence: float, conformal: bool) -> float:
        if conformal:
            return self.conformal.z_for(quantity, family, confidence)
        return dist.z_of(confidence)

    def _pairs(self, from_q, to_q) -> tuple[np.ndarray, np.ndarray]:
        f, t = _q(from_q, "from_q", True), _q(to_q, "to_q", True)
        if f.shape[0] != t.shape[0]:
            if f.shape[0] == 1:
                f = np.broadcast_to(f, t.shape)
            elif t.shape[0] == 1:
                t = np.broadcast_to(t, f.shape)
            else:
                raise ShapeError(f"from_q has {f.shape[0]} rows and to_q {t.shape[0]}; give equal B or one row")
        return np.ascontiguousarray(f), np.ascontiguousarray(t)

    def distribution(self, embedding, from_q, to_q, quantity: str = "time", dist_name: str = "lognormal"
                     ) -> tuple[np.ndarray, np.ndarray]:
        """(mu, sigma) (B,) of the estimated distribution (log-space for log-normal; seconds or
        checks for normal)."""
        f, t = self._pairs(from_q, to_q)
        dist.check_family(dist_name)
        mu, sigma = self.net.distribution(self._emb(embedding), f, t, quantity, dist_name)
        return mu.astype(np.float64), sigma.astype(np.float64)

    def quantile(self, embedding, from_q, to_q, quantity: str = "time", dist: str = "lognormal",
                 confidence: float = 0.95, conformal: bool = True) -> np.ndarray:
        """q-quantile (B,) of planning time [s] (``quantity='time'``) or collision checks."""
        z = self._z(quantity, dist, confidence, conformal)
        mu, sigma = self.distribution(embedding, from_q, to_q, quantity, dist)
        return dist_quantile(mu, sigma, z, dist)

    def t95(self, embedding, from_q, to_q, dist: str = "lognormal", confidence: float = 0.95,
            conformal: bool = True) -> np.ndarray:
        """t95 (B,) [s] of planning from ``from_q`` (B, 6) | (6,) to ``to_q`` (B, 6) | (6,)."""
        return self.quantile(embedding, from_q, to_q, "time", dist, confidence, conformal)

    def checks95(self, embedding, from_q, to_q, dist: str = "lognormal", confidence: float = 0.95,
                 conformal: bool = True) -> np.ndarray:
        """The same quantile (B,) for the number of collision checks."""
        return self.quantile(embedding, from_q, to_q, "checks", dist, confidence, conformal)

    def propose(self, embedding, start, goal, n: int, rng=None, dist: str = "lognormal",
                confidence: float = 0.95, conformal: bool = True, quantity: str = "time") -> Proposal:
        """n candidates and both metrics of III-D in one pass."""
        s, g = _q(start, "start", False), _q(goal, "goal", False)
        z = self._z(quantity, dist, confidence, conformal)
        emb = self._emb(embedding)
        cand = self._sample_t(emb, s, g, n, rng)
        c32 = cand.astype(np.float32)
        origins = np.repeat(np.stack([s, g]), len(cand), axis=0)
        mu, sigma = self.net.distribution(emb, origins, np.concatenate((c32, c32)), quantity, dist)
        tq = dist_quantile(mu.astype(np.float64), sigma.astype(np.float64), z, dist)
        return Proposal(cand, tq[: len(cand)], tq[len(cand):])


def dist_quantile(mu: np.ndarray, sigma: np.ndarray, z: float, family: str) -> np.ndarray:
    return dist.quantile_from_z(mu, sigma, z, family)
