"""Configuration of the learned components: frozen dataclasses read from ``config/learning.yaml``.

Sections (all optional in the file; missing keys take the defaults below):

- ``grid``: the workspace occupancy grid (:mod:`.encoding`);
- ``model``: network sizes, latent dimension, positional-encoding levels, FK points;
- ``loss``: alpha, beta (paper III-B), the parameter-MSE weight w (III-C), sigma floors;
- ``train``: seed, epochs, batch size, learning rate, early stopping, the 0.05 s subgoal filter;
- ``calibration``: the confidence levels the conformal correction is stored for.

Units are in the names (``_s`` seconds, ``_m`` metres, ``_rad`` radians).
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Mapping


from ..config import read_yaml_mapping, share_dir
from ..errors import ConfigError

DECODER_OUTPUTS = ("absolute", "midpoint", "interp")
FK_POINTS_DEFAULT: tuple[tuple[str, float, float, float], ...] = (
    ("forearm_link", 0.0, 0.0, 0.0),  # elbow
    ("wrist_1_link", 0.0, 0.0, 0.0),
    ("wrist_3_link", 0.0, 0.0, 0.0),
    ("tool0", 0.0, 0.0, 0.0),
    ("tool0", 0.1, 0.0, 0.0),  # a point off the flange axis: makes g_FK see wrist_3
)


@dataclass(frozen=True)
class GridConfig:
    """Axis-aligned occupancy grid in the robot base frame. ``lower_m``/``upper_m``: (3,) box
    corners [m]; ``shape``: (nx, ny, nz) cells. A cell is occupied when a primitive comes within
    half a cell diagonal of its centre (``inflate_cells`` x the half diagonal)."""

    lower_m: tuple[float, ...] = (-1.5, -1.5, -0.1)
    upper_m: tuple[float, ...] = (1.5, 1.5, 1.5)
    shape: tuple[int, ...] = (24, 24, 16)
    inflate_cells: float = 1.0

    def __post_init__(self) -> None:
        if len(self.lower_m) != 3 or len(self.upper_m) != 3 or len(self.shape) != 3:
            raise ConfigError("grid.lower_m, grid.upper_m and grid.shape need 3 values each")
        if any(not (u > lo) for lo, u in zip(self.lower_m, self.upper_m)):
            raise ConfigError(f"grid.upper_m must exceed grid.lower_m, got {self.lower_m} .. {self.upper_m}")
        if any(n < 4 for n in self.shape):
            raise ConfigError(f"grid.shape needs >= 4 cells per axis (three stride-2 convolutions), got {self.shape}")
        if not self.inflate_cells >= 0:
            raise ConfigError(f"grid.inflate_cells must be >= 0, got {self.inflate_cells}")


@dataclass(frozen=True)
class ModelConfig:
    """Network sizes. ``pe_levels``: l of g_joint (III-B), frequencies 2^0..2^l.
    ``fk_points``: (frame, x, y, z) points whose base-frame positions form g_FK (offsets [m] in
    the frame). ``env_channels``: channels of the three stride-2 3D convolutions.
    ``decoder_output`` (an inductive bias of ours; the paper's decoder outputs x directly):
    ``absolute`` x = o (6 outputs); ``midpoint`` x = (start + goal) / 2 + o; ``interp``
    x = start + sigmoid(o_0) (goal - start) + o_1..6 (7 outputs): a point along the straight
    segment plus a deviation, so that the latent code can carry the progress along the path.
    ``head_dropout``: dropout after each hidden layer of the estimator heads;
    ``head_pe_levels``: l of the estimators' positional encoding of from/to;
    ``head_delta_features``: also feed them (to - from) and its norm [rad]."""

    latent_dim: int = 8
    pe_levels: int = 4
    env_channels: tuple[int, ...] = (8, 16, 32)
    env_dim: int = 64
    cvae_hidden: tuple[int, ...] = (256, 256)
    head_hidden: tuple[int, ...] = (128, 128)
    fk_points: tuple[tuple[str, float, float, float], ...] = FK_POINTS_DEFAULT
    decoder_output: str = "interp"
    head_dropout: float = 0.1
    head_pe_levels: int = 1
    head_delta_features: bool = True

    def __post_init__(self) -> None:
        for name in ("latent_dim", "env_dim"):
            if getattr(self, name) < 1:
                raise ConfigError(f"model.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("pe_levels", "head_pe_levels"):
            if not 0 <= getattr(self, name) <= 12:
                raise ConfigError(f"model.{name} must be in [0, 12], got {getattr(self, name)}")
        if len(self.env_channels) != 3 or min(self.env_channels) < 1:
            raise ConfigError(f"model.env_channels needs 3 positive values, got {self.env_channels}")
        for name in ("cvae_hidden", "head_hidden"):
            v = getattr(self, name)
            if not v or min(v) < 1:
                raise ConfigError(f"model.{name} needs >= 1 positive layer width, got {v}")
        if self.decoder_output not in DECODER_OUTPUTS:
            raise ConfigError(f"model.decoder_output must be one of {list(DECODER_OUTPUTS)}, got {self.decoder_output!r}")
        if not 0.0 <= self.head_dropout < 1.0:
            raise ConfigError(f"model.head_dropout must be in [0, 1), got {self.head_dropout}")
        if not self.fk_points:
            raise ConfigError("model.fk_points needs at least one point")
        for p in self.fk_points:
            if len(p) != 4 or not isinstance(p[0], str):
                raise ConfigError(f"model.fk_points: each point is [frame, x, y, z], got {p!r}")


@dataclass(frozen=True)
class LossConfig:
    """``alpha``: weight of g_FK vs g_joint; ``beta``: KL weight (III-B). ``param_weight``: w of
    the parameter MSE in the time-estimator loss (III-C), on the head's normalized scale.
    ``sigma_min_*``: floors of the predicted standard deviations (seconds, log-seconds, checks,
    log-checks): the runs of an easy pair are near identical and an unfloored NLL diverges."""

    alpha: float = 0.5
    beta: float = 0.5
    param_weight: float = 0.1
    sigma_min_time_s: float = 2e-5
    sigma_min_log_time: float = 0.02
    sigma_min_checks: float = 0.5
    sigma_min_log_checks: float = 0.02
    free_bits_nats: float = 0.0  # per latent dimension: KL below this is not penalized (against posterior collapse; 0: off)
    kl_warmup_epochs: int = 0  # the KL weight rises linearly from 0 to beta over this many CVAE epochs (0: off)

    def __post_init__(self) -> None:
        if not (self.free_bits_nats >= 0 and self.kl_warmup_epochs >= 0):
            raise ConfigError("loss.free_bits_nats and loss.kl_warmup_epochs must be >= 0")
        if not 0.0 <= self.alpha <= 1.0:
            raise ConfigError(f"loss.alpha must be in [0, 1], got {self.alpha}")
        for name in ("beta", "param_weight"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise ConfigError(f"loss.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("sigma_min_time_s", "sigma_min_log_time", "sigma_min_checks", "sigma_min_log_checks"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"loss.{name} must be > 0, got {getattr(self, name)}")


@dataclass(frozen=True)
class TrainConfig:
    """Training in two stages (:mod:`.train`). Stage 1, CVAE + environment encoder: at most
    ``epochs`` passes over the CVAE targets, early stopping after ``patience`` epochs without a
    better validation CVAE loss. Stage 2, the four estimator heads on the frozen (detached)
    embedding: ``head_epochs``, ``head_patience``, ``head_lr``, ``head_weight_decay``
    (changing only these or other estimator settings and rerunning on the same out_dir redoes
    stage 2 alone); ``swap_augment`` swaps from/to of
    half the pairs of each batch (RRTConnect plans from both ends). ``reverse_augment`` adds each
    request reversed (goal -> start, same waypoints, filtered by their goal -> waypoint labels)
    to the CVAE targets.
    ``subgoal_max_time_s`` / ``subgoal_time_quantile``: a waypoint is a CVAE training target
    when the ``quantile`` of its start -> waypoint runs (failed runs count as +inf) is at most
    ``max_time_s`` (paper III-B: 0.05 s; quantile 1.0 = every run). ``max_requests``: use at
    most this many requests of each split (0: all). ``time_budget_s``: stop after this wall
    time (0: none). ``threads``: torch intra-op threads."""

    seed: int = 1
    epochs: int = 60
    patience: int = 8
    batch_size: int = 256
    lr: float = 1e-3
    head_epochs: int = 200
    head_patience: int = 15
    head_lr: float = 3e-4
    head_weight_decay: float = 1e-4
    swap_augment: bool = True
    reverse_augment: bool = True
    weight_decay: float = 1e-5
    grad_clip: float = 10.0
    subgoal_max_time_s: float = 0.05
    subgoal_time_quantile: float = 0.95
    max_requests: int = 0
    time_budget_s: float = 0.0
    threads: int = 1
    progress: bool = True

    def __post_init__(self) -> None:
        for name in ("epochs", "batch_size", "threads", "head_epochs"):
            if getattr(self, name) < 1:
                raise ConfigError(f"train.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("patience", "max_requests", "head_patience"):
            if getattr(self, name) < 0:
                raise ConfigError(f"train.{name} must be >= 0, got {getattr(self, name)}")
        if not (self.lr > 0 and self.head_lr > 0):
            raise ConfigError(f"train.lr and train.head_lr must be > 0, got {self.lr}, {self.head_lr}")
        if not (self.weight_decay >= 0 and self.head_weight_decay >= 0 and self.grad_clip >= 0 and self.time_budget_s >= 0):
            raise ConfigError("train.weight_decay, train.head_weight_decay, train.grad_clip and train.time_budget_s "
                              "must be >= 0")
        if not self.subgoal_max_time_s > 0:
            raise ConfigError(f"train.subgoal_max_time_s must be > 0, got {self.subgoal_max_time_s}")
        if not 0.0 < self.subgoal_time_quantile <= 1.0:
            raise ConfigError(f"train.subgoal_time_quantile must be in (0, 1], got {self.subgoal_time_quantile}")


@dataclass(frozen=True)
class CalibrationConfig:
    """Split-conformal correction (fitted on the validation split). ``levels``: the confidence
    levels its score quantiles are stored for; t95 at other levels interpolates between them.
    ``target``: the level whose before/after coverage is reported."""

    levels: tuple[float, ...] = (0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.91, 0.92, 0.93, 0.94, 0.95, 0.96,
                                 0.97, 0.98, 0.99, 0.995)
    target: float = 0.95

    def __post_init__(self) -> None:
        if len(self.levels) < 2 or any(not 0 < a < 1 for a in self.levels):
            raise ConfigError(f"calibration.levels: need >= 2 levels in (0, 1), got {self.levels}")
        if list(self.levels) != sorted(set(self.levels)):
            raise ConfigError("calibration.levels must be strictly increasing")
        if not self.levels[0] <= self.target <= self.levels[-1]:
            raise ConfigError(f"calibration.target {self.target} is outside the levels {self.levels[0]}..{self.levels[-1]}")


@dataclass(frozen=True)
class LearningConfig:
    grid: GridConfig = field(default_factory=GridConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)

    def to_dict(self) -> dict[str, Any]:
        return json.loads(json.dumps(dataclasses.asdict(self)))


def default_learning_config_path() -> Path:
    return share_dir() / "config" / "learning.yaml"


def _convert(value: Any, default: Any, where: str) -> Any:
    if dataclasses.is_dataclass(default):
        return _build(type(default), value, where)
    if isinstance(default, tuple):
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{where}: expected a list, got {value!r}")
        if default and isinstance(default[0], tuple):  # list of [frame, x, y, z]
            out = []
            for i, v in enumerate(value):
                if not isinstance(v, (list, tuple)) or len(v) != 4:
                    raise ConfigError(f"{where}[{i}]: expected [frame, x, y, z], got {v!r}")
                out.append((str(v[0]), *(_convert(x, 0.0, f"{where}[{i}]") for x in v[1:])))
            return tuple(out)
        elem = default[0] if default else 0.0
        return tuple(_convert(v, elem, f"{where}[{i}]") for i, v in enumerate(value))
    if isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"{where}: expected true/false, got {value!r}")
        return value
    if isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{where}: expected an integer, got {value!r}")
        return value
    if isinstance(default, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{where}: expected a number, got {value!r}")
        return float(value)
    return str(value)


def _build(cls, data: Any, where: str):
    if data is None:
        data = {}
    if not isinstance(data, Mapping):
        raise ConfigError(f"{where}: expected a mapping, got {type(data).__name__}")
    known = {f.name: f for f in fields(cls)}
    unknown = sorted(set(data) - set(known))
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {unknown}; known: {sorted(known)}")
    kwargs = {}
    for name, value in data.items():
        f = known[name]
        default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
        kwargs[name] = _convert(value, default, f"{where}.{name}")
    try:
        return cls(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"{where}: {exc}") from exc


def learning_config_from_mapping(data: Mapping[str, Any] | None, where: str = "learning") -> LearningConfig:
    """Build a :class:`LearningConfig` from a (possibly partial) nested mapping."""
    return _build(LearningConfig, data or {}, where)


def load_learning_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> LearningConfig:
    """Read ``config/learning.yaml`` (or ``path``; a top-level ``learning:`` key is optional) and
    apply ``overrides`` (nested mapping, same keys) on top."""
    p = Path(path) if path else default_learning_config_path()
    data = read_yaml_mapping(p, "learning config")
    data = data.get("learning", data)
    if overrides:
        data = merge(data, overrides)
    return learning_config_from_mapping(data, where=str(p))


def merge(base: Mapping[str, Any], over: Mapping[str, Any]) -> dict[str, Any]:
    """Nested dict merge: values of ``over`` win; mappings merge key by key."""
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, Mapping) and isinstance(out.get(k), Mapping):
            out[k] = merge(out[k], v)
        else:
            out[k] = v
    return out
