"""The planned arm's :class:`~pls_planner.robot.Robot` from its configuration.

:func:`load_robot` is where a Robot is made from ``robot.urdf_path`` (or a description's text),
``robot.tf_prefix`` and ``robot.attached_objects``
(besides :meth:`Robot.copy`). A Robot is not thread-safe (one pinocchio Data per instance): each
call returns a new one; :class:`pls_planner.Planner` keeps one and hands it on.
"""

from __future__ import annotations

from .config import RobotConfig
from .robot import Robot
from .scene import parse_attached

__all__ = ["load_robot"]


def load_robot(cfg: RobotConfig | None = None, urdf_xml: str | None = None) -> Robot:
    """A new Robot for ``cfg`` (None: the shipped UR10e, no prefix): its URDF (or ``urdf_xml``,
    the text of /robot_description), tf_prefix and attached objects. Raises ModelFileError when
    the URDF is missing or not a 6-joint arm, ConfigError on a bad attached object."""
    cfg = cfg or RobotConfig()
    attached = [parse_attached(f"robot.attached_objects[{i}]", text)
                for i, text in enumerate(cfg.attached_objects) if text.strip()]
    return Robot(cfg.urdf_path or None, cfg.tf_prefix, urdf_xml=urdf_xml, attached=attached)
