"""1-D planning-time (or collision-check) distributions of paper III-C: normal and log-normal.

Per planning instance i the loss is J_i = mean_j NLL(t_ij | theta_hat_i) + w ||theta_i - theta_hat_i||^2
(paper III-C, the formula under Fig. 2). Runs that failed hit the label time limit L: they are
right-censored and contribute -log S(L) (the log survival function) instead of -log f(t).
NLLs are in the quantity's natural unit (seconds or checks), so normal and log-normal NLLs are
comparable (the log-normal density includes its 1/t Jacobian).

t_q, the q-quantile (paper III-D: t95 with c(t95) = 0.95), from the analytic inverse CDF:
normal ``max(0, mu + z_q sigma)``, log-normal ``exp(mu + z_q sigma)``, z_q = Phi^-1(q).

The losses need torch (imported when called); the quantiles work on numpy arrays without it.
"""

from __future__ import annotations

import math
from statistics import NormalDist

import numpy as np

from ..errors import ConfigError

FAMILIES = ("normal", "lognormal")
QUANTITIES = ("time", "checks")
_HALF_LOG_2PI = 0.5 * math.log(2 * math.pi)
LOG_FLOOR = 1e-9  # values are clamped to this before a log (times [s] are > 6e-5 in practice)


def check_family(family: str) -> str:
    if family not in FAMILIES:
        raise ConfigError(f"unknown distribution {family!r}; known: {list(FAMILIES)}")
    return family


def z_of(confidence: float) -> float:
    """Phi^-1(confidence) for a confidence in (0, 1)."""
    if not 0.0 < float(confidence) < 1.0:
        raise ConfigError(f"confidence must be in (0, 1), got {confidence!r}")
    return NormalDist().inv_cdf(float(confidence))


def _log_sf_std(z: torch.Tensor) -> torch.Tensor:
    import torch

    return torch.special.log_ndtr(-z)


def nll(values: torch.Tensor, censored: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor,
        family: str) -> torch.Tensor:
    """Per-run negative log-likelihood. ``values``, ``censored``: (B, N); ``mu``, ``sigma``: (B,)
    or (B, 1) in the family's parameter space (log-space for log-normal). Censored runs: the
    value is the censoring point and -log S(value) is returned. -> (B, N)."""
    import torch

    mu = mu.reshape(-1, 1)
    sigma = sigma.reshape(-1, 1)
    if family == "lognormal":
        y = torch.log(values.clamp_min(LOG_FLOOR))
        z = (y - mu) / sigma
        dens = 0.5 * z * z + torch.log(sigma) + _HALF_LOG_2PI + y
    elif family == "normal":
        z = (values - mu) / sigma
        dens = 0.5 * z * z + torch.log(sigma) + _HALF_LOG_2PI
    else:
        raise ConfigError(f"unknown distribution {family!r}; known: {list(FAMILIES)}")
    return torch.where(censored, -_log_sf_std(z), dens)


def empirical_params(values: np.ndarray, mask: np.ndarray, family: str) -> np.ndarray:
    """theta_i of III-C: (mean, std) of the valid runs (normal) or of their logs (log-normal).
    Censored runs enter at their censoring point. ``values``, ``mask``: (B, N) -> (B, 2)."""
    v = np.log(np.clip(values, LOG_FLOOR, None)) if family == "lognormal" else np.asarray(values, dtype=float)
    m = np.asarray(mask, dtype=bool)
    n = np.maximum(m.sum(axis=1), 1)
    mean = np.where(m, v, 0.0).sum(axis=1) / n
    var = np.where(m, (v - mean[:, None]) ** 2, 0.0).sum(axis=1) / n
    return np.stack([mean, np.sqrt(var)], axis=1)


def instance_loss(values: torch.Tensor, censored: torch.Tensor, mask: torch.Tensor, mu: torch.Tensor,
                  sigma: torch.Tensor, theta: torch.Tensor, scale: torch.Tensor | float, family: str,
                  param_weight: float) -> tuple[torch.Tensor, torch.Tensor]:
    """J_i of III-C for a batch: (loss (B,), mean NLL (B,)). ``mask`` (B, N) marks recorded runs;
    ``theta`` (B, 2) the empirical parameters; ``scale`` divides the parameter error so that
    ``param_weight`` is unitless."""
    per_run = nll(values, censored, mu, sigma, family)
    maskf = mask.to(per_run.dtype)
    mean_nll = (per_run * maskf).sum(dim=1) / maskf.sum(dim=1).clamp_min(1.0)
    err = ((mu.reshape(-1) - theta[:, 0]) / scale) ** 2 + ((sigma.reshape(-1) - theta[:, 1]) / scale) ** 2
    return mean_nll + param_weight * err, mean_nll


def quantile_from_z(mu, sigma, z, family: str):
    """Inverse CDF at standard-normal quantile ``z`` (a float or broadcastable array), numpy or
    torch: normal ``max(0, mu + z sigma)``; log-normal ``exp(mu + z sigma)``."""
    x = mu + z * sigma
    if family == "lognormal":
        return np.exp(x) if isinstance(x, (np.ndarray, float)) else x.exp()
    if family == "normal":
        return np.maximum(x, 0.0) if isinstance(x, (np.ndarray, float)) else x.clamp_min(0.0)
    raise ConfigError(f"unknown distribution {family!r}; known: {list(FAMILIES)}")


def quantile(mu, sigma, confidence: float, family: str):
    """t_q at ``confidence`` (0.95 gives t95 of paper III-D)."""
    return quantile_from_z(mu, sigma, z_of(confidence), family)


def standardized_scores(values: np.ndarray, censored: np.ndarray, mask: np.ndarray, mu: np.ndarray,
                        sigma: np.ndarray, family: str) -> np.ndarray:
    """Nonconformity score of every recorded run: (v - mu) / sigma, with v = log(value) for the
    log-normal. A censored run's true value exceeds its censoring point: +inf (never covered).
    Unrecorded runs (``mask`` False): NaN. (B, N) in, (B, N) out."""
    v = np.log(np.clip(values, LOG_FLOOR, None)) if family == "lognormal" else np.asarray(values, dtype=float)
    s = (v - np.asarray(mu).reshape(-1, 1)) / np.asarray(sigma).reshape(-1, 1)
    s = np.where(censored, np.inf, s)
    return np.where(mask, s, np.nan)
