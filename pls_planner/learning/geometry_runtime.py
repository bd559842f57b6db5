"""The geometry model at run time, with numpy alone (no torch, no scipy): what the node and
``pls eval`` load from ``models/NAME/`` of format ``pls-geometry-model``
(:mod:`.geometry` holds the torch modules it is trained and exported as).

- :class:`DistanceGrid`: a scene -> the chessboard distance [m] from every cell centre of a
  40x40x20 workspace grid to the nearest occupied cell (0 inside obstacles and the other arms),
  by repeated one-cell dilation up to ``MAX_CELLS`` (beyond: ``MAX_CELLS + 1`` cells; the
  features clip below that).
- :class:`NumpyEstimator`: segment features (the field at arm points along the joint-space
  segment) and the dense layers, from ``weights.npz``.
- :class:`GeometryModel`: the deployed object with the interface of
  :class:`~.inference.SubgoalModel` (``load``, ``encode``, ``sample``, ``t95``, ``quantiles``,
  ``propose``, ``set_threads``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import ModelFileError, ShapeError
from .config import GridConfig
from .encoding import VoxelEncoder, positional_encoding

FORMAT = "pls-geometry-model"
FORMAT_VERSION = 1
NDOF = 6
WEIGHTS_NPZ = "weights.npz"
MAX_CELLS = 7  # dilation steps of the distance field; 7 x 8 cm exceeds the features' 0.5 m clip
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


def chessboard_cells(occ: np.ndarray, max_cells: int = MAX_CELLS) -> np.ndarray:
    """Chessboard distance in cells to the nearest occupied cell, up to ``max_cells`` (cells
    farther get ``max_cells + 1``); outside the grid counts as free, as for scipy's
    ``distance_transform_cdt`` (chessboard), which gives the same values up to ``max_cells``."""
    d = np.full(occ.shape, max_cells + 1, dtype=np.float32)
    reached = occ.copy()
    d[reached] = 0
    for k in range(1, max_cells + 1):
        grown = reached.copy()
        for axis in range(3):  # separable: a 3x3x3 cube is three one-axis dilations
            g = grown.copy()
            lo = [slice(None)] * 3
            hi = [slice(None)] * 3
            lo[axis], hi[axis] = slice(0, -1), slice(1, None)
            g[tuple(lo)] |= grown[tuple(hi)]
            g[tuple(hi)] |= grown[tuple(lo)]
            grown = g
        d[grown & ~reached] = k
        reached = grown
    return d


class DistanceGrid:
    """Scene -> (nx * ny * nz,) float32 distance field [m] (C order of ``occ[ix, iy, iz]``)."""

    def __init__(self, grid: GridConfig = FINE_GRID, robot: Any | None = None):
        self.grid = grid
        self.voxels = VoxelEncoder(grid, robot)

    def occupancy(self, scene) -> np.ndarray:
        return self.voxels.occupancy(scene)

    def field(self, scene) -> np.ndarray:
        cells = chessboard_cells(self.occupancy(scene))
        return (cells * float(np.min(self.voxels.cell))).astype(np.float32).ravel()


def fk_constants(robot, points: Sequence[Sequence] = LINK_POINTS) -> dict[str, Any]:
    """The kinematic chain of ``robot`` (pinocchio) as numpy arrays for :meth:`NumpyEstimator.fk`
    (the same numbers as :class:`~.fk_torch.TorchFK`)."""
    model = robot.model
    rot, trans, ks, parents, idx_q = [], [], [], [], []
    for i in range(1, model.njoints):
        m = model.jointPlacements[i]
        rot.append(np.asarray(m.rotation))
        trans.append(np.asarray(m.translation))
        name = model.joints[i].shortname()
        axis = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}.get(name)
        if axis is None:
            if name != "JointModelRevoluteUnaligned":
                raise ModelFileError(f"geometry model: revolute joints only, got {name}")
            axis = np.asarray(model.joints[i].axis, dtype=float).reshape(3)
        a = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
        ks.append(np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]]))
        parents.append(int(model.parents[i]))
        idx_q.append(int(model.joints[i].idx_q))
    joint_of, local = [], []
    for p in points:
        f = model.frames[robot.frame_id(str(p[0]))]
        joint_of.append(int(f.parentJoint))
        local.append(np.asarray(f.placement.act(np.asarray(p[1:4], dtype=float))))
    k = np.stack(ks).astype(np.float32)
    return {"parents": parents, "idx_q": idx_q, "joint_of": joint_of, "rot": np.stack(rot).astype(np.float32),
            "trans": np.stack(trans).astype(np.float32), "k": k, "k2": np.einsum("jab,jbc->jac", k, k),
            "local": np.stack(local).astype(np.float32)}


class NumpyEstimator:
    """Segment features and the dense layers in numpy. ``arrays``: ``weights.npz`` (see
    :func:`.geometry.numpy_arrays`); ``fk``: :func:`fk_constants`."""

    def __init__(self, arrays: dict[str, np.ndarray], fk: dict[str, Any], grid: GridConfig = FINE_GRID):
        self.__dict__.update(fk)
        shape = np.asarray(grid.shape, dtype=np.int64)
        self.lower = np.asarray(grid.lower_m, dtype=np.float32)
        self.cell = ((np.asarray(grid.upper_m, dtype=np.float32) - self.lower) / shape).astype(np.float32)
        self.shape_max = shape - 1
        self.strides = np.array([shape[1] * shape[2], shape[2], 1], dtype=np.int64)
        self.n_interp = int(arrays["n_interp"])
        self.n_points = len(self.joint_of)
        self.u = np.linspace(0.0, 1.0, self.n_interp, dtype=np.float32)
        self.clip_m, self.near_m = float(arrays["clip_m"]), float(arrays["near_m"])
        self.pe_levels = int(arrays["pe_levels"])
        n_layers = sum(1 for k in arrays if k.startswith("w"))
        self.w = [np.asarray(arrays[f"w{i}"], dtype=np.float32) for i in range(n_layers)]
        self.b = [np.asarray(arrays[f"b{i}"], dtype=np.float32) for i in range(n_layers)]
        self.feat_loc = np.asarray(arrays["feat_loc"], dtype=np.float32)
        self.feat_scale = np.asarray(arrays["feat_scale"], dtype=np.float32)
        self.loc, self.scale = float(arrays["loc"]), float(arrays["scale"])
        self.sigma_min = float(arrays["sigma_min"])

    def fk(self, q: np.ndarray) -> np.ndarray:
        """(n, 6) -> (n, P, 3). Every product is a (3n, 3) @ (3, 3) product with a constant:
        with R_q = I + sin(q) K + (1 - cos(q)) K^2 (Rodrigues), M R_q = M + sin(q) M K +
        (1 - cos(q)) M K^2 (stacked 3x3 products are an order of magnitude slower in numpy)."""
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

    def dense(self, h: np.ndarray) -> np.ndarray:
        for i, (w, bias) in enumerate(zip(self.w, self.b)):
            h = h @ w + bias
            if i < len(self.w) - 1:
                h = h / (1.0 + np.exp(-h))  # SiLU
        return h

    def __call__(self, field: np.ndarray, from_q: np.ndarray, to_q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        h = self.dense((self.features(field, from_q, to_q) - self.feat_loc) / self.feat_scale)
        sp = np.logaddexp(0.0, h[:, 1])
        return self.loc + self.scale * h[:, 0], self.sigma_min + self.scale * sp


def normal_ppf(q: float) -> float:
    """Standard normal quantile (Acklam's rational approximation, |error| < 1.2e-9)."""
    a = (-3.969683028665376e+01, 2.209460984245205e+02, -2.759285104469687e+02, 1.383577518672690e+02,
         -3.066479806614716e+01, 2.506628277459239e+00)
    b = (-5.447609879822406e+01, 1.615858368580409e+02, -1.556989798598866e+02, 6.680131188771972e+01,
         -1.328068155288572e+01)
    c = (-7.784894002430293e-03, -3.223964580411365e-01, -2.400758277161838e+00, -2.549732539343734e+00,
         4.374664141464968e+00, 2.938163982698783e+00)
    d = (7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00, 3.754408661907416e+00)
    if not 0.0 < q < 1.0:
        raise ValueError(f"quantile level must be in (0, 1), got {q}")
    if q < 0.02425 or q > 1 - 0.02425:
        t = math.sqrt(-2 * math.log(q if q < 0.5 else 1 - q))
        x = (((((c[0] * t + c[1]) * t + c[2]) * t + c[3]) * t + c[4]) * t + c[5]) / \
            ((((d[0] * t + d[1]) * t + d[2]) * t + d[3]) * t + 1)
        return x if q < 0.5 else -x
    r = q - 0.5
    t = r * r
    return (((((a[0] * t + a[1]) * t + a[2]) * t + a[3]) * t + a[4]) * t + a[5]) * r / \
        (((((b[0] * t + b[1]) * t + b[2]) * t + b[3]) * t + b[4]) * t + 1)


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


def limit_blas_threads(n: int) -> bool:
    """Limit numpy's BLAS to ``n`` threads for the whole process (threadpoolctl): its default of
    one thread per core costs tens of milliseconds per call on a loaded machine. False where
    threadpoolctl is not installed (then set ``OPENBLAS_NUM_THREADS``)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:
        return False
    threadpool_limits(limits=n, user_api="blas")
    return True


class GeometryModel:
    """The loaded ``models/NAME/`` of the geometry estimator (see the module docstring)."""

    def __init__(self, estimator: NumpyEstimator, meta: dict, robot, base=None, path: Path | None = None):
        self.fast = estimator
        limit_blas_threads(1)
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

    backend = "numpy"  # where the dense layers run

    # -- loading -------------------------------------------------------------------------
    @classmethod
    def load(cls, path: str | Path, robot=None) -> "GeometryModel":
        from .model_file import read_meta

        d = Path(path)
        meta = read_meta(d, FORMAT, FORMAT_VERSION)
        if robot is None:
            from ..robots import load_robot

            robot = load_robot()
        try:
            with np.load(d / WEIGHTS_NPZ) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, KeyError) as exc:
            raise ModelFileError(f"model {d}: cannot read {WEIGHTS_NPZ}: {exc}") from exc
        try:
            est = NumpyEstimator(arrays, fk_constants(robot))
        except (KeyError, ValueError) as exc:
            raise ModelFileError(f"model {d}: {WEIGHTS_NPZ} is incomplete: {exc}") from exc
        base = None
        if meta.get("cvae_from"):
            from ..config import share_dir
            from .inference import SubgoalModel

            bp = Path(meta["cvae_from"])
            base = SubgoalModel.load(bp if bp.is_absolute() else share_dir() / bp, robot)
        return cls(est, meta, robot, base, d)

    def set_threads(self, n: int) -> None:
        """numpy's BLAS (the dense layers) on ``n`` threads (0: its default); the base model's
        runtime (the CVAE part of the mixture) gets the same."""
        if n > 0:
            limit_blas_threads(n)
        if self.base is not None:
            self.base.set_threads(n)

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
        mu, sigma = self.fast(embedding["field"], np.ascontiguousarray(f), np.ascontiguousarray(t))
        return mu.astype(np.float64), sigma.astype(np.float64)

    def t95(self, embedding, from_q, to_q, dist: str = "lognormal", confidence: float = 0.95,
            conformal: bool = True) -> np.ndarray:
        """The ``confidence`` quantile (B,) [s]; the family argument is ignored (log-normal)."""
        mu, sigma = self.distribution(embedding, from_q, to_q)
        z = self.calibration.z_for(confidence) if conformal else normal_ppf(confidence)
        return np.exp(mu + z * sigma)

    def quantiles(self, embedding, from_q, to_q, confidences: Sequence[float], conformal: bool = True
                  ) -> list[np.ndarray]:
        """Several quantiles (each (B,) [s]) from one pass of the estimator."""
        mu, sigma = self.distribution(embedding, from_q, to_q)
        out = []
        for c in confidences:
            z = self.calibration.z_for(c) if conformal else normal_ppf(c)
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


