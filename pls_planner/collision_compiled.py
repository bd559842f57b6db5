"""The compiled collision backend: the capsule model of :class:`~pls_planner.collision.CollisionWorld`
packed into two flat arrays and checked by the numba kernels of :mod:`pls_planner.collision_kernels`.

The kinematic chain (fixed joint placements and revolute axes), the robot's capsules (joint,
placement, radius, length), the pairs and the margins are read from the robot's pinocchio model
and from the coal world at construction, so any serial revolute arm whose collision geometry is
cylinders or capsules works; nothing of the UR10e is written here.

JIT: the kernels are compiled on first use and cached on disk by numba (``cache=True``): next to
this module in ``__pycache__`` when that directory is writable, else in numba's user-wide cache
(``$NUMBA_CACHE_DIR`` when set, else ``~/.cache/numba``). The first checker built in a process
compiles (or loads) every kernel, so no planning call pays for it.
"""

from __future__ import annotations

import logging
import time
from typing import Sequence

import numpy as np
import pinocchio as pin

from . import collision_kernels as K
from .errors import ConfigError
from .robot import Robot, pose_to_se3
from .scene import Scene

log = logging.getLogger(__name__)

_WARM = False  # every kernel compiled or loaded in this process
EPS_M = 1e-6  # every threshold is raised by this [m]: rounding never turns a collision into free

_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}


def chain_arrays(model: pin.Model) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(parent (J,), q index (J,; -1 for the universe), placement rotations (J, 9) row-major,
    placement translations (J, 3), joint axes (J, 3)) of a pinocchio model of revolute joints.
    Raises :class:`ConfigError` for any other joint type."""
    J = model.njoints
    parent = np.zeros(J, dtype=np.int64)
    qidx = -np.ones(J, dtype=np.int64)
    rot = np.zeros((J, 9))
    trans = np.zeros((J, 3))
    axis = np.zeros((J, 3))
    rot[0] = np.eye(3).ravel()
    for j in range(1, J):
        jm = model.joints[j]
        name = jm.shortname()
        if name in _AXES:
            axis[j] = _AXES[name]
        elif name == "JointModelRevoluteUnaligned":
            a = np.asarray(jm.extract().axis, dtype=float)
            axis[j] = a / np.linalg.norm(a)
        else:
            raise ConfigError(f"collision.backend 'compiled' handles revolute joints only; joint "
                              f"{model.names[j]!r} is {name}; use collision.backend: coal")
        parent[j] = model.parents[j]
        qidx[j] = jm.idx_q
        M = model.jointPlacements[j]
        rot[j] = np.asarray(M.rotation).ravel()
        trans[j] = np.asarray(M.translation)
    return parent, qidx, rot, trans, axis


def _segment_world(M: pin.SE3, length: float) -> tuple[np.ndarray, np.ndarray]:
    half = np.array([0.0, 0.0, length / 2])
    return M.act(-half), M.act(half)


class CompiledChecker:
    """The packed world. ``robot``: the planned arm; ``scene``: its obstacles and other arms;
    ``self_pairs``: robot primitive index pairs checked against each other; ``mounted``:
    primitive indices not checked against static obstacles."""

    def __init__(self, robot: Robot, scene: Scene, *, padding_m: float, other_padding_m: float,
                 self_padding_m: float, self_pairs: Sequence[tuple[int, int]], mounted: Sequence[int],
                 eps_m: float = EPS_M, other_kin: Robot | None = None, segments=None):
        parent, qidx, jrot, jtrans, axis = chain_arrays(robot.model)
        segs = robot.segments if segments is None else segments  # the planned arm's, attached objects included
        S = len(segs)
        seg_j = np.array([s.joint_id for s in segs], dtype=np.int64)
        sp0 = np.array([s.p0 for s in segs]).reshape(S, 3)
        sp1 = np.array([s.p1 for s in segs]).reshape(S, 3)
        sr = np.array([s.radius for s in segs], dtype=float)
        mounted_flag = np.zeros(S, dtype=np.int64)
        mounted_flag[list(mounted)] = 1
        # world capsules: static spheres and capsules, then every other arm's capsules
        caps, static = [], []
        boxes, cyls = [], []
        for ob in scene.obstacles:
            M = pose_to_se3(ob.pose)
            R = np.asarray(M.rotation)
            c = np.asarray(M.translation)
            if ob.type == "box":
                h = np.asarray(ob.size, dtype=float) / 2
                boxes.append(np.concatenate([R.ravel(), c, h, [padding_m, np.linalg.norm(h)]]))
            elif ob.type == "cylinder":
                hl = ob.length / 2
                cyls.append(np.concatenate([R.ravel(), c, [ob.radius, hl, padding_m, np.hypot(ob.radius, hl)]]))
            else:  # sphere (a capsule of zero length) or capsule
                a, b = _segment_world(M, ob.length if ob.type == "capsule" else 0.0)
                caps.append(self._capsule_row(a, b, ob.radius, padding_m))
                static.append(1)
        self.n_static_capsules = len(caps)
        self._arm_rows: list[int] = []
        self._other_kin = (other_kin or robot.copy()) if scene.other_arms else None  # FK of the other arms
        self._other_base = [pose_to_se3(a.base_pose) for a in scene.other_arms]
        for arm in scene.other_arms:
            self._arm_rows.append(len(caps))
            pts = self._other_kin.segment_points(np.asarray(arm.q, dtype=float), pose_to_se3(arm.base_pose),
                                                 arm_only=True)
            for k, s in enumerate(self._other_kin.arm_segments):
                caps.append(self._capsule_row(pts[k, 0], pts[k, 1], s.radius, other_padding_m))
                static.append(0)
        # groups of world capsules with one bounding sphere: each static one alone, each arm as one
        groups = [(k, k + 1) for k in range(self.n_static_capsules)]
        groups += [(a, a + len(self._other_kin.arm_segments)) for a in self._arm_rows]
        self._groups = groups
        caps_arr = np.array(caps, dtype=float).reshape(-1, K.WC_STRIDE)
        gbound = np.array([self._group_bound(caps_arr[a:b]) for a, b in groups], dtype=float).reshape(-1, 4)
        axis_code = np.full(len(parent), 3, dtype=np.int64)
        for j in range(len(parent)):
            for c in range(3):
                if np.allclose(axis[j], np.eye(3)[c]):
                    axis_code[j] = c
        pairs = np.array(list(self_pairs), dtype=np.int64).reshape(-1, 2)
        scal = np.array([self_padding_m, eps_m])
        floats = {"jr": jrot.ravel(), "jt": jtrans.ravel(), "axis": axis.ravel(), "sp0": sp0.ravel(),
                  "sp1": sp1.ravel(), "sr": sr, "wc": np.array(caps, dtype=float).ravel(),
                  "box": np.array(boxes, dtype=float).ravel(), "cyl": np.array(cyls, dtype=float).ravel(),
                  "scal": scal, "lo": robot.lower.astype(float), "hi": robot.upper.astype(float),
                  "gb": gbound.ravel()}
        ints = {"parent": parent, "qidx": qidx, "segj": seg_j, "mounted": mounted_flag,
                "wstatic": np.array(static, dtype=np.int64), "pairs": pairs.ravel(),
                "grp": np.array(groups, dtype=np.int64).ravel(), "axc": axis_code}
        I = np.zeros(K.HEADER, dtype=np.int64)
        I[K.H_J], I[K.H_S], I[K.H_W], I[K.H_B], I[K.H_C], I[K.H_P] = (
            robot.model.njoints, S, len(caps), len(boxes), len(cyls), len(pairs))
        I[K.H_NDOF] = robot.model.nq
        I[K.H_G] = len(groups)
        ipieces, off = [], K.HEADER
        for key, h in (("parent", K.H_PARENT), ("qidx", K.H_QIDX), ("segj", K.H_SEGJ), ("mounted", K.H_MOUNTED),
                       ("wstatic", K.H_WSTATIC), ("pairs", K.H_PAIRS), ("grp", K.H_GRP), ("axc", K.H_AXC)):
            I[h] = off
            ipieces.append(ints[key])
            off += len(ints[key])
        fpieces, foff = [], 0
        self._f_off = {}
        for key, h in (("jr", K.H_JR), ("jt", K.H_JT), ("axis", K.H_AXIS), ("sp0", K.H_SP0), ("sp1", K.H_SP1),
                       ("sr", K.H_SR), ("wc", K.H_WC), ("box", K.H_BOX), ("cyl", K.H_CYL), ("scal", K.H_SCAL),
                       ("lo", K.H_LO), ("hi", K.H_HI), ("gb", K.H_GB)):
            I[h] = foff
            self._f_off[key] = foff
            fpieces.append(np.asarray(floats[key], dtype=float).ravel())
            foff += fpieces[-1].size
        self.I = np.ascontiguousarray(np.concatenate([I] + ipieces).astype(np.int64))
        self.F = np.ascontiguousarray(np.concatenate(fpieces))
        self.ndof = robot.model.nq
        self.n_self_pairs = len(pairs)
        self.other_padding_m = other_padding_m
        global _WARM
        if not _WARM:  # compile (or load from the disk cache) every kernel now, not in the first plan
            t0 = time.perf_counter()
            q = np.zeros(self.ndof)
            self.collides(q)
            self.collisions(np.zeros((2, self.ndof)), True)
            self.motion(q, q + 0.01, 0.05)
            self.skip_vertices(np.zeros((3, self.ndof)), 0.05)
            _WARM = True
            log.info("compiled collision kernels ready in %.2f s", time.perf_counter() - t0)

    @staticmethod
    def _group_bound(rows: np.ndarray) -> np.ndarray:
        """(centre, radius) of a sphere holding the bounding spheres of capsule ``rows``."""
        if len(rows) == 0:
            return np.zeros(4)
        c = rows[:, 8:11].mean(axis=0)
        return np.concatenate([c, [float(np.max(np.linalg.norm(rows[:, 8:11] - c, axis=1) + rows[:, 11]))]])

    @staticmethod
    def _capsule_row(a: np.ndarray, b: np.ndarray, radius: float, margin: float) -> np.ndarray:
        c = (a + b) / 2
        return np.concatenate([a, b, [radius, margin], c, [np.linalg.norm(b - a) / 2 + radius]])

    # -- scene updates --------------------------------------------------------------------
    def place_other(self, index: int, q: np.ndarray) -> None:
        """Move other arm ``index`` to configuration ``q``."""
        pts = self._other_kin.segment_points(np.asarray(q, dtype=float), self._other_base[index], arm_only=True)
        base = self._f_off["wc"] + K.WC_STRIDE * self._arm_rows[index]
        for k, s in enumerate(self._other_kin.arm_segments):
            o = base + K.WC_STRIDE * k
            self.F[o:o + K.WC_STRIDE] = self._capsule_row(pts[k, 0], pts[k, 1], s.radius, self.other_padding_m)
        g = self.n_static_capsules + index
        a, b = self._groups[g]
        rows = self.F[self._f_off["wc"]:self._f_off["wc"] + K.WC_STRIDE * b].reshape(-1, K.WC_STRIDE)[a:b]
        self.F[self._f_off["gb"] + 4 * g:self._f_off["gb"] + 4 * g + 4] = self._group_bound(rows)

    # -- checks ---------------------------------------------------------------------------
    def collides(self, q: np.ndarray) -> bool:
        return bool(K.collides_one(q, self.F, self.I))

    def collisions(self, qs: np.ndarray, stop_at_first: bool = False) -> tuple[np.ndarray, int]:
        """(B, ndof) -> ((B,) collides, states checked)."""
        out = np.zeros(len(qs), dtype=np.bool_)
        n = K.collides_many(np.ascontiguousarray(qs, dtype=float), self.F, self.I, stop_at_first, out)
        return out, int(n)

    def motion(self, q0: np.ndarray, q1: np.ndarray, resolution_rad: float) -> tuple[bool, int]:
        """(edge q0 -> q1 free, states checked)."""
        ok, n = K.motion_check(q0, q1, float(resolution_rad), self.F, self.I)
        return bool(ok), int(n)

    def skip_vertices(self, path: np.ndarray, resolution_rad: float) -> tuple[np.ndarray, int, int]:
        keep, checks, motions = K.skip_vertices_pass(np.ascontiguousarray(path, dtype=float), float(resolution_rad),
                                                     self.F, self.I)
        return keep, int(checks), int(motions)

    def segment_points(self, q: np.ndarray) -> np.ndarray:
        """(S, 2, 3) world segment ends at ``q`` computed by the compiled FK (for tests)."""
        oR, ot, P, T = K._scratch(self.I)
        K.fk_segments(np.asarray(q, dtype=float), self.F, self.I, oR, ot, P, T)
        return P.reshape(-1, 2, 3).copy()
