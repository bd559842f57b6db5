"""The ONNX export of a model directory: what the node runs, without torch (:mod:`.runtime`).

``models/NAME/onnx/`` holds one ONNX graph per entry point of :class:`~.models.PLSNet` that
:class:`~.inference.SubgoalModel` calls, each traced from the network itself by
``torch.onnx.export``, so a changed network is exported as it is:

- ``env.onnx``: ``voxels`` (B, nx, ny, nz) float32 occupancy -> ``embedding`` (B, E)
  (``PLSNet.env``);
- ``sample.onnx``: ``embedding`` (1, E), ``start`` (1, 6), ``goal`` (1, 6), ``z`` (n, latent)
  -> ``q`` (n, 6) [rad], unclipped (``PLSNet.sample``);
- ``head_<quantity>_<family>.onnx``, one per estimator head of ``PLSNet.heads``:
  ``embedding`` (1, E), ``from_q`` (B, 6), ``to_q`` (B, 6) -> ``mu`` (B,), ``sigma`` (B,)
  (``PLSNet.distribution``);
- ``manifest.json``: format and version, the sha256 of the ``weights.pt`` it was exported from
  (the loader refuses an export of other weights), and per graph its file, sha256, inputs and
  outputs.

``pls train`` writes the export after training; ``pls models export --model DIR`` (re)writes it
for an existing model directory. Needs torch, onnx and onnxscript (requirements/training.txt).
"""

from __future__ import annotations

import json
import logging
import os
import warnings
from pathlib import Path
from typing import Any

import torch

from ...learning.model_file import META, WEIGHTS, load_net, sha256_file
from ...learning.runtime import MANIFEST, ONNX_DIR, ONNX_FORMAT, ONNX_FORMAT_VERSION

log = logging.getLogger(__name__)

NDOF = 6


class _Env(torch.nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, voxels):
        return self.net.env(voxels)


class _Sample(torch.nn.Module):
    def __init__(self, net):
        super().__init__()
        self.net = net

    def forward(self, embedding, start, goal, z):
        return self.net.sample(embedding, start, goal, z)


class _Head(torch.nn.Module):
    def __init__(self, net, quantity: str, family: str):
        super().__init__()
        self.net, self.quantity, self.family = net, quantity, family

    def forward(self, embedding, from_q, to_q):
        return self.net.distribution(embedding, from_q, to_q, self.quantity, self.family)


def _graphs(net) -> dict[str, tuple[torch.nn.Module, tuple, list[str], list[str], dict]]:
    """name -> (module, example inputs, input names, output names, dynamic shapes)."""
    e = net.env.fc.out_features
    grid = tuple(net.env.grid_shape)
    b = torch.export.Dim("batch", min=1, max=1 << 16)
    emb = torch.zeros(1, e)
    q5 = torch.zeros(5, NDOF)
    out = {"env": (_Env(net), (torch.zeros(1, *grid),), ["voxels"], ["embedding"], {"voxels": {0: b}}),
           "sample": (_Sample(net), (emb, torch.zeros(1, NDOF), torch.zeros(1, NDOF), torch.zeros(5, net.cvae.latent_dim)),
                      ["embedding", "start", "goal", "z"], ["q"],
                      {"embedding": None, "start": None, "goal": None, "z": {0: b}})}
    for name in net.heads:
        quantity, family = name.split("_")
        out[f"head_{name}"] = (_Head(net, quantity, family), (emb, q5, q5 + 0.1), ["embedding", "from_q", "to_q"],
                               ["mu", "sigma"], {"embedding": None, "from_q": {0: b}, "to_q": {0: b}})
    return out


def _export_graphs(net, out: Path) -> dict[str, Any]:
    graphs: dict[str, Any] = {}
    with warnings.catch_warnings(), torch.no_grad():
        warnings.simplefilter("ignore", UserWarning)
        for name, (module, args, inputs, outputs, dynamic) in _graphs(net).items():
            path = out / f"{name}.onnx"
            tmp = out / f"{name}.onnx.tmp"
            torch.onnx.export(module.eval(), args, str(tmp), input_names=inputs, output_names=outputs,
                              dynamic_shapes=dynamic, dynamo=True, external_data=False, verbose=False)
            os.replace(tmp, path)
            graphs[name] = {"file": path.name, "sha256": sha256_file(path), "inputs": inputs, "outputs": outputs}
    return graphs


def export_onnx(model_dir: str | Path, net=None) -> Path:
    """Write ``model_dir/onnx/`` from the model's ``weights.pt`` (or from ``net``, the network
    just saved there). Returns the manifest's path."""
    d = Path(model_dir)
    if net is None:
        net = load_net(d).net
    net.eval()
    out = d / ONNX_DIR
    out.mkdir(parents=True, exist_ok=True)
    quiet = [logging.getLogger(n) for n in ("torch.onnx", "onnx_ir", "onnxscript")]
    levels = [q.level for q in quiet]
    for q in quiet:  # the exporter's per-pass INFO lines and optional-dependency notes
        q.setLevel(logging.ERROR)
    try:
        graphs = _export_graphs(net, out)
    finally:
        for q, lvl in zip(quiet, levels):
            q.setLevel(lvl)
    manifest = {"format": ONNX_FORMAT, "format_version": ONNX_FORMAT_VERSION, "torch": torch.__version__,
                "weights_sha256": sha256_file(d / WEIGHTS), "graphs": graphs}
    path = out / MANIFEST
    tmp = out / (MANIFEST + ".tmp")
    tmp.write_text(json.dumps(manifest, indent=1))
    os.replace(tmp, path)
    log.info("exported %d ONNX graphs of %s to %s (%s)", len(graphs), d / META, out, ", ".join(graphs))
    return path
