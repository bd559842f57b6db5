"""A planning-time estimator that sees where the obstacles are, and the proposal mixture it
selects from.

- :class:`DistanceGrid`: a scene -> the distance [m] from every cell centre of a fine workspace
  grid to the nearest occupied cell (0 inside obstacles and the other arms), from the analytic
  occupancy of :class:`~.encoding.VoxelEncoder` and scipy's chessboard distance transform (a lower
  bound of the Euclidean distance).
- :class:`SegmentFeatures`: for B pairs (from, to): the configurations at ``n_interp`` evenly
  spaced points of the joint-space segment, the base-frame positions of ``LINK_POINTS`` on the
  arm at each (differentiable FK, :class:`~.fk_torch.TorchFK`), the distance-field value at each
  (nearest cell), clipped to ``clip_m``; plus their minimum per link point and over the whole
  segment, the fraction of points closer than ``near_m``, the joint-space difference and its norm,
  and a positional encoding of both ends. Plain tensor ops (gather on computed indices), so the
  module traces and exports to ONNX.
- :class:`GeometryEstimator`: those features -> an MLP -> (mu, sigma) of log planning time (a
  log-normal), trained with a right-censored likelihood (``learning.train_geometry``).
- :class:`GeometryModel`: the deployed object, with the interface of
  :class:`~.inference.SubgoalModel` (``load``, ``encode``, ``sample``, ``t95``, ``propose``,
  ``set_threads``): the embedding is the flattened distance grid; candidates are a mixture of
  line, box and (optionally) a base model's CVAE samples; t95 comes from the estimator with a
  split-conformal shift fitted on validation labels.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import torch
from torch import nn

from ..errors import ModelFileError, ShapeError
from .config import GridConfig
from .encoding import VoxelEncoder, pe_dim, positional_encoding
from .fk_torch import TorchFK

FORMAT = "pls-geometry-model"
FORMAT_VERSION = 1
NDOF = 6
LINK_POINTS: tuple[tuple[str, float, float, float], ...] = (
    ("upper_arm_link", 0.0, 0.0, 0.0),
    ("forearm_link", 0.0, 0.0, 0.0),  # elbow
    ("forearm_link", 0.3, 0.0, 0.0),
    ("wrist_1_link", 0.0, 0.0, 0.0),
    ("wrist_2_link", 0.0, 0.0, 0.0),
    ("wrist_3_link", 0.0, 0.0, 0.0),
    ("tool0", 0.0, 0.0, 0.0),
    ("tool0", 0.0, 0.0, 0.1),
)
FINE_GRID = GridConfig(lower_m=(-1.6, -1.6, -0.1), upper_m=(1.6, 1.6, 1.5), shape=(40, 40, 20), inflate_cells=1.0)


class DistanceGrid:
    """Scene -> (nx * ny * nz,) float32 distance field [m] (C order of ``occ[ix, iy, iz]``)."""

    def __init__(self, grid: GridConfig = FINE_GRID, robot: Any | None = None):
        self.grid = grid
        self.voxels = VoxelEncoder(grid, robot)

    def occupancy(self, scene) -> np.ndarray:
        return self.voxels.occupancy(scene)

    def field(self, scene) -> np.ndarray:
        from scipy.ndimage import distance_transform_cdt

        occ = self.occupancy(scene)
        if not occ.any():
            return np.full(occ.size, 10.0, dtype=np.float32)
        # chessboard distance in cells times the smallest cell edge: a lower bound of the
        # Euclidean distance, a few times cheaper than the exact transform
        d = distance_transform_cdt(~occ, metric="chessboard").astype(np.float32)
        return (d * float(np.min(self.voxels.cell))).ravel()


class SegmentFeatures(nn.Module):
    """(G,) distance field, (B, 6) from, (B, 6) to -> (B, n_features)."""

    def __init__(self, robot, grid: GridConfig = FINE_GRID, n_interp: int = 7, clip_m: float = 0.5,
                 near_m: float = 0.08, pe_levels: int = 1, points: Sequence[Sequence] = LINK_POINTS):
        super().__init__()
        self.fk = TorchFK(robot, points)
        self.n_interp = int(n_interp)
        self.n_points = len(points)
        self.clip_m = float(clip_m)
        self.near_m = float(near_m)
        self.pe_levels = int(pe_levels)
        shape = [int(n) for n in grid.shape]
        lower = np.asarray(grid.lower_m, dtype=np.float32)
        cell = (np.asarray(grid.upper_m, dtype=np.float32) - lower) / np.asarray(shape, dtype=np.float32)
        self.register_buffer("lower", torch.tensor(lower), persistent=False)
        self.register_buffer("cell", torch.tensor(cell), persistent=False)
        self.register_buffer("shape_max", torch.tensor([n - 1 for n in shape], dtype=torch.long), persistent=False)
        self.register_buffer("strides", torch.tensor([shape[1] * shape[2], shape[2], 1], dtype=torch.long),
                             persistent=False)
        self.register_buffer("u", torch.linspace(0.0, 1.0, self.n_interp), persistent=False)

    @property
    def n_features(self) -> int:
        k, p = self.n_interp, self.n_points
        return k * p + p + 3 + NDOF + 1 + 2 * pe_dim(NDOF, self.pe_levels)

    def lookup(self, field: torch.Tensor, pts: torch.Tensor) -> torch.Tensor:
        """(G,) field, (..., 3) points [m] -> (...,) values at the nearest cell (clamped)."""
        idx = torch.floor((pts - self.lower) / self.cell).long()
        idx = torch.minimum(torch.clamp(idx, min=0), self.shape_max)
        flat = (idx * self.strides).sum(dim=-1)
        return field[flat.reshape(-1)].reshape(flat.shape)

    def forward(self, field: torch.Tensor, from_q: torch.Tensor, to_q: torch.Tensor) -> torch.Tensor:
        b = from_q.shape[0]
        k, p = self.n_interp, self.n_points
        d = to_q - from_q
        qs = from_q[:, None, :] + self.u[None, :, None] * d[:, None, :]  # (B, K, 6)
        pts = self.fk(qs.reshape(b * k, NDOF)).reshape(b, k, p, 3)
        dist = torch.clamp(self.lookup(field, pts), max=self.clip_m)  # (B, K, P)
        per_point = dist.min(dim=1).values  # (B, P)
        overall = per_point.min(dim=1, keepdim=True).values
        near = (dist < self.near_m).float().mean(dim=(1, 2))[:, None]
        mean = dist.mean(dim=(1, 2))[:, None]
        parts = [dist.reshape(b, k * p), per_point, overall, near, mean, d, d.norm(dim=1, keepdim=True),
                 positional_encoding(from_q, self.pe_levels), positional_encoding(to_q, self.pe_levels)]
        return torch.cat(parts, dim=1)


class GeometryEstimator(nn.Module):
    """Segment features -> (mu, sigma) of log planning time [log s]."""

    def __init__(self, robot, hidden: Sequence[int] = (256, 256), sigma_min: float = 0.05, **feature_kw):
        super().__init__()
        self.features = SegmentFeatures(robot, **feature_kw)
        layers: list[nn.Module] = []
        n = self.features.n_features
        for h in hidden:
            layers += [nn.Linear(n, int(h)), nn.SiLU()]
            n = int(h)
        layers.append(nn.Linear(n, 2))
        self.mlp = nn.Sequential(*layers)
        self.register_buffer("feat_loc", torch.zeros(self.features.n_features))
        self.register_buffer("feat_scale", torch.ones(self.features.n_features))
        self.register_buffer("loc", torch.zeros(()))
        self.register_buffer("scale", torch.ones(()))
        self.sigma_min = float(sigma_min)

    def head(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        o = self.mlp((feat - self.feat_loc) / self.feat_scale)
        return self.loc + self.scale * o[:, 0], self.sigma_min + self.scale * nn.functional.softplus(o[:, 1])

    def forward(self, field: torch.Tensor, from_q: torch.Tensor, to_q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.head(self.features(field, from_q, to_q))


def censored_lognormal_nll(mu: torch.Tensor, sigma: torch.Tensor, log_t: torch.Tensor, solved: torch.Tensor,
                           log_limit: torch.Tensor) -> torch.Tensor:
    """Per run: -log density of log t for solved runs, -log P(T > limit) for censored ones."""
    z = (log_t - mu) / sigma
    nll_obs = 0.5 * z * z + torch.log(sigma) + 0.5 * math.log(2 * math.pi)
    zc = (log_limit - mu) / sigma
    surv = torch.special.ndtr(-zc).clamp_min(1e-12)
    return torch.where(solved, nll_obs, -torch.log(surv))


@dataclass
class Calibration:
    """Split-conformal standardized-residual quantiles at ``levels`` (censored runs +inf)."""

    levels: list[float]
    z: list[float]

    def z_for(self, confidence: float) -> float:
        lv, z = np.asarray(self.levels), np.asarray(self.z)
        k = int(np.clip(np.searchsorted(lv, confidence), 0, len(lv) - 1))
        if k > 0 and np.isfinite(z[k]) and np.isfinite(z[k - 1]) and lv[k] != lv[k - 1]:
            w = (confidence - lv[k - 1]) / (lv[k] - lv[k - 1])
            return float((1 - w) * z[k - 1] + w * z[k])
        return float(z[k])


class GeometryModel:
    """The loaded ``models/NAME/`` of the geometry estimator (see the module docstring)."""

    def __init__(self, net: GeometryEstimator, meta: dict, robot, base=None, path: Path | None = None):
        self.net = net.eval()
        self.fast = NumpyEstimator(self.net)  # the same function without torch's per-op overhead
        self.meta = meta
        self.robot = robot
        self.path = path
        self.lower = np.asarray(robot.lower, dtype=float)
        self.upper = np.asarray(robot.upper, dtype=float)
        self.grid = DistanceGrid(FINE_GRID, robot.copy())
        self.calibration = Calibration(meta["calibration"]["levels"], [
            math.inf if z is None else float(z) for z in meta["calibration"]["z"]])
        self.mixture = dict(meta.get("mixture") or {"line": 0.34, "box": 0.33, "cvae": 0.33})
        self.spread_rad = float(meta.get("line_spread_rad", 0.3))
        self.padding_rad = np.asarray(meta.get("box_padding_rad", [1.6, 1.6, 1.3, 1.0, 1.0, 1.0]), dtype=float)
        self.base = base  # a SubgoalModel for the CVAE part of the mixture (None: line and box only)
        if self.base is None:
            self.mixture.pop("cvae", None)

    # -- loading -------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path, robot=None) -> "GeometryModel":
        d = Path(path)
        meta_path = d / "model.json"
        if not meta_path.is_file():
            raise ModelFileError(f"model {d}: model.json is missing")
        meta = json.loads(meta_path.read_text())
        if meta.get("format") != FORMAT or meta.get("format_version") != FORMAT_VERSION:
            raise ModelFileError(f"model {d}: not a {FORMAT} v{FORMAT_VERSION} directory")
        if robot is None:
            from ..robot import Robot

            robot = Robot()
        net = GeometryEstimator(robot, **meta["architecture"])
        try:
            state = torch.load(d / "weights.pt", map_location="cpu", weights_only=True)
            net.load_state_dict(state, strict=True)
        except (OSError, RuntimeError, EOFError) as exc:
            raise ModelFileError(f"model {d}: cannot read weights.pt: {exc}") from exc
        for p in net.parameters():
            p.requires_grad_(False)
        base = None
        if meta.get("cvae_from"):
            from ..config import share_dir
            from .inference import SubgoalModel

            bp = Path(meta["cvae_from"])
            base = SubgoalModel.load(bp if bp.is_absolute() else share_dir() / bp, robot)
        return cls(net, meta, robot, base, d)

    @staticmethod
    def set_threads(n: int) -> None:
        if torch.get_num_threads() != n:
            torch.set_num_threads(n)

    # -- environment ---------------------------------------------------------------------
    def encode(self, scene) -> dict:
        emb = {"field": self.grid.field(scene)}
        if self.base is not None:
            emb["base"] = self.base.encode(scene)
        return emb

    # -- proposals -----------------------------------------------------------------------
    def sample(self, embedding, start, goal, n: int, rng=None) -> np.ndarray:
        rng = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        s, g = np.asarray(start, dtype=float), np.asarray(goal, dtype=float)
        if s.shape != (NDOF,) or g.shape != (NDOF,):
            raise ShapeError(f"start/goal: expected ({NDOF},), got {s.shape} and {g.shape}")
        names = list(self.mixture)
        w = np.array([self.mixture[k] for k in names], dtype=float)
        counts = np.floor(w / w.sum() * n).astype(int)
        counts[0] += n - counts.sum()
        out = []
        for name, c in zip(names, counts):
            if c <= 0:
                continue
            if name == "line":
                u = rng.uniform(0.05, 0.95, size=(c, 1))
                q = s + u * (g - s)
                q[c // 4:] += rng.normal(0.0, self.spread_rad, size=(c - c // 4, NDOF))
            elif name == "box":
                lo = np.maximum(np.minimum(s, g) - self.padding_rad, self.lower)
                hi = np.minimum(np.maximum(s, g) + self.padding_rad, self.upper)
                q = rng.uniform(lo, hi, size=(c, NDOF))
            else:
                q = self.base.sample(embedding["base"], s, g, int(c), rng)
            out.append(q)
        return np.clip(np.concatenate(out), self.lower, self.upper)

    # -- estimates -----------------------------------------------------------------------
    def distribution(self, embedding, from_q, to_q) -> tuple[np.ndarray, np.ndarray]:
        f = np.atleast_2d(np.asarray(from_q, dtype=np.float32))
        t = np.atleast_2d(np.asarray(to_q, dtype=np.float32))
        if f.shape[0] != t.shape[0]:
            f, t = np.broadcast_arrays(f, t)
        if f.shape[1] != NDOF or not (np.all(np.isfinite(f)) and np.all(np.isfinite(t))):
            raise ShapeError("from_q/to_q: expected finite (B, 6) joint positions")
        mu, sigma = self.fast(embedding["field"], np.ascontiguousarray(f), np.ascontiguousarray(t), self.net.mlp)
        return mu.astype(np.float64), sigma.astype(np.float64)

    def t95(self, embedding, from_q, to_q, dist: str = "lognormal", confidence: float = 0.95,
            conformal: bool = True) -> np.ndarray:
        """The ``confidence`` quantile (B,) [s]; the family argument is ignored (log-normal)."""
        mu, sigma = self.distribution(embedding, from_q, to_q)
        if conformal:
            z = self.calibration.z_for(confidence)
        else:
            from scipy.stats import norm

            z = float(norm.ppf(confidence))
        return np.exp(mu + z * sigma)

    def quantiles(self, embedding, from_q, to_q, confidences: Sequence[float], conformal: bool = True
                  ) -> list[np.ndarray]:
        """Several quantiles (each (B,) [s]) from one pass of the estimator."""
        mu, sigma = self.distribution(embedding, from_q, to_q)
        out = []
        for c in confidences:
            if conformal:
                z = self.calibration.z_for(c)
            else:
                from scipy.stats import norm

                z = float(norm.ppf(c))
            out.append(np.exp(mu + z * sigma))
        return out

    def propose(self, embedding, start, goal, n: int, rng=None, dist: str = "lognormal", confidence: float = 0.95,
                conformal: bool = True, quantity: str = "time"):
        from .inference import Proposal

        cand = self.sample(embedding, start, goal, n, rng)
        tq = self.t95(embedding, np.concatenate([np.repeat(np.asarray(start, float)[None], n, 0),
                                                 np.repeat(np.asarray(goal, float)[None], n, 0)]),
                      np.concatenate([cand, cand]), dist, confidence, conformal)
        return Proposal(cand, tq[:n], tq[n:])


def load_any(path: str | Path, robot=None):
    """A model directory of either kind: the geometry model or the CVAE + estimators."""
    meta = Path(path) / "model.json"
    if meta.is_file():
        try:
            fmt = json.loads(meta.read_text()).get("format")
        except json.JSONDecodeError:
            fmt = None
        if fmt == FORMAT:
            return GeometryModel.load(path, robot)
    from .inference import SubgoalModel

    return SubgoalModel.load(path, robot)


class NumpyEstimator:
    """The same function as a :class:`GeometryEstimator`, evaluated with numpy (no torch at
    inference): far fewer per-operation overheads on small batches. Built from a trained module."""

    def __init__(self, net: GeometryEstimator):
        f = net.features
        fk = f.fk
        self.parents = list(fk.parents)
        self.idx_q = list(fk.idx_q)
        self.joint_of = list(fk.joint_of)
        self.rot = fk.rot.numpy().astype(np.float32)
        self.trans = fk.trans.numpy().astype(np.float32)
        k = fk.axis_k.numpy().astype(np.float32)
        self.k = k
        self.k2 = np.einsum("jab,jbc->jac", k, k)
        self.local = fk.local.numpy().astype(np.float32)
        self.lower = f.lower.numpy()
        self.cell = f.cell.numpy()
        self.shape_max = f.shape_max.numpy()
        self.strides = f.strides.numpy()
        self.u = f.u.numpy()
        self.clip_m, self.near_m, self.pe_levels = f.clip_m, f.near_m, f.pe_levels
        self.n_interp, self.n_points = f.n_interp, f.n_points
        lin = [m for m in net.mlp if isinstance(m, nn.Linear)]
        self.w = [m.weight.detach().numpy().T.astype(np.float32).copy() for m in lin]
        self.b = [m.bias.detach().numpy().astype(np.float32).copy() for m in lin]
        self.feat_loc = net.feat_loc.numpy()
        self.feat_scale = net.feat_scale.numpy()
        self.loc, self.scale = float(net.loc), float(net.scale)
        self.sigma_min = net.sigma_min

    def fk(self, q: np.ndarray) -> np.ndarray:
        """Every product is a (3n, 3) @ (3, 3) matrix product with a constant: with
        R_q = I + sin(q) K + (1 - cos(q)) K^2 (Rodrigues), M R_q = M + sin(q) M K + (1 - cos(q)) M K^2
        (stacked 3x3 products are an order of magnitude slower in numpy)."""
        n = q.shape[0]
        rots = [np.broadcast_to(np.eye(3, dtype=np.float32), (n, 3, 3))]
        poss = [np.zeros((n, 3), np.float32)]
        for j, parent in enumerate(self.parents):
            qj = q[:, self.idx_q[j]]
            r_par, p_par = rots[parent], poss[parent]
            flat = np.ascontiguousarray(r_par).reshape(3 * n, 3)
            poss.append(p_par + (flat @ self.trans[j]).reshape(n, 3))
            m = flat @ self.rot[j]
            r = (m + np.repeat(np.sin(qj), 3)[:, None] * (m @ self.k[j])
                 + np.repeat(1 - np.cos(qj), 3)[:, None] * (m @ self.k2[j]))
            rots.append(r.reshape(n, 3, 3))
        return np.stack([poss[jid] + (rots[jid].reshape(3 * n, 3) @ self.local[p]).reshape(n, 3)
                         for p, jid in enumerate(self.joint_of)], axis=1)

    def features(self, field: np.ndarray, from_q: np.ndarray, to_q: np.ndarray) -> np.ndarray:
        b, k, p = from_q.shape[0], self.n_interp, self.n_points
        d = to_q - from_q
        qs = from_q[:, None, :] + self.u[None, :, None] * d[:, None, :]
        pts = self.fk(qs.reshape(b * k, NDOF)).reshape(b, k, p, 3)
        idx = np.minimum(np.maximum(np.floor((pts - self.lower) / self.cell).astype(np.int64), 0), self.shape_max)
        dist = np.minimum(field[(idx * self.strides).sum(-1)], self.clip_m)
        per_point = dist.min(axis=1)
        parts = [dist.reshape(b, k * p), per_point, per_point.min(axis=1, keepdims=True),
                 (dist < self.near_m).mean(axis=(1, 2))[:, None], dist.mean(axis=(1, 2))[:, None], d,
                 np.linalg.norm(d, axis=1, keepdims=True), positional_encoding(from_q, self.pe_levels),
                 positional_encoding(to_q, self.pe_levels)]
        return np.concatenate(parts, axis=1).astype(np.float32)

    def __call__(self, field: np.ndarray, from_q: np.ndarray, to_q: np.ndarray, mlp: nn.Module | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``mlp``: run the dense layers with this torch module (its intra-op threads; numpy's
        BLAS may use every core, which on a loaded machine costs tens of ms per call)."""
        h = (self.features(field, from_q, to_q) - self.feat_loc) / self.feat_scale
        if mlp is not None:
            with torch.inference_mode():
                h = mlp(torch.from_numpy(h)).numpy()
        else:
            for i, (w, bias) in enumerate(zip(self.w, self.b)):
                h = h @ w + bias
                if i < len(self.w) - 1:
                    h = h / (1.0 + np.exp(-h))  # SiLU
        sp = np.logaddexp(0.0, h[:, 1])
        return self.loc + self.scale * h[:, 0], self.sigma_min + self.scale * sp
