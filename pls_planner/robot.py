"""The UR10e: URDF -> pinocchio model, joint limits, FK of any frame, collision capsules.

Paper III-A: a UR10e with every joint in [-2pi, 2pi]. The shipped ``urdf/ur10e.urdf`` is made by
``scripts/make_urdf.py`` from the nominal DH parameters.

Any URDF of a 6-joint arm loads, from a file or as text (``/robot_description``): its collision
elements may be meshes (STL, OBJ, DAE: read by pinocchio through coal/assimp), boxes, spheres or
cylinders, on any link, including the links after tool0 (a gripper). Joints beyond the six arm
joints (gripper fingers) are locked at their neutral position. Every collision element is covered
by one fitted capsule (:mod:`pls_planner.capsule_fit`): :attr:`Robot.segments`, what the planner
checks. Attached tools or payloads (:class:`AttachedObject`) add capsules of their own.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np
import pinocchio as pin

from .capsule_fit import fit_geometry
from .config import share_dir
from .errors import ConfigError, JointLimitError, ModelFileError, NonFiniteError, ProblemError, ShapeError, UnknownJointError
from .scene import Obstacle, parse_obstacle

log = logging.getLogger(__name__)

UR_JOINTS = ("shoulder_pan_joint", "shoulder_lift_joint", "elbow_joint",
             "wrist_1_joint", "wrist_2_joint", "wrist_3_joint")
NDOF = 6


def default_urdf_path() -> Path:
    return share_dir() / "urdf" / "ur10e.urdf"


def prefixed_urdf(xml_text: str, tf_prefix: str) -> str:
    """Return the URDF with ``tf_prefix`` put before every link and joint name (unchanged when
    its joints carry the prefix already, as a prefixed /robot_description does)."""
    if not tf_prefix:
        return xml_text
    root = ET.fromstring(xml_text)
    joints = [el.get("name") or "" for el in root.iter("joint") if el in list(root)]
    if joints and any(j.startswith(tf_prefix) for j in joints) and all(
            j.startswith(tf_prefix) for j in joints if j.endswith(UR_JOINTS)):
        return xml_text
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
    """One collision capsule: a segment and a radius, fixed on a joint.

    ``placement``: the capsule frame in the joint frame, its z axis along the segment, its origin
    at the segment's middle; ``length``: the segment's length, ``radius`` [m]; ``p0``, ``p1``:
    (3,) segment ends in the joint frame [m]. ``source``: "urdf" (it covers a collision element
    of the URDF) or "attached" (an :class:`AttachedObject`); ``kind``: the shape it covers
    (cylinder, capsule, sphere, box, mesh); ``geometry``: the index of that element in
    :attr:`Robot.collision_model` (-1 for an attached object).
    """

    name: str
    link: str
    joint_id: int  # pinocchio joint the link hangs from (0: universe)
    placement: pin.SE3  # capsule frame in the joint frame; its z axis runs along the segment
    radius: float
    length: float
    source: str = "urdf"
    kind: str = "cylinder"
    geometry: int = -1

    @property
    def p0(self) -> np.ndarray:
        return self.placement.act(np.array([0.0, 0.0, -self.length / 2]))

    @property
    def p1(self) -> np.ndarray:
        return self.placement.act(np.array([0.0, 0.0, self.length / 2]))


@dataclass(frozen=True)
class AttachedObject:
    """A tool or payload fixed on a link of the arm: ``shape`` (an :class:`Obstacle`: box,
    sphere, cylinder or capsule) with its pose in the frame of ``link`` (tool0, a gripper link...)."""

    name: str
    link: str
    shape: Obstacle

    def to_json(self) -> dict:
        return {"name": self.name, "link": self.link, **self.shape.to_json()}


def parse_attached(where: str, text_or_dict) -> AttachedObject:
    """One attached object from its JSON text (or dict): ``{"name": "gripper_box", "link":
    "tool0", "type": "box", "size": [sx, sy, sz], "pose": [x, y, z, qx, qy, qz, qw]}`` (the
    obstacle format of :mod:`pls_planner.scene`, pose in the link's frame). Raises ConfigError."""
    try:
        d = json.loads(text_or_dict) if isinstance(text_or_dict, str) else text_or_dict
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not JSON: {exc}") from exc
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a JSON object")
    link = d.get("link")
    if not isinstance(link, str) or not link:
        raise ConfigError(f"{where}.link: expected a link name, got {link!r}")
    try:
        shape = parse_obstacle("attached", where, d)
    except ProblemError as exc:
        raise ConfigError(str(exc)) from exc
    name = d.get("name", "")
    return AttachedObject(str(name) if name else f"attached_{shape.type}", link, shape)


def _sha256(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()


def _package_dirs(urdf_dir: Path | None, extra: Sequence[str]) -> list[str]:
    """Where ``package://name/...`` and relative mesh paths are looked up: the URDF's folder
    and its parent, ``extra``, then every share folder of AMENT_PREFIX_PATH and ROS_PACKAGE_PATH."""
    dirs = [str(p) for p in extra]
    if urdf_dir is not None:
        dirs += [str(urdf_dir), str(urdf_dir.parent)]
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(str(Path(prefix) / "share"))
    dirs += [p for p in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if p]
    return [d for d in dict.fromkeys(dirs) if Path(d).is_dir()]


class Robot:
    """A 6-DoF arm loaded with pinocchio. Joint order: the URDF's chain order.

    ``urdf_path``: a URDF file (None: the shipped UR10e); ``urdf_xml``: the URDF as text instead
    (as robot_state_publisher publishes it on /robot_description; mesh paths are then looked up in
    ``package_dirs`` and the ROS share folders); ``attached``: tools or payloads on its links.

    ``robot.lower``, ``robot.upper``: (6,) position limits [rad]; ``robot.velocity_limits``: (6,)
    [rad/s]; ``robot.collision_model``: the URDF's collision geometry (pinocchio GeometryModel,
    meshes as coal BVH models); ``robot.segments``: the capsules the planner checks, one per
    collision element, then one per attached object; ``robot.arm_segments``: the URDF's alone.
    Not thread-safe (one pinocchio Data per instance): give each thread its own :meth:`copy`.
    """

    def __init__(self, urdf_path: str | Path | None = None, tf_prefix: str = "", *, urdf_xml: str | None = None,
                 attached: Sequence[AttachedObject] = (), package_dirs: Sequence[str] = ()):
        if urdf_xml is None:
            path = Path(urdf_path) if urdf_path else default_urdf_path()
            if not path.is_file():
                raise ModelFileError(f"URDF not found: {path}")
            data = path.read_bytes()
            raw, digest = data.decode(), hashlib.sha256(data).hexdigest()
            where, urdf_dir = str(path), path.resolve().parent
        else:
            raw, digest = urdf_xml, _sha256(urdf_xml)
            path = Path(urdf_path) if urdf_path else None
            where, urdf_dir = (str(path) if path else "robot_description"), (path.resolve().parent if path else None)
        try:
            xml = prefixed_urdf(raw, tf_prefix)
            full = pin.buildModelFromXML(xml)
            dirs = _package_dirs(urdf_dir, package_dirs)
            geom = pin.buildGeomFromUrdfString(full, xml, pin.GeometryType.COLLISION, package_dirs=dirs)
        except (ET.ParseError, ValueError, RuntimeError) as exc:
            raise ModelFileError(f"cannot load URDF {where}: {exc}") from exc
        self.model, self.collision_model = self._arm_only(full, geom, tf_prefix, where)
        self.urdf_path = path
        self.urdf_xml = xml
        self.urdf_sha256 = digest
        self._raw_xml = raw
        self._package_dirs = tuple(package_dirs)
        self.tf_prefix = tf_prefix
        self.data = self.model.createData()
        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self.lower = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper = np.array(self.model.upperPositionLimit, dtype=float)
        self.velocity_limits = np.array(self.model.velocityLimit, dtype=float)
        self._lo_tol = self.lower - 1e-9
        self._hi_tol = self.upper + 1e-9
        self.base_frame = tf_prefix + "base_link"
        self.arm_segments = self._urdf_segments(where)
        self.attached: tuple[AttachedObject, ...] = ()
        self.segments = self.arm_segments
        self.set_attached(attached)

    @staticmethod
    def _arm_only(full: pin.Model, geom: pin.GeometryModel, tf_prefix: str, where: str):
        """The model with only the arm's 6 joints moving: with more joints (a gripper's fingers)
        the six UR joints are kept and the others locked at their neutral position."""
        if full.nq == NDOF:
            return full, geom
        arm = [tf_prefix + j for j in UR_JOINTS]
        if not all(full.existJointName(j) for j in arm):
            raise ModelFileError(f"{where}: expected a {NDOF}-joint arm (or the UR joints {list(UR_JOINTS)} "
                                 f"among more), got nq={full.nq}")
        lock = [full.getJointId(n) for n in full.names[1:] if n not in arm]
        q_ref = pin.neutral(full)
        q_ref = np.clip(q_ref, full.lowerPositionLimit, full.upperPositionLimit)
        model, reduced = pin.buildReducedModel(full, geom, lock, q_ref)
        if model.nq != NDOF:
            raise ModelFileError(f"{where}: after locking the joints beyond the arm, nq={model.nq} (expected {NDOF})")
        return model, reduced

    def copy(self) -> "Robot":
        """The same robot (shared model and capsules) with its own pinocchio Data."""
        r = object.__new__(Robot)
        r.__dict__.update(self.__dict__)
        r.data = self.model.createData()
        return r

    def _urdf_segments(self, where: str) -> tuple[Segment, ...]:
        out = []
        for k, g in enumerate(self.collision_model.geometryObjects):
            cap = fit_geometry(g.geometry, f"{where}: collision geometry {g.name}")
            link = self.model.frames[g.parentFrame].name
            out.append(Segment(g.name, link, int(g.parentJoint), pin.SE3(g.placement) * cap.placement,
                               cap.radius, cap.length, "urdf", cap.kind, k))
        return tuple(out)

    def attached_segment(self, obj: AttachedObject) -> Segment:
        """The capsule covering attached object ``obj``. Raises ConfigError for an unknown link."""
        from .collision import obstacle_geometry

        link = obj.link if self.model.existFrame(obj.link) else self.tf_prefix + obj.link
        if not self.model.existFrame(link):
            raise ConfigError(f"attached object {obj.name!r}: unknown link {obj.link!r}")
        frame = self.model.frames[self.model.getFrameId(link)]
        cap = fit_geometry(obstacle_geometry(obj.shape), f"attached object {obj.name!r}")
        placement = pin.SE3(frame.placement) * pose_to_se3(obj.shape.pose) * cap.placement
        return Segment(f"attached_{obj.name}", link, int(frame.parentJoint), placement, cap.radius, cap.length,
                       "attached", obj.shape.type, -1)

    def set_attached(self, attached: Sequence[AttachedObject]) -> None:
        """Replace the attached objects: :attr:`segments` becomes the URDF's capsules then one per
        object (worlds built before keep the capsules they were built with). Raises ConfigError."""
        objs = tuple(attached)
        names = [o.name for o in objs]
        if len(set(names)) != len(names):
            raise ConfigError(f"attached objects: names must be unique, got {names}")
        extra = tuple(self.attached_segment(o) for o in objs)
        self.attached = objs
        self.segments = self.arm_segments + extra

    @property
    def geometry_key(self) -> tuple:
        """Identifies the checked geometry (URDF and capsules), for caches."""
        return (self.urdf_sha256, self.tf_prefix,
                tuple((s.joint_id, s.radius, s.length, tuple(np.round(s.placement.homogeneous.ravel(), 12)))
                      for s in self.segments))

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

    def segment_points(self, q: np.ndarray, base_pose: pin.SE3 | None = None, arm_only: bool = False) -> np.ndarray:
        """World coordinates of every collision segment at ``q``: (S, 2, 3) [m]; ``arm_only``:
        of :attr:`arm_segments` alone (the URDF's, no attached objects)."""
        poses = self.link_poses(q)
        base = base_pose if base_pose is not None else pin.SE3.Identity()
        segs = self.arm_segments if arm_only else self.segments
        out = np.empty((len(segs), 2, 3))
        for k, s in enumerate(segs):
            m = base * poses[s.joint_id]
            out[k, 0] = m.act(s.p0)
            out[k, 1] = m.act(s.p1)
        return out


def robot_from_config(rc, urdf_xml: str | None = None) -> Robot:
    """The robot of a :class:`~pls_planner.config.RobotConfig`: its URDF (or ``urdf_xml``, the
    text of /robot_description), tf_prefix and attached objects. Raises ModelFileError or
    ConfigError."""
    attached = [parse_attached(f"robot.attached_objects[{i}]", text)
                for i, text in enumerate(rc.attached_objects) if text.strip()]
    return Robot(rc.urdf_path or None, rc.tf_prefix, urdf_xml=urdf_xml, attached=attached)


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
