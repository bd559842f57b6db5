"""The geometry estimator's torch modules: what it is trained (:mod:`.train_geometry`) and
exported as. At run time :mod:`.geometry_runtime` computes the same function with numpy alone.

- :class:`SegmentFeatures`: for B pairs (from, to): the configurations at ``n_interp`` evenly
  spaced points of the joint-space segment, the base-frame positions of ``LINK_POINTS`` on the
  arm at each (differentiable FK, :class:`~.fk_torch.TorchFK`), the distance-field value at each
  (nearest cell, :class:`~.geometry_runtime.DistanceGrid`), clipped to ``clip_m``; plus their
  minimum per link point and over the whole segment, the fraction of points closer than
  ``near_m``, their mean, the joint-space difference and its norm, and a positional encoding of
  both ends. Plain tensor ops (gather on computed indices), so the module traces and exports to
  ONNX.
- :class:`GeometryEstimator`: those features -> an MLP -> (mu, sigma) of log planning time (a
  log-normal), trained with a right-censored likelihood.
- :func:`numpy_arrays`: the trained numbers for the runtime (``weights.npz``).
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch
from torch import nn

from .config import GridConfig
from .encoding import pe_dim, positional_encoding
from .fk_torch import TorchFK
from .geometry_runtime import (FINE_GRID, FORMAT, FORMAT_VERSION, LINK_POINTS, NDOF, WEIGHTS_NPZ,  # noqa: F401
                               DistanceGrid, GeometryModel, load_any)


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


def numpy_arrays(net: GeometryEstimator) -> dict[str, np.ndarray]:
    """The trained module's numbers for the torch-free runtime (``weights.npz``)."""
    lin = [m for m in net.mlp if isinstance(m, nn.Linear)]
    out = {f"w{i}": m.weight.detach().numpy().T.astype(np.float32) for i, m in enumerate(lin)}
    out.update({f"b{i}": m.bias.detach().numpy().astype(np.float32) for i, m in enumerate(lin)})
    out.update(feat_loc=net.feat_loc.numpy().astype(np.float32), feat_scale=net.feat_scale.numpy().astype(np.float32),
               loc=np.float32(net.loc), scale=np.float32(net.scale), sigma_min=np.float32(net.sigma_min),
               n_interp=np.int64(net.features.n_interp), clip_m=np.float32(net.features.clip_m),
               near_m=np.float32(net.features.near_m), pe_levels=np.int64(net.features.pe_levels))
    return out
