"""``visualization_msgs/MarkerArray`` -> objects attached to the arm (duck-typed).

Each marker is one object, keyed by (ns, id): CUBE (edge lengths ``scale``), SPHERE (diameter
``scale.x``) or CYLINDER (diameter ``scale.x``, height ``scale.z``), ``pose`` in the frame of the
link it is fixed on (``header.frame_id``: tool0, a gripper link...). ADD (= MODIFY) adds or
replaces, DELETE removes, DELETEALL clears. A bad marker is refused with its reason; the rest of
the array applies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from pls_planner.robot import AttachedObject
from pls_planner.scene import Obstacle

__all__ = ["AttachedMarkers"]

CUBE, SPHERE, CYLINDER = 1, 2, 3
ADD, DELETE, DELETEALL = 0, 2, 3
_TYPES = {CUBE: "box", SPHERE: "sphere", CYLINDER: "cylinder"}


@dataclass
class AttachedMarkers:
    """The attached objects received so far, by (ns, id)."""

    objects: dict[tuple[str, int], AttachedObject] = field(default_factory=dict)

    def apply(self, msg: Any) -> list[str]:
        """Apply one MarkerArray; returns the reasons of the markers refused."""
        refused = []
        for m in msg.markers:
            key = (str(m.ns), int(m.id))
            action = int(m.action)
            if action == DELETEALL:
                self.objects.clear()
            elif action == DELETE:
                self.objects.pop(key, None)
            elif action == ADD:
                try:
                    self.objects[key] = self._object(m, key)
                except ValueError as exc:
                    refused.append(f"marker {key[0]}/{key[1]}: {exc}")
            else:
                refused.append(f"marker {key[0]}/{key[1]}: unknown action {action}")
        return refused

    @staticmethod
    def _object(m: Any, key: tuple[str, int]) -> AttachedObject:
        kind = _TYPES.get(int(m.type))
        if kind is None:
            raise ValueError(f"type {int(m.type)} is not CUBE, SPHERE or CYLINDER")
        link = str(m.header.frame_id)
        if not link:
            raise ValueError("header.frame_id (the link it is fixed on) is empty")
        p, o, s = m.pose.position, m.pose.orientation, m.scale
        pose = (float(p.x), float(p.y), float(p.z), float(o.x), float(o.y), float(o.z), float(o.w))
        scale = (float(s.x), float(s.y), float(s.z))
        if not all(math.isfinite(v) for v in pose + scale):
            raise ValueError("pose and scale must be finite")
        if math.sqrt(sum(v * v for v in pose[3:])) < 1e-9:
            raise ValueError("orientation has zero norm")
        name = f"{key[0]}_{key[1]}" if key[0] else f"marker_{key[1]}"
        if kind == "box":
            if min(scale) <= 0:
                raise ValueError(f"scale must be positive, got {list(scale)}")
            return AttachedObject(name, link, Obstacle("box", pose, size=scale))
        if kind == "sphere":
            if scale[0] <= 0:
                raise ValueError(f"scale.x (the diameter) must be positive, got {scale[0]}")
            return AttachedObject(name, link, Obstacle("sphere", pose, radius=0.5 * max(scale)))
        if max(scale[:2]) <= 0 or scale[2] <= 0:
            raise ValueError(f"scale.x (diameter) and scale.z (height) must be positive, got {list(scale)}")
        return AttachedObject(name, link, Obstacle("cylinder", pose, radius=0.5 * max(scale[:2]), length=scale[2]))
