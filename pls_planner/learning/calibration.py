"""Coverage of t95 and its split-conformal correction (paper III-C/III-D; the correction is ours).

Coverage of a q-quantile estimate is P(t <= t_q) over held-out runs: every recorded run of every
held-out pair counts once; a failed (censored) run took longer than the label time limit and
counts as *not* covered (conservative).

Split-conformal correction, fitted on the validation split: the nonconformity score of a run is
its standardized residual s = (v - mu) / sigma (v = t for the normal, v = log t for the log-normal;
censored runs: s = +inf). For a level q the corrected standard quantile is
z'_q = the ceil((n + 1) q)-th smallest of the n validation scores (+inf when that exceeds n), and
the corrected quantile is t'_q = max(0, mu + z'_q sigma) (normal) or exp(mu + z'_q sigma)
(log-normal): a per-instance additive shift in log space, (z'_q - z_q) sigma, for the log-normal.
z'_q is stored for a grid of levels; other levels interpolate linearly between grid points.
Under exchangeability of validation and test requests, coverage on test is >= q (and close to it
for many validation runs); runs of one pair are not independent, so the finite-sample guarantee
holds only approximately here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from ..errors import ConfigError, ModelFileError
from .distributions import FAMILIES, QUANTITIES, z_of


def conformal_quantile(scores: np.ndarray, level: float) -> float:
    """The ceil((n + 1) level)-th smallest finite-or-inf score of the non-NaN ``scores``."""
    s = np.sort(np.asarray(scores, dtype=float)[~np.isnan(scores)].ravel())
    n = s.size
    if n == 0:
        return math.inf
    k = math.ceil((n + 1) * level)
    return float(s[k - 1]) if k <= n else math.inf


def coverage(values: np.ndarray, censored: np.ndarray, mask: np.ndarray, t_hat: np.ndarray) -> float:
    """P(v <= t_hat) over the recorded runs (``mask``) of B pairs; censored runs are misses.
    ``values``, ``censored``, ``mask``: (B, N); ``t_hat``: (B,)."""
    m = np.asarray(mask, dtype=bool)
    if not m.any():
        return math.nan
    hit = (np.asarray(values) <= np.asarray(t_hat).reshape(-1, 1)) & ~np.asarray(censored, dtype=bool)
    return float(hit[m].mean())


def _key(quantity: str, family: str) -> str:
    if quantity not in QUANTITIES or family not in FAMILIES:
        raise ConfigError(f"unknown estimate {quantity!r}/{family!r}; known: {list(QUANTITIES)} x {list(FAMILIES)}")
    return f"{quantity}_{family}"


@dataclass(frozen=True)
class ConformalCorrection:
    """Corrected standard quantiles z'_q per estimate ``"<quantity>_<family>"`` at ``levels``."""

    levels: tuple[float, ...]
    z: Mapping[str, tuple[float, ...]] = field(default_factory=dict)
    n_scores: Mapping[str, int] = field(default_factory=dict)

    @classmethod
    def fit(cls, scores: Mapping[str, np.ndarray], levels: tuple[float, ...]) -> "ConformalCorrection":
        """``scores[key]``: standardized residuals of the validation runs (NaN = no run)."""
        z = {k: tuple(conformal_quantile(s, a) for a in levels) for k, s in scores.items()}
        n = {k: int(np.count_nonzero(~np.isnan(s))) for k, s in scores.items()}
        return cls(tuple(float(a) for a in levels), z, n)

    def z_for(self, quantity: str, family: str, confidence: float) -> float:
        """z'_q at ``confidence`` (linear between stored levels)."""
        key = _key(quantity, family)
        if key not in self.z:
            raise ModelFileError(f"no conformal correction stored for {key}")
        if not self.levels[0] - 1e-12 <= confidence <= self.levels[-1] + 1e-12:
            raise ConfigError(f"conformal correction is stored for confidence {self.levels[0]}..{self.levels[-1]}, "
                              f"got {confidence}; pass conformal=False for the uncorrected quantile")
        zs = np.asarray(self.z[key], dtype=float)
        levels = np.asarray(self.levels)
        i = int(np.searchsorted(levels, confidence))
        if i < len(levels) and abs(levels[i] - confidence) < 1e-12:
            return float(zs[i])
        i = min(max(i, 1), len(levels) - 1)
        a0, a1, z0, z1 = levels[i - 1], levels[i], zs[i - 1], zs[i]
        if not (math.isfinite(z0) and math.isfinite(z1)):
            return math.inf
        return float(z0 + (z1 - z0) * (confidence - a0) / (a1 - a0))

    def z_shift(self, quantity: str, family: str, confidence: float) -> float:
        """z'_q - z_q: the shift of the standardized quantile the correction applies."""
        return self.z_for(quantity, family, confidence) - z_of(confidence)

    def to_json(self) -> dict[str, Any]:
        enc = lambda v: None if not math.isfinite(v) else round(float(v), 6)  # noqa: E731 - JSON has no inf
        return {"method": "split-conformal on standardized residuals (validation split)",
                "levels": list(self.levels), "z": {k: [enc(v) for v in zs] for k, zs in self.z.items()},
                "n_scores": dict(self.n_scores)}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> "ConformalCorrection":
        try:
            levels = tuple(float(a) for a in d["levels"])
            z = {k: tuple(math.inf if v is None else float(v) for v in zs) for k, zs in d["z"].items()}
            for k, zs in z.items():
                if len(zs) != len(levels):
                    raise ValueError(f"{k}: {len(zs)} values for {len(levels)} levels")
            return cls(levels, z, {k: int(v) for k, v in d.get("n_scores", {}).items()})
        except (KeyError, TypeError, ValueError) as exc:
            raise ModelFileError(f"model.json: malformed conformal correction: {exc}") from exc
