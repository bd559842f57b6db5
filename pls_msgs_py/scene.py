"""visualization_msgs/MarkerArray <-> the live collision scene (duck-typed, no rclpy).

- :func:`scene_edits`: the markers of an ``~/obstacles`` array -> scene edits in the robot's
  ``base_link`` (CUBE -> box, SPHERE -> sphere, CYLINDER -> cylinder; ADD/MODIFY, DELETE,
  DELETEALL), and the markers refused with their reasons (an unknown type or action, a value that
  is not finite, a non-positive size, an ellipsoid, a zero quaternion, a frame the node does not
  accept); the rest of the array applies;
- :func:`scene_markers`: the static and live obstacles -> a MarkerArray for RViz (``~/scene``).
"""

from __future__ import annotations

import math
from typing import Any, Iterable

import numpy as np
import pinocchio as pin

from pls_planner.errors import PlsError
from pls_planner.replan.live_scene import EditKind, SceneEdit
from pls_planner.robot import pose_to_se3, se3_to_pose
from pls_planner.scene import Obstacle

from .build import as_factory, header

__all__ = ["scene_edits", "scene_markers", "CUBE", "SPHERE", "CYLINDER", "ADD", "DELETE", "DELETEALL"]

CUBE, SPHERE, CYLINDER = 1, 2, 3
ADD, DELETE, DELETEALL = 0, 2, 3  # ADD and MODIFY are the same value
_TYPES = {CUBE: "box", SPHERE: "sphere", CYLINDER: "cylinder"}
_EQUAL_TOL = 1e-6


def _key(m: Any) -> str:
    return f"({str(m.ns)!r}, {int(m.id)})"


def _obstacle(m: Any, to_base_link: np.ndarray) -> Obstacle:
    """One ADD marker -> its obstacle in base_link; raises ValueError with the reason."""
    kind = _TYPES.get(int(m.type))
    if kind is None:
        raise ValueError(f"type {int(m.type)} is not CUBE (1), SPHERE (2) or CYLINDER (3)")
    p, o, sc = m.pose.position, m.pose.orientation, m.scale
    pose = [float(p.x), float(p.y), float(p.z), float(o.x), float(o.y), float(o.z), float(o.w)]
    scale = [float(sc.x), float(sc.y), float(sc.z)]
    if not all(math.isfinite(v) for v in pose + scale):
        raise ValueError(f"pose or scale is not finite: pose {pose}, scale {scale}")
    if min(scale) <= 0:
        raise ValueError(f"scale must be positive, got {scale}")
    qn = math.sqrt(sum(v * v for v in pose[3:]))
    if qn < 1e-9:
        raise ValueError("orientation has zero norm")
    pose[3:] = [v / qn for v in pose[3:]]
    m_frame = np.eye(4)
    m_frame[:3, :3] = to_base_link[:3, :3]
    m_frame[:3, 3] = to_base_link[:3, 3]
    se3 = pose_to_se3(pose)
    local = np.eye(4)
    local[:3, :3], local[:3, 3] = se3.rotation, se3.translation
    in_base = m_frame @ local
    base_pose = tuple(float(v) for v in se3_to_pose(pin.SE3(in_base[:3, :3], in_base[:3, 3])))
    if kind == "box":
        return Obstacle("box", base_pose, size=tuple(scale))
    if abs(scale[0] - scale[1]) > _EQUAL_TOL or (kind == "sphere" and abs(scale[0] - scale[2]) > _EQUAL_TOL):
        raise ValueError(f"scale {scale}: an ellipse or ellipsoid is not supported (x and y{' and z' if kind == 'sphere' else ''} "
                         "must be equal)")
    if kind == "sphere":
        return Obstacle("sphere", base_pose, radius=0.5 * scale[0])
    return Obstacle("cylinder", base_pose, radius=0.5 * scale[0], length=scale[2])


def scene_edits(msg: Any, frames: Any) -> tuple[list[SceneEdit], list[str]]:
    """The markers of ``msg`` (visualization_msgs/MarkerArray) -> (edits, refused markers as
    ``"(ns, id): reason"``). ``frames``: the node's goal frames
    (:class:`pls_planner.replan.goals.GoalFrames`): a marker's ``header.frame_id`` must be one."""
    edits: list[SceneEdit] = []
    errors: list[str] = []
    for m in msg.markers:
        action = int(m.action)
        try:
            if action == DELETEALL:
                edits.append(SceneEdit(EditKind.DELETE_ALL, str(m.ns)))
                continue
            if action == DELETE:
                edits.append(SceneEdit(EditKind.DELETE, str(m.ns), int(m.id)))
                continue
            if action != ADD:
                raise ValueError(f"action {action} is not ADD/MODIFY (0), DELETE (2) or DELETEALL (3)")
            frame = str(m.header.frame_id).lstrip("/")
            try:
                to_base = frames.to_base_link(frame)
            except PlsError:
                raise ValueError(f"frame {frame!r} is not one of the accepted frames {frames.accepted}") from None
            edits.append(SceneEdit(EditKind.ADD, str(m.ns), int(m.id), _obstacle(m, to_base)))
        except ValueError as exc:
            errors.append(f"{_key(m)}: {exc}")
    return edits, errors


_COLORS = {"static": (0.6, 0.6, 0.6, 0.5), "live": (0.9, 0.5, 0.1, 0.6)}


def scene_markers(factory: Any, frame_id: str, static: Iterable[Obstacle], live: dict[tuple[str, int], Obstacle],
                  stamp_s: float = 0.0) -> Any:
    """A MarkerArray of the scene in ``frame_id`` (the robot's base_link): a DELETEALL first,
    then the static obstacles (ns ``static``) and the live ones (ns ``live/<their ns>``, their id);
    capsules are drawn as cylinders of their segment length plus one diameter."""
    f = as_factory(factory)
    hdr = header(f, frame_id, stamp_s)
    out = [f("visualization_msgs/msg/Marker", header=hdr, action=DELETEALL)]
    items = [("static", k, ob) for k, ob in enumerate(static)]
    items += [(f"live/{ns}", i, ob) for (ns, i), ob in live.items()]
    for ns, i, ob in items:
        x, y, z, qx, qy, qz, qw = (float(v) for v in ob.pose)
        if ob.type == "box":
            mtype, scale = CUBE, ob.size
        elif ob.type == "sphere":
            mtype, scale = SPHERE, (2 * ob.radius,) * 3
        else:
            extra = 2 * ob.radius if ob.type == "capsule" else 0.0
            mtype, scale = CYLINDER, (2 * ob.radius, 2 * ob.radius, ob.length + extra)
        r, g, b, a = _COLORS["static" if ns == "static" else "live"]
        pose = f("geometry_msgs/msg/Pose", position=f("geometry_msgs/msg/Point", x=x, y=y, z=z),
                 orientation=f("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw))
        out.append(f("visualization_msgs/msg/Marker", header=hdr, ns=ns, id=int(i), type=mtype, action=ADD, pose=pose,
                     scale=f("geometry_msgs/msg/Vector3", x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
                     color=f("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=a)))
    return f("visualization_msgs/msg/MarkerArray", markers=out)
