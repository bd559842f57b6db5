"""``models/NAME/``: ``weights.pt`` (the :class:`~.models.PLSNet` state_dict) and ``model.json``.

``model.json`` holds: format and version; the robot (URDF robot name, sha256 of the URDF file,
sha256 of its kinematic chain, both independent of ``tf_prefix``); the grid spec, the
positional-encoding levels and the whole learning config it was trained with; the shape of every
tensor of ``weights.pt`` and its sha256; the conformal correction; training facts and held-out
metrics. :func:`load_net` checks all of that and raises :class:`~pls_planner.errors.ModelFileError`
naming the file and the reason for a missing, corrupt or mismatched model. Other files in the
directory (``checkpoint.pt``, ``metrics.csv``, ``loss_curves.png``) are not read by the loader.
``onnx/`` is the export the node runs without torch (:mod:`.export`, :mod:`.runtime`).

torch is imported only by :func:`save_model` and :func:`load_net`: reading and checking
``model.json`` (:func:`read_meta`, :func:`check_robot`, :func:`read_model_config`) needs none.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, ModelFileError
from .calibration import ConformalCorrection
from .config import LearningConfig, learning_config_from_mapping

log = logging.getLogger(__name__)

FORMAT = "pls-subgoal-model"
FORMAT_VERSION = 1
WEIGHTS = "weights.pt"
META = "model.json"


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def robot_fingerprint(robot) -> dict[str, Any]:
    """name, sha256 of the URDF file, sha256 of the kinematics (joint placements, axes, limits;
    names excluded, so a tf_prefix does not change it)."""
    model = robot.model
    chain = []
    for i in range(1, model.njoints):
        m = model.jointPlacements[i]
        chain.append([model.joints[i].shortname(), int(model.parents[i]),
                      np.round(np.asarray(m.rotation), 9).ravel().tolist(), np.round(np.asarray(m.translation), 9).tolist()])
    chain.append([np.round(np.asarray(robot.lower), 6).tolist(), np.round(np.asarray(robot.upper), 6).tolist()])
    kin = hashlib.sha256(json.dumps(chain).encode()).hexdigest()
    return {"name": str(model.name), "urdf_sha256": robot.urdf_sha256, "kinematics_sha256": kin}


def state_shapes(net: "torch.nn.Module") -> dict[str, list[int]]:
    return {k: list(v.shape) for k, v in net.state_dict().items()}


def _write_atomic(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_model(out_dir: str | Path, net: "PLSNet", cfg: LearningConfig, robot, conformal: ConformalCorrection,
               training: dict[str, Any], metrics: dict[str, Any]) -> Path:
    """Write ``weights.pt`` then ``model.json`` (which names the weights' sha256) into ``out_dir``,
    and remove its ``onnx/`` export of older weights (:func:`~.export.export_onnx` writes anew)."""
    import shutil

    import torch

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    shutil.rmtree(out / "onnx", ignore_errors=True)  # an export of the old weights; pls train writes the new one
    tmp = out / (WEIGHTS + ".tmp")
    torch.save(net.state_dict(), tmp)
    os.replace(tmp, out / WEIGHTS)
    meta = {
        "format": FORMAT, "format_version": FORMAT_VERSION,
        "robot": robot_fingerprint(robot),
        "grid": {"lower_m": list(cfg.grid.lower_m), "upper_m": list(cfg.grid.upper_m), "shape": list(cfg.grid.shape),
                 "inflate_cells": cfg.grid.inflate_cells, "layout": "occ[ix, iy, iz], robot base frame"},
        "pe_levels": cfg.model.pe_levels, "latent_dim": cfg.model.latent_dim, "ndof": 6,
        "config": cfg.to_dict(),
        "weights": {"file": WEIGHTS, "sha256": sha256_file(out / WEIGHTS), "shapes": state_shapes(net),
                    "parameters": int(sum(p.numel() for p in net.parameters()))},
        "conformal": conformal.to_json(),
        "training": training, "metrics": metrics,
    }
    _write_atomic(out / META, json.dumps(meta, indent=1, allow_nan=True).encode())
    return out


@dataclass
class LoadedModel:
    net: Any  # a PLSNet
    cfg: LearningConfig
    conformal: ConformalCorrection
    meta: dict[str, Any]
    path: Path


def _fail(path: Path, reason: str) -> ModelFileError:
    return ModelFileError(f"model {path}: {reason}")


def read_meta(path: str | Path, fmt: str = FORMAT, version: int = FORMAT_VERSION) -> dict[str, Any]:
    """The parsed ``model.json`` of a model directory, its format ``fmt`` and ``version`` checked
    (the default: this module's CVAE models; the geometry model passes its own)."""
    d = Path(path)
    if not d.is_dir():
        raise _fail(d, "no such model directory" if not d.exists() else "not a directory")
    meta_path = d / META
    if not meta_path.is_file():
        raise _fail(d, f"{META} is missing")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise _fail(d, f"{META} is not valid JSON (corrupt?): {exc}") from exc
    if not isinstance(meta, dict) or meta.get("format") != fmt:
        raise _fail(d, f"{META} is not a {fmt} file")
    if meta.get("format_version") != version:
        raise _fail(d, f"format version {meta.get('format_version')!r}; this code reads version {version}")
    return meta


def check_robot(path: Path, meta: dict[str, Any], robot) -> None:
    want = meta.get("robot") or {}
    have = robot_fingerprint(robot)
    if want.get("name") != have["name"]:
        raise _fail(path, f"trained for robot {want.get('name')!r}, but the loaded robot is {have['name']!r}")
    if want.get("kinematics_sha256") != have["kinematics_sha256"]:
        raise _fail(path, f"trained for another {have['name']} kinematic chain (URDF sha256 "
                          f"{str(want.get('urdf_sha256'))[:12]}, this URDF {have['urdf_sha256'][:12]})")
    if want.get("urdf_sha256") != have["urdf_sha256"]:
        log.warning("model %s: URDF sha256 differs (%s vs %s) but the kinematics match; loading",
                    path, str(want.get("urdf_sha256"))[:12], have["urdf_sha256"][:12])


def read_model_config(d: Path, meta: dict[str, Any]) -> LearningConfig:
    """The learning config stored in ``model.json``, checked against its grid and pe_levels."""
    try:
        cfg = learning_config_from_mapping(meta.get("config"), where=f"{d / META}: config")
    except ConfigError as exc:
        raise _fail(d, f"stored config is invalid: {exc}") from exc
    if list(cfg.grid.shape) != list(meta.get("grid", {}).get("shape", [])) or cfg.model.pe_levels != meta.get("pe_levels"):
        raise _fail(d, "grid/pe_levels in model.json disagree with its stored config")
    return cfg


def load_net(path: str | Path, robot=None) -> LoadedModel:
    """Load and check a model directory with its torch network. ``robot``: the arm it must
    match (default: the shipped UR10e). Raises :class:`ModelFileError` for anything missing,
    corrupt or mismatched."""
    import torch

    from .models import PLSNet

    d = Path(path)
    meta = read_meta(d)
    if robot is None:
        from ..robot import Robot

        robot = Robot()
    check_robot(d, meta, robot)
    cfg = read_model_config(d, meta)
    try:
        net = PLSNet(cfg, robot)
    except (ConfigError, ValueError, RuntimeError) as exc:
        raise _fail(d, f"cannot build the network of the stored config: {exc}") from exc
    declared = (meta.get("weights") or {}).get("shapes")
    built = state_shapes(net)
    if declared != built:
        diff = sorted(set(declared or {}) ^ set(built)) or [k for k in built if declared.get(k) != built[k]]
        raise _fail(d, f"tensor shapes in model.json do not match the network this code builds "
                       f"(first differences: {diff[:3]})")
    wpath = d / WEIGHTS
    if not wpath.is_file():
        raise _fail(d, f"{WEIGHTS} is missing")
    want_sha = (meta.get("weights") or {}).get("sha256")
    if want_sha and sha256_file(wpath) != want_sha:
        raise _fail(d, f"{WEIGHTS} sha256 differs from model.json (corrupt or truncated file)")
    try:
        state = torch.load(wpath, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many types (RuntimeError, EOFError, UnpicklingError...)
        raise _fail(d, f"cannot read {WEIGHTS} (corrupt?): {type(exc).__name__}: {exc}") from exc
    if not isinstance(state, dict):
        raise _fail(d, f"{WEIGHTS} does not hold a state_dict")
    got = {k: list(v.shape) for k, v in state.items() if hasattr(v, "shape")}
    if got != built:
        raise _fail(d, f"{WEIGHTS} tensors do not match model.json's shapes")
    net.load_state_dict(state, strict=True)
    net.eval()
    for p in net.parameters():
        p.requires_grad_(False)
    conformal = ConformalCorrection.from_json(meta.get("conformal") or {})
    return LoadedModel(net, cfg, conformal, meta, d)
