"""The two-arm scenario of the paper's Fig. 3 (IV-B), without ROS.

Our UR10e (the G-robot) stands at the origin of a 2.2 m x 1.6 m table; the other UR10e (the
P-robot) stands across the table at [1.4, 0, 0] facing us (yaw pi). The P-robot follows a fixed
trajectory from right to left (seen from the G-robot: from -y to +y): its shoulder pan sweeps
from +1.2 to -1.2 rad with the wrist low over the table (tool at z = 0.34 m, 0.64 m from our base
at mid-sweep), so its forearm crosses the region between the arms. The G-robot goes from the
left of the table (tool at [0.55, 0.55, 0.25], pointing down) to the right ([0.55, -0.55, 0.25]):
the straight joint-space path is blocked while the P-robot is in the middle (pan 0.2 ... -0.8),
so it has to wait, or pass over the P-robot.

Start and goal are collision-free against the P-robot at every point of its sweep
(``test_node.py`` checks this).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from ..robot import UR_JOINTS
from ..scene import Obstacle, OtherArm, Scene

__all__ = ["TABLE", "OTHER_BASE_POSE", "G_START", "G_GOAL", "P_RIGHT", "P_LEFT", "OtherArmScript", "scene",
           "min_jerk", "OTHER_PREFIX", "OTHER_TOPIC", "table_json"]

TABLE = Obstacle("box", (0.7, 0.0, -0.031, 0.0, 0.0, 0.0, 1.0), size=(2.2, 1.6, 0.06))
OTHER_BASE_POSE = (1.4, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
OTHER_PREFIX = "other_"
OTHER_TOPIC = "/other_arm/joint_states"
OTHER_JOINTS = tuple(OTHER_PREFIX + n for n in UR_JOINTS)

# G-robot: IK solutions (tool pointing down) nearest [0, -1.57, 1.57, -1.57, -1.57, 0]
G_START = np.array([0.560, -1.208, 1.951, -2.314, -1.571, -1.011])
G_GOAL = np.array([-1.011, -1.208, 1.951, -2.314, -1.571, -2.582])
# P-robot: shoulder pan sweep, the rest fixed (wrist low over the table)
P_RIGHT = np.array([1.2, -1.3, 1.9, -2.2, -1.57, 0.0])
P_LEFT = np.array([-1.2, -1.3, 1.9, -2.2, -1.57, 0.0])


def table_json() -> str:
    return json.dumps(TABLE.to_json())


def scene(other_q: np.ndarray = P_RIGHT) -> Scene:
    return Scene((TABLE,), (OtherArm(OTHER_BASE_POSE, tuple(float(v) for v in other_q)),))


def min_jerk(s: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Minimum-jerk profile on s in [0, 1]: (position, d position / ds)."""
    s = np.clip(np.asarray(s, dtype=float), 0.0, 1.0)
    return 10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 - 60 * s**3 + 30 * s**4


@dataclass(frozen=True)
class OtherArmScript:
    """The P-robot's fixed trajectory: at ``q_from`` until ``t0_s``, a minimum-jerk move to
    ``q_to`` over ``duration_s``, then at rest (``back_and_forth``: and back again, forever)."""

    t0_s: float = 0.0
    duration_s: float = 8.0
    q_from: tuple[float, ...] = tuple(P_RIGHT)
    q_to: tuple[float, ...] = tuple(P_LEFT)
    back_and_forth: bool = False

    def at(self, t_s: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions (6,) [rad] and velocities (6,) [rad/s] at absolute time ``t_s``."""
        a = np.asarray(self.q_from, dtype=float)
        b = np.asarray(self.q_to, dtype=float)
        u = (t_s - self.t0_s) / self.duration_s
        sign = 1.0
        if self.back_and_forth and u > 0:
            k = math.floor(u)
            u = u - k
            if k % 2 == 1:
                a, b = b, a
        if u <= 0:
            return a.copy(), np.zeros(6)
        if u >= 1 and not self.back_and_forth:
            return b.copy(), np.zeros(6)
        s, ds = min_jerk(u)
        return a + float(s) * (b - a), sign * float(ds) * (b - a) / self.duration_s

    @property
    def end_s(self) -> float:
        return self.t0_s + self.duration_s
