"""Environment and joint encodings (paper III-B, Fig. 2 "environment encoding" and g_joint).

- :class:`VoxelEncoder`: an occupancy grid of the workspace computed analytically from a
  :class:`~pls_planner.scene.Scene`: boxes, spheres, cylinders, capsules and the other arms'
  link capsules (their :meth:`Robot.segment_points` at the arm's q and base pose). Any obstacle
  set maps to the same fixed-size tensor, so one network serves every scene family.
- :func:`positional_encoding`: [x, cos x, sin x, ..., cos 2^l x, sin 2^l x] (numpy or torch).

Grid layout: ``occ[ix, iy, iz]``, cell centres ``lower + (i + 0.5) * cell``; a cell is occupied
when a primitive's surface comes within ``inflate_cells`` x half a cell diagonal of its centre
(inside counts as distance 0). Each primitive is evaluated only on the cells of its inflated
bounding box, vectorized with numpy.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import ShapeError
from ..scene import Obstacle, Scene
from .config import GridConfig


def quat_to_matrix(qx: float, qy: float, qz: float, qw: float) -> np.ndarray:
    """Unit quaternion (normalized here) -> (3, 3) rotation matrix."""
    n = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    if n < 1e-12:
        raise ShapeError("quaternion has zero norm")
    x, y, z, w = qx / n, qy / n, qz / n, qw / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


class VoxelEncoder:
    """Scene -> (nx, ny, nz) bool occupancy in the robot base frame.

    ``robot``: a :class:`~pls_planner.robot.Robot` for the other arms' capsules (the shipped
    UR10e when None; loaded on first use). Not thread-safe (the robot's pinocchio data).
    """

    def __init__(self, grid: GridConfig, robot: Any | None = None):
        self.grid = grid
        self.lower = np.asarray(grid.lower_m, dtype=float)
        self.upper = np.asarray(grid.upper_m, dtype=float)
        self.shape = tuple(int(n) for n in grid.shape)
        self.cell = (self.upper - self.lower) / np.asarray(self.shape, dtype=float)
        self.threshold_m = float(grid.inflate_cells * 0.5 * np.linalg.norm(self.cell))
        self.centres = [self.lower[a] + (np.arange(self.shape[a]) + 0.5) * self.cell[a] for a in range(3)]
        self._robot = robot
        self._radii: np.ndarray | None = None

    @property
    def robot(self):
        if self._robot is None:
            from ..robot import Robot

            self._robot = Robot()
        return self._robot

    # -- index ranges ----------------------------------------------------------------------
    def _range(self, lo: np.ndarray, hi: np.ndarray) -> tuple[slice, slice, slice] | None:
        """Cells whose centres lie in the (inflated) box [lo, hi]; None when empty."""
        t = self.threshold_m
        a = np.ceil((lo - t - self.lower) / self.cell - 0.5).astype(int)
        b = np.floor((hi + t - self.lower) / self.cell - 0.5).astype(int)
        a = np.maximum(a, 0)
        b = np.minimum(b, np.asarray(self.shape) - 1)
        if np.any(b < a):
            return None
        return slice(a[0], b[0] + 1), slice(a[1], b[1] + 1), slice(a[2], b[2] + 1)

    def _deltas(self, sl: tuple[slice, slice, slice], c: np.ndarray):
        dx = (self.centres[0][sl[0]] - c[0])[:, None, None]
        dy = (self.centres[1][sl[1]] - c[1])[None, :, None]
        dz = (self.centres[2][sl[2]] - c[2])[None, None, :]
        return dx, dy, dz

    # -- primitives -----------------------------------------------------------------------
    def _box(self, occ: np.ndarray, c: np.ndarray, r: np.ndarray, half: np.ndarray) -> None:
        ext = np.abs(r) @ half
        sl = self._range(c - ext, c + ext)
        if sl is None:
            return
        dx, dy, dz = self._deltas(sl, c)
        d2 = 0.0
        for k in range(3):  # local coordinate k = column k of R dotted with the offset
            lk = r[0, k] * dx + r[1, k] * dy + r[2, k] * dz
            qk = np.maximum(np.abs(lk) - half[k], 0.0)
            d2 = d2 + qk * qk
        occ[sl] |= d2 <= self.threshold_m ** 2

    def _sphere(self, occ: np.ndarray, c: np.ndarray, radius: float) -> None:
        sl = self._range(c - radius, c + radius)
        if sl is None:
            return
        dx, dy, dz = self._deltas(sl, c)
        occ[sl] |= dx * dx + dy * dy + dz * dz <= (radius + self.threshold_m) ** 2

    def _cylinder(self, occ: np.ndarray, c: np.ndarray, axis: np.ndarray, radius: float, length: float) -> None:
        ext = np.abs(axis) * length / 2 + radius * np.sqrt(np.clip(1 - axis * axis, 0.0, 1.0))
        sl = self._range(c - ext, c + ext)
        if sl is None:
            return
        dx, dy, dz = self._deltas(sl, c)
        lz = axis[0] * dx + axis[1] * dy + axis[2] * dz
        radial = np.sqrt(np.maximum(dx * dx + dy * dy + dz * dz - lz * lz, 0.0))
        qr = np.maximum(radial - radius, 0.0)
        qz = np.maximum(np.abs(lz) - length / 2, 0.0)
        occ[sl] |= qr * qr + qz * qz <= self.threshold_m ** 2

    def _capsule(self, occ: np.ndarray, p0: np.ndarray, p1: np.ndarray, radius: float) -> None:
        sl = self._range(np.minimum(p0, p1) - radius, np.maximum(p0, p1) + radius)
        if sl is None:
            return
        c = 0.5 * (p0 + p1)
        seg = p1 - p0
        length = float(np.linalg.norm(seg))
        dx, dy, dz = self._deltas(sl, c)
        d2 = dx * dx + dy * dy + dz * dz
        if length > 1e-12:
            u = seg / length
            lz = u[0] * dx + u[1] * dy + u[2] * dz
            t = np.clip(lz, -length / 2, length / 2)
            d2 = d2 - 2 * t * lz + t * t
        occ[sl] |= d2 <= (radius + self.threshold_m) ** 2

    def _obstacle(self, occ: np.ndarray, o: Obstacle) -> None:
        p = o.pose
        c = np.asarray(p[:3], dtype=float)
        if o.type == "sphere":
            self._sphere(occ, c, o.radius)
            return
        r = quat_to_matrix(*p[3:7])
        if o.type == "box":
            self._box(occ, c, r, 0.5 * np.asarray(o.size, dtype=float))
        elif o.type == "cylinder":
            self._cylinder(occ, c, r[:, 2].copy(), o.radius, o.length)
        elif o.type == "capsule":
            half = r[:, 2] * (o.length / 2)
            self._capsule(occ, c - half, c + half, o.radius)
        else:  # parse_obstacle rejects other types; a hand-made Obstacle might not
            raise ShapeError(f"unknown obstacle type {o.type!r}")

    # -- public -----------------------------------------------------------------------------
    def occupancy(self, scene: Scene) -> np.ndarray:
        """(nx, ny, nz) bool occupancy of ``scene`` (obstacles and other arms)."""
        occ = np.zeros(self.shape, dtype=bool)
        for o in scene.obstacles:
            self._obstacle(occ, o)
        if scene.other_arms:
            from ..robot import pose_to_se3

            robot = self.robot
            if self._radii is None:
                self._radii = np.array([s.radius for s in robot.arm_segments])
            for arm in scene.other_arms:
                pts = robot.segment_points(np.asarray(arm.q, dtype=float), pose_to_se3(arm.base_pose), arm_only=True)
                for (p0, p1), rad in zip(pts, self._radii):
                    self._capsule(occ, p0, p1, float(rad))
        return occ

    def cell_centres(self) -> np.ndarray:
        """(nx, ny, nz, 3) centre of every cell [m]."""
        return np.stack(np.meshgrid(*self.centres, indexing="ij"), axis=-1)

    def index_of(self, point: np.ndarray) -> tuple[int, int, int]:
        """Cell index of a point [m] (clipped to the grid)."""
        i = np.floor((np.asarray(point, dtype=float) - self.lower) / self.cell).astype(int)
        i = np.clip(i, 0, np.asarray(self.shape) - 1)
        return int(i[0]), int(i[1]), int(i[2])


def pe_dim(n: int, levels: int) -> int:
    """Width of :func:`positional_encoding` of ``n`` values at ``levels``."""
    return n * (1 + 2 * (levels + 1))


def positional_encoding(x, levels: int):
    """g_joint of paper III-B: ``[x, cos x, sin x, cos 2x, sin 2x, ..., cos 2^l x, sin 2^l x]``.

    ``x``: (..., D) numpy array or torch tensor [rad]; returns the same kind, (..., D (2 l + 3)),
    blocks of D in that order.
    """
    if levels < 0:
        raise ShapeError(f"positional_encoding: levels must be >= 0, got {levels}")
    if not type(x).__module__.startswith("torch"):
        x = np.atleast_1d(np.asarray(x, dtype=float))
        parts = [x]
        for k in range(levels + 1):
            f = float(2 ** k)
            parts += [np.cos(f * x), np.sin(f * x)]
        return np.concatenate(parts, axis=-1)
    import torch

    freqs = (2.0 ** torch.arange(levels + 1, dtype=x.dtype, device=x.device))
    xf = x.unsqueeze(-2) * freqs.unsqueeze(-1)  # (..., L+1, D)
    cs = torch.stack((torch.cos(xf), torch.sin(xf)), dim=-2)  # (..., L+1, 2, D)
    return torch.cat((x, cs.flatten(-3)), dim=-1)
