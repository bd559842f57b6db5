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

from ..robot import UR_JOINTS, Robot, pose_to_se3
from ..robots import load_robot
from ..scene import Obstacle, OtherArm, Scene

__all__ = ["TABLE", "OTHER_BASE_POSE", "G_START", "G_GOAL", "P_RIGHT", "P_LEFT", "OtherArmScript", "scene",
           "min_jerk", "OTHER_PREFIX", "OTHER_TOPIC", "table_json", "TwoArmScenario", "random_scenario"]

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


@dataclass(frozen=True)
class TwoArmScenario:
    """A randomized variant of the scenario (``pls bench two-arm``): our ``start`` and ``goal``
    (6,) [rad], the other arm's ``script`` (times relative to the run's start) and when the goal
    is given, ``goal_at_s``. ``tries``: candidates drawn before this one was kept."""

    seed: int
    start: np.ndarray
    goal: np.ndarray
    script: OtherArmScript
    goal_at_s: float
    tries: int

    def describe(self) -> dict:
        return {"seed": self.seed, "start": [round(float(v), 4) for v in self.start],
                "goal": [round(float(v), 4) for v in self.goal],
                "other_from": [round(float(v), 4) for v in self.script.q_from],
                "other_to": [round(float(v), 4) for v in self.script.q_to],
                "other_t0_s": round(self.script.t0_s, 3), "other_duration_s": round(self.script.duration_s, 3),
                "goal_at_s": self.goal_at_s}


def _tool_down(rng: np.random.Generator, pan: float) -> np.ndarray:
    """A configuration like the demo's: tool pointing down (lift + elbow + wrist 1 = -pi/2,
    wrist 2 = -pi/2), shoulder pan ``pan``, the tool's yaw near the demo's."""
    lift = rng.uniform(-1.6, -0.9)
    elbow = rng.uniform(1.3, 2.3)
    return np.array([pan, lift, elbow, -math.pi / 2 - lift - elbow, -math.pi / 2,
                     pan - math.pi / 2 + rng.uniform(-0.5, 0.5)])


def random_scenario(seed: int, robot: Robot | None = None, *, min_clearance_m: float = 0.06,
                    min_tool_distance_m: float = 0.6, goal_at_s: float = 0.5, sweep_samples: int = 25,
                    trajectory_cfg=None, react_s: float = 0.1, max_tries: int = 5000) -> TwoArmScenario:
    """A seeded two-arm scenario like the demo's, varied:

    - our start and goal: tool pointing down over the table between the arms, on opposite
      sides of the line between the bases (|y| 0.25-0.75 m, x 0.3-0.85 m, z 0.12-0.5 m), at
      least ``min_tool_distance_m`` apart; each at least ``min_clearance_m`` from the table and
      from the other arm at every one of ``sweep_samples`` points of its sweep (the goal stays
      reachable wherever the other arm is);
    - the other arm's sweep: shoulder pan from +-(0.9-1.4) to -+(0.9-1.4) rad (either direction),
      shoulder lift, elbow and wrist 1 varied (its forearm stays above the table), a
      minimum-jerk move of 5-10 s, starting 3 s before to 1 s after the goal is given;
    - kept only when the straight joint-space motion from start to goal, time-parameterized
      (``trajectory_cfg``) and started ``react_s`` after the goal is given, hits the other arm
      on its way (no padding), so the run has to wait, detour or pass over it.

    Raises RuntimeError when ``max_tries`` candidates give no scenario (not expected)."""
    from ..collision import CollisionWorld
    from ..config import CollisionConfig, TrajectoryConfig
    from ..trajectory import time_parameterize

    robot = robot or load_robot()
    tcfg = trajectory_cfg or TrajectoryConfig()
    rng = np.random.default_rng(seed)
    base = pose_to_se3(OTHER_BASE_POSE)
    world = CollisionWorld(robot, scene(P_RIGHT), CollisionConfig(padding_m=0.0, backend="coal"))
    for k in range(1, max_tries + 1):
        direction = rng.choice([-1.0, 1.0])
        q_from = np.array([direction * rng.uniform(0.9, 1.4), rng.uniform(-1.45, -1.1), rng.uniform(1.6, 2.2),
                           rng.uniform(-2.4, -2.0), -1.57, 0.0])
        q_to = q_from.copy()
        q_to[0] = -direction * rng.uniform(0.9, 1.4)
        pts = robot.segment_points(q_from, base)[2:]  # the forearm and wrist above the table
        radii = np.array([sg.radius for sg in robot.segments])[2:]
        if float(np.min(pts[..., 2] - radii[:, None])) < 0.05:
            continue
        side = rng.choice([-1.0, 1.0])
        start = _tool_down(rng, side * rng.uniform(0.3, 1.1))
        goal = _tool_down(rng, -side * rng.uniform(0.3, 1.1))
        p_s, p_g = robot.fk(start)[:3, 3], robot.fk(goal)[:3, 3]
        if not all(0.3 <= p[0] <= 0.85 and 0.25 <= abs(p[1]) <= 0.75 and 0.12 <= p[2] <= 0.5 for p in (p_s, p_g)):
            continue
        if np.sign(p_s[1]) == np.sign(p_g[1]) or np.linalg.norm(p_s - p_g) < min_tool_distance_m:
            continue
        ok = True
        for u in np.linspace(0.0, 1.0, sweep_samples):
            world.set_other_arm_q(0, q_from + float(min_jerk(u)[0]) * (q_to - q_from))
            if world.collides(start) or world.collides(goal) or min(world.clearance(start), world.clearance(goal)) < min_clearance_m:
                ok = False
                break
        if not ok:
            continue
        duration = float(rng.uniform(5.0, 10.0))
        t0 = goal_at_s + float(rng.uniform(-3.0, 1.0))
        script = OtherArmScript(t0_s=t0, duration_s=duration, q_from=tuple(float(v) for v in q_from),
                                q_to=tuple(float(v) for v in q_to))
        direct = time_parameterize(np.stack([start, goal]), robot.velocity_limits, tcfg)
        t_go = goal_at_s + react_s
        hit = False
        for t in np.arange(0.0, direct.duration_s + 1e-9, 0.01):
            world.set_other_arm_q(0, script.at(t_go + t)[0])
            if world.collides(direct.sample(t)[0]):
                hit = True
                break
        if hit:
            return TwoArmScenario(seed, start, goal, script, goal_at_s, k)
    raise RuntimeError(f"random_scenario(seed={seed}): no scenario in {max_tries} tries")
