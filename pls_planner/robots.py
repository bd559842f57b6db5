"""The planned arm's :class:`~pls_planner.robot.Robot` from its configuration.

:func:`load_robot` is where a Robot is made from ``robot.urdf_path`` and ``robot.tf_prefix``
(besides :meth:`Robot.copy`). A Robot is not thread-safe (one pinocchio Data per instance): each
call returns a new one; :class:`pls_planner.Planner` keeps one and hands it on.
"""

from __future__ import annotations

from .config import RobotConfig
from .robot import Robot

__all__ = ["load_robot"]


def load_robot(cfg: RobotConfig | None = None) -> Robot:
    """A new Robot for ``cfg`` (None: the shipped UR10e, no prefix). Raises ModelFileError when
    the URDF is missing or not a 6-joint arm."""
    cfg = cfg or RobotConfig()
    return Robot(cfg.urdf_path or None, cfg.tf_prefix)
