"""The collision worlds of the cycle: the static scene, the scene with the other arm at its
latest state (padded more while that state is stale), and the other arm's predicted sweep."""

from __future__ import annotations

import math

import numpy as np

from ..collision import CollisionWorld
from ..config import CollisionConfig
from ..robot import Robot, pose_to_se3
from ..scene import Obstacle, OtherArm, Scene
from .prediction import Prediction

__all__ = ["Worlds"]

_OTHER_Q0 = (0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0)


class Worlds:
    """``static``: the obstacles alone (goal checks); :attr:`world`: the obstacles and the other
    arm (when enabled) at its latest state, or, while :attr:`inflating`, the same scene with the
    other arm padded by ``stale_padding_m`` more; :meth:`swept`: the other arm at several
    predicted states at once."""

    def __init__(self, robot: Robot, obstacles: tuple[Obstacle, ...], cfg: CollisionConfig,
                 other_base_pose: tuple[float, ...] | None, stale_padding_m: float = 0.0, sweep_samples: int = 0):
        self.robot = robot
        self.obstacles = tuple(obstacles)
        self.cfg = cfg
        self.stale_padding_m = stale_padding_m
        self.static = CollisionWorld(robot, Scene(self.obstacles), cfg)
        if other_base_pose is not None:
            pose = tuple(float(v) for v in other_base_pose)
            pose_to_se3(pose)  # validates
            scene = Scene(self.obstacles, (OtherArm(pose, _OTHER_Q0),))
        else:
            scene = Scene(self.obstacles)
        self.latest = CollisionWorld(robot, scene, cfg)
        self.inflating = False
        self._inflated: CollisionWorld | None = None
        self._swept: CollisionWorld | None = None
        if other_base_pose is not None and sweep_samples >= 2:
            self._swept = self._make_swept(int(sweep_samples))  # built here, not in the first plan's cycle

    @property
    def world(self) -> CollisionWorld:
        """The collision world of this cycle (see the class docstring)."""
        return self._inflated_world() if self.inflating else self.latest

    def _inflated_world(self) -> CollisionWorld:
        pad = self.cfg.padding_m + self.stale_padding_m
        w = self._inflated
        if w is None or w.cfg != self.cfg or w.other_padding_m != pad:
            w = self._inflated = CollisionWorld(self.robot, self.latest.scene, self.cfg, other_padding_m=pad)
        return w

    def reconfigure(self, cfg: CollisionConfig, stale_padding_m: float) -> None:
        if cfg != self.cfg:
            self.static = CollisionWorld(self.robot, self.static.scene, cfg)
            self.latest = CollisionWorld(self.robot, self.world.scene, cfg)
            self._inflated = None
        self.cfg = cfg
        self.stale_padding_m = stale_padding_m

    def set_obstacles(self, obstacles: tuple[Obstacle, ...]) -> None:
        """Replace the obstacles (the live scene changed): every world is rebuilt with them, the
        other arm kept at its base (its state is set again by the next check)."""
        self.obstacles = tuple(obstacles)
        arms = self.latest.scene.other_arms
        self.static = CollisionWorld(self.robot, Scene(self.obstacles), self.cfg)
        self.latest = CollisionWorld(self.robot, Scene(self.obstacles, arms), self.cfg)
        self._inflated = None
        if self._swept is not None:
            self._swept = self._make_swept(len(self._swept.scene.other_arms))

    def swept(self, pred: Prediction | None, q_start: np.ndarray, goal: np.ndarray | None, now_s: float,
              samples: int, sweep_s: float) -> CollisionWorld | None:
        """The scene with the other arm at ``samples`` predicted states over the next ``sweep_s``
        (now included), for planning around where it is going, not only where it is. Predicted
        states that collide with the start or the goal are left out (they are placed at the
        latest state): such conflicts are resolved by timing, which the segment check verifies.
        None when the other arm stands still or sweeping is off."""
        k = int(samples)
        if pred is None or not pred.moving or k < 2 or sweep_s <= 0 or goal is None:
            return None
        if self._swept is None or len(self._swept.scene.other_arms) != k or self._swept.cfg != self.cfg:
            self._swept = self._make_swept(k)
        qs = [pred.at(now_s + sweep_s * i / (k - 1)) for i in range(k)]
        w = self.world
        try:
            for i in range(1, k):
                w.set_other_arm_q(0, qs[i])
                if not (w.is_valid(q_start) and w.is_valid(goal)):
                    qs[i] = qs[0]
        finally:
            w.set_other_arm_q(0, pred.q)
        for i, q in enumerate(qs):
            self._swept.set_other_arm_q(i, q)
        return self._swept

    def _make_swept(self, k: int) -> CollisionWorld:
        base = self.latest.scene.other_arms[0]
        return CollisionWorld(self.robot, Scene(self.obstacles, tuple(OtherArm(base.base_pose, base.q) for _ in range(k))),
                              self.cfg)
