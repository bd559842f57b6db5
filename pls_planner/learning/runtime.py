"""The networks of a model directory behind one numpy interface, run by onnxruntime (the node's
runtime, no torch) or by torch (training machines; a model without an ONNX export).

Both backends offer, on float32 numpy arrays:

- ``embed(voxels (B, nx, ny, nz)) -> (B, E)``;
- ``sample(embedding (1, E), start (1, 6), goal (1, 6), z (n, latent)) -> (n, 6)``;
- ``distribution(embedding (1, E), from_q (B, 6), to_q (B, 6), quantity, family) -> (mu, sigma)``;
- ``set_threads(n)``: intra-op threads.

:func:`open_backend` picks one: ``"onnx"`` needs ``onnx/manifest.json`` (:mod:`.export`) and
onnxruntime; ``"torch"`` needs torch; ``"auto"`` takes onnx when both of its parts are there,
else torch. Anything missing, corrupt or stale is a :class:`~pls_planner.errors.ModelFileError`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ModelFileError
from .model_file import WEIGHTS, sha256_file

ONNX_DIR = "onnx"
MANIFEST = "manifest.json"
ONNX_FORMAT = "pls-subgoal-onnx"
ONNX_FORMAT_VERSION = 1
BACKENDS = ("auto", "onnx", "torch")


def _fail(path: Path, reason: str) -> ModelFileError:
    return ModelFileError(f"model {path}: {reason}")


def has_onnx(model_dir: str | Path) -> bool:
    return (Path(model_dir) / ONNX_DIR / MANIFEST).is_file()


def onnxruntime_available() -> bool:
    try:
        import onnxruntime  # noqa: F401
    except ImportError:
        return False
    return True


class OnnxNet:
    """The graphs of ``model_dir/onnx/`` in onnxruntime sessions (CPU). The export must be of the
    weights that ``model.json`` names; a ``weights.pt`` beside it must be those weights too (a
    corrupt model directory is refused whichever file the runtime reads)."""

    name = "onnxruntime"

    def __init__(self, model_dir: str | Path, weights_sha256: str | None, threads: int = 1):
        d = Path(model_dir)
        self.path = d
        mpath = d / ONNX_DIR / MANIFEST
        if not mpath.is_file():
            raise _fail(d, f"{ONNX_DIR}/{MANIFEST} is missing (export it: pls models export --model {d})")
        try:
            m = json.loads(mpath.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise _fail(d, f"{ONNX_DIR}/{MANIFEST} is not valid JSON (corrupt?): {exc}") from exc
        if not isinstance(m, dict) or m.get("format") != ONNX_FORMAT or m.get("format_version") != ONNX_FORMAT_VERSION:
            raise _fail(d, f"{ONNX_DIR}/{MANIFEST} is not a {ONNX_FORMAT} version {ONNX_FORMAT_VERSION} manifest")
        wpath = d / WEIGHTS
        if weights_sha256 and wpath.is_file() and sha256_file(wpath) != weights_sha256:
            raise _fail(d, f"{WEIGHTS} sha256 differs from model.json (corrupt or truncated file)")
        if weights_sha256 and m.get("weights_sha256") != weights_sha256:
            raise _fail(d, f"the ONNX export is of other weights than {WEIGHTS} (stale: re-export it with "
                           f"pls models export --model {d})")
        graphs = m.get("graphs") or {}
        for need in ("env", "sample"):
            if need not in graphs:
                raise _fail(d, f"{ONNX_DIR}/{MANIFEST} names no {need!r} graph")
        self._files: dict[str, Path] = {}
        for name, g in graphs.items():
            f = d / ONNX_DIR / str(g.get("file", ""))
            if not f.is_file():
                raise _fail(d, f"{ONNX_DIR}/{g.get('file')} is missing")
            if g.get("sha256") and sha256_file(f) != g["sha256"]:
                raise _fail(d, f"{ONNX_DIR}/{f.name} sha256 differs from the manifest (corrupt or truncated file)")
            self._files[name] = f
        self.threads = 0
        self._sessions: dict[str, Any] = {}
        self.set_threads(threads)

    def set_threads(self, n: int) -> None:
        if n < 1:
            raise ValueError(f"threads must be >= 1, got {n}")
        if n == self.threads:
            return
        try:
            import onnxruntime as ort
        except ImportError as exc:
            raise _fail(self.path, "onnxruntime is not installed (requirements/runtime.txt)") from exc
        so = ort.SessionOptions()
        so.intra_op_num_threads = n
        so.inter_op_num_threads = 1
        so.log_severity_level = 3
        sessions = {}
        for name, f in self._files.items():
            try:
                sessions[name] = ort.InferenceSession(str(f), so, providers=["CPUExecutionProvider"])
            except Exception as exc:  # noqa: BLE001 - onnxruntime raises its own exception types
                raise _fail(self.path, f"cannot load {ONNX_DIR}/{f.name}: {type(exc).__name__}: {exc}") from exc
        self._sessions, self.threads = sessions, n

    def _run(self, name: str, **inputs: np.ndarray) -> list[np.ndarray]:
        s = self._sessions.get(name)
        if s is None:
            raise _fail(self.path, f"the ONNX export has no graph {name!r} (known: {sorted(self._sessions)})")
        return s.run(None, inputs)

    def embed(self, voxels: np.ndarray) -> np.ndarray:
        return self._run("env", voxels=voxels)[0]

    def sample(self, emb: np.ndarray, start: np.ndarray, goal: np.ndarray, z: np.ndarray) -> np.ndarray:
        return self._run("sample", embedding=emb, start=start, goal=goal, z=z)[0]

    def distribution(self, emb: np.ndarray, from_q: np.ndarray, to_q: np.ndarray, quantity: str,
                     family: str) -> tuple[np.ndarray, np.ndarray]:
        mu, sigma = self._run(f"head_{quantity}_{family}", embedding=emb, from_q=from_q, to_q=to_q)
        return mu, sigma


class TorchNet:
    """A loaded :class:`~.models.PLSNet` (``weights.pt``) behind the same interface."""

    name = "torch"

    def __init__(self, net: Any):
        import torch

        self._torch = torch
        self.net = net

    def set_threads(self, n: int) -> None:
        if n < 1:
            raise ValueError(f"threads must be >= 1, got {n}")
        if self._torch.get_num_threads() != n:
            self._torch.set_num_threads(n)

    def _call(self, fn, *arrays: np.ndarray, **kw: Any):
        t = self._torch
        with t.inference_mode():
            out = fn(*(t.from_numpy(np.ascontiguousarray(a)) for a in arrays), **kw)
        return tuple(o.numpy() for o in out) if isinstance(out, tuple) else out.numpy()

    def embed(self, voxels: np.ndarray) -> np.ndarray:
        return self._call(self.net.env, voxels)

    def sample(self, emb: np.ndarray, start: np.ndarray, goal: np.ndarray, z: np.ndarray) -> np.ndarray:
        return self._call(self.net.sample, emb, start, goal, z)

    def distribution(self, emb: np.ndarray, from_q: np.ndarray, to_q: np.ndarray, quantity: str,
                     family: str) -> tuple[np.ndarray, np.ndarray]:
        return self._call(lambda e, f, t: self.net.distribution(e, f, t, quantity, family), emb, from_q, to_q)


def open_backend(model_dir: Path, meta: dict[str, Any], robot: Any, backend: str = "auto", threads: int = 1):
    """The backend of ``model_dir`` (see the module docstring)."""
    if backend not in BACKENDS:
        raise ModelFileError(f"unknown model backend {backend!r}; known: {list(BACKENDS)}")
    if backend == "auto":
        backend = "onnx" if has_onnx(model_dir) and onnxruntime_available() else "torch"
    if backend == "onnx":
        return OnnxNet(model_dir, (meta.get("weights") or {}).get("sha256"), threads)
    try:
        import torch  # noqa: F401
    except ImportError as exc:
        why = ("onnxruntime is not installed" if has_onnx(model_dir)
               else f"it has no ONNX export ({ONNX_DIR}/{MANIFEST}; make one with pls models export --model {model_dir})")
        raise _fail(model_dir, f"torch is not installed and {why}") from exc
    from .model_file import load_net

    net = TorchNet(load_net(model_dir, robot).net)
    net.set_threads(threads)
    return net
