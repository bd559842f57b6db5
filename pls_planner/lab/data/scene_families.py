"""Seeded scene families and start/goal sampling for datasets, problem sets and benchmarks.

Families (robot base at the origin on a table whose top is z = 0):
- ``tabletop``: random boxes and cylinders on the table;
- ``shelf``: a shelf unit (boards, sides, back) in front of the robot, plus clutter;
- ``two_arm``: a second UR10e across or beside the table at a random configuration (the
  paper's two-arm situation, IV-B), plus clutter;
- ``cage``: pillars and a low roof around the workspace (narrow passages);
- ``mixed``: one of the above per scene.

Every scene is a :class:`~pls_planner.scene.Scene`, so any request can be re-planned with
``pls plan``. Start and goal are uniform within [-2pi, 2pi] on every joint; the goal is drawn
in the start's connected piece of the shoulder-lift and elbow ranges (the table and the elbow's
self-collision at +-pi split those joints' ranges into pieces that no path joins), then the
caller keeps the pair only if a planner solves it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ...collision import CollisionWorld
from ...config import IkConfig
from ...robot import Robot
from ...scene import Obstacle, OtherArm, Scene

FAMILIES = ("tabletop", "shelf", "two_arm", "cage", "mixed")
REACH_FAMILY = "shelf_reach"  # two shelves; start and goal reach into compartments (see reach_scene)
TABLE = Obstacle("box", (0.2, 0.0, -0.03, 0.0, 0.0, 0.0, 1.0), size=(2.4, 1.6, 0.06))


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2))


def clutter(rng: np.random.Generator, n: int, r_min: float = 0.35, r_max: float = 1.1) -> list[Obstacle]:
    out = []
    for _ in range(n):
        ang = rng.uniform(-math.pi, math.pi)
        rad = rng.uniform(r_min, r_max)
        x, y = rad * math.cos(ang), rad * math.sin(ang)
        if rng.random() < 0.6:
            sx, sy, sz = rng.uniform(0.05, 0.25), rng.uniform(0.05, 0.25), rng.uniform(0.05, 0.5)
            out.append(Obstacle("box", (x, y, sz / 2, *_yaw_quat(rng.uniform(-math.pi, math.pi))), size=(sx, sy, sz)))
        else:
            r, length = rng.uniform(0.03, 0.10), rng.uniform(0.1, 0.6)
            out.append(Obstacle("cylinder", (x, y, length / 2, 0.0, 0.0, 0.0, 1.0), radius=r, length=length))
    return out


@dataclass(frozen=True)
class Slot:
    """A reachable place inside a shelf compartment: ``point`` (3,) [m] in the base frame and
    ``inward`` (3,) unit direction into the shelf (the tool's approach axis)."""

    point: np.ndarray
    inward: np.ndarray


def shelf(rng: np.random.Generator, yaw: float | None = None, dist: float | None = None) -> tuple[list[Obstacle], list[Slot]]:
    """A shelf unit facing the robot (boards, sides, back) and the centres of its compartments."""
    yaw = rng.uniform(-math.pi, math.pi) if yaw is None else yaw
    dist = rng.uniform(0.75, 1.0) if dist is None else dist
    width, depth = rng.uniform(0.7, 1.0), rng.uniform(0.35, 0.45)
    levels = int(rng.integers(2, 4))
    height = rng.uniform(0.9, 1.3)
    c, s = math.cos(yaw), math.sin(yaw)
    q = _yaw_quat(yaw)

    def at(lx: float, ly: float, z: float) -> tuple[float, float, float]:
        # shelf frame: x from the robot outwards, y along the shelf
        return (dist * c + lx * c - ly * s, dist * s + lx * s + ly * c, z)

    t = 0.02
    parts = [Obstacle("box", (*at(depth / 2, 0.0, height / 2), *q), size=(t, width, height)),  # back
             Obstacle("box", (*at(0.0, width / 2, height / 2), *q), size=(depth, t, height)),
             Obstacle("box", (*at(0.0, -width / 2, height / 2), *q), size=(depth, t, height))]
    boards = [0.05 + k * (height - 0.05) / levels for k in range(levels + 1)]
    for z in boards:
        parts.append(Obstacle("box", (*at(0.0, 0.0, z), *q), size=(depth, width, t)))
    slots = [Slot(np.array(at(0.05, ly, 0.5 * (lo + hi))), np.array([c, s, 0.0]))
             for lo, hi in zip(boards[:-1], boards[1:]) for ly in (-width / 4, width / 4)]
    return parts, slots


def _shelf(rng: np.random.Generator) -> list[Obstacle]:
    return shelf(rng)[0]


def _cage(rng: np.random.Generator) -> list[Obstacle]:
    n = int(rng.integers(4, 7))
    r_ring = rng.uniform(0.55, 0.85)
    phase = rng.uniform(0, 2 * math.pi)
    out = []
    for k in range(n):
        a = phase + 2 * math.pi * k / n
        length = rng.uniform(0.9, 1.4)
        out.append(Obstacle("cylinder", (r_ring * math.cos(a), r_ring * math.sin(a), length / 2, 0, 0, 0, 1),
                            radius=rng.uniform(0.04, 0.07), length=length))
    z_roof = rng.uniform(1.05, 1.35)
    out.append(Obstacle("box", (0.0, 0.0, z_roof, 0, 0, 0, 1), size=(2 * r_ring, 2 * r_ring, 0.04)))
    return out


def other_arm_base(rng: np.random.Generator) -> tuple[float, ...]:
    """A second UR10e across the table (facing us) or beside it."""
    if rng.random() < 0.6:
        x, y, yaw = rng.uniform(1.3, 1.6), rng.uniform(-0.3, 0.3), math.pi
    else:
        side = 1 if rng.random() < 0.5 else -1
        x, y, yaw = rng.uniform(0.2, 0.6), side * rng.uniform(1.2, 1.5), -side * math.pi / 2
    return (x, y, 0.0, *_yaw_quat(yaw + rng.uniform(-0.2, 0.2)))


def make_scene(family: str, rng: np.random.Generator, robot: Robot | None = None) -> Scene:
    """A random scene of ``family``. The other arm, when present, is placed at a configuration
    free of the table and of itself (needs ``robot`` for that check)."""
    if family not in FAMILIES:
        raise ValueError(f"unknown scene family {family!r}; known: {list(FAMILIES)}")
    if family == "mixed":
        family = str(rng.choice(FAMILIES[:-1]))
    obstacles = [TABLE]
    arms: list[OtherArm] = []
    if family == "tabletop":
        obstacles += clutter(rng, int(rng.integers(3, 9)))
    elif family == "shelf":
        obstacles += _shelf(rng) + clutter(rng, int(rng.integers(0, 3)), 0.35, 0.6)
    elif family == "cage":
        obstacles += _cage(rng)
    elif family == "two_arm":
        obstacles += clutter(rng, int(rng.integers(0, 4)), 0.4, 0.9)
        base = other_arm_base(rng)
        arms.append(OtherArm(base, tuple(other_arm_configuration(rng, robot, base))))
    return Scene(tuple(obstacles), tuple(arms))


def other_arm_configuration(rng: np.random.Generator, robot: Robot | None, base_pose) -> np.ndarray:
    """A random configuration of the other arm above the table and free of self-collision."""
    if robot is None:
        return np.array([rng.uniform(-math.pi, math.pi), -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0])
    probe = CollisionWorld(robot, Scene((TABLE,)))
    for _ in range(200):
        q = sample_configuration(rng, robot)
        # the other arm's base is at its own origin; check it in its own frame
        if probe.is_valid(q):
            return q
    return np.array([0.0, -math.pi / 2, 0.0, -math.pi / 2, 0.0, 0.0])


def sample_configuration(rng: np.random.Generator, robot: Robot) -> np.ndarray:
    return rng.uniform(robot.lower, robot.upper)


# The shoulder-lift range splits at the table plane (q2 = 0, +-pi, 2pi...) and the elbow's
# at its fold (q3 = +-pi). The goal is drawn in the start's piece of each.
_LIFT_CUTS = (-2 * math.pi, -math.pi, 0.0, math.pi, 2 * math.pi)
_ELBOW_CUTS = (-2 * math.pi, -math.pi, math.pi, 2 * math.pi)


def _piece(v: float, cuts: tuple[float, ...]) -> tuple[float, float]:
    for lo, hi in zip(cuts[:-1], cuts[1:]):
        if lo <= v <= hi:
            return lo, hi
    return cuts[0], cuts[-1]


def same_piece(a: np.ndarray, b: np.ndarray) -> bool:
    """True when ``a`` and ``b`` (6,) lie in the same piece of the shoulder-lift and elbow ranges
    (a necessary condition for a path between them)."""
    return (_piece(float(a[1]), _LIFT_CUTS) == _piece(float(b[1]), _LIFT_CUTS)
            and _piece(float(a[2]), _ELBOW_CUTS) == _piece(float(b[2]), _ELBOW_CUTS))


def sample_goal_near_piece(rng: np.random.Generator, robot: Robot, start: np.ndarray) -> np.ndarray:
    g = sample_configuration(rng, robot)
    g[1] = rng.uniform(*_piece(float(start[1]), _LIFT_CUTS))
    g[2] = rng.uniform(*_piece(float(start[2]), _ELBOW_CUTS))
    return g


@dataclass(frozen=True)
class StartGoal:
    start: np.ndarray
    goal: np.ndarray
    tries: int


def sample_start_goal(rng: np.random.Generator, world: CollisionWorld, max_tries: int = 2000,
                      min_distance_rad: float = 1.0) -> StartGoal | None:
    """A collision-free (start, goal) pair at least ``min_distance_rad`` apart (L2), or None."""
    robot = world.robot
    for k in range(1, max_tries + 1):
        s = sample_configuration(rng, robot)
        if not world.is_valid(s):
            continue
        for _ in range(20):
            g = sample_goal_near_piece(rng, robot, s)
            if np.linalg.norm(g - s) >= min_distance_rad and world.is_valid(g):
                return StartGoal(s, g, k)
    return None


def slot_pose(slot: Slot, roll: float) -> pin.SE3:
    """Tool pose reaching into ``slot``: tool z along the inward direction, rolled by ``roll``."""
    z = slot.inward / np.linalg.norm(slot.inward)
    down = np.array([0.0, 0.0, -1.0])
    x = down - z * (down @ z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    r = np.column_stack([x, y, z]) @ pin.rpy.rpyToMatrix(0.0, 0.0, roll)
    return pin.SE3(r, slot.point - 0.05 * z)


def reach_into(world: CollisionWorld, slots: list[Slot], rng: np.random.Generator, ik_cfg: IkConfig,
               near: np.ndarray | None, tries: int = 6) -> np.ndarray | None:
    """A collision-free configuration with the tool in one of ``slots`` (tried in random order,
    with a random roll), in the same lift/elbow piece as ``near`` when given; None if none."""
    from ...ik import solve_ik

    for k in rng.permutation(len(slots))[:tries]:
        ik = solve_ik(world.robot, slot_pose(slots[int(k)], rng.uniform(-0.6, 0.6)), rng.uniform(-np.pi, np.pi, 6),
                      ik_cfg, world=world, seed=int(rng.integers(1 << 30)))
        sols = [q for q in ik.solutions if near is None or same_piece(near, q)]
        if sols:
            return sols[int(rng.integers(len(sols)))]
    return None


def reach_scene(rng: np.random.Generator, robot: Robot) -> tuple[Scene, list[Slot], list[Slot]]:
    """The ``shelf_reach`` family: two shelves 0.6pi-pi apart in yaw (wide joint travel between
    them), sometimes a second arm; returns the scene and each shelf's compartment slots."""
    yaw_a = rng.uniform(-math.pi, math.pi)
    yaw_b = yaw_a + rng.choice([-1, 1]) * rng.uniform(0.6 * math.pi, math.pi)
    obs_a, slots_a = shelf(rng, yaw_a)
    obs_b, slots_b = shelf(rng, yaw_b)
    arms: tuple[OtherArm, ...] = ()
    if rng.random() < 0.3:
        base = other_arm_base(rng)
        arms = (OtherArm(base, tuple(other_arm_configuration(rng, robot, base))),)
    return Scene((TABLE, *obs_a, *obs_b), arms), slots_a, slots_b


def sample_reach_start_goal(rng: np.random.Generator, world: CollisionWorld, slots_a: list[Slot],
                            slots_b: list[Slot], ik_cfg: IkConfig) -> StartGoal | None:
    """Start with the tool in a compartment of shelf A, goal in one of shelf B (collision-free
    IK solutions, the goal in the start's lift/elbow piece); None when IK finds none."""
    start = reach_into(world, slots_a, rng, ik_cfg, None)
    if start is None:
        return None
    goal = reach_into(world, slots_b, rng, ik_cfg, start)
    return None if goal is None else StartGoal(start, goal, 1)


# -- detour families: the straight current->goal motion runs through obstacles far from its ends --
DETOUR_FAMILY = "detour"  # one of DETOUR_KINDS per scene (see detour_scene)
DETOUR_KINDS = ("deep_shelves", "window", "arm_between")  # the default choice of detour_scene
# kinds whose blocker stands in the band of base yaw that the straight motion sweeps between the shelves
SWEEP_KINDS = ("wall_between", "fence", "low_ceiling", "pillar", "arm_reaching", "hanging_balls")
ALL_DETOUR_KINDS = DETOUR_KINDS + SWEEP_KINDS


def _deep_slots(slots: list[Slot], depth_m: float) -> list[Slot]:
    """The same compartments, the tool pushed ``depth_m`` further in (an enclosed reach)."""
    return [Slot(s.point + depth_m * s.inward, s.inward) for s in slots]


def window_wall(rng: np.random.Generator, yaw: float) -> tuple[list[Obstacle], list[Slot]]:
    """A wall facing the robot with one narrow opening; the slots lie just behind the opening
    (the tool reaches through it). Four boxes frame the opening."""
    dist = rng.uniform(0.55, 0.75)
    wall_w, wall_h, t = rng.uniform(1.0, 1.4), rng.uniform(1.1, 1.4), 0.03
    ow, oh = rng.uniform(0.22, 0.32), rng.uniform(0.22, 0.32)  # the opening
    oz = rng.uniform(0.35, 0.8)  # opening centre height
    c, s = math.cos(yaw), math.sin(yaw)
    q = _yaw_quat(yaw)

    def at(lx: float, ly: float, z: float) -> tuple[float, float, float]:
        return (dist * c + lx * c - ly * s, dist * s + lx * s + ly * c, z)

    side_w = (wall_w - ow) / 2
    parts = [Obstacle("box", (*at(0.0, (ow + side_w) / 2, wall_h / 2), *q), size=(t, side_w, wall_h)),
             Obstacle("box", (*at(0.0, -(ow + side_w) / 2, wall_h / 2), *q), size=(t, side_w, wall_h)),
             Obstacle("box", (*at(0.0, 0.0, (oz - oh / 2) / 2), *q), size=(t, ow, oz - oh / 2)),
             Obstacle("box", (*at(0.0, 0.0, (oz + oh / 2 + wall_h) / 2), *q), size=(t, ow, wall_h - oz - oh / 2))]
    inward = np.array([c, s, 0.0])
    slots = [Slot(np.array(at(rng.uniform(0.12, 0.22), 0.0, oz)), inward) for _ in range(2)]
    return parts, slots


def _radial(yaw: float, r: float, z: float) -> tuple[float, float, float]:
    return (r * math.cos(yaw), r * math.sin(yaw), z)


def _sweep_blocker(kind: str, rng: np.random.Generator, robot: Robot, yaw_a: float, yaw_b: float
                   ) -> tuple[list[Obstacle], tuple[OtherArm, ...]]:
    """The blocker of a ``SWEEP_KINDS`` scene, at the yaw halfway between the two shelves."""
    mid = 0.5 * (yaw_a + yaw_b) + rng.uniform(-0.15, 0.15)
    q = _yaw_quat(mid)
    if kind == "wall_between":  # a radial wall: over its top or around its far end
        r0, r1, h = rng.uniform(0.25, 0.4), rng.uniform(1.1, 1.4), rng.uniform(0.9, 1.3)
        return [Obstacle("box", (*_radial(mid, 0.5 * (r0 + r1), h / 2), *q), size=(r1 - r0, 0.04, h))], ()
    if kind == "fence":  # vertical bars along the radial with gaps about the forearm's width
        n = int(rng.integers(4, 7))
        gap = rng.uniform(0.17, 0.26)
        r0 = rng.uniform(0.3, 0.45)
        h = rng.uniform(1.0, 1.5)
        return [Obstacle("cylinder", (*_radial(mid, r0 + k * gap, h / 2), 0.0, 0.0, 0.0, 1.0),
                         radius=rng.uniform(0.025, 0.045), length=h) for k in range(n)], ()
    if kind == "low_ceiling":  # a ceiling over the workspace and a low wall across the sweep
        zc = rng.uniform(1.0, 1.2)
        h = rng.uniform(0.3, 0.5)
        return [Obstacle("box", (0.2, 0.0, zc, 0.0, 0.0, 0.0, 1.0), size=(2.4, 2.4, 0.04)),
                Obstacle("box", (*_radial(mid, 0.8, h / 2), *q), size=(0.9, 0.04, h))], ()
    if kind == "pillar":  # one thick column in the swept band: around it, or over the low ones
        r = rng.uniform(0.1, 0.18)
        h = rng.uniform(0.8, 1.6)
        return [Obstacle("cylinder", (*_radial(mid, rng.uniform(0.55, 0.8), h / 2), 0.0, 0.0, 0.0, 1.0),
                         radius=r, length=h)], ()
    if kind == "arm_reaching":  # a second arm between the shelves, reaching towards our base
        r = rng.uniform(1.45, 1.75)
        x, y = r * math.cos(mid), r * math.sin(mid)
        base = (x, y, 0.0, *_yaw_quat(mid + math.pi + rng.uniform(-0.15, 0.15)))
        reach = np.array([rng.uniform(-0.25, 0.25), rng.uniform(-1.2, -0.7), rng.uniform(0.2, 0.9),
                          rng.uniform(-1.6, -1.0), rng.uniform(-1.7, -1.4), 0.0])
        return [], (OtherArm(base, tuple(map(float, reach))),)
    if kind == "hanging_balls":  # balls at tool height in the swept band
        n = int(rng.integers(5, 9))
        return [Obstacle("sphere", (*_radial(mid + rng.uniform(-0.3, 0.3), rng.uniform(0.55, 0.95),
                                             rng.uniform(0.2, 0.9)), 0.0, 0.0, 0.0, 1.0),
                         radius=rng.uniform(0.1, 0.17)) for _ in range(n)], ()
    raise ValueError(f"unknown detour kind {kind!r}")


def detour_scene(rng: np.random.Generator, robot: Robot, kind: str | None = None,
                 kinds: tuple[str, ...] = DETOUR_KINDS) -> tuple[Scene, list[Slot], list[Slot], str]:
    """A scene of the ``detour`` family and the slots the start and the goal reach into:

    - ``deep_shelves``: two shelves 0.6pi-pi apart in yaw, the tool deep in a compartment at both
      ends, sometimes a second arm;
    - ``window``: a wall with one narrow opening on one side (the tool reaches through it) and a
      shelf on the other;
    - ``arm_between``: two shelves with a second arm standing upright between them;
    - the ``SWEEP_KINDS``: two shelves and a blocker in the band of base yaw that the straight
      motion sweeps: a radial wall (``wall_between``), a fence of bars (``fence``), a ceiling and
      a low wall (``low_ceiling``), one thick column (``pillar``), a second arm reaching towards
      the base (``arm_reaching``), hanging balls (``hanging_balls``).
    ``kind`` None: drawn from ``kinds``. Returns the scene, both slot lists and the kind."""
    kind = str(rng.choice(kinds)) if kind is None else kind
    if kind not in ALL_DETOUR_KINDS:
        raise ValueError(f"unknown detour kind {kind!r}; known: {list(ALL_DETOUR_KINDS)}")
    yaw_a = rng.uniform(-math.pi, math.pi)
    yaw_b = yaw_a + rng.choice([-1, 1]) * rng.uniform(0.6 * math.pi, math.pi)
    arms: tuple[OtherArm, ...] = ()
    if kind in SWEEP_KINDS:
        obs_a, slots_a = shelf(rng, yaw_a)
        obs_b, slots_b = shelf(rng, yaw_b)
        deep = rng.uniform(0.0, 0.12)
        slots_a, slots_b = _deep_slots(slots_a, deep), _deep_slots(slots_b, deep)
        blocker, arms = _sweep_blocker(kind, rng, robot, yaw_a, yaw_b)
        return Scene((TABLE, *obs_a, *obs_b, *blocker), arms), slots_a, slots_b, kind
    if kind == "window":
        obs_a, slots_a = window_wall(rng, yaw_a)
        obs_b, slots_b = shelf(rng, yaw_b)
        slots_b = _deep_slots(slots_b, rng.uniform(0.08, 0.18))
    else:
        obs_a, slots_a = shelf(rng, yaw_a)
        obs_b, slots_b = shelf(rng, yaw_b)
        deep = rng.uniform(0.08, 0.18)
        slots_a, slots_b = _deep_slots(slots_a, deep), _deep_slots(slots_b, deep)
    if kind == "arm_between":
        mid = 0.5 * (yaw_a + yaw_b)
        r = rng.uniform(1.1, 1.35)
        x, y = r * math.cos(mid), r * math.sin(mid)
        base = (x, y, 0.0, *_yaw_quat(mid + math.pi + rng.uniform(-0.3, 0.3)))
        upright = np.array([rng.uniform(-math.pi, math.pi), -math.pi / 2 + rng.uniform(-0.5, 0.5),
                            rng.uniform(-0.6, 0.6), -math.pi / 2 + rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), 0.0])
        arms = (OtherArm(base, tuple(map(float, upright))),)
    elif kind == "deep_shelves" and rng.random() < 0.4:
        base = other_arm_base(rng)
        arms = (OtherArm(base, tuple(other_arm_configuration(rng, robot, base))),)
    return Scene((TABLE, *obs_a, *obs_b), arms), slots_a, slots_b, kind


def line_blocked_inside(world: CollisionWorld, start: np.ndarray, goal: np.ndarray, inner: float = 0.6,
                        n: int = 25) -> float:
    """Fraction of the states on the middle ``inner`` part of the straight start-goal segment
    that collide (0: the line is free away from its ends)."""
    u = np.linspace(0.5 - inner / 2, 0.5 + inner / 2, n)[:, None]
    qs = start[None] + u * (goal - start)[None]
    return float(1.0 - np.mean(world.valid_batch(qs)))


def sample_detour_pair(rng: np.random.Generator, robot: Robot, collision_cfg, ik_cfg: IkConfig,
                       kinds: tuple[str, ...] = DETOUR_KINDS):
    """A ``detour`` scene (of one of ``kinds``) and a start/goal pair in it, in random order:
    ``(scene, world, start, goal, kind, blocked)`` with ``blocked`` the
    :func:`line_blocked_inside` of the pair, or None when no pair was found in the scene."""
    scene, slots_a, slots_b, kind = detour_scene(rng, robot, kinds=kinds)
    world = CollisionWorld(robot, scene, collision_cfg)
    sg = sample_reach_start_goal(rng, world, slots_a, slots_b, ik_cfg)
    if sg is None:
        return None
    start, goal = (sg.goal, sg.start) if rng.random() < 0.5 else (sg.start, sg.goal)
    return scene, world, start, goal, kind, line_blocked_inside(world, start, goal)


def bench_scene(seed: int = 0) -> Scene:
    """The benchmark scene: a table plus 9 clutter primitives (10 obstacles) and one other
    UR10e across the table reaching towards the middle."""
    rng = np.random.default_rng(seed)
    obstacles = [TABLE] + clutter(rng, 9)
    arm = OtherArm((1.5, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0), (0.3, -1.2, 1.0, -1.4, -1.57, 0.0))
    return Scene(tuple(obstacles), (arm,))
