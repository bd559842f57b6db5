"""Configuration of the learned components: frozen dataclasses read from ``config/learning.yaml``.

Every field is a :func:`~pls_planner.params.param` (its default, a sentence, its unit and range),
built by :func:`~pls_planner.params.build`; ``docs/parameters.md`` and ``config/learning.yaml``
are generated from them (``pls params markdown``, ``pls params yaml --file learning``).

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
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping


from ..config import read_yaml_mapping, share_dir
from ..errors import ConfigError
from ..params import build, merge, param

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

    lower_m: tuple[float, ...] = param((-1.5, -1.5, -0.1), "Lower corner of the grid (x, y, z), robot base frame.",
                                       unit="m")
    upper_m: tuple[float, ...] = param((1.5, 1.5, 1.5), "Upper corner of the grid (x, y, z).", unit="m")
    shape: tuple[int, ...] = param((24, 24, 16), "Cells along x, y, z (at least 4 each: three stride-2 "
                                                 "convolutions).", low=4)
    inflate_cells: float = param(1.0, "A cell is occupied when a primitive comes within this many half cell "
                                      "diagonals of its centre.", low=0.0)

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

    latent_dim: int = param(8, "Dimension m of the CVAE's latent code (paper III-B).", low=1)
    pe_levels: int = param(4, "Levels l of g_joint's positional encoding: frequencies 2^0..2^l (paper III-B).", low=0,
                           high=12)
    env_channels: tuple[int, ...] = param((8, 16, 32), "Channels of the three stride-2 3D convolutions of the "
                                                       "environment encoder.", low=1)
    env_dim: int = param(64, "Size of the environment embedding.", low=1)
    cvae_hidden: tuple[int, ...] = param((256, 256), "Hidden layer widths of the CVAE's encoder and decoder.", low=1)
    head_hidden: tuple[int, ...] = param((128, 128), "Hidden layer widths of the four estimator heads.", low=1)
    fk_points: tuple[tuple[str, float, float, float], ...] = param(
        FK_POINTS_DEFAULT, "Points whose base-frame positions form g_FK: [frame, x, y, z], the offset in the frame.",
        unit="m")
    decoder_output: str = param("interp", "What the decoder outputs: absolute (x), midpoint ((start + goal) / 2 + "
                                          "o) or interp (a point along the straight segment plus a deviation).",
                                choices=DECODER_OUTPUTS)
    head_dropout: float = param(0.1, "Dropout after each hidden layer of the estimator heads.", low=0.0, high=0.999)
    head_pe_levels: int = param(1, "Levels l of the estimators' positional encoding of from and to.", low=0, high=12)
    head_delta_features: bool = param(True, "The estimators also see (to - from) and its norm.")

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

    alpha: float = param(0.5, "Weight of g_FK against g_joint in the reconstruction loss (paper III-B).", low=0.0,
                         high=1.0)
    beta: float = param(0.5, "Weight of the KL term (paper III-B).", low=0.0)
    param_weight: float = param(0.1, "Weight w of the parameter MSE in the estimators' loss (paper III-C), on the head's "
                                     "normalized scale.", low=0.0)
    sigma_min_time_s: float = param(2e-5, "Floor of the predicted standard deviation of the time.", unit="s",
                                    low=1e-12)
    sigma_min_log_time: float = param(0.02, "Floor of the predicted standard deviation of the log time.", low=1e-12)
    sigma_min_checks: float = param(0.5, "Floor of the predicted standard deviation of the collision checks.",
                                    low=1e-12)
    sigma_min_log_checks: float = param(0.02, "Floor of the predicted standard deviation of the log checks.",
                                        low=1e-12)
    free_bits_nats: float = param(0.0, "Per latent dimension, KL below this is not penalized (against posterior "
                                       "collapse; 0: off).", unit="nats", low=0.0)
    kl_warmup_epochs: int = param(0, "The KL weight rises linearly from 0 to beta over this many CVAE epochs (0: "
                                     "off).", low=0)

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

    seed: int = param(1, "Seed of the weights' initialization and the batches.", low=0)
    epochs: int = param(300, "Most passes over the CVAE targets (stage 1); early stopping usually ends sooner.",
                        low=1)
    patience: int = param(15, "Stage 1 stops after this many epochs without a better validation CVAE loss.", low=0)
    batch_size: int = param(256, "Batch size of both stages.", low=1)
    lr: float = param(1e-3, "Learning rate of stage 1 (the CVAE and the environment encoder).", low=1e-12)
    head_epochs: int = param(200, "Most epochs of stage 2 (the four estimator heads on the frozen encoder).", low=1)
    head_patience: int = param(15, "Stage 2 stops after this many epochs without a better validation loss.", low=0)
    head_lr: float = param(3e-4, "Learning rate of stage 2.", low=1e-12)
    head_weight_decay: float = param(1e-4, "Weight decay of stage 2.", low=0.0)
    swap_augment: bool = param(True, "Swap from and to of half the labelled pairs of each batch (RRTConnect plans "
                                     "from both ends).")
    reverse_augment: bool = param(True, "Also learn each request reversed (goal to start, filtered by the goal's "
                                        "labels).")
    weight_decay: float = param(1e-5, "Weight decay of stage 1.", low=0.0)
    grad_clip: float = param(10.0, "Gradient norm clip (0: off).", low=0.0)
    subgoal_max_time_s: float = param(0.05, "A waypoint is a CVAE target when the subgoal_time_quantile of its "
                                            "start-to-waypoint runs takes at most this (paper III-B).", unit="s",
                                      low=1e-9)
    subgoal_time_quantile: float = param(0.95, "The quantile of those runs (failed runs count as +inf; 1.0: every "
                                               "run).", low=1e-9, high=1.0)
    max_requests: int = param(0, "Use at most this many requests of each split (0: all).", low=0)
    time_budget_s: float = param(6600.0, "Stop after this wall time; stage 1 gets 80% of it (0: no limit).",
                                 unit="s", low=0.0)
    threads: int = param(1, "Intra-op threads of torch.", low=1)
    progress: bool = param(True, "Log each epoch's losses.")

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

    levels: tuple[float, ...] = param((0.5, 0.6, 0.7, 0.8, 0.85, 0.9, 0.91, 0.92, 0.93, 0.94, 0.95, 0.96, 0.97,
                                       0.98, 0.99, 0.995), "Confidence levels the conformal scores' quantiles are "
                                                           "stored for (strictly increasing).", low=0.0, high=1.0)
    target: float = param(0.95, "The level whose coverage is reported before and after the correction.", low=0.0,
                          high=1.0)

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


def learning_config_from_mapping(data: Mapping[str, Any] | None, where: str = "learning") -> LearningConfig:
    """Build a :class:`LearningConfig` from a (possibly partial) nested mapping."""
    return build(LearningConfig, data or {}, where)


def load_learning_config(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> LearningConfig:
    """Read ``config/learning.yaml`` (or ``path``; a top-level ``learning:`` key is optional) and
    apply ``overrides`` (nested mapping, same keys) on top."""
    p = Path(path) if path else default_learning_config_path()
    data = read_yaml_mapping(p, "learning config")
    data = data.get("learning", data)
    if overrides:
        data = merge(data, overrides)
    return learning_config_from_mapping(data, where=str(p))
