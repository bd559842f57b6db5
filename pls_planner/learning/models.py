"""The networks of Fig. 2 (paper III-B, III-C).

- :class:`EnvEncoder`: voxels (B, nx, ny, nz) -> environment embedding (B, E); three stride-2
  3D convolutions and a linear layer ("encoding blocks").
- :class:`CVAE`: encoder q(z | x, c) -> (mu, log var) of a ``latent_dim`` Gaussian; decoder
  f(z, c) -> x (B, 6) [rad]; condition c = [embedding, pe(start), pe(goal)].
- :class:`DistributionHead`: MLP on [embedding.detach(), pe(from), pe(to)] (optionally also
  to - from and its norm) -> (mu, sigma) of a
  normal (seconds / checks) or a log-normal (mu, sigma of the log) distribution.
- :class:`PLSNet`: all of the above plus the losses; the time and check estimators see the
  embedding detached, so their gradients never reach the encoding blocks (III-C).

CVAE loss (III-B): J = alpha ||g_FK(x) - g_FK(x_hat)||^2 + (1 - alpha) ||g_joint(x) - g_joint(x_hat)||^2
+ beta KL(q(z|x,c) || N(0, I)), i.e. ||g(x) - g(x_hat)||^2 for g = [sqrt(alpha) g_FK,
sqrt(1 - alpha) g_joint]: the paper's alpha-weighted sum of two vectors of different widths,
read as a weighted sum of their squared errors. g_FK: positions [m] of ``model.fk_points``;
g_joint: :func:`~.encoding.positional_encoding` at ``model.pe_levels``.
"""

from __future__ import annotations

from typing import Sequence

import torch
from torch import nn

from ..errors import ShapeError
from . import distributions as dist
from .config import LearningConfig
from .encoding import pe_dim, positional_encoding
from .fk_torch import TorchFK

NDOF = 6


def mlp(n_in: int, hidden: Sequence[int], n_out: int, dropout: float = 0.0) -> nn.Sequential:
    layers: list[nn.Module] = []
    for h in hidden:
        layers += [nn.Linear(n_in, h), nn.SiLU()] + ([nn.Dropout(dropout)] if dropout > 0 else [])
        n_in = h
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


def _conv_out(n: int) -> int:
    return (n - 1) // 2 + 1  # kernel 3, stride 2, padding 1


class EnvEncoder(nn.Module):
    """(B, nx, ny, nz) occupancy in {0, 1} -> (B, env_dim)."""

    def __init__(self, grid_shape: Sequence[int], channels: Sequence[int], env_dim: int):
        super().__init__()
        self.grid_shape = tuple(int(n) for n in grid_shape)
        layers: list[nn.Module] = []
        c_in = 1
        dims = list(self.grid_shape)
        for c in channels:
            layers += [nn.Conv3d(c_in, int(c), kernel_size=3, stride=2, padding=1), nn.SiLU()]
            c_in = int(c)
            dims = [_conv_out(d) for d in dims]
        self.conv = nn.Sequential(*layers)
        self.fc = nn.Linear(c_in * dims[0] * dims[1] * dims[2], env_dim)

    def forward(self, vox: torch.Tensor) -> torch.Tensor:
        if vox.dim() != 4 or tuple(vox.shape[1:]) != self.grid_shape:
            raise ShapeError(f"EnvEncoder: expected (B, {', '.join(map(str, self.grid_shape))}) voxels, "
                             f"got {tuple(vox.shape)}")
        h = self.conv(vox.unsqueeze(1))
        return self.fc(h.flatten(1))


class CVAE(nn.Module):
    """q(z | x, c) and f(z, c) of III-B. ``cond_dim`` = env_dim + 2 pe_dim(6)."""

    def __init__(self, cond_dim: int, latent_dim: int, hidden: Sequence[int], pe_levels: int, output: str = "absolute"):
        super().__init__()
        self.latent_dim = latent_dim
        self.pe_levels = pe_levels
        self.output = output
        self.encoder = mlp(pe_dim(NDOF, pe_levels) + cond_dim, hidden, 2 * latent_dim)
        self.decoder = mlp(latent_dim + cond_dim, hidden, NDOF + (output == "interp"))

    def encode(self, x: torch.Tensor, cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """-> (mu, log variance), each (B, latent_dim)."""
        h = self.encoder(torch.cat((positional_encoding(x, self.pe_levels), cond), dim=1))
        mu, logvar = h.chunk(2, dim=1)
        return mu, logvar.clamp(-12.0, 8.0)

    def decode(self, z: torch.Tensor, cond: torch.Tensor, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """f(z, c) -> (B, 6) joint positions [rad] (unclipped), per ``model.decoder_output``."""
        o = self.decoder(torch.cat((z, cond), dim=1))
        if self.output == "interp":
            return start + torch.sigmoid(o[:, :1]) * (goal - start) + o[:, 1:]
        if self.output == "midpoint":
            return 0.5 * (start + goal) + o
        return o


class DistributionHead(nn.Module):
    """MLP -> (mu, sigma) of one family. The raw outputs are scaled by the buffers ``loc`` and
    ``scale`` (set from the training labels, :meth:`set_normalization`) so the net works on
    O(1) numbers: mu = loc + scale * o0, sigma = sigma_min + scale * softplus(o1)."""

    def __init__(self, n_in: int, hidden: Sequence[int], family: str, sigma_min: float, dropout: float = 0.0):
        super().__init__()
        self.family = dist.check_family(family)
        self.net = mlp(n_in, hidden, 2, dropout)
        self.register_buffer("loc", torch.zeros(()))
        self.register_buffer("scale", torch.ones(()))
        self.register_buffer("sigma_min", torch.tensor(float(sigma_min)))

    def set_normalization(self, loc: float, scale: float) -> None:
        self.loc.fill_(float(loc))
        self.scale.fill_(max(float(scale), 1e-6))

    def forward(self, feat: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        o = self.net(feat)
        mu = self.loc + self.scale * o[:, 0]
        sigma = self.sigma_min + self.scale * nn.functional.softplus(o[:, 1])
        return mu, sigma


class PLSNet(nn.Module):
    """Everything of Fig. 2 that has weights. ``robot``: the planned arm (for g_FK)."""

    def __init__(self, cfg: LearningConfig, robot):
        super().__init__()
        m, lc = cfg.model, cfg.loss
        self.pe_levels = m.pe_levels
        self.alpha = lc.alpha
        self.beta = lc.beta
        self.param_weight = lc.param_weight
        self.free_bits = lc.free_bits_nats
        self.kl_scale = 1.0  # set by training (KL warm-up); 1 at inference and evaluation
        self.env = EnvEncoder(cfg.grid.shape, m.env_channels, m.env_dim)
        q_dim = pe_dim(NDOF, m.pe_levels)
        cond_dim = m.env_dim + 2 * q_dim
        self.cvae = CVAE(cond_dim, m.latent_dim, m.cvae_hidden, m.pe_levels, m.decoder_output)
        self.head_pe_levels = m.head_pe_levels
        self.head_delta = m.head_delta_features
        feat_dim = m.env_dim + 2 * pe_dim(NDOF, m.head_pe_levels) + (NDOF + 1) * self.head_delta
        floors = {("time", "normal"): lc.sigma_min_time_s, ("time", "lognormal"): lc.sigma_min_log_time,
                  ("checks", "normal"): lc.sigma_min_checks, ("checks", "lognormal"): lc.sigma_min_log_checks}
        self.heads = nn.ModuleDict({f"{q}_{f}": DistributionHead(feat_dim, m.head_hidden, f, floors[(q, f)], m.head_dropout)
                                    for q in dist.QUANTITIES for f in dist.FAMILIES})
        self.fk = TorchFK(robot, m.fk_points)

    # -- building blocks -------------------------------------------------------------------
    def pe(self, q: torch.Tensor) -> torch.Tensor:
        return positional_encoding(q, self.pe_levels)

    def condition(self, emb: torch.Tensor, start: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """c = [embedding, pe(start), pe(goal)]: (B, cond_dim)."""
        return torch.cat((emb, self.pe(start), self.pe(goal)), dim=1)

    def head_features(self, emb: torch.Tensor, from_q: torch.Tensor, to_q: torch.Tensor) -> torch.Tensor:
        """[embedding.detach(), pe(from), pe(to) (, to - from, |to - from|)]: the estimators never
        train the encoder (III-C, Fig. 2)."""
        parts = [emb.detach(), positional_encoding(from_q, self.head_pe_levels),
                 positional_encoding(to_q, self.head_pe_levels)]
        if self.head_delta:
            d = to_q - from_q
            parts += [d, d.norm(dim=1, keepdim=True)]
        return torch.cat(parts, dim=1)

    def head(self, quantity: str, family: str) -> DistributionHead:
        return self.heads[f"{quantity}_{dist.check_family(family)}"]

    def g_fk(self, q: torch.Tensor) -> torch.Tensor:
        return self.fk(q).flatten(1)

    # -- losses -------------------------------------------------------------------------------
    def recon_error(self, x: torch.Tensor, x_hat: torch.Tensor) -> dict[str, torch.Tensor]:
        """Per sample (B,): ``fk`` [m^2], ``joint`` (pe units), ``recon`` (their alpha mix)."""
        e_fk = ((self.g_fk(x) - self.g_fk(x_hat)) ** 2).sum(dim=1)
        e_joint = ((self.pe(x) - self.pe(x_hat)) ** 2).sum(dim=1)
        return {"fk": e_fk, "joint": e_joint, "recon": self.alpha * e_fk + (1 - self.alpha) * e_joint}

    def cvae_loss(self, emb: torch.Tensor, start: torch.Tensor, goal: torch.Tensor, x: torch.Tensor,
                  sample: bool = True) -> dict[str, torch.Tensor]:
        """J of III-B, batch means. ``sample`` False: z = posterior mean (deterministic eval)."""
        cond = self.condition(emb, start, goal)
        mu, logvar = self.cvae.encode(x, cond)
        z = mu + torch.randn_like(mu) * torch.exp(0.5 * logvar) if sample else mu
        x_hat = self.cvae.decode(z, cond, start, goal)
        err = self.recon_error(x, x_hat)
        kl_dim = -0.5 * (1 + logvar - mu * mu - logvar.exp())  # (B, latent)
        kl = kl_dim.sum(dim=1)
        recon = err["recon"].mean()
        # free bits: each dimension's batch-mean KL is penalized only above free_bits nats
        kl_pen = torch.clamp(kl_dim.mean(dim=0), min=self.free_bits).sum() if self.free_bits > 0 else kl.mean()
        return {"loss": recon + self.kl_scale * self.beta * kl_pen, "recon": recon, "kl": kl.mean(),
                "fk": err["fk"].mean(), "joint": err["joint"].mean(), "x_hat": x_hat}

    def head_losses(self, emb: torch.Tensor, from_q: torch.Tensor, to_q: torch.Tensor,
                    targets: dict[str, dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
        """J_i of III-C for the four heads, batch means. ``targets[quantity]``: ``values``,
        ``censored``, ``mask`` (B, N) and ``theta_<family>`` (B, 2)."""
        feat = self.head_features(emb, from_q, to_q)
        out: dict[str, torch.Tensor] = {}
        total = 0.0
        for name, head in self.heads.items():
            quantity, family = name.split("_")
            t = targets[quantity]
            mu, sigma = head(feat)
            loss, mean_nll = dist.instance_loss(t["values"], t["censored"], t["mask"], mu, sigma,
                                                t[f"theta_{family}"], head.scale, family, self.param_weight)
            out[f"{name}_loss"] = loss.mean()
            out[f"{name}_nll"] = mean_nll.mean()
            total = total + loss.mean()
        out["loss"] = total
        return out

    # -- inference ----------------------------------------------------------------------------
    def sample(self, emb: torch.Tensor, start: torch.Tensor, goal: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """f(z, c) for n latent draws ``z`` (n, latent) of one problem: emb (1, E) or (n, E),
        start/goal (1, 6) or (n, 6) -> (n, 6)."""
        n = z.shape[0]
        start, goal = start.expand(n, -1), goal.expand(n, -1)
        return self.cvae.decode(z, self.condition(emb.expand(n, -1), start, goal), start, goal)

    def distribution(self, emb: torch.Tensor, from_q: torch.Tensor, to_q: torch.Tensor, quantity: str,
                     family: str) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu, sigma) (B,) for B pairs; ``emb`` (1, E) or (B, E)."""
        b = from_q.shape[0]
        return self.head(quantity, family)(self.head_features(emb.expand(b, -1), from_q, to_q))
