"""The UR10e: URDF -> pinocchio model, joint limits, FK of any frame, collision segments.

Paper III-A: a UR10e with every joint in [-2pi, 2pi]. The shipped ``urdf/ur10e.urdf`` is made by
``scripts/make_urdf.py`` from the nominal DH parameters.
"""

from __future__ import annotations

import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from .config import share_dir
from .errors import JointLimitError, ModelFileError, NonFiniteError, ShapeError, UnknownJointError

log = logging.getLogger(__name__)

UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
             "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
NDOF = 6


def default_urdf_path() -> Path:
    return share_dir() / "urdf" / "ur10e.urdf"


def prefixed_urdf(xml_text: str, tf_prefix: str) -> str:
    """Return the URDF with ``tf_prefix`` put before every link and joint name."""
    if not tf_prefix:
        return xml_text
    root = ET.fromstring(xml_text)
    for tag in ("link", "joint"):
        for el in root.iter(tag):
            if el.get("name") is not None and el in list(root):
                el.set("name", tf_prefix + el.get("name"))
    for joint in root.iter("joint"):
        for child in ("parent", "child"):
            el = joint.find(child)
            if el is not None:
                el.set("link", tf_prefix + el.get("link"))
    return ET.tostring(root, encoding="unicode")


@dataclass(frozen=True)
class Segment:
    """One collision primitive: a cylinder in the URDF, checked as a capsule.

    ``p0``, ``p1``: (3,) segment ends in the parent joint frame [m]; ``radius`` [m].
    """

    name: str
    link: str
    joint_id: int  # pinocchio joint the link hangs from (0: universe)
    placement: pin.SE3  # cylinder frame in the joint frame; its z axis runs along the segment
    radius: float
    length: float

    @property
    def p0(self) -> np.ndarray:
        return self.placement.act(np.array([0.0, 0.0, -self.length / 2]))

    @property
    def p1(self) -> np.ndarray:
        return self.placement.act(np.array([0.0, 0.0, self.length / 2]))


class Robot:
    """A 6-DoF arm loaded with pinocchio. Joint order: the URDF's chain order.

    ``robot.lower``, ``robot.upper``: (6,) position limits [rad]; ``robot.velocity_limits``: (6,)
    [rad/s]. Not thread-safe (one pinocchio Data per instance): give each thread its own copy.
    """

    def __init__(self, urdf_path: str | Path | None = None, tf_prefix: str = ""):
        path = Path(urdf_path) if urdf_path else default_urdf_path()
        if not path.is_file():
            raise ModelFileError(f"URDF not found: {path}")
        try:
            xml = prefixed_urdf(path.read_text(), tf_prefix)
            self.model = pin.buildModelFromXML(xml)
            self.collision_model = pin.buildGeomFromUrdfString(self.model, xml, pin.GeometryType.COLLISION)
        except (ET.ParseError, ValueError, RuntimeError) as exc:
            raise ModelFileError(f"cannot load URDF {path}: {exc}") from exc
        if self.model.nq != NDOF:
            raise ModelFileError(f"{path}: expected a {NDOF}-joint arm, got nq={self.model.nq}")
        self.urdf_path = path
        self.urdf_xml = xml
        self.tf_prefix = tf_prefix
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        self.velocity_limits = np.array(self.model.velocityLimit, dtype=float)
        self._lo_tol = self.lower - 1e-9
        self._hi_tol = self.upper + 1e-9
        self.base_frame = tf_prefix + "base_link"
        self.segments = self._segments()

    def copy(self) -> "Robot":
        return Robot(self.urdf_path, self.tf_prefix)

    def _segments(self) -> tuple[Segment, ...]:
        out = []
        for g in self.collision_model.geometryObjects:
            geom = g.geometry
            if not hasattr(geom, "halfLength"):
                raise ModelFileError(f"{self.urdf_path}: collision geometry {g.name} is not a cylinder")
            link = self.model.frames[g.parentFrame].name
            out.append(Segment(g.name, link, int(g.parentJoint), pin.SE3(g.placement),
                               float(geom.radius), float(2 * geom.halfLength)))
        return tuple(out)

    # -- inputs ---------------------------------------------------------------------------
    def check_q(self, q: Sequence[float] | np.ndarray, what: str = "q") -> np.ndarray:
        """Validate one configuration: (6,) finite, within limits. Returns a float64 copy."""
        arr = np.asarray(q, dtype=float)
        if arr.shape != (NDOF,):
            raise ShapeError(f"{what}: expected {NDOF} joint positions, got shape {arr.shape}")
        if not np.all(np.isfinite(arr)):
            raise NonFiniteError(f"{what}: joint positions must be finite, got {arr.tolist()}")
        bad = np.flatnonzero((arr < self.lower - 1e-9) | (arr > self.upper + 1e-9))
        if bad.size:
            j = int(bad[0])
            raise JointLimitError(f"{what}: {self.joint_names[j]} = {arr[j]:.4f} rad is outside "
                                  f"[{self.lower[j]:.4f}, {self.upper[j]:.4f}]")
        return arr.copy()

    def within_limits(self, q: np.ndarray) -> bool:
        """True when every joint of ``q`` (..., 6) lies within the position limits."""
        return not ((q < self._lo_tol).any() or (q > self._hi_tol).any())

    def joint_indices(self, names: Sequence[str], strict: bool = False) -> np.ndarray:
        """Index into ``names`` of each robot joint (6,). Names not ours are ignored unless
        ``strict``. Raises :class:`UnknownJointError` when one of our joints is missing."""
        lookup = {n: i for i, n in enumerate(names)}
        if strict:
            extra = sorted(set(names) - set(self.joint_names))
            if extra:
                raise UnknownJointError(f"unknown joint name(s) {extra}; expected {list(self.joint_names)}")
        missing = [n for n in self.joint_names if n not in lookup]
        if missing:
            raise UnknownJointError(f"missing joint(s) {missing} in {list(names)}")
        return np.array([lookup[n] for n in self.joint_names], dtype=int)

    # -- kinematics -----------------------------------------------------------------------
    def frame_id(self, frame: str) -> int:
        name = frame if self.model.existFrame(frame) else self.tf_prefix + frame
        if not self.model.existFrame(name):
            raise ValueError(f"unknown frame {frame!r}; frames: {[f.name for f in self.model.frames]}")
        return self.model.getFrameId(name)

    def fk(self, q: np.ndarray, frame: str = "tool0") -> np.ndarray:
        """Pose of ``frame`` in the base frame at ``q`` (6,): a (4, 4) homogeneous matrix [m]."""
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return self.data.oMf[fid].homogeneous.copy()

    def fk_batch(self, qs: np.ndarray, frame: str = "tool0") -> np.ndarray:
        """(B, 6) -> (B, 4, 4) poses of ``frame``."""
        qs = np.asarray(qs, dtype=float).reshape(-1, NDOF)
        fid = self.frame_id(frame)
        out = np.empty((len(qs), 4, 4))
        for i, q in enumerate(qs):
            pin.forwardKinematics(self.model, self.data, q)
            out[i] = pin.updateFramePlacement(self.model, self.data, fid).homogeneous
        return out

    def link_poses(self, q: np.ndarray) -> list[pin.SE3]:
        """Placement of every joint frame (index = pinocchio joint id) at ``q``."""
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        return [pin.SE3(m) for m in self.data.oMi]

    def segment_points(self, q: np.ndarray, base_pose: pin.SE3 | None = None) -> np.ndarray:
        """World coordinates of every collision segment at ``q``: (S, 2, 3) [m]."""
        poses = self.link_poses(q)
        base = base_pose if base_pose is not None else pin.SE3.Identity()
        out = np.empty((len(self.segments), 2, 3))
        for k, s in enumerate(self.segments):
            m = base * poses[s.joint_id]
            out[k, 0] = m.act(s.p0)
            out[k, 1] = m.act(s.p1)
        return out


def pose_to_se3(pose: Sequence[float]) -> pin.SE3:
    """[x, y, z, qx, qy, qz, qw] -> pinocchio SE3 (quaternion normalized)."""
    p = np.asarray(pose, dtype=float)
    if p.shape != (7,):
        raise ShapeError(f"pose: expected [x, y, z, qx, qy, qz, qw], got shape {p.shape}")
    if not np.all(np.isfinite(p)):
        raise NonFiniteError(f"pose must be finite, got {p.tolist()}")
    quat = p[3:]
    norm = np.linalg.norm(quat)
    if norm < 1e-9:
        raise ValueError("pose: quaternion has zero norm")
    x, y, z, w = quat / norm
    return pin.SE3(pin.Quaternion(w, x, y, z).toRotationMatrix(), p[:3].copy())


def se3_to_pose(m: pin.SE3) -> list[float]:
    q = pin.Quaternion(m.rotation)
    return [*map(float, m.translation), float(q.x), float(q.y), float(q.z), float(q.w)]


def wrap_near(q: np.ndarray, reference: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Shift each joint of ``q`` by a multiple of 2pi to lie nearest ``reference`` within limits."""
    two_pi = 2 * np.pi
    out = np.asarray(q, dtype=float).copy()
    for j in range(len(out)):
        k = np.round((reference[j] - out[j]) / two_pi)
        best = None
        for kk in (k - 1, k, k + 1):
            v = out[j] + kk * two_pi
            if lower[j] - 1e-9 <= v <= upper[j] + 1e-9 and (best is None or abs(v - reference[j]) < abs(best - reference[j])):
                best = v
        if best is not None:
            out[j] = best
    return out
