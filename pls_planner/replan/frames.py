"""The frames a goal pose may be given in, without ROS (and without TF: the transforms are fixed).

- ``base_link`` (with the robot's tf_prefix): the frame the planner works in;
- ``base`` (with the tf_prefix): UR's base frame, the one the teach pendant shows, rotated pi
  about z from ``base_link`` (ur_description's ``base_link-base_fixed_joint``);
- one extra frame (e.g. ``world``) with a fixed transform: the pose of ``base_link`` in that
  frame, as a static transform publisher from that frame to ``base_link`` would state it.

Any other frame, an empty one included, is rejected with a :class:`~pls_planner.errors.FrameError`
naming the accepted frames.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from ..errors import FrameError
from ..robot import pose_to_se3

__all__ = ["GoalFrames", "BASE_TO_BASE_LINK"]

# pose of UR's `base` in `base_link`: a rotation by pi about z
BASE_TO_BASE_LINK = np.diag([-1.0, -1.0, 1.0, 1.0])


class GoalFrames:
    """``tf_prefix``: the robot's; ``extra_frame``/``extra_pose``: the name of one more frame
    and the pose [x, y, z, qx, qy, qz, qw] of ``base_link`` in it ('' / empty: none)."""

    def __init__(self, tf_prefix: str = "", extra_frame: str = "", extra_pose: Sequence[float] = ()):
        self.base_link = f"{tf_prefix}base_link"
        self._to_base_link: dict[str, np.ndarray] = {self.base_link: np.eye(4), f"{tf_prefix}base": BASE_TO_BASE_LINK}
        if not tf_prefix:
            self._to_base_link["base_link"] = np.eye(4)
        name = extra_frame.strip().lstrip("/")
        if name:
            if name in self._to_base_link:
                raise FrameError(f"extra goal frame {name!r} is one of the built-in frames {self.accepted}")
            if len(extra_pose) != 7:
                raise FrameError(f"extra goal frame {name!r}: its pose needs 7 values [x, y, z, qx, qy, qz, qw], "
                                 f"got {len(extra_pose)}")
            base_in_extra = pose_to_se3(tuple(float(v) for v in extra_pose)).homogeneous
            self._to_base_link[name] = np.linalg.inv(base_in_extra)

    @property
    def accepted(self) -> list[str]:
        return sorted(self._to_base_link)

    def to_base_link(self, frame_id: str) -> np.ndarray:
        """(4, 4) transform taking poses in ``frame_id`` to ``base_link``."""
        frame = str(frame_id).lstrip("/")
        m = self._to_base_link.get(frame)
        if m is None:
            raise FrameError(f"goal pose is in frame {frame!r}; accepted frames: {self.accepted} "
                             "(no TF lookup is done; node.goal_frame.extra_name adds one fixed frame)")
        return m

    def pose_in_base_link(self, frame_id: str, pose: np.ndarray) -> np.ndarray:
        return self.to_base_link(frame_id) @ pose
