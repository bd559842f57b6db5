"""Differentiable batched forward kinematics in torch: g_FK of paper III-B.

Built from the Robot's pinocchio model (joint placements, joint axes, frame placements), so it
follows whatever URDF the Robot loaded; frame names are looked up with and without the Robot's
``tf_prefix``, so the same point list works for a prefixed arm.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch
from torch import nn

from ..errors import ModelFileError, ShapeError

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def _joint_axis(joint) -> np.ndarray:
    name = joint.shortname()
    if name in _AXES:
        return np.array(_AXES[name])
    if name == "JointModelRevoluteUnaligned":
        return np.asarray(joint.axis, dtype=float).reshape(3)
    raise ModelFileError(f"fk_torch supports revolute joints only, got {name}")


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class TorchFK(nn.Module):
    """(B, n) joint positions [rad] -> (B, P, 3) base-frame positions [m] of P points.

    ``points``: (frame, x, y, z) with an offset [m] in that frame, e.g. ``("tool0", 0, 0, 0)``.
    No parameters or buffers: the kinematic constants are plain float64 tensors (untouched by
    ``.float()``), cast to ``q``'s dtype per call, so float64 input gives float64 kinematics;
    nothing lands in a state_dict (rebuilt from the robot).
    """

    def __init__(self, robot, points: Sequence[Sequence]):
        super().__init__()
        model = robot.model
        nj = model.njoints - 1
        if model.nq != nj or model.nv != nj:
            raise ModelFileError(f"fk_torch: expected {nj} one-DoF joints, got nq={model.nq}")
        rot, trans, axis_k, parents, idx_q = [], [], [], [], []
        for i in range(1, model.njoints):
            m = model.jointPlacements[i]
            rot.append(np.asarray(m.rotation))
            trans.append(np.asarray(m.translation))
            a = _joint_axis(model.joints[i])
            axis_k.append(_skew(a / np.linalg.norm(a)))
            parents.append(int(model.parents[i]))
            idx_q.append(int(model.joints[i].idx_q))
        self.parents = parents  # pinocchio joint id of each joint's parent (0: universe)
        self.idx_q = idx_q
        self.nq = int(model.nq)
        self.rot = torch.tensor(np.stack(rot), dtype=torch.float64)  # (J, 3, 3)
        self.trans = torch.tensor(np.stack(trans), dtype=torch.float64)  # (J, 3)
        self.axis_k = torch.tensor(np.stack(axis_k), dtype=torch.float64)  # (J, 3, 3)
        joint_of, local = [], []
        self.point_names = []
        for p in points:
            frame, off = str(p[0]), np.asarray(p[1:4], dtype=float)
            fid = robot.frame_id(frame)
            f = model.frames[fid]
            joint_of.append(int(f.parentJoint))
            local.append(np.asarray(f.placement.act(off)))
            self.point_names.append(frame)
        self.joint_of = joint_of
        self.local = torch.tensor(np.stack(local), dtype=torch.float64)  # (P, 3)

    @property
    def n_points(self) -> int:
        return len(self.joint_of)

    def forward(self, q: torch.Tensor) -> torch.Tensor:
        if q.dim() != 2 or q.shape[1] != self.nq:
            raise ShapeError(f"TorchFK: expected (B, {self.nq}) joint positions, got {tuple(q.shape)}")
        b = q.shape[0]
        eye = torch.eye(3, dtype=q.dtype, device=q.device)
        rot_c, trans_c, axis_c, local_c = (t.to(q.dtype) for t in (self.rot, self.trans, self.axis_k, self.local))
        rots = [eye.expand(b, 3, 3)]  # index = pinocchio joint id
        poss = [torch.zeros(b, 3, dtype=q.dtype, device=q.device)]
        for j, parent in enumerate(self.parents):
            qj = q[:, self.idx_q[j]]
            k = axis_c[j]
            s, c = torch.sin(qj)[:, None, None], torch.cos(qj)[:, None, None]
            rq = eye + s * k + (1 - c) * (k @ k)  # Rodrigues: rotation about the joint axis
            r_par, p_par = rots[parent], poss[parent]
            poss.append(p_par + r_par @ trans_c[j])
            rots.append(r_par @ rot_c[j] @ rq)
        out = [poss[jid] + torch.einsum("bij,j->bi", rots[jid], local_c[p]) for p, jid in enumerate(self.joint_of)]
        return torch.stack(out, dim=1)
